"""Game atoms: quantities a game molecule rewards (Fernando & Vasas 2013, "Specific Examples of
Intrinsic Motivation Games"): prediction error (Fig. 4's game, "the prediction error output of
the second atom is maximized"), Oudeyer's learning progress, and Schmidhuber's compression
progress. Combine them with ``accumulate`` to get a trial's fitness contribution.

Game atoms are reset at the start of every trial: their windows and records start afresh,
and nothing of them is written as ``reg`` lines (no learned registers).
"""
from __future__ import annotations

import math
from collections import deque
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ._values import BIG, is_bad, scalar, series, vector
from .contract import ALL_STATE, AtomType, ParamKind, ParamSpec, PortSpec
from .contract import ATOM_BYTES, PYFLOAT_BYTES, STEP_SECONDS, Cost
from .plumbing import squared_difference

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM
GAME = frozenset({"game"})


class PredictionError(AtomType):
    """Squared prediction error sum((actual - predicted)^2) as a game quantity (Fig. 4's game;
    accumulate it over the trial for a fitness). Vectors are compared over their common prefix."""

    name = "prediction_error"
    inputs = (PortSpec("actual", None), PortSpec("predicted", None))
    outputs = (PortSpec("value", (), doc="squared error"),)
    roles = GAME
    summary = "squared prediction error (accumulable)"
    deterministic = True

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        return {"value": squared_difference(inputs.get("actual", 0.0),
                                            inputs.get("predicted", 0.0))}


class LearningProgress(AtomType):
    """Learning progress after Oudeyer, Kaplan & Hafner (2007, "Intrinsic motivation systems for
    autonomous mental development", IEEE TEC 11(2)): the decrease of the mean prediction error
    from the previous ``window`` errors to the latest ``window`` errors (positive when the
    predictor is improving). Until 2*window errors are in, the available errors are split in
    two halves; NaN errors are skipped."""

    name = "learning_progress"
    params = (ParamSpec("window", I, 50, 2, 10000, doc="errors per window"),)
    inputs = (PortSpec("error", (), doc="a prediction error, e.g. from prediction_error"),)
    outputs = (PortSpec("value", (), doc="mean error (previous window) - mean error (latest)"),)
    roles = GAME
    summary = "decrease of mean prediction error between successive windows (Oudeyer et al. 2007)"
    keeps = 'nothing (a game atom: reset at every trial)'
    afresh = 'everything'
    transient = ALL_STATE
    deterministic = True

    @classmethod
    def cost(cls, params, sizes):
        """Exact prefix sums (Python integers) of up to 4 windows of errors."""
        return Cost(ATOM_BYTES + 4 * int(params["window"]) * PYFLOAT_BYTES)

    def reset(self) -> None:
        self._span = 2 * int(self.p["window"])
        self._sums = ExactSums(self._span)
        self._last = 0.0

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        raw = inputs.get("error", math.nan)
        if type(raw) is float and -BIG <= raw <= BIG:  # the common case: a finite float
            x = raw
        elif is_bad(raw):
            return {"value": self._last}
        else:
            x = float(scalar(raw))
        sums = self._sums
        sums.append(x)
        end = sums.count
        n = end if end < self._span else self._span
        if n >= 2:
            half, start = n // 2, end - n
            self._last = (sums.fsum(start, start + half) - sums.fsum(end - half, end)) / half
        return {"value": self._last}

    def step_series(self, inputs: Mapping[str, Sequence[Any]], times: Sequence[float]
                    ) -> dict[str, list[Any]] | None:
        """A whole trial of errors at once: :meth:`step`'s arithmetic in one loop over the
        floats, with no per-row mapping. Declines any row that is not a float, and a finite
        float past BIG (step would take its mean-of-a-vector path)."""
        xs = series(inputs, "error", len(times))
        if xs is None or not set(map(type, xs)) <= {float}:
            return None
        if any(math.isfinite(x) for x in xs if not -BIG <= x <= BIG):
            return None
        sums, span, last = self._sums, self._span, self._last
        # ExactSums.append's common case and its fsum, inlined (its method when x needs a
        # finer scale)
        p, e, scale, keep, count = sums._p, sums._e, sums._scale, sums._keep, sums.count
        fast, ldexp = ExactSums.FAST_E, math.ldexp
        got: list[float] = []
        put = got.append
        for x in xs:
            if -BIG <= x <= BIG:  # NaN and inf are skipped: the value held
                f = x * scale
                if f.is_integer():
                    p.append(p[-1] + int(f))
                    count += 1
                    if count > 2 * keep:
                        del p[:-(keep + 1)]
                        count = keep
                else:
                    sums.count = count
                    sums.append(x)
                    p, e, scale, count = sums._p, sums._e, sums._scale, sums.count
                n = count if count < span else span
                if n >= 2:
                    half, start = n // 2, count - n
                    a, b = p[start + half] - p[start], p[count] - p[count - half]
                    if e <= fast:
                        a = ldexp(float(a), -e) if a else 0.0
                        b = ldexp(float(b), -e) if b else 0.0
                    else:
                        a = a / (1 << e) if a else 0.0
                        b = b / (1 << e) if b else 0.0
                    last = (a - b) / half
            put(last)
        sums.count = count
        self._last = last
        return {"value": got}


class ExactSums:
    """Sums over runs of the latest floats appended, each rounded exactly as ``math.fsum``
    rounds them (so a flat error gives exactly 0), in O(1) per sum rather than O(run): exact
    prefix sums of the values as integers scaled by 2**E (every float is an integer multiple of
    2**-1074), read back by int-to-float conversion, which is correctly rounded like fsum."""

    #: while E is at most this, x * 2.0**E neither overflows nor, read back, underflows
    FAST_E = 960

    def __init__(self, keep: int) -> None:
        self._keep = max(1, keep)  # how many of the latest values stay summable
        self._p = [0]  # _p[i]: 2**E times the sum of the first i values kept
        self.count = 0  # values kept
        self._e = 0
        self._scale = 1.0  # 2.0**E, or NaN once E > FAST_E (every value takes the exact path)

    def append(self, x: float) -> None:
        f = x * self._scale  # exact: a power of two
        if f.is_integer():
            v = int(f)
        else:  # x needs a finer scale: rescale the prefix sums (rare once the values settle)
            num, den = x.as_integer_ratio()
            k = den.bit_length() - 1
            if k > self._e:
                self._p = [q << (k - self._e) for q in self._p]
                self._e = k
                self._scale = math.ldexp(1.0, k) if k <= self.FAST_E else math.nan
            v = num << (self._e - k)
        p = self._p
        p.append(p[-1] + v)
        self.count += 1
        if self.count > 2 * self._keep:
            del p[:-(self._keep + 1)]
            self.count = self._keep

    def fsum(self, i: int, j: int) -> float:
        """``math.fsum`` of the values i..j-1 (0 = the oldest kept)."""
        s = self._p[j] - self._p[i]
        if not s:
            return 0.0
        e = self._e
        # float(s) rounds correctly; the scaling is exact while the result is not subnormal
        return math.ldexp(float(s), -e) if e <= self.FAST_E else s / (1 << e)


def _compressor(name: str) -> Callable[[bytes], bytes]:
    if name == "zlib":
        import zlib
        return lambda b: zlib.compress(b, 9)
    if name == "bz2":
        import bz2
        return lambda b: bz2.compress(b, 9)
    import lzma
    return lambda b: lzma.compress(b, preset=6)


#: how many past windows of the record the compressor conditions on (bounds the cost)
HISTORY_WINDOWS = 8


class CompressionProgress(AtomType):
    """Compression progress after Schmidhuber (2006, "Developmental robotics, optimal artificial
    curiosity, creativity, music, and the fine arts", Connection Science 18(2)): the game records
    the time series of x quantised into ``bins`` levels (per component, over the range seen so
    far) and, at the end of each ``window``, measures the conditional compressed size of that
    window given the recorded past (C(past + window) - C(past), with the past bounded to the
    last 8 windows) with a real compressor (zlib, bz2 or lzma). The value is the previous
    window's conditional size minus the latest's, in bytes: positive when the record is
    becoming more compressible ("the first derivative of compressibility"). Every window's size
    is conditioned on a non-empty past, so the compressor's framing (header, checksum, block
    tables: 8 to 60 bytes) and the first sight of the alphabet cancel out in every difference:
    the first window only primes the record, and an unchanging signal scores about 0 (within
    the compressor's granularity, a few bytes) from the first value on. Held between windows; 0
    until three windows are in."""

    name = "compression_progress"
    params = (ParamSpec("window", I, 100, 2, 100000, doc="samples per window"),
              ParamSpec("bins", I, 16, 2, 256, doc="quantisation levels"),
              ParamSpec("compressor", E, "zlib", choices=("zlib", "bz2", "lzma")))
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", (), doc="bytes saved by the latest window vs the previous"),)
    roles = GAME
    summary = "improvement in compressed size of the recorded series (Schmidhuber 2006)"
    deterministic = True
    keeps = 'nothing (a game atom: reset at every trial)'
    afresh = 'everything'
    transient = ALL_STATE
    config_attrs = ("_compress", "_window", "_bins")  # made from the params by reset

    #: bytes per second each compressor reaches on quantised series (measured, worst case:
    #: uniformly random symbols) and the working memory it allocates at the levels used here
    SPEED = {"zlib": 10e6, "bz2": 4e6, "lzma": 0.65e6}
    WORKSPACE = {"zlib": 300_000, "bz2": 8_000_000, "lzma": 100_000_000}

    @classmethod
    def cost(cls, params, sizes):
        """The record keeps 9 windows of one bytes object per sample; at the end of a window
        the compressor reads 8 + 9 windows of symbols (the past, and the past with the latest)."""
        w, d = int(params["window"]), sizes.get("x", 1)
        kept = (HISTORY_WINDOWS + 1) * w * (41 + d)
        read = (2 * HISTORY_WINDOWS + 1) * w * d
        name = params["compressor"]
        return Cost(ATOM_BYTES + kept, 3 * read + 9 * w * 8 + cls.WORKSPACE[name],
                    STEP_SECONDS + read / cls.SPEED[name])

    def reset(self) -> None:
        w = self._window = int(self.p["window"])
        self._bins = int(self.p["bins"])
        self._record: deque[bytes] = deque(maxlen=(HISTORY_WINDOWS + 1) * w)
        # the range seen so far: floats for a 1-wide series (the per-tick case), else arrays
        self._lo: float | np.ndarray | None = None
        self._hi: float | np.ndarray | None = None
        self._count = 0
        self._prev_cost: int | None = None
        self._last = 0.0
        self._compress = _compressor(self.p["compressor"])

    def _restart(self, x: float | np.ndarray) -> None:
        """A series of a new width starts with ``x``: its range and record start afresh."""
        self._lo, self._hi = (x, x) if type(x) is float else (x.copy(), x.copy())
        self._record.clear()
        self._count, self._prev_cost = 0, None

    def _symbol(self, x: float | np.ndarray) -> bytes:
        """``x``'s cell per component in the range seen so far (``x`` included). A float
        (a 1-wide series) is binned in Python floats: the same IEEE operations as the array
        path, and its cell is the same integer (a zero's sign, which np.minimum may choose
        otherwise, cannot change a cell: it only signs a zero numerator)."""
        if type(x) is float:
            if type(self._lo) is not float:
                self._restart(x)
            lo, hi = self._lo, self._hi
            lo = self._lo = lo if lo < x else x
            hi = self._hi = hi if hi > x else x
            bins = self._bins
            # x is within [lo, hi], so the ratio is within [0, 1]: the cell is finite
            cell = math.floor((x - lo) / (hi - lo if hi > lo else 1.0) * bins)
            return _BYTE[0 if cell < 0 else bins - 1 if cell >= bins else cell]
        if not isinstance(self._lo, np.ndarray) or self._lo.size != x.size:
            self._restart(x)
        self._lo = np.minimum(self._lo, x)
        self._hi = np.maximum(self._hi, x)
        bins = self._bins
        width = np.where(self._hi > self._lo, self._hi - self._lo, 1.0)
        cells = np.clip(np.floor((x - self._lo) / width * bins), 0, bins - 1)
        return bytes(int(c) for c in cells)

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        raw = inputs.get("x", math.nan)
        if type(raw) is float and -BIG <= raw <= BIG:  # the common case: a finite float
            x: float | np.ndarray = raw
        elif is_bad(raw):
            return {"value": self._last}
        else:
            v = vector(raw)
            x = float(v[0]) if v.size == 1 else v
        self._record.append(self._symbol(x))
        self._count += 1
        if self._count % self._window == 0:
            self._close_window()
        return {"value": self._last}

    def _close_window(self) -> None:
        """A window is in: its conditional compressed size, and the progress since the last."""
        w = self._window
        symbols = list(self._record)
        past, latest = b"".join(symbols[:-w]), b"".join(symbols[-w:])
        if past:  # the first window primes the compressor (see the class doc)
            cost = len(self._compress(past + latest)) - len(self._compress(past))
            if self._prev_cost is not None:
                self._last = float(self._prev_cost - cost)
            self._prev_cost = cost

    def step_series(self, inputs: Mapping[str, Sequence[Any]], times: Sequence[float]
                    ) -> dict[str, list[Any]] | None:
        """A 1-wide series at once: :meth:`_symbol`'s binning of a float inlined in one loop,
        the compressor at each window's end as :meth:`step` runs it. Declines any row that is
        not a float, and a finite float past BIG (step's vector path)."""
        xs = series(inputs, "x", len(times))
        if xs is None or not set(map(type, xs)) <= {float}:
            return None
        if any(math.isfinite(x) for x in xs if not -BIG <= x <= BIG):
            return None
        if type(self._lo) is not float and any(-BIG <= x <= BIG for x in xs):
            self._restart(next(x for x in xs if -BIG <= x <= BIG))  # as _symbol does first
        lo, hi, count, record = self._lo, self._hi, self._count, self._record
        bins, w, floor, byte = self._bins, self._window, math.floor, _BYTE
        got: list[float] = []
        put = got.append
        for x in xs:
            if -BIG <= x <= BIG:  # NaN and inf are skipped: the value held
                lo = lo if lo < x else x
                hi = hi if hi > x else x
                cell = floor((x - lo) / (hi - lo if hi > lo else 1.0) * bins)
                record.append(byte[0 if cell < 0 else bins - 1 if cell >= bins else cell])
                count += 1
                if count % w == 0:
                    self._close_window()
            put(self._last)
        self._lo, self._hi, self._count = lo, hi, count
        return {"value": got}


#: the one-byte symbols, made once
_BYTE = tuple(bytes((i,)) for i in range(256))


GAME_TYPES = (PredictionError, LearningProgress, CompressionProgress)
