"""Experiment 4 of issue 12: does long-term memory accumulate?

Over a long run on the planar arm (``molecules/arm/sweep.mol``, games evolving), the number of
distinct molecules in LTM against generations, with the similarity penalty on
(``similarity_weight`` 0.5) and off (0). The paper: the penalty "punishes molecules in the
population in proportion to their similarity to molecules already in long-term memory", so that
"adaptive games and solutions accumulate in LTM, permitting the evolving populations to explore
new games and solutions".

**Distinct** LTM molecules: counted in the order they entered LTM, one new when its similarity
(``molc.evolve.similarity``) to every earlier LTM molecule of its kind is below 0.5 (0.7, 0.9
and 1.0 reported too; the JSON records how similar one-step mutants are to their parent). **Growth without plateau**: the rate of new distinct molecules per 10
generations in the last third of the run, with its interval (a plateau is a rate whose interval
reaches 0). **Population diversity**: the mean pairwise distance (1 - similarity) between the
actor molecules of a generation's population (and the same for the games), averaged over the
second half of the run; the paired (same seed) difference penalty on - off.

Medians over seeds with bootstrap 95 % intervals.
"""
from __future__ import annotations

import itertools
import math
import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common as C  # noqa: E402
import ltmlib as L  # noqa: E402

NAME = "ltm_accumulates"
WEIGHTS = (0.5, 0.0)


def base_options(quick: bool) -> dict[str, Any]:
    return dict(body="arm", seconds=0.5, actors=4 if quick else 8, games=3 if quick else 4,
                min_trials=2, max_trials=3, fixation=1 if quick else 3)


def condition(weight: float) -> str:
    return f"similarity_weight={weight:g}"


def specs(seeds: Sequence[int], quick: bool) -> list[Any]:
    from molc.evolve.loop import Options
    from molc.evolve.sweep import RunSpec
    src = L.source(L.ARM)
    return [RunSpec(name=f"{condition(w)}.seed{s}",
                    options=Options(**base_options(quick), similarity_weight=w, seed=s,
                                    sources=(src[0],)), sources=(src,))
            for w in WEIGHTS for s in seeds]


def diversity(store: Any, generation: int, kind: str, spec: Any,
              trees: dict[str, Any], cache: dict) -> float:
    """Mean pairwise distance (1 - similarity) between the population's molecules of ``kind``
    in ``generation`` (NaN with fewer than two)."""
    from molc.evolve.similarity import canonical, similarity_of
    actors, games, _ = store.members(generation)
    ids = actors if kind == "actor" else games
    for i in ids:
        if i not in trees:
            trees[i] = canonical(L.molecule(store, i), spec)
    pairs = list(itertools.combinations(ids, 2))
    if not pairs:
        return math.nan
    return float(np.mean([1.0 - similarity_of(trees[a], trees[b], cache) for a, b in pairs]))


def analyse_run(directory: Path, spec: Any, generations: int) -> dict[str, Any]:
    from molc.evolve.store import RunStore
    store = RunStore.open(directory, readonly=True)
    try:
        curves = L.ltm_curves(store, spec)
        moved = [g for g, _ in store.transfers()]  # -1: loaded at creation
        size = [sum(1 for m in moved if m <= g) for g in range(generations)]  # after g
        trees: dict[str, Any] = {}
        cache: dict = {}
        div = {k: [diversity(store, g, k, spec, trees, cache) for g in range(generations)]
               for k in ("actor", "game")}
    finally:
        store.close()
    return {"distinct": {str(t): c for t, c in curves.items()}, "ltm_size": size,
            "diversity": div}


def rate(curve: Sequence[int], lo: int, hi: int) -> float:
    """New distinct molecules per 10 generations between generations ``lo`` and ``hi``."""
    if hi <= lo:
        return math.nan
    before = curve[lo - 1] if lo > 0 else 0
    return 10.0 * (curve[hi - 1] - before) / (hi - lo)


def analyse(root: Path, seeds: Sequence[int], generations: int) -> dict[str, Any]:
    spec = L.body_spec("arm")
    runs = {w: {s: analyse_run(root / f"{condition(w)}.seed{s}", spec, generations)
                for s in seeds} for w in WEIGHTS}
    third = generations // 3
    half = generations // 2
    t = str(L.THRESHOLD)
    out: dict[str, Any] = {}
    for w, by_seed in runs.items():
        rs = [by_seed[s] for s in seeds]
        out[condition(w)] = {
            "distinct_curve": {k: L.band([r["distinct"][t][k] for r in rs])
                               for k in ("all", "actor", "game")},
            "ltm_size_curve": L.band([r["ltm_size"] for r in rs]),
            "diversity_curve": {k: L.band([r["diversity"][k] for r in rs])
                                for k in ("actor", "game")},
            "distinct_final": {th: {k: L.median_ci(r["distinct"][th][k][-1] for r in rs).json()
                                    for k in ("all", "actor", "game")}
                               for th in map(str, L.THRESHOLDS)},
            "ltm_size_final": L.median_ci(r["ltm_size"][-1] for r in rs).json(),
            "rate_first_third": L.median_ci(rate(r["distinct"][t]["all"], 0, third)
                                            for r in rs).json(),
            "rate_last_third": L.median_ci(rate(r["distinct"][t]["all"], generations - third,
                                                generations) for r in rs).json(),
            "size_rate_last_third": L.median_ci(rate(r["ltm_size"], generations - third,
                                                     generations) for r in rs).json(),
            "diversity_second_half": {k: L.median_ci(float(np.nanmean(r["diversity"][k][half:]))
                                                     for r in rs).json()
                                      for k in ("actor", "game")},
            "by_seed": {str(s): {"distinct_final": by_seed[s]["distinct"][t]["all"][-1],
                                 "ltm_size_final": by_seed[s]["ltm_size"][-1],
                                 "diversity_actor_second_half": C.finite(float(np.nanmean(
                                     by_seed[s]["diversity"]["actor"][half:])))}
                        for s in seeds},
        }
    on, off = WEIGHTS
    paired = {
        "distinct_final_on_minus_off": L.median_ci(
            runs[on][s]["distinct"][t]["all"][-1] - runs[off][s]["distinct"][t]["all"][-1]
            for s in seeds).json(),
        "distinct_final_on_minus_off_by_threshold": {th: L.median_ci(
            runs[on][s]["distinct"][th]["all"][-1] - runs[off][s]["distinct"][th]["all"][-1]
            for s in seeds).json() for th in map(str, L.THRESHOLDS)},
        "ltm_size_final_on_minus_off": L.median_ci(
            runs[on][s]["ltm_size"][-1] - runs[off][s]["ltm_size"][-1] for s in seeds).json(),
        "seeds_with_more_distinct_on": sum(
            runs[on][s]["distinct"][t]["all"][-1] > runs[off][s]["distinct"][t]["all"][-1]
            for s in seeds),
        "diversity_actor_on_minus_off": L.median_ci(
            float(np.nanmean(runs[on][s]["diversity"]["actor"][half:]))
            - float(np.nanmean(runs[off][s]["diversity"]["actor"][half:])) for s in seeds).json(),
        "diversity_game_on_minus_off": L.median_ci(
            float(np.nanmean(runs[on][s]["diversity"]["game"][half:]))
            - float(np.nanmean(runs[off][s]["diversity"]["game"][half:])) for s in seeds).json(),
    }
    return {"conditions": out, "paired": paired}


def plot(data: Mapping[str, Any], path: Path) -> None:
    plt = C.pyplot()
    res = data["results"]["conditions"]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    panels = ((axes[0], lambda c: c["distinct_curve"]["all"],
               f"distinct LTM molecules (similarity < {L.THRESHOLD})"),
              (axes[1], lambda c: c["diversity_curve"]["actor"],
               "actor population diversity\n(mean pairwise 1 - similarity)"),
              (axes[2], lambda c: c["diversity_curve"]["game"],
               "game population diversity\n(mean pairwise 1 - similarity)"))
    for ax, get, label in panels:
        for i, (name, c) in enumerate(res.items()):
            b = get(c)
            gens = np.arange(len(b["median"]))
            ax.plot(gens, L.array(b["median"]), color=f"C{i}", label=name)
            ax.fill_between(gens, L.array(b["lo"]), L.array(b["hi"]), color=f"C{i}", alpha=0.15)
        ax.set_xlabel("generation")
        ax.set_ylabel(label)
    for i, (name, c) in enumerate(res.items()):  # all LTM molecules, distinct or not
        axes[0].plot(L.array(c["ltm_size_curve"]["median"]), color=f"C{i}", ls="--", lw=0.9,
                     label=f"{name}: all LTM molecules")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.suptitle(f"LTM accumulation on the planar arm: {len(data['seeds'])} seeds, "
                 f"{data['generations']} generations (median, 95 % bootstrap CI)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    args = C.arguments(NAME, __doc__.split("\n\n")[0], seeds="0-5", quick_seeds="0-1",
                       argv=argv)
    generations = 4 if args.quick else 90
    cpu0 = L.cpu_seconds()
    C.run_grid(args.out / "runs", specs(args.seeds, args.quick), generations, args.workers)
    results = analyse(args.out / "runs", args.seeds, generations)
    data = C.clean({"experiment": NAME, "quick": args.quick, "generations": generations,
                    "seeds": args.seeds, "weights": list(WEIGHTS),
                    "options": {**base_options(args.quick), "sources": [L.ARM.name]},
                    "threshold": L.THRESHOLD,
                    "one_step_similarity": L.one_step_similarity(L.ARM, "sweep", "arm"),
                    "results": results,
                    "cpu_seconds_this_call": L.cpu_seconds() - cpu0})
    C.write_outputs(args.out, NAME, data, plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
