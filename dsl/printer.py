"""The canonical printer: one layout for ``molc fmt`` and for every dump of an evolved molecule.

``parse(print_module(t)) == t`` for every tree (spans and comments take no part in equality) and
printing is idempotent. Expressions get the fewest parentheses that keep their structure, and a
negative zero keeps its sign (``-0``, ``-0.0``). A whole-number literal has no sign of zero:
``-0`` in a parameter is the integer 0, printed ``0`` (write ``-0.0`` for the float).
"""
from __future__ import annotations

import math
from typing import Callable

from . import nodes as n

INDENT = "  "

# binding strength of each expression form, loosest first (mirrors grammar/molecule.lark)
_PREC = {"or": 1, "and": 2, "not": 3, "<": 4, "<=": 4, ">": 4, ">=": 4, "==": 4, "!=": 4,
         "+": 5, "-": 5, "*": 6, "/": 6, "%": 6, "neg": 7, "**": 8}
_POSTFIX = 9
_PRIMARY = 10
COMPARISONS = frozenset({"<", "<=", ">", ">=", "==", "!="})


def print_module(module: n.Module) -> str:
    out: list[str] = list(module.comments)
    if module.version is not None:
        out.append(f"language {module.version}")
    for mol in module.molecules:
        if out:
            out.append("")
        out.extend(_molecule(mol))
    if module.footer:
        out.append("")
        out.extend(module.footer)
    return "\n".join(out) + "\n"


def printed_size(module: n.Module,
                 molecule_bytes: Callable[[n.Molecule], int] | None = None) -> int:
    """``len(print_module(module).encode("utf-8"))`` without printing the module: the lines
    :func:`print_module` joins, each molecule's from ``molecule_bytes`` (default: the size of
    :func:`print_molecule`, which a caller measuring many modules that share molecules can
    keep)."""
    size = molecule_bytes or (lambda m: len(print_molecule(m).encode("utf-8")))
    head = [*module.comments, *([f"language {module.version}"] if module.version is not None
                                 else [])]
    total = sum(len(line.encode("utf-8")) + 1 for line in head)
    for i, mol in enumerate(module.molecules):
        total += size(mol) + (1 if head or i else 0)   # the blank line before it
    if module.footer:
        total += 1 + sum(len(line.encode("utf-8")) + 1 for line in module.footer)
    return total or 1


def print_molecule(mol: n.Molecule) -> str:
    return "\n".join(_molecule(mol)) + "\n"


def print_atom(atom: n.Atom, indent: str = "") -> str:
    return "\n".join(_atom(atom, indent)) + "\n"


def _lead(node: n.Node, indent: str) -> list[str]:
    return [indent + c for c in node.comments]


def _trail(node: n.Node, line: str) -> str:
    return line + "".join("  " + c for c in node.trailing)


def _molecule(mol: n.Molecule) -> list[str]:
    head = " ".join([mol.kind, mol.name, *mol.tags]) + " {"
    lines = _lead(mol, "") + [head]
    if mol.meta:
        lines.extend(_meta_block(mol.meta, INDENT))
    for atom in mol.atoms:
        lines.extend(_atom(atom, INDENT))
    if mol.fitness is not None:
        f = mol.fitness
        lines.extend(_lead(f, INDENT))
        lines.append(_trail(f, f"{INDENT}fitness {f.goal} <- {f.key}"))
    lines.append(_trail(mol, "}"))
    return lines


def _meta_block(entries: tuple[n.MetaEntry, ...], indent: str) -> list[str]:
    lines = [indent + "meta {"]
    for e in entries:
        lines.extend(_lead(e, indent + INDENT))
        lines.append(_trail(e, f"{indent}{INDENT}{e.key} = {literal(e.value)}"))
    lines.append(indent + "}")
    return lines


def transfer_text(t: n.Transfer) -> str:
    if isinstance(t, n.ExprTransfer):
        return "expr " + expr(t.expr)
    params = ", ".join(f"{p.name}={literal(p.value)}" for p in t.params)
    return f"{t.type_name}({params})"


def _atom(atom: n.Atom, indent: str) -> list[str]:
    head = f"{indent}atom {atom.name} = {transfer_text(atom.transfer)} {{"
    inner = indent + INDENT
    body: list[str] = []
    for i in atom.inputs:
        body.extend(_lead(i, inner))
        body.append(_trail(i, f"{inner}in {i.name} <- " + " | ".join(source(s) for s in i.sources)))
    for o in atom.outputs:
        body.extend(_lead(o, inner))
        body.append(_trail(o, f"{inner}out {o.name} -> {o.key}"))
    for r in atom.registers:
        body.extend(_lead(r, inner))
        body.append(_trail(r, f"{inner}reg {r.name} = {literal(r.value)}"))
    if atom.condition is not None:
        body.append(f"{inner}when {expr(atom.condition)}")
    if atom.meta:
        body.extend(_meta_block(atom.meta, inner))
    lines = _lead(atom, indent)
    if not body:
        return lines + [_trail(atom, head + "}")]
    return lines + [head, *body, _trail(atom, indent + "}")]


def source(s: n.Source) -> str:
    return s.key if s.strength is None else f"{s.key} @ {number(s.strength)}"


# ---------------------------------------------------------------- literals

def number(v: int | float) -> str:
    if isinstance(v, bool):
        raise TypeError("a bool is not a number")
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") \
        .replace("\t", "\\t") + '"'


def literal(lit: n.Literal) -> str:
    if isinstance(lit, n.Number):
        return number(lit.value)
    if isinstance(lit, n.Bool):
        return "true" if lit.value else "false"
    if isinstance(lit, n.String):
        return string(lit.value)
    if isinstance(lit, n.Symbol):
        return lit.value
    if isinstance(lit, n.ListLit):
        return "[" + ", ".join(literal(x) for x in lit.items) + "]"
    if isinstance(lit, n.MapLit):
        return "{" + ", ".join(f"{k} = {literal(v)}" for k, v in lit.items) + "}"
    raise TypeError(f"not a literal: {lit!r}")


# ---------------------------------------------------------------- expressions

def _num(v: float) -> str:
    if v == 0:  # int() drops the sign, and atan2(0, -0) is pi while atan2(0, 0) is 0
        return "-0" if math.copysign(1.0, v) < 0 else "0"
    if v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return repr(float(v))


def _negative(v: float) -> bool:
    return math.copysign(1.0, v) < 0


def _prec(e: n.Expr) -> int:
    if isinstance(e, n.Binary):
        return _PREC[e.op]
    if isinstance(e, n.Unary):
        return _PREC["neg"] if e.op == "-" else _PREC["not"]
    if isinstance(e, n.Num):
        return _PREC["neg"] if _negative(e.value) else _PRIMARY
    if isinstance(e, n.Index):
        return _POSTFIX
    return _PRIMARY


def _wrap(e: n.Expr, ok: bool) -> str:
    text = expr(e)
    return text if ok else f"({text})"


def expr(e: n.Expr) -> str:
    """An expression in canonical text, with the parentheses its structure needs."""
    if isinstance(e, n.Num):
        return _num(e.value)
    if isinstance(e, n.Var):
        return e.name
    if isinstance(e, n.Vector):
        return "[" + ", ".join(expr(x) for x in e.items) + "]"
    if isinstance(e, n.Call):
        return f"{e.func}(" + ", ".join(expr(x) for x in e.args) + ")"
    if isinstance(e, n.Index):
        return _wrap(e.target, _prec(e.target) >= _POSTFIX) + "[" + expr(e.index) + "]"
    if isinstance(e, n.Unary):
        if e.op == "not":
            return "not " + _wrap(e.operand, _prec(e.operand) >= _PREC["not"])
        inner = _wrap(e.operand, _prec(e.operand) >= _PREC["neg"])
        return "-" + (" " + inner if inner.startswith("-") else inner)
    if isinstance(e, n.Binary):
        p = _PREC[e.op]
        if e.op == "**":
            left_ok = _prec(e.left) >= _POSTFIX
            right_ok = _prec(e.right) >= _PREC["neg"]
        elif e.op in COMPARISONS:
            left_ok = _prec(e.left) > p
            right_ok = _prec(e.right) > p
        else:
            left_ok = _prec(e.left) >= p
            right_ok = _prec(e.right) > p
        return f"{_wrap(e.left, left_ok)} {e.op} {_wrap(e.right, right_ok)}"
    raise TypeError(f"not an expression: {e!r}")
