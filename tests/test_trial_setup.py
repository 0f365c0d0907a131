"""What a trial's and a unit's setup reuse gives what making it afresh gives: a program's memory
laid out in one go, the Runner's lookups kept on the program, a body's shared readers, and a
reset that sets only the motors a trial moved."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from molc.api import build, load_module
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.memory import BODY, WorkingMemory
from molc.interpreter.runtime import Runner, _Facts
from molc.stdlib_atoms import standard_registry

MOLECULES = Path(__file__).resolve().parent.parent / "molecules"


def _slow(spec, keys, writers) -> WorkingMemory:
    """A memory laid out a key at a time (what ``laid_out`` stands for)."""
    mem = WorkingMemory(spec)
    for k in keys:
        mem.slot(k)
    for w in writers:
        mem.writer_id(w)
    return mem


@pytest.mark.parametrize("body", ["nao", "arm", None])
def test_laid_out_memory_is_the_memory_made_key_by_key(body):
    spec = get_body_spec(body) if body else None
    alias = "Device/SubDeviceList/HeadYaw/Position/Sensor/Value" if body == "nao" else "x/y"
    keys = ["a/b", "x/y", "a/b", alias, "c/d"] + (list(spec.motors)[:3] if spec else [])
    writers = ["m.one", BODY, "m.two", "m.one"]
    fast, slow = WorkingMemory.laid_out(spec, keys, writers), _slow(spec, keys, writers)
    assert fast.layout() == slow.layout()
    assert [fast.slot(k) for k in keys] == [slow.slot(k) for k in keys]
    assert [fast.writer_id(w) for w in writers] == [slow.writer_id(w) for w in writers]
    assert fast.tick_lists()[:4] == slow.tick_lists()[:4]
    fast.insert("new/key", 1.0, writer="m.three")  # still grows as a memory does
    slow.insert("new/key", 1.0, writer="m.three")
    assert fast.layout() == slow.layout() and fast.get_entry("new/key") == \
        slow.get_entry("new/key")


def test_runner_facts_are_worked_out_once_per_program():
    spec, registry = get_body_spec("nao"), standard_registry()
    module, _ = load_module((MOLECULES / "innate_games.mol").read_text(), "g.mol", registry,
                            spec)
    program = build(module, spec, registry)
    body = make_body("nao", seed=0, mode="fixed")
    try:
        first = Runner(program, body, seed=1)
        second = Runner(program, body, seed=2)
        assert first._body_keys is second._body_keys  # shared, not made again
        fresh = _Facts.of(program)
        assert fresh == program.derived["runner"]
        mem = program.new_memory()
        assert fresh.body_keys == {mem.slot(k): ks for k, ks in
                                   (*spec.sensors.items(), *spec.motors.items())}
        assert fresh.index == {a.id: a.index for a in program.atoms}
    finally:
        body.close()


def test_a_body_shares_its_readers():
    body = make_body("nao", seed=0, mode="fixed")
    try:
        keys = ["sense/LElbowRoll", "sense/com", "sense/time"]
        reader = body.reader(keys)
        assert body.reader(list(keys)) is reader
        assert body.reader(keys[:2]) is not reader
        body.reset(3)
        want = body.read(keys)
        assert [np.asarray(v).tobytes() for v in reader()] == \
            [np.asarray(want[k]).tobytes() for k in keys]
        body.close()
        with pytest.raises(Exception):
            reader()
    finally:
        body.close()


def test_reset_sets_the_motors_a_trial_moved_and_no_others():
    body = make_body("nao", seed=0, mode="fixed")
    calls = []
    try:
        set_motor = body._pb.setJointMotorControl2

        def counted(*a, **k):
            calls.append(a[1])
            return set_motor(*a, **k)
        body._pb.setJointMotorControl2 = counted
        body.reset(1)
        assert calls == []  # every motor already holds its start target
        body.write({"motor/LElbowRoll": -1.0, "motor/HeadYaw": 0.3})
        assert len(calls) == 2
        body.step()
        calls.clear()
        body.reset(1)
        assert sorted(calls) == sorted([body._joint_index["LElbowRoll"],
                                        body._joint_index["HeadYaw"]])
    finally:
        body._pb.__dict__.pop("setJointMotorControl2", None)
        body.close()
