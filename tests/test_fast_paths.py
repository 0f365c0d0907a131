"""The per-tick fast paths of the embedded default's atoms give bit for bit what the general
paths give (issue 10: cheaper generations, not different ones): each fast path is compared with
the path the same values take in another form (a list, a wider vector, a NumPy scalar) or with
the NumPy evaluation, on random streams with NaN, inf, signed zeros, subnormals and huge values.
"""
from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from molc.dsl import nodes as n
from molc.dsl.expressions import (_CONSTANTS, _NOT_FLOAT, BIG, BINARY_OPS, FUNCTIONS, INEXACT,
                                  _compile, _Scope, _vector_fast_path, compile_expr, finite)
from molc.dsl.parser import parse
from molc.stdlib_atoms import standard_registry

sys.path.insert(0, str(Path(__file__).resolve().parent))
import strategies as S  # noqa: E402

PROPERTY = settings(derandomize=True, deadline=None, database=None, max_examples=200,
                    suppress_health_check=[HealthCheck.too_slow])
R = standard_registry(plugins=False)
NAN, INF = float("nan"), float("inf")
EDGES = [0.0, -0.0, 5e-324, -1e-13, 1e-12, -1.5, 2.0, 1e12, -1e12, 1e13, 1e308, INF, -INF, NAN]
FLOATS = st.one_of(st.sampled_from(EDGES), st.sampled_from([NAN, INF, -INF, -0.0]),
                   st.floats(allow_nan=True, allow_infinity=True), st.floats(-3.0, 3.0))
NAMES = ["x", "y", "z"]


def bits(v) -> bytes:
    """A value's type, shape and bytes: equal only when bit for bit the same."""
    a = np.asarray(v)
    return type(v).__name__.encode() + str(a.shape).encode() + a.astype(np.float64).tobytes()


def atom(name: str, **params):
    cls = R[name]
    return cls(cls.with_defaults(params), np.random.default_rng(0))


# ---------------------------------------------------------------- a vector literal of scalars

def numpy_path(e: n.Expr, env):
    """What a compiled expression computes when no fast path answers."""
    with np.errstate(all="ignore"):
        return finite(_compile(e)(_Scope(env, _CONSTANTS)))


def exact(e: n.Expr) -> bool:
    return not any(isinstance(x, n.Call) and x.func in INEXACT for x in e.walk())


@PROPERTY
@given(st.lists(S.exprs(st.sampled_from(NAMES + ["t", "pi", "unbound"]), valid_calls=True,
                        max_leaves=8), min_size=1, max_size=10),
       st.fixed_dictionaries({k: FLOATS for k in NAMES}))
def test_a_vector_literal_of_floats_is_the_numpy_path_bit_for_bit(items, env):
    e = n.Vector(tuple(items))
    got, want = compile_expr(e)(env), numpy_path(e, env)
    assert bits(got) == bits(want), (e, env, got, want)
    path = _vector_fast_path(e)
    if exact(e) and not any(isinstance(x, n.Vector) for x in e.walk() if x is not e):
        assert path is not None and path(env) is not _NOT_FLOAT  # it answered


def test_a_vector_literal_of_every_exact_operation_on_edge_values():
    """Every operation whose fast path is exact, as the items of one vector literal, on every
    pair of edge values (NaN, infinities, signed zeros, subnormals, values past BIG)."""
    ops = ([f"a0 {op} a1" for op in BINARY_OPS] + ["-a0", "not a0", "a0[a1]", "a1"]
           + [f"{f.name}({', '.join(f'a{i % 2}' for i in range(k))})"
              for f in FUNCTIONS.values() if f.name not in INEXACT for k in f.arities])
    module = parse(f"actor a {{\n  atom e = expr [{', '.join(ops)}] {{}}\n}}\n")
    e = module.molecules[0].atoms[0].transfer.expr
    assert isinstance(e, n.Vector) and len(e.items) == len(ops) and _vector_fast_path(e)
    for a0, a1 in itertools.product(EDGES, repeat=2):
        env = {"a0": a0, "a1": a1}
        got = compile_expr(e)(env)
        assert bits(got) == bits(numpy_path(e, env)) and np.all(np.abs(got) <= BIG), env


@pytest.mark.parametrize("other", [np.float64(0.5), np.array([1.0, NAN]), 1, np.array(2.0)])
def test_a_vector_literal_with_a_name_not_a_float_takes_the_numpy_path(other):
    e = n.Vector((n.Var("x"), n.Binary("*", n.Var("y"), n.Num(2.0)), n.Num(INF)))
    env = {"x": -0.0, "y": other}
    assert _vector_fast_path(e)(env) is _NOT_FLOAT
    assert bits(compile_expr(e)(env)) == bits(numpy_path(e, env))


# ---------------------------------------------------------------- compression progress

STREAM = st.lists(FLOATS, min_size=1, max_size=120)


@PROPERTY
@given(STREAM, st.sampled_from([2, 16, 256]))
def test_compression_bins_a_float_as_the_array_path_bins_each_component(xs, bins):
    """A 1-wide series binned in Python floats gives every tick the cell the array path gives
    each component of [x, x] (the array path is the former one, kept for wider series)."""
    one, two = (atom("compression_progress", window=100000, bins=bins) for _ in range(2))
    for i, x in enumerate(xs):
        one.step({"x": x}, 0.01 * i)
        two.step({"x": np.array([x, x])}, 0.01 * i)
    assert [s for s in one._record] == [s[:1] for s in two._record]
    assert all(s[0] == s[1] for s in two._record)


@PROPERTY
@given(STREAM, st.sampled_from([2, 3, 7]))
def test_compression_of_floats_and_of_their_other_forms_is_the_same(xs, window):
    """Floats, 1-element arrays and NumPy scalars (the general path) score alike, every tick;
    a series that changes width starts afresh at each change."""
    forms = [lambda x: x, lambda x: np.array([x]), np.float64]
    atoms = [atom("compression_progress", window=window, bins=4) for _ in forms]
    for i, x in enumerate(xs):
        outs = [a.step({"x": f(x)}, 0.01 * i) for a, f in zip(atoms, forms)]
        assert len({bits(o["value"]) for o in outs}) == 1
        if i % 11 == 10:  # a 2-wide reading in between: the series restarts
            assert len({bits(a.step({"x": np.array([x, 1.0])}, 0.0)["value"])
                        for a in atoms}) == 1
    assert len({tuple(a._record) for a in atoms}) == 1


# ---------------------------------------------------------------- accumulate

OPS = ["sum", "mean", "min", "max", "delta", "variance", "rate", "path", "last"]
VECTOR = st.one_of(st.lists(FLOATS, min_size=1, max_size=4), st.lists(st.floats(-5, 5),
                                                                        min_size=3, max_size=3))


@PROPERTY
@given(st.lists(VECTOR, min_size=1, max_size=60), st.sampled_from(OPS), st.sampled_from([0, 3]),
       st.sampled_from([0.0, 0.2]))
def test_accumulate_of_a_vector_is_the_general_path_bit_for_bit(rows, op, window, seconds):
    """A float64 vector (the fast test) and the same values as a list (the general path: is_bad
    then value) accumulate alike, every tick, whatever the widths, NaN and infinities."""
    fast, general = (atom("accumulate", op=op, window=window, seconds=seconds)
                     for _ in range(2))
    for i, row in enumerate(rows):
        a = fast.step({"x": np.array(row)}, 0.01 * i)
        b = general.step({"x": list(row)}, 0.01 * i)
        assert (a is None) == (b is None)
        if a is not None:
            assert bits(a["value"]) == bits(b["value"]), (op, i, row, a, b)


# ---------------------------------------------------------------- the NAO's centre of mass

def test_the_mass_weighted_sum_by_dot_is_matmul_bit_for_bit():
    """``sense/com`` takes ``masses.dot(rows)``, which is ``masses @ rows`` (the definition
    tests/test_bodies.py keeps) bit for bit: the same BLAS product without the ufunc's dispatch,
    on rows of every scale, signed zeros and non-finite values included."""
    rng = np.random.default_rng(0)
    masses = rng.uniform(0.0, 2.0, 27)
    for i in range(3000):
        rows = rng.normal(scale=10.0 ** rng.integers(-12, 12), size=(27, 3))
        if i % 10 == 0:
            rows.ravel()[rng.integers(0, 81, 3)] = rng.choice(EDGES, 3)
        with np.errstate(all="ignore"):  # the non-finite rows
            want, got = masses @ rows, masses.dot(rows)
        assert got.tobytes() == want.tobytes(), i
