"""Aggregate statistics for the behaviour tests: a median with a percentile-bootstrap confidence
interval (Efron & Tibshirani 1993, ch. 13), resampling seeds, from a seeded generator so the
interval of the same values is the same on every run."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

#: resamples per interval: enough that the 2.5 % and 97.5 % quantiles move by well under the
#: spacing of 16 seeds' values
RESAMPLES = 10_000


@dataclass(frozen=True)
class Estimate:
    """A statistic of n values with its bootstrap interval [lo, hi]."""

    value: float
    lo: float
    hi: float
    n: int

    def excludes(self, x: float = 0.0) -> bool:
        return not (self.lo <= x <= self.hi)

    def __str__(self) -> str:
        return f"{self.value:.3g} [{self.lo:.3g}, {self.hi:.3g}] (n={self.n})"


def bootstrap(values: Sequence[float], stat: Callable[..., np.ndarray] = np.median,
              level: float = 0.95, seed: int = 0) -> Estimate:
    """``stat`` of ``values`` and its percentile-bootstrap interval at ``level``; ``stat``
    takes an ``axis`` argument, as NumPy's reductions do."""
    x = np.asarray(values, dtype=float)
    if x.ndim != 1 or x.size < 2 or not np.all(np.isfinite(x)):
        raise ValueError(f"need at least 2 finite values, got {x!r}")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(RESAMPLES, x.size))
    boots = stat(x[idx], axis=1)
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(boots, [a, 1.0 - a])
    return Estimate(float(stat(x)), float(lo), float(hi), int(x.size))


def paired(a: Sequence[float], b: Sequence[float], **kw) -> Estimate:
    """The median of the per-seed differences a - b, with its interval."""
    return bootstrap(np.asarray(a, dtype=float) - np.asarray(b, dtype=float), **kw)


def wins(a: Sequence[float], b: Sequence[float]) -> float:
    """The fraction of seeds where a > b."""
    return float(np.mean(np.asarray(a, dtype=float) > np.asarray(b, dtype=float)))
