"""Reacting to resistance (Fernando & Vasas 2013, Fig. 4), measured on the simulated NAO with
fixed seeds against controls. The packaged molecule is run as it ships; the controls are the
same molecule text with one parameter changed or the obstacle removed. (Fig. 6 is in
test_behaviour_reaching.py.)"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from molc.api import load_module
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.compiler import compile_module
from molc.interpreter.runtime import Runner
from molc.stdlib_atoms import standard_registry

ROOT = Path(__file__).resolve().parents[1]
#: LElbowRoll where the obstacle stops the forearm (interpreter/bodies/scene.py)
STOP = -0.565
NEAR = 0.15


class _Recorder:
    """A body that records some sensor keys at every read (delegates everything else)."""

    def __init__(self, body, keys):
        self.body, self.keys, self.log = body, tuple(keys), []

    def read(self, *args, **kw):
        r = self.body.read(*args, **kw)
        self.log.append({k: np.array(r[k], dtype=float) for k in self.keys})
        return r

    def __getattr__(self, name):
        return getattr(self.body, name)


def _run(text: str, seed: int, keys, trials: int = 1, seconds: float = 10.0, **body_opts):
    registry, spec = standard_registry(), get_body_spec("nao")
    module, _ = load_module(text, "behaviour.mol", registry=registry, body=spec)
    program = compile_module(module, registry, spec, seed=seed)
    body = make_body("nao", seed=seed, **body_opts)
    rec = _Recorder(body, keys)
    runner = Runner(program, rec, seed=seed)
    logs = []
    try:
        for _ in range(trials):
            rec.log = []
            runner.run_trial(seconds)
            logs.append(rec.log)
    finally:
        body.close()
    return runner, program, logs


# -- Fig. 4: reacting to resistance -----------------------------------------------------------

RESISTANCE = (ROOT / "molecules" / "reacting_to_resistance.mol").read_text()
RESISTANCE_SEEDS = range(8)


def _time_near_stop(text: str, seed: int, obstacle: bool) -> float:
    """Fraction of the trial (after its first 2 s) with the elbow within NEAR rad of the stop."""
    _, _, logs = _run(text, seed, ["sense/LElbowRoll"], obstacle=obstacle)
    a = np.array([x["sense/LElbowRoll"] for x in logs[0][200:]])
    return float(np.mean(np.abs(a - STOP) < NEAR))


@pytest.mark.slow
def test_fig4_hill_climber_dwells_at_the_obstacle() -> None:
    """Maximising the forward model's prediction error keeps the elbow at the obstruction:
    more time near the stop than the same molecule without the obstacle, and than the same
    molecule with selection switched off (p_worse=1: every candidate accepted, a random walk)."""
    random_walk = RESISTANCE.replace("p_worse=0.0", "p_worse=1.0")
    assert random_walk != RESISTANCE
    on = [_time_near_stop(RESISTANCE, s, True) for s in RESISTANCE_SEEDS]
    free = [_time_near_stop(RESISTANCE, s, False) for s in RESISTANCE_SEEDS]
    ctrl = [_time_near_stop(random_walk, s, True) for s in RESISTANCE_SEEDS]
    print("near stop: obstacle", np.round(on, 2), "free", np.round(free, 2),
          "random walk", np.round(ctrl, 2))
    # measured (seeds 0-7): obstacle >= 0.98 each; free <= 0.10; random walk 0.26-1.0, mean 0.71
    assert min(on) >= 0.9
    assert all(o - f >= 0.6 for o, f in zip(on, free))
    assert all(o >= c - 0.02 for o, c in zip(on, ctrl))
    assert np.mean(on) - np.mean(ctrl) >= 0.15
