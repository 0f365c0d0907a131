"""Genetic programming on expressions (the specific mutation of an ``expr`` atom): point
mutation, subtree replacement, constant perturbation, and the paths into an expression they
pick their sites from.

Why a module of its own: these act on an expression alone, not on a module; the A-type
operators and crossover use them on a copy's expression.
"""
from __future__ import annotations

import math

from typing import Sequence

import numpy as np

from .. import nodes as n
from ..expressions import ARITHMETIC_OPS, COMPARISON_OPS, FUNCTIONS, LOGIC_OPS
from ..printer import expr as expr_text
from .core import REDRAWS, NotApplicable, pick


def atom_scope(atom: n.Atom) -> list[str]:
    """The names an expression of ``atom`` may use: its inputs, its registers and ``t``."""
    return sorted({i.name for i in atom.inputs} | {r.name for r in atom.registers} | {"t"})


def expr_paths(e: n.Expr, path: tuple[int, ...] = ()) -> list[tuple[tuple[int, ...], n.Expr]]:
    """Every subexpression of ``e`` with its path (child indices from the root)."""
    out = [(path, e)]
    for i, c in enumerate(_kids(e)):
        out.extend(expr_paths(c, path + (i,)))
    return out


def value_paths(e: n.Expr, path: tuple[int, ...] = ()) -> list[tuple[tuple[int, ...], n.Expr]]:
    """:func:`expr_paths` without what lies inside an index: in `v[0]` the 0 is a position, not a
    constant to perturb or a subtree to replace (`v[0.02169]` means nothing)."""
    out = [(path, e)]
    for i, c in enumerate(_kids(e)):
        if not (isinstance(e, n.Index) and i == 1):
            out.extend(value_paths(c, path + (i,)))
    return out


def _kids(e: n.Expr) -> list[n.Expr]:
    if isinstance(e, n.Binary):
        return [e.left, e.right]
    if isinstance(e, n.Unary):
        return [e.operand]
    if isinstance(e, n.Index):
        return [e.target, e.index]
    if isinstance(e, (n.Call, n.Vector)):
        return list(e.args if isinstance(e, n.Call) else e.items)
    return []


def _with_kids(e: n.Expr, kids: list[n.Expr]) -> n.Expr:
    if isinstance(e, n.Binary):
        return n.replace(e, left=kids[0], right=kids[1])
    if isinstance(e, n.Unary):
        return n.replace(e, operand=kids[0])
    if isinstance(e, n.Index):
        return n.replace(e, target=kids[0], index=kids[1])
    if isinstance(e, n.Call):
        return n.replace(e, args=tuple(kids))
    if isinstance(e, n.Vector):
        return n.replace(e, items=tuple(kids))
    return e


def replace_at(e: n.Expr, path: tuple[int, ...], new: n.Expr) -> n.Expr:
    """``e`` with the subexpression at ``path`` replaced by ``new``."""
    if not path:
        return new
    kids = _kids(e)
    kids[path[0]] = replace_at(kids[path[0]], path[1:], new)
    return _with_kids(e, kids)


def random_expr(rng: np.random.Generator, names: Sequence[str], depth: int = 2) -> n.Expr:
    """A small random expression over ``names`` (GP's "grow" initialisation)."""
    if depth <= 0 or rng.random() < 0.3:
        if names and rng.random() < 0.7:
            return n.Var(pick(rng, list(names)))
        return n.Num(_round(float(rng.normal(0.0, 1.0))))
    choice = rng.random()
    if choice < 0.6:
        op = pick(rng, ARITHMETIC_OPS)
        return n.Binary(op, random_expr(rng, names, depth - 1), random_expr(rng, names, depth - 1))
    unary = [f for f, spec in FUNCTIONS.items() if 1 in spec.arities]
    return n.Call(pick(rng, sorted(unary)), (random_expr(rng, names, depth - 1),))


def _round(v: float) -> float:
    return float(f"{v:.4g}")


def gp_point(e: n.Expr, scope: Sequence[str], rng: np.random.Generator) -> tuple[n.Expr, str]:
    """Point mutation: one operator, function or variable for another of the same arity."""
    sites = [(p, x) for p, x in expr_paths(e)
             if isinstance(x, (n.Binary, n.Call)) or (isinstance(x, n.Var) and len(scope) > 1)]
    path, node = pick(rng, sites)
    if isinstance(node, n.Binary):
        group = next(g for g in (ARITHMETIC_OPS, COMPARISON_OPS, LOGIC_OPS) if node.op in g)
        new: n.Expr = n.replace(node, op=pick(rng, [o for o in group if o != node.op]))
    elif isinstance(node, n.Call):
        peers = sorted(f for f, spec in FUNCTIONS.items()
                       if len(node.args) in spec.arities and f != node.func)
        if not peers:
            raise NotApplicable(f"no function like {node.func}")
        new = n.replace(node, func=pick(rng, peers))
    else:
        new = n.Var(pick(rng, [s for s in scope if s != node.name]))
    return replace_at(e, path, new), f"point: `{expr_text(node)}` -> `{expr_text(new)}`"


def gp_subtree(e: n.Expr, scope: Sequence[str], rng: np.random.Generator) -> tuple[n.Expr, str]:
    """Subtree mutation: a random subtree (not an index) replaced by a new, different one."""
    path, node = pick(rng, value_paths(e))
    for _ in range(REDRAWS):
        new = random_expr(rng, scope, depth=2)
        if new != node:
            return replace_at(e, path, new), f"subtree: `{expr_text(node)}` -> `{expr_text(new)}`"
    raise NotApplicable(f"no new subtree for `{expr_text(node)}`")


def gp_constant(e: n.Expr, scope: Sequence[str], rng: np.random.Generator) -> tuple[n.Expr, str]:
    """Constant perturbation: one number (never an index) moved by a Gaussian step (redrawn if
    it would leave the finite numbers: a step from near the largest float can overflow)."""
    sites = [(p, x) for p, x in value_paths(e) if isinstance(x, n.Num)]
    path, node = pick(rng, sites)
    for _ in range(REDRAWS):
        value = _round(node.value + float(rng.normal(0.0, 0.1 * abs(node.value) + 0.1)))
        if value != node.value and math.isfinite(value):
            new = n.Num(value)
            return replace_at(e, path, new), f"constant: {expr_text(node)} -> {expr_text(new)}"
    raise NotApplicable(f"the constant {expr_text(node)} does not move")


GP_OPS = {"gp_point": gp_point, "gp_subtree": gp_subtree, "gp_constant": gp_constant}
