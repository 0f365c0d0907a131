"""Compile a checked :class:`~molc.dsl.nodes.Module` into a runtime graph.

The :class:`Program` is the run-independent description: every atom bound to its registry type
and parameters (``param_value`` of the language, then ``with_defaults``), its initial registers,
its compiled condition (and ``expr``), every key resolved to a working-memory slot (aliases
through the body spec, so the tick loop never hashes a string), the games, the initiators and
the static key graph. It is immutable and pickles (as the module it is rebuilt from, cheaply:
compiled expressions are closures). What a run changes lives apart, in a :class:`LiveProgram`
(:meth:`Program.bind`): the working memory, the atom instances with their learned state, the
strengths of competing sources. Each instance gets a private generator on the seed tree's
stream ``("atom", molecule, atom)`` (:mod:`.seeds`): keyed by names, not by position, so adding
or deleting an atom leaves every other atom's random numbers unchanged.

Initiators (paper, "Action Selection Method": atoms that "receive inputs only from sensors"):
actor atoms whose every input source is a body key (sensor or motor key); an atom with no
inputs at all also counts (vacuously).

Observers (the static key graph): the games that can observe an actor molecule M are those
with an atom reading a slot that M's atoms write, or that an actor atom triggered by such a
write writes (transitively: a write triggers its readers), or that an observing game writes,
or a body key (the body is written every trial and M drives or reads it). Games outside that
set see nothing a trial of M writes: the runtime skips them in M's trials and rewards M's
routes only by the games that observe M.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Any, Callable, Mapping

import numpy as np

from ..dsl import nodes as n
from ..dsl.bodyspec import BodySpec
from ..dsl.expressions import compile_expr
from ..dsl.params import param_value
from ..stdlib_atoms.contract import AtomContext, AtomType
from ..stdlib_atoms.registry import AtomRegistry
from . import seeds
from .memory import WorkingMemory


class CompileError(Exception):
    """A module the checker should have rejected (unknown type, bad parameter)."""


@dataclass(frozen=True)
class CompiledInput:
    name: str
    slots: tuple[int, ...]     # one per competing source, in source order
    keys: tuple[str, ...]
    strengths: tuple[float, ...]  # initial strengths: positive, sum 1 (normalised here)
    node: n.Input | None = None

    @property
    def competing(self) -> bool:
        return len(self.slots) > 1


@dataclass(frozen=True)
class CompiledAtom:
    index: int                 # position in Program.atoms
    id: str                    # "molecule.atom"
    molecule: str
    kind: str                  # "actor" or "game"
    name: str
    type_name: str
    node: n.Atom
    cls: type[AtomType]
    params: Mapping[str, Any]
    inputs: tuple[CompiledInput, ...]
    out_slots: Mapping[str, int]  # port name or implicit key -> slot
    condition: Callable[[Any], Any] | None
    registers: Mapping[str, Any]
    context: AtomContext
    evaluate: Callable[[Any], Any] | None = None  # an ``expr`` atom's compiled expression
    writer: int = 0            # memory writer id
    initiator: bool = False
    ends_trial: bool = False

    @property
    def where(self) -> str:
        s = self.node.span
        return f"{s.line}:{s.col}" if s else "?:?"

    def build(self, seed: int | np.random.SeedSequence) -> AtomType:
        """A fresh instance on the stream ``("atom", molecule, atom)`` of ``seed``'s tree."""
        rng = seeds.generator(seeds.stream(seed, "atom", self.molecule, self.name))
        params, registers = _copied(self.params), _copied(self.registers)
        try:
            if self.evaluate is not None:
                return self.cls(params, rng, self.context, registers, evaluate=self.evaluate)
            return self.cls(params, rng, self.context, registers)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # noqa: BLE001 - a bad binding is the molecule's problem
            raise CompileError(f"{self.id}: cannot build `{self.cls.name}`: {exc}") from exc


_ATOMIC = (int, float, str, bool, type(None))


def _copied(values: Mapping[str, Any]) -> dict[str, Any]:
    """``copy.deepcopy(dict(values))``, without deepcopy's walk when every value is immutable
    (numbers, strings, tuples of them: deepcopy returns those as they are), as a typed atom's
    parameters nearly always are."""
    for v in values.values():
        if type(v) not in _ATOMIC and not (type(v) is tuple and
                                           all(type(x) in _ATOMIC for x in v)):
            return copy.deepcopy(dict(values))
    return dict(values)


@dataclass(frozen=True)
class CompiledGame:
    name: str
    atoms: tuple[int, ...]     # indexes into Program.atoms
    goal: str                  # "max" or "min"
    fitness_slot: int
    fitness_key: str
    #: keys the game reads that none of its own atoms write (what it observes of the actors)
    observed: tuple[int, ...] = ()


@dataclass(frozen=True)
class Program:
    """The immutable program graph (module doc); :meth:`bind` gives one run's state."""
    module: n.Module
    spec: BodySpec
    registry: AtomRegistry
    atoms: tuple[CompiledAtom, ...]
    actors: tuple[int, ...]    # actor atom indexes, module order
    games: tuple[CompiledGame, ...]
    initiators: tuple[int, ...]
    readers: Mapping[int, tuple[int, ...]]   # slot -> actor atoms reading it
    sensor_slots: tuple[tuple[str, int], ...]
    motor_slots: Mapping[int, str]     # slot -> canonical motor key
    body_slots: frozenset[int]
    seed: int                  # the default seed of a run (the Runner's ``seed`` overrides it)
    slot_keys: tuple[str, ...]  # the key of every slot, in slot order
    writer_names: tuple[str, ...]  # memory's writer names, in id order
    #: actor molecule (None: a trial without one) -> indexes into ``games`` of its observers
    observers: Mapping[str | None, tuple[int, ...]] = field(default_factory=dict)
    #: actor molecule -> the slots that may be written in its trials (no other is: a source
    #: outside this set is never a candidate of a competing input in them)
    visible: Mapping[str | None, frozenset[int]] = field(default_factory=dict)
    #: the trial loops' generated code (:func:`~.tickcode.trial_pieces`), by what a trial
    #: specialises it to: a function of this graph alone, so every run of it (every unit of a
    #: generation) writes each once
    trial_sources: dict[tuple[Any, ...], tuple[Any, ...]] = field(default_factory=dict,
                                                                  compare=False, repr=False)
    #: what every run of this graph derives from it alone (the Runner's lookups), by name:
    #: worked out by the first run, not again by each unit of a generation
    derived: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def atom(self, atom_id: str) -> CompiledAtom:
        return next(a for a in self.atoms if a.id == atom_id)

    def new_memory(self) -> WorkingMemory:
        """An empty working memory with this program's slots and writer ids."""
        return WorkingMemory.laid_out(self.spec, self.slot_keys, self.writer_names)

    def bind(self, seed: int | np.random.SeedSequence | None = None) -> "LiveProgram":
        """One run's state on this graph: fresh memory and atom instances seeded by ``seed``'s
        tree (an int, or its root; default :attr:`seed`), the initial strengths."""
        return LiveProgram(self, self.seed if seed is None else seed)

    def __reduce__(self) -> tuple[Any, ...]:
        return (compile_module, (self.module, self.registry, self.spec, self.seed))


class LiveInput:
    """A :class:`CompiledInput` with this run's ``strengths`` (an array path evolution moves)."""

    def __init__(self, desc: CompiledInput) -> None:
        self.__dict__.update(desc.__dict__)
        self.desc = desc
        self.strengths = np.array(desc.strengths, dtype=float)

    @property
    def competing(self) -> bool:
        return len(self.slots) > 1


class LiveAtom:
    """A :class:`CompiledAtom` (its attributes, copied) with this run's ``instance`` and
    :class:`LiveInput` s: what the tick loop and the Runner's books act on."""

    def __init__(self, desc: CompiledAtom, seed: int | np.random.SeedSequence) -> None:
        self.__dict__.update(desc.__dict__)
        self.desc = desc
        self.inputs = [LiveInput(ci) for ci in desc.inputs]
        self._seed = seed

    @cached_property
    def instance(self) -> AtomType:
        """This run's instance (learned state included), built when first wanted: a run of
        one unit of a population uses a few of its molecules' atoms (building every atom cost
        a unit ~6 ms), and the instance is the same whenever it is built (its generator is
        keyed by the atom's name, its constructor gives the state ``reset`` gives)."""
        return self.desc.build(self._seed)

    @property
    def built(self) -> bool:
        """Whether :attr:`instance` was built (an atom not yet built has never stepped)."""
        return "instance" in self.__dict__

    @property
    def where(self) -> str:
        return self.desc.where


class LiveProgram:
    """One run's state on a :class:`Program`: its attributes, with live :attr:`atoms` and a
    working :attr:`memory` of its own. The program itself is never changed by a run."""

    def __init__(self, program: Program, seed: int | np.random.SeedSequence) -> None:
        self.__dict__.update(program.__dict__)
        self.program = program
        self.memory = program.new_memory()
        self.atoms = [LiveAtom(a, seed) for a in program.atoms]

    def atom(self, atom_id: str) -> LiveAtom:
        return next(a for a in self.atoms if a.id == atom_id)

    def with_games(self, games: tuple[CompiledGame, ...]) -> "LiveProgram":
        """The same run's state seen with only ``games`` (a trial's observing games)."""
        view = copy.copy(self)
        view.games = games
        return view


def _params(cls: type[AtomType], transfer: n.Transfer, where: str) -> dict[str, Any]:
    values: dict[str, Any] = {}
    if isinstance(transfer, n.TypedTransfer):
        for p in transfer.params:
            spec = cls.param(p.name)
            if spec is None:
                raise CompileError(f"{where}: `{cls.name}` has no parameter `{p.name}`")
            v, problem = param_value(spec, p.value)
            if problem is not None:
                raise CompileError(f"{where}: parameter `{p.name}` {problem}")
            values[p.name] = v
    full = cls.with_defaults(values)
    missing = [p.name for p in cls.params if p.required and p.name not in full]
    if missing:
        raise CompileError(f"{where}: missing parameter(s) {', '.join(missing)}")
    return full


def compile_module(module: n.Module, registry: AtomRegistry, spec: BodySpec, seed: int = 0,
                   memory: WorkingMemory | None = None) -> Program:
    """The program graph of ``module`` (assumed checked) on a body with ``spec``; ``seed`` is
    its runs' default seed. Every atom is built once here, so a bad binding is a
    :class:`CompileError` now, not in a run. ``memory`` (optional) lays out the slots."""
    mem = memory or WorkingMemory(spec)
    all_atoms = [(m, a) for m in module.molecules for a in m.atoms]
    joint_limits = {}
    for j in spec.joints:
        ks = spec.motors.get(spec.motor_key(j))
        if ks is not None and ks.low is not None and ks.high is not None:
            joint_limits[j] = (float(ks.low), float(ks.high))
    body_keys = set(spec.sensors) | set(spec.motors)
    atoms: list[CompiledAtom] = []
    for index, (mol, atom) in enumerate(all_atoms):
        where = f"{mol.name}.{atom.name}"
        cls = registry.get(atom.transfer.type_name)
        if cls is None:
            raise CompileError(f"{where}: unknown atom type `{atom.transfer.type_name}`")
        params = _params(cls, atom.transfer, where)
        registers = {r.name: n.from_literal(r.value) for r in atom.registers}
        ctx = AtomContext(joints=tuple(spec.joints), joint_limits=joint_limits,
                          tick_seconds=spec.tick_seconds,
                          input_names=tuple(i.name for i in atom.inputs),
                          output_names=tuple(o.name for o in atom.outputs))
        evaluate = compile_expr(atom.transfer.expr) \
            if isinstance(atom.transfer, n.ExprTransfer) else None
        inputs = []
        for i in atom.inputs:
            keys = tuple(spec.resolve(s.key) for s in i.sources)
            raw = np.array([1.0 if s.strength is None else float(s.strength) for s in i.sources])
            raw = np.where(np.isfinite(raw) & (raw > 0), raw, 1e-6)
            inputs.append(CompiledInput(i.name, tuple(mem.slot(k) for k in keys), keys,
                                        tuple(float(x) for x in raw / raw.sum()), i))
        out_slots = {o.name: mem.slot(o.key) for o in atom.outputs}
        for key in cls.implicit_writes(params):
            out_slots[key] = mem.slot(key)
        cond = compile_expr(atom.condition) if atom.condition is not None else None
        ca = CompiledAtom(index, where, mol.name, mol.kind, atom.name, cls.name, atom, cls,
                          MappingProxyType(params), tuple(inputs), MappingProxyType(out_slots),
                          cond, MappingProxyType(registers), ctx, evaluate,
                          writer=mem.writer_id(where), ends_trial=bool(cls.ends_trial),
                          initiator=mol.kind == "actor" and all(
                              k in body_keys for ci in inputs for k in ci.keys))
        ca.build(seed)  # the binding is checked now; runs build their own instances
        atoms.append(ca)

    actors = tuple(a.index for a in atoms if a.kind == "actor")
    readers: dict[int, list[int]] = {}
    for i in actors:
        for ci in atoms[i].inputs:
            for s in ci.slots:
                lst = readers.setdefault(s, [])
                if i not in lst:
                    lst.append(i)
    games = []
    base = 0
    for mol in module.molecules:
        idx = tuple(range(base, base + len(mol.atoms)))
        base += len(mol.atoms)
        if mol.kind != "game" or mol.fitness is None:
            continue
        own = {s for i in idx for s in atoms[i].out_slots.values()}
        observed: list[int] = []
        for i in idx:
            for ci in atoms[i].inputs:
                observed += [s for s in ci.slots if s not in own and s not in observed]
        fkey = spec.resolve(mol.fitness.key)
        games.append(CompiledGame(mol.name, idx, mol.fitness.goal, mem.slot(fkey), fkey,
                                  tuple(observed)))
    sensor_slots = tuple((k, mem.slot(k)) for k in spec.sensors)
    motor_slots = {mem.slot(k): k for k in spec.motors}
    body_slots = frozenset(s for _, s in sensor_slots) | frozenset(motor_slots)
    frozen_readers = MappingProxyType({s: tuple(r) for s, r in readers.items()})
    reach = {m: _reach(atoms, games, frozen_readers, body_slots, m)
             for m in [None, *dict.fromkeys(atoms[i].molecule for i in actors)]}
    slot_keys, writer_names = mem.layout()
    return Program(module, spec, registry, tuple(atoms), actors, tuple(games),
                   tuple(a.index for a in atoms if a.initiator), frozen_readers, sensor_slots,
                   MappingProxyType(motor_slots), body_slots, seed, slot_keys, writer_names,
                   MappingProxyType({m: r[0] for m, r in reach.items()}),
                   MappingProxyType({m: r[1] for m, r in reach.items()}))


def _reach(atoms: list[CompiledAtom], games: list[CompiledGame],
           readers: Mapping[int, tuple[int, ...]], body_slots: frozenset[int],
           molecule: str | None) -> tuple[tuple[int, ...], frozenset[int]]:
    """The indexes of the games that can observe a trial of actor molecule ``molecule`` (the
    static key graph, module doc), and the slots that may be written in it."""
    fired = {a.index for a in atoms if a.molecule == molecule and a.kind == "actor"}
    written: set[int] = set()  # slots an actor atom may write in the trial (they trigger)
    stack = list(fired)
    while stack:
        for s in atoms[stack.pop()].out_slots.values():
            if s in written:
                continue
            written.add(s)
            for r in readers.get(s, ()):
                if r not in fired:
                    fired.add(r)
                    stack.append(r)
    visible = written | body_slots  # slots that may hold a value of this trial
    active: list[int] = []
    grown = True
    while grown:
        grown = False
        for gi, g in enumerate(games):
            if gi in active or not any(s in visible for i in g.atoms
                                       for ci in atoms[i].inputs for s in ci.slots):
                continue
            active.append(gi)
            grown = True
            visible |= {s for i in g.atoms for s in atoms[i].out_slots.values()}
    return tuple(sorted(active)), frozenset(visible)
