"""The library pipeline (molc.api: load, build, evaluate) and what crosses a process boundary:
modules, diagnostics, MolError, programs, evaluations (issue 8, points 2 and 3)."""
from __future__ import annotations

import multiprocessing
import pickle
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from molc.api import (Evaluation, Loaded, MolError, NoInitiator, build, evaluate, load,
                      load_strict)
from molc.jsonout import dumps

ROOT = Path(__file__).parent.parent
FIG4 = (ROOT / "molecules" / "reacting_to_resistance.mol").read_text()
#: the Fig. 4 molecule on the planar arm (cheap to simulate)
ARM = FIG4.replace("LElbowRoll", "Elbow")
BROKEN = "actor a {\n  atom x = hill_climbr() {}\n}\n"


def _json(ev: Evaluation) -> str:
    return dumps(ev.to_json(), indent=1, sort_keys=True)


# ---------------------------------------------------------------- load

@pytest.mark.parametrize("source, code", [
    (BROKEN, "E0101"),
    ("actor a {\n", "E0003"),
    (b"\xff\xfe\x00garbage", "E0007"),
    ("#" * (1 << 20) + "\n", "E0009"),
])
def test_load_never_raises_for_bad_input(source, code: str) -> None:
    loaded = load(source, "bad.mol", body="arm")
    assert not loaded.ok
    assert code in {d.code for d in loaded.errors}
    assert all(d.file == "bad.mol" for d in loaded.errors)
    again = pickle.loads(pickle.dumps(loaded))
    assert again == loaded
    with pytest.raises(MolError) as info:
        load_strict(source, "bad.mol", body="arm")
    assert info.value.diagnostics == loaded.errors


def test_load_gives_the_checked_module_and_its_warnings() -> None:
    loaded = load(FIG4, "fig4.mol")
    assert loaded.ok and loaded.diagnostics == () and loaded.text == FIG4
    assert [m.name for m in loaded.module.molecules] == [
        "reacting_to_resistance", "elbow_surprise", "elbow_learning_progress"]
    assert load_strict(FIG4).module == loaded.module
    assert pickle.loads(pickle.dumps(loaded.module)) == loaded.module
    # the arm has no LElbowRoll: an error on that body, not on the NAO
    assert not load(FIG4, body="arm").ok


def test_mol_error_and_diagnostics_pickle_both_ways() -> None:
    with pytest.raises(MolError) as info:
        load_strict(BROKEN, "b.mol")
    err = info.value
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is MolError and back == err and str(back) == str(err)
    assert back.diagnostics == err.diagnostics and back.source == BROKEN


# ---------------------------------------------------------------- build and evaluate

def test_build_and_evaluate_each_on_their_own() -> None:
    program = build(load_strict(ARM, body="arm").module, "arm", seed=3)
    assert [program.atoms[i].id for i in program.initiators] == ["reacting_to_resistance.angle"]
    assert pickle.loads(pickle.dumps(program)).module == program.module
    a = evaluate(program, {"obstacle": True}, seed=3, trials=2, seconds=1.0)
    b = evaluate(ARM, {"obstacle": True}, seed=3, trials=2, seconds=1.0, body="arm")
    # the same seed gives the same run, from the program or from the text; a program is
    # never changed by a run, so evaluating it again gives the same again
    assert _json(a) == _json(b) == _json(evaluate(program, {"obstacle": True}, seed=3,
                                                  trials=2, seconds=1.0))
    assert len(a.trials) == 2 and a.faults == ()
    assert set(a.fitness["reacting_to_resistance"]) == {"elbow_surprise",
                                                        "elbow_learning_progress"}
    assert len(a.scores["reacting_to_resistance"]["elbow_surprise"]) == 2
    assert _json(a) != _json(evaluate(program, {"obstacle": True}, seed=4, trials=2,
                                      seconds=1.0))
    back = pickle.loads(pickle.dumps(a))
    assert _json(back) == _json(a)
    assert back.learned_registers == a.learned_registers


def test_evaluate_continues_from_a_learned_state() -> None:
    first = evaluate(ARM, {}, seed=0, trials=1, seconds=2.0, body="arm")
    model = "reacting_to_resistance.model"
    assert model in first.learned_state["atoms"] and model in first.learned_registers
    # zero trials from the learned state: the atoms hold exactly what was learned
    held = evaluate(ARM, {}, seed=0, trials=0, seconds=2.0, body="arm",
                    learned_state=pickle.loads(pickle.dumps(first.learned_state)))
    assert held.learned_registers == first.learned_registers
    fresh = evaluate(ARM, {}, seed=1, trials=1, seconds=2.0, body="arm")
    cont = evaluate(ARM, {}, seed=1, trials=1, seconds=2.0, body="arm",
                    learned_state=first.learned_state)
    assert _json(cont) != _json(fresh)
    with pytest.raises(ValueError, match="nope.atom"):
        evaluate(ARM, {}, seed=1, trials=1, seconds=0.1, body="arm",
                 learned_state={"atoms": {"nope.atom": {}}})


def test_evaluate_refuses_what_cannot_run() -> None:
    with pytest.raises(MolError):
        evaluate(BROKEN, body="arm", seconds=0.1)
    no_initiator = ("actor a {\n  atom x = expr y { in y <- a/z  out value -> a/y }\n"
                    "  atom z = expr y { in y <- a/y  out value -> a/z }\n}\n")
    program = build(load(no_initiator, body="arm").module, "arm")
    with pytest.raises(NoInitiator):
        evaluate(program, seconds=0.1)


# ---------------------------------------------------------------- a worker process

def test_a_worker_process_gives_the_same_run_and_the_same_errors() -> None:
    """In a ProcessPoolExecutor worker (spawn: nothing inherited), the same molecule and seed
    give the same results byte for byte, and a molecule with errors raises the same MolError."""
    here = evaluate(ARM, {"obstacle": True}, seed=5, trials=2, seconds=1.0, body="arm")
    with pytest.raises(MolError) as info:
        load_strict(BROKEN, "b.mol", None, "arm")
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        there = pool.submit(evaluate, ARM, {"obstacle": True}, 5, 2, 1.0, body="arm").result()
        failed = pool.submit(load_strict, BROKEN, "b.mol", None, "arm")
        with pytest.raises(MolError) as remote:
            failed.result()
        # the pool survives a worker raising MolError
        loaded = pool.submit(load, FIG4, "fig4.mol").result()
    assert _json(there) == _json(here)
    assert there.learned_registers.keys() == here.learned_registers.keys()
    assert pickle.dumps(there.learned_registers) == pickle.dumps(here.learned_registers)
    assert remote.value == info.value and str(remote.value) == str(info.value)
    assert isinstance(loaded, Loaded) and loaded == load(FIG4, "fig4.mol")


def test_the_learned_state_carries_path_evolution_strengths() -> None:
    import numpy as np

    from molc.dsl.mutate import Env, mutate
    from molc.interpreter.bodies import get_body_spec
    from molc.stdlib_atoms import standard_registry
    env = Env(standard_registry(plugins=False), get_body_spec("arm"))
    bypass = mutate(load_strict(ARM, body="arm").module, np.random.default_rng(0), "atom_copy",
                    env, atom="reacting_to_resistance.error").module
    program = build(bypass, "arm")
    ran = evaluate(program, {}, seed=0, trials=3, seconds=3.0)
    moved = ran.learned_state["strengths"]["reacting_to_resistance.climb"]["reward"]
    assert set(moved) == {"elbow/error", "elbow/error_c1"} and moved["elbow/error"] != 0.5
    held = evaluate(program, {}, seed=0, trials=0, seconds=3.0, learned_state=ran.learned_state)
    assert held.learned_state["strengths"] == ran.learned_state["strengths"]
