"""``molc plot``, ``molc graph``, ``molc video``: a trace, a molecule file or a trial as a
picture."""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, Sequence

import click

from molc.cli.common import EXIT_PROBLEMS, EXIT_USAGE, PACKAGED_RUN, FileUsageError, \
    _body_spec, _check_writable, _echo_err, _os_reason, _packaged, _problems, _read, \
    _registry, _ticks_bar, _write_new
from molc.cli.run import _body_options, run
from molc.jsonout import dumps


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
        path = PACKAGED_RUN
        data = _packaged(path)
    else:
        path = files[0]
        try:
            data = _read(path)
        except MolError as exc:  # too large
            _problems(exc)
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


@click.command()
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


@click.command()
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


@click.command()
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
    body_name = run_options["body_name"]
    spec = _body_spec(body_name)
    opts = _body_options(body_name, spec, *(run_options[k] for k in _VIDEO_BODY_OPTIONS))
    seed, trials, seconds = run_options["seed"], run_options["trials"], run_options["seconds"]
    program, path = _load_program([file] if file else [], spec, _registry(), seed=seed)
    try:
        with _ticks_bar(as_json, "rendering", spec, trials, seconds) as advance:
            info = pic.record_video(program, opts, Path(out_path), seed=seed, trials=trials,
                                    seconds=seconds, fps=fps, size=(width, height),
                                    camera=cam, progress=advance)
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
_VIDEO_BODY_OPTIONS = ("obstacle", "mode", "vision", "balls", "start_pose")
_VIDEO_RUN_OPTIONS = ("body_name", "seconds", "trials", "seed", *_VIDEO_BODY_OPTIONS)
video.params.extend(p for p in run.params if p.name in _VIDEO_RUN_OPTIONS)
