"""The ``molc`` command line: check, fmt, mutants, atoms, body, run.

Exit codes mean the same in every command: 0 success, 1 problems in the user's molecules (or
``fmt --check`` found files to reformat), 2 a usage error (bad option, missing file, broken
plug-in), 3 an internal error of molc itself (a bug: please report it).
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import stat
import sys
import tempfile
import traceback
from pathlib import Path
from typing import Any, Sequence, TextIO

import click

from molc.jsonout import dumps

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


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(package_name="molc", prog_name="molc")
def cli() -> None:
    """molc: actor and game molecules of the Darwinian cognitive architecture (Fernando & Vasas
    2013), checked, formatted, mutated and run on a simulated NAO.

    \b
    Typical session:
      molc check molecules/*.mol           static check: syntax, atom types, params, keys, body
      molc fmt -w my.mol                   rewrite a file in the canonical layout
      molc mutants my.mol -n 10 --seed 1   the adjacent possible: ten one-step mutants
      molc run molecules/reacting_to_resistance.mol   run on the NAO, fitness per game
      molc atoms                           the atom catalogue

    Exit codes: 0 ok, 1 problems in the molecules, 2 usage error, 3 internal error.
    """


# ---------------------------------------------------------------- check

@cli.command()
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


# ---------------------------------------------------------------- fmt

@cli.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("-w", "--write", is_flag=True, help="Rewrite the files in place.")
@click.option("--check", "check_only", is_flag=True,
              help="Write nothing; exit 1 if a file is not in canonical form.")
def fmt(files: Sequence[str], write: bool, check_only: bool) -> None:
    """Print molecule files in the canonical layout (the one evolved dumps use).

    Comments are kept. A file with a syntax error is reported and left untouched.
    """
    from molc.api import format_source
    from molc.dsl.diagnostics import Diagnostic, MolError, render_all
    from molc.dsl.parser import MAX_BYTES
    changed, failed = [], False
    for path in files:
        try:
            data = _read(path)
            text = format_source(data, path)
            size = len(text.encode("utf-8"))
            if size > MAX_BYTES:  # molc would refuse its own output: leave the file as it is
                raise MolError([Diagnostic(
                    "E0009", f"the canonical form of this file would be {size:,} bytes; "
                    f"molecule files are limited to {MAX_BYTES:,} bytes", file=path,
                    help="split the molecules across several files; the file is left as "
                    "it is")])
        except MolError as exc:
            _echo_err(render_all(exc.diagnostics, exc.source))
            failed = True
            continue
        original = data.decode("utf-8", "replace")
        if text != original:
            changed.append(path)
        if check_only:
            continue
        if write:
            if text != original:
                _write_in_place(path, text)
        else:
            click.echo(text, nl=False)
    if check_only and changed:
        for path in changed:
            _echo_err(f"would reformat {path}")
    if write and changed:
        _echo_err(f"reformatted {len(changed)} file(s)")
    sys.exit(EXIT_PROBLEMS if failed or (check_only and changed) else EXIT_OK)


def _write_in_place(path: str, text: str) -> None:
    """Give ``path`` new contents and keep the file's identity: write through a symlink to its
    target, keep mode, owner and group. The new text goes to a temporary file beside the
    target and is renamed over it, so an interrupted write loses nothing; where the owner
    cannot be kept that way (another user's file we may write) or the file has other hard
    links, the target is rewritten in place instead. A failure is a one-line usage error."""
    target = os.path.realpath(path)
    data = text.encode("utf-8")
    try:
        info = os.stat(target)
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(target), prefix=".molc-",
                                   suffix=".mol")
    except OSError as exc:
        where = f" (its directory {os.path.dirname(target)})" \
            if isinstance(exc, PermissionError) else ""
        raise FileUsageError(f"cannot write {path}{where}: {_os_reason(exc)}") from None
    try:
        in_place = info.st_nlink > 1
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), stat.S_IMODE(info.st_mode))
            mine = os.fstat(fh.fileno())
            if (mine.st_uid, mine.st_gid) != (info.st_uid, info.st_gid):
                try:
                    os.fchown(fh.fileno(), info.st_uid, info.st_gid)
                except PermissionError:
                    in_place = True
            if not in_place:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        if in_place:
            os.unlink(tmp)
            with open(target, "r+b") as fh:
                fh.write(data)
                fh.truncate()
        else:
            os.replace(tmp, target)
    except OSError as exc:
        raise FileUsageError(f"cannot write {path}: {_os_reason(exc)}") from None
    finally:  # after a rename or an in-place write there is nothing left to remove
        if os.path.lexists(tmp):
            os.unlink(tmp)


# ---------------------------------------------------------------- mutants

@cli.command()
@click.argument("file", required=False, type=click.Path(dir_okay=False))
@click.option("-n", "count", type=click.IntRange(1, 100000), default=10, show_default=True,
              help="How many one-step mutants.")
@click.option("--seed", type=click.IntRange(0, None), default=0, show_default=True,
              help="Same seed, same mutants, byte for byte (a whole number >= 0).")
@click.option("--op", "op", default=None,
              help="Use only this operator (see --list-ops); default: any that applies.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Write mutant-001.mol ... into this directory instead of stdout.")
@click.option("--body", default="nao", show_default=True, help="Body of the molecules.")
@click.option("--list-ops", is_flag=True, help="List the variation operators and exit.")
def mutants(file: str | None, count: int, seed: int, op: str | None, out_dir: str | None, body: str,
            list_ops: bool) -> None:
    """Write N one-step mutants of FILE: the adjacent possible, as complete .mol files.

    Each mutant is headed by comments naming the operator and what it changed, like the paper's
    lists of one-step mutants (Fig. 4). Operators: A-type atom copy with generic mutation,
    specific mutation, GP point/subtree/constant, crossover; M-type duplication; deletion.
    """
    from molc.api import load_module
    from molc.dsl.diagnostics import MolError, render_all
    from molc.dsl.mutate import OPERATORS, Env, NotApplicable, mutate
    from molc.dsl.printer import print_module
    import numpy as np
    if list_ops:
        for o in OPERATORS.values():
            first = " ".join(o.doc.split())
            click.echo(f"{o.name:14} {o.family:9} {first}")
        return
    if file is None:
        raise click.UsageError("missing argument FILE (the molecules to mutate); "
                               "`molc mutants --list-ops` needs none")
    if op is not None and op not in OPERATORS:
        raise click.BadParameter(f"unknown operator {op!r}; choose from "
                                 + ", ".join(OPERATORS), param_hint="--op")
    env = Env(_registry(), _body_spec(body))
    try:
        module, text = load_module(_read(file), file, registry=env.registry, body=env.body,
                                   strict=True)
    except MolError as exc:
        _echo_err(render_all(exc.diagnostics, exc.source))
        sys.exit(EXIT_PROBLEMS)
    children = np.random.SeedSequence(seed).spawn(count)
    if out_dir:
        _writable_dir(out_dir, "--out")
    width = max(3, len(str(count)))
    for i, child in enumerate(children, start=1):
        rng = np.random.Generator(np.random.PCG64(child))
        try:
            m = mutate(module, rng, op, env)
        except NotApplicable as exc:
            _echo_err(f"molc: {exc}")
            sys.exit(EXIT_PROBLEMS)
        head = (f"# mutant {i} of {count}: {os.path.basename(file)}, seed {seed}\n"
                f"# operator: {m.op} ({OPERATORS[m.op].family})\n"
                f"# change: {m.description}\n")
        body_text = head + print_module(m.module)
        name = f"mutant-{i:0{width}d}.mol"
        if out_dir:
            try:
                Path(out_dir, name).write_text(body_text, encoding="utf-8")
            except OSError as exc:
                raise FileUsageError(f"cannot write {Path(out_dir, name)}: "
                                     f"{_os_reason(exc)}") from None
        else:
            click.echo(f"# ===== {name} =====")
            click.echo(body_text)
    if out_dir:
        _echo_err(f"wrote {count} mutant(s) to {out_dir}")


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


# ---------------------------------------------------------------- atoms

@cli.command()
@click.argument("names", nargs=-1)
@click.option("--json", "as_json", is_flag=True, help="Machine-readable catalogue.")
def atoms(names: Sequence[str], as_json: bool) -> None:
    """The atom catalogue: every type, its parameters, inputs, outputs and documentation."""
    registry = _registry()
    types = list(registry)
    if names:
        unknown = [x for x in names if x not in registry]
        if unknown:
            hints = {x: _suggest_type(registry, x) for x in unknown}
            raise click.UsageError("unknown atom type(s): " + ", ".join(
                f"{x}" + (f" (did you mean {hints[x][0]}?)" if hints[x] else "") for x in unknown))
        types = [registry[x] for x in names]
    if as_json:
        click.echo(dumps([_atom_json(t) for t in types], indent=2))
        return
    for t in types:
        click.echo(_atom_text(t))


def _suggest_type(registry, name: str) -> list[str]:
    """Atom types ``name`` may mean: those it begins or is part of (``hill`` ->
    ``hill_climber``), then the close spellings (``hill_climbr``)."""
    low = name.lower()
    part = [t for t in registry.names() if t.startswith(low)] + \
        [t for t in registry.names() if low in t and not t.startswith(low)]
    return list(dict.fromkeys(part + registry.suggest(name)))[:3] if len(low) >= 2 else \
        registry.suggest(name)


def _port(p) -> dict[str, Any]:
    return {"name": p.name, "shape": None if p.shape is None else list(p.shape),
            "optional": p.optional, "doc": p.doc}


def _atom_json(t) -> dict[str, Any]:
    def default(v):
        return None if v.__class__.__name__ == "_Required" else (list(v) if isinstance(v, tuple) else v)
    return {
        "name": t.name, "summary": t.summary, "doc": _plain(t.documentation()),
        "across_trials": dict(zip(("keeps", "afresh"), _across_trials(t))),
        "roles": sorted(t.roles), "ends_trial": t.ends_trial, "variadic_inputs": t.variadic_inputs,
        "params": [{"name": p.name, "kind": p.kind.value, "default": default(p.default),
                    "required": p.required, "low": p.low, "high": p.high,
                    "choices": list(p.choices), "doc": p.doc} for p in t.params],
        "inputs": [_port(p) for p in t.inputs], "outputs": [_port(p) for p in t.outputs],
        "registers": [{"name": r.name, "kind": r.kind.value, "doc": r.doc} for r in t.registers],
        "module": t.__module__,
    }


def _shape(s) -> str:
    return "any" if s is None else ("scalar" if s == () else f"vector{list(s)}")


def _atom_text(t) -> str:
    lines = [click.style(t.name, bold=True) + f"  ({', '.join(sorted(t.roles))})"
             + ("  [ends the trial]" if t.ends_trial else "")]
    if t.summary:
        lines.append(f"  {t.summary}")
    for p in t.params:
        lines.append(f"  param  {p.name}: {p.describe()}" + (f"  {p.doc}" if p.doc else ""))
    for p in t.inputs:
        lines.append(f"  in     {p.name}: {_shape(p.shape)}" + (" (optional)" if p.optional else "")
                     + (f"  {p.doc}" if p.doc else ""))
    if t.variadic_inputs:
        lines.append("  in     ...: any further named inputs")
    for p in t.outputs:
        lines.append(f"  out    {p.name}: {_shape(p.shape)}" + (" (optional)" if p.optional else "")
                     + (f"  {p.doc}" if p.doc else ""))
    for r in t.registers:
        lines.append(f"  reg    {r.name}: {r.kind.value}" + (f"  {r.doc}" if r.doc else ""))
    keeps, afresh = _across_trials(t)
    lines.append(f"  across trials: keeps {keeps}; starts afresh: {afresh}"
                 + (" (in a game molecule, everything starts afresh)"
                    if {"actor", "game"} <= set(t.roles) else ""))
    doc = _plain(t.documentation())
    if doc:
        lines.extend("  | " + line for line in doc.splitlines())
    return "\n".join(lines) + "\n"


def _across_trials(t) -> tuple[str, str]:
    """What an atom of type ``t`` keeps from one trial to the next and what starts afresh (a
    plug-in that does not say: what the contract's defaults say)."""
    if "actor" not in t.roles:  # a game atom is reset at every trial
        return "nothing (a game atom is reset at every trial)", "everything"
    return _plain(t.keeps), _plain(t.afresh)


def _plain(text: str) -> str:
    """Documentation as a user reads it: reST markup (````x````, ``:meth:`x```) as `x`."""
    import re
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"`\1`", text)
    return text.replace("``", "`")


# ---------------------------------------------------------------- body

@cli.command()
@click.argument("name", default="nao")
@click.option("--urdf", is_flag=True, help="Print the generated URDF of the body (NAO only).")
@click.option("--mode", type=click.Choice(["fixed", "free"]), default="free", show_default=True,
              help="With --urdf: fixed torso or free-standing model.")
@click.option("--json", "as_json", is_flag=True, help="The key namespace as JSON.")
def body(name: str, urdf: bool, mode: str, as_json: bool) -> None:
    """A body's sensor and motor keys; with --urdf, the project's NAO model for other tools."""
    spec = _body_spec(name, None)
    if urdf:
        if name != "nao":
            raise click.UsageError("--urdf exists for the nao only")
        from molc.interpreter.bodies import export_urdf
        click.echo(export_urdf(mode), nl=False)
        return
    keys = [("sensor", k) for k in spec.sensors.values()] + [("motor", k) for k in spec.motors.values()]
    if as_json:
        click.echo(dumps({"name": spec.name, "doc": spec.doc, "tick_seconds": spec.tick_seconds,
                               "joints": list(spec.joints), "aliases": dict(spec.aliases),
                               "keys": [{"role": r, "key": k.key, "shape": list(k.shape),
                                         "low": k.low, "high": k.high, "unit": k.unit,
                                         "doc": k.doc} for r, k in keys]}, indent=2))
        return
    click.echo(f"{spec.name}: {spec.doc} (tick {spec.tick_seconds * 1000:g} ms)")
    for role, k in keys:
        rng = f" [{k.low:g}, {k.high:g}]" if k.low is not None and k.high is not None else ""
        click.echo(f"  {role:6} {k.key:34} {_shape(k.shape):10} {k.unit}{rng}  {k.doc}")
    if spec.aliases:
        click.echo(f"  ({len(spec.aliases)} ALMemory aliases, e.g. {next(iter(spec.aliases))})")


# ---------------------------------------------------------------- run

def _finite_seconds(ctx: click.Context, param: click.Parameter, value: float) -> float:
    if not math.isfinite(value):  # FloatRange lets NaN through (every comparison is false)
        raise click.BadParameter(f"{value} is not a number of seconds", ctx, param)
    return value


class _JsonOnUsageError(click.Command):
    """A command whose ``--json`` output is one JSON object even when the command line itself
    is wrong: a usage error found while parsing is printed as ``{"ok": false, ...}`` on stdout,
    then as the usual message on stderr (exit 2)."""

    def make_context(self, info_name: str | None, args: list[str],
                     parent: click.Context | None = None, **extra: Any) -> click.Context:
        wants_json = "--json" in args
        try:
            return super().make_context(info_name, list(args), parent=parent, **extra)
        except click.UsageError as exc:
            if wants_json:
                click.echo(dumps(_failure(EXIT_USAGE, exc.format_message()), indent=2))
            raise


def _failure(code: int, message: str, diagnostics: Sequence[Any] = (),
             files: Sequence[str] = ()) -> dict[str, Any]:
    """What ``molc run --json`` prints when it does not run: why, and the diagnostics."""
    return {"ok": False, "exit_code": code, "error": message, "files": list(files),
            "diagnostics": [d.to_json() for d in diagnostics]}


RUN_EPILOG = """\b
Results: the table has one row per actor molecule and one column per game; a cell is the
mean score over the trials the actor was credited in, ± the standard error of that mean,
and n, the number of those trials with a score; * marks a mean not yet stably approximated
(fewer than 3 scores, or a standard error over 10 % of |mean|, before 20 trials). The score
of a `min` game is its fitness negated (higher is always better): its column says so.
--json prints one object: ok, files, settings (files, body, mode, obstacle, vision, balls,
start_pose, seconds, trials, seed, molc_version), games (goal and negated per game),
fitness (actor -> game -> mean), cells (actor -> game -> mean, sem, n, unset, stable),
trials, faults; on failure {"ok": false, "exit_code", "error", "files", "diagnostics"}.

\b
Trace (--trace FILE, or - for standard output, the table then going to stderr): JSON lines,
schema version 1. Line 1, the header: {"molc_trace": 1, "settings": {...}, "tick_seconds",
"keys": the --trace-keys patterns or null, "pose": joint names or null, "base": [x, y, z,
qx, qy, qz, qw] or null}. Then one line per tick: {"trial", "tick", "time" (trial seconds
at the tick's start), "sensors": {key: value} (the body keys the molecules read, at the
tick's start), "writes": [[key, value, "molecule.atom"], ...] and, with --trace-pose,
"pose": [every joint's angle after the tick's step] and, free-standing, "base": [...]}.
The same seed gives the same trace, byte for byte (see molc.interpreter.trace).
"""


@cli.command(cls=_JsonOnUsageError, epilog=RUN_EPILOG)
@click.argument("files", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--body", "body_name", default="nao", show_default=True, help="nao or arm.")
@click.option("--seconds", default=10.0, show_default=True, type=click.FloatRange(0, 3600),
              callback=_finite_seconds, help="Maximum seconds of simulated time per trial.")
@click.option("--trials", default=1, show_default=True, type=click.IntRange(1, 100000),
              help="How many trials; each starts from the body's reset pose, and the actors "
              "keep what they learned from one to the next (see `molc atoms TYPE`).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="The root of the run's seed tree (an integer >= 0).")
@click.option("--gui", is_flag=True, help="Open the PyBullet GUI (NAO; needs a display).")
@click.option("--trace", "trace_path", type=click.Path(dir_okay=False, allow_dash=True),
              help="Write per-tick JSON lines to this file (- : standard output, the table "
              "then going to stderr): the sensor keys the molecules read, and every key "
              "written with its value and writer atom (schema below).")
@click.option("--trace-keys", "trace_keys", multiple=True, metavar="KEY,...",
              help="Record only these keys in the trace (sensors and writes; shell patterns "
              "such as 'sense/L*' or 'elbow/*'; repeat or separate with commas).")
@click.option("--trace-pose", "trace_pose", is_flag=True,
              help="Also record every joint's angle (and a free-standing base's position and "
              "orientation) each tick, so that a trial can be replayed.")
@click.option("--json", "as_json", is_flag=True, help="Print the results as one JSON object.")
@click.option("--dump", "dump_path", type=click.Path(dir_okay=False), metavar="OUT.mol",
              help="After the run, write the molecules with what they learned as reg lines and "
              "what the run measured (trials, fitness per game) as meta; running OUT.mol "
              "starts from what was learned.")
@click.option("--obstacle/--no-obstacle", default=True, show_default=True,
              help="Put the obstacle in the way of the arm.")
@click.option("--mode", type=click.Choice(["fixed", "free"]), default="fixed", show_default=True,
              help="NAO base: fixed torso or free-standing.")
@click.option("--vision", type=click.Choice(["projection", "render"]), default="projection",
              show_default=True, help="NAO camera: project object centres (fast) or find the "
              "balls in a rendered image (realistic, slower).")
@click.option("--balls", type=click.Choice(["loose", "fixed"]), default="loose", show_default=True,
              help="NAO balls: loose 50 g balls a touch can push away, or fixed in place (a "
              "reaching target that stays put).")
@click.option("--start-pose", "start_pose", default="", metavar="JOINT=ANGLE,...",
              help="NAO joint angles (rad) at every reset, e.g. "
              "'LShoulderPitch=-0.2,LShoulderRoll=0.3'; the other joints start at zero.")
def run(files: Sequence[str], body_name: str, seconds: float, trials: int, seed: int, gui: bool,
        trace_path: str | None, as_json: bool, obstacle: bool, mode: str, vision: str,
        balls: str = "loose", start_pose: str = "", dump_path: str | None = None,
        trace_keys: Sequence[str] = (), trace_pose: bool = False) -> None:
    """Run the molecules of FILES on a simulated body and print fitness per actor per game.

    Several files are checked and run together, as one program (actors in one, games in
    another: keys are one namespace; molecule names must differ across them). Without FILES,
    runs the packaged reacting_to_resistance.mol (paper, Fig. 4). Exits 1 if the files have
    errors (shown as diagnostics).
    """
    try:
        _run(files, body_name, seconds, trials, seed, gui, trace_path, as_json, obstacle, mode,
             vision, balls, start_pose, dump_path, tuple(trace_keys), trace_pose)
    except click.ClickException as exc:  # a usage error found after parsing: JSON too
        if as_json:
            click.echo(dumps(_failure(exc.exit_code, exc.format_message(), files=files),
                             indent=2))
        raise


def _run(files: Sequence[str], body_name: str, seconds: float, trials: int, seed: int,
         gui: bool, trace_path: str | None, as_json: bool, obstacle: bool, mode: str,
         vision: str, balls: str, start_pose: str, dump_path: str | None,
         trace_keys: tuple[str, ...], trace_pose: bool) -> None:
    from molc import __version__
    from molc.api import BodyError, NoInitiator, build, evaluate
    from molc.combine import load_files
    from molc.dsl.diagnostics import MolError, render_all
    from molc.dsl.printer import print_module
    from molc.interpreter.compiler import CompileError
    from molc.interpreter.trace import TraceWriter

    def fail(code: int, message: str, diagnostics: Sequence[Any] = ()) -> None:
        if as_json:
            click.echo(dumps(_failure(code, message, diagnostics, names), indent=2))
        sys.exit(code)

    spec = _body_spec(body_name)
    registry = _registry()
    opts: dict[str, Any] = {"obstacle": obstacle}
    nao = body_name == "nao"
    if nao:
        problem = _no_display() if gui else None
        if problem:
            raise FileUsageError(f"--gui needs a display ({problem}); run without --gui")
        opts.update(mode=mode, gui=gui, vision=vision, balls=balls)
        if start_pose.strip():
            opts["start_pose"] = _start_pose(start_pose, spec)
    if trace_path == "-" and as_json:
        raise click.UsageError("--trace - and --json would both write to standard output; "
                               "write the trace to a file")
    if dump_path is not None:
        _check_writable(dump_path, "--dump")
    if not files:
        from importlib import resources
        names = ["reacting_to_resistance.mol"]
        sources = [(names[0], resources.files("molc.molecules").joinpath(names[0]).read_bytes())]
    else:
        names = list(files)
        sources = []
        for path in files:
            try:
                sources.append((path, _read(path)))
            except MolError as exc:  # too large
                _echo_err(render_all(exc.diagnostics, exc.source))
                fail(EXIT_PROBLEMS, f"{path}: too large; not run", exc.diagnostics)
    combined = load_files(sources, registry, spec)
    if not combined.ok:
        for path, diags, text in combined.by_file():
            errors = [d for d in diags if d.is_error]
            if errors:
                _echo_err(render_all(errors, text))
        n = len(combined.errors)
        _echo_err(f"{', '.join(names)}: {n} error(s); not run")
        fail(EXIT_PROBLEMS, f"{n} error(s) in the molecules; not run", combined.errors)
    module = combined.module
    label = ", ".join(names)
    try:
        program = build(module, spec, registry, seed=seed)
    except CompileError as exc:
        _echo_err(f"{label}: {exc}")
        fail(EXIT_PROBLEMS, f"{label}: {exc}")
    keys = _trace_patterns(trace_keys, program, spec) if trace_keys else None
    settings = {"files": names, "body": body_name, "mode": mode if nao else None,
                "obstacle": obstacle, "vision": vision if nao else None,
                "balls": balls if nao else None,
                "start_pose": opts.get("start_pose", {}) if nao else None,
                "seconds": seconds, "trials": trials, "seed": seed, "molc_version": __version__}
    if trace_path == "-":
        stream: TextIO | None = sys.stdout
    else:
        stream = _open_for_writing(trace_path, "--trace") if trace_path else None
    trace = TraceWriter(stream, keys, trace_pose, settings) if stream is not None else None
    ticks_total = trials * int(round(seconds / spec.tick_seconds))
    from rich.console import Console
    from rich.progress import Progress
    console = Console(stderr=True)
    show = console.is_terminal and not as_json
    try:
        with Progress(console=console, disable=not show, transient=True) as progress:
            task = progress.add_task("running", total=ticks_total)
            result = evaluate(program, opts, seed=seed, trials=trials, seconds=seconds,
                              trace=trace, progress=lambda k: progress.advance(task, k))
    except NoInitiator:
        message = (f"{label}: no actor molecule can start a trial: an initiator is an actor "
                   "atom whose inputs are all sensor or motor keys (or none)")
        _echo_err(message + "\n      = help: run the games together with a file of actors "
                  "(`molc run actors.mol games.mol`), or give an actor an atom that reads only "
                  "body keys, e.g. `in x <- sense/time` (`molc body` lists them)")
        fail(EXIT_PROBLEMS, message)
    except BodyError as exc:  # e.g. a start pose naming no NAO joint
        _echo_err(f"molc run: {exc}")
        fail(EXIT_USAGE, str(exc))
    finally:
        if stream is not None and stream is not sys.stdout:
            stream.close()
        elif stream is not None:
            stream.flush()
    faults = [dataclasses.replace(f, line=combined.locate(f.line)[1]) for f in result.faults]
    fault_files = [combined.locate(f.line)[0] for f in result.faults]
    games = {g.name: {"goal": g.goal, "negated": g.goal == "min"} for g in program.games}
    actors = [m.name for m in module.molecules if m.kind == "actor"]
    cells = {mol: {g: _cell(v) for g, v in gs.items()} for mol, gs in result.scores.items()}
    if as_json:
        out = result.to_json()
        out["faults"] = [{**f.to_json(), "file": file} for f, file in zip(faults, fault_files)]
        click.echo(dumps({"ok": True, "file": names[0] if len(names) == 1 else None,
                          "files": names, "settings": settings, "games": games,
                          "cells": cells, **out}, indent=2))
    else:
        for f, file in zip(faults, fault_files):
            _echo_err(f"{file}:{f}")
        _print_table(cells, games, actors, trials, seconds, body_name, to_stderr=stream is sys.stdout)
    if dump_path is not None:
        _dump(dump_path, print_module(result.dump(module)))
    sys.exit(EXIT_OK)


@cli.command()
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
    from molc.dsl.diagnostics import MolError, render_all
    from molc.evolve import loop
    from molc.evolve.assess import BackendError
    from molc.evolve.store import StoreError
    ctx = click.get_current_context()
    workers = workers or os.cpu_count() or 1
    if address is not None and backend != "ray":
        raise click.UsageError("--address is for --backend ray")
    try:
        if backend == "ray":  # before anything is made
            from molc.evolve.ray_pool import check_address, require_ray
            require_ray()
            if address is not None:
                check_address(address)
        if resume_dir is not None:
            given = [p.name for p in ctx.command.params
                     if p.name not in ("resume_dir", "generations", "workers", "as_json",
                                       "backend", "address", "unit_timeout")
                     and ctx.get_parameter_source(p.name) is not None
                     and ctx.get_parameter_source(p.name).name == "COMMANDLINE"]
            if given or files:
                what = ", ".join(["FILES"] * bool(files) + [f"--{g.replace('_', '-')}"
                                                             for g in given])
                raise click.UsageError(f"--resume continues a run with its own options; "
                                       f"{what} cannot be given with it")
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
                from importlib import resources
                sources = [(f, resources.files("molc.molecules").joinpath(f).read_bytes())
                           for f in loop.DEFAULT_SOURCES]
            ltm = []
            if ltm_file is not None:
                from molc.evolve.ltm import load_ltm
                _read(ltm_file)  # a missing or unreadable file is a usage error
                ltm = load_ltm(ltm_file, _registry(), spec)
            options = _run_options(ctx.params, tuple(f for f, _ in sources), ltm_file)
            directory = Path(out_dir)
            loop.start(directory, options, sources, ltm).close()
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
        console = Console(stderr=True)
        show = console.is_terminal and not as_json
        summaries = []
        with Progress(TextColumn("{task.description}"), BarColumn(),
                      TextColumn("{task.completed}/{task.total} generations"),
                      TextColumn("{task.fields[trials]} trials"), TimeRemainingColumn(),
                      console=console, disable=not show, transient=True) as bar:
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
    except (StoreError, BackendError) as exc:
        raise click.UsageError(str(exc)) from None
    except loop.UsageError as exc:
        raise click.UsageError(str(exc)) from None
    except MolError as exc:
        _echo_err(render_all(exc.diagnostics, exc.source))
        sys.exit(EXIT_PROBLEMS)
    if as_json:
        click.echo(dumps({"directory": str(directory), "generations":
                          [dataclasses.asdict(s) for s in summaries]}, indent=2))
    else:
        _echo_err(f"run in {directory}: `molc report {directory}` for the table and plots")
    sys.exit(EXIT_OK)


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


# ---------------------------------------------------------------- sweep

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


def _from_command_line(ctx: click.Context, names: Sequence[str]) -> list[str]:
    """Which of the parameters ``names`` were given on the command line, as flags."""
    out = []
    for p in ctx.command.params:
        source = ctx.get_parameter_source(p.name) if p.name in names else None
        if source is not None and source.name == "COMMANDLINE":
            out.append(p.opts[0] if p.opts else p.name)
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


@cli.command("sweep", epilog=SWEEP_EPILOG)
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
        extra = _from_command_line(ctx, [p for p in ctx.params
                                         if p not in ("summary_dir", "as_json", "files")])
        if extra or files:
            raise click.UsageError("--summary only reads a sweep; "
                                   f"{', '.join(['FILES'] * bool(files) + extra)} cannot be "
                                   "given with it")
        try:
            runs = sw.summaries(Path(summary_dir))
        except (sw.SweepError, StoreError) as exc:
            raise click.UsageError(str(exc)) from None
        _sweep_out(Path(summary_dir), runs, as_json)
    workers = workers or os.cpu_count() or 1
    if address is not None and backend != "ray":
        raise click.UsageError("--address is for --backend ray")
    if resume_dir is not None:
        extra = _from_command_line(ctx, [*run_names, "out_dir", "seeds", "axes"])
        if extra or files:
            raise click.UsageError("--resume continues a sweep with its own specs; "
                                   f"{', '.join(['FILES'] * bool(files) + extra)} cannot be "
                                   "given with it")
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
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
    from molc.evolve import sweep as sw
    console = Console(stderr=True)
    counts: dict[str, int] = {}
    with Progress(TextColumn("{task.description}"), BarColumn(),
                  TextColumn("{task.completed}/{task.total} generations"),
                  TextColumn("{task.fields[runs]} run(s) done"), TimeRemainingColumn(),
                  console=console, disable=not console.is_terminal or as_json,
                  transient=True) as bar:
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


def _cell(scores: Sequence[float]) -> dict[str, Any]:
    """One actor's scores on one game: the mean of the set ones, its standard error, n, how
    many were unset, and whether the mean is stably approximated (the runtime's rule)."""
    from molc.interpreter.runtime import stably_approximated
    xs = [s for s in scores if math.isfinite(s)]
    n = len(xs)
    mean = math.fsum(xs) / n if n else None
    sem = None
    if n >= 2 and mean is not None:
        var = math.fsum((x - mean) ** 2 for x in xs) / (n - 1)
        sem = math.sqrt(var / n)
    return {"mean": mean, "sem": sem, "n": n, "unset": len(scores) - n,
            "stable": stably_approximated(list(scores))}


def _print_table(cells: dict[str, dict[str, dict[str, Any]]], games: dict[str, dict[str, Any]],
                 actors: Sequence[str], trials: int, seconds: float, body: str,
                 to_stderr: bool = False) -> None:
    from rich.console import Console
    from rich.table import Table
    t = Table(title=f"mean fitness over {trials} trial(s) of {seconds:g} s on {body}",
              caption="± standard error of the mean; n: trials scored; * not yet stably "
              "approximated" + ("; min games: the fitness negated (higher is better)"
                                if any(g["negated"] for g in games.values()) else ""))
    t.add_column("actor")
    for g, info in games.items():
        t.add_column(f"{g} (min, negated)" if info["negated"] else g, justify="right")
    for mol in actors:
        row = cells.get(mol, {})
        t.add_row(mol, *[_cell_text(row[g]) if g in row else "-" for g in games])
    Console(stderr=to_stderr).print(t)


def _cell_text(cell: dict[str, Any]) -> str:
    if cell["mean"] is None:
        return "unset (n=0)"
    sem = f" ± {cell['sem']:.3g}" if cell["sem"] is not None else ""
    return f"{cell['mean']:.6g}{sem} n={cell['n']}" + ("" if cell["stable"] else " *")


def _trace_patterns(given: Sequence[str], program: Any, spec: Any) -> list[str]:
    """``--trace-keys`` as patterns (comma-separated, ALMemory aliases resolved): each must
    match a key of the program (a usage error, with a suggestion, otherwise)."""
    import difflib
    import fnmatch
    known = sorted(set(program.slot_keys))
    patterns = []
    for item in (x.strip() for g in given for x in g.split(",")):
        if not item:
            continue
        key = spec.resolve(item) if not any(c in item for c in "*?[") else item
        if not any(fnmatch.fnmatchcase(k, key) for k in known):
            close = difflib.get_close_matches(key, known, n=1)
            raise click.BadParameter(
                f"{item!r} matches no key the molecules read or write"
                + (f"; did you mean {close[0]!r}?" if close else ""), param_hint="--trace-keys")
        patterns.append(key)
    return patterns


def _dump(path: str, text: str) -> None:
    """Write ``--dump``'s text, unless molc could not read it back (E0009: exit 1)."""
    from molc.dsl.parser import MAX_BYTES
    size = len(text.encode("utf-8"))
    if size > MAX_BYTES:
        _echo_err(f"molc run: --dump {path} not written: it would be {size:,} bytes, over the "
                  f"{MAX_BYTES:,}-byte limit of a molecule file (large learned registers)")
        sys.exit(EXIT_PROBLEMS)
    _write_new(path, text, "--dump")
    _echo_err(f"wrote {path}")


def _no_display() -> str | None:
    """Why PyBullet's GUI cannot open here, or None. On X11 (PyBullet's GUI on Linux, also
    under Wayland) the display is opened and closed once to see: PyBullet itself ends the
    process when it cannot connect."""
    if os.name == "nt" or sys.platform == "darwin":
        return None
    display = os.environ.get("DISPLAY")
    if not display:
        return "DISPLAY is not set"
    import ctypes
    import ctypes.util
    lib = ctypes.util.find_library("X11")
    if lib is None:
        return "no X11 library (libX11) was found"
    try:
        x11 = ctypes.CDLL(lib)
        x11.XOpenDisplay.restype = ctypes.c_void_p
        x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
        x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
        handle = x11.XOpenDisplay(display.encode())
    except (OSError, AttributeError) as exc:
        return f"cannot load libX11: {exc}"
    if not handle:
        return f"cannot connect to the X display {display!r}"
    x11.XCloseDisplay(handle)
    return None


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


def _start_pose(text: str, spec: Any = None) -> dict[str, float]:
    """``--start-pose`` 'Joint=angle,...' as a mapping; a malformed entry, a non-finite angle or
    one outside the joint's limits (when ``spec`` knows them) is a usage error."""
    pose: dict[str, float] = {}
    for item in (x.strip() for x in text.replace(";", ",").split(",")):
        if not item:
            continue
        name, eq, value = item.partition("=")
        name = name.strip()
        try:
            if not eq or not name:
                raise ValueError
            angle = float(value)
        except ValueError:
            raise click.BadParameter(f"{item!r} is not JOINT=ANGLE",
                                     param_hint="--start-pose") from None
        if not math.isfinite(angle):
            raise click.BadParameter(f"{item!r}: the angle is not a finite number",
                                     param_hint="--start-pose")
        limits = _joint_limits(spec, name)
        if limits is not None and not limits[0] <= angle <= limits[1]:
            raise click.BadParameter(f"{item!r}: {name} moves within [{limits[0]:g}, "
                                     f"{limits[1]:g}] rad", param_hint="--start-pose")
        pose[name] = angle
    return pose


def _joint_limits(spec: Any, joint: str) -> tuple[float, float] | None:
    if spec is None or joint not in spec.joints:
        return None  # an unknown joint is the body's to refuse, with its list of joints
    ks = spec.motors.get(spec.motor_key(joint))
    if ks is None or ks.low is None or ks.high is None:
        return None
    return float(ks.low), float(ks.high)


# ---------------------------------------------------------------- plot, graph, video

def _pictures():
    """:mod:`molc.pictures`, imported when a picture command runs (it loads NumPy)."""
    from molc import pictures
    return pictures


def _picture_usage(exc: Exception) -> FileUsageError:
    return FileUsageError(str(exc))


def _load_program(files: Sequence[str], spec: Any, registry: Any, seed: int = 0) -> tuple[Any, str]:
    """The built program of ``files`` (the packaged reacting_to_resistance.mol without any),
    and the name to show; the molecules' errors are shown and exit 1."""
    from molc.api import build, load
    from molc.dsl.diagnostics import MolError, render_all
    from molc.interpreter.compiler import CompileError
    if not files:
        from importlib import resources
        path = "reacting_to_resistance.mol"
        data = resources.files("molc.molecules").joinpath(path).read_bytes()
    else:
        path = files[0]
        try:
            data = _read(path)
        except MolError as exc:  # too large
            _echo_err(render_all(exc.diagnostics, exc.source))
            sys.exit(EXIT_PROBLEMS)
    loaded = load(data, path, registry=registry, body=spec)
    if not loaded.ok:
        _echo_err(render_all(loaded.errors, loaded.text))
        _echo_err(f"{path}: {len(loaded.errors)} error(s)")
        sys.exit(EXIT_PROBLEMS)
    try:
        return build(loaded.module, spec, registry, seed=seed), path
    except CompileError as exc:
        _echo_err(f"{path}: {exc}")
        sys.exit(EXIT_PROBLEMS)


@cli.command()
@click.argument("trace_file", metavar="TRACE", type=click.Path(dir_okay=False, allow_dash=True))
@click.option("--keys", "-k", "keys", multiple=True, metavar="KEY[,KEY...]",
              help="Keys to plot, one panel each (repeat or separate by commas; shell patterns "
              "such as 'motor/*' work). Default: the games' fitness keys, the motor keys, then "
              "the others, 8 panels in all.")
@click.option("--mol", "mol_file", type=click.Path(dir_okay=False), metavar="FILE.mol",
              help="The molecules that were run: their games' fitness keys give the scores per "
              "trial when the trace itself has none.")
@click.option("--body", default="nao", show_default=True, help="Body of --mol's molecules.")
@click.option("--out", "out_path", type=click.Path(dir_okay=False), metavar="FILE.png",
              help="Where to write the PNG (default: TRACE with .png).")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
def plot(trace_file: str, keys: Sequence[str], mol_file: str | None, body: str,
         out_path: str | None, as_json: bool) -> None:
    """Plot a trace of `molc run --trace FILE`: chosen keys over time, one panel per key, the
    trials end to end and marked, and a last panel with the game scores per trial.

    \b
    Example:
      molc run my.mol --trials 3 --trace t.jsonl
      molc plot t.jsonl --mol my.mol --keys 'motor/*' --out t.png
    """
    pic = _pictures()
    games: list[Any] = []
    if mol_file is not None:
        program, _ = _load_program([mol_file], _body_spec(body), _registry())
        games = pic.game_keys(program)
    if out_path is None:
        out_path = "trace.png" if trace_file == "-" else str(Path(trace_file).with_suffix(".png"))
    _check_writable(out_path, "--out")
    try:
        if trace_file == "-":
            trace = pic.read_trace(sys.stdin, "<stdin>")
        else:
            try:
                with open(trace_file, encoding="utf-8", errors="replace") as fh:
                    trace = pic.read_trace(fh, trace_file)
            except OSError as exc:
                raise FileUsageError(f"cannot read {trace_file}: {_os_reason(exc)}") from None
        wanted = [k.strip() for item in keys for k in item.split(",") if k.strip()]
        chosen, omitted = pic.choose_keys(trace, wanted, games)
        scores = pic.trial_scores(trace, games)
        info = pic.plot_trace(trace, Path(out_path), chosen, scores,
                              title=os.path.basename(trace_file), games=games)
    except pic.PictureError as exc:
        raise _picture_usage(exc) from None
    info.update(omitted=omitted, skipped=trace.skipped)
    if as_json:
        click.echo(dumps(info, indent=2))
    else:
        more = f"; {len(omitted)} more key(s) with --keys" if omitted else ""
        if not scores:
            more += "; no game scores (the trace has none: give --mol FILE.mol)"
        if trace.skipped:
            more += f"; {trace.skipped} line(s) that are not JSON left out"
        _echo_err(f"wrote {out_path}: {len(chosen)} key(s) over {info['trials']} trial(s){more}")


@cli.command()
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["dot", "png", "svg"]), default="dot",
              show_default=True, help="DOT text, or a PNG/SVG picture: drawn by Graphviz's `dot` "
              "where it is on PATH, else by matplotlib in layers (stderr says which).")
@click.option("--out", "out_path", type=click.Path(dir_okay=False),
              help="Write here instead of standard output.")
@click.option("--body", default="nao", show_default=True, help="Body of the molecules.")
def graph(file: str, fmt: str, out_path: str | None, body: str) -> None:
    """A molecule file as a graph: atoms as nodes (shape and colour by type, games in red),
    molecules as boxes, keys as edges from writer to reader, competing sources with their
    strengths, body keys as grey nodes.

    PNG and SVG are drawn by Graphviz's `dot` where it is on PATH; without it, by matplotlib,
    in layers from the body's sensors (left) to its motors (right), games below the actors.
    One line on standard error says which renderer drew the picture.

    \b
    Example:
      molc graph molecules/reacting_to_resistance.mol > fig4.dot
      molc graph molecules/reacting_to_resistance.mol --format png --out fig4.png
    """
    pic = _pictures()
    if fmt != "dot" and out_path is None and sys.stdout.isatty():
        raise click.UsageError(f"--format {fmt} writes an image: give --out FILE.{fmt}")
    if out_path is not None:
        _check_writable(out_path, "--out")
    program, path = _load_program([file], _body_spec(body), _registry())
    model = pic.graph_model(program, title=os.path.basename(path))
    dot = pic.model_dot(model)
    if fmt == "dot":
        if out_path is None:
            click.echo(dot, nl=False)
        else:
            _write_new(out_path, dot, "--out")
        return
    try:
        data, renderer = pic.render_graph(model, fmt, dot)
    except pic.PictureError as exc:
        raise _picture_usage(exc) from None
    click.echo(f"drawn by {renderer}", err=True)
    if out_path is None:
        sys.stdout.buffer.write(data)
        sys.stdout.flush()
        return
    try:
        Path(out_path).write_bytes(data)
    except OSError as exc:
        raise FileUsageError(f"cannot write --out {out_path}: {_os_reason(exc)}") from None


def _size(text: str) -> tuple[int, int]:
    w, x, h = text.lower().partition("x")
    try:
        size = (int(w), int(h))
    except ValueError:
        raise click.BadParameter(f"{text!r} is not WIDTHxHEIGHT", param_hint="--size") from None
    if not all(16 <= v <= 4096 for v in size):
        raise click.BadParameter(f"{text!r}: each side from 16 to 4096 pixels",
                                 param_hint="--size")
    return size


@cli.command()
@click.argument("file", required=False, type=click.Path(dir_okay=False))
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False),
              metavar="TRIAL.mp4|.gif", help="The video to write (MP4 or animated GIF).")
@click.option("--fps", default=25.0, show_default=True, type=click.FloatRange(1, 120),
              help="Frames per second of simulated time (the video plays in real time).")
@click.option("--size", "size", default="480x360", show_default=True, metavar="WxH",
              help="Frame size in pixels.")
@click.option("--camera", default="120,-62,0.85", show_default=True, metavar="YAW,PITCH,DIST",
              help="NAO camera around the robot and the table: yaw and pitch (degrees), "
              "distance (m).")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
def video(file: str | None, out_path: str, fps: float, size: str, camera: str, as_json: bool,
          **run_options: Any) -> None:
    """Render a headless trial as a video: the NAO through PyBullet's TinyRenderer from a fixed
    camera on the robot and the table; the planar arm (``--body arm``) drawn from above.
    Without FILE, the packaged reacting_to_resistance.mol that `molc run` runs. The run
    options are those of `molc run`.

    \b
    Example:
      molc video --seconds 5 --out fig4.mp4
      molc video my.mol --body arm --seconds 3 --out arm.gif --fps 15
    """
    from molc.api import BodyError, NoInitiator
    pic = _pictures()
    width, height = _size(size)
    try:
        cam = pic.parse_camera(camera)
    except pic.PictureError as exc:
        raise click.BadParameter(str(exc), param_hint="--camera") from None
    if Path(out_path).suffix.lower() not in (".mp4", ".gif"):
        raise click.BadParameter(f"{out_path}: the video must be .mp4 or .gif",
                                 param_hint="--out")
    _check_writable(out_path, "--out")
    body_name = run_options.get("body_name", "nao")
    spec = _body_spec(body_name)
    opts: dict[str, Any] = {"obstacle": run_options.get("obstacle", True)}
    if body_name == "nao":
        opts.update({k: run_options[k] for k in ("mode", "vision", "balls") if k in run_options})
        if str(run_options.get("start_pose") or "").strip():
            opts["start_pose"] = _start_pose(run_options["start_pose"], spec)
    seed, trials = run_options.get("seed", 0), run_options.get("trials", 1)
    seconds = run_options.get("seconds", 10.0)
    program, path = _load_program([file] if file else [], spec, _registry(), seed=seed)
    from rich.console import Console
    from rich.progress import Progress
    console = Console(stderr=True)
    total = trials * int(round(seconds / spec.tick_seconds))
    try:
        with Progress(console=console, disable=not console.is_terminal or as_json,
                      transient=True) as progress:
            task = progress.add_task("rendering", total=total)
            info = pic.record_video(program, opts, Path(out_path), seed=seed, trials=trials,
                                    seconds=seconds, fps=fps, size=(width, height),
                                    camera=cam, progress=lambda k: progress.advance(task, k))
    except NoInitiator as exc:
        _echo_err(f"{path}: {exc}")
        sys.exit(EXIT_PROBLEMS)
    except BodyError as exc:
        _echo_err(f"molc video: {exc}")
        sys.exit(EXIT_USAGE)
    except pic.PictureError as exc:
        raise _picture_usage(exc) from None
    result = info.pop("evaluation")
    info.update(file=path, fitness=result.fitness)
    if as_json:
        click.echo(dumps(info, indent=2))
    else:
        _echo_err(f"wrote {out_path}: {info['frames']} frame(s) at {fps:g} fps of "
                  f"{trials} trial(s) on {body_name}")


#: the options of `molc run` that `molc video` takes as they are (help, defaults, checks)
_VIDEO_RUN_OPTIONS = ("body_name", "seconds", "trials", "seed", "obstacle", "mode", "vision",
                      "balls", "start_pose")
video.params.extend(p for p in run.params if p.name in _VIDEO_RUN_OPTIONS)


# ---------------------------------------------------------------- report, lineage

def _open_store(directory: str) -> Any:
    """The run store of ``directory``, read-only (no lock: a run in progress can be read); a
    directory that holds none (or a broken one) is a one-line usage error."""
    from molc.evolve.store import RunStore, StoreError
    try:
        return RunStore.open(Path(directory), readonly=True)
    except StoreError as exc:
        raise FileUsageError(str(exc)) from None


@cli.command()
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


@cli.command()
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


# ---------------------------------------------------------------- entry point

def main(argv: Sequence[str] | None = None) -> None:
    """Console entry: run the CLI; turn an internal bug into exit 3 with a report."""
    from molc.dsl.diagnostics import MolError, render_all
    try:
        cli.main(args=list(argv) if argv is not None else None, prog_name="molc",
                 standalone_mode=True)
    except SystemExit:
        raise
    except KeyboardInterrupt:
        _echo_err("molc: interrupted")
        sys.exit(130)
    except MolError as exc:  # a problem in the user's text that a command did not catch
        _echo_err(render_all(exc.diagnostics, exc.source))
        sys.exit(EXIT_PROBLEMS)
    except MemoryError:  # outside any atom (those are faulted): the molecules' demand, not a bug
        _echo_err("molc: out of memory: the molecules need more than this machine gives "
                  "(`molc check` estimates their cost; use smaller windows or fewer atoms)")
        sys.exit(EXIT_PROBLEMS)
    except Exception:  # a bug in molc, not in the user's input
        _echo_err("molc: internal error (this is a bug in molc; please report it with the "
                  "command and input)\n" + traceback.format_exc())
        sys.exit(EXIT_INTERNAL)
