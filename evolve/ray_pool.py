"""The units of a generation on Ray (issue 11, items 1 and 3): the same pure units of work as
:class:`molc.evolve.assess.Pool`, on Ray actors, locally or on a cluster.

Why actors, not tasks: a worker's PyBullet body and built programs are worth keeping (a body
takes ~0.1-1 s to make, a program a few ms per molecule), and an actor is a process that
keeps them across units and generations, as a process pool worker does. One actor per
worker (1 CPU each); the units go longest first (:class:`~molc.evolve.assess.UnitCosts`: by
what their molecules cost a worker the generation before) to the actors, up to
:attr:`RayPool.DEPTH` (2) in flight on each (Ray runs an actor's calls in the order sent), so
that an actor begins its next unit as it ends one instead of waiting a round trip to the
driver (~3 ms a unit); the last units (fewer left than actors) go one at a time to whichever
actor is free, so the actors end together. Results come back in the units' order. A unit's result
depends on nothing but its job (the :mod:`~molc.evolve.assess` module doc), so they are
byte-identical to the process pool's and to one worker's for the same seed.

Where: ``address`` None starts a local Ray with ``workers`` CPUs when the first generation
needs it (no dashboard, quiet logs) and shuts it down at :meth:`RayPool.close`; an address
connects to a running cluster by Ray's conventions (``ray start --head`` on one machine,
``ray start --address HEAD:6379`` on the others, then ``auto`` or ``HEAD:6379`` here; every
node needs molc installed), which is only disconnected at the end, never shut down. A Ray
already initialised in this process is used as it is and left running (so pools that are to
share one Ray, one after another or at once, should be given one: ``ray.init(...)`` first).

Faults: an actor that dies under a unit (``RayActorError``: its process killed, its node
lost) is replaced by a new one; the unit it was running runs again, at most
:data:`~molc.evolve.assess.ATTEMPTS` times (then :class:`~molc.evolve.assess.AssessError`),
and the unit queued behind it runs again too, without an attempt charged (it never began);
the other actors go on. A unit still running ``unit_timeout`` seconds after its actor began it
is cancelled (the actor is killed and replaced, the unit queued behind it runs elsewhere, free)
and counted as a fault of its molecules, as on the process pool. When an actor began a queued
unit is not reported: its clock starts when the unit before it came back to the driver (or
when it was sent, to an idle actor), a few ms late, so a queued unit may run that much over.
"""
from __future__ import annotations

import logging
import os
import socket
import time
from typing import Any, Callable, Mapping, Sequence

from .assess import (ATTEMPTS, AssessError, Backend, BackendError, UnitCosts, UnitResult, _Job,
                     _Worker, _check_timeout, _timed_out, timed_unit)

__all__ = ["RayPool", "check_address", "require_ray"]

log = logging.getLogger(__name__)

#: what a user without Ray is told (the CLI's usage error)
NO_RAY = '--backend ray needs Ray: pip install "molc[ray]"'


def require_ray() -> Any:
    """The ``ray`` module; :class:`BackendError` that says how to install it without it."""
    try:
        import ray
    except ImportError:
        raise BackendError(NO_RAY) from None
    return ray


class _RayWorker:
    """A Ray actor's state: one assess worker (its bodies and built programs) for its life."""

    def __init__(self) -> None:
        self.worker = _Worker()

    def pid(self) -> int:
        return os.getpid()

    def run(self, job: _Job) -> tuple[UnitResult, float]:
        return timed_unit(job, self.worker)


class _Slot:
    """One of the pool's actors: its handle, its process id once it has started, and the
    units sent to it that have not come back (their refs, in the order sent)."""

    def __init__(self, handle: Any) -> None:
        self.handle = handle
        self.ready = handle.pid.remote()
        self.pid: int | None = None
        self.queue: list[Any] = []


class RayPool(Backend):
    """``workers`` Ray actors that assess units (module doc), kept across calls (generations);
    the same methods as :class:`~molc.evolve.assess.Pool`. ``address``: a Ray cluster to
    connect to (None: a local Ray, started on demand); ``unit_timeout``: seconds of wall time
    a unit may run (None: no limit). :class:`BackendError` when Ray is not installed."""

    #: how often (s) a pool with a time limit looks at its running units
    POLL = 0.05
    #: units in flight per actor: its next one waits there, not on a round trip (Ray runs an
    #: actor's calls in the order sent)
    DEPTH = 2

    def __init__(self, workers: int, address: str | None = None,
                 unit_timeout: float | None = None) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an int >= 1, not {workers!r}")
        if address is not None and not (isinstance(address, str) and address.strip()):
            raise ValueError(f"address must be None or a Ray address, not {address!r}")
        self.workers = workers
        self.address = address
        self.unit_timeout = _check_timeout(unit_timeout)
        self._ray = require_ray()
        self._owner = False           # this pool called ray.init (and so ends it)
        self._actor: Any = None       # the actor class, made on the first use
        self._slots: list[_Slot] = []
        self.costs = UnitCosts()      # the order units are sent in

    @property
    def pids(self) -> list[int]:
        """The process ids of the actors that have started (for monitoring and fault drills)."""
        return [s.pid for s in self._slots if s.pid is not None]

    def close(self) -> None:
        """Stop the actors, and the Ray this pool started (a cluster it connected to is only
        disconnected); the pool starts again if used again."""
        ray = self._ray
        if ray.is_initialized():
            for slot in self._slots:
                self._kill(slot)
        self._slots.clear()
        self._actor = None
        if self._owner:
            self._owner = False
            if ray.is_initialized():
                ray.shutdown()

    # ------------------------------------------------------------ Ray

    def _connect(self) -> Any:
        ray = self._ray
        if not ray.is_initialized():
            if self.address is not None:
                check_address(self.address)
            quiet = {"include_dashboard": False, "log_to_driver": False,
                     "logging_level": logging.WARNING}
            try:
                if self.address is None:
                    ray.init(address="local", num_cpus=self.workers, **quiet)
                else:
                    ray.init(address=self.address, **quiet)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                where = "start a local Ray" if self.address is None else \
                    f"connect to the Ray cluster at {self.address}"
                raise BackendError(f"cannot {where}: {_first_line(exc)}") from None
            self._owner = True
        if self._actor is None:
            self._actor = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(_RayWorker)
            cpus = ray.cluster_resources().get("CPU", 0)
            if cpus < self.workers:
                log.warning("the Ray cluster has %g CPUs for %d workers: the actors that find "
                            "none wait for one", cpus, self.workers)
        return ray

    def _kill(self, slot: _Slot) -> None:
        try:
            self._ray.kill(slot.handle, no_restart=True)
        except Exception:  # noqa: BLE001 - already dead, or its node gone: nothing to stop
            pass

    def _replace(self, slot: _Slot) -> None:
        self._kill(slot)
        fresh = _Slot(self._actor.remote())
        slot.handle, slot.ready, slot.pid, slot.queue = fresh.handle, fresh.ready, None, []

    # ------------------------------------------------------------ scheduling

    def _run(self, jobs: Sequence[_Job],
             progress: Callable[[int], None] | None) -> list[UnitResult]:
        if not jobs:
            return []
        ray = self._connect()
        from ray.exceptions import RayActorError
        while len(self._slots) < min(self.workers, len(jobs)):
            self._slots.append(_Slot(self._actor.remote()))
        results: list[UnitResult | None] = [None] * len(jobs)
        attempts = [0] * len(jobs)
        order = self.costs.order(jobs, range(len(jobs)))  # longest first
        rank = {i: r for r, i in enumerate(order)}
        todo = list(order)
        live = [s for s in self._slots if s.pid is not None]       # started actors
        starting = {s.ready: s for s in self._slots if s.pid is None}
        sent: dict[Any, _Sent] = {}                                  # ref -> its unit
        failed_starts = 0

        def done(ref: Any, timed: tuple[UnitResult, float]) -> None:
            item = sent.pop(ref)
            result, cpu = timed
            self.costs.note(jobs[item.i], cpu)
            item.slot.queue.remove(ref)
            if item.slot.queue and sent[item.slot.queue[0]].began is None:
                sent[item.slot.queue[0]].began = time.monotonic()  # the next one begins
            results[item.i] = result
            if progress is not None:
                progress(len(result.trials))

        def recall(slot: _Slot, timed_out: Any = None,
                   exc: BaseException | None = None) -> None:
            """Take back the units sent to an actor that is gone (dead, or killed for
            ``timed_out``, the unit it was running) and replace it. The results that came
            back are kept; the unit it died under (the first without one) runs again and
            is charged an attempt; the units queued behind it had not begun: they run again
            free of charge."""
            back: list[int] = []
            died: int | None = None    # the unit it was running when it died
            for ref in list(slot.queue):
                item = sent[ref]
                if ref != timed_out and ray.wait([ref], timeout=0)[0]:
                    try:
                        timed = _get(ray, ref)
                    except RayActorError:
                        pass
                    else:
                        done(ref, timed)
                        continue
                del sent[ref]
                if ref == timed_out:
                    continue  # its result is its fault: it does not run again
                if timed_out is None and died is None:
                    died = item.i
                    log.warning("a Ray worker died under unit %s (%s): it runs again on a "
                                "new one", jobs[item.i].unit.key, _first_line(exc))
                else:
                    attempts[item.i] -= 1
                back.append(item.i)
            slot.queue.clear()
            live.remove(slot)
            self._replace(slot)
            starting[slot.ready] = slot
            todo[:] = sorted([*todo, *back], key=rank.__getitem__)
            if died is not None and attempts[died] >= ATTEMPTS:
                raise AssessError(f"workers died {ATTEMPTS} times while assessing unit(s) "
                                  f"{jobs[died].unit.key}")

        try:
            while todo or sent:
                self._submit(jobs, todo, live, sent, attempts)
                ready, _ = ray.wait([*sent, *starting], num_returns=1,
                                    timeout=self._poll(sent))
                for ref in ready:
                    if ref in starting:
                        slot = starting.pop(ref)
                        try:
                            slot.pid = ray.get(ref)
                        except RayActorError as exc:
                            failed_starts += 1
                            if failed_starts > ATTEMPTS * self.workers:
                                raise AssessError(f"Ray actors could not start: "
                                                  f"{_first_line(exc)}") from None
                            self._replace(slot)
                            starting[slot.ready] = slot
                        else:
                            live.append(slot)
                        continue
                    if ref not in sent:  # taken back with its dead actor's other units
                        continue
                    try:
                        timed = _get(ray, ref)
                    except RayActorError as exc:
                        recall(sent[ref].slot, exc=exc)
                        continue
                    done(ref, timed)
                for ref in self._late(sent):
                    if ref not in sent or ray.wait([ref], timeout=0)[0]:
                        continue  # taken back, or its result is here: taken next look
                    item = sent[ref]
                    log.warning("unit %s exceeded its wall-time limit of %g s: cancelled",
                                jobs[item.i].unit.key, self.unit_timeout)
                    results[item.i] = _timed_out(jobs[item.i], self.unit_timeout)
                    recall(item.slot, timed_out=ref)
        except BaseException:
            for slot in {item.slot for item in sent.values()}:  # abandoned work: not free
                self._kill(slot)
                self._slots.remove(slot)
            raise
        self.costs.end()
        return [r for r in results if r is not None]

    def _submit(self, jobs: Sequence[_Job], todo: list[int], live: Sequence[_Slot],
                sent: dict[Any, "_Sent"], attempts: list[int]) -> None:
        """Send the next units (longest first) to the actors with room, an idle one first:
        up to :data:`DEPTH` per actor while at least as many units wait as there are
        actors, so that an actor has its next unit when it ends one; then one, so that
        the last units go to whichever actor is free first (as one queue would)."""
        while todo:
            depth = self.DEPTH if len(todo) >= len(live) else 1
            free = [s for s in live if len(s.queue) < depth]
            if not free:
                return
            slot = min(free, key=lambda s: len(s.queue))
            i = todo.pop(0)
            attempts[i] += 1
            ref = slot.handle.run.remote(jobs[i])
            sent[ref] = _Sent(slot, i, None if slot.queue else time.monotonic())
            slot.queue.append(ref)

    def _poll(self, sent: Mapping[Any, "_Sent"]) -> float | None:
        """How long to wait for a unit to come back before looking at the time limit."""
        if self.unit_timeout is None:
            return None
        now = time.monotonic()
        ends = [s.began + self.unit_timeout - now for s in sent.values() if s.began is not None]
        return max(0.0, min([self.POLL, *ends]))

    def _late(self, sent: Mapping[Any, "_Sent"]) -> list[Any]:
        """The units still running past the time limit."""
        if self.unit_timeout is None:
            return []
        now = time.monotonic()
        return [ref for ref, s in sent.items()
                if s.began is not None and now - s.began > self.unit_timeout]


class _Sent:
    """A unit sent to an actor: which actor, which unit, and when it can have begun (None
    while it waits behind another unit on that actor)."""

    __slots__ = ("slot", "i", "began")

    def __init__(self, slot: _Slot, i: int, began: float | None) -> None:
        self.slot, self.i, self.began = slot, i, began


def _get(ray: Any, ref: Any) -> tuple[UnitResult, float]:
    """A unit's result and its CPU seconds; the unit's own error (MolError, ...) raised as itself."""
    from ray.exceptions import RayTaskError
    try:
        return ray.get(ref)
    except RayTaskError as exc:
        cause = getattr(exc, "cause", None)
        raise (cause if isinstance(cause, BaseException) else exc) from None


def check_address(address: str) -> None:
    """:class:`BackendError` for an address that is not one, or a HOST:PORT where nothing
    listens (Ray itself would keep trying to connect for minutes)."""
    if "://" in address or address in ("auto", "local"):
        return
    host, sep, port = address.rpartition(":")
    if not (sep and host and port.isdigit()):
        raise BackendError(f"a Ray address is auto or HOST:PORT, not {address!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=10).close()
    except OSError as exc:
        raise BackendError(f"cannot connect to the Ray cluster at {address}: "
                           f"{exc.strerror or exc}") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
