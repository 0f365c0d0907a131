"""``molc report`` and ``molc lineage`` (issue 10, item 10) on a small run written through the
store's interface: the table's numbers, the families, LTM growth, the lineage of the
survivors, the plots (valid PNGs with content) and the errors."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import molc.evolve.store as store_mod
from molc.cli import cli  # noqa: E402
from molc.evolve import report as R  # noqa: E402

Born, Generation, RunStore = store_mod.Born, store_mod.Generation, store_mod.RunStore
PNG = b"\x89PNG\r\n\x1a\n"


def _born(mid: str, kind: str, gen: int, parents=(), op=None, change=None, reflex=False):
    name = mid.rsplit("-", 1)[0]
    return Born(mid, kind, name, f"{kind} {name} {{}}\n", tuple(parents), op, change, gen,
                reflex)


def _gen(n, actors, games, ltm=(), cells=(), f_a=(), f_g=(), faults=(), transfers=(),
         removed=(), born=(), trials=2):
    return Generation(n, tuple(actors), tuple(games), tuple(ltm),
                      tuple({"trial": k, "molecule": actors[0], "scores": {}, "credited": {}}
                            for k in range(trials)),
                      tuple(cells), tuple(f_a), tuple(f_g), tuple(faults), tuple(transfers),
                      tuple(removed), tuple(born), (), {"trials": trials}, {"assess": 0.5})


@pytest.fixture()
def run_dir(tmp_path: Path) -> Path:
    """Three generations: a1 is copied into a2 (gen 0), a1 dies and a2 moves to LTM (gen 1),
    a3 is a crossover of a0 and a2's line (born 2); game g1 mutates into g2 (gen 0)."""
    d = tmp_path / "run"
    initial = [_born("reach-a0", "actor", 0, reflex=True), _born("wave-a1", "actor", 0),
               _born("surprise-g0", "game", 0, reflex=True), _born("motion-g1", "game", 0)]
    store = RunStore.create(d, {"actors": 3, "games": 3}, 7, initial)
    a2 = _born("wave_d1-a2", "actor", 1, ["wave-a1"], "duplicate", "copied wave")
    g2 = _born("motion_d1-g2", "game", 1, ["motion-g1"], "gp_constant", "10 -> 12")
    store.record(_gen(
        0, ["reach-a0", "wave-a1"], ["surprise-g0", "motion-g1"],
        cells=[("reach-a0", "surprise-g0", 1.0, 0.1, 3, True),
               ("wave-a1", "surprise-g0", 3.0, 0.2, 3, True),
               ("wave-a1", "motion-g1", 0.5, 0.05, 3, False)],
        f_a=[("reach-a0", -0.25, 0.0), ("wave-a1", 0.25, 0.0)],
        f_g=[("surprise-g0", 1.0, 0.0), ("motion-g1", math.nan, 0.0)],
        faults=[{"molecule": "wave-a1", "atom": "x", "message": "boom", "tick": 3}],
        born=[a2, g2]))
    a3 = _born("reach_x2-a3", "actor", 2, ["wave_d1-a2", "reach-a0"], "crossover",
               "params from wave_d1")
    store.record(_gen(
        1, ["reach-a0", "wave-a1", "wave_d1-a2"], ["surprise-g0", "motion-g1", "motion_d1-g2"],
        cells=[("reach-a0", "surprise-g0", 2.0, 0.1, 3, True),
               ("wave-a1", "surprise-g0", 1.0, 0.1, 3, True),
               ("wave_d1-a2", "surprise-g0", 4.0, 0.1, 3, True),
               ("wave_d1-a2", "motion_d1-g2", 6.0, 0.1, 3, True),
               ("wave-a1", "motion_d1-g2", 2.0, 0.1, 3, True)],
        f_a=[("reach-a0", 0.0, 0.0), ("wave-a1", -0.5, 0.0), ("wave_d1-a2", 0.5, 0.0)],
        f_g=[("surprise-g0", 1.5, 0.0), ("motion_d1-g2", 4.0, 0.0)],
        transfers=["wave_d1-a2"], removed=["wave-a1"], born=[a3]))
    store.record(_gen(
        2, ["reach-a0", "reach_x2-a3"], ["surprise-g0", "motion-g1", "motion_d1-g2"],
        ltm=["wave_d1-a2"],
        cells=[("reach-a0", "surprise-g0", 2.5, 0.1, 3, True),
               ("reach_x2-a3", "surprise-g0", 3.5, 0.1, 3, True)],
        f_a=[("reach-a0", -0.25, 0.9), ("reach_x2-a3", 0.25, 0.2)],
        f_g=[("surprise-g0", 0.25, 0.0)]))
    store.close()
    return d


def run(*args: str):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_rows_hold_the_generations_numbers(run_dir: Path) -> None:
    with RunStore.open(run_dir) as store:
        rep = R.Report(store)
        rows = rep.rows()
        assert [(r["generation"], r["actors"], r["games"], r["ltm"], r["births"], r["deaths"],
                 r["transfers"], r["faults"], r["trials"]) for r in rows] == [
            (0, 2, 2, 0, 2, 0, 0, 1, 2), (1, 3, 3, 0, 1, 1, 1, 0, 2), (2, 2, 3, 1, 0, 0, 0, 0, 2)]
        g1 = rows[1]["per_game"]
        assert g1["surprise-g0"] == {"name": "surprise", "family": "surprise", "best": 4.0,
                                     "mean": pytest.approx(7 / 3), "f_g": 1.5}
        assert g1["motion_d1-g2"]["family"] == "motion"  # a mutant game keeps its family
        assert (g1["motion_d1-g2"]["best"], g1["motion_d1-g2"]["mean"]) == (6.0, 4.0)
        assert math.isnan(g1["motion-g1"]["best"]) and math.isnan(rows[0]["per_game"][
            "motion-g1"]["f_g"])
        assert (rows[0]["f_a_best"], rows[0]["f_a_mean"]) == (0.25, 0.0)
        assert rep.ltm_sizes() == [{"generation": 0, "actors": 0, "games": 0},
                                   {"generation": 1, "actors": 1, "games": 0},
                                   {"generation": 2, "actors": 1, "games": 0}]


def test_lineage_of_the_survivors_keeps_removed_ancestors(run_dir: Path) -> None:
    with RunStore.open(run_dir) as store:
        mols, edges = R.Report(store).lineage()
        ids = [m["id"] for m in mols]
        assert set(ids) == {"reach-a0", "wave-a1", "wave_d1-a2", "reach_x2-a3", "surprise-g0",
                            "motion-g1", "motion_d1-g2"}
        assert set(edges) == {("wave-a1", "wave_d1-a2", "duplicate"),
                              ("wave_d1-a2", "reach_x2-a3", "crossover"),
                              ("reach-a0", "reach_x2-a3", "crossover"),
                              ("motion-g1", "motion_d1-g2", "gp_constant")}
        dot = R.lineage_dot(R.Report(store))
    assert dot.count("{") == dot.count("}")
    declared = set(re.findall(r'^  "([^"]+)" \[', dot, re.M))
    for a, b in re.findall(r'^  "([^"]+)" -> "([^"]+)"', dot, re.M):
        assert a in declared and b in declared
    assert 'peripheries="2"' in dot.split('"wave_d1-a2" [')[1].split("\n")[0]  # in LTM


def test_report_cli_table_json_and_plots(run_dir: Path, tmp_path: Path) -> None:
    import imageio.v3 as iio
    out = tmp_path / "plots"
    done = run("report", str(run_dir), "--out", str(out), "--json")
    assert done.exit_code == 0, done.output
    data = json.loads(done.stdout)
    assert [r["generation"] for r in data["generations"]] == [0, 1, 2]
    assert data["alive"] == {"actors": ["reach-a0", "reach_x2-a3"],
                             "games": ["surprise-g0", "motion-g1", "motion_d1-g2"],
                             "ltm": ["wave_d1-a2"]}
    assert data["generations"][0]["per_game"]["motion-g1"]["f_g"] is None  # NaN -> null
    names = sorted(Path(p).name for p in data["plots"])
    assert names == ["actor_fitness.png", "game_fitness.png", "lineage.dot", "lineage.png",
                     "ltm.png"]
    for p in data["plots"]:
        if p.endswith(".png"):
            assert Path(p).read_bytes()[:8] == PNG
            img = np.asarray(iio.imread(p))
            assert img.shape[0] > 200 and img[..., :3].std() > 10
    text = run("report", str(run_dir), "--no-plots")
    assert text.exit_code == 0
    assert "surprise: 4 / 2.333, f_g 1.5" in text.stdout
    assert not (run_dir / "report").exists()
    assert run("report", str(run_dir)).exit_code == 0
    assert (run_dir / "report" / "lineage.png").exists()


def test_lineage_cli_by_id_prefix_and_name(run_dir: Path) -> None:
    done = run("lineage", str(run_dir), "reach_x2")
    assert done.exit_code == 0, done.output
    lines = done.stdout.splitlines()
    assert lines[0] == "reach_x2-a3: actor reach_x2, born in generation 2, alive"
    assert lines[1] == ("  gen    2  reach_x2-a3  crossover: params from wave_d1 "
                        "(parents wave_d1-a2, reach-a0)")
    assert lines[2] == "  gen    1  wave_d1-a2  duplicate: copied wave"
    assert lines[3] == "  gen    0  wave-a1  innate"
    data = json.loads(run("lineage", str(run_dir), "wave_d1", "--json").stdout)
    assert [m["id"] for m in data["ancestry"]] == ["wave_d1-a2", "wave-a1"]
    assert data["ancestry"][0]["ltm_at"] == 1
    assert "LTM" in run("lineage", str(run_dir), "wave_d1-a2").stdout.splitlines()[0]


def test_report_and_lineage_errors_are_one_line_exit_2(run_dir: Path, tmp_path: Path) -> None:
    for args in (["report", str(tmp_path / "nothing")], ["lineage", str(tmp_path), "x"],
                 ["lineage", str(run_dir), "nope"], ["lineage", str(run_dir), "re"]):
        done = run(*args)
        assert done.exit_code == 2, (args, done.output)
        assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.output
    assert "start of 2 ids" in run("lineage", str(run_dir), "reach").stderr


def test_report_reads_a_run_that_a_writer_holds(run_dir: Path) -> None:
    """`molc report` and `molc lineage` open the store read-only: a run in progress (its
    writer holds the lock) can be read."""
    with RunStore.open(run_dir):
        done = run("report", str(run_dir), "--no-plots", "--json")
        assert done.exit_code == 0, done.output
        assert len(json.loads(done.stdout)["generations"]) == 3
        assert run("lineage", str(run_dir), "reach_x2").exit_code == 0


def test_labels_tell_apart_molecules_that_reuse_a_name() -> None:
    """A name is unique within a generation, not across a run: a reused one gets the end of
    the id in plots."""
    mols = {m["id"]: m for m in ({"id": "g_d1-aaaaaaaa11", "name": "g_d1"},
                                 {"id": "g_d1-bbbbbbbb22", "name": "g_d1"},
                                 {"id": "h-cccc", "name": "h"})}

    class Store:
        def generations(self):
            return []

        def molecules(self):
            return list(mols.values())

        def molecule(self, mid):
            return mols[mid]

    rep = R.Report(Store())
    assert [rep.label(i) for i in mols] == ["g_d1 aaaaaa", "g_d1 bbbbbb", "h"]
