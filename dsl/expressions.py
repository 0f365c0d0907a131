"""The expression language's functions and its safe evaluator.

Expressions in ``expr`` atoms and activation conditions are compiled to nested Python closures
over NumPy: no attribute access, no way out of the table below. Every operation is *protected* in
the manner of genetic programming (Koza 1992): division by zero yields 1, ``log`` and ``sqrt`` act
on ``|x|`` (``log 0`` = 0), powers and ``exp`` cannot overflow, and every result is made finite
(NaN -> 0, overflow -> ±``BIG``). So a mutant expression can be wrong, never fatal.

For the per-tick common case, every name holding a Python float, each expression also gets a
*scalar fast path*: Python source that this module writes from the syntax tree and compiles with
``compile``/``exec``, without builtins. Nothing of the molecule's text is evaluated as code: a name
appears only as the ``repr`` of a string in ``env.get(...)``, a number only as the ``repr`` of a
float (or a named constant for inf and NaN), and operators and functions only as Python operators
or calls of this module's helpers. Its values are the NumPy path's, bit for bit (``exp``, ``log``,
``tanh``, ``sigmoid``, ``sin``, ``cos`` and ``atan2`` are ``math``'s and may differ in the last
place); whenever a name holds anything else (an array, an int, ``np.float64``) the NumPy path runs.
A vector literal of such scalars (``[pitch, roll, elbow]``) gets one too, made of its items' fast
paths, when none of them calls one of those ``math`` functions: it is then the NumPy path's
vector bit for bit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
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
        elif v.ndim == 1 and v.dtype == np.float64 and 0 < v.size <= 8 and \
                all(-BIG <= x <= BIG for x in v.tolist()):
            return v.copy()  # what the clipping below gives a short finite in-range vector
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


def _scalar_like(v: Value) -> bool:
    return isinstance(v, (int, np.generic)) or isinstance(v, np.ndarray) and v.ndim == 0


def _pow(a: Value, b: Value) -> Value:
    if type(a) is not float and _scalar_like(a):  # a NumPy scalar powers as a float does
        a = float(a)
    if type(b) is not float and _scalar_like(b):
        b = float(b)
    if type(a) is float and type(b) is float:  # scalars: plain Python, same protection
        try:
            mag = abs(a) ** b
        except (OverflowError, ZeroDivisionError):
            mag = math.inf
        odd = a < 0 and math.isfinite(b) and b == int(b) and int(b) % 2 == 1
        return -mag if odd else mag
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
    if items and all(type(x) is float for x in items):  # scalars (the usual case): one array
        return np.array(items)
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
    not in scope, so this only happens at run time before a first write. The function's ``fast``
    is the scalar fast path it tries first (None if ``e`` has none, e.g. it holds a vector); a
    vector literal of such scalars, e.g. ``[pitch, roll, elbow]``, has one of its own."""
    inner = _compile(e)
    fast = _fast_path(e)
    quick = fast or _vector_fast_path(e)

    def run(env: Env) -> Value:
        if quick is not None:
            v = quick(env)
            if v is not _NOT_FLOAT:
                return v
        with np.errstate(all="ignore"):
            return finite(inner(_Scope(env, _CONSTANTS)))
    run.fast = fast  # type: ignore[attr-defined]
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


# ---------------------------------------------------------------- the scalar fast path

_CONSTANTS: dict[str, float] = {"pi": math.pi}
_NOT_FLOAT = object()  # a fast path's answer when a name holds no Python float
_LOG_BIG = math.log(BIG)


def _exp_f(x: float) -> float:
    """``_exp`` of a float: the same clip (NaN stays NaN), then ``math.exp``."""
    return math.exp(-745.0 if x < -745.0 else _LOG_BIG if x > _LOG_BIG else x)


def _clip_f(x: float, lo: float, hi: float) -> float:
    """``_clip`` of floats: NaN anywhere gives NaN, and a bound is taken only when strictly
    passed (which decides the sign of a zero result), as np.clip does."""
    lo, hi = (lo if lo < hi or lo != lo else hi), (lo if lo > hi or lo != lo else hi)
    if x != x or lo != lo:  # a NaN bound made both NaN
        return math.nan
    x = lo if x < lo else x
    return hi if x > hi else x


#: all the generated code can name: it runs with no builtins
_HELPERS: dict[str, Any] = {
    "_NO": _NOT_FLOAT, "_INF": math.inf, "_NAN": math.nan, "_type": type, "_float": float,
    "_abs": abs, "_sqrt": math.sqrt, "_log": math.log, "_tanh": math.tanh, "_sin": math.sin,
    "_cos": math.cos, "_atan2": math.atan2, "_fmod": math.fmod, "_exp": _exp_f, "_pow": _pow,
    "_clip": _clip_f, "_array": np.array,
}
#: the functions whose fast path (``math``) may differ from NumPy's in the last place
INEXACT = frozenset({"exp", "log", "tanh", "sigmoid", "sin", "cos", "atan2"})
#: the namespace :func:`scalar_source`'s code needs (every name starts with an underscore)
SCALAR_HELPERS = _HELPERS
_E = repr(_EPS)
_COMPARE = "1.0 if {0} %s {1} else 0.0"
# Each operation as a Python expression of its operands' locals {0} {1} {2}
_FAST_UNARY: dict[str, str] = {
    "-": "-{0}", "not": "0.0 if {0} != 0.0 else 1.0",  # truth is != 0
}
_FAST_BINARY: dict[str, str] = {
    "+": "{0} + {1}", "-": "{0} - {1}", "*": "{0} * {1}",
    "/": f"1.0 if -{_E} < {{1}} < {_E} else {{0}} / {{1}}",
    # np.fmod: math.fmod(inf, b) raises where np.fmod gives NaN
    "%": f"0.0 if -{_E} < {{1}} < {_E} else _fmod({{0}}, {{1}}) if {{0}} - {{0}} == 0.0 else _NAN",
    "**": "_pow({0}, {1})",
    **{op: _COMPARE % op for op in COMPARISON_OPS},
    "and": "1.0 if {0} != 0.0 and {1} != 0.0 else 0.0",  # NaN holds
    "or": "1.0 if {0} != 0.0 or {1} != 0.0 else 0.0",
}
_FAST_CALLS: dict[tuple[str, int], str] = {
    ("abs", 1): "_abs({0})", ("sqrt", 1): "_sqrt(_abs({0}))",
    ("exp", 1): "_exp({0})", ("tanh", 1): "_tanh({0})",
    ("log", 1): f"0.0 if -{_E} < {{0}} < {_E} else _log(_abs({{0}}))",
    ("sigmoid", 1): "1.0 / (1.0 + _exp(-{0}))",
    # math.sin(inf) raises; x - x is 0.0 exactly when x is finite (the cheapest test of it)
    ("sin", 1): "_sin({0}) if {0} - {0} == 0.0 else _NAN",
    ("cos", 1): "_cos({0}) if {0} - {0} == 0.0 else _NAN",
    ("sign", 1): "1.0 if {0} > 0.0 else -1.0 if {0} < 0.0 else 0.0 if {0} == 0.0 else {0}",
    # reductions of a scalar: np.sum adds to +0.0 (sum(-0.0) is 0.0), np.linalg.norm is sqrt(x.x)
    ("min", 1): "{0}", ("max", 1): "{0}",
    ("sum", 1): "{0} + 0.0", ("mean", 1): "{0} + 0.0",
    ("norm", 1): "_sqrt({0} * {0})", ("dot", 2): "{0} * {1} + 0.0",
    ("dist", 2): "_sqrt(({0} - {1}) * ({0} - {1}))",
    # np.minimum/np.maximum: NaN wins, and of equal values (0.0, -0.0) the second
    ("min", 2): "{0} if {0} < {1} or {0} != {0} else {1}",
    ("max", 2): "{0} if {0} > {1} or {0} != {0} else {1}",
    ("atan2", 2): "_atan2({0}, {1})", ("clip", 3): "_clip({0}, {1}, {2})",
    ("select", 3): "{1} if {0} != 0.0 else {2}",
}


#: "/" and "%" by a constant: (the value when it is within _EPS of 0, the value otherwise)
_BY_CONSTANT: dict[str, tuple[str, str]] = {
    "/": ("1.0", "{0} / {1}"),
    "%": ("0.0", "_fmod({0}, {1}) if {0} - {0} == 0.0 else _NAN"),
}


class _NoFastPath(Exception):
    """The expression has no scalar meaning (it builds a vector)."""


class _Writer:
    """The lines of one fast path: each name read once at the top, then a local per node. With
    ``bind`` (name -> a local of the caller's code holding a float) nothing is read: a bound
    name is its local, any other name its constant (or 0.0), as ``env.get`` would find it."""

    def __init__(self, prefix: str = "", bind: Mapping[str, str] | None = None) -> None:
        self.head: list[str] = []
        self.body: list[str] = []
        self.locals: dict[str, str] = {}
        self.prefix, self.bind = prefix, bind

    def var(self, name: str) -> str:
        if type(name) is not str:
            raise _NoFastPath
        if self.bind is not None:
            return self.bind.get(name) or _literal(_CONSTANTS.get(name, 0.0))
        if name not in self.locals:
            v = self.locals[name] = f"v{len(self.locals)}"
            self.head += [f"{v} = env.get({name!r})",
                          f"if {v} is None: {v} = {_literal(_CONSTANTS.get(name, 0.0))}",
                          f"if _type({v}) is not _float: return _NO"]
        return self.locals[name]

    def emit(self, template: str, operands: list[str]) -> str:
        t = f"{self.prefix}t{len(self.body)}"
        self.body.append(f"{t} = " + template.format(*operands))
        return t


def _literal(x: float) -> str:
    """A float as Python source that reads back as exactly it."""
    if x != x:
        return "_NAN"
    if math.isinf(x):
        return "_INF" if x > 0 else "(-_INF)"
    return f"({x!r})"


def _write(e: n.Expr, w: _Writer) -> str:
    """The local (or literal) holding ``e``'s value."""
    if isinstance(e, n.Num):
        return _literal(float(e.value))
    if isinstance(e, n.Var):
        return w.var(e.name)
    if isinstance(e, n.Index):  # `_index` of a scalar is the scalar, whatever the index
        return _write(e.target, w)
    if isinstance(e, n.Unary):
        template, args = _FAST_UNARY[e.op], (e.operand,)
    elif isinstance(e, n.Binary):
        template, args = _FAST_BINARY[e.op], (e.left, e.right)
        if e.op in _BY_CONSTANT and isinstance(e.right, n.Num):  # the guard on the divisor
            near_zero, otherwise = _BY_CONSTANT[e.op]      # decided here, not every tick
            d = float(e.right.value)
            template = near_zero if -_EPS < d < _EPS else otherwise
    elif isinstance(e, n.Call):
        template, args = _FAST_CALLS[e.func, len(e.args)], tuple(e.args)
    else:
        raise _NoFastPath  # a vector
    return w.emit(template, [_write(x, w) for x in args])


def _finite_source(x: str) -> str:
    """``finite`` of the float local ``x``, as a Python expression."""
    big = repr(BIG)
    return f"0.0 if {x} != {x} else {big} if {x} > {big} else -{big} if {x} < -{big} else {x}"


def scalar_source(e: n.Expr, bind: Mapping[str, str], prefix: str
                  ) -> tuple[list[str], str] | None:
    """For code generators (the interpreter inlines activation conditions in its tick code):
    lines of Python computing ``e``, made finite, from the Python floats in the locals that
    ``bind`` names (expression name -> local; other names read as constants or 0.0), and the
    local that holds the result; temporaries start with ``prefix``; the code needs
    :data:`SCALAR_HELPERS` in its namespace. It equals ``compile_expr(e)`` on those floats.
    None if ``e`` has no scalar form (it builds a vector)."""
    w = _Writer(prefix, bind)
    try:
        result = _write(e, w)
    except _NoFastPath:
        return None
    if _is_truth(e):  # 0.0 or 1.0: finite already
        return list(w.body), result
    r = f"{prefix}r"
    return [*w.body, f"{r} = {result}", f"{r} = {_finite_source(r)}"], r


def _is_truth(e: n.Expr) -> bool:
    """Whether ``e``'s fast path value is always 0.0 or 1.0 (a comparison or a logical op)."""
    return isinstance(e, n.Binary) and (e.op in COMPARISON_OPS or e.op in ("and", "or")) or \
        isinstance(e, n.Unary) and e.op == "not"


def _fast_path(e: n.Expr) -> Callable[[Env], Any] | None:
    """The scalar fast path of ``e``: its value, made finite, when every name it reads holds a
    Python float (or nothing); ``_NOT_FLOAT`` otherwise. None if ``e`` has no scalar meaning."""
    w = _Writer()
    try:
        result = _write(e, w)
    except _NoFastPath:
        return None
    lines = ["def fast(env):", *("    " + line for line in w.head + w.body),
             f"    r = {result}", f"    return {_finite_source('r')}"]
    return _build("\n".join(lines))


def _vector_fast_path(e: n.Expr) -> Callable[[Env], Any] | None:
    """The fast path of a vector literal whose items all have a scalar fast path that is the
    NumPy path's bit for bit (no function of :data:`INEXACT`): each item made finite (what
    ``finite`` of the NumPy path's vector does elementwise), as one array; ``_NOT_FLOAT`` when
    a name holds no Python float. None for anything else."""
    if not isinstance(e, n.Vector) or not e.items or any(
            isinstance(x, n.Call) and x.func in INEXACT for x in e.walk()):
        return None
    w = _Writer()
    try:
        items = [_write(x, w) for x in e.items]
    except _NoFastPath:  # a vector inside
        return None
    lines = ["def fast(env):", *("    " + line for line in w.head + w.body)]
    for i, x in enumerate(items):
        lines += [f"    r{i} = {x}", f"    r{i} = {_finite_source(f'r{i}')}"]
    # (a tuple: NumPy reads one faster than a list)
    lines.append(f"    return _array(({''.join(f'r{i}, ' for i in range(len(items)))}))")
    return _build("\n".join(lines))


@lru_cache(maxsize=4096)
def _build(source: str) -> Callable[[Env], Any]:
    """Compile generated source (GP populations share many expressions, hence the cache)."""
    namespace: dict[str, Any] = {"__builtins__": {}, **_HELPERS}
    exec(compile(source, "<molc fast path>", "exec"), namespace)
    return namespace["fast"]


def evaluate(e: n.Expr, env: Env | None = None) -> Value:
    """Compile and evaluate once (tests, tools); the interpreter keeps the compiled form."""
    return compile_expr(e)(env or {})


def names_used(e: n.Expr) -> set[str]:
    return {x.name for x in e.walk() if isinstance(x, n.Var)}
