"""Optimiser atoms: they treat one input as reward and search a parameter vector to maximise
(or minimise) it online, one candidate per ``hold`` ticks. The paper's stochastic hill climber
(Fig. 4 atom 3, Fig. 6's right route, Fig. 7's search over sensor-motor pairs), CMA-ES as a
stronger drop-in, and tabular Q-learning for state-dependent actions.
"""
from __future__ import annotations

import math
import warnings
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ._values import BIG, clipped, scalar, shaped, vector
from .contract import (AtomType, Mutation, ParamKind, ParamSpec, PortSpec, RegisterSpec, _show,
                       floats, perturb)
from .contract import ATOM_BYTES, FLOAT_BYTES, FLOP_SECONDS, Cost, size_shape

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM


def _bounds(p: Mapping[str, Any]) -> tuple[float, float]:
    lo, hi = float(p["low"]), float(p["high"])
    return (lo, hi) if lo <= hi else (hi, lo)


class _HeldReward:
    """Averages the reward credited to the candidate emitted at the previous tick: the reward
    read at tick k is the consequence of the parameters written at tick k-1 or earlier."""

    def __init__(self, skip: int = 0) -> None:
        self.total, self.n, self.emitted = 0.0, 0, False
        self.skip = skip  # finite rewards still to be ignored (settling after a change)

    def credit(self, reward: Any, sign: float) -> None:
        r = reward if type(reward) is float and -BIG < reward < BIG else scalar(reward, math.nan)
        if self.emitted and math.isfinite(r):
            if self.skip > 0:
                self.skip -= 1
                return
            self.total += sign * r
            self.n += 1

    def take(self) -> float:
        mean = self.total / self.n
        self.total, self.n = 0.0, 0
        return mean


def _copy(v: float | np.ndarray) -> float | np.ndarray:
    """A candidate of its own: arrays are copied, floats need not be."""
    return v.copy() if isinstance(v, np.ndarray) else v


class HillClimber(AtomType):
    """The paper's stochastic hill climber (Fig. 4, atom 3): "It tries to maximize reward by using
    hill-climbing on a parameter vector. If reward increases, the system keeps the current
    parameters and does further exploration, else the system reverts to the old parameters."
    Each set of parameters is written for ``hold`` ticks and scored by the mean reward read over
    the ``hold`` ticks after it was first written. A candidate replaces the incumbent if its score
    is higher than the incumbent's (lower for goal=min), or anyway with probability ``p_worse``
    (Fig. 4, mutant 3: "probability of accepting a worse set of parameters"); otherwise the
    climber reverts to the incumbent, which is scored afresh before the next candidate, so that
    "reward increases" is always judged against a recent measurement (the reward of a learning
    loop such as Fig. 4's is non-stationary). Candidates are incumbent + N(0, sigma^2) clipped
    to [low, high]; with ``integer`` they are integers, incumbent +- max(1, |round(N(0,
    sigma^2))|) (for searching over indices, e.g. sensor-motor pairs, Fig. 7). The start point
    is the ``best`` register (the incumbent a dump carries), else the ``params`` register, else
    uniform in [low, high] from the injected generator.
    ``settle`` > 0 ignores the rewards of the first ``settle`` ticks of every evaluation (a plant
    or a windowed measure that still reflects the previous parameters, e.g. Fig. 7's mutual
    information over a time window after the pair changed). ``accept_ties`` accepts a candidate
    that scores exactly as well as the incumbent (neutral drift, as in the (1+1) EA), so the
    climber can cross a plateau such as the many sensor-motor pairs with zero information.
    Specific mutation: sigma, p_worse, or flip the goal ("minimize rather than maximize").
    """

    name = "hill_climber"
    params = (
        ParamSpec("sigma", F, 0.1, 1e-4, 10.0, doc="mutation std (index steps when integer)"),
        ParamSpec("p_worse", F, 0.0, 0.0, 1.0, doc="probability of accepting a worse candidate"),
        ParamSpec("goal", E, "max", choices=("max", "min")),
        ParamSpec("size", I, 1, 1, 64, doc="parameter vector length"),
        ParamSpec("low", F, -1.0),
        ParamSpec("high", F, 1.0),
        ParamSpec("hold", I, 10, 1, 10000, doc="ticks each candidate is evaluated"),
        ParamSpec("integer", B, False, doc="search integers in [low, high]"),
        ParamSpec("settle", I, 0, 0, 10000, doc="ticks of each evaluation not scored"),
        ParamSpec("accept_ties", B, False, doc="accept a candidate scoring as well as the best"),
    )
    inputs = (PortSpec("reward", ()),)
    outputs = (PortSpec("params", None, doc="scalar for size 1, else a vector of size"),)
    registers = (RegisterSpec("params", ParamKind.FLOATS, "the start point"),
                 RegisterSpec("best", ParamKind.FLOATS, "the incumbent: the best parameters so "
                              "far (a start point that overrides params)"))
    summary = "(1+1) stochastic hill climbing on a parameter vector, reward held over ticks"
    keeps = 'the incumbent and its reward, and the candidate under evaluation with the reward gathered for it so far (an evaluation may span the end of a trial)'
    afresh = 'nothing'

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"params": size_shape(int(params["size"]))}

    @classmethod
    def mutate(cls, params: Mapping[str, Any], rng: np.random.Generator,
               joints: Sequence[str] = ()) -> Mutation:
        full = cls.with_defaults(params)
        r = float(rng.random())
        if r < 0.3:
            new_goal = "min" if full["goal"] == "max" else "max"
            verb = "minimise" if new_goal == "min" else "maximise"
            return Mutation({**params, "goal": new_goal},
                            f"goal: {full['goal']} -> {new_goal} ({verb} the reward)")
        if r < 0.65:
            spec = cls.param("p_worse")
            assert spec is not None
            new = perturb(spec, full["p_worse"], rng, joints)
            return Mutation({**params, "p_worse": new},
                            f"p_worse: {_show(full['p_worse'])} -> {_show(new)}")
        old = float(full["sigma"])
        new_sigma = float(round(min(10.0, max(1e-4, old * math.exp(rng.normal(0.0, 0.5)))), 6))
        return Mutation({**params, "sigma": new_sigma}, f"sigma: {_show(old)} -> {_show(new_sigma)}")

    def reset(self) -> None:
        size = int(self.p["size"])
        lo, hi = self._lo, self._hi = _bounds(self.p)
        self._sigma, self._integer = float(self.p["sigma"]), bool(self.p["integer"])
        init = self.initial_registers.get("best") or self.initial_registers.get("params")
        if init:
            x = vector(init)
            x = np.concatenate([x, np.full(max(0, size - x.size), x[-1])])[:size]
        elif self.p["integer"]:
            a, b = math.ceil(lo), math.floor(hi)
            x = self.rng.integers(a, max(a, b) + 1, size).astype(float)
        else:
            x = self.rng.uniform(lo, hi, size)
        self._best = self._project(x)
        if size == 1 and not self._integer:  # one real parameter: kept as a float
            self._best = float(self._best[0])
        self._set_candidate(_copy(self._best))
        self._best_r: float | None = None
        self._trying = False  # False: scoring the incumbent; True: scoring a candidate
        self._sign = 1.0 if self.p["goal"] == "max" else -1.0
        self._hold, self._settle = int(self.p["hold"]), int(self.p.get("settle", 0))
        self._ties, self._p_worse = self.p.get("accept_ties", False), float(self.p["p_worse"])
        self._held = _HeldReward(self._settle)

    def _set_candidate(self, cand: float | np.ndarray) -> None:
        """The parameters written from now on; the output is made once here, not every tick."""
        self._cand = cand
        self._out = clipped(cand) if isinstance(cand, float) else shaped(cand, True)

    def _project(self, x: np.ndarray) -> np.ndarray:
        lo, hi = self._lo, self._hi
        if self._integer:
            a, b = math.ceil(lo), math.floor(hi)
            return np.clip(np.round(x), a, max(a, b))
        return np.clip(x, lo, hi)

    def _propose(self) -> float | np.ndarray:
        sigma = self._sigma
        if isinstance(self._best, float):  # one draw: the number a draw of size 1 gives
            x = self._best + self.rng.normal(0.0, sigma)
            return x if self._lo < x < self._hi else float(self._project(np.array([x]))[0])
        if not self._integer:
            return self._project(self._best + self.rng.normal(0.0, sigma, self._best.size))
        steps = np.round(self.rng.normal(0.0, sigma, self._best.size))
        zero = steps == 0
        steps[zero] = self.rng.choice([-1.0, 1.0], int(zero.sum()))
        cand = self._project(self._best + steps)
        stuck = cand == self._best
        cand[stuck] = self._project(self._best - steps)[stuck]
        return cand

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        held = self._held
        held.credit(inputs.get("reward", math.nan), self._sign)
        if held.n >= self._hold:
            score = held.take()
            held.skip = self._settle
            if not self._trying:
                self._best_r = score
                self._set_candidate(self._propose())
                self._trying = True
            elif (self._best_r is None or score > self._best_r
                  or (self._ties and score == self._best_r)
                  or self.rng.random() < self._p_worse):
                self._best, self._best_r = self._cand, score
                self._set_candidate(self._propose())
            else:  # revert to the old parameters and score them again
                self._set_candidate(_copy(self._best))
                self._trying = False
        held.emitted = True
        out = self._out
        return {"params": out if type(out) is float else out.copy()}

    def learned_registers(self) -> dict[str, Any]:
        """The incumbent. The candidate under evaluation and its partial reward are transient:
        a climber built from this register starts by scoring the incumbent afresh, as it does
        after every rejected candidate. (The step size is the ``sigma`` param: it does not
        adapt.)"""
        return {"best": floats(self._best)}

    def candidate(self) -> tuple[float, ...]:
        """The parameters being written now (the incumbent, or a candidate under test)."""
        return floats(self._cand)


def _import_cma() -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import cma
    return cma


class _StandardNormal:
    """cma's ``randn`` option drawing from the atom's generator: an object rather than a
    closure, so that CMA-ES's internals pickle with the atom's state."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def __call__(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


class CMAES(AtomType):
    """Covariance matrix adaptation evolution strategy (Hansen & Ostermeier 2001; the ``cma``
    package's ask/tell interface) as an online optimiser: each candidate of a generation is
    written for ``hold`` ticks and scored by the mean reward read after it, then the generation
    is told to CMA-ES. Bounds [low, high] by cma's boundary transformation; sampling uses the
    injected generator (cma's ``randn`` option), never NumPy's global state. When CMA-ES meets a
    stopping criterion it restarts from its best point. Starts from the ``mean`` register or the
    centre of [low, high], with the step size of the ``step`` register or ``sigma``. The
    covariance matrix, evolution paths and the generation under test are kept from trial to
    trial but not written as ``reg`` lines (``molc run --dump``): CMA-ES built from the
    registers starts a new run at the learned mean and step size, with an isotropic
    covariance."""

    name = "cmaes"
    params = (
        ParamSpec("sigma", F, 0.3, 1e-6, 100.0, doc="initial step size"),
        ParamSpec("size", I, 2, 2, 64, doc="parameter vector length (CMA-ES needs >= 2)"),
        ParamSpec("popsize", I, 0, 0, 1000,
                  doc="0 = the CMA-ES default 4 + 3 ln n; values below 2 count as 2"),
        ParamSpec("goal", E, "max", choices=("max", "min")),
        ParamSpec("hold", I, 10, 1, 10000, doc="ticks each candidate is evaluated"),
        ParamSpec("low", F, -1.0),
        ParamSpec("high", F, 1.0),
    )
    inputs = (PortSpec("reward", ()),)
    outputs = (PortSpec("params", None, doc="a vector of size"),)
    registers = (RegisterSpec("mean", ParamKind.FLOATS, "initial / current distribution mean"),
                 RegisterSpec("step", ParamKind.FLOAT, "initial / current overall step size"))
    summary = "CMA-ES (Hansen) ask/tell over a parameter vector, each candidate held for ticks"
    keeps = 'the search distribution (mean, step size, covariance, evolution paths) and the generation under test with the rewards gathered so far (an evaluation may span the end of a trial)'
    afresh = 'nothing'

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"params": (int(params["size"]),)}

    @classmethod
    def cost(cls, params, sizes):
        """The ``cma`` package's state: a few size x size matrices (covariance, its
        eigendecomposition) and the population; an eigendecomposition at the end of a
        generation."""
        d = int(params["size"])
        lam = int(params["popsize"]) or 4 + int(3 * math.log(d))
        return Cost(200_000 + FLOAT_BYTES * (6 * d * d + 4 * lam * d), FLOAT_BYTES * 4 * d * d,
                    1e-3 + 30 * FLOP_SECONDS * d ** 3)

    def reset(self) -> None:
        size = int(self.p["size"])
        lo, hi = _bounds(self.p)
        init = self.initial_registers.get("mean")
        x0 = vector(init) if init else np.full(size, (lo + hi) / 2.0)
        x0 = np.clip(np.concatenate([x0, np.full(max(0, size - x0.size), x0[-1])])[:size], lo, hi)
        self._es: Any = None
        self._x0 = x0
        step = self.initial_registers.get("step")
        self._sigma0 = float(step) if isinstance(step, (int, float)) and not \
            isinstance(step, bool) and 0.0 < step < math.inf else float(self.p["sigma"])
        self._queue: list[np.ndarray] = []
        self._scores: list[float] = []
        self._i = 0
        self._held = _HeldReward()
        self._cand = x0.copy()

    def _randn(self) -> Callable[..., np.ndarray]:
        return _StandardNormal(self.rng)

    def _start(self, x0: np.ndarray) -> None:
        cma = _import_cma()
        lo, hi = _bounds(self.p)
        opts: dict[str, Any] = {"randn": self._randn(), "seed": float("nan"), "verbose": -9,
                                "verb_disp": 0, "verb_log": 0, "verb_time": False}
        if hi > lo:
            opts["bounds"] = [lo, hi]
        if int(self.p["popsize"]) > 0:
            opts["popsize"] = max(2, int(self.p["popsize"]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._es = cma.CMAEvolutionStrategy(list(x0), self._sigma0, opts)
            self._queue = [np.asarray(x, dtype=float) for x in self._es.ask()]
        self._scores, self._i = [], 0
        self._cand = self._queue[0]

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        if self._es is None:
            self._start(self._x0)
        sign = 1.0 if self.p["goal"] == "max" else -1.0
        self._held.credit(inputs.get("reward", math.nan), sign)
        if self._held.n >= int(self.p["hold"]):
            self._scores.append(-self._held.take())  # cma minimises
            self._i += 1
            if self._i >= len(self._queue):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    scores = [min(max(s, -BIG), BIG) for s in self._scores]
                    self._es.tell(self._queue, scores)
                    if self._es.stop():
                        best = self._es.result.xbest
                        self._start(np.asarray(best if best is not None else self._x0))
                    else:
                        self._queue = [np.asarray(x, dtype=float) for x in self._es.ask()]
                        self._scores, self._i = [], 0
            self._cand = self._queue[self._i]
        self._held.emitted = True
        return {"params": shaped(self._cand, False)}

    def learned_registers(self) -> dict[str, Any]:
        """The distribution's mean and overall step size."""
        if self._es is None:
            return {"mean": floats(self._x0), "step": self._sigma0}
        return {"mean": floats(self._es.mean), "step": float(self._es.sigma)}


#: the most states a Q table stores (unseen states beyond it read as zeros)
MAX_STATES = 100_000


class QLearning(AtomType):
    """Tabular Q-learning (Watkins 1989; Sutton & Barto, ch. 6.5) over a state binned per
    component into ``bins`` equal cells of [low, high]: on each tick the reward read is credited
    to the previous (state, action): Q(s,a) += alpha (r + gamma max_a' Q(s',a') - Q(s,a)); the
    next action is epsilon-greedy (ties broken at random from the injected generator). The
    action index a in 0..actions-1 is written as -1 + 2a/(actions-1), ready for a motor atom.
    The Q table is carried by two registers: ``states`` lists the cells of each visited state
    (one number per state component) and ``values`` its Q values (``actions`` per state), in
    the order the states were first visited. The last (state, action), awaiting its reward, is
    transient."""

    name = "q_learning"
    params = (
        ParamSpec("bins", I, 5, 2, 20, doc="cells per state component"),
        ParamSpec("actions", I, 3, 2, 16),
        ParamSpec("alpha", F, 0.1, 0.0, 1.0, doc="learning rate"),
        ParamSpec("gamma", F, 0.9, 0.0, 1.0, doc="discount"),
        ParamSpec("epsilon", F, 0.1, 0.0, 1.0, doc="exploration probability"),
        ParamSpec("low", F, -1.0, doc="state range for binning"),
        ParamSpec("high", F, 1.0),
    )
    inputs = (PortSpec("state", None), PortSpec("reward", ()))
    outputs = (PortSpec("action", (), doc="action index mapped to [-1, 1]"),)
    registers = (RegisterSpec("states", ParamKind.FLOATS, "cells of the visited states, flat"),
                 RegisterSpec("values", ParamKind.FLOATS, "their Q values, actions per state"))
    summary = "tabular epsilon-greedy Q-learning (Watkins 1989) over a binned state"
    keeps = 'the Q table'
    afresh = "the last (state, action) awaiting its reward, and the last state held over NaN: no update links one trial's last tick to the next trial's first"
    transient = ("_prev", "_last_key")

    @classmethod
    def cost(cls, params, sizes):
        """A table row (actions values) per visited state: at most bins^d states, capped."""
        states = min(MAX_STATES, int(params["bins"]) ** min(sizes.get("state", 1), 32))
        row = 200 + FLOAT_BYTES * int(params["actions"]) + 8 * sizes.get("state", 1)
        return Cost(ATOM_BYTES + states * row)

    def reset(self) -> None:
        self._q: dict[tuple[int, ...], np.ndarray] = {}
        self._prev: tuple[tuple[int, ...], int] | None = None
        self._last_key: tuple[int, ...] | None = None
        self._read_table()

    def _read_table(self) -> None:
        """The Q table of the ``states`` and ``values`` registers, when they agree in size."""
        cells = self.initial_registers.get("states") or ()
        values = self.initial_registers.get("values") or ()
        n, bins = int(self.p["actions"]), int(self.p["bins"])
        rows = len(values) // n
        if not rows or len(values) != rows * n or len(cells) % rows or not len(cells):
            return
        d = len(cells) // rows
        for i in range(min(rows, MAX_STATES)):
            key = tuple(int(min(max(c, 0), bins - 1)) for c in cells[i * d:(i + 1) * d])
            row = np.array(values[i * n:(i + 1) * n], dtype=float)
            self._q[key] = np.clip(np.nan_to_num(row), -BIG, BIG)

    def _key(self, raw: Any) -> tuple[int, ...]:
        x = vector(raw, math.nan)
        lo, hi = _bounds(self.p)
        bins = int(self.p["bins"])
        width = (hi - lo) or 1.0
        with np.errstate(invalid="ignore"):
            cells = np.floor((np.clip(x, lo, hi) - lo) / width * bins)
        cells = np.clip(cells, 0, bins - 1)
        if not np.all(np.isfinite(cells)):
            if self._last_key is not None and len(self._last_key) == x.size:
                cells = np.where(np.isfinite(cells), cells, np.array(self._last_key, float))
            cells = np.nan_to_num(cells, nan=bins // 2)
        return tuple(int(c) for c in cells)

    def _row(self, key: tuple[int, ...]) -> np.ndarray:
        row = self._q.get(key)
        if row is None:
            row = np.zeros(int(self.p["actions"]))
            if len(self._q) < MAX_STATES:
                self._q[key] = row
        return row

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        key = self._key(inputs.get("state", math.nan))
        self._last_key = key
        row = self._row(key)
        r = scalar(inputs.get("reward", math.nan), math.nan)
        if self._prev is not None and math.isfinite(r):
            ps, pa = self._prev
            prow = self._row(ps)
            target = r + float(self.p["gamma"]) * float(row.max())
            prow[pa] += float(self.p["alpha"]) * (target - prow[pa])
            prow[pa] = min(max(prow[pa], -BIG), BIG)
        n = int(self.p["actions"])
        if self.rng.random() < float(self.p["epsilon"]):
            a = int(self.rng.integers(n))
        else:
            best = np.flatnonzero(row == row.max())
            a = int(best[0]) if best.size == 1 else int(self.rng.choice(best))
        self._prev = (key, a)
        return {"action": -1.0 + 2.0 * a / (n - 1)}

    def learned_registers(self) -> dict[str, Any]:
        """The Q table (see the class doc)."""
        if not self._q:
            return {}
        d = len(self._last_key if self._last_key is not None else next(iter(self._q)))
        keys = [key for key in self._q if len(key) == d]  # states of the current width
        return {"states": tuple(float(c) for key in keys for c in key),
                "values": tuple(float(v) for key in keys for v in self._q[key])}


OPTIMISER_TYPES = (HillClimber, CMAES, QLearning)
