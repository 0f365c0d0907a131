"""The NAO's sensor reads against the code they replaced, bit for bit.

``nao_reads_reference.ReferenceNao`` reads with main's old arithmetic (a frozen copy); a body of
it and a :class:`NaoBody` are driven through the same trajectory (every joint swept, the free
robot pushed until it falls, the feet's contacts changing, the head sweeping over the balls and
hands), across resets and a rebuilt world, and every reader and ``read`` must give the same
keys, types, dtypes, shapes and bytes.
"""
from __future__ import annotations

import contextlib
import io
import math
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

from molc.interpreter.bodies import make_body

sys.path.insert(0, str(Path(__file__).resolve().parent))
from nao_reads_reference import ReferenceNao  # noqa: E402


def key_families(spec) -> dict[str, list[str]]:
    """The NAO's sensor keys by family, each as a reader would ask for it, and every key
    (shared with ``bench_physics.py --reads``)."""
    keys = list(spec.sensors)
    roots = ("com", "imu", "fsr", "hand", "time", "fall")
    joints = [k for k in keys if k.startswith("sense/") and k.split("/")[1] not in roots]
    return {
        "joint positions": [k for k in joints if not k.endswith("/velocity")],
        "joint velocities": [k for k in joints if k.endswith("/velocity")],
        "imu": [k for k in keys if k.startswith("sense/imu/")],
        "com": ["sense/com"],
        "fsr": [k for k in keys if k.startswith("sense/fsr/")],
        "hands": ["sense/hand/L", "sense/hand/R"],
        "vision": [k for k in keys if k.startswith("vision/")],
        "every key": keys,
    }


def _bits(value) -> tuple:
    """What must not move: the Python type, and the dtype, shape and bytes."""
    a = np.asarray(value)
    return type(value), a.dtype.str, a.shape, a.tobytes()


def assert_same(got, want, what: str) -> None:
    """``got`` and ``want`` (lists of readings, or read() dicts) bitwise equal."""
    if isinstance(want, dict):
        assert list(got) == list(want), what  # the same keys, in the same order
        got, want = list(got.values()), list(want.values())
    assert len(got) == len(want), what
    for i, (g, w) in enumerate(zip(got, want)):
        assert _bits(g) == _bits(w), f"{what}: value {i}: {g!r} != {w!r}"


def _mixed(spec) -> dict[str, list[str]]:
    """Key lists that mix families (the readers share queries between them)."""
    fam = key_families(spec)
    return {
        "evolve default": ["sense/LElbowRoll", "sense/LElbowYaw/velocity",
                           "sense/LHipPitch/velocity", "sense/LShoulderPitch",
                           "sense/LShoulderPitch/velocity", "sense/LShoulderRoll", "sense/com",
                           "sense/time"],
        "com + hands": ["sense/hand/R", "sense/com", "sense/fall"],
        "vision + imu": ["vision/salient", "sense/imu/gyro/y", "vision/LHand", "sense/HeadYaw"],
        "fsr + com": ["sense/fsr/RFoot/total", "sense/com", "sense/fsr/LFoot"],
        "hands + vision, no com": ["vision/RHand/visible", "sense/hand/L", "vision/blue_ball"],
        "one imu key": ["sense/imu/accel/z"],
        "one fsr cell": ["sense/fsr/LFoot/RearRight"],
        **fam,
    }


def _commands(body, tick: int) -> dict[str, float]:
    """Every joint swept through most of its range, each at its own period and phase."""
    out = {}
    for i, j in enumerate(body.spec.joints):
        f = body._facts[j]
        mid, half = (f["lower"] + f["upper"]) / 2, (f["upper"] - f["lower"]) / 2
        out[f"motor/{j}"] = mid + 0.9 * half * math.sin(2 * math.pi * tick / (37 + 7 * i) + i)
    return out


def _drive(mode: str, ticks: int, **opts) -> dict[str, int]:
    """Run a new body and a reference body side by side and compare every reading each tick;
    returns what the trajectory exercised (for the coverage asserts)."""
    with contextlib.redirect_stdout(io.StringIO()):
        new = make_body("nao", mode=mode, obstacle=True, **opts)
        ref = ReferenceNao(mode=mode, obstacle=True, **opts)
    seen = {"contacts": 0, "fsr changes": 0, "fallen": 0, "salient": 0, "hand seen": 0,
            "balls seen": 0, "ticks": 0}
    try:
        lists = _mixed(new.spec)
        readers = {name: (new.reader(keys), ref.reader(keys)) for name, keys in lists.items()}
        last_fsr = None
        for episode in range(3):
            if episode == 2:  # a new world: the readers built before it must follow it
                assert_same(new.rebuild(5), ref.rebuild(5), "rebuild")
            else:
                assert_same(new.reset(7 * episode), ref.reset(7 * episode), "reset")
            for tick in range(ticks):
                cmd = _commands(new, tick + 11 * episode)
                new.write(cmd)
                ref.write(cmd)
                if mode == "free" and tick == ticks // 3:
                    force = (60.0, -25.0, 0.0) if episode != 1 else (-40.0, 40.0, 0.0)
                    new.push(force, ticks=8)
                    ref.push(force, ticks=8)
                new.step()
                ref.step()
                for name, (got, want) in readers.items():
                    assert_same(got(), want(), f"{mode} episode {episode} tick {tick}: {name}")
                for name in ("vision + imu", "fsr + com", "hands + vision, no com"):
                    assert_same(new.read(lists[name]), ref.read(lists[name]), f"read {name}")
                full = new.read()
                assert_same(full, ref.read(), f"{mode} episode {episode} tick {tick}: read()")
                seen["ticks"] += 1
                fsr = full["sense/fsr/LFoot"].tobytes() + full["sense/fsr/RFoot"].tobytes()
                seen["fsr changes"] += fsr != last_fsr
                last_fsr = fsr
                load = full["sense/fsr/LFoot/total"] + full["sense/fsr/RFoot/total"]
                seen["contacts"] += load > 0
                seen["fallen"] += full["sense/fall"] == 1.0
                seen["salient"] += full["vision/salient/visible"] == 1.0
                seen["hand seen"] += full["vision/LHand/visible"] + full["vision/RHand/visible"] > 0
                seen["balls seen"] += sum(full[f"vision/{b}/visible"]
                                          for b in ("red_ball", "blue_ball", "green_ball")) > 1
    finally:
        new.close()
        ref.close()
    return seen


def test_fixed_reads_are_the_old_reads_bit_for_bit():
    seen = _drive("fixed", 90)
    assert seen["salient"] > 10 and seen["hand seen"] > 10 and seen["balls seen"] > 5, seen


def test_free_reads_are_the_old_reads_bit_for_bit():
    seen = _drive("free", 90)
    assert seen["contacts"] > 30 and seen["fsr changes"] > 30, seen
    assert 0 < seen["fallen"] < seen["ticks"], seen  # falls, and is upright before
    assert seen["salient"] > 0 and seen["hand seen"] > 0, seen


def test_reads_without_a_scene_and_with_rendered_vision():
    """No balls (vision of the hands only), and the balls found in a rendered image."""
    _drive("fixed", 12, scene="none")
    _drive("fixed", 4, vision="render")


def test_the_comparison_sees_one_ulp():
    """The check above fails on a value moved by one ulp, an array element moved by one ulp,
    a float turned into a NumPy scalar, or an array's dtype changed."""
    with contextlib.redirect_stdout(io.StringIO()):
        body = make_body("nao", mode="free")
    try:
        body.write(_commands(body, 3))
        for _ in range(5):
            body.step()
        values = body.reader(list(body.spec.sensors))()
    finally:
        body.close()
    assert_same(values, [np.copy(v) if isinstance(v, np.ndarray) else v for v in values], "copy")
    for i, v in enumerate(values):
        moved = list(values)
        if isinstance(v, np.ndarray):
            w = v.copy()
            w[-1] = np.nextafter(w[-1], np.inf)
            changes = [w, v.astype(np.float32)]
        else:
            changes = [math.nextafter(v, math.inf), np.float64(v)]
        for change in changes:
            moved[i] = change
            with pytest.raises(AssertionError):
                assert_same(moved, values, "moved")


def test_fsr_arithmetic_on_random_contacts():
    """The soles' contacts in a trajectory sit mostly at the box corners, outside the cells
    (where the shares clamp to 0 and 1): here both bodies are given the same random contacts
    anywhere around each foot (positions, forces, 0-6 at a time), 600 draws, on the same
    tilted stance, and the FSR values must agree bit for bit."""
    with contextlib.redirect_stdout(io.StringIO()):
        new = make_body("nao", mode="free")
        ref = ReferenceNao(mode="free")
    rng = np.random.default_rng(11)
    keys = key_families(new.spec)["fsr"]
    try:
        for body in (new, ref):
            body.write({"motor/LAnkleRoll": 0.2, "motor/RAnklePitch": -0.3})
            for _ in range(30):
                body.step()
        ankles = {new._ankles[f]: np.array(new._pb.getLinkState(new.robot, new._ankles[f])[4])
                  for f in ("LFoot", "RFoot")}
        interior = 0
        for draw in range(600):
            contacts = {}
            for link, at in ankles.items():
                rows = []
                for _ in range(rng.integers(0, 7)):
                    p = at + rng.uniform(-0.09, 0.12, 3) * (1, 1, 0.2)
                    rows.append((0, 0, 0, link, -1, tuple(p.tolist()), (), (), 0.0,
                                 float(rng.uniform(0.0, 40.0))))
                contacts[link] = tuple(rows)
            for body in (new, ref):
                body._pb.getContactPoints = (lambda bodyA, linkIndexA, physicsClientId=None,
                                             _c=contacts: _c[linkIndexA])
            got, want = new.reader(keys)(), ref.reader(keys)()
            assert_same(got, want, f"draw {draw}")
            assert_same(new.read(keys), ref.read(keys), f"read, draw {draw}")
            # all four cells loaded: some contact's shares were strictly between 0 and 1
            interior += all(v > 0 for v in got[2:6]) + all(v > 0 for v in got[8:12])
        assert interior > 200, interior
    finally:
        new.close()
        ref.close()


@pytest.mark.slow
@pytest.mark.parametrize("name, options", [
    ("reacting_to_resistance.mol", {"mode": "fixed", "obstacle": True}),
    ("orienting_to_objects.mol", {"mode": "fixed"}),
    ("visual_reaching.mol", {"mode": "fixed", "balls": "fixed"}),
    ("mutual_information.mol", {"mode": "fixed"}),
    ("the evolve default", {"mode": "free"}),  # every key: innate_games' games read them
    ("the evolve default", {"mode": "fixed", "obstacle": True}),
])
def test_packaged_molecules_trace_and_books_do_not_move(name, options):
    """The packaged molecules, run on a NaoBody and on the reference body (two trials, seed 4):
    the same trace, line for line (every reading a program takes, as JSON's round-trip floats),
    and the same books and learned state. The evolve default: both its files in one program."""
    from importlib import resources

    from molc import jsonout
    from molc.api import build, evaluate
    from molc.evolve import loop

    if name == "the evolve default":
        registry, spec, env = loop._env("nao")
        sources = [(f, resources.files("molc.molecules").joinpath(f).read_text())
                   for f in loop.DEFAULT_SOURCES]
        text = build(loop.innate_module(sources, (), env), spec, registry)
    else:
        text = resources.files("molc.molecules").joinpath(name).read_text()
    runs = []
    for make in (lambda: make_body("nao", seed=4, **options),
                 lambda: ReferenceNao(seed=4, **options)):
        with contextlib.redirect_stdout(io.StringIO()):
            body = make()
        trace = io.StringIO()
        try:
            done = evaluate(text, seed=4, trials=2, seconds=1.5, filename=name, trace=trace,
                            live_body=body)
        finally:
            body.close()
        runs.append((trace.getvalue(), jsonout.dumps(done.to_json()),
                     pickle.dumps(done.learned_state)))
    assert runs[0][0].count("\n") > 250  # a line a tick, both trials
    assert runs[0] == runs[1]
