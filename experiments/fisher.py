"""Fisher's prediction (issue 12, experiment 1): does a game's fitness at generation t predict
the actors' progress on that game over the next k generations?

The paper chooses which games survive by "how much variance there is on that game in the actor
population" (Fisher's fundamental theorem: the rate of increase in fitness is the variance in
fitness). Runs on the planar arm (``molecules/arm/sweep.mol``, 0.5 s trials), seeds x every
game-fitness rule; for every game alive at t and at t + k (k = 1, 3, 5), its f_g at t under
*every* rule (recomputed from the stored cells with :mod:`molc.evolve.rules`, so that each rule
is a predictor on the same observations, whichever rule the run selected with) against its
progress::

    progress = (mean_a F(a, g)[t+k] - mean_a F(a, g)[t]) / sd_g

(means over the actors the game credits at each generation; ``sd_g`` the standard deviation,
ddof 0, of every F(a, g) of the game over its whole life in the run; 0 when it never varied).
Dividing by the game's own spread makes progress comparable across games of unrelated units
and unchanged by a positive affine change of a game's score; taking the spread over the game's
life rather than at t keeps the predictor out of the outcome: with the spread at t as the unit
(``progress_at_t``, reported too; undefined where nothing varied at t) a game with a larger
variance at t has a smaller progress for the same change, a bias against the variance rule built
into the measure. ``progress_rank`` is Cliff's delta of the t + k means against the t means (a
rank version, but with the same coupling to the spread at t). ``past_progress`` (t - k to t, in
``sd_g``) is a diagnostic: a rule that is high where the mean has just risen by luck will look
anti-predictive through regression to the mean.

Statistics: Spearman's rho of predictor and progress, pooled over all observations, and the
within-generation rho (ranks centred within each run and generation: does the rule order the
games that compete in one tournament?), each with a percentile-bootstrap 95 % CI resampling
whole seeds (the runs of one seed under different rules share their actors for generations; in
the runs of one selecting rule, whole runs). ``random`` (an independent uniform draw per game) is the null: its CI must cover
0. Whether a rule predicts better than the default is answered by the difference of the two rhos
with a paired CI (``against_default``). Whether the intervals are wide enough for the dependence
between observations is checked with a null that is as persistent as the rules' values (drawn
once per seed and game): its CIs must exclude 0 in about 5 % of its draws (``null_calibration``).
Writes ``OUT/fisher.json`` and ``OUT/fisher.png``.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
import expkit  # noqa: E402

from molc.evolve.loop import Options  # noqa: E402
from molc.evolve.store import RunStore  # noqa: E402
from molc.interpreter import seeds as _seeds  # noqa: E402

NAME = "fisher"
KS = (1, 3, 5)
FULL = {"seeds": list(range(10)), "generations": 30}
QUICK = {"seeds": [0, 1], "generations": 7}
#: the predictors: every rule recomputed on the stored cells (``random``: an independent draw)
PREDICTORS = expkit.RULES
#: the seed of the analysis' own random numbers (the null predictor, the bootstrap)
ANALYSIS_SEED = 12


#: the persistent null's draws and their bootstrap resamples (see :func:`null_calibration`)
CALIBRATION = (100, 400)
QUICK_CALIBRATION = (3, 50)

#: the outcomes each predictor is correlated with (see the module doc); the first is the result
OUTCOMES = ("progress", "progress_rank", "progress_at_t", "past_progress")


def progress(before: Sequence[float], after: Sequence[float], unit: float) -> float:
    """The change of the mean from the actors' F at t to t + k, in ``unit`` (0 when the unit
    is 0: a game whose F never varied saw no progress)."""
    change = float(np.mean(after) - np.mean(before))
    return 0.0 if unit == 0.0 else change / unit


def cliffs_delta(before: Sequence[float], after: Sequence[float]) -> float:
    """P(an after value > a before value) - P(<): in [-1, 1], invariant to any increasing map."""
    b, a = np.asarray(before, dtype=float), np.asarray(after, dtype=float)
    return float(np.sign(a[:, None] - b[None, :]).mean())


def _means(data: expkit.GenerationData) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    for actor in sorted(data.F):
        for game, c in data.F[actor].items():
            if math.isfinite(c.mean):
                out.setdefault(game, []).append(c.mean)
    return out


def observations(store: RunStore, run: int) -> tuple[list[dict], dict[str, Any]]:
    """One dict per (t, k, game alive at t and t + k): the predictors at t and the progress;
    and the check that the run's own rule recomputed gives what the run stored."""
    gens = expkit.generations(store)
    rule, seed = store.options["game_fitness"], store.seed
    preds, worst, compared = [], 0.0, 0
    for t, data in enumerate(gens):
        p = {r: expkit.game_fitness(r, data, np.random.default_rng([ANALYSIS_SEED, run, t]))
             for r in PREDICTORS}
        own = expkit.game_fitness(rule, data, _seeds.generator(
            _seeds.stream(seed, "generation", t, "rules")))
        for g, stored in data.stored.items():
            mine = own.get(g, math.nan)
            if math.isnan(stored) != math.isnan(mine):
                worst = math.inf
            elif not math.isnan(stored):
                worst = max(worst, abs(stored - mine) / max(1.0, abs(stored)))
            compared += 1
        preds.append(p)
    means = [_means(d) for d in gens]
    life: dict[str, list[float]] = {}
    for m in means:
        for g, values in m.items():
            life.setdefault(g, []).extend(values)
    unit = {g: float(np.std(v)) for g, v in life.items()}
    obs = []
    for k in KS:
        for t in range(len(gens) - k):
            for g in gens[t].games:
                if g not in gens[t + k].games or g not in means[t] or g not in means[t + k]:
                    continue
                values = {r: preds[t][r].get(g, math.nan) for r in PREDICTORS}
                if not all(math.isfinite(v) for v in values.values()):
                    continue          # the same observations for every predictor
                before, after = means[t][g], means[t + k][g]
                sd_t = float(np.std(before))
                past = (progress(means[t - k][g], before, unit[g])
                        if t >= k and g in means[t - k] else math.nan)
                obs.append({"run": run, "t": t, "k": k, "game": g,
                            "progress": progress(before, after, unit[g]),
                            "progress_rank": cliffs_delta(before, after),
                            "progress_at_t": progress(before, after, sd_t) if sd_t else math.nan,
                            "past_progress": past,
                            **{f"f_{r}": v for r, v in values.items()}})
    return obs, {"rule": rule, "seed": seed, "compared": compared, "max_rel_diff": worst}


def _tie_groups(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The order that sorts ``v`` and, in that order, the index of each value's group of equal
    values (for ranks of a weighted sample)."""
    order = np.argsort(v, kind="stable")
    s = v[order]
    return order, np.concatenate(([0], np.cumsum(s[1:] != s[:-1]))) if s.size else s.astype(int)


def _weighted_ranks(order: np.ndarray, group: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The average ranks each value would have in the sample that holds it ``w`` times."""
    ws = w[order]
    size = np.bincount(group, ws)
    mid = np.cumsum(size) - size + (size + 1) / 2
    out = np.empty(w.size)
    out[order] = mid[group]
    return out


def _ranks(v: np.ndarray) -> np.ndarray:
    """Average ranks (1 to n), as ``scipy.stats.rankdata`` gives, at a fraction of its cost on
    the few values of one generation."""
    return _weighted_ranks(*_tie_groups(v), np.ones(v.size))


def weighted_spearman(x: np.ndarray, y: np.ndarray) -> Callable[[np.ndarray], float]:
    """rho(w): Spearman's rho of the sample that holds observation i ``w[i]`` times (NaN below
    3 values or for a constant variable), without building it: a bootstrap resample of whole
    clusters is a weighting of the observations, and this costs O(n) per resample, not a sort
    of the concatenated resample."""
    tx, ty = _tie_groups(x), _tie_groups(y)

    def rho(w: np.ndarray) -> float:
        n = w.sum()
        if n < 3:
            return math.nan
        rx, ry = _weighted_ranks(*tx, w), _weighted_ranks(*ty, w)
        mx, my = (w @ rx) / n, (w @ ry) / n
        dx, dy = rx - mx, ry - my
        sxx, syy = w @ (dx * dx), w @ (dy * dy)
        if sxx <= 1e-12 * n or syy <= 1e-12 * n:
            return math.nan
        return float((w @ (dx * dy)) / math.sqrt(sxx * syy))
    return rho


def _statistics(obs: list[dict], runs: Mapping[int, int], k: int,
                x_of: Callable[[dict], float], outcome: str
                ) -> tuple[int, dict[str, Callable[[np.ndarray], float]], int]:
    """The pooled and within-generation Spearman rho of ``x_of(observation)`` and ``outcome``
    at lag k as functions of an index array of clusters (``runs``: run -> its cluster), so that
    a bootstrap can resample whole clusters; with the number of clusters and observations."""
    by_run: dict[int, list[dict]] = {r: [] for r in runs}
    for o in obs:
        if o["k"] == k and o["run"] in by_run and math.isfinite(o[outcome]):
            by_run[o["run"]].append(o)
    order = sorted(set(runs.values()))
    members = [[r for r in by_run if runs[r] == c] for c in order]
    xs = [np.array([x_of(o) for r in m for o in by_run[r]], dtype=float) for m in members]
    ys = [np.array([o[outcome] for r in m for o in by_run[r]], dtype=float) for m in members]
    # within-generation: centred ranks in each (run, t); a cluster's sums add up
    sxy, sxx, syy = np.zeros(len(order)), np.zeros(len(order)), np.zeros(len(order))
    for i, m in enumerate(members):
        for r in m:
            x = np.array([x_of(o) for o in by_run[r]], dtype=float)
            y = np.array([o[outcome] for o in by_run[r]], dtype=float)
            ts = np.array([o["t"] for o in by_run[r]])
            for t in np.unique(ts):
                sel = ts == t
                if sel.sum() < 2:
                    continue
                rx, ry = _ranks(x[sel]), _ranks(y[sel])
                rx, ry = rx - rx.mean(), ry - ry.mean()
                sxy[i] += rx @ ry
                sxx[i] += rx @ rx
                syy[i] += ry @ ry

    cluster = np.concatenate([np.full(x.size, i) for i, x in enumerate(xs)]).astype(int)
    rho = weighted_spearman(np.concatenate(xs), np.concatenate(ys))

    def pooled(idx: np.ndarray) -> float:
        return rho(np.bincount(idx, minlength=len(order))[cluster].astype(float))

    def within(idx: np.ndarray) -> float:
        d = math.sqrt(sxx[idx].sum() * syy[idx].sum())
        return float(sxy[idx].sum() / d) if d > 0 else math.nan

    return len(order), {"pooled": pooled, "within": within}, int(sum(x.size for x in xs))


def correlations(obs: list[dict], runs: Mapping[int, int], k: int, predictor: str,
                 outcome: str, seed: int, resamples: int) -> dict[str, dict]:
    """Pooled and within-generation Spearman rho of ``f_predictor`` and ``outcome`` at lag k,
    each with a bootstrap CI that resamples whole clusters; ``runs``: run -> its cluster (the
    seed: runs of one seed under different rules share their actors for many generations, so
    they are not independent either)."""
    clusters, stats, n = _statistics(obs, runs, k, lambda o: o[f"f_{predictor}"], outcome)
    return {name: {**expkit.cluster_interval(clusters, stat, seed=seed, resamples=resamples),
                   "n": n} for name, stat in stats.items()}


def differences(obs: list[dict], runs: Mapping[int, int], k: int, reference: str,
                outcome: str, seed: int, resamples: int) -> dict[str, dict[str, dict]]:
    """rho(predictor) - rho(``reference``) for every other predictor, pooled and within
    generations, with a *paired* cluster-bootstrap CI (both rhos on the same resampled
    clusters): whether one rule predicts better than another is a question about their
    difference, which two overlapping intervals do not answer."""
    clusters, ref, _ = _statistics(obs, runs, k, lambda o: o[f"f_{reference}"], outcome)
    out: dict[str, dict[str, dict]] = {}
    for p in PREDICTORS:
        if p == reference:
            continue
        _, other, n = _statistics(obs, runs, k, lambda o, p=p: o[f"f_{p}"], outcome)
        out[p] = {name: {**expkit.cluster_interval(
            clusters, lambda idx, a=other[name], b=ref[name]: a(idx) - b(idx),
            seed=seed, resamples=resamples), "n": n} for name in ref}
    return out


def null_calibration(obs: list[dict], seed_of: Mapping[int, int], k: int, draws: int,
                     resamples: int) -> dict[str, dict]:
    """How often the 95 % CI of a predictor that predicts nothing excludes 0 (a sound interval:
    about 5 %). The null is drawn once per (seed, game) and kept for the game's whole life and
    in every run of the seed, so it is as persistent over generations and as shared between the
    runs of a seed as the rules' values are: unlike ``random`` (a fresh draw per game and
    generation, which an interval that ignores the clustering would also cover), it exposes an
    interval too narrow for the dependence between observations. ``draws`` nulls; the
    intervals resample whole seeds (``seed_of``: run -> seed), as the results' do; the rates
    for the 95 % and the 99 % intervals."""
    keys = sorted({(seed_of[o["run"]], o["game"]) for o in obs if o["run"] in seed_of})
    out: dict[str, dict] = {}
    excluded: dict[str, int] = {}
    excluded_99: dict[str, int] = {}
    defined: dict[str, int] = {}
    for d in range(draws):
        rng = np.random.default_rng([ANALYSIS_SEED, 1000 + k, d])
        value = dict(zip(keys, rng.random(len(keys))))
        clusters, stats, _ = _statistics(
            obs, seed_of, k, lambda o, v=value: v[(seed_of[o["run"]], o["game"])], "progress")
        for name, stat in stats.items():
            e = expkit.cluster_interval(clusters, stat, seed=d, resamples=resamples)
            if e["lo"] is None or not (math.isfinite(e["lo"]) and math.isfinite(e["hi"])):
                continue
            defined[name] = defined.get(name, 0) + 1
            excluded[name] = excluded.get(name, 0) + int(e["lo"] > 0 or e["hi"] < 0)
            excluded_99[name] = excluded_99.get(name, 0) + int(e["lo_99"] > 0 or e["hi_99"] < 0)
    for name in ("pooled", "within"):
        n, x, x99 = defined.get(name, 0), excluded.get(name, 0), excluded_99.get(name, 0)
        out[name] = {"draws": n, "excluded_0": x, "rate": x / n if n else math.nan,
                     **dict(zip(("lo", "hi"), _wilson(x, n))),
                     "excluded_0_99": x99, "rate_99": x99 / n if n else math.nan,
                     **dict(zip(("lo_99", "hi_99"), _wilson(x99, n)))}
    return out


def _wilson(x: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson 95 % interval of a proportion x / n (NaN for n = 0)."""
    if n == 0:
        return math.nan, math.nan
    p = x / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def analyse(root: Path, names: Sequence[str], resamples: int,
            calibration: tuple[int, int] = (0, 0)) -> dict[str, Any]:
    """Every run under ``root`` named in ``names``: the observations and the correlations, for
    all runs together (clusters: seeds) and for the runs of each selecting rule (clusters:
    runs); each rule's rho against the default rule's (paired); the rate at which the CI of a
    persistent null excludes 0 (``calibration``: its draws and resamples); for each pair of
    rules, how many generations the runs of one seed keep the same actors (the first
    generation in which they differ)."""
    obs: list[dict] = []
    runs: list[dict] = []
    actors: dict[int, dict[str, list[tuple[str, ...]]]] = {}
    for i, name in enumerate(names):
        with RunStore.open(root / name, readonly=True) as store:
            o, check = observations(store, i)
            generations = store.last_generation() + 1
            actors.setdefault(store.seed, {})[store.options["game_fitness"]] = [
                tuple(sorted(store.members(t)[0])) for t in range(generations)]
        obs.extend(o)
        runs.append({"name": name, "generations": generations, "observations": len(o), **check})
    seed_of = {i: r["seed"] for i, r in enumerate(runs)}
    subsets = {"all": seed_of}
    for rule in expkit.RULES:
        subsets[f"selected_with_{rule}"] = {i: i for i, r in enumerate(runs) if r["rule"] == rule}
    results: dict[str, Any] = {}
    for subset, members in subsets.items():
        if not members:
            continue
        results[subset] = {}
        for outcome in OUTCOMES if subset == "all" else OUTCOMES[:1]:
            results[subset][outcome] = {}
            for k in KS:
                results[subset][outcome][f"k={k}"] = {
                    p: correlations(obs, members, k, p, outcome,
                                    seed=ANALYSIS_SEED + 100 * k, resamples=resamples)
                    for p in PREDICTORS}
    reference = Options().game_fitness
    contrasts = {f"k={k}": differences(obs, seed_of, k, reference, "progress",
                                       seed=ANALYSIS_SEED + 100 * k, resamples=resamples)
                 for k in KS} if reference in PREDICTORS else {}
    draws, null_resamples = calibration
    null = {f"k={k}": null_calibration(obs, seed_of, k, draws, null_resamples)
            for k in KS}
    mean_progress = {}
    for k in KS:
        vals = [o["progress"] for o in obs if o["k"] == k]
        mean_progress[f"k={k}"] = {"median": float(np.median(vals)) if vals else math.nan,
                                   "mean": float(np.mean(vals)) if vals else math.nan,
                                   "n": len(vals)}
    by_rule: dict[str, dict[str, dict]] = {}
    for rule in expkit.RULES:
        members = [i for i, r in enumerate(runs) if r["rule"] == rule]
        if not members:
            continue
        by_rule[rule] = {}
        for k in KS:
            per_run = [float(np.mean(v)) for v in
                       ([o["progress"] for o in obs if o["run"] == i and o["k"] == k]
                        for i in members) if v]
            by_rule[rule][f"k={k}"] = expkit.interval(per_run, np.median, seed=k,
                                                      resamples=resamples)
    same: dict[str, dict] = {}
    for i, a in enumerate(expkit.RULES):
        for b in expkit.RULES[i + 1:]:
            until = []
            for seed, sets in sorted(actors.items()):
                if a in sets and b in sets:
                    x, y = sets[a], sets[b]
                    n = min(len(x), len(y))
                    until.append(next((t for t in range(n) if x[t] != y[t]), n))
            if until:
                same[f"{a}/{b}"] = {"median": float(np.median(until)), "min": min(until),
                                    "max": max(until), "seeds": len(until)}
    return {"runs": runs, "observations": len(obs), "progress": mean_progress,
            "same_actors_across_rules": same,
            "progress_by_selecting_rule": by_rule, "correlations": results,
            "against_default": {"reference": reference, "progress": contrasts},
            "null_calibration": null}


def plot(result: dict[str, Any], path: Path) -> None:
    """rho per rule and k with the runs-bootstrap CIs: pooled and within-generation against
    the progress that follows, and pooled against the progress that led to t."""
    plt = common.pyplot()
    corr = result["correlations"]["all"]
    panels = (("progress", "pooled", "progress t → t+k, pooled"),
              ("progress", "within", "progress t → t+k, within generations"),
              ("past_progress", "pooled", "diagnostic: progress t−k → t, pooled"))
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), sharey=True)
    colours = plt.get_cmap("tab10")
    for ax, (outcome, kind, title) in zip(axes, panels):
        for j, rule in enumerate(PREDICTORS):
            for i, k in enumerate(KS):
                e = corr[outcome][f"k={k}"][rule][kind]
                x = i + (j - (len(PREDICTORS) - 1) / 2) * 0.15
                v, lo, hi = (np.nan if e[key] is None else e[key] for key in ("value", "lo", "hi"))
                ax.errorbar([x], [v], yerr=[[v - lo], [hi - v]], fmt="o", ms=4, capsize=2,
                            color=colours(j), label=rule if i == 0 else None)
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xticks(range(len(KS)), [f"k = {k}" for k in KS])
        ax.set_title(title, fontsize=10)
    axes[0].set_ylabel("Spearman ρ (f_g at t, progress)")
    axes[-1].legend(fontsize=8, title="f_g at t by rule", title_fontsize=8)
    n, seeds = len(result["runs"]), len(result["seeds"])
    fig.suptitle(f"Does a game's fitness predict the actors' progress on it? ({n} arm runs, "
                 f"{seeds} seeds; 95 % CIs resample whole seeds)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fmt(e: dict) -> str:
    v, lo, hi = e["value"], e["lo"], e["hi"]
    if v is None or not math.isfinite(v):
        return "n/a"
    if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{v:+.2f}"
    return f"{v:+.2f} [{lo:+.2f}, {hi:+.2f}]"


def _wide(e: dict) -> dict:
    """An estimate with its 99 % interval in place of the 95 % one (for :func:`_fmt`)."""
    return {**e, "lo": e.get("lo_99"), "hi": e.get("hi_99")}


def markdown(result: dict[str, Any]) -> str:
    """The result tables (Markdown): rho [95 % CI] per rule and k, for the main outcome pooled
    and within generations, every outcome pooled, and the runs of each selecting rule."""
    corr = result["correlations"]
    head = "| f_g at t | " + " | ".join(f"k = {k}" for k in KS) + " |"
    rule = "|---|" + "---|" * len(KS)

    def block(title: str, get) -> list[str]:
        lines = [f"**{title}**", "", head, rule]
        for p in PREDICTORS:
            lines.append(f"| {p} | " + " | ".join(_fmt(get(f"k={k}", p)) for k in KS) + " |")
        return lines + [""]
    out: list[str] = []
    for outcome in OUTCOMES:
        out += block(f"{outcome}, pooled ({corr['all'][outcome]['k=1']['random']['pooled']['n']}"
                     " observations at k = 1)",
                     lambda k, p, o=outcome: corr["all"][o][k][p]["pooled"])
    out += block("progress, within generations",
                 lambda k, p: corr["all"]["progress"][k][p]["within"])
    for kind in ("pooled", "within"):
        out += block(f"progress, {kind}, 99 % CI (the level the persistent null calls for)",
                     lambda k, p, s=kind: _wide(corr["all"]["progress"][k][p][s]))
    contrast = result["against_default"]
    for kind in ("pooled", "within") if contrast["progress"] else ():
        for level, get in (("95 %", dict), ("99 %", _wide)):
            ref = contrast["reference"]
            lines = [f"**rho(rule) - rho({ref}), progress, {kind}, {level} CI (paired: the "
                     "same resampled seeds)**", "", head.replace("f_g at t", "rule"), rule]
            for p in PREDICTORS:
                if p != ref:
                    lines.append(f"| {p} | " + " | ".join(
                        _fmt(get(contrast["progress"][f"k={k}"][p][kind])) for k in KS) + " |")
            out += lines + [""]
    out += ["**a persistent null (drawn once per seed and game): the share of its CIs that "
            "exclude 0 (sound: 0.05 for the 95 % CI, 0.01 for the 99 % one) [Wilson 95 %]**",
            "", head.replace("f_g at t", "rho, CI"), rule]
    for kind in ("pooled", "within"):
        for level, s in (("95 %", ""), ("99 %", "_99")):
            cells = []
            for k in KS:
                c = result["null_calibration"][f"k={k}"][kind]
                cells.append("n/a" if not c["draws"] else
                             f"{c['rate' + s]:.2f} [{c['lo' + s]:.2f}, {c['hi' + s]:.2f}] "
                             f"of {c['draws']}")
            out.append(f"| {kind}, {level} | " + " | ".join(cells) + " |")
    out.append("")
    out += ["**progress per run (mean over its games), median over the runs of each selecting "
            "rule**", "", head.replace("f_g at t", "selected with"), rule]
    for r, row in result["progress_by_selecting_rule"].items():
        out.append(f"| {r} | " + " | ".join(_fmt(row[f"k={k}"]) for k in KS) + " |")
    out.append("")
    for r in expkit.RULES:
        sub = corr.get(f"selected_with_{r}")
        if sub:
            out += block(f"progress, pooled, only the runs that selected games with {r}",
                         lambda k, p, s=sub: s["progress"][k][p]["pooled"])
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    args = expkit.arguments(NAME, __doc__, argv)
    grid = QUICK if args.quick else FULL
    seeds = args.seeds if args.seeds is not None else grid["seeds"]
    generations = args.generations or grid["generations"]
    resamples = expkit.QUICK_RESAMPLES if args.quick else expkit.RESAMPLES
    from molc.evolve import sweep
    base = expkit.arm_base()
    sources = expkit.arm_sources("arm/sweep.mol")
    base = dataclasses.replace(base, sources=tuple(f for f, _ in sources))
    specs = sweep.grid(base, seeds, sources, game_fitness=args.rules)
    args.out.mkdir(parents=True, exist_ok=True)
    root = args.out / "runs"
    t0, c0 = time.time(), time.process_time()
    summaries = common.run_grid(root, specs, generations, args.workers)
    wall = time.time() - t0
    result = analyse(root, [s.name for s in specs], resamples,
                     QUICK_CALIBRATION if args.quick else CALIBRATION)
    result = {"experiment": NAME, "quick": args.quick, "seeds": seeds,
              "rules": args.rules, "generations": generations, "ks": list(KS),
              "body": "arm", "seconds": base.seconds,
              "run_seconds": {"wall": wall, "runs": float(sum(s.seconds for s in summaries)),
                              "analysis_cpu": time.process_time() - c0},
              **result}
    print(markdown(common.write_outputs(args.out, NAME, result, plot)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
