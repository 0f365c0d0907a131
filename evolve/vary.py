"""Selection, replication and mutation of the actor and game populations, with bloat control
(paper, "Replication and Mutation of Actor Atoms" and "... of Game Atoms"; issue 10, items 4
and 5; EVOLVE.md, ``evolve/vary.py``).

A population is the non-frozen molecules of one kind (``actor`` or ``game``) of the run's one
module; frozen (LTM) molecules are never selected, removed or varied, but stay readable.

The scheme, per population, steady state (generation g's survivors and g+1's offspring share
the working memory):

1. **Removal.** The worst ``ceil(replace * N)`` molecules (N: the population's size; more when
   the population is larger than N) that are neither ``reflex`` nor ``frozen`` are removed:
   ranked by penalised fitness, NaN (unassessed) last, ties broken by name so that a seed decides
   everything. Removing a molecule drops the sources that read its keys from the others
   (:func:`~molc.dsl.mutate.remove_molecule`); a molecule that is the only source of a read
   elsewhere, or writes an innate source of a reflex, cannot go (it is skipped, counted
   ``removal_blocked``, and the next worst goes).
   Reflexes are never removed, so a reflex is never erased.
2. **Parents.** Tournament selection with replacement among the population's survivors (all
   non-frozen molecules of the kind, reflexes included): ``tournament`` entrants drawn
   uniformly, the best penalised fitness wins (NaN loses; ties: the first drawn).
3. **Offspring**, until the population is back at its size. Each is a copy of its parent
   (:func:`~molc.dsl.mutate.replicate`: fresh molecule name and keys, readers elsewhere wired
   to the copy's keys, no ``reflex`` tag) then one variation of the copy, drawn with the rates
   ``a_rate : m_rate : delete_rate`` (normalised): an A-type operator targeted at the copy
   (uniform among the A-type operators of :data:`~molc.dsl.mutate.OPERATORS`: atom copy with
   generic mutation, specific mutation, GP, crossover), the M-type divergence of the copy
   (replicate + diverge is exactly duplication, so its ``op`` is ``duplicate``), or a deletion
   in the copy (an atom or a competing source of one of its atoms; never the copy itself). Its
   lineage is stamped as one step from the parent (``parents`` = the parent's id). The readers
   wired to an offspring's keys (or losing a removed molecule's) change in place and keep
   their id: the same individual, observing one molecule more (or fewer).
4. **Refusal.** An offspring that fails ``check`` (errors only) or breaks a bloat bound is
   discarded and redrawn (new parent, new variation), counted by reason; after
   :data:`MAX_ATTEMPTS` draws the slot is given up (``gave_up``) and the population stays one
   short until the next generation.

``selection="random"`` is the control: removal and parents uniform at random (fitness unused).
``evolve_games=False`` is the control without game evolution (issue 12, experiment 3): the game
population is left as it is (no removal, no offspring, no filling at generation 0), so the
innate games stay the only games; they are still assessed and still credit the actors.

**Bloat control** (issue 10, item 5): the bounds are checked on every offspring molecule:
at most ``max_atoms`` atoms, at most ``max_sources`` competing sources on any of its inputs,
at most ``max_molecule_bytes`` printed (:func:`own_bytes`); deletion (``delete_rate``)
balances the growth of the A-type operators (each adds one atom). Both the sources and the
bytes count what the molecule's own lineage built, not what it observes of others: *competing
sources* are an input's sources that no other molecule writes (its own bypass routes, body
keys), and the printed size leaves out the sources written by other molecules. That is where
bloat grows (copies of copies of one atom). The sources a reader gets from other molecules'
copies (a game observing every copy of its actor, as the paper requires: on the planar arm a
game input of 8 actors can read 70 keys) are bounded by the population instead: at most the
keys the other molecules write, each at most ``max_atoms`` atoms; removal drops them again.
Innate molecules beyond a bound are kept as they are (their offspring are refused).

**Inheritance** (:attr:`Offspring.inherited`): the copy's atoms that the variation left as they
were (same atom name, same transfer text, same input and output names) map to their parent's
atom, so the loop can give them the parent's learned state; new atoms (an A-type copy) and
changed ones (the diverged atom, a crossed copy) start fresh. :attr:`Offspring.keys` maps the
parent's keys to the copy's (learned strengths are keyed by source key).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from ..dsl import nodes as n
from ..dsl.checker import check
from ..dsl.mutate import (OPERATORS, Env, NotApplicable, TooLarge, diverge, mutate,
                          remove_molecule, replicate, stamp_offspring)
from ..dsl.mutate.keys import molecule_keys
from ..dsl.mutate.lineage import canonical
from ..dsl.printer import print_molecule, transfer_text
from ..dsl.memo import Memo
from ..dsl.printer import source as source_text

__all__ = ["VaryParams", "Offspring", "Varied", "vary", "fill", "own_bytes", "population",
           "MAX_ATTEMPTS", "KINDS"]

#: draws per offspring slot before the slot is given up
MAX_ATTEMPTS = 25

KINDS = ("actor", "game")
SELECTIONS = ("tournament", "random")
FAMILIES = ("A-type", "M-type", "deletion")

#: why an offspring was discarded (``counts["redraw_<reason>"]``)
REASONS = ("check", "max_atoms", "max_sources", "max_bytes", "too_large", "not_applicable")


@dataclass(frozen=True)
class VaryParams:
    actors: int
    games: int                 # population sizes (reflexes count)
    replace: float = 0.25      # share of each population replaced per generation
    tournament: int = 3
    a_rate: float = 0.8
    m_rate: float = 0.2
    delete_rate: float = 0.15
    max_atoms: int = 16
    max_sources: int = 4
    max_molecule_bytes: int = 8192   # bloat bounds
    selection: str = "tournament"    # or "random": the control (uniform survivors/parents)
    evolve_games: bool = True        # False: the game population is never varied (a control)

    def __post_init__(self) -> None:
        if self.actors < 0 or self.games < 0:
            raise ValueError("population sizes must be >= 0")
        if not 0.0 <= self.replace <= 1.0:
            raise ValueError(f"replace must be in [0, 1], not {self.replace}")
        if self.tournament < 1:
            raise ValueError(f"tournament must be >= 1, not {self.tournament}")
        rates = (self.a_rate, self.m_rate, self.delete_rate)
        if any(not math.isfinite(r) or r < 0 for r in rates) or sum(rates) <= 0:
            raise ValueError(f"rates must be >= 0 with a positive sum, not {rates}")
        if min(self.max_atoms, self.max_sources, self.max_molecule_bytes) < 1:
            raise ValueError("bloat bounds must be >= 1")
        if self.selection not in SELECTIONS:
            raise ValueError(f"selection must be one of {', '.join(SELECTIONS)}, "
                             f"not {self.selection!r}")

    def size(self, kind: str) -> int:
        return self.actors if kind == "actor" else self.games

    def kinds(self) -> tuple[str, ...]:
        """The populations that are varied."""
        return KINDS if self.evolve_games else ("actor",)


@dataclass(frozen=True)
class Offspring:
    name: str
    parent: str
    op: str
    change: str
    inherited: dict[str, str]  # child atom -> parent atom
    #: parent key -> the copy's key, for every output the copy kept (to map learned strengths,
    #: which are keyed by source key; optional, so ``Offspring(name, parent, op, change,
    #: inherited)`` still builds one)
    keys: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Varied:
    module: n.Module
    born: tuple[Offspring, ...]
    removed: tuple[str, ...]
    counts: dict[str, int]


def _counts() -> dict[str, int]:
    keys = ["offspring", "removed", "removal_blocked", "redraws", "refused_size", "gave_up"]
    keys += [f"redraw_{r}" for r in REASONS] + [f"family_{f}" for f in FAMILIES]
    return dict.fromkeys(keys, 0)


def population(module: n.Module, kind: str) -> list[n.Molecule]:
    """The molecules of ``kind`` that selection acts on (frozen LTM molecules are not in it)."""
    return [m for m in module.molecules if m.kind == kind and "frozen" not in m.tags]


def _fitness(fitness: Mapping[str, float], name: str) -> float:
    f = fitness.get(name, math.nan)
    return math.nan if f is None else float(f)


def _worst_first(mols: Sequence[n.Molecule], fitness: Mapping[str, float]) -> list[n.Molecule]:
    def key(m: n.Molecule) -> tuple:
        f = _fitness(fitness, m.name)
        return (0, 0.0, m.name) if math.isnan(f) else (1, f, m.name)
    return sorted(mols, key=key)


def _remove(module: n.Module, kind: str, fitness: Mapping[str, float], rng: np.random.Generator,
            env: Env, params: VaryParams, counts: dict[str, int]) -> tuple[n.Module, list[str]]:
    pop = population(module, kind)
    size = params.size(kind)
    k = max(math.ceil(params.replace * size), len(pop) - size)
    candidates = sorted((m for m in pop if not m.reflex), key=lambda m: m.name)
    if params.selection == "random":
        order = [candidates[i] for i in rng.permutation(len(candidates))]
    else:
        order = _worst_first(candidates, fitness)
    removed: list[str] = []
    for mol in order:
        if len(removed) >= k:
            break
        try:
            module = remove_molecule(module, mol.name, env)
        except NotApplicable:
            counts["removal_blocked"] += 1
            continue
        removed.append(mol.name)
    counts["removed"] += len(removed)
    return module, removed


def _tournament(pool: Sequence[str], fitness: Mapping[str, float], rng: np.random.Generator,
                params: VaryParams) -> str:
    if params.selection == "random" or params.tournament == 1:
        return pool[int(rng.integers(len(pool)))]
    entrants = [pool[int(i)] for i in rng.integers(len(pool), size=params.tournament)]
    best, best_f = entrants[0], _fitness(fitness, entrants[0])
    for name in entrants[1:]:
        f = _fitness(fitness, name)
        if not math.isnan(f) and (math.isnan(best_f) or f > best_f):
            best, best_f = name, f
    return best


def _other_written(module: n.Module, name: str, env: Env) -> set[str]:
    return set().union(*(molecule_keys(m, env)[1] for m in module.molecules if m.name != name))


def _bloat(module: n.Module, mol: n.Molecule, env: Env, params: VaryParams) -> str | None:
    """The bound ``mol`` breaks (a reason of :data:`REASONS`), or None."""
    if len(mol.atoms) > params.max_atoms:
        return "max_atoms"
    others = _other_written(module, mol.name, env)
    for a in mol.atoms:
        for i in a.inputs:
            if sum(1 for s in i.sources if env.body.resolve(s.key) not in others) > params.max_sources:
                return "max_sources"
    if own_bytes(mol, others, env) > params.max_molecule_bytes:
        return "max_bytes"
    return None


def own_bytes(mol: n.Molecule, others: set[str], env: Env) -> int:
    """The printed size of ``mol`` less the text of the sources it reads from other molecules
    (``others``: the keys they write), i.e. what its own lineage built."""
    external = sum(len(source_text(s).encode("utf-8")) + len(" | ") for a in mol.atoms
                   for i in a.inputs for s in i.sources if env.body.resolve(s.key) in others)
    return len(print_molecule(mol).encode("utf-8")) - external


def _signature(atom: n.Atom) -> tuple:
    return (transfer_text(atom.transfer), tuple(i.name for i in atom.inputs),
            tuple(o.name for o in atom.outputs))


def _inherited(child: n.Molecule, parent: n.Molecule) -> tuple[dict[str, str], dict[str, str]]:
    """The atoms copied unchanged (child atom -> parent atom) and the keys renamed (parent key
    -> child key) of the atoms the copy kept."""
    atoms, keys = {}, {}
    for a in child.atoms:
        p = parent.atom(a.name)
        if p is None:
            continue
        if _signature(p) == _signature(a):
            atoms[a.name] = p.name
        for o in a.outputs:
            was = p.output(o.name)
            if was is not None:
                keys[was.key] = o.key
    return atoms, keys


def _vary_copy(module: n.Module, child: str, family: str, rng: np.random.Generator,
               env: Env) -> tuple[n.Module, str, str]:
    """One variation of the copy ``child``: (module, op, change). NotApplicable when none."""
    if family == "A-type":  # uniform among the A-type operators that have a site in the copy
        ops = sorted(name for name, op in OPERATORS.items() if op.family == "A-type")
        for i in rng.permutation(len(ops)):
            try:
                m = mutate(module, rng, ops[int(i)], env, molecule=child)
            except TooLarge:
                raise
            except NotApplicable:
                continue
            return m.module, m.op, m.description
        raise NotApplicable(f"no A-type operator applies to {child}")
    if family == "M-type":
        out, what = diverge(module, child, env, rng)
        return out, "duplicate", f"diverged: {what}"
    atoms = [a.name for a in module.molecule(child).atoms]
    for i in rng.permutation(len(atoms)):  # an atom or a source in the copy, never the copy
        try:
            m = mutate(module, rng, "delete", env, molecule=child, atom=atoms[int(i)])
        except TooLarge:
            raise
        except NotApplicable:
            continue
        return m.module, "delete", m.description
    raise NotApplicable(f"nothing to delete in {child}")


def _offspring(module: n.Module, parent: str, rng: np.random.Generator, env: Env,
               params: VaryParams, counts: dict[str, int]) -> tuple[n.Module, Offspring] | None:
    """One attempt at an offspring of ``parent``: the new module and the offspring, or None
    (discarded; the reason counted)."""
    rates = np.array([params.a_rate, params.m_rate, params.delete_rate], dtype=float)
    family = FAMILIES[int(rng.choice(3, p=rates / rates.sum()))]
    reason = None
    try:
        copied, child = replicate(module, parent, env)
        out, op, what = _vary_copy(copied, child, family, rng, env)
    except TooLarge:
        reason = "too_large"
    except NotApplicable:
        reason = "not_applicable"
    if reason is None:
        parent_mol = module.molecule(parent)
        change = f"replicated {parent} as {child}; {what}"
        mol = stamp_offspring(out.molecule(child), parent_mol, op, change)
        out = n.replace(out, molecules=tuple(mol if m.name == child else m
                                             for m in out.molecules))
        reason = _bloat(out, mol, env, params)
        if reason is None and any(d.is_error for d in check(out, env.registry, env.body,
                                                            memo=env.memo)):
            reason = "check"
    if reason is not None:
        counts["redraws"] += 1
        counts[f"redraw_{reason}"] += 1
        if reason in ("max_atoms", "max_sources", "max_bytes", "too_large"):
            counts["refused_size"] += 1
        return None
    counts["offspring"] += 1
    counts[f"family_{family}"] += 1
    return out, Offspring(child, parent, op, change, *_inherited(mol, parent_mol))


def _batch(module: n.Module, env: Env) -> tuple[n.Module, Env]:
    """``env`` with a shape memo for one generation's variation: each offspring is checked in
    a module that shares all but a molecule or two with the last, so the shapes of the atoms
    not changed are not inferred again (the same results, a fraction of the work). The module
    comes canonical (the first offspring's mutant would make it so): a parsed molecule that a
    copy's wiring changes would otherwise be walked whole again at every offspring."""
    if env.memo is None:
        env = dataclasses.replace(env, memo=Memo(env.registry, env.body))
    return canonical(module, module, env.memo), env


def _breed(module: n.Module, kind: str, parents: Sequence[str] | None,
           fitness: Mapping[str, float], rng: np.random.Generator, env: Env,
           params: VaryParams, counts: dict[str, int]) -> tuple[n.Module, list[Offspring]]:
    """Offspring until the population of ``kind`` is back at its size. ``parents`` None: by
    tournament among the survivors; a sequence: those, round-robin (``fill``)."""
    pool = [m.name for m in population(module, kind)]
    born: list[Offspring] = []
    missing = params.size(kind) - len(pool)
    for slot in range(max(0, missing)):
        made = None
        for attempt in range(MAX_ATTEMPTS):
            if not pool:
                break
            if parents is None:
                parent = _tournament(pool, fitness, rng, params)
            else:
                parent = parents[(slot + attempt) % len(parents)]
            made = _offspring(module, parent, rng, env, params, counts)
            if made is not None:
                module, child = made
                born.append(child)
                break
        if made is None:
            counts["gave_up"] += 1
    return module, born


def vary(module: n.Module, actor_fitness: Mapping[str, float], game_fitness: Mapping[str, float],
         rng: np.random.Generator, env: Env, params: VaryParams) -> Varied:
    """One generation's variation (the module docstring's scheme): removal of the worst in each
    population, then offspring of tournament winners until each is back at its size. Fitness:
    molecule name -> penalised fitness, higher is better (NaN or absent: unassessed, ranks
    last). Deterministic for a generator state."""
    counts = _counts()
    module, env = _batch(module, env)
    fitness = {"actor": actor_fitness, "game": game_fitness}
    removed: list[str] = []
    for kind in params.kinds():
        module, gone = _remove(module, kind, fitness[kind], rng, env, params, counts)
        removed += gone
    born: list[Offspring] = []
    for kind in params.kinds():
        module, made = _breed(module, kind, None, fitness[kind], rng, env, params, counts)
        born += made
    return Varied(module, tuple(born), tuple(removed), counts)


def fill(module: n.Module, rng: np.random.Generator, env: Env, params: VaryParams) -> Varied:
    """Generation 0: each population below its size is filled up with offspring (replicated and
    varied as in :func:`vary`) of its innate molecules, round-robin in module order. Nothing is
    removed; a population at or above its size is left as it is."""
    counts = _counts()
    module, env = _batch(module, env)
    born: list[Offspring] = []
    for kind in params.kinds():
        innate = [m.name for m in population(module, kind)]
        module, made = _breed(module, kind, innate, {}, rng, env, params, counts)
        born += made
    return Varied(module, tuple(born), (), counts)
