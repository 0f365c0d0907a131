"""The trace of a run (``molc run --trace FILE``): what the body sensed and what every atom
wrote, tick by tick, as JSON lines, so that a run can be plotted, checked and replayed.

Schema, version 1 (one JSON object per line, UTF-8; the same seed gives the same bytes):

* **Line 1, the header**: ``{"molc_trace": 1, "settings": {...}, "tick_seconds": 0.01,
  "keys": null | [PATTERN, ...], "pose": null | [JOINT, ...], "base": null | [NAME, ...]}``.
  ``molc_trace`` is the schema's version (a reader refuses a version it does not know; a file
  whose first line has no ``molc_trace`` is a trace from before versions, laid out as below
  without the header). ``settings`` is how the run was made: ``body``, ``seed`` and, from
  ``molc run``, ``files``, ``mode``, ``obstacle``, ``vision``, ``balls``, ``start_pose``,
  ``seconds``, ``trials``, ``molc_version`` (null where the body has no such option).
  ``keys``: the ``--trace-keys`` patterns the records were limited to (null: everything).
  ``pose``: the joints of each record's ``pose``, in order (null: no pose recorded); ``base``:
  the names of the numbers of each record's ``base`` (null: the body has no free base).
* **Every other line, one tick**: ``{"trial": K, "tick": N, "time": T, "sensors": {KEY:
  VALUE, ...}, "writes": [[KEY, VALUE, WRITER], ...]}`` and, with ``--trace-pose``,
  ``"pose": [ANGLE, ...]`` (and ``"base": [X, Y, Z, QX, QY, QZ, QW]`` on a free base).
  ``trial`` counts from 0, ``tick`` from 0 within the trial, ``time`` is the trial's time in
  seconds at the start of the tick (``tick`` × ``tick_seconds``). ``sensors``: the body's keys
  the molecules read, as read at the start of the tick (a number, or a list for a vector).
  ``writes``: every write of the tick in order: the key, the value, and the writing atom as
  ``molecule.atom``. ``pose``: every joint's angle in rad *after* the tick's physics step (so
  the pose of tick N is what tick N+1 senses), in the header's ``pose`` order; ``base``: the
  free-standing body's base position (m) and orientation quaternion as PyBullet holds it
  (``resetBasePositionAndOrientation`` takes them back). With both, a trial can be replayed
  pose by pose. ``--trace-keys`` limits ``sensors`` and ``writes`` to the keys matching one
  of its patterns (shell-style: ``sense/L*``, ``elbow/*``).

:func:`read_trace` reads a trace back (header and records).
"""
from __future__ import annotations

import fnmatch
import json
from typing import Any, Callable, Iterable, Mapping, Sequence, TextIO

#: the schema version written in every header
TRACE_VERSION = 1
#: what the numbers of a record's ``base`` are
BASE_FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw")


def _jsonable(v: Any) -> Any:
    if hasattr(v, "ravel"):
        return [float(x) for x in v.ravel()]
    if isinstance(v, bool):
        return v
    return float(v)


class TraceWriter:
    """Writes a trace (module doc) to ``stream``: the header before the first tick, then one
    line per tick. ``keys``: shell-style patterns the recorded sensors and writes are limited
    to (None: all); ``pose``: also record the body's whole pose each tick (the body needs a
    ``pose()`` method); ``settings``: how the run was made, for the header."""

    def __init__(self, stream: TextIO, keys: Sequence[str] | None = None, pose: bool = False,
                 settings: Mapping[str, Any] | None = None) -> None:
        self.stream = stream
        self.keys = tuple(keys) if keys else None
        self.pose = bool(pose)
        self.settings = dict(settings or {})
        self._headed = False
        self._match: dict[str, bool] = {}

    def wanted(self, key: str) -> bool:
        """Whether ``key`` is recorded."""
        got = self._match.get(key)
        if got is None:
            got = self._match[key] = self.keys is None or any(
                fnmatch.fnmatchcase(key, k) for k in self.keys)
        return got

    def _header(self, body: Any, seed: int, tick_seconds: float) -> None:
        joints, base = None, None
        if self.pose:
            pose = _pose_of(body)
            joints = list(pose["joints"])
            base = list(BASE_FIELDS) if pose.get("base") is not None else None
        settings = {"body": body.spec.name, "seed": seed, **self.settings}
        self.stream.write(json.dumps({"molc_trace": TRACE_VERSION, "settings": settings,
                                      "tick_seconds": tick_seconds, "keys": self.keys and
                                      list(self.keys), "pose": joints, "base": base}) + "\n")
        self._headed = True

    def recorder(self, trial: int, sensor_keys: Sequence[str], body: Any, seed: int
                 ) -> Callable[[int, float, Sequence[Any], list[list[Any]]], None]:
        """The function the tick loop calls after each tick of trial ``trial``: (tick, time,
        the sensor readings in ``sensor_keys`` order, the tick's writes)."""
        if not self._headed:
            self._header(body, seed, body.spec.tick_seconds)
        keep = [(i, k) for i, k in enumerate(sensor_keys) if self.wanted(k)]
        everything = self.keys is None
        write, dumps, wanted, pose = self.stream.write, json.dumps, self.wanted, self.pose

        def record(tick: int, t: float, readings: Sequence[Any], writes: list[list[Any]]) -> None:
            line: dict[str, Any] = {
                "trial": trial, "tick": tick, "time": t,
                "sensors": {k: _jsonable(readings[i]) for i, k in keep},
                "writes": writes if everything else [w for w in writes if wanted(w[0])]}
            if pose:
                now = _pose_of(body)
                line["pose"] = list(now["joints"].values())
                if now.get("base") is not None:
                    line["base"] = now["base"]
            write(dumps(line) + "\n")

        return record


def _pose_of(body: Any) -> dict[str, Any]:
    get = getattr(body, "pose", None)
    if not callable(get):
        raise ValueError(f"the {body.spec.name} body cannot report its whole pose")
    return get()


def as_writer(trace: Any) -> TraceWriter | None:
    """A :class:`TraceWriter` for what ``Runner(trace=...)`` was given: None, a writer, or a
    text stream (everything recorded, no pose)."""
    if trace is None or isinstance(trace, TraceWriter):
        return trace
    return TraceWriter(trace)


def read_trace(lines: Iterable[str]) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
    """A trace's header (None for a trace from before versions) and its tick records.
    ``ValueError`` for a line that is not JSON or a version this molc does not know."""
    header: dict[str, Any] | None = None
    records: list[dict[str, Any]] = []
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ValueError(f"line {n} of the trace is not JSON: {exc.msg}") from None
        if n == 1 and isinstance(obj, dict) and "molc_trace" in obj:
            if obj["molc_trace"] != TRACE_VERSION:
                raise ValueError(f"trace version {obj['molc_trace']!r}; this molc reads version "
                                 f"{TRACE_VERSION}")
            header = obj
            continue
        records.append(obj)
    return header, records
