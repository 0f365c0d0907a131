"""Two of the paper's behaviours on the simulated NAO, each measured over the seed block
``behaviours.SEEDS`` (not looked at while the tests were written) against a control that can
fail, asserting on aggregates: 95 % bootstrap intervals of paired per-seed differences that
exclude 0 (Fernando & Vasas 2013, "Design for a Darwinian Brain, Part 2").

* Orienting to objects (Fig. 5, ``molecules/orienting_to_objects.mol``): the head brings the red
  ball's image towards the image centre. The head starts at the zero pose, where the top camera
  sees no ball; the molecule's innate search posture brings the ball into view at the bottom
  left of the image, and the learnt inverse model then turns the head. The ball is too close to
  be centred vertically (HeadPitch saturates at its 0.51 rad limit), so the offset falls to that
  floor and the horizontal offset towards 0. Control: the inverse model's corrections off
  (``gain=0.0``: a head that only explores at random); a ball lost from view scores the worst
  offset (``behaviours.LOST_OFFSET``).
* Mutual information (Fig. 7, ``molecules/mutual_information.mol``): every motor of the 20
  sensor-motor pairs is babbled and every sensor moves, so every pair carries some (plug-in)
  information; the hill climber over the pairs is compared with a single random pair (the
  table's mean) and with random search over pairs on the same budget and estimator.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from molc.stdlib_atoms import standard_registry
from molc.stdlib_atoms.information import discrete_mi, quantise

sys.path.insert(0, str(Path(__file__).resolve().parent))
import behaviours as B  # noqa: E402
from stats import bootstrap, paired, wins  # noqa: E402

pytest.importorskip("pybullet")

REGISTRY = standard_registry()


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

@pytest.fixture(scope="module")
def fig5() -> dict[str, dict[str, np.ndarray]]:
    variants = ("molecule", "gain0")
    jobs = [(v, s) for v in variants for s in B.SEEDS]
    rows = dict(zip(jobs, B.measure(B.orienting, jobs)))
    out = {v: {k: np.array([rows[v, s][k] for s in B.SEEDS])
               for k in ("initial", "final", "final_x", "mean", "lost")} for v in variants}
    for v, t in out.items():
        print(v, {k: str(bootstrap(x)) for k, x in t.items() if k != "lost"},
              "lost", int(t["lost"].sum()))
    return out


@pytest.mark.slow
def test_fig5_orienting_brings_the_ball_towards_the_image_centre(fig5) -> None:
    ours = fig5["molecule"]
    assert bootstrap(ours["initial"]).lo > 1.0     # first seen well off-centre
    assert paired(ours["initial"], ours["final"]).lo > 0
    assert ours["lost"].sum() == 0                  # it never loses the ball it orients to


@pytest.mark.slow
def test_fig5_orienting_beats_a_random_head(fig5) -> None:
    ours, theirs = fig5["molecule"], fig5["gain0"]
    for key in ("final", "final_x", "mean"):        # the game's score is the mean offset
        d = paired(theirs[key], ours[key])
        assert d.lo > 0, (key, d)
        assert wins(theirs[key], ours[key]) >= 0.75, key


# ------------------------------------------------------------------ Fig. 7: information

@pytest.fixture(scope="module")
def fig7() -> dict[str, np.ndarray]:
    rows = B.measure(B.information, [(s,) for s in B.SEEDS])
    out = {k: B.table(rows, k) for k in rows[0] if not k.startswith("mi")}
    out["mi"] = np.array([[r[f"mi{i}"] for i in range(B.PAIRS)] for r in rows])
    print("table best", out["target"].tolist(), "climber", out["best"].tolist(),
          "random search", out["random_best"].tolist())
    print("climber MI", bootstrap(out["best_mi"]), "random search MI",
          bootstrap(out["random_best_mi"]))
    return out


@pytest.mark.slow
def test_fig7_every_pair_is_live_and_the_babbled_elbow_carries_the_most(fig7) -> None:
    mi = fig7["mi"]
    assert np.all(mi > 0.0)                         # no pair is trivially uninformative
    elbow = 5 * B.MOTORS.index("motor/LElbowRoll") + B.SENSORS.index("sense/LElbowRoll")
    d = paired(mi[:, elbow], np.delete(mi, elbow, axis=1).max(1))
    assert d.lo > 0, d                              # it beats the best distractor
    assert np.mean(fig7["target"] == elbow) >= 0.75


@pytest.mark.slow
def test_fig7_hill_climbing_ends_on_an_informative_pair(fig7) -> None:
    """The climber's final pair carries more information than a random pair does (the
    table's mean); random search on the same budget is reported beside it (README)."""
    d = paired(fig7["best_mi"], fig7["mi"].mean(1))
    assert d.lo > 0, d
    assert wins(fig7["best_mi"], fig7["mi"].mean(1)) >= 0.75
