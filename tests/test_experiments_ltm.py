"""Experiments 3-5 of issue 12 (``experiments/game_selection.py``, ``ltm_accumulates.py``,
``adjacent_possible.py``): each ``--quick`` runs its whole pipeline (the sweep, the analysis,
the JSON and the PNG) into a temporary directory. What is checked is the output's form (keys,
shapes, numbers finite where they must be, a PNG), not a scientific outcome; and that a rerun
resumes the finished runs instead of redoing them."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
PNG = b"\x89PNG\r\n\x1a\n"


def _run(name: str, out: Path, *extra: str) -> dict:
    r = subprocess.run([sys.executable, str(ROOT / "experiments" / f"{name}.py"), "--quick",
                        "--out", str(out), *extra], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert (out / f"{name}.png").read_bytes()[:8] == PNG
    return json.loads((out / f"{name}.json").read_text())


def _estimate(e: dict, n: int) -> None:
    assert set(e) == {"median", "lo", "hi", "n"}
    assert e["n"] == n
    assert all(math.isfinite(e[k]) for k in ("median", "lo", "hi"))
    assert e["lo"] <= e["median"] <= e["hi"]


def _band(b: dict, length: int) -> None:
    assert set(b) == {"median", "lo", "hi"}
    assert all(len(b[k]) == length for k in b)


@pytest.mark.slow
def test_game_selection_quick(tmp_path: Path) -> None:
    data = _run("game_selection", tmp_path)
    seeds, G = data["seeds"], data["generations"]
    assert len(seeds) >= 2 and data["quick"] is True
    conds = data["results"]["conditions"]
    assert set(conds) == {"variance", "normalised", "rechenberg", "entropy", "random", "fixed"}
    games = data["results"]["games"]
    assert games == ["hand_motion", "elbow_motion"]
    for c in conds.values():
        _estimate(c["progress"], len(seeds))
        assert 0.0 <= c["progress"]["median"] <= 1.0
        for g in games:
            _estimate(c["progress_by_game"][g], len(seeds))
            _band(c["curve_best"][g], G)
        for t in ("0.5", "0.7", "0.9", "1.0"):
            _estimate(c["ltm_distinct_actors"][t], len(seeds))
        assert set(c["by_seed"]) == {str(s) for s in seeds}
    paired = data["results"]["paired"]
    assert set(paired["variance"]) == {"progress_minus_fixed", "progress_minus_random",
                                       "ltm_minus_fixed", "ltm_minus_random"}
    assert "progress_minus_fixed" not in paired["fixed"]
    # the fixed-games runs kept the innate games only
    from molc.evolve.store import RunStore
    store = RunStore.open(tmp_path / "runs" / f"fixed.seed{seeds[0]}", readonly=True)
    try:
        names = sorted(store.molecule(i)["name"] for i in store.members(G - 1)[1])
    finally:
        store.close()
    assert names == ["elbow_motion", "hand_motion"]
    # a rerun resumes: the finished runs are skipped, the same numbers come out
    again = _run("game_selection", tmp_path)
    assert again["results"] == data["results"]


@pytest.mark.slow
def test_ltm_accumulates_quick(tmp_path: Path) -> None:
    data = _run("ltm_accumulates", tmp_path)
    seeds, G = data["seeds"], data["generations"]
    conds = data["results"]["conditions"]
    assert set(conds) == {"similarity_weight=0.5", "similarity_weight=0"}
    for c in conds.values():
        for k in ("all", "actor", "game"):
            _band(c["distinct_curve"][k], G)
            med = c["distinct_curve"][k]["median"]  # a median of counts that never fall
            assert all(a <= b for a, b in zip(med, med[1:]))
        for k in ("actor", "game"):
            _band(c["diversity_curve"][k], G)
            _estimate(c["diversity_second_half"][k], len(seeds))
            assert 0.0 <= c["diversity_second_half"][k]["median"] <= 1.0
        _estimate(c["rate_last_third"], len(seeds))
        _estimate(c["ltm_size_final"], len(seeds))
        for t in ("0.5", "0.7", "0.9", "1.0"):
            _estimate(c["distinct_final"][t]["all"], len(seeds))
        # distinct molecules are never more than the molecules in LTM
        assert c["distinct_final"]["1.0"]["all"]["median"] <= c["ltm_size_final"]["median"]
    for k in ("distinct_final_on_minus_off", "diversity_actor_on_minus_off"):
        _estimate(data["results"]["paired"][k], len(seeds))


@pytest.mark.slow
def test_adjacent_possible_quick(tmp_path: Path) -> None:
    data = _run("adjacent_possible", tmp_path)
    G = data["generations"]
    res = data["results"]
    assert set(res["classes"]) == {"min_cog_motion", "cog_motion_face_in_view",
                                   "cog_motion_little_energy", "retinal_motion_of_object",
                                   "joint_space_motion", "cog_motion", "other"}
    # the innate game is there from the start, in its own class
    innate = res["classes"]["cog_motion"]
    assert innate["runs_with_it"] == len(res["runs"]) >= 1
    assert all(r["first_generation"] == 0 for r in innate["by_run"].values())
    assert innate["representatives"] and "game " in innate["representatives"][0]["text"]
    for name, run in res["runs"].items():
        assert run["games_ever"] == sum(run["by_class"].values()) == len(res["games"][name])
        for per in run["per_generation"].values():
            assert len(per) == G
        alive = [sum(run["per_generation"][c][g] for c in run["per_generation"])
                 for g in range(G)]
        assert all(1 <= a <= data["options"]["games"] for a in alive)
        for game in res["games"][name]:
            assert game["class"] in res["classes"]
            assert game["features"]["goal"] in ("max", "min")


def test_the_classes_of_games() -> None:
    """The classifier on hand-written games: one per class the paper expects, and a game
    whose only copy of its atom reads another sensor (a dead atom: still the CoG game)."""
    sys.path.insert(0, str(ROOT / "experiments"))
    try:
        import adjacent_possible as ap
    finally:
        sys.path.remove(str(ROOT / "experiments"))
    from molc.dsl.parser import parse
    from molc.evolve.loop import _env
    registry, spec, _ = _env("nao")

    def game(body: str, goal: str = "max") -> str:
        mol = parse(f"language 1\ngame g {{\n{body}\n  fitness {goal} <- g/out\n}}\n").molecules[0]
        return ap.classify(ap.features(mol, registry, spec))

    path = "  atom a = accumulate(op=path) {{\n    in x <- {key}\n    out value -> g/out\n  }}"
    assert game(path.format(key="sense/com")) == "cog_motion"
    assert game(path.format(key="sense/com"), "min") == "min_cog_motion"
    assert game(path.format(key="vision/red_ball")) == "retinal_motion_of_object"
    assert game(path.format(key="sense/LElbowRoll")) == "joint_space_motion"
    assert game(path.format(key="sense/imu/angle")) == "other"
    level = path.replace("op=path", "op=mean")  # the CoG's mean height: a level, not motion
    assert game(level.format(key="sense/com"), "min") == "other"
    two = ("  atom a = expr c * v {\n    in c <- sense/com\n    in v <- {key}\n"
           "    out value -> g/x\n  }\n  atom b = accumulate(op=path) {\n    in x <- g/x\n"
           "    out value -> g/out\n  }")
    assert game(two.replace("{key}", "vision/salient/visible")) == "cog_motion_face_in_view"
    assert game(two.replace("{key}", "sense/LElbowRoll/velocity")) == "cog_motion_little_energy"
    dead = (path.format(key="sense/com") + "\n  atom c = accumulate(op=path) {\n"
            "    in x <- vision/red_ball\n    out value -> g/dead\n  }")
    assert game(dead) == "cog_motion"
