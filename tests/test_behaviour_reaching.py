"""Issue 4's acceptance for Fig. 6 "Visual reaching" (Fernando & Vasas 2013): two pathways, an
inverse model and a stochastic hill climber, compete for the left arm; path evolution ("the
strength of alternative outflow paths to competing atoms is adjusted in proportion to the
reward obtained by the downstream atom using Oja's rule") should shift the motor atom's
strengths toward the pathway that reduces the hand-ball distance more.

The runtime's competing-source semantics (interpreter/runtime.py module doc) are tested first
on the fast planar arm with two routes of known quality; then the packaged molecule on the
NAO with the balls fixed in place and the arm starting away from the red ball (``START``):
run as it ships, each pathway alone (the same text with one strength set to 0, path evolution
off), and a control (learning off: the inverse model's gain 0, the climber accepting every
candidate, path evolution off). Distances are measured from the simulator's ground truth, not
from the molecule's memory: the image distance between hand and ball (the body's own
projection, only at ticks where both are in view) and the world distance
(``object_positions``, gripper frame to ball centre; with the 3 cm ball in the way it does
not fall much below 0.05 m)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from molc.api import load_module
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.compiler import compile_module
from molc.interpreter.runtime import Runner
from molc.stdlib_atoms import standard_registry

ROOT = Path(__file__).resolve().parents[1]


def _runner(text: str, body_name: str, seed: int, body=None, **kw):
    registry, spec = standard_registry(), get_body_spec(body_name)
    module, _ = load_module(text, "behaviour.mol", registry=registry, body=spec)
    program = compile_module(module, registry, spec, seed=seed)
    body = body if body is not None else make_body(body_name, seed=seed)
    return Runner(program, body, seed=seed, **kw), body


# -- the mechanism: stochastic competition and Oja's rule, on the planar arm ------------------

ROUTES = """language 1
actor routes {
  atom good = constant(value=[0.5]) {
    out value -> r/good
  }
  atom bad = constant(value=[2.0]) {
    out value -> r/bad
  }
  atom drive = motor(joints=[Elbow], mode=absolute) {
    in command <- r/bad @ 0.5 | r/good @ 0.5
  }
  atom err = expr abs(s - 0.5) {
    in s <- sense/Elbow
    out value -> r/err
  }
}
game near {
  atom e = expr x {
    in x <- r/err
    out value -> near/err
  }
  fitness min <- near/err
}
"""


def _routes(seed: int, trials: int = 20):
    runner, body = _runner(ROUTES, "arm", seed)
    runner.run(trials, 2.0)
    return runner


def test_competing_routes_both_act_and_the_better_one_gains_strength() -> None:
    for seed in range(3):
        r = _routes(seed)
        used = {key for _, atom, _, key, _, _ in r.path_episodes if atom == "routes.drive"}
        assert used == {"r/good", "r/bad"}          # the weaker route is tried too
        w = r.strengths("routes.drive")["command"]
        assert abs(sum(w.values()) - 1.0) < 1e-9 and min(w.values()) > 0
        assert w["r/good"] > 0.75, (seed, w)        # measured: 0.85, 0.90, 0.85 (seeds 0-2)
        good = [R for *_, key, _, R in r.path_episodes if key == "r/good"]
        bad = [R for *_, key, _, R in r.path_episodes if key == "r/bad"]
        assert np.mean(good) > 0 > np.mean(bad)     # the reward: improvement while in control


def test_route_choices_are_seeded() -> None:
    a, b, c = _routes(4), _routes(4), _routes(5)
    assert a.path_episodes == b.path_episodes
    assert a.strengths("routes.drive") == b.strengths("routes.drive")
    assert a.path_episodes != c.path_episodes


# -- Fig. 6 on the NAO -------------------------------------------------------------------------

REACHING = (ROOT / "molecules" / "visual_reaching.mol").read_text()
#: the head on the table (the molecule's gaze) and the left hand 10 cm from the red ball,
#: up and to the left of it, in the top camera's view
START = {"HeadYaw": 0.46, "HeadPitch": 0.45, "LShoulderPitch": -0.2, "LShoulderRoll": 0.3,
         "LElbowRoll": -1.0}
SEEDS = range(6)
TRIALS = 4
BOTH = "reach/by_model @ 0.5 | reach/by_climber @ 0.5"
MODEL_ONLY = REACHING.replace(BOTH, "reach/by_model @ 1 | reach/by_climber @ 0")
CLIMBER_ONLY = REACHING.replace(BOTH, "reach/by_model @ 0 | reach/by_climber @ 1")
NO_LEARNING = REACHING.replace("gain=1.0", "gain=0.0").replace("goal=max,", "goal=max, p_worse=1.0,")
VARIANTS = {"both": (REACHING, 0.1), "model": (MODEL_ONLY, 0.0), "climber": (CLIMBER_ONLY, 0.0),
            "control": (NO_LEARNING, 0.0)}  # name -> (text, Runner eta)


class _Distances:
    """A NAO that records the true hand-ball distances at every read (delegates the rest)."""

    def __init__(self, body, ball: str = "red_ball") -> None:
        self.body, self.ball, self.log = body, ball, []

    def read(self, *args, **kw):
        r = self.body.read(*args, **kw)
        pos, v = self.body.object_positions(), self.body.vision()
        seen = v["vision/LHand/visible"] > 0.5 and v[f"vision/{self.ball}/visible"] > 0.5
        img = float(np.linalg.norm(v["vision/LHand"] - v[f"vision/{self.ball}"])) if seen \
            else math.nan
        self.log.append((img, float(np.linalg.norm(pos["LHand"] - pos[self.ball]))))
        return r

    def __getattr__(self, name):
        return getattr(self.body, name)


def _reach(text: str, seed: int, eta: float, trials: int = TRIALS, seconds: float = 10.0):
    """Per trial: (image distance at the start, at the end, world distance at the start, at the
    end), with the runner. Start: the first tick (before any command; the start pose has the
    head on the table already); end: the mean over the last second (image: over the ticks
    with both in view, NaN if none: the hand was lost)."""
    body = make_body("nao", seed=seed, balls="fixed", start_pose=START)
    rec = _Distances(body)
    runner, _ = _runner(text, "nao", seed, body=rec, eta=eta)
    out = []
    try:
        for _ in range(trials):
            rec.log = []
            runner.run_trial(seconds)
            a = np.array(rec.log)
            end = a[-100:, 0]
            img_end = float(np.nanmean(end)) if np.isfinite(end).any() else math.nan
            out.append((float(a[0, 0]), img_end, float(a[0, 1]), float(a[-100:, 1].mean())))
    finally:
        body.close()
    return np.array(out), runner


@pytest.fixture(scope="module")
def fig6():
    """Every variant for every seed, TRIALS trials each (about a minute on 2 cores)."""
    runs = {(name, s): _reach(text, s, eta) for s in SEEDS
            for name, (text, eta) in VARIANTS.items()}
    for name in VARIANTS:
        print(name, "end image", [np.round(runs[name, s][0][:, 1], 2).tolist() for s in SEEDS],
              "end world", [np.round(runs[name, s][0][:, 3], 3).tolist() for s in SEEDS])
    return runs


@pytest.mark.slow
def test_fig6_reaching_reduces_the_hand_ball_distance(fig6) -> None:
    """The molecule as it ships, in its last trial: the hand ends well nearer the ball than it
    started, in the image and in the world, and nearer than the control's does."""
    gaps = []
    for s in SEEDS:
        i0, i1, w0, w1 = fig6["both", s][0][-1]
        _, c1, _, cw1 = fig6["control", s][0][-1]
        # measured (seeds 0-5): image 0.98-1.13 -> 0.06-0.23, and 0.59 (seed 4: the hand
        # pressed beside the ball, world 0.055); world 0.10 -> 0.053-0.061
        assert i1 < 0.65 * i0, (s, i0, i1)
        assert w1 < 0.7 * w0, (s, w0, w1)
        # control, measured: image 0.63-1.39 or NaN (hand lost: seeds 1, 4), world 0.062-0.213
        assert math.isnan(c1) or c1 > i1 + 0.25, (s, c1, i1)
        assert w1 < cw1, (s, w1, cw1)
        gaps.append(cw1 - w1)
    assert np.mean(gaps) > 0.05, gaps               # measured 0.091


@pytest.mark.slow
def test_fig6_path_evolution_favours_the_pathway_that_reduces_distance_more(fig6) -> None:
    """Each pathway alone, then both competing: after TRIALS trials the motor atom's strengths
    favour the pathway that alone reduced the image distance more (here the inverse model)."""
    world = {"model": [], "climber": []}
    for s in SEEDS:
        gain = {}
        for name in ("model", "climber"):
            rows = fig6[name, s][0]
            # a trial that ends with the hand out of view gains nothing
            gain[name] = float(np.mean(np.nan_to_num(rows[:, 0] - rows[:, 1], nan=0.0)))
            world[name].append(float(rows[:, 3].mean()))
        better = "reach/by_model" if gain["model"] > gain["climber"] else "reach/by_climber"
        runner = fig6["both", s][1]
        w = runner.strengths("visual_reaching.drive")["command"]
        used = {key for _, atom, _, key, _, _ in runner.path_episodes
                if atom == "visual_reaching.drive"}
        print(s, {k: round(v, 3) for k, v in gain.items()}, {k: round(v, 3) for k, v in w.items()})
        assert used == {"reach/by_model", "reach/by_climber"}  # both routes held the arm
        # measured (seeds 0-5): mean image reduction model 0.94-1.01, climber 0.58-0.89; the
        # gap >= 0.094 (seed 2)
        assert abs(gain["model"] - gain["climber"]) > 0.05, (s, gain)
        assert w[better] > 0.75, (s, better, w)     # measured: the model, 0.83-0.91
    # and in the world: the inverse model alone ends nearer the ball (measured 0.054 vs 0.074)
    assert np.mean(world["model"]) < np.mean(world["climber"]) - 0.01, world
