"""Unsupervised learning atoms over a sliding window of their input ("atoms can contain
unsupervised learning algorithms, e.g. EM algorithms, K-means clustering, Principle Component
Analysis, Independent Component Analysis", Fernando & Vasas 2013). The algorithms are
scikit-learn's, seeded from the injected generator; this module only supplies the online
bookkeeping: a bounded buffer, when to (re)fit, and keeping labels and components consistent
across refits (matched to the previous fit by the Hungarian method, signs aligned).
"""
from __future__ import annotations

import math
import warnings
from collections import deque
from typing import Any, Mapping

import numpy as np

from ._values import is_bad, seed_from, shaped, vector
from .contract import AtomType, ParamKind, ParamSpec, PortSpec
from .contract import ATOM_BYTES, FLOAT_BYTES, FLOP_SECONDS, STEP_SECONDS, Cost, size_shape, value_bytes

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM


class _Window(AtomType):
    """Shared bookkeeping: a bounded buffer of the last ``window`` finite input vectors (NaN
    components hold the previous sample's value) and a count of samples since the last fit.
    A change of input width restarts the buffer."""

    inputs = (PortSpec("x", None, doc="a vector (or scalar) sample"),)

    def reset(self) -> None:
        self._buf: deque[np.ndarray] = deque(maxlen=int(self.p["window"]))
        self._since = 0
        self._model: Any = None
        self._dim: int | None = None

    def _take(self, inputs: Mapping[str, Any]) -> np.ndarray:
        raw = inputs.get("x", math.nan)
        x = vector(raw, math.nan)
        if is_bad(raw):
            prev = self._buf[-1] if self._buf and self._buf[-1].size == x.size else None
            x = np.where(np.isfinite(x), x, prev if prev is not None else 0.0)
            x = np.nan_to_num(x, nan=0.0, posinf=1e12, neginf=-1e12)
        if self._dim != x.size:
            self._buf.clear()
            self._model, self._dim, self._since = None, x.size, 0
            self._restart()
        x = x.copy()
        self._buf.append(x)
        self._since += 1
        return x

    def _restart(self) -> None:
        """Forget what depended on the input width (subclasses extend)."""

    def data(self) -> np.ndarray:
        """The buffered samples as an (n, dim) array."""
        return np.array(self._buf)




def _windowed_cost(window: int, width: int, scratch: float, seconds: float,
                   model: float = 10_000) -> Cost:
    """A window of ``window`` samples (one small array each) plus a fitted model, refitted
    over the window (``scratch`` bytes and ``seconds`` for one refit, the slowest step)."""
    return Cost(ATOM_BYTES + window * value_bytes(max(width, 2)) + model, scratch,
                STEP_SECONDS + seconds)


def _match(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """The permutation p minimising sum |old[i] - new[p[i]]| (Hungarian method)."""
    from scipy.optimize import linear_sum_assignment
    cost = np.linalg.norm(old[:, None, :] - new[None, :, :], axis=2)
    _, cols = linear_sum_assignment(cost)
    return cols


class KMeans(_Window):
    """Online k-means: scikit-learn's ``MiniBatchKMeans.partial_fit`` (Sculley 2010) applied to
    the whole bounded buffer of the last ``window`` samples every ``batch`` ticks (k-means++
    initialisation on the first fit, made once max(k, batch) samples are in; ``random_state``
    from the injected generator), so that the
    centres track k-means on the recent window. Outputs the nearest centre's index as ``label``
    (0 before the first fit) and that centre as ``centre``. Specific mutation: the default (k,
    window or batch by one step)."""

    name = "kmeans"
    params = (ParamSpec("k", I, 3, 1, 32, doc="clusters"),
              ParamSpec("window", I, 200, 10, 10000, doc="samples kept"),
              ParamSpec("batch", I, 20, 1, 10000, doc="ticks between partial fits"))
    outputs = (PortSpec("label", (), doc="index of the nearest centre"),
               PortSpec("centre", None, optional=True, doc="the nearest centre"))
    summary = "online k-means (MiniBatchKMeans.partial_fit over a sliding window)"

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"label": (), "centre": inputs.get("x")}

    @classmethod
    def cost(cls, params, sizes):
        w, d, k = int(params["window"]), sizes.get("x", 1), int(params["k"])
        return _windowed_cost(w, d, 2 * FLOAT_BYTES * w * (d + k), 50 * FLOP_SECONDS * w * d * k,
                              model=200_000)

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        x = self._take(inputs)
        k = int(self.p["k"])
        first = max(k, min(int(self.p["batch"]), int(self.p["window"])))
        due = self._since >= int(self.p["batch"])
        if len(self._buf) >= first and (due or self._model is None):
            from sklearn.cluster import MiniBatchKMeans
            if self._model is None:
                self._model = MiniBatchKMeans(n_clusters=k, random_state=seed_from(self.rng),
                                              n_init=3, batch_size=max(k, 64))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self._model.partial_fit(self.data())
            self._since = 0
        if self._model is None:
            return {"label": 0.0, "centre": shaped(x, True)}
        centres = self._model.cluster_centers_
        i = int(np.argmin(np.sum((centres - x) ** 2, axis=1)))
        return {"label": float(i), "centre": shaped(centres[i], True)}

    def centres(self) -> np.ndarray | None:
        """The current cluster centres (k x dim), or None before the first fit."""
        return None if self._model is None else np.array(self._model.cluster_centers_)

    def state(self) -> dict[str, Any]:
        c = self.centres()
        return {"centres": () if c is None else tuple(float(v) for v in c.ravel())}


class PCA(_Window):
    """Online principal component analysis: scikit-learn's ``IncrementalPCA`` (Ross et al. 2008)
    updated with ``partial_fit`` on each full window of ``window`` new samples (the first fit once
    ``window`` samples are in); outputs the projection of x on the leading ``components``
    (clamped to the input width), zeros before the first fit."""

    name = "pca"
    params = (ParamSpec("components", I, 1, 1, 16),
              ParamSpec("window", I, 200, 10, 10000, doc="samples per partial fit"))
    outputs = (PortSpec("value", None, doc="projection (scalar for 1 component)"),)
    summary = "incremental PCA (IncrementalPCA.partial_fit on each window)"

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"value": size_shape(int(params["components"]))}

    @classmethod
    def cost(cls, params, sizes):
        w, d = int(params["window"]), sizes.get("x", 1)
        return _windowed_cost(w, d, 6 * FLOAT_BYTES * w * d, 20 * FLOP_SECONDS * w * d * d)

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        x = self._take(inputs)
        c = min(int(self.p["components"]), x.size)
        if self._since >= int(self.p["window"]):
            from sklearn.decomposition import IncrementalPCA
            if self._model is None:
                self._model = IncrementalPCA(n_components=c)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self._model.partial_fit(self.data())
            self._since = 0
        if self._model is None or not hasattr(self._model, "components_"):
            return {"value": shaped(np.zeros(c), True)}
        m = self._model
        with np.errstate(all="ignore"):
            y = (x - m.mean_) @ m.components_.T
        return {"value": shaped(y, True)}

    def components(self) -> np.ndarray | None:
        """The principal axes (components x dim), or None before the first fit."""
        return None if self._model is None else np.array(self._model.components_)


class ICA(_Window):
    """Independent component analysis: scikit-learn's ``FastICA`` (Hyvärinen & Oja 2000,
    logcosh contrast, unit-variance whitening) refitted on the last ``window`` samples every
    ``every`` ticks (first fit once the window is full), seeded from the injected generator.
    Successive fits are matched to the previous one by absolute correlation of the unmixing rows
    (Hungarian method) and sign-aligned, so each output keeps tracking the same source. Outputs
    the estimated sources for x (zeros before the first fit)."""

    name = "ica"
    params = (ParamSpec("components", I, 2, 1, 16),
              ParamSpec("window", I, 200, 10, 10000, doc="samples fitted"),
              ParamSpec("every", I, 50, 1, 10000, doc="ticks between refits"))
    outputs = (PortSpec("value", None, doc="estimated sources (scalar for 1 component)"),)
    summary = "FastICA refitted on a sliding window, sources kept in a consistent order/sign"

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"value": size_shape(int(params["components"]))}

    @classmethod
    def cost(cls, params, sizes):
        w, d, c = int(params["window"]), sizes.get("x", 1), int(params["components"])
        return _windowed_cost(w, d, 3 * FLOAT_BYTES * w * (d + c),
                              2000 * FLOP_SECONDS * w * d * c)

    def _restart(self) -> None:
        self._W: np.ndarray | None = None
        self._mean: np.ndarray | None = None

    def reset(self) -> None:
        super().reset()
        self._restart()

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        x = self._take(inputs)
        c = min(int(self.p["components"]), x.size)
        full = len(self._buf) >= int(self.p["window"])
        if full and (self._W is None or self._since >= int(self.p["every"])):
            self._refit(c)
            self._since = 0
        if self._W is None or self._W.shape[1] != x.size:
            return {"value": shaped(np.zeros(c), True)}
        return {"value": shaped(self._W @ (x - self._mean), True)}

    def _refit(self, c: int) -> None:
        from sklearn.decomposition import FastICA
        X = self.data()
        if np.allclose(X.std(axis=0), 0.0):
            return
        model = FastICA(n_components=c, whiten="unit-variance", random_state=seed_from(self.rng),
                        max_iter=400, tol=1e-4)
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            model.fit(X)
        W = np.asarray(model.components_, dtype=float)
        if not np.all(np.isfinite(W)):
            return
        if self._W is not None and self._W.shape == W.shape:
            from scipy.optimize import linear_sum_assignment
            a = self._W / (np.linalg.norm(self._W, axis=1, keepdims=True) + 1e-12)
            b = W / (np.linalg.norm(W, axis=1, keepdims=True) + 1e-12)
            corr = a @ b.T
            _, cols = linear_sum_assignment(-np.abs(corr))
            signs = np.where(corr[np.arange(len(cols)), cols] < 0.0, -1.0, 1.0)
            W = W[cols] * signs[:, None]
        self._W, self._mean = W, np.asarray(model.mean_, dtype=float)

    def unmixing(self) -> np.ndarray | None:
        """The current unmixing matrix (components x dim), or None before the first fit."""
        return None if self._W is None else self._W.copy()


class GaussianMixture(_Window):
    """Gaussian mixture model fitted by expectation-maximisation (Dempster, Laird & Rubin 1977;
    scikit-learn's ``GaussianMixture``, full covariances, seeded) on the last ``window`` samples
    every ``every`` ticks (first fit once min(window, max(10k, 20)) samples are in),
    warm-started from the previous fit, components matched to the previous means (Hungarian
    method) so labels stay stable. Outputs the most probable component as ``label`` and log p(x)
    as ``loglik`` (computed from the fitted weights, means and Cholesky factors of the
    precisions, without sklearn's per-call overhead)."""

    name = "gaussian_mixture"
    params = (ParamSpec("k", I, 2, 1, 16, doc="components"),
              ParamSpec("window", I, 200, 10, 10000, doc="samples fitted"),
              ParamSpec("every", I, 50, 1, 10000, doc="ticks between refits"))
    outputs = (PortSpec("label", (), doc="most probable component"),
               PortSpec("loglik", (), optional=True, doc="log density of x under the mixture"))
    summary = "Gaussian mixture (EM) refitted on a sliding window, stable labels"

    @classmethod
    def cost(cls, params, sizes):
        w, d, k = int(params["window"]), sizes.get("x", 1), int(params["k"])
        return _windowed_cost(w, d, 2 * FLOAT_BYTES * w * (d + k) * d,
                              1000 * FLOP_SECONDS * w * d * d * k)

    def _restart(self) -> None:
        self._order: np.ndarray | None = None
        self._means: np.ndarray | None = None

    def reset(self) -> None:
        super().reset()
        self._restart()

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        x = self._take(inputs)
        k = int(self.p["k"])
        enough = len(self._buf) >= min(int(self.p["window"]), max(10 * k, 20))
        if enough and (self._model is None or self._since >= int(self.p["every"])):
            self._refit(k)
            self._since = 0
        if self._model is None:
            return {"label": 0.0, "loglik": 0.0}
        with np.errstate(all="ignore"):
            joint = self._log_joint(x)
            top = float(np.max(joint))
            ll = top + math.log(float(np.sum(np.exp(joint - top))))
        assert self._order is not None
        label = int(np.argmax(joint[self._order]))
        return {"label": float(label), "loglik": max(ll, -1e12) if math.isfinite(ll) else -1e12}

    def _log_joint(self, x: np.ndarray) -> np.ndarray:
        """log w_k + log N(x; mu_k, Sigma_k) for each fitted component k."""
        m = self._model
        chol = m.precisions_cholesky_  # (k, d, d): Sigma_k^-1 = L L^T
        d = x.size
        z = np.einsum("kd,kde->ke", x[None, :] - m.means_, chol)
        logdet = np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
        return np.log(m.weights_) - 0.5 * (d * math.log(2 * math.pi) + np.sum(z * z, axis=1)) + logdet

    def _refit(self, k: int) -> None:
        from sklearn.mixture import GaussianMixture as SkGMM
        X = self.data()
        model = self._model
        if model is None:
            model = SkGMM(n_components=k, covariance_type="full", reg_covar=1e-6,
                          random_state=seed_from(self.rng), warm_start=True, max_iter=100)
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            try:
                model.fit(X)
            except (ValueError, np.linalg.LinAlgError):
                return
        means = np.asarray(model.means_)
        if not np.all(np.isfinite(means)):
            return
        if self._means is None:
            order = np.arange(k)
        else:
            order = _match(self._means, means)
        self._model, self._order, self._means = model, order, means[order]


UNSUPERVISED_TYPES = (KMeans, PCA, ICA, GaussianMixture)
