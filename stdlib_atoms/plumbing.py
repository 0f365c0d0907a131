"""Plumbing atoms: the language's expression atom, sensing, motor execution, constants, time
signals, accumulation (its own module, :mod:`.accumulate`), delays, thresholds, gates,
selection and trial termination.

These are the glue of the paper's molecules (Fernando & Vasas 2013, "Design for a Darwinian
Brain, Part 2"): Fig. 4's "motor execution atom", the "special termination atom" that ends a
trial, the game atoms that accumulate a quantity "over some time period e.g. 10 seconds", and the
selector through which Fig. 7's hill climber chooses a sensor-motor pair.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .accumulate import Accumulate
from ._values import (BIG, clipped, fits, is_bad, like, ordered_extras, out, scalar, series,
                      shaped, value, vector)
from .contract import (ALL_STATE, AtomContext, AtomType, Mutation, ParamKind, ParamSpec, PortSpec,
                       RegisterSpec, _show, floats, perturb)
from .contract import ATOM_BYTES, WIDTH_CAP, Cost, size_shape, value_bytes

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
