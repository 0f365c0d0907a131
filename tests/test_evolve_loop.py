"""The generation loop and ``molc evolve`` (issue 10): runs on the planar arm, exact resume after
a stop at any moment, the same results whatever the number of workers, refusals."""
from __future__ import annotations

import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from molc.evolve.store import RunStore

sys.path.insert(0, str(Path(__file__).resolve().parent))
import runs as R  # noqa: E402

ROOT = Path(__file__).parent.parent
ARM = str(ROOT / "molecules" / "arm" / "sweep.mol")
#: a small, fast run on the arm: 4 actors, 3 games, 0.5 s trials, in-process
SMALL = ["--body", "arm", "--seconds", "0.5", "--actors", "4", "--games", "3",
         "--min-trials", "2", "--max-trials", "3", "--workers", "1"]








def test_a_run_leaves_a_store_and_dumps(tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = R.evolve(ARM, "--out", str(out), "--generations", "3", "--seed", "1", *SMALL)
    assert r.exit_code == 0, r.output
    assert r.output.count("generation ") == 3
    store = RunStore.open(out)
    try:
        assert store.last_generation() == 2
        actors, games, _ = store.alive()
        assert len(actors) == 4 and len(games) == 3
        # the reflexes are still there
        names = {store.molecule(i)["name"] for i in (*actors, *games)}
        assert {"sweep", "hand_motion"} <= names
    finally:
        store.close()
    from molc.api import check_source
    for path in (out / "population").glob("*.mol"):
        diags, _ = check_source(path.read_bytes(), str(path), body="arm")
        assert not [d for d in diags if d.is_error], path


def test_resume_continues_exactly(tmp_path: Path) -> None:
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    assert R.evolve(ARM, "--out", str(whole), "--generations", "4", "--seed", "2",
                   *SMALL).exit_code == 0
    assert R.evolve(ARM, "--out", str(parts), "--generations", "2", "--seed", "2",
                   *SMALL).exit_code == 0
    r = R.evolve("--resume", str(parts), "--generations", "4", "--workers", "1")
    assert r.exit_code == 0, r.output
    assert R.identity(parts) == R.identity(whole)
    assert R.dumps(parts) == R.dumps(whole)


def test_resume_refuses_run_options(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert R.evolve(ARM, "--out", str(out), "--generations", "1", *SMALL).exit_code == 0
    r = R.evolve("--resume", str(out), "--generations", "2", "--seed", "5")
    assert r.exit_code == 2 and "--seed" in r.output


def test_out_must_be_new(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    r = R.evolve(ARM, "--out", str(out), "--generations", "1", *SMALL)
    assert r.exit_code == 2
    assert (out / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_bad_input_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mol"
    bad.write_text("actor a {\n  atom x = hill_climbr() {}\n}\n")
    r = R.evolve(str(bad), "--out", str(tmp_path / "run"), *SMALL)
    assert r.exit_code == 1 and "E0101" in r.output
    assert not (tmp_path / "run").exists()
    r = R.evolve(str(tmp_path / "missing.mol"), "--out", str(tmp_path / "run2"), *SMALL)
    assert r.exit_code == 2 and "Traceback" not in r.output


@pytest.mark.slow
def test_workers_do_not_change_the_result(tmp_path: Path) -> None:
    seen = []
    for workers in (1, 2, 3):
        out = tmp_path / f"w{workers}"
        args = SMALL[:-2] + ["--workers", str(workers)]  # SMALL ends with --workers 1
        r = R.evolve(ARM, "--out", str(out), "--generations", "3", "--seed", "3", *args)
        assert r.exit_code == 0, r.output
        seen.append((R.identity(out), R.dumps(out)))
    assert seen[0] == seen[1] == seen[2]


def _generations(directory: Path) -> int:
    try:
        con = sqlite3.connect(f"file:{directory / 'run.sqlite'}?mode=ro", uri=True, timeout=5)
        try:
            return con.execute("SELECT COUNT(*) FROM generations").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


@pytest.mark.slow
def test_kill_9_in_a_generation_loses_only_it(tmp_path: Path) -> None:
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    args = ["--generations", "5", "--seed", "4", *SMALL]
    assert R.evolve(ARM, "--out", str(whole), *args).exit_code == 0
    proc = subprocess.Popen([sys.executable, "-m", "molc", "evolve", ARM, "--out", str(killed),
                             *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while _generations(killed) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)  # in generation 2 (or 3): mid-generation
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert 2 <= _generations(killed) < 5
    r = R.evolve("--resume", str(killed), "--generations", "5", "--workers", "1")
    assert r.exit_code == 0, r.output
    assert R.identity(killed) == R.identity(whole)
    assert R.dumps(killed) == R.dumps(whole)


def test_ltm_is_immutable_penalises_and_travels(tmp_path: Path) -> None:
    """With fixation 1 the best non-reflex actor and game of every generation move to LTM:
    they stay in every later population as they were (text and learned state), molecules
    like them pay a penalty, and the exported ltm.mol seeds another run."""
    out = tmp_path / "run"
    r = R.evolve(ARM, "--out", str(out), "--generations", "4", "--seed", "6", "--fixation", "1",
                *SMALL)
    assert r.exit_code == 0, r.output
    store = RunStore.open(out)
    try:
        moved = [(g, i) for g, i in store.transfers() if g >= 0]
        assert moved
        for g, mid in moved:
            text = store.molecule(mid)
            assert store.state_generation(mid) in (None, g)  # frozen at its transfer
            for later in range(g + 1, store.last_generation() + 1):
                assert mid in store.members(later)[2]
                population = store.population_text(later)
                from molc.dsl.parser import parse
                mol = next(m for m in parse(population).molecules if m.name == text["name"])
                assert "frozen" in mol.tags
        penalties = [p for g in range(1, store.last_generation() + 1)
                     for _, (_, p) in store.fitness(g)["actors"].items()]
        assert any(p > 0 for p in penalties)
    finally:
        store.close()
    ltm = out / "ltm.mol"
    assert "frozen" in ltm.read_text()
    again = tmp_path / "again"
    r = R.evolve(ARM, "--out", str(again), "--generations", "1", "--ltm", str(ltm), *SMALL)
    assert r.exit_code == 0, r.output
    store = RunStore.open(again)
    try:
        assert len(store.members(0)[2]) == len(moved)
    finally:
        store.close()


def test_a_faulty_atom_is_recorded_and_the_run_goes_on(tmp_path: Path) -> None:
    src = tmp_path / "faulty.mol"
    src.write_text(Path(ARM).read_text() + """
# an actor whose atom `g` doubles a vector every tick: faulted by the width cap
actor boom {
  atom go = expr t {
    in t <- sense/time
    out value -> boom/t
  }
  atom g = expr [b, b] {
    in a <- boom/t
    in b <- boom/g
    out value -> boom/g
  }
  atom drive = motor(joints=[Pan]) {
    in command <- boom/t
  }
}
""")
    out = tmp_path / "run"
    r = R.evolve(str(src), "--out", str(out), "--generations", "2", *SMALL)
    assert r.exit_code == 0, r.output
    store = RunStore.open(out)
    try:
        assert store.last_generation() == 1
        faults = store.faults()
        assert faults and all(f["molecule"] for f in faults)
    finally:
        store.close()


def test_fixed_games_leave_the_innate_games_alone(tmp_path: Path) -> None:
    """--fixed-games (issue 12's control without game evolution): the game population is the
    innate games in every generation (no filling, removal, offspring or move to LTM), they
    still credit the actors, the actors still evolve, and the option is stored with the run."""
    out = tmp_path / "fixed"
    r = R.evolve(ARM, "--out", str(out), "--generations", "4", "--seed", "3", "--fixation", "1",
                "--fixed-games", *SMALL)
    assert r.exit_code == 0, r.output
    store = RunStore.open(out)
    try:
        assert store.options["evolve_games"] is False
        innate = [i for i in store.members(0)[1]]
        assert sorted(store.molecule(i)["name"] for i in innate) == ["elbow_motion",
                                                                     "hand_motion"]
        born = set()
        for g in range(4):
            actors, games, ltm = store.members(g)
            assert games == innate
            assert not [i for i in ltm if store.molecule(i)["kind"] == "game"]
            credited = {c[1] for c in store.cells(g)}
            assert set(innate) <= credited
            born |= {i for i in actors if store.molecule(i)["born"] == g and g > 0}
        assert born  # the actors still vary
        assert all(store.molecule(i)["kind"] == "actor" for _, i in store.transfers())
    finally:
        store.close()
    # the same run with games evolving fills and varies the game population
    on = tmp_path / "on"
    assert R.evolve(ARM, "--out", str(on), "--generations", "2", "--seed", "3",
                   *SMALL).exit_code == 0
    store = RunStore.open(on)
    try:
        assert store.options["evolve_games"] is True
        assert len(store.members(0)[1]) == 3
    finally:
        store.close()
