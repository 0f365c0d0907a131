"""The LTM similarity (issue 10, item 6): identity 1, symmetry, bounds, a metric distance; a
renamed or reordered molecule is the same molecule; a one-step mutant is nearer its parent than
unrelated molecules are; what the molecule reads from the body counts; the tree edit distance
against its recursive definition; the penalties."""
from __future__ import annotations

import itertools
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from molc.dsl import nodes as n
from molc.dsl.checker import check
from molc.dsl.expressions import BUILTIN_NAMES, FUNCTIONS
from molc.dsl.mutate import Env, NotApplicable, mutate
from molc.dsl.parser import parse
from molc.evolve import similarity as sim
from molc.evolve.ltm import to_ltm
from molc.evolve.similarity import penalties, similarity
from molc.interpreter.bodies import BODY_NAMES, get_body_spec
from molc.interpreter.bodies.nao_spec import nao_body_spec
from molc.stdlib_atoms import standard_registry

sys.path.insert(0, str(Path(__file__).resolve().parent))
import strategies as S  # noqa: E402

FILES = sorted((Path(__file__).parent.parent / "molecules").glob("*.mol"))
PROPERTY = settings(derandomize=True, deadline=None, database=None, max_examples=80,
                    suppress_health_check=[HealthCheck.too_slow])


@lru_cache(maxsize=1)
def env() -> Env:
    return Env(standard_registry(plugins=False), nao_body_spec())


@lru_cache(maxsize=None)
def modules() -> tuple[n.Module, ...]:
    return tuple(parse(f.read_text(), str(f)) for f in FILES)


def packaged() -> list[n.Molecule]:
    return [m for module in modules() for m in module.molecules]


@lru_cache(maxsize=None)
def mutants(seeds: int) -> tuple[tuple[n.Molecule, n.Molecule], ...]:
    """(parent, child) for one-step mutants of every packaged molecule, operator drawn at random;
    the child is the molecule whose lineage names the parent (a duplicate's copy, or the parent
    itself changed)."""
    out = []
    for module in modules():
        for parent in module.molecules:
            for seed in range(seeds):
                try:
                    m = mutate(module, np.random.default_rng(seed), None, env(),
                               molecule=parent.name)
                except NotApplicable:
                    continue
                child = m.module.molecule(m.molecule)
                parents = n.meta_get(child.meta, "parents")
                if parents is not None and parents.items[0].value == parent.name:
                    out.append((parent, child))
    return tuple(out)


# ---------------------------------------------------------------- basic properties

def test_identity_symmetry_and_bounds_on_packaged_molecules_and_mutants() -> None:
    mols = packaged() + [c for _, c in mutants(1)]
    for a in mols:
        assert similarity(a, a) == 1.0
        assert similarity(a, parse(_text(a)).molecules[0]) == 1.0   # spans and comments aside
    trees = [sim.canonical(m) for m in mols]
    for a, b in itertools.combinations(trees, 2):
        s = sim.similarity_of(a, b)
        assert 0.0 <= s <= 1.0
        assert s == sim.similarity_of(b, a)
        assert (s == 1.0) == (a == b)


def _text(mol: n.Molecule) -> str:
    from molc.dsl.printer import print_module
    return print_module(n.Module((mol,)))


def test_the_distance_is_a_metric_on_packaged_molecules_and_mutants() -> None:
    trees = [sim.canonical(m) for m in packaged() + [c for _, c in mutants(2)]]
    cache: dict = {}
    d = np.array([[sim.distance(a, b, cache) for b in trees] for a in trees])
    assert (d == d.T).all() and (np.diag(d) == 0).all()
    assert all(d[i, j] > 0 for i, j in itertools.combinations(range(len(trees)), 2)
               if trees[i] != trees[j])
    # triangle inequality, every triple at once: d[i, k] <= d[i, j] + d[j, k]
    assert (d[:, None, :] <= d[:, :, None] + d[None, :, :]).all()


def test_meta_comments_tags_registers_and_strengths_do_not_count() -> None:
    module = modules()[FILES.index(next(f for f in FILES if f.stem == "reacting_to_resistance"))]
    mol = module.molecule("reacting_to_resistance")
    model = mol.atom("model")
    changed = n.replace(
        mol, tags=("frozen",), meta=n.meta_set(mol.meta, "id", n.String("x-1")),
        comments=("# another comment",),
        atoms=tuple(n.replace(a, registers=(n.Register("weights", n.ListLit((n.Number(0.5),))),))
                    if a is model else a for a in mol.atoms))
    assert similarity(mol, changed) == 1.0
    # competing sources with strengths: only the keys count
    climb = mol.atom("climb")
    strengths = n.replace(mol, atoms=tuple(
        n.replace(a, inputs=(n.Input("reward", (n.Source("elbow/error", 0.3),)),))
        if a is climb else a for a in mol.atoms))
    assert similarity(mol, strengths) == 1.0


# ---------------------------------------------------------------- renaming and reordering

def _fresh_names(data: st.DataObject, count: int, avoid: set[str]) -> list[str]:
    banned = avoid | set(BUILTIN_NAMES) | set(FUNCTIONS)
    return data.draw(st.lists(S.names(8).filter(lambda s: s not in banned), min_size=count,
                              max_size=count, unique=True))


def renamed(module: n.Module, name: str, data: st.DataObject) -> tuple[n.Module, str]:
    """``module`` with molecule ``name`` consistently renamed: its name, its atoms' names, the
    variables of its ``expr`` atoms, and every key it writes (in every molecule that reads
    them); its atoms in a drawn order, and a comment and a meta entry added."""
    body = env().body
    mol = module.molecule(name)
    internal = sorted({o.key for a in mol.atoms for o in a.outputs if not body.owns(o.key)})
    taken = {k for m in module.molecules for a in m.atoms
             for k in [*(o.key for o in a.outputs), *(s.key for i in a.inputs for s in i.sources)]}
    keys = dict(zip(internal, ("rn/" + k for k in _fresh_names(data, len(internal), taken))))
    atom_names = _fresh_names(data, len(mol.atoms), set())
    new_name = _fresh_names(data, 1, {m.name for m in module.molecules})[0]

    def rename_atom(atom: n.Atom, new: str) -> n.Atom:
        if not isinstance(atom.transfer, n.ExprTransfer):
            return n.replace(atom, name=new)
        bound = [i.name for i in atom.inputs] + [r.name for r in atom.registers]
        variables = dict(zip(bound, _fresh_names(data, len(bound), set(bound))))

        def fix(node: n.Node) -> n.Node:
            if isinstance(node, n.Var) and node.name in variables:
                return n.replace(node, name=variables[node.name])
            if isinstance(node, (n.Input, n.Register)):
                return n.replace(node, name=variables[node.name])
            return node
        return n.replace(n.transform(atom, fix), name=new)

    atoms = [rename_atom(a, new) for a, new in zip(mol.atoms, atom_names)]
    order = data.draw(st.permutations(range(len(atoms))))
    new_mol = n.replace(mol, name=new_name, atoms=tuple(atoms[i] for i in order),
                        meta=n.meta_set(mol.meta, "source", n.String("renamed")),
                        comments=("# renamed",))
    module = n.replace(module, molecules=tuple(new_mol if m is mol else m
                                               for m in module.molecules))

    def rekey(node: n.Node) -> n.Node:
        if isinstance(node, (n.Source, n.Output, n.Fitness)) and node.key in keys:
            return n.replace(node, key=keys[node.key])
        return node
    return n.transform(module, rekey), new_name


def _pick(data: st.DataObject, mutated: bool) -> tuple[n.Module, str]:
    module = data.draw(st.sampled_from(modules()))
    if mutated:  # a few random steps first: copies, rewired inputs, new expressions
        rng = np.random.default_rng(data.draw(st.integers(0, 2 ** 32 - 1)))
        for _ in range(data.draw(st.integers(1, 4))):
            try:
                module = mutate(module, rng, None, env()).module
            except NotApplicable:
                break
    return module, data.draw(st.sampled_from([m.name for m in module.molecules]))


@PROPERTY
@given(data=st.data(), mutated=st.booleans())
def test_consistent_renaming_and_reordering_give_1(data: st.DataObject, mutated: bool) -> None:
    module, name = _pick(data, mutated)
    other, new_name = renamed(module, name, data)
    errors = [d for d in check(other, env().registry, env().body) if d.is_error]
    assert not errors, errors        # the renaming is consistent: the module still checks
    a, b = module.molecule(name), other.molecule(new_name)
    assert a != b
    assert similarity(a, b) == 1.0
    assert similarity(a, b, env().body) == 1.0
    assert penalties([b], [to_ltm(n.replace(a, tags=()))]) == {new_name: 1.0}


@settings(derandomize=True, deadline=None, database=None, max_examples=25,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(data=st.data(), module=S.valid_modules())
def test_consistent_renaming_gives_1_on_generated_modules(data: st.DataObject,
                                                         module: n.Module) -> None:
    """The same on random modules that check: any atom types, expressions and wiring."""
    name = data.draw(st.sampled_from([m.name for m in module.molecules]))
    other, new_name = renamed(module, name, data)
    assert not [d for d in check(other, env().registry, env().body) if d.is_error]
    assert similarity(module.molecule(name), other.molecule(new_name), env().body) == 1.0


@PROPERTY
@given(data=st.data())
def test_reordering_atoms_gives_1(data: st.DataObject) -> None:
    module, name = _pick(data, True)
    mol = module.molecule(name)
    order = data.draw(st.permutations(range(len(mol.atoms))))
    reordered = n.replace(mol, atoms=tuple(mol.atoms[i] for i in order))
    assert sim.canonical(reordered) == sim.canonical(mol)
    assert similarity(mol, reordered) == 1.0


# ---------------------------------------------------------------- what counts

def test_a_one_step_mutant_is_nearer_its_parent_than_unrelated_molecules() -> None:
    pairs = mutants(6)
    unrelated = {p.name: [u for u in packaged() if u.kind == p.kind and u.name != p.name]
                 for p, _ in pairs}
    to_parent = np.array([similarity(p, c) for p, c in pairs])
    to_others = np.array([np.mean([similarity(c, u) for u in unrelated[p.name]])
                          for p, c in pairs])
    assert len(pairs) > 60
    assert to_parent.mean() > to_others.mean() + 0.3
    # and one by one: every mutant is nearer its parent than the unrelated molecules on average
    assert (to_parent > to_others).all()


def _swap_body_key(mol: n.Molecule, old: str, new: str) -> n.Molecule:
    return n.transform(mol, lambda x: n.replace(x, key=new)
                       if isinstance(x, n.Source) and x.key == old else x)


def test_different_body_keys_lower_it() -> None:
    mol = next(m for m in packaged() if m.name == "reacting_to_resistance")
    right = _swap_body_key(mol, "sense/LElbowRoll", "sense/RElbowRoll")
    assert right != mol
    s = similarity(mol, right)
    assert 0.5 < s < 1.0
    # a body key an `out` line writes is a body key, not an internal one
    text = """actor a {{
  atom x = expr v {{
    in v <- sense/HeadYaw
    out value -> {}
  }}
}}"""
    head = [parse(text.format(k)).molecules[0] for k in ("motor/HeadYaw", "motor/HeadPitch",
                                                          "a/own", "b/other")]
    assert similarity(head[0], head[1]) < 1.0
    assert similarity(head[2], head[3]) == 1.0          # an own key is named by its writer
    assert similarity(head[0], head[1], env().body) < 1.0
    # with the body given, an ALMemory alias is the key it stands for
    alias = next(a for a, k in env().body.aliases.items() if k == "sense/LElbowRoll")
    aliased = _swap_body_key(mol, "sense/LElbowRoll", alias)
    assert similarity(mol, aliased, env().body) == 1.0
    assert similarity(mol, aliased) < 1.0


def test_key_labels_follow_the_data_flow() -> None:
    """Two readers of different sensors through identical internal atoms are told apart (the
    internal key's label says what it is computed from)."""
    text = """actor a {{
  atom s = sensor(mode=raw) {{
    in x <- sense/{}
    out value -> a/s
  }}
  atom d = motor(joints=[HeadYaw]) {{
    in command <- a/s
  }}
}}"""
    yaw, pitch = (parse(text.format(j)).molecules[0] for j in ("HeadYaw", "HeadPitch"))
    def read_by_motor(m: n.Molecule) -> str:
        motor = next(t for t in sim.canonical(m).atoms if t.label == "atom:motor")
        return next(c for c in motor.children if c.label == "in:command").children[0].label
    labels = [read_by_motor(m) for m in (yaw, pitch)]
    assert labels == ["@sensor.value(x<-sense/HeadYaw)", "@sensor.value(x<-sense/HeadPitch)"]
    assert similarity(yaw, pitch) < 1.0


def test_body_prefixes_are_every_bodys_reserved_namespaces() -> None:
    for name in BODY_NAMES:
        assert set(get_body_spec(name).reserved_prefixes) == set(sim.BODY_PREFIXES)


# ---------------------------------------------------------------- the tree edit distance

@st.composite
def trees(draw, depth: int = 3) -> sim.Tree:
    label = draw(st.sampled_from("ab"))
    if depth == 0:
        return sim.Tree(label)
    return sim.Tree(label, tuple(draw(st.lists(trees(depth - 1), max_size=2))))


def _reference(a: sim.Tree, b: sim.Tree) -> int:
    """The ordered tree edit distance by its recursive definition on forests (rightmost roots:
    delete one, insert one, or match them)."""
    memo: dict = {}

    def fd(f: tuple[sim.Tree, ...], g: tuple[sim.Tree, ...]) -> int:
        if not f or not g:
            return sum(t.size for t in f + g)
        key = (f, g)
        if key not in memo:
            v, w = f[-1], g[-1]
            memo[key] = min(fd(f[:-1] + v.children, g) + 1,
                            fd(f, g[:-1] + w.children) + 1,
                            fd(v.children, w.children) + fd(f[:-1], g[:-1])
                            + (v.label != w.label))
        return memo[key]
    return fd((a,), (b,))


@settings(derandomize=True, deadline=None, database=None, max_examples=150)
@given(a=trees(), b=trees())
def test_zhang_shasha_matches_the_recursive_definition(a: sim.Tree, b: sim.Tree) -> None:
    assert sim.tree_distance(a, b) == _reference(a, b)
    assert sim.tree_distance(a, b, {}) == _reference(a, b)


@settings(derandomize=True, deadline=None, database=None, max_examples=100)
@given(a=st.lists(trees(2), max_size=3), b=st.lists(trees(2), max_size=3))
def test_the_matching_is_the_best_one(a: list[sim.Tree], b: list[sim.Tree]) -> None:
    """Against every one-to-one partial matching of the atoms (unmatched ones cost their size)."""
    pad_a, pad_b = [*a, *[None] * len(b)], [*b, *[None] * len(a)]

    def cost(x: sim.Tree | None, y: sim.Tree | None) -> int:
        if x is None or y is None:
            return 0 if x is y else (x or y).size
        return _reference(x, y)
    best = min(sum(cost(x, pad_b[j]) for x, j in zip(pad_a, perm))
               for perm in itertools.permutations(range(len(pad_b))))
    assert sim.distance(sim.Canonical("actor", tuple(a), None),
                        sim.Canonical("actor", tuple(b), None)) == best


def _chain(labels: str) -> sim.Tree:
    """A path of nodes with the given labels, the first at the root."""
    tree = sim.Tree(labels[-1])
    for label in reversed(labels[:-1]):
        tree = sim.Tree(label, (tree,))
    return tree


def test_past_the_exact_limit_a_lower_bound_that_never_says_equal() -> None:
    side = int(sim.EXACT_LIMIT ** 0.5) + 1
    a, b = _chain("ab" * side), _chain("ba" * side)     # the same labels, other places
    assert a.size * b.size > sim.EXACT_LIMIT
    assert sim.tree_distance(a, b) == 1 and sim.tree_distance(a, a) == 0
    c = _chain("a" * (2 * side))
    assert sim.tree_distance(a, c) == side               # max(|a|, |c|) - common labels
    small_a, small_b = _chain("abab"), _chain("baba")
    assert sim.tree_distance(small_a, small_b) == _reference(small_a, small_b) == 2


def test_atoms_are_matched_as_a_set() -> None:
    """The molecule distance: an added atom costs its size; relabelled leaves cost one each."""
    mol = next(m for m in packaged() if m.name == "reacting_to_resistance")
    c = sim.canonical(mol)
    fewer = sim.Canonical(c.root, c.atoms[1:], c.fitness)
    assert sim.distance(c, fewer) == c.atoms[0].size
    climb = next(a for a in mol.atoms if a.name == "climb")
    sigma = n.replace(mol, atoms=tuple(
        n.replace(a, transfer=n.replace(a.transfer, params=tuple(
            n.Param("sigma", n.Number(0.1)) if p.name == "sigma" else p
            for p in a.transfer.params))) if a is climb else a for a in mol.atoms))
    assert sim.distance(c, sim.canonical(sigma)) == 1
    assert similarity(mol, sigma) == pytest.approx(1 - 1 / c.size)


# ---------------------------------------------------------------- penalties

def test_penalties_by_kind_and_without_ltm() -> None:
    mols = packaged()
    assert penalties(mols, []) == {m.name: 0.0 for m in mols}
    actor = n.replace(next(m for m in mols if m.name == "orienting_to_objects"), tags=())
    game = next(m for m in mols if m.name == "arm_motion")
    out = penalties(mols, [to_ltm(actor), to_ltm(game)])
    assert out["orienting_to_objects"] == 1.0 and out["arm_motion"] == 1.0
    for m in mols:
        other = actor if m.kind == "actor" else game
        assert out[m.name] == similarity(m, other)
    only_actor = penalties(mols, [to_ltm(actor)])
    assert all(only_actor[m.name] == 0.0 for m in mols if m.kind == "game")


def test_penalties_are_the_exact_maximum_and_the_bound_is_a_bound() -> None:
    """The pruned search gives the brute-force maximum; the bound never exceeds the distance."""
    pairs = mutants(3)
    pop = [c for _, c in pairs[::2]]
    ltm = [to_ltm(n.replace(c, tags=())) for _, c in pairs[1::2]]
    brute = {m.name: max((similarity(m, x) for x in ltm if x.kind == m.kind), default=0.0)
             for m in pop}
    cache: dict = {}
    assert penalties(pop, ltm, cache=cache) == brute
    assert penalties(pop, ltm, cache=cache) == brute          # from the cache
    assert 0.0 < min(brute.values()) and max(brute.values()) < 1.0
    trees = [sim.canonical(m) for m in pop + ltm]
    for a, b in itertools.product(trees[:10], trees[-10:]):
        assert sim.distance_bound(a, b) <= sim.distance(a, b)


def test_a_diverged_copy_of_an_ltm_molecule_is_penalised_by_its_similarity() -> None:
    module = next(m for m in modules() if m.molecule("reacting_to_resistance"))
    rng = np.random.default_rng(3)
    copy = mutate(module, rng, "duplicate", env(), molecule="elbow_surprise")
    child = copy.module.molecule(copy.molecule)
    ltm = [to_ltm(n.replace(module.molecule("elbow_surprise"), tags=()))]
    p = penalties([child], ltm)[child.name]
    assert p == similarity(child, module.molecule("elbow_surprise"))
    assert 0.5 < p <= 1.0
