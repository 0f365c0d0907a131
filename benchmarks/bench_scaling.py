"""How the cost of a generation grows (issue 11, item 4): with population size, trial length
and workers, and the scheduling overhead per unit of work, side by side in one run.

1. *Population size*: one generation of the packaged innate molecules on the fixed-torso NAO
   (6 games, the default stopping rule: 3 to 6 trials per actor) for 8, 16, 32, 64 actors
   (``--quick``: 8, 16), with short trials (``--seconds``, default 1 s; the default run's are
   2 s), in this process (one worker). Timed in CPU seconds of this process (the machine is
   shared): the whole generation, its assessment, and every unit's own time (``_run_unit``
   wrapped here; the first unit of a generation also builds the program and the body).
2. *Trial length*: the same at 8 actors for several ``seconds`` (``--lengths``): the CPU time
   per trial fitted as ``setup + per_second * seconds``.
3. *Workers*: the assessment of one population (16 actors, as in 1) in this process and on a
   process pool (``molc.evolve.assess.Pool``) and a Ray pool (``RayPool``, skipped with a note
   when Ray is not installed) of 1 and 2 workers, started beforehand as a run keeps them,
   interleaved ``--repeats`` times, best wall time of each.
4. *Scheduling overhead per unit*: the planar arm (a NumPy body, so physics does not hide it),
   32 actors with one 0.02 s trial each (31 units): each unit's own time on a warm worker in
   this process, against the wall time per unit on each pool of 1 worker; the overhead is the
   difference (submitting, pickling the job and the result, the round trip), median over the
   repeats.
6. *Fixed cost of a trial* (``--fixed`` runs only this): generations 1 and later of a run at
   8 actors with short trials (``--fixed-seconds``, default 0.1 s), one worker kept across
   generations as a run keeps it: every trial's CPU less its tick loop's (the ``run`` the
   Runner's builder returns), i.e. the body's reset, the books and building the loop, of which
   the build on its own; and the Runner's construction per unit. Means and medians (a mean
   carries the rare costs: a compile, a garbage collection).
5. *Model*: a generation's wall time on W cores, simulated from the measured unit times of 1
   (list scheduling in the pools' order, longest trial share first, and LPT by measured time)
   with the measured per-unit overhead added to each unit, plus the serial rest (rules,
   variation, store) that no worker shares. Checked against 3's measured speed-up.

    python benchmarks/bench_scaling.py [--quick] [--json] [--seconds 1] [--repeats 3]
    python benchmarks/bench_scaling.py --fixed [--fixed-seconds 0.1] [--json]
"""
from __future__ import annotations

import argparse
import heapq
import json
import multiprocessing
import os
import statistics
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from molc.dsl.parser import parse
from molc.evolve import assess, loop
from molc.evolve.store import RunStore

#: the core counts the model simulates
CORES = (1, 2, 4, 8, 16, 32, 64, 128)
ARM = Path(__file__).resolve().parent.parent / "molecules" / "arm" / "sweep.mol"


def _load() -> dict[str, Any]:
    load1, load5, load15 = os.getloadavg()
    return {"load1": load1, "load5": load5, "load15": load15, "cpus": os.cpu_count()}


def _nao_sources() -> list[tuple[str, bytes]]:
    return [(f, resources.files("molc.molecules").joinpath(f).read_bytes())
            for f in loop.DEFAULT_SOURCES]


def _start(directory: Path, actors: int, seconds: float) -> None:
    loop.start(directory, loop.Options(actors=actors, seconds=seconds,
                                       sources=loop.DEFAULT_SOURCES), _nao_sources()).close()


def _population_input(directory: Path) -> tuple[str, list[assess.Unit], dict, assess.Settings]:
    """What generation 0 of the run in ``directory`` assesses (text, units, states,
    settings), as :meth:`molc.evolve.loop.Evolution.step` builds it."""
    with RunStore.open(directory) as store:
        run = loop.Evolution(store, workers=1)
        module = parse(run.text, "<population>")
        units = assess.units(module, run.registry, run.spec)
        states = {m.name: loop.pickle.loads(run.states[loop._id(m)])
                  for m in module.molecules if loop._id(m) in run.states}
        return run.text, units, states, run.options.settings()


def generation(directory: Path, actors: int, seconds: float) -> dict[str, Any]:
    """One generation in this process: CPU seconds of it, of its assessment, of each unit."""
    _start(directory, actors, seconds)
    units: list[dict[str, Any]] = []
    inner = assess._run_unit

    def timed(job: Any, worker: Any, progress: Any = None) -> Any:
        t = time.process_time()
        result = inner(job, worker, progress)
        units.append({"cpu": time.process_time() - t, "trials": len(result.trials),
                      "share": job.share, "molecules": len(job.unit.molecules)})
        return result
    assess._run_unit = timed
    wall_clock = loop.time.perf_counter
    loop.time.perf_counter = time.process_time  # the loop's phase timings in CPU seconds
    try:
        with RunStore.open(directory) as store:
            run = loop.Evolution(store, workers=1)
            try:
                t0, w0 = time.process_time(), wall_clock()
                s = run.step()
                cpu, wall = time.process_time() - t0, wall_clock() - w0
            finally:
                run.close()
            phases = store.generations()[-1]["timings"]
    finally:
        assess._run_unit = inner
        loop.time.perf_counter = wall_clock
    work = sum(u["cpu"] for u in units)
    return {"actors": actors, "seconds": seconds, "trials": s.trials, "units": len(units),
            "cpu": cpu, "wall": wall, "assess": phases["assess"], "units_cpu": work,
            "serial": cpu - phases["assess"], "per_trial": work / max(1, s.trials),
            "unit_times": units}


def fit_length(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """CPU per trial = setup + per_second * seconds (least squares over the rows)."""
    x = np.array([r["seconds"] for r in rows])
    y = np.array([r["per_trial"] for r in rows])
    if len(set(x)) < 2:
        return {"setup": float("nan"), "per_second": float("nan")}
    per_second, setup = np.polyfit(x, y, 1)
    return {"setup": float(setup), "per_second": float(per_second)}


def fixed_cost(directory: Path, seconds: float, generations: int = 4) -> dict[str, Any]:
    """Item 6: per trial, its CPU outside the tick loop (and the loop's build); per unit, the
    Runner's construction; generations 1 to ``generations - 1`` of a run in this process."""
    from molc.interpreter import runtime
    trials: list[float] = []
    loops: list[float] = []
    builds: list[float] = []
    inits: list[float] = []
    on = [False]
    build, run_trial, init = runtime.build_trial, runtime.Runner.run_trial, runtime.Runner.__init__

    def timed_build(*args: Any) -> Any:
        t = time.process_time()
        run = build(*args)
        took = time.process_time() - t

        def timed_run(ticks: int) -> Any:
            t = time.process_time()
            out = run(ticks)
            if on[0]:
                loops.append(time.process_time() - t)
                builds.append(took)
            return out
        return timed_run

    def timed_trial(self: Any, s: float) -> Any:
        t = time.process_time()
        out = run_trial(self, s)
        if on[0]:
            trials.append(time.process_time() - t)
        return out

    def timed_init(self: Any, *args: Any, **kw: Any) -> None:
        t = time.process_time()
        init(self, *args, **kw)
        self._build = timed_build
        if on[0]:
            inits.append(time.process_time() - t)
    runtime.Runner.run_trial, runtime.Runner.__init__ = timed_trial, timed_init
    try:
        _start(directory, 8, seconds)
        with RunStore.open(directory) as store:
            run = loop.Evolution(store, workers=1)
            try:
                for g in range(generations):
                    on[0] = g > 0
                    run.step()
            finally:
                run.close()
    finally:
        runtime.Runner.run_trial, runtime.Runner.__init__ = run_trial, init
    outside = [t - x for t, x in zip(trials, loops)]
    ms = 1e3
    return {"seconds": seconds, "generations": generations - 1, "trials": len(outside),
            "units": len(inits),
            "outside_mean_ms": ms * statistics.fmean(outside),
            "outside_median_ms": ms * statistics.median(outside),
            "build_mean_ms": ms * statistics.fmean(builds),
            "build_median_ms": ms * statistics.median(builds),
            "loop_median_ms": ms * statistics.median(loops),
            "runner_mean_ms": ms * statistics.fmean(inits),
            "runner_median_ms": ms * statistics.median(inits),
            "per_trial_ms": ms * (sum(outside) + sum(inits)) / len(outside)}


def _report_fixed(f: dict[str, Any]) -> None:
    print(f"fixed cost of a trial ({f['seconds']:g} s trials, {f['trials']} trials and "
          f"{f['units']} units in {f['generations']} generations, CPU ms, mean / median):")
    print(f"  outside the tick loop {f['outside_mean_ms']:.2f} / {f['outside_median_ms']:.2f}"
          f" (building the loop {f['build_mean_ms']:.2f} / {f['build_median_ms']:.2f}); "
          f"the loop {f['loop_median_ms']:.2f}")
    print(f"  the Runner per unit {f['runner_mean_ms']:.2f} / {f['runner_median_ms']:.2f}; "
          f"both per trial {f['per_trial_ms']:.2f}")


def _pools() -> tuple[dict[str, Callable[[int], Any]], list[str], Callable[[], None]]:
    """Makers of the pools to compare, by backend; the notes on what is skipped; the undo.
    Ray is started here with 3 CPUs, so that its pools of 1 and 2 actors (idle but for the
    one measured) live side by side on this machine's 2 cores."""
    makers: dict[str, Callable[[int], Any]] = {"process": assess.Pool}
    try:
        from molc.evolve.ray_pool import RayPool, require_ray
        ray = require_ray()
    except assess.BackendError as exc:
        return makers, [f"Ray skipped: {exc}"], lambda: None
    import logging
    ray.init(address="local", num_cpus=3, include_dashboard=False, log_to_driver=False,
             logging_level=logging.WARNING)
    makers["ray"] = RayPool
    return makers, [], ray.shutdown


def speedup(directory: Path, actors: int, seconds: float, repeats: int,
            makers: dict[str, Callable[[int], Any]]) -> dict[str, Any]:
    """One population's assessment in this process and on each pool of 1 and 2 workers,
    interleaved, best wall time (a pool's point is to use the cores)."""
    text, units, states, settings = _population_input(directory)
    best: dict[str, float] = {}
    pools = {}
    try:
        for backend, make in makers.items():
            for w in (1, 2):
                pools[f"{backend}_{w}"] = p = make(w)
                assess.assess(text, units, states, settings, 1, pool=p)  # start the workers
        for _ in range(repeats):
            t = time.perf_counter()
            assess.assess(text, units, states, settings, 1)
            best["here"] = min(best.get("here", float("inf")), time.perf_counter() - t)
            for key, p in pools.items():
                t = time.perf_counter()
                assess.assess(text, units, states, settings, 1, pool=p)
                best[key] = min(best.get(key, float("inf")), time.perf_counter() - t)
    finally:
        for p in pools.values():
            p.close()
    out: dict[str, Any] = {"actors": actors, "seconds": seconds, "units": len(units),
                           "wall": best}
    for backend in makers:
        out[f"{backend}_speedup"] = best[f"{backend}_1"] / best[f"{backend}_2"]
    return out


def _cpu_of(pids: Sequence[int]) -> float:
    """CPU seconds (user + system) the processes ``pids`` have used so far (Linux /proc)."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


def _worker_pids(pool: Any) -> list[int]:
    """The worker processes of a pool: a Ray pool says; a process pool's are this process's
    multiprocessing children (the pool is the only one this benchmark starts)."""
    if hasattr(pool, "pids"):
        return list(pool.pids)
    return [p.pid for p in multiprocessing.active_children()]


def overhead(directory: Path, repeats: int, makers: dict[str, Callable[[int], Any]],
             actors: int = 32, seconds: float = 0.02) -> dict[str, Any]:
    """The cost a pool adds per unit (arm, one short trial per actor), interleaved
    ``repeats`` times, medians: wall time per unit on a pool of one worker minus the unit's
    own wall time on a warm worker here, and the same in CPU time (this process's and the
    pool's workers'; Ray's own daemons not counted)."""
    text = ARM.read_text("utf-8")
    options = loop.Options(body="arm", seconds=seconds, actors=actors, games=3, min_trials=1,
                           max_trials=1, sources=(str(ARM),))
    loop.start(directory, options, [(str(ARM), text)]).close()
    text, units, states, settings = _population_input(directory)
    jobs = assess._jobs(text, units, states, settings, 1)
    worker = assess._Worker()
    wall: dict[str, list[float]] = {"own": [], **{b: [] for b in makers}}
    cpu: dict[str, list[float]] = {"own": [], **{b: [] for b in makers}}
    pools = {b: make(1) for b, make in makers.items()}
    try:
        for p in pools.values():
            assess.assess(text, units, states, settings, 1, pool=p)
        for job in jobs:
            assess._run_unit(job, worker)  # warm: the program built, the body made
        for _ in range(repeats):
            t, c = time.perf_counter(), time.process_time()
            for job in jobs:
                assess._run_unit(job, worker)
            wall["own"].append((time.perf_counter() - t) / len(jobs))
            cpu["own"].append((time.process_time() - c) / len(jobs))
            for backend, p in pools.items():
                pids = _worker_pids(p)
                t, c, w = time.perf_counter(), time.process_time(), _cpu_of(pids)
                assess.assess(text, units, states, settings, 1, pool=p)
                wall[backend].append((time.perf_counter() - t) / len(jobs))
                cpu[backend].append((time.process_time() - c + _cpu_of(pids) - w) / len(jobs))
    finally:
        worker.close()
        for p in pools.values():
            p.close()
    own_wall, own_cpu = statistics.median(wall["own"]), statistics.median(cpu["own"])
    out: dict[str, Any] = {"units": len(jobs), "seconds": seconds, "repeats": repeats,
                           "own_ms": 1e3 * own_wall, "own_cpu_ms": 1e3 * own_cpu}
    for backend in pools:
        w, c = statistics.median(wall[backend]), statistics.median(cpu[backend])
        out[f"{backend}_ms"] = 1e3 * w
        out[f"{backend}_overhead_ms"] = 1e3 * (w - own_wall)
        out[f"{backend}_cpu_ms"] = 1e3 * c
        out[f"{backend}_overhead_cpu_ms"] = 1e3 * (c - own_cpu)
    return out


def makespan(times: Sequence[float], cores: int) -> float:
    """List scheduling of ``times`` in the given order onto ``cores`` (each unit to the core
    free first): the time the last one ends."""
    free = [0.0] * cores
    for t in times:
        heapq.heapreplace(free, free[0] + t)
    return max(free)


def model(rows: Sequence[dict[str, Any]], overhead_s: float,
          cores: Sequence[int] = CORES) -> list[dict[str, Any]]:
    """Simulated wall time of each measured generation on ``cores``: the serial rest plus the
    makespan of its units (each + the overhead per unit; one core: no pool, no overhead) in
    the pools' order (trial share, longest first) and by LPT on the measured times."""
    out = []
    for r in rows:
        units = r["unit_times"]
        by_share = [u["cpu"] for u in sorted(units, key=lambda u: -u["share"])]
        by_time = sorted((u["cpu"] for u in units), reverse=True)
        row = {"actors": r["actors"], "units": len(units), "serial": r["serial"],
               "work": sum(by_time), "longest": by_time[0] if by_time else 0.0,
               "extrapolated": r.get("extrapolated", False)}
        for c in cores:
            extra = overhead_s if c > 1 else 0.0
            pool = makespan([t + extra for t in by_share], c)
            lpt = makespan([t + extra for t in by_time], c)
            row[c] = {"pool": r["serial"] + pool, "lpt": r["serial"] + lpt}
        out.append(row)
    return out


def extrapolate(rows: Sequence[dict[str, Any]], sizes: Sequence[int],
                seed: int = 0) -> list[dict[str, Any]]:
    """Generations of ``sizes`` actors made up from the measured ones: units drawn (seeded)
    from the largest measured generation's, as many per actor as it had; the serial rest from
    a power law fitted over the measured sizes (variation grows faster than linearly)."""
    if len(rows) < 2:
        return []
    big = max(rows, key=lambda r: r["actors"])
    b, a = np.polyfit(np.log([r["actors"] for r in rows]),
                      np.log([max(r["serial"], 1e-6) for r in rows]), 1)
    rng = np.random.default_rng(seed)
    out = []
    for n in sizes:
        k = max(1, round(len(big["unit_times"]) * n / big["actors"]))
        units = [big["unit_times"][i] for i in rng.integers(0, len(big["unit_times"]), k)]
        out.append({"actors": n, "unit_times": units, "serial": float(np.exp(a) * n ** b),
                    "serial_exponent": float(b), "extrapolated": True})
    return out


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 and 16 actors, 0.25 s trials, "
                    "one repeat: the same pipeline in under a minute")
    ap.add_argument("--seconds", type=float, default=None, help="trial length of 1 and 3 "
                    "(default 1, --quick 0.25)")
    ap.add_argument("--sizes", default=None, help="actors of 1 (default 8,16,32,64)")
    ap.add_argument("--lengths", default=None, help="trial lengths of 2 (default 0.25,0.5,1,2)")
    ap.add_argument("--repeats", type=int, default=None, help="of 3 and 4 (default 3 and 15)")
    ap.add_argument("--fixed", action="store_true", help="only the fixed cost of a trial (6)")
    ap.add_argument("--fixed-seconds", type=float, default=0.1, help="trial length of 6")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.fixed:
        with tempfile.TemporaryDirectory(prefix="bench-scaling-") as tmp:
            fixed = fixed_cost(Path(tmp) / "fixed", args.fixed_seconds)
        if args.json:
            print(json.dumps(fixed, indent=2))
        else:
            _report_fixed(fixed)
        return {"fixed": fixed}
    seconds = args.seconds or (0.25 if args.quick else 1.0)
    sizes = [int(x) for x in (args.sizes or ("8,16" if args.quick else "8,16,32,64")).split(",")]
    lengths = [float(x) for x in (args.lengths or ("0.25,0.5" if args.quick else
                                                   "0.25,0.5,1,2")).split(",")]
    repeats = args.repeats or (1 if args.quick else 3)
    out: dict[str, Any] = {"load_before": _load()}
    t_all = time.perf_counter()
    makers, out["notes"], stop_ray = _pools()
    with tempfile.TemporaryDirectory(prefix="bench-scaling-") as tmp:
        root = Path(tmp)
        out["overhead"] = overhead(root / "arm", 5 if args.quick else 5 * repeats, makers)
        out["population"] = [generation(root / f"n{n}", n, seconds) for n in sizes]
        out["length"] = [generation(root / f"len{s}", 8, s) for s in lengths]
        out["length_fit"] = fit_length(out["length"])
        out["fixed"] = fixed_cost(root / "fixed", 0.25 if args.quick else 0.1,
                                  2 if args.quick else 4)
        speed_n = 16 if 16 in sizes else sizes[0]
        try:
            out["workers"] = speedup(root / f"n{speed_n}", speed_n, seconds, repeats, makers)
        finally:
            stop_ray()
    o = out["overhead"]
    backend = "ray" if "ray_overhead_ms" in o else "process"  # a cluster is Ray's
    out["model_overhead"] = {"backend": backend, "ms": max(
        0.0, o[f"{backend}_overhead_ms"], o[f"{backend}_overhead_cpu_ms"])}
    made_up = extrapolate(out["population"], [2 * sizes[-1], 4 * sizes[-1]])
    out["model"] = model([*out["population"], *made_up], out["model_overhead"]["ms"] / 1e3)
    check = [r for r in out["population"] if r["actors"] == out["workers"]["actors"]]
    process_s = max(0.0, o["process_overhead_ms"], o["process_overhead_cpu_ms"]) / 1e3
    (m,) = model(check, process_s, (1, 2))
    out["model_check"] = {"actors": m["actors"], "speedup_2": (m[1]["pool"] - m["serial"]) /
                          (m[2]["pool"] - m["serial"]),
                          "measured": out["workers"].get("process_speedup")}
    out["load_after"] = _load()
    out["seconds_total"] = time.perf_counter() - t_all
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        report(out)
    return out


def report(out: dict[str, Any]) -> None:
    lb, la = out["load_before"], out["load_after"]
    print(f"machine: {lb['cpus']} cores, load {lb['load1']:.2f} before, {la['load1']:.2f} "
          f"after ({out['seconds_total']:.0f} s)")
    for note in out["notes"]:
        print(note)
    o = out["overhead"]
    print(f"\nscheduling overhead per unit (arm, {o['units']} units of one {o['seconds']} s "
          f"trial; own time {o['own_ms']:.2f} ms per unit on a warm worker here):")
    print(f"  (own CPU {o['own_cpu_ms']:.2f} ms per unit; medians of {o['repeats']} "
          "interleaved repeats)")
    for b in ("process", "ray"):
        if f"{b}_ms" in o:
            print(f"  {b:8s} pool of 1: wall {o[f'{b}_ms']:.2f} ms per unit, overhead "
                  f"{o[f'{b}_overhead_ms']:.2f} ms; CPU {o[f'{b}_cpu_ms']:.2f} ms, overhead "
                  f"{o[f'{b}_overhead_cpu_ms']:.2f} ms")
    print("\none generation, one process, CPU s (fixed NAO, 6 games; wall: its wall time):")
    print(f"{'actors':>6} {'s/trial':>7} {'trials':>6} {'units':>5} {'gen':>7} {'assess':>7} "
          f"{'serial':>7} {'per actor':>9} {'per trial':>9} {'wall':>7}")
    for r in [*out["population"], *out["length"]]:
        print(f"{r['actors']:>6} {r['seconds']:>7g} {r['trials']:>6} {r['units']:>5} "
              f"{r['cpu']:>7.2f} {r['assess']:>7.2f} {r['serial']:>7.2f} "
              f"{r['cpu'] / r['actors']:>9.3f} {r['per_trial']:>9.4f} {r['wall']:>7.2f}")
    f = out["length_fit"]
    print(f"CPU per trial = {f['setup'] * 1e3:.1f} ms + {f['per_second'] * 1e3:.1f} ms per "
          "simulated second (fit over the trial lengths)")
    _report_fixed(out["fixed"])
    w = out["workers"]
    print(f"\nassessment of {w['actors']} actors ({w['units']} units, {w['seconds']} s trials), "
          f"wall, best of the repeats: here {w['wall']['here']:.2f} s")
    for b in ("process", "ray"):
        if f"{b}_speedup" in w:
            print(f"  {b:8s} 1 worker {w['wall'][f'{b}_1']:.2f} s, 2 workers "
                  f"{w['wall'][f'{b}_2']:.2f} s: x{w[f'{b}_speedup']:.2f}")
    mo = out["model_overhead"]
    print(f"\nmodel: simulated wall s per generation on C cores: the serial rest + the units' "
          f"makespan, {mo['ms']:.2f} ms ({mo['backend']}) added per unit; in the pools' order "
          "/ by LPT; * extrapolated from the largest measured population:")
    cores = [c for c in out["model"][0] if isinstance(c, int)]
    print(f"{'actors':>7} {'units':>5} {'serial':>6} " +
          " ".join(f"{'C=' + str(c):>11}" for c in cores))
    for m in out["model"]:
        star = "*" if m["extrapolated"] else " "
        print(f"{m['actors']:>6}{star} {m['units']:>5} {m['serial']:>6.2f} " +
              " ".join(f"{m[c]['pool']:>5.2f}/{m[c]['lpt']:<5.2f}" for c in cores))
    c = out["model_check"]
    print(f"check: the model's assessment speed-up at 2 cores for {c['actors']} actors "
          f"x{c['speedup_2']:.2f} (process pool overhead); measured x"
          f"{c['measured'] if c['measured'] is not None else float('nan'):.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
