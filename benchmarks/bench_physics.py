"""Physics cost, side by side in one run: bare PyBullet stepping of the NAO vs the body's tick.

For each configuration it reports steps/s and the real-time factor (simulated s per wall s):

* ``bare``: ``stepSimulation`` alone on the body's own client, at the body's physics rate
  (one control tick = ``substeps`` physics steps of 10 ms / substeps);
* ``tick``: ``NaoBody.step()`` (bare stepping + IMU/fall bookkeeping);
* ``tick+read``: ``step()`` and a full ``read()`` of every sensor key each tick, what a trial pays;
* the pure-Python ``arm`` body for comparison.

Usage: ``python benchmarks/bench_physics.py --seconds 2 [--json]``.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import time
from typing import Any, Callable, Iterator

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
    args = ap.parse_args(argv)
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
