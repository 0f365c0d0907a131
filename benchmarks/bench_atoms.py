"""Per-step cost of every standard atom type, in microseconds per ``step`` call.

Each type runs with its default parameters (the motor on two NAO joints) on seeded, well-shaped,
time-varying inputs: scalars for scalar ports, 3-vectors for ports of any shape (with
``--scalar``, Python floats there too: the per-tick common case of one joint, one sensor).
Atoms that fit periodically (kmeans, pca, ica, gaussian_mixture, compression_progress, cmaes)
are timed over enough steps that the refits are included: the figure is the amortised cost per
tick.

    python benchmarks/bench_atoms.py            # a table
    python benchmarks/bench_atoms.py --json     # machine-readable
    python benchmarks/bench_atoms.py --steps 5000 --only hill_climber,forward_model
    python benchmarks/bench_atoms.py --scalar --only accumulate,sensor,motor,forward_model
    python benchmarks/bench_atoms.py --series   # step_series against step, per row

``--series`` times the series steps (``AtomType.step_series``: a deferred game atom replayed
over a trial's recorded rows) against ``step`` row by row on the same rows, side by side in
one run, in CPU time: the innate games' accumulators and learning progress at 200 rows (a 2 s
trial), on fresh atoms as every trial has them.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from typing import Any

import numpy as np

from molc.stdlib_atoms import standard_registry
from molc.stdlib_atoms.contract import AtomContext, AtomType, PortSpec

JOINTS = ("HeadYaw", "HeadPitch")
LIMITS = {"HeadYaw": (-2.0857, 2.0857), "HeadPitch": (-0.6720, 0.5149)}


def _inputs(cls: type[AtomType], n: int, seed: int = 0,
            scalar: bool = False) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    ports = list(cls.inputs)
    if cls.variadic_inputs:
        ports.append(PortSpec("aux", ()))
    rows = []
    for i in range(n):
        row: dict[str, Any] = {}
        for p in ports:
            if p.name == "t":
                row[p.name] = 0.01 * i
            elif p.name in ("open", "trigger"):
                row[p.name] = 1.0
            elif p.name == "signal":
                row[p.name] = 0.0
            elif p.name == "index":
                row[p.name] = float(i % 2)
            elif p.shape == () or scalar:
                row[p.name] = float(rng.normal())
            else:
                row[p.name] = rng.normal(size=3) + np.sin(0.05 * i)
        rows.append(row)
    return rows


def bench(cls: type[AtomType], steps: int, scalar: bool = False) -> float:
    """Mean microseconds per step over ``steps`` steps (after a short warm-up on a twin)."""
    params = cls.with_defaults({"joints": JOINTS} if cls.param("joints") else {})
    names = tuple(p.name for p in cls.inputs) + (("aux",) if cls.variadic_inputs else ())
    ctx = AtomContext(joints=JOINTS, joint_limits=LIMITS, input_names=names,
                      output_names=tuple(p.name for p in cls.outputs))
    kw = {"evaluate": lambda env: env["aux"] * 2.0} if cls.name == "expr" else {}
    rows = _inputs(cls, steps, scalar=scalar)
    warm = cls(params, np.random.default_rng(1), ctx, **kw)  # imports, caches
    for i, r in enumerate(rows[:50]):
        warm.step(r, 0.01 * i)
    atom = cls(params, np.random.default_rng(0), ctx, **kw)
    step = atom.step
    t0 = time.perf_counter()
    for i, r in enumerate(rows):
        step(r, 0.01 * i)
    return (time.perf_counter() - t0) / steps * 1e6


#: (type, params, rows): the series cases of the default generation's hot game atoms; an
#: expr's params are its expression and its inputs
SERIES_CASES: tuple[tuple[str, dict[str, Any], str], ...] = (
    ("accumulate", {"op": "path", "seconds": 10.0}, "3-vectors"),  # cog_motion, arm_motion
    ("accumulate", {"op": "path", "seconds": 10.0}, "floats"),
    ("accumulate", {"op": "sum", "seconds": 10.0}, "floats"),      # elbow_surprise
    ("accumulate", {"op": "sum"}, "floats"),                       # compression progress total
    ("accumulate", {"op": "mean"}, "floats"),                      # learning progress mean
    ("accumulate", {"op": "sum", "window": 1}, "floats"),          # a mutant's window
    ("accumulate", {"op": "sum", "window": 1, "seconds": 10.0}, "floats"),  # most of them
    ("accumulate", {"op": "max", "window": 1, "seconds": 10.0}, "floats"),
    ("accumulate", {"op": "mean", "window": 2}, "floats"),
    ("accumulate", {"op": "sum", "window": 50}, "floats"),
    ("accumulate", {"op": "variance", "window": 50}, "floats"),
    ("accumulate", {"op": "path", "window": 50}, "floats"),
    ("accumulate", {"op": "sum", "window": 2}, "3-vectors"),
    ("learning_progress", {"window": 50}, "floats"),
    ("compression_progress", {"window": 100}, "floats"),           # elbow compression
    ("expr", {"expr": "[pitch, roll, elbow]", "in": ("pitch", "roll", "elbow")}, "floats"),
    ("expr", {"expr": "(actual - predicted) ** 2", "in": ("actual", "predicted")}, "floats"),
)


def _series_atom(cls: type[AtomType], params: dict[str, Any]) -> AtomType:
    """A fresh atom of a series case (an expr compiled from its text, as the compiler does)."""
    if cls.name != "expr":
        return cls(cls.with_defaults(params), np.random.default_rng(0))
    from molc.dsl.expressions import compile_expr
    from molc.dsl.parser import parse
    module = parse(f"actor a {{\n  atom e = expr {params['expr']} {{}}\n}}\n")
    evaluate = compile_expr(module.molecules[0].atoms[0].transfer.expr)
    return cls({}, np.random.default_rng(0), AtomContext(input_names=params["in"]),
               evaluate=evaluate)


def bench_series(rows: int = 200, atoms: int = 200, rounds: int = 5
                 ) -> list[dict[str, Any]]:
    """Microseconds of CPU per row of ``step`` (one call a row, its input mapping made
    beforehand: a lower bound of the runtime's row by row replay) and of ``step_series`` (one
    call for the ``rows``), each on ``atoms`` fresh atoms, alternated over ``rounds`` rounds:
    the median round of each."""
    registry = standard_registry(plugins=False)
    out = []
    for name, params, kind in SERIES_CASES:
        cls = registry[name]
        ports = params["in"] if name == "expr" else (cls.inputs[0].name,)
        rng = np.random.default_rng(0)
        columns: dict[str, list[Any]] = {
            port: [rng.normal(size=3) for _ in range(rows)] if kind == "3-vectors" else
            [float(v) for v in rng.normal(size=rows) ** 2] for port in ports}
        times = [0.01 * i for i in range(rows)]
        dicts = [{port: columns[port][r] for port in ports} for r in range(rows)]
        figures: dict[str, list[float]] = {"step": [], "step_series": []}
        for _ in range(rounds):
            fresh = [_series_atom(cls, params) for _ in range(atoms)]
            start = time.process_time()
            for atom in fresh:
                step = atom.step
                for d, t in zip(dicts, times):
                    step(d, t)
            figures["step"].append(time.process_time() - start)
            fresh = [_series_atom(cls, params) for _ in range(atoms)]
            start = time.process_time()
            for atom in fresh:
                if atom.step_series(columns, times) is None:
                    raise RuntimeError(f"{name} {params} declined its own benchmark rows")
            figures["step_series"].append(time.process_time() - start)
        us = {k: sorted(v)[len(v) // 2] / (atoms * rows) * 1e6 for k, v in figures.items()}
        shown = {"expr": params["expr"]} if name == "expr" else params
        out.append({"type": name, "params": shown, "rows": kind,
                    "step_us_per_row": round(us["step"], 3),
                    "series_us_per_row": round(us["step_series"], 3),
                    "ratio": round(us["step"] / us["step_series"], 1)})
    return out


def bare_physics_us(steps: int) -> dict[str, float]:
    """Microseconds of one 10 ms control tick of bare PyBullet stepping of the project's NAO,
    measured in the same run as the atoms (fixed torso: 1 step at 100 Hz; free-standing: 2
    steps at 200 Hz), so the atoms' costs can be read against physics."""
    import contextlib
    import io
    import time

    from molc.interpreter.bodies import make_body
    out = {}
    for mode, substeps in (("nao fixed", 1), ("nao free", 2)):
        with contextlib.redirect_stdout(io.StringIO()):
            body = make_body("nao", mode=mode.split()[1])
            body.reset(0)
        step = body._pb.stepSimulation
        start = time.perf_counter()
        for _ in range(steps):
            for _ in range(substeps):
                step()
        out[mode] = round((time.perf_counter() - start) / steps * 1e6, 1)
        body.close()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="steps timed per type")
    ap.add_argument("--only", default="", help="comma-separated type names")
    ap.add_argument("--json", action="store_true", help="print JSON")
    ap.add_argument("--scalar", action="store_true",
                    help="floats, not 3-vectors, for the ports of any shape")
    ap.add_argument("--series", action="store_true",
                    help="step_series against step, per row, at --rows rows")
    ap.add_argument("--rows", type=int, default=200, help="rows per series call (--series)")
    args = ap.parse_args(argv)
    if args.series:
        got = bench_series(args.rows)
        if args.json:
            print(json.dumps({"unit": "us/row (CPU)", "rows": args.rows, "results": got},
                             indent=2))
            return 0
        print(f"{'atom type':<22}{'params':<32}{'rows':<11}{'step':>8}{'series':>8}{'ratio':>7}")
        for r in got:
            params = ",".join(f"{k}={v}" for k, v in r["params"].items())
            print(f"{r['type']:<22}{params:<32}{r['rows']:<11}{r['step_us_per_row']:>8.3f}"
                  f"{r['series_us_per_row']:>8.3f}{r['ratio']:>7.1f}")
        print(f"(us of CPU per row, {args.rows} rows a call; python {sys.version.split()[0]}, "
              f"numpy {np.__version__})")
        return 0
    registry = standard_registry(plugins=False)
    wanted = [n for n in args.only.split(",") if n] or registry.names()
    results = {name: round(bench(registry[name], args.steps, args.scalar), 2) for name in wanted}
    physics = bare_physics_us(args.steps)
    meta = {"steps": args.steps, "scalar": args.scalar, "python": sys.version.split()[0], "numpy": np.__version__,
            "machine": platform.machine(), "processor": platform.processor() or "unknown"}
    if args.json:
        print(json.dumps({"unit": "us/step", "meta": meta, "results": results,
                          "bare_physics_us_per_tick": physics}, indent=2))
    else:
        print(f"{'atom type':<24}{'us/step':>10}")
        for name, us in sorted(results.items(), key=lambda kv: kv[1]):
            print(f"{name:<24}{us:>10.1f}")
        for name, us in physics.items():
            print(f"{'[bare PyBullet] ' + name:<24}{us:>10.1f}")
        print(f"({args.steps} steps each; python {meta['python']}, numpy {meta['numpy']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
