"""Selection, replication and mutation (evolve/vary.py) and the replication and removal of a
molecule (dsl/mutate.py): closure under check, reflexes kept, population sizes and bloat
bounded over long runs, determinism, fitness pressure."""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from molc.dsl import nodes as n
from molc.dsl.checker import check
from molc.dsl.mutate import Env, NotApplicable, diverge, remove_molecule, replicate
from molc.dsl.params import written_keys
from molc.dsl.parser import parse
from molc.dsl.printer import print_module, transfer_text
from molc.evolve.vary import MAX_ATTEMPTS, VaryParams, fill, own_bytes, population, vary
from molc.interpreter.bodies import get_body_spec
from molc.stdlib_atoms import standard_registry

ROOT = Path(__file__).parent.parent / "molecules"


@pytest.fixture(scope="module")
def env() -> Env:
    return Env(standard_registry(), get_body_spec("nao"))


@pytest.fixture(scope="module")
def innate() -> n.Module:
    """The packaged molecules in one working memory: one reflex actor, five games."""
    mods = [parse((ROOT / f"{f}.mol").read_text(), f)
            for f in ("reacting_to_resistance", "innate_games")]
    return n.replace(mods[0], molecules=mods[0].molecules + mods[1].molecules)


def _errors(module: n.Module, env: Env) -> list:
    return [d for d in check(module, env.registry, env.body) if d.is_error]


def _canonical(module: n.Module) -> None:
    text = print_module(module)
    assert parse(text) == module
    assert print_module(parse(text)) == text


def _others(module: n.Module, mol: n.Molecule, env: Env) -> set[str]:
    return {env.body.resolve(k) for m in module.molecules if m is not mol for a in m.atoms
            for k in written_keys(a, env.registry)}


def _competing(module: n.Module, mol: n.Molecule, env: Env) -> int:
    """The most sources on one input of ``mol`` that no other molecule writes."""
    others = _others(module, mol, env)
    return max((sum(env.body.resolve(s.key) not in others for s in i.sources)
                for a in mol.atoms for i in a.inputs), default=0)


def _within_bounds(module: n.Module, env: Env, params: VaryParams) -> None:
    for m in module.molecules:
        assert len(m.atoms) <= params.max_atoms, m.name
        assert _competing(module, m, env) <= params.max_sources, m.name
        assert own_bytes(m, _others(module, m, env), env) <= params.max_molecule_bytes, m.name


def _random_fitness(module: n.Module, kind: str, rng: np.random.Generator) -> dict[str, float]:
    return {m.name: float(rng.random()) for m in population(module, kind)}


# ---------------------------------------------------------------- replicate, remove_molecule

def test_replicate_is_an_exact_copy_on_fresh_keys_with_its_readers_wired(innate, env) -> None:
    out, name = replicate(innate, "reacting_to_resistance", env)
    parent, copy = innate.molecule("reacting_to_resistance"), out.molecule(name)
    assert name not in {m.name for m in innate.molecules}
    assert "reflex" not in copy.tags and out.molecule("reacting_to_resistance").reflex
    assert [m.name for m in out.molecules].index(name) == 1  # right after its parent
    assert [a.name for a in copy.atoms] == [a.name for a in parent.atoms]
    assert [transfer_text(a.transfer) for a in copy.atoms] == \
        [transfer_text(a.transfer) for a in parent.atoms]
    own = {o.key for a in parent.atoms for o in a.outputs}
    new = {o.key for a in copy.atoms for o in a.outputs}
    assert len(new) == len(own) and not own & new
    # what it read from itself it reads from itself; the body as before
    reads = {s.key for a in copy.atoms for i in a.inputs for s in i.sources}
    assert not reads & own and {"sense/LElbowRoll", "sense/time"} <= reads
    # the games that observed the parent observe the copy too
    error = copy.atom("error").outputs[0].key
    for game in ("elbow_surprise", "elbow_learning_progress"):
        keys = [s.key for a in out.molecule(game).atoms for i in a.inputs for s in i.sources]
        assert "elbow/error" in keys and error in keys
    assert n.meta_get(copy.meta, "op") == n.String("replicate")
    assert n.meta_get(copy.meta, "parents") == n.ListLit((n.String("reacting_to_resistance"),))
    assert not _errors(out, env)
    _canonical(out)
    with pytest.raises(KeyError):
        replicate(innate, "nobody", env)


def test_diverge_changes_one_thing_in_the_molecule_only(innate, env) -> None:
    out, name = replicate(innate, "elbow_surprise", env)
    for seed in range(20):
        new, what = diverge(out, name, env, np.random.default_rng(seed))
        assert what
        changed = [m.name for m, was in zip(new.molecules, out.molecules) if m != was]
        assert changed == [name]
        before, after = out.molecule(name), new.molecule(name)
        atoms = sum(a != b for a, b in zip(before.atoms, after.atoms))
        assert atoms + (before.fitness != after.fitness) == 1
        _canonical(new)


def test_remove_molecule_drops_the_sources_that_read_it(innate, env) -> None:
    out, name = replicate(innate, "reacting_to_resistance", env)
    back = remove_molecule(out, name, env)
    assert back.molecule(name) is None
    assert back == innate
    for m in ("reacting_to_resistance", "elbow_surprise", "cog_motion"):
        with pytest.raises(NotApplicable):  # reflexes are never erased
            remove_molecule(innate, m, env)
    with pytest.raises(KeyError):
        remove_molecule(innate, "nobody", env)


def test_remove_molecule_refuses_to_leave_a_reader_without_a_source(innate, env) -> None:
    out, name = replicate(innate, "reacting_to_resistance", env)
    error = out.molecule(name).atom("error").outputs[0].key
    # a game that reads the copy's error only
    game = out.molecule("elbow_learning_progress")
    atom = game.atoms[0]
    only = n.replace(atom.inputs[0], sources=(n.Source(error),))
    game = n.replace(game, atoms=(n.replace(atom, inputs=(only,)),) + game.atoms[1:])
    out = n.replace(out, molecules=tuple(game if m.name == game.name else m
                                         for m in out.molecules))
    assert not _errors(out, env)
    with pytest.raises(NotApplicable, match="only source"):
        remove_molecule(out, name, env)
    assert remove_molecule(out, "elbow_learning_progress", env).molecule(name) is not None


def test_remove_molecule_never_takes_an_innate_source_from_a_reflex(innate, env) -> None:
    actor = n.replace(innate.molecule("reacting_to_resistance"), tags=())
    module = n.replace(innate, molecules=(actor,) + innate.molecules[1:])
    out, name = replicate(module, "reacting_to_resistance", env)
    # elbow_surprise (a reflex) reads elbow/error first, innately, and the copy's error next
    with pytest.raises(NotApplicable, match="innate source of reflex elbow_surprise"):
        remove_molecule(out, "reacting_to_resistance", env)
    assert remove_molecule(out, name, env) == module


# ---------------------------------------------------------------- fill

def test_fill_replicates_the_innate_molecules_round_robin(innate, env) -> None:
    params = VaryParams(actors=4, games=11)
    v = fill(innate, np.random.default_rng(0), env, params)
    assert len(population(v.module, "actor")) == 4
    assert len(population(v.module, "game")) == 11
    assert v.removed == () and v.counts["gave_up"] == 0
    games = [m.name for m in innate.molecules if m.kind == "game"]
    assert [o.parent for o in v.born if o.parent != "reacting_to_resistance"] == games + games[:1]
    assert not _errors(v.module, env)
    _canonical(v.module)
    # a population at its size is left alone
    again = fill(v.module, np.random.default_rng(1), env, params)
    assert again.module == v.module and again.born == ()


def test_offspring_lineage_is_one_step_from_the_parent(innate, env) -> None:
    ops = set()
    for seed in range(2, 6):  # several fills, so that both families are drawn
        v = fill(innate, np.random.default_rng(seed), env, VaryParams(actors=6, games=10))
        for o in v.born:
            mol, parent = v.module.molecule(o.name), v.module.molecule(o.parent)
            parent_id = n.meta_get(parent.meta, "id")
            parent_id = parent_id.value if parent_id else parent.name
            assert n.meta_get(mol.meta, "parents") == n.ListLit((n.String(parent_id),))
            assert n.meta_get(mol.meta, "op") == n.String(o.op)
            assert n.meta_get(mol.meta, "change") == n.String(o.change)
            assert n.meta_get(mol.meta, "generation") == n.Number(1)
            assert "reflex" not in mol.tags
            ops.add(o.op)
    assert "duplicate" in ops and ops & {"atom_copy", "atom_specific", "crossover"}


def test_inherited_maps_exactly_the_atoms_copied_unchanged(innate, env) -> None:
    module = fill(innate, np.random.default_rng(4), env, VaryParams(actors=8, games=12)).module
    rng = np.random.default_rng(5)
    seen_new = seen_changed = 0
    for _ in range(6):
        v = vary(module, _random_fitness(module, "actor", rng), _random_fitness(module, "game", rng),
                 rng, env, VaryParams(actors=8, games=12))
        parents = module
        module = v.module
        for o in v.born:
            child, parent = module.molecule(o.name), parents.molecule(o.parent)
            for a in child.atoms:
                p = parent.atom(a.name)
                same = p is not None and transfer_text(p.transfer) == transfer_text(a.transfer) \
                    and [i.name for i in p.inputs] == [i.name for i in a.inputs] \
                    and [x.name for x in p.outputs] == [x.name for x in a.outputs]
                assert (a.name in o.inherited) == same, (o.change, a.name)
                if same:
                    assert o.inherited[a.name] == a.name
                seen_new += p is None
                seen_changed += p is not None and not same
                for out in a.outputs if p is not None else ():
                    assert o.keys[p.output(out.name).key] == out.key
            assert len(o.keys) == sum(len(a.outputs) for a in parent.atoms
                                      if child.atom(a.name) is not None)
    assert seen_new and seen_changed


# ---------------------------------------------------------------- vary

def test_removal_takes_the_worst_non_reflex_nan_first_ties_by_name(innate, env) -> None:
    params = VaryParams(actors=8, games=8, replace=0.25)
    module = fill(innate, np.random.default_rng(0), env, params).module
    actors = sorted(m.name for m in population(module, "actor") if not m.reflex)
    games = sorted(m.name for m in population(module, "game") if not m.reflex)
    fa = {name: 1.0 for name in actors}
    fa["reacting_to_resistance"] = -100.0  # the reflex: worst, yet never removed
    fa[actors[-1]] = math.nan              # unassessed: ranks last of all
    fa[actors[3]] = -1.0
    fg = {name: float(i) for i, name in enumerate(reversed(games))}
    v = vary(module, fa, fg, np.random.default_rng(1), env, params)
    assert set(v.removed) == {actors[-1], actors[3], games[-1], games[-2]}
    # ties broken by name: with equal fitness the first names go
    flat = vary(module, dict.fromkeys(actors, 0.0), dict.fromkeys(games, 0.0),
                np.random.default_rng(1), env, params)
    assert set(flat.removed) == set(actors[:2]) | set(games[:2])


def test_random_selection_differs_from_tournament(innate, env) -> None:
    module = fill(innate, np.random.default_rng(0), env, VaryParams(actors=8, games=8)).module
    fa = {m.name: float(i) for i, m in enumerate(population(module, "actor"))}
    fg = {m.name: float(i) for i, m in enumerate(population(module, "game"))}
    t = vary(module, fa, fg, np.random.default_rng(7), env, VaryParams(actors=8, games=8))
    r = vary(module, fa, fg, np.random.default_rng(7), env,
             VaryParams(actors=8, games=8, selection="random"))
    assert t.removed != r.removed and print_module(t.module) != print_module(r.module)
    # tournament parents are never the worst survivor when the tournament is the population
    big = VaryParams(actors=8, games=8, tournament=64)
    v = vary(module, fa, fg, np.random.default_rng(7), env, big)
    survivors = [name for name in fa if name not in v.removed]
    assert {o.parent for o in v.born if o.parent in fa} == {max(survivors, key=fa.__getitem__)}


def test_vary_is_deterministic_for_a_seed(innate, env) -> None:
    params = VaryParams(actors=6, games=6)

    def run(seed: int) -> tuple:
        rng = np.random.default_rng(seed)
        fit = np.random.default_rng(seed + 1)
        module = fill(innate, rng, env, params).module
        log = []
        for _ in range(8):
            v = vary(module, _random_fitness(module, "actor", fit),
                     _random_fitness(module, "game", fit), rng, env, params)
            module = v.module
            log.append((v.born, v.removed, v.counts))
        return print_module(module), log

    assert run(3) == run(3)
    assert run(3)[0] != run(4)[0]


_IN_A_PROCESS = """
import hashlib, sys
import numpy as np
from molc.dsl import nodes as n
from molc.dsl.mutate import Env
from molc.dsl.parser import parse
from molc.dsl.printer import print_module
from molc.evolve.vary import VaryParams, fill, population, vary
from molc.interpreter.bodies import get_body_spec
from molc.stdlib_atoms import standard_registry
env = Env(standard_registry(), get_body_spec("nao"))
mods = [parse(open(p).read()) for p in sys.argv[1:]]
module = n.replace(mods[0], molecules=mods[0].molecules + mods[1].molecules)
params = VaryParams(actors=4, games=7)
rng, fit = np.random.default_rng(1), np.random.default_rng(2)
module = fill(module, rng, env, params).module
for _ in range(5):
    module = vary(module, {m.name: float(fit.random()) for m in population(module, "actor")},
                  {m.name: float(fit.random()) for m in population(module, "game")},
                  rng, env, params).module
print(hashlib.sha256(print_module(module).encode()).hexdigest())
"""


def test_vary_is_the_same_in_every_process() -> None:
    files = [str(ROOT / f"{f}.mol") for f in ("reacting_to_resistance", "innate_games")]
    digests = {subprocess.run([sys.executable, "-c", _IN_A_PROCESS, *files], check=True,
                              capture_output=True, text=True, env={**os.environ,
                                                                   "PYTHONHASHSEED": str(h)},
                              ).stdout for h in (1, 2)}
    assert len(digests) == 1


def test_a_targeted_offspring_changes_only_itself_and_the_sources_wired_to_it(innate, env) -> None:
    base = fill(innate, np.random.default_rng(0), env, VaryParams(actors=5, games=7)).module
    for seed in range(12):
        # one short of its size, nothing replaced: exactly one offspring
        params = VaryParams(actors=6 if seed % 2 else 5, games=7 if seed % 2 else 8, replace=0.0)
        v = vary(base, {}, {}, np.random.default_rng(seed), env, params)
        assert len(v.born) == 1 and v.removed == ()
        child = v.module.molecule(v.born[0].name)
        new_keys = {k for a in child.atoms for k in written_keys(a, env.registry)}
        assert [m.name for m in v.module.molecules if m is not child] == \
            [m.name for m in base.molecules]
        for before in base.molecules:
            after = v.module.molecule(before.name)
            assert n.replace(after, atoms=()) == n.replace(before, atoms=())
            assert [a.name for a in after.atoms] == [a.name for a in before.atoms]
            for a, b in zip(after.atoms, before.atoms):
                assert n.replace(a, inputs=()) == n.replace(b, inputs=())
                assert len(a.inputs) == len(b.inputs)
                for i, j in zip(a.inputs, b.inputs):
                    assert i.sources[:len(j.sources)] == j.sources
                    assert {s.key for s in i.sources[len(j.sources):]} <= new_keys


def _long_run(innate: n.Module, env: Env, generations: int, seed: int) -> None:
    params = VaryParams(actors=8, games=8)
    rng = np.random.default_rng(seed)
    fit = np.random.default_rng(seed + 1000)
    module = fill(innate, rng, env, params).module
    reflexes = {m.name for m in innate.molecules if m.reflex}
    sizes = []
    for g in range(generations):
        v = vary(module, _random_fitness(module, "actor", fit),
                 _random_fitness(module, "game", fit), rng, env, params)
        module = v.module
        assert len(population(module, "actor")) == params.actors, (g, v.counts)
        assert len(population(module, "game")) == params.games, (g, v.counts)
        assert reflexes <= {m.name for m in module.molecules if m.reflex}
        assert len(v.born) == len(v.removed) and v.counts["gave_up"] == 0
        _within_bounds(module, env, params)
        assert not _errors(module, env), g
        sizes.append(max(len(m.atoms) for m in module.molecules))
    _canonical(module)
    assert max(sizes) > 6  # the operators did grow molecules: the bounds were tested


def test_sizes_stay_bounded_over_30_generations_of_random_fitness(innate, env) -> None:
    _long_run(innate, env, 30, seed=11)


@pytest.mark.slow
def test_sizes_stay_bounded_over_300_generations_of_random_fitness(innate, env) -> None:
    _long_run(innate, env, 300, seed=12)


ARM = """language 1
actor reach reflex {
  atom target = constant(value=[0.4]) {
    out value -> reach/target
  }
  atom drive = motor(joints=[Elbow], mode=absolute) {
    in command <- reach/target
  }
  atom miss = expr abs(angle - 0.4) {
    in angle <- sense/Elbow
    out value -> reach/miss
  }
}
game close reflex {
  atom e = expr x {
    in x <- reach/miss
    out value -> close/miss
  }
  fitness min <- close/miss
}
"""


def test_vary_on_another_body_and_a_game_observing_every_copy() -> None:
    env = Env(standard_registry(), get_body_spec("arm"))
    module = parse(ARM)
    params = VaryParams(actors=8, games=4)
    rng = np.random.default_rng(0)
    module = fill(module, rng, env, params).module
    for g in range(15):
        v = vary(module, _random_fitness(module, "actor", rng), _random_fitness(module, "game", rng),
                 rng, env, params)
        module = v.module
        assert [len(population(module, k)) for k in ("actor", "game")] == [8, 4]
        assert module.molecule("reach").reflex and not _errors(module, env)
        _within_bounds(module, env, params)
    # every game reads the miss of every actor (copies of copies included)
    misses = {o.key for m in population(module, "actor") for a in m.atoms for o in a.outputs
              if o.key.startswith("reach/miss")}
    close = module.molecule("close")
    assert {s.key for s in close.atoms[0].inputs[0].sources} == misses


def test_fitness_pressure_on_size_shrinks_molecules(innate, env) -> None:
    """A toy: fitness = -(number of atoms). From a population grown under random selection,
    tournament selection shrinks the molecules while the random control does not."""
    rng = np.random.default_rng(3)
    params = VaryParams(actors=8, games=6, selection="random")
    module = fill(innate, rng, env, params).module
    for _ in range(20):
        module = vary(module, {}, {}, rng, env, params).module

    def mean_atoms(m: n.Module) -> float:
        return float(np.mean([len(x.atoms) for x in m.molecules]))

    grown = mean_atoms(module)
    ends = {}
    for selection in ("tournament", "random"):
        m, r = module, np.random.default_rng(5)
        p = VaryParams(actors=8, games=6, selection=selection)
        for _ in range(12):
            f = {x.name: -float(len(x.atoms)) for x in m.molecules}
            m = vary(m, f, f, r, env, p).module
        ends[selection] = mean_atoms(m)
    assert ends["tournament"] < grown - 1.0
    assert ends["tournament"] < ends["random"] - 0.5


def test_an_offspring_beyond_a_bound_is_redrawn_and_counted(innate, env) -> None:
    # every innate molecule prints to more than 200 bytes: no offspring can be made
    params = VaryParams(actors=2, games=6, max_molecule_bytes=200)
    v = fill(innate, np.random.default_rng(0), env, params)
    assert v.born == () and v.module == innate
    assert v.counts["gave_up"] == 2 and v.counts["redraws"] == 2 * MAX_ATTEMPTS
    assert 0 < v.counts["redraw_max_bytes"] <= v.counts["refused_size"]
    # a bound on atoms: the copies stay within it (A-type copies add one atom)
    params = VaryParams(actors=12, games=6, max_atoms=5)
    v = fill(innate, np.random.default_rng(0), env, params)
    assert all(len(m.atoms) <= 5 for m in v.module.molecules)
    assert v.counts["redraw_max_atoms"] > 0 and v.counts["gave_up"] == 0


def test_a_population_above_its_size_is_brought_down_to_it(innate, env) -> None:
    module = fill(innate, np.random.default_rng(0), env, VaryParams(actors=9, games=9)).module
    v = vary(module, {}, {}, np.random.default_rng(1), env, VaryParams(actors=5, games=9))
    assert len(population(v.module, "actor")) == 5
    kinds = [module.molecule(name).kind for name in v.removed]
    assert kinds.count("actor") == 4 and kinds.count("game") == 3  # ceil(0.25 * 9)
    assert [module.molecule(o.parent).kind for o in v.born] == ["game"] * 3
    assert len(population(v.module, "game")) == 9 and not _errors(v.module, env)


def test_reflex_only_populations_and_frozen_molecules_are_left_alone(innate, env) -> None:
    frozen = n.replace(innate.molecule("arm_motion"), tags=("frozen",))
    module = n.replace(innate, molecules=tuple(frozen if m.name == "arm_motion" else m
                                               for m in innate.molecules))
    params = VaryParams(actors=1, games=4, replace=1.0)
    v = vary(module, {}, {}, np.random.default_rng(0), env, params)
    assert v.module.molecule("reacting_to_resistance") == module.molecule("reacting_to_resistance")
    assert v.module.molecule("arm_motion") == frozen
    assert "arm_motion" not in {o.parent for o in v.born} | set(v.removed)
    assert set(v.removed) == {"elbow_learning_progress", "elbow_compression_progress"}
    assert len(population(v.module, "game")) == 4


@pytest.mark.parametrize("bad", [dict(replace=1.5), dict(tournament=0), dict(a_rate=-1.0),
                                 dict(a_rate=0.0, m_rate=0.0, delete_rate=0.0),
                                 dict(selection="best"), dict(max_atoms=0), dict(actors=-1)])
def test_bad_parameters_are_refused(bad) -> None:
    with pytest.raises(ValueError):
        VaryParams(**{"actors": 4, "games": 4, **bad})
