"""The units of a generation on Ray (issue 11, items 1 and 3): the same pure units of work as
:class:`molc.evolve.assess.Pool`, on Ray actors, locally or on a cluster.

Why actors, not tasks: a worker's PyBullet body and built programs are worth keeping (a body
takes ~0.1-1 s to make, a program a few ms per molecule), and an actor is a process that
keeps them across units and generations, as a process pool worker does. One actor per
worker (1 CPU each); the units go longest first (by trial share) to whichever actor is free,
so the actors end together; their results come back in the units' order. A unit's result
depends on nothing but its job (the :mod:`~molc.evolve.assess` module doc), so they are
byte-identical to the process pool's and to one worker's for the same seed.

Where: ``address`` None starts a local Ray with ``workers`` CPUs when the first generation
needs it (no dashboard, quiet logs) and shuts it down at :meth:`RayPool.close`; an address
connects to a running cluster by Ray's conventions (``ray start --head`` on one machine,
``ray start --address HEAD:6379`` on the others, then ``auto`` or ``HEAD:6379`` here; every
node needs molc installed), which is only disconnected at the end, never shut down. A Ray
already initialised in this process is used as it is and left running.

Faults: an actor that dies under a unit (``RayActorError``: its process killed, its node
lost) is replaced by a new one and only that unit runs again, at most
:data:`~molc.evolve.assess.ATTEMPTS` times (then :class:`~molc.evolve.assess.AssessError`);
the others go on. A unit still running ``unit_timeout`` seconds after its actor began it is
cancelled (the actor is killed and replaced) and counted as a fault of its molecules, as on
the process pool.
"""
from __future__ import annotations

import logging
import os
import time
from typing import Any, Callable, Mapping, Sequence

from .assess import (ATTEMPTS, AssessError, BackendError, Settings, Unit, UnitResult, _Job,
                     _Worker, _check_timeout, _jobs, _run_unit, _timed_out)

__all__ = ["RayPool", "require_ray"]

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

    def run(self, job: _Job) -> UnitResult:
        return _run_unit(job, self.worker)


class _Slot:
    """One of the pool's actors: its handle, and its process id once it has started."""

    def __init__(self, handle: Any) -> None:
        self.handle = handle
        self.ready = handle.pid.remote()
        self.pid: int | None = None


class RayPool:
    """``workers`` Ray actors that assess units (module doc), kept across calls (generations);
    the same methods as :class:`~molc.evolve.assess.Pool`. ``address``: a Ray cluster to
    connect to (None: a local Ray, started on demand); ``unit_timeout``: seconds of wall time
    a unit may run (None: no limit). :class:`BackendError` when Ray is not installed."""

    #: how often (s) a pool with a time limit looks at its running units
    POLL = 0.05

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

    def __enter__(self) -> "RayPool":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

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

    def assess(self, text: str, units: Sequence[Unit], states: Mapping[str, Mapping[str, Any]],
               settings: Settings, seed: int,
               progress: Callable[[int], None] | None = None) -> list[UnitResult]:
        """:func:`~molc.evolve.assess.assess` on this pool's actors."""
        return self._run(_jobs(text, tuple(units), states, settings, seed), progress)

    # ------------------------------------------------------------ Ray

    def _connect(self) -> Any:
        ray = self._ray
        if not ray.is_initialized():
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
        slot.handle, slot.ready, slot.pid = fresh.handle, fresh.ready, None

    # ------------------------------------------------------------ scheduling

    def _run(self, jobs: Sequence[_Job],
             progress: Callable[[int], None] | None) -> list[UnitResult]:
        if not jobs:
            return []
        ray = self._connect()
        from ray.exceptions import RayActorError, RayTaskError
        while len(self._slots) < min(self.workers, len(jobs)):
            self._slots.append(_Slot(self._actor.remote()))
        results: list[UnitResult | None] = [None] * len(jobs)
        attempts = [0] * len(jobs)
        order = sorted(range(len(jobs)), key=lambda i: (-jobs[i].share, i))  # longest first
        todo = list(order)
        idle = [s for s in self._slots if s.pid is not None]
        starting = {s.ready: s for s in self._slots if s.pid is None}
        running: dict[Any, tuple[_Slot, int, float]] = {}   # ref -> (actor, unit, began)
        failed_starts = 0
        try:
            while todo or running:
                while todo and idle:
                    slot, i = idle.pop(0), todo.pop(0)
                    attempts[i] += 1
                    running[slot.handle.run.remote(jobs[i])] = (slot, i, time.monotonic())
                ready, _ = ray.wait([*running, *starting], num_returns=1,
                                    timeout=self._poll(running))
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
                            idle.append(slot)
                        continue
                    slot, i, _ = running.pop(ref)
                    try:
                        result = ray.get(ref)
                    except RayTaskError as exc:  # the unit's own error (MolError, ...)
                        cause = getattr(exc, "cause", None)
                        raise (cause if isinstance(cause, BaseException) else exc) from None
                    except RayActorError as exc:
                        log.warning("a Ray worker died under unit %s (%s): it runs again on "
                                    "a new one", jobs[i].unit.key, _first_line(exc))
                        if attempts[i] >= ATTEMPTS:
                            raise AssessError(f"workers died {ATTEMPTS} times while assessing "
                                              f"unit(s) {jobs[i].unit.key}") from None
                        todo = sorted([*todo, i], key=order.index)
                        self._replace(slot)
                        starting[slot.ready] = slot
                        continue
                    results[i] = result
                    idle.append(slot)
                    if progress is not None:
                        progress(len(result.trials))
                for ref in self._late(running):
                    if ray.wait([ref], timeout=0)[0]:  # back in time, not yet looked at
                        continue
                    slot, i, _ = running.pop(ref)
                    log.warning("unit %s exceeded its wall-time limit of %g s: cancelled",
                                jobs[i].unit.key, self.unit_timeout)
                    results[i] = _timed_out(jobs[i], self.unit_timeout)
                    self._replace(slot)
                    starting[slot.ready] = slot
        except BaseException:
            for slot, _, _ in running.values():  # abandoned work: those actors are not free
                self._replace(slot)
            raise
        return [r for r in results if r is not None]

    def _poll(self, running: Mapping[Any, tuple[_Slot, int, float]]) -> float | None:
        """How long to wait for a unit to come back before looking at the time limit."""
        if self.unit_timeout is None:
            return None
        now = time.monotonic()
        ends = [t + self.unit_timeout - now for _, _, t in running.values()]
        return max(0.0, min([self.POLL, *ends]))

    def _late(self, running: Mapping[Any, tuple[_Slot, int, float]]) -> list[Any]:
        """The units still running past the time limit."""
        if self.unit_timeout is None:
            return []
        now = time.monotonic()
        return [ref for ref, (_, _, t) in running.items() if now - t > self.unit_timeout]


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
