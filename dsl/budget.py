"""Resource budgets at check time: what the molecules of a file would cost before they run.

Each atom type estimates its cost from its parameters and port sizes (``AtomType.cost``: memory
held, scratch of one step, its slowest step); the checker sums them per molecule and per file
and refuses a file beyond its :class:`Budget` (E0127 memory, E0128 time per tick), naming the
costliest atoms. The file's memory is what every atom holds plus the largest scratch of one step
(atoms step one at a time); its tick time is the sum of the slowest steps (windowed atoms that
were started together finish their windows at the same tick).

Defaults: 1 GiB of memory and 1 s of atom work per tick (100 times the 10 ms tick of real
time). Both are options (``molc check --memory-budget 4GiB --tick-budget 5``).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Iterator

from ..stdlib_atoms.contract import Cost
from . import nodes as n
from .diagnostics import Diagnostic
from .shapes import size

if TYPE_CHECKING:
    from .checker import Context

GIB = 1 << 30
_UNITS = {"": 1, "b": 1, "k": 1 << 10, "kb": 10 ** 3, "kib": 1 << 10, "m": 1 << 20,
          "mb": 10 ** 6, "mib": 1 << 20, "g": GIB, "gb": 10 ** 9, "gib": GIB,
          "t": 1 << 40, "tb": 10 ** 12, "tib": 1 << 40}


@dataclass(frozen=True)
class Budget:
    """The most a checked file may cost: bytes of memory and seconds of atom work per tick."""

    memory_bytes: float = 1 * GIB
    tick_seconds: float = 1.0


def parse_bytes(text: str) -> int:
    """``"512MiB"``, ``"2G"``, ``"1.5 GB"``, ``"1000000"`` as bytes; ValueError otherwise."""
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?)\s*([a-zA-Z]*)\s*", text)
    if m is None or m.group(2).lower() not in _UNITS:
        raise ValueError(f"{text!r} is not an amount of memory (e.g. 512MiB, 2GiB)")
    value = float(m.group(1)) * _UNITS[m.group(2).lower()]
    if not value > 0:
        raise ValueError(f"{text!r}: the memory budget must be positive")
    return int(value)


def show_bytes(b: float) -> str:
    for unit, scale in (("GiB", GIB), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if b >= scale:
            return f"{b / scale:.3g} {unit}"
    return f"{b:.0f} B"


def show_seconds(s: float) -> str:
    return f"{s:.3g} s" if s >= 1 else f"{s * 1e3:.3g} ms" if s >= 1e-3 else f"{s * 1e6:.3g} µs"


@dataclass(frozen=True)
class AtomCost:
    molecule: str
    atom: n.Atom
    type_name: str
    cost: Cost

    @property
    def name(self) -> str:
        return f"{self.molecule}.{self.atom.name}"


def atom_costs(ctx: "Context") -> list[AtomCost]:
    """The estimated cost of every atom whose type and parameters are valid (with a memo, kept
    per molecule while its atoms' shapes are the same objects)."""
    memo = ctx.usable_memo
    out: list[AtomCost] = []
    info = ctx.shapes
    for mol in ctx.module.molecules:
        shapes = tuple(info.atoms.get(id(a)) for a in mol.atoms)
        kept = memo.get_group("costs", mol.atoms) if memo is not None else None
        if kept is not None and kept[0] == mol.name and all(
                a is b for a, b in zip(kept[1], shapes)):
            out.extend(kept[2])
            continue
        costs = [c for a, got in zip(mol.atoms, shapes)
                 if (c := _atom_cost(ctx, mol, a, got)) is not None]
        if memo is not None:
            memo.put_group("costs", mol.atoms, (mol.name, shapes, costs))
        out.extend(costs)
    return out


def _atom_cost(ctx: "Context", mol: n.Molecule, atom: n.Atom, got: Any) -> AtomCost | None:
    cls = ctx.atom_type(atom)
    if cls is None or got is None:
        return None
    params = got.params if got.params is not None else \
        (cls.with_defaults({}) if isinstance(atom.transfer, n.ExprTransfer) else None)
    if params is None:
        return None
    sizes = {k: 1 if v is None else size(v) for k, v in got.inputs.items()}
    sizes.update({k: 1 if v is None else size(v) for k, v in got.outputs.items()})
    try:
        cost = cls.cost(params, sizes)
    except Exception:  # noqa: BLE001 - a cost model that trips costs nothing known
        return None
    return AtomCost(mol.name, atom, cls.name, cost)


def total(costs: list[AtomCost]) -> Cost:
    """What the atoms cost together: memory summed plus the largest scratch, time summed."""
    held = sum(c.cost.memory_bytes for c in costs)
    scratch = max((c.cost.scratch_bytes for c in costs), default=0.0)
    return Cost(held + scratch, scratch, sum(c.cost.step_seconds for c in costs))


def _by_molecule(costs: list[AtomCost], key) -> list[tuple[str, float]]:
    mols: dict[str, float] = {}
    for c in costs:
        mols[c.molecule] = mols.get(c.molecule, 0.0) + key(c)
    top = sorted(mols.items(), key=lambda kv: -kv[1])[:3]
    return top


def budget_problems(ctx: "Context") -> Iterator[Diagnostic]:
    costs = atom_costs(ctx)
    if not costs:
        return
    whole = total(costs)
    budget = ctx.budget
    checks = (
        ("E0127", "memory", whole.memory_bytes, budget.memory_bytes, show_bytes,
         lambda c: c.cost.memory_bytes + c.cost.scratch_bytes, "--memory-budget"),
        ("E0128", "atom work per tick", whole.step_seconds, budget.tick_seconds, show_seconds,
         lambda c: c.cost.step_seconds, "--tick-budget"),
    )
    for code, what, amount, limit, fmt, key, option in checks:
        if amount <= limit:
            continue
        ranked = sorted(costs, key=lambda c: -key(c))
        big = [c for c in ranked if key(c) >= 0.05 * key(ranked[0])]  # the ones that matter
        names = ", ".join(f"`{c.name}` ({c.type_name}, {fmt(key(c))})" for c in big[:3])
        more = f" and {len(big) - 3} more like them" if len(big) > 3 else ""
        mols = "; ".join(f"`{m}` {fmt(v)}" for m, v in _by_molecule(costs, key))
        yield ctx.diag(code, f"the molecules would need about {fmt(amount)} of {what}; the "
                       f"budget is {fmt(limit)}. Costliest: {names}{more}", ranked[0].atom,
                       notes=(f"by molecule: {mols}",),
                       help="shrink the windows, sizes or vector widths of the costliest atoms "
                       f"(or use fewer of them); on a bigger machine raise the budget "
                       f"(`molc check {option}`, or `budget=` in molc.api)")
