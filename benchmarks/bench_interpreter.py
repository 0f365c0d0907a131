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
  file, and, with its game, on the alternative the engine was chosen against: a plain loop over
  per-atom closures (``closure_loop.py``) instead of the generated loop.

Every row is timed in CPU seconds of this process (the machine is shared: wall time would count
the other processes' time slices), from tick 50 to the end of the trial: the trial's body reset
(a rebuild of the PyBullet world, reported on its own) and setup are not per-tick costs. Then
``build_cost`` reports what the two loops cost to build for one trial, on the Fig. 4 molecule
and on chains of 100 and 1,000 expr atoms (the generated source compiled afresh each time).

    python benchmarks/bench_interpreter.py [--seconds 10] [--repeats 3] [--json]
"""
from __future__ import annotations

import argparse
import dataclasses
import contextlib
import io
import json
import math
import time
from importlib import resources
from typing import Any, Callable

from molc.api import load_module
from molc.interpreter import tickcode

import closure_loop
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
WORKLOADS = {"interpreter, its game": (GAMES, "generated"),
             "interpreter, 2 games": (("elbow_surprise", "elbow_learning_progress"), "generated"),
             "its game, closure loop": (GAMES, "closures")}
#: the two ways to write the tick loop that were measured against each other
BUILDERS = {"generated": tickcode.build_trial, "closures": closure_loop.build_trial}
#: what is timed: the process's CPU time (the machine is shared; wall time would count others)
CLOCK = time.process_time


def _runner(body_name: str, body: Any, games: tuple[str, ...],
            engine: str = "generated") -> Runner:
    """The reacting-to-resistance molecule with the named games of its file."""
    registry = standard_registry(plugins=False)
    spec = get_body_spec(body_name)
    text = resources.files("molc.molecules").joinpath("reacting_to_resistance.mol").read_text()
    if body_name == "arm":
        text = text.replace("LElbowRoll", "Elbow")
    module, _ = load_module(text, registry=registry, body=spec)
    module = dataclasses.replace(module, molecules=tuple(
        m for m in module.molecules if m.kind == "actor" or m.name in games))
    runner = Runner(compile_module(module, registry, spec, seed=0), body, seed=0)
    runner._build = BUILDERS[engine]
    return runner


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
                 engine: str = "generated") -> float:
    runner = _runner(body_name, body, games, engine)
    stamps: list[float] = []
    runner.progress = lambda n: stamps.append(CLOCK())
    runner.run(1, seconds)
    return CLOCK() - stamps[0]  # progress fires after tick 49, then every 50 ticks


def _replay(body: Any, ticks: int, sent: dict[int, dict[str, float]],
            step: Callable[[], None], read: Callable[[], Any] | None) -> float:
    body.reset(0)
    start = 0.0
    for tick in range(ticks):
        if tick == SKIP:
            start = CLOCK()
        if read is not None:
            read()
        commands = sent.get(tick)
        if commands:
            body.write(commands)
        step()
    return CLOCK() - start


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


def _chain(n: int) -> str:
    """An arm molecule of ``n`` chained expr atoms (a big program)."""
    atoms = "".join(f"  atom e{i} = expr x * 0.5 + 1 {{ in x <- c/e{i - 1}  out value -> c/e{i} }}\n"
                    for i in range(1, n))
    return ("language 1\nactor chain {\n  atom e0 = expr x { in x <- sense/Elbow  out value -> c/e0 }\n"
            f"{atoms}}}\ngame g {{\n  atom tot = accumulate(op=sum) {{ in x <- c/e{n - 1}  "
            "out value -> g/sum }\n  fitness max <- g/sum\n}\n")


def build_cost(repeats: int) -> dict[str, dict[str, float]]:
    """Milliseconds to build one trial's tick loop (the generated source compiled afresh, or
    the closures made), for the Fig. 4 molecule and for chains of expr atoms on the arm."""
    registry = standard_registry(plugins=False)
    spec = get_body_spec("arm")
    fig4 = resources.files("molc.molecules").joinpath("reacting_to_resistance.mol").read_text()
    programs = {"Fig. 4 molecule, its 2 games": fig4.replace("LElbowRoll", "Elbow"),
                **{f"{n} chained expr atoms": _chain(n) for n in (100, 1000)}}
    out: dict[str, dict[str, float]] = {}
    for label, text in programs.items():
        module, _ = load_module(text, registry=registry, body=spec)
        body = make_body("arm")
        for engine, build in BUILDERS.items():
            best = math.inf
            for _ in range(repeats):
                tickcode._CODES = tickcode._Codes()  # compile afresh
                runner = Runner(compile_module(module, registry, spec, seed=0), body, seed=0)
                timings: list[float] = []

                def timed_build(*args: Any, build: Any = build) -> Any:
                    t0 = time.perf_counter()
                    run = build(*args)
                    timings.append(time.perf_counter() - t0)
                    return run
                runner._build = timed_build
                runner.run(1, 0.05)
                best = min(best, timings[0])
            out.setdefault(label, {})[engine] = best * 1e3
        body.close()
    return out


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
    builds = build_cost(args.repeats)
    if args.json:
        print(json.dumps({**results, "loop build ms": builds}, indent=2))
        return
    for body, res in results.items():
        us = res["us per tick"]
        base = us.get("bare physics", us["body reader+step"])
        print(f"{body}: reset {res['reset ms']:.1f} ms, {res['commands sent']} commands")
        for k, v in us.items():
            print(f"  {k:22} {v:8.1f} us/tick  x{res['real time'][k]:8.1f} real time"
                  f"   cost x{v / base:5.3f} of the first row")
    print("building one trial's tick loop (ms):")
    for label, ms in builds.items():
        print(f"  {label:30} " + "   ".join(f"{k} {v:8.1f}" for k, v in ms.items()))


if __name__ == "__main__":
    main()
