"""Plumbing atoms: the language's expression atom, sensing, motor execution, constants, time
signals, accumulation, delays, thresholds, gates, selection and trial termination.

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

from ._values import BIG, is_bad, like, ordered_extras, out, scalar, shaped, value, vector
from .contract import AtomContext, AtomType, Mutation, ParamKind, ParamSpec, PortSpec, _show, perturb

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM


class Expr(AtomType):
    """The language's expression atom: T is an arithmetic/logical expression over the atom's
    inputs and registers (e.g. ``(actual - predicted) ** 2``, the paper's Fig. 4 atom 2).

    The expression is compiled by the language (``molc.dsl``'s safe evaluator, never Python
    ``eval``) and handed to the runtime as the constructor keyword ``evaluate``: a callable from a
    mapping of variable names (inputs, then registers for names no input shadows) to a value.
    The output port may carry any name: the value is written to every name in
    ``context.output_names`` (``value`` when none is given). Specific mutation: genetic-
    programming operators on the syntax tree (point mutation, subtree replacement, constant
    perturbation), done by ``molc.dsl``; :meth:`mutate` here leaves params unchanged.
    """

    name = "expr"
    params = ()
    inputs = ()
    outputs = (PortSpec("value", None, doc="the expression's value; the port may carry any name"),)
    registers = ()
    variadic_inputs = True
    summary = "expression over the inputs and registers (safe evaluator from molc.dsl)"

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
        env = dict(self._vars)
        env.update({k: value(v) for k, v in inputs.items()})
        env.setdefault("t", float(t))  # the built-in name; an input or register may shadow it
        try:
            result = self.evaluate(env)  # molc.dsl's compiled expressions silence FP warnings
        except (ArithmeticError, ValueError, TypeError):
            result = self._last
        v = self._last if is_bad(result) else out(result)
        self._last = v
        return {n: v for n in self._names}

    def state(self) -> dict[str, Any]:
        return dict(self._vars)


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
    summary = "pass-through / affine / online z-score (Welford) normalisation of a sensor"

    def reset(self) -> None:
        self._last: np.ndarray | None = None
        self._n = 0
        self._mean: np.ndarray | None = None
        self._m2: np.ndarray | None = None

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any] | None:
        raw = inputs.get("x", math.nan)
        mode = self.p["mode"]
        if type(raw) is float and mode != "zscore":  # a scalar reading: plain Python, per tick
            if raw != raw:
                prev = self._last
                raw = float(prev[0]) if prev is not None and prev.size == 1 else 0.0
            x = min(BIG, max(-BIG, raw))
            self._last = np.array([x])
            return {"value": x if mode == "raw" else min(BIG, max(
                -BIG, self.p["scale"] * x + self.p["offset"]))}
        tmpl = value(raw)
        x = vector(raw, math.nan)
        if not np.all(np.isfinite(x)):  # hold the last finite value of each component
            prev = self._last if self._last is not None and self._last.size == x.size else 0.0
            x = np.where(np.isfinite(x), x, prev)
        x = np.clip(np.nan_to_num(x, nan=0.0, posinf=BIG, neginf=-BIG), -BIG, BIG)  # a copy
        self._last = x
        if mode == "raw":
            y = x
        elif mode == "scale":
            y = self.p["scale"] * x + self.p["offset"]
        else:
            if self._mean is None or self._mean.shape != x.shape:
                self._n, self._mean, self._m2 = 0, np.zeros_like(x), np.zeros_like(x)
            self._n += 1
            d = x - self._mean
            self._mean = self._mean + d / self._n
            self._m2 = self._m2 + d * (x - self._mean)
            var = self._m2 / max(self._n - 1, 1)
            std = np.sqrt(var)
            z = np.where(std > 1e-12, (x - self._mean) / np.where(std > 1e-12, std, 1.0), 0.0)
            y = self.p["scale"] * z + self.p["offset"]
        return {"value": like(y, tmpl)}

    def state(self) -> dict[str, Any]:
        return {"n": self._n}


class Motor(AtomType):
    """The paper's "standard motor execution atom" (Figs. 4-6): it "contains a list of motors to
    be commanded and writes to the motor register to execute the action". ``normalised`` maps a
    command in [-1, 1] linearly onto each joint's [lower, upper] (from ``context.joint_limits``;
    [-1, 1] when the body gives none); ``absolute`` takes the command in joint units. The command
    is multiplied by ``gain``, then clipped to the range. A scalar command is broadcast to all
    joints; NaN holds the last target. Writes ``motor/<joint>`` keys (see :meth:`implicit_writes`).
    Specific mutation: control another motor of the body (Fig. 4, mutant 4: "the foot or the
    neck")."""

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

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        # plain Python over a handful of joints: this runs every tick of every motor atom
        n = len(self._joints)
        raw = inputs.get("command", math.nan)
        if isinstance(raw, float):
            cmds = [raw] * n
        else:
            c = vector(raw, math.nan)
            cmds = [float(c[0])] * n if c.size == 1 else \
                [float(x) for x in c[:n]] + [math.nan] * max(0, n - c.size)
        g = float(self.p["gain"])
        normalised = self.p["mode"] == "normalised"
        out: dict[str, float] = {}
        for i, key in enumerate(self._keys):
            c = cmds[i]
            if c != c:  # NaN holds the last target
                out[key] = self._last[i]
                continue
            c = min(BIG, max(-BIG, c))
            lo, hi = self._lo[i], self._hi[i]
            if normalised:
                u = min(1.0, max(-1.0, g * c))
                target = lo + (u + 1.0) * 0.5 * (hi - lo)
            else:
                target = g * c
            target = min(hi, max(lo, target))
            self._last[i] = target
            out[key] = target
        return out

    def state(self) -> dict[str, Any]:
        return {"targets": tuple(float(v) for v in self._last)}


class Constant(AtomType):
    """A constant source (a bias, a set-point such as the image centre for Fig. 5's inverse
    model). Writes ``value`` each time it fires (``trigger`` may gate its activation)."""

    name = "constant"
    params = (ParamSpec("value", ParamKind.FLOATS, (0.0,), doc="the constant (1 number: scalar)",
                        min_len=1),)
    inputs = (PortSpec("trigger", None, optional=True, doc="any key; only activates the atom"),)
    outputs = (PortSpec("value", None, doc="scalar for one number, else a vector"),)
    summary = "a constant scalar or vector"

    def reset(self) -> None:
        self._v = shaped(np.array(self.p["value"], dtype=float), True)

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        v = self._v
        return {"value": v.copy() if isinstance(v, np.ndarray) else v}


class Oscillator(AtomType):
    """A time signal for motor babbling: ``offset + amplitude * shape(2*pi*frequency*t + phase)``
    with shape sine, square, triangle, or ``noise`` (uniform noise in [-1, 1] sampled and held for
    1/frequency seconds, from the injected generator). ``size`` > 1 gives a vector whose
    components are phase-shifted by 2*pi/size (a travelling wave over several joints)."""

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
    atom of a game molecule."""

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

    def reset(self) -> None:
        self._t0: float | None = None
        self._dim: int | None = None
        self._scalar = True
        self._n = 0
        self._sum = self._mean = self._m2 = self._min = self._max = None
        self._first = self._prev = None
        self._path = 0.0
        self._t_first = self._t_last = 0.0
        w = int(self.p["window"])
        self._buf: deque[np.ndarray] = deque(maxlen=w) if w > 0 else deque()
        self._times: deque[float] = deque(maxlen=w) if w > 0 else deque()
        self._steps: deque[float] = deque(maxlen=max(w - 1, 1)) if w > 0 else deque()
        self._frozen: float | np.ndarray | None = None

    def _restart(self, x: np.ndarray) -> None:
        d = x.size
        self._dim, self._n, self._path = d, 0, 0.0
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
        secs = float(self.p["seconds"])
        if secs > 0.0 and t - self._t0 >= secs and self._n > 0:
            if self._frozen is None:
                self._frozen = self._result()
            return {"value": self._frozen}
        raw = inputs.get("x", math.nan)
        if is_bad(raw):
            return {"value": self._result()} if self._n > 0 else None
        x = vector(raw).copy()
        self._scalar = not isinstance(value(raw), np.ndarray)
        if self._dim != x.size:
            self._restart(x)
        self._add(x, t)
        return {"value": self._result()}

    def _add(self, x: np.ndarray, t: float) -> None:
        if int(self.p["window"]) > 0:
            if self._buf:
                self._steps.append(float(np.linalg.norm(x - self._buf[-1])))
            self._buf.append(x)
            self._times.append(t)
            self._n = len(self._buf)
            return
        self._n += 1
        op = self.p["op"]  # only the statistic the op reports is kept (a per-tick cost)
        if self._first is None:
            self._first, self._t_first = x, t
        elif op == "path":
            step = x - self._prev
            self._path += abs(float(step[0])) if step.size == 1 else float(np.linalg.norm(step))
        self._prev, self._t_last = x, t
        if op == "sum":
            self._sum = self._sum + x
        elif op in ("mean", "variance"):
            d = x - self._mean
            self._mean = self._mean + d / self._n
            if op == "variance":
                self._m2 = self._m2 + d * (x - self._mean)
        elif op == "min":
            self._min = np.minimum(self._min, x)
        elif op == "max":
            self._max = np.maximum(self._max, x)

    def _result(self) -> float | np.ndarray:
        op = self.p["op"]
        if int(self.p["window"]) > 0:
            arr = np.array(self._buf)
            first, last = arr[0], arr[-1]
            dt = self._times[-1] - self._times[0]
            path = float(sum(self._steps)) if len(arr) > 1 else 0.0
            stats = {"sum": lambda: arr.sum(axis=0), "mean": lambda: arr.mean(axis=0),
                     "min": lambda: arr.min(axis=0), "max": lambda: arr.max(axis=0),
                     "variance": lambda: arr.var(axis=0, ddof=0)}
        else:
            first, last = self._first, self._prev
            dt = self._t_last - self._t_first
            path = self._path
            stats = {"sum": lambda: self._sum, "mean": lambda: self._mean,
                     "min": lambda: self._min, "max": lambda: self._max,
                     "variance": lambda: self._m2 / self._n}
        if op in stats:
            return shaped(stats[op](), self._scalar)
        if op == "last":
            return shaped(last, self._scalar)
        diff = last - first
        delta = float(diff[0]) if diff.size == 1 else float(np.linalg.norm(diff))
        if op == "delta":
            return out(delta)
        if op == "rate":
            return out(delta / dt) if dt > 0 else 0.0
        return out(path)

    def state(self) -> dict[str, Any]:
        return {"n": self._n}


class Delay(AtomType):
    """A delay line: outputs the input of ``ticks`` activations ago (nothing until then)."""

    name = "delay"
    params = (ParamSpec("ticks", I, 1, 1, 1000),)
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", None, doc="the shape of x"),)
    summary = "x delayed by a number of ticks"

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
    NaN holds the last decision."""

    name = "threshold"
    params = (ParamSpec("level", F, 0.0),
              ParamSpec("direction", E, "above", choices=("above", "below")))
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", None, doc="1.0/0.0, the shape of x"),)
    summary = "1.0 when x is above/below a level, else 0.0"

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

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any] | None:
        if scalar(inputs.get("open", 0.0), 0.0) <= 0.5:
            return None
        raw = inputs.get("x", math.nan)
        if is_bad(raw):
            return None
        return {"value": value(raw)}


class Terminate(AtomType):
    """The paper's "special termination atom": ends the trial when ``signal`` > 0.5 or when the
    trial time reaches ``after`` seconds (if ``after`` > 0). It writes no key: :meth:`step`
    returns an empty mapping when it fires (None otherwise) and sets :attr:`fired`."""

    name = "terminate"
    params = (ParamSpec("after", F, 0.0, 0.0, 3600.0, doc="seconds; 0 = only on signal"),)
    inputs = (PortSpec("signal", (), optional=True, doc="> 0.5 ends the trial"),)
    outputs = ()
    ends_trial = True
    summary = "ends the trial on a signal or after a time"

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
    the paper's Fig. 7); ``argmax`` outputs the candidate with the largest (mean) value."""

    name = "select"
    params = (ParamSpec("mode", E, "index", choices=("index", "argmax")),)
    inputs = (PortSpec("index", (), optional=True, doc="which candidate (index mode)"),)
    outputs = (PortSpec("value", None, doc="the chosen candidate's value"),
               PortSpec("chosen", (), optional=True, doc="the chosen index"))
    variadic_inputs = True
    summary = "chooses one of its inputs by index or by argmax"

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

    def state(self) -> dict[str, Any]:
        return {"chosen": self._chosen}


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
