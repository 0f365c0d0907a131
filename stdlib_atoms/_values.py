"""Value hygiene shared by the standard atoms: every input is coerced to a finite float or a 1-D
float array, and every output is made finite before it leaves an atom.

Atoms receive whatever working memory holds (NaN from a lost object track, inf from a division by
zero in an expression atom); the contract is that they never raise for it and never emit it.
"""
from __future__ import annotations

import math
import operator
from typing import Any, Mapping, Sequence

import numpy as np

#: the magnitude every output is clipped to
BIG = 1e12


def fits(x: Any) -> bool:
    """Whether ``x`` is a non-empty 1-D float64 array, finite and within +-BIG: what
    :func:`value` passes on as it is (a short one is tested in Python floats: cheaper than two
    ufuncs)."""
    if not (type(x) is np.ndarray and x.ndim == 1 and x.dtype == np.float64):
        return False
    if x.size <= 8:
        for v in x.tolist():
            if not -BIG <= v <= BIG:  # NaN fails too
                return False
        return x.size > 0
    return float(np.abs(x).max()) <= BIG


def norm(x: np.ndarray) -> float:
    """``float(np.linalg.norm(x))`` of a 1-D float64 array, bit for bit (it is the square root
    of ``x.dot(x)``), without its dispatch."""
    return math.sqrt(float(x.dot(x)))


def row_norms(d: np.ndarray) -> np.ndarray:
    """:func:`norm` of each row of a 2-D float64 array, bit for bit: ``np.vecdot`` runs the
    dot kernel ``x.dot(x)`` runs (BLAS ``ddot`` on the same elements, in the same order), and
    both square roots are correctly rounded. Before NumPy 2 (no ``vecdot``) a row at a time."""
    vecdot = getattr(np, "vecdot", None)
    if vecdot is None:  # pragma: no cover - NumPy < 2
        return np.sqrt(np.array([x.dot(x) for x in d], dtype=float))
    return np.sqrt(vecdot(d, d))


def series(inputs: Mapping[str, Any], name: str, n: int) -> list[Any] | None:
    """The ``n`` recorded values of input ``name`` given to a series step, as a list (NaN
    floats when the input is not given; a 1-D float array gives Python floats, a 2-D array
    its rows), or None when they are not ``n`` values in one of these forms."""
    col = inputs.get(name)
    if col is None:
        return [math.nan] * n
    if isinstance(col, np.ndarray):
        if col.ndim == 1 and col.dtype == np.float64:
            col = col.tolist()
        elif col.ndim == 2:
            col = list(col)
        else:
            return None
    else:
        col = list(col)
    return col if len(col) == n else None


def clock(times: Sequence[float]) -> list[float] | None:
    """The times given to a series step as Python floats, or None unless they are finite and
    never decrease (what a batch may assume of them)."""
    if isinstance(times, np.ndarray):
        times = times.tolist()
    if type(times) is list and set(map(type, times)) <= {float}:
        ts = times  # the runtime's recording: read, never changed
    else:
        try:
            ts = [float(t) for t in times]
        except (TypeError, ValueError):
            return None
    if ts and not (math.isfinite(ts[0]) and math.isfinite(ts[-1])):
        return None
    return ts if all(map(operator.le, ts, ts[1:])) else None  # NaN fails too


def value(x: Any, fallback: float = 0.0) -> float | np.ndarray:
    """``x`` as a finite float (0-d) or finite 1-D float array: NaN -> ``fallback``,
    +-inf -> +-BIG. Anything that is not numeric becomes ``fallback``."""
    if isinstance(x, float):
        if -BIG < x < BIG:  # the common case (min(BIG, max(-BIG, x)) would return x)
            return x
        if x != x:
            return float(fallback)
        return min(BIG, max(-BIG, x))
    if fits(x):
        return x  # finite and in range: the common case, no copy
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        return float(fallback)
    if arr.ndim == 0:
        v = float(arr)
        if v != v:
            return float(fallback)
        return min(BIG, max(-BIG, v))
    arr = np.nan_to_num(arr.ravel(), nan=fallback, posinf=BIG, neginf=-BIG)
    return np.clip(arr, -BIG, BIG)


def is_bad(x: Any) -> bool:
    """Whether ``x`` holds any NaN or inf (or is not numeric at all)."""
    if isinstance(x, float):
        return not math.isfinite(x)
    if fits(x):
        return False
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        return True
    return bool(arr.size == 0 or not np.all(np.isfinite(arr)))


def scalar(x: Any, fallback: float = 0.0) -> float:
    """``x`` as one finite float; a vector gives its mean (a 1-element vector its element)."""
    v = value(x, fallback)
    if isinstance(v, float):
        return v
    if v.size == 0:
        return float(fallback)
    return float(v[0]) if v.size == 1 else float(np.mean(v))


def vector(x: Any, fallback: float = 0.0) -> np.ndarray:
    """``x`` as a finite 1-D float array (a scalar becomes a 1-element array)."""
    v = value(x, fallback)
    if isinstance(v, float):
        return np.array([v])
    return v


def out(x: Any) -> float | np.ndarray:
    """An output value made safe: finite, clipped to +-BIG, float or 1-D array."""
    return value(x, 0.0)


def clipped(x: float) -> float:
    """A float output made safe exactly as :func:`shaped` makes a 1-element array: NaN -> 0,
    clipped to +-BIG."""
    if -BIG < x < BIG:
        return x
    return 0.0 if x != x else min(BIG, max(-BIG, x))


def shaped(v: np.ndarray, as_scalar: bool) -> float | np.ndarray:
    """``v`` (1-D) as a float when ``as_scalar`` and it has one element, else a finite copy."""
    if as_scalar and getattr(v, "size", 0) == 1:  # the per-tick common case: no array work
        return clipped(float(v.reshape(-1)[0]) if isinstance(v, np.ndarray) else float(v))
    if fits(v):
        return v.copy()  # what the clipping below gives a finite in-range vector
    v = np.clip(np.nan_to_num(np.asarray(v, dtype=float).ravel(), nan=0.0, posinf=BIG,
                              neginf=-BIG), -BIG, BIG)
    if as_scalar and v.size == 1:
        return float(v[0])
    return v


def like(v: np.ndarray, template: Any) -> float | np.ndarray:
    """``v`` shaped like ``template``: a float if the template was a scalar."""
    return shaped(v, isinstance(template, float) or np.ndim(template) == 0)


def ordered_extras(inputs: Mapping[str, Any], fixed: Sequence[str],
                   order: Sequence[str] = ()) -> list[str]:
    """Names of the variadic inputs (those not in ``fixed``): in the molecule's binding order
    (``AtomContext.input_names``) when given, then any others sorted by name."""
    seen = [n for n in order if n in inputs and n not in fixed]
    rest = sorted(n for n in inputs if n not in fixed and n not in seen)
    return seen + rest


def seed_from(rng: np.random.Generator) -> int:
    """A 31-bit seed drawn from ``rng`` for libraries that take an integer ``random_state``."""
    return int(rng.integers(0, 2**31 - 1))


class Ring:
    """A fixed-capacity ring buffer of equal-width float rows, read back oldest-first as one
    array without per-row Python work (the sliding windows of the estimator atoms)."""

    def __init__(self, capacity: int) -> None:
        self.capacity = max(1, int(capacity))
        self._data: np.ndarray | None = None
        self._next = 0
        self.count = 0

    @property
    def width(self) -> int | None:
        return None if self._data is None else self._data.shape[1]

    def clear(self) -> None:
        self._data, self._next, self.count = None, 0, 0

    def append(self, row: np.ndarray) -> None:
        row = np.asarray(row, dtype=float).ravel()
        if self._data is None or self._data.shape[1] != row.size:
            self._data = np.zeros((self.capacity, row.size))
            self._next, self.count = 0, 0
        self._data[self._next] = row
        self._next = (self._next + 1) % self.capacity
        self.count = min(self.count + 1, self.capacity)

    def __len__(self) -> int:
        return self.count

    def last(self, back: int = 0) -> np.ndarray:
        """The row ``back`` places before the newest (0 = the newest)."""
        assert self._data is not None and back < self.count
        return self._data[(self._next - 1 - back) % self.capacity]

    def array(self) -> np.ndarray:
        """All rows, oldest first, as a (count, width) array (a copy)."""
        if self._data is None:
            return np.zeros((0, 0))
        if self.count < self.capacity:
            return self._data[:self.count].copy()
        return np.concatenate([self._data[self._next:], self._data[:self._next]])


class FloatWindow:
    """The last ``capacity`` floats, read back oldest-first as one contiguous array without a
    copy (appended along a buffer twice as long, moved back to its start when it is full). A
    NumPy reduction of the view gives bit for bit what it gives on the same window stacked from
    1-element arrays (the same pairwise summation), at a fraction of the cost."""

    def __init__(self, capacity: int) -> None:
        self.capacity = max(1, int(capacity))
        self._data = np.zeros(2 * self.capacity)
        self._end = 0
        self.count = 0

    def clear(self) -> None:
        self._end = self.count = 0

    def append(self, x: float) -> None:
        end, data = self._end, self._data
        if end == data.size:
            keep = self.capacity - 1
            data[:keep] = data[end - keep:end]
            end = keep
        data[end] = x
        self._end = end + 1
        if self.count < self.capacity:
            self.count += 1

    def extend(self, xs: np.ndarray) -> None:
        """:meth:`append` of each of ``xs`` (1-D floats) in turn, in two slice copies: the
        same buffer afterwards, its stale part past the window included. ``data[:end]`` is
        always the end of the stream appended so far (the buffer's own contents before it);
        after the last move, ``m`` appends wrote ``data[c-1:c-1+m]`` and the rest of the
        buffer holds what the move left: the 2c values before it."""
        c, data, end, k = self.capacity, self._data, self._end, len(xs)
        self.count = min(c, self.count + k)
        room = data.size - end
        if k <= room:
            data[end:end + k] = xs
            self._end = end + k
            return
        m = (k - room - 1) % (c + 1) + 1  # appends after the last move: 1..c+1
        tail = xs[-2 * c:] if k >= 2 * c else np.concatenate((data[end - (2 * c - k):end], xs))
        end = c - 1 + m
        data[:end] = tail[2 * c - end:]
        data[end:] = tail[c - 1:2 * c - m]
        self._end = end

    def view(self) -> np.ndarray:
        """The window, oldest first (a view: valid until the next append)."""
        return self._data[self._end - self.count:self._end]
