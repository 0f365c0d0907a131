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
    args = ap.parse_args(argv)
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
