"""Fitness of actors and games from a generation's trial scores (paper, "Actor Molecule Fitness
Assessment Loop", "Game Atom Fitness Assessment" and the paragraph on Fisher's theorem).

Pure functions of numbers: no molecules, no body, no global state (the one molc import is the
runtime's stability test, so that "stable" means the same thing everywhere).

**Cells.** ``scores[a][g]`` holds the per-trial scores of actor molecule ``a`` on game ``g``
(signed so that higher is better; NaN or ±inf = the game set nothing in that trial, left out).
:func:`cells` makes one :class:`Cell` per actor and game with at least one finite score: the
mean F(a, g), its standard error (``std(ddof=1) / sqrt(n)``; NaN when ``n`` is 1, where it is
undefined), ``n`` and whether the estimate is stable in the runtime's sense
(:func:`molc.interpreter.runtime.stably_approximated`: at least ``max(2, n_min)`` scores and
``sem <= rel_sem * |mean|``) but *without* its ``n_max`` escape: when to stop anyway is the
assessment's budget, and a cell stopped by the budget must not be reported stable. Scores are
sorted before summing, so a cell depends on the scores, not on the order of the trials. The games
of an actor with a cell are its **associated games**; an actor with none keeps an empty row.

**Actor fitness** f_a = sum over a's associated games of a's *centred rank* on the game: the
actors' means on g ranked (ties averaged, :func:`scipy.stats.rankdata`), mapped linearly to
[-0.5, 0.5] (worst -0.5, best +0.5; a game with one actor gives 0). The paper sums F(a, g)
itself, but games score in unrelated units (a distance in metres, a count of touches, a
reward of 1000 per success): a raw sum is dominated by whichever game has the largest numbers,
and a game could buy influence over selection by multiplying its output. A rank is invariant
to each game's scale and offset (any increasing map, in fact), so every game weighs the same
and f_a is commensurable across games. Centring makes a game an actor is not associated with
count as the median (0): being credited by a game is neither a reward nor a penalty in itself,
only being better or worse than the others on it. An actor with no associated game gets 0.

**Game fitness** f_g, by rule (:data:`RULES`); a game's *associated actors* are those with a
cell on it. Games listed are those of ``F`` and of ``scores``; a game credited by no actor
does not appear, and the caller treats it as unassessed (NaN).

- ``variance`` (the paper's rule, Fisher's fundamental theorem: the rate of fitness increase
  is the variance in fitness): ``Var`` (``ddof=0``) of F(a, g).mean over the associated actors;
  NaN with fewer than 2. Unstable cells count too: dropping them would favour games that are
  easy to estimate. It scales with the square of the game's units (a game that multiplies
  its score by 1000 gains 10^6).
- ``normalised``: the **reliability of the actor means**, i.e. the share of the observed
  variance of the means that is between-actor variance rather than trial noise::

      R_g = clip(1 - mean_a(e_a) / s2, 0, 1)

  with ``s2`` the variance (``ddof=1``) of the associated actors' means and ``e_a`` the
  error variance of a's mean: ``sem_a ** 2`` when ``n_a >= 2``; when ``n_a == 1`` (no
  within-actor variance) the pooled within-actor variance of the game's actors with
  ``n >= 2`` (``sum (n_a - 1) * n_a * sem_a**2 / sum (n_a - 1)``) divided by 1. For fixed true
  means the expectation of ``s2`` is their variance plus ``mean_a(e_a)``, so R_g estimates
  Var(true means) / (Var(true means) + mean noise variance): Fisher's variance in fitness,
  counted in units of what the game can tell apart. With equal trial counts it is the one-way
  ANOVA reliability of the means, 1 - MSW / MSB (ICC(1, n)). A ratio of variances of the scores,
  it is unchanged by any positive affine change ``a * x + b`` of the game's scores (rounded to
  :data:`NORMALISED_DIGITS` decimals, so that the last-bit rounding of ``a * x + b`` cannot
  reorder two games that differ only in their units: experiments/scale_invariance.py). NaN with
  fewer than 2 associated actors, or when no associated actor has 2 scores (the noise cannot
  be estimated); 0 when ``s2`` is 0 (all means equal, including all scores equal).
- ``rechenberg`` (Rechenberg 1994, the paper's first alternative): the share of the
  generation's offspring on g that are better than their parent on g. An offspring is an actor
  of ``parents`` (offspring -> parent) with a cell on g; its parent's F is the parent's cell on
  g in ``F`` if there is one, else ``previous[parent][g]``, else the offspring is not counted.
  "Better" is a strictly higher mean. NaN when no offspring is counted.
- ``entropy`` (the paper's second alternative): the Shannon entropy, in bits, of the
  offspring's means on g binned into :data:`ENTROPY_BINS` equal bins spanning the range of all
  associated actors' means on g (offspring included); 0 when that range is a point. Binning on
  the game's own range makes it affine-invariant. A bin edge is taken with a tolerance of 1e-6
  of a bin width (a score on an edge goes up), so that rounding in ``a * x + b`` cannot move a
  score across an edge. NaN when no offspring has a cell on g.
- ``random``: a uniform draw in [0, 1) from ``rng`` per game (in sorted game order): the null
  control for experiments on the other rules. The other rules never draw from ``rng``.

**Numbers.** Results are plain Python floats (the store writes them to SQLite and JSON) and do
not depend on the order of actors, games or trials. Sums and squares are taken on values scaled
by a power of two (exact), so a game that scores 1e300 gets finite means and standard errors
and every rule but ``variance`` (whose true value may exceed the largest float: inf) the same
result as at 1.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
from scipy.stats import rankdata

from molc.interpreter.runtime import stably_approximated

RULES = ("variance", "normalised", "rechenberg", "entropy", "random")
ENTROPY_BINS = 10
#: decimals ``normalised`` is rounded to: a game and its copy scaled by 1000 (not a power of
#: two) get reliabilities that differ in the last bit, and selection breaks ties by that bit;
#: 1e-10 is far below any difference the rule can resolve and far above the rounding
NORMALISED_DIGITS = 10
_EDGE_TOLERANCE = 1e-6

Scores = Mapping[str, Mapping[str, Sequence[float]]]
Table = Mapping[str, Mapping[str, "Cell"]]


@dataclass(frozen=True)
class Cell:
    """F(a, g) with its uncertainty: mean, standard error (NaN for n = 1), number of finite
    trial scores, and whether the estimate is stable."""
    mean: float
    sem: float
    n: int
    stable: bool


def _exponent(values: Sequence[float]) -> int:
    """k such that the finite values / 2**k lie in (-1, 1) (0 if all are 0 or none is finite).
    Scaling by a power of two is exact: the scaled values round as the raw ones would, and their
    sums and squares cannot overflow (a game scoring 1e300 gets a finite sem and variance)."""
    top = max((abs(v) for v in values if math.isfinite(v)), default=0.0)
    return math.frexp(top)[1] if top > 0 else 0


def _ldexp(x: float, k: int) -> float:
    """x * 2**k, inf on overflow (a variance beyond the largest float)."""
    try:
        return math.ldexp(x, k)
    except OverflowError:
        return math.copysign(math.inf, x)


def cells(scores: Scores, n_min: int = 3, rel_sem: float = 0.1) -> dict[str, dict[str, Cell]]:
    """Actor -> game -> :class:`Cell` from per-trial scores (non-finite scores left out; a game
    without a finite score has no cell; every actor of ``scores`` has a row)."""
    if n_min < 1 or not rel_sem >= 0:
        raise ValueError(f"cells: need n_min >= 1 and rel_sem >= 0, got {n_min}, {rel_sem}")
    out: dict[str, dict[str, Cell]] = {}
    for actor, games in scores.items():
        row: dict[str, Cell] = {}
        for game, values in games.items():
            xs = sorted(x for x in map(float, values) if math.isfinite(x))
            if not xs:
                continue
            k = _exponent(xs)                                   # see _exponent
            u = np.ldexp(np.asarray(xs, dtype=float), -k)
            sem = _ldexp(float(u.std(ddof=1) / math.sqrt(len(u))), k) if len(u) > 1 else math.nan
            row[game] = Cell(math.ldexp(float(u.mean()), k), sem, len(u),
                             stably_approximated(u.tolist(), n_min=n_min, rel_sem=rel_sem,
                                                 n_max=sys.maxsize))
        out[actor] = row
    return out


def _by_game(F: Table) -> dict[str, dict[str, Cell]]:
    """Game -> actor -> cell, for the cells with a finite mean and n >= 1 (actors sorted by
    name, so that no result depends on the order of ``F``)."""
    out: dict[str, dict[str, Cell]] = {}
    for actor in sorted(F):
        for game, c in F[actor].items():
            if c.n >= 1 and math.isfinite(c.mean):
                out.setdefault(game, {})[actor] = c
    return out


def centred_ranks(values: Sequence[float]) -> np.ndarray:
    """Ranks (ties averaged) mapped linearly onto [-0.5, 0.5]; a single value gives 0."""
    v = np.asarray(values, dtype=float)
    if len(v) < 2:
        return np.zeros(len(v))
    return (rankdata(v) - 1.0) / (len(v) - 1.0) - 0.5


def actor_fitness(F: Table) -> dict[str, float]:
    """f_a: the sum of a's centred ranks over its associated games (0 without any)."""
    out = {actor: 0.0 for actor in F}
    for row in _by_game(F).values():
        actors = sorted(row)
        for actor, r in zip(actors, centred_ranks([row[a].mean for a in actors])):
            out[actor] += float(r)
    return out


#: the width of the interval each game fitness rule's values lie in, where the rule bounds them
#: (``variance`` does not: it grows with the square of a game's units)
RANGES: dict[str, float] = {"normalised": 1.0, "rechenberg": 1.0,
                            "entropy": math.log2(ENTROPY_BINS), "random": 1.0}


def actor_range(F: Table) -> float:
    """The width f_a can span this generation: each game that ranks at least two actors adds
    exactly 1 (its centred ranks run from -0.5 to 0.5); at least 1, one game's width, so that
    a generation in which no game tells two actors apart still has a unit."""
    return float(max(1, sum(1 for row in _by_game(F).values() if len(row) >= 2)))


def penalty_scale(values: Sequence[float], known: float | None) -> float:
    """The unit the LTM penalty is counted in for a population whose (raw) fitness values are
    ``values``: the rule's ``known`` range where it has one (:data:`RANGES`, :func:`actor_range`),
    else the largest finite |value| (``variance``: it scales with the values, so the penalty
    keeps its meaning whatever the games' units), else 1 (every value is 0: there are no units
    to respect, and only the order the penalty makes counts). Never 0: a population tied on an
    LTM molecule's solution is penalised too (the spread of the values, the unit before, was 0
    exactly then)."""
    if known is not None:
        return float(known)
    top = max((abs(float(v)) for v in values if math.isfinite(v)), default=0.0)
    return top if top > 0 else 1.0


def _variance(row: Mapping[str, Cell]) -> float:
    if len(row) < 2:
        return math.nan
    means = [c.mean for c in row.values()]
    k = _exponent(means)
    return _ldexp(float(np.var(np.ldexp(means, -k))), 2 * k)


def _normalised(row: Mapping[str, Cell]) -> float:
    if len(row) < 2:
        return math.nan
    cs = list(row.values())
    has = [c.n >= 2 and math.isfinite(c.sem) for c in cs]         # a within-actor variance
    if not any(has):
        return math.nan
    k = _exponent([c.mean for c in cs] + [c.sem for c, h in zip(cs, has) if h])  # see _exponent
    s2 = float(np.var([math.ldexp(c.mean, -k) for c in cs], ddof=1))
    if s2 <= 0.0:
        return 0.0
    e = [math.ldexp(c.sem, -k) ** 2 if h else math.nan for c, h in zip(cs, has)]
    pooled = (sum((c.n - 1) * c.n * ei for c, ei, h in zip(cs, e, has) if h)
              / sum(c.n - 1 for c, h in zip(cs, has) if h))
    noise = [ei if h else pooled / c.n for c, ei, h in zip(cs, e, has)]
    return round(min(1.0, max(0.0, 1.0 - float(np.mean(noise)) / s2)), NORMALISED_DIGITS)


def _parent_value(parent: str, game: str, row: Mapping[str, Cell],
                  previous: Mapping[str, Mapping[str, float]]) -> float:
    if parent in row:
        return row[parent].mean
    v = previous.get(parent, {}).get(game, math.nan)
    return float(v) if v is not None else math.nan


def _rechenberg(game: str, row: Mapping[str, Cell], parents: Mapping[str, str],
                previous: Mapping[str, Mapping[str, float]]) -> float:
    better = counted = 0
    for child in sorted(set(parents) & set(row)):
        p = _parent_value(parents[child], game, row, previous)
        if math.isfinite(p):
            counted += 1
            better += row[child].mean > p
    return better / counted if counted else math.nan


def binned_entropy(values: Sequence[float], lo: float, hi: float,
                   bins: int = ENTROPY_BINS) -> float:
    """Shannon entropy (bits) of ``values`` in ``bins`` equal bins on [lo, hi] (0 for a point
    range); an edge is taken with a tolerance of 1e-6 of a bin width (the value goes up)."""
    v = np.asarray(values, dtype=float)
    if len(v) == 0:
        return math.nan
    if not hi > lo:
        return 0.0
    k = _exponent([lo, hi])                                     # see _exponent
    lo, hi, v = math.ldexp(lo, -k), math.ldexp(hi, -k), np.ldexp(v, -k)
    t = (v - lo) / (hi - lo) * bins
    near = np.round(t)
    t = np.where(np.abs(t - near) <= _EDGE_TOLERANCE, near, t)
    idx = np.clip(np.floor(t), 0, bins - 1).astype(int)
    p = np.bincount(idx, minlength=bins) / len(v)
    p = p[p > 0]
    return float(-(p * np.log2(p)).sum()) + 0.0


def _entropy(row: Mapping[str, Cell], parents: Mapping[str, str]) -> float:
    kids = [row[a].mean for a in sorted(set(parents) & set(row))]
    means = [c.mean for c in row.values()]
    return binned_entropy(kids, min(means), max(means)) if kids else math.nan


def game_fitness(rule: str, F: Table, scores: Scores, parents: Mapping[str, str],
                 previous: Mapping[str, Mapping[str, float]],
                 rng: np.random.Generator | None = None) -> dict[str, float]:
    """Game -> f_g under ``rule`` (see the module docstring for each rule's definition)."""
    if rule not in RULES:
        raise ValueError(f"unknown game fitness rule {rule!r} (one of {', '.join(RULES)})")
    by_game = _by_game(F)
    games = sorted(set(by_game) | {g for row in scores.values() for g in row})
    if rule == "random":
        if rng is None:
            raise ValueError("the random game fitness rule needs a generator (rng)")
        return {g: float(x) for g, x in zip(games, rng.random(len(games)))}
    out: dict[str, float] = {}
    for g in games:
        row = by_game.get(g, {})
        if rule == "variance":
            out[g] = _variance(row)
        elif rule == "normalised":
            out[g] = _normalised(row)
        elif rule == "rechenberg":
            out[g] = _rechenberg(g, row, parents, previous)
        else:
            out[g] = _entropy(row, parents)
    return out
