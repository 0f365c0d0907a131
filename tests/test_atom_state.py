"""Learned state is part of the individual (issue 8, point 5): for every registered atom type,
``set_state(get_state())`` continues exactly as if never interrupted (also across a pickle
round trip and onto an atom built with another seed), taking a state does not perturb the run,
and ``learned_registers()`` are values that print, parse and check as the type's registers and
that a new atom built with them reads back."""
from __future__ import annotations

import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

from molc.api import check
from molc.dsl import nodes as n
from molc.dsl.parser import parse
from molc.dsl.printer import print_module
from molc.stdlib_atoms.contract import AtomType

sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_atoms as T  # noqa: E402  (the registry, fixtures and sample inputs of the contract)

TYPES, ids = T.TYPES, T.ids
#: steps before the state is taken, and after: enough for the windowed atoms to fit (FAST)
BEFORE, AFTER = 70, 50
#: further params of some types, so that their other algorithms are covered too
VARIANTS = [("sensor", {"mode": "zscore"}), ("forward_model", {"algorithm": "lms"}),
            ("hill_climber", {"integer": True, "low": 0.0, "high": 5.0, "size": 2}),
            ("hill_climber", {"size": 3, "p_worse": 0.3}),
            ("oscillator", {"shape": "noise", "size": 2}), ("accumulate", {"op": "path"}),
            ("accumulate", {"op": "variance", "window": 7}), ("select", {"mode": "argmax"}),
            ("mutual_information", {"estimator": "knn"})]
CASES = [pytest.param(cls, {}, id=cls.name) for cls in TYPES] + [
    pytest.param(T.REGISTRY[name], extra, id=name + "-" + "-".join(map(str, extra.values())))
    for name, extra in VARIANTS]


def _make(cls: type[AtomType], extra: dict, seed: int) -> AtomType:
    return T.make(cls, np.random.default_rng(seed), {**T.params_for(cls), **extra})


def _stream(cls: type[AtomType], n: int, seed: int) -> list[dict]:
    """Sample inputs in which every seventh step holds NaN (the atoms' hold-last-value
    state is then exercised too)."""
    stream = T.input_stream(cls, n, seed=seed)
    for i in range(3, n, 7):
        for k in list(stream[i])[:1]:
            v = stream[i][k]
            if isinstance(v, np.ndarray):  # one component lost: the width stays
                v = v.copy()
                v[0] = np.nan
            stream[i][k] = v if isinstance(v, np.ndarray) else float("nan")
    return stream


def _run_split(cls: type[AtomType], extra: dict, seed: int) -> tuple[AtomType, list]:
    """An atom run for BEFORE steps, and the inputs that follow."""
    stream = _stream(cls, BEFORE + AFTER, seed)
    atom = _make(cls, extra, seed + 100)
    T.run(atom, stream[:BEFORE])
    return atom, stream[BEFORE:]


def _identical(x: dict | None, y: dict | None) -> bool:
    """The same outputs bit for bit: the same ports, value types, shapes and bytes."""
    if x is None or y is None:
        return x is y
    return set(x) == set(y) and all(
        type(x[k]) is type(y[k]) and np.shape(x[k]) == np.shape(y[k])
        and np.asarray(x[k], dtype=float).tobytes() == np.asarray(y[k], dtype=float).tobytes()
        for k in x)


def _same_runs(a: list, b: list) -> bool:
    return len(a) == len(b) and all(_identical(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize(("cls", "extra"), CASES)
def test_set_state_continues_exactly(cls: type[AtomType], extra: dict) -> None:
    atom, rest = _run_split(cls, extra, seed=11)
    state = pickle.loads(pickle.dumps(atom.get_state()))
    restored = _make(cls, extra, 999)  # another seed: the state carries its generator's
    T.run(restored, _stream(cls, 5, seed=12))  # and some history of its own, overwritten
    restored.set_state(state)
    a = T.run(atom, rest, t0=BEFORE)
    b = T.run(restored, rest, t0=BEFORE)
    assert _same_runs(a, b)
    assert T.same(atom.learned_registers() or None, restored.learned_registers() or None)


@pytest.mark.parametrize(("cls", "extra"), CASES)
def test_taking_a_state_does_not_perturb_the_run(cls: type[AtomType], extra: dict) -> None:
    stream = _stream(cls, BEFORE + AFTER, seed=13)
    plain = T.run(_make(cls, extra, 14), stream)
    watched = _make(cls, extra, 14)
    outs = []
    for i, inp in enumerate(stream):
        watched.get_state()
        outs.append(watched.step(inp, 0.01 * i))
    assert _same_runs(plain, outs)


@pytest.mark.parametrize(("cls", "extra"), CASES)
def test_a_taken_state_is_independent_of_the_atom(cls: type[AtomType], extra: dict) -> None:
    atom, rest = _run_split(cls, extra, seed=15)
    state = atom.get_state()
    frozen = pickle.dumps(state)
    T.run(atom, rest, t0=BEFORE)  # the atom goes on learning; the state must not follow it
    assert pickle.dumps(state) == frozen
    one, two = _make(cls, extra, 1), _make(cls, extra, 2)
    one.set_state(state)
    T.run(one, rest, t0=BEFORE)  # setting a state copies it: a second atom starts from it too
    two.set_state(state)
    assert pickle.dumps(state) == frozen
    again = _make(cls, extra, 3)
    again.set_state(pickle.loads(frozen))
    assert _same_runs(T.run(two, rest, t0=BEFORE), T.run(again, rest, t0=BEFORE))


DETERMINISTIC = [c for c in CASES if c.values[0].deterministic]


def _without_generator(state: dict) -> bytes:
    return pickle.dumps({k: v for k, v in state.items() if k != "rng"})


@pytest.mark.parametrize(("cls", "extra"), DETERMINISTIC)
def test_a_deterministic_type_steps_alike_whatever_its_generator(cls: type[AtomType],
                                                                extra: dict) -> None:
    """``AtomType.deterministic``: what the deferred games' twins rest on. Two atoms built
    alike on different seeds, given the same inputs, give the same outputs and end in the same
    state; neither draws from its generator; and ``reset`` after any history gives the state
    a fresh atom has."""
    stream = _stream(cls, BEFORE + AFTER, seed=17)
    one, two = _make(cls, extra, 1), _make(cls, extra, 2)
    fresh = _without_generator(one.get_state())
    drawn = two.rng.bit_generator.state
    assert _same_runs(T.run(one, stream), T.run(two, stream))
    assert _without_generator(one.get_state()) == _without_generator(two.get_state())
    assert two.rng.bit_generator.state == drawn
    one.reset()
    assert _without_generator(one.get_state()) == fresh


def test_deterministic_types_are_the_ones_that_say_so() -> None:
    """The deferred games' twins need a type's word: a type whose steps draw from the
    generator (an oscillator's noise) must not give it."""
    assert {c.values[0].name for c in DETERMINISTIC} >= {"accumulate", "learning_progress",
                                                         "compression_progress", "expr"}
    assert not T.REGISTRY["oscillator"].deterministic
    assert not AtomType.deterministic


def test_a_state_of_another_type_is_refused() -> None:
    sensor = T.make(T.REGISTRY["sensor"], np.random.default_rng(0))
    delay = T.make(T.REGISTRY["delay"], np.random.default_rng(0))
    with pytest.raises(ValueError, match="not a state of a `delay` atom"):
        delay.set_state(sensor.get_state())
    with pytest.raises(ValueError):
        delay.set_state({"weights": [1.0]})


# ---------------------------------------------------------------- registers in text

def _module_with_registers(cls: type[AtomType], params: dict, regs: dict) -> n.Module:
    """A one-atom molecule of ``cls`` with ``params``, holding ``regs`` as ``reg`` lines."""
    params = tuple(n.Param(k, n.to_literal(v)) for k, v in params.items())
    transfer: n.Transfer = n.ExprTransfer(n.Num(1.0)) if cls.name == "expr" else \
        n.TypedTransfer(cls.name, params)
    atom = n.Atom("a", transfer, outputs=(n.Output("value", "a/value"),) if cls.name == "expr"
                  else (), registers=tuple(n.Register(k, n.to_literal(v)) for k, v in regs.items()))
    kind = "game" if "actor" not in cls.roles else "actor"
    return n.Module((n.Molecule(kind, "m", (atom,)),))


@pytest.mark.parametrize(("cls", "extra"), CASES)
def test_learned_registers_print_parse_check_and_read_back(cls: type[AtomType],
                                                          extra: dict) -> None:
    atom, rest = _run_split(cls, extra, seed=17)
    regs = atom.learned_registers()
    for name, v in regs.items():
        assert cls.name == "expr" or cls.register_spec(name) is not None, name
        flat = np.asarray(v, dtype=float)  # numbers and lists of numbers only
        assert np.all(np.isfinite(flat))
    module = _module_with_registers(cls, atom.p, regs)
    back = parse(print_module(module))
    assert back == module
    about_registers = [d for d in check(back) if d.code in ("E0119", "E0104", "E0105")]
    assert about_registers == []
    given = {r.name: n.from_literal(r.value) for r in back.molecules[0].atoms[0].registers}
    kw = {"evaluate": T.evaluate} if cls.name == "expr" else {}
    fresh = cls(atom.p, np.random.default_rng(5), T.context_for(cls), given, **kw)
    assert T.same(fresh.learned_registers() or None, regs or None)  # read back, unchanged
    T.check_finite(T.run(fresh, rest, t0=BEFORE))  # and it goes on learning from there


# ---------------------------------------------------------------- what the registers restore

def _from_registers(atom: AtomType, seed: int = 5) -> AtomType:
    """A new atom of the same type and params, built with ``atom``'s learned registers."""
    cls = type(atom)
    kw = {"evaluate": T.evaluate} if cls.name == "expr" else {}
    return cls(atom.p, np.random.default_rng(seed), T.context_for(cls),
               atom.learned_registers(), **kw)


@pytest.mark.parametrize(("name", "extra", "exact"), [
    ("network", {}, AFTER), ("sensor", {"mode": "zscore"}, AFTER),
    # the windowed learners until their next refit, which sees a buffer filled afresh
    ("kmeans", {}, 1), ("pca", {}, 1), ("ica", {}, 1), ("gaussian_mixture", {}, 1)])
def test_registers_restore_what_was_learned(name: str, extra: dict, exact: int) -> None:
    cls = T.REGISTRY[name]
    stream = T.input_stream(cls, BEFORE + AFTER, seed=21)
    atom = _make(cls, extra, 22)
    T.run(atom, stream[:BEFORE])
    assert atom.learned_registers()
    restored = _from_registers(atom)
    a = T.run(atom, stream[BEFORE:BEFORE + exact], t0=BEFORE)
    b = T.run(restored, stream[BEFORE:BEFORE + exact], t0=BEFORE)
    assert _same_runs(a, b)
    untrained = T.run(_make(cls, extra, 23), stream[BEFORE:BEFORE + exact], t0=BEFORE)
    assert not _same_runs(a, untrained)  # so the registers carried something


def test_a_forward_model_from_its_registers_predicts_at_once() -> None:
    cls = T.REGISTRY["forward_model"]
    rng = np.random.default_rng(0)
    A = np.array([[0.9, 0.2], [-0.1, 0.8]])
    B = np.array([0.5, -0.3])

    def steps(model: AtomType, n: int, s: np.ndarray) -> list[float]:
        errors = []
        for _ in range(n):
            u = float(rng.normal())
            out = model.step({"state": s, "command": u}, 0.0)
            s = A @ s + B * u + 0.01 * rng.normal(size=2)
            errors.append(float(np.sum((out["prediction"] - s) ** 2)))
        return errors

    learnt = T.make(cls, np.random.default_rng(1))
    steps(learnt, 300, np.zeros(2))
    regs = learnt.learned_registers()
    assert len(regs["weights"]) == 2 * 4 and len(regs["covariance"]) == 4 * 4
    restored, fresh = _from_registers(learnt), T.make(cls, np.random.default_rng(1))
    s0 = np.array([0.3, -0.2])
    assert np.mean(steps(restored, 5, s0)) < 0.01 * np.mean(steps(fresh, 5, s0))


def test_a_hill_climber_from_its_registers_starts_at_the_incumbent() -> None:
    cls = T.REGISTRY["hill_climber"]
    climber = T.make(cls, np.random.default_rng(3), cls.with_defaults({"size": 3, "hold": 1}))
    target = np.array([0.5, -0.25, 0.1])
    x = climber.step({}, 0.0)["params"]
    for i in range(300):
        x = climber.step({"reward": -float(np.sum((x - target) ** 2))}, 0.01 * i)["params"]
    best = climber.learned_registers()["best"]
    assert np.allclose(best, target, atol=0.1)
    again = _from_registers(climber)
    assert tuple(again.step({}, 0.0)["params"]) == best
    # an older molecule's `params` register is still a start point; `best` overrides it
    start = cls(climber.p, np.random.default_rng(4), registers={"params": (0.1, 0.2, 0.3)})
    assert start.candidate() == (0.1, 0.2, 0.3)
    both = cls(climber.p, np.random.default_rng(4),
               registers={"params": (0.1, 0.2, 0.3), "best": best})
    assert both.candidate() == best


def test_a_q_table_from_its_registers_acts_greedily_the_same() -> None:
    cls = T.REGISTRY["q_learning"]
    params = cls.with_defaults({"epsilon": 0.3, "actions": 4, "bins": 4})
    agent = T.make(cls, np.random.default_rng(8), params)
    rng = np.random.default_rng(9)
    for i in range(500):
        s = rng.uniform(-1, 1, 2)
        agent.step({"state": s, "reward": float(-abs(s[0]))}, 0.01 * i)
    regs = agent.learned_registers()
    assert len(regs["values"]) == 4 * len(regs["states"]) // 2 > 0
    greedy = cls(dict(params, epsilon=0.0), np.random.default_rng(1), registers=regs)
    original = cls(dict(params, epsilon=0.0), np.random.default_rng(1))
    original.set_state(agent.get_state())
    original.p["epsilon"] = 0.0  # the same table, without exploration
    assert T.same(greedy.learned_registers(), regs)
    probes = [{"state": rng.uniform(-1, 1, 2), "reward": float("nan")} for _ in range(40)]
    assert _same_runs(T.run(greedy, probes), T.run(original, probes))


def test_cmaes_from_its_registers_resumes_at_the_learned_mean_and_step() -> None:
    cls = T.REGISTRY["cmaes"]
    params = cls.with_defaults({"size": 3, "hold": 1, "goal": "min"})
    es = T.make(cls, np.random.default_rng(0), params)
    target = np.array([0.3, -0.5, 0.1])
    x = es.step({}, 0.0)["params"]
    for i in range(600):
        x = es.step({"reward": float(np.sum((x - target) ** 2))}, 0.01 * i)["params"]
    regs = es.learned_registers()
    assert np.allclose(regs["mean"], target, atol=0.05) and regs["step"] < params["sigma"]
    again = _from_registers(es)
    candidates = np.array([again.step({"reward": 0.0}, 0.0)["params"] for _ in range(30)])
    assert np.all(np.abs(candidates - target) < 10 * regs["step"] + 0.05)
