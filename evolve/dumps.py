"""Readable dumps of a run, derived from its store (issue 10, item 7): ``.mol`` text a
researcher can read, diff, check, run, and seed into another run.

- ``DIR/population/gen-NNNN.mol``: the molecules assessed in generation NNNN, in the order of
  the population module the loop stored for it (else actors, games, LTM as recorded), each
  with ``meta``: ``id``, ``parents``, ``generation`` (born), ``op`` and ``change``
  (offspring), and what that generation measured: on an actor ``fitness = { game = mean
  F(a, g) }``, ``n = { game = trials in the mean }``, ``trials`` (trials its initiators
  started), ``actor_fitness`` and ``penalty``; on a game ``game_fitness`` and ``penalty``; on
  an LTM molecule ``ltm`` (the generation it moved). Values text cannot carry (NaN) are left
  out. LTM molecules carry the ``frozen`` tag.
- ``DIR/ltm.mol``: the long-term memory after the last generation (frozen molecules).
- ``DIR/best.mol``: per game of the last generation, the actor with the highest F(a, g) (ties:
  the smaller id) with ``best_on = [games]``, then those games, then the molecules of that
  population that write keys they read (transitively): it checks and runs on its own.

Every file is written whole (temporary file, then ``os.replace``) and its bytes depend on the
store only, so a resumed run leaves the same dumps as one that never stopped. ``ltm.mol`` and
``best.mol`` carry their molecules' learned registers as ``reg`` lines (from the latest state
in the store: what the LTM froze, what the best actors had learned), so they run, or seed
another run (``--ltm``), from what was learned. The per-generation population files carry none
(a file written late, after a resume, would otherwise hold a later state than its generation
had); the full learned state stays in the store (``RunStore.state``).

Cost: parsing is most of it, so molecules are parsed one by one from the stored population
text (canonical text puts a blank line between molecules and none inside one) and kept in
``store.memo`` from one call to the next: a generation parses only its new molecules.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from molc.dsl import nodes as n
from molc.dsl.diagnostics import MolError
from molc.dsl.dump import with_learned
from molc.dsl.parser import parse
from molc.dsl.printer import print_module

from .store import RunStore

Cache = dict[str, n.Molecule]


def write_dumps(store: RunStore, directory: Path, parsed: Cache | None = None) -> list[Path]:
    """Write the dumps of ``store`` into ``directory``: the population file of every recorded
    generation that has none yet and of the last one, ``ltm.mol`` and ``best.mol``. Returns
    the paths written, in that order. ``parsed``: a cache of parsed molecule texts (default:
    one kept in ``store.memo``); what this call did not use is dropped from it."""
    directory = Path(directory)
    cache = store.memo.setdefault("parsed", {}) if parsed is None else parsed
    used: Cache = {}
    written: list[Path] = []
    last = store.last_generation()
    if last is not None:
        pop = directory / "population"
        pop.mkdir(parents=True, exist_ok=True)
        for g in range(last + 1):
            path = pop / f"gen-{g:04d}.mol"
            if g == last or not path.exists():
                _write(path, population_dump(store, g, _Parser(cache, used)))
                written.append(path)
    for name, dump in (("ltm.mol", ltm_dump), ("best.mol", best_dump)):
        _write(directory / name, dump(store, _Parser(cache, used)))
        written.append(directory / name)
    cache.clear()
    cache.update(used)
    return written


class _Parser:
    """Molecules from canonical text, parsed once per text (``cache``), noting what is used."""

    def __init__(self, cache: Cache | None = None, used: Cache | None = None) -> None:
        self.cache = {} if cache is None else cache
        self.used = {} if used is None else used

    def molecule(self, text: str, where: str) -> n.Molecule:
        mol = self.used.get(text) or self.cache.get(text)
        if mol is None:
            found = parse(text, where).molecules
            if len(found) != 1:
                raise ValueError(f"{where} holds {len(found)} molecules, not 1")
            mol = found[0]
        self.used[text] = mol
        return mol

    def module(self, text: str, where: str) -> list[n.Molecule]:
        """The molecules of a module's canonical text, chunk by chunk (blank-line separated);
        a text that does not split so is parsed whole."""
        out = []
        try:
            for chunk in text.split("\n\n"):
                body = [ln for ln in chunk.splitlines() if ln and not ln.startswith("#")]
                if not body or (len(body) == 1 and body[0].startswith("language ")):
                    continue  # comments, the header
                out.append(self.molecule(chunk, where))
        except (MolError, ValueError):
            return list(parse(text, where).molecules)
        return out


def population_dump(store: RunStore, generation: int, parser: _Parser | None = None) -> str:
    """The canonical text of the population assessed in ``generation``, with its meta."""
    parser = parser or _Parser()
    actors, games, ltm = store.members(generation)
    measured = _measured(store, generation)
    found = _assessed(store, generation, parser)
    order = [i for i in found if i in set(actors + games + ltm)]
    order += [i for i in actors + games + ltm if i not in found]
    return _module_text([_stamp(store, i, _source(store, i, found, parser),
                                measured.get(i, {}), i in ltm) for i in order])


def ltm_dump(store: RunStore, parser: _Parser | None = None) -> str:
    """The canonical text of the long-term memory after the last generation."""
    parser = parser or _Parser()
    last = store.last_generation()
    found = _assessed(store, 0 if last is None else last, parser)
    return _module_text([_stamp(store, i, _source(store, i, found, parser), {}, True, True)
                         for i in store.alive()[2]])


def best_dump(store: RunStore, parser: _Parser | None = None) -> str:
    """The best actor per game of the last generation, then those games, then what they read
    (empty before the first generation)."""
    parser = parser or _Parser()
    last = store.last_generation()
    if last is None:
        return _module_text([])
    actors, games, ltm = store.members(last)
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
    found = _assessed(store, last, parser)

    def stamped(i: str, extra: dict[str, Any] | None = None) -> n.Molecule:
        return _stamp(store, i, _source(store, i, found, parser),
                      {**measured.get(i, {}), **(extra or {})}, i in ltm, True)

    mols = [stamped(a, {"best_on": on}) for a, on in winners.items()]
    mols += [stamped(g) for g in games if g in best]
    rest = [stamped(i) for i in actors + games + ltm if i not in winners and i not in best]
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


def _assessed(store: RunStore, generation: int, parser: _Parser) -> dict[str, n.Molecule]:
    """Id -> molecule of the population module stored for ``generation``, in its order ({}
    when the loop kept no text)."""
    text = store.population_text(generation)
    if text is None:
        return {}
    out: dict[str, n.Molecule] = {}
    for mol in parser.module(text, f"<population of generation {generation}>"):
        got = n.meta_get(mol.meta, "id")
        out[got.value if isinstance(got, n.String) else mol.name] = mol
    return out


def _source(store: RunStore, id: str, found: dict[str, n.Molecule],
            parser: _Parser) -> n.Molecule:
    """``id`` as the population module held it, else as it was born."""
    return found.get(id) or parser.molecule(store.molecule(id)["text"], f"<molecule {id}>")


def _measured(store: RunStore, generation: int) -> dict[str, dict[str, Any]]:
    """Molecule id -> the meta entries of what ``generation`` measured on it."""
    names = {i: store.molecule(i)["name"] for ids in store.members(generation) for i in ids}

    def name(i: str) -> str:
        return names.get(i) or store.molecule(i)["name"]

    out: dict[str, dict[str, Any]] = {}
    for actor, game, mean, _, k, _ in store.cells(generation):
        entry = out.setdefault(actor, {})
        if math.isfinite(mean):
            entry.setdefault("fitness", {})[name(game)] = mean
        entry.setdefault("n", {})[name(game)] = k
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


def _stamp(store: RunStore, id: str, mol: n.Molecule, measured: dict[str, Any],
           ltm: bool, learned: bool = False) -> n.Molecule:
    """``mol`` with the store's lineage of ``id`` and ``measured`` as meta (``frozen`` in
    LTM); with ``learned``, its atoms' learned registers from its latest stored state as
    ``reg`` lines (``ltm.mol`` and ``best.mol``, rewritten whole every generation, so their
    bytes follow the store; values text cannot carry, NaN or inf, are left out)."""
    row = store.molecule(id)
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
    registers: dict[str, dict[str, Any]] = {}
    if learned:
        from molc.api import _finite
        state = store.state(id) or {}
        for atom, regs in sorted((state.get("registers") or {}).items()):
            kept = {k: v for k, v in regs.items() if _finite(v)}
            if kept and mol.atom(atom) is not None:
                registers[f"{mol.name}.{atom}"] = kept
    return with_learned(n.Module((mol,)), registers, {mol.name: meta}).molecules[0]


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
