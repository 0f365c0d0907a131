"""Measuring functions for the paper's four behaviours on the simulated NAO (Fernando & Vasas
2013, Figs. 4-7), shared by ``tests/test_behaviour_*.py`` and ``benchmarks/bench_behaviours.py``.

Each function runs one seed of one variant (the packaged molecule or a control) and returns a
dict of floats. Distances are measured from the simulator's ground truth, not from the
molecule's memory. A control that loses what it should track is scored, not raised: a ball
not in view scores the worst image offset, ``LOST_OFFSET``; a hand or ball not in view the
worst hand-ball image distance, ``LOST_DISTANCE``. ``measure`` runs many seeds in worker
processes (the runs are independent; each builds its own PyBullet world)."""
from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from importlib import resources
from typing import Any, Callable, Sequence

import numpy as np

from molc.api import build, load_strict
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.runtime import Runner
from molc.stdlib_atoms import standard_registry
from molc.stdlib_atoms.information import discrete_mi, quantise

#: the seeds the tests assert on; development used 100-107 only
SEEDS = tuple(range(200, 216))
#: image coordinates are in [-1, 1] (x right, y up): the worst offset of a seen object from the
#: image centre, and the worst distance between two seen objects
LOST_OFFSET = math.sqrt(2.0)
LOST_DISTANCE = 2.0 * math.sqrt(2.0)


def source(name: str) -> str:
    return resources.files("molc.molecules").joinpath(name).read_text(encoding="utf-8")


def replace_once(text: str, old: str, new: str) -> str:
    """``text`` with the one occurrence of ``old`` replaced (a control's one change)."""
    if text.count(old) != 1:
        raise ValueError(f"{old!r} occurs {text.count(old)} times, not once")
    return text.replace(old, new)


def runner(text: str, seed: int, body: Any, **kw: Any) -> Runner:
    registry, spec = standard_registry(), get_body_spec("nao")
    module = load_strict(text, "behaviour.mol", registry=registry, body=spec).module
    return Runner(build(module, spec, registry, seed=seed), body, seed=seed, **kw)


def measure(fn: Callable[..., dict[str, float]], jobs: Sequence[tuple],
            workers: int | None = None) -> list[dict[str, float]]:
    """``fn(*job)`` for every job, in ``workers`` processes (default: the CPUs, at most 2)."""
    workers = workers or min(2, os.cpu_count() or 1)
    if workers == 1:
        return [fn(*job) for job in jobs]
    with ProcessPoolExecutor(workers) as ex:
        return list(ex.map(_call, [(fn, job) for job in jobs]))


def _call(item: tuple[Callable[..., dict[str, float]], tuple]) -> dict[str, float]:
    fn, job = item
    return fn(*job)


def _generator(seed: int, name: str) -> np.random.Generator:
    """A control's own stream for ``seed`` (independent of the runs' streams)."""
    return np.random.default_rng([abs(int(seed)), int.from_bytes(name.encode()[:8], "little")])


# -- Fig. 4: reacting to resistance ------------------------------------------------------------

RESISTANCE = "reacting_to_resistance.mol"
#: LElbowRoll where the obstacle stops the forearm (interpreter/bodies/scene.py)
STOP = -0.565
NEAR = 0.15
#: trials of the free arm in which the forward model learns from scratch, before the
#: obstruction is encountered
LEARN_TRIALS = 2
RESISTANCE_VARIANTS = ("molecule", "free", "random_walk", "constant")


def resistance_text(variant: str, seed: int) -> str:
    text = source(RESISTANCE)
    if variant == "random_walk":  # selection off: every candidate accepted
        return replace_once(text, "p_worse=0.0", "p_worse=1.0")
    if variant == "constant":     # no climber: one uniformly random command for the whole run
        start, end = text.index("  atom climb = "), text.index("  # Atom 4")
        c = float(_generator(seed, "constant").uniform(-1.0, 1.0))
        return text[:start] + (f"  atom climb = constant(value=[{c!r}]) {{\n"
                               "    out value -> elbow/command\n  }\n") + text[end:]
    return text


def resistance(variant: str, seed: int, seconds: float = 10.0) -> dict[str, float]:
    """The paper's scenario, "if an obstruction is encountered": LEARN_TRIALS trials of the
    free arm (the forward model learns from scratch), then one trial with the obstacle in
    place ("free": still without it). Returns the fraction of that trial, after its first 2 s,
    with the elbow within NEAR rad of the stop, and the game's score (the summed squared
    prediction error of the trial)."""
    free = make_body("nao", seed=seed, obstacle=False)
    blocked = free if variant == "free" else make_body("nao", seed=seed, obstacle=True)
    try:
        run = runner(resistance_text(variant, seed), seed, free)
        angles: list[float] = []
        run.mem.subscribe("sense/LElbowRoll", lambda key, v: angles.append(float(v)))
        for _ in range(LEARN_TRIALS):
            run.run_trial(seconds)
        run.body = blocked      # the obstruction appears between two trials
        angles.clear()
        trial = run.run_trial(seconds)
    finally:
        free.close()
        if blocked is not free:
            blocked.close()
    a = np.array(angles[200:])
    return {"near": float(np.mean(np.abs(a - STOP) < NEAR)),
            "surprise": float(trial.scores["elbow_surprise"])}


# -- Fig. 5: orienting to objects --------------------------------------------------------------

ORIENTING = "orienting_to_objects.mol"


def orienting_text(variant: str) -> str:
    text = source(ORIENTING)
    return replace_once(text, "gain=0.6", "gain=0.0") if variant == "gain0" else text


def orienting(variant: str, seed: int, seconds: float = 10.0) -> dict[str, float]:
    """One trial: the image offset of the red ball when first seen and at the end, |x| at the
    end, and the game's mean offset; a ball not in view at the end (or never) scores
    LOST_OFFSET (|x|: 1)."""
    body = make_body("nao", mode="fixed", scene="table", seed=seed)
    try:
        run = runner(orienting_text(variant), seed, body)
        seen: list[float] = []
        run.mem.subscribe("orient/target", lambda key, v: seen.append(float(np.linalg.norm(v))))
        trial = run.run_trial(seconds)
        final = body.read()
    finally:
        body.close()
    visible = final["vision/red_ball/visible"] > 0.5
    uv = np.asarray(final["vision/red_ball"], dtype=float)
    mean = -trial.scores["centred"] if seen else LOST_OFFSET
    return {"initial": seen[0] if seen else LOST_OFFSET,
            "final": float(np.linalg.norm(uv)) if visible else LOST_OFFSET,
            "final_x": float(abs(uv[0])) if visible else 1.0,
            "mean": float(mean) if math.isfinite(mean) else LOST_OFFSET,
            "lost": float(not visible)}


# -- Fig. 6: visual reaching -------------------------------------------------------------------

REACHING = "visual_reaching.mol"
#: the head on the table (the molecule's gaze) and the left hand 10 cm from the red ball, up
#: and to the left of it, in the top camera's view
START = {"HeadYaw": 0.46, "HeadPitch": 0.45, "LShoulderPitch": -0.2, "LShoulderRoll": 0.3,
         "LElbowRoll": -1.0}
REACH_TRIALS = 4
BOTH = "reach/by_model @ 0.5 | reach/by_climber @ 0.5"
#: variant -> (the change to the molecule's text, the Runner's path-evolution rate eta)
REACHING_VARIANTS = {
    "both": ((), 0.1),
    "model": (((BOTH, "reach/by_model @ 1 | reach/by_climber @ 0"),), 0.0),
    "climber": (((BOTH, "reach/by_model @ 0 | reach/by_climber @ 1"),), 0.0),
    # learning off: the inverse model's gain 0, the climber accepting every candidate
    "control": ((("gain=1.0", "gain=0.0"), ("goal=max,", "goal=max, p_worse=1.0,")), 0.0),
}


class _Distances:
    """A NAO that records the true hand-ball distances at every read (delegates the rest):
    in the image (NaN unless both are in view) and in the world (gripper frame to ball
    centre; with the 3 cm ball in the way it does not fall much below 0.05 m)."""

    def __init__(self, body: Any, ball: str = "red_ball") -> None:
        self.body, self.ball, self.log = body, ball, []

    def read(self, *args: Any, **kw: Any) -> Any:
        r = self.body.read(*args, **kw)
        pos, v = self.body.object_positions(), self.body.vision()
        seen = v["vision/LHand/visible"] > 0.5 and v[f"vision/{self.ball}/visible"] > 0.5
        img = float(np.linalg.norm(v["vision/LHand"] - v[f"vision/{self.ball}"])) if seen \
            else math.nan
        self.log.append((img, float(np.linalg.norm(pos["LHand"] - pos[self.ball]))))
        return r

    def __getattr__(self, name: str) -> Any:
        return getattr(self.body, name)


def reaching(variant: str, seed: int, seconds: float = 10.0) -> dict[str, float]:
    """REACH_TRIALS trials from START with the balls fixed. Per trial, the image distance at
    its first tick and over its last second (mean over ticks with both in view;
    LOST_DISTANCE if none), and the world distance likewise. Returns the last trial's
    figures, the mean image reduction per trial (``gain``), the inverse model's strength at
    the motor atom and the number of routes that held the arm."""
    changes, eta = REACHING_VARIANTS[variant]
    text = source(REACHING)
    for old, new in changes:
        text = replace_once(text, old, new)
    body = make_body("nao", seed=seed, balls="fixed", start_pose=START)
    rec = _Distances(body)
    rows = []
    try:
        run = runner(text, seed, rec, eta=eta)
        for _ in range(REACH_TRIALS):
            rec.log = []
            run.run_trial(seconds)
            a = np.array(rec.log)
            end = a[-100:, 0]
            img_end = float(np.nanmean(end)) if np.isfinite(end).any() else LOST_DISTANCE
            img_start = a[0, 0] if math.isfinite(a[0, 0]) else LOST_DISTANCE
            rows.append((img_start, img_end, a[0, 1], float(a[-100:, 1].mean())))
    finally:
        body.close()
    r = np.array(rows)
    w = run.strengths("visual_reaching.drive")["command"]
    used = {key for _, atom, _, key, _, _ in run.path_episodes if atom == "visual_reaching.drive"}
    return {"image_start": float(r[-1, 0]), "image_end": float(r[-1, 1]),
            "world_start": float(r[-1, 2]), "world_end": float(r[-1, 3]),
            "gain": float(np.mean(r[:, 0] - r[:, 1])), "world_mean": float(r[:, 3].mean()),
            "model_strength": float(w["reach/by_model"]), "routes": float(len(used))}


# -- Fig. 7: mutual information ----------------------------------------------------------------

INFORMATION = "mutual_information.mol"
MOTORS = ("motor/HeadYaw", "motor/LElbowRoll", "motor/RShoulderPitch", "motor/LKneePitch")
SENSORS = ("sense/HeadYaw", "sense/LShoulderRoll", "sense/LElbowRoll", "sense/LShoulderPitch",
           "sense/LWristYaw")
PAIRS = len(MOTORS) * len(SENSORS)
def pair_information(series: dict[str, np.ndarray], window: int = 200, lag: int = 4,
                     bins: int = 8, resolution: float = 0.001) -> np.ndarray:
    """Mean windowed MI (the measure atom's estimator and parameters) of every pair over the
    recorded run, indexed like the molecule's pairs (5 * motor + sensor)."""
    out = np.zeros(PAIRS)
    starts = range(lag + 100, len(series["sense/time"]) - window, 50)
    for m, mk in enumerate(MOTORS):
        for s, sk in enumerate(SENSORS):
            x, y = series[mk], series[sk]
            out[5 * m + s] = np.mean([
                discrete_mi(quantise(x[a - lag:a - lag + window], bins, resolution),
                            quantise(y[a:a + window], bins, resolution)) for a in starts])
    return out


def _windowed(x: np.ndarray, y: np.ndarray, ends: Sequence[int], window: int = 200,
              lag: int = 4, bins: int = 8, resolution: float = 0.001) -> float:
    """The measure atom's mean output over the windows ending at ``ends``."""
    return float(np.mean([discrete_mi(quantise(x[t - lag - window + 1:t - lag + 1], bins, resolution),
                                      quantise(y[t - window + 1:t + 1], bins, resolution))
                          for t in ends]))


def information(seed: int, seconds: float = 120.0,
                changes: Sequence[tuple[str, str]] = ()) -> dict[str, float]:
    """One trial of the molecule, recording every motor and sensor of the pairs and the
    climber's incumbent. Returns the MI table (``mi0`` ... ``mi19``, measured offline on the
    whole run), the climber's final incumbent (``best``), its table MI, and the first second
    from which the climber held the table's best pair to the end (``found``; ``inf`` if it
    did not). The control, random search over pairs (``random_*``), has the same budget and
    estimator: in each of the climber's evaluation periods it draws a pair uniformly and
    scores it by the measure atom's mean output over the period's scored ticks (computed on
    the recorded run), keeping the best score so far."""
    text = source(INFORMATION)
    for old, new in changes:
        text = replace_once(text, old, new)
    body = make_body("nao", mode="fixed", scene="table", seed=seed)
    keys = ("sense/time", *MOTORS, *SENSORS)
    rows: list[list[float]] = []
    held: list[int] = []
    try:
        run = runner(text, seed, body)
        mem, climber = run.mem, run.p.atom("sensorimotor_information.choose").instance

        def snapshot(key: str, value: object) -> None:  # once a tick, when the body writes time
            rows.append([float(np.ravel(mem.get(k))[0]) if k in mem else np.nan for k in keys])
            held.append(int(climber.learned_registers()["best"][0]))

        mem.subscribe("sense/time", snapshot)
        trial = run.run_trial(seconds)
    finally:
        body.close()
    data = np.array(rows)
    series = {k: data[:, i] for i, k in enumerate(keys)}
    mi = pair_information(series)
    target, dt = int(np.argmax(mi)), seconds / len(held)
    off = np.flatnonzero(np.asarray(held) != target)
    found = math.inf if held[-1] != target else (off[-1] + 1 if off.size else 0) * dt
    # random search: one draw per evaluation period of the climber (settle, then hold ticks)
    settle, hold = int(climber.p["settle"]), int(climber.p["hold"])
    period = settle + hold
    draws = _generator(seed, "random search").integers(0, PAIRS, len(held) // period)
    kept, kept_score, random_found = -1, -math.inf, math.inf
    for k, d in enumerate(draws):
        ends = range(k * period + settle, (k + 1) * period, 10)
        score = _windowed(series[MOTORS[d // 5]], series[SENSORS[d % 5]], ends)
        if score > kept_score:
            kept, kept_score = int(d), score
            random_found = (k + 1) * period * dt if kept == target else math.inf
    return {"best": float(held[-1]), "target": float(target), "found": float(found),
            "best_mi": float(mi[held[-1]]), "score": float(trial.scores["information_found"]),
            "random_best": float(kept), "random_best_mi": float(mi[kept]),
            "random_found": float(random_found),
            **{f"mi{i}": float(v) for i, v in enumerate(mi)}}


def table(rows: Sequence[dict[str, float]], key: str) -> np.ndarray:
    """One figure of every seed's row."""
    return np.array([r[key] for r in rows], dtype=float)
