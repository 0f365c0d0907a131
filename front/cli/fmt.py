"""``molc fmt``: molecule files in the canonical layout, printed or rewritten in place."""
from __future__ import annotations

import os
import stat
import sys
import tempfile
from typing import Sequence

import click

from molc.cli.common import EXIT_OK, EXIT_PROBLEMS, FileUsageError, _echo_err, _os_reason, _read


@click.command()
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
