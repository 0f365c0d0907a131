"""The fitness assessment of a population (issue 10, items 2 and 9): units of memory-connected
molecules, their trials and stopping rules, and the process pool (identity for any number of
workers, faults that stay in their unit, a worker killed mid-assessment). On the planar arm."""
from __future__ import annotations

import hashlib
import logging
import multiprocessing
import os
import pickle
import signal
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from molc.api import load_strict
from molc.dsl import nodes
from molc.dsl.mutate import Env, mutate
from molc.dsl.printer import print_module
from molc.evolve import assess as A
from molc.evolve.assess import Settings, Unit, UnitResult, assess, units
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.runtime import Runner
from molc.stdlib_atoms import standard_registry

REGISTRY = standard_registry(plugins=False)
ARM = get_body_spec("arm")

#: a hill climber driving the elbow (its game: the elbow angle, a sense key), a molecule that
#: reads its error (so the two are one unit), an LTM molecule whose climber the error drives
#: (observed by a game), a game on the error
REACH = """language 1
actor reach {
  meta {
    id = "reach-0000"
  }
  atom err = expr (s - 0.5) ** 2 {
    in s <- sense/Elbow
    out value -> reach/err
  }
  atom climb = hill_climber(sigma=0.3, goal=min, hold=5) {
    in reward <- reach/err
    out params -> reach/command
  }
  atom drive = motor(joints=[Elbow]) {
    in command <- reach/command
  }
}
actor keep frozen {
  atom twice = expr s * 2 {
    in s <- sense/Shoulder
    out value -> keep/x
  }
  atom climb = hill_climber(sigma=0.3, goal=min, hold=5) {
    in reward <- reach/err
    out params -> keep/y
  }
}
game near {
  atom total = accumulate(op=mean) {
    in x <- sense/Elbow
    out value -> near/mean
  }
  fitness max <- near/mean
}
game kept {
  atom total = accumulate(op=mean) {
    in x <- keep/y
    out value -> kept/mean
  }
  fitness max <- kept/mean
}
game small_err {
  atom total = accumulate(op=mean) {
    in x <- reach/err
    out value -> small_err/mean
  }
  fitness min <- small_err/mean
}
"""

#: reads reach's error: one unit with it (and with every copy made while it reads reach's key)
FOLLOW = """actor follow {
  atom look = sensor(mode=raw) {
    in x <- sense/Shoulder
    out value -> follow/s
  }
  atom mix = expr e + s {
    in e <- reach/err
    in s <- follow/s
    out value -> follow/cmd
  }
  atom drive = motor(joints=[Shoulder]) {
    in command <- follow/cmd
  }
}
"""
REACH = REACH.replace("actor keep frozen", FOLLOW + "actor keep frozen", 1)

#: an actor whose atom `g` doubles a vector every tick: faulted by the width cap at tick 16
BOOM = """actor boom {
  atom go = expr t {
    in t <- sense/time
    out value -> boom/t
  }
  atom g = expr [b, b] {
    in a <- boom/t
    in b <- boom/g
    out value -> boom/g
  }
  atom drive = motor(joints=[Pan]) {
    in command <- boom/t
  }
}
"""


def _settings(**kw) -> Settings:
    return Settings(**{"body": "arm", "body_options": {}, "seconds": 0.5, "max_trials": 4, **kw})


def _population(duplicates: int = 3, extra: str = "", seed: int = 0,
                follow_first: bool = False) -> nodes.Module:
    """REACH with ``duplicates`` M-type copies of `reach` made by the operators, then `follow`
    (or, ``follow_first``, before them: it then reads them all) and ``extra`` added."""
    text = REACH if follow_first else REACH.replace(FOLLOW, "", 1)
    module = load_strict(text, body="arm", registry=REGISTRY).module
    env, rng = Env(REGISTRY, ARM), np.random.default_rng(seed)
    for _ in range(duplicates):
        module = mutate(module, rng, "duplicate", env, molecule="reach").module
    added = extra if follow_first else FOLLOW + extra
    text = print_module(module).replace("actor keep frozen", added + "actor keep frozen", 1)
    return load_strict(text, body="arm", registry=REGISTRY).module


def _run(module: nodes.Module, settings: Settings | None = None, states=None, seed: int = 11,
         workers: int = 1, **kw) -> tuple[list[Unit], list[UnitResult]]:
    us = units(module, REGISTRY, ARM)
    return us, assess(print_module(module), us, states or {}, settings or _settings(), seed,
                      workers, **kw)


def _bytes(results) -> bytes:
    return pickle.dumps(results, protocol=5)


# ---------------------------------------------------------------- units

PARTITION = """language 1
actor a {
  meta {
    id = "a-1"
  }
  atom x = expr s {
    in s <- sense/Elbow
    out value -> a/x
  }
}
actor b {
  atom y = expr u + 1 {
    in u <- a/x
    out value -> b/y
  }
  atom drive = motor(joints=[Elbow]) {
    in command <- b/y
  }
}
actor c {
  atom z = expr s {
    in s <- sense/Elbow
    out value -> c/z
  }
  atom drive = motor(joints=[Elbow]) {
    in command <- c/z
  }
}
actor d {
  atom w = expr v {
    in v <- relay/out
    out value -> d/w
  }
}
actor e {
  atom q = expr s {
    in s <- sense/Shoulder
    out value -> e/q
  }
}
actor relay frozen {
  atom r = expr q {
    in q <- e/q
    out value -> relay/out
  }
}
actor f {
  atom k = expr s {
    in s <- sense/Pan
    out value -> f/k
  }
}
game g {
  atom t = expr x + y + z {
    in x <- a/x
    in y <- c/z
    in z <- f/k
    out value -> g/t
  }
  fitness max <- g/t
}
"""


def test_units_partition_the_actors_by_memory_connection() -> None:
    module = load_strict(PARTITION, body="arm", registry=REGISTRY).module
    got = units(module, REGISTRY, ARM)
    # a-b: b reads a's key; d-e: through the frozen relay; c and f share only body keys and a
    # game that reads both; the frozen relay and the game are in no unit
    assert sorted(u.molecules for u in got) == [("a", "b"), ("c",), ("d", "e"), ("f",)]
    assert [u.key for u in got] == sorted(u.key for u in got)
    ab = next(u for u in got if u.molecules == ("a", "b"))
    h = hashlib.blake2b(digest_size=8)
    for i in sorted(["a-1", "b"]):  # `meta id`, or the name without one
        h.update(i.encode() + b"\0")
    assert ab.key == h.hexdigest() and len(ab.key) == 16
    # the key follows the ids, not the order of the molecules in the module
    flipped = nodes.replace(module, molecules=tuple(reversed(module.molecules)))
    assert {u.key: set(u.molecules) for u in units(flipped, REGISTRY, ARM)} == \
        {u.key: set(u.molecules) for u in got}


def test_duplicates_are_units_of_their_own() -> None:
    module = _population()
    got = units(module, REGISTRY, ARM)
    names = [m.name for m in module.molecules if m.kind == "actor" and "frozen" not in m.tags]
    assert sorted(n for u in got for n in u.molecules) == sorted(names)
    assert ("reach", "follow") in [u.molecules for u in got]
    assert "keep" not in {n for u in got for n in u.molecules}
    assert len(got) == 4  # copies write renamed keys: disconnected from their parent
    # copies made while `follow` reads reach's key: follow reads theirs too (the operator wires
    # every reader to the copy), so all are one unit
    joined = units(_population(follow_first=True), REGISTRY, ARM)
    assert [sorted(u.molecules) for u in joined] == [sorted(names)]


# ---------------------------------------------------------------- the Runner option

def test_runner_initiators_limit_which_molecules_start_trials() -> None:
    from molc.api import build
    module = load_strict(REACH, body="arm", registry=REGISTRY).module
    program = build(module, ARM, REGISTRY)
    body = make_body("arm")
    try:
        free = Runner(program, body, seed=1)
        assert free.initiators is None
        assert [t.molecule for t in free.run(3, 0.1)] == ["reach", "follow", "keep"]
        only = Runner(program, body, seed=1, initiators=["follow"])
        assert only.initiators == frozenset({"follow"})
        assert [t.molecule for t in only.run(2, 0.1)] == ["follow", "follow"]
        only.initiators = ("reach", "keep")  # may change between trials
        assert [t.molecule for t in only.run(2, 0.1)] == ["reach", "keep"]
        with pytest.raises(ValueError, match="near"):
            Runner(program, body, initiators=["near"])  # a game, not an actor molecule
        with pytest.raises(TypeError):
            Runner(program, body, initiators="reach")
    finally:
        body.close()


def test_runner_sets_a_state_inside_the_fault_boundary() -> None:
    from molc.api import build
    program = build(load_strict(REACH, body="arm", registry=REGISTRY).module, ARM, REGISTRY)
    body = make_body("arm")
    try:
        a = Runner(program, body, seed=1)
        a.run(2, 0.2)
        state = a.atom_state("reach.climb")
        b = Runner(program, body, seed=1)
        assert b.set_atom_state("reach.climb", state)
        assert pickle.dumps(b.atom_state("reach.climb")) == pickle.dumps(state)
        assert not b.set_atom_state("reach.err", state)  # a hill climber's state on an expr
        (fault,) = b.faults
        assert (fault.atom, fault.molecule) == ("err", "reach")
        assert "set_state raised ValueError" in fault.message
        assert not b.set_atom_state("reach.err", state)  # disabled: not set again
        assert len(b.faults) == 1
    finally:
        body.close()


# ---------------------------------------------------------------- one unit: stopping

def _taken(result: UnitResult) -> dict[str, int]:
    out: dict[str, int] = {}
    for t in result.trials:
        out[t.molecule] = out.get(t.molecule, 0) + 1
    return out


def test_a_unit_stops_when_every_molecule_is_stable() -> None:
    module = load_strict(REACH, body="arm", registry=REGISTRY).module
    # any standard error is small enough: stable as soon as min_trials scores are in
    (result,) = _run(module, _settings(min_trials=3, max_trials=8, rel_sem=1e9))[1]
    assert _taken(result) == {"reach": 3, "follow": 3}
    assert result.stable == {"reach": True, "follow": True} and not result.budget_hit
    assert set(result.scores) == {"reach", "follow"}
    assert set(result.scores["reach"]) == {"near", "kept", "small_err"}
    assert all(len(v) == 3 for v in result.scores["reach"].values())


def test_a_unit_stops_at_max_trials_or_its_budget_share() -> None:
    module = _population(duplicates=2)
    us = units(module, REGISTRY, ARM)
    total = sum(len(u.molecules) for u in us)
    never = dict(rel_sem=0.0, min_trials=2, max_trials=6)  # noisy scores: never stable
    _, results = _run(module, _settings(**never))
    for u, r in zip(us, results):
        assert _taken(r) == dict.fromkeys(u.molecules, 6)
        assert r.budget_hit and not any(r.stable.values())
    # a budget of 4 trials per molecule, shared by size
    _, results = _run(module, _settings(budget=4 * total, **never))
    for u, r in zip(us, results):
        assert _taken(r) == dict.fromkeys(u.molecules, 4) and r.budget_hit
    # a budget smaller than min_trials per molecule still gives each min_trials
    _, results = _run(module, _settings(budget=1, **never))
    for u, r in zip(us, results):
        assert _taken(r) == dict.fromkeys(u.molecules, 2) and r.budget_hit


def test_a_molecule_without_a_live_initiator_takes_no_trials() -> None:
    module = load_strict(REACH, body="arm", registry=REGISTRY).module
    # a state the initiator `look` refuses (a hill climber's, on a sensor): it is faulted
    # before the first trial, so `follow` can start none; `reach` goes on alone
    donor = _run(module, _settings(min_trials=1, max_trials=1))[1][0] \
        .states["reach"]["atoms"]["climb"]
    states = {"follow": {"atoms": {"look": donor}, "strengths": {}}}
    (result,) = _run(module, _settings(min_trials=2, max_trials=3, rel_sem=0.0), states)[1]
    assert _taken(result) == {"reach": 3}
    assert [(f.molecule, f.atom) for f in result.faults][:1] == [("follow", "look")]
    assert "set_state raised" in result.faults[0].message
    assert result.stable == {"reach": False, "follow": False}
    assert result.budget_hit  # reach wanted more; follow could not take any
    assert "look" not in result.states["follow"]["atoms"]  # a faulted atom has no state


def test_a_state_naming_an_atom_the_molecule_lacks_is_refused() -> None:
    module = load_strict(REACH, body="arm", registry=REGISTRY).module
    with pytest.raises(ValueError, match="`reach` names atom `nope`"):
        _run(module, states={"reach": {"atoms": {"nope": {}}, "strengths": {}}})


def test_learned_states_continue_and_frozen_states_are_set() -> None:
    module = load_strict(REACH, body="arm", registry=REGISTRY).module
    (first,) = _run(module)[1]
    climb = first.states["reach"]["atoms"]["climb"]
    assert set(first.states) == {"reach", "follow"}  # the unit's molecules only
    assert set(first.states["reach"]["atoms"]) == {"err", "climb", "drive"}
    # the state set is the state the unit starts from: a unit with the state taken after
    # generation 1 differs from a fresh one, and gives the same result every time
    (fresh,) = _run(module, seed=12)[1]
    (cont,) = _run(module, seed=12, states=first.states)[1]
    assert _bytes(cont.scores) != _bytes(fresh.scores)
    assert _bytes(_run(module, seed=12, states=first.states)[1]) == _bytes([cont])
    # an LTM molecule's state is set at the start of every unit: `keep`'s climber (driven by
    # reach's error in reach's trials) starts where reach's climber was, and game `kept`,
    # which observes it, scores otherwise; the games that do not see it score the same
    keep = {"keep": {"atoms": {"climb": climb}, "strengths": {}}}
    every = _settings(rel_sem=0.0)  # the same number of trials either way
    (cont,) = _run(module, every, seed=12, states=first.states)[1]
    (frozen,) = _run(module, every, seed=12, states={**first.states, **keep})[1]
    assert frozen.scores["reach"]["kept"] != cont.scores["reach"]["kept"]
    assert frozen.scores["reach"]["near"] == cont.scores["reach"]["near"]
    assert "keep" not in frozen.states


def test_strengths_follow_the_sources_an_input_still_has() -> None:
    from molc.api import build
    env = Env(REGISTRY, ARM)
    module = load_strict(REACH, body="arm", registry=REGISTRY).module
    module = mutate(module, np.random.default_rng(3), "atom_copy", env, molecule="reach",
                    atom="err").module  # `climb` now reads `reach/err` or the copy's key
    program = build(module, ARM, REGISTRY)
    (competing,) = [a for a in program.atoms if a.molecule == "reach"
                    and any(ci.competing for ci in a.inputs)]
    (ci,) = [ci for ci in competing.inputs if ci.competing]
    body = make_body("arm")
    try:
        r = Runner(program, body, seed=1)
        exact = {ci.name: dict(zip(ci.keys, (0.25, 0.75)))}
        A._set_state(r, "reach", {"atoms": {}, "strengths": {competing.name: exact}})
        assert r.strengths(competing.id) == exact
        # a source the state does not know starts at its written strength, then all are
        # normalised; a source the input no longer has is ignored
        partial = {ci.name: {ci.keys[0]: 3.0, "gone/key": 5.0}}
        A._set_state(r, "reach", {"atoms": {}, "strengths": {competing.name: partial}})
        w = r.strengths(competing.id)[ci.name]
        assert list(w) == list(ci.keys) and abs(sum(w.values()) - 1.0) < 1e-12
        assert w[ci.keys[0]] == pytest.approx(3.0 / (3.0 + ci.strengths[1]))
    finally:
        body.close()


# ---------------------------------------------------------------- faults and the pool

def test_a_faulty_atom_is_a_fault_of_its_unit_only() -> None:
    clean = _population()
    faulty = _population(extra=BOOM)
    us_clean, base = _run(clean)
    us, got = _run(faulty)
    by_key = dict(zip([u.key for u in us], got))
    (boom,) = [r for u, r in zip(us, got) if u.molecules == ("boom",)]
    assert [(f.molecule, f.atom, f.tick) for f in boom.faults] == [("boom", "g", 16)]
    assert "width cap" in boom.faults[0].message
    assert _taken(boom) == {"boom": 3} and boom.stable == {"boom": True}  # the elbow stays
    assert "g" not in boom.states["boom"]["atoms"]
    # every other unit: the same result, byte for byte, as without the faulty molecule
    assert [u.key for u in us_clean] == [u.key for u in us if u.molecules != ("boom",)]
    assert _bytes([by_key[u.key] for u in us_clean]) == _bytes(base)


@pytest.mark.slow
def test_results_are_the_same_for_one_two_and_three_workers() -> None:
    module = _population(extra=BOOM)
    first = _run(module)[1]
    states = {m: st for r in first for m, st in r.states.items()}
    states["keep"] = {"atoms": {"climb": states["reach"]["atoms"]["climb"]}, "strengths": {}}
    us, one = _run(module, states=states)
    assert len(us) >= 4
    calls: list[int] = []
    _, two = _run(module, states=states, workers=2, progress=calls.append)
    # three workers, on a pool kept across calls (generations): the second call's workers
    # already ran other units (and hold their programs and bodies), in another order
    with A.Pool(3) as pool:
        other = pool.assess(print_module(module), us, {}, _settings(), 11)
        three = assess(print_module(module), us[::-1], states, _settings(), 11, pool=pool)[::-1]
    assert _bytes(one) == _bytes(two) == _bytes(three)
    assert _bytes(other) == _bytes(first)  # fresh states: the first generation again
    assert sum(calls) == sum(len(r.trials) for r in one)  # progress: every trial, once
    assert [r.key for r in one] == [u.key for u in us]
    assert any(r.faults for r in two)  # the fault came back from a worker, which lived on


@pytest.mark.slow
def test_a_unit_in_a_worker_equals_the_unit_in_process() -> None:
    module = _population(duplicates=1)
    us = units(module, REGISTRY, ARM)
    jobs = A._jobs(print_module(module), us, {}, _settings(), 5)
    worker = A._Worker()
    try:
        here = [A._run_unit(job, worker) for job in jobs]
    finally:
        worker.close()
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                             initializer=A._init_worker) as pool:
        # one worker, its program and body reused from one unit to the next
        there = [r for r, _ in pool.map(A._pool_job, jobs[::-1])][::-1]
    assert [_bytes(r) for r in there] == [_bytes(r) for r in here]


@pytest.mark.slow
def test_a_worker_killed_mid_assessment_changes_nothing(caplog) -> None:
    module = _population(duplicates=5)
    settings = _settings(seconds=1.0, max_trials=6, rel_sem=0.0)
    us, undisturbed = _run(module, settings)
    assert len(us) >= 4
    killed: list[int] = []

    def kill_one(n: int) -> None:  # after the first unit came back, a worker dies
        if not killed:
            child = multiprocessing.active_children()[0]
            os.kill(child.pid, signal.SIGKILL)
            killed.append(child.pid)

    with caplog.at_level(logging.WARNING, logger="molc.evolve.assess"):
        _, got = _run(module, settings, workers=2, progress=kill_one)
    assert killed and "a worker died" in caplog.text
    assert _bytes(got) == _bytes(undisturbed)


@pytest.mark.slow
def test_workers_that_keep_dying_end_in_an_assess_error() -> None:
    import threading
    module = _population(duplicates=1)
    stop = threading.Event()

    def killer() -> None:  # every worker dies as soon as it is seen
        while not stop.is_set():
            for child in multiprocessing.active_children():
                try:
                    os.kill(child.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            stop.wait(0.01)

    thread = threading.Thread(target=killer)
    thread.start()
    try:  # units of many long trials: none can finish before the killer sees its worker
        with pytest.raises(A.AssessError, match=f"died {A.ATTEMPTS} times"):
            _run(module, _settings(seconds=600.0, min_trials=8, max_trials=8), workers=2)
    finally:
        stop.set()
        thread.join()


def test_settings_and_workers_are_checked() -> None:
    for bad in ({"seconds": 0}, {"min_trials": 0}, {"max_trials": 2, "min_trials": 3},
                {"budget": -1}, {"runner": {"initiators": ["x"]}}):
        with pytest.raises(ValueError):
            Settings(**bad)
    module = load_strict(REACH, body="arm", registry=REGISTRY).module
    with pytest.raises(ValueError, match="workers"):
        _run(module, workers=0)


def test_the_callers_parse_gives_the_same_results_and_is_checked() -> None:
    """``parsed`` (the text as the caller parsed it) spares the workers the parse, not the
    check: the results are byte for byte those of the text alone, and a tree with an error is
    refused as the text would be."""
    from molc.api import MolError, parse
    module = _population(duplicates=1)
    text = print_module(module)
    us = units(module, REGISTRY, ARM)
    plain = assess(text, us, {}, _settings(), 5)
    given = assess(text, us, {}, _settings(), 5, parsed=parse(text, "<population>"))
    assert _bytes(given) == _bytes(plain)
    # the tree given is what runs (a caller must give the text's own)
    other = parse(text.replace("sigma=0.3", "sigma=0.05"), "<population>")
    assert _bytes(assess(text, us, {}, _settings(), 5, parsed=other)) != _bytes(plain)
    wrong = text.replace("in s <- sense/Elbow", "in s <- sense/Nowhere", 1)
    assert wrong != text
    with pytest.raises(MolError, match="Nowhere"):
        assess(wrong, us, {}, _settings(), 5, parsed=parse(wrong, "<population>"))


@pytest.mark.slow
def test_the_callers_parse_reaches_the_pool_workers() -> None:
    from molc.api import parse
    module = _population(duplicates=2)
    text = print_module(module)
    us = units(module, REGISTRY, ARM)
    plain = assess(text, us, {}, _settings(), 7)
    with A.Pool(2) as pool:
        given = pool.assess(text, us, {}, _settings(), 7, parsed=parse(text, "<population>"))
        # what each unit cost its worker, per molecule: the next call's order (not its results)
        assert set(pool.costs.last) == {m for u in us for m in u.molecules}
        assert all(c > 0 for c in pool.costs.last.values())
        again = pool.assess(text, us, {}, _settings(), 7)
    assert _bytes(given) == _bytes(plain) == _bytes(again)


def test_units_are_sent_longest_first_by_last_calls_cost() -> None:
    """Without a cost seen, by trial share (then unit order); then by the CPU the molecules
    took last call, a molecule not seen at the mean of those seen."""
    def job(name: str, share: int, *mols: str) -> A._Job:
        return A._Job("", None, Unit(name, mols), {}, _settings(), 0, share)
    jobs = [job("u0", 3, "a"), job("u1", 6, "b"), job("u2", 3, "c", "d"), job("u3", 6, "e")]
    costs = A.UnitCosts()
    assert costs.order(jobs, [0, 1, 2, 3]) == [1, 3, 0, 2]
    for job, cpu in zip(jobs, [0.5, 0.1, 0.4]):  # "c" and "d" share u2's 0.4
        costs.note(job, cpu)
    costs.note(A._Job("", None, Unit("ux", ("x",)), {}, _settings(), 0, 1), 0.2)
    assert costs.order(jobs, [0, 1, 2, 3]) == [1, 3, 0, 2]  # this call's costs: the next's order
    costs.end()
    assert costs.last == {"a": 0.5, "b": 0.1, "c": 0.2, "d": 0.2, "x": 0.2}  # mean 0.24 for "e"
    assert costs.order(jobs, [0, 1, 2, 3]) == [0, 2, 3, 1]
    assert costs.order(jobs, [1, 3]) == [3, 1]


@pytest.mark.slow
def test_a_unit_past_its_limit_has_its_workers_killed() -> None:
    """Hour-long trials on a pool with a 0.5 s limit: every unit is a fault, and the pool's
    processes end (those that gave their pid at start killed, one still starting ended by
    the executor), none left running its hour."""
    import time
    module = _population(duplicates=1)
    us = units(module, REGISTRY, ARM)
    before = {p.pid for p in multiprocessing.active_children()}
    with A.Pool(2, unit_timeout=0.5) as pool:
        got = pool.assess(print_module(module), us, {}, _settings(seconds=3600.0), 3)
        assert pool._pids  # the worker that began a unit said its pid
        assert all(r.faults and not r.trials for r in got)
        left = set()
        for _ in range(400):  # they leave the children as soon as they are reaped
            left = {p.pid for p in multiprocessing.active_children()} - before
            if not left:
                break
            time.sleep(0.05)
        assert not left


@pytest.mark.slow
def test_a_script_without_a_main_guard_is_told_why_its_workers_die(tmp_path) -> None:
    """Each pool worker is spawned and imports the script that made the pool: unguarded, it
    tries to start a pool of its own and dies at once. The error says what to do."""
    import subprocess
    import sys
    import textwrap
    script = tmp_path / "unguarded.py"
    population = print_module(_population(duplicates=1))
    script.write_text(textwrap.dedent(f"""
        from molc.api import load_strict
        from molc.evolve import assess
        from molc.interpreter.bodies import get_body_spec
        from molc.stdlib_atoms import standard_registry
        registry = standard_registry(plugins=False)
        text = {population!r}
        module = load_strict(text, body="arm", registry=registry).module
        units = assess.units(module, registry, get_body_spec("arm"))
        settings = assess.Settings(body="arm", body_options={{}}, seconds=0.05, max_trials=3)
        assess.assess(text, units, {{}}, settings, 0, workers=2)
    """))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode != 0, "the script had one unit: no pool was made"
    assert "AssessError" in done.stderr and 'if __name__ == "__main__":' in done.stderr
