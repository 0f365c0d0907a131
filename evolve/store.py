"""The run store: one SQLite file per run directory, the truth of a run (issue 10, items 7-8).

Why SQLite (stdlib ``sqlite3``): one transaction per generation makes a crash lose at most the
generation in progress (a ``kill -9`` in the middle of :meth:`RunStore.record` leaves the store
as it was after the previous generation); WAL lets ``molc report`` read while a run writes; the
whole history of a run is queryable without loading it. Dumps and plots are derived from it.

The file is ``DIR/run.sqlite``. ``PRAGMA user_version`` holds :data:`SCHEMA_VERSION`; foreign
keys are on; ``synchronous=FULL`` (one fsync per generation costs nothing next to a generation).
A writer holds an exclusive ``flock`` on the file while open, so two processes never write one
run; readers (``readonly``: ``molc report`` during a run) need no lock.

Schema (version 1). Generations are numbered from 0; "at the end of generation g" is when
selection, LTM transfer and variation act on what g assessed; offspring made then are born in
g + 1. Floats that are NaN are stored as NULL and read back as NaN (SQLite has no NaN).

- ``meta`` (one row): ``schema_version``, ``molc_version``, ``options`` (canonical JSON, keys
  sorted), ``seed`` (decimal text: a seed may exceed 64 bits), ``created`` (UTC, wall clock).
- ``molecules``: every molecule ever in the run, in the order it entered the store (``seq``):
  ``id`` (primary key), ``kind`` (actor/game), ``name``, ``text`` (canonical text as given),
  ``parents`` (JSON list of ids), ``op``, ``change``, ``born`` (first generation it is in),
  ``removed`` (generation at whose end selection removed it), ``ltm_at`` (generation at whose
  end it moved to LTM; -1: loaded into LTM when the run was created), ``reflex`` (0/1).
- ``generations``: ``generation``, ``counts`` (JSON), ``best`` (JSON: kind -> id of the best
  non-reflex molecule, what the fixation criterion replays), ``timings`` (JSON, wall clock).
- ``populations``: ``generation``, ``text``: the population module (actors, games, LTM) that
  generation assesses, as the loop printed it: 0 from :meth:`RunStore.create`, g + 1 from
  generation g's record. A resumed run starts from it.
- ``members``: ``generation``, ``role`` (actor/game/ltm), ``seq``, ``id``: what it assessed.
- ``trials``: ``generation``, ``seq``, ``unit``, ``trial``, ``initiator``, ``molecule`` (name),
  ``ticks``, ``seconds`` (simulated), ``ended_by``, ``scores``, ``credited`` (JSON),
  ``activations``, ``extra`` (JSON: any other key of the trial's dict).
- ``cells``: ``generation``, ``actor``, ``game`` (ids), ``mean``, ``sem``, ``n``, ``stable``.
- ``actor_fitness``, ``game_fitness``: ``generation``, ``id``, ``fitness``, ``penalty``.
- ``faults``: ``generation``, ``seq``, ``molecule`` (id), ``atom``, ``line``, ``col``,
  ``tick``, ``message``, ``traceback``, ``extra`` (JSON).
- ``transfers``: ``generation`` (-1 for an LTM loaded at creation), ``seq``, ``id``.
- ``states``: ``id``, ``generation`` (after which it was taken), ``state`` (pickle): the latest
  learned state of each molecule.
- ``sessions``: ``seq``, ``started`` (UTC), ``molc_version``, ``at_generation`` (the last
  generation recorded when it began; NULL: none): one row per writer (the creation, each
  resume), so a run says which molc wrote which generations.

Trust: a learned state is a pickle (atom states hold optimiser objects that only pickle can
carry), so :meth:`RunStore.state` must only be used on a run directory one trusts, as any pickle
file. Nothing else here unpickles: ``molc report`` and ``molc lineage`` are safe on any store.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import math
import os
import pickle
import re
import sqlite3
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

SCHEMA_VERSION = 1
FILENAME = "run.sqlite"
_MAGIC = b"SQLite format 3\x00"

#: columns holding wall-clock values: left out of :func:`dump_for_identity`
WALL_CLOCK = frozenset({("meta", "created"), ("generations", "timings")})
#: tables about the sessions that wrote a run, not what it computed: left out of it too
SESSION_TABLES = frozenset({"sessions"})

_SCHEMA = """
CREATE TABLE meta (
    one INTEGER PRIMARY KEY CHECK (one = 1),
    schema_version INTEGER NOT NULL,
    molc_version TEXT NOT NULL,
    options TEXT NOT NULL,
    seed TEXT NOT NULL,
    created TEXT NOT NULL
);
CREATE TABLE molecules (
    seq INTEGER PRIMARY KEY,
    id TEXT NOT NULL UNIQUE,
    kind TEXT NOT NULL CHECK (kind IN ('actor', 'game')),
    name TEXT NOT NULL,
    text TEXT NOT NULL,
    parents TEXT NOT NULL,
    op TEXT,
    change TEXT,
    born INTEGER NOT NULL,
    removed INTEGER,
    ltm_at INTEGER,
    reflex INTEGER NOT NULL CHECK (reflex IN (0, 1))
);
CREATE TABLE generations (
    generation INTEGER PRIMARY KEY CHECK (generation >= 0),
    counts TEXT NOT NULL,
    best TEXT NOT NULL,
    timings TEXT NOT NULL
);
CREATE TABLE populations (
    generation INTEGER PRIMARY KEY CHECK (generation >= 0),
    text TEXT NOT NULL
);
CREATE TABLE members (
    generation INTEGER NOT NULL REFERENCES generations(generation),
    role TEXT NOT NULL CHECK (role IN ('actor', 'game', 'ltm')),
    seq INTEGER NOT NULL,
    id TEXT NOT NULL REFERENCES molecules(id),
    PRIMARY KEY (generation, role, seq),
    UNIQUE (generation, id)
);
CREATE TABLE trials (
    generation INTEGER NOT NULL REFERENCES generations(generation),
    seq INTEGER NOT NULL,
    unit TEXT,
    trial INTEGER,
    initiator TEXT,
    molecule TEXT,
    ticks INTEGER,
    seconds REAL,
    ended_by TEXT,
    scores TEXT NOT NULL,
    credited TEXT NOT NULL,
    activations INTEGER,
    extra TEXT NOT NULL,
    PRIMARY KEY (generation, seq)
);
CREATE TABLE cells (
    generation INTEGER NOT NULL REFERENCES generations(generation),
    actor TEXT NOT NULL REFERENCES molecules(id),
    game TEXT NOT NULL REFERENCES molecules(id),
    mean REAL,
    sem REAL,
    n INTEGER NOT NULL,
    stable INTEGER NOT NULL CHECK (stable IN (0, 1)),
    PRIMARY KEY (generation, actor, game)
);
CREATE TABLE actor_fitness (
    generation INTEGER NOT NULL REFERENCES generations(generation),
    id TEXT NOT NULL REFERENCES molecules(id),
    fitness REAL,
    penalty REAL,
    PRIMARY KEY (generation, id)
);
CREATE TABLE game_fitness (
    generation INTEGER NOT NULL REFERENCES generations(generation),
    id TEXT NOT NULL REFERENCES molecules(id),
    fitness REAL,
    penalty REAL,
    PRIMARY KEY (generation, id)
);
CREATE TABLE faults (
    generation INTEGER NOT NULL REFERENCES generations(generation),
    seq INTEGER NOT NULL,
    molecule TEXT REFERENCES molecules(id),
    atom TEXT,
    line INTEGER,
    col INTEGER,
    tick INTEGER,
    message TEXT,
    traceback TEXT,
    extra TEXT NOT NULL,
    PRIMARY KEY (generation, seq)
);
CREATE TABLE transfers (
    generation INTEGER NOT NULL,
    seq INTEGER NOT NULL,
    id TEXT NOT NULL UNIQUE REFERENCES molecules(id),
    PRIMARY KEY (generation, seq)
);
CREATE TABLE sessions (
    seq INTEGER PRIMARY KEY,
    started TEXT NOT NULL,
    molc_version TEXT NOT NULL,
    at_generation INTEGER
);
CREATE TABLE states (
    id TEXT PRIMARY KEY REFERENCES molecules(id),
    generation INTEGER NOT NULL,
    state BLOB NOT NULL
);
CREATE INDEX molecules_alive ON molecules (removed, ltm_at);
CREATE INDEX molecules_born ON molecules (born);
CREATE INDEX cells_game ON cells (generation, game);
"""

_TRIAL_KEYS = ("unit", "trial", "initiator", "molecule", "ticks", "seconds", "ended_by",
               "scores", "credited", "activations")
_FAULT_KEYS = ("molecule", "atom", "line", "col", "tick", "message", "traceback")


class StoreError(Exception):
    """A run directory that cannot be used as asked: one line for the user (the CLI prints it
    and exits 2). Nothing on disk was changed when it is raised."""


@dataclass(frozen=True)
class Born:
    """A molecule entering the run: innate (``parents`` empty, ``op`` None) or an offspring.
    ``text`` is its canonical ``.mol`` text (a module or a molecule: ``parse`` reads both)."""

    id: str
    kind: str
    name: str
    text: str
    parents: tuple[str, ...]
    op: str | None
    change: str | None
    generation: int
    reflex: bool


@dataclass(frozen=True)
class Generation:
    """Everything one generation writes, in one transaction (see the module doc for where each
    field goes). ``born`` are the offspring made at its end (``generation`` + 1); ``states``
    the pickled learned states of the actors (and LTM molecules) alive after it; ``best``
    kind -> the id of its best non-reflex molecule (None: none); ``text`` the population module
    the next generation assesses (None: not kept, and a resume cannot start from it)."""

    generation: int
    actors: tuple[str, ...]
    games: tuple[str, ...]
    ltm: tuple[str, ...]
    trials: tuple[dict, ...]
    cells: tuple[tuple[str, str, float, float, int, bool], ...]
    actor_fitness: tuple[tuple[str, float, float], ...]
    game_fitness: tuple[tuple[str, float, float], ...]
    faults: tuple[dict, ...]
    transfers: tuple[str, ...]
    removed: tuple[str, ...]
    born: tuple[Born, ...]
    states: tuple[tuple[str, bytes], ...]
    counts: dict[str, int]
    timings: dict[str, float]
    best: Mapping[str, str | None] = field(default_factory=dict)
    text: str | None = None


def canonical_json(value: Any) -> str:
    """The one JSON text of ``value``: keys sorted, no spaces, floats by ``repr`` (exact),
    NumPy numbers and arrays as Python ones."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      default=_plain)


def _plain(value: Any) -> Any:
    if hasattr(value, "tolist"):  # a NumPy scalar or array
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON data")


def _opt(value: Any, kind: type) -> Any:
    """``value`` as a plain ``kind`` for SQLite (which cannot bind NumPy numbers), None kept."""
    return None if value is None else kind(value)


def _real(x: float | None) -> float | None:
    """A float for a REAL column: NaN as NULL (SQLite would store NULL anyway, silently)."""
    if x is None:
        return None
    x = float(x)
    return None if math.isnan(x) else x


def _float(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _molc_version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("molc")
    except PackageNotFoundError:
        return "unknown"


def _differences(stored: Any, given: Any, path: str = "") -> list[str]:
    """Where two option trees differ, as dotted paths with both values."""
    if isinstance(stored, dict) and isinstance(given, dict):
        out: list[str] = []
        for key in sorted(set(stored) | set(given)):
            sub = f"{path}.{key}" if path else str(key)
            if key not in stored:
                out.append(f"option `{sub}` is {canonical_json(given[key])} here but absent "
                           "in the store")
            elif key not in given:
                out.append(f"option `{sub}` is {canonical_json(stored[key])} in the store but "
                           "absent here")
            else:
                out.extend(_differences(stored[key], given[key], sub))
        return out
    if stored != given or type(stored) is not type(given):
        return [f"option `{path or '(all)'}` is {canonical_json(stored)} in the store, "
                f"{canonical_json(given)} here"]
    return []


#: how long (s) a writer waits for the run's lock before refusing: a reader holds it only while
#: it opens the store (milliseconds: ``molc sweep --summary``, ``molc report`` on a live run), a
#: writer for its whole session, so a short wait tells the two apart
WRITER_WAIT = 2.0


def _lock(path: Path, readonly: bool) -> tuple[int, bool]:
    """An fd holding an exclusive flock on ``path`` (independent of SQLite's own locks) and
    True; a reader may go on without it (False) while a writer holds it; a writer waits up to
    :data:`WRITER_WAIT` for it, then StoreError."""
    fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    give_up = time.monotonic() + WRITER_WAIT
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return fd, True
        except OSError:
            if readonly:
                return fd, False
            if time.monotonic() >= give_up:
                os.close(fd)
                raise StoreError(f"{path.parent}: the run store is in use by another molc "
                                 "process") from None
            time.sleep(0.02)


def _connect(path: Path) -> sqlite3.Connection:
    conn = sqlite3.connect(path, isolation_level=None)  # transactions are explicit (record)
    conn.execute("PRAGMA foreign_keys = ON")
    conn.execute("PRAGMA synchronous = FULL")
    return conn


class RunStore:
    """An open run store. Make one with :meth:`create` or :meth:`open`; :meth:`close` it (or
    use it as a context manager)."""

    def __init__(self, directory: Path, conn: sqlite3.Connection, lock_fd: int | None,
                 readonly: bool = False) -> None:
        self.directory = directory
        self.readonly = readonly
        self._conn = conn
        self._lock_fd = lock_fd
        self._open = True
        #: derived data a reader keeps with the open store (the dumps' parsed molecules)
        self.memo: dict[str, Any] = {}
        row = conn.execute("SELECT options, seed FROM meta").fetchone()
        #: the run's options (as given to :meth:`create`, through JSON) and seed
        self.options: dict = json.loads(row[0])
        self.seed: int = int(row[1])

    # ------------------------------------------------------------ making and opening

    @classmethod
    def create(cls, directory: Path, options: dict, seed: int, initial: Sequence[Born],
               text: str | None = None) -> "RunStore":
        """A new store in ``directory`` (made if missing), holding the ``initial`` molecules
        (born in generation 0) and ``text``, the population module generation 0 assesses
        (None: the molecules' texts one after the other, as ``print_module`` prints them).
        Initial molecules tagged ``frozen`` (an LTM loaded with ``--ltm``) start in long-term
        memory. Refuses (StoreError) a directory that holds anything, and a path that is not
        a directory. The file appears whole or not at all (built under a temporary name, then
        linked to its name)."""
        directory = Path(directory)
        if directory.exists():
            if not directory.is_dir():
                raise StoreError(f"{directory}: not a directory")
            if any(directory.iterdir()):
                what = "a run store" if (directory / FILENAME).exists() else "files"
                raise StoreError(f"{directory}: already holds {what}; give an empty or new "
                                 "directory (or --resume it)")
        try:
            options_text = canonical_json(options)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"options must be plain JSON data: {exc}") from exc
        ids = [b.id for b in initial]
        if len(set(ids)) != len(ids):
            raise ValueError("initial molecules with the same id")
        ltm = [b.id for b in initial if "frozen" in _tags(b.text)]
        if text is None:
            text = "\n".join(["language 1", ""] + [b.text for b in initial])
        directory.mkdir(parents=True, exist_ok=True)
        tmp = directory / f".{FILENAME}.tmp-{os.getpid()}"
        conn = _connect(tmp)
        try:
            conn.execute("PRAGMA journal_mode = WAL")
            conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            with conn:
                conn.execute("BEGIN IMMEDIATE")
                for statement in _statements(_SCHEMA):  # executescript would commit
                    conn.execute(statement)
                created = _now()
                conn.execute("INSERT INTO meta VALUES (1, ?, ?, ?, ?, ?)",
                             (SCHEMA_VERSION, _molc_version(), options_text, str(int(seed)),
                              created))
                conn.execute("INSERT INTO populations VALUES (0, ?)", (text,))
                _insert_born(conn, initial)
                conn.executemany("UPDATE molecules SET ltm_at = -1 WHERE id = ?",
                                 [(i,) for i in ltm])
                conn.executemany("INSERT INTO transfers VALUES (-1, ?, ?)",
                                 list(enumerate(ltm)))
        except BaseException:
            conn.close()
            for p in directory.glob(tmp.name + "*"):
                p.unlink()
            raise
        conn.close()  # checkpoints the WAL into the file and removes -wal and -shm
        try:  # a link, not a rename: never replaces a store another process just made
            os.link(tmp, directory / FILENAME)
        except FileExistsError:
            raise StoreError(f"{directory}: another run store appeared here meanwhile") from None
        finally:
            tmp.unlink()
        return cls.open(directory)

    @classmethod
    def open(cls, directory: Path, expect_options: dict | None = None,
             expect_seed: int | None = None, readonly: bool = False) -> "RunStore":
        """The store of an existing run. Refuses (StoreError, nothing changed): a directory
        without a store, a file that is not SQLite or fails ``integrity_check``, a store of
        another schema (newer than :data:`SCHEMA_VERSION`, or not a molc store), and, when
        given, options or a seed other than the run's (the message names the option). A
        writer holds the run's lock until :meth:`close` (a second writer is refused);
        ``readonly`` (``molc report``, ``molc lineage``) needs no lock, so it can read a run in
        progress, and cannot :meth:`record`."""
        directory = Path(directory)
        path = directory / FILENAME
        if not path.is_file():
            raise StoreError(f"{directory}: no run store here ({FILENAME} is missing)")
        try:
            with open(path, "rb") as f:
                head = f.read(len(_MAGIC))
        except OSError as exc:
            raise StoreError(f"{path}: cannot read ({exc.strerror})") from None
        if head != _MAGIC:
            raise StoreError(f"{path}: not a run store (not an SQLite file)")
        fd, locked = _lock(path, readonly)
        conn = None
        sidecars = [path.with_name(path.name + x) for x in ("-wal", "-shm")]
        # SQLite may make these while we look; on a refusal we remove them, unless a writer
        # (who holds the lock) may be using them
        ours = [p for p in sidecars if not p.exists()] if locked else []
        try:
            conn = _connect(path)
            if readonly:
                conn.execute("PRAGMA query_only = ON")
            version = conn.execute("PRAGMA user_version").fetchone()[0]
            if version > SCHEMA_VERSION:
                raise StoreError(f"{path}: written by a newer molc (store schema {version}, "
                                 f"this molc reads up to {SCHEMA_VERSION}); upgrade molc")
            problems = [r[0] for r in conn.execute("PRAGMA integrity_check")]
            if problems != ["ok"]:
                raise StoreError(f"{path}: the run store is corrupted ({problems[0]})")
            tables = {r[0] for r in conn.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table'")}
            if version != SCHEMA_VERSION or "meta" not in tables:
                raise StoreError(f"{path}: not a molc run store (schema {version})")
            row = conn.execute("SELECT schema_version, options, seed FROM meta").fetchone()
            if row is None or row[0] != SCHEMA_VERSION:
                raise StoreError(f"{path}: not a molc run store (no run recorded in meta)")
            if expect_options is not None:
                diffs = _differences(json.loads(row[1]), json.loads(canonical_json(expect_options)))
                if diffs:
                    more = f" (and {len(diffs) - 1} more)" if len(diffs) > 1 else ""
                    raise StoreError(f"{directory}: holds a run with other options: "
                                     f"{diffs[0]}{more}")
            if expect_seed is not None and int(row[2]) != int(expect_seed):
                raise StoreError(f"{directory}: holds a run with seed {row[2]}, not {expect_seed}")
            if readonly:
                os.close(fd)  # releases the lock, if we had it
                return cls(directory, conn, None, readonly=True)
            conn.execute("PRAGMA journal_mode = WAL")
            with conn:  # every check passed: this writer's session begins
                conn.execute("BEGIN IMMEDIATE")
                conn.execute("INSERT INTO sessions (started, molc_version, at_generation) "
                             "SELECT ?, ?, MAX(generation) FROM generations",
                             (_now(), _molc_version()))
            return cls(directory, conn, fd)
        except sqlite3.DatabaseError as exc:
            _quiet_close(conn, fd, ours)
            raise StoreError(f"{path}: the run store is corrupted or not SQLite ({exc})") from None
        except BaseException:
            _quiet_close(conn, fd, ours)
            raise

    def close(self) -> None:
        """Close the connection (the WAL is checkpointed) and release the lock."""
        if self._open:
            self._conn.close()
            if self._lock_fd is not None:
                os.close(self._lock_fd)
            self._open = False

    def __enter__(self) -> "RunStore":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------ writing

    def record(self, g: Generation) -> None:
        """Write generation ``g`` in one transaction: all of it or (on a crash, an error) none
        of it. ``g.generation`` must be the last recorded + 1 (0 first); StoreError otherwise.
        Inconsistent contents (an unknown id, a removed reflex, a second birth of an id, an
        offspring not born in g + 1) are a ValueError: a bug of the caller, nothing written."""
        if self.readonly:
            raise StoreError(f"{self.directory}: the run store was opened read-only")
        conn = self._conn
        try:
            with conn:
                conn.execute("BEGIN IMMEDIATE")
                last = self.last_generation()
                expected = 0 if last is None else last + 1
                if g.generation != expected:
                    raise StoreError(f"{self.directory}: generation {g.generation} cannot be "
                                     f"recorded: the store is at "
                                     f"{'no generation' if last is None else last}, next is "
                                     f"{expected}")
                self._write(conn, g)
        except sqlite3.IntegrityError as exc:
            raise ValueError(f"generation {g.generation} is inconsistent: {exc}") from None
        except sqlite3.OperationalError as exc:
            raise StoreError(f"{self.directory}: cannot write the run store ({exc})") from None

    def _write(self, conn: sqlite3.Connection, g: Generation) -> None:
        n = g.generation
        conn.execute("INSERT INTO generations VALUES (?, ?, ?, ?)",
                     (n, canonical_json(g.counts), canonical_json(dict(g.best)),
                      canonical_json(g.timings)))
        conn.executemany("INSERT INTO members VALUES (?, ?, ?, ?)",
                         [(n, role, i, mid) for role, ids in
                          (("actor", g.actors), ("game", g.games), ("ltm", g.ltm))
                          for i, mid in enumerate(ids)])
        conn.executemany("INSERT INTO trials VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)",
                         [_trial_row(n, i, t) for i, t in enumerate(g.trials)])
        conn.executemany("INSERT INTO cells VALUES (?, ?, ?, ?, ?, ?, ?)",
                         [(n, a, gm, _real(mean), _real(sem), int(k), int(bool(stable)))
                          for a, gm, mean, sem, k, stable in g.cells])
        for table, rows in (("actor_fitness", g.actor_fitness), ("game_fitness", g.game_fitness)):
            conn.executemany(f"INSERT INTO {table} VALUES (?, ?, ?, ?)",
                             [(n, mid, _real(f), _real(p)) for mid, f, p in rows])
        conn.executemany("INSERT INTO faults VALUES (?,?,?,?,?,?,?,?,?,?)",
                         [_fault_row(n, i, f) for i, f in enumerate(g.faults)])
        alive = set(self._alive_ids(conn))
        reflex = {r[0] for r in conn.execute("SELECT id FROM molecules WHERE reflex = 1")}
        for what, ids in (("removed", g.removed), ("moved to LTM", g.transfers)):
            bad = [i for i in ids if i not in alive or i in reflex]
            if bad or len(set(ids)) != len(ids):
                raise ValueError(f"generation {n}: {what}: ids that are not alive non-reflex "
                                 f"population molecules (or repeated): {sorted(bad)}")
        if set(g.removed) & set(g.transfers):
            raise ValueError(f"generation {n}: ids both removed and moved to LTM")
        conn.executemany("UPDATE molecules SET removed = ? WHERE id = ?",
                         [(n, i) for i in g.removed])
        conn.executemany("UPDATE molecules SET ltm_at = ? WHERE id = ?",
                         [(n, i) for i in g.transfers])
        conn.executemany("INSERT INTO transfers VALUES (?, ?, ?)",
                         [(n, i, mid) for i, mid in enumerate(g.transfers)])
        late = [b.id for b in g.born if b.generation != n + 1]
        if late:
            raise ValueError(f"generation {n}: offspring not born in generation {n + 1}: {late}")
        for b in g.born:
            had = conn.execute("SELECT born, removed FROM molecules WHERE id = ?",
                               (b.id,)).fetchone()
            if had is not None:
                gone = "" if had[1] is None else f", removed at the end of {had[1]}"
                raise ValueError(f"generation {n}: offspring {b.id} has the id of a molecule "
                                 f"born in generation {had[0]}{gone}: an id names one molecule "
                                 "in a run")
        _insert_born(conn, g.born)
        frozen = {i: blob for i, blob in conn.execute(
            "SELECT s.id, s.state FROM states s JOIN molecules m ON m.id = s.id "
            "WHERE m.ltm_at IS NOT NULL AND m.ltm_at < ?", (n,))}
        thawed = sorted(i for i, blob in g.states if i in frozen and bytes(blob) != frozen[i])
        if thawed:
            raise ValueError(f"generation {n}: the learned state of LTM molecules is frozen; "
                             f"new states given for {thawed}")
        if g.text is not None:
            conn.execute("INSERT INTO populations VALUES (?, ?)", (n + 1, g.text))
        conn.executemany("INSERT OR REPLACE INTO states VALUES (?, ?, ?)",
                         [(mid, n, bytes(blob)) for mid, blob in g.states if mid not in frozen])

    # ------------------------------------------------------------ reading

    def last_generation(self) -> int | None:
        """The last generation recorded (None before the first)."""
        return self._conn.execute("SELECT MAX(generation) FROM generations").fetchone()[0]

    def molecule(self, id: str) -> dict:
        """One molecule: ``id, kind, name, text, parents`` (tuple), ``op, change, born,
        removed, ltm_at`` (None when not), ``reflex`` (bool). KeyError if unknown."""
        row = self._conn.execute(f"SELECT {_MOL_COLUMNS} FROM molecules WHERE id = ?",
                                 (id,)).fetchone()
        if row is None:
            raise KeyError(id)
        return _molecule_dict(row)

    def lookup(self, key: str) -> list[str]:
        """The ids ``key`` may mean, for a user typing one (``molc lineage DIR KEY``): the id
        itself, else ids that start with it, else molecules of that name (in store order)."""
        for sql in ("SELECT id FROM molecules WHERE id = ?",
                    "SELECT id FROM molecules WHERE substr(id, 1, length(?1)) = ?1 ORDER BY seq",
                    "SELECT id FROM molecules WHERE name = ? ORDER BY seq"):
            found = [r[0] for r in self._conn.execute(sql, (key,))]
            if found:
                return found
        return []

    def molecules(self, kind: str | None = None) -> list[dict]:
        """Every molecule ever in the run (as :meth:`molecule`), in the order they entered it:
        what a lineage graph of the run is drawn from."""
        where, args = ("WHERE kind = ?", (kind,)) if kind else ("", ())
        return [_molecule_dict(r) for r in self._conn.execute(
            f"SELECT {_MOL_COLUMNS} FROM molecules {where} ORDER BY seq", args)]

    def _alive_ids(self, conn: sqlite3.Connection) -> list[str]:
        return [r[0] for r in conn.execute(
            "SELECT id FROM molecules WHERE removed IS NULL AND ltm_at IS NULL ORDER BY seq")]

    def alive(self) -> tuple[list[str], list[str], list[str]]:
        """Actor ids, game ids, LTM ids of the population after the last generation (what the
        next one assesses). Population molecules come in the order they entered the store
        (initial order, then each generation's offspring in the order of ``born``); LTM ones in
        the order they were moved. A loop that builds every generation's population module in
        this order builds the same text whether it ran on or was resumed."""
        rows = self._conn.execute(
            "SELECT id, kind FROM molecules WHERE removed IS NULL AND ltm_at IS NULL "
            "ORDER BY seq").fetchall()
        ltm = [r[0] for r in self._conn.execute(
            "SELECT t.id FROM transfers t JOIN molecules m ON m.id = t.id "
            "WHERE m.removed IS NULL ORDER BY t.generation, t.seq")]
        return ([i for i, k in rows if k == "actor"], [i for i, k in rows if k == "game"], ltm)

    def state(self, id: str) -> Any | None:
        """The latest learned state stored for ``id`` (unpickled), None if there is none. Only
        on a run directory you trust (it is a pickle)."""
        blob = self.state_blob(id)
        return None if blob is None else pickle.loads(blob)

    def state_blob(self, id: str) -> bytes | None:
        """The latest learned state of ``id`` as stored (a pickle), None if there is none."""
        row = self._conn.execute("SELECT state FROM states WHERE id = ?", (id,)).fetchone()
        return None if row is None else bytes(row[0])

    def population_text(self, generation: int | None = None) -> str | None:
        """The population module ``generation`` assesses (None: the next one, after the last
        recorded), as the loop gave it; None if that text was not kept."""
        if generation is None:
            last = self.last_generation()
            generation = 0 if last is None else last + 1
        row = self._conn.execute("SELECT text FROM populations WHERE generation = ?",
                                 (generation,)).fetchone()
        return None if row is None else row[0]

    def best(self, generation: int) -> dict[str, str | None]:
        """Kind (``actor``, ``game``) -> the id of the best non-reflex molecule of
        ``generation`` as recorded (what :class:`molc.evolve.ltm.Fixation` replays on resume).
        KeyError for a generation not recorded."""
        row = self._conn.execute("SELECT best FROM generations WHERE generation = ?",
                                 (generation,)).fetchone()
        if row is None:
            raise KeyError(generation)
        return json.loads(row[0])

    def state_generation(self, id: str) -> int | None:
        """The generation after which the stored state of ``id`` was taken (None: no state)."""
        row = self._conn.execute("SELECT generation FROM states WHERE id = ?", (id,)).fetchone()
        return None if row is None else row[0]

    def members(self, generation: int) -> tuple[list[str], list[str], list[str]]:
        """Actor, game and LTM ids assessed in ``generation``, in the order recorded."""
        out: dict[str, list[str]] = {"actor": [], "game": [], "ltm": []}
        for role, mid in self._conn.execute(
                "SELECT role, id FROM members WHERE generation = ? ORDER BY role, seq",
                (generation,)):
            out[role].append(mid)
        return out["actor"], out["game"], out["ltm"]

    def generations(self) -> list[dict]:
        """One dict per generation, in order, for ``molc report``: ``generation``, ``actors``,
        ``games``, ``ltm`` (sizes assessed), ``births`` (offspring made at its end),
        ``deaths`` (removed at its end), ``transfers`` (moved to LTM at its end), ``faults``,
        ``trials`` (rows recorded), ``counts`` and ``timings`` (as recorded), ``names``
        (game id -> name), ``best`` and ``mean`` (game id -> max and mean over actors of
        F(a, g).mean; NaN cells left out), ``f_g`` (game id -> f_g, NaN when undefined),
        ``f_a_best``, ``f_a_mean`` (over actors, NaN left out)."""
        c = self._conn
        out = []
        for n, counts, timings in c.execute(
                "SELECT generation, counts, timings FROM generations ORDER BY generation"):
            actors, games, ltm = self.members(n)

            def one(sql: str) -> int:
                return c.execute(sql, (n,)).fetchone()[0]
            f_a = [f for (f,) in c.execute(
                "SELECT fitness FROM actor_fitness WHERE generation = ? AND fitness IS NOT NULL",
                (n,))]
            names = dict(c.execute(
                "SELECT m.id, m.name FROM members s JOIN molecules m ON m.id = s.id "
                "WHERE s.generation = ? AND s.role = 'game'", (n,)).fetchall())
            agg = {g: (best, mean) for g, best, mean in c.execute(
                "SELECT game, MAX(mean), AVG(mean) FROM cells WHERE generation = ? "
                "GROUP BY game", (n,))}
            out.append({
                "generation": n, "actors": len(actors), "games": len(games), "ltm": len(ltm),
                "births": one("SELECT COUNT(*) FROM molecules WHERE born = ? + 1"),
                "deaths": one("SELECT COUNT(*) FROM molecules WHERE removed = ?"),
                "transfers": one("SELECT COUNT(*) FROM transfers WHERE generation = ?"),
                "faults": one("SELECT COUNT(*) FROM faults WHERE generation = ?"),
                "trials": one("SELECT COUNT(*) FROM trials WHERE generation = ?"),
                "counts": json.loads(counts), "timings": json.loads(timings), "names": names,
                "best": {g: _float(b) for g, (b, _) in sorted(agg.items())},
                "mean": {g: _float(m) for g, (_, m) in sorted(agg.items())},
                "f_g": {g: _float(f) for g, f in c.execute(
                    "SELECT id, fitness FROM game_fitness WHERE generation = ? ORDER BY id",
                    (n,))},
                "f_a_best": max(f_a) if f_a else math.nan,
                "f_a_mean": sum(f_a) / len(f_a) if f_a else math.nan,
            })
        return out

    def cells(self, generation: int) -> list[tuple]:
        """F(a, g) of ``generation``: ``(actor id, game id, mean, sem, n, stable)``, sorted."""
        return [(a, g, _float(m), _float(s), k, bool(st)) for a, g, m, s, k, st in
                self._conn.execute("SELECT actor, game, mean, sem, n, stable FROM cells "
                                   "WHERE generation = ? ORDER BY actor, game", (generation,))]

    def fitness(self, generation: int) -> dict:
        """``{"actors": {id: (f_a, penalty)}, "games": {id: (f_g, penalty)}}`` of
        ``generation`` (NaN where undefined), sorted by id."""
        out: dict[str, dict[str, tuple[float, float]]] = {}
        for key, table in (("actors", "actor_fitness"), ("games", "game_fitness")):
            out[key] = {i: (_float(f), _float(p)) for i, f, p in self._conn.execute(
                f"SELECT id, fitness, penalty FROM {table} WHERE generation = ? ORDER BY id",
                (generation,))}
        return out

    def previous_cells(self, ids: Iterable[str], before: int | None = None
                       ) -> dict[str, dict[str, float]]:
        """Actor id -> game id -> its last known F(a, g).mean (from the latest generation before
        ``before``, all when None, in which that actor had a cell on that game): what the game
        fitness rules compare offspring with when their parent was not assessed with them."""
        ids = list(ids)
        limit = math.inf if before is None else before - 0.5
        out: dict[str, dict[str, float]] = {}
        for chunk in range(0, len(ids), 500):  # SQLite's limit on bound parameters
            part = ids[chunk:chunk + 500]
            marks = ", ".join("?" * len(part))
            for a, g, mean in self._conn.execute(
                    "SELECT c.actor, c.game, c.mean FROM cells c JOIN (SELECT actor, game, "
                    f"MAX(generation) AS at FROM cells WHERE actor IN ({marks}) AND "
                    "generation < ? GROUP BY actor, game) l ON c.actor = l.actor AND "
                    "c.game = l.game AND c.generation = l.at ORDER BY c.actor, c.game",
                    (*part, limit)):
                out.setdefault(a, {})[g] = _float(mean)
        return out

    def trials(self, generation: int) -> list[dict]:
        """The trials of ``generation`` as recorded (the dicts given to :meth:`record`)."""
        out = []
        for row in self._conn.execute(
                "SELECT unit, trial, initiator, molecule, ticks, seconds, ended_by, scores, "
                "credited, activations, extra FROM trials WHERE generation = ? ORDER BY seq",
                (generation,)):
            d = dict(zip(_TRIAL_KEYS, row[:-1]))
            d["scores"], d["credited"] = json.loads(d["scores"]), json.loads(d["credited"])
            d.update(json.loads(row[-1]))
            out.append(d)
        return out

    def faults(self, generation: int | None = None) -> list[dict]:
        """The atom faults of ``generation`` (all generations when None), each with its
        ``generation`` and ``molecule`` id."""
        where, args = ("WHERE generation = ?", (generation,)) if generation is not None else ("", ())
        out = []
        for row in self._conn.execute(
                "SELECT generation, molecule, atom, line, col, tick, message, traceback, extra "
                f"FROM faults {where} ORDER BY generation, seq", args):
            d = {"generation": row[0], **dict(zip(_FAULT_KEYS, row[1:-1]))}
            d.update(json.loads(row[-1]))
            out.append(d)
        return out

    def sessions(self) -> list[dict]:
        """The writers of the run, in order: ``started`` (UTC), ``molc_version``,
        ``at_generation`` (None: before the first generation)."""
        return [{"started": a, "molc_version": v, "at_generation": g} for a, v, g in
                self._conn.execute("SELECT started, molc_version, at_generation FROM sessions "
                                   "ORDER BY seq")]

    def transfers(self) -> list[tuple[int, str]]:
        """Every move to LTM: ``(generation, id)`` in order (-1: loaded at creation)."""
        return [(g, i) for g, i in self._conn.execute(
            "SELECT generation, id FROM transfers ORDER BY generation, seq")]

    def ancestry(self, id: str) -> list[dict]:
        """``id``'s line of descent for ``molc lineage``: the molecule, its (first) parent, that
        one's parent, ... up to an innate molecule (no parents) or a parent the store does not
        hold (e.g. from an LTM file of another run), as :meth:`molecule` dicts; each carries
        its ``op`` and ``change``, and all its ``parents``. KeyError if ``id`` is unknown."""
        chain = [self.molecule(id)]
        seen = {id}
        while chain[-1]["parents"]:
            parent = chain[-1]["parents"][0]
            if parent in seen:
                break
            try:
                chain.append(self.molecule(parent))
            except KeyError:
                break
            seen.add(parent)
        return chain


_MOL_COLUMNS = "id, kind, name, text, parents, op, change, born, removed, ltm_at, reflex"


_HEAD = re.compile(r"^(?:actor|game)[ \t]+[A-Za-z_][A-Za-z0-9_]*((?:[ \t]+[A-Za-z_][A-Za-z0-9_]*)*)"
                   r"[ \t]*\{", re.MULTILINE)


def _tags(text: str) -> list[str]:
    """The tags on the head line of a molecule's canonical text (``actor x reflex {``)."""
    m = _HEAD.search(text)
    return m.group(1).split() if m else []


def _molecule_dict(row: tuple) -> dict:
    d = dict(zip(_MOL_COLUMNS.split(", "), row))
    d["parents"] = tuple(json.loads(d["parents"]))
    d["reflex"] = bool(d["reflex"])
    return d


def _insert_born(conn: sqlite3.Connection, born: Iterable[Born]) -> None:
    rows = []
    for b in born:
        if b.kind not in ("actor", "game"):
            raise ValueError(f"molecule {b.id}: kind {b.kind!r} is neither actor nor game")
        rows.append((b.id, b.kind, b.name, b.text, canonical_json(list(b.parents)), b.op,
                     b.change, int(b.generation), int(bool(b.reflex))))
    conn.executemany("INSERT INTO molecules (id, kind, name, text, parents, op, change, born, "
                     "reflex) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)", rows)


def _trial_row(n: int, i: int, t: Mapping[str, Any]) -> tuple:
    extra = {k: v for k, v in t.items() if k not in _TRIAL_KEYS}
    return (n, i, t.get("unit"), _opt(t.get("trial"), int), t.get("initiator"),
            t.get("molecule"), _opt(t.get("ticks"), int), _opt(t.get("seconds"), float),
            t.get("ended_by"), canonical_json(t.get("scores", {})),
            canonical_json(t.get("credited", {})), _opt(t.get("activations"), int),
            canonical_json(extra))


def _fault_row(n: int, i: int, f: Mapping[str, Any]) -> tuple:
    extra = {k: v for k, v in f.items() if k not in _FAULT_KEYS}
    ints = {"line", "col", "tick"}
    return (n, i, *(_opt(f.get(k), int) if k in ints else f.get(k) for k in _FAULT_KEYS),
            canonical_json(extra))


def _statements(script: str) -> list[str]:
    return [s.strip() for s in script.split(";") if s.strip()]


def _quiet_close(conn: sqlite3.Connection | None, fd: int, made: Sequence[Path]) -> None:
    """Close after a refusal and remove the -wal and -shm files SQLite made while we looked
    (we only read: they hold nothing), so a refused directory is left as it was."""
    if conn is not None:
        try:
            conn.close()
        except sqlite3.Error:
            pass
    for p in made:
        p.unlink(missing_ok=True)
    os.close(fd)


def dump_for_identity(store: RunStore) -> str:
    """Every row of every table as text, sorted, without the wall-clock columns
    (:data:`WALL_CLOCK`) and the sessions (:data:`SESSION_TABLES`); blobs as their SHA-256. Two runs that computed the same thing give
    the same text (for tests of resume and of worker-count identity)."""
    conn = store._conn
    lines: list[str] = []
    tables = [r[0] for r in conn.execute(
        "SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")]
    for table in (t for t in tables if t not in SESSION_TABLES):
        cols = [r[1] for r in conn.execute(f"PRAGMA table_info({table})")
                if (table, r[1]) not in WALL_CLOCK]
        lines.append(f"## {table} ({', '.join(cols)})")
        rows = []
        for row in conn.execute(f"SELECT {', '.join(cols)} FROM {table}"):
            rows.append(json.dumps([hashlib.sha256(v).hexdigest() if isinstance(v, bytes)
                                    else v for v in row]))
        lines.extend(sorted(rows))
    return "\n".join(lines) + "\n"


def write_dumps(store: RunStore, directory: Path) -> list[Path]:
    """The readable dumps of ``store`` (:func:`molc.evolve.dumps.write_dumps`, importable from
    here as the shared design names it; the dumps module needs the parser, the store does not)."""
    from .dumps import write_dumps as write
    return write(store, directory)
