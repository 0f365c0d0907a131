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
and on chains of 100 and 1,000 expr atoms (the generated code compiled afresh each time, and
found compiled: the code a worker keeps across units and generations).

    python benchmarks/bench_interpreter.py [--seconds 10] [--repeats 3] [--json]
    python benchmarks/bench_interpreter.py --population   # per tick against 1..64 molecules
    python benchmarks/bench_interpreter.py --reset        # the NAO's trial reset: restore, rebuild
    python benchmarks/bench_interpreter.py --trial-cost   # a trial beside its ticks, 64 molecules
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

from molc.api import build, evaluate, load_strict
from molc.interpreter import tickcode
from molc.interpreter.tickcode import Deferred
from molc.interpreter.runtime import Runner

import closure_loop
from molc.interpreter.bodies import get_body_spec, make_body, sensor_reader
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


def _program(body_name: str, games: tuple[str, ...]) -> Any:
    """The reacting-to-resistance molecule with the named games of its file."""
    registry = standard_registry(plugins=False)
    spec = get_body_spec(body_name)
    text = resources.files("molc.molecules").joinpath("reacting_to_resistance.mol").read_text()
    if body_name == "arm":
        text = text.replace("LElbowRoll", "Elbow")
    module = load_strict(text, registry=registry, body=spec).module
    module = dataclasses.replace(module, molecules=tuple(
        m for m in module.molecules if m.kind == "actor" or m.name in games))
    return build(module, spec, registry)


def _runner(body_name: str, body: Any, games: tuple[str, ...],
            engine: str = "generated") -> Runner:
    """A Runner of :func:`_program` on ``body``, its tick loop written by ``engine`` (the
    generated loop molc runs, or the closure loop it was measured against)."""
    runner = Runner(_program(body_name, games), body, seed=0)
    runner._build = BUILDERS[engine]
    if engine == "closures":  # it steps every game live, as the generated loop once did
        runner._replays.plan_for = lambda molecule, games: Deferred()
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
    program = _program(body_name, GAMES)
    read = {s for a in program.atoms for ci in a.inputs for s in ci.slots}
    keys = [k for k, s in program.sensor_slots if s in read]  # what the Runner reads per tick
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


def population(k: int, seed: int = 0) -> Any:
    """The Fig. 4 file grown by the ``duplicate`` operator until it has ``k`` actor molecules
    (the games the operator duplicates on the way included), compiled for the fixed NAO. The
    operator lets the games that observe a molecule observe its copy too, so here every game
    observes (nearly) every molecule: no game can be skipped."""
    import numpy as np

    from molc.dsl.mutate import Env, mutate

    registry = standard_registry(plugins=False)
    spec = get_body_spec("nao")
    text = resources.files("molc.molecules").joinpath("reacting_to_resistance.mol").read_text()
    module = load_strict(text, registry=registry, body=spec).module
    rng = np.random.default_rng(seed)
    while sum(m.kind == "actor" for m in module.molecules) < k:
        module = mutate(module, rng, "duplicate", Env(registry, spec)).module
    return build(module, spec, registry)


def own_games(k: int) -> Any:
    """``k`` copies of the Fig. 4 file in one file, each molecule with its own two games (its
    names and keys suffixed): the population of independent individuals that game skipping is
    for (a trial steps only its molecule's games)."""
    registry = standard_registry(plugins=False)
    spec = get_body_spec("nao")
    text = resources.files("molc.molecules").joinpath("reacting_to_resistance.mol").read_text()
    head, body = text.split("language 1\n", 1)
    parts = [head + "language 1\n", body]
    for i in range(1, k):
        copy = body
        for name in ("elbow_learning_progress", "elbow_surprise", "reacting_to_resistance"):
            copy = copy.replace(name, f"{name}_{i}")
        parts.append(copy.replace("elbow/", f"elbow{i}/"))
    return build(load_strict("".join(parts), registry=registry, body=spec).module, spec,
                 registry)


def measure_population(build: Callable[[int], Any], sizes: tuple[int, ...], seconds: float,
                       trials: int, repeats: int, skip: bool = True) -> dict[str, Any]:
    """Per-tick cost of a trial against the number of molecules in the file (fixed NAO with
    the obstacle, same run): each row runs ``trials`` trials (so as many different molecules)
    and keeps, over ``repeats`` rounds, the best mean per-tick time from tick 50 to the end.
    ``skip`` False: every game steps in every trial (what the runtime did before)."""
    programs = {k: build(k) for k in sizes}
    if not skip:
        programs = {k: dataclasses.replace(p, observers={m: tuple(range(len(p.games)))
                                                         for m in p.observers})
                    for k, p in programs.items()}
    with contextlib.redirect_stdout(io.StringIO()):
        body = make_body("nao", mode="fixed", obstacle=True)
    ticks = int(round(seconds / 0.01))
    best: dict[int, float] = {}
    for _ in range(repeats):
        for k, program in programs.items():
            # progress: 50 after tick 49 and every 50 ticks, then once at each trial's end
            calls: list[tuple[float, int]] = []
            evaluate(program, seed=0, trials=trials, seconds=seconds, live_body=body,
                     progress=lambda n: calls.append((time.perf_counter(), n)))
            per_tick, stamps = [], []
            for t, n in calls:
                if n == 50:
                    stamps.append(t)
                    continue
                # to the trial's end call, after its deferred games' replay and its books
                per_tick.append((t - stamps[0]) / (50 * (len(stamps) - 1) + n))
                stamps = []
            best[k] = min(best.get(k, math.inf), sum(per_tick) / len(per_tick))
    body.close()
    def stepped(p: Any) -> float:  # games stepped per trial, on average over the molecules
        return sum(len(v) for m, v in p.observers.items() if m is not None) / \
            max(1, len(p.observers) - 1)
    return {str(k): {"atoms": len(programs[k].atoms), "games": len(programs[k].games),
                     "games stepped": round(stepped(programs[k]), 1),
                     "us per tick": best[k] * 1e6, "x one molecule": best[k] / best[sizes[0]]}
            for k in sizes} | {"ticks per trial": ticks}


def measure_reset(repeats: int) -> dict[str, dict[str, float]]:
    """A trial's body reset on the NAO: restoring the saved world (what ``reset`` does) against
    rebuilding it from scratch (``rebuild``, what every reset did before), interleaved; the
    median of ``repeats`` of each, in ms."""
    out = {}
    for mode in ("fixed", "free"):
        with contextlib.redirect_stdout(io.StringIO()):
            body = make_body("nao", mode=mode, obstacle=True)
        times: dict[str, list[float]] = {"restore (reset)": [], "rebuild": []}
        for i in range(repeats):
            for label, fn in (("restore (reset)", body.reset), ("rebuild", body.rebuild)):
                body.write({"motor/LElbowRoll": -0.3})
                for _ in range(20):
                    body.step()
                t0 = time.perf_counter()
                fn(i)
                times[label].append((time.perf_counter() - t0) * 1e3)
        body.close()
        out[f"nao {mode}"] = {k: sorted(v)[len(v) // 2] for k, v in times.items()}
    return out


def _chain(n: int) -> str:
    """An arm molecule of ``n`` chained expr atoms (a big program)."""
    atoms = "".join(f"  atom e{i} = expr x * 0.5 + 1 {{ in x <- c/e{i - 1}  out value -> c/e{i} }}\n"
                    for i in range(1, n))
    return ("language 1\nactor chain {\n  atom e0 = expr x { in x <- sense/Elbow  out value -> c/e0 }\n"
            f"{atoms}}}\ngame g {{\n  atom tot = accumulate(op=sum) {{ in x <- c/e{n - 1}  "
            "out value -> g/sum }\n  fitness max <- g/sum\n}\n")


def build_cost(repeats: int) -> dict[str, dict[str, float]]:
    """Milliseconds to build one trial's tick loop (the generated code compiled afresh, the
    generated code found compiled in a :class:`~molc.interpreter.tickcode.TrialCodes` that
    outlived the Runner, as an evolution worker's does, or the closures made), for the Fig. 4
    molecule and for chains of expr atoms on the arm."""
    registry = standard_registry(plugins=False)
    spec = get_body_spec("arm")
    fig4 = resources.files("molc.molecules").joinpath("reacting_to_resistance.mol").read_text()
    programs = {"Fig. 4 molecule, its 2 games": fig4.replace("LElbowRoll", "Elbow"),
                **{f"{n} chained expr atoms": _chain(n) for n in (100, 1000)}}
    engines = {"generated": ("generated", False), "generated, code kept": ("generated", True),
               "closures": ("closures", False)}
    out: dict[str, dict[str, float]] = {}
    for label, text in programs.items():
        program = build(load_strict(text, registry=registry, body=spec).module, spec, registry)
        body = make_body("arm")
        kept = tickcode.TrialCodes()
        for engine, (name, keep) in engines.items():
            builder = BUILDERS[name]
            best = math.inf
            if keep:  # what a run before compiled
                Runner(program, body, seed=0, codes=kept).run(1, 0.05)
            for _ in range(repeats):
                # a fresh Runner compiles afresh, unless given the codes a run before kept
                runner = Runner(program, body, seed=0, codes=kept if keep else None)
                if engine == "closures":
                    runner._replays.plan_for = lambda molecule, games: Deferred()
                timings: list[float] = []

                def timed_build(*args: Any, builder: Any = builder) -> Any:
                    t0 = time.perf_counter()
                    run = builder(*args)
                    timings.append(time.perf_counter() - t0)
                    return run
                runner._build = timed_build
                runner.run(1, 0.05)
                best = min(best, timings[0])
            out.setdefault(label, {})[engine] = best * 1e3
        body.close()
    return out


def measure_trial_cost(k: int, warm: int = 8, timed: int = 16, seconds: float = 2.0
                       ) -> dict[str, float]:
    """A trial's cost beside its ticks, in a run of the ``k``-molecule file made by
    ``duplicate``: one Runner, ``warm`` trials, then ``timed`` trials of molecules not run
    before (each builds its loop), CPU ms per trial: the whole trial, its tick loop (the replays
    it asks for included), building the loop, and the rest (the end's replay, the crediting,
    the resets)."""
    program = population(k)
    with contextlib.redirect_stdout(io.StringIO()):
        body = make_body("nao", mode="fixed", obstacle=True)
    runner = Runner(program, body, seed=0)
    spent = {"loop": 0.0, "build": 0.0}

    def timed_build(*args: Any) -> Any:
        t0 = CLOCK()
        run = tickcode.build_trial(*args)
        spent["build"] += CLOCK() - t0

        def timed_run(ticks: int) -> Any:
            t1 = CLOCK()
            try:
                return run(ticks)
            finally:
                spent["loop"] += CLOCK() - t1
        return timed_run
    runner._build = timed_build
    for _ in range(warm):
        runner.run_trial(seconds)
    spent.update(loop=0.0, build=0.0)
    t0 = CLOCK()
    for _ in range(timed):
        runner.run_trial(seconds)
    total = CLOCK() - t0
    body.close()
    ms = {"trial": total, "tick loop": spent["loop"], "build": spent["build"],
          "rest": total - spent["loop"] - spent["build"]}
    return {key: v / timed * 1e3 for key, v in ms.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per trial")
    ap.add_argument("--repeats", type=int, default=3, help="rounds; the best of each row is kept")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--population", action="store_true",
                    help="only the per-tick cost against 1..64 molecules (2 s trials)")
    ap.add_argument("--reset", action="store_true", help="only the NAO's trial reset time")
    ap.add_argument("--trial-cost", action="store_true",
                    help="only a trial's cost beside its ticks, 64 molecules (CPU ms a trial)")
    args = ap.parse_args()
    if args.trial_cost:
        print(json.dumps(measure_trial_cost(64), indent=2))
        return
    if args.population or args.reset:
        extra: dict[str, Any] = {}
        if args.reset:
            extra["reset ms (median)"] = measure_reset(max(20, 10 * args.repeats))
        if args.population:
            sizes = (1, 4, 16, 32, 64)
            extra["molecules with their own games"] = measure_population(
                own_games, sizes, 2.0, 4, args.repeats)
            extra["their own games, no game skipped"] = measure_population(
                own_games, (1, 64), 2.0, 4, args.repeats, skip=False)
            extra["molecules made by duplicate"] = measure_population(
                population, sizes, 2.0, 4, args.repeats)
        print(json.dumps(extra, indent=2))
        return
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
