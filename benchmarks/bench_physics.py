"""Physics cost, side by side in one run: bare PyBullet stepping of the NAO vs the body's tick.

For each configuration it reports steps/s and the real-time factor (simulated s per wall s):

* ``bare``: ``stepSimulation`` alone on the body's own client, at the body's physics rate
  (one control tick = ``substeps`` physics steps of 10 ms / substeps);
* ``tick``: ``NaoBody.step()`` (bare stepping + IMU/fall bookkeeping);
* ``tick+read``: ``step()`` and a full ``read()`` of every sensor key each tick, what a trial pays;
* the pure-Python ``arm`` body for comparison.

``--reads``: the NAO's sensor reads, the current code against main's before the "reads" task
(``tests/nao_reads_reference.py``, a frozen copy), side by side in one run: two bodies (one of
each) driven through the same motion (every joint swept: the free robot falls; fixed, the arm
meets the obstacle), each tick one call of each key
list's reader on each (``perf_counter_ns`` around the call; the physics step is not timed), the
order of the two alternated; µs per read as the median over ``--rounds`` rounds of ``--ticks``
ticks. Key lists: each family (as a reader built for it alone), every key, the 64-molecule file
of ``bench_interpreter.py --population`` and the key lists one generation of ``molc evolve``'s
default asked for (weighted by how often). Fixed mode, and with ``--free`` the families in free
mode too.

Usage: ``python benchmarks/bench_physics.py --seconds 2 [--json]``,
``python benchmarks/bench_physics.py --reads [--rounds 7] [--ticks 300] [--free] [--json]``.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import sys
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from molc.interpreter.bodies import make_body


def _rate(fn: Callable[[], None], seconds: float) -> float:
    """Calls of ``fn`` per wall-clock second over about ``seconds``."""
    n, start = 0, time.perf_counter()
    deadline = start + seconds
    while True:
        for _ in range(50):
            fn()
        n += 50
        now = time.perf_counter()
        if now >= deadline:
            return n / (now - start)


def bench_nao(mode: str, seconds: float) -> list[dict[str, Any]]:
    body = make_body("nao", mode=mode)
    try:
        sub = body.substeps
        raw_step = body._pb.stepSimulation  # pybullet.stepSimulation bound to the body's client id
        # A moving arm so the solver has work (and the free robot keeps standing).
        body.write({"motor/LShoulderPitch": 0.5, "motor/LElbowRoll": -0.8, "motor/HeadYaw": 0.3})
        # Every measurement starts from the same state: reset, then the same commands.
        cmd = dict(body.commands)
        settings = (f"{100 * sub} Hz physics ({sub} substep{'s' if sub > 1 else ''}/10 ms tick), "
                    f"{body.solver_iterations} solver it., {len(body._revolute)} revolute joints")
        rows = []
        bare = _rate(raw_step, seconds)  # physics steps per second
        rows.append(dict(body=f"nao {mode}", what="bare stepSimulation", settings=settings,
                         steps_per_s=bare, ticks_per_s=bare / sub, realtime=bare / sub * 0.01))
        body.reset(0)
        body.write(cmd)
        tick = _rate(body.step, seconds)
        rows.append(dict(body=f"nao {mode}", what="body.step()", settings=settings,
                         steps_per_s=tick * sub, ticks_per_s=tick, realtime=tick * 0.01))
        body.reset(0)
        body.write(cmd)

        def step_read() -> None:
            body.step()
            body.read()

        full = _rate(step_read, seconds)
        rows.append(dict(body=f"nao {mode}", what="step()+read()", settings=settings,
                         steps_per_s=full * sub, ticks_per_s=full, realtime=full * 0.01))
        return rows
    finally:
        body.close()


def _tests_importable() -> None:
    """The reference body and the key lists live in ``tests/`` (no package): make them
    importable."""
    tests = str(Path(__file__).resolve().parent.parent / "tests")
    if tests not in sys.path:
        sys.path.insert(0, tests)


def _evolve_key_lists() -> list[tuple[tuple[str, ...], int]]:
    """The key lists one generation of ``molc evolve``'s default asked the NAO's reader for,
    with how often (``bench_evolve``'s recorder)."""
    import bench_evolve

    seen, undo = bench_evolve._recorded_readers()
    try:
        with tempfile.TemporaryDirectory(prefix="molc_reads_") as tmp:
            bench_evolve.generations(Path(tmp) / "run", 1, detail=False)
    finally:
        undo()
    return sorted(seen.items(), key=lambda kv: -kv[1])


def bench_reads(mode: str, key_lists: dict[str, Sequence[Sequence[str]] | Sequence[str]],
                weights: dict[str, Sequence[int]], rounds: int, ticks: int) -> list[dict[str, Any]]:
    """µs per read of each key list (or weighted mean over several lists), the current NaoBody
    against the reference, side by side on the same motion (see the module doc)."""
    _tests_importable()
    from nao_reads_reference import ReferenceNao
    from test_nao_reads import _commands

    new = make_body("nao", mode=mode, obstacle=True)
    ref = ReferenceNao(mode=mode, obstacle=True)
    perf = time.perf_counter_ns
    names = list(key_lists)
    lists = {n: [key_lists[n]] if isinstance(key_lists[n][0], str) else list(key_lists[n])
             for n in names}
    readers = {n: [(new.reader(k), ref.reader(k)) for k in lists[n]] for n in names}
    runs: dict[str, dict[str, list[float]]] = {n: {"new": [], "old": []} for n in names}
    try:
        for r in range(rounds):
            spent = {n: [[0, 0] for _ in lists[n]] for n in names}
            for body in (new, ref):
                body.reset(r)
            for tick in range(ticks):
                cmd = {k: v for k, v in _commands(new, tick).items()
                       if k[len("motor/"):] in new._revolute}
                for body in ((new, ref) if (tick + r) % 2 else (ref, new)):  # caches alike
                    body.write(cmd)
                    body.step()
                for n in names:
                    for i, pair in enumerate(readers[n]):
                        for which in ((0, 1) if (tick + r) % 2 else (1, 0)):
                            t = perf()
                            pair[which]()
                            spent[n][i][which] += perf() - t
            for n in names:
                w = weights.get(n) or [1] * len(lists[n])
                for which, label in ((0, "new"), (1, "old")):
                    runs[n][label].append(sum(wi * s[which] for wi, s in zip(w, spent[n]))
                                          / sum(w) / ticks / 1e3)
    finally:
        new.close()
        ref.close()
    rows = []
    for n in names:
        old, cur = statistics.median(runs[n]["old"]), statistics.median(runs[n]["new"])
        keys = sorted({k for ks in lists[n] for k in ks})
        rows.append(dict(mode=mode, keys=n, n_keys=len(keys), lists=len(lists[n]),
                         us_old=old, us_new=cur, ratio=cur / old))
    return rows


def main_reads(args: argparse.Namespace) -> int:
    """``--reads``: see the module doc."""
    _tests_importable()
    import bench_interpreter
    from test_nao_reads import key_families

    from molc.interpreter.bodies import get_body_spec

    families = key_families(get_body_spec("nao"))
    evolve = _evolve_key_lists()
    population = [k for k, _ in bench_interpreter.population(64).sensor_slots]
    fixed = {**families, "64-molecule file": population,
             "evolve default": [list(k) for k, _ in evolve]}
    rows = bench_reads("fixed", fixed, {"evolve default": [n for _, n in evolve]},
                       args.rounds, args.ticks)
    if args.free:
        rows += bench_reads("free", families, {}, args.rounds, args.ticks)
    if args.json:
        print(json.dumps({"python": platform.python_version(), "machine": platform.machine(),
                          "rounds": args.rounds, "ticks": args.ticks, "rows": rows,
                          "evolve key lists": [[list(k), n] for k, n in evolve]}, indent=2))
        return 0
    print(f"{'mode':<6} {'keys':<18} {'n':>3} {'old us/read':>11} {'new us/read':>11} "
          f"{'new/old':>8}")
    for r in rows:
        print(f"{r['mode']:<6} {r['keys']:<18} {r['n_keys']:>3} {r['us_old']:>11.2f} "
              f"{r['us_new']:>11.2f} {r['ratio']:>8.2f}")
    print(f"evolve default: {len(evolve)} key list(s), {sum(n for _, n in evolve)} readers; "
          f"medians of {args.rounds} rounds of {args.ticks} ticks")
    return 0


def bench_arm(seconds: float) -> list[dict[str, Any]]:
    arm = make_body("arm", obstacle=True)
    arm.write({"motor/Shoulder": 1.0, "motor/Elbow": 2.0})
    tick = _rate(arm.step, seconds)

    def step_read() -> None:
        arm.step()
        arm.read()

    full = _rate(step_read, seconds)
    settings = "pure Python, 10 ms tick"
    return [dict(body="arm", what="body.step()", settings=settings, steps_per_s=tick,
                 ticks_per_s=tick, realtime=tick * 0.01),
            dict(body="arm", what="step()+read()", settings=settings, steps_per_s=full,
                 ticks_per_s=full, realtime=full * 0.01)]


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """PyBullet's C code prints to fd 1 when it connects; keep that out of --json output."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="wall time per measurement")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--reads", action="store_true",
                    help="time the NAO's sensor reads against the code before the reads task")
    ap.add_argument("--rounds", type=int, default=7, help="--reads: rounds (median kept)")
    ap.add_argument("--ticks", type=int, default=300, help="--reads: ticks per round")
    ap.add_argument("--free", action="store_true", help="--reads: the families in free mode too")
    args = ap.parse_args(argv)
    if args.reads:
        with _quiet_stdout() if args.json else contextlib.nullcontext():
            if not args.json:
                return main_reads(args)
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                code = main_reads(args)
        print(out.getvalue(), end="")
        return code
    with _quiet_stdout() if args.json else contextlib.nullcontext():
        rows = bench_nao("fixed", args.seconds) + bench_nao("free", args.seconds) + bench_arm(args.seconds)
    if args.json:
        print(json.dumps({"python": platform.python_version(), "machine": platform.machine(),
                          "rows": rows}, indent=2))
        return 0
    print(f"{'body':<10} {'measure':<22} {'physics steps/s':>15} {'ticks/s':>10} {'x real time':>11}  settings")
    for r in rows:
        print(f"{r['body']:<10} {r['what']:<22} {r['steps_per_s']:>15.0f} {r['ticks_per_s']:>10.0f} "
              f"{r['realtime']:>11.1f}  {r['settings']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
