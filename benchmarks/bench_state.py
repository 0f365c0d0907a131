"""Cost of taking and setting an atom's full state (``get_state`` / ``set_state``), in
microseconds per call, for every standard atom type at its default parameters, beside the
size of the pickled state and the type's own cost per step measured in the same run.

Each atom first runs ``--warm`` steps on the inputs of ``bench_atoms.py`` (3-vectors where a
port takes any shape), so that its windows are full and its models fitted; the figure is the
median over rounds of the mean over ``--calls`` calls.

    python benchmarks/bench_state.py            # a table
    python benchmarks/bench_state.py --json     # machine-readable
    python benchmarks/bench_state.py --only forward_model,kmeans
"""
from __future__ import annotations

import argparse
import json
import pickle
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_atoms import JOINTS, LIMITS, _inputs  # noqa: E402  (the same inputs and body)

from molc.stdlib_atoms import standard_registry  # noqa: E402
from molc.stdlib_atoms.contract import AtomContext, AtomType  # noqa: E402


def _atom(cls: type[AtomType], seed: int) -> AtomType:
    params = cls.with_defaults({"joints": JOINTS} if cls.param("joints") else {})
    names = tuple(p.name for p in cls.inputs) + (("aux",) if cls.variadic_inputs else ())
    ctx = AtomContext(joints=JOINTS, joint_limits=LIMITS, input_names=names,
                      output_names=tuple(p.name for p in cls.outputs))
    kw = {"evaluate": lambda env: env["aux"] * 2.0} if cls.name == "expr" else {}
    return cls(params, np.random.default_rng(seed), ctx, **kw)


def _us(fn: Callable[[], Any], calls: int, rounds: int) -> float:
    """Median over ``rounds`` of the mean microseconds of ``calls`` calls of ``fn``."""
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        times.append((time.perf_counter() - t0) / calls * 1e6)
    return statistics.median(times)


def bench(cls: type[AtomType], warm: int, calls: int, rounds: int) -> dict[str, float]:
    rows = _inputs(cls, warm + calls)
    atom = _atom(cls, 0)
    for i, r in enumerate(rows[:warm]):
        atom.step(r, 0.01 * i)
    state = atom.get_state()
    twin = _atom(cls, 1)
    get_us = _us(atom.get_state, calls, rounds)
    set_us = _us(lambda: twin.set_state(state), calls, rounds)
    it = iter(rows[warm:] * rounds)
    step_us = _us(lambda: atom.step(next(it), 0.0), calls, rounds)
    return {"get_us": round(get_us, 1), "set_us": round(set_us, 1),
            "pickled_bytes": len(pickle.dumps(state)), "step_us": round(step_us, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warm", type=int, default=400, help="steps before the state is taken")
    ap.add_argument("--calls", type=int, default=100, help="calls timed per round")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--only", default="", help="comma-separated type names")
    ap.add_argument("--json", action="store_true", help="print JSON")
    args = ap.parse_args(argv)
    registry = standard_registry(plugins=False)
    wanted = [n for n in args.only.split(",") if n] or registry.names()
    results = {name: bench(registry[name], args.warm, args.calls, args.rounds) for name in wanted}
    meta = {"warm": args.warm, "calls": args.calls, "rounds": args.rounds,
            "python": sys.version.split()[0], "numpy": np.__version__,
            "machine": platform.machine()}
    if args.json:
        print(json.dumps({"unit": "us/call", "meta": meta, "results": results}, indent=2))
        return 0
    print(f"{'atom type':<24}{'get us':>10}{'set us':>10}{'bytes':>10}{'step us':>10}")
    for name, r in sorted(results.items(), key=lambda kv: kv[1]["get_us"]):
        print(f"{name:<24}{r['get_us']:>10.1f}{r['set_us']:>10.1f}{r['pickled_bytes']:>10}"
              f"{r['step_us']:>10.1f}")
    print(f"(after {args.warm} steps; median of {args.rounds} rounds of {args.calls} calls; "
          f"python {meta['python']}, numpy {meta['numpy']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
