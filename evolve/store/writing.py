"""Writing a generation: everything it produced, in one transaction (issue 10, item 7).

One transaction per generation makes a crash lose at most the generation in progress (a
``kill -9`` in the middle of :func:`record` leaves the store as it was after the previous
generation). What is inconsistent (an unknown id, a removed reflex, a second birth of an id, an
offspring not born in g + 1, a new state for a frozen LTM molecule) is refused before the
commit, so it is never half written.
"""
from __future__ import annotations

import sqlite3
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from .schema import (FAULT_KEYS, TRIAL_KEYS, StoreError, canonical_json, last_generation,
                     optional, real_column)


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
    """Everything one generation writes, in one transaction (:mod:`.schema` says where each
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


def record(conn: sqlite3.Connection, directory: Path, g: Generation) -> None:
    """Write generation ``g`` as ``RunStore.record`` documents it."""
    try:
        with conn:
            conn.execute("BEGIN IMMEDIATE")
            last = last_generation(conn)
            expected = 0 if last is None else last + 1
            if g.generation != expected:
                raise StoreError(f"{directory}: generation {g.generation} cannot be "
                                 f"recorded: the store is at "
                                 f"{'no generation' if last is None else last}, next is "
                                 f"{expected}")
            _write(conn, g)
    except sqlite3.IntegrityError as exc:
        raise ValueError(f"generation {g.generation} is inconsistent: {exc}") from None
    except sqlite3.OperationalError as exc:
        raise StoreError(f"{directory}: cannot write the run store ({exc})") from None


def _write(conn: sqlite3.Connection, g: Generation) -> None:
    """Every row of ``g``, inside :func:`record`'s transaction; ValueError on what is
    inconsistent."""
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
                     [(n, a, gm, real_column(mean), real_column(sem), int(k), int(bool(stable)))
                      for a, gm, mean, sem, k, stable in g.cells])
    for table, rows in (("actor_fitness", g.actor_fitness), ("game_fitness", g.game_fitness)):
        conn.executemany(f"INSERT INTO {table} VALUES (?, ?, ?, ?)",
                         [(n, mid, real_column(f), real_column(p)) for mid, f, p in rows])
    conn.executemany("INSERT INTO faults VALUES (?,?,?,?,?,?,?,?,?,?)",
                     [_fault_row(n, i, f) for i, f in enumerate(g.faults)])
    alive = {r[0] for r in conn.execute(
        "SELECT id FROM molecules WHERE removed IS NULL AND ltm_at IS NULL")}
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
    insert_born(conn, g.born)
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


def insert_born(conn: sqlite3.Connection, born: Iterable[Born]) -> None:
    """The ``molecules`` rows of ``born``: the initial molecules, each generation's offspring."""
    rows = []
    for b in born:
        if b.kind not in ("actor", "game"):
            raise ValueError(f"molecule {b.id}: kind {b.kind!r} is neither actor nor game")
        rows.append((b.id, b.kind, b.name, b.text, canonical_json(list(b.parents)), b.op,
                     b.change, int(b.generation), int(bool(b.reflex))))
    conn.executemany("INSERT INTO molecules (id, kind, name, text, parents, op, change, born, "
                     "reflex) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)", rows)


def _trial_row(n: int, i: int, t: Mapping[str, Any]) -> tuple:
    extra = {k: v for k, v in t.items() if k not in TRIAL_KEYS}
    return (n, i, t.get("unit"), optional(t.get("trial"), int), t.get("initiator"),
            t.get("molecule"), optional(t.get("ticks"), int), optional(t.get("seconds"), float),
            t.get("ended_by"), canonical_json(t.get("scores", {})),
            canonical_json(t.get("credited", {})), optional(t.get("activations"), int),
            canonical_json(extra))


def _fault_row(n: int, i: int, f: Mapping[str, Any]) -> tuple:
    extra = {k: v for k, v in f.items() if k not in FAULT_KEYS}
    ints = {"line", "col", "tick"}
    return (n, i, *(optional(f.get(k), int) if k in ints else f.get(k) for k in FAULT_KEYS),
            canonical_json(extra))
