"""``molc check``: every problem of molecule files at once, as text or JSON."""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Sequence

import click

from molc.cli.common import EXIT_OK, EXIT_PROBLEMS, FileUsageError, _body_spec, _echo_err, \
    _read, _registry
from molc.jsonout import dumps


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(allow_dash=True))
@click.option("--format", "fmt", type=click.Choice(["text", "json"]), default="text",
              show_default=True, help="json prints one object with every diagnostic.")
@click.option("--body", default="nao", show_default=True,
              help="Body whose sensor and motor keys the molecules use (nao, arm).")
@click.option("--no-warnings", is_flag=True, help="Show errors only.")
@click.option("--memory-budget", default="1GiB", show_default=True, metavar="BYTES",
              help="Refuse files whose atoms would need more memory (E0127), e.g. 4GiB.")
@click.option("--tick-budget", default=1.0, show_default=True, type=click.FloatRange(min=1e-6),
              metavar="SECONDS", help="Refuse files whose atoms would need more seconds of "
              "work in one tick (E0128).")
def check(files: Sequence[str], fmt: str, body: str, no_warnings: bool, memory_budget: str = "1GiB",
          tick_budget: float = 1.0) -> None:
    """Check molecule files: syntax, atom types and parameters, keys, the body's namespace.

    Reports every problem at once, each as file:line:col with the source line, a caret and a
    stable code (E0xxx errors, W0xxx warnings). Each file is checked on its own (`molc run A B`
    checks files together). `-` reads standard input (named <stdin>); a directory means every
    .mol file beneath it, in sorted order. Exits 1 if any file has an error.
    """
    from molc.api import Budget, check_source
    from molc.dsl.budget import parse_bytes
    from molc.dsl.diagnostics import MolError, render_all
    try:
        budget = Budget(parse_bytes(memory_budget), tick_budget)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--memory-budget") from None
    spec = _body_spec(body)
    registry = _registry()
    results = []
    paths = _expand(files)
    for path in paths:
        try:
            data = _read_stdin() if path == STDIN else _read(path)
        except MolError as exc:  # too large: reported as a problem of that file
            results.append((path, list(exc.diagnostics), None))
            continue
        diags, text = check_source(data, path, registry=registry, body=spec, budget=budget)
        if no_warnings:
            diags = [d for d in diags if d.is_error]
        results.append((path, diags, text))
    n_err = sum(d.is_error for _, ds, _ in results for d in ds)
    n_warn = sum(not d.is_error for _, ds, _ in results for d in ds)
    if fmt == "json":
        click.echo(dumps({"files": [{"file": p, "diagnostics": [d.to_json() for d in ds]}
                                    for p, ds, _ in results],
                          "errors": n_err, "warnings": n_warn}, indent=2))
    else:
        for _, diags, text in results:
            if diags:
                click.echo(render_all(diags, text))
        bad = sum(any(d.is_error for d in ds) for _, ds, _ in results)
        _echo_err(f"checked {len(paths)} file(s): {n_err} error(s), {n_warn} warning(s)"
                  + (f"; {bad} file(s) with errors" if bad else ""))
    sys.exit(EXIT_PROBLEMS if n_err else EXIT_OK)


#: how standard input is named, as ``-`` on the command line and in diagnostics
STDIN = "<stdin>"


def _expand(args: Sequence[str]) -> list[str]:
    """``check``'s arguments as files: ``-`` is standard input (once), a directory every
    ``.mol`` file beneath it (sorted; a usage error when it holds none)."""
    out: list[str] = []
    for arg in args:
        if arg == "-":
            if STDIN not in out:
                out.append(STDIN)
        elif os.path.isdir(arg):
            found = sorted(str(p) for p in Path(arg).rglob("*.mol") if p.is_file())
            if not found:
                raise FileUsageError(f"no .mol file under {arg}")
            out.extend(found)
        else:
            out.append(arg)
    return out


def _read_stdin() -> bytes:
    """Standard input's bytes, read no further than the limit (E0009 past it)."""
    from molc.dsl.parser import MAX_BYTES, decode
    data = sys.stdin.buffer.read(MAX_BYTES + 1)
    if len(data) > MAX_BYTES:
        decode(data, STDIN)  # raises MolError E0009
    return data
