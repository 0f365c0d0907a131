"""Information-theoretic atoms over sliding windows: mutual information between two signals
(Fig. 7: "the highest mutual information between the sensor and motor time windows"),
predictive information of one signal, and Granger causality ("It is of course possible to have
atoms with somewhat different information measures, for example predictive information may be
used, or Granger causality", Fernando & Vasas 2013). All values are in nats.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Any, Mapping

import numpy as np

from ._values import Ring, is_bad, vector
from .contract import ALL_STATE, AtomType, ParamKind, ParamSpec, PortSpec
from .contract import ATOM_BYTES, FLOAT_BYTES, FLOP_SECONDS, STEP_SECONDS, Cost

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM


def quantise(a: np.ndarray, bins: int, resolution: float = 0.0) -> np.ndarray:
    """Equal-width binning of each column of ``a`` (n x d) over its own [min, max] into ``bins``
    cells, then one joint label per row (mixed radix). A constant column is one cell. With
    ``resolution`` > 0 no cell is narrower than ``resolution`` (the signal's units, e.g. a joint
    encoder's step): a column that varies by less than that within the window is one cell, so
    numerical noise (a still joint jittering by 1e-10 rad) is not binned into information."""
    a = np.asarray(a, dtype=float).reshape(len(a), -1)
    lo, hi = a.min(axis=0), a.max(axis=0)
    cell = np.maximum((hi - lo) / bins, resolution)
    cell = np.where(cell > 0, cell, 1.0)
    cells = np.clip(np.floor((a - lo) / cell), 0, bins - 1).astype(np.int64)
    if cells.shape[1] == 1:
        return cells[:, 0]
    labels = np.zeros(len(a), dtype=np.int64)
    for j in range(cells.shape[1]):
        labels = labels * bins + cells[:, j]
    return labels


def discrete_mi(lx: np.ndarray, ly: np.ndarray) -> float:
    """Plug-in mutual information (nats) of two label sequences: sum p(x,y) log p(x,y)/p(x)p(y),
    the quantity ``sklearn.metrics.mutual_info_score`` computes."""
    n = lx.size
    if n == 0:
        return 0.0

    def compact(labels: np.ndarray) -> np.ndarray:
        if labels.max() < 4 * n + 64:  # small label space: use the labels as they are
            return labels - labels.min()
        return np.unique(labels, return_inverse=True)[1]

    ix, iy = compact(lx), compact(ly)
    nx, ny = int(ix.max()) + 1, int(iy.max()) + 1
    if nx == 1 or ny == 1:  # a constant sequence shares no information (exactly, not ~1e-18)
        return 0.0
    joint = np.bincount(ix * ny + iy, minlength=nx * ny).reshape(nx, ny).astype(float)
    pxy = joint / n
    px, py = pxy.sum(axis=1), pxy.sum(axis=0)
    nz = pxy > 0
    mi = float(np.sum(pxy[nz] * (np.log(pxy[nz]) - np.log(np.outer(px, py)[nz]))))
    return mi if mi > 1e-12 else 0.0  # rounding of exactly independent labels reads as 0


#: up to this many samples KSG of vectors works on dense distance matrices, not k-d trees
KSG_DENSE = 400


def _dense_bytes(window: int) -> int:
    """The scratch of KSG on dense matrices: four n x n float matrices at n = min(window,
    ``KSG_DENSE``) (the two marginal distances, their maximum and its partition)."""
    n = min(window, KSG_DENSE)
    return 4 * FLOAT_BYTES * n * n


def _max_distances(a: np.ndarray) -> np.ndarray:
    """The n x n matrix of max-norm distances between the rows of ``a``."""
    d = np.abs(a[:, :1] - a[:, 0])
    for j in range(1, a.shape[1]):  # column by column: a reduction over a short axis is slow
        np.maximum(d, np.abs(a[:, j:j + 1] - a[:, j]), out=d)
    return d


def ksg_mi(x: np.ndarray, y: np.ndarray, k: int = 3,
           rng: np.random.Generator | None = None) -> float:
    """Kraskov-Stögbauer-Grassberger estimator 1 of I(X;Y) in nats (Kraskov et al. 2004, Phys.
    Rev. E 69, 066138), with the max-norm in the joint space, each column centred and scaled to
    unit variance first; clipped at 0. Exact repeats (a quantised sensor, a held command) give
    neighbourhoods of zero width, where the estimator is undefined: as
    ``sklearn.feature_selection.mutual_info_regression`` does, every scaled value gets noise of
    1e-10 (a ten-billionth of the column's spread) drawn from ``rng`` (a fixed-seed generator
    when none is given, so the estimate is deterministic either way). A constant x or y gives
    exactly 0."""
    from scipy.spatial import cKDTree
    from scipy.special import digamma
    x = np.asarray(x, dtype=float).reshape(len(x), -1)
    y = np.asarray(y, dtype=float).reshape(len(y), -1)
    n = len(x)
    if n <= k + 1 or np.all(np.ptp(x, axis=0) == 0) or np.all(np.ptp(y, axis=0) == 0):
        return 0.0
    rng = np.random.default_rng(0) if rng is None else rng

    def unit(a: np.ndarray) -> np.ndarray:
        a = a - a.mean(axis=0)
        sd = a.std(axis=0)
        a = a / np.where(sd > 0, sd, 1.0)
        return a + 1e-10 * rng.standard_normal(a.shape)

    x, y = unit(x), unit(y)
    if n <= KSG_DENSE and max(x.shape[1], y.shape[1]) > 1:  # cheaper than trees here
        dx, dy = _max_distances(x), _max_distances(y)
        eps = np.partition(np.maximum(dx, dy), k, axis=1)[:, k]  # column 0: the point itself
    else:
        xy = np.hstack([x, y])
        dx = dy = None
        eps = cKDTree(xy).query(xy, k=k + 1, p=np.inf)[0][:, -1]

    def within(a: np.ndarray, da: np.ndarray | None) -> np.ndarray:
        """How many other points lie strictly closer than eps (max-norm) in the marginal."""
        if a.shape[1] == 1:  # sorted search: O(n log n) without a tree
            v = a[:, 0]
            srt = np.sort(v)
            return (np.searchsorted(srt, v + eps, side="left")
                    - np.searchsorted(srt, v - eps, side="right") - 1)
        if da is not None:
            return np.count_nonzero(da < eps[:, None], axis=1) - 1
        return cKDTree(a).query_ball_point(a, np.nextafter(eps, 0.0), p=np.inf,
                                            return_length=True) - 1

    nx, ny = within(x, dx), within(y, dy)
    mi = digamma(n) + digamma(k) - np.mean(digamma(nx + 1)) - np.mean(digamma(ny + 1))
    return max(0.0, float(mi)) if math.isfinite(mi) else 0.0


class _Series(AtomType):
    """Shared bookkeeping. Time is counted in ticks: an input holding NaN/inf is a gap at that
    tick (never a shifted sample), so a lag or an autoregressive order means the same ticks
    before and after a gap. A change of an input's width restarts the windows. These measures
    learn nothing: their windows of raw samples are transient working state (no learned
    registers)."""

    def reset(self) -> None:
        self._last = 0.0
        self._width: dict[str, int] = {}

    def _samples(self, inputs: Mapping[str, Any], names: tuple[str, ...],
                 rings: tuple[Any, ...]) -> list[np.ndarray | None]:
        """The inputs ``names`` as vectors, None for one that holds NaN/inf (a gap this tick);
        a change of a valid input's width first empties ``rings`` (anything with ``clear``)."""
        vs: list[np.ndarray | None] = []
        changed = False
        for name in names:
            raw = inputs.get(name, math.nan)
            if is_bad(raw):
                vs.append(None)
                continue
            v = vector(raw)
            changed = changed or self._width.get(name, v.size) != v.size
            self._width[name] = v.size
            vs.append(v)
        if changed:
            for ring in rings:
                ring.clear()
        return vs


#: neighbours of the KSG estimate that binned estimators use for vectors
VECTOR_K = 3


class MutualInformation(_Series):
    """Mutual information I(x[t-lag]; y[t]) over the last ``window`` sample pairs; the lag is in
    ticks, and a tick where x[t-lag] or y[t] holds NaN/inf gives no pair (the others stay
    aligned). ``binned``: equal-width binning of each signal over its range in the window into
    ``bins`` cells, plug-in estimate (equal to ``sklearn.metrics.mutual_info_score`` of the same
    labels); ``resolution`` > 0 makes no cell narrower than that.
    ``knn``: the KSG estimator with ``k`` neighbours (Kraskov et al. 2004), exact ties broken
    by noise from the atom's generator. Vectors are always estimated with
    KSG (``k`` neighbours), whatever ``estimator`` says: a joint histogram of bins**d cells is
    nearly empty in a window, and its plug-in estimate reads independent 5-d signals as ~6
    nats. The detector of sensorimotor contingencies of Fig. 7 (bind x to a motor
    key, y to a sensor key; 0 until 4 (binned) or k+2 (knn) pairs are in)."""

    name = "mutual_information"
    params = (
        ParamSpec("estimator", E, "binned", choices=("binned", "knn")),
        ParamSpec("window", I, 100, 10, 10000, doc="sample pairs"),
        ParamSpec("bins", I, 8, 2, 64, doc="cells per signal (binned)"),
        ParamSpec("k", I, 3, 1, 20, doc="neighbours (knn)"),
        ParamSpec("lag", I, 0, 0, 100, doc="x is taken lag ticks before y"),
        ParamSpec("resolution", F, 0.0, 0.0, 1e6,
                  doc="smallest bin width, signal units (binned); 0 = none"),
    )
    inputs = (PortSpec("x", None), PortSpec("y", None))
    outputs = (PortSpec("value", (), doc="nats"),)
    summary = "mutual information I(x[t-lag]; y[t]) over a window (binned or KSG kNN)"
    keeps = 'nothing: it learns nothing'
    afresh = 'the window of sample pairs: no pair joins two trials'
    transient = ALL_STATE

    @classmethod
    def cost(cls, params, sizes):
        """Two windows of samples; each step estimates over the whole window: binning, or the
        KSG estimator (vectors always), on k-d trees (measured: about 0.34 µs per n log2 n at
        k = 3) or, up to ``KSG_DENSE`` samples of vectors, on four dense n x n matrices."""
        w, dx, dy = int(params["window"]), sizes.get("x", 1), sizes.get("y", 1)
        held = FLOAT_BYTES * (2 * w * (dx + dy) + (int(params["lag"]) + 1) * dx)
        if params["estimator"] == "knn" or max(dx, dy) > 1:
            k = int(params["k"])
            seconds = 3.4e-7 * w * max(1.0, math.log2(w)) * (k + 1) / 4 * (dx + dy) / 2
            scratch = max(FLOAT_BYTES * w * (6 * (dx + dy) + 3 * (k + 1)),
                          _dense_bytes(w) if max(dx, dy) > 1 else 0)
        else:
            seconds = 60 * FLOP_SECONDS * w * (dx + dy)
            scratch = FLOAT_BYTES * w * 6 * (dx + dy)
        return Cost(ATOM_BYTES + held, scratch, STEP_SECONDS + seconds)

    def reset(self) -> None:
        super().reset()
        self._xs: deque[np.ndarray | None] = deque(maxlen=int(self.p["lag"]) + 1)
        self._px = Ring(int(self.p["window"]))
        self._py = Ring(int(self.p["window"]))

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        x, y = self._samples(inputs, ("x", "y"), (self._xs, self._px, self._py))
        xs = self._xs
        xs.append(x)  # one entry per tick, None for a gap
        past = xs[0] if len(xs) == xs.maxlen else None
        if past is None or y is None:
            return {"value": self._last}
        self._px.append(past)
        self._py.append(y)
        self._last = self.estimate()
        return {"value": self._last}

    def estimate(self) -> float:
        """The current estimate over the window (nats)."""
        n = len(self._py)
        knn = self.p["estimator"] == "knn" or self._px.width != 1 or self._py.width != 1
        if n < (int(self.p["k"]) + 2 if knn else 4):
            return 0.0
        X, Y = self._px.array(), self._py.array()
        with np.errstate(all="ignore"):
            if knn:
                return ksg_mi(X, Y, int(self.p["k"]), self.rng)
            bins, res = int(self.p["bins"]), float(self.p.get("resolution", 0.0))
            return discrete_mi(quantise(X, bins, res), quantise(Y, bins, res))


class PredictiveInformation(_Series):
    """Predictive information I(x[t-lag]; x[t]) of one signal over the last ``window`` pairs
    (Bialek, Nemenman & Tishby 2001; with lag 1 the one-step "predictive information" used for
    self-organised robot behaviour by Ay et al. 2008): the signal is binned once over its range
    in the window into ``bins`` cells, plug-in estimate in nats. The lag is in ticks: a NaN/inf
    tick gives no pair. A vector signal is estimated with KSG (3 neighbours, as
    ``mutual_information``'s ``knn``) instead: its joint histogram would be nearly empty."""

    name = "predictive_information"
    params = (ParamSpec("window", I, 100, 10, 10000, doc="sample pairs"),
              ParamSpec("bins", I, 8, 2, 64, doc="cells"),
              ParamSpec("lag", I, 1, 1, 100, doc="ticks between past and future"))
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", (), doc="nats"),)
    summary = "predictive information I(x[t-lag]; x[t]) over a window (binned)"
    keeps = 'nothing: it learns nothing'
    afresh = 'the window of sample pairs: no pair joins two trials'
    transient = ALL_STATE

    @classmethod
    def cost(cls, params, sizes):
        n, d = int(params["window"]) + int(params["lag"]), sizes.get("x", 1)
        scratch = FLOAT_BYTES * n * (4 * d + 4)
        if d > 1:  # vectors: KSG (see MutualInformation.cost)
            scratch = max(scratch, _dense_bytes(int(params["window"])))
        return Cost(ATOM_BYTES + 3 * FLOAT_BYTES * n * d, scratch,
                    STEP_SECONDS + 60 * FLOP_SECONDS * n * d)

    def reset(self) -> None:
        super().reset()
        self._xs: deque[np.ndarray | None] = deque(maxlen=int(self.p["lag"]) + 1)
        self._past = Ring(int(self.p["window"]))
        self._future = Ring(int(self.p["window"]))

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        x, = self._samples(inputs, ("x",), (self._xs, self._past, self._future))
        xs = self._xs
        xs.append(x)
        past = xs[0] if len(xs) == xs.maxlen else None
        if past is None or x is None:
            return {"value": self._last}
        self._past.append(past)
        self._future.append(x)
        n = len(self._future)
        if n < (VECTOR_K + 2 if x.size > 1 else 4):
            self._last = 0.0
        elif x.size > 1:
            with np.errstate(all="ignore"):
                self._last = ksg_mi(self._past.array(), self._future.array(), VECTOR_K, self.rng)
        else:  # one binning over every sample of the window (past and future)
            labels = quantise(np.concatenate([self._past.array(), self._future.array()]),
                              int(self.p["bins"]))
            self._last = discrete_mi(labels[:n], labels[n:])
        return {"value": self._last}


class Granger(_Series):
    """Granger causality from x to y over the last ``window`` ticks in Geweke's (1982) form:
    log(det Σ_restricted / det Σ_full), where Σ are the residual covariances of least-squares
    vector autoregressions of y on its own past ``order`` values (restricted) and on the past of
    both y and x (full), with intercepts. The lags are ticks: a tick whose x or y holds NaN/inf
    is a gap, and every regression row that would use it is left out (the others stay
    aligned). 0 when x's past does not help predict y; 0 until there are enough rows to fit the
    full model."""

    name = "granger"
    params = (ParamSpec("window", I, 100, 10, 10000, doc="ticks"),
              ParamSpec("order", I, 2, 1, 10, doc="lags in each autoregression"))
    inputs = (PortSpec("x", None, doc="the putative cause"), PortSpec("y", None, doc="the effect"))
    outputs = (PortSpec("value", (), doc="nats (log ratio of residual variances), >= 0"),)
    summary = "Granger causality x -> y: log ratio of residual variances (Geweke 1982)"
    keeps = 'nothing: it learns nothing'
    afresh = 'the windows of both series'
    transient = ALL_STATE

    @classmethod
    def cost(cls, params, sizes):
        """Two windows; each step fits two least-squares autoregressions over the window."""
        n, p = int(params["window"]) + int(params["order"]), int(params["order"])
        dx, dy = sizes.get("x", 1), sizes.get("y", 1)
        q = 1 + p * (dx + dy)
        return Cost(ATOM_BYTES + FLOAT_BYTES * n * (dx + dy), FLOAT_BYTES * n * (3 * q + 4 * dy),
                    STEP_SECONDS + 10 * FLOP_SECONDS * n * q * q)

    def reset(self) -> None:
        super().reset()
        size = int(self.p["window"]) + int(self.p["order"])
        self._xr, self._yr = Ring(size), Ring(size)

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        x, y = self._samples(inputs, ("x", "y"), (self._xr, self._yr))
        if "x" not in self._width or "y" not in self._width:  # nothing to align with yet
            return {"value": self._last}
        self._xr.append(x if x is not None else np.full(self._width["x"], math.nan))
        self._yr.append(y if y is not None else np.full(self._width["y"], math.nan))
        with np.errstate(all="ignore"):
            self._last = self.estimate()
        return {"value": self._last}

    def estimate(self) -> float:
        """Geweke's measure over the current window (nats)."""
        p = int(self.p["order"])
        X, Y = self._xr.array(), self._yr.array()
        if len(Y) <= p:
            return 0.0
        dx, dy = X.shape[1], Y.shape[1]
        target = Y[p:]
        ylags = np.hstack([Y[p - i:len(Y) - i] for i in range(1, p + 1)])
        xlags = np.hstack([X[p - i:len(X) - i] for i in range(1, p + 1)])
        n = len(target)
        if not (math.isfinite(X.sum()) and math.isfinite(Y.sum())):  # gaps: drop their rows
            rows = np.isfinite(target).all(axis=1) & np.isfinite(ylags).all(axis=1) \
                & np.isfinite(xlags).all(axis=1)
            target, ylags, xlags = target[rows], ylags[rows], xlags[rows]
            n = len(target)
        if n < (dx + dy) * p + 3:
            return 0.0
        ones = np.ones((n, 1))
        restricted = np.hstack([ones, ylags])
        full = np.hstack([ones, ylags, xlags])

        def logdet_residual(A: np.ndarray) -> float:
            coef, *_ = np.linalg.lstsq(A, target, rcond=None)
            res = target - A @ coef
            cov = np.atleast_2d(res.T @ res / n)
            scale = float(np.trace(np.atleast_2d(target.T @ target / n))) + 1e-300
            sign, ld = np.linalg.slogdet(cov + 1e-12 * scale * np.eye(dy))
            return ld if sign > 0 else -700.0

        try:
            v = logdet_residual(restricted) - logdet_residual(full)
        except np.linalg.LinAlgError:
            return self._last
        return max(0.0, float(v)) if math.isfinite(v) else 0.0


INFORMATION_TYPES = (MutualInformation, PredictiveInformation, Granger)
