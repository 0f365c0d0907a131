"""Interpreter overhead over bare physics, side by side in one run, on the same motion.

For each body, the reacting-to-resistance molecule and its game run once under the interpreter
while the motor commands it sends are recorded. Then, in alternation (``--repeats``
rounds, the best of each row kept: this machine is shared and noisy):

* ``bare physics``: PyBullet's ``stepSimulation`` alone, replaying the recorded commands at the
  same ticks (so the arm moves and meets the obstacle exactly as under the interpreter: a
  resting arm is cheaper to simulate than a moving one);
* ``body reader+step``: the same replay through the body's API, reading the keys the program
  reads (``sensor_reader``) and stepping with ``body.step()``;
* ``interpreter``: ``molc run``'s Runner on a freshly compiled program with the same seed, so it
  sends the same commands: with the molecule's own game (the paper's), with both games of its
  file, and with the generated Python tick loop instead of the C engine (what runs where the
  optional extension was not built).

Every row is timed from tick 50 to the end of the trial: the trial's body reset (a rebuild of
the PyBullet world, reported on its own) and setup are not per-tick costs.

    python benchmarks/bench_interpreter.py [--seconds 10] [--repeats 3] [--json]
"""
from __future__ import annotations

import argparse
import dataclasses
import contextlib
import io
import json
import time
from importlib import resources
from typing import Any, Callable

from molc.api import load_module
from molc.interpreter.bodies import get_body_spec, make_body, sensor_reader
from molc.interpreter.compiler import compile_module
from molc.interpreter.runtime import Runner
from molc.stdlib_atoms import standard_registry

SKIP = 50  # ticks not timed at the start of each trial (as the Runner's progress reports)
#: the molecule with its game (the paper's: "the prediction error ... is maximized"), and with
#: both games of its file (the second, learning progress, is ours)
GAMES = ("elbow_surprise",)
#: label -> (games, tick engine: the C engine, or the generated Python loop it replaces where
#: no C compiler built it)
WORKLOADS = {"interpreter, its game": (GAMES, "auto"),
             "interpreter, 2 games": (("elbow_surprise", "elbow_learning_progress"), "auto"),
             "its game, Python engine": (GAMES, "python")}


def _runner(body_name: str, body: Any, games: tuple[str, ...], engine: str = "auto") -> Runner:
    """The reacting-to-resistance molecule with the named games of its file."""
    registry = standard_registry(plugins=False)
    spec = get_body_spec(body_name)
    text = resources.files("molc.molecules").joinpath("reacting_to_resistance.mol").read_text()
    if body_name == "arm":
        text = text.replace("LElbowRoll", "Elbow")
    module, _ = load_module(text, registry=registry, body=spec)
    module = dataclasses.replace(module, molecules=tuple(
        m for m in module.molecules if m.kind == "actor" or m.name in games))
    return Runner(compile_module(module, registry, spec, seed=0), body, seed=0, engine=engine)


def _record(body_name: str, body: Any, seconds: float,
            games: tuple[str, ...]) -> dict[int, dict[str, float]]:
    """The commands the interpreter sends in one trial, by tick."""
    sent: dict[int, dict[str, float]] = {}
    write = body.write

    def recording(commands: dict[str, float]) -> None:
        sent.setdefault(body._ticks, {}).update(commands)
        write(commands)
    body.write = recording
    _interpreter(body_name, body, seconds, games)
    del body.write  # the instance attribute goes, the method is back
    return sent


def _interpreter(body_name: str, body: Any, seconds: float, games: tuple[str, ...],
                 engine: str = "auto") -> float:
    runner = _runner(body_name, body, games, engine)
    stamps: list[float] = []
    runner.progress = lambda n: stamps.append(time.perf_counter())
    runner.run(1, seconds)
    return time.perf_counter() - stamps[0]  # progress fires after tick 49, then every 50 ticks


def _replay(body: Any, ticks: int, sent: dict[int, dict[str, float]],
            step: Callable[[], None], read: Callable[[], Any] | None) -> float:
    body.reset(0)
    start = 0.0
    for tick in range(ticks):
        if tick == SKIP:
            start = time.perf_counter()
        if read is not None:
            read()
        commands = sent.get(tick)
        if commands:
            body.write(commands)
        step()
    return time.perf_counter() - start


def measure(body_name: str, seconds: float, repeats: int, **opts: Any) -> dict[str, Any]:
    with contextlib.redirect_stdout(io.StringIO()):
        body = make_body(body_name, **opts)
    spec = get_body_spec(body_name)
    ticks = int(round(seconds / spec.tick_seconds))
    sent = _record(body_name, body, seconds, GAMES)  # (and a warm-up)
    keys = _runner(body_name, body, GAMES).sensor_keys
    rows: dict[str, list[float]] = {}
    read = sensor_reader(body, keys)
    if body_name == "nao":
        raw = body._pb.stepSimulation
        substeps = body.substeps

        def bare() -> None:
            for _ in range(substeps):
                raw()
    for _ in range(repeats):
        if body_name == "nao":
            rows.setdefault("bare physics", []).append(_replay(body, ticks, sent, bare, None))
        rows.setdefault("body reader+step", []).append(_replay(body, ticks, sent, body.step, read))
        for label, (games, engine) in WORKLOADS.items():
            rows.setdefault(label, []).append(_interpreter(body_name, body, seconds, games,
                                                           engine))
    t0 = time.perf_counter()
    body.reset(0)
    reset_ms = (time.perf_counter() - t0) * 1e3
    body.close()
    timed = (ticks - SKIP) * spec.tick_seconds
    best = {k: min(v) for k, v in rows.items()}
    return {"real time": {k: timed / v for k, v in best.items()},
            "us per tick": {k: v / (ticks - SKIP) * 1e6 for k, v in best.items()},
            "reset ms": reset_ms, "commands sent": sum(len(c) for c in sent.values())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per trial")
    ap.add_argument("--repeats", type=int, default=3, help="rounds; the best of each row is kept")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    results = {
        "nao fixed (14 joints, 100 Hz, obstacle)": measure("nao", args.seconds, args.repeats,
                                                           mode="fixed", obstacle=True),
        "nao free (26 joints, 200 Hz)": measure("nao", args.seconds, args.repeats, mode="free"),
        "arm": measure("arm", args.seconds, args.repeats)}
    if args.json:
        print(json.dumps(results, indent=2))
        return
    for body, res in results.items():
        us = res["us per tick"]
        base = us.get("bare physics", us["body reader+step"])
        print(f"{body}: reset {res['reset ms']:.1f} ms, {res['commands sent']} commands")
        for k, v in us.items():
            print(f"  {k:22} {v:8.1f} us/tick  x{res['real time'][k]:8.1f} real time"
                  f"   cost x{v / base:5.3f} of the first row")


if __name__ == "__main__":
    main()
