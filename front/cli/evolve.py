"""``molc evolve``: one run of the actor/game co-evolution loop into a run directory."""
from __future__ import annotations

import contextlib
import dataclasses
import sys
from pathlib import Path
from typing import Any, Sequence

import click

from molc.cli.common import EXIT_OK, _alone, _body_spec, _echo_err, _finite_seconds, \
    _generations_bar, _packaged, _problems, _read, _registry, _workers
from molc.jsonout import dumps


@click.command()
@click.argument("files", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="evolve-run",
              show_default=True, help="The new run's directory (must not hold anything yet).")
@click.option("--resume", "resume_dir", type=click.Path(file_okay=False), default=None,
              metavar="DIR", help="Continue the run in DIR to --generations in total, with "
              "its own options (only --generations, --json and the execution settings "
              "--workers, --backend, --address, --unit-timeout apply).")
@click.option("--generations", default=10, show_default=True, type=click.IntRange(1, 10**6),
              help="Generations in total (a resumed run counts the ones it has).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="The root of the run's seed tree.")
@click.option("--body", "body_name", default="nao", show_default=True, help="nao or arm.")
@click.option("--mode", type=click.Choice(["fixed", "free"]), default="fixed", show_default=True,
              help="NAO base: fixed torso or free-standing.")
@click.option("--seconds", default=2.0, show_default=True, type=click.FloatRange(0.01, 3600),
              callback=_finite_seconds, help="Maximum seconds of simulated time per trial.")
@click.option("--actors", default=8, show_default=True, type=click.IntRange(1, 4096),
              help="Size of the actor population (reflexes count).")
@click.option("--games", default=6, show_default=True, type=click.IntRange(1, 4096),
              help="Size of the game population (reflexes count).")
@click.option("--workers", default=None, type=click.IntRange(1, 1024),
              help="Processes (or Ray actors) that run trials (default: this machine's cores; "
              "on a Ray cluster, say how many of its cores to use); results do not depend on "
              "it.")
@click.option("--backend", type=click.Choice(["process", "ray"]), default="process",
              show_default=True, help="Where the trials run: process, a pool of local "
              "processes; ray, Ray actors (pip install \"molc[ray]\"), on a local Ray started "
              "for the run or on the cluster given by --address. Results do not depend on it.")
@click.option("--address", default=None, metavar="ADDR",
              help="With --backend ray: the Ray cluster to use, as Ray names it (auto: the one "
              "`ray start --head` started on this machine; HOST:6379: a head node). Default: a "
              "local Ray with --workers CPUs, stopped at the end.")
@click.option("--unit-timeout", "unit_timeout", default=None, metavar="SECONDS",
              type=click.FloatRange(0, None, min_open=True),
              help="Wall-time limit of a unit of work (one memory-connected group of actors' "
              "trials), from when a worker begins it (a worker's first unit also makes its "
              "body): a unit still running after it is cancelled and counted as a fault of its "
              "molecules (no scores that generation); the run goes on. Default: no limit.")
@click.option("--game-fitness", "game_fitness", default="entropy", show_default=True,
              type=click.Choice(["variance", "normalised", "rechenberg", "entropy", "random"]),
              help="How a game's fitness is computed from the actors' scores on it.")
@click.option("--selection", type=click.Choice(["tournament", "random"]), default="tournament",
              show_default=True, help="Selection of parents and of the removed (random: a "
              "control without selection).")
@click.option("--min-trials", default=3, show_default=True, type=click.IntRange(1, 1000),
              help="Trials per actor before its fitness can count as stable.")
@click.option("--max-trials", default=6, show_default=True, type=click.IntRange(1, 1000),
              help="Trials per actor per generation at most.")
@click.option("--budget", default=None, type=click.IntRange(1, None),
              help="Trials per generation over the whole population (default: --max-trials "
              "per actor).")
@click.option("--fixation", default=5, show_default=True, type=click.IntRange(1, 10**6),
              help="Generations a molecule must be the best of its kind in a row to move to "
              "long-term memory.")
@click.option("--similarity-weight", "similarity_weight", default=0.5, show_default=True,
              type=click.FloatRange(0, None), help="LTM penalty: this times a molecule's "
              "similarity to LTM times the range of its fitness rule (the largest |f_g| for "
              "the variance rule).")
@click.option("--ltm", "ltm_file", type=click.Path(dir_okay=False), default=None,
              help="A long-term memory exported by an earlier run (its ltm.mol): loaded frozen.")
@click.option("--evolve-games/--fixed-games", "evolve_games", default=True,
              help="--fixed-games: no game evolution, the innate games stay the game "
              "population (still assessed and crediting actors; a control).")
@click.option("--json", "as_json", is_flag=True,
              help="Print one JSON object with a summary per generation.")
def evolve(files: Sequence[str], out_dir: str, resume_dir: str | None, generations: int,
           seed: int, body_name: str, mode: str, seconds: float, actors: int, games: int,
           workers: int | None, game_fitness: str, selection: str, min_trials: int,
           max_trials: int, budget: int | None, ltm_file: str | None, as_json: bool,
           fixation: int = 5, similarity_weight: float = 0.5, evolve_games: bool = True,
           backend: str = "process", address: str | None = None,
           unit_timeout: float | None = None) -> None:
    """Evolve populations of actor and game molecules (the paper's Darwinian loop).

    FILES hold the innate molecules (actors tagged `reflex` are never erased); without FILES,
    the packaged innate molecules on the fixed-torso NAO. Each generation: trials until every
    actor's fitness is stably approximated (or the budget is spent), game fitness, transfer to
    long-term memory, replication and mutation. Everything goes to the run directory's store
    (run.sqlite), with the population of the last generation, the LTM and the best actor per
    game as .mol text; `molc report DIR` reads it. A run stopped at any moment (even kill -9)
    loses at most the generation in progress: `molc evolve --resume DIR` continues it exactly.
    The trials run on --workers local processes, or with --backend ray on Ray actors, on this
    machine or a cluster (--address); the results are the same.
    """
    from molc.dsl.diagnostics import MolError
    from molc.evolve import loop
    from molc.evolve.assess import BackendError
    from molc.evolve.store import StoreError
    ctx = click.get_current_context()
    workers = _workers(workers, backend, address)
    try:
        if backend == "ray":  # before anything is made
            from molc.evolve.ray_pool import check_address, require_ray
            require_ray()
            if address is not None:
                check_address(address)
        if resume_dir is not None:
            _alone(ctx, files, [p for p in ctx.params if p not in _RESUME_TAKES],
                   "--resume continues a run with its own options")
            directory = Path(resume_dir)
        else:
            spec = _body_spec(body_name)
            if files:
                sources = [(f, _read(f)) for f in files]
            else:
                if body_name != "nao":
                    raise click.UsageError("without FILES molc evolve runs the packaged NAO "
                                           "molecules; give innate molecules for --body "
                                           f"{body_name}")
                sources = [(f, _packaged(f)) for f in loop.DEFAULT_SOURCES]
            ltm = []
            if ltm_file is not None:
                from molc.evolve.ltm import load_ltm
                _read(ltm_file)  # a missing or unreadable file is a usage error
                ltm = load_ltm(ltm_file, _registry(), spec)
            options = _run_options(ctx.params, tuple(f for f, _ in sources), ltm_file)
            directory = Path(out_dir)
            loop.start(directory, options, sources, ltm).close()
        summaries = []
        with _generations_bar(as_json, "{task.fields[trials]} trials") as bar:
            task = bar.add_task("evolving", total=generations, trials=0)
            done = {"trials": 0}

            def trials_done(k: int) -> None:
                done["trials"] += k
                bar.update(task, trials=done["trials"])

            def generation_done(s: Any) -> None:
                summaries.append(s)
                bar.update(task, completed=s.generation + 1)
                if not as_json:
                    click.echo(s.line())
            # with --json stdout holds the JSON alone (Ray prints a worker's death to stdout)
            with contextlib.redirect_stdout(sys.stderr) if as_json else contextlib.nullcontext():
                loop.evolve(directory, generations, workers, generation_done, trials_done,
                            backend, address, unit_timeout)
    except (StoreError, BackendError, loop.UsageError) as exc:
        raise click.UsageError(str(exc)) from None
    except MolError as exc:
        _problems(exc)
    if as_json:
        click.echo(dumps({"directory": str(directory), "generations":
                          [dataclasses.asdict(s) for s in summaries]}, indent=2))
    else:
        _echo_err(f"run in {directory}: `molc report {directory}` for the table and plots")
    sys.exit(EXIT_OK)


#: what `molc evolve --resume` takes besides (the run's own options are fixed)
_RESUME_TAKES = frozenset({"files", "resume_dir", "generations", "workers", "as_json", "backend",
                           "address", "unit_timeout"})

#: `molc evolve` parameters named otherwise than the run Options field they set
_OPTION_ALIASES = {"body_name": "body", "ltm_file": "ltm"}


def _run_options(params: dict[str, Any], sources: Sequence[str], ltm_file: str | None):
    """The run :class:`~molc.evolve.loop.Options` of `molc evolve`'s (and `molc sweep`'s) run
    flags: each flag sets the field of its name (or of :data:`_OPTION_ALIASES`)."""
    from molc.evolve import loop
    fields = {f.name for f in dataclasses.fields(loop.Options)}
    values = {f: v for k, v in params.items() if (f := _OPTION_ALIASES.get(k, k)) in fields}
    values["max_trials"] = max(values["max_trials"], values["min_trials"])
    values.update(sources=tuple(sources), ltm=ltm_file)
    return loop.Options(**values)
