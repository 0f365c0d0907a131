"""Mutants that mean something (issue 13, item 7).

A mutant must differ from its parent in meaning, not only in its metadata: no index perturbed as
if it were a constant (``knobs[0.02169]``), no crossover that takes nothing ("parameters none
from total"), no specific mutation that leaves every value as it was, and no input bound to a
key that nothing writes (a copied motor fed from ``motor/RElbowRoll``, which only ever holds its
start target). Checked on a few hundred seeded mutants of every packaged molecule file.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from molc.dsl import nodes as n
from molc.dsl.checker import check
from molc.dsl.mutate import OPERATORS, Env, NotApplicable, mutate
from molc.dsl.params import written_keys
from molc.dsl.parser import parse
from molc.dsl.printer import print_module
from molc.interpreter.bodies.nao_spec import nao_body_spec
from molc.stdlib_atoms import standard_registry

MOLECULES = sorted((Path(__file__).parent.parent / "molecules").glob("*.mol"))
PER_FILE = 200
#: operators whose mutant is a copy of one atom with a changed transfer
TRANSFER_CHANGING = {"atom_specific", "gp_point", "gp_subtree", "gp_constant", "crossover"}


@pytest.fixture(scope="module")
def env() -> Env:
    return Env(standard_registry(plugins=False), nao_body_spec())


def _without_meta(module: n.Module) -> str:
    mols = tuple(n.replace(m, meta=(), atoms=tuple(n.replace(a, meta=()) for a in m.atoms))
                 for m in module.molecules)
    return print_module(n.replace(module, molecules=mols))


def _unwritten_reads(module: n.Module, env: Env) -> list[str]:
    written = {env.body.resolve(k) for m in module.molecules for a in m.atoms
               for k in written_keys(a, env.registry)}
    provided = written | set(env.body.sensors)
    return [f"{m.name}.{a.name}.{i.name} <- {s.key}" for m in module.molecules for a in m.atoms
            for i in a.inputs for s in i.sources if env.body.resolve(s.key) not in provided]


def _indexes(module: n.Module) -> list[n.Expr]:
    out = []
    for m in module.molecules:
        for a in m.atoms:
            exprs = [a.condition] if a.condition is not None else []
            if isinstance(a.transfer, n.ExprTransfer):
                exprs.append(a.transfer.expr)
            out += [x.index for e in exprs for x in e.walk() if isinstance(x, n.Index)]
    return out


def _copies(parent: n.Module, mutant: n.Module) -> list[tuple[n.Atom, n.Atom]]:
    """(new atom, the atom it copies) for every atom the mutant adds, by its ``made_by``."""
    old = {(m.name, a.name): a for m in parent.molecules for a in m.atoms}
    out = []
    for m in mutant.molecules:
        for a in m.atoms:
            made = n.meta_get(a.meta, "made_by")
            if (m.name, a.name) in old or not isinstance(made, n.String):
                continue
            src = re.match(r"\w+ of (\w+)", made.value).group(1)
            out.append((a, old[(m.name, src)]))
    return out


@pytest.mark.parametrize("path", MOLECULES, ids=lambda p: p.stem)
def test_every_mutant_means_something(path: Path, env: Env) -> None:
    parent = parse(path.read_text(), str(path))
    assert not _unwritten_reads(parent, env)  # the packaged molecules read only what exists
    text, bare = print_module(parent), _without_meta(parent)
    seen_ops = set()
    for seed in range(PER_FILE):
        try:
            m = mutate(parent, np.random.default_rng(seed), None, env)
        except NotApplicable:
            continue
        seen_ops.add(m.op)
        where = f"seed {seed}, {m.op}: {m.description}"
        assert print_module(m.module) != text, where
        assert _without_meta(m.module) != bare, where  # not a change of metadata alone
        assert not _unwritten_reads(m.module, env), where
        assert "none from" not in m.description and "unchanged" not in m.description, where
        for e in _indexes(m.module):  # an index stays an integer where it was a number
            if isinstance(e, n.Num):
                assert float(e.value).is_integer(), (where, e)
        if m.op in TRANSFER_CHANGING:
            copies = _copies(parent, m.module)
            assert len(copies) == 1, where
            new, old = copies[0]
            assert new.transfer != old.transfer, where
    assert len(seen_ops) >= 4, seen_ops


KNOBS = """language 1
actor a {
  atom k = constant(value=[0.5, 1.5]) {
    out value -> a/knobs
  }
  atom e = expr knobs[0] * 2.0 + knobs[1] {
    in knobs <- a/knobs
    in s <- sense/LElbowRoll
    out value -> a/out
  }
  atom drive = motor(joints=[LElbowRoll]) {
    in command <- a/out
  }
  atom total = expr s + 1.0 {
    in s <- sense/HeadYaw
    out value -> a/total
  }
  atom total2 = expr s + 1.0 {
    in s <- sense/HeadYaw
    out value -> a/total2
  }
}
"""


def test_gp_constant_and_subtree_leave_indexes_alone(env: Env) -> None:
    module = parse(KNOBS)
    for op in ("gp_constant", "gp_subtree", "crossover"):
        for seed in range(60):
            try:
                m = mutate(module, np.random.default_rng(seed), op, env, atom="e")
            except NotApplicable:
                continue
            copy = next(a for a, _ in _copies(module, m.module))
            indexes = [x.index for x in copy.transfer.expr.walk() if isinstance(x, n.Index)]
            # an index node may go with the subtree it is in, but is never moved itself
            assert all(isinstance(i, n.Num) and i.value in (0, 1) for i in indexes), \
                (op, seed, m.description)


def test_crossover_always_takes_something(env: Env) -> None:
    """Two atoms that differ in nothing (total, total2 but for their keys) cannot cross into a
    change; a pair of typed atoms takes at least one parameter whose value differs."""
    module = parse(KNOBS)
    for seed in range(60):
        try:
            m = mutate(module, np.random.default_rng(seed), "crossover", env, atom="total")
        except NotApplicable:
            continue
        new, old = _copies(module, m.module)[0]
        assert new.transfer != old.transfer, m.description
    path = next(p for p in MOLECULES if p.stem == "innate_games")
    games = parse(path.read_text())
    for seed in range(60):
        m = mutate(games, np.random.default_rng(seed), "crossover", env)
        assert "none from" not in m.description
        new, old = _copies(games, m.module)[0]
        assert new.transfer != old.transfer, m.description


def test_a_copied_motor_never_reads_an_unwritten_motor_key(env: Env) -> None:
    module = parse(KNOBS)
    for seed in range(100):
        m = mutate(module, np.random.default_rng(seed), "atom_copy", env, atom="drive")
        assert not _unwritten_reads(m.module, env), m.description
        assert not [d for d in check(m.module, env.registry, env.body) if d.is_error]


def test_the_several_writers_warning_says_what_a_copy_does(env: Env) -> None:
    """A copy of a motor atom drives its parent's joints: W0203's help says so rather than
    claiming that a copy always writes new keys."""
    module = parse(KNOBS)
    m = mutate(module, np.random.default_rng(0), "atom_copy", env, atom="drive")
    w = [d for d in check(m.module, env.registry, env.body) if d.code == "W0203"]
    assert w and "motor/LElbowRoll" in w[0].message
    assert "copy of a motor atom drives the same joints" in w[0].help
    assert set(OPERATORS) >= TRANSFER_CHANGING
