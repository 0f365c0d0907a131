"""Compile a checked :class:`~molc.dsl.nodes.Module` into a runtime graph.

Each atom is bound to its registry type and built with its parameters (``param_value`` of the
checker, then ``with_defaults``), its initial registers, an :class:`AtomContext` from the body
and a private generator: child ``k`` of ``numpy.random.SeedSequence(seed).spawn(n_atoms)`` for
the k-th atom of the module in source order. ``expr`` atoms get ``evaluate=compile_expr(...)``;
conditions are compiled with ``compile_expr``. Every key is resolved to a working-memory slot
(aliases through the body spec), so the tick loop never hashes a string.

Initiators (paper, "Action Selection Method": atoms that "receive inputs only from sensors"):
actor atoms whose every input source is a body key (sensor or motor key); an atom with no
inputs at all also counts (vacuously).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..dsl import nodes as n
from ..dsl.checker import param_value
from ..dsl.expressions import compile_expr
from ..stdlib_atoms.contract import AtomContext, AtomType
from ..stdlib_atoms.registry import AtomRegistry
from .bodies.spec import BodySpec
from .memory import WorkingMemory


class CompileError(Exception):
    """A module the checker should have rejected (unknown type, bad parameter)."""


@dataclass
class CompiledInput:
    name: str
    slots: list[int]           # one per competing source, in source order
    keys: list[str]
    strengths: np.ndarray      # positive, sum 1 (normalised at compile time)
    node: n.Input | None = None

    @property
    def competing(self) -> bool:
        return len(self.slots) > 1


@dataclass
class CompiledAtom:
    index: int                 # position in Program.atoms
    id: str                    # "molecule.atom"
    molecule: str
    kind: str                  # "actor" or "game"
    name: str
    type_name: str
    node: n.Atom
    instance: AtomType
    inputs: list[CompiledInput]
    out_slots: dict[str, int]  # port name or implicit key -> slot
    condition: Callable[[Any], Any] | None
    registers: dict[str, Any]
    writer: int = 0            # memory writer id
    initiator: bool = False
    ends_trial: bool = False
    readers: list[int] = field(default_factory=list)  # unused; see Program.readers

    @property
    def where(self) -> str:
        s = self.node.span
        return f"{s.line}:{s.col}" if s else "?:?"


@dataclass
class CompiledGame:
    name: str
    atoms: list[int]           # indexes into Program.atoms
    goal: str                  # "max" or "min"
    fitness_slot: int
    fitness_key: str
    #: keys the game reads that none of its own atoms write (what it observes of the actors)
    observed: list[int] = field(default_factory=list)


@dataclass
class Program:
    module: n.Module
    spec: BodySpec
    memory: WorkingMemory
    atoms: list[CompiledAtom]
    actors: list[int]          # actor atom indexes, module order
    games: list[CompiledGame]
    initiators: list[int]
    readers: dict[int, list[int]]   # slot -> actor atoms reading it
    sensor_slots: list[tuple[str, int]]
    motor_slots: dict[int, str]     # slot -> canonical motor key
    body_slots: frozenset[int]
    seed: int

    def atom(self, atom_id: str) -> CompiledAtom:
        return next(a for a in self.atoms if a.id == atom_id)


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
    """The runtime graph of ``module`` (assumed checked) on a body with ``spec``."""
    mem = memory or WorkingMemory(spec)
    all_atoms = [(m, a) for m in module.molecules for a in m.atoms]
    children = np.random.SeedSequence(seed).spawn(len(all_atoms))
    joint_limits = {}
    for j in spec.joints:
        ks = spec.motors.get(spec.motor_key(j))
        if ks is not None and ks.low is not None and ks.high is not None:
            joint_limits[j] = (float(ks.low), float(ks.high))
    body_keys = set(spec.sensors) | set(spec.motors)
    atoms: list[CompiledAtom] = []
    for index, ((mol, atom), child) in enumerate(zip(all_atoms, children)):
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
        rng = np.random.default_rng(child)
        try:
            if isinstance(atom.transfer, n.ExprTransfer):
                inst = cls(params, rng, ctx, registers, evaluate=compile_expr(atom.transfer.expr))
            else:
                inst = cls(params, rng, ctx, registers)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # noqa: BLE001 - a bad binding is the molecule's problem
            raise CompileError(f"{where}: cannot build `{cls.name}`: {exc}") from exc
        inputs = []
        for i in atom.inputs:
            keys = [spec.resolve(s.key) for s in i.sources]
            raw = np.array([1.0 if s.strength is None else float(s.strength) for s in i.sources])
            raw = np.where(np.isfinite(raw) & (raw > 0), raw, 1e-6)
            inputs.append(CompiledInput(i.name, [mem.slot(k) for k in keys], keys,
                                        raw / raw.sum(), i))
        out_slots = {o.name: mem.slot(o.key) for o in atom.outputs}
        for key in cls.implicit_writes(params):
            out_slots[key] = mem.slot(key)
        cond = compile_expr(atom.condition) if atom.condition is not None else None
        ca = CompiledAtom(index, f"{mol.name}.{atom.name}", mol.name, mol.kind, atom.name,
                          cls.name, atom, inst, inputs, out_slots, cond, registers,
                          writer=mem.writer_id(f"{mol.name}.{atom.name}"),
                          ends_trial=bool(cls.ends_trial))
        ca.initiator = mol.kind == "actor" and all(k in body_keys for ci in inputs for k in ci.keys)
        atoms.append(ca)

    actors = [a.index for a in atoms if a.kind == "actor"]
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
        idx = list(range(base, base + len(mol.atoms)))
        base += len(mol.atoms)
        if mol.kind != "game" or mol.fitness is None:
            continue
        own = {s for i in idx for s in atoms[i].out_slots.values()}
        observed = []
        for i in idx:
            for ci in atoms[i].inputs:
                observed += [s for s in ci.slots if s not in own and s not in observed]
        fkey = spec.resolve(mol.fitness.key)
        games.append(CompiledGame(mol.name, idx, mol.fitness.goal, mem.slot(fkey), fkey,
                                  observed))
    sensor_slots = [(k, mem.slot(k)) for k in spec.sensors]
    motor_slots = {mem.slot(k): k for k in spec.motors}
    return Program(module, spec, mem, atoms, actors, games,
                   [a.index for a in atoms if a.initiator], readers, sensor_slots, motor_slots,
                   frozenset(s for _, s in sensor_slots) | frozenset(motor_slots), seed)
