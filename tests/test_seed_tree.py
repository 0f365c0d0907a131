"""Seeds as a tree in the runtime: atoms' generators keyed by names (an ``atom_copy`` mutant's
untouched atoms draw what they drew in the parent), the body of trial k reset from its own
stream (run s trial 1 is not run s+1 trial 0), path evolution on its own stream."""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from molc.api import load_module
from molc.dsl.mutate import Env, mutate
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.compiler import compile_module
from molc.interpreter.runtime import Runner, body_seed
from molc.stdlib_atoms import standard_registry

ROOT = Path(__file__).resolve().parents[1]
REGISTRY = standard_registry()
NAO = get_body_spec("nao")


def _module(name: str):
    module, _ = load_module((ROOT / "molecules" / name).read_bytes(), name, REGISTRY, NAO)
    return module


def _draws(program, seed: int) -> dict[str, np.ndarray]:
    """Atom id -> the next numbers its generator draws in a run seeded ``seed``."""
    return {a.id: a.instance.rng.random(8) for a in program.bind(seed).atoms}


@pytest.mark.parametrize("mutant_seed", range(6))
def test_atom_copy_leaves_every_other_atoms_stream_unchanged(mutant_seed):
    parent = _module("reacting_to_resistance.mol")
    child = mutate(parent, np.random.default_rng(mutant_seed), "atom_copy", Env(REGISTRY, NAO)).module
    parent_ids = [f"{m.name}.{a.name}" for m in parent.molecules for a in m.atoms]
    child_ids = [f"{m.name}.{a.name}" for m in child.molecules for a in m.atoms]
    new = [i for i in child_ids if i not in parent_ids]
    assert len(new) == 1 and set(parent_ids) < set(child_ids)
    # the copy moved the atoms after it: a positional seeding would hand them other streams
    moved = [i for i in parent_ids if child_ids.index(i) != parent_ids.index(i)]
    assert moved
    a = _draws(compile_module(parent, REGISTRY, NAO), seed=11)
    b = _draws(compile_module(child, REGISTRY, NAO), seed=11)
    for atom_id in parent_ids:
        assert np.array_equal(a[atom_id], b[atom_id]), atom_id
    assert not any(np.array_equal(b[new[0]], a[i]) for i in parent_ids)
    assert not np.array_equal(a[parent_ids[0]], _draws(compile_module(parent, REGISTRY, NAO),
                                                       seed=12)[parent_ids[0]])


PROBED = """language 1
actor wiggle {
  atom probe = expr s * 2 {
    in s <- sense/Elbow
    out value -> w/probe
  }
  atom err = expr (s - 0.5) ** 2 {
    in s <- sense/Elbow
    out value -> w/err
  }
  atom climb = hill_climber(sigma=0.3, goal=max, hold=5) {
    in reward <- w/err
    out params -> w/command
  }
  atom drive = motor(joints=[Elbow]) {
    in command <- w/command
  }
}
"""


def test_atom_copy_leaves_untouched_atoms_trace_unchanged():
    """A copy of ``probe`` (whose key nobody reads, so no route competes) moves every later atom
    one place down; the hill climber after it still draws its candidates from its own stream,
    so the untouched atoms write in the mutant's trial exactly what they wrote in the parent's."""
    arm = get_body_spec("arm")
    parent, _ = load_module(PROBED, "p.mol", REGISTRY, arm)

    def writes(module):
        buf = io.StringIO()
        body = make_body("arm", seed=0)
        try:
            Runner(compile_module(module, REGISTRY, arm), body, seed=4, trace=buf).run(1, 1.0)
        finally:
            body.close()
        untouched = {"wiggle.err", "wiggle.climb", "wiggle.drive"}
        return [[w for w in json.loads(line)["writes"] if w[2] in untouched]
                for line in buf.getvalue().splitlines()[1:]]  # after the header

    for mutant_seed in range(40):
        mutant = mutate(parent, np.random.default_rng(mutant_seed), "atom_copy", Env(REGISTRY, NAO))
        if mutant.description.startswith("copied atom probe "):
            break
    else:
        pytest.fail("no atom_copy of probe in 40 draws")
    names = [a.name for a in mutant.module.molecules[0].atoms]
    assert names.index("climb") == 3  # moved: it was third
    a, b = writes(parent), writes(mutant.module)
    assert a == b
    assert len({w[1] for tick in a for w in tick if w[2] == "wiggle.climb"}) > 3  # it explored


def test_body_seed_is_a_stream_of_the_tree_not_seed_plus_trial():
    assert body_seed(5, 1) != body_seed(6, 0)
    assert body_seed(5, 1) == body_seed(5, 1) and body_seed(5, 0) != body_seed(5, 1)
    balls = {}
    body = make_body("arm")
    try:
        for s, k in ((5, 1), (6, 0), (5, 0)):
            body.reset(body_seed(s, k))
            balls[s, k] = body.ball
    finally:
        body.close()
    assert not np.array_equal(balls[5, 1], balls[6, 0])
    assert not np.array_equal(balls[5, 0], balls[5, 1])


def test_runner_resets_trial_k_with_its_stream():
    text = """language 1
actor a {
  atom s = sensor(mode=raw) {
    in x <- sense/Elbow
    out value -> a/s
  }
}
"""
    arm = get_body_spec("arm")
    module, _ = load_module(text, "a.mol", REGISTRY, arm)
    body = make_body("arm")
    seen = []
    reset = body.reset
    body.reset = lambda seed: (seen.append(seed), reset(seed))[1]
    try:
        Runner(compile_module(module, REGISTRY, arm), body, seed=9).run(3, 0.05)
    finally:
        body.close()
    assert seen == [body_seed(9, k) for k in range(3)]
