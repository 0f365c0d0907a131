"""The size limits of a module that ``check`` enforces (E0014, E0010): shared by the checker and
the mutator, so operators refuse a mutant the checker would refuse without importing it."""
from __future__ import annotations

from . import nodes as n
from .parser import MAX_EXPR_DEPTH

__all__ = ["MAX_ATOMS_PER_MOLECULE", "MAX_EXPR_NODES", "MAX_EXPR_DEPTH", "expr_depth"]

MAX_ATOMS_PER_MOLECULE = 1000
MAX_EXPR_NODES = 5000
# MAX_EXPR_DEPTH is the parser's limit: deeper expressions would not read back (the printer and
# the compiler recurse)


def expr_depth(e: n.Expr) -> int:
    """How deep an expression nests (a leaf is 1), without recursing."""
    deepest, stack = 0, [(e, 1)]
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        stack.extend((c, d + 1) for c in node.children())
    return deepest
