"""Issue 4's acceptance for Fig. 6 "Visual reaching" (Fernando & Vasas 2013): two pathways, an
inverse model and a stochastic hill climber, compete for the left arm; path evolution ("the
strength of alternative outflow paths to competing atoms is adjusted in proportion to the
reward obtained by the downstream atom using Oja's rule") should shift the motor atom's
strengths toward the pathway that reduces the hand-ball distance more.

The runtime's competing-source semantics (interpreter/runtime.py module doc) are tested first
on the fast planar arm with two routes of known quality; then the packaged molecule on the
NAO, run as it ships, each pathway alone (the same text with one strength set to 0), and a
control (learning off: the inverse model's gain 0 and the climber accepting every candidate).
Distances are measured from the simulator's ground truth, not from the molecule's memory:
the image distance between hand and ball (the body's own projection, only at ticks where
both are in view) and the world distance (``object_positions``)."""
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
SEEDS = range(3)
BOTH = "reach/by_model @ 0.5 | reach/by_climber @ 0.5"
MODEL_ONLY = REACHING.replace(BOTH, "reach/by_model @ 1 | reach/by_climber @ 0")
CLIMBER_ONLY = REACHING.replace(BOTH, "reach/by_model @ 0 | reach/by_climber @ 1")
NO_LEARNING = REACHING.replace("gain=0.5", "gain=0.0").replace("goal=max,", "goal=max, p_worse=1.0,")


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


def _reach(text: str, seed: int, trials: int = 1, seconds: float = 10.0):
    """Per trial: (image distance at the start, at the end, world distance start, end), with
    the runner. Start: the mean over ticks 50-100 (the head has turned to the table); end: the
    mean over the last second (NaN ticks, hand or ball out of view, left out)."""
    body = make_body("nao", seed=seed)
    rec = _Distances(body)
    runner, _ = _runner(text, "nao", seed, body=rec)
    out = []
    try:
        for _ in range(trials):
            rec.log = []
            runner.run_trial(seconds)
            a = np.array(rec.log)
            img_end = np.nanmean(a[-100:, 0]) if np.isfinite(a[-100:, 0]).any() else math.nan
            out.append((float(np.nanmean(a[50:100, 0])), float(img_end),
                        float(a[50:100, 1].mean()), float(a[-100:, 1].mean())))
    finally:
        body.close()
    return out, runner


@pytest.mark.slow
@pytest.mark.xfail(strict=False, reason=(
    "not achieved yet: on the NAO the reach knocks the ball (50 g, 3 cm from the hand at the "
    "zero pose) off the table or out of the camera's view within the first second; measured "
    "(seeds 0-2) world hand-ball distance 0.03-0.11 m at 0.5-1 s, 0.13-0.45 m at 10 s, and in "
    "the last second hand and ball are never both in view (image distance NaN)"))
def test_fig6_reaching_reduces_the_hand_ball_distance() -> None:
    got = {name: [_reach(text, s)[0][0] for s in SEEDS]
           for name, text in (("both", REACHING), ("control", NO_LEARNING))}
    print({k: np.round(v, 3).tolist() for k, v in got.items()})
    for (i0, i1, _, _), (_, c1, _, _) in zip(got["both"], got["control"]):
        assert i1 < 0.5 * i0                       # image distance well under the start
        assert not (c1 < i1)                       # and under the control's (NaN: lost)


@pytest.mark.slow
@pytest.mark.xfail(strict=False, reason=(
    "not achieved yet: on the NAO the reach knocks the ball (50 g, 3 cm from the hand at the "
    "zero pose) off the table or out of the camera's view within the first second; measured "
    "(seeds 0-2) world hand-ball distance 0.03-0.11 m at 0.5-1 s, 0.13-0.45 m at 10 s, and in "
    "the last second hand and ball are never both in view (image distance NaN)"))
def test_fig6_path_evolution_favours_the_pathway_that_reduces_distance_more() -> None:
    rows = []
    for s in SEEDS:
        model = _reach(MODEL_ONLY, s)[0][0]
        climber = _reach(CLIMBER_ONLY, s)[0][0]
        _, runner = _reach(REACHING, s, trials=4)
        w = runner.strengths("visual_reaching.drive")["command"]
        rows.append((model, climber, w))
    print(rows)
    for model, climber, w in rows:
        gain_model, gain_climber = model[0] - model[1], climber[0] - climber[1]
        better = "reach/by_model" if gain_model > gain_climber else "reach/by_climber"
        assert abs(gain_model - gain_climber) > 0.1
        assert w[better] > 0.6
