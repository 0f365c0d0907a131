"""Two of the paper's behaviours on the simulated NAO, each measured against a control
(Fernando & Vasas 2013, "Design for a Darwinian Brain, Part 2"; issue 4's acceptance).

* Orienting to objects (Fig. 5, ``molecules/orienting_to_objects.mol``): the head brings the red
  ball's image towards the image centre. The head starts at the zero pose, where the top camera
  sees no ball; the molecule's innate search posture (HeadYaw 0.1, HeadPitch 0.45) brings the
  ball into view at the bottom left of the image (error ~1.2-1.35), and the learnt inverse model
  then turns the head. The ball is too close to be centred vertically (HeadPitch saturates at its
  0.51 rad limit with ~0.35-0.5 of vertical offset left), so the error falls to that floor and
  the horizontal offset to near 0. Control: the same molecule with the inverse model's
  corrections off (``gain=0.0``: a head that only explores at random).
* Mutual information (Fig. 7, ``molecules/mutual_information.mol``): with LElbowRoll babbled,
  the hill climber over all 20 sensor-motor pairs (4 motor commands x 5 joint sensors) settles
  on (motor/LElbowRoll, sense/LElbowRoll), and that pair's information clearly exceeds every
  distractor's, including LWristYaw, which the elbow's motion genuinely shakes.

Every run is seeded; the assertions hold for every seed listed, with margins (numbers measured
when the tests were written are in the comments).
"""
from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from molc.api import load_module
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.compiler import compile_module
from molc.interpreter.runtime import Runner
from molc.stdlib_atoms import standard_registry
from molc.stdlib_atoms.information import discrete_mi, quantise

pytest.importorskip("pybullet")

REGISTRY = standard_registry()
SPEC = get_body_spec("nao")


def _source(name: str) -> str:
    return resources.files("molc.molecules").joinpath(name).read_text(encoding="utf-8")


def _runner(text: str, seed: int) -> tuple[Runner, object]:
    module, _ = load_module(text, "test.mol", registry=REGISTRY, body=SPEC)
    program = compile_module(module, REGISTRY, SPEC, seed=seed)
    body = make_body("nao", mode="fixed", scene="table", seed=seed)
    return Runner(program, body, seed=seed), body


# ------------------------------------------------------------------ the atoms' options used here

def _atom(name: str, seed: int = 0, **params):
    cls = REGISTRY[name]
    return cls(cls.with_defaults(params), np.random.default_rng(seed), None)


def test_information_resolution_ignores_numerical_jitter() -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(-1.0, 1.0, 300)
    jitter = 1e-10 * x + 1e-11 * rng.standard_normal(300)  # a still joint shaken numerically
    assert discrete_mi(quantise(x, 8), quantise(jitter, 8)) > 0.5       # scale-free binning
    assert discrete_mi(quantise(x, 8, 0.001), quantise(jitter, 8, 0.001)) == 0.0
    assert discrete_mi(quantise(x, 8, 0.001), quantise(x, 8, 0.001)) > 1.5
    assert discrete_mi(quantise(x, 8), np.zeros(300, dtype=np.int64)) == 0.0  # exactly
    mi = _atom("mutual_information", window=100, resolution=0.001)
    for a, b in zip(x, jitter):
        out = mi.step({"x": a, "y": b}, 0.0)
    assert out["value"] == 0.0


def test_hill_climber_settle_and_ties() -> None:
    # settle: the first `settle` rewards after each change are not scored
    hc = _atom("hill_climber", seed=0, integer=True, low=0, high=9, hold=2, settle=3)
    first = hc.step({"reward": 0.0}, 0.0)["params"]
    outs = [hc.step({"reward": 1.0}, 0.0)["params"] for _ in range(4)]
    assert all(o == first for o in outs)           # 3 settling + 1 scored: no decision yet
    # ties: on a flat reward the climber without ties never moves, with ties it drifts
    for ties, moves in ((False, False), (True, True)):
        hc = _atom("hill_climber", seed=1, integer=True, low=0, high=19, hold=1,
                   accept_ties=ties)
        seen = {float(hc.step({"reward": 0.0}, 0.0)["params"]) for _ in range(200)}
        best = hc.learned_registers()["best"]
        hc2 = _atom("hill_climber", seed=1, integer=True, low=0, high=19, hold=1)
        start = hc2.learned_registers()["best"]
        assert (best != start) is moves and len(seen) > 1


# ------------------------------------------------------------------ Fig. 5: orienting

ORIENT_SEEDS = (0, 1, 2, 3, 4)


def _orient(text: str, seed: int, seconds: float = 10.0) -> dict[str, float]:
    """Run one trial; the image error (norm of vision/red_ball) when the ball is first seen and
    at the end, the final x offset, and the game's mean offset."""
    runner, body = _runner(text, seed)
    seen: list[float] = []
    runner.mem.subscribe("orient/target", lambda key, v: seen.append(float(np.linalg.norm(v))))
    try:
        trial = runner.run_trial(seconds)
        final = body.read()
    finally:
        body.close()
    assert final["vision/red_ball/visible"] == 1.0, "the ball must be in view at the end"
    uv = np.asarray(final["vision/red_ball"], dtype=float)
    return {"initial": seen[0], "final": float(np.linalg.norm(uv)), "final_x": float(uv[0]),
            "mean": -trial.scores["centred"]}


@pytest.fixture(scope="module")
def learnt() -> list[dict[str, float]]:
    return [_orient(_source("orienting_to_objects.mol"), s) for s in ORIENT_SEEDS]


@pytest.fixture(scope="module")
def control() -> list[dict[str, float]]:
    text = _source("orienting_to_objects.mol")
    assert text.count("gain=0.6") == 1
    return [_orient(text.replace("gain=0.6", "gain=0.0"), s) for s in ORIENT_SEEDS]


def test_orienting_brings_the_ball_towards_the_image_centre(learnt) -> None:
    # measured (seeds 0-4): initial 1.235 1.336 1.254 1.240 1.195;
    # final 0.413 0.402 0.495 0.503 0.351 (final / initial <= 0.41); |x| final <= 0.16
    for r in learnt:
        assert r["initial"] > 1.0                    # the ball is first seen well off-centre
        assert r["final"] < 0.5 * r["initial"]
        assert r["final"] < 0.6
        assert abs(r["final_x"]) < 0.25              # centred horizontally (pitch saturates)
        assert r["mean"] < 0.6                       # the game: mean offset over the trial


@pytest.mark.slow
def test_orienting_beats_a_random_head(learnt, control) -> None:
    # measured control (gain=0): final 1.135 0.856 0.944 1.058 1.059, mean 0.88-1.15;
    # learnt: final 0.35-0.50, mean 0.36-0.50
    for ours, theirs in zip(learnt, control):
        assert ours["final"] + 0.25 < theirs["final"]
        assert ours["mean"] + 0.25 < theirs["mean"]
    assert np.mean([r["final"] for r in control]) > 1.8 * np.mean([r["final"] for r in learnt])


# ------------------------------------------------------------------ Fig. 7: information

MI_SEEDS = (0, 1, 2, 3)
MI_SECONDS = 240.0
MOTORS = ("motor/HeadYaw", "motor/LElbowRoll", "motor/RShoulderPitch", "motor/LKneePitch")
SENSORS = ("sense/HeadYaw", "sense/LShoulderRoll", "sense/LElbowRoll", "sense/LShoulderPitch",
           "sense/LWristYaw")
TRUE_PAIR = 5 * MOTORS.index("motor/LElbowRoll") + SENSORS.index("sense/LElbowRoll")  # 7


def _pair_information(series: dict[str, np.ndarray], window: int = 200, lag: int = 4,
                      bins: int = 8, resolution: float = 0.001) -> np.ndarray:
    """Mean windowed MI (the measure atom's estimator and parameters) of every pair over the
    recorded run, indexed like the molecule's pairs (5 * motor + sensor)."""
    out = np.zeros(len(MOTORS) * len(SENSORS))
    n = len(series["sense/time"])
    starts = range(lag + 100, n - window, 50)
    for m, mk in enumerate(MOTORS):
        for s, sk in enumerate(SENSORS):
            x, y = series[mk], series[sk]
            out[5 * m + s] = np.mean([discrete_mi(quantise(x[a - lag:a - lag + window], bins, resolution),
                                                  quantise(y[a:a + window], bins, resolution))
                                      for a in starts])
    return out


def _information(seed: int) -> dict[str, object]:
    runner, body = _runner(_source("mutual_information.mol"), seed)
    mem = runner.mem
    keys = ("sense/time", *MOTORS, *SENSORS)
    rows: list[list[float]] = []

    def snapshot(key: str, value: object) -> None:  # once a tick, when the body writes time
        rows.append([float(np.ravel(mem.get(k))[0]) if k in mem else np.nan for k in keys])

    mem.subscribe("sense/time", snapshot)
    try:
        trial = runner.run_trial(MI_SECONDS)
    finally:
        body.close()
    climber = runner.p.atom("sensorimotor_information.choose").instance.learned_registers()
    data = np.array(rows)
    series = {k: data[:, i] for i, k in enumerate(keys)}
    return {"best": int(climber["best"][0]), "mi": _pair_information(series),
            "score": trial.scores["information_found"]}


@pytest.fixture(scope="module")
def information() -> list[dict[str, object]]:
    return [_information(s) for s in MI_SEEDS]


@pytest.mark.slow
def test_hill_climbing_over_pairs_finds_the_babbled_elbow(information) -> None:
    # measured: the climber's incumbent is pair 7 at the end for seeds 0-3 (locked in after
    # 85, 11, 21, 28 s); in a sweep of seeds 0-9 over 400 s all locked in by 209 s and none left.
    for r in information:
        assert r["best"] == TRUE_PAIR


@pytest.mark.slow
def test_the_true_pair_carries_clearly_the_most_information(information) -> None:
    # measured mean windowed MI (nats): elbow-elbow ~1.05, elbow-wrist ~0.6-0.75, elbow-shoulder
    # roll ~0.1-0.25, still sensors / constant motors exactly 0 (LShoulderPitch's ~1e-10 rad
    # numerical jitter is below the 1 mrad resolution)
    for r in information:
        mi = np.asarray(r["mi"])
        others = np.delete(mi, TRUE_PAIR)
        assert int(np.argmax(mi)) == TRUE_PAIR
        assert mi[TRUE_PAIR] > 0.8
        assert mi[TRUE_PAIR] > 1.25 * others.max()
        assert mi[TRUE_PAIR] - others.max() > 0.2
        constant_motor = [5 * m + s for m in (0, 2, 3) for s in range(5)]
        assert np.all(mi[constant_motor] == 0.0)
        assert mi[5 + SENSORS.index("sense/LShoulderPitch")] == 0.0
        assert r["score"] > 0.0


def test_without_babbling_no_pair_carries_information() -> None:
    # control: the same molecules with the babble's amplitude 0 (a still elbow): every pair's
    # information is exactly 0, so the contingency found above is the babbling's doing
    text = _source("mutual_information.mol")
    assert text.count("amplitude=1.0") == 1
    runner, body = _runner(text.replace("amplitude=1.0", "amplitude=0.0"), 0)
    try:
        trial = runner.run_trial(30.0)
    finally:
        body.close()
    assert trial.scores["information_found"] == 0.0
