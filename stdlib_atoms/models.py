"""Model atoms: an online forward model (Fig. 4's first atom), an online inverse model (Fig. 5's
second atom) and a small feed-forward network ("a simple 3 layer feed-forward neuronal network
that maps directly from sensory input to motor output, thus implementing a pure reflex action").

All three are from Fernando & Vasas (2013), "Design for a Darwinian Brain, Part 2"; the learning
rules are the textbook ones named in each class.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from ._values import BIG, clipped, is_bad, ordered_extras, shaped, value, vector
from .contract import (AtomType, Mutation, ParamKind, ParamSpec, PortSpec, RegisterSpec, _show,
                       floats, perturb)
from .contract import ATOM_BYTES, FLOAT_BYTES, FLOP_SECONDS, STEP_SECONDS, Cost, size_shape

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM

#: RLS initial covariance P0 = I / delta (Haykin, Adaptive Filter Theory, ch. 10), in units
#: of the regressors' scale (see ForwardModel)
RLS_DELTA = 0.01
#: the trace, in units of the regressors' scale, at which RLS's covariance is shrunk back
#: (guards against wind-up without excitation)
RLS_MAX_TRACE = 1e6


def _fit(v: np.ndarray, n: int) -> np.ndarray:
    """``v`` cut or zero-padded to length ``n``."""
    if v.size >= n:
        return v[:n].copy()
    return np.concatenate([v, np.zeros(n - v.size)])


def _finite(a: np.ndarray) -> bool:
    """Whether every element of ``a`` is finite: its sum is unless one is not (or the finite
    elements overflow the sum, which the exact test then settles), at less cost."""
    return math.isfinite(a.sum()) or bool(np.isfinite(a).all())


class ForwardModel(AtomType):
    """Online forward model: predicts the next value of ``state`` from the current regressors
    phi[t] = (state[t], command[t], extras[t]..., 1). As the paper says of Fig. 4's first atom,
    this "requires storage of elbow angle and motor command for one time-step within the atom":
    the atom keeps phi[t-1], and when state[t] arrives it scores and corrects the prediction it
    made, then predicts state[t+1].

    ``rls``: exponentially weighted recursive least squares with forgetting factor lambda
    (Haykin, *Adaptive Filter Theory*, RLS algorithm). Its prior is in the signal's units, so
    learning does not depend on them: a regressor first seen nonzero with magnitude a gets the
    prior variance 1/(0.01 a^2) (P0 = I/0.01 for unit-scale signals), and the covariance is
    shrunk back when its trace, each regressor scaled by the largest magnitude seen, exceeds
    1e6. ``lms``: normalised least mean squares (NLMS, Widrow-Hoff with step
    ``rate`` / (eps + |phi|^2)). ``error`` is the squared error of the previous prediction.
    Extra (variadic) inputs are further regressors in the molecule's binding order.
    Specific mutation: the learning rate or forgetting factor, or the algorithm.
    """

    name = "forward_model"
    params = (
        ParamSpec("algorithm", E, "rls", choices=("rls", "lms")),
        ParamSpec("rate", F, 0.05, 1e-5, 1.0, doc="NLMS step size"),
        ParamSpec("forgetting", F, 0.99, 0.5, 1.0, doc="RLS forgetting factor lambda"),
        ParamSpec("bias", B, True, doc="append a constant 1 to the regressors"),
    )
    inputs = (PortSpec("state", None, doc="the value to predict at the next step"),
              PortSpec("command", None, optional=True, doc="the motor command sent"))
    outputs = (PortSpec("prediction", None, doc="predicted state at the next step"),
               PortSpec("error", (), optional=True, doc="squared error of the last prediction"))
    registers = (RegisterSpec("weights", ParamKind.FLOATS, "regression weights, row-major"),
                 RegisterSpec("covariance", ParamKind.FLOATS,
                              "rls: the inverse correlation matrix P, row-major"),
                 RegisterSpec("scale", ParamKind.FLOATS,
                              "rls: the largest magnitude seen of each regressor (the units "
                              "of the prior; with a covariance)"))
    variadic_inputs = True
    summary = "online RLS/NLMS forward model: state[t+1] ~ W (state, command, extras)[t]"
    keeps = "the weights, the covariance and the regressors' scale"
    afresh = "the last regressors and prediction, and the last state held over NaN: the first tick of a trial predicts but learns nothing from the previous trial's last tick"
    transient = ("_phi", "_pred", "_state_last")

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"prediction": inputs.get("state"), "error": ()}

    @classmethod
    def cost(cls, params, sizes):
        """Weights m x n over n regressors (state, command, extras, bias); RLS also keeps the
        n x n inverse covariance P and updates it every step (a few n x n temporaries)."""
        m = sizes.get("state", 1)
        n = sum(v for k, v in sizes.items() if k not in ("prediction", "error")) + \
            bool(params["bias"])
        rls = params["algorithm"] == "rls"
        held = FLOAT_BYTES * (m * n + (n * n if rls else 0) + 4 * n)
        scratch = FLOAT_BYTES * (3 * n * n if rls else 2 * m * n)
        return Cost(ATOM_BYTES + held, scratch,
                    STEP_SECONDS + FLOP_SECONDS * ((6 * n * n if rls else 0) + 4 * m * n))

    @classmethod
    def mutate(cls, params: Mapping[str, Any], rng: np.random.Generator,
               joints: Sequence[str] = ()) -> Mutation:
        full = cls.with_defaults(params)
        r = float(rng.random())
        if r < 0.2:
            spec = cls.param("algorithm")
        else:
            spec = cls.param("forgetting" if full["algorithm"] == "rls" else "rate")
        assert spec is not None
        old = full[spec.name]
        if spec.name == "rate":
            new = float(round(min(spec.high, max(spec.low, old * math.exp(rng.normal(0, 0.5)))), 8))
        elif spec.name == "forgetting":
            # perturb the memory length 1/(1-lambda) log-normally
            mem = 1.0 / max(1.0 - old, 1e-4)
            mem = mem * math.exp(rng.normal(0.0, 0.5))
            new = float(round(min(spec.high, max(spec.low, 1.0 - 1.0 / max(mem, 1.0))), 8))
        else:
            new = perturb(spec, old, rng, joints)
        return Mutation({**params, spec.name: new}, f"{spec.name}: {_show(old)} -> {_show(new)}")

    def reset(self) -> None:
        self._W: np.ndarray | None = None
        self._P: np.ndarray | None = None
        self._phi: np.ndarray | None = None
        self._pred: np.ndarray | None = None  # W @ phi, as the last step computed it
        self._state_last: np.ndarray | None = None
        self._init_w = vector(self.initial_registers["weights"]) \
            if self.initial_registers.get("weights") else None
        self._init_p = vector(self.initial_registers["covariance"]) \
            if self.initial_registers.get("covariance") else None
        self._init_scale = vector(self.initial_registers["scale"]) \
            if self.initial_registers.get("scale") else None

    def _regressors(self, inputs: Mapping[str, Any], s: np.ndarray) -> np.ndarray:
        values = [inputs["command"]] if "command" in inputs else []
        if len(inputs) > len(values) + ("state" in inputs):  # extra regressors
            values += [inputs[n] for n in
                       ordered_extras(inputs, ("state", "command"), self.context.input_names)]
        bias = self.p["bias"]
        if s.size == 1:  # scalars make the array concatenate would make of 1-element arrays
            x = [float(s[0])]
            for v in values:
                if not (type(v) is float and -BIG < v < BIG):
                    break
                x.append(v)
            else:
                if bias:
                    x.append(1.0)
                return np.array(x)
        parts = [s, *(vector(v) for v in values)]
        if bias:
            parts.append(np.ones(1))
        return np.concatenate(parts)

    def _start(self, m: int, n: int) -> None:
        W, P = np.zeros((m, n)), np.eye(n) / RLS_DELTA
        scale = np.zeros(n)  # the largest |phi_i| seen; 0: not yet seen nonzero
        if self._init_w is not None and self._init_w.size == m * n:
            W = self._init_w.reshape(m, n).copy()
            if self._init_p is not None and self._init_p.size == n * n:
                P = self._init_p.reshape(n, n).copy()
                if self._init_scale is not None and self._init_scale.size == n:
                    scale = np.abs(self._init_scale).copy()
        self._W, self._P = W, P
        self._scale = scale
        self._scale2 = scale * scale  # its square
        self._unseen = bool((scale == 0.0).any())  # whether some regressor is still all zeros

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any] | None:
        raw = inputs.get("state", math.nan)
        if type(raw) is float:  # a scalar state: no array work to sanitise it
            as_scalar = True
            if raw != raw:  # hold the last state
                prev = self._state_last
                raw = float(prev[0]) if prev is not None and prev.size == 1 else 0.0
            s = np.array([raw if -BIG < raw < BIG else min(BIG, max(-BIG, raw))])
        else:
            as_scalar = not isinstance(value(raw), np.ndarray)
            s = vector(raw, math.nan)
            if not np.all(np.isfinite(s)):
                if self._state_last is not None and self._state_last.size == s.size:
                    s = np.where(np.isfinite(s), s, self._state_last)
                s = np.nan_to_num(s, nan=0.0, posinf=BIG, neginf=-BIG)
        self._state_last = s
        phi = self._regressors(inputs, s)
        m, n = s.size, phi.size
        if self._W is None or self._W.shape != (m, n):
            self._start(m, n)
            self._phi = None
        assert self._W is not None and self._P is not None
        err = 0.0
        with np.errstate(all="ignore"):
            learned = self._phi is not None
            if learned:
                e = s - self._pred  # the prediction of the last step: W @ phi[t-1], unchanged
                err = float(e[0]) * float(e[0]) if m == 1 else float(e @ e)  # e @ e, bit for bit
                self._learn(self._phi, e)
                if not math.isfinite(err):
                    err = BIG
            pred = self._W @ phi
            if learned and self._diverged(pred):
                self._start(m, n)
                pred = self._W @ phi
        self._phi, self._pred = phi, pred
        if as_scalar and m == 1:
            return {"prediction": clipped(float(pred[0])), "error": BIG if BIG < err else err}
        return {"prediction": shaped(pred, as_scalar), "error": min(err, BIG)}

    def _diverged(self, pred: np.ndarray) -> bool:
        """Whether learning left W or P non-finite. A finite prediction W @ phi from finite
        regressors proves W finite (inf and NaN spread through the product): the cheap test
        first. lms never changes P."""
        w_finite = (math.isfinite(pred[0]) if pred.size == 1 else _finite(pred)) \
            or _finite(self._W)
        return not (w_finite and (self.p["algorithm"] == "lms" or _finite(self._P)))

    def _learn(self, phi: np.ndarray, e: np.ndarray) -> None:
        # x[:, None] * y is np.outer(x, y) without its overhead, element for element
        assert self._W is not None and self._P is not None
        if self.p["algorithm"] == "lms":
            self._W += float(self.p["rate"]) * (e[:, None] * phi) / (1e-6 + phi @ phi)
            return
        lam = float(self.p["forgetting"])
        P = self._P
        mag = np.abs(phi)
        if (mag > self._scale).any():
            self._rescale(mag)
            P = self._P
        Pphi = P @ phi
        k = Pphi / (lam + phi @ Pphi)
        self._W += e[:, None] * k
        P = (P - k[:, None] * Pphi) / lam
        P = 0.5 * (P + P.T)
        tr = float(P.diagonal() @ self._scale2)  # the trace in units of the regressors' scale
        if tr > RLS_MAX_TRACE:
            P *= RLS_MAX_TRACE / tr
        if self._unseen:  # a regressor still all zeros keeps its placeholder prior (no wind-up)
            zero = self._scale == 0.0
            P[zero, zero] = 1.0 / RLS_DELTA
        self._P = P

    def learned_registers(self) -> dict[str, Any]:
        """The weights and, for rls, the covariance P (the learning rate of each direction) and
        the regressors' scales its prior and cap are measured in.
        The regressors and prediction of the last step are transient: a model built from
        these registers predicts at once but first learns at its second step."""
        if self._W is None:  # not yet run: the registers it was given
            out = {"weights": floats(self._init_w)} if self._init_w is not None else {}
            if out and self._init_p is not None:
                out["covariance"] = floats(self._init_p)
                if self._init_scale is not None:
                    out["scale"] = floats(self._init_scale)
            return out
        out = {"weights": floats(self._W)}
        if self.p["algorithm"] == "rls" and self._P is not None:
            out["covariance"] = floats(self._P)
            out["scale"] = floats(self._scale)
        return out

    def _rescale(self, mag: np.ndarray) -> None:
        """Track the largest magnitude of each regressor; one seen nonzero for the first time
        gets its prior now, 1/(delta a^2) for magnitude a, uncorrelated with the others."""
        first = (self._scale == 0.0) & (mag > 0.0)
        if first.any():
            P = self._P
            P[first, :] = 0.0
            P[:, first] = 0.0
            P[first, first] = 1.0 / (RLS_DELTA * np.maximum(mag[first], 1e-150) ** 2)
        self._scale = np.maximum(self._scale, mag)
        self._scale2 = self._scale * self._scale
        self._unseen = bool((self._scale == 0.0).any())


#: DLS damping mu in J^T (J J^T + mu I)^-1 (Wampler 1986; Nakamura & Hanafusa 1986)
DLS_DAMPING = 1e-2
#: the largest change of the joint targets in one step (joint units): a trust region
MAX_STEP = 0.5


class InverseModel(AtomType):
    """Online inverse model for servoing a sensor value to a desired one by moving joints (Fig. 5:
    "a model mapping the desired visual location of the object to be foviated, and the current
    neck angle, to the desired neck angle required to achieve foviation").

    It learns the sensor Jacobian J = d current / d position from the observed transitions with
    Broyden's rank-one update (Broyden 1965) damped by ``rate`` (equivalently NLMS on
    Δsensor ≈ J Δposition), and commands

        command = position + clip(gain * J^T (J J^T + mu I)^-1 (desired - current)) + noise

    (damped least squares, the Levenberg-Marquardt form of pinv(J); the step is limited to 0.5
    joint units in norm). Gaussian exploration ``noise`` excites the model while J is unknown.
    When ``current`` is NaN (object lost) it only explores. ``position`` is read as ``size``
    values (cut or zero-padded).
    """

    name = "inverse_model"
    params = (
        ParamSpec("rate", F, 0.1, 1e-4, 1.0, doc="Jacobian learning rate (Broyden damping)"),
        ParamSpec("noise", F, 0.05, 0.0, 1.0, doc="exploration noise std (joint units)"),
        ParamSpec("gain", F, 1.0, 0.0, 10.0, doc="fraction of the correction applied per step"),
        ParamSpec("size", I, 1, 1, 8, doc="command dimensions"),
    )
    inputs = (PortSpec("desired", None, doc="target sensor state (e.g. the image centre)"),
              PortSpec("current", None, doc="current sensor state (e.g. object image coords)"),
              PortSpec("position", None, doc="current joint positions (size values)"))
    outputs = (PortSpec("command", None, doc="joint targets (scalar for size 1)"),)
    registers = (RegisterSpec("jacobian", ParamKind.FLOATS, "d sensor / d position, row-major"),)
    summary = "Broyden-learned Jacobian + damped least squares: position + gain*pinv(J)(desired-current)"
    keeps = 'the Jacobian'
    afresh = 'the last transition (sensor and position): the world was reset in between'
    transient = ("_s", "_q")

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"command": size_shape(int(params["size"]))}

    def reset(self) -> None:
        self._J: np.ndarray | None = None
        self._s: np.ndarray | None = None
        self._q: np.ndarray | None = None
        init = self.initial_registers.get("jacobian")
        self._init_j = vector(init) if init else None

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        size = int(self.p["size"])
        q = _fit(vector(inputs.get("position", 0.0)), size)
        cur_raw = inputs.get("current", math.nan)
        noise = float(self.p["noise"]) * self.rng.standard_normal(size)
        if is_bad(cur_raw):
            self._s, self._q = None, q
            return {"command": shaped(q + noise, True)}
        s = vector(cur_raw)
        d = vector(inputs.get("desired", 0.0))
        d = np.full(s.size, d[0]) if d.size == 1 else _fit(d, s.size)
        m = s.size
        if self._J is None or self._J.shape != (m, size):
            self._J = np.zeros((m, size))
            if self._init_j is not None and self._init_j.size == m * size:
                self._J = self._init_j.reshape(m, size).copy()
            self._s = None
        J = self._J
        if self._s is not None and self._q is not None and self._s.size == m:
            dq, ds = q - self._q, s - self._s
            nq = float(dq @ dq)
            if nq > 1e-12:
                with np.errstate(all="ignore"):
                    J += float(self.p["rate"]) * np.outer(ds - J @ dq, dq) / nq
                if not np.all(np.isfinite(J)) or np.abs(J).max() > BIG:
                    J[:] = 0.0
        self._s, self._q = s, q
        e = d - s
        with np.errstate(all="ignore"):
            delta = J.T @ np.linalg.solve(J @ J.T + DLS_DAMPING * np.eye(m), e)
        delta = np.nan_to_num(float(self.p["gain"]) * delta)
        norm = float(np.linalg.norm(delta))
        if norm > MAX_STEP:
            delta *= MAX_STEP / norm
        return {"command": shaped(q + delta + noise, True)}

    def learned_registers(self) -> dict[str, Any]:
        """The learned Jacobian; the last transition (sensor and position) is transient."""
        j = self._J if self._J is not None else self._init_j
        return {} if j is None else {"jacobian": floats(j)}


_ACTIVATIONS = {
    "tanh": np.tanh,
    "relu": lambda z: np.maximum(z, 0.0),
    "sigmoid": lambda z: 0.5 * (1.0 + np.tanh(0.5 * z)),
}


class Network(AtomType):
    """A 3-layer feed-forward network (input, one hidden layer, linear output) over the
    concatenation of its inputs (in binding order): y = W2 act(W1 x + b1) + b2. The paper's reflex
    network; it does not learn within a trial, it evolves: the specific mutation is "Gaussian
    variation to each of the weights" with std ``sigma``.

    Weights are genotype: the ``weights`` param holds them row-major as (W1, b1, W2, b2). When it
    is empty (or the wrong length for the input width met at the first step) the missing weights
    are drawn from the injected generator (W ~ N(0, 1/fan_in), b = 0); ``learned_registers()['weights']``
    returns the weights in use, so a dump can fix them in the molecule. A ``weights`` register
    overrides the param.
    """

    name = "network"
    params = (
        ParamSpec("hidden", I, 8, 1, 128, doc="hidden units"),
        ParamSpec("activation", E, "tanh", choices=("tanh", "relu", "sigmoid")),
        ParamSpec("sigma", F, 0.1, 0.0, 5.0, doc="std of the Gaussian weight mutation"),
        ParamSpec("size", I, 1, 1, 64, doc="output dimensions"),
        ParamSpec("weights", ParamKind.FLOATS, (), doc="(W1, b1, W2, b2) row-major; () = draw"),
    )
    inputs = ()
    outputs = (PortSpec("value", None, doc="scalar for size 1, else a vector of size"),)
    registers = (RegisterSpec("weights", ParamKind.FLOATS, "the weights in use"),)
    variadic_inputs = True
    summary = "3-layer feed-forward net over its concatenated inputs; Gaussian weight mutation"
    keeps = 'its weights'
    afresh = 'nothing'

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"value": size_shape(int(params["size"]))}

    @classmethod
    def cost(cls, params, sizes):
        n_in = sum(v for k, v in sizes.items() if k != "value")
        h, out = int(params["hidden"]), int(params["size"])
        w = (n_in + 1) * h + (h + 1) * out
        return Cost(ATOM_BYTES + FLOAT_BYTES * 2 * w, FLOAT_BYTES * (n_in + h + out),
                    STEP_SECONDS + 2 * FLOP_SECONDS * w)

    @staticmethod
    def weight_count(n_in: int, hidden: int, size: int) -> int:
        """How many weights a network with these widths has."""
        return hidden * (n_in + 1) + size * (hidden + 1)

    @classmethod
    def mutate(cls, params: Mapping[str, Any], rng: np.random.Generator,
               joints: Sequence[str] = ()) -> Mutation:
        full = cls.with_defaults(params)
        w = tuple(full.get("weights") or ())
        sigma = float(full["sigma"])
        if w and sigma > 0.0:
            new = tuple(float(round(v + float(rng.normal(0.0, sigma)), 6)) for v in w)
            return Mutation({**params, "weights": new},
                            f"Gaussian variation (sigma={sigma:g}) on {len(w)} weights")
        spec = cls.param("sigma" if sigma == 0.0 else ("hidden" if rng.random() < 0.5 else
                                                        "activation"))
        assert spec is not None
        old = full[spec.name]
        val = perturb(spec, old, rng, joints)
        return Mutation({**params, spec.name: val},
                        f"{spec.name}: {_show(old)} -> {_show(val)} (weights not yet fixed)")

    def reset(self) -> None:
        reg = self.initial_registers.get("weights")
        src = reg if reg else self.p.get("weights") or ()
        self._given = np.array([float(v) for v in src], dtype=float)
        self._n_in: int | None = None
        self._w: np.ndarray | None = None

    def _materialise(self, n_in: int) -> None:
        h, o = int(self.p["hidden"]), int(self.p["size"])
        n = self.weight_count(n_in, h, o)
        drawn = np.concatenate([
            self.rng.normal(0.0, 1.0 / math.sqrt(max(n_in, 1)), h * n_in), np.zeros(h),
            self.rng.normal(0.0, 1.0 / math.sqrt(h), o * h), np.zeros(o)])
        k = min(n, self._given.size)
        drawn[:k] = np.nan_to_num(self._given[:k])
        self._w, self._n_in = drawn, n_in
        i = 0
        self._W1 = drawn[i:i + h * n_in].reshape(h, n_in); i += h * n_in
        self._b1 = drawn[i:i + h]; i += h
        self._W2 = drawn[i:i + o * h].reshape(o, h); i += o * h
        self._b2 = drawn[i:i + o]

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        names = ordered_extras(inputs, (), self.context.input_names)
        x = np.concatenate([vector(inputs[n]) for n in names]) if names else np.zeros(1)
        if self._n_in != x.size:
            self._materialise(x.size)
        act = _ACTIVATIONS[self.p["activation"]]
        with np.errstate(all="ignore"):
            y = self._W2 @ act(self._W1 @ x + self._b1) + self._b2
        return {"value": shaped(y, True)}

    def learned_registers(self) -> dict[str, Any]:
        """The weights in use (drawn at the first step when not given)."""
        w = self._w if self._w is not None else self._given
        return {"weights": floats(w)} if w.size else {}


MODEL_TYPES = (ForwardModel, InverseModel, Network)
