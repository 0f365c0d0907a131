"""Long-term memory: when a molecule has reached fixation, it leaves the population for a store
where it is still active but immutable (Fernando & Vasas 2013, "Transfer of Stable Actor and
Game Molecules to Long Term Memory"; issue 10, item 6).

The **fixation criterion** is "stably best for K generations": a molecule is fixed when it has
been the best non-reflex molecule of its kind (actor or game, by the population's penalised
fitness) for ``K`` consecutive generations. A lineage share criterion would need the lineage of
every molecule each generation; being best K times in a row needs only the sequence of winners,
which the run store keeps, so the criterion is restartable: a fresh :class:`Fixation` fed the
same winners gives the same transfers (resume is exact). Reflexes are never candidates (the
caller passes the best *non-reflex* molecule) and :func:`to_ltm` refuses one.

An LTM molecule is the same tree tagged ``frozen``: the variation operators never touch it and
selection never removes it; it keeps its ``meta id``. Its learned state is frozen at transfer:
in text, as the ``reg`` lines :func:`ltm_text` writes (what :func:`load_ltm` reads back, so an
LTM exported from one run seeds another with ``--ltm FILE``).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from molc.dsl import nodes as n
from molc.dsl.diagnostics import MolError
from molc.dsl.dump import literal, with_learned
from molc.dsl.params import written_keys
from molc.dsl.printer import print_module

FROZEN = "frozen"


class Fixation:
    """The fixation criterion: which molecules have now been best of their kind for
    ``generations`` consecutive generations. State: per kind, the current best and its streak."""

    def __init__(self, generations: int = 5) -> None:
        if not isinstance(generations, int) or isinstance(generations, bool) or generations < 1:
            raise ValueError(f"fixation needs a whole number of generations >= 1, "
                             f"not {generations!r}")
        self.generations = generations
        self._streaks: dict[str, tuple[str, int]] = {}

    @property
    def streaks(self) -> dict[str, tuple[str, int]]:
        """Kind -> (id of the current best, generations in a row it has been best)."""
        return dict(self._streaks)

    def update(self, best: Mapping[str, str | None]) -> list[str]:
        """Feed one generation: ``best`` maps a kind (``"actor"``, ``"game"``) to the id of its
        best non-reflex molecule (None, or the kind left out: there was none, which breaks the
        streak). Returns the ids that have now been best ``generations`` times in a row, in
        the order of their kinds' names; their streaks restart from nothing (they move to LTM)."""
        fixed: list[str] = []
        for kind in sorted(set(best) | set(self._streaks)):
            winner = best.get(kind)
            if winner is None:
                self._streaks.pop(kind, None)
                continue
            held, streak = self._streaks.get(kind, (None, 0))
            streak = streak + 1 if held == winner else 1
            if streak >= self.generations:
                fixed.append(winner)
                self._streaks.pop(kind, None)
            else:
                self._streaks[kind] = (winner, streak)
        return fixed

    @classmethod
    def replay(cls, history: Iterable[Mapping[str, str | None]],
               generations: int = 5) -> tuple["Fixation", list[list[str]]]:
        """A criterion fed ``history`` (the winners of generations 0, 1, ...) and the transfers
        it returned for each: how a resumed run rebuilds its state from the store."""
        fixation = cls(generations)
        return fixation, [fixation.update(best) for best in history]


KINDS = ("actor", "game")


def id_of(mol: n.Molecule) -> str:
    """A molecule's ``meta id`` (its name when it has none, as for an innate molecule)."""
    value = n.meta_get(mol.meta, "id")
    return value.value if isinstance(value, n.String) and value.value else mol.name


def winners(molecules: Sequence[n.Molecule],
            fitness: Mapping[str, float]) -> dict[str, str | None]:
    """What :meth:`Fixation.update` takes: kind -> id of the best molecule of that kind by
    ``fitness`` (molecule name -> penalised fitness) among the candidates for fixation, the
    molecules neither ``reflex`` nor ``frozen`` with a finite fitness (NaN or missing:
    unassessed); None when there is none. A tie goes to the smallest id, so the winner does
    not depend on the order of the population."""
    best: dict[str, str | None] = {kind: None for kind in KINDS}
    top: dict[str, tuple[float, str]] = {}
    for mol in molecules:
        f = fitness.get(mol.name, math.nan)
        if mol.reflex or FROZEN in mol.tags or not math.isfinite(f):
            continue
        key = (-f, id_of(mol))
        if mol.kind not in top or key < top[mol.kind]:
            top[mol.kind] = key
            best[mol.kind] = key[1]
    return best


def to_ltm(mol: n.Molecule) -> n.Molecule:
    """``mol`` as a long-term memory molecule: tagged ``frozen`` (once), everything else kept,
    ``meta id`` included. ValueError for a reflex (reflexes stay in the population)."""
    if mol.reflex:
        raise ValueError(f"`{mol.name}` is a reflex: reflexes are never moved to long-term memory")
    return _frozen(mol)


def _frozen(mol: n.Molecule) -> n.Molecule:
    return mol if FROZEN in mol.tags else n.replace(mol, tags=mol.tags + (FROZEN,), span=mol.span)


def _carried(registers: Mapping[str, Any]) -> dict[str, Any]:
    """The registers text can carry (a NaN or an infinity cannot: it is left out)."""
    out = {}
    for name, value in registers.items():
        try:
            literal(value)
        except ValueError:
            continue
        out[name] = value
    return out


def ltm_text(molecules: Sequence[n.Molecule],
             states: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None) -> str:
    """The canonical ``.mol`` text of a long-term memory: the molecules (tagged ``frozen``) in
    the order given and, when ``states`` maps a molecule name to ``{atom name: registers}``
    (what the atoms' ``learned_registers()`` returned), those values as ``reg`` lines, so the
    text carries what they learned. Values text cannot carry (NaN, inf) are left out. Raises
    ValueError for a state naming an atom or molecule that is not there."""
    module = n.Module(tuple(_frozen(m) for m in molecules))
    if states:
        registers = {f"{mol}.{atom}": kept
                     for mol, atoms in states.items() for atom, values in atoms.items()
                     if (kept := _carried(values))}
        module = with_learned(module, registers)
    return print_module(module)


def load_ltm(path: str | Path, registry, body,
             text: bytes | str | None = None) -> list[n.Molecule]:
    """The molecules of the LTM file ``path`` (``text``: its content, already read, e.g. kept
    by a sweep; ``path`` then only names it in diagnostics), checked with the language's own loader against
    ``registry`` and ``body`` (a body name or spec; None for either: the standard registry, the
    NAO) and returned tagged ``frozen``. Raises :class:`MolError` (its diagnostics say where and
    why) for a file that does not parse or check; ``OSError`` when it cannot be read.

    One error is not the file's: a read of a key that no atom of the file writes and that is no
    body key (E0108 on an input). A game fixed in one run observes that run's actors, which need
    not have been fixed with it; the read is the population's to satisfy (the atom stays
    inactive until something writes the key), so it is let through. A fitness line reading
    such a key is still an error."""
    from molc.api import load
    from molc.dsl.parser import read_source
    if isinstance(body, str) or body is None:
        from molc.interpreter.bodies import get_body_spec
        body = get_body_spec(body or "nao")
    if registry is None:
        from molc.stdlib_atoms import standard_registry
        registry = standard_registry()
    filename = str(path)
    loaded = load(read_source(filename) if text is None else text, filename, registry, body)
    if loaded.module is not None:
        outside = _outside_reads(loaded.module, registry, body)
        errors = tuple(d for d in loaded.errors
                       if not (d.code == "E0108" and (d.line, d.col) in outside))
        if errors:
            raise MolError(errors, loaded.text)
    module = loaded.raise_for_errors() if loaded.module is None else loaded.module
    return [_frozen(m) for m in module.molecules]


def _outside_reads(module: n.Module, registry, body) -> set[tuple[int, int]]:
    """Where the module's inputs read a key that none of its atoms writes and no body owns."""
    written = {body.resolve(k) for m in module.molecules for a in m.atoms
               for k in written_keys(a, registry)}
    return {(s.span.line, s.span.col) for m in module.molecules for a in m.atoms
            for i in a.inputs for s in i.sources
            if s.span is not None and body.resolve(s.key) not in written and not body.owns(s.key)}


def fit_ltm(ltm: Sequence[n.Molecule], others: Sequence[n.Molecule], registry,
            body) -> tuple[list[n.Molecule], list[str]]:
    """The LTM molecules ``ltm`` (loaded from an earlier run) made to run beside ``others`` (the
    new run's innate molecules): what :func:`load_ltm` let through, reads of keys that only the
    earlier run's population wrote, cannot be satisfied here, so those sources are dropped; an
    atom left with an input that reads nothing is dropped (its outputs are then unwritten too,
    to a fixed point); a molecule whose fitness key is no longer written, or with no atom left,
    is left out. Returns the molecules kept (unchanged where nothing dangled) and one line per
    change, for the user. ``body``: the body spec."""
    def writes(atom: n.Atom) -> set[str]:
        return {body.resolve(k) for k in written_keys(atom, registry)}

    outside = {k for m in others for a in m.atoms for k in writes(a)}
    kept = list(ltm)
    notes: list[str] = []
    changed = True
    while changed:
        changed = False
        written = outside | {k for m in kept for a in m.atoms for k in writes(a)}

        def readable(key: str) -> bool:
            return body.resolve(key) in written or body.owns(key)

        fitted = []
        for mol in kept:
            atoms = []
            for atom in mol.atoms:
                inputs = []
                for i in atom.inputs:
                    live = tuple(s for s in i.sources if readable(s.key))
                    if len(live) < len(i.sources):
                        gone = ", ".join(s.key for s in i.sources if not readable(s.key))
                        notes.append(f"LTM molecule `{mol.name}`: input `{i.name}` of atom "
                                     f"`{atom.name}` no longer reads {gone} (nothing in this run "
                                     "writes it)")
                    inputs.append(n.replace(i, sources=live))
                if all(i.sources for i in inputs):
                    atoms.append(atom if inputs == list(atom.inputs)
                                 else n.replace(atom, inputs=tuple(inputs)))
                else:
                    notes.append(f"LTM molecule `{mol.name}`: atom `{atom.name}` left out (an "
                                 "input of it reads nothing in this run)")
            if len(atoms) < len(mol.atoms) or any(a is not b for a, b in zip(atoms, mol.atoms)):
                changed = True
            fitness_lost = mol.fitness is not None and not readable(mol.fitness.key)
            if not atoms or fitness_lost:
                notes.append(f"LTM molecule `{mol.name}` left out: nothing of it can run in "
                             "this run" if not atoms else
                             f"LTM molecule `{mol.name}` left out: its fitness key "
                             f"{mol.fitness.key} is no longer written")
                changed = True
                continue
            fitted.append(mol if atoms == list(mol.atoms) else n.replace(mol, atoms=tuple(atoms)))
        kept = fitted
    return kept, notes
