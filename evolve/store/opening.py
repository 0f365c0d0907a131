"""Making a run store and opening one, and refusing what is not ours to write (issue 10, item 8).

A new store is built under a temporary name and linked to its name, so it appears whole or not
at all. An existing one is opened only after every check passed: a file that is not SQLite or
fails ``integrity_check``, a newer schema or not a molc store, another run's options or seed,
and a second writer are refused with one line (:class:`~.schema.StoreError`), and nothing in
the directory is changed. A writer holds an exclusive ``flock`` on the file while open, so two
processes never write one run; readers (``readonly``: ``molc report`` during a run) need no
lock.
"""
from __future__ import annotations

import fcntl
import json
import os
import re
import sqlite3
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Sequence

from .schema import (FILENAME, MAGIC, SCHEMA, SCHEMA_VERSION, StoreError, canonical_json,
                     statements)
from .writing import Born, insert_born

#: how long (s) a writer waits for the run's lock before refusing: a reader holds it only while
#: it opens the store (milliseconds: ``molc sweep --summary``, ``molc report`` on a live run), a
#: writer for its whole session, so a short wait tells the two apart
WRITER_WAIT = 2.0


def now() -> str:
    """The wall clock in UTC, to the second, as the store writes it."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def molc_version() -> str:
    """The installed molc's version ("unknown" from a source tree that is not installed)."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("molc")
    except PackageNotFoundError:
        return "unknown"


def option_differences(stored: Any, given: Any, path: str = "") -> list[str]:
    """Where two option trees differ, as dotted paths with both values."""
    if isinstance(stored, dict) and isinstance(given, dict):
        out: list[str] = []
        for key in sorted(set(stored) | set(given)):
            sub = f"{path}.{key}" if path else str(key)
            if key not in stored:
                out.append(f"option `{sub}` is {canonical_json(given[key])} here but absent "
                           "in the store")
            elif key not in given:
                out.append(f"option `{sub}` is {canonical_json(stored[key])} in the store but "
                           "absent here")
            else:
                out.extend(option_differences(stored[key], given[key], sub))
        return out
    if stored != given or type(stored) is not type(given):
        return [f"option `{path or '(all)'}` is {canonical_json(stored)} in the store, "
                f"{canonical_json(given)} here"]
    return []


def _lock(path: Path, readonly: bool) -> tuple[int, bool]:
    """An fd holding an exclusive flock on ``path`` (independent of SQLite's own locks) and
    True; a reader may go on without it (False) while a writer holds it; a writer waits up to
    :data:`WRITER_WAIT` for it, then StoreError."""
    fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    give_up = time.monotonic() + WRITER_WAIT
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return fd, True
        except OSError:
            if readonly:
                return fd, False
            if time.monotonic() >= give_up:
                os.close(fd)
                raise StoreError(f"{path.parent}: the run store is in use by another molc "
                                 "process") from None
            time.sleep(0.02)


def _connect(path: Path) -> sqlite3.Connection:
    conn = sqlite3.connect(path, isolation_level=None)  # transactions are explicit (record)
    conn.execute("PRAGMA foreign_keys = ON")
    conn.execute("PRAGMA synchronous = FULL")
    return conn


_HEAD = re.compile(r"^(?:actor|game)[ \t]+[A-Za-z_][A-Za-z0-9_]*((?:[ \t]+[A-Za-z_][A-Za-z0-9_]*)*)"
                   r"[ \t]*\{", re.MULTILINE)


def _tags(text: str) -> list[str]:
    """The tags on the head line of a molecule's canonical text (``actor x reflex {``)."""
    m = _HEAD.search(text)
    return m.group(1).split() if m else []


def _quiet_close(conn: sqlite3.Connection | None, fd: int, made: Sequence[Path]) -> None:
    """Close after a refusal and remove the -wal and -shm files SQLite made while we looked
    (we only read: they hold nothing), so a refused directory is left as it was."""
    if conn is not None:
        try:
            conn.close()
        except sqlite3.Error:
            pass
    for p in made:
        p.unlink(missing_ok=True)
    os.close(fd)


def create_file(directory: Path, options: dict, seed: int, initial: Sequence[Born],
                text: str | None) -> None:
    """``directory``'s new store file, as ``RunStore.create`` documents it (the store is then
    opened as any other)."""
    directory = Path(directory)
    if directory.exists():
        if not directory.is_dir():
            raise StoreError(f"{directory}: not a directory")
        if any(directory.iterdir()):
            what = "a run store" if (directory / FILENAME).exists() else "files"
            raise StoreError(f"{directory}: already holds {what}; give an empty or new "
                             "directory (or --resume it)")
    try:
        options_text = canonical_json(options)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"options must be plain JSON data: {exc}") from exc
    ids = [b.id for b in initial]
    if len(set(ids)) != len(ids):
        raise ValueError("initial molecules with the same id")
    ltm = [b.id for b in initial if "frozen" in _tags(b.text)]
    if text is None:
        text = "\n".join(["language 1", ""] + [b.text for b in initial])
    directory.mkdir(parents=True, exist_ok=True)
    tmp = directory / f".{FILENAME}.tmp-{os.getpid()}"
    conn = _connect(tmp)
    try:
        conn.execute("PRAGMA journal_mode = WAL")
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        with conn:
            conn.execute("BEGIN IMMEDIATE")
            for statement in statements(SCHEMA):
                conn.execute(statement)
            created = now()
            conn.execute("INSERT INTO meta VALUES (1, ?, ?, ?, ?, ?)",
                         (SCHEMA_VERSION, molc_version(), options_text, str(int(seed)),
                          created))
            conn.execute("INSERT INTO populations VALUES (0, ?)", (text,))
            insert_born(conn, initial)
            conn.executemany("UPDATE molecules SET ltm_at = -1 WHERE id = ?",
                             [(i,) for i in ltm])
            conn.executemany("INSERT INTO transfers VALUES (-1, ?, ?)",
                             list(enumerate(ltm)))
    except BaseException:
        conn.close()
        for p in directory.glob(tmp.name + "*"):
            p.unlink()
        raise
    conn.close()  # checkpoints the WAL into the file and removes -wal and -shm
    try:  # a link, not a rename: never replaces a store another process just made
        os.link(tmp, directory / FILENAME)
    except FileExistsError:
        raise StoreError(f"{directory}: another run store appeared here meanwhile") from None
    finally:
        tmp.unlink()


def open_checked(directory: Path, expect_options: dict | None, expect_seed: int | None,
                 readonly: bool) -> tuple[sqlite3.Connection, int | None]:
    """The connection to ``directory``'s store once every check of ``RunStore.open`` passed,
    and the fd holding the writer's lock (None for a reader). A writer's session is recorded
    before it returns."""
    directory = Path(directory)
    path = directory / FILENAME
    if not path.is_file():
        raise StoreError(f"{directory}: no run store here ({FILENAME} is missing)")
    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError as exc:
        raise StoreError(f"{path}: cannot read ({exc.strerror})") from None
    if head != MAGIC:
        raise StoreError(f"{path}: not a run store (not an SQLite file)")
    fd, locked = _lock(path, readonly)
    conn = None
    sidecars = [path.with_name(path.name + x) for x in ("-wal", "-shm")]
    # SQLite may make these while we look; on a refusal we remove them, unless a writer
    # (who holds the lock) may be using them
    ours = [p for p in sidecars if not p.exists()] if locked else []
    try:
        conn = _connect(path)
        if readonly:
            conn.execute("PRAGMA query_only = ON")
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise StoreError(f"{path}: written by a newer molc (store schema {version}, "
                             f"this molc reads up to {SCHEMA_VERSION}); upgrade molc")
        problems = [r[0] for r in conn.execute("PRAGMA integrity_check")]
        if problems != ["ok"]:
            raise StoreError(f"{path}: the run store is corrupted ({problems[0]})")
        tables = {r[0] for r in conn.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table'")}
        if version != SCHEMA_VERSION or "meta" not in tables:
            raise StoreError(f"{path}: not a molc run store (schema {version})")
        row = conn.execute("SELECT schema_version, options, seed FROM meta").fetchone()
        if row is None or row[0] != SCHEMA_VERSION:
            raise StoreError(f"{path}: not a molc run store (no run recorded in meta)")
        if expect_options is not None:
            diffs = option_differences(json.loads(row[1]),
                                       json.loads(canonical_json(expect_options)))
            if diffs:
                more = f" (and {len(diffs) - 1} more)" if len(diffs) > 1 else ""
                raise StoreError(f"{directory}: holds a run with other options: "
                                 f"{diffs[0]}{more}")
        if expect_seed is not None and int(row[2]) != int(expect_seed):
            raise StoreError(f"{directory}: holds a run with seed {row[2]}, not {expect_seed}")
        if readonly:
            os.close(fd)  # releases the lock, if we had it
            return conn, None
        conn.execute("PRAGMA journal_mode = WAL")
        with conn:  # every check passed: this writer's session begins
            conn.execute("BEGIN IMMEDIATE")
            conn.execute("INSERT INTO sessions (started, molc_version, at_generation) "
                         "SELECT ?, ?, MAX(generation) FROM generations",
                         (now(), molc_version()))
        return conn, fd
    except sqlite3.DatabaseError as exc:
        _quiet_close(conn, fd, ours)
        raise StoreError(f"{path}: the run store is corrupted or not SQLite ({exc})") from None
    except BaseException:
        _quiet_close(conn, fd, ours)
        raise
