"""A NAO that nothing moves stands still (issue 13, item 6).

Before the world was settled at build time (and before the soles were compliant and anchored),
an actor that moves nothing scored 0.40 m on the packaged ``cog_motion`` game and 0.28 rad on
``arm_motion`` in free mode: the stance rocked for ever. The bound here is set by what a motion
game must tell apart: a motionless robot scores under 1e-3 of what a gentle arm swing (0.3 rad
amplitude, 1 rad/s, one shoulder) scores on the same game, in the same mode, on every seed.
"""
from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from molc.api import evaluate
from molc.interpreter.bodies import make_body

GAMES = resources.files("molc.molecules").joinpath("innate_games.mol").read_text(encoding="utf-8")
MOTION_GAMES = GAMES[GAMES.index("game cog_motion"):GAMES.index("# Compression")]

IDLE = """language 1
actor idle {
  atom watch = expr t {
    in x <- sense/time
    out value -> idle/t
  }
}
""" + MOTION_GAMES

SWING = """language 1
actor swing {
  atom wave = expr 0.3 * sin(t) {
    in x <- sense/time
    out value -> swing/pitch
  }
  atom drive = motor(joints=[LShoulderPitch]) {
    in command <- swing/pitch
  }
}
""" + MOTION_GAMES


def _scores(text, mode, seed, trials=1):
    ev = evaluate(text, {"mode": mode, "obstacle": True}, seed=seed, trials=trials)
    return [t.scores for t in ev.trials]


@pytest.mark.parametrize("mode", ["fixed", "free"])
def test_a_motionless_robot_scores_about_zero_on_motion_games(mode):
    moving = _scores(SWING, mode, seed=0, trials=2)
    for seed in (0, 5):
        for trial in _scores(IDLE, mode, seed):
            for game in ("cog_motion", "arm_motion"):
                floor = min(t[game] for t in moving)
                assert floor > 0.01  # the reference moves: the bound below is not vacuous
                assert 0.0 <= trial[game] < 1e-3 * floor, (mode, seed, game, trial[game], floor)


def test_every_trial_starts_from_the_same_settled_state():
    """Trials after the first restore the settled state, bit for bit, whatever ran before."""
    idle = _scores(IDLE, "free", seed=3, trials=3)
    assert idle[0] == idle[1] == idle[2]
    swing_then_idle = _scores(SWING, "free", seed=3, trials=1)
    assert swing_then_idle != idle[:1]  # (the swing does move it)


@pytest.mark.parametrize("mode", ["fixed", "free"])
def test_the_reset_state_is_at_rest(mode):
    """The state a reset restores is at rest: no joint moves faster than 1e-3 rad/s (the arm
    swing above reaches 0.3 rad/s) and the CoM travels under 1e-4 m in 10 s, also from a start
    pose with the arms raised and the knees bent."""
    pose = {"LShoulderPitch": -0.5, "RShoulderPitch": -0.5, "LKneePitch": 0.3, "RKneePitch": 0.3,
            "LHipPitch": -0.15, "RHipPitch": -0.15, "LAnklePitch": -0.15, "RAnklePitch": -0.15}
    for start_pose in (None, pose):
        with make_body("nao", mode=mode, start_pose=start_pose) as body:
            r = body.reset(1)
            speeds = [abs(v) for k, v in r.items() if k.endswith("/velocity")]
            assert max(speeds) < 1e-3, max(speeds)
            com = [r["sense/com"]]
            for _ in range(1000):
                body.step()
                com.append(body.read(["sense/com"])["sense/com"])
            path = float(np.linalg.norm(np.diff(np.array(com), axis=0), axis=1).sum())
            assert path < 1e-4, (mode, start_pose, path)
            assert body.read()["sense/fall"] == 0.0
