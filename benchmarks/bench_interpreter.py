"""Interpreter overhead over bare physics, side by side in one run: the same simulated time as
bare PyBullet stepping of the project's NAO, as body.read(the keys the program reads)+step(),
and under the interpreter running the reacting-to-resistance molecule and its games; on the
fixed-torso and the free-standing NAO, and on the toy arm body likewise.

    python benchmarks/bench_interpreter.py [--seconds 5] [--json]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import time
from importlib import resources

from molc.api import load_module
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.compiler import compile_module
from molc.interpreter.runtime import Runner
from molc.stdlib_atoms import standard_registry


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def measure(body_name: str, sim_seconds: float, **opts) -> dict[str, float]:
    registry = standard_registry(plugins=False)
    spec = get_body_spec(body_name)
    text = resources.files("molc.molecules").joinpath("reacting_to_resistance.mol").read_text()
    if body_name == "arm":
        text = text.replace("LElbowRoll", "Elbow")
    module, _ = load_module(text, registry=registry, body=spec)
    with contextlib.redirect_stdout(io.StringIO()):
        body = make_body(body_name, **opts)
    ticks = int(round(sim_seconds / spec.tick_seconds))
    body.reset(0)
    out: dict[str, float] = {}
    if body_name == "nao":
        substeps = 1 if opts.get("mode") == "fixed" else 2
        raw = body._pb.stepSimulation
        out["bare stepSimulation"] = timed(lambda: [raw() for _ in range(ticks * substeps)])
        body.reset(0)
    program = compile_module(module, registry, spec, seed=0)
    runner = Runner(program, body, seed=0)
    keys = runner.sensor_keys
    out["body read(used keys)+step"] = timed(lambda: [(body.read(keys), body.step())
                                                      for _ in range(ticks)])
    out["interpreter (molc run)"] = timed(lambda: runner.run(1, sim_seconds))
    body.close()
    return {k: sim_seconds / v for k, v in out.items()}  # simulated seconds per wall second


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per measurement")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    results = {"nao fixed (14 joints, 100 Hz, obstacle)": measure("nao", args.seconds,
                                                                  mode="fixed", obstacle=True),
               "nao free (26 joints, 200 Hz)": measure("nao", args.seconds, mode="free"),
               "arm": measure("arm", args.seconds)}
    if args.json:
        print(json.dumps({"unit": "simulated seconds per wall second", "results": results},
                         indent=2))
        return
    for body, rows in results.items():
        base = rows.get("bare stepSimulation", rows["body read(used keys)+step"])
        print(body)
        for k, v in rows.items():
            print(f"  {k:26} x{v:8.1f} real time   cost x{base / v:5.2f} of the first row")


if __name__ == "__main__":
    main()
