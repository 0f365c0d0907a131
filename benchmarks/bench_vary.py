"""How variation's serial cost grows with the population (issue 10, session 6): one generation's
:func:`molc.evolve.vary.vary` (removal, offspring, every offspring checked) on the fixed NAO's
innate molecules filled to 8, 16, 32, 64 actors (``--quick``: 8, 16; ``--sizes 8,...,128`` for
others), as
:meth:`molc.evolve.loop.Evolution.step` calls it (the population parsed from its text, random
seeded fitness), in CPU seconds of this process, with the generation's memo
(:class:`molc.dsl.memo.Memo`, the default) and without it (a memo for another body, which every
caller ignores), interleaved, best of ``--repeats``. Both give the same offspring (asserted: the
printed module and the counts). The growth exponent is the slope of log time on log N between
the two largest sizes.

    python benchmarks/bench_vary.py [--quick] [--json] [--repeats 3] [--sizes 8,16,32,64,128]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from importlib import resources
from typing import Any

import numpy as np

from molc.dsl.memo import Memo
from molc.dsl.parser import parse
from molc.dsl.printer import print_module
from molc.evolve import loop, vary
from molc.interpreter import seeds


def population(actors: int) -> tuple[Any, Any, Any]:
    """Generation 0's module of a default run with ``actors`` actors, as text parses back."""
    options = loop.Options(actors=actors, sources=loop.DEFAULT_SOURCES)
    _, _, env = loop._env(options.body)
    sources = [(f, resources.files("molc.molecules").joinpath(f).read_bytes())
               for f in loop.DEFAULT_SOURCES]
    module = loop.innate_module(sources, (), env)
    filled = vary.fill(module, seeds.generator(seeds.stream(0, "generation", 0, "fill")), env,
                       options.vary_params())
    return parse(print_module(filled.module), "<population>"), env, options.vary_params()


def one(module: Any, env: Any, params: Any, memo: bool) -> tuple[float, str, dict]:
    """CPU seconds of one vary, the printed result and the counts."""
    rng = np.random.default_rng(len(module.molecules))
    fa = {m.name: float(rng.random()) for m in vary.population(module, "actor")}
    fg = {m.name: float(rng.random()) for m in vary.population(module, "game")}
    if not memo:  # a memo for another body: ignored everywhere, so nothing is kept
        env = dataclasses.replace(env, memo=Memo(env.registry, None))
    t = time.process_time()
    out = vary.vary(module, fa, fg, seeds.generator(seeds.stream(0, "generation", 1, "vary")),
                    env, params)
    return time.process_time() - t, print_module(out.module), out.counts


def _sizes(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of whole numbers") from None
    if len(sizes) < 2 or min(sizes) < 1:
        raise argparse.ArgumentTypeError("give at least two sizes, each >= 1")
    return sizes


def main(argv: list[str]) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", type=_sizes, default=None,
                    help="actors per run, comma-separated (default 8,16,32,64)")
    args = ap.parse_args(argv)
    sizes = args.sizes or ((8, 16) if args.quick else (8, 16, 32, 64))
    rows = []
    for actors in sizes:
        module, env, params = population(actors)
        best = {True: math.inf, False: math.inf}
        results = {}
        for _ in range(args.repeats):
            for memo in (True, False):
                cpu, text, counts = one(module, env, params, memo)
                best[memo] = min(best[memo], cpu)
                results[memo] = (text, counts)
        assert results[True] == results[False], f"the memo changed the offspring at {actors}"
        rows.append({"actors": actors, "molecules": len(module.molecules),
                     "offspring": results[True][1]["offspring"],
                     "memo": best[True], "no_memo": best[False]})
    out: dict[str, Any] = {"rows": rows, "load": os.getloadavg()[0], "repeats": args.repeats}
    for k in ("memo", "no_memo"):
        a, b = rows[-2], rows[-1]
        out[f"exponent_{k}"] = math.log(b[k] / a[k]) / math.log(b["actors"] / a["actors"])
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"vary, one generation, fixed NAO, CPU s, best of {args.repeats} "
              f"(load {out['load']:.2f}):")
        print(f"{'actors':>6} {'offspring':>9} {'memo':>7} {'no memo':>7} {'ratio':>6}")
        for r in rows:
            print(f"{r['actors']:>6} {r['offspring']:>9} {r['memo']:>7.3f} {r['no_memo']:>7.3f} "
                  f"{r['no_memo'] / r['memo']:>6.2f}")
        print(f"growth exponent between the two largest: memo {out['exponent_memo']:.2f}, "
              f"no memo {out['exponent_no_memo']:.2f}")
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
