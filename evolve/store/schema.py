"""The run store's file format: the tables, the schema version, and how values become columns.

The file is ``DIR/run.sqlite``. ``PRAGMA user_version`` holds :data:`SCHEMA_VERSION`; foreign
keys are on; ``synchronous=FULL`` (one fsync per generation costs nothing next to a generation).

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
  generation assesses, as the loop printed it: 0 from ``RunStore.create``, g + 1 from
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
"""
from __future__ import annotations

import json
import math
import sqlite3
from typing import Any

SCHEMA_VERSION = 1
FILENAME = "run.sqlite"
#: the first bytes of every SQLite file: what tells a store from a stray file before opening it
MAGIC = b"SQLite format 3\x00"

#: columns holding wall-clock values: left out of :func:`molc.evolve.store.dump_for_identity`
WALL_CLOCK = frozenset({("meta", "created"), ("generations", "timings")})
#: tables about the sessions that wrote a run, not what it computed: left out of it too
SESSION_TABLES = frozenset({"sessions"})

SCHEMA = """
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

#: the columns of ``trials`` that a trial's dict names; any other key goes to ``extra``
TRIAL_KEYS = ("unit", "trial", "initiator", "molecule", "ticks", "seconds", "ended_by",
              "scores", "credited", "activations")
#: the same for ``faults``
FAULT_KEYS = ("molecule", "atom", "line", "col", "tick", "message", "traceback")
MOL_COLUMNS = "id, kind, name, text, parents, op, change, born, removed, ltm_at, reflex"


class StoreError(Exception):
    """A run directory that cannot be used as asked: one line for the user (the CLI prints it
    and exits 2). Nothing on disk was changed when it is raised."""


def statements(script: str) -> list[str]:
    """The statements of ``script`` one by one (``executescript`` would commit)."""
    return [s.strip() for s in script.split(";") if s.strip()]


def canonical_json(value: Any) -> str:
    """The one JSON text of ``value``: keys sorted, no spaces, floats by ``repr`` (exact),
    NumPy numbers and arrays as Python ones."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      default=_plain)


def _plain(value: Any) -> Any:
    if hasattr(value, "tolist"):  # a NumPy scalar or array
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON data")


def optional(value: Any, kind: type) -> Any:
    """``value`` as a plain ``kind`` for SQLite (which cannot bind NumPy numbers), None kept."""
    return None if value is None else kind(value)


def real_column(x: float | None) -> float | None:
    """A float for a REAL column: NaN as NULL (SQLite would store NULL anyway, silently)."""
    if x is None:
        return None
    x = float(x)
    return None if math.isnan(x) else x


def real_value(x: float | None) -> float:
    """A REAL column read back: NULL as NaN."""
    return math.nan if x is None else float(x)


def last_generation(conn: sqlite3.Connection) -> int | None:
    """The last generation recorded (None before the first): where the writer checks it is
    next, and what readers resume from."""
    return conn.execute("SELECT MAX(generation) FROM generations").fetchone()[0]
