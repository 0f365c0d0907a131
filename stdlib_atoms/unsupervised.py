"""Unsupervised learning atoms over a sliding window of their input ("atoms can contain
unsupervised learning algorithms, e.g. EM algorithms, K-means clustering, Principle Component
Analysis, Independent Component Analysis", Fernando & Vasas 2013). The algorithms are
scikit-learn's (k-means is Lloyd's, a few lines here), seeded from the injected generator; this
module only supplies the online bookkeeping: a bounded buffer, when to (re)fit, and keeping
labels and components consistent across refits (matched to the previous fit by the Hungarian
method, signs aligned).
"""
from __future__ import annotations

import math
import warnings
from collections import deque
from typing import Any, Mapping

import numpy as np

from ._values import is_bad, seed_from, shaped, vector
from .contract import AtomType, ParamKind, ParamSpec, PortSpec, RegisterSpec, floats
from .contract import ATOM_BYTES, FLOAT_BYTES, FLOP_SECONDS, STEP_SECONDS, Cost, size_shape, value_bytes

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM


class _Window(AtomType):
    """Shared bookkeeping: a bounded buffer of the last ``window`` finite input vectors (NaN
    components hold the previous sample's value) and a count of samples since the last fit.
    A change of input width restarts the buffer. The buffer is transient working state (raw
    samples have no place in text): a model restored from its registers refits on a buffer it
    fills afresh."""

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

    def _registered(self, *names: str) -> list[np.ndarray] | None:
        """The registers ``names`` as arrays, or None unless every one is given non-empty."""
        got = [self.initial_registers.get(name) for name in names]
        if not all(isinstance(g, (tuple, list)) and len(g) for g in got):
            return None
        return [np.array(g, dtype=float) for g in got]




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


def _lloyd(X: np.ndarray, C: np.ndarray, iters: int = 20) -> tuple[np.ndarray, float]:
    """Lloyd's k-means iterations on X from the centres C (Lloyd 1982), an empty cluster moved
    to the point farthest from its centre (as scikit-learn does); the centres and their
    inertia (sum of squared distances to the nearest centre)."""
    k = len(C)
    xx = np.einsum("ij,ij->i", X, X)
    rows, ids = np.arange(len(X)), np.arange(k)
    prev = None
    for _ in range(iters + 1):
        d2 = xx[:, None] - 2.0 * (X @ C.T) + np.einsum("ij,ij->i", C, C)
        lab = np.argmin(d2, axis=1)
        if prev is not None and np.array_equal(lab, prev):
            break
        onehot = lab[:, None] == ids
        counts = onehot.sum(axis=0)
        if not counts.all():
            near = d2[rows, lab]
            for j in np.flatnonzero(counts == 0):  # the farthest points first
                far = int(np.argmax(near))
                onehot[far] = False
                onehot[far, j], near[far] = True, -np.inf
            counts = onehot.sum(axis=0)
        C = (onehot.T @ X) / np.maximum(counts, 1)[:, None]
        prev = lab
    d2 = xx[:, None] - 2.0 * (X @ C.T) + np.einsum("ij,ij->i", C, C)
    return C, float(np.maximum(d2.min(axis=1), 0.0).sum())


def _plusplus(X: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding (Arthur & Vassilvitskii 2007): each next centre drawn with
    probability proportional to the squared distance to the nearest centre chosen."""
    C = [X[int(rng.integers(len(X)))]]
    d2 = np.sum((X - C[0]) ** 2, axis=1)
    for _ in range(1, k):
        cum = np.cumsum(d2)
        i = int(np.searchsorted(cum, rng.random() * cum[-1], side="right")) if cum[-1] > 0 \
            else int(rng.integers(len(X)))
        i = min(i, len(X) - 1)
        C.append(X[i])
        d2 = np.minimum(d2, np.sum((X - X[i]) ** 2, axis=1))
    return np.array(C)


#: every how many refits kmeans also tries a fresh k-means++ start (escapes the local optimum
#: a warm start keeps when the clusters move, e.g. two centres left on one old blob)
KMEANS_RESTART = 5


class KMeans(_Window):
    """k-means on the recent window: every ``batch`` ticks, Lloyd's algorithm on the last
    ``window`` samples from the current centres (warm start) and, on every 5th refit, also
    from a fresh k-means++ seeding (random draws from the injected generator); the fit of lower
    inertia is kept, its centres matched to the previous ones (Hungarian method) so labels
    stay stable. The first fit is made once max(k, batch) samples are in. The centres thus
    follow the window however long the stream (an incremental mini-batch update, whose
    per-centre counts only grow, would stop moving). Outputs the nearest centre's index as
    ``label`` (0 before the first fit) and that centre as ``centre``. The ``centres`` register
    (k x dim, row-major) gives the centres to start from: they label samples at once and warm
    start the first fit. Specific mutation: the default (k, window or batch by one step)."""

    name = "kmeans"
    params = (ParamSpec("k", I, 3, 1, 32, doc="clusters"),
              ParamSpec("window", I, 200, 10, 10000, doc="samples kept"),
              ParamSpec("batch", I, 20, 1, 10000, doc="ticks between refits"))
    outputs = (PortSpec("label", (), doc="index of the nearest centre"),
               PortSpec("centre", None, optional=True, doc="the nearest centre"))
    registers = (RegisterSpec("centres", ParamKind.FLOATS, "cluster centres, k x dim row-major"),)
    summary = "k-means on a sliding window (Lloyd, warm start and k-means++ restart)"
    keeps = 'the centres, and the window of samples it refits on'
    afresh = 'nothing'

    def reset(self) -> None:
        super().reset()
        self._restart()
        got = self._registered("centres")
        k = int(self.p["k"])
        if got is not None and got[0].size % k == 0 and np.all(np.isfinite(got[0])):
            self._model = got[0].reshape(k, -1)  # the centres to start from
            self._dim = self._model.shape[1]

    def _restart(self) -> None:
        self._refits = 0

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
            self._refit(k)
            self._since = 0
        if self._model is None:
            return {"label": 0.0, "centre": shaped(x, True)}
        centres = self._model
        i = int(np.argmin(np.sum((centres - x) ** 2, axis=1)))
        return {"label": float(i), "centre": shaped(centres[i], True)}

    def _refit(self, k: int) -> None:
        X = self.data()
        with np.errstate(all="ignore"):
            fresh, cost = None, math.inf
            if self._model is None or self._refits % KMEANS_RESTART == 0:
                fresh, cost = _lloyd(X, _plusplus(X, k, self.rng))
            if self._model is not None:
                warm, warm_cost = _lloyd(X, self._model)
                if warm_cost <= cost:
                    fresh, cost = warm, warm_cost
        self._refits += 1
        assert fresh is not None
        if not np.all(np.isfinite(fresh)):
            return
        if self._model is not None:
            fresh = fresh[_match(self._model, fresh)]
        self._model = fresh

    def centres(self) -> np.ndarray | None:
        """The current cluster centres (k x dim), or None before the first fit."""
        return None if self._model is None else np.array(self._model)

    def learned_registers(self) -> dict[str, Any]:
        """The centres (the buffered window is transient: refits start warm from these)."""
        c = self.centres()
        return {} if c is None else {"centres": floats(c)}


class PCA(_Window):
    """Online principal component analysis: scikit-learn's ``IncrementalPCA`` (Ross et al. 2008)
    updated with ``partial_fit`` on each full window of ``window`` new samples (the first fit once
    ``window`` samples are in); outputs the projection of x on the leading ``components``
    (clamped to the input width), zeros before the first fit. The registers carry the fitted
    model (mean, components, per-feature variance, singular values, samples seen), so a PCA
    built from them projects at once and goes on updating the same model."""

    name = "pca"
    params = (ParamSpec("components", I, 1, 1, 16),
              ParamSpec("window", I, 200, 10, 10000, doc="samples per partial fit"))
    outputs = (PortSpec("value", None, doc="projection (scalar for 1 component)"),)
    registers = (RegisterSpec("mean", ParamKind.FLOATS, "per-feature mean"),
                 RegisterSpec("components", ParamKind.FLOATS, "principal axes, row-major"),
                 RegisterSpec("variance", ParamKind.FLOATS, "per-feature variance"),
                 RegisterSpec("singular_values", ParamKind.FLOATS, "one per component"),
                 RegisterSpec("samples", ParamKind.INT, "samples seen"))
    summary = "incremental PCA (IncrementalPCA.partial_fit on each window)"
    keeps = 'the fitted components, and the window of samples it is fitted on'
    afresh = 'nothing'

    def reset(self) -> None:
        super().reset()
        got = self._registered("mean", "components", "variance", "singular_values")
        seen = self.initial_registers.get("samples")
        if got is None or not isinstance(seen, (int, float)) or isinstance(seen, bool) or \
                not float(seen).is_integer() or seen < 1:
            return
        mean, comps, var, sv = got
        d, c = mean.size, sv.size
        if comps.size != c * d or var.size != d or c > d or \
                not all(np.all(np.isfinite(a)) for a in got):
            return
        from sklearn.decomposition import IncrementalPCA
        m = IncrementalPCA(n_components=c)
        m.mean_, m.components_, m.var_, m.singular_values_ = mean, comps.reshape(c, d), var, sv
        m.n_samples_seen_, m.n_components_, m.n_features_in_ = int(seen), c, d
        self._model, self._dim = m, d

    def learned_registers(self) -> dict[str, Any]:
        m = self._model
        if m is None or not hasattr(m, "components_"):
            return {}
        return {"mean": floats(m.mean_), "components": floats(m.components_),
                "variance": floats(m.var_), "singular_values": floats(m.singular_values_),
                "samples": int(m.n_samples_seen_)}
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
    the estimated sources for x (zeros before the first fit). The ``unmixing`` (components x
    dim, row-major) and ``mean`` registers give the fit to start from."""

    name = "ica"
    params = (ParamSpec("components", I, 2, 1, 16),
              ParamSpec("window", I, 200, 10, 10000, doc="samples fitted"),
              ParamSpec("every", I, 50, 1, 10000, doc="ticks between refits"))
    outputs = (PortSpec("value", None, doc="estimated sources (scalar for 1 component)"),)
    registers = (RegisterSpec("unmixing", ParamKind.FLOATS, "components x dim, row-major"),
                 RegisterSpec("mean", ParamKind.FLOATS, "the mean removed before unmixing"))
    summary = "FastICA refitted on a sliding window, sources kept in a consistent order/sign"
    keeps = 'the unmixing matrix, and the window of samples it refits on'
    afresh = 'nothing'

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
        got = self._registered("unmixing", "mean")
        if got is not None and got[0].size % got[1].size == 0 and \
                np.all(np.isfinite(got[0])) and np.all(np.isfinite(got[1])):
            self._W, self._mean = got[0].reshape(-1, got[1].size), got[1]
            self._dim = got[1].size

    def learned_registers(self) -> dict[str, Any]:
        if self._W is None or self._mean is None:
            return {}
        return {"unmixing": floats(self._W), "mean": floats(self._mean)}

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
    precisions, without sklearn's per-call overhead). The ``weights``, ``means`` (k x dim) and
    ``covariances`` (k x dim x dim) registers give the mixture to start from (labels at once,
    and the warm start of the first refit)."""

    name = "gaussian_mixture"
    params = (ParamSpec("k", I, 2, 1, 16, doc="components"),
              ParamSpec("window", I, 200, 10, 10000, doc="samples fitted"),
              ParamSpec("every", I, 50, 1, 10000, doc="ticks between refits"))
    outputs = (PortSpec("label", (), doc="most probable component"),
               PortSpec("loglik", (), optional=True, doc="log density of x under the mixture"))
    registers = (RegisterSpec("weights", ParamKind.FLOATS, "mixing weights, one per component"),
                 RegisterSpec("means", ParamKind.FLOATS, "component means, k x dim row-major"),
                 RegisterSpec("covariances", ParamKind.FLOATS, "k x dim x dim, row-major"))
    summary = "Gaussian mixture (EM) refitted on a sliding window, stable labels"
    keeps = 'the fitted mixture, and the window of samples it refits on'
    afresh = 'nothing'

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
        got = self._registered("weights", "means", "covariances")
        k = int(self.p["k"])
        if got is None or got[0].size != k or got[1].size % k or np.any(got[0] <= 0.0) or \
                not all(np.all(np.isfinite(a)) for a in got):
            return
        d = got[1].size // k
        if got[2].size != k * d * d:
            return
        self._model = self._mixture(got[0], got[1].reshape(k, d), got[2].reshape(k, d, d))
        if self._model is not None:
            self._dim, self._order, self._means = d, np.arange(k), self._model.means_

    def _mixture(self, weights: np.ndarray, means: np.ndarray,
                 covs: np.ndarray) -> Any:
        """A fitted, warm-startable sklearn mixture with these parameters (None when a
        covariance is not positive definite)."""
        from sklearn.mixture import GaussianMixture as SkGMM
        k, d = means.shape
        try:
            chol = np.linalg.cholesky(covs)
        except np.linalg.LinAlgError:
            return None
        eye = np.eye(d)
        prec_chol = np.stack([np.linalg.solve(c, eye).T for c in chol])  # as sklearn computes
        # warm-started, the mixture never initialises: its seed is never used (no draw here)
        model = SkGMM(n_components=k, covariance_type="full", reg_covar=1e-6, random_state=0,
                      warm_start=True, max_iter=100)
        model.weights_, model.means_, model.covariances_ = weights, means, covs
        model.precisions_cholesky_ = prec_chol
        model.precisions_ = prec_chol @ np.transpose(prec_chol, (0, 2, 1))
        model.converged_, model.n_iter_, model.lower_bound_ = True, 0, -np.inf
        model.n_features_in_ = d
        return model

    def learned_registers(self) -> dict[str, Any]:
        """The mixture, its components in label order."""
        m, o = self._model, self._order
        if m is None or o is None:
            return {}
        return {"weights": floats(m.weights_[o]), "means": floats(m.means_[o]),
                "covariances": floats(m.covariances_[o])}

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
