"""Series steps (``AtomType.step_series``) give bit for bit what ``step`` gives row by row: the
runtime replays the game atoms no actor reads over a trial's recorded rows, so a batch must leave
the same outputs and the same state, or decline having changed nothing. Each type is checked
on twins, one stepped row by row and one given the same rows in random chunks, on random series
with NaN, inf, values past BIG, signed zeros, repeats, vectors and times that cross ``seconds``.
"""
from __future__ import annotations

import math
import pickle
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from molc.dsl.expressions import compile_expr
from molc.dsl.parser import parse
from molc.interpreter import runtime
from molc.stdlib_atoms import standard_registry
from molc.stdlib_atoms._values import FloatWindow
from molc.stdlib_atoms.contract import WIDTH_CAP, AtomContext, AtomType

sys.path.insert(0, str(Path(__file__).resolve().parent))
import strategies as S  # noqa: E402

PROPERTY = settings(derandomize=True, deadline=None, database=None, max_examples=200,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
R = standard_registry(plugins=False)
NAN, INF, BIG = math.nan, math.inf, 1e12
#: values a series step takes in its stride: NaN and inf are skipped, +-BIG is in range
EDGES = [0.0, -0.0, 5e-324, -1e-13, 0.1, -1.5, 2.0, BIG, -BIG, INF, -INF, NAN]
#: mostly ordinary values, some edges, some repeats of a few values
FLOATS = st.one_of(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.sampled_from([0.5, -0.0, 1.0]),
                   st.sampled_from(EDGES))
CALM = st.one_of(st.floats(-3.0, 3.0), st.sampled_from([0.5, -0.0, 0.0, 1.0]))
#: finite values past BIG (step clips them: a series step declines them)
HUGE = st.one_of(st.sampled_from([1e13, -1e13, 1e308]), st.floats(allow_nan=True,
                                                                   allow_infinity=True))


@st.composite
def spoiled(draw, xs: list, odd: st.SearchStrategy) -> list:
    """``xs``, or (one time in four) with a few rows replaced by ``odd`` values."""
    if xs and draw(st.integers(0, 3)) == 0:
        for _ in range(draw(st.integers(1, 2))):
            xs[draw(st.integers(0, len(xs) - 1))] = draw(odd)
    return xs

def bits(v) -> bytes:
    """A value's type, shape and bytes: equal only when bit for bit the same."""
    if v is None:
        return b"None"
    if type(v) is float:
        return b"float" + struct.pack("<d", v)
    a = np.asarray(v)
    return type(v).__name__.encode() + a.dtype.str.encode() + str(a.shape).encode() + a.tobytes()


def state(atom: AtomType) -> bytes:
    return pickle.dumps(atom.get_state())


def writable(v) -> bool:
    """What the runtime writes without complaint: a finite float or a finite 1-D float64 array."""
    if type(v) is float:
        return math.isfinite(v)
    return (type(v) is np.ndarray and v.ndim == 1 and v.dtype == np.float64 and v.size > 0
            and bool(np.isfinite(v).all()))


def make(name: str, **params) -> AtomType:
    cls = R[name]
    ctx = AtomContext(input_names=tuple(p.name for p in cls.inputs),
                      output_names=tuple(p.name for p in cls.outputs))
    return cls(cls.with_defaults(params), np.random.default_rng(0), ctx)


def make_expr(text: str, inputs: tuple[str, ...], outputs: tuple[str, ...] = ("value",),
              registers: dict | None = None) -> AtomType:
    """An expr atom as the compiler builds it, from the expression's ``.mol`` text."""
    module = parse(f"actor a {{\n  atom e = expr {text} {{}}\n}}\n")
    return expr_atom(module.molecules[0].atoms[0].transfer.expr, inputs, outputs, registers)


def expr_atom(e, inputs, outputs=("value",), registers=None) -> AtomType:
    return R["expr"]({}, np.random.default_rng(0), AtomContext(
        input_names=inputs, output_names=outputs), registers, evaluate=compile_expr(e))


def twins(name: str, params: dict, columns: dict[str, list], times: list[float],
          cuts: list[int], as_arrays: bool = False, build=None) -> tuple[int, int]:
    """Steps one atom row by row and its twin by ``step_series`` over the chunks between
    ``cuts`` (row by row where a chunk is declined, as the runtime does), and asserts equal
    outputs and states. ``build`` makes the atoms (default: ``name`` with ``params``).
    Returns (rows batched, rows declined)."""
    build = build or (lambda: make(name, **params))
    one, other = build(), build()
    ports = list(one.context.output_names) if name == "expr" else \
        [p.name for p in type(one).outputs]
    n = len(times)
    rows = [{k: col[r] for k, col in columns.items()} for r in range(n)]
    want = {p: [] for p in ports}
    for row, t in zip(rows, times):
        got = one.step(row, t) or {}
        for p in ports:
            want[p].append(got.get(p))
    have = {p: [] for p in ports}
    batched = declined = 0
    edges = [0, *sorted(set(c for c in cuts if 0 < c < n)), n]
    for a, b in zip(edges, edges[1:]):
        chunk = {k: col[a:b] for k, col in columns.items()}
        ts = times[a:b]
        if as_arrays:
            chunk = {k: _as_array(v) for k, v in chunk.items()}
            ts = np.array(ts)
        before = state(other)
        out = other.step_series(chunk, ts)
        if out is None:
            assert state(other) == before, "a decline changed the state"
            declined += b - a
            for row, t in zip(rows[a:b], times[a:b]):
                got = other.step(row, t) or {}
                for p in ports:
                    have[p].append(got.get(p))
            continue
        batched += b - a
        assert set(out) <= set(ports)
        for p in ports:
            col = out.get(p, [None] * (b - a))
            assert len(col) == b - a
            assert all(v is None or writable(v) for v in col), col
            have[p].extend(col)
    for p in ports:
        assert [bits(v) for v in have[p]] == [bits(v) for v in want[p]], p
    assert state(other) == state(one)
    return batched, declined


def _as_array(col: list):
    """The rows as one NumPy array where they make one (1-D of floats, 2-D of equal vectors)."""
    if all(type(v) is float for v in col):
        return np.array(col)
    if col and all(type(v) is np.ndarray and v.shape == col[0].shape for v in col):
        return np.array(col)
    return col


@st.composite
def clocks(draw, n: int) -> list[float]:
    """Times that start anywhere and increase (by a tick, by nothing, by a random step)."""
    t = draw(st.floats(-5.0, 5.0))
    out = []
    for _ in range(n):
        out.append(t)
        t += draw(st.sampled_from([0.01, 0.01, 0.01, 0.0, 0.37]))
    return out


@st.composite
def cuts(draw, n: int) -> list[int]:
    return draw(st.lists(st.integers(0, n), max_size=4))


@st.composite
def accumulate_series(draw):
    """(params, x rows, times, cuts): floats, or vectors of one width with unwritten rows
    (a NaN float) and bad elements, and now and then an odd row (a width change, a 1-element
    array, a float among vectors, an integer or float32 array)."""
    params = {"op": draw(st.sampled_from(["sum", "mean", "min", "max", "delta", "variance",
                                          "rate", "path", "last"])),
              "window": draw(st.sampled_from([0, 0, 0, 0, 1, 3])),
              "seconds": draw(st.sampled_from([0.0, 0.0, 0.05, 0.3, 10.0]))}
    n = draw(st.integers(0, 60))
    kind = draw(st.sampled_from(["floats", "calm floats", "vectors", "calm vectors"]))
    if kind.endswith("floats"):
        xs = draw(st.lists(CALM if kind == "calm floats" else FLOATS, min_size=n, max_size=n))
        xs = draw(spoiled(xs, st.one_of(HUGE, st.just(np.ones(2)))))
    else:
        width = draw(st.integers(2, 4))
        element = CALM if kind == "calm vectors" else FLOATS
        vector = st.lists(element, min_size=width, max_size=width).map(np.array)
        rows = st.one_of(vector, vector, vector, st.just(NAN))
        xs = draw(st.lists(rows, min_size=n, max_size=n))
        xs = draw(spoiled(xs, st.one_of(
            st.sampled_from([np.zeros(width + 1), np.array([1.0]), 0.5, np.arange(width),
                             np.ones(width, dtype=np.float32)]),
            st.lists(HUGE, min_size=width, max_size=width).map(np.array))))
    return params, xs, draw(clocks(n)), draw(cuts(n)), draw(st.booleans())


@PROPERTY
@given(accumulate_series())
def test_accumulate_series_is_step_row_by_row(case):
    params, xs, times, at, as_arrays = case
    twins("accumulate", params, {"x": xs}, times, at, as_arrays)


#: floats of mixed magnitude (a window's pairwise sums round differently from sequential ones)
MIXED = st.builds(lambda m, e: m * 10.0 ** e, st.floats(-1.0, 1.0), st.integers(-12, 11))


WINDOW_OPS = ("sum", "mean", "min", "max", "delta", "variance", "rate", "path", "last")


@st.composite
def window_series(draw, ops: tuple[str, ...] = WINDOW_OPS,
                  kinds: tuple[str, ...] = ("mixed", "zeros", "edges")):
    """(params, x rows, times, cuts): a windowed accumulator (windows 1..300, the small ones
    most often) on floats or vectors of one width, of mixed magnitude, runs of signed zeros
    (min/max ties) or edges, with unwritten (NaN) and held (an inf element) rows, over enough
    rows to fill the window and slide it, in random chunks. The values come from a drawn
    seed (long series stay small for hypothesis)."""
    window = draw(st.one_of(st.sampled_from([1, 1, 2, 2, 3, 7, 8, 9, 16, 17, 50, 129]),
                            st.integers(1, 300)))
    params = {"op": draw(st.sampled_from(ops)), "window": window, "seconds": draw(
        st.sampled_from([0.0, 0.0, 0.0, 0.3, 2.0]))}
    extra = draw(st.integers(0, 80))  # rows past the first full window, most often
    n = extra if draw(st.integers(0, 3)) == 0 else window - 1 + extra
    width = draw(st.sampled_from([1, 1, 2, 3, 4]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32)))
    mixed = rng.uniform(-1.0, 1.0, (n, width)) * 10.0 ** rng.integers(-12, 12, (n, width))
    kind = draw(st.sampled_from(kinds))
    if kind == "zeros":
        one = draw(st.sampled_from([1.0, -1.0]))
        x = rng.choice([0.0, -0.0, 0.0, -0.0, one], (n, width))
    elif kind == "edges":
        x = np.where(rng.random((n, width)) < 0.2, rng.choice(EDGES[:-3], (n, width)), mixed)
    else:
        x = mixed
    xs = x[:, 0].tolist() if width == 1 else list(x)
    if xs and draw(st.booleans()):  # unwritten or held rows
        for _ in range(draw(st.integers(1, 3))):
            r, bad = draw(st.integers(0, n - 1)), draw(st.sampled_from([NAN, INF, -INF]))
            if width == 1 or bad != bad or type(xs[r]) is float:
                xs[r] = bad
            else:
                xs[r] = xs[r].copy()
                xs[r][draw(st.integers(0, width - 1))] = bad
    return params, xs, draw(clocks(n)), draw(cuts(n)), draw(st.booleans())


@settings(PROPERTY, max_examples=400)
@given(window_series())
def test_windowed_accumulate_series_is_step_row_by_row(case):
    """The bulk windows on floats and vectors: partial windows, full ones, chunks that start
    mid-window, the freeze after ``seconds``, and the state left behind (samples, steps,
    times, the FloatWindow's whole buffer) bit for bit; every row batched."""
    params, xs, times, at, as_arrays = case
    batched, declined = twins("accumulate", params, {"x": xs}, times, at, as_arrays)
    assert declined == 0


@settings(PROPERTY, max_examples=150)
@given(window_series(("min", "max"), ("zeros",)))
def test_windowed_min_max_keep_steps_choice_of_signed_zeros(case):
    """Windows of 0.0 and -0.0 (and one sign of 1): which zero a window's min or max is
    depends on how NumPy's loop pairs them (or, for vectors, on np.minimum's choice down
    the stack); the rows of a sliding view pair them as one window does."""
    params, xs, times, at, as_arrays = case
    assert twins("accumulate", params, {"x": xs}, times, at, as_arrays)[1] == 0


@PROPERTY
@given(st.integers(1, 12), st.lists(st.tuples(st.booleans(), st.lists(MIXED, max_size=40)),
                                    max_size=6))
def test_float_window_extend_is_append_in_turn(capacity, chunks):
    """FloatWindow.extend leaves the buffer (its stale part too) as appends one by one do."""
    one, other = FloatWindow(capacity), FloatWindow(capacity)
    for clear, xs in chunks:
        if clear:
            one.clear()
            other.clear()
        for x in xs:
            one.append(x)
        other.extend(np.array(xs, dtype=float))
        assert (one._end, one.count) == (other._end, other.count)
        assert one._data.tobytes() == other._data.tobytes()
        assert one.view().tobytes() == other.view().tobytes()


@st.composite
def errors(draw) -> tuple[list, list[int]]:
    """Errors as a prediction_error writes them (squares, with edges and values that need a
    finer scale of the exact sums), and now and then a value past BIG or a vector."""
    n = draw(st.integers(0, 120))
    value = draw(st.sampled_from([  # calm ones stay on the exact sums' coarse scale
        CALM, CALM.map(lambda v: v * v), st.one_of(FLOATS, st.floats(0.0, 1.0), st.just(5e-324))]))
    xs = draw(st.lists(value, min_size=n, max_size=n))
    return draw(spoiled(xs, st.one_of(HUGE, st.just(np.ones(2))))), draw(cuts(n))


@PROPERTY
@given(st.sampled_from([2, 3, 5, 50]), errors(), st.booleans())
def test_learning_progress_series_is_step_row_by_row(window, case, as_arrays):
    errors, at = case
    twins("learning_progress", {"window": window}, {"error": errors},
          [0.01 * i for i in range(len(errors))], at, as_arrays)


@st.composite
def compression_series(draw):
    """A compression game's params and a 1-wide series (edges, runs of one value), now and
    then with a value past BIG or a vector row."""
    params = {"window": draw(st.sampled_from([2, 3, 7])), "bins": draw(st.sampled_from([2, 16])),
              "compressor": draw(st.sampled_from(["zlib", "zlib", "bz2", "lzma"]))}
    n = draw(st.integers(0, 80))
    xs = draw(st.lists(st.one_of(FLOATS, st.sampled_from([0.25, 0.25, 0.25])),
                       min_size=n, max_size=n))
    xs = draw(spoiled(xs, st.one_of(HUGE, st.just(np.ones(2)))))
    return params, xs, draw(cuts(n)), draw(st.booleans())


@settings(PROPERTY, max_examples=100)
@given(compression_series())
def test_compression_progress_series_is_step_row_by_row(case):
    params, xs, at, as_arrays = case
    twins("compression_progress", params, {"x": xs}, [0.01 * i for i in range(len(xs))], at,
          as_arrays)


@st.composite
def expr_series(draw):
    """A random expression over inputs x, y, a register r and t, on rows of floats and
    vectors (widths 2 and 3) with edges, in random chunks."""
    e = draw(S.exprs(st.sampled_from(["x", "y", "r", "t", "pi", "unbound"]), valid_calls=True,
                     max_leaves=8))
    n = draw(st.integers(0, 40))
    value = st.one_of(FLOATS, FLOATS, st.lists(CALM, min_size=2, max_size=3).map(np.array),
                      st.just(NAN), HUGE)
    columns = {k: draw(st.lists(value, min_size=n, max_size=n))
               for k in draw(st.sampled_from([("x",), ("x", "y"), ("x", "t")]))}
    registers = draw(st.sampled_from([{}, {"r": 0.5}, {"r": (1.0, -2.0)}, {"x": 3.0}]))
    outputs = draw(st.sampled_from([("value",), ("speed", "copy")]))
    return e, columns, registers, outputs, draw(clocks(n)), draw(cuts(n))


@settings(PROPERTY, max_examples=150)
@given(expr_series())
def test_expr_series_is_step_row_by_row(case):
    e, columns, registers, outputs, times, at = case
    twins("expr", {}, columns, times, at,
          build=lambda: expr_atom(e, tuple(columns), outputs, registers))


# ------------------------------------------------------------------ what batches, what not

@pytest.mark.parametrize("name, params", [
    ("accumulate", {"op": "min"}), ("accumulate", {"op": "max"}),
    ("accumulate", {"op": "sum"}), ("accumulate", {"op": "path"}),
    ("compression_progress", {"window": 2}), ("learning_progress", {"window": 2})])
@pytest.mark.parametrize("zeros", [[0.0, -0.0], [-0.0, 0.0], [0.0, -0.0, -0.0]])
@pytest.mark.parametrize("other", [0.5, -0.5])
def test_ties_of_signed_zeros_are_steps(name, params, zeros, other):
    """Equal values of other signs: which one a running min, max or range keeps shows in the
    state (and in a sum's or a range's sign)."""
    xs = [*zeros, other, *zeros, other / 2, *zeros]
    port = R[name].inputs[0].name
    for vectors in (False, True) if name == "accumulate" else (False,):
        rows = [np.array([x, -x]) for x in xs] if vectors else xs
        assert twins(name, params, {port: rows}, [0.01 * i for i in range(len(xs))],
                     [2]) == (len(xs), 0)


def test_compression_progress_batches_an_angle_series():
    """elbow_compression_progress: the elbow's angle over four windows of 100 (the first
    primes, the second gives a size, the third and fourth a progress) and a bit."""
    rng = np.random.default_rng(5)
    angles = [float(v) for v in np.cumsum(rng.normal(0.0, 0.01, size=420))]
    atom = make("compression_progress", window=100)
    assert twins("compression_progress", {"window": 100}, {"x": angles},
                 [0.01 * i for i in range(420)], [60, 130, 300]) == (420, 0)
    got = atom.step_series({"x": angles}, [0.01 * i for i in range(420)])["value"]
    assert got[298] == 0.0 and got[299] != 0.0 and got[399] != got[299]


@pytest.mark.parametrize("text, names", [("[pitch, roll, elbow]", ("pitch", "roll", "elbow")),
                                         ("(actual - predicted) ** 2", ("actual", "predicted"))])
def test_the_games_expressions_batch(text, names):
    rng = np.random.default_rng(3)
    columns = {k: [float(v) for v in rng.normal(size=200)] for k in names}
    assert twins("expr", {}, columns, [0.01 * i for i in range(200)], [100],
                 build=lambda: make_expr(text, names)) == (200, 0)


def test_expr_declines_a_result_past_the_width_cap():
    atom = make_expr("x * 2", ("x",))
    assert atom.step_series({"x": [1.0, np.ones(WIDTH_CAP + 1)]}, [0.0, 0.01]) is None
    assert atom.get_state()["attrs"]["_last"] == 0.0
    assert runtime.MAX_WIDTH == WIDTH_CAP  # the runtime's cap is the one the atoms know



def _sense(n: int, seed: int = 0) -> tuple[list, list, list[float]]:
    rng = np.random.default_rng(seed)
    vectors = [rng.normal(size=3) for _ in range(n)]
    floats = [float(v) for v in rng.normal(size=n) ** 2]
    return vectors, floats, [0.01 * i for i in range(n)]


@pytest.mark.parametrize("params, which", [
    ({"op": "path", "seconds": 10.0}, "vectors"),   # cog_motion, arm_motion
    ({"op": "path", "seconds": 10.0}, "floats"),
    ({"op": "sum", "seconds": 10.0}, "floats"),     # elbow_surprise
    ({"op": "sum"}, "floats"),                      # compression progress total
    ({"op": "mean"}, "floats"),                     # learning progress mean
    ({"op": "max"}, "vectors"), ({"op": "variance"}, "vectors"), ({"op": "rate"}, "floats"),
    ({"op": "sum", "seconds": 0.5}, "vectors"),     # frozen after half a second
    ({"op": "sum", "window": 1}, "floats"),         # windows, as mutation makes them
    ({"op": "path", "window": 5}, "vectors"), ({"op": "variance", "window": 20}, "floats"),
])
def test_the_innate_games_accumulators_batch(params, which):
    vectors, floats, times = _sense(200)
    xs = vectors if which == "vectors" else floats
    xs[:3] = [NAN] * 3  # unwritten at the start of the trial
    batched, declined = twins("accumulate", params, {"x": xs}, times, [70, 140])
    assert (batched, declined) == (200, 0)


@pytest.mark.parametrize("unwritten", [0, 4, 5, 6, 30])
def test_the_first_sample_after_seconds_still_counts(unwritten):
    """A key first written after ``seconds``: step adds that one sample, then freezes."""
    vectors, floats, times = _sense(40)
    for xs in (vectors, floats):
        xs[:unwritten] = [NAN] * unwritten
        assert twins("accumulate", {"op": "sum", "seconds": 0.05}, {"x": xs}, times,
                     [2, 20]) == (40, 0)


@pytest.mark.parametrize("window", [2, 5, 50])
def test_learning_progress_batches_a_trial_of_errors(window):
    _, floats, times = _sense(200)
    floats[10] = NAN
    assert twins("learning_progress", {"window": window}, {"error": floats}, times,
                 [50]) == (200, 0)


@pytest.mark.parametrize("params, xs, times", [
    ({"op": "sum"}, [1.0, 1e13], [0.0, 0.01]),                      # past BIG
    ({"op": "sum"}, [np.ones(3), np.ones(2)], [0.0, 0.01]),         # a width change
    ({"op": "sum"}, [np.ones(3), 2.0], [0.0, 0.01]),                # a float among vectors
    ({"op": "path"}, [np.ones(1), np.ones(1)], [0.0, 0.01]),        # 1-element arrays
    ({"op": "sum"}, [1.0, 2.0], [0.01, 0.0]),                       # time going back
    ({"op": "sum"}, [1.0, 2.0], [0.0, NAN]),
    ({"op": "sum"}, [1.0, "2"], [0.0, 0.01]),
])
def test_accumulate_declines_what_it_does_not_batch(params, xs, times):
    atom = make("accumulate", **params)
    atom.step({"x": 0.5}, -1.0)
    before = state(atom)
    assert atom.step_series({"x": xs}, times) is None
    assert state(atom) == before


def test_accumulate_declines_a_width_other_than_the_one_accumulated():
    atom = make("accumulate", op="sum")
    atom.step({"x": np.ones(3)}, 0.0)
    before = state(atom)
    assert atom.step_series({"x": [0.5, 1.5]}, [0.01, 0.02]) is None
    assert state(atom) == before


def test_a_missing_input_is_unwritten_rows():
    """No recorded ``x``: every row is NaN, so nothing is added and nothing written."""
    atom, twin = make("accumulate", op="sum"), make("accumulate", op="sum")
    assert atom.step_series({}, [0.0, 0.01]) == {"value": [None, None]}
    for t in (0.0, 0.01):
        assert twin.step({}, t) is None
    assert state(atom) == state(twin)


# ------------------------------------------------------------------ conformance over the registry

def _overrides(cls: type[AtomType]) -> bool:
    return cls.step_series is not AtomType.step_series


#: expr is built with its compiled expression: its own tests above
SERIES_TYPES = [cls for cls in R if _overrides(cls) and cls.name != "expr"]


def test_the_hot_game_types_have_series_steps():
    assert {"accumulate", "learning_progress", "compression_progress"} <= {
        cls.name for cls in SERIES_TYPES}
    assert _overrides(R["expr"])


@pytest.mark.parametrize("wide", [True, False], ids=["vectors", "floats"])
@pytest.mark.parametrize("cls", SERIES_TYPES, ids=lambda c: c.name)
def test_every_series_step_is_its_step_on_generic_inputs(cls, wide):
    """Every registered type with a series step, with its defaults, on seeded inputs of its
    declared shapes (a float for a scalar port; a 3-vector, or a float, for any shape), in
    three chunks."""
    rng = np.random.default_rng(7)
    n = 200
    columns = {p.name: [rng.normal(size=3) for _ in range(n)] if p.shape is None and wide else
               [float(v) for v in rng.normal(size=n)] for p in cls.inputs}
    twins(cls.name, {}, columns, [0.01 * i for i in range(n)], [1, 90])
