"""The incremental check variation uses (issue 10, session 8): with a generation's memo, the
shapes of a mutant are composed from per-group results (``shapes._compose``) and the per-atom
rules replay what they found per molecule; along chains of random mutants of random
populations, broken molecules included, every diagnostic (code, message, position, help,
order) and every shape is what the full check without a memo gives."""
from __future__ import annotations

import dataclasses
from importlib import resources

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from molc.dsl import nodes as n
from molc.dsl import shapes
from molc.dsl.checker import MAX_PER_CODE, Context, check
from molc.dsl.memo import Memo
from molc.dsl.mutate import Env, NotApplicable, mutate, remove_molecule, replicate
from molc.evolve import loop, vary
from molc.interpreter import seeds
from molc.interpreter.bodies.nao_spec import nao_body_spec
from molc.stdlib_atoms import AtomType, PortSpec, standard_registry
from molc.stdlib_atoms.registry import AtomRegistry

from .strategies import molecules, valid_modules


@pytest.fixture(scope="module")
def env() -> Env:
    return Env(standard_registry(plugins=False), nao_body_spec())


def _same(module: n.Module, env: Env, memo: Memo) -> bool:
    """Whether the memo's check and shapes of ``module`` are the full ones (and whether its
    shapes were composed, not worked out by the worklist)."""
    full = Context(module, env.registry, env.body)
    kept = Context(module, env.registry, env.body, memo=memo)
    atoms = tuple(w.atom for w in kept.atoms())
    composed = shapes._compose(kept, memo, atoms) is not None
    assert kept.shapes == full.shapes
    assert check(module, env.registry, env.body, memo=memo) == \
        check(module, env.registry, env.body)
    return composed


def _population(actors: int) -> tuple[n.Module, Env]:
    options = loop.Options(actors=actors, sources=loop.DEFAULT_SOURCES)
    _, _, run_env = loop._env(options.body)
    sources = [(f, resources.files("molc.molecules").joinpath(f).read_bytes())
               for f in loop.DEFAULT_SOURCES]
    module = loop.innate_module(sources, (), run_env)
    filled = vary.fill(module, seeds.generator(seeds.stream(3, "generation", 0, "fill")),
                       run_env, options.vary_params())
    return filled.module, run_env


@pytest.fixture(params=[shapes.MAX_UPSTREAM, 1], ids=["groups", "atom_by_atom"])
def upstream(request, monkeypatch) -> int:
    """The default, and 1: every molecule that reads another is evaluated atom by atom, so the
    conditions of that path are what the examples meet."""
    monkeypatch.setattr(shapes, "MAX_UPSTREAM", request.param)
    return request.param


def test_a_generation_of_mutants_is_checked_as_the_full_check_does_mostly_composed(
        upstream: int) -> None:
    module, run_env = _population(12)
    memo = Memo(run_env.registry, run_env.body)
    kept = dataclasses.replace(run_env, memo=memo)
    rng = np.random.default_rng(11)
    composed = total = 0
    for step in range(40):
        if step % 7 == 3:   # a death, as selection's removal makes
            names = [m.name for m in vary.population(module, "actor") if not m.reflex]
            try:
                module = remove_molecule(module, names[int(rng.integers(len(names)))], kept)
            except NotApplicable:
                pass
        else:               # a replicated copy, then a one-step variation of anything
            parent = module.molecules[int(rng.integers(len(module.molecules)))].name
            module, _ = replicate(module, parent, kept)
            try:
                module = mutate(module, rng, None, kept).module
            except NotApplicable:
                pass
        composed += _same(module, run_env, memo)
        total += 1
    if upstream > 1:
        assert composed >= 0.8 * total   # the composed path is the one variation takes


@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(valid_modules(), st.lists(molecules(), max_size=2), st.integers(0, 2 ** 32 - 1),
       st.integers(0, 4))
@pytest.mark.parametrize("most", [shapes.MAX_UPSTREAM, 1], ids=["groups", "atom_by_atom"])
def test_random_mutants_of_random_populations_get_the_full_diagnostics(
        most: int, module: n.Module, broken: list[n.Molecule], seed: int, where: int) -> None:
    registry, body = standard_registry(plugins=False), nao_body_spec()
    env = Env(registry, body)
    memo = Memo(registry, body)
    was, shapes.MAX_UPSTREAM = shapes.MAX_UPSTREAM, most   # not a fixture: hypothesis reruns
    try:
        _mutants(module, broken, seed, where, env, memo)
    finally:
        shapes.MAX_UPSTREAM = was


def _mutants(module: n.Module, broken: list[n.Molecule], seed: int, where: int, env: Env,
             memo: Memo) -> None:
    registry, body = env.registry, env.body
    kept = Env(registry, body, memo)
    rng = np.random.default_rng(seed)
    for _ in range(5):
        mols = list(module.molecules)
        for b in broken:   # the same broken nodes in every mutant, as a population shares
            mols.insert(min(where, len(mols)), b)
        _same(n.replace(module, molecules=tuple(mols)), env, memo)
        try:
            module = mutate(module, rng, None, kept).module
        except NotApplicable:
            break


def test_past_the_cap_and_with_did_you_means_the_replayed_diagnostics_are_the_same(
        env: Env) -> None:
    """More than MAX_PER_CODE of one code, across molecules, each with a help found by a
    did-you-mean over a loop variable: replayed from the memo they are shown, counted and
    helped exactly as found anew."""
    atom = n.Atom("a", n.TypedTransfer("constant", (n.Param("valu", n.Number(1.0)),
                                                    n.Param("siez", n.Number(2)))),
                  outputs=(n.Output("value", "k"),))
    mols = tuple(n.Molecule("actor", f"m{i}", (n.replace(atom, outputs=(
        n.Output("value", f"k{i}"),)),)) for i in range(MAX_PER_CODE + 7))
    module = n.Module(mols, n.LANGUAGE_VERSION)
    memo = Memo(env.registry, env.body)
    full = check(module, env.registry, env.body)
    assert sum(d.code == "E0102" for d in full) == MAX_PER_CODE
    assert {d.help for d in full if d.code == "E0102"} >= {"did you mean `value`?"}
    for _ in range(2):   # found, then replayed
        assert check(module, env.registry, env.body, memo=memo) == full


def test_an_atom_node_in_two_molecules_falls_back_to_the_worklist(env: Env) -> None:
    shared = n.Atom("d", n.TypedTransfer("motor", (n.Param("joints", n.ListLit(
        (n.Symbol("LElbowRoll"),))),)), inputs=(n.Input("command", (n.Source("c"),)),))
    writer = n.Atom("w", n.ExprTransfer(n.Num(0.5)), outputs=(n.Output("value", "c"),))
    module = n.Module((n.Molecule("actor", "a", (writer, shared)),
                       n.Molecule("actor", "b", (shared,))), n.LANGUAGE_VERSION)
    memo = Memo(env.registry, env.body)
    assert not _same(module, env, memo)


class _Flip(AtomType):
    """A shape hook that is not monotone: a known input gives a scalar, an unknown one a
    2-vector (what no standard type does, and what the worklist's history then shows)."""
    name = "flip"
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", None),)

    @classmethod
    def output_shapes(cls, params, inputs):
        return {"value": (2,) if inputs.get("x") is None else ()}

    def reset(self) -> None:
        pass

    def step(self, inputs, t):
        return {"value": 0.0}


def _expr(name, e, ins, out):
    """An expression atom ``name`` = ``e`` reading (input, key) pairs ``ins``, writing ``out``."""
    return n.Atom(name, n.ExprTransfer(e), tuple(n.Input(i, (n.Source(k),)) for i, k in ins),
                  (n.Output("value", out),))


def test_a_key_that_changes_once_set_is_not_taken_as_final(upstream: int) -> None:
    """``k`` is first a scalar, then (a second writer in a cycle) unknown; the game's `flip`
    ran on both, so the worklist joins a scalar and a 2-vector: unknown. Its shape on the final
    ``k`` alone would be a 2-vector; the composition must not give that."""
    registry = AtomRegistry([*standard_registry(plugins=False), _Flip])
    body = nao_body_spec()

    actor = n.Molecule("actor", "a", (
        _expr("w1", n.Num(1.0), (), "k"),
        _expr("w2", n.Vector((n.Var("y"), n.Num(1.0))), (("y", "k2"),), "k"),
        _expr("w3", n.Var("z"), (("z", "k"),), "k2"),
        _expr("go", n.Var("t"), (("t", "sense/time"),), "tick")))
    game = n.Molecule("game", "g", (
        n.Atom("f", n.TypedTransfer("flip"), (n.Input("x", (n.Source("k"),)),),
               (n.Output("value", "g/f"),)),
        _expr("s", n.Call("sum", (n.Var("v"),)), (("v", "g/f"),), "g/s")),
        fitness=n.Fitness("max", "g/s"))
    module = n.Module((actor, game), n.LANGUAGE_VERSION)
    full = Context(module, registry, body).shapes
    assert full.keys["k"] is None and full.keys["g/f"] is None
    _same(module, Env(registry, body), Memo(registry, body))


def test_a_reader_before_its_writer_is_not_evaluated_on_final_shapes(upstream: int) -> None:
    """The game comes first and its writer is in a cycle: the worklist picks the game's atom
    before ``k`` is set (unknown), then reruns it on a scalar; the composition must fall back
    or agree."""
    registry = AtomRegistry([*standard_registry(plugins=False), _Flip])
    body = nao_body_spec()

    game = n.Molecule("game", "g", (
        n.Atom("f", n.TypedTransfer("flip"), (n.Input("x", (n.Source("k"),)),),
               (n.Output("value", "g/f"),)),
        _expr("s", n.Call("sum", (n.Var("v"),)), (("v", "g/f"),), "g/s")),
        fitness=n.Fitness("max", "g/s"))
    actor = n.Molecule("actor", "a", (
        _expr("w1", n.Call("sum", (n.Var("y"),)), (("y", "k2"),), "k"),
        _expr("w2", n.Var("z"), (("z", "k"),), "k2"),
        _expr("go", n.Var("t"), (("t", "sense/time"),), "tick")))
    module = n.Module((game, actor), n.LANGUAGE_VERSION)
    _same(module, Env(registry, body), Memo(registry, body))


def test_a_constant_next_to_the_largest_float_is_never_moved_past_it() -> None:
    """Found by the property above: a Gaussian step (or the rounding to 4 digits) from
    1.7976e308 overflowed to inf, which the mutant's description could not print."""
    from molc.dsl.mutate import gp_constant
    e = n.Binary("*", n.Var("b"), n.Num(1.7976e308))
    rng = np.random.default_rng(0)
    for _ in range(50):
        try:
            new, _ = gp_constant(e, ["b"], rng)
        except NotApplicable:
            continue
        assert all(np.isfinite(x.value) for x in new.walk() if isinstance(x, n.Num))
