"""The interpreter's own share of a Fig. 4 tick, with the physics taken out.

On a shared machine the overhead beside PyBullet (``bench_interpreter.py``) moves by several
points from run to run. This measures what the interpreter does, apart from the physics: one
trial of the reacting-to-resistance molecule and its game on the fixed NAO with the obstacle is
run for real, the readings the Runner takes recorded; then the same trial runs again on a
replay body that serves those readings (its ``write`` checks commands as the NAO's does, its
``step`` only counts), so the Runner makes exactly the same decisions and sends the same
commands (asserted) with no physics at all. Reported, from tick 50 to the end:

* ``us per tick``: CPU time per tick of that replayed trial (the best of ``--repeats``): the
  loop, the atoms and the bookkeeping warm in the caches (beside the physics they run colder,
  so ``bench_interpreter.py``'s overhead is larger);
* ``bytecodes per tick``: Python bytecodes executed per tick, by function (``sys.settrace``
  opcode events): deterministic, so two versions of the code compare on any machine.

    python benchmarks/tick_profile.py [--seconds 5] [--repeats 30] [--top 12] [--json]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import linecache
import sys
import time
from collections import Counter
from typing import Any, Callable

import bench_interpreter as bench
from molc.interpreter.bodies import make_body
from molc.interpreter.bodies.protocol import resolve_commands


class ReplayBody:
    """Serves the readings a real trial took, tick by tick; checks and records commands."""

    def __init__(self, spec: Any, commands: dict[str, float], readings: list[list[Any]]) -> None:
        self.spec, self._readings, self._start = spec, readings, dict(commands)
        self._ticks, self._targets = 0, dict(commands)
        self.sent: list[tuple[int, dict[str, float]]] = []

    @property
    def time(self) -> float:
        return self._ticks * self.spec.tick_seconds

    @property
    def commands(self) -> dict[str, float]:
        return dict(self._targets)

    def reset(self, seed: int) -> dict[str, Any]:
        self._ticks, self._targets = 0, dict(self._start)
        return {}

    def reader(self, keys: Any) -> Callable[[], list[Any]]:
        return lambda: self._readings[self._ticks]

    def write(self, commands: dict[str, float]) -> None:
        self._targets.update(resolve_commands(self.spec, commands))
        self.sent.append((self._ticks, dict(commands)))

    def step(self) -> None:
        self._ticks += 1

    def close(self) -> None:
        pass


def record(seconds: float) -> tuple[ReplayBody, list[tuple[int, dict[str, float]]]]:
    """A real trial on the fixed NAO: a replay body of its readings, and the commands sent."""
    with contextlib.redirect_stdout(io.StringIO()):
        nao = make_body("nao", mode="fixed", obstacle=True)
    runner = bench._runner("nao", nao, bench.GAMES)
    real = nao.reader(runner.sensor_keys)
    readings: list[list[Any]] = []
    sent: list[tuple[int, dict[str, float]]] = []

    def read() -> list[Any]:
        readings.append(real())
        return readings[-1]
    runner._reader = (nao, read)
    write = nao.write
    nao.write = lambda c: (sent.append((nao._ticks, dict(c))), write(c))  # type: ignore
    nao.reset(0)
    start = dict(nao.commands)
    runner.run(1, seconds)
    nao.close()
    return ReplayBody(nao.spec, start, readings), sent


def replayed(body: ReplayBody, sent: list[tuple[int, dict[str, float]]], seconds: float,
             progress: Callable[[int], None]) -> None:
    body.sent = []
    runner = bench._runner("nao", body, bench.GAMES)
    runner.progress = progress
    runner.run(1, seconds)
    assert body.sent == sent, "the replayed trial sent other commands than the real one"


def cpu_per_tick(body: ReplayBody, sent: Any, seconds: float) -> float:
    """CPU µs per tick of the replayed trial, from the progress call after tick 49 to the
    trial's last one (after its deferred games' replay, which their per-tick cost includes)."""
    stamps: list[float] = []
    replayed(body, sent, seconds, lambda n: stamps.append(time.process_time()))
    ticks = int(round(seconds / body.spec.tick_seconds)) - bench.SKIP
    return (stamps[-1] - stamps[0]) / ticks * 1e6


def _label(code: Any) -> str:
    """``file:qualified name``; a function of the generated loop by the atom it fires (the
    comment that heads its code), so that two atoms' pieces, or two types' ``step``, are not
    counted as one."""
    if not code.co_filename.startswith("<molc trial"):
        return f"{code.co_filename.rsplit('/', 1)[-1]}:{code.co_qualname}"
    heads = [ln.strip()[2:] for ln in linecache.getlines(code.co_filename)
             if ln.strip().startswith("# ")]
    if code.co_name == "fire" and heads:
        return f"<generated> {heads[0]}"
    return f"<generated tick loop>:{code.co_name}"


def bytecodes(body: ReplayBody, sent: Any, seconds: float) -> Counter[str]:
    """Bytecodes executed from tick 50 to the end, by function (:func:`_label`)."""
    counts: Counter[str] = Counter()
    labels: dict[Any, str] = {}
    on = [False]

    def local(frame: Any, event: str, arg: Any) -> Any:
        if event == "opcode" and on[0]:
            code = frame.f_code
            label = labels.get(code)
            if label is None:
                label = labels[code] = _label(code)
            counts[label] += 1
        return local

    def trace(frame: Any, event: str, arg: Any) -> Any:
        frame.f_trace_opcodes, frame.f_trace_lines = True, False
        return local
    sys.settrace(trace)
    try:
        replayed(body, sent, seconds, lambda n: on.__setitem__(0, True))
    finally:
        sys.settrace(None)
    return counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds of the trial")
    ap.add_argument("--repeats", type=int, default=30, help="timed replays; the best is kept")
    ap.add_argument("--top", type=int, default=12, help="functions listed")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    body, sent = record(args.seconds)
    best = min(cpu_per_tick(body, sent, args.seconds) for _ in range(args.repeats))
    counts = bytecodes(body, sent, args.seconds)
    ticks = int(round(args.seconds / body.spec.tick_seconds)) - bench.SKIP
    per = {k: v / ticks for k, v in counts.most_common()}
    result = {"us per tick": best, "bytecodes per tick": sum(per.values()),
              "by function": {k: round(v, 1) for k, v in list(per.items())[:args.top]}}
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"interpreter alone (replayed readings, no physics): {best:.2f} us per tick, "
          f"{result['bytecodes per tick']:.0f} bytecodes per tick")
    for k, v in result["by function"].items():
        print(f"  {v:7.1f}  {k}")


if __name__ == "__main__":
    main()
