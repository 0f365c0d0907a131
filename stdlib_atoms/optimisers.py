"""Optimiser atoms."""
from __future__ import annotations

from .contract import AtomType, ParamKind, ParamSpec, PortSpec, RegisterSpec

F, I, B, E = ParamKind.FLOAT, ParamKind.INT, ParamKind.BOOL, ParamKind.ENUM


class HillClimber(AtomType):
    """Stochastic hill climber."""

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
    )
    inputs = (PortSpec("reward", ()),)
    outputs = (PortSpec("params", None, doc="scalar for size 1, else a vector of size"),)
    registers = (RegisterSpec("params", ParamKind.FLOATS, "the candidate being evaluated"),
                 RegisterSpec("best", ParamKind.FLOATS, "the best parameters so far"))
    summary = "(1+1) stochastic hill climbing on a parameter vector, reward held over ticks"


class CMAES(AtomType):
    """CMA-ES."""

    name = "cmaes"
    params = (
        ParamSpec("sigma", F, 0.3, 1e-6, 100.0, doc="initial step size"),
        ParamSpec("size", I, 2, 2, 64),
        ParamSpec("popsize", I, 0, 0, 1000, doc="0 = CMA-ES default 4 + 3 ln n"),
        ParamSpec("goal", E, "max", choices=("max", "min")),
        ParamSpec("hold", I, 10, 1, 10000),
        ParamSpec("low", F, -1.0),
        ParamSpec("high", F, 1.0),
    )
    inputs = (PortSpec("reward", ()),)
    outputs = (PortSpec("params", None, doc="a vector of size"),)
    registers = (RegisterSpec("mean", ParamKind.FLOATS, "initial / current distribution mean"),)
    summary = "CMA-ES (Hansen) ask/tell over a parameter vector, each candidate held for ticks"


class QLearning(AtomType):
    """Tabular Q-learning."""

    name = "q_learning"
    params = (
        ParamSpec("bins", I, 5, 2, 20),
        ParamSpec("actions", I, 3, 2, 16),
        ParamSpec("alpha", F, 0.1, 0.0, 1.0),
        ParamSpec("gamma", F, 0.9, 0.0, 1.0),
        ParamSpec("epsilon", F, 0.1, 0.0, 1.0),
        ParamSpec("low", F, -1.0, doc="state range for binning"),
        ParamSpec("high", F, 1.0),
    )
    inputs = (PortSpec("state", None), PortSpec("reward", ()))
    outputs = (PortSpec("action", (), doc="action index mapped to [-1, 1]"),)
    summary = "tabular epsilon-greedy Q-learning (Watkins 1989) over a binned state"


OPTIMISER_TYPES = (HillClimber, CMAES, QLearning)
