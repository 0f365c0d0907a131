"""What a unit of evolution's assessment costs besides its trials, and what a second worker
buys (issue 10, acceptance: "process overhead", "scaling from 1 to 2 workers").

The population: the Fig. 4 molecule with M-type copies (each its own unit: the copies write
renamed keys) plus the innate games, on the fixed-torso NAO, 2 s trials. Measured in one run:

* per unit, apart from its trials: building the program from the population's text (a worker
  does it once per text), binding a Runner (fresh atom instances of the whole population),
  setting and taking the learned states; and, once per worker, making the body;
* one 2 s trial;
* ``assess`` of the population with 1 worker (in this process) and with 2 (a :class:`Pool`
  kept across calls, as across generations; its first call, which starts the workers, apart),
  side by side (alternating, so a change of the machine's load falls on both), the speed-up.

    python benchmarks/bench_assess.py            # a table
    python benchmarks/bench_assess.py --json     # one JSON object
    python benchmarks/bench_assess.py --units 8 --trials 3 --repeat 2
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import pickle
import platform
import statistics
import time
from importlib import resources

import numpy as np

from molc.api import build, load_strict
from molc.dsl.mutate import Env, mutate
from molc.dsl.printer import print_module
from molc.evolve.assess import Pool, Settings, _jobs, _set_state, assess, units
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.runtime import Runner
from molc.stdlib_atoms import standard_registry


def population(n_units: int) -> str:
    """The Fig. 4 molecule and innate games, with copies until there are ``n_units`` units (the
    first seed whose copies stay disconnected)."""
    registry, spec = standard_registry(), get_body_spec("nao")
    files = resources.files("molc.molecules")
    text = files.joinpath("reacting_to_resistance.mol").read_text(encoding="utf-8") + \
        files.joinpath("innate_games.mol").read_text(encoding="utf-8").replace("language 1", "")
    base = load_strict(text, body=spec, registry=registry).module
    env = Env(registry, spec)
    for seed in range(100):
        module, rng = base, np.random.default_rng(seed)
        for _ in range(n_units - 1):
            module = mutate(module, rng, "duplicate", env, molecule="reacting_to_resistance").module
        if len(units(module, registry, spec)) == n_units:
            return print_module(module)
    raise SystemExit(f"no seed under 100 gives {n_units} disconnected units")


def _timed(fn, repeat: int) -> tuple[float, object]:
    """The median CPU seconds of ``fn()`` in this process (PyBullet DIRECT steps in it too: on
    a shared machine, wall time measures the other users), and its last result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        times.append(time.process_time() - t0)
    return statistics.median(times), out


def overhead(text: str, settings: Settings, repeat: int) -> dict[str, float]:
    """CPU seconds per unit (medians) of what is not trials, against one trial."""
    registry, spec = standard_registry(), get_body_spec(settings.body)
    module = load_strict(text, body=spec, registry=registry).module
    first = units(module, registry, spec)[0].molecules
    out: dict[str, float] = {}
    out["build"], program = _timed(
        lambda: build(load_strict(text, "p.mol", registry, spec).module, spec, registry), repeat)
    out["body"], body = _timed(lambda: make_body(settings.body, seed=0,
                                                  **dict(settings.body_options)), 1)
    try:
        out["bind"], runner = _timed(lambda: Runner(program, body, seed=1, initiators=first),
                                     repeat)
        out["trial"], _ = _timed(lambda: runner.run(1, settings.seconds), repeat)

        def take():
            return {m: {"atoms": {a.name: runner.atom_state(a.id) for a in program.atoms
                                  if a.molecule == m},
                        "strengths": {a.name: s for a in program.atoms
                                      if a.molecule == m and (s := runner.strengths(a.id))}}
                    for m in first}
        out["get_state"], states = _timed(take, repeat)
        fresh = Runner(program, body, seed=1, initiators=first)
        out["set_state"], _ = _timed(lambda: [_set_state(fresh, m, states[m]) for m in first],
                                     repeat)
    finally:
        body.close()
    # what crosses the process boundary per unit: the job there, the result back
    unit = units(module, registry, spec)[:1]
    job = _jobs(text, unit, {}, settings, 7)[0]
    result = assess(text, unit, {}, settings, 7)[0]
    out["pickle"], _ = _timed(lambda: pickle.loads(pickle.dumps(job)) and
                              pickle.loads(pickle.dumps(result)), repeat)
    out["job_bytes"], out["result_bytes"] = len(pickle.dumps(job)), len(pickle.dumps(result))
    out["per_unit"] = out["bind"] + out["get_state"] + out["set_state"] + out["pickle"]
    return out


def _children_cpu() -> dict[int, float]:
    """CPU seconds (user + system) used so far by each live child process (Linux /proc)."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for child in multiprocessing.active_children():
        try:
            with open(f"/proc/{child.pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            out[child.pid] = (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            pass
    return out


def scaling(text: str, settings: Settings, repeat: int) -> dict[str, object]:
    """Wall seconds of ``assess`` with 1 worker and with 2 (a kept pool), alternating; and the
    CPU seconds each used, for a load-independent view: on a loaded machine the wall ratio
    measures the scheduler, while CPU(1 worker) / max over the 2 workers of their CPU is the
    speed-up an idle machine would give (the parent's own CPU on a pool is ~0)."""
    registry, spec = standard_registry(), get_body_spec(settings.body)
    us = units(load_strict(text, body=spec, registry=registry).module, registry, spec)
    walls: dict[int, list[float]] = {1: [], 2: []}
    cpu_1: list[float] = []
    cpu_2: list[float] = []
    results = {}
    with Pool(2) as pool:
        t0 = time.perf_counter()  # the workers start, make their bodies, build the program
        results[2] = assess(text, us, {}, settings, 7, pool=pool)
        cold = time.perf_counter() - t0
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            results[1] = assess(text, us, {}, settings, 7, 1)
            walls[1].append(time.perf_counter() - t0)
            cpu_1.append(time.process_time() - c0)
            before = _children_cpu()
            t0 = time.perf_counter()
            results[2] = assess(text, us, {}, settings, 7, pool=pool)
            walls[2].append(time.perf_counter() - t0)
            after = _children_cpu()
            cpu_2.append(max(after[p] - before.get(p, 0.0) for p in after))
    same = pickle.dumps(results[1]) == pickle.dumps(results[2])
    w1, w2 = statistics.median(walls[1]), statistics.median(walls[2])
    c1, c2 = statistics.median(cpu_1), statistics.median(cpu_2)
    return {"units": len(us), "trials": sum(len(r.trials) for r in results[1]),
            "wall_1": w1, "wall_2": w2, "cold_2": cold, "speedup": w1 / w2, "identical": same,
            "cpu_1": c1, "cpu_2_max_worker": c2, "cpu_speedup": c1 / c2, "walls": walls}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--units", type=int, default=8)
    ap.add_argument("--trials", type=int, default=3, help="trials per molecule")
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    settings = Settings(seconds=args.seconds, min_trials=args.trials, max_trials=args.trials)
    text = population(args.units)
    report = {"python": platform.python_version(), "cpus": os.cpu_count(),
              "load": os.getloadavg()[0], "seconds": args.seconds,
              "overhead": overhead(text, settings, max(3, args.repeat)),
              "scaling": scaling(text, settings, args.repeat)}
    if args.json:
        print(json.dumps(report, indent=1))
        return
    o, s = report["overhead"], report["scaling"]
    print(f"fixed NAO, {args.seconds:g} s trials, {s['units']} units, {os.cpu_count()} CPUs, "
          f"load {report['load']:.1f} at the start")
    print("  CPU time of")
    for k in ("build", "body", "bind", "get_state", "set_state", "pickle", "trial"):
        print(f"  {k:10s} {o[k] * 1e3:9.1f} ms")
    print(f"  per unit (bind + states + pickle of {o['job_bytes']} B there, "
          f"{o['result_bytes']} B back) {o['per_unit'] * 1e3:.1f} ms = "
          f"{100 * o['per_unit'] / o['trial']:.1f} % of one trial; once per worker and "
          f"generation, the build: {100 * o['build'] / o['trial']:.0f} %")
    print(f"  assess, {s['trials']} trials: 1 worker {s['wall_1']:.1f} s, 2 workers "
          f"{s['wall_2']:.1f} s (a kept pool; its first call {s['cold_2']:.1f} s), speed-up "
          f"x{s['speedup']:.2f} (identical: {s['identical']})")
    print(f"  CPU: 1 worker {s['cpu_1']:.1f} s, the busier of 2 workers "
          f"{s['cpu_2_max_worker']:.1f} s: x{s['cpu_speedup']:.2f} on an idle machine")


if __name__ == "__main__":
    main()
