"""``molc run``: molecules on a simulated body, their fitness per actor and game as a
table or JSON, with an optional per-tick trace and a dump of what they learned."""
from __future__ import annotations

import dataclasses
import math
import os
import sys
from typing import Any, Sequence, TextIO

import click

from molc.cli.common import EXIT_OK, EXIT_PROBLEMS, EXIT_USAGE, PACKAGED_RUN, FileUsageError, \
    _body_spec, _check_writable, _echo_err, _finite_seconds, _open_for_writing, _packaged, \
    _read, _registry, _ticks_bar, _write_new
from molc.jsonout import dumps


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


@click.command(cls=_JsonOnUsageError, epilog=RUN_EPILOG)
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
    nao = body_name == "nao"
    problem = _no_display() if nao and gui else None
    if problem:
        raise FileUsageError(f"--gui needs a display ({problem}); run without --gui")
    opts = _body_options(body_name, spec, obstacle, mode, vision, balls, start_pose)
    if nao:
        opts["gui"] = gui
    if trace_path == "-" and as_json:
        raise click.UsageError("--trace - and --json would both write to standard output; "
                               "write the trace to a file")
    if dump_path is not None:
        _check_writable(dump_path, "--dump")
    if not files:
        names = [PACKAGED_RUN]
        sources = [(PACKAGED_RUN, _packaged(PACKAGED_RUN))]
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
    try:
        with _ticks_bar(as_json, "running", spec, trials, seconds) as advance:
            result = evaluate(program, opts, seed=seed, trials=trials, seconds=seconds,
                              trace=trace, progress=advance)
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


def _body_options(body_name: str, spec: Any, obstacle: bool, mode: str, vision: str, balls: str,
                  start_pose: str) -> dict[str, Any]:
    """The simulation options of `molc run` and `molc video` (the NAO's only for the NAO)."""
    opts: dict[str, Any] = {"obstacle": obstacle}
    if body_name == "nao":
        opts.update(mode=mode, vision=vision, balls=balls)
        if start_pose.strip():
            opts["start_pose"] = _start_pose(start_pose, spec)
    return opts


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
