"""The expression language's functions and its safe evaluator.

Expressions in ``expr`` atoms and activation conditions are compiled to nested Python closures
over NumPy: no ``eval``, no attribute access, no way out of the table below. Every operation is
*protected* in the manner of genetic programming (Koza 1992): division by zero yields 1, ``log``
and ``sqrt`` act on ``|x|`` (``log 0`` = 0), powers and ``exp`` cannot overflow, and every result
is made finite (NaN -> 0, overflow -> ±``BIG``). So a mutant expression can be wrong, never fatal.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from . import nodes as n

BIG = 1e12
_EPS = 1e-12

Value = Any  # float | np.ndarray
Env = Mapping[str, Value]
Compiled = Callable[[Env], Value]


@dataclass(frozen=True)
class Function:
    name: str
    arities: tuple[int, ...]
    doc: str


def _f(name: str, arities: tuple[int, ...], doc: str) -> Function:
    return Function(name, arities, doc)


#: The functions an expression may call, with the numbers of arguments each accepts.
FUNCTIONS: dict[str, Function] = {f.name: f for f in (
    _f("abs", (1,), "absolute value"),
    _f("sqrt", (1,), "square root of |x|"),
    _f("exp", (1,), "e to the x, saturating at BIG"),
    _f("log", (1,), "natural log of |x|; log 0 = 0"),
    _f("tanh", (1,), "hyperbolic tangent"),
    _f("sigmoid", (1,), "logistic 1 / (1 + e^-x)"),
    _f("sin", (1,), "sine"),
    _f("cos", (1,), "cosine"),
    _f("sign", (1,), "-1, 0 or 1"),
    _f("min", (1, 2), "min(v): smallest element; min(a, b): elementwise"),
    _f("max", (1, 2), "max(v): largest element; max(a, b): elementwise"),
    _f("clip", (3,), "clip(x, lo, hi)"),
    _f("sum", (1,), "sum of the elements"),
    _f("mean", (1,), "mean of the elements"),
    _f("norm", (1,), "Euclidean length"),
    _f("dot", (2,), "dot product"),
    _f("dist", (2,), "Euclidean distance between two points"),
    _f("atan2", (2,), "atan2(y, x)"),
    _f("select", (3,), "select(c, a, b): a where c holds, else b"),
)}

#: Names every expression may use besides its atom's inputs and registers.
BUILTIN_NAMES: dict[str, str] = {"t": "seconds since the trial began", "pi": "3.14159..."}

BINARY_OPS = ("+", "-", "*", "/", "%", "**", "<", "<=", ">", ">=", "==", "!=", "and", "or")
ARITHMETIC_OPS = ("+", "-", "*", "/", "%", "**")
COMPARISON_OPS = ("<", "<=", ">", ">=", "==", "!=")
LOGIC_OPS = ("and", "or")


def finite(v: Value) -> Value:
    """NaN -> 0, ±inf and overflow -> ±BIG; scalars come back as Python floats."""
    if isinstance(v, np.ndarray):
        if v.ndim == 0 or v.size == 1 and v.ndim == 0:
            v = float(v)
        else:
            return np.clip(np.nan_to_num(v.astype(float, copy=False).ravel(), nan=0.0,
                                         posinf=BIG, neginf=-BIG), -BIG, BIG)
    v = float(v)
    if v != v:
        return 0.0
    return min(BIG, max(-BIG, v))


def _arr(v: Value) -> np.ndarray:
    return np.asarray(v, dtype=float).ravel() if isinstance(v, np.ndarray) else np.asarray(float(v))


def _pair(a: Value, b: Value) -> tuple[Any, Any]:
    """Align two operands: scalars broadcast, vectors of unequal length are cut to the shorter."""
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.size != b.size:
        k = min(a.size, b.size)
        if a.size != 1 and b.size != 1:
            return a[:k], b[:k]
    return a, b


def _truth(v: Value) -> Value:
    return (np.asarray(v) != 0).astype(float) if isinstance(v, np.ndarray) else float(v != 0)


def holds(v: Value) -> bool:
    """Whether a condition's value holds: every element nonzero (NaN never holds)."""
    if type(v) is float:  # the common case, every tick of every conditioned atom
        return v != 0.0 and v == v
    a = np.asarray(v, dtype=float)
    return bool(a.size) and bool(np.all((a != 0) & ~np.isnan(a)))


def _div(a: Value, b: Value) -> Value:
    a, b = _pair(a, b)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        b = np.asarray(b, dtype=float)
        small = np.abs(b) < _EPS
        return np.where(small, 1.0, np.asarray(a, dtype=float) / np.where(small, 1.0, b))
    return 1.0 if abs(b) < _EPS else a / b


def _mod(a: Value, b: Value) -> Value:
    a, b = _pair(a, b)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        b = np.asarray(b, dtype=float)
        small = np.abs(b) < _EPS
        return np.where(small, 0.0, np.fmod(np.asarray(a, dtype=float), np.where(small, 1.0, b)))
    # np.fmod, not math.fmod: fmod(inf, b) is NaN (made 0 by `finite`), not a ValueError
    return 0.0 if abs(b) < _EPS else float(np.fmod(a, b))


def _pow(a: Value, b: Value) -> Value:
    if type(a) is float and type(b) is float:  # scalars: plain Python, same protection
        try:
            mag = abs(a) ** b
        except (OverflowError, ZeroDivisionError):
            mag = math.inf
        odd = math.isfinite(b) and b == int(b) and int(b) % 2 == 1
        return -mag if a < 0 and odd else mag
    a, b = _pair(a, b)
    a_ = np.asarray(a, dtype=float)
    b_ = np.asarray(b, dtype=float)
    mag = np.power(np.abs(a_), b_)
    odd = (np.floor(b_) == b_) & (np.fmod(b_, 2) != 0) & (a_ < 0)
    out = np.where(odd, -mag, mag)
    return out if out.ndim else float(out)


def _exp(x: Value) -> Value:
    return np.exp(np.clip(x, -745.0, math.log(BIG)))


def _log(x: Value) -> Value:
    ax = np.abs(x)
    return np.where(ax < _EPS, 0.0, np.log(np.where(ax < _EPS, 1.0, ax)))


def _reduce(fn: Callable[[np.ndarray], float]) -> Callable[[Value], Value]:
    def call(x: Value) -> Value:
        a = _arr(x)
        return float(fn(a)) if a.size else 0.0
    return call


def _index(v: Value, i: Value) -> Value:
    a = _arr(v)
    if a.ndim == 0:
        return float(a)
    if a.size == 0:
        return 0.0
    if isinstance(i, np.ndarray):  # a vector index: its first item (an empty one: 0)
        i = float(i.ravel()[0]) if i.size else 0.0
    k = int(np.clip(np.rint(finite(float(i))), 0, a.size - 1))
    return float(a[k])


def _vector(items: list[Value]) -> np.ndarray:
    return np.concatenate([_arr(x).reshape(-1) for x in items]) if items else np.zeros(0)


def _dist(a: Value, b: Value) -> Value:
    a, b = _pair(a, b)
    return float(np.linalg.norm(np.asarray(a, dtype=float) - np.asarray(b, dtype=float)))


def _dot(a: Value, b: Value) -> Value:
    a, b = _pair(a, b)
    return float(np.sum(np.asarray(a, dtype=float) * np.asarray(b, dtype=float)))


_UNARY_FUNCS: dict[str, Callable[[Value], Value]] = {
    "abs": np.abs, "sqrt": lambda x: np.sqrt(np.abs(x)), "exp": _exp, "log": _log,
    "tanh": np.tanh, "sigmoid": lambda x: 1.0 / (1.0 + _exp(-np.asarray(x, dtype=float))),
    "sin": np.sin, "cos": np.cos, "sign": np.sign,
    "sum": _reduce(np.sum), "mean": _reduce(np.mean), "norm": _reduce(np.linalg.norm),
    "min": _reduce(np.min), "max": _reduce(np.max),
}
_BINARY_FUNCS: dict[str, Callable[[Value, Value], Value]] = {
    "min": lambda a, b: np.minimum(*_pair(a, b)), "max": lambda a, b: np.maximum(*_pair(a, b)),
    "dot": _dot, "dist": _dist, "atan2": lambda a, b: np.arctan2(*_pair(a, b)),
}
def _align(*vs: Value) -> tuple[Any, ...]:
    """Like :func:`_pair` for any number of operands: vectors of unequal length (other than
    length one, which broadcasts) are cut to the shortest."""
    sizes = {v.size for v in vs if isinstance(v, np.ndarray) and v.size != 1}
    if len(sizes) < 2:
        return vs
    k = min(sizes)
    return tuple(v[:k] if isinstance(v, np.ndarray) and v.size != 1 else v for v in vs)


def _clip(x: Value, lo: Value, hi: Value) -> Value:
    x, lo, hi = _align(x, lo, hi)
    return np.clip(x, np.minimum(lo, hi), np.maximum(lo, hi))


def _select(c: Value, a: Value, b: Value) -> Value:
    c, a, b = _align(c, a, b)
    return np.where(np.asarray(c) != 0, a, b)


_TERNARY_FUNCS: dict[str, Callable[[Value, Value, Value], Value]] = {
    "clip": _clip,
    "select": _select,
}
def _scalar_fast(py: Callable[[float, float], Any], vec: Callable[..., Any]) -> Callable:
    """``py`` on two Python floats (the per-tick common case: no array round trip), the NumPy
    ``vec`` on anything else; both give the same value for floats."""
    def op(a: Value, b: Value) -> Value:
        if type(a) is float and type(b) is float:
            return py(a, b)
        return vec(*_pair(a, b))
    return op


_BINOPS: dict[str, Callable[[Value, Value], Value]] = {
    "+": _scalar_fast(lambda a, b: a + b, np.add),
    "-": _scalar_fast(lambda a, b: a - b, np.subtract),
    "*": _scalar_fast(lambda a, b: a * b, np.multiply), "/": _div, "%": _mod, "**": _pow,
    "<": lambda a, b: np.less(*_pair(a, b)) * 1.0, "<=": lambda a, b: np.less_equal(*_pair(a, b)) * 1.0,
    ">": lambda a, b: np.greater(*_pair(a, b)) * 1.0,
    ">=": lambda a, b: np.greater_equal(*_pair(a, b)) * 1.0,
    "==": lambda a, b: np.equal(*_pair(a, b)) * 1.0, "!=": lambda a, b: np.not_equal(*_pair(a, b)) * 1.0,
    "and": lambda a, b: np.logical_and(*_pair(_truth(a), _truth(b))) * 1.0,
    "or": lambda a, b: np.logical_or(*_pair(_truth(a), _truth(b))) * 1.0,
}


class ExpressionError(Exception):
    """An expression that cannot be compiled (unknown function or arity): the checker reports
    these as diagnostics before anything is compiled."""


def compile_expr(e: n.Expr) -> Compiled:
    """Compile ``e`` to a function of an environment (name -> value) returning a finite value.

    Unknown names evaluate to 0 (an input not yet written); the checker rejects names that are
    not in scope, so this only happens at run time before a first write."""
    inner = _compile(e)
    constants = {"pi": math.pi}

    def run(env: Env) -> Value:
        with np.errstate(all="ignore"):
            return finite(inner(_Scope(env, constants)))
    return run


class _Scope:
    __slots__ = ("env", "constants")

    def __init__(self, env: Env, constants: Mapping[str, float]) -> None:
        self.env = env
        self.constants = constants

    def get(self, name: str) -> Value:
        v = self.env.get(name)
        if v is None:
            v = self.constants.get(name, 0.0)
        return v


def _compile(e: n.Expr) -> Callable[[_Scope], Value]:
    if isinstance(e, n.Num):
        value = float(e.value)
        return lambda s: value
    if isinstance(e, n.Var):
        name = e.name
        return lambda s: s.get(name)
    if isinstance(e, n.Vector):
        parts = [_compile(x) for x in e.items]
        return lambda s: _vector([p(s) for p in parts])
    if isinstance(e, n.Index):
        target, index = _compile(e.target), _compile(e.index)
        return lambda s: _index(target(s), index(s))
    if isinstance(e, n.Unary):
        operand = _compile(e.operand)
        if e.op == "-":
            return lambda s: np.negative(operand(s))
        return lambda s: 1.0 - _truth(operand(s))
    if isinstance(e, n.Binary):
        fn = _BINOPS.get(e.op)
        if fn is None:
            raise ExpressionError(f"unknown operator {e.op!r}")
        left, right = _compile(e.left), _compile(e.right)
        return lambda s: fn(left(s), right(s))
    if isinstance(e, n.Call):
        spec = FUNCTIONS.get(e.func)
        if spec is None or len(e.args) not in spec.arities:
            raise ExpressionError(f"{e.func}/{len(e.args)} is not a function of the language")
        args = [_compile(a) for a in e.args]
        if len(args) == 1:
            f1, a0 = _UNARY_FUNCS[e.func], args[0]
            return lambda s: f1(a0(s))
        if len(args) == 2:
            f2, a0, a1 = _BINARY_FUNCS[e.func], args[0], args[1]
            return lambda s: f2(a0(s), a1(s))
        f3, a0, a1, a2 = _TERNARY_FUNCS[e.func], args[0], args[1], args[2]
        return lambda s: f3(a0(s), a1(s), a2(s))
    raise ExpressionError(f"not an expression: {type(e).__name__}")


def evaluate(e: n.Expr, env: Env | None = None) -> Value:
    """Compile and evaluate once (tests, tools); the interpreter keeps the compiled form."""
    return compile_expr(e)(env or {})


def names_used(e: n.Expr) -> set[str]:
    return {x.name for x in e.walk() if isinstance(x, n.Var)}
