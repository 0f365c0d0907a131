"""Issue 4's acceptance for Fig. 6 "Visual reaching" (Fernando & Vasas 2013): two pathways, an
inverse model and a stochastic hill climber, compete for the left arm; path evolution ("the
strength of alternative outflow paths to competing atoms is adjusted in proportion to the
reward obtained by the downstream atom using Oja's rule") should shift the motor atom's
strengths toward the pathway that reduces the hand-ball distance more.

The runtime's competing-source semantics (interpreter/runtime.py module doc) are tested first
on the fast planar arm with two routes of known quality; then the packaged molecule on the
NAO (``behaviours.reaching``: balls fixed, the arm starting 10 cm from the red ball) over the
seed block ``behaviours.SEEDS`` (not looked at while the tests were written): as it ships,
each pathway alone, and learning off. The assertions are on aggregates: 95 % bootstrap
intervals of paired per-seed differences that exclude 0. A hand or ball out of view at the
end of a trial scores the worst image distance (``behaviours.LOST_DISTANCE``)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from molc.api import build, load_strict
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.runtime import Runner
from molc.stdlib_atoms import standard_registry

sys.path.insert(0, str(Path(__file__).resolve().parent))
import behaviours as B  # noqa: E402
from stats import bootstrap, paired, wins  # noqa: E402


def _runner(text: str, body_name: str, seed: int, body=None, **kw):
    registry, spec = standard_registry(), get_body_spec(body_name)
    module = load_strict(text, "behaviour.mol", registry=registry, body=spec).module
    program = build(module, spec, registry, seed=seed)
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


#: seeds of the routes mechanism, a block not looked at while the assertions were written
ROUTE_SEEDS = tuple(range(300, 316))


def test_competing_routes_both_act_and_the_better_one_gains_strength() -> None:
    """Per seed, what must always hold (both routes tried, strengths a distribution); over the
    seeds, the claim: the better route ends with more than its starting half of the strength,
    and the reward of its episodes is higher than the worse route's."""
    good_w, reward_good, reward_bad = [], [], []
    for seed in ROUTE_SEEDS:
        r = _routes(seed)
        used = {key for _, atom, _, key, _, _ in r.path_episodes if atom == "routes.drive"}
        assert used == {"r/good", "r/bad"}          # the weaker route is tried too
        w = r.strengths("routes.drive")["command"]
        assert abs(sum(w.values()) - 1.0) < 1e-9 and min(w.values()) > 0
        good_w.append(w["r/good"])
        reward_good.append(np.mean([R for *_, key, _, R in r.path_episodes if key == "r/good"]))
        reward_bad.append(np.mean([R for *_, key, _, R in r.path_episodes if key == "r/bad"]))
    strength = bootstrap(good_w)
    assert strength.lo > 0.5, strength              # it gained strength from 0.5
    assert wins(good_w, [0.5] * len(good_w)) >= 0.75, good_w
    assert paired(reward_good, reward_bad).lo > 0   # the reward: improvement while in control


def test_route_choices_are_seeded() -> None:
    a, b, c = _routes(4), _routes(4), _routes(5)
    assert a.path_episodes == b.path_episodes
    assert a.strengths("routes.drive") == b.strengths("routes.drive")
    assert a.path_episodes != c.path_episodes


# -- Fig. 6 on the NAO -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def fig6() -> dict[str, dict[str, np.ndarray]]:
    """Every variant for every seed (about 12 s of CPU per seed)."""
    jobs = [(v, s) for v in B.REACHING_VARIANTS for s in B.SEEDS]
    rows = dict(zip(jobs, B.measure(B.reaching, jobs)))
    out = {v: {k: np.array([rows[v, s][k] for s in B.SEEDS]) for k in rows[v, B.SEEDS[0]]}
           for v in B.REACHING_VARIANTS}
    for v, t in out.items():
        print(v, {k: str(bootstrap(t[k])) for k in ("image_end", "world_end", "gain")})
    return out


@pytest.mark.slow
def test_fig6_reaching_reduces_the_hand_ball_distance(fig6) -> None:
    """The molecule as it ships, in its last trial: the hand ends nearer the ball than it
    started, in the image and in the world, and nearer in the image than with learning off
    (in the world the ball's own 3 cm put a floor of about 0.05 m under both: not asserted)."""
    both, control = fig6["both"], fig6["control"]
    for start, end in (("image_start", "image_end"), ("world_start", "world_end")):
        d = paired(both[start], both[end])
        assert d.lo > 0, (start, d)
    d = paired(control["image_end"], both["image_end"])
    assert d.lo > 0, d
    assert wins(control["image_end"], both["image_end"]) >= 0.75


@pytest.mark.slow
def test_fig6_path_evolution_favours_the_pathway_that_reduces_distance_more(fig6) -> None:
    """Each pathway alone, then both competing: the pathway that alone reduces the image
    distance more (per seed) gets most of the motor atom's strength, and both routes held the
    arm."""
    model, climber = fig6["model"]["gain"], fig6["climber"]["gain"]
    w = fig6["both"]["model_strength"]
    better = np.where(model > climber, w, 1.0 - w)  # the better pathway's strength, per seed
    assert bootstrap(better).lo > 0.5, bootstrap(better)
    assert np.mean(fig6["both"]["routes"] == 2) >= 0.75
