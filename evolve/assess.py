"""Fitness assessment of a population as pure units of work on a process pool (issue 10, items
2 and 9; paper, "Actor Molecule Fitness Assessment Loop").

Why units: the paper has one working memory, so a molecule may read what another writes and
their fitness cannot be measured apart. :func:`units` partitions the population's actor
molecules (not the frozen LTM ones) into memory-connected groups: A and B are joined when one
reads a non-body key the other writes, also through molecules that are in no unit (an LTM
molecule or a game that reads what B writes and writes what A reads); body keys do not join
(every trial resets the body). A unit's trials start only from its own molecules' initiators
(the Runner's ``initiators``); every unit builds the whole population (games and LTM molecules
run wherever a trial reaches them).

Why pure: a unit's :class:`UnitResult` is a function of (population text, unit, learned states,
settings, generation seed, its share of the budget) alone: a fresh Runner seeded with the
generation's seed (trial k of every unit sees the same body noise: common random numbers),
the given learned states set on the unit's molecules and on every frozen one, games from their
text. Nothing depends on which worker ran it, what it ran before or in what order: results are
the same for 1, 2 or 3 workers, and a unit whose worker died is simply run again. (A learned
state holds its atom's generator state, so an atom set from one continues its own random
stream; the generation's seed reaches the body, path evolution's draws and the atoms that
start fresh.)

Stopping: a unit gives trials (least-activated initiator, as the runtime chooses) to the
molecules still in need of them, one trial at a time. A molecule needs no more when it has had
``max_trials`` trials, or ``min_trials`` and its score is stable on every game that credited it
(``stably_approximated`` without its ``n_max``: at least ``min_trials`` finite scores and a
standard error under ``rel_sem`` × |mean|; a molecule no game credited is stable after
``min_trials``), or when all its initiators are disabled by faults. The unit stops when no
molecule needs a trial or its share of the generation's budget is spent:
``budget * len(unit) // total molecules`` (``budget`` None: ``max_trials`` per molecule), at
least ``min_trials`` per molecule. ``budget_hit``: it stopped with a molecule that was neither
stable nor out of initiators (the share or ``max_trials`` ended it).

Workers: ``workers`` 1 runs in this process; more run on a ``spawn`` process pool, made for
the call or kept across generations (:class:`Pool`: a worker starts in ~1-3 s, which a
generation should not pay again). Each worker keeps the built program of the last texts (by
BLAKE2b of the text; built from the caller's parse when it gives one, so that a new
generation costs a worker a check and a build, not a parse), one body per (body, options),
reused across units (the Runner resets the body at every trial), and the compiled tick code
(an atom's code is compiled once per worker, not again in every unit and generation). Units go to the pool longest
first: by the CPU seconds their molecules took a worker the call before (the last
generation), else by trial share; the order never changes a result. A worker that dies (``BrokenProcessPool``) is replaced with a new
pool, and the units that had not come back are run again (at most :data:`ATTEMPTS` times each).

Wall-time limit: with ``unit_timeout`` a unit still running that many seconds after a worker
began it is cancelled (its worker is killed; on the process pool that ends the pool, and the
other unfinished units run again on a new one, not charged an attempt) and counted as a fault
of each of its molecules: no scores this generation, their learned states
unchanged. Whether a unit hits the limit depends on the machine's speed: the one way the
backend can change a result. :func:`make_pool` chooses the backend (this module's pool, or Ray's:
:mod:`molc.evolve.ray_pool`).
"""
from __future__ import annotations

import gc
import hashlib
import importlib
import json
import logging
import math
import multiprocessing
import os
import pickle
import queue
import time
from collections import OrderedDict
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from molc.dsl import nodes
from molc.dsl.params import written_keys
from molc.interpreter.runtime import AtomFault, Runner, TrialResult
from molc.interpreter.tickcode import TrialCodes

__all__ = ["Settings", "Unit", "UnitResult", "AssessError", "BackendError", "Backend", "Pool",
           "InProcess", "make_pool", "units", "assess", "ATTEMPTS"]

log = logging.getLogger(__name__)

#: how many times a unit is tried when workers die under it (then :class:`AssessError`)
ATTEMPTS = 3
#: how many built programs a worker keeps (a generation's text, and the one before)
KEPT_PROGRAMS = 2
#: the name a worker gives the population's text in its diagnostics
_FILENAME = "population.mol"


class AssessError(RuntimeError):
    """The assessment could not be completed (workers kept dying under the same units)."""


class BackendError(RuntimeError):
    """A backend that cannot be used here (Ray not installed, a cluster not reachable, an
    unknown name): one line that says what to do (the CLI's usage error)."""


@dataclass(frozen=True)
class Settings:
    """How a population is assessed: the body, trial length and the stopping rule."""

    body: str = "nao"
    body_options: Mapping[str, Any] = field(default_factory=lambda: {"mode": "fixed"})
    seconds: float = 2.0
    min_trials: int = 3               # per actor molecule
    max_trials: int = 8               # per actor molecule
    rel_sem: float = 0.1
    budget: int | None = None         # trials per generation (None: max_trials * molecules)
    runner: Mapping[str, Any] = field(default_factory=dict)   # Runner options (step_budget, ...)

    def __post_init__(self) -> None:
        if not (isinstance(self.seconds, (int, float)) and self.seconds > 0):
            raise ValueError(f"seconds must be > 0, not {self.seconds!r}")
        if not (isinstance(self.min_trials, int) and self.min_trials >= 1):
            raise ValueError(f"min_trials must be an int >= 1, not {self.min_trials!r}")
        if not (isinstance(self.max_trials, int) and self.max_trials >= self.min_trials):
            raise ValueError(f"max_trials must be an int >= min_trials ({self.min_trials}), "
                             f"not {self.max_trials!r}")
        if self.budget is not None and not (isinstance(self.budget, int) and self.budget >= 0):
            raise ValueError(f"budget must be None or an int >= 0, not {self.budget!r}")
        if not self.rel_sem >= 0:
            raise ValueError(f"rel_sem must be >= 0, not {self.rel_sem!r}")
        taken = sorted({"initiators", "seed", "trace", "progress", "codes"} & set(self.runner))
        if taken:
            raise ValueError(f"runner options may not set {', '.join(taken)} (the unit, the "
                             "generation and assess do)")


@dataclass(frozen=True)
class Unit:
    """A group of memory-connected actor molecules, assessed together (module doc)."""

    key: str                          # 16 hex of BLAKE2b over the sorted molecule ids
    molecules: tuple[str, ...]        # names, in module order


@dataclass(frozen=True)
class UnitResult:
    """What a unit's trials measured and what its molecules learned (plain data: it pickles).

    ``scores``: actor molecule (of the unit) -> game -> the score of every trial it was credited
    in (NaN where the game was credited but unset); ``states``: molecule -> ``{"atoms": {atom
    name: get_state()}, "strengths": {atom name: {input: {source key: strength}}}}`` (atoms
    disabled by a fault are left out); ``stable``: per molecule, whether it stopped stable."""

    key: str
    trials: tuple[TrialResult, ...]
    scores: dict[str, dict[str, list[float]]]
    faults: tuple[AtomFault, ...]
    states: dict[str, dict[str, Any]]
    stable: dict[str, bool]
    budget_hit: bool


# ---------------------------------------------------------------- units

def _molecule_id(mol: nodes.Molecule) -> str:
    value = nodes.meta_get(mol.meta, "id")
    return value.value if isinstance(value, nodes.String) else mol.name


def unit_key(ids: Sequence[str]) -> str:
    """16 hex digits of BLAKE2b over the sorted ids (the same set, the same key everywhere)."""
    h = hashlib.blake2b(digest_size=8)
    for i in sorted(ids):
        h.update(i.encode("utf-8"))
        h.update(b"\0")
    return h.hexdigest()


def units(module: nodes.Module, registry, spec) -> list[Unit]:
    """The population's non-frozen actor molecules partitioned into memory-connected units
    (module doc), sorted by key. ``registry`` gives the keys atom types write implicitly,
    ``spec`` the body's keys (aliases resolved)."""
    body = set(spec.sensors) | set(spec.motors)

    def reads(mol: nodes.Molecule) -> set[str]:
        return {spec.resolve(s.key) for a in mol.atoms for i in a.inputs for s in i.sources} \
            - body

    def writes(mol: nodes.Molecule) -> set[str]:
        return {spec.resolve(k) for a in mol.atoms for k in written_keys(a, registry)} - body

    actors = [m for m in module.molecules if m.kind == "actor" and "frozen" not in m.tags]
    between = [(reads(m), writes(m)) for m in module.molecules
               if not (m.kind == "actor" and "frozen" not in m.tags)]
    parent = list(range(len(actors)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    read_sets = [reads(m) for m in actors]
    for b, mol in enumerate(actors):
        reach = writes(mol)  # what b writes, and what molecules in no unit write from it
        grown = True
        while grown:
            grown = False
            for r, w in between:
                if r & reach and not w <= reach:
                    reach |= w
                    grown = True
        for a, r in enumerate(read_sets):
            if a != b and r & reach:
                parent[find(a)] = find(b)
    groups: dict[int, list[nodes.Molecule]] = {}
    for i, mol in enumerate(actors):
        groups.setdefault(find(i), []).append(mol)
    out = [Unit(unit_key([_molecule_id(m) for m in mols]), tuple(m.name for m in mols))
           for mols in groups.values()]
    return sorted(out, key=lambda u: u.key)


# ---------------------------------------------------------------- one unit

@dataclass(frozen=True)
class _Job:
    text: str
    #: ``text`` parsed (the caller's parse), pickled for a worker in another process, the tree
    #: itself for one in this process; None: the worker parses ``text``
    parsed: bytes | nodes.Module | None
    unit: Unit
    states: Mapping[str, Mapping[str, Any]]
    settings: Settings
    seed: int
    share: int                        # the unit's share of the budget, in trials


class _Worker:
    """What a worker keeps between units: built programs by text hash, bodies by options, and
    the compiled tick code (an atom that survives a generation is compiled once, not again in
    every unit and generation: :class:`~molc.interpreter.tickcode.TrialCodes`)."""

    def __init__(self) -> None:
        self.programs: OrderedDict[tuple[str, str], Any] = OrderedDict()
        self.bodies: dict[tuple[str, str], Any] = {}
        self.codes = TrialCodes()
        self._registry = None

    def program(self, text: str, body: str, parsed: bytes | nodes.Module | None = None) -> Any:
        """The built program of ``text`` on ``body``; ``parsed``: ``text`` parsed (pickled, or
        the tree), which saves the parse (most of a new text's cost: ~30 ms of the ~40 ms of
        a population of 14 molecules), not the check."""
        from molc.api import Loaded, build, check, load_strict
        from molc.interpreter.bodies import get_body_spec
        key = (hashlib.blake2b(text.encode("utf-8"), digest_size=16).hexdigest(), body)
        program = self.programs.get(key)
        if program is None:
            if self._registry is None:
                from molc.stdlib_atoms import standard_registry
                self._registry = standard_registry()
            spec = get_body_spec(body)
            if parsed is None:
                module = load_strict(text, _FILENAME, self._registry, spec).module
            else:
                module = pickle.loads(parsed) if isinstance(parsed, bytes) else parsed
                Loaded(_FILENAME, text, module,
                       tuple(check(module, self._registry, spec, _FILENAME))).raise_for_errors()
            program = self.programs[key] = build(module, spec, self._registry)
            while len(self.programs) > KEPT_PROGRAMS:
                self.programs.popitem(last=False)
        else:
            self.programs.move_to_end(key)
        return program

    def body(self, name: str, options: Mapping[str, Any]) -> Any:
        from molc.api import BodyError
        from molc.interpreter.bodies import make_body
        key = (name, json.dumps(dict(options), sort_keys=True, default=repr))
        live = self.bodies.get(key)
        if live is None:
            try:  # the seed is the first reset's only: every trial resets the body again
                live = self.bodies[key] = make_body(name, seed=0, **dict(options))
            except (ValueError, RuntimeError) as exc:
                raise BodyError(str(exc)) from exc
        return live

    def close(self) -> None:
        for live in self.bodies.values():
            live.close()
        self.bodies.clear()
        self.programs.clear()


def _set_state(runner: Runner, molecule: str, state: Mapping[str, Any]) -> None:
    """Set a molecule's learned state (module doc of :class:`UnitResult`) on ``runner``: atoms
    through the fault boundary (a state an atom refuses faults it); strengths of the sources an
    input still has (when its sources changed, the new ones start at their written strength and
    the whole is normalised again)."""
    for atom, st in (state.get("atoms") or {}).items():
        aid = f"{molecule}.{atom}"
        if aid not in runner.instances:
            raise ValueError(f"the learned state of `{molecule}` names atom `{atom}`, which it "
                             "lacks")
        runner.set_atom_state(aid, st)
    for atom, inputs in (state.get("strengths") or {}).items():
        aid = f"{molecule}.{atom}"
        if aid not in runner.instances:
            raise ValueError(f"the learned state of `{molecule}` names atom `{atom}`, which it "
                             "lacks")
        for ci in runner.p.atom(aid).inputs:
            given = inputs.get(ci.name)
            if not given or len(ci.keys) < 2:
                continue
            w = np.array([float(given.get(k, ci.desc.strengths[j])) for j, k in enumerate(ci.keys)])
            if set(given) != set(ci.keys):
                w = np.where(np.isfinite(w) & (w > 0), w, 1e-6)
                w = w / w.sum()
            ci.strengths = w


def _stable(games: Mapping[str, Sequence[float]], settings: Settings) -> bool:
    """Stable on every game (``stably_approximated`` without ``n_max``)."""
    for xs in games.values():
        a = np.asarray([x for x in xs if math.isfinite(x)], dtype=float)
        if len(a) < max(2, settings.min_trials):
            return False
        if float(a.std(ddof=1)) / math.sqrt(len(a)) > settings.rel_sem * abs(float(a.mean())):
            return False
    return True


def _run_unit(job: _Job, worker: _Worker,
              progress: Callable[[int], None] | None = None) -> UnitResult:
    """The unit's trials (module doc), on the worker's program and body."""
    settings, unit = job.settings, job.unit
    program = worker.program(job.text, settings.body, job.parsed)
    body = worker.body(settings.body, settings.body_options)
    runner = Runner(program, body, seed=job.seed, initiators=unit.molecules,
                    codes=worker.codes, **dict(settings.runner))
    frozen = [m.name for m in program.module.molecules
              if m.kind == "actor" and "frozen" in m.tags]
    for name in (*unit.molecules, *frozen):
        if job.states.get(name):
            _set_state(runner, name, job.states[name])
    starts = {m: [i for i in program.initiators if program.atoms[i].molecule == m]
              for m in unit.molecules}
    taken = dict.fromkeys(unit.molecules, 0)

    def live(m: str) -> bool:
        return any(not runner.disabled[i] for i in starts[m])

    def stable(m: str, scores: Mapping[str, Mapping[str, Sequence[float]]]) -> bool:
        return taken[m] >= settings.min_trials and _stable(scores.get(m, {}), settings)

    try:  # trial by trial (run_trial), so that the memory reserve is taken once per unit
        while len(runner.trials) < job.share:
            scores = runner.fitness_scores()
            need = [m for m in unit.molecules
                    if taken[m] < settings.max_trials and live(m) and not stable(m, scores)]
            if not need:
                break
            runner.initiators = need
            trial = runner.run_trial(settings.seconds)
            taken[trial.molecule] += 1
            if progress is not None:
                progress(1)
    finally:
        runner.run(0, settings.seconds)  # no trial: gives the reserve back for what follows
    scores = runner.fitness_scores()
    done = {m: stable(m, scores) for m in unit.molecules}
    states: dict[str, dict[str, Any]] = {}
    for m in unit.molecules:
        atoms = [a for a in program.atoms if a.molecule == m]
        states[m] = {
            "atoms": {a.name: st for a in atoms if (st := runner.atom_state(a.id)) is not None},
            "strengths": {a.name: s for a in atoms if (s := runner.strengths(a.id))},
            # what defines the individual in text (``reg`` lines of its dumps)
            "registers": {a.name: r for a in atoms if (r := runner.atom_registers(a.id))}}
    return UnitResult(unit.key, tuple(runner.trials),
                      {m: scores.get(m, {}) for m in unit.molecules}, tuple(runner.faults),
                      states, done, any(not done[m] and live(m) for m in unit.molecules))


# ---------------------------------------------------------------- the pool

#: the worker's caches in a pool process (set by :func:`_init_worker`; a pool's tasks can reach
#: nothing else that outlives one task). Never set in the process that calls :func:`assess`.
_WORKER: _Worker | None = None
#: where a pool process says its pid and which unit it begins (a pool with a wall-time
#: limit, which may have to kill it), or None
_STARTED: Any = None


def _init_worker(started: Any = None) -> None:
    """A pool process's start: its :class:`_Worker`; what every unit uses loaded now (the
    pipeline, the bodies, the atom registry) and, with the modules, moved out of the cyclic
    collector's sight (``gc.freeze``: in the pool's own processes only, the caller's is not ours
    to tune). A worker's full collections then walk what its units made, not every module:
    they took ~0.1 s of each worker's CPU in 8 generations of the default at 0.1 s trials."""
    global _WORKER, _STARTED
    _WORKER = _Worker()
    _STARTED = started
    for name in ("molc.api", "molc.interpreter.bodies.nao"):  # loaded before the freeze
        importlib.import_module(name)
    from molc.stdlib_atoms import standard_registry
    _WORKER._registry = standard_registry()
    gc.freeze()
    if started is not None:
        started.put(("pid", os.getpid()))


def _pool_job(job: _Job, token: Any = None) -> tuple[UnitResult, float]:
    """A unit's result, and the CPU seconds the worker spent on it (the pool's estimate of
    what the unit's molecules cost next generation)."""
    assert _WORKER is not None, "a pool task runs in a worker made by _init_worker"
    if _STARTED is not None and token is not None:  # (which unit, when) for the time limit
        _STARTED.put(("began", token, time.monotonic()))
    return timed_unit(job, _WORKER)


def timed_unit(job: _Job, worker: _Worker) -> tuple[UnitResult, float]:
    """A unit's result on ``worker``, and the CPU seconds it took there (:class:`UnitCosts`)."""
    cpu = time.process_time()
    result = _run_unit(job, worker)
    return result, time.process_time() - cpu


def _timed_out(job: _Job, seconds: float) -> UnitResult:
    """The result of a unit cancelled at its wall-time limit (module doc): a fault per
    molecule, no trials or scores, the learned states it was given."""
    message = f"unit {job.unit.key} exceeded its wall-time limit of {seconds:g} s"
    mols = job.unit.molecules
    return UnitResult(job.unit.key, (), {m: {} for m in mols},
                      tuple(AtomFault(m, "", None, None, 0, message) for m in mols),
                      {m: dict(job.states[m]) for m in mols if m in job.states},
                      dict.fromkeys(mols, False), False)


def _check_timeout(unit_timeout: float | None) -> float | None:
    if unit_timeout is None:
        return None
    if isinstance(unit_timeout, bool) or not isinstance(unit_timeout, (int, float)) \
            or not math.isfinite(unit_timeout) or unit_timeout <= 0:
        raise ValueError(f"unit_timeout must be None or seconds > 0, not {unit_timeout!r}")
    return float(unit_timeout)


def make_pool(backend: str = "process", workers: int = 1, address: str | None = None,
              unit_timeout: float | None = None) -> Backend:
    """The pool that runs a run's units on ``backend`` ("process": :class:`Pool`; "ray":
    :class:`~molc.evolve.ray_pool.RayPool`, at ``address`` or on a local Ray), kept across
    generations; :class:`InProcess` for one worker on the process backend without a time
    limit (a limit needs a process that can be killed). :class:`BackendError` for an
    unknown backend, an address without Ray, or Ray not installed."""
    if backend == "ray":
        from .ray_pool import RayPool
        return RayPool(workers, address, unit_timeout)
    if backend != "process":
        raise BackendError(f"unknown backend {backend!r} (process or ray)")
    if address is not None:
        raise BackendError("an address is for the ray backend (--backend ray)")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, not {workers!r}")
    if workers == 1 and _check_timeout(unit_timeout) is None:
        return InProcess()
    return Pool(workers, unit_timeout)


def _jobs(text: str, unit_list: Sequence[Unit], states: Mapping[str, Mapping[str, Any]],
          settings: Settings, seed: int, parsed: nodes.Module | None = None,
          pack: bool = True) -> list[_Job]:
    """The units' jobs; ``pack``: the parse pickled once for them all (for workers in other
    processes), else the tree itself (a worker in this process: the tree is immutable)."""
    total = sum(len(u.molecules) for u in unit_list)
    budget = settings.max_trials * total if settings.budget is None else settings.budget
    named = {m for u in unit_list for m in u.molecules}
    shared = {k: v for k, v in states.items() if k not in named}  # LTM molecules' (and others')
    packed = pickle.dumps(parsed, protocol=pickle.HIGHEST_PROTOCOL) \
        if parsed is not None and pack else parsed
    jobs = []
    for u in unit_list:
        size = len(u.molecules)
        share = max(settings.min_trials * size, budget * size // total if total else 0)
        share = min(share, settings.max_trials * size)
        mine = {m: states[m] for m in u.molecules if m in states}
        jobs.append(_Job(text, packed, u, {**shared, **mine}, settings, int(seed), share))
    return jobs


def assess(text: str, units: Sequence[Unit], states: Mapping[str, Mapping[str, Any]],
           settings: Settings, seed: int, workers: int = 1,
           progress: Callable[[int], None] | None = None,
           pool: "Pool | None" = None, parsed: nodes.Module | None = None) -> list[UnitResult]:
    """Assess every unit of the population ``text`` (its canonical text) and return their
    results in ``units`` order (module doc). ``states``: molecule name -> learned state, for
    actors and LTM molecules that have one. ``seed``: the generation's assessment seed (the
    Runner seed of every unit). ``workers``: 1 runs here, more on a pool made for this call;
    ``pool``: a :class:`Pool` kept across calls instead (its workers keep their bodies and
    programs; ``workers`` is then ignored). ``progress(n)``: n more trials done (per trial in
    this process, per unit that came back on a pool). ``parsed``: ``text`` as the caller parsed it
    (exactly that text's tree, spans included: the loop has it), sent to the workers so that
    none parses the text again; None: each worker parses it. Raises :class:`~molc.api.MolError` for
    a text with errors, :class:`~molc.api.BodyError` for body options that cannot make a body,
    ``ValueError`` for a state naming an atom the molecule lacks, :class:`AssessError` when
    workers keep dying under the same units."""
    if pool is not None:
        return pool.assess(text, units, states, settings, seed, progress, parsed)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, not {workers!r}")
    with (InProcess() if workers == 1 or len(units) <= 1
          else Pool(min(workers, len(units)))) as temporary:
        return temporary.assess(text, units, states, settings, seed, progress, parsed)


class Backend:
    """What every place that runs units offers (:class:`InProcess`, :class:`Pool`,
    :class:`~molc.evolve.ray_pool.RayPool`): :meth:`assess` of a population, kept across calls
    (generations) until :meth:`close`; a context manager. Subclasses give ``_run`` and
    ``close``."""

    #: whether the jobs carry the parse pickled (their worker is in another process)
    packs = True

    def __enter__(self):
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        raise NotImplementedError

    def assess(self, text: str, units: Sequence[Unit], states: Mapping[str, Mapping[str, Any]],
               settings: Settings, seed: int, progress: Callable[[int], None] | None = None,
               parsed: nodes.Module | None = None) -> list[UnitResult]:
        """:func:`assess` on this backend."""
        return self._run(_jobs(text, tuple(units), states, settings, seed, parsed, self.packs),
                         progress)

    def _run(self, jobs: Sequence[_Job],
             progress: Callable[[int], None] | None) -> list[UnitResult]:
        raise NotImplementedError


class InProcess(Backend):
    """The units one after another in this process, on one worker kept across calls (its body
    made once, its last programs kept, as a pool's worker does): one worker without a time
    limit. The same methods as :class:`Pool`."""

    workers = 1
    packs = False

    def __init__(self) -> None:
        self._worker: _Worker | None = None

    def close(self) -> None:
        """Close the worker's bodies (made again if used again)."""
        if self._worker is not None:
            self._worker.close()
            self._worker = None

    def _run(self, jobs: Sequence[_Job],
             progress: Callable[[int], None] | None) -> list[UnitResult]:
        if self._worker is None:
            self._worker = _Worker()
        # through pickle, as from a worker: no object shared between units' results
        return [pickle.loads(pickle.dumps(_run_unit(job, self._worker, progress)))
                for job in jobs]


class UnitCosts:
    """The order a pool sends a generation's units in: the longest first, so that the workers
    end together. The estimate is the CPU a unit's molecules took a worker the call before (the
    last generation: most molecules carry over, and a molecule's trials cost what its atoms and
    games do), a molecule not seen then at the mean of those seen; with none seen, the unit's
    trial share. Only the order depends on it, never a result."""

    def __init__(self) -> None:
        #: molecule -> CPU seconds its unit took a worker last call, per molecule of the unit
        self.last: dict[str, float] = {}
        self._now: dict[str, float] = {}

    def order(self, jobs: Sequence[_Job], pending: Sequence[int]) -> list[int]:
        """``pending`` (indices into ``jobs``), the longest first."""
        if not self.last:
            return sorted(pending, key=lambda i: (-jobs[i].share, i))
        mean = sum(self.last.values()) / len(self.last)
        cost = {i: sum(self.last.get(m, mean) for m in jobs[i].unit.molecules)
                for i in pending}
        return sorted(pending, key=lambda i: (-cost[i], i))

    def note(self, job: _Job, cpu: float) -> None:
        """What ``job``'s unit cost its worker in this call."""
        mols = job.unit.molecules
        self._now.update(dict.fromkeys(mols, cpu / len(mols)))

    def end(self) -> None:
        """This call is done: its costs order the next one."""
        self.last, self._now = self._now, {}


class Pool(Backend):
    """A ``spawn`` process pool of ``workers`` workers, kept across calls (generations) so
    that each starts once, makes its bodies once and keeps its programs (module doc). A pool
    whose worker died is replaced by a new one. ``unit_timeout``: seconds of wall time a unit
    may run (None: no limit; module doc). Use as a context manager, or :meth:`close`."""

    #: how often (s) a pool with a time limit looks at its running units
    POLL = 0.05

    def __init__(self, workers: int, unit_timeout: float | None = None) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an int >= 1, not {workers!r}")
        self.workers = workers
        self.unit_timeout = _check_timeout(unit_timeout)
        self._context = multiprocessing.get_context("spawn")
        self._executor: ProcessPoolExecutor | None = None
        self._started: Any = None     # the executor's queue of units begun (with a limit)
        self._pids: set[int] = set()  # the processes that said so on it (to kill them)
        self._round = 0               # the rounds of submissions, counted
        self.costs = UnitCosts()      # the order units are sent in

    def close(self) -> None:
        """Stop the workers (waiting for them); the pool starts new ones if used again."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None
        if self._started is not None:
            self._started.close()
            self._started.join_thread()
            self._started = None

    def _pool(self) -> ProcessPoolExecutor:
        if self._executor is None:
            if self.unit_timeout is not None:  # a new queue: no word from a dead pool's units
                self._started = self._context.Queue()
                self._pids = set()
            self._executor = ProcessPoolExecutor(max_workers=self.workers,
                                                 mp_context=self._context,
                                                 initializer=_init_worker,
                                                 initargs=(self._started,))
        return self._executor

    def _run(self, jobs: Sequence[_Job],
             progress: Callable[[int], None] | None) -> list[UnitResult]:
        results: list[UnitResult | None] = [None] * len(jobs)
        attempts = [0] * len(jobs)
        while True:
            pending = [i for i, r in enumerate(results) if r is None]
            if not pending:
                self.costs.end()
                return [r for r in results if r is not None]
            lost = [jobs[i].unit.key for i in pending if attempts[i] >= ATTEMPTS]
            if lost:
                hint = ""
                if all(r is None for r in results):  # no unit ever came back: the start failed?
                    hint = ("; no unit came back, so the workers may have died as they started: "
                            "a script that runs a pool must guard its entry point with `if "
                            "__name__ == \"__main__\":`, since each worker is a new process "
                            "that imports the script's module (multiprocessing's spawn)")
                raise AssessError(f"workers died {ATTEMPTS} times while assessing unit(s) "
                                  f"{', '.join(lost)}{hint}")
            for i in pending:
                attempts[i] += 1
            pool = self._pool()
            self._round += 1  # a unit's word that it began names its round: none is stale
            futures: dict[Future, int] = {}
            began: dict[int, float] = {}   # unit -> when a worker began it
            late: list[int] = []
            try:
                try:  # the longest first, so that workers end together
                    for i in self.costs.order(jobs, pending):
                        futures[pool.submit(_pool_job, jobs[i], (self._round, i))] = i
                except (BrokenProcessPool, OSError):  # a worker died before all were submitted
                    # (its death can close the queue under a submit: "handle is closed")
                    pass
                waiting = set(futures)
                while waiting and not late:
                    done, waiting = wait(waiting, timeout=self._poll(began, results),
                                         return_when=FIRST_COMPLETED)
                    for fut in sorted(done, key=futures.__getitem__):
                        try:
                            result, cpu = fut.result()
                        except BrokenProcessPool:
                            continue
                        results[futures[fut]] = result
                        self.costs.note(jobs[futures[fut]], cpu)
                        if progress is not None:
                            progress(len(result.trials))
                    late = self._late(began, results)
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
            if late:  # cancelled: this pool's processes end, the units they had run again
                for i in late:
                    log.warning("unit %s exceeded its wall-time limit of %g s: cancelled",
                                jobs[i].unit.key, self.unit_timeout)
                    results[i] = _timed_out(jobs[i], self.unit_timeout)
                for i in pending:  # the units the cancellation interrupted: no attempt spent
                    if results[i] is None:
                        attempts[i] -= 1
                self._terminate()
            elif any(r is None for r in results):
                log.warning("a worker died: %d unit(s) to assess again on a new pool",
                            sum(r is None for r in results))
                self.close()

    def _terminate(self) -> None:
        """Kill this pool's processes now (a unit past its limit may never return) and let
        the executor go without waiting for it; the next call starts a new pool. The processes
        are the ones that gave their pid at start (the executor keeps its own list private); one
        still starting has begun no unit, and the executor ends it when it sees the others
        die (a broken pool's processes are terminated)."""
        executor, self._executor = self._executor, None
        if executor is not None:
            if self._started is not None:  # the pids said since the last look
                self._drain({})
            for process in multiprocessing.active_children():  # ours, never a reused pid
                if process.pid in self._pids:
                    process.kill()
            executor.shutdown(wait=False, cancel_futures=True)
        if self._started is not None:
            self._started.close()
            self._started = None

    def _poll(self, began: Mapping[int, float],
              results: Sequence[UnitResult | None]) -> float | None:
        """How long to wait for a unit to come back before looking at the time limit."""
        if self.unit_timeout is None:
            return None
        self._drain(began)
        now = time.monotonic()
        ends = [t + self.unit_timeout - now for i, t in began.items() if results[i] is None]
        return max(0.0, min([self.POLL, *ends]))

    def _drain(self, began: dict[int, float]) -> None:
        """The units of this round that workers began since the last look (and the pids of
        the workers that started)."""
        while True:
            try:
                word = self._started.get_nowait()
            except queue.Empty:
                return
            if word[0] == "pid":
                self._pids.add(word[1])
                continue
            _, (round_, i), t = word
            if round_ == self._round:
                began[i] = t

    def _late(self, began: dict[int, float], results: Sequence[UnitResult | None]) -> list[int]:
        """The units still running past the time limit."""
        if self.unit_timeout is None:
            return []
        self._drain(began)
        now = time.monotonic()
        return sorted(i for i, t in began.items()
                      if results[i] is None and now - t > self.unit_timeout)
