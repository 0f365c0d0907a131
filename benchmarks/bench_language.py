"""Front-end throughput: how many lines of ``.mol`` text per second ``parse`` and ``check`` get
through, on a generated file of realistic molecules (about 2,000 lines) and on the innate
molecules in ``molecules/*.mol``, best of N runs.

    python benchmarks/bench_language.py            # a table
    python benchmarks/bench_language.py --json     # one JSON object
"""
from __future__ import annotations

import argparse
import json
import platform
import random
import sys
import time
from pathlib import Path
from typing import Callable

from molc.api import check
from molc.dsl.parser import parse
from molc.dsl.printer import print_module

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- a realistic file

JOINTS = ["HeadYaw", "HeadPitch", "LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll",
          "RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "LHand", "RHand"]


def _actor(rng: random.Random, i: int) -> str:
    j = rng.choice(JOINTS)
    k = f"m{i}"
    return f"""# actor {i}: a forward model of {j}, its error, and a hill climber on the command
actor reach_{i}{" reflex" if rng.random() < 0.2 else ""} {{
  meta {{
    id = "reach_{i}"
    generation = {rng.randint(0, 500)}
    parents = ["reach_{max(0, i - 1)}"]
    op = "copy"
    fitness = {{surprise_{i} = {{mean = {rng.random():.4f}, n = {rng.randint(1, 50)}}}}}
  }}
  atom model = forward_model(rate={rng.uniform(0.001, 0.5):.4f}, algorithm=rls) {{
    in state <- sense/{j}
    in command <- {k}/command @ {rng.random():.3f} | sense/{j}/velocity @ {rng.random():.3f}
    out prediction -> {k}/predicted  # what the model expects
    reg weights = [{rng.uniform(-1, 1):.3f}, {rng.uniform(-1, 1):.3f}]
  }}
  atom error = expr (actual - predicted) ** 2 + {rng.uniform(0, 0.1):.3f} * abs(actual) {{
    in predicted <- {k}/predicted
    in actual <- sense/{j}
    out value -> {k}/error
    when actual > -{rng.uniform(0, 2):.2f} and not predicted == 0
  }}
  atom climb = hill_climber(sigma={rng.uniform(0.01, 1):.3f}, p_worse={rng.uniform(0, 0.2):.3f}, goal={rng.choice(["max", "min"])}) {{
    in reward <- {k}/error
    out params -> {k}/command
  }}
  atom gate = threshold(level={rng.uniform(-1, 1):.3f}, direction=above) {{
    in x <- sense/{j}/velocity
    out value -> {k}/moving
  }}
  atom drive = motor(joints=[{j}], gain={rng.uniform(0.1, 2):.2f}) {{
    in command <- {k}/command
  }}
}}

game surprise_{i} {{
  atom total = accumulate(op={rng.choice(["sum", "mean", "max"])}) {{
    in x <- {k}/error
    out value -> surprise_{i}/total
  }}
  atom progress = learning_progress(window={rng.randint(10, 200)}) {{
    in error <- {k}/error
    out value -> surprise_{i}/progress
  }}
  atom score = expr total + 0.5 * progress - 0.1 * moving {{
    in total <- surprise_{i}/total
    in progress <- surprise_{i}/progress
    in moving <- {k}/moving
    out value -> surprise_{i}/score
  }}
  fitness {rng.choice(["max", "min"])} <- surprise_{i}/score
}}
"""


def generated_text(lines: int = 2000, seed: int = 1) -> str:
    rng = random.Random(seed)
    parts, count, i = ["language 1\n\n"], 2, 0
    while count < lines:
        block = _actor(rng, i) + "\n"
        parts.append(block)
        count += block.count("\n")
        i += 1
    return "".join(parts)


# ---------------------------------------------------------------- timing

def best_of(fn: Callable[[], object], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def measure(name: str, text: str, repeat: int) -> dict:
    lines = text.count("\n") + (0 if text.endswith("\n") else 1)
    module = parse(text, name)
    diags = check(module, filename=name)
    errors = [d for d in diags if d.is_error]
    t_parse = best_of(lambda: parse(text, name), repeat)
    t_check = best_of(lambda: check(module, filename=name), repeat)
    t_both = best_of(lambda: check(parse(text, name), filename=name), repeat)
    t_print = best_of(lambda: print_module(module), repeat)
    return {
        "input": name, "lines": lines, "bytes": len(text.encode()),
        "molecules": len(module.molecules),
        "atoms": sum(len(m.atoms) for m in module.molecules),
        "errors": len(errors), "warnings": len(diags) - len(errors),
        "parse_s": t_parse, "check_s": t_check, "parse_check_s": t_both, "print_s": t_print,
        "parse_lines_per_s": lines / t_parse,
        "check_lines_per_s": lines / t_check,
        "parse_check_lines_per_s": lines / t_both,
        "print_lines_per_s": lines / t_print,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lines", type=int, default=2000, help="size of the generated file")
    ap.add_argument("--repeat", type=int, default=5, help="runs per measurement (best is kept)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)

    results = [measure(f"generated ({args.lines} lines)", generated_text(args.lines, args.seed),
                       args.repeat)]
    innate = sorted((ROOT / "molecules").glob("*.mol"))
    per_file = []
    for p in innate:
        try:
            per_file.append(measure(f"molecules/{p.name}", p.read_text("utf-8"), args.repeat))
        except Exception as exc:  # a molecule file that does not parse is reported, not fatal
            per_file.append({"input": f"molecules/{p.name}", "error": str(exc)})
    ok = [r for r in per_file if "error" not in r]
    if ok:  # the innate set as a whole: total lines over the total of each file's best time
        total = {"input": f"molecules/*.mol ({len(ok)} files)",
                 "lines": sum(r["lines"] for r in ok), "bytes": sum(r["bytes"] for r in ok),
                 "molecules": sum(r["molecules"] for r in ok),
                 "atoms": sum(r["atoms"] for r in ok), "errors": sum(r["errors"] for r in ok),
                 "warnings": sum(r["warnings"] for r in ok)}
        for key in ("parse", "check", "parse_check", "print"):
            total[f"{key}_s"] = sum(r[f"{key}_s"] for r in ok)
            total[f"{key}_lines_per_s"] = total["lines"] / total[f"{key}_s"]
        results.append(total)
    results.extend(per_file)
    report = {"benchmark": "molc language front end (parse + check)", "repeat": args.repeat,
              "python": platform.python_version(), "machine": platform.machine(),
              "results": results}
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        print()
        return 0
    print(f"{report['benchmark']}, best of {args.repeat}, Python {report['python']}")
    print(f"{'input':<34} {'lines':>6} {'parse l/s':>11} {'check l/s':>11} {'parse+check l/s':>16} "
          f"{'print l/s':>11}")
    for r in results:
        if "error" in r:
            print(f"{r['input']:<34} error: {r['error'][:60]}")
            continue
        print(f"{r['input']:<34} {r['lines']:>6} {r['parse_lines_per_s']:>11,.0f} "
              f"{r['check_lines_per_s']:>11,.0f} {r['parse_check_lines_per_s']:>16,.0f} "
              f"{r['print_lines_per_s']:>11,.0f}")
        if r["errors"]:
            print(f"{'':<34} ({r['errors']} errors in the input!)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
