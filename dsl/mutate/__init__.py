"""Variation operators on the syntax tree (paper, "Replication and Mutation of Actor Atoms",
"Replication and Mutation of Game Atoms"; DESIGN.md, "Variation operators").

Every operator takes a module and a ``numpy.random.Generator`` and returns a *new* module (trees
are immutable), built so that it passes ``check`` and prints to text that re-parses to itself;
the molecule it changed records the operator, the change, its parent id and its generation in
``meta``. A-type operators copy one atom (the copy writes new keys; readers of the parent's keys,
games included, get the copy's keys as competing sources), M-type ones duplicate a molecule.
Reflex molecules may grow by copies but never lose what is innate; frozen ones never change.

Targeted variation: :func:`mutate` takes the ``molecule`` (and, for the operators that act on an
atom, the ``atom``) to act on; without them the site is drawn at random. A molecule's id is
derived from its lineage and content (BLAKE2b of the parent's id, the operator and the printed
molecule), so the same parent varied the same way has the same id in every run and process.
Fresh names keep one counter suffix whatever the depth of the lineage (a copy of ``x_c1`` is
``x_c2``, not ``x_c1_c1``). A mutant is never beyond what ``check`` accepts for size
(:data:`MAX_MUTANT_BYTES` printed, and the E0014 limits): the operator refuses with
:class:`TooLarge` instead.

The package, one module per concern (this file only names what users import):

* ``core``: errors, :class:`Target`, :class:`Env`, :class:`Mutant`, :class:`Operator`, site draws;
* ``keys``: fresh names, readable keys, the rewiring draw, a copy's keys wired into readers;
* ``lineage``: molecule ids, lineage stamps, the canonical (span-free) tree;
* ``size``: the size limits a mutant stays within;
* ``gp``: genetic programming on expressions;
* ``atom_ops``: the A-type operators (atom copy, specific mutation, GP, crossover);
* ``duplication``: the M-type operator and the loop's :func:`replicate` / :func:`diverge`;
* ``deletion``: deletion and the loop's :func:`remove_molecule`;
* ``operators``: the table :data:`OPERATORS` and :func:`mutate`.
"""
from __future__ import annotations

from .atom_ops import literal_for, op_atom_copy, op_atom_specific, op_crossover
from .core import REDRAWS, Env, Mutant, NotApplicable, Operator, Target, TooLarge
from .deletion import op_delete, remove_molecule
from .duplication import diverge, op_duplicate, replicate
from .gp import GP_OPS, gp_constant, gp_point, gp_subtree, random_expr
from .lineage import molecule_id, stamp_offspring
from .operators import OPERATORS, mutate
from .size import MAX_MUTANT_BYTES

__all__ = [
    "MAX_MUTANT_BYTES", "REDRAWS", "NotApplicable", "TooLarge", "Target", "Mutant", "Env",
    "Operator", "OPERATORS", "mutate", "molecule_id", "stamp_offspring", "replicate", "diverge",
    "remove_molecule", "literal_for", "random_expr", "GP_OPS", "gp_point", "gp_subtree",
    "gp_constant", "op_atom_copy", "op_atom_specific", "op_crossover", "op_duplicate",
    "op_delete",
]
