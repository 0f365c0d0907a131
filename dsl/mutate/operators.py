"""The table of variation operators and :func:`mutate`, which draws one of them (or takes the
one named) and its site, and returns a one-step mutant that is canonical, stamped with its
lineage, within the size limits and without new shape errors.

Why a module of its own: this is the one entry point of one-step variation (``molc mutants``,
the evolution loop's A-type step); the operators themselves know nothing of each other.
"""
from __future__ import annotations

import numpy as np

from .. import nodes as n
from ..shapes import shape_errors
from .atom_ops import gp_operator, op_atom_copy, op_atom_specific, op_crossover
from .core import Env, Mutant, NotApplicable, Operator, Target, TooLarge, set_molecule
from .deletion import op_delete
from .duplication import op_duplicate
from .gp import gp_constant, gp_point, gp_subtree
from .lineage import canonical, stamp_lineage
from .size import refuse_oversize


OPERATORS: dict[str, Operator] = {op.name: op for op in (
    Operator("atom_copy", "A-type", op_atom_copy.__doc__ or "", op_atom_copy),
    Operator("atom_specific", "A-type", op_atom_specific.__doc__ or "", op_atom_specific),
    Operator("gp_point", "A-type", gp_point.__doc__ or "", gp_operator("gp_point")),
    Operator("gp_subtree", "A-type", gp_subtree.__doc__ or "", gp_operator("gp_subtree")),
    Operator("gp_constant", "A-type", gp_constant.__doc__ or "", gp_operator("gp_constant")),
    Operator("crossover", "A-type", op_crossover.__doc__ or "", op_crossover),
    Operator("duplicate", "M-type", op_duplicate.__doc__ or "", op_duplicate),
    Operator("delete", "deletion", op_delete.__doc__ or "", op_delete),
)}


def mutate(module: n.Module, rng: np.random.Generator, op: str | None, env: Env,
           attempts: int = 8, molecule: str | None = None, atom: str | None = None) -> Mutant:
    """One one-step mutant of ``module`` on ``env`` (registry and body: no default here, the
    language knows no body). With ``op`` None an operator is drawn at random among those that
    apply. ``molecule`` (a name) and ``atom`` (an atom name in it, or ``"mol.atom"``) say where
    to act; None draws the site at random. A mutant that would add a shape error (e.g. a vector
    rewired into a scalar port) is redrawn. Raises :class:`NotApplicable` when none (or not
    ``op``) applies there, :class:`TooLarge` (a kind of NotApplicable) when every mutant tried
    would be beyond the size limits, ``KeyError`` for an unknown operator, molecule or atom."""
    if op is not None and op not in OPERATORS:
        raise KeyError(op)
    target = _target(module, molecule, atom)
    names = [op] if op else sorted(OPERATORS)
    too_large: TooLarge | None = None
    clean = not shape_errors(module, env.registry, env.body, env.memo)
    for _ in range(attempts):
        name = names[int(rng.integers(len(names)))] if op is None else op
        try:
            new, description, changed = OPERATORS[name].apply(module, rng, env, target)
            new = canonical(new, module, env.memo)
            if changed:
                new = set_molecule(new, new.molecule(changed),
                                   stamp_lineage(new.molecule(changed), name, description))
            refuse_oversize(new, name, module, env.memo)
        except TooLarge as exc:
            too_large = exc
            continue
        except NotApplicable:
            continue
        if clean and shape_errors(new, env.registry, env.body, env.memo):
            continue  # e.g. a vector rewired into a scalar port: try another site
        return Mutant(new, name, description, changed)
    if too_large is not None:
        raise too_large
    where = f" in molecule {target.molecule}" if target.molecule else ""
    where += f" at atom {target.atom}" if target.atom else ""
    raise NotApplicable(f"no site for {'operator ' + op if op else 'any operator'}{where} in this "
                        "module")


def _target(module: n.Module, molecule: str | None, atom: str | None) -> Target:
    """The checked :class:`Target` (an unknown molecule or atom is a ``KeyError``)."""
    if atom is not None and molecule is None and "." in atom:
        molecule, atom = atom.split(".", 1)
    if molecule is not None and module.molecule(molecule) is None:
        raise KeyError(f"no molecule {molecule!r} in this module")
    if atom is not None:
        owners = [m.name for m in module.molecules if m.atom(atom) is not None
                  and (molecule is None or m.name == molecule)]
        if not owners:
            raise KeyError(f"no atom {atom!r}" + (f" in molecule {molecule!r}" if molecule else ""))
        if len(owners) > 1:
            raise KeyError(f"atom {atom!r} is in several molecules ({', '.join(owners)}); "
                           "name the molecule")
        molecule = owners[0]
    return Target(molecule, atom)
