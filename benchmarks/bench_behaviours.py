"""Re-measures the README's behaviour table: every behaviour (Figs. 4-7) and its controls over a
block of seeds, as medians with 95 % bootstrap intervals (the tests' own measuring functions,
``tests/behaviours.py``, and statistics, ``tests/stats.py``).

    python benchmarks/bench_behaviours.py [--seeds 200-215] [--figures 4,5,6,7] [--workers 2]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import behaviours as B  # noqa: E402
from stats import bootstrap, paired, wins  # noqa: E402


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def _runs(fn, variants, seeds, workers, *extra):
    jobs = [(v, s, *extra) for v in variants for s in seeds]
    rows = B.measure(fn, jobs, workers)
    return {v: rows[i * len(seeds):(i + 1) * len(seeds)] for i, v in enumerate(variants)}


def _line(label: str, values, **kw) -> None:
    print(f"  {label:<58} {bootstrap(values, **kw)}")


def _diff(label: str, a, b, **kw) -> None:
    print(f"  {label:<58} {paired(a, b, **kw)}  wins {wins(a, b):.2f}")


def fig4(seeds, workers) -> None:
    r = _runs(B.resistance, B.RESISTANCE_VARIANTS, seeds, workers)
    t = {v: {k: B.table(r[v], k) for k in ("near", "surprise")} for v in r}
    print("Fig. 4, reacting to resistance (trial after", B.LEARN_TRIALS, "free trials; time "
          "near the stop: mean, the game: median)")
    for v in B.RESISTANCE_VARIANTS:
        _line(f"{v}: time near the stop", t[v]["near"], stat=np.mean)
        _line(f"{v}: game score (summed squared error)", t[v]["surprise"])
    _diff("game score, obstacle - free", t["molecule"]["surprise"], t["free"]["surprise"])
    for c in ("random_walk", "free", "constant"):
        _diff(f"near the stop, molecule - {c}", t["molecule"]["near"], t[c]["near"],
              stat=np.mean)
    for c in ("random_walk", "constant"):
        _diff(f"game score, molecule - {c}", t["molecule"]["surprise"], t[c]["surprise"])


def fig5(seeds, workers) -> None:
    r = _runs(B.orienting, ("molecule", "gain0"), seeds, workers)
    t = {v: {k: B.table(r[v], k) for k in ("initial", "final", "final_x", "mean", "lost")}
         for v in r}
    print("Fig. 5, orienting (ball lost scores", round(B.LOST_OFFSET, 3), ")")
    for v in r:
        for k in ("initial", "final", "final_x", "mean"):
            _line(f"{v}: {k} image offset", t[v][k])
        print(f"  {v}: ball lost at the end in {int(t[v]['lost'].sum())} of {len(seeds)}")
    _diff("final offset, gain 0 - molecule", t["gain0"]["final"], t["molecule"]["final"])
    _diff("game mean offset, gain 0 - molecule", t["gain0"]["mean"], t["molecule"]["mean"])
    _diff("molecule: first seen - final", t["molecule"]["initial"], t["molecule"]["final"])


def fig6(seeds, workers) -> None:
    r = _runs(B.reaching, tuple(B.REACHING_VARIANTS), seeds, workers)
    keys = ("image_start", "image_end", "world_start", "world_end", "gain", "world_mean",
            "model_strength", "routes")
    t = {v: {k: B.table(r[v], k) for k in keys} for v in r}
    print(f"Fig. 6, visual reaching (last of {B.REACH_TRIALS} trials; hand or ball lost scores",
          round(B.LOST_DISTANCE, 3), ")")
    for v in r:
        for k in ("image_start", "image_end", "world_end", "gain"):
            _line(f"{v}: {k}", t[v][k])
    _diff("both: image start - end", t["both"]["image_start"], t["both"]["image_end"])
    _diff("image end, control - both", t["control"]["image_end"], t["both"]["image_end"])
    _diff("world end, control - both", t["control"]["world_end"], t["both"]["world_end"])
    _diff("gain, model alone - climber alone", t["model"]["gain"], t["climber"]["gain"])
    _diff("world (mean of trials), climber alone - model alone", t["climber"]["world_mean"],
          t["model"]["world_mean"])
    _line("both: the inverse model's strength", t["both"]["model_strength"])
    print(f"  both: seeds where both routes held the arm: "
          f"{int(np.sum(t['both']['routes'] == 2))} of {len(seeds)}")


def fig7(seeds, workers, seconds: float = 120.0) -> None:
    rows = B.measure(B.information, [(s, seconds) for s in seeds], workers)
    mi = np.array([[r[f"mi{i}"] for i in range(B.PAIRS)] for r in rows])
    t = {k: B.table(rows, k) for k in ("best", "target", "found", "best_mi", "random_best_mi",
                                        "random_found", "random_best")}
    print(f"Fig. 7, mutual information ({seconds:g} s; the table's best pair per seed:",
          sorted(set(t["target"].astype(int).tolist())), ")")
    _line("smallest pair MI of the table (nats)", mi.min(1))
    _line("best pair MI (nats)", mi.max(1))
    _line("second best pair MI (nats)", np.sort(mi, 1)[:, -2])
    true = [5 * B.MOTORS.index(f"motor/{j}") + B.SENSORS.index(f"sense/{j}")
            for j in ("HeadYaw", "LElbowRoll")]     # the babbled joints' own sensors
    for who in ("", "random_"):
        name = who.rstrip("_") or "climber"
        hit = t[f"{who}best"] == t["target"]
        real = np.isin(t[f"{who}best"], true)
        print(f"  {name}: ends on the best pair in {int(hit.sum())} of {len(seeds)}, on a true "
              f"contingency {true} in {int(real.sum())}; found by (s): "
              f"{np.round(t[f'{who}found'], 1).tolist()}")
        _line(f"{name}: final pair's MI (nats)", t[f"{who}best_mi"])
    _diff("final pair's MI, climber - random search", t["best_mi"], t["random_best_mi"])
    for sec in (30, 60, 90, seconds):
        c = np.mean(t["found"] <= sec)
        r = np.mean(t["random_found"] <= sec)
        print(f"  found by {sec:g} s: climber {c:.2f}, random search {r:.2f}")


FIGURES = {"4": fig4, "5": fig5, "6": fig6, "7": fig7}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default=f"{B.SEEDS[0]}-{B.SEEDS[-1]}", help="a block, e.g. 200-215")
    ap.add_argument("--figures", default="4,5,6,7")
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args(argv)
    seeds = _seeds(a.seeds)
    for f in a.figures.split(","):
        start = time.perf_counter()
        FIGURES[f.strip()](seeds, a.workers)
        print(f"  ({time.perf_counter() - start:.0f} s wall)\n", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
