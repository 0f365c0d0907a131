"""The run store: one SQLite file per run directory, the truth of a run (issue 10, items 7-8).

Why SQLite (stdlib ``sqlite3``): one transaction per generation makes a crash lose at most the
generation in progress (a ``kill -9`` in the middle of :meth:`RunStore.record` leaves the store
as it was after the previous generation); WAL lets ``molc report`` read while a run writes; the
whole history of a run is queryable without loading it. Dumps and plots are derived from it.

The package, one module per stage (this file only names what users import):

* ``schema``: the file's tables and version, how values become columns, :class:`StoreError`;
* ``opening``: a new store made whole or not at all; an existing one opened, and the refusals
  (not SQLite, corrupted, a newer schema or not molc's, another run's options or seed, a
  second writer), with the writer's lock;
* ``writing``: :class:`Born`, :class:`Generation`, and a generation written in one transaction;
* ``queries``: what ``molc report``, ``molc lineage``, the dumps and resume read, and
  :func:`dump_for_identity`;
* ``run_store``: :class:`RunStore`, the open store that joins them.

Trust: a learned state is a pickle (atom states hold optimiser objects that only pickle can
carry), so :meth:`RunStore.state` must only be used on a run directory one trusts, as any pickle
file. Nothing else here unpickles: ``molc report`` and ``molc lineage`` are safe on any store.
"""
from __future__ import annotations

from .opening import WRITER_WAIT
from .queries import dump_for_identity
from .run_store import RunStore, write_dumps
from .schema import FILENAME, SCHEMA_VERSION, SESSION_TABLES, WALL_CLOCK, StoreError, canonical_json
from .writing import Born, Generation

__all__ = [
    "SCHEMA_VERSION", "FILENAME", "WALL_CLOCK", "SESSION_TABLES", "WRITER_WAIT", "StoreError",
    "Born", "Generation", "RunStore", "canonical_json", "dump_for_identity", "write_dumps",
]
