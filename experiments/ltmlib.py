"""What experiments 3-5 of issue 12 share: the command line, running a grid through the sweep,
bootstrap intervals over seeds, counting distinct molecules by the similarity measure, and
reading molecules out of a run store.

Imported by ``experiments/game_selection.py``, ``ltm_accumulates.py`` and
``adjacent_possible.py`` (run as scripts: their directory is on ``sys.path``)."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from molc.dsl import nodes as n
from molc.dsl.parser import parse
from molc.evolve.similarity import Canonical, canonical, similarity_of
from molc.evolve.store import RunStore

from common import ROOT  # noqa: E402 (the scripts' directory is on sys.path)
ARM = ROOT / "molecules" / "arm" / "sweep.mol"
MOLECULES = ROOT / "molecules"

#: two molecules are the same behaviour when their similarity is at least this (1 - a tree edit
#: distance over the canonical trees, normalised by the larger tree). The innate molecules are
#: small, so one variation moves a copy far: one-step mutants of the arm's sweep actor are at
#: 0.47-1.0 of their parent (median 0.58), of the Fig. 4 actor at 0.6-1.0 (median 0.63)
#: (:func:`one_step_similarity`, written into each experiment's JSON). At 0.5 a molecule is new
#: when it is further from every earlier one than about one variation step.
THRESHOLD = 0.5
#: the thresholds every count is also reported at (1.0: distinct canonical trees)
THRESHOLDS = (0.5, 0.7, 0.9, 1.0)
#: bootstrap resamples per interval
RESAMPLES = 9999


def source(path: Path) -> tuple[str, str]:
    """(file name, text) of an innate molecule file, as a RunSpec takes it."""
    return (path.name, path.read_text())


# ---------------------------------------------------------------- statistics

@dataclass(frozen=True)
class Estimate:
    """A median over seeds with its bootstrap 95 % interval."""

    median: float
    lo: float
    hi: float
    n: int

    def json(self) -> dict[str, float | int]:
        return {"median": self.median, "lo": self.lo, "hi": self.hi, "n": self.n}

    def __str__(self) -> str:
        return f"{self.median:.3g} [{self.lo:.3g}, {self.hi:.3g}]"


def median_ci(values: Iterable[float], seed: int = 0) -> Estimate:
    """The median of the finite ``values`` and its percentile-bootstrap 95 % interval
    (``scipy.stats.bootstrap``, seeded; resampling seeds). All values equal: a point; one
    value: the value with an interval of itself; none: NaN."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if x.size == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    med = float(np.median(x))
    if x.size == 1 or np.all(x == x[0]):
        return Estimate(med, med, med, int(x.size))
    from scipy.stats import bootstrap
    res = bootstrap((x,), np.median, n_resamples=RESAMPLES, method="percentile",
                    confidence_level=0.95, random_state=np.random.default_rng(seed))
    return Estimate(med, float(res.confidence_interval.low),
                    float(res.confidence_interval.high), int(x.size))


def band(curves: Sequence[Sequence[float]], seed: int = 0) -> dict[str, list[float]]:
    """Per generation, the median over seeds and its bootstrap interval (curves of one length)."""
    est = [median_ci(col, seed) for col in zip(*curves)]
    return {"median": [e.median for e in est], "lo": [e.lo for e in est],
            "hi": [e.hi for e in est]}


def array(values: Sequence[float | None]) -> np.ndarray:
    """A float array of JSON numbers (null as NaN), for plotting."""
    return np.array([math.nan if v is None else v for v in values], dtype=float)


# ---------------------------------------------------------------- molecules of a run

def molecule(store: RunStore, id: str, cache: dict[str, n.Molecule] | None = None) -> n.Molecule:
    """The molecule ``id`` of ``store`` as parsed from its stored canonical text."""
    if cache is not None and id in cache:
        return cache[id]
    rec = store.molecule(id)
    mod = parse(rec["text"], f"<{id}>")
    mol = next(m for m in mod.molecules if m.name == rec["name"])
    if cache is not None:
        cache[id] = mol
    return mol


class Distinct:
    """Molecules counted as they arrive (in LTM order): one is new when its similarity to every
    molecule of its kind that arrived before it is below ``threshold``. The count never falls,
    and it does not depend on anything but the arrival order."""

    def __init__(self, body: Any, threshold: float = THRESHOLD) -> None:
        self.body = body
        self.threshold = threshold
        self.seen: dict[str, list[Canonical]] = {}
        self.count: dict[str, int] = {}
        self.cache: dict = {}

    def add(self, mol: n.Molecule) -> bool:
        """Count ``mol``; True when it is new."""
        c = canonical(mol, self.body)
        same = self.seen.setdefault(mol.kind, [])
        new = all(similarity_of(c, o, self.cache) < self.threshold for o in same)
        same.append(c)
        if new:
            self.count[mol.kind] = self.count.get(mol.kind, 0) + 1
        return new

    def total(self, kind: str | None = None) -> int:
        return sum(self.count.values()) if kind is None else self.count.get(kind, 0)


def ltm_curves(store: RunStore, body: Any, thresholds: Sequence[float] = THRESHOLDS,
               cache: dict[str, n.Molecule] | None = None
               ) -> dict[float, dict[str, list[int]]]:
    """Threshold -> kind (``actor``, ``game``, ``all``) -> per generation, the distinct LTM
    molecules after it (molecules loaded at creation count from generation 0)."""
    last = store.last_generation()
    G = 0 if last is None else last + 1
    moved: dict[int, list[str]] = {}
    for g, i in store.transfers():
        moved.setdefault(max(g, -1), []).append(i)
    out = {}
    for t in thresholds:
        d = Distinct(body, t)
        for i in moved.get(-1, []):
            d.add(molecule(store, i, cache))
        curves: dict[str, list[int]] = {"actor": [], "game": [], "all": []}
        for g in range(G):
            for i in moved.get(g, []):
                d.add(molecule(store, i, cache))
            for k in ("actor", "game"):
                curves[k].append(d.total(k))
            curves["all"].append(d.total())
        out[t] = curves
    return out


def one_step_similarity(path: Path, name: str, body: str, n_mutants: int = 60,
                        seed: int = 0) -> dict[str, Any]:
    """How similar a one-step mutant of molecule ``name`` of ``path`` is to it: quantiles of
    the similarity over ``n_mutants`` mutants in place (any operator but duplication, which
    leaves the molecule itself unchanged), the basis of :data:`THRESHOLD`."""
    from molc.dsl.mutate import Env, NotApplicable, mutate
    from molc.evolve.similarity import similarity
    from molc.stdlib_atoms import standard_registry
    spec = body_spec(body)
    env = Env(standard_registry(), spec)
    module = parse(path.read_text(), path.name)
    parent = module.molecule(name)
    rng = np.random.default_rng(seed)
    sims = []
    while len(sims) < n_mutants:
        try:
            m = mutate(module, rng, None, env, molecule=name)
        except NotApplicable:
            continue
        if m.op != "duplicate":
            sims.append(similarity(parent, m.module.molecule(name), spec))
    q = (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)
    return {"molecule": name, "mutants": n_mutants,
            "quantiles": dict(zip(map(str, q), np.quantile(sims, q).tolist())),
            "share_at_or_above": {str(t): float(np.mean(np.asarray(sims) >= t))
                                  for t in THRESHOLDS}}


def body_spec(name: str) -> Any:
    from molc.interpreter.bodies import get_body_spec
    return get_body_spec(name)


def cpu_seconds() -> float:
    """This process's CPU time and that of its waited-for children (the sweep's workers):
    what the JSON's ``cpu_seconds_this_call`` reports (runs a rerun skipped are not in it)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system
