"""Many evolution runs at once: a grid of seeds x options, each run in its own directory
(issue 11, item 2).

Why a run is the unit: a run is sequential (generation g + 1 starts from g), but runs are
independent, so a sweep of R runs on W workers gives each worker whole runs, one at a time, and
each run assesses its units in its own process (``workers=1``). A unit's result does not depend
on where it ran (:mod:`molc.evolve.assess`), so every run's store is the one ``molc evolve``
would make of it alone, and a stopped sweep resumes run by run exactly as ``molc evolve
--resume`` does.

Layout of a sweep root::

    ROOT/sweep.json      the specs (options, sources' names and SHA-256), their texts, the
                         generations asked for last, the runs that failed and why
    ROOT/NAME/           one run directory per spec (run.sqlite and its dumps)

``sweep.json`` keeps the source texts (by hash), so ``molc sweep --resume ROOT`` can start the
runs a stopped sweep had not reached. Given again with more runs (more seeds, more values of
an axis), a sweep adds them; a run of the same name given with another spec is refused
(:class:`SweepError`), never mixed into the old one.
"""
from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import itertools
import json
import logging
import math
import multiprocessing
import os
import threading
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from .assess import BackendError
from .loop import DEFAULT_SOURCES, Options
from .store import FILENAME, RunStore, StoreError, canonical_json
from .store.opening import option_differences

__all__ = ["RunSpec", "RunSummary", "SweepError", "BackendError", "grid", "parse_seeds", "sweep",
           "summaries", "SWEEP_FILE", "BACKENDS"]

log = logging.getLogger(__name__)

SWEEP_FILE = "sweep.json"
#: the root's lock file (held by the sweep writing the root)
LOCK_FILE = ".sweep.lock"
FORMAT = 1
BACKENDS = ("process", "ray")
#: how many times a run is started again when the worker running it dies
ATTEMPTS = 3


class SweepError(ValueError):
    """A sweep that cannot be run as asked (specs that clash with the root's, a bad root):
    one line for the user (the CLI exits 2). Nothing on disk was changed."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its directory name under the root, its options (seed included), the
    innate molecules as (file name, text) (``()``: the packaged defaults, NAO only) and an LTM
    file to load, as (file name, text). The file names are what the run records in its options
    (``sources``, ``ltm``), as ``molc evolve FILES --ltm FILE`` records the paths it was
    given."""

    name: str
    options: Options
    sources: tuple[tuple[str, str], ...] = ()
    ltm: tuple[str, str] | None = None

    def __post_init__(self) -> None:
        _check_name(self.name)
        if not isinstance(self.options, Options):
            raise TypeError(f"run {self.name}: options must be molc.evolve.loop.Options")
        object.__setattr__(self, "sources", tuple((str(f), _text(t)) for f, t in self.sources))
        if self.ltm is not None:
            object.__setattr__(self, "ltm", (str(self.ltm[0]), _text(self.ltm[1])))


@dataclass(frozen=True)
class RunSummary:
    """Where a run of a sweep stands, read from its store. ``generations``: recorded;
    ``best_actor``: the best f_a of the last one; ``ltm``: molecules in long-term memory now;
    ``trials``, ``faults``: over the whole run; ``seconds``: the wall time its generations took
    (as recorded). ``status``: ``finished`` (reached the generations asked), ``stopped``
    (fewer), ``pending`` (not started), ``failed`` (``error`` says why, in one line)."""

    name: str
    directory: Path
    options: dict
    generations: int
    best_actor: float
    ltm: int
    trials: int
    faults: int
    seconds: float
    status: str = "finished"
    error: str | None = None

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["directory"] = str(self.directory)
        d["best_actor"] = None if math.isnan(self.best_actor) else self.best_actor
        return d


def _text(t: str | bytes) -> str:
    return t.decode("utf-8") if isinstance(t, bytes) else str(t)


def _check_name(name: str) -> None:
    """A run name is one path component that cannot clash with the root's own files."""
    if (not isinstance(name, str) or not name or name in (".", "..") or name.startswith(".")
            or "/" in name or "\\" in name or "\0" in name or name == SWEEP_FILE
            or len(name.encode("utf-8")) > 200 or not name.isprintable()):
        raise ValueError(f"run name {name!r} is not one path-safe directory name")


def _value(v: Any) -> str:
    if isinstance(v, float):
        return format(v, "g") if math.isfinite(v) else str(v)
    return str(v)


def _coerce(field: str, v: Any) -> Any:
    """``v`` as the Options field's type where that is unambiguous (an int for a float field:
    the store records 0.0, as ``molc evolve --similarity-weight 0`` does)."""
    ftype = {f.name: f.type for f in dataclasses.fields(Options)}[field]
    if isinstance(v, int) and not isinstance(v, bool) and ftype.startswith("float"):
        return float(v)
    return v


def parse_seeds(text: str) -> list[int]:
    """``0-9``, ``1,5,7``, ``0-3,10``: the seeds, in order; ``ValueError`` (one line) for
    anything else, a seed given twice included."""
    out: list[int] = []
    for part in text.split(","):
        lo, dash, hi = part.strip().partition("-")
        try:
            a, b = int(lo), int(hi) if dash else int(lo)
        except ValueError:
            raise ValueError(f"{text!r}: give seeds as 0-9, 1,5,7 or 0-3,10") from None
        if a < 0 or b < a or b - a > 100_000:
            raise ValueError(f"{part.strip()!r}: a range is LOW-HIGH with 0 <= LOW <= HIGH")
        out.extend(range(a, b + 1))
    if len(set(out)) != len(out):
        raise ValueError(f"{text!r} gives a seed twice")
    return out


def grid(base: Options, seeds: Iterable[int], sources: Sequence[tuple[str, str | bytes]] = (),
         **axes: Sequence[Any]) -> list[RunSpec]:
    """The cross product of ``axes`` (Options field -> values, in the order given) and
    ``seeds`` (last), each a :class:`RunSpec` of ``base`` with those values and ``sources``,
    named ``field=value,...,seed=S`` (e.g. ``game_fitness=variance,seed=3``)."""
    fields = {f.name for f in dataclasses.fields(Options)}
    for k, values in axes.items():
        if k not in fields or k in ("seed", "sources", "ltm"):
            raise ValueError(f"unknown grid field {k!r} (the fields: "
                             f"{', '.join(sorted(fields - {'seed', 'sources', 'ltm'}))})")
        if isinstance(values, (str, bytes)) or not len(values):
            raise ValueError(f"grid field {k}: give a non-empty list of values")
    seeds = list(seeds)
    if not seeds:
        raise ValueError("no seeds")
    out = []
    names = list(axes)
    for combo in itertools.product(*(list(axes[k]) for k in names), seeds):
        *values, seed = combo
        change = {k: _coerce(k, v) for k, v in zip(names, values)}
        options = dataclasses.replace(base, seed=int(seed), **change)
        name = ",".join([f"{k}={_value(v)}" for k, v in change.items()] + [f"seed={int(seed)}"])
        out.append(RunSpec(name, options, tuple(sources)))
    return out


# ---------------------------------------------------------------- what a spec resolves to

def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _resolved(spec: RunSpec) -> RunSpec:
    """``spec`` with its sources made explicit (the packaged defaults read) and its options
    recording the sources' and the LTM's file names, as ``molc evolve`` records them."""
    sources = spec.sources
    if not sources:
        from importlib import resources
        sources = tuple((f, resources.files("molc.molecules").joinpath(f).read_text("utf-8"))
                        for f in DEFAULT_SOURCES)
    options = dataclasses.replace(spec.options, sources=tuple(f for f, _ in sources),
                                  ltm=spec.ltm[0] if spec.ltm else None)
    return RunSpec(spec.name, options, sources, spec.ltm)


def _record(spec: RunSpec) -> dict[str, Any]:
    """What sweep.json says of a (resolved) spec."""
    return {"name": spec.name, "options": spec.options.to_json(),
            "sources": [[f, _sha(t)] for f, t in spec.sources],
            "ltm": [spec.ltm[0], _sha(spec.ltm[1])] if spec.ltm else None}


def _read_sweep(root: Path) -> dict[str, Any] | None:
    path = root / SWEEP_FILE
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SweepError(f"{path}: not a sweep file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or \
            not isinstance(data.get("specs"), list):
        raise SweepError(f"{path}: not a molc sweep file (format {FORMAT})")
    return data


def _write_sweep(root: Path, data: Mapping[str, Any]) -> None:
    """sweep.json written whole (a temporary file renamed over it)."""
    tmp = root / f".{SWEEP_FILE}.tmp-{os.getpid()}"
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True, ensure_ascii=False) + "\n",
                   "utf-8")
    os.replace(tmp, root / SWEEP_FILE)


def specs_of(root: Path) -> list[RunSpec]:
    """The specs a sweep root records, with their texts (what ``molc sweep --resume`` runs)."""
    root = Path(root)
    data = _read_sweep(root)
    if data is None:
        raise SweepError(f"{root}: no sweep here ({SWEEP_FILE} is missing)")
    texts = data.get("texts", {})
    out = []
    try:
        for rec in data["specs"]:
            sources = tuple((f, texts[h]) for f, h in rec["sources"])
            ltm = (rec["ltm"][0], texts[rec["ltm"][1]]) if rec["ltm"] else None
            out.append(RunSpec(rec["name"], Options.from_json(rec["options"]), sources, ltm))
    except (KeyError, TypeError, ValueError) as exc:
        raise SweepError(f"{root / SWEEP_FILE}: a spec cannot be read ({exc})") from None
    return out


def _merge(root: Path, recorded: Sequence[Mapping[str, Any]],
           given: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The sweep's specs after ``given`` joins the ``recorded`` ones: a run of a recorded name
    must be the same run (else :class:`SweepError`); new names are added (a grid grown by more
    seeds or values); recorded runs not given stay as they are."""
    old = {r["name"]: r for r in recorded}
    for rec in given:
        if rec["name"] not in old:
            continue
        o = json.loads(canonical_json(old[rec["name"]]))
        n = json.loads(canonical_json(rec))
        diffs = option_differences(o["options"], n["options"])
        for key, what in (("sources", "innate molecules"), ("ltm", "LTM file")):
            if o[key] != n[key]:
                diffs.append(f"its {what} ({key}: names and SHA-256) are not the same")
        if diffs:
            more = f" (and {len(diffs) - 1} more)" if len(diffs) > 1 else ""
            raise SweepError(f"{root}: run {rec['name']} differs from the one the sweep was made "
                             f"with: {diffs[0].replace(' in the store', ' in the sweep')}{more}")
    return [*recorded, *(r for r in given if r["name"] not in old)]


# ---------------------------------------------------------------- one run

def _one_line(exc: BaseException) -> str:
    from molc.dsl.diagnostics import MolError
    if isinstance(exc, MolError):
        errors = [d for d in exc.diagnostics if d.is_error] or list(exc.diagnostics)
        d = errors[0]
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        return f"{d.file}:{d.line}:{d.col}: error[{d.code}]: {d.message}{more}"
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _recorded(directory: Path) -> int:
    """Generations recorded in the run store of ``directory`` (0: none, or no store)."""
    if not (directory / FILENAME).exists():
        return 0
    store = RunStore.open(directory, readonly=True)
    try:
        last = store.last_generation()
        return 0 if last is None else last + 1
    finally:
        store.close()


def run_one(root: Path, spec: RunSpec, generations: int,
            report: Callable[[str, int], None] | None = None,
            unit_timeout: float | None = None) -> str | None:
    """Start or resume the run of (resolved) ``spec`` in ``root/name`` up to ``generations``,
    in this process with one worker; None when it got there, else its one-line error (bad
    input: molecules that do not check, a store holding another run). ``report(name, k)``:
    the run has k generations (once at the start, then after each). ``unit_timeout``: the
    wall-time limit of a unit, as ``molc evolve --unit-timeout`` (its units then run on a pool
    of one process, which can be stopped)."""
    from molc.api import BodyError
    from molc.dsl.diagnostics import MolError
    from . import loop
    directory = Path(root) / spec.name
    try:
        spec.options.settings()  # options no assessment accepts fail before a store is made
        if (directory / FILENAME).exists():
            with RunStore.open(directory, expect_options=spec.options.to_json(),
                               readonly=True) as store:
                last = store.last_generation()
            done = 0 if last is None else last + 1
        else:
            for stale in directory.glob(f".{FILENAME}.tmp-*"):  # a start killed midway (the
                stale.unlink()                                  # sweep's lock is held)
            ltm = []
            if spec.ltm is not None:
                from .ltm import load_ltm
                ltm = load_ltm(spec.ltm[0], None, spec.options.body, text=spec.ltm[1])
            loop.start(directory, spec.options, spec.sources, ltm).close()
            done = 0
        if report is not None:
            report(spec.name, done)
        if done < generations:
            loop.evolve(directory, generations, 1,
                        None if report is None else lambda s: report(spec.name, s.generation + 1),
                        unit_timeout=unit_timeout)
        return None
    except (MolError, loop.UsageError, StoreError, BodyError, ValueError, OSError,
            KeyError) as exc:
        return _one_line(exc)


#: the progress queue of a sweep's worker process (set by :func:`_init_worker`; never in the
#: process that calls :func:`sweep`)
_QUEUE: Any = None


def _init_worker(q: Any) -> None:
    global _QUEUE
    _QUEUE = q


def _report(name: str, k: int) -> None:
    """A run's progress to the sweep; lost if the sweep's manager is gone: the run goes on."""
    try:
        _QUEUE.put((name, k))
    except (EOFError, OSError):
        pass


def _pool_run(root: str, spec: RunSpec, generations: int,
              unit_timeout: float | None) -> str | None:
    return run_one(Path(root), spec, generations, _report, unit_timeout)


# ---------------------------------------------------------------- the sweep

def sweep(root: Path, specs: Sequence[RunSpec], generations: int, *, workers: int = 1,
          backend: str = "process", address: str | None = None,
          progress: Callable[[str, int], None] | None = None,
          unit_timeout: float | None = None) -> list[RunSummary]:
    """Run every spec into ``root/name`` up to ``generations`` generations: started, or
    resumed (a finished run is skipped), ``workers`` runs at a time (each run on one worker),
    and return their summaries in ``specs`` order. A run whose input is bad is reported
    ``failed`` with its error; the others go on. ``root/sweep.json`` records the specs; new
    runs are added to a root's, and a run of a recorded name with another spec is refused
    (:class:`SweepError`). ``backend``: ``process`` (a
    spawn process pool; ``workers`` 1 runs here) or ``ray`` (each run a Ray task on the local
    Ray or the cluster at ``address``). ``progress(name, k)``: run ``name`` has k generations
    (called from this process). ``unit_timeout``: each run's wall-time limit per unit of work
    (``molc evolve --unit-timeout``; a late unit is a fault of its molecules)."""
    root = Path(root)
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r} (one of {', '.join(BACKENDS)})")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, not {workers!r}")
    if isinstance(generations, bool) or not isinstance(generations, int) or generations < 1:
        raise ValueError(f"generations must be an int >= 1, not {generations!r}")
    from .assess import _check_timeout
    unit_timeout = _check_timeout(unit_timeout)
    specs = [_resolved(s) for s in specs]
    if not specs:
        raise ValueError("no runs to sweep")
    names = [s.name for s in specs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"run names given twice: {', '.join(twice)}")
    if address is not None and backend != "ray":
        raise ValueError("an address is for the ray backend")
    if backend == "ray":
        _ray_available()
    if root.exists() and not root.is_dir():
        raise SweepError(f"{root}: not a directory")
    data = _read_sweep(root) if root.exists() else None
    records = [_record(s) for s in specs]
    if data is None:
        if root.exists() and any(p for p in root.iterdir() if p.name in names):
            raise SweepError(f"{root}: holds run directories but no {SWEEP_FILE}; give a new "
                             "root")
        data = {"format": FORMAT, "specs": records, "failed": {}}
    else:
        data["specs"] = _merge(root, data["specs"], records)
    data["texts"] = {**data.get("texts", {}),
                     **{_sha(t): t for s in specs
                        for _, t in (*s.sources, *([s.ltm] if s.ltm else []))}}
    data["generations"] = generations
    root.mkdir(parents=True, exist_ok=True)
    lock = _lock(root)
    try:
        return _locked_sweep(root, data, specs, generations, workers, backend, address,
                             progress, unit_timeout)
    finally:
        os.close(lock)


def _lock(root: Path) -> int:
    """An fd holding the exclusive flock of the sweep root (one sweep writes a root at a
    time); SweepError when another holds it."""
    fd = os.open(root / LOCK_FILE, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise SweepError(f"{root}: the sweep is in use by another molc process") from None
    return fd


def _locked_sweep(root: Path, data: dict[str, Any], specs: Sequence[RunSpec],
                  generations: int, workers: int, backend: str, address: str | None,
                  progress: Callable[[str, int], None] | None,
                  unit_timeout: float | None) -> list[RunSummary]:
    _write_sweep(root, data)
    if backend == "ray":
        errors = _ray_sweep(root, specs, generations, workers, address, progress, unit_timeout)
    elif workers == 1 or len(specs) == 1:
        errors = {s.name: run_one(root, s, generations, progress, unit_timeout) for s in specs}
    else:
        errors = _process_sweep(root, specs, generations, workers, progress, unit_timeout)
    failed = {k: v for k, v in data.get("failed", {}).items() if k not in errors}
    failed.update({k: v for k, v in errors.items() if v is not None})
    data["failed"] = dict(sorted(failed.items()))
    _write_sweep(root, data)
    by_name = {s.name: s for s in summaries(root)}
    return [by_name[s.name] for s in specs]


def _process_sweep(root: Path, specs: Sequence[RunSpec], generations: int, workers: int,
                   progress: Callable[[str, int], None] | None,
                   unit_timeout: float | None) -> dict[str, str | None]:
    """The runs on a spawn process pool, one run per task; a run whose worker died is resumed
    on a new pool (at most :data:`ATTEMPTS` times).

    The workers report progress through a manager's queue, where each process talks over its
    own connection: a ``multiprocessing.Queue`` shares one write lock between its writers, and
    a worker killed while holding it left every later pool's workers unable to exit (a sweep
    hung once that way in the tests)."""
    context = multiprocessing.get_context("spawn")
    with context.Manager() as manager:
        return _process_runs(root, specs, generations, workers, progress, unit_timeout,
                             context, manager.Queue())


def _process_runs(root: Path, specs: Sequence[RunSpec], generations: int, workers: int,
                  progress: Callable[[str, int], None] | None, unit_timeout: float | None,
                  context: Any, q: Any) -> dict[str, str | None]:
    """:func:`_process_sweep`'s loop, given its context and progress queue."""
    def drain() -> None:
        while True:
            try:
                item = q.get()
            except (EOFError, OSError):  # the manager is gone (an interrupt): no more words
                return
            if item is None:
                return
            if progress is not None:
                progress(*item)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    errors: dict[str, str | None] = {}
    attempts = dict.fromkeys((s.name for s in specs), 0)
    try:
        while True:
            pending = [s for s in specs if s.name not in errors]
            if not pending:
                return errors
            lost = [s.name for s in pending if attempts[s.name] >= ATTEMPTS]
            if lost:
                for name in lost:
                    errors[name] = f"its worker died {ATTEMPTS} times"
                continue
            for s in pending:
                attempts[s.name] += 1
            with ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=context,
                                     initializer=_init_worker, initargs=(q,)) as pool:
                futures: dict[Future, RunSpec] = {}
                try:
                    for s in pending:
                        futures[pool.submit(_pool_run, str(root), s, generations,
                                            unit_timeout)] = s
                except BrokenProcessPool:
                    pass
                waiting = set(futures)
                try:
                    while waiting:
                        done, waiting = wait(waiting, return_when=FIRST_COMPLETED)
                        for fut in done:
                            try:
                                errors[futures[fut].name] = fut.result()
                            except BrokenProcessPool:
                                continue
                except BaseException:
                    for fut in futures:
                        fut.cancel()
                    raise
            if any(s.name not in errors for s in pending):
                log.warning("a sweep worker died: its runs are resumed on a new pool")
    finally:
        try:
            q.put(None)
        except (EOFError, OSError):
            pass
        reader.join()


def _ray_available() -> None:
    """Refuse the Ray backend where it cannot run (BackendError, one line)."""
    from .ray_pool import require_ray
    require_ray()


def _ray_task(root: str, spec: RunSpec, generations: int, q: Any,
              unit_timeout: float | None) -> str | None:
    return run_one(Path(root), spec, generations, lambda name, k: q.put_nowait((name, k)),
                   unit_timeout)


def _ray_sweep(root: Path, specs: Sequence[RunSpec], generations: int, workers: int,
               address: str | None,
               progress: Callable[[str, int], None] | None,
               unit_timeout: float | None) -> dict[str, str | None]:
    """The runs as Ray tasks (1 CPU each), at most ``workers`` at a time, on a local Ray with
    ``workers`` CPUs or the cluster at ``address`` (whose nodes must see ``root``: a shared
    file system). A task whose worker died is retried by Ray and resumes its run."""
    from .ray_pool import RayPool
    connection = RayPool(workers, address)  # starts (and at close stops) Ray as molc evolve does
    try:
        ray = connection._connect()
        from ray.exceptions import RayTaskError, WorkerCrashedError
        from ray.util.queue import Empty, Queue
        q = Queue(actor_options={"num_cpus": 0})
        task = ray.remote(num_cpus=1, max_retries=ATTEMPTS - 1)(_ray_task)
        todo = list(specs)
        running: dict[Any, RunSpec] = {}
        errors: dict[str, str | None] = {}

        def drain() -> None:
            while True:
                try:
                    item = q.get_nowait()
                except Empty:
                    return
                if progress is not None:
                    progress(*item)
        while todo or running:
            while todo and len(running) < workers:
                s = todo.pop(0)
                running[task.remote(str(root), s, generations, q, unit_timeout)] = s
            done, _ = ray.wait(list(running), num_returns=1, timeout=0.2)
            drain()
            for ref in done:
                s = running.pop(ref)
                try:
                    errors[s.name] = ray.get(ref)
                except WorkerCrashedError:
                    errors[s.name] = f"its worker died {ATTEMPTS} times"
                except RayTaskError as exc:  # a bug in molc: as on the process pool
                    cause = getattr(exc, "cause", None)
                    raise (cause if isinstance(cause, BaseException) else exc) from None
        drain()
        return errors
    finally:
        connection.close()


# ---------------------------------------------------------------- reading

def _summary(directory: Path, name: str, target: int | None) -> RunSummary:
    store = RunStore.open(directory, readonly=True)
    try:
        gens = store.generations()
        _, _, ltm = store.alive()
        n = len(gens)
        status = "finished" if target is None or n >= target else "stopped"
        return RunSummary(
            name=name, directory=directory, options=dict(store.options), generations=n,
            best_actor=gens[-1]["f_a_best"] if gens else math.nan, ltm=len(ltm),
            trials=sum(g["trials"] for g in gens), faults=sum(g["faults"] for g in gens),
            seconds=float(sum(sum(g["timings"].values()) for g in gens)), status=status)
    finally:
        store.close()


def summaries(root: Path) -> list[RunSummary]:
    """Every run of the sweep in ``root``, in its specs' order, read from the run stores
    (read-only: it may be called while the sweep runs)."""
    root = Path(root)
    data = _read_sweep(root)
    if data is None:
        raise SweepError(f"{root}: no sweep here ({SWEEP_FILE} is missing)")
    target = data.get("generations")
    failed = data.get("failed", {})
    out = []
    for rec in data["specs"]:
        name = rec["name"]
        directory = root / name
        if (directory / FILENAME).exists():
            s = _summary(directory, name, target)
        else:
            s = RunSummary(name, directory, rec["options"], 0, math.nan, 0, 0, 0, 0.0,
                           status="pending")
        if name in failed:
            s = dataclasses.replace(s, status="failed", error=failed[name])
        out.append(s)
    return out
