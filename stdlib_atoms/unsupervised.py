"""Unsupervised learning atoms."""
from __future__ import annotations

from .contract import AtomType, ParamKind, ParamSpec, PortSpec

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM


class KMeans(AtomType):
    """k-means."""

    name = "kmeans"
    params = (ParamSpec("k", I, 3, 1, 32), ParamSpec("window", I, 200, 10, 10000),
              ParamSpec("batch", I, 20, 1, 10000, doc="ticks between partial fits"))
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("label", ()), PortSpec("centre", None, optional=True))
    summary = "online k-means (MiniBatchKMeans.partial_fit over a sliding window)"


class PCA(AtomType):
    """PCA."""

    name = "pca"
    params = (ParamSpec("components", I, 1, 1, 16), ParamSpec("window", I, 200, 10, 10000))
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", None, doc="projection (scalar for 1 component)"),)
    summary = "incremental PCA (IncrementalPCA.partial_fit on each window)"


class ICA(AtomType):
    """ICA."""

    name = "ica"
    params = (ParamSpec("components", I, 2, 1, 16), ParamSpec("window", I, 200, 10, 10000),
              ParamSpec("every", I, 50, 1, 10000, doc="ticks between refits"))
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", None, doc="estimated sources"),)
    summary = "FastICA refitted on a sliding window"


class GaussianMixture(AtomType):
    """Gaussian mixture."""

    name = "gaussian_mixture"
    params = (ParamSpec("k", I, 2, 1, 16), ParamSpec("window", I, 200, 10, 10000),
              ParamSpec("every", I, 50, 1, 10000))
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("label", ()), PortSpec("loglik", (), optional=True))
    summary = "Gaussian mixture (EM) refitted on a sliding window"


UNSUPERVISED_TYPES = (KMeans, PCA, ICA, GaussianMixture)
