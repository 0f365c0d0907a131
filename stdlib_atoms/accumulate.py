"""The game accumulator: a quantity accumulated over a trial, over its first ``seconds``, or
over the last ``window`` ticks (Fernando & Vasas 2013: the game atom that "simply requires
that the prediction error output of the second atom is maximized over some time period e.g. 10
seconds"), stepped tick by tick or, for a deferred game, over a whole series of rows at once
(``step_series``) with the same arithmetic bit for bit.
"""
from __future__ import annotations

import bisect
import math
from collections import deque
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ._values import (BIG, FloatWindow, clipped, clock, fits, is_bad, norm, out, row_norms,
                      series, shaped, value)
from .contract import ALL_STATE, AtomType, ParamKind, ParamSpec, PortSpec
from .contract import ATOM_BYTES, FLOAT_BYTES, FLOP_SECONDS, STEP_SECONDS, Cost, value_bytes

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM


class Accumulate(AtomType):
    """Accumulates a quantity over a trial (or over the last ``window`` ticks): ``sum``, ``mean``,
    ``min``, ``max`` (elementwise), ``variance`` (Welford), ``delta`` (final minus initial; its
    norm for vectors), ``rate`` (delta per second), ``path`` (summed norm of successive
    differences: "move the centre of gravity as much as possible in 10 s") and ``last``. With
    ``seconds`` > 0 only the first ``seconds`` of the trial count (the paper's game "maximised
    over some time period e.g. 10 seconds"); afterwards the value is frozen. The usual fitness
    atom of a game molecule. Learns nothing: the running statistics and the window of raw
    samples are transient working state (game atoms are reset every trial)."""

    name = "accumulate"
    params = (
        ParamSpec("op", E, "sum", choices=("sum", "mean", "min", "max", "delta", "variance",
                                           "rate", "path", "last")),
        ParamSpec("window", I, 0, 0, 100000, doc="ticks; 0 = the whole trial"),
        ParamSpec("seconds", F, 0.0, 0.0, 3600.0, doc="if > 0, only the first seconds count"),
    )
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", None, doc="scalar for delta/rate/path, else the shape of x"),)
    summary = "sum/mean/min/max/variance/delta/rate/path/last over the trial or a window"
    keeps = 'nothing: it describes one trial'
    afresh = 'everything: the statistic, its window and the time its `seconds` count from'
    transient = ALL_STATE
    deterministic = True

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"value": () if params["op"] in ("delta", "rate", "path") else inputs.get("x")}

    @classmethod
    def cost(cls, params, sizes):
        """The window keeps each sample, its time and its step (a trial-long accumulation, window
        0, keeps running sums only); window statistics reduce the whole window every tick."""
        w, d = int(params["window"]), sizes.get("x", 1)
        held = w * (value_bytes(d) + 2 * FLOAT_BYTES) + (2 * w * FLOAT_BYTES if d == 1 else 0)
        return Cost(ATOM_BYTES + held + 6 * FLOAT_BYTES * d, FLOAT_BYTES * w * d,
                    STEP_SECONDS + 4 * FLOP_SECONDS * max(w, 1) * d)

    def reset(self) -> None:
        self._op, self._w = self.p["op"], int(self.p["window"])
        self._secs = float(self.p["seconds"])
        self._t0: float | None = None
        self._dim: int | None = None
        self._scalar = True
        self._n = 0
        self._sum = self._mean = self._m2 = self._min = self._max = None
        self._first = self._prev = None
        self._path = 0.0
        self._t_first = self._t_last = 0.0
        w = self._w
        self._buf: deque[float | np.ndarray] = deque(maxlen=w) if w > 0 else deque()
        self._times: deque[float] = deque(maxlen=w) if w > 0 else deque()
        self._steps: deque[float] = deque(maxlen=max(w - 1, 1)) if w > 0 else deque()
        # a 1-wide window reduced by NumPy (sum/mean/min/max/variance), built when first needed
        self._window: FloatWindow | None = None
        self._frozen: float | np.ndarray | None = None

    def _restart(self, d: int) -> None:
        """Forget everything and accumulate ``d``-wide samples. Width 1 (a scalar stream, or
        1-element arrays) is kept in Python floats: the per-tick common case, and IEEE float
        arithmetic gives bit for bit what NumPy gives on 1-element arrays."""
        self._dim, self._n, self._path = d, 0, 0.0
        if d == 1:
            self._sum = self._mean = self._m2 = 0.0
            self._min, self._max = math.inf, -math.inf
            if self._w > 0 and self._op in _STATS:
                self._window = self._window or FloatWindow(self._w)
                self._window.clear()
        else:
            self._sum, self._mean, self._m2 = np.zeros(d), np.zeros(d), np.zeros(d)
            self._min, self._max = np.full(d, np.inf), np.full(d, -np.inf)
        self._first = self._prev = None
        self._buf.clear()
        self._times.clear()
        self._steps.clear()

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any] | None:
        t = float(t) if math.isfinite(t) else self._t_last
        if self._t0 is None:
            self._t0 = t
        if self._secs > 0.0 and t - self._t0 >= self._secs and self._n > 0:
            if self._frozen is None:
                self._frozen = self._result()
            return {"value": self._frozen}
        raw = inputs.get("x", math.nan)
        x: float | np.ndarray
        if type(raw) is float and -BIG <= raw <= BIG:  # the common case: no array at all
            x, self._scalar = raw, True
            if self._dim != 1:
                self._restart(1)
            if self._w == 0:
                return {"value": self._add_float(x, t)}
        elif fits(raw):
            # a finite vector in range (a 3-D position per tick): what is_bad passes and
            # value() returns as it is, tested once
            self._scalar = False
            if self._dim != raw.size:
                self._restart(raw.size)
            x = float(raw[0]) if raw.size == 1 else raw.copy()
        else:
            if is_bad(raw):
                return {"value": self._result()} if self._n > 0 else None
            v = value(raw)
            self._scalar = not isinstance(v, np.ndarray)
            size = 1 if self._scalar else v.size
            if self._dim != size:
                self._restart(size)
            x = float(v if self._scalar else v[0]) if size == 1 else v.copy()
        self._add(x, t)
        return {"value": self._result()}

    def step_series(self, inputs: Mapping[str, Sequence[Any]], times: Sequence[float]
                    ) -> dict[str, list[Any]] | None:
        """A whole trial of the game accumulator at once, on floats or on vectors of one
        width: the same operations in the same order as :meth:`step` (a Python loop over
        floats, or NumPy's sequential accumulation and the dot kernel of :func:`norm`; a
        window as step reduces it, on sliding windows: :meth:`_window_series`). Declines
        1-element arrays, a value past BIG, a width other than the one accumulated, and times
        that go back."""
        ts = clock(times)
        xs = None if ts is None else series(inputs, "x", len(ts))
        if xs is None:
            return None
        n = len(xs)
        if not n:
            return {"value": []}
        found = _samples(xs)
        if found is None:
            return None
        width, good, vals = found
        t0 = ts[0] if self._t0 is None else self._t0
        cut = n  # rows from `cut` on return the value frozen after the first `seconds`
        if self._secs > 0.0:
            secs = self._secs  # t - t0 never decreases: the first row past it, by bisection
            end = n if ts[-1] - t0 < secs else \
                bisect.bisect_left(ts, True, key=lambda t: t - t0 >= secs)
            if end < n:
                if self._n > 0 or (good and good[0] < end):
                    cut = end
                elif good:  # nothing in yet: the first sample still counts, then it freezes
                    cut = good[0] + 1
        k = bisect.bisect_left(good, cut)
        before = self._result() if self._n > 0 else None
        if k:
            fresh = self._dim is None
            tk = ts[:k] if type(good) is range else [ts[r] for r in good[:k]]
            if not (fresh or self._dim == width) or (width == 1 and not self._scalar):
                return None
            if self._w > 0:
                got = self._window_series(vals[:k], tk, width)
            else:
                done = (self._float_series if width == 1 else self._vector_series)(
                    vals[:k], tk, fresh)
                if done is None:
                    return None
                got, state = done
                if fresh:
                    self._restart(width)
                vars(self).update(state)
                self._scalar = width == 1
        self._t0 = t0
        if k == cut:
            column = got if k else [before] * cut
        else:
            column, j, now = [], 0, before
            for r in range(cut):
                if j < k and good[j] == r:
                    now, j = got[j], j + 1
                column.append(now)
        if cut < n:
            if self._frozen is None:
                self._frozen = self._result()
            column.extend([self._frozen] * (n - cut))
        return {"value": column}

    def _window_series(self, xs: Any, ts: list[float], width: int) -> list[Any]:
        """What :meth:`_add` then :meth:`_result` give for each sample (floats, or a k by
        width array of vectors) in a window of ``w``, and the state they leave (the samples,
        their times or steps as the op keeps them, the :class:`FloatWindow` of floats), in
        bulk. The stream is the window before the chunk followed by the samples; sample j's
        window is the stream's last ``min(w, j + 1)`` rows. The first w - 1 samples of a
        trial see partial windows, reduced one by one as step reduces its window; the full
        ones are the rows of a ``sliding_window_view``, reduced along the window's axis. NumPy
        then runs for each row the loop it runs on one window (contiguous, as a window's view
        and a stack of vectors are): pairwise summation along a window of floats, sequential
        elementwise accumulation down a stack of vectors, and SIMD min/max loops whose choice
        between 0.0 and -0.0 depends on the values and their count, not on the address;
        ``tests/test_step_series.py`` checks this bit for bit. ``path`` sums a window's steps
        with the builtin ``sum``, as step does. A window of 1 is the identity for min, max
        and last, and for sum and mean but for -0.0 (NumPy's sum of [-0.0] is 0.0); variance,
        delta, rate and path are 0.0: all through the same code."""
        if self._dim is None:
            self._restart(width)
        self._scalar = one = width == 1
        op, w, buf = self._op, self._w, self._buf
        p, k = len(buf), len(xs)
        if one:
            stream = np.array([*buf, *xs] if p else xs)
        else:
            stream = np.concatenate((np.array(buf), xs)) if p else xs
        if op in _STATS:
            axis = -1 if one else -2  # the window's axis
            first = max(0, w - 1 - p)  # the first sample whose window is full
            parts = [np.array([_window_stat(op, stream[:p + i + 1], axis)
                               for i in range(min(first, k))]).reshape(-1, *stream.shape[1:])]
            if first < k:
                rows = sliding_window_view(stream[p + first + 1 - w:], w, axis=0)
                rows = rows if one else rows.transpose(0, 2, 1)  # windows of rows, as stacked
                block = max(1, _ROW_BLOCK // (w * width))
                parts.extend(_window_stat(op, rows[a:a + block], axis)
                             for a in range(0, k - first, block))
            vals = np.concatenate(parts) if len(parts) > 1 else parts[0]
            if one:
                assert self._window is not None
                self._window.extend(stream[p:])
        elif op == "last":
            vals = stream[p:]
        elif op == "path":
            d = np.diff(stream, axis=0)
            steps = row_norms(d) if not one else np.sqrt(np.square(d, out=d), out=d)
            todo = steps.tolist()  # sqrt(d*d) is step's norm of a float difference
            vals = np.array([sum(todo[max(0, j - w + 1):j]) for j in range(p, p + k)],
                            dtype=float)
            self._steps.extend(todo[max(0, p - 1, len(todo) - w):])
        else:
            starts = np.arange(p + 1 - w, p + k + 1 - w)  # of each sample's window
            np.maximum(starts, 0, out=starts)
            diff = stream[p:] - stream[starts]
            vals = diff if one else row_norms(diff)
            if op == "rate":
                clock = np.array([*self._times, *ts])
                dt = clock[p:] - clock[starts]
                with np.errstate(over="ignore"):  # past BIG: out() makes it BIG
                    vals = np.divide(vals, dt, out=np.zeros(k), where=dt > 0)
                self._times.extend(ts[-w:])
        buf.extend(xs[-w:] if one else [row.copy() for row in xs[-w:]])  # what the deque keeps
        self._n = len(buf)
        if vals.ndim == 2:  # vectors: shaped() of each row, a copy within +-BIG
            return list(vals if (np.abs(vals) <= BIG).all() else np.clip(vals, -BIG, BIG))
        got = vals.tolist()
        return got if (np.abs(vals) < BIG).all() else [clipped(v) for v in got]

    def _float_series(self, xs: list[float], ts: list[float], fresh: bool
                      ) -> tuple[list[float], dict[str, Any]]:
        """What :meth:`_add_float` returns for each of ``xs`` in turn, and the attributes it
        leaves (from :meth:`_restart`'s values when ``fresh``), without setting them."""
        op, n = self._op, 0 if fresh else self._n
        first, t_first = (None, 0.0) if fresh else (self._first, self._t_first)
        if first is None:
            first, t_first = xs[0], ts[0]
        state: dict[str, Any] = {"_n": n + len(xs), "_first": first, "_t_first": t_first,
                                 "_prev": xs[-1], "_t_last": ts[-1]}
        got: list[float] = []
        put = got.append
        if op == "sum":  # NumPy's accumulation adds in sequence, as `+` a row at a time
            acc = np.add.accumulate(np.array([0.0 if fresh else self._sum, *xs]))
            state["_sum"] = float(acc[-1])
            got = acc[1:].tolist()
        elif op == "mean" or op == "variance":
            m, m2 = (0.0, 0.0) if fresh else (self._mean, self._m2)
            var = op == "variance"
            for x in xs:
                n += 1
                d = x - m
                v = m = m + d / n
                if var:
                    m2 = m2 + d * (x - v)
                    v = m2 / n
                put(v if -BIG < v < BIG else clipped(v))
            state["_mean"] = m
            if var:
                state["_m2"] = m2
        elif op == "min":
            v = math.inf if fresh else self._min
            for x in xs:
                v = v if v < x else x
                put(v if -BIG < v < BIG else clipped(v))
            state["_min"] = v
        elif op == "max":
            v = -math.inf if fresh else self._max
            for x in xs:
                v = v if v > x else x
                put(v if -BIG < v < BIG else clipped(v))
            state["_max"] = v
        elif op == "last":
            got = [x if -BIG < x < BIG else clipped(x) for x in xs]
        elif op == "path":
            arr = np.array(xs if fresh else [self._prev, *xs])
            acc = np.add.accumulate(np.concatenate(
                ([0.0 if fresh else self._path], np.abs(arr[1:] - arr[:-1]))))
            state["_path"] = float(acc[-1])
            got = acc.tolist() if fresh else acc[1:].tolist()
        else:  # delta, rate: out() of the float difference (over the time between)
            for x, t in zip(xs, ts):
                d = x - first
                if op == "rate":
                    dt = t - t_first
                    d = d / dt if dt > 0 else 0.0
                put(d if -BIG < d < BIG else clipped(d))
        if op in ("sum", "path") and not float(np.abs(acc).max()) < BIG:
            got = [clipped(v) for v in got]
        return got, state

    def _vector_series(self, x: np.ndarray, ts: list[float], fresh: bool
                       ) -> tuple[list[Any], dict[str, Any]] | None:
        """:meth:`_float_series` for rows of one width (``x``: k by width, a fresh array), or
        None where an output would not fit (a statistic past BIG)."""
        op, n = self._op, 0 if fresh else self._n
        first, t_first = (None, 0.0) if fresh else (self._first, self._t_first)
        if first is None:  # step keeps one copy of the first sample as first and prev
            first, t_first = x[0].copy(), ts[0]
        prev = first if len(x) == 1 and self._first is None else x[-1].copy()
        state: dict[str, Any] = {"_n": n + len(x), "_first": first, "_t_first": t_first,
                                 "_prev": prev, "_t_last": ts[-1]}
        got: list[Any]
        if op == "path":
            start = 0.0 if fresh else self._path
            if fresh or self._prev is None:
                steps = row_norms(x[1:] - x[:-1])
            else:
                steps = row_norms(x - np.concatenate([self._prev[None], x[:-1]]))
            got = np.add.accumulate(np.concatenate([[start], steps])).tolist()
            if not (fresh or self._prev is None):
                del got[0]
            state["_path"] = got[-1]
            return [v if v < BIG else clipped(v) for v in got], state
        if op in ("delta", "rate"):
            got = row_norms(x - first).tolist()
            if op == "rate":
                got = [d / (t - t_first) if t - t_first > 0 else 0.0 for d, t in zip(got, ts)]
            return [v if -BIG < v < BIG else clipped(v) for v in got], state
        if op == "sum":
            start = np.zeros(x.shape[1]) if fresh else self._sum
            stats = np.add.accumulate(np.concatenate([start[None], x]), axis=0)[1:]
            state["_sum"] = stats[-1].copy()
        elif op in ("mean", "variance"):
            var, cols, ends = op == "variance", [], []
            m0 = [0.0] * x.shape[1] if fresh else self._mean.tolist()
            q0 = [0.0] * x.shape[1] if fresh else self._m2.tolist()
            for col, m, m2 in zip(x.T.tolist(), m0, q0):  # elementwise: floats, column by column
                i, vs = n, []
                for v in col:
                    i += 1
                    d = v - m
                    m = m + d / i
                    if var:
                        m2 = m2 + d * (v - m)
                        vs.append(m2 / i)
                    else:
                        vs.append(m)
                cols.append(vs)
                ends.append((m, m2))
            state["_mean"] = np.array([e[0] for e in ends])
            if var:
                state["_m2"] = np.array([e[1] for e in ends])
            stats = np.ascontiguousarray(np.array(cols).T)
        elif op in ("min", "max"):  # NumPy's own choice between equal values, a row at a time
            pick, name = (np.minimum, "_min") if op == "min" else (np.maximum, "_max")
            m = np.full(x.shape[1], math.inf if op == "min" else -math.inf) if fresh \
                else getattr(self, name)
            stats = []
            for row in x:
                m = pick(m, row)
                stats.append(m)
            state[name] = m
            stats = np.array(stats)  # the outputs share nothing with the state
        else:  # last: a copy of each sample
            stats = x
        if not float(np.abs(stats).max()) <= BIG:
            return None
        return list(stats), state

    def _add_float(self, x: float, t: float) -> float:
        """:meth:`_add` then :meth:`_result` for a float over the whole trial (window 0), in
        one call: the per-tick case of a game's accumulator (a third of the bytecodes)."""
        n = self._n = self._n + 1
        op = self._op
        if self._first is None:
            self._first, self._t_first = x, t
        elif op == "path":
            self._path += abs(x - self._prev)
        self._prev, self._t_last = x, t
        if op == "sum":
            v = self._sum = self._sum + x
        elif op == "mean" or op == "variance":
            d = x - self._mean
            v = self._mean = self._mean + d / n
            if op == "variance":
                self._m2 = self._m2 + d * (x - v)
                v = self._m2 / n
        elif op == "min":  # np.minimum's choice between equal values (0.0, -0.0): the second
            m = self._min
            v = self._min = m if m < x else x
        elif op == "max":
            m = self._max
            v = self._max = m if m > x else x
        elif op == "last":
            v = x
        else:
            return self._motion()
        return v if -BIG < v < BIG else clipped(v)

    def _add(self, x: float | np.ndarray, t: float) -> None:
        one = self._dim == 1  # x is a float
        if self._w > 0:  # the window keeps the samples, their times and steps as the op needs
            op = self._op
            if op == "path" and self._buf:
                d = x - self._buf[-1]
                # sqrt(d*d) is np.linalg.norm of a 1-element array, bit for bit
                self._steps.append(math.sqrt(d * d) if one else norm(d))
            self._buf.append(x)
            if op == "rate":
                self._times.append(t)
            if self._window is not None and one:
                self._window.append(x)
            self._n = len(self._buf)
            return
        self._n += 1
        op = self._op  # only the statistic the op reports is kept (a per-tick cost)
        if self._first is None:
            self._first, self._t_first = x, t
        elif op == "path":
            step = x - self._prev
            self._path += abs(step) if one else norm(step)
        self._prev, self._t_last = x, t
        if op == "sum":
            self._sum = self._sum + x
        elif op in ("mean", "variance"):
            d = x - self._mean
            self._mean = self._mean + d / self._n
            if op == "variance":
                self._m2 = self._m2 + d * (x - self._mean)
        elif op == "min":  # np.minimum's choice between equal values (0.0, -0.0): the second
            m = self._min
            self._min = (m if m < x else x) if one else np.minimum(m, x)
        elif op == "max":
            m = self._max
            self._max = (m if m > x else x) if one else np.maximum(m, x)

    def _result(self) -> float | np.ndarray:
        op = self._op
        if op in _STATS:
            v = self._stat()
        elif op == "last":
            v = self._buf[-1] if self._w > 0 else self._prev
        else:
            return self._motion()
        if self._dim != 1:
            return shaped(v, self._scalar)
        if not -BIG < v < BIG:
            v = clipped(v)  # what shaped() does to a 1-element array
        return v if self._scalar else np.array([v])

    def _stat(self) -> float | np.ndarray:
        """The elementwise statistic of the op (sum, mean, min, max or variance)."""
        op = self._op
        if self._w == 0:
            if op == "sum":
                return self._sum
            if op == "mean":
                return self._mean
            if op == "variance":
                return self._m2 / self._n
            return self._min if op == "min" else self._max
        if self._dim != 1:
            return _window_stat(op, np.array(self._buf), axis=-2)
        assert self._window is not None
        return float(_window_stat(op, self._window.view()))

    def _motion(self) -> float:
        """delta, rate or path: a float whatever the width."""
        op, w = self._op, self._w
        if op == "path":
            if w == 0:
                return out(self._path)
            return out(float(sum(self._steps))) if self._n > 1 else 0.0
        first, last = (self._buf[0], self._buf[-1]) if w > 0 else (self._first, self._prev)
        diff = last - first
        delta = diff if self._dim == 1 else norm(diff)
        if op == "delta":
            return out(delta)
        dt = self._times[-1] - self._times[0] if w > 0 else self._t_last - self._t_first
        return out(delta / dt) if dt > 0 else 0.0

#: the ops of ``accumulate`` that are an elementwise statistic of the samples
_STATS = frozenset({"sum", "mean", "min", "max", "variance"})
#: windows reduced at once (rows times window): a bound on a variance's deviations
_ROW_BLOCK = 1 << 16


def _window_stat(op: str, v: np.ndarray, axis: int = -1) -> np.ndarray:
    """The statistic of a window along ``axis`` of ``v``: of floats along the last axis (one
    window, or the rows of a 2-D stack of windows), of vectors down axis -2 (a stack of
    rows, or a 3-D stack of such windows): what ndarray.sum/mean/min/max/var(axis, ddof=0)
    give (variance: the squared deviations from the mean, summed, over n)."""
    if op == "min":
        return np.minimum.reduce(v, axis=axis)
    if op == "max":
        return np.maximum.reduce(v, axis=axis)
    total = np.add.reduce(v, axis=axis)
    if op == "sum":
        return total
    n = v.shape[axis]
    mean = total / n
    if op == "mean":
        return mean
    dev = v - (mean[..., None] if axis == -1 else mean[..., None, :])
    np.square(dev, out=dev)
    return np.add.reduce(dev, axis=axis) / n


def _samples(xs: list[Any]) -> tuple[int, list[int], Any] | None:
    """The rows of a series that :meth:`Accumulate.step` adds as samples: their width, their
    row indices, and the floats or a fresh k-by-width array of them (every other row is NaN or
    inf, which step skips). None when a row is anything else: a value past BIG, a finite float
    among vectors, vectors of several widths or of one element, arrays other than 1-D
    float64, values of other types."""
    kinds = set(map(type, xs))
    if kinds <= {float}:
        arr = np.array(xs, dtype=float)
        ok = np.abs(arr) <= BIG  # NaN fails too
        if ok.all():
            return 1, range(len(xs)), xs
        if (np.isfinite(arr) & ~ok).any():
            return None
        rows = np.flatnonzero(ok).tolist()
        return 1, rows, [xs[r] for r in rows]
    if kinds == {np.ndarray}:
        rows = range(len(xs))
    elif kinds == {float, np.ndarray}:
        rows = [r for r, x in enumerate(xs) if type(x) is np.ndarray]
        if any(math.isfinite(x) for x in xs if type(x) is float):
            return None
    else:
        return None
    try:  # other numeric dtypes are upcast, as step's value() casts them
        arr = np.array([xs[r] for r in rows] if type(rows) is list else xs, dtype=float)
    except (TypeError, ValueError):  # rows of several shapes, or not numbers
        return None
    if arr.ndim != 2 or arr.shape[1] < 2:
        return None
    shape = arr.shape[1:]
    ok = (np.abs(arr) <= BIG).all(axis=1)  # NaN fails too
    if not ok.all():
        if (np.isfinite(arr).all(axis=1) & ~ok).any():
            return None
        rows = [r for r, keep in zip(rows, ok.tolist()) if keep]
        arr = arr[ok]
    return shape[0], rows, arr
