"""The Ray backend of ``molc evolve`` (issue 11, items 1 and 3): the same results as the process
pool and as one worker, a Ray worker killed mid-generation changes nothing, a unit over its
wall-time limit is a fault and the run goes on (on both backends), and without Ray a one-line
usage error. On the planar arm, on a local Ray with 2 CPUs started once for the module."""
from __future__ import annotations

import logging
import os
import signal
import sys
import threading
from pathlib import Path

import pytest

from molc.evolve import assess as A
from molc.evolve import loop
from molc.evolve.store import RunStore

sys.path.insert(0, str(Path(__file__).resolve().parent))
import runs as R  # noqa: E402

ROOT = Path(__file__).parent.parent
ARM = str(ROOT / "molecules" / "arm" / "sweep.mol")
#: a small run on the arm: 8 actors (8 units), 3 games, 0.5 s trials
RUN = ["--body", "arm", "--seconds", "0.5", "--games", "3", "--seed", "7"]


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray with 2 CPUs for the module's tests (the pools use it and leave it running)."""
    ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install \"molc[ray]\"")
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
             logging_level=logging.WARNING)
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def one(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict[str, bytes]]:
    """RUN for 2 generations on one worker (in this process), made once for the module: the
    store as text and the dumps that every other backend must give."""
    out = tmp_path_factory.mktemp("one") / "run"
    r = R.evolve(ARM, "--out", str(out), "--generations", "2", *RUN, "--workers", "1")
    assert r.exit_code == 0, r.output
    return R.identity(out), R.dumps(out)


def _start(directory: Path, **options) -> RunStore:
    """RUN (with ``options`` changed) started as `molc evolve` starts it."""
    opts = loop.Options(**{"body": "arm", "seconds": 0.5, "games": 3, "seed": 7,
                           "sources": (ARM,), **options})
    return loop.start(directory, opts, [(ARM, Path(ARM).read_bytes())])


def _population(store: RunStore) -> tuple[str, loop.Options, list]:
    """A started run's population text, options and units (the store closed)."""
    from molc.dsl.parser import parse
    try:
        text, options = store.population_text(), loop.Options.from_json(store.options)
    finally:
        store.close()
    registry, spec, _ = loop._env("arm")
    return text, options, A.units(parse(text, "<population>"), registry, spec)


def test_without_ray_the_backend_is_a_one_line_usage_error(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails, as where it is absent
    out = tmp_path / "run"
    r = R.evolve(ARM, "--out", str(out), "--backend", "ray", *RUN)
    assert r.exit_code == 2
    assert 'pip install "molc[ray]"' in r.output and "Traceback" not in r.output
    assert len([line for line in r.output.splitlines() if line.startswith("Error")]) == 1
    assert not out.exists()  # refused before the run was made
    from molc.evolve.ray_pool import RayPool
    with pytest.raises(A.BackendError, match=r'pip install "molc\[ray\]"'):
        RayPool(2)
    with pytest.raises(A.BackendError, match="needs Ray"):
        A.make_pool("ray", 2)


def test_backend_choices_are_checked(tmp_path: Path) -> None:
    assert isinstance(A.make_pool("process", 1), A.InProcess)  # one worker, no limit: here
    with A.make_pool("process", 1, unit_timeout=5) as pool:  # a limit needs a process
        assert isinstance(pool, A.Pool) and pool.unit_timeout == 5.0
    with pytest.raises(A.BackendError, match="unknown backend"):
        A.make_pool("dask", 2)
    with pytest.raises(A.BackendError, match="ray backend"):
        A.make_pool("process", 2, address="auto")
    for bad in (0, -1.0, float("nan"), float("inf"), True, "5"):
        with pytest.raises(ValueError, match="unit_timeout"):
            A.Pool(2, unit_timeout=bad)
    r = R.evolve(ARM, "--out", str(tmp_path / "run"), "--address", "auto", *RUN)
    assert r.exit_code == 2 and "--address is for --backend ray" in r.output
    r = R.evolve(ARM, "--out", str(tmp_path / "run"), "--unit-timeout", "0", *RUN)
    assert r.exit_code == 2 and not (tmp_path / "run").exists()
    from molc.evolve.ray_pool import check_address  # needs no Ray
    with pytest.raises(A.BackendError, match="auto or HOST:PORT"):
        check_address("nonsense")
    with pytest.raises(A.BackendError, match="cannot connect to the Ray cluster at 127.0.0.1:1"):
        check_address("127.0.0.1:1")  # nothing listens on port 1
    check_address("auto")  # Ray's to find


@pytest.mark.slow
def test_ray_gives_the_results_of_the_process_pool_and_of_one_worker(local_ray, one,
                                                                    tmp_path: Path) -> None:
    on_ray = tmp_path / "ray"
    r = R.evolve(ARM, "--out", str(on_ray), "--generations", "2", *RUN, "--workers", "2",
                 "--backend", "ray")
    assert r.exit_code == 0, r.output
    assert (R.identity(on_ray), R.dumps(on_ray)) == one
    # the backend is an execution setting: a run of the process pool (its first generation,
    # so the pool's results are one worker's too) resumed on Ray continues it exactly
    part = tmp_path / "part"
    assert R.evolve(ARM, "--out", str(part), "--generations", "1", *RUN, "--workers", "2")\
        .exit_code == 0
    r = R.evolve("--resume", str(part), "--generations", "2", "--backend", "ray",
                "--workers", "2", "--unit-timeout", "600")
    assert r.exit_code == 0, r.output
    assert (R.identity(part), R.dumps(part)) == one


@pytest.mark.slow
def test_a_ray_worker_killed_mid_generation_changes_nothing(local_ray, tmp_path: Path,
                                                            caplog) -> None:
    from molc.evolve.ray_pool import RayPool
    store = _start(tmp_path / "hit")
    run = loop.Evolution(store, workers=2, backend="ray")
    killed: list[int] = []
    try:
        assert isinstance(run.pool, RayPool)
        run.step()
        while len(run.pool.pids) < 2 and run.next < 8:  # Ray may start the second actor late
            run.step()
        before = set(run.pool.pids)
        target = run.next  # the first generation with both actors started

        def kill_one(n: int) -> None:  # once a unit of that generation came back, one dies
            if run.next == target and not killed:
                killed.append(run.pool.pids[0])
                os.kill(killed[0], signal.SIGKILL)

        with caplog.at_level(logging.WARNING, logger="molc.evolve.ray_pool"):
            run.step(kill_one)
        after = set(run.pool.pids)
        generations = run.next
    finally:
        run.close()
        store.close()
    assert len(before) == 2, "the second Ray actor never started"
    assert killed and killed[0] in before and killed[0] not in after
    assert before - set(killed) <= after  # only the dead one replaced
    assert "a Ray worker died under unit" in caplog.text
    _start(tmp_path / "calm").close()  # the same run, undisturbed, in this process
    loop.evolve(tmp_path / "calm", generations, workers=1)
    assert R.identity(tmp_path / "hit") == R.identity(tmp_path / "calm")


@pytest.mark.slow
def test_ray_workers_that_keep_dying_end_in_an_assess_error(local_ray, tmp_path: Path,
                                                            monkeypatch) -> None:
    import threading
    from molc.evolve import ray_pool
    from molc.evolve.ray_pool import RayPool
    monkeypatch.setattr(ray_pool, "ATTEMPTS", 2)  # each attempt starts an actor: two suffice
    text, options, units = _population(_start(tmp_path / "run", actors=1, seconds=3600))
    # (hour-long trials: a unit that cannot end first)
    stop = threading.Event()
    with RayPool(1) as pool:
        def killer() -> None:  # every actor dies as soon as it has started
            while not stop.is_set():
                for pid in pool.pids:
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                stop.wait(0.01)

        thread = threading.Thread(target=killer)
        thread.start()
        try:
            with pytest.raises(A.AssessError, match="died 2 times"):
                pool.assess(text, units, {}, options.settings(), 1)
        finally:
            stop.set()
            thread.join()


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["process", "ray"])
def test_a_unit_over_its_time_limit_is_a_fault_and_the_run_goes_on(request, tmp_path: Path,
                                                                   backend: str) -> None:
    if backend == "ray":  # the process pool's limit is tested without Ray too
        request.getfixturevalue("local_ray")
    # hour-long trials: no unit can end in 1 s, so every one is cancelled, on either backend
    out = tmp_path / backend
    r = R.evolve(ARM, "--out", str(out), "--generations", "2", "--body", "arm", "--seconds",
                "3600", "--actors", "2", "--games", "2", "--workers", "2", "--backend", backend,
                "--unit-timeout", "1")
    assert r.exit_code == 0, r.output
    store = RunStore.open(out, readonly=True)
    try:
        assert store.last_generation() == 1
        for g in (0, 1):  # every actor of the generation, one fault each, no trials
            faults = store.faults(g)
            assert sorted(f["molecule"] for f in faults) == sorted(store.members(g)[0])
            assert not store.trials(g)
            for f in faults:
                assert f["message"].startswith("unit ")
                assert f["message"].endswith(" exceeded its wall-time limit of 1 s")
    finally:
        store.close()


@pytest.mark.slow
def test_an_actor_killed_with_units_queued_loses_none_and_charges_only_the_running_one(
        local_ray, tmp_path: Path, monkeypatch, caplog) -> None:
    """Up to DEPTH units are in flight on an actor; when it dies, the one it was running is
    charged an attempt and the ones queued behind it are not. With 2 attempts, one actor
    and 3 units in flight, killed twice (after the 1st and 2nd results): the unit queued at
    the first death runs at the second one; were it charged there too, it would be out of
    attempts."""
    import pickle
    from molc.evolve import ray_pool
    text, options, units = _population(_start(tmp_path / "run"))
    assert len(units) >= 5
    calm = A.assess(text, units, {}, options.settings(), 1)
    monkeypatch.setattr(ray_pool, "ATTEMPTS", 2)
    killed: list[int] = []
    with ray_pool.RayPool(1) as pool:
        pool.DEPTH = 3

        def kill(n: int) -> None:  # after each of the first two results, the actor dies
            if len(killed) < 2 and pool.pids and pool.pids[0] not in killed:
                killed.append(pool.pids[0])
                os.kill(killed[-1], signal.SIGKILL)

        with caplog.at_level(logging.WARNING, logger="molc.evolve.ray_pool"):
            hit = pool.assess(text, units, {}, options.settings(), 1, progress=kill)
        # what each unit cost its actor, per molecule: the next call's order (not its results)
        assert set(pool.costs.last) == {m for u in units for m in u.molecules}
        assert all(c > 0 for c in pool.costs.last.values())
    assert len(killed) == 2 and caplog.text.count("a Ray worker died under unit") == 2
    assert pickle.dumps(hit) == pickle.dumps(calm)


@pytest.mark.slow
def test_sweep_runs_as_ray_tasks_are_the_runs_alone(local_ray, tmp_path: Path) -> None:
    """`molc.evolve.sweep` with ``backend="ray"`` (on this module's Ray), also when the Ray
    worker of a run is killed mid-run: Ray runs its task again, which resumes the run from its
    store."""
    from molc.evolve.sweep import RunSpec, grid, sweep
    base = loop.Options(body="arm", seconds=0.5, actors=4, games=3, min_trials=2, max_trials=3)
    text = Path(ARM).read_text("utf-8")
    specs = grid(base, [0, 1], [(ARM, text)])
    bad = RunSpec("bad", base, (("bad.mol", "actor x {"),))
    alone = sweep(tmp_path / "alone", specs, 3)
    seen: dict[str, int] = {}
    killed: list[int] = []
    stop = threading.Event()
    run0 = tmp_path / "ray" / "seed=0"

    def kill_the_writer_of_seed_0() -> None:
        """Polls (every 5 ms, not on the sweep's progress, which comes up to 0.2 s late: a run
        of 3 short generations could end before it) for seed 0's first committed generation
        while its run still holds the writer's lock, and kills the lock's holder."""
        while not stop.wait(0.005):
            if (run0 / "population" / "gen-0000.mol").exists():
                pid = _writer(run0 / "run.sqlite")
                if pid is not None and pid != os.getpid():
                    killed.append(pid)
                    os.kill(pid, signal.SIGKILL)
                    return

    def note(name: str, k: int) -> None:
        seen[name] = max(k, seen.get(name, 0))
    killer = threading.Thread(target=kill_the_writer_of_seed_0, daemon=True)
    killer.start()
    try:
        on_ray = sweep(tmp_path / "ray", [*specs, bad], 3, workers=2, backend="ray",
                       progress=note)
    finally:
        stop.set()
        killer.join()
    assert killed, "the run ended before its worker could be killed"
    assert seen == {s.name: 3 for s in specs}
    assert on_ray[-1].status == "failed" and on_ray[-1].error.startswith("bad.mol:1:")
    for a, r in zip(alone, on_ray):
        assert r.status == "finished"
        assert R.identity(a.directory) == R.identity(r.directory)


def _writer(path: Path) -> int | None:
    """The process holding the writer's flock on a run store (Linux ``/proc/locks``)."""
    st = os.stat(path)
    where = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    for line in Path("/proc/locks").read_text().splitlines():
        f = line.split()
        if len(f) >= 6 and f[1] == "FLOCK" and f[3] == "WRITE" and f[5] == where:
            return int(f[4])
    return None
