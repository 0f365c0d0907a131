"""Readable dumps of a run, derived from its store (issue 10, item 7): ``.mol`` text a
researcher can read, diff, check, run, and seed into another run.

- ``DIR/population/gen-NNNN.mol``: the molecules assessed in generation NNNN (actors, games,
  LTM molecules, in the order recorded), each with ``meta``: ``id``, ``parents``,
  ``generation`` (born), ``op`` and ``change`` (offspring), and what that generation measured:
  on an actor ``fitness = { game = mean F(a, g) }``, ``n = { game = trials in the mean }``,
  ``trials`` (trials its initiators started), ``actor_fitness`` and ``penalty``; on a game
  ``game_fitness`` and ``penalty``; on an LTM molecule ``ltm`` (the generation it moved). Values
  text cannot carry (NaN) are left out. LTM molecules carry the ``frozen`` tag.
- ``DIR/ltm.mol``: the long-term memory after the last generation (frozen molecules).
- ``DIR/best.mol``: per game of the last generation, the actor with the highest F(a, g) (ties:
  the smaller id) with ``best_on = [games]``, then those games, then the molecules of that
  population that write keys they read (transitively): it checks and runs on its own.

Every file is written whole (temporary file, then ``os.replace``) and its bytes depend on the
store only, so a resumed run leaves the same dumps as one that never stopped. Learned state
stays in the store (``RunStore.state``): dumps carry no ``reg`` lines.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from molc.dsl import nodes as n
from molc.dsl.dump import with_learned
from molc.dsl.parser import parse
from molc.dsl.printer import print_module

from .store import RunStore


def write_dumps(store: RunStore, directory: Path,
                parsed: dict[str, n.Molecule] | None = None) -> list[Path]:
    """Write the dumps of ``store`` into ``directory``: the population file of every recorded
    generation that has none yet and of the last one, ``ltm.mol`` and ``best.mol``. Returns
    the paths written, in that order. ``parsed``: a cache (molecule text -> parsed molecule)
    a caller may keep from one generation to the next, since parsing is most of the cost."""
    directory = Path(directory)
    parsed = {} if parsed is None else parsed
    written: list[Path] = []
    last = store.last_generation()
    if last is not None:
        pop = directory / "population"
        pop.mkdir(parents=True, exist_ok=True)
        for g in range(last + 1):
            path = pop / f"gen-{g:04d}.mol"
            if g == last or not path.exists():
                _write(path, population_text(store, g, parsed))
                written.append(path)
    for name, text in (("ltm.mol", ltm_text(store, parsed)),
                       ("best.mol", best_text(store, parsed))):
        _write(directory / name, text)
        written.append(directory / name)
    return written


def population_text(store: RunStore, generation: int,
                    parsed: dict[str, n.Molecule] | None = None) -> str:
    """The canonical text of the population assessed in ``generation``, with its meta."""
    actors, games, ltm = store.members(generation)
    measured = _measured(store, generation)
    mols = [_molecule(store, i, measured.get(i, {}), i in ltm, generation, parsed)
            for i in actors + games + ltm]
    return _module_text(mols)


def ltm_text(store: RunStore, parsed: dict[str, n.Molecule] | None = None) -> str:
    """The canonical text of the long-term memory after the last generation."""
    return _module_text([_molecule(store, i, {}, True, None, parsed) for i in store.alive()[2]])


def best_text(store: RunStore, parsed: dict[str, n.Molecule] | None = None) -> str:
    """The best actor per game of the last generation, then those games (empty before the
    first generation)."""
    last = store.last_generation()
    if last is None:
        return _module_text([])
    _, games, _ = store.members(last)
    best: dict[str, tuple[float, str]] = {}
    for actor, game, mean, _, _, _ in store.cells(last):
        if game in games and not math.isnan(mean):
            held = best.get(game)
            if held is None or mean > held[0] or (mean == held[0] and actor < held[1]):
                best[game] = (mean, actor)
    winners: dict[str, list[str]] = {}
    for game in games:
        if game in best:
            winners.setdefault(best[game][1], []).append(store.molecule(game)["name"])
    measured = _measured(store, last)
    mols = [_molecule(store, a, {**measured.get(a, {}), "best_on": on}, False, last, parsed)
            for a, on in winners.items()]
    mols += [_molecule(store, g, measured.get(g, {}), False, last, parsed)
             for g in games if g in best]
    actors, games, ltm = store.members(last)
    rest = [_molecule(store, i, measured.get(i, {}), i in ltm, last, parsed)
            for i in actors + games + ltm if i not in winners and i not in best]
    return _module_text(mols + _writers(mols, rest))


def _writers(chosen: list[n.Molecule], pool: list[n.Molecule]) -> list[n.Molecule]:
    """The molecules of ``pool`` (in its order) that write, directly or through others, a key
    a molecule of ``chosen`` reads: what makes ``chosen`` check and run on its own (keys that
    atom types write implicitly are not followed)."""
    def reads(m: n.Molecule) -> set[str]:
        keys = {s.key for a in m.atoms for i in a.inputs for s in i.sources}
        return keys | ({m.fitness.key} if m.fitness is not None else set())

    def writes(m: n.Molecule) -> set[str]:
        return {o.key for a in m.atoms for o in a.outputs}

    taken: list[n.Molecule] = []
    grew = True
    while grew:
        inside = chosen + taken
        needed = set().union(*map(reads, inside)) - set().union(*map(writes, inside))
        more = [m for m in pool if m not in taken and writes(m) & needed]
        taken += more
        grew = bool(more)
    return [m for m in pool if m in taken]


def _measured(store: RunStore, generation: int) -> dict[str, dict[str, Any]]:
    """Molecule id -> the meta entries of what ``generation`` measured on it."""
    names = {}
    for ids in store.members(generation):
        names.update({i: store.molecule(i)["name"] for i in ids})
    out: dict[str, dict[str, Any]] = {}
    for actor, game, mean, _, k, _ in store.cells(generation):
        entry = out.setdefault(actor, {})
        if math.isfinite(mean):
            entry.setdefault("fitness", {})[names.get(game) or store.molecule(game)["name"]] = mean
        entry.setdefault("n", {})[names.get(game) or store.molecule(game)["name"]] = k
    started: dict[str, int] = {}
    for t in store.trials(generation):
        if t.get("molecule") is not None:
            started[t["molecule"]] = started.get(t["molecule"], 0) + 1
    for actor in store.members(generation)[0]:
        out.setdefault(actor, {})["trials"] = started.get(names[actor], 0)
    fit = store.fitness(generation)
    for key, what in (("actors", "actor_fitness"), ("games", "game_fitness")):
        for i, (f, p) in fit[key].items():
            entry = out.setdefault(i, {})
            if math.isfinite(f):
                entry[what] = f
            if math.isfinite(p):
                entry["penalty"] = p
    return out


def _molecule(store: RunStore, id: str, measured: dict[str, Any], ltm: bool,
              generation: int | None, parsed: dict[str, n.Molecule] | None) -> n.Molecule:
    """The stored molecule ``id`` (its text as assessed in ``generation``; None: the latest)
    with its lineage and ``measured`` as meta."""
    row = store.molecule(id)
    text = store.text(id, generation)
    mol = None if parsed is None else parsed.get(text)
    if mol is None:
        found = parse(text, f"<store:{id}>").molecules
        if len(found) != 1:
            raise ValueError(f"stored text of {id} holds {len(found)} molecules, not 1")
        mol = found[0]
        if parsed is not None:
            parsed[text] = mol
    if ltm and "frozen" not in mol.tags:
        mol = n.replace(mol, tags=mol.tags + ("frozen",))
    meta: dict[str, Any] = {"id": id, "parents": list(row["parents"]),
                            "generation": row["born"]}
    for key in ("op", "change"):
        if row[key] is not None:
            meta[key] = row[key]
    if row["ltm_at"] is not None:
        meta["ltm"] = row["ltm_at"]
    meta.update(measured)
    module = with_learned(n.Module((mol,)), {}, {mol.name: meta})
    return module.molecules[0]


def _module_text(molecules: list[n.Molecule]) -> str:
    return print_module(n.Module(tuple(molecules)))


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
