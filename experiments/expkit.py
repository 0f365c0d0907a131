"""What the game-fitness experiments share (``fisher.py``, ``scale_invariance.py``): the command
line, the grid of arm runs through :func:`molc.evolve.sweep.sweep`, reading a run's
per-generation tables from its store, and seeded percentile-bootstrap intervals.

Imported by the scripts from their own directory (``python experiments/NAME.py`` puts it on
``sys.path``); nothing here runs at import."""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from scipy import stats

import common  # noqa: E402 (the scripts' directory is on sys.path)
from molc.evolve import rules
from molc.evolve.loop import Options
from molc.evolve.rules import Cell
from molc.evolve.store import RunStore

#: every game-fitness rule ``molc evolve`` offers, the null ``random`` last
RULES = rules.RULES
#: percentile-bootstrap resamples of a full run (the 2.5 % and 97.5 % quantiles of 1000
#: resamples move by well under the intervals' widths)
RESAMPLES = 1000
QUICK_RESAMPLES = 200


def _rules(text: str) -> list[str]:
    chosen = [r.strip() for r in text.split(",") if r.strip()]
    unknown = [r for r in chosen if r not in RULES]
    if unknown or not chosen:
        raise argparse.ArgumentTypeError(f"rules: {text!r}; give some of {','.join(RULES)}")
    return [r for r in RULES if r in chosen]


def _generations(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 2:
        raise argparse.ArgumentTypeError(f"generations: {text!r} is not a whole number >= 2")
    return value


def arguments(name: str, doc: str, argv: Sequence[str] | None,
              extra: Callable[[argparse.ArgumentParser], None] | None = None
              ) -> argparse.Namespace:
    """The experiments' command line (:func:`common.arguments`) with ``--generations`` and
    ``--rules``; ``extra`` adds a script's own options."""
    def more(p: argparse.ArgumentParser) -> None:
        if extra is not None:
            extra(p)
        p.add_argument("--generations", type=_generations, default=None,
                       help="generations per run")
        p.add_argument("--rules", type=_rules, default=list(RULES),
                       help=f"the game-fitness rules to run, comma-separated (default: all: "
                            f"{','.join(RULES)})")
    return common.arguments(name, doc, argv, extra=more)


def arm_base(seconds: float = 0.5) -> Options:
    """The runs' options: the planar arm, half-second trials, everything else the default."""
    return Options(body="arm", seconds=seconds)


def table(cells: Sequence[tuple]) -> dict[str, dict[str, Cell]]:
    """Actor -> game -> :class:`Cell` from a store's ``cells(generation)`` rows."""
    out: dict[str, dict[str, Cell]] = {}
    for actor, game, mean, sem, n, stable in cells:
        out.setdefault(actor, {})[game] = Cell(mean, sem, n, stable)
    return out


@dataclass(frozen=True)
class GenerationData:
    """What one generation of a run assessed, from its store."""

    actors: tuple[str, ...]
    games: tuple[str, ...]
    F: dict[str, dict[str, Cell]]             # actor -> game -> cell
    parents: dict[str, str]                   # actor born this generation -> its parent
    previous: dict[str, dict[str, float]]     # parent -> game -> its last F before
    stored: dict[str, float]                  # game -> f_g as the run recorded it
    scored: frozenset[str] = frozenset()      # games that credited an actor in some trial


def generations(store: RunStore) -> list[GenerationData]:
    """Every recorded generation of ``store``, as the loop saw it when it computed f_g (the
    parents and previous F the offspring rules compare with)."""
    last = store.last_generation()
    out = []
    for t in range(0 if last is None else last + 1):
        actors, games, _ = store.members(t)
        ids = {store.molecule(g)["name"]: g for g in games}
        scored = frozenset(ids[name] for trial in store.trials(t)
                           for name, who in trial["credited"].items() if who and name in ids)
        parents = {}
        if t > 0:
            for a in actors:
                rec = store.molecule(a)
                if rec["born"] == t and rec["parents"]:
                    parents[a] = rec["parents"][0]
        out.append(GenerationData(
            tuple(actors), tuple(games), table(store.cells(t)), parents,
            store.previous_cells(sorted(set(parents.values())), before=t),
            {g: f for g, (f, _) in store.fitness(t)["games"].items()}, scored))
    return out


def game_fitness(rule: str, data: GenerationData,
                 rng: np.random.Generator | None = None) -> dict[str, float]:
    """f_g of every game of ``data`` under ``rule`` (:func:`molc.evolve.rules.game_fitness`
    on the stored cells; NaN for a game without a value). The games the rule lists are those
    that credited an actor, as in the loop (the order of ``random``'s draws depends on it)."""
    scores = {"": {g: [] for g in data.scored}}
    f = rules.game_fitness(rule, data.F, scores, data.parents, data.previous, rng)
    return {g: f.get(g, math.nan) for g in data.games}


def interval(values: Sequence[float], statistic: Callable[..., Any] = np.median,
             seed: int = 0, resamples: int = RESAMPLES) -> dict[str, float]:
    """``statistic`` of ``values`` (NaN left out) with a seeded percentile-bootstrap 95 % CI:
    ``{"value", "lo", "hi", "n"}``; the interval is the value itself when all values are equal
    and NaN with fewer than 2 values."""
    x = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    value = float(statistic(x)) if x.size else math.nan
    if x.size < 2 or np.all(x == x[0]):
        lo = hi = value if x.size >= 2 else math.nan
    else:
        res = stats.bootstrap((x,), statistic, n_resamples=resamples, method="percentile",
                              random_state=np.random.default_rng(seed))
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return {"value": value, "lo": lo, "hi": hi, "n": int(x.size)}


def cluster_interval(n_clusters: int, statistic: Callable[[np.ndarray], float],
                     seed: int = 0, resamples: int = RESAMPLES) -> dict[str, float]:
    """``statistic(clusters)`` (an index array into ``n_clusters`` clusters: seeds or runs) with
    a seeded percentile-bootstrap 95 % CI that resamples whole clusters (observations within one
    run are not independent), and the 99 % one (``lo_99``, ``hi_99``: with few clusters the
    percentile interval is too narrow, and experiment 1's calibration calls for the wider one);
    NaN resamples (a statistic undefined on that draw) are left out and counted as
    ``undefined``."""
    idx = np.arange(n_clusters)
    value = float(statistic(idx))
    rng = np.random.default_rng(seed)
    draws = np.array([statistic(rng.integers(0, n_clusters, n_clusters))
                      for _ in range(resamples if n_clusters >= 2 else 0)], dtype=float)
    ok = draws[np.isfinite(draws)]
    q = [float(x) for x in np.quantile(ok, [0.025, 0.975, 0.005, 0.995])] if ok.size \
        else [math.nan] * 4
    return {"value": value, "lo": q[0], "hi": q[1], "lo_99": q[2], "hi_99": q[3],
            "clusters": n_clusters, "undefined": int(draws.size - ok.size)}


def arm_sources(name: str) -> tuple[tuple[str, str], ...]:
    """``((file name, text),)`` of a packaged molecule file (``arm/sweep.mol``)."""
    from importlib import resources
    return ((Path(name).name, resources.files("molc.molecules").joinpath(name).read_text()),)
