"""The safe expression evaluator: protected operations (Koza-style), finiteness whatever the
inputs, vectors, clamped indexing, every function at every arity, Python's precedence on the
shared subset, and a property: any expression over bound names evaluates to a finite value. The
scalar fast path gives the NumPy path's values (bit for bit, but for `math`'s transcendental
functions) and never raises."""
from __future__ import annotations

import itertools
import math
import re
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from molc.dsl import nodes as n
from molc.dsl.expressions import (_CONSTANTS, _NOT_FLOAT, BIG, BINARY_OPS, FUNCTIONS,
                                  SCALAR_HELPERS, ExpressionError, _compile, _pow, _Scope,
                                  compile_expr, evaluate, finite, holds, scalar_source)
from molc.dsl.parser import parse

sys.path.insert(0, str(Path(__file__).resolve().parent))
import strategies as S  # noqa: E402

PROPERTY = settings(derandomize=True, deadline=None, database=None, max_examples=300,
                    suppress_health_check=[HealthCheck.too_slow])
NAN, INF = float("nan"), float("inf")


def E(text: str) -> n.Expr:
    """The expression of ``text``, as the parser builds it."""
    module = parse(f"actor a {{\n  atom e = expr {text} {{}}\n}}\n")
    return module.molecules[0].atoms[0].transfer.expr


def ev(text: str, **env):
    return evaluate(E(text), env)


def is_finite(v) -> bool:
    return bool(np.all(np.isfinite(np.asarray(v, dtype=float))))


def same(a, b) -> bool:
    return np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=1e-9,
                       atol=1e-12) and np.shape(np.asarray(a)) == np.shape(np.asarray(b))


# ---------------------------------------------------------------- protection

@pytest.mark.parametrize("text,env,want", [
    ("x / 0", {"x": 5.0}, 1.0),
    ("x / 0", {"x": -5.0}, 1.0),
    ("0 / 0", {}, 1.0),
    ("x / y", {"x": 3.0, "y": 1e-13}, 1.0),      # |divisor| below epsilon counts as zero
    ("x / y", {"x": 3.0, "y": 2.0}, 1.5),
    ("x % 0", {"x": 5.0}, 0.0),
    ("7 % 3", {}, 1.0),
    ("log(x)", {"x": -math.e}, 1.0),           # log |x|
    ("log(0)", {}, 0.0),
    ("log(x)", {"x": 1e-300}, 0.0),            # below epsilon: as log 0
    ("sqrt(x)", {"x": -4.0}, 2.0),             # sqrt |x|
    ("sqrt(0)", {}, 0.0),
    ("exp(1000)", {}, BIG),                    # saturates
    ("exp(-1000)", {}, 0.0),
    ("10 ** 400", {}, BIG),
    ("(-10) ** 401", {}, -BIG),
    ("x * x", {"x": 1e308}, BIG),
    ("-x * x", {"x": 1e308}, -BIG),
    ("x + 1", {"x": NAN}, 0.0),                # NaN -> 0
    ("x", {"x": INF}, BIG),
    ("x", {"x": -INF}, -BIG),
    ("x - x", {"x": INF}, 0.0),                # inf - inf is NaN -> 0
    ("0 * x", {"x": INF}, 0.0),
    ("(-8) ** (1 / 3)", {}, 2.0),              # non-integer power of a negative: of |x|
    ("(-2) ** 3", {}, -8.0),
    ("(-2) ** 2", {}, 4.0),
    ("0 ** -1", {}, BIG),
    ("sigmoid(-1000)", {}, 0.0),
    ("sigmoid(1000)", {}, 1.0),
])
def test_protected_operations(text, env, want):
    got = ev(text, **env)
    assert isinstance(got, float)
    assert math.isfinite(got)
    assert got == pytest.approx(want, rel=1e-9, abs=1e-12), text


@pytest.mark.parametrize("value", [NAN, INF, -INF, 1e308, -1e308, 0.0, -0.0, 5e-324])
@pytest.mark.parametrize("text", ["x / x", "x % x", "x ** x", "log(x)", "sqrt(x)", "exp(x)",
                                  "sigmoid(x)", "tanh(x)", "sin(x)", "cos(x)", "x * 1e308",
                                  "[x, 1][x]", "atan2(x, x)", "dist(x, -x)", "norm([x, x])",
                                  "mean([x, x])", "clip(x, -1, 1)", "select(x, x, 1)",
                                  "x < 1 and x > -1", "not x"])
def test_bad_inputs_give_finite_values(text, value):
    assert is_finite(ev(text, x=value))
    assert is_finite(ev(text, x=np.array([value, 1.0, value])))


def test_results_of_every_type_are_finite_and_plain():
    assert type(ev("1 + 2")) is float
    v = ev("[1, 2] * 2")
    assert isinstance(v, np.ndarray) and v.dtype == float and same(v, [2.0, 4.0])


# ---------------------------------------------------------------- vectors and indexing

@pytest.mark.parametrize("text,env,want", [
    ("[1, 2] + [3, 4]", {}, [4, 6]),
    ("[1, 2, 3] + [1, 2]", {}, [2, 4]),            # unequal lengths: cut to the shorter
    ("v * 2", {"v": np.array([1.0, -2.0])}, [2, -4]),
    ("2 - v", {"v": np.array([1.0, -2.0])}, [1, 4]),
    ("v / [0, 2]", {"v": np.array([1.0, 4.0])}, [1, 2]),   # elementwise protection
    ("v % [0, 3]", {"v": np.array([1.0, 4.0])}, [0, 1]),
    ("-v", {"v": np.array([1.0, -2.0])}, [-1, 2]),
    ("v < 0", {"v": np.array([1.0, -2.0])}, [0, 1]),
    ("v and [1, 0]", {"v": np.array([1.0, 1.0])}, [1, 0]),
    ("not v", {"v": np.array([0.0, 3.0])}, [1, 0]),
    ("[v, 7]", {"v": np.array([1.0, 2.0])}, [1, 2, 7]),     # vectors concatenate
    ("min(v, 0)", {"v": np.array([1.0, -2.0])}, [0, -2]),
    ("max(v, [0, 5])", {"v": np.array([1.0, -2.0])}, [1, 5]),
    ("clip(v, 1, -1)", {"v": np.array([3.0, -3.0, 0.5])}, [1, -1, 0.5]),  # bounds in any order
    ("select(v > 0, v, 0)", {"v": np.array([3.0, -3.0])}, [3, 0]),
    ("abs(v)", {"v": np.array([3.0, -3.0])}, [3, 3]),
    ("v ** 2", {"v": np.array([3.0, -3.0])}, [9, 9]),
])
def test_vector_operations(text, env, want):
    assert same(ev(text, **env), np.array(want, dtype=float)), text


@pytest.mark.parametrize("text,env,want", [
    ("sum(v)", {"v": np.array([1.0, 2.0, 3.0])}, 6.0),
    ("mean(v)", {"v": np.array([1.0, 2.0, 3.0])}, 2.0),
    ("min(v)", {"v": np.array([1.0, -2.0, 3.0])}, -2.0),
    ("max(v)", {"v": np.array([1.0, -2.0, 3.0])}, 3.0),
    ("norm([3, 4])", {}, 5.0),
    ("dot([1, 2], [3, 4])", {}, 11.0),
    ("dist([0, 0], [3, 4])", {}, 5.0),
    ("sum([])", {}, 0.0),                          # empty reductions are 0
    ("mean([])", {}, 0.0),
    ("max([])", {}, 0.0),
    ("norm([])", {}, 0.0),
    ("sum(5)", {}, 5.0),                           # a scalar is a vector of one
])
def test_reductions(text, env, want):
    assert ev(text, **env) == pytest.approx(want)


@pytest.mark.parametrize("index,want", [(0, 10.0), (1, 20.0), (2, 30.0), (-1, 10.0),
                                        (-1e9, 10.0), (3, 30.0), (1e9, 30.0), (1.4, 20.0),
                                        (1.6, 30.0), (NAN, 10.0), (INF, 30.0), (-INF, 10.0)])
def test_indexing_clamps(index, want):
    assert ev("v[i]", v=np.array([10.0, 20.0, 30.0]), i=index) == want


def test_indexing_edge_cases():
    assert ev("x[5]", x=7.0) == 7.0                         # a scalar indexes to itself
    assert ev("[][0]") == 0.0                               # an empty vector gives 0
    assert ev("v[[2, 0]]", v=np.array([1.0, 2.0, 3.0])) == 3.0  # a vector index: its first item
    assert ev("v[i]", v=np.array([1.0, 2.0]), i=np.zeros(0)) == 1.0
    assert ev("[1, 2, 3][1][0]") == 2.0


# ---------------------------------------------------------------- every function, every arity

SAMPLE_ARGS = [0.0, -1.5, 2.0, 1e300, -1e300, NAN, INF, np.array([1.0, -2.0, 3.0]), np.zeros(0),
               np.array([NAN, INF])]


@pytest.mark.parametrize("name,arity", [(f.name, k) for f in FUNCTIONS.values()
                                        for k in f.arities])
def test_every_function_at_every_arity(name, arity):
    args = ", ".join(f"a{i}" for i in range(arity))
    compiled = compile_expr(E(f"{name}({args})"))
    rng = np.random.default_rng(len(name) * 10 + arity)
    for trial in range(40):
        env = {f"a{i}": SAMPLE_ARGS[int(rng.integers(len(SAMPLE_ARGS)))] for i in range(arity)}
        out = compiled(env)
        assert is_finite(out), (name, env, out)
    wrong = [k for k in range(4) if k not in FUNCTIONS[name].arities][0]
    with pytest.raises(ExpressionError):
        compile_expr(n.Call(name, tuple(n.Num(1.0) for _ in range(wrong))))


@pytest.mark.parametrize("text,want", [
    ("abs(-2)", 2.0), ("sqrt(9)", 3.0), ("exp(0)", 1.0), ("log(1)", 0.0), ("tanh(0)", 0.0),
    ("sigmoid(0)", 0.5), ("sin(0)", 0.0), ("cos(0)", 1.0), ("sign(-3)", -1.0), ("sign(0)", 0.0),
    ("min(3, 2)", 2.0), ("max(3, 2)", 3.0), ("min(4)", 4.0), ("clip(5, 0, 1)", 1.0),
    ("atan2(1, 1)", math.pi / 4), ("select(0, 1, 2)", 2.0), ("select(1, 1, 2)", 1.0),
    ("pi", math.pi), ("t", 0.0),
])
def test_function_values(text, want):
    assert ev(text) == pytest.approx(want)


def test_function_table_is_complete():
    """Every function has a doc and arities the evaluator implements."""
    for f in FUNCTIONS.values():
        assert f.doc and f.arities and all(1 <= k <= 3 for k in f.arities)
    with pytest.raises(ExpressionError):
        compile_expr(n.Call("system", (n.Num(1.0),)))


def test_unbound_names_are_zero_and_conditions_hold_elementwise():
    assert ev("nobody + 1") == 1.0
    assert holds(ev("x > 0", x=np.array([1.0, 2.0])))
    assert not holds(ev("x > 0", x=np.array([1.0, -2.0])))
    assert not holds(np.zeros(0)) and not holds(NAN)


# ---------------------------------------------------------------- Python's precedence

@st.composite
def python_arithmetic(draw, depth: int = 0) -> str:
    """Text over small ints, + - * ** and unary minus, sometimes parenthesised, written as
    Python would read it (so its precedence decides the structure)."""
    def operand() -> str:
        if depth < 2 and draw(st.integers(0, 4)) == 0:
            return "(" + draw(python_arithmetic(depth + 1)) + ")"
        text = str(draw(st.integers(0, 4)))
        return "-" * draw(st.integers(0, 2)) + text
    parts = [operand()]
    powers = 0
    for _ in range(draw(st.integers(0, 4))):
        op = draw(st.sampled_from(["+", "-", "*", "**"]))
        if op == "**":
            powers += 1
            if powers > 2:
                op = "*"
        # an exponent is a plain small number, so that Python never computes a giant power
        right = "-" * draw(st.integers(0, 1)) + str(draw(st.integers(0, 3))) if op == "**" \
            else operand()
        parts += [op, right]
    return " ".join(parts)


@settings(PROPERTY, max_examples=400)
@given(python_arithmetic())
def test_precedence_matches_python(text):
    try:
        want = eval(compile(text, "<arith>", "eval"), {"__builtins__": {}}, {})  # our own text
    except (ZeroDivisionError, OverflowError):
        assume(False)
    assume(not isinstance(want, complex) and abs(want) < 1e12)
    got = ev(text)
    assert got == pytest.approx(float(want), rel=1e-9, abs=1e-9), text


@pytest.mark.parametrize("text", ["-2 ** 2", "2 ** -1", "2 ** 3 ** 2", "-2 * 3 ** 2", "2 - 3 - 4",
                                  "2 * 3 + 4 * 5", "(2 + 3) * 4", "- - 3", "2 ** -2 ** 2",
                                  "1 - -1", "3 * -2", "1 + 2 < 4", "not 1 == 2", "1 < 2 and 3 > 4",
                                  "0 or 2 > 1", "not 0 and 1"])
def test_precedence_examples(text):
    want = eval(compile(text, "<example>", "eval"), {"__builtins__": {}}, {})
    assert ev(text) == pytest.approx(float(want))


# ---------------------------------------------------------------- the property

NAMES = ["x", "y", "v", "w", "e"]
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4).map(
        lambda xs: np.array(xs, dtype=float)),
)


@settings(PROPERTY, max_examples=500)
@given(S.exprs(st.sampled_from(NAMES + ["t", "pi", "unbound"]), valid_calls=True,
               max_leaves=16), st.fixed_dictionaries({k: VALUES for k in NAMES}))
def test_any_expression_evaluates_to_a_finite_value(e, env):
    out = evaluate(e, env)
    assert isinstance(out, (float, np.ndarray))
    assert is_finite(out), (e, env, out)
    if isinstance(out, np.ndarray):
        assert out.ndim == 1 and out.dtype == float
    holds(out)  # a condition's value is always decidable


@settings(PROPERTY, max_examples=200)
@given(S.exprs(st.sampled_from(NAMES), valid_calls=True, max_leaves=12))
def test_evaluation_is_deterministic_and_pure(e):
    env = {"x": 1.5, "y": np.array([1.0, 2.0]), "v": -3.0, "w": 0.0, "e": np.array([NAN])}
    copy = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in env.items()}
    a, b = evaluate(e, env), evaluate(e, env)
    assert same(a, b) or (np.size(a) == np.size(b) == 0)
    for k in env:  # the environment is not written to
        assert np.array_equal(np.asarray(env[k]), np.asarray(copy[k]), equal_nan=True)


# ---------------------------------------------------------------- the scalar fast path

#: functions where the fast path uses `math`, which may differ from NumPy by an ulp
INEXACT = {"exp", "log", "tanh", "sigmoid", "sin", "cos", "atan2"}
EDGES = [0.0, -0.0, 5e-324, -1e-13, 1e-12, -1.5, 2.0, 3.0, 1e308, -1e308, INF, -INF, NAN]
OPERATIONS = ([f"a0 {op} a1" for op in BINARY_OPS] + ["-a0", "not a0", "a0[a1]"]
              + [f"{f.name}({', '.join(f'a{i}' for i in range(k))})" for f in FUNCTIONS.values()
                 for k in f.arities])


def numpy_path(e: n.Expr, env):
    """What a compiled expression computes when its fast path declines."""
    with np.errstate(all="ignore"):
        return finite(_compile(e)(_Scope(env, _CONSTANTS)))


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


def assert_fast_agrees(e: n.Expr, env) -> None:
    """The fast path gives a float, bit for bit the NumPy path's (within 1e-12 where `math`)."""
    got, want = compile_expr(e).fast(env), numpy_path(e, env)
    assert type(got) is float and type(want) is float, (e, env, got, want)
    if any(isinstance(x, n.Call) and x.func in INEXACT for x in e.walk()):
        assert got == want or math.isclose(got, want, rel_tol=1e-12), (e, env, got, want)
    else:
        assert bits(got) == bits(want), (e, env, got, want)


@pytest.mark.parametrize("text", OPERATIONS)
def test_fast_path_of_every_operation_on_edge_values(text):
    arity = len(set(re.findall(r"a\d", text)))
    e = E(text)
    for values in itertools.product(EDGES, repeat=arity):
        assert_fast_agrees(e, {f"a{i}": v for i, v in enumerate(values)})


@pytest.mark.parametrize("text", OPERATIONS)
def test_powers_agree_whatever_the_operands_types(text):
    """`**` of NumPy scalars and 0-d arrays (negated names, `select`) powers as Python floats do
    (np.power may differ by an ulp, and signed an infinite power of a negative base as odd):
    the fast path and the NumPy path agree, with the operands in any of those forms."""
    negated = re.sub(r"a(\d)", r"(-b\1)", text)
    for base in (text, negated):
        for e in (E(f"({base}) ** w"), E(f"w ** ({base})")):
            for a0, w in itertools.product(EDGES, [INF, -INF, 0.5, 3.0, -1.5]):
                env = {"a0": a0, "a1": 2.0, "a2": -1.5, "w": w}
                env.update({f"b{i}": -env[f"a{i}"] for i in range(3)})
                assert_fast_agrees(e, env)


def test_pow_of_a_numpy_scalar_is_the_pow_of_its_float():
    for a, b in itertools.product([-2.0, -0.5, 0.0, 3.0, INF], [INF, -INF, 2.0, 0.5, 1e308]):
        want = _pow(a, b)
        for form in (np.float64(a), np.array(a)):
            got = _pow(form, b)
            assert type(got) is float and bits(got) == bits(want), (a, b)


FAST_VALUES = st.one_of(st.sampled_from(EDGES), st.floats(allow_nan=True, allow_infinity=True))


@settings(PROPERTY, max_examples=500)
@given(S.exprs(st.sampled_from(NAMES + ["t", "pi", "unbound"]), valid_calls=True,
               max_leaves=16), st.fixed_dictionaries({k: FAST_VALUES for k in NAMES}))
def test_fast_path_agrees_with_the_numpy_path(e, env):
    if compile_expr(e).fast is None:  # only a vector has no scalar meaning
        assert any(isinstance(x, n.Vector) for x in e.walk())
    else:
        assert_fast_agrees(e, env)


def test_float_names_take_the_fast_path_anything_else_the_numpy_path():
    run = compile_expr(E("(time * 100 + 0.5) % 20 < 1"))
    assert run.fast({"time": 0.37}) == 0.0 and run.fast({}) == 1.0
    for value in (np.array([0.37, 0.0]), np.float64(0.37), 1, True):
        assert run.fast({"time": value}) is _NOT_FLOAT
    assert same(run({"time": np.array([0.37, 0.0])}), [0.0, 1.0])
    assert run({"time": 1}) == 1.0 and run({"time": np.float64(0.37)}) == 0.0
    assert compile_expr(E("[x, 1] * 2")).fast is None
    assert compile_expr(E("sum([x, 1])")).fast is None
    assert compile_expr(E("x[[1, 2]]")).fast({"x": 3.0}) == 3.0  # the index does not matter


def test_a_name_holding_an_array_gets_the_numpy_result():
    e = E("(actual - predicted) ** 2")
    env = {"actual": np.array([1.0, 3.0]), "predicted": 0.5}
    assert same(compile_expr(e)(env), np.array([0.25, 6.25]))
    assert same(compile_expr(e)(env), numpy_path(e, env))
    assert compile_expr(e)({"actual": 1.0, "predicted": 0.5}) == 0.25


def test_fast_path_reads_names_and_numbers_as_data_only():
    """A name is only ever a string for ``env.get``, a number only a float: nothing of the
    tree is run as code, whatever it holds."""
    name = "x') + __import__('os').getpid() + env.get('y"
    run = compile_expr(n.Binary("+", n.Var(name), n.Num(1.0)))
    assert run.fast({}) == 1.0 and run.fast({name: 2.0}) == 3.0
    literals = [compile_expr(n.Num(v)).fast({}) for v in (INF, -INF, NAN, -0.0)]
    assert [bits(v) for v in literals] == [bits(v) for v in (BIG, -BIG, 0.0, -0.0)]
    assert compile_expr(n.Var("pi")).fast({}) == math.pi


@settings(PROPERTY, max_examples=300)
@given(S.exprs(st.sampled_from(NAMES + ["t", "pi", "unbound"]), valid_calls=True,
               max_leaves=16), st.fixed_dictionaries({k: FAST_VALUES for k in NAMES}))
def test_scalar_source_computes_what_compile_expr_does(e, env):
    """The code generators' form (the interpreter inlines conditions with it): bound names are
    the caller's locals, the rest constants or 0."""
    src = scalar_source(e, {k: f"local_{k}" for k in NAMES}, "q")
    if src is None:
        assert any(isinstance(x, n.Vector) for x in e.walk())
        return
    lines, result = src
    scope = {f"local_{k}": v for k, v in env.items()}
    exec("\n".join(lines), {"__builtins__": {}, **SCALAR_HELPERS}, scope)
    got, want = scope[result], compile_expr(e)(env)
    assert bits(got) == bits(want) or math.isclose(got, want, rel_tol=1e-12), (e, env)
