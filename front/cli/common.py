"""What the ``molc`` commands share: exit codes, one-line usage errors for files molc cannot
read or write, the body and atom registry a command names, and checks of shared options."""
from __future__ import annotations

import math
import os
from typing import Any, TextIO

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


def _shape(s) -> str:
    return "any" if s is None else ("scalar" if s == () else f"vector{list(s)}")
