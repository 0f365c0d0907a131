"""Information-theoretic atoms."""
from __future__ import annotations

from .contract import AtomType, ParamKind, ParamSpec, PortSpec

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM


class MutualInformation(AtomType):
    """Mutual information."""

    name = "mutual_information"
    params = (
        ParamSpec("estimator", E, "binned", choices=("binned", "knn")),
        ParamSpec("window", I, 100, 10, 10000),
        ParamSpec("bins", I, 8, 2, 64),
        ParamSpec("k", I, 3, 1, 20),
        ParamSpec("lag", I, 0, 0, 100, doc="x is taken lag ticks before y"),
    )
    inputs = (PortSpec("x", None), PortSpec("y", None))
    outputs = (PortSpec("value", (), doc="nats"),)
    summary = "mutual information I(x[t-lag]; y[t]) over a window (binned or KSG kNN)"


class PredictiveInformation(AtomType):
    """Predictive information."""

    name = "predictive_information"
    params = (ParamSpec("window", I, 100, 10, 10000), ParamSpec("bins", I, 8, 2, 64),
              ParamSpec("lag", I, 1, 1, 100))
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", (), doc="nats"),)
    summary = "predictive information I(x[t-lag]; x[t]) over a window (binned)"


class Granger(AtomType):
    """Granger causality."""

    name = "granger"
    params = (ParamSpec("window", I, 100, 10, 10000), ParamSpec("order", I, 2, 1, 10))
    inputs = (PortSpec("x", None), PortSpec("y", None))
    outputs = (PortSpec("value", ()),)
    summary = "Granger causality x -> y: log ratio of residual variances (Geweke 1982)"


INFORMATION_TYPES = (MutualInformation, PredictiveInformation, Granger)
