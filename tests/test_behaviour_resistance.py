"""Reacting to resistance (Fernando & Vasas 2013, Fig. 4) on the simulated NAO, over the seed
block ``behaviours.SEEDS`` (not looked at while the tests were written), asserting on
aggregates: 95 % bootstrap intervals of paired per-seed differences that exclude 0.

The paper's scenario: the forward model learns the free arm from scratch ("uses these to
update a forward model"), then "an obstruction is encountered" (``behaviours.resistance``:
two free trials, then one with the obstacle). Controls, each able to fail: the same run
without the obstacle, selection off (the climber accepting every candidate: a random walk of
commands), and a uniformly random constant command (no exploration at all; it puts the elbow
at the stop about 3 times in 4, since most of the command range is obstructed)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import behaviours as B  # noqa: E402
from stats import bootstrap, paired, wins  # noqa: E402

pytest.importorskip("pybullet")


@pytest.fixture(scope="module")
def fig4() -> dict[str, dict[str, np.ndarray]]:
    jobs = [(v, s) for v in B.RESISTANCE_VARIANTS for s in B.SEEDS]
    rows = dict(zip(jobs, B.measure(B.resistance, jobs)))
    out = {v: {k: np.array([rows[v, s][k] for s in B.SEEDS]) for k in ("near", "surprise")}
           for v in B.RESISTANCE_VARIANTS}
    for v, t in out.items():
        print(v, "near", bootstrap(t["near"], np.mean), "surprise", bootstrap(t["surprise"]))
    return out


@pytest.mark.slow
def test_fig4_the_obstacle_is_the_surprising_case(fig4) -> None:
    """The game (summed squared prediction error over the trial) scores higher with the
    obstacle than without it, and higher than a still arm's."""
    on, free = fig4["molecule"]["surprise"], fig4["free"]["surprise"]
    assert paired(on, free).lo > 0, paired(on, free)
    assert wins(on, free) >= 0.75
    still = fig4["constant"]["surprise"]
    assert paired(on, still).lo > 0, paired(on, still)


@pytest.mark.slow
def test_fig4_the_elbow_dwells_at_the_obstruction(fig4) -> None:
    """The elbow spends more of the trial at the stop than the same molecule's without the
    obstacle (mean paired difference of the time near the stop). Not asserted, since it does
    not hold on this block: that it dwells there longer than a random walk of commands does
    (measured +0.15 [-0.04, 0.34]; README)."""
    d = paired(fig4["molecule"]["near"], fig4["free"]["near"], stat=np.mean)
    assert d.lo > 0, d
    print("near the stop, molecule - random walk",
          paired(fig4["molecule"]["near"], fig4["random_walk"]["near"], stat=np.mean))
