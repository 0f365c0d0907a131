"""The standard atoms on the awkward streams real sensors give (issue 9): exact ties (quantised
sensors, held commands), NaN gaps, tiny and huge units, constant inputs, dimension 1 and 5, and a
drifting stream. Each estimate is compared with a reference computed on the same data
(scikit-learn, ``numpy.linalg.lstsq``, the analytic MI of correlated Gaussians). Seeded.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from molc.stdlib_atoms import standard_registry
from molc.stdlib_atoms.contract import AtomType
from molc.stdlib_atoms.information import ksg_mi

R = standard_registry(plugins=False)


def atom(name: str, seed: int = 0, **params) -> AtomType:
    cls = R[name]
    return cls(cls.with_defaults(params), np.random.default_rng(seed))


def last_value(a: AtomType, rows: list[dict], key: str = "value") -> float:
    out = None
    for i, r in enumerate(rows):
        out = a.step(r, 0.01 * i)
    assert out is not None
    return out[key]


def gaussian_pair(n: int, rho: float, seed: int, d: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, d))
    y = rho * x + math.sqrt(1 - rho**2) * rng.standard_normal((n, d))
    return x, y


# -- 1. KSG with exact ties --------------------------------------------------------------------

def test_ksg_on_discrete_data_agrees_with_sklearn() -> None:
    from sklearn.feature_selection import mutual_info_regression
    from sklearn.metrics import mutual_info_score
    rng = np.random.default_rng(0)
    x = rng.integers(0, 4, 1000)
    y = x + rng.integers(0, 2, 1000)
    ours = ksg_mi(x, y, 3, np.random.default_rng(1))
    ref = mutual_info_regression(x.reshape(-1, 1).astype(float), y.astype(float),
                                 n_neighbors=3, random_state=0)[0]
    plug_in = mutual_info_score(x, y)  # the discrete truth's plug-in estimate, ~0.85
    assert abs(ours - ref) < 0.05 and abs(ours - plug_in) < 0.05


def test_ksg_on_a_held_command_against_a_rounded_sensor() -> None:
    from sklearn.feature_selection import mutual_info_regression
    rng = np.random.default_rng(1)
    command = np.repeat(rng.uniform(-1, 1, 50), 20)  # held for 20 ticks each
    sensor = np.round(np.sin(command) + 0.001 * rng.standard_normal(1000), 2)
    ours = ksg_mi(command, sensor, 3, np.random.default_rng(2))
    ref = mutual_info_regression(command.reshape(-1, 1), sensor, random_state=0)[0]
    assert ours > 2.0 and abs(ours - ref) < 0.1


def test_ksg_on_rounded_gaussians_is_near_sklearn_and_the_analytic_value() -> None:
    from sklearn.feature_selection import mutual_info_regression
    x, y = gaussian_pair(2000, 0.8, 3)
    x, y = np.round(x[:, 0], 1), np.round(y[:, 0], 1)  # about 40 distinct values each
    ours = ksg_mi(x, y, 3, np.random.default_rng(4))
    ref = mutual_info_regression(x.reshape(-1, 1), y, random_state=0)[0]
    assert abs(ours - ref) < 0.05
    assert abs(ours - (-0.5 * math.log(1 - 0.64))) < 0.1


def test_ksg_jitter_comes_from_the_generator_given() -> None:
    rng = np.random.default_rng(0)
    x = rng.integers(0, 4, 500)
    y = x + rng.integers(0, 2, 500)
    a = ksg_mi(x, y, 3, np.random.default_rng(7))
    assert a == ksg_mi(x, y, 3, np.random.default_rng(7))
    assert a == ksg_mi(x, y, 3) or abs(a - ksg_mi(x, y, 3)) < 0.05  # no generator: fixed seed
    assert ksg_mi(x, y) == ksg_mi(x, y)


@pytest.mark.parametrize("scale", [1e-8, 1e-4, 1.0, 1e4, 1e8])
@pytest.mark.parametrize("d", [1, 5])
def test_ksg_is_unit_free_and_matches_gaussian_mi(scale: float, d: int) -> None:
    rho = 0.6
    x, y = gaussian_pair(1000, rho, 5, d)
    ours = ksg_mi(1e3 + scale * x, scale * y, 3, np.random.default_rng(0))
    unit = ksg_mi(x, y, 3, np.random.default_rng(0))
    assert abs(ours - unit) < 0.01  # an offset of 1e3 and any unit give the same estimate
    truth = -0.5 * d * math.log(1 - rho**2)
    if d == 1:
        assert abs(ours - truth) < 0.06
    else:  # KSG is biased low in 10 joint dimensions at n = 1000 (Kraskov et al., Fig. 4)
        assert 0.6 * truth < ours < truth + 0.05


def test_ksg_of_constant_inputs_is_exactly_zero() -> None:
    y = np.random.default_rng(0).standard_normal(300)
    assert ksg_mi(np.full(300, 2.5), y) == 0.0
    assert ksg_mi(y, np.zeros((300, 5))) == 0.0


def test_knn_atom_on_ties_is_deterministic_for_a_seed_and_not_zero() -> None:
    rng = np.random.default_rng(0)
    x = rng.integers(0, 4, 600).astype(float)
    y = x + rng.integers(0, 2, 600)
    rows = [{"x": a, "y": b} for a, b in zip(x, y)]
    v = last_value(atom("mutual_information", 3, estimator="knn", window=500), rows)
    assert v == last_value(atom("mutual_information", 3, estimator="knn", window=500), rows)
    assert v > 0.6


# -- 2. lags count ticks -----------------------------------------------------------------------

def lagged_stream(n: int, lag: int, gap: float, seed: int, where: str = "x"):
    """x uniform on 8 levels, y[t] = x[t-lag], a fraction ``gap`` of ticks NaN in ``where``."""
    rng = np.random.default_rng(seed)
    x = rng.integers(0, 8, n).astype(float)
    y = np.r_[np.zeros(lag), x[:-lag]]
    bad = rng.random(n) < gap
    xg = np.where(bad, np.nan, x) if where in ("x", "both") else x
    yg = np.where(bad[::-1], np.nan, y) if where in ("y", "both") else y
    return xg, yg


def valid_pairs(x: np.ndarray, y: np.ndarray, lag: int, window: int):
    past, now = x[:len(x) - lag], y[lag:]
    ok = np.isfinite(past) & np.isfinite(now)
    return past[ok][-window:], now[ok][-window:]


@pytest.mark.parametrize("where", ["x", "y", "both"])
@pytest.mark.parametrize("gap", [0.0, 0.02, 0.10])
def test_binned_mi_with_gaps_pairs_the_right_ticks(gap: float, where: str) -> None:
    from sklearn.metrics import mutual_info_score
    from molc.stdlib_atoms.information import quantise
    lag, window, bins = 3, 1000, 8
    x, y = lagged_stream(1400, lag, gap, 11, where)
    mi = atom("mutual_information", window=window, bins=bins, lag=lag)
    v = last_value(mi, [{"x": a, "y": b} for a, b in zip(x, y)])
    px, py = valid_pairs(x, y, lag, window)
    ref = mutual_info_score(quantise(px, bins), quantise(py, bins))
    assert v == pytest.approx(ref, abs=1e-12)  # exactly the valid pairs, none shifted
    clean_x, clean_y = lagged_stream(1400, lag, 0.0, 11)
    clean = last_value(atom("mutual_information", window=window, bins=bins, lag=lag),
                       [{"x": a, "y": b} for a, b in zip(clean_x, clean_y)])
    # here MI = H(x) = log 8 less a plug-in deficit of ~0.004: a gap only drops pairs and moves
    # the estimate by the sampling spread of H over 1000 draws (~0.005); a pair shifted by one
    # tick (the old defect: 1.52 at 2 % gaps, 0.65 at 10 %) costs about log 8 / 1000 each
    assert abs(v - clean) < 0.02 and abs(clean - math.log(8)) < 0.02


@pytest.mark.parametrize("gap", [0.02, 0.10])
def test_knn_mi_with_gaps_stays_close_to_clean(gap: float) -> None:
    lag, window, n = 3, 500, 600
    rng = np.random.default_rng(2)
    x = rng.standard_normal(n)
    y = np.r_[np.zeros(lag), x[:-lag]] * 0.6 + 0.8 * rng.standard_normal(n)  # MI 0.22
    xg = np.where(rng.random(n) < gap, np.nan, x)
    rows = [{"x": a, "y": b} for a, b in zip(xg, y)]
    v = last_value(atom("mutual_information", estimator="knn", window=window, lag=lag), rows)
    px, py = valid_pairs(xg, y, lag, window)
    assert abs(v - ksg_mi(px, py, 3)) < 0.02  # the valid pairs (jitter is the only difference)
    assert abs(v - (-0.5 * math.log(1 - 0.36))) < 0.06


@pytest.mark.parametrize("gap", [0.0, 0.10])
def test_predictive_information_lag_counts_ticks(gap: float) -> None:
    from sklearn.metrics import mutual_info_score
    from molc.stdlib_atoms.information import quantise
    lag, window, bins = 2, 500, 6
    rng = np.random.default_rng(3)
    x = rng.standard_normal(800)
    x = x + np.r_[np.zeros(lag), x[:-lag]]  # x[t] depends on x[t-2] only
    xg = np.where(rng.random(800) < gap, np.nan, x)
    v = last_value(atom("predictive_information", window=window, bins=bins, lag=lag),
                   [{"x": a} for a in xg])
    past, now = valid_pairs(xg, xg, lag, window)
    labels = quantise(np.concatenate([past, now]), bins)
    assert v == pytest.approx(mutual_info_score(labels[:len(past)], labels[len(past):]), abs=1e-12)
    one = last_value(atom("predictive_information", window=window, bins=bins, lag=1),
                     [{"x": a} for a in xg])
    truth = -0.5 * math.log(1 - 0.25)  # corr(x[t], x[t-2]) = 1/2: 0.144 nats
    assert abs(v - truth) < 0.05 and one < 0.05  # the dependence is at 2 ticks, not at 1


@pytest.mark.parametrize("gap", [0.0, 0.05])
def test_granger_with_gaps_equals_lstsq_on_the_complete_rows(gap: float) -> None:
    rng = np.random.default_rng(4)
    n, window, order = 700, 500, 2
    x = rng.standard_normal(n)
    y = np.zeros(n)
    for t in range(2, n):
        y[t] = 0.4 * y[t - 1] + 0.5 * x[t - 2] + 0.3 * rng.standard_normal()
    bad = rng.random(n) < gap
    xg = np.where(bad, np.nan, x)
    v = last_value(atom("granger", window=window, order=order),
                   [{"x": a, "y": b} for a, b in zip(xg, y)])
    X, Y = xg[-(window + order):], y[-(window + order):]
    rows = [t for t in range(order, len(Y)) if np.all(np.isfinite(X[t - order:t]))]
    target = Y[rows]
    own = np.column_stack([np.ones(len(rows))] + [Y[[t - i for t in rows]] for i in (1, 2)])
    both = np.column_stack([own] + [X[[t - i for t in rows]] for i in (1, 2)])

    def resvar(A: np.ndarray) -> float:
        coef, *_ = np.linalg.lstsq(A, target, rcond=None)
        return float(np.mean((target - A @ coef) ** 2))

    assert v == pytest.approx(math.log(resvar(own) / resvar(both)), rel=1e-6)
    assert v > 0.5  # x[t-2] explains most of y: a shifted sample would lose it


# -- 6. binned estimates of vectors ----------------------------------------------------------

def test_binned_estimates_of_independent_5d_vectors_are_near_zero() -> None:
    """The plug-in estimate on a joint histogram of 8**5 cells gave ~6.3 nats here."""
    rng = np.random.default_rng(5)
    X, Y = rng.standard_normal((200, 5)), rng.standard_normal((200, 5))
    mi = atom("mutual_information", estimator="binned", window=200)
    assert last_value(mi, [{"x": a, "y": b} for a, b in zip(X, Y)]) < 0.1
    pi = atom("predictive_information", window=200)
    assert last_value(pi, [{"x": a} for a in X]) < 0.1


def test_binned_estimates_of_vectors_are_ksg_on_the_same_pairs() -> None:
    d = 2
    rng = np.random.default_rng(6)
    X = rng.standard_normal((200, d))
    Y = X + 0.5 * rng.standard_normal((200, d))
    rows = [{"x": a, "y": b} for a, b in zip(X, Y)]
    binned = last_value(atom("mutual_information", 7, window=200), rows)
    knn = last_value(atom("mutual_information", 7, estimator="knn", window=200), rows)
    assert binned == knn
    assert abs(binned - ksg_mi(X, Y, 3)) < 0.02
    truth = -0.5 * d * math.log(1 - 0.8)  # per component rho^2 = 1 / 1.25
    assert 0.7 * truth < binned < truth + 0.1
    walk = np.cumsum(X, axis=0) * 0.1 + 0.3 * rng.standard_normal((200, d))  # x[t] from x[t-1]
    pi = last_value(atom("predictive_information", 8, window=200), [{"x": a} for a in walk])
    assert abs(pi - ksg_mi(walk[:-1], walk[1:], 3)) < 0.02 and pi > 0.5


# -- 3. compression progress: the framing cancels ----------------------------------------------

def window_values(name: str, xs, window: int = 100, **params) -> list[float]:
    a = atom(name, window=window, **params)
    vals = [a.step({"x": x}, 0.01 * i)["value"] for i, x in enumerate(xs)]
    return vals[window - 1::window]


#: the largest size difference between two windows of one unchanging signal, in bytes: zlib
#: and bz2 count whole bytes of a bit stream, lzma pads to 4 bytes
GRAIN = {"zlib": 2, "bz2": 6, "lzma": 4}


@pytest.mark.parametrize("compressor", ["zlib", "bz2", "lzma"])
@pytest.mark.parametrize("signal", ["constant", "constant 5-d", "period 4"])
def test_compression_progress_of_an_unchanging_signal_is_about_zero(compressor: str,
                                                                    signal: str) -> None:
    """The first window compared with an empty past counted the framing: +12 B (zlib), +39
    (bz2), +64 (lzma) for a constant, held for a whole window."""
    n = 1000
    xs = {"constant": [0.3] * n, "constant 5-d": [np.full(5, -2.0)] * n,
          "period 4": [float(i % 4) for i in range(n)]}[signal]
    vals = window_values("compression_progress", xs, compressor=compressor)
    assert vals[:2] == [0.0, 0.0]  # the first window primes, the second is the first cost
    assert max(abs(v) for v in vals) <= GRAIN[compressor], vals
    assert abs(sum(vals)) <= 2 * GRAIN[compressor]  # telescopes: first cost - last cost


@pytest.mark.parametrize("compressor", ["zlib", "bz2", "lzma"])
def test_compression_progress_ranks_becoming_regular_above_staying_random(compressor) -> None:
    rng = np.random.default_rng(8)
    random = list(rng.uniform(-1, 1, 1000))
    regular = random[:500] + [math.sin(0.3 * i) for i in range(500)]
    vals_random = window_values("compression_progress", random, compressor=compressor)
    vals_regular = window_values("compression_progress", regular, compressor=compressor)
    assert vals_regular[5] > 10 + vals_random[5]  # the first regular window
    assert sum(vals_regular) > 20 + sum(vals_random)
    gapped = [math.nan if i % 7 == 3 else x for i, x in enumerate(regular)]  # gaps are skipped
    assert all(math.isfinite(v) for v in window_values("compression_progress", gapped,
                                                       compressor=compressor))


# -- 5. the forward model's prior is in the signal's units --------------------------------------

def linear_plant(n: int, scale: float, d: int, seed: int):
    """s[t+1] = A s[t] + B u[t] + c (noiseless), d states driven by d commands, all of
    magnitude ``scale`` (every direction excited, so the weights are identifiable)."""
    rng = np.random.default_rng(seed)
    A = 0.8 * np.eye(d) + 0.05 * rng.standard_normal((d, d))
    B = np.diag(rng.uniform(0.3, 0.7, d))
    c = 0.2 * scale * np.ones(d)
    u = scale * rng.uniform(-1, 1, (n, d))
    s = np.zeros((n + 1, d))
    s[0] = 0.3 * scale
    for t in range(n):
        s[t + 1] = A @ s[t] + B @ u[t] + c
    return s, u


@pytest.mark.parametrize("forgetting", [1.0, 0.99])
@pytest.mark.parametrize("d", [1, 5])
@pytest.mark.parametrize("scale", [1e-4, 1e-2, 1.0, 1e2, 1e4])
def test_rls_forward_model_learns_at_any_scale_like_lstsq(scale: float, d: int,
                                                          forgetting: float) -> None:
    """With P0 = 100 I the unexplained variance was 0.99 at scale 1e-3 and 1.0 at 1e-4."""
    n = 300
    s, u = linear_plant(n, scale, d, 9)
    fm = atom("forward_model", forgetting=forgetting)
    as_input = (lambda v: float(v[0])) if d == 1 else (lambda v: v.copy())
    preds = np.array([np.atleast_1d(fm.step({"state": as_input(s[t]),
                                             "command": as_input(u[t])}, 0.01 * t)["prediction"])
                      for t in range(n)])
    tail = slice(n // 2, n)
    unexplained = np.mean((s[1:][tail] - preds[tail]) ** 2) / np.mean(np.var(s[tail], axis=0))
    assert unexplained < 1e-6
    phi = np.column_stack([s[:n], u, np.ones(n)])
    W_ref = np.linalg.lstsq(phi, s[1:], rcond=None)[0].T
    W = np.array(fm.learned_registers()["weights"]).reshape(d, 2 * d + 1)
    units = np.r_[np.ones(2 * d), scale]  # the bias weight is in the state's units
    assert np.allclose(W / units, W_ref / units, atol=1e-3)


def test_rls_forward_model_with_a_constant_command_and_state_gaps() -> None:
    """A command held constant (collinear with the bias: only their sum is identifiable), an
    extra regressor, 5 % of the states NaN (held): the same relative errors at every scale."""
    def relative_errors(scale: float) -> np.ndarray:
        n = 300
        rng = np.random.default_rng(10)
        s = np.zeros(n + 1)
        s[0] = 0.5 * scale
        for t in range(n):
            s[t + 1] = 0.7 * s[t] + 0.3 * scale + scale * 0.1 * math.sin(0.2 * t)
        fm = atom("forward_model")
        errs, gap = [], rng.random(n) < 0.05
        for t in range(n):
            out = fm.step({"state": math.nan if gap[t] else float(s[t]), "command": 0.5 * scale,
                           "drive": scale * math.sin(0.2 * t)}, 0.01 * t)
            errs.append(out["error"])
        clean = ~(gap | np.r_[False, gap[:-1]])  # errors at and just after a held state differ
        return (np.array(errs) / np.var(s[n // 2:]))[clean][n // 2:]

    unit = relative_errors(1.0)
    assert np.max(unit) < 1e-4 and np.median(unit) < 1e-5  # the held samples were learnt from
    for scale in (1e-4, 1e4):
        assert np.allclose(relative_errors(scale), unit, rtol=1e-6, atol=1e-12)


# -- 4. kmeans follows its window --------------------------------------------------------------

def blob_stream(n: int, shift_at: int, d: int, seed: int) -> np.ndarray:
    """Three blobs (sd 0.5, centres 4 apart on average), all moved by 8 at ``shift_at``."""
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0], [4.0, 1.0], [1.0, 5.0]]) if d == 2 else \
        rng.uniform(-4, 4, (3, d))
    X = centres[rng.integers(0, 3, n)] + 0.5 * rng.standard_normal((n, d))
    X[shift_at:] += 8.0
    return X


def inertia_ratio(km: AtomType, X: np.ndarray, window: int) -> float:
    from sklearn.cluster import KMeans
    W = X[-window:]
    C = km.centres()
    ours = float(np.sum(np.min(((W[:, None] - C[None]) ** 2).sum(axis=-1), axis=1)))
    return ours / KMeans(n_clusters=len(C), n_init=10, random_state=0).fit(W).inertia_


@pytest.mark.parametrize("d", [1, 2, 5])
def test_kmeans_tracks_a_shift_and_a_long_stationary_stream(d: int) -> None:
    """With MiniBatchKMeans counts that only grew, the inertia was 7.5-11x that of KMeans on
    the window 1,000 ticks after the shift, and 17x after 10,000 more ticks."""
    window = 200
    X = blob_stream(12000, 2000, d, 12)
    km = atom("kmeans", 13, k=3, window=window, batch=20)
    for t, x in enumerate(X):
        km.step({"x": x if d > 1 else float(x[0])}, 0.01 * t)
        if t + 1 == 3000:
            assert inertia_ratio(km, X[:3000], window) <= 1.5
    assert inertia_ratio(km, X, window) <= 1.5


def test_kmeans_labels_stay_stable_and_awkward_inputs_are_contained() -> None:
    X = blob_stream(1500, 10**9, 2, 14)
    km = atom("kmeans", 15, k=3, window=200, batch=20)
    labels = []
    for t, x in enumerate(X):
        x = x.copy()
        if t % 11 == 0:
            x[t % 2] = math.nan  # a lost component holds the previous sample's
        labels.append(km.step({"x": x}, 0.01 * t)["label"])
    whole = np.arange(len(X)) % 11 != 0
    late = np.array(labels)[-500:][whole[-500:]]
    ref = np.argmin(((X[-500:, None] - km.centres()[None]) ** 2).sum(-1), axis=1)[whole[-500:]]
    assert np.mean(late == ref) > 0.99  # the labels of 500 ticks agree with the final centres
    const = atom("kmeans", 16, k=3, window=50, batch=10)
    outs = [const.step({"x": np.array([1e-9, -3.0])}, 0.0) for _ in range(120)]
    assert np.all(np.isfinite(const.centres())) and outs[-1]["label"] in (0.0, 1.0, 2.0)
    assert np.allclose(outs[-1]["centre"], [1e-9, -3.0])


@pytest.mark.parametrize("dx, dy", [(1, 3), (3, 3)])
def test_ksg_dense_and_tree_paths_agree(dx: int, dy: int,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    from molc.stdlib_atoms import information
    x, y = gaussian_pair(300, 0.5, 17, 3)
    x = x[:, :dx]
    x = np.round(x, 1)  # ties too
    dense = ksg_mi(x, y, 3, np.random.default_rng(0))
    monkeypatch.setattr(information, "KSG_DENSE", 10)
    assert ksg_mi(x, y, 3, np.random.default_rng(0)) == dense
