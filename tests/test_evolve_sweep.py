"""``molc.evolve.sweep`` and ``molc sweep`` (issue 11, item 2): grids, runs identical to
``molc evolve`` alone, resume run by run, refusals, the summary."""
from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner, Result

from molc.cli import cli
from molc.evolve.loop import Options
from molc.evolve.store import RunStore
from molc.evolve.sweep import (BackendError, RunSpec, SweepError, grid, summaries, sweep)

sys.path.insert(0, str(Path(__file__).resolve().parent))
import runs as R  # noqa: E402

ROOT = Path(__file__).parent.parent
ARM = str(ROOT / "molecules" / "arm" / "sweep.mol")
ARM_TEXT = Path(ARM).read_text("utf-8")
#: the small arm run of tests/test_evolve_loop.py, as Options and as `molc evolve` flags
BASE = Options(body="arm", seconds=0.5, actors=4, games=3, min_trials=2, max_trials=3)
SMALL = ["--body", "arm", "--seconds", "0.5", "--actors", "4", "--games", "3",
         "--min-trials", "2", "--max-trials", "3"]
#: the runs the tests compare with: three seeds of BASE with a gridded option (so that a run
#: on a pool or on Ray is seen to get it), swept once for the module by :func:`alone`
SPECS = grid(BASE, [0, 1, 2], [(ARM, ARM_TEXT)], game_fitness=["variance"])
GENERATIONS = 2


@dataclasses.dataclass(frozen=True)
class Alone:
    """SPECS swept for GENERATIONS in this process, one run after the other: the summaries,
    and the generations each run reported to ``progress``."""
    root: Path
    runs: list
    seen: dict


@pytest.fixture(scope="module")
def alone(tmp_path_factory: pytest.TempPathFactory) -> Alone:
    """The reference runs, made once: every test that compares a sweep with the runs alone
    compares with these (read-only) instead of making its own."""
    root = tmp_path_factory.mktemp("alone") / "sw"
    seen: dict[str, int] = {}
    runs = sweep(root, SPECS, GENERATIONS, progress=lambda name, k: seen.__setitem__(name, k))
    return Alone(root, runs, seen)






def _cli(*args: str) -> Result:
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_grid_is_the_cross_product_with_seeds_last() -> None:
    specs = grid(BASE, [0, 3], [(ARM, ARM_TEXT)], game_fitness=["variance", "normalised"],
                 similarity_weight=[0, 0.5])
    assert [s.name for s in specs] == [
        f"game_fitness={g},similarity_weight={w},seed={s}"
        for g in ("variance", "normalised") for w in ("0", "0.5") for s in (0, 3)]
    first = specs[0].options
    assert (first.game_fitness, first.similarity_weight, first.seed) == ("variance", 0.0, 0)
    assert isinstance(first.similarity_weight, float)  # recorded as molc evolve records 0
    assert specs[-1].options.seed == 3 and specs[-1].sources == ((ARM, ARM_TEXT),)
    assert [s.name for s in grid(BASE, range(2))] == ["seed=0", "seed=1"]
    with pytest.raises(ValueError, match="unknown grid field 'colour'.*game_fitness"):
        grid(BASE, [0], colour=["red"])
    with pytest.raises(ValueError, match="non-empty"):
        grid(BASE, [0], actors=[])
    for bad in ("", "..", "a/b", ".hidden", "sweep.json"):
        with pytest.raises(ValueError, match="path-safe"):
            RunSpec(bad, BASE)


def test_a_run_of_a_sweep_is_the_run_alone(alone: Alone, tmp_path: Path) -> None:
    solo = tmp_path / "solo"
    r = _cli("evolve", ARM, "--out", str(solo), "--generations", "2", "--seed", "1",
             "--game-fitness", "variance", "--workers", "1", *SMALL)
    assert r.exit_code == 0, r.output
    out = alone.runs
    assert [s.name for s in out] == [f"game_fitness=variance,seed={k}" for k in (0, 1, 2)]
    assert all(s.status == "finished" and s.generations == 2 and s.error is None for s in out)
    assert alone.seen == {s.name: 2 for s in out}
    assert R.identity(out[1].directory) == R.identity(solo)
    assert R.dumps(out[1].directory) == R.dumps(solo)
    assert R.identity(out[2].directory) != R.identity(solo)
    s = out[1]
    with RunStore.open(solo, readonly=True) as store:
        gens = store.generations()
        assert s.trials == sum(g["trials"] for g in gens) > 0
        assert s.best_actor == gens[-1]["f_a_best"]
        assert s.options == store.options
    assert s.seconds > 0 and s.ltm == 0
    assert summaries(alone.root) == out
    assert sweep(alone.root, SPECS[::-1], 2) == out[::-1]  # done: skipped, as given


def test_a_failed_run_is_reported_and_the_others_go_on(tmp_path: Path) -> None:
    bad = RunSpec("bad", dataclasses.replace(BASE, seed=1), (("bad.mol", "actor x {"),))
    nao_default = RunSpec("arm_without_sources", BASE)  # the packaged molecules are the NAO's
    good = RunSpec("good", BASE, ((ARM, ARM_TEXT),))
    few = RunSpec("few", dataclasses.replace(BASE, min_trials=4, max_trials=2),
                  ((ARM, ARM_TEXT),))
    out = sweep(tmp_path / "sw", [bad, nao_default, good, few], 1)
    by = {s.name: s for s in out}
    assert by["good"].status == "finished" and by["good"].generations == 1
    assert by["bad"].status == "failed" and by["bad"].error.startswith("bad.mol:1:")
    assert "\n" not in by["bad"].error
    assert by["arm_without_sources"].status == "failed"
    assert by["few"].status == "failed" and "max_trials" in by["few"].error
    assert not (tmp_path / "sw" / "few").exists()
    assert summaries(tmp_path / "sw") == out


def test_a_changed_spec_is_refused(tmp_path: Path) -> None:
    root = tmp_path / "sw"
    specs = grid(BASE, [0], [(ARM, ARM_TEXT)])
    sweep(root, specs, 1)
    before = (root / "sweep.json").read_bytes()
    changed = [dataclasses.replace(specs[0], options=dataclasses.replace(BASE, seconds=1.0))]
    with pytest.raises(SweepError, match=r"run seed=0 differs.*`seconds` is 0\.5 in the sweep, "
                                         r"1\.0 here"):
        sweep(root, changed, 2)
    grown = grid(BASE, [0, 1], [(ARM, ARM_TEXT)])
    with pytest.raises(SweepError, match="run seed=0 differs"):  # a new run beside a changed one
        sweep(root, [changed[0], grown[1]], 2)
    other_text = [RunSpec("seed=0", BASE, ((ARM, ARM_TEXT + "\n# changed\n"),))]
    with pytest.raises(SweepError, match="sources"):
        sweep(root, other_text, 2)
    assert (root / "sweep.json").read_bytes() == before
    assert summaries(root)[0].generations == 1
    # more seeds: the new run is added, the old one left as it is (not given here)
    assert [s.name for s in sweep(root, grown[1:], 1)] == ["seed=1"]
    assert [(s.name, s.generations) for s in summaries(root)] == [("seed=0", 1), ("seed=1", 1)]


def _has_ray() -> bool:
    import importlib.util
    return importlib.util.find_spec("ray") is not None


@pytest.mark.skipif(_has_ray(), reason="Ray is installed: the refusal is for where it is not")
def test_ray_without_the_backend_is_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(BackendError, match=r'pip install "molc\[ray\]"'):
        sweep(tmp_path / "sw", grid(BASE, [0], [(ARM, ARM_TEXT)]), 1, backend="ray")
    assert not (tmp_path / "sw").exists()


@pytest.mark.slow
def test_runs_on_a_process_pool_are_the_runs_alone(alone: Alone, tmp_path: Path) -> None:
    seen: dict[str, int] = {}
    pooled = sweep(tmp_path / "pool", SPECS, 2, workers=2,
                   progress=lambda name, k: seen.__setitem__(name, max(k, seen.get(name, 0))))
    assert seen == {s.name: 2 for s in SPECS}
    for a, p in zip(alone.runs, pooled):
        assert (a.name, a.generations, a.trials, a.best_actor) == \
            (p.name, p.generations, p.trials, p.best_actor)
        assert R.identity(a.directory) == R.identity(p.directory)
    assert all(math.isfinite(s.best_actor) for s in pooled)
    assert json.loads((tmp_path / "pool" / "sweep.json").read_text())["generations"] == 2


def test_an_interrupted_sweep_resumes_run_by_run(alone: Alone, tmp_path: Path) -> None:
    def stop_in_the_second_run(name: str, k: int) -> None:
        if (name, k) == (SPECS[1].name, 1):  # seed 0 done, seed 1 has one of two, seed 2 none
            raise KeyboardInterrupt

    root = tmp_path / "parts"
    with pytest.raises(KeyboardInterrupt):
        sweep(root, SPECS, 2, progress=stop_in_the_second_run)
    assert [(s.status, s.generations) for s in summaries(root)] == \
        [("finished", 2), ("stopped", 1), ("pending", 0)]
    with RunStore.open(root / SPECS[0].name, readonly=True) as store:
        sessions = len(store.sessions())
    r = _cli("sweep", "--resume", str(root), "--generations", "2", "--workers", "1", "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["ok"] and [x["status"] for x in out["runs"]] == ["finished"] * 3
    for a, b in zip(alone.runs, summaries(root)):
        assert R.identity(a.directory) == R.identity(b.directory)
    with RunStore.open(root / SPECS[0].name, readonly=True) as store:
        assert len(store.sessions()) == sessions  # a finished run is skipped, not reopened


def test_cli_sweep_runs_a_grid_and_summarises(tmp_path: Path) -> None:
    root = tmp_path / "sw"
    r = _cli("sweep", ARM, *SMALL, "--out", str(root), "--seeds", "0,3", "--grid",
             "similarity_weight=0,0.5", "--generations", "1", "--workers", "1", "--json")
    assert r.exit_code == 0, r.output
    runs = json.loads(r.stdout)["runs"]
    assert [x["name"] for x in runs] == [f"similarity_weight={w},seed={s}"
                                         for w in ("0", "0.5") for s in (0, 3)]
    assert runs[0]["options"]["similarity_weight"] == 0.0
    assert runs[0]["options"]["sources"] == [ARM] and runs[0]["options"]["actors"] == 4
    assert all(x["generations"] == 1 and x["trials"] > 0 for x in runs)
    r = _cli("sweep", "--summary", str(root))
    assert r.exit_code == 0 and r.stdout.count("finished") == 4 and "seed=3" in r.stdout
    r = _cli("sweep", "--summary", str(root), "--json")
    assert json.loads(r.stdout)["runs"] == runs
    # the same grid on the same root resumes it; more seeds add runs, and the runs already
    # there are left as they were; a run of a known name with other options is refused
    stores = {x["name"]: R.identity(root / x["name"]) for x in runs}
    r = _cli("sweep", ARM, *SMALL, "--out", str(root), "--seeds", "0,3", "--grid",
             "similarity_weight=0,0.5", "--generations", "1", "--workers", "1")
    assert r.exit_code == 0, r.output
    r = _cli("sweep", ARM, *SMALL, "--out", str(root), "--seeds", "0,3,5", "--grid",
             "similarity_weight=0,0.5", "--generations", "1", "--workers", "1", "--json")
    assert r.exit_code == 0, r.output
    grown = json.loads(r.stdout)["runs"]
    assert len(grown) == 6 and {x["name"] for x in runs} < {x["name"] for x in grown}
    assert all(R.identity(root / name) == b for name, b in stores.items())
    r = _cli("sweep", "--summary", str(root), "--json")
    assert len(json.loads(r.stdout)["runs"]) == 6
    r = _cli("sweep", ARM, *SMALL, "--out", str(root), "--seeds", "0", "--grid",
             "similarity_weight=0,0.5", "--generations", "1", "--workers", "1",
             "--actors", "5")
    assert r.exit_code == 2 and "differs from the one the sweep was made with" in r.output


def test_cli_sweep_exits_1_when_a_run_fails(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mol"
    bad.write_text("actor x {\n")
    r = _cli("sweep", str(bad), "--body", "arm", "--out", str(tmp_path / "sw"),
             "--generations", "1", "--workers", "1", "--json")
    assert r.exit_code == 1
    (run,) = json.loads(r.stdout)["runs"]
    assert run["status"] == "failed" and run["error"].startswith(f"{bad}:1:")
    r = _cli("sweep", "--summary", str(tmp_path / "sw"))
    assert r.exit_code == 1 and "failed" in r.stdout and f"run seed=0 failed: {bad}:1:" in r.stderr


@pytest.mark.parametrize("args, message", [
    (["--grid", "colour=red"], "the fields: a_rate, actors, body"),
    (["--grid", "actors"], "FIELD=V1,V2"),
    (["--grid", "seed=1,2"], "use --seeds"),
    (["--grid", "actors=4,x"], "actors='x'"),
    (["--grid", "actors=0"], "actors='0'"),
    (["--grid", "game_fitness=best"], "'best' is not one of 'variance'"),
    (["--grid", "seconds=nan"], "not a finite number"),
    (["--grid", "body=legs"], "legs"),
    (["--grid", "actors=4", "--grid", "actors=5"], "actors is given twice"),
    (["--grid", "actors=4,4"], "gives a value twice"),
    (["--grid", "seconds=0.5,1", "--seconds", "2"], "--seconds given both"),
    (["--seeds", "a-b"], "give seeds as 0-9"),
    (["--seeds", "5-2"], "LOW-HIGH"),
    (["--seeds", "1,1"], "a seed twice"),
    (["--address", "auto"], "--address is for --backend ray"),
])
def test_cli_sweep_usage_errors(tmp_path: Path, args: list[str], message: str) -> None:
    r = _cli("sweep", ARM, "--body", "arm", "--out", str(tmp_path / "sw"), *args)
    assert r.exit_code == 2, r.output
    assert message in r.output
    assert not (tmp_path / "sw").exists()


def test_cli_sweep_resume_and_summary_refusals(tmp_path: Path) -> None:
    r = _cli("sweep", "--resume", str(tmp_path / "none"))
    assert r.exit_code == 2 and "no sweep here" in r.output
    r = _cli("sweep", "--summary", str(tmp_path / "none"))
    assert r.exit_code == 2 and "no sweep here" in r.output
    r = _cli("sweep", "--resume", str(tmp_path), "--actors", "4")
    assert r.exit_code == 2 and "--actors cannot be given with it" in r.output
    r = _cli("sweep", ARM, "--summary", str(tmp_path))
    assert r.exit_code == 2 and "FILES cannot be given with it" in r.output
    r = _cli("sweep", "--body", "arm", "--out", str(tmp_path / "sw"))
    assert r.exit_code == 2 and "give innate molecules" in r.output


@pytest.mark.slow
def test_a_worker_killed_mid_run_costs_only_time(alone: Alone, tmp_path: Path) -> None:
    import multiprocessing
    import os
    import signal
    killed: list[int] = []

    def kill_a_worker(name: str, k: int) -> None:
        if k == 1 and not killed:
            (child, *_) = [c for c in multiprocessing.active_children()
                           if "Manager" not in c.name]  # a pool worker, not the sweep's manager
            killed.append(child.pid)
            os.kill(child.pid, signal.SIGKILL)
    pooled = sweep(tmp_path / "pool", SPECS[:2], 2, workers=2, progress=kill_a_worker)
    assert killed
    for a, p in zip(alone.runs, pooled):
        assert p.status == "finished"
        assert R.identity(a.directory) == R.identity(p.directory)


@pytest.mark.slow
def test_a_sweep_killed_with_kill_9_resumes_exactly(tmp_path: Path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time
    # two runs of three generations on two workers, killed once two generations are written
    # (three, not GENERATIONS: two left per run is time enough to kill it on a loaded machine)
    args = [ARM, *SMALL, "--seeds", "0-1", "--generations", "3", "--workers", "2"]
    whole = sweep(tmp_path / "whole", grid(BASE, [0, 1], [(ARM, ARM_TEXT)]), 3)  # here
    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "molc", "sweep", *args, "--out",
                             str(killed)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if (killed / "sweep.json").exists() and \
                    sum(s.generations for s in summaries(killed)) >= 2:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the sweep ended before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, mid-generation
        proc.wait()
        while not _group_gone(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.02)  # a killed worker holds its run's lock until it has exited
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert sum(s.generations for s in summaries(killed)) < 6
    r = _cli("sweep", "--resume", str(killed), "--generations", "3",
             "--workers", "1")  # here: the workers change no result (the pool test)
    assert r.exit_code == 0, r.output
    assert [s.name for s in summaries(killed)] == [s.name for s in whole]
    for a, b in zip(whole, summaries(killed)):
        assert R.identity(a.directory) == R.identity(b.directory)
        assert R.dumps(a.directory) == R.dumps(b.directory)


def _group_gone(pgid: int) -> bool:
    """Whether every process of the process group ``pgid`` has exited (Linux ``/proc``; a
    zombie holds no file locks)."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, _, group = stat.read_text().rsplit(")", 1)[1].split()[:3]
        except (OSError, IndexError):
            continue
        if int(group) == pgid and state != "Z":
            return False
    return True


LTM_TEXT = """language 1

game elbow_kept {
  atom moved = accumulate(op=path) {
    in x <- sense/Elbow
    out value -> elbow_kept/path
  }
  fitness max <- elbow_kept/path
}
"""


def test_a_run_with_an_ltm_file_is_the_run_alone(tmp_path: Path) -> None:
    ltm = tmp_path / "ltm.mol"
    ltm.write_text(LTM_TEXT)
    alone = tmp_path / "alone"
    r = _cli("evolve", ARM, "--out", str(alone), "--generations", "1", "--seed", "2",
             "--workers", "1", "--ltm", str(ltm), *SMALL)
    assert r.exit_code == 0, r.output
    spec = RunSpec("kept", dataclasses.replace(BASE, seed=2), ((ARM, ARM_TEXT),),
                   (str(ltm), LTM_TEXT))
    (s,) = sweep(tmp_path / "sw", [spec], 1)
    assert s.status == "finished" and s.ltm == 1 and s.options["ltm"] == str(ltm)
    assert R.identity(s.directory) == R.identity(alone)


@pytest.mark.slow
def test_a_unit_timeout_reaches_every_run(tmp_path: Path) -> None:
    # 600 s trials: no unit can come back before the pool's first look at the clock (a unit of
    # a short arm trial takes milliseconds and may, and then counts as finished)
    specs = grid(dataclasses.replace(BASE, actors=3, games=2, seconds=600.0), [0],
                 [(ARM, ARM_TEXT)])
    (s,) = sweep(tmp_path / "sw", specs, 1, unit_timeout=0.001)
    assert s.status == "finished" and s.trials == 0 and s.faults == 3  # every unit late
    with pytest.raises(ValueError, match="unit_timeout"):
        sweep(tmp_path / "other", specs, 1, unit_timeout=0)
