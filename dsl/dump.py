"""Dumps of evolved molecules: a module with what its atoms learned written back as ``reg``
lines, and what the run measured written as ``meta`` (issue 8: "an evolved molecule's text
carries what it learned").

The values come from the atoms' ``learned_registers()`` and from the run (trials, fitness per
game); this module only turns them into literals, so printing the result with
:func:`molc.dsl.printer.print_module` gives text that parses back to the same tree. Floats are
printed by ``repr`` and read back bit for bit.
"""
from __future__ import annotations

import math
import re
from typing import Any, Mapping

from . import nodes as n

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def with_learned(module: n.Module, registers: Mapping[str, Mapping[str, Any]],
                 meta: Mapping[str, Mapping[str, Any]] | None = None) -> n.Module:
    """A new module in which each atom ``"molecule.atom"`` of ``registers`` has its ``reg``
    lines set to the values given (a line already there keeps its place and comments; others
    are appended), and each molecule of ``meta`` has its ``meta`` entries set (e.g.
    ``{"trials": 12, "fitness": {"elbow_learning_progress": 0.4}}``). Values are numbers,
    bools, strings, lists (nested as needed) and maps with identifier keys; NumPy numbers and
    arrays are accepted. Raises ValueError for an atom or molecule the module lacks, a name
    that is not an identifier, or a number that is not finite. ``module`` is not changed."""
    by_molecule: dict[str, dict[str, Mapping[str, Any]]] = {}
    for key, values in registers.items():
        mol_name, dot, atom_name = key.partition(".")
        mol = module.molecule(mol_name)
        if not dot or mol is None or mol.atom(atom_name) is None:
            raise ValueError(f"no atom `{key}` in the module (name it `molecule.atom`)")
        by_molecule.setdefault(mol_name, {})[atom_name] = values
    meta = meta or {}
    for mol_name in meta:
        if module.molecule(mol_name) is None:
            raise ValueError(f"no molecule `{mol_name}` in the module")
    molecules = []
    for mol in module.molecules:
        learned, entries = by_molecule.get(mol.name, {}), meta.get(mol.name, {})
        if not learned and not entries:
            molecules.append(mol)
            continue
        atoms = tuple(_with_registers(a, learned[a.name], f"{mol.name}.{a.name}")
                      if a.name in learned else a for a in mol.atoms)
        mol_meta = mol.meta
        for k, v in entries.items():
            mol_meta = n.meta_set(mol_meta, _name(k, "metadata key"),
                                  literal(v, f"metadata `{k}` of `{mol.name}`"))
        molecules.append(n.replace(mol, atoms=atoms, meta=mol_meta))
    return n.replace(module, molecules=tuple(molecules), footer=module.footer)


def _with_registers(atom: n.Atom, values: Mapping[str, Any], where: str) -> n.Atom:
    regs = list(atom.registers)
    for name, v in values.items():
        lit = literal(v, f"register `{name}` of `{where}`")
        i = next((i for i, r in enumerate(regs) if r.name == name), None)
        if i is None:
            regs.append(n.Register(_name(name, "register name"), lit))
        else:
            regs[i] = n.replace(regs[i], value=lit)
    return n.replace(atom, registers=tuple(regs))


def _name(name: str, what: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(f"{what} {name!r} is not a name ([A-Za-z_][A-Za-z0-9_]*)")
    return name


def literal(value: Any, where: str = "value") -> n.Literal:
    """``value`` as a literal node: str as a quoted string (the form metadata needs), NumPy
    numbers and arrays as numbers and lists; ValueError for NaN or inf."""
    if isinstance(value, n.Node):
        return value  # type: ignore[return-value]
    if hasattr(value, "tolist") and not isinstance(value, (bool, int, float, str)):
        value = value.tolist()  # a NumPy array or scalar
    if isinstance(value, bool):
        return n.Bool(value)
    if isinstance(value, int):
        return n.Number(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{where} is not finite ({value!r}): text cannot carry it")
        return n.Number(value)
    if isinstance(value, str):
        return n.String(value)
    if isinstance(value, (tuple, list)):
        return n.ListLit(tuple(literal(v, where) for v in value))
    if isinstance(value, Mapping):
        return n.MapLit(tuple((_name(k, f"a key of {where}:"), literal(v, where))
                              for k, v in value.items()))
    raise ValueError(f"{where} has no text form ({type(value).__name__})")
