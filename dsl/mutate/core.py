"""What every variation operator shares: its errors, where it acts (:class:`Target`), what it
needs beyond the tree (:class:`Env`), what it returns (:class:`Mutant`, :class:`Operator`), and
the few tree edits all of them use (drawing a site, putting a changed molecule back).

Why a module of its own: the operator modules (``atom_ops``, ``duplication``, ``deletion``)
and the driver (``operators``) all build on these and on nothing of each other's.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ...stdlib_atoms.registry import AtomRegistry
from .. import nodes as n
from ..bodyspec import BodySpec
from ..memo import Memo


#: How many times an operator redraws a change that would change nothing before it gives up.
REDRAWS = 16


class NotApplicable(Exception):
    """The operator has no site in this module (e.g. GP on a module without expressions)."""


class TooLarge(NotApplicable):
    """The mutant would be beyond a size limit of the language (the printed file, atoms per
    molecule, expression size or depth), so the operator refused it; the module is unchanged.
    A subclass of :class:`NotApplicable`: a caller that skips inapplicable operators skips these
    too (with ``op`` None, :func:`mutate` tries another operator, e.g. a deletion)."""


@dataclass(frozen=True)
class Target:
    """Where an operator acts: a molecule name, and an atom name in it (None: drawn at random)."""

    molecule: str | None = None
    atom: str | None = None


@dataclass(frozen=True)
class Mutant:
    """A one-step mutant: the new module, the operator that made it, what it changed, and the
    molecule that carries the lineage."""

    module: n.Module
    op: str
    description: str
    molecule: str


@dataclass(frozen=True)
class Env:
    """What operators need to know beyond the tree: atom types and the body's keys; and,
    optionally, a memo of atom shapes for a batch of mutants of one population
    (:class:`~molc.dsl.memo.Memo`: it saves work, never changes a mutant)."""

    registry: AtomRegistry
    body: BodySpec
    memo: Memo | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Operator:
    """A row of the operator table: its name, family and doc (``molc mutants --list-ops``), and the
    function that makes the change."""

    name: str
    family: str  # "A-type", "M-type", "deletion"
    doc: str
    apply: Callable[[n.Module, np.random.Generator, Env, Target], tuple[n.Module, str, str]]


def pick(rng: np.random.Generator, items: Sequence):
    """One of ``items`` drawn uniformly; :class:`NotApplicable` when there is none (the
    operator has no site)."""
    if not items:
        raise NotApplicable("nothing to choose from")
    return items[int(rng.integers(len(items)))]


def mutable_molecules(module: n.Module, target: Target = Target()) -> list[n.Molecule]:
    """The molecules an operator may change: not frozen, and the targeted one if any."""
    return [m for m in module.molecules if "frozen" not in m.tags
            and (target.molecule is None or m.name == target.molecule)]


def atom_sites(module: n.Module, pred: Callable[[n.Molecule, n.Atom], bool] = lambda m, a: True,
               target: Target = Target()):
    """(molecule, atom) pairs an operator may act on: in a mutable molecule, the targeted atom if
    any, and ``pred`` true."""
    return [(m, a) for m in mutable_molecules(module, target) for a in m.atoms
            if (target.atom is None or a.name == target.atom) and pred(m, a)]


def set_molecule(module: n.Module, old: n.Molecule, new: n.Molecule) -> n.Module:
    """``module`` with molecule ``old`` (by identity) replaced by ``new``."""
    return n.replace(module, molecules=tuple(new if m is old else m for m in module.molecules),
                     span=module.span)


def finish(module: n.Module, mol_name: str | None, change: str) -> tuple[n.Module, str, str]:
    """What an operator returns: the new tree, the change, the molecule that carries the
    lineage (``mutate`` makes the tree canonical, then stamps that molecule)."""
    return module, change, mol_name or ""
