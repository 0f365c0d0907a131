"""Variation operators: closure (every mutant prints, re-parses to itself and passes check),
determinism, and the paper's semantics of each operator."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from molc.dsl import nodes as n
from molc.dsl.checker import check
from molc.dsl.mutate import OPERATORS, Env, NotApplicable, mutate
from molc.dsl.parser import parse
from molc.dsl.printer import print_module
from molc.interpreter.bodies.nao_spec import nao_body_spec
from molc.stdlib_atoms import standard_registry

MOLECULES = sorted((Path(__file__).parent.parent / "molecules").glob("*.mol"))


@pytest.fixture(scope="module")
def env() -> Env:
    return Env(standard_registry(plugins=False), nao_body_spec())


def _closed(mutant: n.Module, env: Env) -> None:
    text = print_module(mutant)
    again = parse(text)
    assert again == mutant, text
    assert print_module(again) == text
    errors = [d for d in check(again, env.registry, env.body) if d.is_error]
    assert not errors, "\n".join(d.render(text) for d in errors)


@pytest.mark.parametrize("path", MOLECULES, ids=lambda p: p.stem)
@pytest.mark.parametrize("op", sorted(OPERATORS))
def test_every_operator_is_closed_on_the_innate_molecules(path: Path, op: str, env: Env) -> None:
    module = parse(path.read_text(), str(path))
    applied = 0
    for seed in range(40):
        try:
            m = mutate(module, np.random.default_rng(seed), op, env)
        except NotApplicable:
            continue
        applied += 1
        assert m.op == op and m.module != module
        _closed(m.module, env)
    # an operator either has sites in a file or has none at all, whatever the seed
    assert applied in (0, 40)


@settings(max_examples=250, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(MOLECULES), seed=st.integers(0, 2 ** 32 - 1),
       steps=st.integers(1, 12))
def test_chains_of_random_mutations_stay_closed(path: Path, seed: int, steps: int) -> None:
    """Thousands of (tree, seed) pairs: each step mutates the previous mutant."""
    env = Env(standard_registry(plugins=False), nao_body_spec())
    module = parse(path.read_text())
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        module = mutate(module, rng, None, env).module
        _closed(module, env)


def test_same_seed_same_mutant(env: Env) -> None:
    module = parse(MOLECULES[0].read_text())
    for op in OPERATORS:
        try:
            a = mutate(module, np.random.default_rng(7), op, env)
        except NotApplicable:
            continue
        b = mutate(module, np.random.default_rng(7), op, env)
        assert print_module(a.module) == print_module(b.module)
        assert a.description == b.description


def _fig4(env: Env) -> n.Module:
    return parse((Path(__file__).parent.parent / "molecules" / "reacting_to_resistance.mol")
                 .read_text())


def test_atom_copy_is_a_bypass_with_competing_sources_and_games_re_pointed(env: Env) -> None:
    module = _fig4(env)
    for seed in range(200):
        m = mutate(module, np.random.default_rng(seed), "atom_copy", env)
        if "copied atom error " in m.description:
            break
    else:
        pytest.fail("atom_copy never copied the error atom")
    actor = m.module.molecule("reacting_to_resistance")
    copy = actor.atom("error_c1")
    assert copy is not None and copy.outputs[0].key == "elbow/error_c1"
    assert n.meta_get(copy.meta, "made_by") == n.String("atom_copy of error")
    # the downstream hill climber and both games now read the parent's and the copy's key
    reward = actor.atom("climb").input("reward")
    assert [s.key for s in reward.sources] == ["elbow/error", "elbow/error_c1"]
    for game in ("elbow_surprise", "elbow_learning_progress"):
        keys = {s.key for a in m.module.molecule(game).atoms for i in a.inputs for s in i.sources}
        assert {"elbow/error", "elbow/error_c1"} <= keys
    assert n.meta_get(actor.meta, "op") == n.String("atom_copy")
    assert n.meta_get(actor.meta, "generation") == n.Number(1)


def test_specific_mutation_of_the_hill_climber_is_one_of_the_papers(env: Env) -> None:
    module = _fig4(env)
    seen = set()
    for seed in range(300):
        m = mutate(module, np.random.default_rng(seed), "atom_specific", env)
        if "copied atom climb " in m.description:
            seen.add(m.description.split("; ", 1)[1].split(":")[0])
    # Fig. 4, mutant 3: step size, probability of accepting worse, direction of optimisation
    assert {"sigma", "p_worse", "goal"} <= seen


def test_duplicate_renames_every_internal_key_and_diverges(env: Env) -> None:
    module = _fig4(env)
    m = mutate(module, np.random.default_rng(1), "duplicate", env)
    new = [x for x in m.module.molecules if x.name not in {y.name for y in module.molecules}]
    assert len(new) == 1
    copy = new[0]
    original = module.molecule(copy.name.rsplit("_d", 1)[0])
    assert "reflex" not in copy.tags
    own = {o.key for a in original.atoms for o in a.outputs}
    written = {o.key for a in copy.atoms for o in a.outputs}
    assert not (own & written), "the copy is disconnected: it writes none of the parent's keys"
    assert n.meta_get(copy.meta, "parents") == n.ListLit((n.String(original.name),))


def test_delete_never_erases_an_innate_atom_of_a_reflex(env: Env) -> None:
    module = _fig4(env)
    innate = {(m.name, a.name) for m in module.molecules if m.reflex for a in m.atoms}
    for seed in range(100):
        try:
            m = mutate(module, np.random.default_rng(seed), "delete", env)
        except NotApplicable:
            continue
        after = {(x.name, a.name) for x in m.module.molecules for a in x.atoms}
        assert innate <= after


def test_gp_operators_change_only_the_copy(env: Env) -> None:
    module = _fig4(env)
    for op in ("gp_point", "gp_subtree", "gp_constant"):
        m = mutate(module, np.random.default_rng(3), op, env)
        actor = m.module.molecule("reacting_to_resistance")
        assert actor.atom("error") == module.molecule("reacting_to_resistance").atom("error")
        assert actor.atom("error_c1").transfer != actor.atom("error").transfer


def test_frozen_molecules_are_never_changed(env: Env) -> None:
    text = (Path(__file__).parent.parent / "molecules" / "reacting_to_resistance.mol").read_text()
    text = text.replace("actor reacting_to_resistance reflex", "actor reacting_to_resistance frozen")
    module = parse(text)
    frozen = module.molecule("reacting_to_resistance")
    for seed in range(60):
        try:
            m = mutate(module, np.random.default_rng(seed), None, env)
        except NotApplicable:
            continue
        assert m.module.molecule("reacting_to_resistance") == frozen


def test_unknown_operator_is_a_key_error(env: Env) -> None:
    with pytest.raises(KeyError):
        mutate(_fig4(env), np.random.default_rng(0), "no_such_op", env)
