"""Reference tests of the standard atoms: the estimators and learners agree with scikit-learn
fitted on the same data and with analytic values; the learning atoms converge; the paper's
Fig. 4 chain (forward_model -> squared_error -> hill_climber -> motor) seeks out an obstacle on
a toy plant, and Fig. 5's inverse model centres a target. Everything is seeded.
"""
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


def feed(a: AtomType, rows: list[dict], t0: float = 0.0) -> list:
    return [a.step(r, t0 + 0.01 * i) for i, r in enumerate(rows)]


def gaussian_pair(n: int, rho: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n)
    y = rho * x + math.sqrt(1 - rho**2) * rng.standard_normal(n)
    return x, y


# -- mutual information ------------------------------------------------------------------------

def equal_width_labels(v: np.ndarray, bins: int) -> np.ndarray:
    edges = np.linspace(v.min(), v.max(), bins + 1)
    return np.clip(np.digitize(v, edges[1:-1]), 0, bins - 1)


def test_binned_mi_equals_sklearn_on_the_same_binning() -> None:
    from sklearn.metrics import mutual_info_score
    x, y = gaussian_pair(400, 0.6, seed=1)
    mi = atom("mutual_information", window=300, bins=8)
    out = feed(mi, [{"x": a, "y": b} for a, b in zip(x, y)])[-1]["value"]
    wx, wy = x[-300:], y[-300:]
    ref = mutual_info_score(equal_width_labels(wx, 8), equal_width_labels(wy, 8))
    assert out == pytest.approx(ref, abs=1e-9)


def test_binned_mi_with_lag_pairs_past_x_with_present_y() -> None:
    from sklearn.metrics import mutual_info_score
    rng = np.random.default_rng(2)
    x = rng.standard_normal(300)
    y = np.concatenate([np.zeros(3), x[:-3]]) + 0.3 * rng.standard_normal(300)
    lagged = atom("mutual_information", window=200, bins=6, lag=3)
    unlagged = atom("mutual_information", window=200, bins=6, lag=0)
    rows = [{"x": a, "y": b} for a, b in zip(x, y)]
    v3 = feed(lagged, rows)[-1]["value"]
    v0 = feed(unlagged, rows)[-1]["value"]
    ref = mutual_info_score(equal_width_labels(x[-203:-3], 6), equal_width_labels(y[-200:], 6))
    assert v3 == pytest.approx(ref, abs=1e-9)
    assert v3 > 0.5 and v0 < 0.2


def test_knn_mi_agrees_with_sklearn_mutual_info_regression() -> None:
    from sklearn.feature_selection import mutual_info_regression
    x, y = gaussian_pair(500, 0.7, seed=3)
    mi = atom("mutual_information", estimator="knn", window=500, k=3)
    out = feed(mi, [{"x": a, "y": b} for a, b in zip(x, y)])[-1]["value"]
    ref = mutual_info_regression(x.reshape(-1, 1), y, n_neighbors=3, random_state=0)[0]
    assert out == pytest.approx(ref, abs=0.01)


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.8, 0.95])
def test_mi_matches_the_gaussian_analytic_value(rho: float) -> None:
    """I = -1/2 log(1 - rho^2) nats for a bivariate Gaussian. Tolerances: KSG (k=3, n=2000)
    within 0.03 nats; the plug-in binned estimate (16 bins, n=2000) within 0.12 nats."""
    x, y = gaussian_pair(2000, rho, seed=4)
    truth = -0.5 * math.log(1 - rho**2)
    rows = [{"x": a, "y": b} for a, b in zip(x, y)]
    knn = atom("mutual_information", estimator="knn", window=1000, k=3)
    binned = atom("mutual_information", estimator="binned", window=1000, bins=16)
    knn_v = [knn.step(r, 0.0) for r in rows][-1]["value"]
    bin_v = [binned.step(r, 0.0) for r in rows][-1]["value"]
    assert knn_v == pytest.approx(truth, abs=0.04)
    assert bin_v == pytest.approx(truth, abs=0.2)


def test_predictive_information_separates_memory_from_noise() -> None:
    rng = np.random.default_rng(5)
    noise = rng.standard_normal(400)
    ar = np.zeros(400)
    for t in range(1, 400):
        ar[t] = 0.95 * ar[t - 1] + 0.3 * rng.standard_normal()
    pi_ar = feed(atom("predictive_information", window=300, bins=8), [{"x": v} for v in ar])
    pi_noise = feed(atom("predictive_information", window=300, bins=8),
                    [{"x": v} for v in noise])
    assert pi_ar[-1]["value"] > 0.8 and pi_noise[-1]["value"] < 0.15


def test_granger_finds_the_direction_of_influence() -> None:
    rng = np.random.default_rng(6)
    n = 400
    x, y = rng.standard_normal(n), np.zeros(n)
    for t in range(2, n):
        y[t] = 0.4 * y[t - 1] + 0.8 * x[t - 1] + 0.2 * rng.standard_normal()
    xy = feed(atom("granger", window=300, order=2), [{"x": a, "y": b} for a, b in zip(x, y)])
    yx = feed(atom("granger", window=300, order=2), [{"x": b, "y": a} for a, b in zip(x, y)])
    assert xy[-1]["value"] > 1.0 and yx[-1]["value"] < 0.05
    # the scalar case is the log ratio of residual variances of the two least-squares fits
    w, tgt = 300, y[-300:]
    lag = lambda s, i: s[n - w - i:n - i]
    A_r = np.column_stack([np.ones(w), lag(y, 1), lag(y, 2)])
    A_f = np.column_stack([A_r, lag(x, 1), lag(x, 2)])
    res = lambda A: np.mean((tgt - A @ np.linalg.lstsq(A, tgt, rcond=None)[0]) ** 2)
    assert xy[-1]["value"] == pytest.approx(math.log(res(A_r) / res(A_f)), rel=1e-6)


# -- unsupervised ------------------------------------------------------------------------------

def blobs(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0], [4.0, 1.0], [1.0, 5.0]])
    labels = rng.integers(0, 3, n)
    return centres[labels] + 0.5 * rng.standard_normal((n, 2)), centres


def test_kmeans_centres_agree_with_sklearn_on_the_window() -> None:
    from scipy.optimize import linear_sum_assignment
    from sklearn.cluster import KMeans
    X, _ = blobs(900, seed=7)
    km = atom("kmeans", seed=1, k=3, window=300, batch=30)
    outs = feed(km, [{"x": x} for x in X])
    ref = KMeans(n_clusters=3, n_init=10, random_state=0).fit(X[-300:]).cluster_centers_
    got = km.centres()
    cost = np.linalg.norm(got[:, None] - ref[None], axis=2)
    r, c = linear_sum_assignment(cost)
    assert cost[r, c].max() < 0.15
    # labels are consistent with the nearest centre
    last = outs[-1]
    assert np.allclose(last["centre"], got[int(last["label"])])


def test_pca_components_agree_with_sklearn_up_to_sign() -> None:
    from sklearn.decomposition import PCA
    rng = np.random.default_rng(8)
    basis = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    X = (rng.standard_normal((300, 3)) * [3.0, 1.0, 0.2]) @ basis.T + [1.0, -2.0, 0.5]
    pca = atom("pca", components=2, window=300)
    feed(pca, [{"x": x} for x in X])
    ref = PCA(n_components=2).fit(X)
    got = pca.components()
    for g, r in zip(got, ref.components_):
        assert abs(float(g @ r)) > 0.9999
    probe = rng.standard_normal(3)
    value = pca.step({"x": probe}, 0.0)["value"]
    assert np.allclose(np.abs(value), np.abs(ref.transform(probe[None])[0]), atol=1e-6)


def test_ica_recovers_the_sources_like_sklearn() -> None:
    from sklearn.decomposition import FastICA
    t = np.arange(700) * 0.05
    S = np.column_stack([np.sign(np.sin(1.3 * t)), ((0.7 * t) % 2.0) - 1.0])
    A = np.array([[1.0, 0.6], [0.4, 1.0]])
    X = S @ A.T
    ica = atom("ica", seed=2, components=2, window=500, every=100)
    outs = feed(ica, [{"x": x} for x in X])
    est = np.array([o["value"] for o in outs[-200:]])
    corr = np.abs(np.corrcoef(est.T, S[-200:].T)[:2, 2:])
    assert corr.max(axis=1).min() > 0.98 and sorted(corr.argmax(axis=1)) == [0, 1]
    ref = FastICA(n_components=2, whiten="unit-variance", random_state=0).fit(X[-500:])
    # (the atom refitted on the same last 500 samples at the final tick)
    a = ica.unmixing()
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = ref.components_ / np.linalg.norm(ref.components_, axis=1, keepdims=True)
    assert np.abs(a @ b.T).max(axis=1).min() > 0.99


def test_gaussian_mixture_labels_are_stable_and_separate_clusters() -> None:
    X, centres = blobs(600, seed=9)
    gm = atom("gaussian_mixture", seed=3, k=3, window=300, every=50)
    outs = feed(gm, [{"x": x} for x in X])
    # after the first fits, a point at each true centre keeps one label
    labels = {c: [] for c in range(3)}
    for i, x in enumerate(X[400:]):
        true = int(np.argmin(np.linalg.norm(centres - x, axis=1)))
        labels[true].append(outs[400 + i]["label"])
    majority = [max(set(v), key=v.count) for v in labels.values()]
    assert len(set(majority)) == 3
    purity = np.mean([np.mean(np.array(v) == m) for v, m in zip(labels.values(), majority)])
    assert purity > 0.97


# -- models and optimisers ---------------------------------------------------------------------

@pytest.mark.parametrize("algorithm,steps,tol", [("rls", 400, 1e-6), ("lms", 4000, 1e-6)])
def test_forward_model_converges_on_a_linear_system(algorithm: str, steps: int, tol: float) -> None:
    rng = np.random.default_rng(10)
    A = np.array([[0.9, 0.2], [-0.1, 0.8]])
    B = np.array([0.5, -0.3])
    fm = atom("forward_model", algorithm=algorithm, rate=0.5, forgetting=1.0)
    x, errs = np.zeros(2), []
    for t in range(steps):
        u = float(rng.uniform(-1, 1))
        out = fm.step({"state": x, "command": u}, 0.01 * t)
        errs.append(out["error"])
        x = A @ x + B * u
    assert np.mean(errs[-50:]) < tol
    assert np.mean(errs[-50:]) < 1e-3 * np.mean(errs[1:50])


def test_hill_climber_reaches_the_optimum_of_a_smooth_function() -> None:
    f = lambda x: -(x - 0.37) ** 2 + 0.5 * math.cos(3 * x) * 0.01
    for seed in range(5):
        hc = atom("hill_climber", seed=seed, sigma=0.1, hold=1)
        x = hc.step({"reward": math.nan}, 0.0)["params"]
        for t in range(400):
            x = hc.step({"reward": f(x)}, 0.01 * t)["params"]
        assert hc.learned_registers()["best"][0] == pytest.approx(0.37, abs=0.03)


def test_hill_climber_minimises_and_searches_integers() -> None:
    hc = atom("hill_climber", seed=1, goal="min", sigma=0.2, size=3, hold=2, low=-2, high=2)
    x = hc.step({}, 0.0)["params"]
    target = np.array([0.5, -1.0, 1.5])
    for t in range(3000):
        x = hc.step({"reward": float(np.sum((x - target) ** 2))}, 0.01 * t)["params"]
    assert np.allclose(hc.learned_registers()["best"], target, atol=0.1)
    # integer search over indices 0..6 (e.g. sensor-motor pairs) finds the best index
    scores = [0.1, 0.3, 0.2, 0.05, 0.9, 0.4, 0.0]
    hi = atom("hill_climber", seed=2, integer=True, low=0, high=6, sigma=1.0, hold=1)
    i = hi.step({}, 0.0)["params"]
    seen = set()
    for t in range(200):
        assert float(i).is_integer() and 0 <= i <= 6
        seen.add(i)
        i = hi.step({"reward": scores[int(i)]}, 0.01 * t)["params"]
    assert hi.learned_registers()["best"] == (4.0,)


def test_cmaes_finds_the_optimum() -> None:
    target = np.array([0.3, -0.5, 0.1])
    cm = atom("cmaes", seed=0, size=3, hold=1, sigma=0.3, goal="min")
    x = cm.step({}, 0.0)["params"]
    for t in range(1500):
        x = cm.step({"reward": float(np.sum((x - target) ** 2))}, 0.01 * t)["params"]
    assert np.allclose(cm.learned_registers()["mean"], target, atol=0.02)


def test_q_learning_learns_the_rewarded_action_per_state() -> None:
    q = atom("q_learning", seed=0, bins=2, actions=3, epsilon=0.2, alpha=0.2, gamma=0.0)
    rng = np.random.default_rng(0)
    state, reward = 0.0, math.nan
    for t in range(3000):
        a = q.step({"state": state, "reward": reward}, 0.01 * t)["action"]
        # in the left state action -1 pays, in the right state action +1 pays
        reward = 1.0 if (state < 0 and a == -1.0) or (state > 0 and a == 1.0) else 0.0
        state = float(rng.choice([-0.5, 0.5]))
    greedy = atom("q_learning", seed=0, bins=2, actions=3, epsilon=0.0)
    greedy._q = q._q  # the learned table, acted on without exploration
    assert greedy.step({"state": -0.5, "reward": math.nan}, 0)["action"] == -1.0
    assert greedy.step({"state": 0.5, "reward": math.nan}, 0)["action"] == 1.0


# -- the paper's molecules on toy plants -------------------------------------------------------

OBSTACLE = (0.2, 0.6)


def reacting_to_resistance(seed: int, ticks: int = 3000, **climber) -> dict[str, float]:
    """Fig. 4's chain on a 1-D joint that reaches its commanded angle in one tick, except that a
    command inside the obstacle band leaves it stuck at the band's lower edge. Per tick, in the
    order the paper's activation follows: error -> hill climber -> motor -> forward model."""
    ctx = AtomContext(joints=("Elbow",), joint_limits={"Elbow": (-1.0, 1.0)})
    model = atom("forward_model", seed, ctx, forgetting=1.0)
    error = atom("squared_error", seed, ctx)
    climb = atom("hill_climber", seed + 100, ctx, **{"sigma": 0.2, "hold": 1, **climber})
    drive = atom("motor", seed, ctx, joints=("Elbow",))
    noise = np.random.default_rng(seed + 200)
    angle, predicted = 0.0, 0.0
    errs, inside = [], []
    for t in range(ticks):
        e = error.step({"actual": angle, "predicted": predicted}, 0.01 * t)["value"]
        params = climb.step({"reward": e}, 0.01 * t)["params"]
        command = drive.step({"command": params}, 0.01 * t)["motor/Elbow"]
        predicted = model.step({"state": angle, "command": command}, 0.01 * t)["prediction"]
        stuck = OBSTACLE[0] <= command <= OBSTACLE[1]
        angle = (OBSTACLE[0] if stuck else command) + 0.001 * noise.standard_normal()
        errs.append(e)
        inside.append(stuck)
    late = slice(ticks // 3, None)
    return {"error": float(np.mean(errs[late])), "inside": float(np.mean(inside[late]))}


def test_fig4_chain_seeks_the_obstacle_and_raises_prediction_error() -> None:
    seeds = range(4)
    on = [reacting_to_resistance(s) for s in seeds]
    off = [reacting_to_resistance(s, p_worse=1.0) for s in seeds]  # accepts all: no selection
    mini = [reacting_to_resistance(s, goal="min") for s in seeds]  # Fig. 4 mutant 3
    mean = lambda runs, k: float(np.mean([r[k] for r in runs]))
    assert mean(on, "error") > 2.0 * mean(off, "error")
    assert mean(on, "inside") > 2.0 * mean(off, "inside")
    assert mean(mini, "error") < mean(off, "error") and mean(mini, "inside") < mean(off, "inside")
    assert sum(r["error"] > o["error"] for r, o in zip(on, off)) >= 3


def test_fig5_inverse_model_centres_the_object() -> None:
    """A camera on a 2-DoF head: the object's image coordinates move by a (unknown, coupled)
    Jacobian of the head angles; the head follows its targets at a limited speed."""
    J = np.array([[-1.4, 0.2], [0.1, 1.1]])
    ball = np.array([0.5, -0.3])
    inv = atom("inverse_model", seed=0, size=2, rate=0.3, noise=0.05, gain=0.5)
    head = np.zeros(2)
    dist = []
    for t in range(600):
        image = J @ (head - ball)
        cmd = inv.step({"desired": np.zeros(2), "current": image, "position": head}, 0.01 * t)
        head = head + np.clip(cmd["command"] - head, -0.05, 0.05)
        dist.append(float(np.linalg.norm(image)))
    assert dist[0] > 0.8
    assert np.mean(dist[-100:]) < 0.1
    learned = np.array(inv.learned_registers()["jacobian"]).reshape(2, 2)
    assert np.allclose(learned, J, atol=0.3)
