"""What the ``molc`` commands share: exit codes, one-line usage errors for files molc cannot
read or write, the body and atom registry a command names, checks of shared options, the
packaged molecules, and the progress bars (on a terminal only, never with --json)."""
from __future__ import annotations

import contextlib
import math
import os
import sys
from typing import Any, Callable, Iterator, NoReturn, Sequence, TextIO

import click

EXIT_OK, EXIT_PROBLEMS, EXIT_USAGE, EXIT_INTERNAL = 0, 1, 2, 3


def _echo_err(text: str) -> None:
    click.echo(text, err=True)


class FileUsageError(click.ClickException):
    """A file molc cannot read or write (missing, no regular file, no permission): one line
    on stderr, exit 2, no usage text (the command line itself was fine)."""

    exit_code = EXIT_USAGE


def _os_reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _read(path: str) -> bytes:
    """A molecule file's bytes: a usage error if it cannot be read or is no regular file,
    :class:`MolError` E0009 (read no further than the limit) if it is too large."""
    from molc.dsl.parser import read_source
    try:
        return read_source(path)
    except OSError as exc:
        raise FileUsageError(f"cannot read {path}: {_os_reason(exc)}") from None


def _body_spec(name: str, option: str | None = "--body"):
    """The spec of body ``name``; a usage error naming ``option`` (None: the positional NAME
    of ``molc body``) when there is no such body."""
    from molc.interpreter.bodies import BODY_NAMES, get_body_spec
    try:
        return get_body_spec(name)
    except (KeyError, ValueError) as exc:
        if option is None:
            raise click.UsageError(f"no body named {name}; the bodies are: "
                                   + ", ".join(BODY_NAMES)) from None
        raise click.BadParameter(str(exc), param_hint=option) from None


def _registry():
    from molc.stdlib_atoms import AtomRegistryError, standard_registry
    try:
        return standard_registry()
    except AtomRegistryError as exc:
        raise click.UsageError(str(exc)) from None


def _finite_seconds(ctx: click.Context, param: click.Parameter, value: float) -> float:
    if not math.isfinite(value):  # FloatRange lets NaN through (every comparison is false)
        raise click.BadParameter(f"{value} is not a number of seconds", ctx, param)
    return value


def _writable_dir(directory: str, option: str) -> None:
    """Make ``directory`` (and its parents) if need be; a one-line usage error if that fails
    or it is not a directory we may write into."""
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError as exc:
        raise FileUsageError(f"{option} {directory}: cannot make the directory: "
                             f"{_os_reason(exc)}") from None
    if not os.access(directory, os.W_OK | os.X_OK):
        raise FileUsageError(f"{option} {directory}: the directory is not writable")


def _check_writable(path: str, option: str) -> None:
    """Refuse, before a run, an output path that cannot be written (one line, exit 2)."""
    directory = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise FileUsageError(f"cannot write {option} {path}: it is a directory")
    if not os.path.isdir(directory):
        why = "is not a directory" if os.path.exists(directory) else "does not exist"
        raise FileUsageError(f"cannot write {option} {path}: {directory} {why}")
    if not os.access(directory, os.W_OK | os.X_OK) or \
            (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise FileUsageError(f"cannot write {option} {path}: permission denied")


def _open_for_writing(path: str, option: str) -> TextIO:
    _check_writable(path, option)
    try:
        return open(path, "w", encoding="utf-8")
    except OSError as exc:
        raise FileUsageError(f"cannot write {option} {path}: {_os_reason(exc)}") from None


def _write_new(path: str, text: str, option: str) -> None:
    with _open_for_writing(path, option) as fh:
        try:
            fh.write(text)
        except OSError as exc:
            raise FileUsageError(f"cannot write {option} {path}: {_os_reason(exc)}") from None


def _shape(s) -> str:
    return "any" if s is None else ("scalar" if s == () else f"vector{list(s)}")


def _problems(exc: Any) -> NoReturn:
    """Show a :class:`MolError`'s diagnostics on stderr and exit 1 (problems in the
    molecules)."""
    from molc.dsl.diagnostics import render_all
    _echo_err(render_all(exc.diagnostics, exc.source))
    sys.exit(EXIT_PROBLEMS)


#: the molecules `molc run`, `molc graph` and `molc video` take without FILE (the paper's Fig. 4)
PACKAGED_RUN = "reacting_to_resistance.mol"


def _packaged(name: str) -> bytes:
    """The bytes of a molecule file packaged with molc (what a command runs without FILES)."""
    from importlib import resources
    return resources.files("molc.molecules").joinpath(name).read_bytes()


def _from_command_line(ctx: click.Context, names: Sequence[str]) -> list[str]:
    """Which of the parameters ``names`` were given on the command line, as flags."""
    out = []
    for p in ctx.command.params:
        source = ctx.get_parameter_source(p.name) if p.name in names else None
        if source is not None and source.name == "COMMANDLINE":
            out.append(p.opts[0] if p.opts else p.name)
    return out


def _alone(ctx: click.Context, files: Sequence[str], names: Sequence[str], why: str) -> None:
    """A usage error (``why``; what cannot be given with it) when FILES or any of the
    parameters ``names`` were given on the command line with an option that takes none."""
    extra = _from_command_line(ctx, names)
    if extra or files:
        raise click.UsageError(f"{why}; {', '.join(['FILES'] * bool(files) + extra)} cannot be "
                               "given with it")


def _workers(workers: int | None, backend: str, address: str | None) -> int:
    """``--workers`` (default: this machine's cores), after checking that ``--address`` comes
    with ``--backend ray``."""
    if address is not None and backend != "ray":
        raise click.UsageError("--address is for --backend ray")
    return workers or os.cpu_count() or 1


def _progress_bar(as_json: bool, *columns: Any) -> Any:
    """A transient rich progress bar on stderr (``columns``, or rich's default ones), shown on
    a terminal only and never with --json, so that piped output holds the results alone."""
    from rich.console import Console
    from rich.progress import Progress
    console = Console(stderr=True)
    return Progress(*columns, console=console, disable=not console.is_terminal or as_json,
                    transient=True)


@contextlib.contextmanager
def _ticks_bar(as_json: bool, label: str, spec: Any, trials: int,
               seconds: float) -> Iterator[Callable[[int], None]]:
    """The progress bar of `molc run` and `molc video` over the ticks of every trial: yields
    the callback that advances it by k ticks."""
    with _progress_bar(as_json) as bar:
        task = bar.add_task(label, total=trials * int(round(seconds / spec.tick_seconds)))
        yield lambda k: bar.advance(task, k)


def _generations_bar(as_json: bool, counted: str) -> Any:
    """The progress bar of `molc evolve` and `molc sweep`: generations done of all, and the
    text ``counted`` (a format of the task's fields)."""
    from rich.progress import BarColumn, TextColumn, TimeRemainingColumn
    return _progress_bar(as_json, TextColumn("{task.description}"), BarColumn(),
                         TextColumn("{task.completed}/{task.total} generations"),
                         TextColumn(counted), TimeRemainingColumn())
