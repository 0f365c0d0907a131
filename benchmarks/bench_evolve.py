"""Where a generation of ``molc evolve`` goes: physics, interpreter, mutation + check, rules and
LTM, store, and the process pool's overhead (issue 10's benchmark).

A run on the embedded default (the packaged innate molecules on the fixed-torso NAO, 8 actors,
6 games, 2 s trials) goes ``--generations`` generations in this process (one worker). Every
phase is timed in CPU seconds of this process (the machine is shared: wall time would count the
other processes' slices): the loop's own phase timings (``assess``, ``rules``, ``vary``,
``record`` with the dumps) are read with ``time.process_time`` instead of the wall clock, and
the body's ``step``, its sensor reads (``read`` and the per-tick reader) and every atom
type's ``step`` and ``step_series`` (a deferred game's rows at once) are wrapped to sum the
physics, the body's sensor queries (joint states, the link states behind the centre of mass)
and the atoms' own work inside ``assess``. The interpreter is what ``assess`` spends beside
those (the tick loop, the deferred games' replay around their steps, trial setup, programs
built per generation, learned state set and taken).

With only the physics timed, the same generations run again (the wrappers above cost CPU
themselves, so that split overstates what is not physics), and the sensor reads those trials
asked for are timed on a bare fixed NAO: the floor any interpreter has while reads count as not
physics.

Then the same population's assessment of one generation runs in this process and on a pool of
2 workers (started beforehand, as a run keeps its pool across generations), side by side,
``--repeats`` times each, the text new to the workers each time as a new generation's is (wall
time: a pool's point is to use both cores), for the speed-up; and, from the workers' own CPU
seconds (/proc), the speed-up two free cores would give, which a loaded machine cannot show.

    python benchmarks/bench_evolve.py [--generations 3] [--repeats 2] [--json]
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import shutil
import tempfile
import time
from importlib import resources
from collections import Counter
from pathlib import Path
from typing import Any

from molc.dsl.parser import parse
from molc.evolve import assess, loop
from molc.evolve.store import RunStore


def _timed(cls: type, counter: str, spent: dict[str, float], method: str = "step") -> Any:
    """Wrap ``cls.method`` to add its CPU time to ``spent[counter]``; returns the undo."""
    step = cls.__dict__[method]

    def timed(self: Any, *a: Any, **k: Any) -> Any:
        t = time.process_time()
        try:
            return step(self, *a, **k)
        finally:
            spent[counter] += time.process_time() - t
            spent[counter + " calls"] += 1
    setattr(cls, method, timed)
    return lambda: setattr(cls, method, step)


def _timed_reads(cls: type, spent: dict[str, float]) -> Any:
    """Add to ``spent["body reads"]`` the CPU of every sensor read of ``cls``: each call of a
    reader (the interpreter's per-tick read: joint states, the centre of mass, ...) and of
    ``read`` (a trial's reset; a reader's other keys, counted once); returns the undo."""
    read, reader = cls.__dict__["read"], cls.__dict__["reader"]
    depth = [0]

    def timed(fn: Any) -> Any:
        def call(*a: Any, **k: Any) -> Any:
            if depth[0]:
                return fn(*a, **k)
            depth[0] += 1
            t = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                depth[0] -= 1
                spent["body reads"] += time.process_time() - t
                spent["body reads calls"] += 1
        return call

    cls.read = timed(read)
    cls.reader = lambda self, keys: timed(reader(self, keys))

    def undo() -> None:
        cls.read, cls.reader = read, reader
    return undo


def _timed_work(detail: bool = True) -> tuple[dict[str, float], Any]:
    """Sum the NAO's step (physics), and with ``detail`` its sensor reads and every atom type's
    step and series step (the atoms' own work); returns the counters and an undo. The two
    clock calls per wrapped step (about 0.2 us each, and the wrapper's own call) are counted in
    the shares they wrap or in the interpreter's, so with ``detail`` the split overstates what
    is not physics: ``detail=False`` times the body's step alone, once a tick, for the
    undistorted share."""
    from molc.interpreter.bodies.nao import NaoBody
    from molc.stdlib_atoms import standard_registry
    spent = {"physics": 0.0, "physics calls": 0, "atoms": 0.0, "atoms calls": 0,
             "body reads": 0.0, "body reads calls": 0}
    undo = [_timed(NaoBody, "physics", spent)]
    if detail:
        undo.append(_timed_reads(NaoBody, spent))
        registry = standard_registry()
        for name in registry.names():
            cls = registry[name]
            for method in ("step", "step_series"):  # (a series step never calls step)
                if method in cls.__dict__:
                    undo.append(_timed(cls, "atoms", spent, method))
    return spent, lambda: [u() for u in reversed(undo)]


def generations(directory: Path, count: int, detail: bool = True) -> list[dict[str, float]]:
    """``count`` generations of a new run of the default in ``directory``, each split into its
    phases (CPU seconds); with ``detail`` False only the physics is timed (see _timed_work)."""
    sources = [(f, resources.files("molc.molecules").joinpath(f).read_bytes())
               for f in loop.DEFAULT_SOURCES]
    loop.start(directory, loop.Options(sources=loop.DEFAULT_SOURCES), sources).close()
    spent, undo = _timed_work(detail)
    wall = loop.time.perf_counter
    loop.time.perf_counter = time.process_time  # the loop's phase timings in CPU seconds
    rows = []
    try:
        store = RunStore.open(directory)
        run = loop.Evolution(store, workers=1)
        try:
            for _ in range(count):
                before = dict(spent)
                t0 = time.process_time()
                s = run.step()
                total = time.process_time() - t0
                phases = store.generations()[-1]["timings"]
                physics = spent["physics"] - before["physics"]
                atoms = spent["atoms"] - before["atoms"]
                reads = spent["body reads"] - before["body reads"]
                rows.append({"generation": s.generation, "trials": s.trials,
                             "ticks": spent["physics calls"] - before["physics calls"],
                             "total": total, "physics": physics, "body reads": reads,
                             "atoms": atoms,
                             "interpreter": phases["assess"] - physics - reads - atoms,
                             "mutation + check": phases["vary"],
                             "rules + LTM": phases["rules"],
                             "store + dumps": total - phases["assess"] - phases["vary"]
                             - phases["rules"]})
        finally:
            store.close()
    finally:
        loop.time.perf_counter = wall
        undo()
    return rows


def _recorded_readers() -> tuple[Counter[tuple[str, ...]], Any]:
    """Count the key lists the interpreter asks the NAO's reader for (one reader per trial's
    program, valid across its trials); returns the counter and an undo."""
    from molc.interpreter.bodies.nao import NaoBody
    reader = NaoBody.__dict__["reader"]
    seen: Counter[tuple[str, ...]] = Counter()

    def recording(self: Any, keys: Any) -> Any:
        seen[tuple(keys)] += 1
        return reader(self, keys)
    NaoBody.reader = recording
    return seen, lambda: setattr(NaoBody, "reader", reader)


def floor(readers: Counter[tuple[str, ...]], ticks: int = 2000, repeats: int = 5
          ) -> dict[str, float]:
    """What no interpreter can avoid beside the physics: the fixed NAO stepping alone against
    stepping and reading, each tick, the keys the run's trials read (each key list weighted by
    how often the run asked for it), CPU per tick, the median of ``repeats`` alternated runs.
    The reads' share of such a tick is the least that a generation's "not physics" can be while
    the reads count as not physics."""
    import contextlib
    import io
    import statistics

    from molc.interpreter.bodies import make_body
    with contextlib.redirect_stdout(io.StringIO()):
        body = make_body("nao", mode="fixed")
    try:
        step, costs = body.step, []
        for keys, n in readers.items():
            read = body.reader(keys)
            runs: dict[str, list[float]] = {"step": [], "step + read": []}
            for r in range(repeats):
                for name, tick in (("step", step), ("step + read", lambda: (read(), step()))):
                    body.reset(r)
                    c = time.process_time()
                    for _ in range(ticks):
                        tick()
                    runs[name].append((time.process_time() - c) / ticks)
            costs.append((n, statistics.median(runs["step"]), statistics.median(runs["step + read"])))
    finally:
        body.close()
    n = sum(c[0] for c in costs)
    bare = sum(c[0] * c[1] for c in costs) / n
    read = sum(c[0] * c[2] for c in costs) / n
    return {"us per tick, step": bare * 1e6, "us per tick, step + read": read * 1e6,
            "read share": (read - bare) / read, "key lists": len(costs),
            "keys": sorted({k for keys in readers for k in keys})}


def _cpu(pid: int) -> float:
    """CPU seconds (user + system) a process has used so far (Linux /proc)."""
    with open(f"/proc/{pid}/stat", "rb") as f:
        fields = f.read().rsplit(b")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pool(directory: Path, repeats: int) -> dict[str, Any]:
    """One generation's assessment of the run's current population in this process and on 2
    workers, as a run does it: the text is new to the workers every time (a comment line
    appended, so each repeat is a new generation's text to them, which they check and build
    from the loop's parse of it), the workers are started beforehand and keep their bodies,
    and the pool orders the units by what it measured on the previous generation's population
    (assessed first, fresh: as a run's pool has just assessed it). Wall time is the speed-up
    on this machine; on a shared one the workers' own CPU seconds tell what it would be on
    two free cores: one process's CPU against the busier worker's (``cpu_speedup``)."""
    store = RunStore.open(directory)
    try:
        run = loop.Evolution(store, workers=1)
        module = parse(run.text, "<population>")
        units = assess.units(module, run.registry, run.spec)
        settings = run.options.settings()
        states = {m.name: loop.pickle.loads(run.states[loop._id(m)])
                  for m in module.molecules if loop._id(m) in run.states}
        before = store.population_text(store.last_generation())
    finally:
        store.close()
    best: dict[str, float] = {}

    def keep(key: str, value: float) -> None:
        best[key] = min(best.get(key, float("inf")), value)

    with assess.Pool(2) as two:
        # start its workers on the previous generation, whose costs order this one's units
        assess.assess(before, assess.units(parse(before, "<population>"), run.registry,
                                           run.spec), {}, settings, 1, pool=two)
        costs = dict(two.costs.last)  # each repeat starts from them, as a run would
        pids = [p.pid for p in multiprocessing.active_children()]  # the pool's: CPU read
        for r in range(repeats):
            two.costs.last = dict(costs)
            text = f"{run.text}# repeat {r}\n"
            parsed = parse(text, "<population>")  # the loop's own parse, given to assess
            t, c = time.perf_counter(), time.process_time()
            assess.assess(text, units, states, settings, 1, parsed=parsed)
            keep("wall_1", time.perf_counter() - t)
            keep("cpu_1", time.process_time() - c)
            before = [_cpu(p) for p in pids]
            t, c = time.perf_counter(), time.process_time()
            assess.assess(text, units, states, settings, 1, pool=two, parsed=parsed)
            keep("wall_2", time.perf_counter() - t)
            keep("parent_cpu_2", time.process_time() - c)
            spent = sorted(_cpu(p) - b for p, b in zip(pids, before))
            keep("worker_cpu_max", spent[-1])
            keep("worker_cpu_sum", sum(spent))
    return {"units": len(units), **best, "speedup": best["wall_1"] / best["wall_2"],
            "cpu_speedup": best["cpu_1"] / best["worker_cpu_max"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--generations", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-evolve-"))
    try:
        rows = generations(tmp / "run", args.generations)
        readers, undo = _recorded_readers()
        try:  # the same generations, only the physics timed: the share undistorted
            plain = generations(tmp / "plain", args.generations, detail=False)
        finally:
            undo()
        least = floor(readers)
        speed = pool(tmp / "run", args.repeats)
    finally:
        shutil.rmtree(tmp)
    plain_share = 1 - sum(r["physics"] for r in plain) / sum(r["total"] for r in plain)
    if args.json:
        print(json.dumps({"generations": rows, "plain generations": plain,
                          "not physics, plain": plain_share, "floor": least, "pool": speed},
                         indent=2))
        return
    keys = ("physics", "body reads", "atoms", "interpreter", "mutation + check",
            "rules + LTM", "store + dumps")
    print(f"{'gen':>3} {'trials':>6} {'ticks':>7} {'CPU s':>7}  " +
          "  ".join(f"{k:>15}" for k in keys))
    for r in rows:
        print(f"{r['generation']:>3} {r['trials']:>6} {r['ticks']:>7} {r['total']:>7.2f}  " +
              "  ".join(f"{r[k]:>8.2f} {100 * r[k] / r['total']:>5.1f} %" for k in keys))
    tot = {k: sum(r[k] for r in rows) for k in (*keys, "total")}
    rest = tot["total"] - tot["physics"] - tot["body reads"] - tot["atoms"] - tot["interpreter"]
    print(f"all: not physics {100 * (1 - tot['physics'] / tot['total']):.1f} % of a generation "
          f"(the body's sensor reads {100 * tot['body reads'] / tot['total']:.1f} %, "
          f"the atoms' steps {100 * tot['atoms'] / tot['total']:.1f} %, the interpreter "
          f"{100 * tot['interpreter'] / tot['total']:.1f} %, the rest "
          f"{100 * rest / tot['total']:.1f} %)")
    print(f"the same generations with only the physics timed (CPU {sum(r['total'] for r in plain):.2f} s, "
          f"{sum(r['trials'] for r in plain)} trials): not physics {100 * plain_share:.1f} %")
    print(f"floor: the fixed NAO stepping {least['us per tick, step']:.1f} us a tick, stepping and "
          f"reading the trials' keys {least['us per tick, step + read']:.1f} us: the reads are "
          f"{100 * least['read share']:.1f} % of such a tick ({', '.join(least['keys'])})")
    print(f"assessment of {speed['units']} units, wall: 1 worker {speed['wall_1']:.2f} s, "
          f"2 workers {speed['wall_2']:.2f} s: x{speed['speedup']:.2f}; CPU: 1 worker "
          f"{speed['cpu_1']:.2f} s, the busier of 2 workers {speed['worker_cpu_max']:.2f} s "
          f"(both {speed['worker_cpu_sum']:.2f} s): x{speed['cpu_speedup']:.2f} on two free "
          "cores")


if __name__ == "__main__":
    main()
