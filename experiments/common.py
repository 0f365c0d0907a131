"""What every experiment script of issue 12 shares: its command line, running its grid through
:func:`molc.evolve.sweep.sweep`, and writing its JSON and plot.

Imported by the scripts from their own directory (``python experiments/NAME.py`` puts it on
``sys.path``); nothing here runs at import."""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def parse_seeds(text: str) -> list[int]:
    """``--seeds``: :func:`molc.evolve.sweep.parse_seeds` (``0-9``, ``1,5,7``, ``0-3,10``)."""
    from molc.evolve.sweep import parse_seeds as parse
    try:
        return parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"seeds: {exc}") from None


def arguments(name: str, doc: str, argv: Sequence[str] | None = None, *,
              seeds: str | None = None, quick_seeds: str | None = None,
              extra: Callable[[argparse.ArgumentParser], None] | None = None
              ) -> argparse.Namespace:
    """The command line every experiment takes (argparse: a usage error exits 2 with one line):
    ``--quick``, ``--out`` (default ``experiments/out/NAME/``), ``--workers``, ``--seeds``
    (default ``seeds``, or ``quick_seeds`` with ``--quick``; None: the script decides);
    ``extra`` adds a script's own options."""
    p = argparse.ArgumentParser(prog=f"experiments/{name}.py", description=doc.split("\n\n")[0])
    if extra is not None:
        extra(p)
    p.add_argument("--quick", action="store_true",
                   help="the same pipeline on a tiny grid (a test of the pipeline, not a result)")
    p.add_argument("--out", type=Path, default=None,
                   help=f"output directory (default: experiments/out/{name}/)")
    p.add_argument("--workers", type=int, default=1, help="runs in parallel, one per worker")
    p.add_argument("--seeds", type=parse_seeds, default=None,
                   help="e.g. 0-9 or 0,3,5" + (f" (default {seeds}; with --quick {quick_seeds})"
                                               if seeds else ""))
    args = p.parse_args(argv)
    if args.workers < 1:
        p.error("--workers must be at least 1")
    if args.seeds is None and seeds is not None:
        args.seeds = parse_seeds(quick_seeds if args.quick and quick_seeds else seeds)
    if args.out is None:
        args.out = ROOT / "experiments" / "out" / name
    return args


def run_grid(root: Path, specs: Sequence[Any], generations: int, workers: int) -> list[Any]:
    """Every spec run (or resumed) to ``generations`` under ``root`` by the sweep (a rerun skips
    the finished runs), each run's end on stderr; exits with the errors of runs that did not
    finish. Returns the sweep's summaries."""
    from molc.evolve import sweep
    done: set[str] = set()

    def progress(name: str, generation: int) -> None:
        if generation >= generations and name not in done:
            done.add(name)
            print(f"  {len(done)}/{len(specs)} {name}: {generation} generations",
                  file=sys.stderr, flush=True)
    root.mkdir(parents=True, exist_ok=True)
    try:
        out = sweep.sweep(root, specs, generations, workers=workers, progress=progress)
    except sweep.SweepError as exc:      # e.g. an --out made with another grid
        raise SystemExit(f"error: {exc}")
    failed = [f"{s.name}: {s.error}" for s in out if s.status != "finished"]
    if failed:
        raise SystemExit("runs that did not finish:\n  " + "\n  ".join(failed))
    return out


def finite(x: float | None) -> float | None:
    """A number for JSON: NaN and infinities as null."""
    return float(x) if x is not None and math.isfinite(x) else None


def clean(value: Any) -> Any:
    """``value`` with every non-finite float (anywhere in dicts, lists, tuples) as None and NumPy
    numbers as Python ones: what JSON can hold."""
    if isinstance(value, Mapping):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return finite(float(value))
    if isinstance(value, np.integer):
        return int(value)
    return value


def write_json(path: Path, data: Any) -> None:
    """``data`` (made :func:`clean`) as strict JSON at ``path``, keys in the order given, written
    whole or not at all."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(clean(data), indent=1, allow_nan=False) + "\n")
    os.replace(tmp, path)


def write_outputs(out: Path, name: str, data: Any,
                  plot: Callable[[Any, Path], None]) -> Any:
    """An experiment's results: ``out/NAME.json`` (``data``, made :func:`clean`) and
    ``out/NAME.png`` (``plot(clean data, path)``), named on stderr; returns the clean data."""
    data = clean(data)
    write_json(out / f"{name}.json", data)
    plot(data, out / f"{name}.png")
    print(f"wrote {out / (name + '.json')} and {name}.png", file=sys.stderr)
    return data


def pyplot():
    """matplotlib's pyplot on the Agg backend (no display)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt
