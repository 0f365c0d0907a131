"""Reading a run: the queries behind ``molc report``, ``molc lineage``, the dumps and resume.

Nothing here unpickles but :meth:`StoreQueries.state`, which must only be used on a run
directory one trusts, as any pickle file: ``molc report`` and ``molc lineage`` are safe on any
store.
"""
from __future__ import annotations

import hashlib
import json
import math
import pickle
import sqlite3
from typing import Any, Iterable

from .schema import (FAULT_KEYS, MOL_COLUMNS, SESSION_TABLES, TRIAL_KEYS, WALL_CLOCK,
                     last_generation, real_value)


class StoreQueries:
    """The read side of :class:`molc.evolve.store.RunStore`, on its open connection."""

    _conn: sqlite3.Connection

    def last_generation(self) -> int | None:
        """The last generation recorded (None before the first)."""
        return last_generation(self._conn)

    def molecule(self, id: str) -> dict:
        """One molecule: ``id, kind, name, text, parents`` (tuple), ``op, change, born,
        removed, ltm_at`` (None when not), ``reflex`` (bool). KeyError if unknown."""
        row = self._conn.execute(f"SELECT {MOL_COLUMNS} FROM molecules WHERE id = ?",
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
            f"SELECT {MOL_COLUMNS} FROM molecules {where} ORDER BY seq", args)]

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
                "best": {g: real_value(b) for g, (b, _) in sorted(agg.items())},
                "mean": {g: real_value(m) for g, (_, m) in sorted(agg.items())},
                "f_g": {g: real_value(f) for g, f in c.execute(
                    "SELECT id, fitness FROM game_fitness WHERE generation = ? ORDER BY id",
                    (n,))},
                "f_a_best": max(f_a) if f_a else math.nan,
                "f_a_mean": sum(f_a) / len(f_a) if f_a else math.nan,
            })
        return out

    def cells(self, generation: int) -> list[tuple]:
        """F(a, g) of ``generation``: ``(actor id, game id, mean, sem, n, stable)``, sorted."""
        return [(a, g, real_value(m), real_value(s), k, bool(st)) for a, g, m, s, k, st in
                self._conn.execute("SELECT actor, game, mean, sem, n, stable FROM cells "
                                   "WHERE generation = ? ORDER BY actor, game", (generation,))]

    def fitness(self, generation: int) -> dict:
        """``{"actors": {id: (f_a, penalty)}, "games": {id: (f_g, penalty)}}`` of
        ``generation`` (NaN where undefined), sorted by id."""
        out: dict[str, dict[str, tuple[float, float]]] = {}
        for key, table in (("actors", "actor_fitness"), ("games", "game_fitness")):
            out[key] = {i: (real_value(f), real_value(p)) for i, f, p in self._conn.execute(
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
                out.setdefault(a, {})[g] = real_value(mean)
        return out

    def trials(self, generation: int) -> list[dict]:
        """The trials of ``generation`` as recorded (the dicts given to :meth:`record`)."""
        out = []
        for row in self._conn.execute(
                "SELECT unit, trial, initiator, molecule, ticks, seconds, ended_by, scores, "
                "credited, activations, extra FROM trials WHERE generation = ? ORDER BY seq",
                (generation,)):
            d = dict(zip(TRIAL_KEYS, row[:-1]))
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
            d = {"generation": row[0], **dict(zip(FAULT_KEYS, row[1:-1]))}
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


def _molecule_dict(row: tuple) -> dict:
    d = dict(zip(MOL_COLUMNS.split(", "), row))
    d["parents"] = tuple(json.loads(d["parents"]))
    d["reflex"] = bool(d["reflex"])
    return d


def dump_for_identity(store: StoreQueries) -> str:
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
