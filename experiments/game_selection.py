"""Experiment 3 of issue 12: does game selection pay?

Actor progress on the innate games, and the number of distinct behaviours in long-term memory
after G generations, with game evolution on (under each game-fitness rule) against game
evolution off (``--fixed-games``: the innate games stay the game population) and against random
game selection (``--game-fitness random``). On the planar arm, from ``molecules/arm/sweep.mol``.

**Progress is measured on one yardstick for every condition**: after the runs, the actors of
generation 0 and those of generation G (with what they learned) are assessed again on the
innate games alone (the same seed, 3 trials each, the run's trial length), so a condition whose
game population drifted away from the innate games is measured on the same games as the one
that kept them. Per innate game, progress is the probability that a generation-G actor scores
higher than a generation-0 actor (ties count half: the area under the ROC curve, 0.5 = no
change), which is invariant to the game's units; a run's progress is its mean over the innate
games. The best actor's F on each innate game at G relative to generation 0 is reported too.

**Distinct behaviours**: the LTM's actor molecules counted in the order they entered, one new
when its similarity (``molc.evolve.similarity``) to every earlier one is below 0.5 (0.7, 0.9
and 1.0 reported too; the JSON records how similar one-step mutants are to their parent).

Medians over seeds with bootstrap 95 % intervals, and the paired (same seed, same generation-0
population) differences from the fixed-games and the random-rule runs.
"""
from __future__ import annotations

import math
import pickle
import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common as C  # noqa: E402
import ltmlib as L  # noqa: E402

NAME = "game_selection"
RULES = ("variance", "normalised", "rechenberg", "entropy")
#: condition -> the Options fields it sets
CONDITIONS: dict[str, dict[str, Any]] = {
    **{rule: {"game_fitness": rule} for rule in RULES},
    "random": {"game_fitness": "random"},
    "fixed": {"evolve_games": False},
}
#: trials per actor per innate game in the yardstick assessment, and its seed
YARDSTICK_TRIALS = 3
YARDSTICK_SEED = 20121219


def base_options(quick: bool) -> dict[str, Any]:
    """The run options every condition shares (arm, short trials, fixation 3)."""
    return dict(body="arm", seconds=0.5, actors=4 if quick else 8, games=3 if quick else 4,
                min_trials=2, max_trials=3, fixation=3)


def specs(seeds: Sequence[int], quick: bool) -> list[Any]:
    from molc.evolve.loop import Options
    from molc.evolve.sweep import RunSpec
    src = (L.source(L.ARM),)
    out = []
    for cond, fields in CONDITIONS.items():
        for seed in seeds:
            opts = Options(**base_options(quick), **fields, seed=seed, sources=(src[0][0],))
            out.append(RunSpec(name=f"{cond}.seed{seed}", options=opts, sources=src))
    return out


def _innate_games() -> list[Any]:
    from molc.dsl.parser import parse
    return [m for m in parse(L.ARM.read_text(), L.ARM.name).molecules if m.kind == "game"]


def yardstick_module(text: str, innate: Sequence[Any], registry: Any, spec: Any) -> Any:
    """The actors of a population text (LTM actors included) with the innate games instead of
    the population's games; another game is kept only when a kept molecule reads one of its
    keys (an actor, or a game built on another game's output)."""
    from molc.dsl import nodes as n
    from molc.dsl.params import written_keys
    from molc.dsl.parser import parse
    module = parse(text, "<population>")
    names = {g.name for g in innate}

    def reads(m: Any) -> set[str]:
        return {spec.resolve(s.key) for a in m.atoms for i in a.inputs for s in i.sources}

    def writes(m: Any) -> set[str]:
        return {spec.resolve(k) for a in m.atoms for k in written_keys(a, registry)}
    kept = [m for m in module.molecules if m.kind == "actor"] + list(innate)
    others = [m for m in module.molecules if m.kind == "game" and m.name not in names]
    wanted = set().union(*map(reads, kept))
    grown = True
    while grown:
        grown = False
        for m in others:
            if m not in kept and writes(m) & wanted:
                kept.append(m)
                wanted |= reads(m)
                grown = True
    order = {m.name: i for i, m in enumerate(module.molecules)}
    return n.replace(module, molecules=tuple(sorted(
        kept, key=lambda m: (m.name in names, order.get(m.name, 0)))))


def yardstick(store: Any, generation: int, innate: Sequence[Any], registry: Any, spec: Any,
              options: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """Game name -> actor id -> its mean score over the yardstick's trials on that innate game,
    for the population ``generation`` assessed (generation 0: as it started; else with the
    learned states the store holds for it, i.e. those it starts generation G with)."""
    from molc.dsl import nodes as n
    from molc.dsl.printer import print_module
    from molc.evolve import assess
    text = store.population_text(generation)
    module = yardstick_module(text, innate, registry, spec)
    text = print_module(module)
    ids = {}
    for m in module.molecules:
        v = n.meta_get(m.meta, "id")
        ids[m.name] = v.value if isinstance(v, n.String) else m.name
    states = {}
    if generation > 0:
        for m in module.molecules:
            if m.kind == "actor":
                blob = store.state_blob(ids[m.name])
                if blob is not None:
                    states[m.name] = pickle.loads(blob)
    settings = assess.Settings(body=options["body"], body_options={}, seconds=options["seconds"],
                               min_trials=YARDSTICK_TRIALS, max_trials=YARDSTICK_TRIALS)
    results = assess.assess(text, assess.units(module, registry, spec), states, settings,
                            YARDSTICK_SEED)
    out: dict[str, dict[str, float]] = {g.name: {} for g in innate}
    for r in results:
        for actor, by_game in r.scores.items():
            for game, xs in by_game.items():
                xs = [x for x in xs if math.isfinite(x)]
                if game in out and xs:
                    out[game][ids[actor]] = float(np.mean(xs))
    return out


def superiority(after: Sequence[float], before: Sequence[float]) -> float:
    """P(a later actor scores higher than an earlier one), ties counted half (AUC)."""
    if not after or not before:
        return math.nan
    a, b = np.asarray(after)[:, None], np.asarray(before)[None, :]
    return float(np.mean((a > b) + 0.5 * (a == b)))


def analyse_run(directory: Path, innate: Sequence[Any], registry: Any, spec: Any,
                generations: int) -> dict[str, Any]:
    """One run's numbers: yardstick progress per innate game, best F before and after,
    distinct LTM actors at each threshold, the in-run best F on each innate game per
    generation."""
    from molc.evolve.store import RunStore
    store = RunStore.open(directory, readonly=True)
    try:
        before = yardstick(store, 0, innate, registry, spec, store.options)
        after = yardstick(store, generations, innate, registry, spec, store.options)
        progress = {g: superiority(list(after[g].values()), list(before[g].values()))
                    for g in before}
        best = {g: (max(before[g].values(), default=math.nan),
                    max(after[g].values(), default=math.nan)) for g in before}
        ltm = L.ltm_curves(store, spec)
        innate_ids = {store.molecule(i)["name"]: i for i in store.members(0)[1]
                      if store.molecule(i)["name"] in before}
        curve = {name: [] for name in innate_ids}
        for gen in range(generations):
            cells = store.cells(gen)
            for name, gid in innate_ids.items():
                xs = [c[2] for c in cells if c[1] == gid and math.isfinite(c[2])]
                curve[name].append(max(xs) if xs else math.nan)
    finally:
        store.close()
    return {"progress": progress,
            "progress_mean": float(np.nanmean(list(progress.values()))),
            "best_before": {g: b for g, (b, _) in best.items()},
            "best_after": {g: a for g, (_, a) in best.items()},
            "ltm_actors": {str(t): c["actor"][-1] for t, c in ltm.items()},
            "ltm_games": {str(t): c["game"][-1] for t, c in ltm.items()},
            "curve_best": curve}


def _ratio(after: float, before: float) -> float:
    return after / before if before > 0 and math.isfinite(after) else math.nan


def analyse(root: Path, seeds: Sequence[int], generations: int) -> dict[str, Any]:
    from molc.evolve.loop import _env
    registry, spec, _ = _env("arm")
    innate = _innate_games()
    runs = {cond: {s: analyse_run(root / f"{cond}.seed{s}", innate, registry, spec, generations)
                   for s in seeds} for cond in CONDITIONS}
    games = [g.name for g in innate]
    out: dict[str, Any] = {}
    for cond, by_seed in runs.items():
        rs = [by_seed[s] for s in seeds]
        out[cond] = {
            "progress": L.median_ci(r["progress_mean"] for r in rs).json(),
            "progress_by_game": {g: L.median_ci(r["progress"][g] for r in rs).json()
                                 for g in games},
            "best_ratio": {g: L.median_ci(_ratio(r["best_after"][g], r["best_before"][g])
                                          for r in rs).json() for g in games},
            "best_after": {g: L.median_ci(r["best_after"][g] for r in rs).json() for g in games},
            "ltm_distinct_actors": {t: L.median_ci(r["ltm_actors"][t] for r in rs).json()
                                    for t in map(str, L.THRESHOLDS)},
            "ltm_distinct_games": {t: L.median_ci(r["ltm_games"][t] for r in rs).json()
                                   for t in map(str, L.THRESHOLDS)},
            "curve_best": {g: L.band([r["curve_best"][g] for r in rs]) for g in games},
            "by_seed": {str(s): {"progress": C.finite(by_seed[s]["progress_mean"]),
                                 "progress_by_game": {g: C.finite(v) for g, v in
                                                      by_seed[s]["progress"].items()},
                                 "best_before": {g: C.finite(v) for g, v in
                                                 by_seed[s]["best_before"].items()},
                                 "best_after": {g: C.finite(v) for g, v in
                                                by_seed[s]["best_after"].items()},
                                 "ltm_distinct_actors": by_seed[s]["ltm_actors"][str(L.THRESHOLD)]}
                        for s in seeds},
        }
    paired: dict[str, Any] = {}
    t = str(L.THRESHOLD)
    for cond in CONDITIONS:
        paired[cond] = {}
        for control in ("fixed", "random"):
            if cond == control:
                continue
            paired[cond][f"progress_minus_{control}"] = L.median_ci(
                runs[cond][s]["progress_mean"] - runs[control][s]["progress_mean"]
                for s in seeds).json()
            paired[cond][f"ltm_minus_{control}"] = L.median_ci(
                runs[cond][s]["ltm_actors"][t] - runs[control][s]["ltm_actors"][t]
                for s in seeds).json()
    return {"conditions": out, "paired": paired, "games": games}


def plot(data: Mapping[str, Any], path: Path) -> None:
    plt = C.pyplot()
    conds = list(CONDITIONS)
    res = data["results"]["conditions"]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    x = np.arange(len(conds))
    for ax, key, label in ((axes[0], "progress", "progress on the innate games\n"
                            "P(actor at G beats actor at 0), mean over innate games"),
                           (axes[1], "ltm", f"distinct LTM actors at G (similarity < "
                            f"{L.THRESHOLD})")):
        for i, c in enumerate(conds):
            e = res[c]["progress"] if key == "progress" else \
                res[c]["ltm_distinct_actors"][str(L.THRESHOLD)]
            ys = [v["progress"] if key == "progress" else v["ltm_distinct_actors"]
                  for v in res[c]["by_seed"].values()]
            ys = [y for y in ys if y is not None]
            ax.scatter(np.full(len(ys), i) + np.linspace(-0.15, 0.15, len(ys)), ys, s=12,
                       color="0.6", zorder=2)
            if e["median"] is not None:
                ax.errorbar(i, e["median"], yerr=[[e["median"] - e["lo"]], [e["hi"] - e["median"]]],
                            fmt="o", color="C3" if c in ("fixed", "random") else "C0",
                            capsize=4, zorder=3)
        if key == "progress":
            ax.axhline(0.5, color="0.3", lw=0.8, ls=":")
        ax.set_xticks(x, conds, rotation=30)
        ax.set_ylabel(label)
    game = data["results"]["games"][0]
    ax = axes[2]
    for i, c in enumerate(conds):
        b = res[c]["curve_best"][game]
        gens = np.arange(len(b["median"]))
        ax.plot(gens, L.array(b["median"]), label=c, color=f"C{i}")
        ax.fill_between(gens, L.array(b["lo"]), L.array(b["hi"]), color=f"C{i}", alpha=0.12)
    ax.set_xlabel("generation")
    ax.set_ylabel(f"best F on {game} in the run (median, 95 % CI)")
    ax.legend(fontsize=7)
    fig.suptitle(f"Game selection on the planar arm: {len(data['seeds'])} seeds, "
                 f"{data['generations']} generations")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    args = C.arguments(NAME, __doc__.split("\n\n")[0], seeds="0-4", quick_seeds="0-1",
                       argv=argv)
    generations = 2 if args.quick else 30
    cpu0 = L.cpu_seconds()
    specs_ = specs(args.seeds, args.quick)
    C.run_grid(args.out / "runs", specs_, generations, args.workers)
    results = analyse(args.out / "runs", args.seeds, generations)
    data = {"experiment": NAME, "quick": args.quick, "generations": generations,
            "seeds": args.seeds, "conditions": {c: f for c, f in CONDITIONS.items()},
            "options": {**base_options(args.quick), "sources": [L.ARM.name]},
            "threshold": L.THRESHOLD,
            "one_step_similarity": L.one_step_similarity(L.ARM, "sweep", "arm"),
            "yardstick": {"trials": YARDSTICK_TRIALS, "seed": YARDSTICK_SEED},
            "results": results, "cpu_seconds_this_call": L.cpu_seconds() - cpu0}
    C.write_outputs(args.out, NAME, data, plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
