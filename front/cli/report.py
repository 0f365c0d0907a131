"""``molc report`` and ``molc lineage``: what a `molc evolve` run did, read from its store."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from molc.cli.common import FileUsageError, _echo_err, _os_reason
from molc.jsonout import dumps


def _open_store(directory: str) -> Any:
    """The run store of ``directory``, read-only (no lock: a run in progress can be read); a
    directory that holds none (or a broken one) is a one-line usage error."""
    from molc.evolve.store import RunStore, StoreError
    try:
        return RunStore.open(Path(directory), readonly=True)
    except StoreError as exc:
        raise FileUsageError(str(exc)) from None


@click.command()
@click.argument("directory", metavar="DIR", type=click.Path(file_okay=False))
@click.option("--out", "out_dir", type=click.Path(file_okay=False), metavar="PLOTS_DIR",
              help="Where the PNG plots and lineage.dot go (default: DIR/report).")
@click.option("--no-plots", is_flag=True, help="Print the table only.")
@click.option("--json", "as_json", is_flag=True,
              help="Print the table, LTM sizes and survivors as one JSON object.")
def report(directory: str, out_dir: str | None, no_plots: bool, as_json: bool) -> None:
    """What a `molc evolve` run did, per generation: population and LTM sizes, births,
    deaths, transfers, faults, trials, best and mean actor fitness, and per game its best and
    mean F(a, g) and its game fitness f_g. Writes PNG plots (actor fitness per game, game
    fitness, LTM growth, the lineage of the survivors) and the lineage as DOT.
    """
    from molc.evolve.report import Report, table, write_plots
    store = _open_store(directory)
    try:
        rep = Report(store)
        plots: list[Path] = []
        if not no_plots:
            target = Path(out_dir) if out_dir else Path(directory) / "report"
            try:
                plots = write_plots(rep, target)
            except OSError as exc:
                raise FileUsageError(f"cannot write the plots in {target}: "
                                     f"{_os_reason(exc)}") from None
        if as_json:
            click.echo(dumps({**rep.to_json(), "plots": [str(p) for p in plots]}, indent=2))
        else:
            from rich.console import Console
            console = Console(width=None if sys.stdout.isatty() else 160)
            console.print(table(rep, f"{directory}: {len(rep.generations)} generation(s), "
                                     f"seed {store.seed}"))
            if plots:
                _echo_err(f"wrote {len(plots)} file(s) in {plots[0].parent}")
    finally:
        store.close()


@click.command()
@click.argument("directory", metavar="DIR", type=click.Path(file_okay=False))
@click.argument("molecule_id", metavar="ID")
@click.option("--json", "as_json", is_flag=True, help="The ancestry as JSON (with texts).")
def lineage(directory: str, molecule_id: str, as_json: bool) -> None:
    """A molecule's line of descent in a `molc evolve` run, newest first, with the operator
    and the change that made each one. ID: an id, the start of one, or a molecule name."""
    from molc.evolve.report import find_molecule, lineage_text
    store = _open_store(directory)
    try:
        try:
            mid = find_molecule(store, molecule_id)
        except KeyError as exc:
            raise FileUsageError(f"{directory}: {exc.args[0]}") from None
        chain = store.ancestry(mid)
    finally:
        store.close()
    if as_json:
        click.echo(dumps({"id": mid, "ancestry": chain}, indent=2))
    else:
        click.echo(lineage_text(chain), nl=False)
