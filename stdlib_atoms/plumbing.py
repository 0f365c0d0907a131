"""Plumbing atoms: the language's expression atom, sensing, motor execution, constants, time
signals, accumulation, delays, thresholds, gates, selection and trial termination.

These are the glue of the paper's molecules (Fernando & Vasas 2013, "Design for a Darwinian
Brain, Part 2"): Fig. 4's "motor execution atom", the "special termination atom" that ends a
trial, the game atoms that accumulate a quantity "over some time period e.g. 10 seconds", and the
selector through which Fig. 7's hill climber chooses a sensor-motor pair.
"""
from __future__ import annotations

import bisect
import math
from collections import deque
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ._values import (BIG, FloatWindow, clipped, clock, fits, is_bad, like, norm, ordered_extras,
                      out, row_norms, scalar, series, shaped, value, vector)
from .contract import (ALL_STATE, AtomContext, AtomType, Mutation, ParamKind, ParamSpec, PortSpec,
                       RegisterSpec, _show, floats, perturb)
from .contract import (ATOM_BYTES, FLOAT_BYTES, FLOP_SECONDS, STEP_SECONDS, WIDTH_CAP,
                       Cost, size_shape, value_bytes)

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM


class Expr(AtomType):
    """The language's expression atom: T is an arithmetic/logical expression over the atom's
    inputs and registers (e.g. ``(actual - predicted) ** 2``, the paper's Fig. 4 atom 2).

    The expression is molc's own safe language (never Python ``eval``): its names are the
    atom's inputs, then its registers (for names no input shadows), ``t`` and ``pi``. The output
    port may carry any name (``out speed -> KEY``); the value is written to every output the
    atom lists (``value`` when it lists none). A failing or non-finite result holds the last
    value. Specific mutation: genetic-programming operators on the expression (point mutation,
    subtree replacement, constant perturbation: ``gp_point``, ``gp_subtree``, ``gp_constant``).
    """

    name = "expr"
    params = ()
    inputs = ()
    outputs = (PortSpec("value", None, doc="the expression's value; the port may carry any name"),)
    registers = ()
    variadic_inputs = True
    summary = "expression over the inputs and registers (molc's safe evaluator)"
    keeps = 'its registers as written (it learns nothing)'
    afresh = 'the last value, held when the expression fails'
    transient = ("_last",)
    deterministic = True

    def __init__(self, params: Mapping[str, Any], rng: np.random.Generator,
                 context: AtomContext | None = None,
                 registers: Mapping[str, Any] | None = None, *,
                 evaluate: Callable[[Mapping[str, Any]], Any] | None = None) -> None:
        if evaluate is None:
            raise TypeError("the expr atom needs its compiled expression: "
                            "pass evaluate=<callable from variables to a value>")
        self.evaluate = evaluate
        super().__init__(params, rng, context, registers)

    @classmethod
    def mutate(cls, params: Mapping[str, Any], rng: np.random.Generator,
               joints: Sequence[str] = ()) -> Mutation:
        return Mutation(dict(params), "see dsl GP operators")

    def reset(self) -> None:
        self._vars = {k: value(v) if not isinstance(v, (list, tuple)) else vector(v)
                      for k, v in self.initial_registers.items()}
        self._last: float | np.ndarray = 0.0
        names = self.context.output_names or ("value",)
        self._names = tuple(names)

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        env = dict(self._vars)  # registers, then the inputs (an input shadows a register)
        for k, v in inputs.items():  # a finite float passes as it is: value() would return it
            env[k] = v if type(v) is float and -BIG < v < BIG else value(v)
        if "t" not in env:  # the built-in name; an input or register may shadow it
            env["t"] = float(t)
        try:
            result = self.evaluate(env)  # molc.dsl's compiled expressions silence FP warnings
        except (ArithmeticError, ValueError, TypeError):
            result = self._last
        # a float in range and a finite vector in range pass as they are (out() returns them)
        if not (type(result) is float and -BIG < result < BIG) and not fits(result):
            result = self._last if is_bad(result) else out(result)
        self._last = result
        return dict.fromkeys(self._names, result)

    def step_series(self, inputs: Mapping[str, Sequence[Any]], times: Sequence[float]
                    ) -> dict[str, list[Any]] | None:
        """The expression on each row in turn, as :meth:`step` computes it, in one environment
        updated in place (step copies the registers into a fresh one every tick) and without
        an output mapping a row. Declines, having kept nothing, when a result is one the
        runtime would not write: an empty array, one past :data:`WIDTH_CAP`, not a float."""
        try:
            ts = [float(t) for t in times]
        except (TypeError, ValueError):
            return None
        n = len(ts)
        names, cols = list(inputs), []
        for k in names:
            col = series(inputs, k, n)
            if col is None:
                return None
            # what step puts in the environment: a finite float as it is, else value() of it
            cols.append([v if type(v) is float and -BIG < v < BIG else value(v) for v in col])
        if "t" not in self._vars and "t" not in inputs:  # the built-in name, unless shadowed
            names.append("t")
            cols.append(ts)
        env = dict(self._vars)  # registers, then the inputs (an input shadows a register)
        evaluate, last = self.evaluate, self._last
        got: list[Any] = []
        pairs = list(zip(names, cols))
        for r in range(n):
            for k, col in pairs:
                env[k] = col[r]
            try:
                result = evaluate(env)
            except (ArithmeticError, ValueError, TypeError):
                result = last
            if not (type(result) is float and -BIG < result < BIG):
                if not fits(result):
                    result = last if is_bad(result) else out(result)
                if type(result) is not float and not (
                        type(result) is np.ndarray and 0 < result.size <= WIDTH_CAP):
                    return None
            last = result
            got.append(result)
        self._last = last
        return {name: got if i == 0 else list(got) for i, name in enumerate(self._names)}

    def learned_registers(self) -> dict[str, Any]:
        """Nothing: the expression never changes the registers it reads, so a dump keeps them
        as written (its last value, held when the expression fails, is transient)."""
        return {}


class Sensor(AtomType):
    """Sensor read-out and normalisation: ``raw`` passes the value through (holding the last
    finite value over NaN), ``scale`` returns ``scale*x + offset``, ``zscore`` standardises online
    with Welford's running mean and variance (Welford 1962) and returns ``scale*z + offset``."""

    name = "sensor"
    params = (
        ParamSpec("mode", E, "raw", choices=("raw", "scale", "zscore"), doc="normalisation"),
        ParamSpec("scale", F, 1.0, doc="multiplier"),
        ParamSpec("offset", F, 0.0, doc="added after scaling"),
    )
    inputs = (PortSpec("x", None, doc="a sensor key (scalar or vector)"),)
    outputs = (PortSpec("value", None, doc="same shape as x"),)
    registers = (RegisterSpec("count", ParamKind.INT, "zscore: readings seen"),
                 RegisterSpec("mean", ParamKind.FLOATS, "zscore: running mean per component"),
                 RegisterSpec("m2", ParamKind.FLOATS, "zscore: running sum of squared deviations"))
    summary = "pass-through / affine / online z-score (Welford) normalisation of a sensor"
    keeps = 'zscore: the running count, mean and squared deviations'
    afresh = 'the last reading, held over NaN'
    transient = ("_last",)

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"value": inputs.get("x")}

    def reset(self) -> None:
        self._mode = self.p["mode"]
        # the last reading, the mean and M2: floats for 1-wide readings (the per-tick common
        # case; float arithmetic is NumPy's on 1-element arrays, bit for bit), else arrays
        self._last: float | np.ndarray | None = None
        self._n = 0
        self._mean: float | np.ndarray | None = None
        self._m2: float | np.ndarray | None = None
        self._read_statistics()

    def _read_statistics(self) -> None:
        """Welford's statistics from the registers (all three, of one width), if given."""
        r = self.initial_registers
        count, mean, m2 = r.get("count"), r.get("mean"), r.get("m2")
        if not (isinstance(count, (int, float)) and float(count).is_integer() and count > 0
                and mean and m2 and len(mean) == len(m2)):
            return
        self._n = int(count)
        if len(mean) == 1:
            self._mean, self._m2 = float(mean[0]), float(m2[0])
        else:
            self._mean, self._m2 = vector(mean), vector(m2)

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any] | None:
        raw = inputs.get("x", math.nan)
        if type(raw) is float:  # a scalar reading: plain Python, per tick
            if raw != raw:  # hold the last value
                prev = self._last
                raw = prev if isinstance(prev, float) else 0.0
            # min(BIG, max(-BIG, x)) is spelt `x if -BIG < x < BIG else ...`: the builtins cost
            x = self._last = raw if -BIG < raw < BIG else min(BIG, max(-BIG, raw))
            if self._mode == "raw":
                return {"value": x}
            y = self._normalise(x)
            return {"value": y if -BIG < y < BIG else clipped(y)}
        tmpl = value(raw)
        v = vector(raw, math.nan)
        if not np.all(np.isfinite(v)):  # hold the last finite value of each component
            prev = self._last
            if v.size == 1:
                prev = prev if isinstance(prev, float) else 0.0
            elif not (isinstance(prev, np.ndarray) and prev.size == v.size):
                prev = 0.0
            v = np.where(np.isfinite(v), v, prev)
        v = np.clip(np.nan_to_num(v, nan=0.0, posinf=BIG, neginf=-BIG), -BIG, BIG)  # a copy
        as_scalar = not isinstance(tmpl, np.ndarray)
        if v.size != 1:
            self._last = v
            return {"value": shaped(self._normalise(v), as_scalar)}
        x = self._last = float(v[0])
        y = clipped(self._normalise(x))  # as shaped() makes a 1-element array
        return {"value": y if as_scalar else np.array([y])}

    def _normalise(self, x: float | np.ndarray) -> float | np.ndarray:
        """x by the mode, elementwise; zscore by Welford's online mean and variance."""
        mode = self._mode
        if mode == "raw":
            return x
        p = self.p
        if mode == "scale":
            return p["scale"] * x + p["offset"]
        one = type(x) is float
        mean = self._mean
        if one:
            if type(mean) is not float:
                self._n, mean, self._m2 = 0, 0.0, 0.0
        elif not (isinstance(mean, np.ndarray) and mean.shape == x.shape):
            self._n, mean, self._m2 = 0, np.zeros_like(x), np.zeros_like(x)
        n = self._n = self._n + 1
        d = x - mean
        mean = self._mean = mean + d / n
        m2 = self._m2 = self._m2 + d * (x - mean)
        var = m2 / (n - 1 if n > 1 else 1)
        if one:  # np.sqrt gives NaN below 0 where math.sqrt raises; NaN makes z 0
            std = math.sqrt(var) if var >= 0.0 else math.nan
            z = (x - mean) / std if std > 1e-12 else 0.0
        else:
            std = np.sqrt(var)
            z = np.where(std > 1e-12, (x - mean) / np.where(std > 1e-12, std, 1.0), 0.0)
        return p["scale"] * z + p["offset"]

    def learned_registers(self) -> dict[str, Any]:
        """zscore: the running statistics (count, mean, m2); the last reading, held over NaN,
        is transient. Other modes learn nothing."""
        if self._mode != "zscore" or self._n == 0 or self._mean is None:
            return {}
        return {"count": self._n, "mean": floats(self._mean), "m2": floats(self._m2)}


class Motor(AtomType):
    """The paper's "standard motor execution atom" (Figs. 4-6): it "contains a list of motors to
    be commanded and writes to the motor register to execute the action". ``normalised`` maps a
    command in [-1, 1] linearly onto each joint's [lower, upper] (the body's joint limits, as
    ``molc body`` lists them; [-1, 1] when the body gives none); ``absolute`` takes the command
    in joint units. The command is multiplied by ``gain``, then clipped to the range. A scalar
    command is broadcast to all joints; NaN holds the last target. Writes the ``motor/<joint>``
    keys of its joints without ``out`` lines.
    Specific mutation: control another motor of the body (Fig. 4, mutant 4: "the foot or the
    neck"). Learns nothing: the last targets, held over NaN, are transient working state."""

    name = "motor"
    params = (
        ParamSpec("joints", ParamKind.JOINTS, doc="the joints commanded", min_len=1),
        ParamSpec("mode", E, "normalised", choices=("normalised", "absolute"),
                  doc="command in [-1, 1] or in joint units"),
        ParamSpec("gain", F, 1.0, 0.0, 10.0, doc="command multiplier"),
    )
    inputs = (PortSpec("command", None, doc="vector of len(joints), or a scalar broadcast"),)
    outputs = ()
    roles = frozenset({"actor"})
    summary = "writes joint targets motor/<joint> (normalised [-1,1] or absolute, clipped)"
    keeps = 'nothing: it learns nothing'
    afresh = "the last targets, held over NaN (the middle of each joint's range until a command arrives)"
    transient = ("_last",)

    @classmethod
    def input_shapes(cls, params):
        return {"command": ((), (len(params.get("joints") or ()),))}

    @classmethod
    def implicit_writes(cls, params: Mapping[str, Any]) -> tuple[str, ...]:
        return tuple(f"motor/{j}" for j in params.get("joints", ()) or ())

    @classmethod
    def mutate(cls, params: Mapping[str, Any], rng: np.random.Generator,
               joints: Sequence[str] = ()) -> Mutation:
        full = cls.with_defaults(params)
        current = tuple(full.get("joints") or ())
        spec = cls.param("joints")
        assert spec is not None
        if current and any(j not in current for j in joints):
            new_joints = perturb(spec, current, rng, joints)
            old = next(j for j in current if j not in new_joints)
            new = next(j for j in new_joints if j not in current)
            return Mutation({**params, "joints": new_joints}, f"control {new} instead of {old}")
        gain = cls.param("gain")
        assert gain is not None
        g = perturb(gain, full["gain"], rng, joints)
        return Mutation({**params, "gain": g}, f"gain: {_show(full['gain'])} -> {_show(g)}")

    def reset(self) -> None:
        self._joints = tuple(self.p["joints"])
        lims = [self.context.joint_limits.get(j, (-1.0, 1.0)) for j in self._joints]
        self._lo = [float(min(a, b)) for a, b in lims]
        self._hi = [float(max(a, b)) for a, b in lims]
        self._last = [(lo + hi) / 2.0 for lo, hi in zip(self._lo, self._hi)]
        self._keys = tuple(f"motor/{j}" for j in self._joints)
        self._gain = float(self.p["gain"])
        self._normalised = self.p["mode"] == "normalised"
        self._ranges = [(lo, hi, hi - lo) for lo, hi in zip(self._lo, self._hi)]
        self._joint_ranges = [(k, *r) for k, r in zip(self._keys, self._ranges)]

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        # plain Python over a handful of joints: this runs every tick of every motor atom
        raw = inputs.get("command", math.nan)
        if type(raw) is float:  # one command for every joint: the loop below, its share once
            if raw != raw:  # NaN holds the last targets
                return dict(zip(self._keys, self._last))
            # min(hi, max(lo, x)) is spelt `x if lo < x < hi else ...`: the builtins cost more
            gc = self._gain * (raw if -BIG < raw < BIG else min(BIG, max(-BIG, raw)))
            normalised = self._normalised
            share = ((gc if -1.0 < gc < 1.0 else min(1.0, max(-1.0, gc))) + 1.0) * 0.5 \
                if normalised else 0.0  # (u + 1) * 0.5 of the loop below
            out, last = {}, self._last
            for i, (key, lo, hi, span) in enumerate(self._joint_ranges):
                x = lo + share * span if normalised else gc
                last[i] = out[key] = x if lo < x < hi else min(hi, max(lo, x))
            return out
        n = len(self._joints)
        if isinstance(raw, float):
            cmds = [raw] * n
        else:
            c = vector(raw, math.nan)
            cmds = [float(c[0])] * n if c.size == 1 else \
                [float(x) for x in c[:n]] + [math.nan] * max(0, n - c.size)
        g = self._gain
        out: dict[str, float] = {}
        for i, key in enumerate(self._keys):
            c = cmds[i]
            if c != c:  # NaN holds the last target
                out[key] = self._last[i]
                continue
            c = min(BIG, max(-BIG, c))
            lo, hi, span = self._ranges[i]
            if self._normalised:
                u = min(1.0, max(-1.0, g * c))
                target = lo + (u + 1.0) * 0.5 * span
            else:
                target = g * c
            target = min(hi, max(lo, target))
            self._last[i] = target
            out[key] = target
        return out



class Constant(AtomType):
    """A constant source (a bias, a set-point such as the image centre for Fig. 5's inverse
    model). Writes ``value`` each time it fires (``trigger`` may gate its activation)."""

    name = "constant"
    params = (ParamSpec("value", ParamKind.FLOATS, (0.0,), doc="the constant (1 number: scalar)",
                        min_len=1),)
    inputs = (PortSpec("trigger", None, optional=True, doc="any key; only activates the atom"),)
    outputs = (PortSpec("value", None, doc="scalar for one number, else a vector"),)
    summary = "a constant scalar or vector"

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"value": size_shape(len(params["value"]))}

    @classmethod
    def cost(cls, params, sizes):
        return Cost(ATOM_BYTES + value_bytes(len(params["value"])))

    def reset(self) -> None:
        self._v = shaped(np.array(self.p["value"], dtype=float), True)

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        v = self._v
        return {"value": v.copy() if isinstance(v, np.ndarray) else v}


class Oscillator(AtomType):
    """A time signal for motor babbling: ``offset + amplitude * shape(2*pi*frequency*t + phase)``
    with shape sine, square, triangle, or ``noise`` (uniform noise in [-1, 1] sampled and held for
    1/frequency seconds, from the injected generator). ``size`` > 1 gives a vector whose
    components are phase-shifted by 2*pi/size (a travelling wave over several joints). Learns
    nothing: the held noise sample is transient working state."""

    name = "oscillator"
    params = (
        ParamSpec("shape", E, "sine", choices=("sine", "square", "triangle", "noise")),
        ParamSpec("amplitude", F, 1.0, 0.0, 10.0),
        ParamSpec("frequency", F, 0.5, 0.01, 20.0, doc="Hz"),
        ParamSpec("phase", F, 0.0, -math.pi, math.pi, doc="radians"),
        ParamSpec("offset", F, 0.0, -10.0, 10.0),
        ParamSpec("size", I, 1, 1, 32, doc="output dimension"),
    )
    inputs = (PortSpec("t", (), doc="time in seconds (bind sense/time); the tick time if absent"),)
    outputs = (PortSpec("value", None, doc="scalar for size 1, else a vector of size"),)
    summary = "sine/square/triangle/held-noise signal of time (motor babbling)"
    keeps = "nothing: it learns nothing (its phase is the trial's time)"
    afresh = 'the held noise sample (shape noise)'
    transient = ("_noise", "_noise_until")

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"value": size_shape(int(params["size"]))}

    def reset(self) -> None:
        self._noise: np.ndarray | None = None
        self._noise_until = -math.inf
        self._shift = 2.0 * math.pi * np.arange(int(self.p["size"])) / int(self.p["size"])

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        tt = scalar(inputs.get("t", t), math.nan)
        if not math.isfinite(tt):
            tt = float(t) if math.isfinite(t) else 0.0
        f, a = float(self.p["frequency"]), float(self.p["amplitude"])
        size = int(self.p["size"])
        shape = self.p["shape"]
        if shape == "noise":
            if self._noise is None or tt >= self._noise_until or tt < self._noise_until - 1.0 / f:
                self._noise = self.rng.uniform(-1.0, 1.0, size)
                self._noise_until = (math.floor(tt * f) + 1.0) / f
            w = self._noise
        else:
            theta = 2.0 * math.pi * f * tt + float(self.p["phase"]) + self._shift
            if shape == "sine":
                w = np.sin(theta)
            elif shape == "square":
                w = np.where(np.sin(theta) >= 0.0, 1.0, -1.0)
            else:
                w = (2.0 / math.pi) * np.arcsin(np.sin(theta))
        return {"value": shaped(float(self.p["offset"]) + a * w, True)}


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


class Delay(AtomType):
    """A delay line: outputs the input of ``ticks`` activations ago (nothing until then).
    Learns nothing: the line of raw samples is transient working state."""

    name = "delay"
    params = (ParamSpec("ticks", I, 1, 1, 1000),)
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", None, doc="the shape of x"),)
    summary = "x delayed by a number of ticks"
    keeps = 'nothing: it learns nothing'
    afresh = 'the line of samples: it writes nothing for its first `ticks` activations of every trial'
    transient = ALL_STATE

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"value": inputs.get("x")}

    @classmethod
    def cost(cls, params, sizes):
        """``ticks`` + 1 samples in flight (values read from a key shared by several delays are
        counted once per delay: an upper bound)."""
        return Cost(ATOM_BYTES + (int(params["ticks"]) + 1) * value_bytes(sizes.get("x", 1)))

    def reset(self) -> None:
        self._buf: deque[float | np.ndarray] = deque(maxlen=int(self.p["ticks"]) + 1)

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any] | None:
        raw = inputs.get("x", math.nan)
        v = value(raw)
        if is_bad(raw) and self._buf:
            v = self._buf[-1]
        self._buf.append(v.copy() if isinstance(v, np.ndarray) else v)
        if len(self._buf) <= int(self.p["ticks"]):
            return None
        return {"value": self._buf[0]}


class Threshold(AtomType):
    """A threshold unit: 1.0 where x is above (or below) ``level``, else 0.0 (elementwise).
    NaN holds the last decision (transient working state: it learns nothing)."""

    name = "threshold"
    params = (ParamSpec("level", F, 0.0),
              ParamSpec("direction", E, "above", choices=("above", "below")))
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", None, doc="1.0/0.0, the shape of x"),)
    summary = "1.0 when x is above/below a level, else 0.0"
    keeps = 'nothing: it learns nothing'
    afresh = 'the last decision, held over NaN'
    transient = ("_last",)

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"value": inputs.get("x")}

    def reset(self) -> None:
        self._last: np.ndarray | None = None

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        raw = inputs.get("x", math.nan)
        x = vector(raw, math.nan)
        lvl = float(self.p["level"])
        y = (x > lvl) if self.p["direction"] == "above" else (x < lvl)
        y = y.astype(float)
        bad = ~np.isfinite(x)
        if bad.any():
            hold = self._last if self._last is not None and self._last.shape == y.shape else 0.0
            y = np.where(bad, hold, y)
        self._last = y
        return {"value": like(y, value(raw))}


class Gate(AtomType):
    """A gate: passes ``x`` when ``open`` > 0.5, otherwise writes nothing."""

    name = "gate"
    inputs = (PortSpec("x", None), PortSpec("open", (), doc="> 0.5 opens the gate"))
    outputs = (PortSpec("value", None, doc="x, when open"),)
    summary = "passes x while open > 0.5"

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"value": inputs.get("x")}

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any] | None:
        if scalar(inputs.get("open", 0.0), 0.0) <= 0.5:
            return None
        raw = inputs.get("x", math.nan)
        if is_bad(raw):
            return None
        return {"value": value(raw)}


class Terminate(AtomType):
    """The paper's "special termination atom": ends the trial when ``signal`` > 0.5 or when the
    trial time reaches ``after`` seconds (if ``after`` > 0). It writes no key: the trial ends
    at the end of the tick it fires in."""

    name = "terminate"
    params = (ParamSpec("after", F, 0.0, 0.0, 3600.0, doc="seconds; 0 = only on signal"),)
    inputs = (PortSpec("signal", (), optional=True, doc="> 0.5 ends the trial"),)
    outputs = ()
    ends_trial = True
    summary = "ends the trial on a signal or after a time"
    keeps = 'nothing'
    afresh = 'whether it fired'
    transient = ALL_STATE

    def reset(self) -> None:
        self.fired = False

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any] | None:
        after = float(self.p["after"])
        sig = scalar(inputs.get("signal", 0.0), 0.0) > 0.5
        timed = after > 0.0 and math.isfinite(t) and t >= after
        if sig or timed:
            self.fired = True
            return {}
        return None


class Select(AtomType):
    """A selector over candidate inputs (all inputs except ``index``, in the molecule's binding
    order): ``index`` mode outputs the candidate numbered round(index) (clipped to range; pair it
    with ``hill_climber(integer=true, low=0, high=n-1)`` to hill-climb over sensor-motor pairs,
    the paper's Fig. 7); ``argmax`` outputs the candidate with the largest (mean) value. Learns
    nothing: the index held over NaN is transient working state."""

    name = "select"
    params = (ParamSpec("mode", E, "index", choices=("index", "argmax")),)
    inputs = (PortSpec("index", (), optional=True, doc="which candidate (index mode)"),)
    outputs = (PortSpec("value", None, doc="the chosen candidate's value"),
               PortSpec("chosen", (), optional=True, doc="the chosen index"))
    variadic_inputs = True
    summary = "chooses one of its inputs by index or by argmax"
    keeps = 'nothing: it learns nothing'
    afresh = 'the index held over NaN'
    transient = ("_chosen",)

    def reset(self) -> None:
        self._chosen = 0

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any] | None:
        names = ordered_extras(inputs, ("index",), self.context.input_names)
        if not names:
            return None
        if self.p["mode"] == "index":
            raw = scalar(inputs.get("index", math.nan), math.nan)
            if math.isfinite(raw):
                self._chosen = int(min(max(round(raw), 0), len(names) - 1))
            self._chosen = min(self._chosen, len(names) - 1)
        else:
            scores = [scalar(inputs[n], -math.inf) if not is_bad(inputs[n]) else -math.inf
                      for n in names]
            self._chosen = int(np.argmax(scores))
        return {"value": value(inputs[names[self._chosen]]), "chosen": float(self._chosen)}



class SquaredError(AtomType):
    """Squared prediction error, sum over elements of (actual - predicted)^2 (Fig. 4 atom 2).
    Inputs of different lengths are compared over their common prefix; NaN counts as 0."""

    name = "squared_error"
    inputs = (PortSpec("actual", None), PortSpec("predicted", None))
    outputs = (PortSpec("value", ()),)
    summary = "sum of squared differences between actual and predicted"

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        return {"value": squared_difference(inputs.get("actual", 0.0),
                                            inputs.get("predicted", 0.0))}


def squared_difference(a: Any, b: Any) -> float:
    """sum((a - b)^2) over the common prefix of two (sanitised) values."""
    x, y = vector(a), vector(b)
    if x.size == 1 and y.size > 1:
        x = np.full(y.size, x[0])
    elif y.size == 1 and x.size > 1:
        y = np.full(x.size, y[0])
    n = min(x.size, y.size)
    with np.errstate(over="ignore", invalid="ignore"):
        s = float(np.sum((x[:n] - y[:n]) ** 2))
    return out(s) if math.isfinite(s) else BIG


PLUMBING_TYPES = (Expr, Sensor, Motor, Constant, Oscillator, Accumulate, Delay, Threshold, Gate,
                  Terminate, Select, SquaredError)

__all__ = [t.__name__ for t in PLUMBING_TYPES] + ["PLUMBING_TYPES", "squared_difference"]
