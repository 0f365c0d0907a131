"""Variation operators: closure (every mutant prints, re-parses to itself and passes check),
determinism, and the paper's semantics of each operator."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from molc.dsl import nodes as n
from molc.dsl.checker import check
from molc.dsl.checker import MAX_ATOMS_PER_MOLECULE
from molc.dsl.mutate import OPERATORS, Env, NotApplicable, TooLarge, molecule_id, mutate
from molc.dsl.mutate import keys as mutate_keys
from molc.dsl.mutate import size as mutate_size
from molc.dsl.parser import parse
from molc.dsl.printer import print_module
from molc.dsl.shapes import compatible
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


# ---------------------------------------------------------------- targeted variation (issue 8)

@pytest.mark.parametrize("op", ["atom_copy", "atom_specific", "gp_point", "gp_subtree",
                                "gp_constant", "delete"])
def test_an_operator_acts_on_the_molecule_and_atom_it_is_given(op: str, env: Env) -> None:
    module = _fig4(env)
    atom, molecule = "error", "reacting_to_resistance"
    if op == "delete":  # a bypass to delete (no atom of Fig. 4 can go alone)
        module = mutate(module, np.random.default_rng(0), "atom_copy", env, atom="climb").module
        atom = "climb_c1"
    for seed in range(15):
        m = mutate(module, np.random.default_rng(seed), op, env, molecule=molecule, atom=atom)
        assert m.op == op and m.molecule == molecule
        # no other molecule changed, beyond readers of a copied key getting the copy's key
        for before in module.molecules:
            if before.name != molecule:
                after = m.module.molecule(before.name)
                assert after.meta == before.meta
                assert [a.name for a in after.atoms] == [a.name for a in before.atoms]
                assert [a.transfer for a in after.atoms] == [a.transfer for a in before.atoms]
        assert f"atom {atom}" in m.description or f"of atom {atom}" in m.description \
            or f"copied atom {atom} " in m.description, m.description
        _closed(m.module, env)


def test_duplicate_and_crossover_take_a_molecule(env: Env) -> None:
    module = _fig4(env)
    m = mutate(module, np.random.default_rng(0), "duplicate", env, molecule="elbow_surprise")
    assert m.molecule == "elbow_surprise_d1"
    assert m.module.molecule("elbow_surprise_d1") is not None
    m = mutate(module, np.random.default_rng(0), "crossover", env, atom="elbow_learning_progress.total")
    assert "crossed atom total of elbow_learning_progress with total" in m.description
    _closed(m.module, env)


def test_a_target_without_a_site_or_unknown_is_refused(env: Env) -> None:
    module = _fig4(env)
    with pytest.raises(NotApplicable):  # the climber has no expression
        mutate(module, np.random.default_rng(0), "gp_point", env,
               molecule="reacting_to_resistance", atom="climb")
    with pytest.raises(KeyError):
        mutate(module, np.random.default_rng(0), None, env, molecule="nope")
    with pytest.raises(KeyError):  # `total` is in both games
        mutate(module, np.random.default_rng(0), None, env, atom="total")
    with pytest.raises(KeyError):
        mutate(module, np.random.default_rng(0), None, env, molecule="elbow_surprise", atom="x")


def test_without_a_target_the_site_is_random(env: Env) -> None:
    module = _fig4(env)
    sites = {mutate(module, np.random.default_rng(s), "atom_copy", env).description.split(";")[0]
             for s in range(40)}
    assert len(sites) >= 4


# ---------------------------------------------------------------- ids and names (issue 8)

def test_molecule_ids_come_from_lineage_and_content(env: Env) -> None:
    module = _fig4(env)
    a = mutate(module, np.random.default_rng(4), "atom_copy", env)
    b = mutate(module, np.random.default_rng(4), "atom_copy", env)
    mol = a.module.molecule(a.molecule)
    ident = n.meta_get(mol.meta, "id").value
    assert re.fullmatch(rf"{a.molecule}-[0-9a-f]{{16}}", ident)
    assert n.meta_get(b.module.molecule(b.molecule).meta, "id").value == ident
    # the id is the hash of parent, operator and the printed molecule: recomputed, it agrees
    assert molecule_id(mol, a.molecule, "atom_copy") == ident
    # a different change of the same parent has another id, and the child's child names it
    kids = [mutate(module, np.random.default_rng(s), "atom_copy", env,
                   molecule="reacting_to_resistance") for s in range(30)]
    ids = {n.meta_get(k.module.molecule(k.molecule).meta, "id").value for k in kids}
    assert len(ids) == len({print_module(k.module) for k in kids}) > 5
    c = mutate(a.module, np.random.default_rng(1), "atom_copy", env, molecule=a.molecule)
    child = c.module.molecule(a.molecule)
    assert n.meta_get(child.meta, "parents") == n.ListLit((n.String(ident),))
    assert n.meta_get(child.meta, "generation") == n.Number(2)


def test_fresh_names_do_not_grow_with_lineage_depth(env: Env) -> None:
    module = _fig4(env)
    name = "elbow_learning_progress"
    for depth in range(1, 6):
        m = mutate(module, np.random.default_rng(depth), "duplicate", env, molecule=name)
        name = m.molecule
        assert name == f"elbow_learning_progress_d{depth}"
        module = m.module
    keys = {o.key for mol in module.molecules for a in mol.atoms for o in a.outputs}
    assert "elbow_learning_progress/progress_d5" in keys
    assert not any("_d1_d" in k for k in keys), sorted(keys)
    atom = "error"
    for depth in range(1, 6):
        m = mutate(module, np.random.default_rng(depth), "atom_copy", env,
                   molecule="reacting_to_resistance", atom=atom)
        module = m.module
        atom = m.description.split(" as ")[1].split(";")[0]
        assert atom == f"error_c{depth}"
    assert "elbow/error_c5" in {o.key for a in module.molecule("reacting_to_resistance").atoms
                                for o in a.outputs}


# ---------------------------------------------------------------- size limits (issue 14, item 7)

def _lineage(module: n.Module, env: Env, steps: int, seed: int) -> tuple[n.Module, int]:
    """``steps`` successive mutants (a refused step keeps the parent); how many were refused."""
    rng = np.random.default_rng(seed)
    refused = 0
    for _ in range(steps):
        try:
            module = mutate(module, rng, None, env).module
        except TooLarge:
            refused += 1
        assert len(print_module(module).encode()) <= mutate_size.MAX_MUTANT_BYTES
    return module, refused


@pytest.mark.slow
def test_a_long_lineage_stays_under_the_file_limit(env: Env, monkeypatch) -> None:
    """300 successive mutants against a budget the lineage reaches early (the real one is the
    same code path, 7/8 of E0009's 1 MiB): every mutant fits, checks and round-trips."""
    monkeypatch.setattr(mutate_size, "MAX_MUTANT_BYTES", 6_000)
    module, refused = _lineage(_fig4(env), env, 320, seed=11)
    assert refused > 0  # the budget was reached and held
    _closed(module, env)


def test_no_operator_writes_a_file_check_refuses_for_its_size(env: Env) -> None:
    # a valid module just under the operators' budget: any duplicate would pass it (built as
    # trees: parsing 900 KB of text is slow)
    values = ", ".join(f"{i / 7:.6f}" for i in range(2000))
    small = parse("language 1\nactor big {\n" + "\n".join(
        f"  atom a{i} = constant(value=[{values}]) {{ in trigger <- sense/time "
        f"out value -> big/a{i} }}" for i in range(4)) + "\n}\n"
        "game g { atom s = expr sum(x) { in x <- big0/a0 out value -> g/s } "
        "atom t = accumulate(op=sum) { in x <- g/s out value -> g/t } "
        "fitness max <- g/t }\n")
    big, game = small.molecules

    def molecule(k: int) -> n.Molecule:
        return n.replace(big, name=f"big{k}", atoms=tuple(
            n.replace(a, outputs=(n.replace(a.outputs[0], key=f"big{k}/{a.name}"),))
            for a in big.atoms))
    one = len(print_module(n.replace(small, molecules=(molecule(0),))).encode())
    count = mutate_size.MAX_MUTANT_BYTES // one
    module = n.replace(small, molecules=tuple(map(molecule, range(count))) + (game,))
    size = len(print_module(module).encode())
    assert mutate_size.MAX_MUTANT_BYTES - one < size <= mutate_size.MAX_MUTANT_BYTES
    assert not [d for d in check(module, env.registry, env.body) if d.is_error]
    with pytest.raises(TooLarge, match="bytes"):
        mutate(module, np.random.default_rng(0), "duplicate", env, molecule="big3")
    # with no operator named, a refused one gives way to one that fits (a deletion or a copy)
    m = mutate(module, np.random.default_rng(0), None, env, attempts=50)
    assert len(print_module(m.module).encode()) <= mutate_size.MAX_MUTANT_BYTES


def test_no_operator_makes_a_molecule_of_too_many_atoms(env: Env) -> None:
    atoms = "\n".join(f"  atom a{i} = constant(value=1.0) {{ in trigger <- sense/time "
                      f"out value -> m/a{i} }}" for i in range(MAX_ATOMS_PER_MOLECULE))
    module = parse(f"language 1\nactor m {{\n{atoms}\n}}\n"
                   "game g { atom t = accumulate(op=sum) { in x <- m/a0 out value -> g/t } "
                   "fitness max <- g/t }\n")
    with pytest.raises(TooLarge, match="atoms"):
        mutate(module, np.random.default_rng(0), "atom_copy", env, molecule="m")


def test_a_sensor_is_rebound_to_any_sensor_its_port_takes(env: Env) -> None:
    """The key mutation's preferred pool (session 6): sensors of every family whose shape the
    reading port takes, not only those of the old key's family and exact shape."""
    body, none = env.body, set()
    scalars = sorted(k for k, s in body.sensors.items() if compatible(
        tuple(s.shape), ()))
    assert mutate_keys._sensor_pool("sense/LElbowRoll", env, none, ((),)) == scalars
    assert any(k.startswith("vision/") for k in scalars)      # a ball's visibility, too
    assert mutate_keys._sensor_pool("sense/com", env, none, None) == sorted(body.sensors)
    # an expr atom (its result shape follows its inputs): the old key's shape, any family
    same = mutate_keys._sensor_pool("vision/red_ball", env, {"vision/red_ball"}, ())
    assert same and all(tuple(body.sensors[k].shape) == (2,) for k in same)
    # what the types say: accumulate measures any vector, a hill climber's reward is one number
    games = parse((Path(__file__).parent.parent / "molecules" / "innate_games.mol").read_text())
    moved = games.molecule("cog_motion").atom("moved")
    assert mutate_keys.accepted_shapes(moved, "x", env) is None
    expr_atom = games.molecule("arm_motion").atom("angles")
    assert mutate_keys.accepted_shapes(expr_atom, "pitch", env) == ()


def test_the_cog_game_reaches_the_papers_adjacent_games_in_one_step(env: Env) -> None:
    """Diverging the CoG game (its one input rebound) gives a game of a ball's retinal motion
    (the paper's game 4) and of a joint's angle (game 5) among its one-step variants (before
    session 6, 70 % of the draws kept to the other 3-vector sensors), and every variant
    checks."""
    from molc.dsl.mutate import diverge
    games = parse((Path(__file__).parent.parent / "molecules" / "innate_games.mol").read_text())
    module = n.Module(molecules=(games.molecule("cog_motion"),))
    rebound = []
    for seed in range(300):
        out, what = diverge(module, "cog_motion", env, np.random.default_rng(seed))
        m = re.search(r"input x: sense/com -> (\S+)", what)
        if m:
            rebound.append(m.group(1))
            _closed(out, env)
    keys = set(rebound)
    assert any(k.startswith("vision/") and tuple(env.body.sensors[k].shape) == (2,) for k in keys)
    assert any(k in env.body.sensors and env.body.sensors[k].shape == () and
               k.startswith("sense/L") for k in keys)
    # most rebinds leave the 3-vectors (uniform over the 93 sensors the port takes: 6 % stay);
    # the family-and-shape draw kept 66 % of them there (68 of 103 with these seeds)
    other = sum(1 for k in rebound
                if k not in env.body.sensors or tuple(env.body.sensors[k].shape) != (3,))
    assert other > 0.5 * len(rebound)
