"""Mutants per second: each variation operator on the innate molecules, and the whole
mutate-print-reparse-check cycle that `molc mutants` and evolution pay per mutant.

    python benchmarks/bench_mutants.py [--seconds 1.0] [--json]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from molc.dsl.checker import check
from molc.dsl.mutate import OPERATORS, Env, NotApplicable, mutate
from molc.dsl.parser import parse
from molc.dsl.printer import print_module
from molc.interpreter.bodies.nao_spec import nao_body_spec
from molc.stdlib_atoms import standard_registry

ROOT = Path(__file__).resolve().parent.parent


def rate(fn, seconds: float) -> float:
    """Calls per second of fn(i), best of three windows of ``seconds`` / 3."""
    best = 0.0
    i = 0
    for _ in range(3):
        start, count = time.perf_counter(), 0
        while time.perf_counter() - start < seconds / 3:
            fn(i)
            i += 1
            count += 1
        best = max(best, count / (time.perf_counter() - start))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.5, help="time per measurement")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    env = Env(standard_registry(plugins=False), nao_body_spec())
    modules = [parse(p.read_text()) for p in sorted((ROOT / "molecules").glob("*.mol"))]
    results: dict[str, float] = {}
    for name in OPERATORS:
        def one(i: int, name: str = name) -> None:
            try:
                mutate(modules[i % len(modules)], np.random.default_rng(i), name, env)
            except NotApplicable:
                pass
        results[name] = rate(one, args.seconds)

    def cycle(i: int) -> None:
        m = mutate(modules[i % len(modules)], np.random.default_rng(i), None, env)
        check(parse(print_module(m.module)), env.registry, env.body)
    results["mutate+print+parse+check"] = rate(cycle, args.seconds)
    if args.json:
        print(json.dumps({"mutants_per_second": results}, indent=2))
        return
    print(f"{'operator':28} mutants/s")
    for k, v in results.items():
        print(f"{k:28} {v:10.0f}")


if __name__ == "__main__":
    main()
