"""Scale invariance (issue 12, experiment 2): a game and its copy that scores 1000 times more,
under each game-fitness rule: does the copy's lineage take over the game population?

The innate molecules (planar arm, 0.5 s trials) are the arm's slow sweep and two games that
measure the same thing, the hand's path length, one of them through an ``expr 1000 * x`` stage;
neither is a reflex. Selection breaks ties by name, so the even seeds run
``scale_invariance.mol`` (the x1000 stage in ``hand_motion_x1``) and the odd seeds
``scale_invariance_swapped.mol`` (in ``hand_motion``): each lineage has the favoured name in
half the runs. Every game of a generation belongs to the lineage of one of the two (its
first-parent chain in the store ends at one of them).

Per rule and generation: the share of the game population descended from the x1000 game, its
median and mean over seeds with percentile-bootstrap 95 % CIs; the change of the share from
generation 0 (the fill's random start) to the last (0 in expectation under neutral drift); how
many seeds end with the x1000 lineage alone or gone. The raw ``variance`` rule scales with the
square of a game's units (x10^6) and should let the copy take over; an affine-invariant rule
must not. And the rules themselves on the runs' data: for every game of every generation, its
cells multiplied by 1000 and each rule recomputed (:mod:`molc.evolve.rules`): how often the
order of that game against another game of the generation (better, tied, worse) changes.
Writes ``OUT/scale_invariance.json`` and ``OUT/scale_invariance.png``.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
import expkit  # noqa: E402

from molc.evolve.rules import Cell  # noqa: E402
from molc.evolve.store import RunStore  # noqa: E402

NAME = "scale_invariance"
HERE = Path(__file__).resolve().parent
#: molecule file -> the name of its x1000 game (the other game is the plain one)
VARIANTS = {"scale_invariance.mol": "hand_motion_x1",
            "scale_invariance_swapped.mol": "hand_motion"}
GAMES = frozenset({"hand_motion", "hand_motion_x1"})
#: the copy's multiplier in the molecule files (``--factor`` replaces it)
FACTOR = 1000.0
#: the rules whose invariance is checked on the data (``random`` does not read the data)
CHECKED = tuple(r for r in expkit.RULES if r != "random")
FULL = {"seeds": list(range(10)), "generations": 15}
QUICK = {"seeds": [0, 1], "generations": 3}


def shares(store: RunStore) -> tuple[list[float], dict[str, int]]:
    """Per generation, the share of the game population descended from the run's x1000 game;
    and the last generation's count of games in each lineage (``scaled``, ``plain``)."""
    scaled = VARIANTS[store.options["sources"][0]]
    roots: dict[str, str] = {}

    def root(mid: str) -> str:
        if mid not in roots:
            roots[mid] = store.ancestry(mid)[-1]["name"]
        return roots[mid]
    out, last = [], {}
    for t in range(store.last_generation() + 1):
        _, games, _ = store.members(t)
        names = [root(g) for g in games]
        unknown = sorted(set(names) - GAMES)
        if unknown:
            raise ValueError(f"{store.directory}: games descended from {unknown}")
        k = names.count(scaled)
        out.append(k / len(names) if names else math.nan)
        last = {"scaled": k, "plain": len(names) - k}
    return out, last


def _scaled(data: expkit.GenerationData, game: str, factor: float) -> expkit.GenerationData:
    """``data`` with every F(a, game) (and the parents' previous F on it) times ``factor``."""
    F = {a: {g: (Cell(c.mean * factor, c.sem * factor, c.n, c.stable) if g == game else c)
             for g, c in row.items()} for a, row in data.F.items()}
    previous = {p: {g: (v * factor if g == game else v) for g, v in row.items()}
                for p, row in data.previous.items()}
    return dataclasses.replace(data, F=F, previous=previous)


def _order(x: float, y: float) -> int:
    if math.isnan(x) or math.isnan(y):
        return 2 if math.isnan(x) and math.isnan(y) else (3 if math.isnan(x) else 4)
    return (x > y) - (x < y)


def order_changes(store: RunStore, factor: float = 1000.0) -> dict[str, dict[str, int]]:
    """Per rule: over every generation and ordered pair of its games (g, h), how often the
    order of g against h (better, tied, worse, undefined) changes when g's cells are
    multiplied by ``factor``; ``ties_broken`` counts the changes from a tie."""
    out = {r: {"pairs": 0, "changed": 0, "ties_broken": 0} for r in CHECKED}
    for data in expkit.generations(store):
        for rule in CHECKED:
            base = expkit.game_fitness(rule, data)
            for g in data.games:
                moved = expkit.game_fitness(rule, _scaled(data, g, factor))[g]
                for h in data.games:
                    if h == g:
                        continue
                    before, after = _order(base[g], base[h]), _order(moved, base[h])
                    out[rule]["pairs"] += 1
                    out[rule]["changed"] += before != after
                    out[rule]["ties_broken"] += before != after and before == 0
    return out


def analyse(root: Path, names: Sequence[str], resamples: int) -> dict[str, Any]:
    """The share trajectories of every run; per rule their median and mean over seeds per
    generation, the change from generation 0 and the final outcomes, with CIs; and the rules'
    order changes under x1000 on the runs' data."""
    runs, by_rule = [], {}
    changes = {r: {"pairs": 0, "changed": 0, "ties_broken": 0} for r in CHECKED}
    for name in names:
        with RunStore.open(root / name, readonly=True) as store:
            s, last = shares(store)
            rule, seed = store.options["game_fitness"], store.seed
            for r, c in order_changes(store).items():
                for key, v in c.items():
                    changes[r][key] += v
            variant = store.options["sources"][0]
        runs.append({"name": name, "rule": rule, "seed": seed, "molecules": variant,
                     "share": s, "final": last})
        by_rule.setdefault(rule, []).append(s)
    summary: dict[str, Any] = {}
    for rule, trajectories in by_rule.items():
        length = min(len(s) for s in trajectories)
        m = np.array([s[:length] for s in trajectories], dtype=float)
        final = m[:, -1]
        summary[rule] = {
            "seeds": int(m.shape[0]),
            "median": [expkit.interval(m[:, t], np.median, seed=t, resamples=resamples)
                       for t in range(length)],
            "mean": [expkit.interval(m[:, t], np.mean, seed=t, resamples=resamples)
                     for t in range(length)],
            "change": {"median": expkit.interval(final - m[:, 0], np.median, seed=1,
                                                 resamples=resamples),
                       "mean": expkit.interval(final - m[:, 0], np.mean, seed=2,
                                               resamples=resamples)},
            "change_by_molecules": {
                v: float(np.mean([r["share"][-1] - r["share"][0] for r in runs
                                  if r["rule"] == rule and r["molecules"] == v]))
                for v in VARIANTS if any(r["rule"] == rule and r["molecules"] == v
                                         for r in runs)},
            "final": {"took_over": int((final == 1.0).sum()), "lost": int((final == 0.0).sum()),
                      "mixed": int(((final > 0) & (final < 1)).sum())},
        }
    invariance = {r: {**c, "share_changed": c["changed"] / c["pairs"] if c["pairs"] else math.nan}
                  for r, c in changes.items()}
    return {"runs": runs, "summary": summary, "order_changes_x1000": invariance}


def plot(result: dict[str, Any], path: Path) -> None:
    """One panel per rule: each seed's share (thin) and the median with its CI."""
    plt = common.pyplot()
    rules = [r for r in expkit.RULES if r in result["summary"]]
    fig, axes = plt.subplots(1, len(rules), figsize=(2.6 * len(rules), 3.2), sharey=True,
                             squeeze=False)
    for ax, rule in zip(axes[0], rules):
        for run in result["runs"]:
            if run["rule"] == rule:
                ax.plot(run["share"], color="0.75", lw=0.8)
        med = result["summary"][rule]["median"]
        t = np.arange(len(med))
        val = np.array([np.nan if e["value"] is None else e["value"] for e in med])
        lo = np.array([np.nan if e["lo"] is None else e["lo"] for e in med])
        hi = np.array([np.nan if e["hi"] is None else e["hi"] for e in med])
        ax.fill_between(t, lo, hi, color="C0", alpha=0.25, lw=0)
        ax.plot(t, val, color="C0", lw=2, label="median (95 % CI)")
        mean = [e["value"] for e in result["summary"][rule]["mean"]]
        ax.plot(t, mean, color="C3", lw=1.2, ls="--", label="mean")
        ax.set_ylim(-0.03, 1.03)
        ax.set_title(f"{rule} ({result['summary'][rule]['seeds']} seeds)", fontsize=10)
        ax.set_xlabel("generation")
    axes[0][0].set_ylabel("share of games descended\nfrom the ×1000 game")
    axes[0][-1].legend(fontsize=7, loc="lower right")
    fig.suptitle("A game and its ×1000 copy: whose descendants fill the game population?",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fmt(e: dict) -> str:
    v, lo, hi = e["value"], e["lo"], e["hi"]
    if v is None:
        return "n/a"
    return f"{v:.2f}" if lo is None or hi is None else f"{v:.2f} [{lo:.2f}, {hi:.2f}]"


def markdown(result: dict[str, Any]) -> str:
    """The result table (Markdown): per rule, the x1000 lineage's share at the start and the
    end (median and mean over seeds, 95 % CI), its change, the outcomes, and how often the rule
    reorders a game against another when the game's cells are multiplied by 1000."""
    lines = ["| rule | seeds | share at gen 0 (median) | final share, median | final share, mean "
             "| change, mean | took over / mixed / lost | order changes under ×1000 |",
             "|---|---|---|---|---|---|---|---|"]
    for rule in expkit.RULES:
        s = result["summary"].get(rule)
        if s is None:
            continue
        c = result["order_changes_x1000"].get(rule)
        changes = "n/a (no data read)" if c is None else \
            f"{c['changed']} of {c['pairs']} ({c['ties_broken']} from a tie)"
        f = s["final"]
        lines.append(f"| {rule} | {s['seeds']} | {_fmt(s['median'][0])} | {_fmt(s['median'][-1])} "
                     f"| {_fmt(s['mean'][-1])} | {_fmt(s['change']['mean'])} "
                     f"| {f['took_over']} / {f['mixed']} / {f['lost']} | {changes} |")
    return "\n".join(lines)


def _positive(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not (x > 0 and math.isfinite(x)):
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number")
    return x


def main(argv: Sequence[str] | None = None) -> int:
    args = expkit.arguments(NAME, __doc__, argv, lambda p: p.add_argument(
        "--factor", type=_positive, default=FACTOR,
        help=f"the copy's multiplier (default {FACTOR:g}; 1: a control of the copy's extra "
             "atom without a change of scale)"))
    grid = QUICK if args.quick else FULL
    seeds = args.seeds if args.seeds is not None else grid["seeds"]
    generations = args.generations or grid["generations"]
    resamples = expkit.QUICK_RESAMPLES if args.quick else expkit.RESAMPLES
    from molc.evolve import sweep
    specs = []
    for parity, file in enumerate(VARIANTS):
        text = (HERE / file).read_text()
        if args.factor != FACTOR:
            text = text.replace(f"expr {FACTOR:g} * x", f"expr {args.factor:g} * x")
        sources = ((file, text),)
        base = dataclasses.replace(expkit.arm_base(), sources=(file,))
        chosen = [s for s in seeds if s % 2 == parity]
        if chosen:
            specs += sweep.grid(base, chosen, sources, game_fitness=args.rules)
    args.out.mkdir(parents=True, exist_ok=True)
    root = args.out / "runs"
    t0 = time.time()
    summaries = common.run_grid(root, specs, generations, args.workers)
    result = analyse(root, [s.name for s in specs], resamples)
    result = {"experiment": NAME, "quick": args.quick, "seeds": seeds,
              "rules": args.rules, "generations": generations, "body": "arm",
              "seconds": expkit.arm_base().seconds, "molecules": list(VARIANTS),
              "factor": args.factor,
              "run_seconds": {"wall": time.time() - t0,
                              "runs": float(sum(s.seconds for s in summaries))},
              **result}
    print(markdown(common.write_outputs(args.out, NAME, result, plot)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
