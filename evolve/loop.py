"""One generation after another: the paper's loop (lines 3-10), resumable from its store.

A generation g (the paper's pseudo-code, "Overall architecture"):

1. the population module (actors, games and the long-term memory, all in one working memory)
   is cut into units of molecules that can affect each other through memory, and each unit's
   trials run until its actors' fitness is stably approximated or its share of the trial
   budget is spent (:mod:`molc.evolve.assess`, lines 4-6);
2. F(a, g), the actors' fitness f_a and the games' fitness f_g are computed
   (:mod:`molc.evolve.rules`, line 7); molecules similar to the long-term memory are penalised
   (:func:`molc.evolve.similarity.penalties`);
3. a molecule that has been the best of its kind for ``fixation`` generations moves to LTM
   (:mod:`molc.evolve.ltm`, line 10);
4. the worst are replaced by mutated offspring of tournament winners (:mod:`molc.evolve.vary`,
   lines 8-9);
5. everything is written to the run store in one transaction (:mod:`molc.evolve.store`), then
   the readable dumps are derived from the store.

Nothing here holds state that the store does not: the population of the next generation is
stored as text, the actors' learned state as pickles, and every random number comes from the
run's seed tree by the generation's index (``seeds.stream(seed, "generation", g, ...)``), so a
run resumed after a crash continues exactly as if it had never stopped.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import pickle
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from molc.dsl import nodes as n
from molc.dsl.diagnostics import MolError
from molc.dsl.mutate import Env, molecule_id
from molc.dsl.parser import ParseCache
from molc.dsl.printer import print_module, print_molecule
from molc.interpreter import seeds

from . import assess as _assess
from . import rules as _rules
from . import vary as _vary
from .ltm import Fixation, fit_ltm, to_ltm
from .similarity import penalties
from .dumps import write_dumps
from .store import Born, Generation, RunStore

log = logging.getLogger(__name__)

#: the innate molecules ``molc evolve`` starts from without a file: the paper's Fig. 4 actor and
#: its games, and the innate games of the paper's examples, on the fixed-torso NAO
DEFAULT_SOURCES = ("reacting_to_resistance.mol", "innate_games.mol")


@dataclass(frozen=True)
class Options:
    """What defines a run (stored with it: a resumed run must be given the same). ``workers``
    and ``generations`` are not part of it: they change how long and where, not what."""

    body: str = "nao"
    mode: str = "fixed"
    seconds: float = 2.0
    seed: int = 0
    actors: int = 8
    games: int = 6
    game_fitness: str = "entropy"
    selection: str = "tournament"
    min_trials: int = 3
    max_trials: int = 6
    budget: int | None = None
    rel_sem: float = 0.1
    fixation: int = 5
    similarity_weight: float = 0.5
    replace: float = 0.25
    tournament: int = 3
    a_rate: float = 0.8
    m_rate: float = 0.2
    delete_rate: float = 0.15
    max_atoms: int = 16
    max_sources: int = 4
    max_molecule_bytes: int = 8192
    #: False: the innate games stay the game population (never removed, varied or moved to
    #: LTM; still assessed and crediting actors): the control without game evolution
    evolve_games: bool = True
    sources: tuple[str, ...] = ()      # the files the innate molecules came from (for the record)
    ltm: str | None = None             # the LTM file loaded at the start, if any

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["sources"] = list(self.sources)
        return d

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "Options":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown run options {', '.join(unknown)}")
        d = dict(d)
        d["sources"] = tuple(d.get("sources", ()))
        return cls(**d)

    def settings(self) -> _assess.Settings:
        body_options = {"mode": self.mode} if self.body == "nao" else {}
        return _assess.Settings(body=self.body, body_options=body_options, seconds=self.seconds,
                                min_trials=self.min_trials, max_trials=self.max_trials,
                                rel_sem=self.rel_sem, budget=self.budget)

    def vary_params(self) -> _vary.VaryParams:
        return _vary.VaryParams(actors=self.actors, games=self.games, replace=self.replace,
                                tournament=self.tournament, a_rate=self.a_rate,
                                m_rate=self.m_rate, delete_rate=self.delete_rate,
                                max_atoms=self.max_atoms, max_sources=self.max_sources,
                                max_molecule_bytes=self.max_molecule_bytes,
                                selection=self.selection, evolve_games=self.evolve_games)


class UsageError(ValueError):
    """Options or inputs that cannot start a run (the CLI's exit 2): one line."""


@dataclass(frozen=True)
class Summary:
    """One generation, as the command line reports it."""

    generation: int
    actors: int
    games: int
    ltm: int
    trials: int
    best: dict[str, float]       # game id -> best F(a, g) mean this generation
    mean: dict[str, float]       # game id -> mean F(a, g) over the actors credited by it
    births: int
    deaths: int
    transfers: int
    faults: int
    seconds: float = field(compare=False)
    best_actor: float = math.nan  # the best f_a (a sum of centred ranks over its games)

    def line(self) -> str:
        return (f"generation {self.generation}: {self.actors} actors, {self.games} games, "
                f"LTM {self.ltm}; {self.trials} trials; best f_a {self.best_actor:.3g}; "
                f"{self.births} born, {self.deaths} removed, {self.transfers} to LTM, "
                f"{self.faults} faults ({self.seconds:.1f} s)")


def _seed_int(seed: int, *names: seeds.Name) -> int:
    return int(seeds.stream(seed, *names).generate_state(1, np.uint64)[0]) >> 1


def _id(mol: n.Molecule) -> str:
    v = n.meta_get(mol.meta, "id")
    return v.value if isinstance(v, n.String) and v.value else mol.name


def _with_id(mol: n.Molecule, op: str) -> n.Molecule:
    """``mol`` with an id (innate molecules may come without one)."""
    if isinstance(n.meta_get(mol.meta, "id"), n.String):
        return mol
    return n.replace(mol, meta=n.meta_set(mol.meta, "id", n.String(molecule_id(mol, "", op))))


def _env(body: str) -> tuple[Any, Any, Env]:
    from molc.interpreter.bodies import get_body_spec
    from molc.stdlib_atoms import standard_registry
    registry, spec = standard_registry(), get_body_spec(body)
    return registry, spec, Env(registry, spec)


def innate_module(sources: Sequence[tuple[str, bytes | str]], ltm: Sequence[n.Molecule],
                  env: Env) -> n.Module:
    """The innate molecules of ``sources`` (name, text) and the LTM molecules in one module,
    checked together; :class:`MolError` for errors in a file, :class:`UsageError` for names
    that clash across files."""
    from molc.api import load_strict
    molecules: list[n.Molecule] = []
    where: dict[str, str] = {}
    for name, text in sources:
        module = load_strict(text, name, env.registry, env.body).module
        for mol in module.molecules:
            if mol.name in where:
                raise UsageError(f"molecule `{mol.name}` is in both {where[mol.name]} and {name}")
            where[mol.name] = name
            molecules.append(_with_id(n.strip_spans(mol), "innate"))
    fitted, notes = fit_ltm(ltm, molecules, env.registry, env.body)
    for note in notes:
        log.warning("%s", note)
    for mol in fitted:
        if all(mol is not given for given in ltm):  # changed to fit: a molecule of its own
            mol = n.replace(mol, meta=n.meta_set(mol.meta, "id", n.String(
                molecule_id(mol, _id(mol), "fit_ltm"))))
        mol = _with_id(n.strip_spans(mol), "ltm")
        if mol.name in where:
            same = next(i for i, m in enumerate(molecules) if m.name == mol.name)
            if _id(molecules[same]) != _id(mol):
                raise UsageError(f"LTM molecule `{mol.name}` has the name of another molecule "
                                 f"in {where[mol.name]}")
            del molecules[same]  # an innate molecule an earlier run moved to LTM: it is there
        where[mol.name] = "the LTM"
        molecules.append(mol)
    module = n.Module(molecules=tuple(molecules))
    from molc.api import check
    errors = [d for d in check(module, env.registry, env.body, "<population>") if d.is_error]
    if errors:
        raise MolError(errors, print_module(module))
    if not any(m.kind == "actor" and "frozen" not in m.tags for m in module.molecules):
        raise UsageError("the innate molecules have no actor molecule to evolve")
    if not any(m.kind == "game" and "frozen" not in m.tags for m in module.molecules):
        raise UsageError("the innate molecules have no game molecule to evolve")
    return module


def _born(mol: n.Molecule, generation: int, parents: tuple[str, ...] = (),
          op: str | None = None, change: str | None = None) -> Born:
    return Born(_id(mol), mol.kind, mol.name, print_molecule(mol), parents, op, change,
                generation, mol.reflex)


def start(directory: Path, options: Options, sources: Sequence[tuple[str, bytes | str]],
          ltm: Sequence[n.Molecule] = ()) -> RunStore:
    """A new run in ``directory``: the innate population, filled up to its sizes by
    replication (generation 0's variation stream), written to a new store."""
    if options.game_fitness not in _rules.RULES:
        raise UsageError(f"unknown game fitness rule {options.game_fitness!r} (one of "
                         f"{', '.join(_rules.RULES)})")
    _, _, env = _env(options.body)
    module = innate_module(sources, ltm, env)
    rng = seeds.generator(seeds.stream(options.seed, "generation", 0, "fill"))
    filled = _vary.fill(module, rng, env, options.vary_params())
    module = _stamp_born(filled.module, [o.name for o in filled.born], 0)
    made = {o.name: o for o in filled.born}
    initial = []
    for mol in module.molecules:
        o = made.get(mol.name)
        parent = module.molecule(o.parent) if o is not None else None
        initial.append(_born(mol, 0, (_id(parent),) if parent is not None else (),
                             o.op if o else None, o.change if o else None))
    return RunStore.create(directory, options.to_json(), options.seed, initial,
                           print_module(module))


class Evolution:
    """A run in progress: its store, and what the next generation starts from."""

    def __init__(self, store: RunStore, workers: int = 1, backend: str = "process",
                 address: str | None = None, unit_timeout: float | None = None) -> None:
        self.store = store
        self.options = Options.from_json(store.options)
        self.workers = max(1, int(workers))
        #: where the units run (:func:`~molc.evolve.assess.make_pool`: this process, a process
        #: pool, Ray actors), kept across generations (its workers keep their bodies).
        #: Execution settings: the results do not depend on them, except a unit that
        #: hits ``unit_timeout`` (a fault). :meth:`close` stops it.
        self.pool = _assess.make_pool(backend, self.workers, address, unit_timeout)
        #: molecule text -> parsed molecule (the dumps' parse cache)
        self._parsed: dict[str, n.Molecule] = {}
        #: the population's molecules parsed once each, not again every generation
        self._parse = ParseCache()
        self.registry, self.spec, self.env = _env(self.options.body)
        last = store.last_generation()
        self.next = 0 if last is None else last + 1
        self.text = store.population_text()
        actors, _, ltm = store.alive()
        self.states: dict[str, bytes] = {}
        for mid in (*actors, *ltm):
            state = store.state(mid)
            if state is not None:
                self.states[mid] = pickle.dumps(state, protocol=4)
        # the fixation streaks, replayed from the history
        self.fixation = Fixation(self.options.fixation)
        for g in range(self.next):
            self.fixation.update(store.best(g))

    def close(self) -> None:
        """Stop the pool's workers (the store is the caller's to close)."""
        self.pool.close()

    def step(self, progress: Callable[[int], None] | None = None) -> Summary:
        """Run generation ``self.next`` and commit it."""
        g, o = self.next, self.options
        t0 = time.perf_counter()
        module = self._parse.parse(self.text, "<population>")
        frozen = [m for m in module.molecules if "frozen" in m.tags]
        actors = [m for m in module.molecules if m.kind == "actor" and "frozen" not in m.tags]
        games = [m for m in module.molecules if m.kind == "game" and "frozen" not in m.tags]
        ids = {m.name: _id(m) for m in module.molecules}
        names = {v: k for k, v in ids.items()}

        # 1. fitness assessment
        units = _assess.units(module, self.registry, self.spec)
        states = {m.name: pickle.loads(self.states[ids[m.name]])
                  for m in (*actors, *frozen) if ids[m.name] in self.states}
        results = _assess.assess(self.text, units, states, o.settings(),
                                 _seed_int(o.seed, "generation", g, "assess"), self.workers,
                                 progress, self.pool, module)
        t1 = time.perf_counter()

        # 2. F(a, g), f_a, f_g, the LTM penalty
        scores: dict[str, dict[str, list[float]]] = {}
        for r in results:
            for mol, by_game in r.scores.items():
                for game, xs in by_game.items():
                    scores.setdefault(ids[mol], {})[ids[game]] = list(xs)
        cells = _rules.cells(scores, n_min=o.min_trials, rel_sem=o.rel_sem)
        f_a = _rules.actor_fitness(cells)
        born_now = {m: self.store.molecule(m) for m in (ids[a.name] for a in actors)}
        parents = {m: rec["parents"][0] for m, rec in born_now.items()
                   if g > 0 and rec["born"] == g and rec["parents"]}
        previous = self.store.previous_cells(sorted(set(parents.values())), before=g)
        f_g = _rules.game_fitness(o.game_fitness, cells, scores, parents, previous,
                                  seeds.generator(seeds.stream(o.seed, "generation", g, "rules")))
        ltm_actors = [m for m in frozen if m.kind == "actor"]
        ltm_games = [m for m in frozen if m.kind == "game"]
        pen = {**penalties(actors, ltm_actors, self.spec),
               **penalties(games, ltm_games, self.spec)}
        fit_a = {a.name: f_a.get(ids[a.name], math.nan) for a in actors}
        fit_g = {m.name: f_g.get(ids[m.name], math.nan) for m in games}
        pen_a = _penalty(fit_a, pen, o.similarity_weight, _rules.actor_range(cells))
        pen_g = _penalty(fit_g, pen, o.similarity_weight, _rules.RANGES.get(o.game_fitness))
        sel_a = {k: v - pen_a[k] for k, v in fit_a.items()}
        sel_g = {k: v - pen_g[k] for k, v in fit_g.items()}

        # 3. long-term memory
        reflex = {ids[m.name] for m in module.molecules if m.reflex}.__contains__
        best = {"actor": _best({ids[k]: v for k, v in sel_a.items()}, reflex),
                "game": _best({ids[k]: v for k, v in sel_g.items()}, reflex)
                if o.evolve_games else None}  # fixed games never move to LTM
        transfers = self.fixation.update(best)
        moved = {names[t] for t in transfers}
        module = n.replace(module, molecules=tuple(to_ltm(m) if m.name in moved else m
                                                   for m in module.molecules))
        t2 = time.perf_counter()

        # 4. replication and mutation
        varied = _vary.vary(module, {k: v for k, v in sel_a.items() if k not in moved},
                            {k: v for k, v in sel_g.items() if k not in moved},
                            seeds.generator(seeds.stream(o.seed, "generation", g, "vary")),
                            self.env, o.vary_params())
        varied = dataclasses.replace(varied, module=_stamp_born(
            varied.module, [off.name for off in varied.born], g + 1))
        t3 = time.perf_counter()

        # the learned state the next generation starts from
        learned: dict[str, bytes] = {ids[t]: self.states[ids[t]] for t in
                                     (m.name for m in frozen) if ids[t] in self.states}
        for r in results:
            for mol, st in r.states.items():
                learned[ids[mol]] = pickle.dumps(st, protocol=4)
        new_ids = {m.name: _id(m) for m in varied.module.molecules}
        born = []
        for off in varied.born:
            child = varied.module.molecule(off.name)
            parent_id = ids.get(off.parent, new_ids.get(off.parent))
            born.append(_born(child, g + 1, (parent_id,) if parent_id else (), off.op, off.change))
            parent_state = learned.get(parent_id) if parent_id else None
            if parent_state is not None and child.kind == "actor" and off.inherited:
                inherited = _inherit(pickle.loads(parent_state), off)
                if inherited["atoms"]:
                    learned[new_ids[off.name]] = pickle.dumps(inherited, protocol=4)
        alive = {new_ids[m.name] for m in varied.module.molecules
                 if m.kind == "actor" or "frozen" in m.tags}
        self.states = {k: v for k, v in sorted(learned.items()) if k in alive}
        removed = tuple(ids[r] for r in varied.removed)
        frozen_ids = {ids[m.name] for m in frozen}

        # 5. the record
        trials = tuple({**t.to_json(), "unit": r.key,
                        "molecule_id": ids.get(t.molecule) if t.molecule else None}
                       for r in results for t in r.trials)
        faults = tuple({**f.to_json(), "molecule": ids.get(f.molecule),
                        "molecule_name": f.molecule} for r in results for f in r.faults)
        stable = sum(1 for r in results for v in r.stable.values() if v)
        text = print_module(varied.module)
        rec = Generation(
            generation=g,
            actors=tuple(ids[a.name] for a in actors),
            games=tuple(ids[m.name] for m in games),
            ltm=tuple(ids[m.name] for m in frozen),
            trials=trials,
            cells=tuple((a, gm, c.mean, c.sem, c.n, c.stable)
                        for a, by in sorted(cells.items()) for gm, c in sorted(by.items())),
            actor_fitness=tuple((ids[k], fit_a[k], pen_a[k]) for k in sorted(fit_a)),
            game_fitness=tuple((ids[k], fit_g[k], pen_g[k]) for k in sorted(fit_g)),
            faults=faults,
            transfers=tuple(transfers),
            removed=removed,
            born=tuple(born),
            states=tuple((k, v) for k, v in sorted(self.states.items()) if k not in frozen_ids),
            counts={"trials": len(trials), "stable": stable,
                    "budget_hit": sum(1 for r in results if r.budget_hit),
                    "units": len(results), "faults": len(faults),
                    **{k: int(v) for k, v in sorted(varied.counts.items())}},
            timings={"assess": t1 - t0, "rules": t2 - t1, "vary": t3 - t2,
                     "record": time.perf_counter() - t3},
            best=best,
            text=text)
        self.store.record(rec)
        # the dumps parse the molecules of the population just assessed: its chunks are parsed
        self._parsed.update(self._parse.molecules())
        write_dumps(self.store, self.store.directory, self._parsed)
        self.text = text
        self.next = g + 1
        by_game: dict[str, list[float]] = {}
        for by in cells.values():
            for game, c in by.items():
                by_game.setdefault(game, []).append(c.mean)
        return Summary(g, len(actors), len(games), len(frozen), len(trials),
                       {k: max(v) for k, v in by_game.items()},
                       {k: float(np.mean(v)) for k, v in by_game.items()},
                       len(born), len(removed), len(transfers), len(faults),
                       time.perf_counter() - t0,
                       max((v for v in fit_a.values() if math.isfinite(v)), default=math.nan))


def _stamp_born(module: n.Module, names: Sequence[str], generation: int) -> n.Module:
    """The offspring ``names`` with ``meta born = generation`` and their id made again over it:
    a name freed by a removal can be given again to a copy of the same parent with the same
    change, and the run's generation keeps their ids apart."""
    wanted = set(names)
    out = []
    for mol in module.molecules:
        if mol.name in wanted:
            meta = n.meta_set(mol.meta, "born", n.Number(generation))
            parents = n.meta_get(meta, "parents")
            op = n.meta_get(meta, "op")
            parent = parents.items[0].value if isinstance(parents, n.ListLit) and parents.items \
                else ""
            mol = n.replace(mol, meta=meta)
            mol = n.replace(mol, meta=n.meta_set(meta, "id", n.String(molecule_id(
                mol, parent, op.value if isinstance(op, n.String) else ""))))
        out.append(mol)
    return n.replace(module, molecules=tuple(out))


def _penalty(fitness: Mapping[str, float], similarity: Mapping[str, float], weight: float,
             known: float | None) -> dict[str, float]:
    """The LTM penalty of each molecule in its population's own units: ``weight`` × its
    similarity to LTM × the fitness rule's scale (:func:`molc.evolve.rules.penalty_scale`: the
    rule's ``known`` range, or for a rule without one the population's largest |fitness|), so
    that the penalty means the same whatever a rule's or a game's units, and does not vanish
    when the population ties (the spread of its fitness, the scale before, did: a population
    that had converged on an LTM molecule's solution was not penalised at all)."""
    scale = _rules.penalty_scale(list(fitness.values()), known)
    return {k: weight * float(similarity.get(k, 0.0)) * scale for k in fitness}


def _best(fitness: Mapping[str, float], reflex: Callable[[str], bool]) -> str | None:
    """The id of the best non-reflex molecule by its penalised fitness (ties: the smaller id);
    None if none is finite. The same function replays the fixation history from the store."""
    pool = [(-v, k) for k, v in fitness.items() if math.isfinite(v) and not reflex(k)]
    return min(pool)[1] if pool else None


def _inherit(state: Mapping[str, Any], off: Any) -> dict[str, Any]:
    """An offspring's learned state from its parent's: the atoms the operator copied unchanged
    (``off.inherited``: child atom -> parent atom), their competing sources' strengths with the
    parent's keys mapped to the copy's (``off.keys``)."""
    atoms = {c: state["atoms"][p] for c, p in sorted(off.inherited.items())
             if p in state.get("atoms", {})}
    strengths = {c: {inp: {off.keys.get(k, k): w for k, w in by_key.items()}
                     for inp, by_key in state["strengths"][p].items()}
                 for c, p in sorted(off.inherited.items()) if p in state.get("strengths", {})}
    return {"atoms": atoms, "strengths": strengths}


def evolve(directory: Path, generations: int, workers: int = 1,
           on_generation: Callable[[Summary], None] | None = None,
           progress: Callable[[int], None] | None = None, backend: str = "process",
           address: str | None = None, unit_timeout: float | None = None) -> list[Summary]:
    """Continue the run in ``directory`` to ``generations`` generations in total (the
    execution settings as :class:`Evolution` takes them)."""
    store = RunStore.open(directory)
    run = None
    try:
        run = Evolution(store, workers, backend, address, unit_timeout)
        out = []
        while run.next < generations:
            s = run.step(progress)
            out.append(s)
            if on_generation is not None:
                on_generation(s)
        return out
    finally:
        if run is not None:
            run.close()
        store.close()
