"""``molc sweep``: a grid of `molc evolve` runs x seeds, several at a time, resumable."""
from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from typing import Any, Sequence

import click

from molc.cli.common import EXIT_OK, EXIT_PROBLEMS, _alone, _body_spec, _echo_err, \
    _from_command_line, _generations_bar, _read, _workers
from molc.cli.evolve import _OPTION_ALIASES, _run_options, evolve
from molc.jsonout import dumps


#: `molc evolve`'s parameters that `molc sweep` does not share (it has its own, or none)
_NOT_SHARED = frozenset({"files", "out_dir", "resume_dir", "generations", "seed", "workers",
                         "as_json", "backend", "address"})
#: Options fields a grid cannot vary (seeds are --seeds; sources and LTM are files)
_NOT_GRIDDED = frozenset({"seed", "sources", "ltm"})

SWEEP_EPILOG = """\b
Example: 3 game-fitness rules x 10 seeds on the planar arm, 4 runs at a time:
  molc sweep molecules/arm/sweep.mol --body arm --seconds 0.5 --out rules \\
      --grid game_fitness=variance,normalised,random --seeds 0-9 --generations 20 --workers 4
  molc sweep --summary rules            the table across runs (--json: the same as JSON)
  molc sweep --resume rules --generations 40    continue every run to 40 generations

\b
Runs are named by their grid values and seed (`game_fitness=variance,seed=3`), each a
directory of DIR that `molc report` reads; DIR/sweep.json records the specs. --grid takes any
run option (its field name: game_fitness, similarity_weight, actors, seconds, ..., also
rel_sem, tournament, a_rate, m_rate, ...); the run flags set the rest. Giving the same DIR
and grid again resumes it; a grid with more seeds or values adds those runs; a run given
with other options than it was made with is refused. Exit codes: 0 every run finished, 1 a run
failed (its input: the table says why), 2 usage error.
"""


def _parse_seeds(text: str) -> list[int]:
    """``--seeds``: :func:`molc.evolve.sweep.parse_seeds`, its error a BadParameter."""
    from molc.evolve.sweep import parse_seeds
    try:
        return parse_seeds(text)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--seeds") from None


def _grid_value(field: Any, text: str, shared: dict[str, click.Parameter],
                ctx: click.Context) -> Any:
    """``text`` as a value of the Options ``field``: through the `molc evolve` flag that sets
    it when there is one (its choices and ranges), else by the field's type."""
    param = shared.get(field.name)
    try:
        if param is not None and not (field.type.endswith("| None") and text.lower() == "none"):
            value = param.type.convert(text, param, ctx)
        elif field.type.endswith("| None") and text.lower() == "none":
            value = None
        elif field.type.startswith("int"):
            value = int(text)
        elif field.type.startswith("float"):
            value = float(text)
        else:
            value = text
    except (click.BadParameter, ValueError) as exc:
        why = exc.message if isinstance(exc, click.BadParameter) else field.type
        raise click.BadParameter(f"{field.name}={text!r}: not a value of {field.name} ({why})",
                                 param_hint="--grid") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise click.BadParameter(f"{field.name}={text!r}: not a finite number",
                                 param_hint="--grid")
    if field.name == "body":
        _body_spec(value, "--grid")
    return value


def _parse_grid(axes: Sequence[str], shared: dict[str, click.Parameter],
                ctx: click.Context) -> dict[str, list[Any]]:
    """``--grid FIELD=V1,V2`` options as Options field -> values (usage errors name the
    fields)."""
    from molc.evolve.loop import Options
    fields = {f.name: f for f in dataclasses.fields(Options) if f.name not in _NOT_GRIDDED}
    out: dict[str, list[Any]] = {}
    for text in axes:
        name, eq, values = text.partition("=")
        name = name.strip().replace("-", "_")
        if not eq or name not in fields or not values.strip():
            what = "use --seeds for seeds" if name == "seed" else \
                f"the fields: {', '.join(sorted(fields))}"
            raise click.BadParameter(f"{text!r} is not FIELD=V1,V2 of a run option ({what})",
                                     param_hint="--grid")
        if name in out:
            raise click.BadParameter(f"{name} is given twice", param_hint="--grid")
        vals = [_grid_value(fields[name], v.strip(), shared, ctx) for v in values.split(",")]
        if len(set(map(repr, vals))) != len(vals):
            raise click.BadParameter(f"{text!r} gives a value twice", param_hint="--grid")
        out[name] = vals
    return out


def _summary_table(runs: Sequence[Any], root: Path) -> None:
    from rich.console import Console
    from rich.table import Table
    t = Table(title=f"sweep {root}: {len(runs)} run(s)",
              caption="gens: generations recorded; best f_a: of the last one; LTM: molecules in long-term memory "
              "now; trials and faults over the run; s: wall time of its generations")
    t.add_column("run", overflow="fold")
    t.add_column("status")
    for col in ("gens", "best f_a", "LTM", "trials", "faults", "s"):
        t.add_column(col, justify="right", no_wrap=True)
    for r in runs:
        t.add_row(r.name, r.status, str(r.generations),
                  "-" if math.isnan(r.best_actor) else f"{r.best_actor:.3g}", str(r.ltm),
                  str(r.trials), str(r.faults), f"{r.seconds:.1f}")
    Console().print(t)
    for r in runs:
        if r.error:
            _echo_err(f"run {r.name} failed: {r.error}")


@click.command("sweep", epilog=SWEEP_EPILOG)
@click.argument("files", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="sweep-run",
              show_default=True, help="The sweep's directory: one run directory per spec.")
@click.option("--seeds", default="0", show_default=True, metavar="SEEDS",
              help="The seeds of every grid point: 0-9, 1,5,7 or 0-3,10.")
@click.option("--grid", "axes", multiple=True, metavar="FIELD=V1,V2",
              help="Vary a run option over these values (repeatable: the cross product).")
@click.option("--generations", default=10, show_default=True, type=click.IntRange(1, 10**6),
              help="Generations in total per run (a resumed run counts the ones it has).")
@click.option("--resume", "resume_dir", type=click.Path(file_okay=False), default=None,
              metavar="DIR", help="Continue every run of the sweep in DIR to --generations, "
              "with its own specs (only --generations, --json and the execution settings "
              "--workers, --backend, --address, --unit-timeout apply).")
@click.option("--summary", "summary_dir", type=click.Path(file_okay=False), default=None,
              metavar="DIR", help="Print the table across the runs of the sweep in DIR (read "
              "only: also while it runs) and exit.")
@click.option("--workers", default=None, type=click.IntRange(1, 1024),
              help="Runs at a time, each on one worker (default: the machine's cores); "
              "results do not depend on it.")
@click.option("--backend", type=click.Choice(["process", "ray"]), default="process",
              show_default=True, help="Where runs go: a local process pool, or Ray tasks.")
@click.option("--address", default=None, metavar="ADDR",
              help="The Ray cluster to use (`auto`: the one `ray start` made; default: a "
              "local Ray started for the sweep).")
@click.option("--json", "as_json", is_flag=True,
              help="Print one JSON object: the root and a summary per run.")
@click.pass_context
def sweep_command(ctx: click.Context, files: Sequence[str], out_dir: str, seeds: str,
                  axes: Sequence[str], generations: int, resume_dir: str | None,
                  summary_dir: str | None, workers: int | None, backend: str,
                  address: str | None, as_json: bool, **run_flags: Any) -> None:
    """Many evolution runs at once: a grid of run options x seeds, each run into its own
    directory of DIR, several at a time; every run is the one `molc evolve` makes of it alone.

    FILES and the run flags are those of `molc evolve` (without FILES: the packaged NAO
    molecules); --grid varies run options, --seeds the seed. A sweep stopped at any moment
    (even kill -9) resumes run by run: finished runs are skipped, a run stopped mid-way
    continues exactly.
    """
    from molc.evolve import sweep as sw
    from molc.evolve.store import StoreError
    shared = {_OPTION_ALIASES.get(p.name, p.name): p for p in ctx.command.params
              if p.name in run_flags}
    unit_timeout = run_flags.pop("unit_timeout", None)
    run_names = list(run_flags)
    if summary_dir is not None:
        _alone(ctx, files, [p for p in ctx.params
                            if p not in ("summary_dir", "as_json", "files")],
               "--summary only reads a sweep")
        try:
            runs = sw.summaries(Path(summary_dir))
        except (sw.SweepError, StoreError) as exc:
            raise click.UsageError(str(exc)) from None
        _sweep_out(Path(summary_dir), runs, as_json)
    workers = _workers(workers, backend, address)
    if resume_dir is not None:
        _alone(ctx, files, [*run_names, "out_dir", "seeds", "axes"],
               "--resume continues a sweep with its own specs")
        root = Path(resume_dir)
        try:
            specs = sw.specs_of(root)
        except sw.SweepError as exc:
            raise click.UsageError(str(exc)) from None
    else:
        root = Path(out_dir)
        grid_axes = _parse_grid(axes, shared, ctx)
        twice = [f"--{f.replace('_', '-')}" for f in grid_axes
                 if f in shared and _from_command_line(ctx, [shared[f].name])]
        if twice:
            raise click.UsageError(f"{', '.join(twice)} given both as a flag and in --grid")
        seed_list = _parse_seeds(seeds)
        body = run_flags["body_name"]
        _body_spec(body)
        if files:
            sources = tuple((f, _utf8(f)) for f in files)
        elif body != "nao" or any(b != "nao" for b in grid_axes.get("body", ())):
            raise click.UsageError("without FILES molc sweep runs the packaged NAO molecules; "
                                   "give innate molecules for another body")
        else:
            sources = ()
        ltm_file = run_flags["ltm_file"]
        base = _run_options({**run_flags, "seed": 0}, [f for f, _ in sources], ltm_file)
        specs = sw.grid(base, seed_list, sources, **grid_axes)
        if ltm_file is not None:
            ltm = (ltm_file, _utf8(ltm_file))
            specs = [dataclasses.replace(s, ltm=ltm) for s in specs]
    try:
        runs = _sweep_with_bar(root, specs, generations, workers, backend, address, as_json,
                               unit_timeout)
    except (sw.SweepError, sw.BackendError) as exc:
        raise click.UsageError(str(exc)) from None
    _sweep_out(root, runs, as_json)


def _utf8(path: str) -> str:
    """A molecule file's text for a sweep spec (which keeps texts): exit 1 if not UTF-8."""
    try:
        return _read(path).decode("utf-8")
    except UnicodeDecodeError as exc:
        _echo_err(f"{path}: not UTF-8 text (byte {exc.start})")
        sys.exit(EXIT_PROBLEMS)


def _sweep_with_bar(root: Path, specs: Sequence[Any], generations: int, workers: int,
                    backend: str, address: str | None, as_json: bool,
                    unit_timeout: float | None) -> list[Any]:
    """:func:`molc.evolve.sweep.sweep` under one progress bar over all runs' generations
    (on a terminal, without --json)."""
    from molc.evolve import sweep as sw
    counts: dict[str, int] = {}
    with _generations_bar(as_json, "{task.fields[runs]} run(s) done") as bar:
        task = bar.add_task(f"sweep of {len(specs)} run(s)", total=len(specs) * generations,
                            runs=0)

        def progress(name: str, k: int) -> None:
            counts[name] = min(k, generations)
            bar.update(task, completed=sum(counts.values()),
                       runs=sum(v == generations for v in counts.values()))
        return sw.sweep(root, specs, generations, workers=workers, backend=backend,
                        address=address, progress=progress, unit_timeout=unit_timeout)


def _sweep_out(root: Path, runs: Sequence[Any], as_json: bool) -> None:
    """Print the runs (table or JSON) and exit: 1 when a run failed, else 0."""
    failed = any(r.status == "failed" for r in runs)
    if as_json:
        click.echo(dumps({"ok": not failed, "root": str(root),
                          "runs": [r.to_json() for r in runs]}, indent=2))
    else:
        _summary_table(runs, root)
    sys.exit(EXIT_PROBLEMS if failed else EXIT_OK)


sweep_command.params[-1:-1] = [p for p in evolve.params if p.name not in _NOT_SHARED]
