"""Worst cases for the front end: inputs under the 1 MiB limit built to make ``check`` and
``fmt`` slow or hungry (issue 14, item 2), each timed through the command-line path (read,
parse, check, render the diagnostics as text and as JSON; parse and print for ``fmt``).

A checker whose cost grows faster than its input lets one generated molecule stall a whole
evolution run, so each case here is near the size limit; peak memory is measured with
``tracemalloc`` in the same run.

    python benchmarks/bench_adversarial.py            # a table
    python benchmarks/bench_adversarial.py --json     # one JSON object
    python benchmarks/bench_adversarial.py --scale 0.25   # smaller inputs (quick look)
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
import tracemalloc
from typing import Callable

from molc.api import check_source, format_source
from molc.dsl.diagnostics import MolError
from molc.dsl.parser import MAX_BYTES

try:
    from molc.dsl.diagnostics import render_all
except ImportError:  # an older molc, measured with --compare
    render_all = None
try:
    from molc.jsonout import dumps
except ImportError:
    from json import dumps


# ---------------------------------------------------------------- the inputs

def many_writers(n: int) -> str:
    """n atoms in one actor writing one key: each W0203 once named every writer."""
    atoms = "".join(f"  atom a{i} = constant() {{ out value -> k/x }}\n" for i in range(n))
    return f"actor m {{\n{atoms}}}\n"


def unwritten_reads(n: int) -> str:
    """n reads of keys nothing writes beside n written keys: a did-you-mean over every key."""
    w = "".join(f"  atom w{i} = constant() {{ out value -> q/w{i} }}\n" for i in range(n))
    r = "".join(f"  atom r{i} = expr a {{ in a <- z/r{i}  out value -> z/o{i} }}\n"
                for i in range(n))
    return f"actor m {{\n{w}{r}}}\n"


def unknown_types(n: int) -> str:
    """n atoms of a type that does not exist: n errors to render."""
    atoms = "".join(f"  atom a{i} = nosuchtype() {{}}\n" for i in range(n))
    return f"actor m {{\n{atoms}}}\n"


def one_line_sources(n: int) -> str:
    """one input with the same source n times on a single line: n warnings on one long line."""
    srcs = " | ".join(["sense/LElbowRoll"] * n)
    return f"actor m {{ atom e = expr a {{ in a <- {srcs} out value -> m/e }} }}\n"


def tiny_atoms(n: int) -> str:
    """n smallest atoms, 1,000 to a molecule."""
    mols = []
    for m in range(0, n, 1000):
        atoms = "".join(f"atom a{i} = expr 1 {{ out value -> k{m}/v{i} }}\n"
                        for i in range(m, min(n, m + 1000)))
        mols.append(f"actor m{m} {{\n{atoms}}}\n")
    return "".join(mols)


def deep_minus(n: int) -> str:
    """n unary minus signs before one number."""
    return "actor m { atom e = expr " + "-" * n + "1 { out v -> m/e } }\n"


def comment_only(n: int) -> str:
    """a file of n short comment lines (fmt once grew such a file past the limit)."""
    return "".join("#c\n" for _ in range(n))


def fits(make: Callable[[int], str], n: int) -> tuple[int, str]:
    """The largest n' <= n whose text is at most MAX_BYTES."""
    text = make(n)
    while len(text.encode()) > MAX_BYTES:
        n = int(n * MAX_BYTES / len(text.encode()) * 0.99)
        text = make(n)
    return n, text


CASES: list[tuple[str, Callable[[int], str], int]] = [
    ("writers of one key", many_writers, 20_000),
    ("unwritten reads + written keys", unwritten_reads, 9_000),
    ("unknown atom types", unknown_types, 30_000),
    ("one source 40,000 times on a line", one_line_sources, 40_000),
    ("tiny atoms", tiny_atoms, 24_000),
    ("deep unary minus", deep_minus, 488),
    ("comment-only file", comment_only, 330_000),
]


# ---------------------------------------------------------------- timing

def timed(fn: Callable[[], object], memory: bool) -> tuple[float, float | None, object]:
    if memory:
        tracemalloc.start()
    start = time.perf_counter()
    try:
        out = fn()
    except MolError as exc:
        out = exc
    elapsed = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1] / 1e6 if memory else None
    if memory:
        tracemalloc.stop()
    return elapsed, peak, out


def check_text(text: str, name: str) -> int:
    """What ``molc check`` does: check, then render every diagnostic as text."""
    diags, source = check_source(text.encode(), name)
    if render_all is None:  # an older molc (--compare) rendered each diagnostic on its own
        return len("\n".join(d.render(source) for d in diags))
    return len(render_all(diags, source))


def check_json(text: str, name: str) -> int:
    diags, _ = check_source(text.encode(), name)
    return len(dumps({"diagnostics": [d.to_json() for d in diags]}))


def measure(label: str, scale: float, memory: bool = False) -> dict:
    make, n = next((m, k) for lab, m, k in CASES if lab == label)
    n, text = fits(make, max(1, int(n * scale)))
    row: dict = {"input": label, "n": n, "bytes": len(text.encode())}
    for key, fn in (("check_text", lambda: check_text(text, label)),
                    ("check_json", lambda: check_json(text, label)),
                    ("fmt", lambda: format_source(text.encode(), label))):
        t, peak, out = timed(fn, memory)
        row[f"{key}_s"] = t
        if memory:
            row[f"{key}_peak_mb"] = peak
        if key == "fmt":
            row["fmt"] = (f"{len(out.encode()):,} bytes" if isinstance(out, str)
                          else "refused " + ",".join(d.code for d in out.diagnostics))
    diags, _ = check_source(text.encode(), label)
    row["diagnostics"] = len(diags)
    return row


def measure_in(pythonpath: str | None, label: str, scale: float, memory: bool,
               timeout: float) -> dict:
    """One case in a fresh interpreter (``pythonpath`` first on its path: another molc)."""
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    cmd = [sys.executable, __file__, "--one", label, "--scale", str(scale)]
    if memory:
        cmd.append("--memory")
    try:
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"input": label, "timeout_s": timeout}
    if done.returncode != 0:
        return {"input": label, "error": (done.stderr.strip().splitlines() or ["?"])[-1]}
    return json.loads(done.stdout)


def _cell(r: dict, key: str) -> str:
    if "timeout_s" in r:
        return f">{r['timeout_s']:.0f}"
    if "error" in r:
        return "crash"
    return f"{r[key]:.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scale", type=float, default=1.0, help="multiply every input's size")
    ap.add_argument("--memory", action="store_true",
                    help="also report peak traced memory (tracemalloc slows every case)")
    ap.add_argument("--compare", metavar="DIR", default=None,
                    help="a directory holding another molc package (e.g. an older commit's): "
                    "each case runs under both, side by side")
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per case and molc")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    if args.one is not None:
        print(dumps(measure(args.one, args.scale, args.memory)))
        return 0
    rows = []
    for label, _, _ in CASES:
        row = {"input": label, "this": measure_in(None, label, args.scale, args.memory,
                                                    args.timeout)}
        if args.compare:
            row["other"] = measure_in(args.compare, label, args.scale, args.memory,
                                      args.timeout)
        rows.append(row)
    report = {"benchmark": "molc check and fmt on adversarial inputs under 1 MiB",
              "python": platform.python_version(), "machine": platform.machine(),
              "scale": args.scale, "compare": args.compare, "results": rows}
    if args.json:
        print(dumps(report, indent=2))
        return 0
    print(f"{report['benchmark']} (scale {args.scale}), Python {report['python']}; seconds"
          + (f"; 'other' is {args.compare}" if args.compare else ""))
    cols = ["check_text_s", "check_json_s", "fmt_s"]
    head = f"{'input':<36} {'n':>7} {'bytes':>9} {'diags':>7}"
    for c in cols:
        head += f" {c[:-2]:>11}" + (f" {'other':>7}" if args.compare else "")
    print(head + "  fmt")
    for row in rows:
        r = row["this"]
        line = f"{row['input']:<36} {r.get('n', ''):>7} {r.get('bytes', 0):>9,} " \
               f"{r.get('diagnostics', ''):>7}"
        for c in cols:
            line += f" {_cell(r, c):>11}" + (f" {_cell(row['other'], c):>7}" if args.compare
                                             else "")
        print(line + f"  {r.get('fmt', r.get('error', ''))}")
        if args.memory and "check_text_peak_mb" in r:
            print(f"{'':<36} peak MB: check {r['check_text_peak_mb']:.0f}, json "
                  f"{r['check_json_peak_mb']:.0f}, fmt {r['fmt_peak_mb']:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
