"""The open run store: :class:`RunStore` joins the opening checks, the writer and the queries.

Why one object: a run holds its store open for its whole session (the writer's lock with it),
and the loop, the dumps, ``molc report`` and ``molc lineage`` all read through the same
connection.
"""
from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path
from typing import Any, Sequence

from . import opening, writing
from .queries import StoreQueries
from .schema import StoreError
from .writing import Born, Generation


class RunStore(StoreQueries):
    """An open run store. Make one with :meth:`create` or :meth:`open`; :meth:`close` it (or
    use it as a context manager)."""

    def __init__(self, directory: Path, conn: sqlite3.Connection, lock_fd: int | None,
                 readonly: bool = False) -> None:
        self.directory = directory
        self.readonly = readonly
        self._conn = conn
        self._lock_fd = lock_fd
        self._open = True
        #: derived data a reader keeps with the open store (the dumps' parsed molecules)
        self.memo: dict[str, Any] = {}
        row = conn.execute("SELECT options, seed FROM meta").fetchone()
        #: the run's options (as given to :meth:`create`, through JSON) and seed
        self.options: dict = json.loads(row[0])
        self.seed: int = int(row[1])

    @classmethod
    def create(cls, directory: Path, options: dict, seed: int, initial: Sequence[Born],
               text: str | None = None) -> "RunStore":
        """A new store in ``directory`` (made if missing), holding the ``initial`` molecules
        (born in generation 0) and ``text``, the population module generation 0 assesses
        (None: the molecules' texts one after the other, as ``print_module`` prints them).
        Initial molecules tagged ``frozen`` (an LTM loaded with ``--ltm``) start in long-term
        memory. Refuses (StoreError) a directory that holds anything, and a path that is not
        a directory. The file appears whole or not at all (built under a temporary name, then
        linked to its name)."""
        opening.create_file(Path(directory), options, seed, initial, text)
        return cls.open(Path(directory))

    @classmethod
    def open(cls, directory: Path, expect_options: dict | None = None,
             expect_seed: int | None = None, readonly: bool = False) -> "RunStore":
        """The store of an existing run. Refuses (StoreError, nothing changed): a directory
        without a store, a file that is not SQLite or fails ``integrity_check``, a store of
        another schema (newer than :data:`~.schema.SCHEMA_VERSION`, or not a molc store), and,
        when given, options or a seed other than the run's (the message names the option). A
        writer holds the run's lock until :meth:`close` (a second writer is refused);
        ``readonly`` (``molc report``, ``molc lineage``) needs no lock, so it can read a run in
        progress, and cannot :meth:`record`."""
        directory = Path(directory)
        conn, fd = opening.open_checked(directory, expect_options, expect_seed, readonly)
        return cls(directory, conn, fd, readonly=readonly)

    def close(self) -> None:
        """Close the connection (the WAL is checkpointed) and release the lock."""
        if self._open:
            self._conn.close()
            if self._lock_fd is not None:
                os.close(self._lock_fd)
            self._open = False

    def __enter__(self) -> "RunStore":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def record(self, g: Generation) -> None:
        """Write generation ``g`` in one transaction: all of it or (on a crash, an error) none
        of it. ``g.generation`` must be the last recorded + 1 (0 first); StoreError otherwise.
        Inconsistent contents (an unknown id, a removed reflex, a second birth of an id, an
        offspring not born in g + 1) are a ValueError: a bug of the caller, nothing written."""
        if self.readonly:
            raise StoreError(f"{self.directory}: the run store was opened read-only")
        writing.record(self._conn, self.directory, g)


def write_dumps(store: RunStore, directory: Path) -> list[Path]:
    """The readable dumps of ``store`` (:func:`molc.evolve.dumps.write_dumps`, importable from
    here as the shared design names it; the dumps module needs the parser, the store does not)."""
    from ..dumps import write_dumps as write
    return write(store, directory)
