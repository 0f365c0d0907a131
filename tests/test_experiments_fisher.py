"""Experiments 1 and 2 of issue 12 (``experiments/fisher.py``, ``experiments/scale_invariance.py``):
their ``--quick`` pipelines end to end (the output's form, not a scientific outcome), and the
pieces whose properties the results rest on (progress is affine-invariant, the runs bootstrap)."""
from __future__ import annotations

import argparse

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"
PNG = b"\x89PNG\r\n\x1a\n"


def _module(name: str):
    sys.path.insert(0, str(EXPERIMENTS))
    try:
        spec = importlib.util.spec_from_file_location(f"experiments_{name}",
                                                      EXPERIMENTS / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod           # a dataclass looks its module up there
        spec.loader.exec_module(mod)
        return mod
    finally:
        sys.path.remove(str(EXPERIMENTS))


def _run(script: str, out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXPERIMENTS / script), *extra, "--out", str(out)],
                          capture_output=True, text=True, timeout=900)


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def test_progress_is_affine_invariant():
    fisher = _module("fisher")
    rng = np.random.default_rng(3)
    before, after = rng.normal(0, 1, 8), rng.normal(0.7, 1, 6)
    unit = float(np.std(np.concatenate([before, after])))
    p, d = fisher.progress(before, after, unit), fisher.cliffs_delta(before, after)
    q = fisher.progress(1000 * before + 5, 1000 * after + 5, 1000 * unit)
    assert math.isclose(p, q, rel_tol=1e-9)
    assert fisher.cliffs_delta(1000 * before + 5, 1000 * after + 5) == d
    assert p > 0 and 0 < d <= 1
    assert fisher.progress(after, before, unit) == pytest.approx(-p)
    assert fisher.progress([0.0, 0.0], [0.0, 0.0, 0.0], 0.0) == 0.0        # never varied
    assert fisher.cliffs_delta([0.0] * 4, [1.0] * 3) == 1.0


def test_seeds_and_usage_errors():
    common = _module("common")
    assert common.parse_seeds("0-3,7") == [0, 1, 2, 3, 7]
    for bad in ("x", "5-2", "-1", "0-3,2"):
        with pytest.raises(argparse.ArgumentTypeError):
            common.parse_seeds(bad)
    r = subprocess.run([sys.executable, str(EXPERIMENTS / "fisher.py"), "--seeds", "a-b"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "seeds" in r.stderr and "Traceback" not in r.stderr


def test_cluster_bootstrap_resamples_whole_runs():
    expkit = _module("expkit")
    # three runs whose observations are identical within a run: a statistic of the runs
    values = np.array([1.0, 2.0, 10.0])
    est = expkit.cluster_interval(3, lambda idx: float(values[idx].mean()), seed=1,
                                  resamples=500)
    assert est["value"] == pytest.approx(13 / 3)
    assert 1.0 <= est["lo"] < est["value"] < est["hi"] <= 10.0
    again = expkit.cluster_interval(3, lambda idx: float(values[idx].mean()), seed=1,
                                    resamples=500)
    assert again == est                                                  # seeded
    assert est["lo_99"] <= est["lo"] and est["hi"] <= est["hi_99"]


@pytest.mark.slow
def test_fisher_quick(tmp_path):
    r = _run("fisher.py", tmp_path, "--quick", "--workers", "1")
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "fisher.json").read_text())
    assert (tmp_path / "fisher.png").read_bytes().startswith(PNG)
    assert data["quick"] and data["ks"] == [1, 3, 5]
    assert data["rules"] == ["variance", "normalised", "rechenberg", "entropy", "random"]
    assert len(data["runs"]) == 10 and all(run["max_rel_diff"] == 0 for run in data["runs"])
    assert data["observations"] > 0
    corr = data["correlations"]
    fisher_outcomes = ("progress", "progress_rank", "progress_at_t", "past_progress")
    assert set(corr["all"]) == set(fisher_outcomes)
    assert set(corr) == {"all"} | {f"selected_with_{r}" for r in data["rules"]}
    for outcome in fisher_outcomes:
        for k in ("k=1", "k=3", "k=5"):
            for rule in data["rules"]:
                for kind in ("pooled", "within"):
                    e = corr["all"][outcome][k][rule][kind]
                    assert e["clusters"] == 2 and e["n"] >= 0               # the seeds
                    if e["value"] is not None:
                        assert -1 <= e["value"] <= 1
                    if outcome == "progress" and k == "k=1":
                        assert e["n"] > 0
    assert _finite(corr["all"]["progress"]["k=1"]["variance"]["pooled"]["value"])
    contrast = data["against_default"]
    assert contrast["reference"] == "entropy"
    for k in ("k=1", "k=3", "k=5"):
        assert set(contrast["progress"][k]) == set(data["rules"]) - {"entropy"}
        for rule, kinds in contrast["progress"][k].items():
            for kind in ("pooled", "within"):
                e, a, b = kinds[kind], corr["all"]["progress"][k][rule][kind], \
                    corr["all"]["progress"][k]["entropy"][kind]
                if e["value"] is not None:                    # the difference of the two rhos
                    assert e["value"] == pytest.approx(a["value"] - b["value"])
        for kind in ("pooled", "within"):
            c = data["null_calibration"][k][kind]
            assert 0 <= c["excluded_0"] <= c["draws"] <= 3
            assert 0 <= c["excluded_0_99"] <= c["excluded_0"]      # the 99 % CI is wider
            if c["draws"]:
                assert c["lo"] <= c["rate"] <= c["hi"]
    # a rerun finds every run finished and writes the same numbers
    again = _run("fisher.py", tmp_path, "--quick", "--workers", "1")
    assert again.returncode == 0, again.stderr
    assert json.loads((tmp_path / "fisher.json").read_text())["correlations"] == corr


@pytest.mark.slow
def test_scale_invariance_quick(tmp_path):
    r = _run("scale_invariance.py", tmp_path, "--quick", "--workers", "1")
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "scale_invariance.json").read_text())
    assert (tmp_path / "scale_invariance.png").read_bytes().startswith(PNG)
    assert set(data["rules"]) == set(data["summary"])
    G = data["generations"]
    for run in data["runs"]:
        assert len(run["share"]) == G and all(0 <= s <= 1 for s in run["share"])
        assert 1 <= sum(run["final"].values()) <= 6                      # the game population
    for rule, s in data["summary"].items():
        assert len(s["median"]) == G and len(s["mean"]) == G
        assert all(_finite(e["value"]) for e in s["median"])
        assert sum(s["final"].values()) == s["seeds"] == len(data["seeds"])


def test_persistent_null_is_calibrated_on_clustered_data():
    """Observations with a strong per-(seed, game) progress effect, shared by the seed's runs:
    a null drawn once per seed and game correlates with progress within a seed, so only
    intervals that resample whole seeds keep its CIs off 0 at about the nominal rate."""
    fisher = _module("fisher")
    rng = np.random.default_rng(5)
    obs, seed_of = [], {}
    for seed in range(12):
        effect = {g: rng.normal() for g in "abcd"}
        for rule in range(3):
            run = 3 * seed + rule
            seed_of[run] = seed
            for t in range(8):
                for g in "abcd":
                    obs.append({"run": run, "t": t, "k": 1, "game": g,
                                "progress": effect[g] + 0.3 * rng.normal()})
    cal = fisher.null_calibration(obs, seed_of, 1, draws=20, resamples=200)
    assert cal == fisher.null_calibration(obs, seed_of, 1, draws=20, resamples=200)   # seeded
    for kind in ("pooled", "within"):
        assert cal[kind]["draws"] == 20
        assert cal[kind]["rate"] <= 0.2
        assert cal[kind]["rate_99"] <= cal[kind]["rate"]


def test_weighted_spearman_is_spearman_of_the_repeated_sample():
    from scipy.stats import spearmanr
    fisher = _module("fisher")
    rng = np.random.default_rng(8)
    x = rng.integers(0, 6, 40).astype(float)           # many ties
    y = x + rng.integers(0, 3, 40)
    rho = fisher.weighted_spearman(x, y)
    for _ in range(5):
        w = rng.integers(0, 3, 40)                     # a resample: 0, 1 or 2 copies
        expect = spearmanr(np.repeat(x, w), np.repeat(y, w)).statistic
        assert rho(w.astype(float)) == pytest.approx(expect, abs=1e-12)
    assert math.isnan(rho(np.eye(40)[0] * 2))          # fewer than 3 values
    assert math.isnan(fisher.weighted_spearman(np.ones(5), np.arange(5.0))(np.ones(5)))
    from scipy.stats import rankdata
    assert np.array_equal(fisher._ranks(x), rankdata(x))
