"""Behaviour of the plumbing and game atoms: each op and mode does what its documentation says."""
from __future__ import annotations

import math

import numpy as np
import pytest

from molc.stdlib_atoms import standard_registry
from molc.stdlib_atoms.contract import AtomContext, AtomType

R = standard_registry(plugins=False)


def atom(name: str, seed: int = 0, context: AtomContext | None = None, **params) -> AtomType:
    cls = R[name]
    return cls(cls.with_defaults(params), np.random.default_rng(seed), context)


def last(a: AtomType, xs, key: str = "x", dt: float = 0.01):
    out = None
    for i, x in enumerate(xs):
        out = a.step({key: x}, dt * i)
    return out


@pytest.mark.parametrize("op,expected", [
    ("sum", 10.0), ("mean", 2.0), ("min", 0.0), ("max", 4.0), ("last", 2.0),
    ("delta", 2.0), ("variance", 2.0), ("path", 6.0),
])
def test_accumulate_scalar_ops(op: str, expected: float) -> None:
    assert last(atom("accumulate", op=op), [0.0, 1.0, 4.0, 3.0, 2.0])["value"] == pytest.approx(expected)


def test_accumulate_rate_window_seconds_and_vectors() -> None:
    assert last(atom("accumulate", op="rate"), [0.0, 1.0, 2.0], dt=0.5)["value"] == pytest.approx(2.0)
    assert last(atom("accumulate", op="sum", window=2), [5.0, 1.0, 2.0])["value"] == 3.0
    assert last(atom("accumulate", op="max", window=2), [5.0, 1.0, 2.0])["value"] == 2.0
    # only the first 0.02 s count: samples at t = 0, 0.01
    assert last(atom("accumulate", op="sum", seconds=0.02), [1.0, 1.0, 1.0, 1.0])["value"] == 2.0
    # the centre of gravity's path and displacement
    cog = [np.array([0.0, 0.0]), np.array([3.0, 4.0]), np.array([3.0, 0.0])]
    assert last(atom("accumulate", op="path"), cog)["value"] == pytest.approx(9.0)
    assert last(atom("accumulate", op="delta"), cog)["value"] == pytest.approx(3.0)
    assert np.allclose(last(atom("accumulate", op="mean"), cog)["value"], [2.0, 4.0 / 3])
    # NaN samples are skipped
    assert last(atom("accumulate", op="sum"), [1.0, math.nan, 2.0])["value"] == 3.0


def test_sensor_modes() -> None:
    assert last(atom("sensor", mode="scale", scale=2.0, offset=1.0), [3.0])["value"] == 7.0
    assert last(atom("sensor"), [1.5, math.nan])["value"] == 1.5  # raw holds over NaN
    rng = np.random.default_rng(0)
    xs = rng.normal(5.0, 3.0, 2000)
    z = atom("sensor", mode="zscore")
    outs = [z.step({"x": x}, 0.0)["value"] for x in xs]
    assert np.mean(outs[1000:]) == pytest.approx(0.0, abs=0.1)
    assert np.std(outs[1000:]) == pytest.approx(1.0, abs=0.1)


def test_motor_maps_normalised_commands_onto_joint_limits() -> None:
    ctx = AtomContext(joint_limits={"HeadYaw": (-2.0, 2.0), "HeadPitch": (-0.6, 0.5)})
    m = atom("motor", context=ctx, joints=("HeadYaw", "HeadPitch"))
    assert m.step({"command": np.array([1.0, -1.0])}, 0) == {"motor/HeadYaw": 2.0,
                                                             "motor/HeadPitch": -0.6}
    assert m.step({"command": 0.0}, 0) == pytest.approx({"motor/HeadYaw": 0.0,
                                                         "motor/HeadPitch": -0.05})
    assert m.step({"command": 7.0}, 0) == {"motor/HeadYaw": 2.0, "motor/HeadPitch": 0.5}
    held = m.step({"command": math.nan}, 0)
    assert held == {"motor/HeadYaw": 2.0, "motor/HeadPitch": 0.5}
    a = atom("motor", context=ctx, joints=("HeadPitch",), mode="absolute", gain=2.0)
    assert a.step({"command": 0.1}, 0) == {"motor/HeadPitch": pytest.approx(0.2)}
    assert a.step({"command": 1.0}, 0) == {"motor/HeadPitch": 0.5}
    assert R["motor"].implicit_writes({"joints": ("HeadYaw",)}) == ("motor/HeadYaw",)
    assert R["motor"].roles == frozenset({"actor"})


def test_oscillator_shapes() -> None:
    sine = atom("oscillator", frequency=1.0, amplitude=2.0, offset=0.5)
    assert sine.step({"t": 0.25}, 0)["value"] == pytest.approx(2.5)
    sq = atom("oscillator", shape="square", frequency=1.0)
    assert sq.step({"t": 0.75}, 0)["value"] == -1.0
    tri = atom("oscillator", shape="triangle", frequency=1.0)
    assert tri.step({"t": 0.125}, 0)["value"] == pytest.approx(0.5)
    wave = atom("oscillator", size=4, frequency=1.0).step({"t": 0.0}, 0)["value"]
    assert np.allclose(wave, [0.0, 1.0, 0.0, -1.0], atol=1e-12)
    noise = atom("oscillator", shape="noise", frequency=10.0)
    vals = [noise.step({"t": 0.01 * i}, 0)["value"] for i in range(100)]
    assert len(set(vals)) == 10 and all(-1 <= v <= 1 for v in vals)  # held for 0.1 s each


def test_delay_threshold_gate_select_terminate_constant() -> None:
    d = atom("delay", ticks=2)
    assert [d.step({"x": float(i)}, 0) for i in range(4)] == [
        None, None, {"value": 0.0}, {"value": 1.0}]
    th = atom("threshold", level=0.5, direction="below")
    assert np.array_equal(th.step({"x": np.array([0.2, 0.9])}, 0)["value"], [1.0, 0.0])
    g = atom("gate")
    assert g.step({"x": 3.0, "open": 0.0}, 0) is None
    assert g.step({"x": 3.0, "open": 1.0}, 0) == {"value": 3.0}
    ctx = AtomContext(input_names=("index", "sensor_a", "sensor_b", "sensor_c"))
    s = atom("select", context=ctx)
    inputs = {"sensor_a": 1.0, "sensor_b": 2.0, "sensor_c": 3.0}
    assert s.step({"index": 2.0, **inputs}, 0) == {"value": 3.0, "chosen": 2.0}
    assert s.step({"index": 9.0, **inputs}, 0)["chosen"] == 2.0
    assert atom("select", context=ctx, mode="argmax").step(inputs, 0)["value"] == 3.0
    term = atom("terminate", after=1.0)
    assert term.step({}, 0.5) is None and not term.fired
    assert term.step({}, 1.0) == {} and term.fired
    assert atom("terminate").step({"signal": 1.0}, 0.0) == {}
    assert R["terminate"].ends_trial
    assert np.array_equal(atom("constant", value=(1.0, 2.0)).step({}, 0)["value"], [1.0, 2.0])
    assert atom("constant", value=(0.5,)).step({}, 0) == {"value": 0.5}
    assert atom("squared_error").step({"actual": np.array([1.0, 2.0]),
                                       "predicted": np.array([0.0, 0.0])}, 0) == {"value": 5.0}


def test_learning_progress_is_positive_while_error_falls() -> None:
    lp = atom("learning_progress", window=20)
    falling = [lp.step({"error": 1.0 / (1 + 0.1 * i)}, 0)["value"] for i in range(100)]
    assert falling[-1] > 0
    flat = atom("learning_progress", window=20)
    assert last(flat, [0.3] * 100, key="error")["value"] == 0.0
    assert R["learning_progress"].roles == frozenset({"game"})


@pytest.mark.parametrize("compressor", ["zlib", "bz2", "lzma"])
def test_compression_progress_rewards_a_series_becoming_regular(compressor: str) -> None:
    rng = np.random.default_rng(0)
    noisy = list(rng.uniform(-1, 1, 300))
    regular = [math.sin(0.3 * i) for i in range(300)]
    cp = atom("compression_progress", window=100, bins=16, compressor=compressor)
    outs = [cp.step({"x": x}, 0)["value"] for x in noisy + regular]
    assert outs[399] > 10  # the first regular window compresses much better than the noise
    stay = atom("compression_progress", window=100, compressor=compressor)
    noise_outs = [stay.step({"x": x}, 0)["value"] for x in rng.uniform(-1, 1, 600)]
    assert abs(noise_outs[-1]) < outs[399]


# -- the scalar fast paths give the array path's numbers, bit for bit -------------------------

def bits(v) -> bytes:
    return np.asarray(v, dtype=float).ravel().tobytes()


def awkward_floats(n: int, seed: int) -> list[float]:
    """Repeats, signed zeros, wide magnitudes, subnormals and values beyond 1e12."""
    rng = np.random.default_rng(seed)
    special = [0.0, -0.0, 1.0, -1.0, 1e12, -1e12, 1e300, 5e-324, -1e-310, 2.0 ** -60]
    xs = []
    for _ in range(n):
        r = rng.random()
        xs.append(special[int(rng.integers(len(special)))] if r < 0.2 else
                  float(rng.integers(-2, 3)) if r < 0.35 else
                  float(rng.normal() * 10.0 ** rng.integers(-6, 7)))
    return xs


def accumulate_on_arrays(op: str, window: int, xs: list[float]) -> list[float]:
    """The statistic ops of accumulate as defined on 1-element NumPy arrays: the running sum,
    Welford's mean and variance and np.minimum/np.maximum, or ndarray's reductions (pairwise
    summation) over the window stacked as an (n, 1) array; clipped to +-1e12."""
    outs, buf = [], []
    s, mean, m2 = np.zeros(1), np.zeros(1), np.zeros(1)
    lo, hi = np.full(1, np.inf), np.full(1, -np.inf)
    for x in xs:
        x = np.array([min(1e12, max(-1e12, x))])
        buf.append(x)
        if window:
            arr = np.array(buf[-window:])
            v = arr.var(axis=0) if op == "variance" else getattr(arr, op)(axis=0)
        else:
            n = len(buf)
            s = s + x
            d = x - mean
            mean = mean + d / n
            m2 = m2 + d * (x - mean)
            lo, hi = np.minimum(lo, x), np.maximum(hi, x)
            v = {"sum": s, "mean": mean, "variance": m2 / n, "min": lo, "max": hi}[op]
        outs.append(min(1e12, max(-1e12, float(v[0]))))  # outputs are clipped
    return outs


@pytest.mark.parametrize("window", [0, 1, 3, 8, 9, 50, 130])
@pytest.mark.parametrize("op", ["sum", "mean", "min", "max", "variance"])
def test_accumulate_on_floats_is_numpy_on_one_element_arrays(op: str, window: int) -> None:
    rng = np.random.default_rng(window)
    signed_zeros = [[0.0, -0.0, 1.0][i] for i in rng.integers(0, 3, 300)]  # min/max ties
    for xs in (awkward_floats(400, seed=window), signed_zeros):
        acc = atom("accumulate", op=op, window=window)
        outs = [acc.step({"x": x}, 0.01 * i)["value"] for i, x in enumerate(xs)]
        assert all(type(v) is float for v in outs)
        assert [bits(v) for v in outs] == [bits(v) for v in accumulate_on_arrays(op, window, xs)]


@pytest.mark.parametrize("seconds", [0.0, 2.0])
@pytest.mark.parametrize("op", ["sum", "mean", "min", "max", "delta", "variance", "rate",
                                "path", "last"])
def test_accumulate_one_call_per_float_is_add_then_result(op: str, seconds: float,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """The per-tick path of a whole-trial accumulator on floats (``_add_float``) against the
    general one it shortcuts (``_add``, then ``_result``): the same outputs and state, bit for
    bit, NaN inputs and vectors in between included."""
    from molc.stdlib_atoms.accumulate import Accumulate
    xs: list = awkward_floats(400, seed=3)
    xs[50], xs[51], xs[200] = math.nan, math.inf, np.array([1.0, 2.0])
    zeros = [[0.0, -0.0, 1.0][i] for i in np.random.default_rng(4).integers(0, 3, 100)]

    def run() -> tuple[list, list]:
        outs, states = [], []
        for stream in (xs, zeros):  # the second: min/max ties between signed zeros
            acc = atom("accumulate", op=op, seconds=seconds)
            outs += [acc.step({"x": x}, 0.01 * i) for i, x in enumerate(stream)]
            states.append(acc.get_state())
        return [None if o is None else bits(o["value"]) for o in outs], states
    fast = run()
    monkeypatch.setattr(Accumulate, "_add_float",
                        lambda self, x, t: (self._add(x, t), self._result())[1])
    slow = run()
    assert fast[0] == slow[0]
    assert repr(fast[1]) == repr(slow[1])


@pytest.mark.parametrize("window", [0, 4])
@pytest.mark.parametrize("op", ["sum", "mean", "min", "max", "delta", "variance", "rate",
                                "path", "last"])
def test_accumulate_keeps_the_input_shape_and_restarts_when_it_changes(op: str,
                                                                       window: int) -> None:
    """Floats give floats, 1-element arrays give 1-element arrays, the same numbers; a width
    change restarts the statistic, so a stream that switches from scalars to vectors and back
    ends as a fresh atom given only its last stretch would."""
    xs = awkward_floats(60, seed=1)
    rows = [{"x": x} for x in xs[:30]] + [{"x": np.array([x, -x, 2.0])} for x in xs[30:45]] \
        + [{"x": x} for x in xs[45:]]
    mixed = atom("accumulate", op=op, window=window)
    outs = [mixed.step(r, 0.01 * i) for i, r in enumerate(rows)]
    fresh = atom("accumulate", op=op, window=window)
    tail = [fresh.step(r, 0.01 * (45 + i)) for i, r in enumerate(rows[45:])]
    assert [bits(o["value"]) for o in outs[45:]] == [bits(o["value"]) for o in tail]
    assert all(np.ndim(o["value"]) == (op not in ("delta", "rate", "path")) for o in outs[30:45])
    as_arrays = atom("accumulate", op=op, window=window)
    arr = [as_arrays.step({"x": np.array([x])}, 0.01 * i)["value"] for i, x in enumerate(xs)]
    floats = atom("accumulate", op=op, window=window)
    flt = [floats.step({"x": x}, 0.01 * i)["value"] for i, x in enumerate(xs)]
    scalar_op = op in ("delta", "rate", "path")
    assert all(isinstance(v, float) for v in flt)
    assert all(isinstance(v, float if scalar_op else np.ndarray) for v in arr)
    assert [bits(v) for v in flt] == [bits(v) for v in arr]


def test_sensor_zscore_on_floats_is_welford_on_one_element_arrays() -> None:
    xs = awkward_floats(300, seed=5)
    z = atom("sensor", mode="zscore", scale=2.0, offset=-1.0)
    outs = [z.step({"x": x}, 0.0)["value"] for x in xs]
    n, mean, m2, ref = 0, np.zeros(1), np.zeros(1), []
    for x in xs:
        x = np.array([min(1e12, max(-1e12, x))])
        n += 1
        d = x - mean
        mean = mean + d / n
        m2 = m2 + d * (x - mean)
        std = np.sqrt(m2 / max(n - 1, 1))
        zz = np.where(std > 1e-12, (x - mean) / np.where(std > 1e-12, std, 1.0), 0.0)
        ref.append(float((2.0 * zz - 1.0)[0]))
    assert all(type(v) is float for v in outs)
    assert [bits(v) for v in outs] == [bits(v) for v in ref]


def test_learning_progress_is_the_fsum_of_its_windows() -> None:
    xs = awkward_floats(500, seed=7)
    lp = atom("learning_progress", window=20)
    outs = [lp.step({"error": x}, 0.0)["value"] for x in xs]
    ref, vals = [], []
    for x in xs:
        vals.append(min(1e12, max(-1e12, x)))
        n = min(len(vals), 40)
        half = n // 2
        ref.append((math.fsum(vals[-n:][:half]) - math.fsum(vals[-half:])) / half if n >= 2
                   else 0.0)
    assert [bits(v) for v in outs] == [bits(v) for v in ref]


def test_exact_sums_round_as_fsum_does() -> None:
    from molc.stdlib_atoms.games import ExactSums
    rng = np.random.default_rng(8)
    # half-way cases, cancellation, subnormals and wide magnitudes
    xs = awkward_floats(3000, seed=9) + [1.0, 2.0 ** -53, 2.0 ** -53, -1.0, 2.0 ** -1074] * 20
    sums, kept = ExactSums(50), []
    for x in xs:
        sums.append(x)
        kept = (kept + [x])[-sums.count:]
        j = int(rng.integers(0, sums.count + 1))
        i = int(rng.integers(0, j + 1))
        assert bits(sums.fsum(i, j)) == bits(math.fsum(kept[i:j])), (i, j, kept[i:j])
