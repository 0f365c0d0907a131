"""``molc.dsl.dump.with_learned``: what atoms learned and what a run measured, written into a
module as ``reg`` lines and ``meta``, print, parse back to the same values (floats bit for bit)
and check clean."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from molc.api import check
from molc.dsl import nodes as n
from molc.dsl.dump import with_learned
from molc.dsl.parser import parse
from molc.dsl.printer import print_module

sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_atoms as T  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PACKAGED = sorted((ROOT / "molecules").glob("*.mol"))
PROPERTY = settings(derandomize=True, deadline=None, database=None, max_examples=100,
                    suppress_health_check=[HealthCheck.too_slow])

SMALL = """language 1

actor learner {
  # predicts the elbow
  atom model = forward_model(algorithm=rls) {
    in state <- sense/LElbowRoll
    out prediction -> learner/prediction
    # kept in place
    reg weights = [0.0, 0.0]
  }
  atom drive = motor(joints=[LElbowRoll]) {
    in command <- learner/prediction
  }
}

game surprise {
  atom error = prediction_error() {
    in actual <- sense/LElbowRoll
    in predicted <- learner/prediction
    out value -> surprise/error
  }
  fitness max <- surprise/error
}
"""


def _codes(module: n.Module) -> list[str]:
    return sorted(d.code for d in check(module))


def _registers(module: n.Module, mol: str, atom: str) -> dict:
    a = module.molecule(mol).atom(atom)
    return {r.name: n.from_literal(r.value) for r in a.registers}


def test_registers_and_meta_are_written_and_read_back() -> None:
    module = parse(SMALL)
    w = np.array([0.1234567890123, -1e-17])
    P = np.array([[3.0, 0.5], [0.5, 1e300]])
    out = with_learned(module, {"learner.model": {"weights": w, "covariance": P.ravel()}},
                       {"learner": {"trials": 12, "fitness": {"surprise": 0.25}}})
    text = print_module(out)
    back = parse(text)
    assert back == out
    assert _codes(back) == _codes(module) == []
    regs = _registers(back, "learner", "model")
    assert regs["weights"] == tuple(w) and regs["covariance"] == tuple(P.ravel())
    model = back.molecule("learner").atom("model")
    assert [r.name for r in model.registers] == ["weights", "covariance"]  # in place, then new
    assert "# kept in place" in text  # the comment of the replaced line stays
    meta = {e.key: n.from_literal(e.value) for e in back.molecule("learner").meta}
    assert meta == {"trials": 12, "fitness": {"surprise": 0.25}}
    assert module.molecule("learner").atom("model").registers[0].value == n.ListLit(
        (n.Number(0.0), n.Number(0.0)))  # the original is untouched
    assert with_learned(module, {}) == module


def test_a_dump_is_read_back_by_the_atom() -> None:
    cls = T.REGISTRY["forward_model"]
    atom = T.make(cls, np.random.default_rng(0))
    T.run(atom, T.input_stream(cls, 40, seed=1))
    module = with_learned(parse(SMALL), {"learner.model": atom.learned_registers()})
    regs = _registers(parse(print_module(module)), "learner", "model")
    fresh = cls(atom.p, np.random.default_rng(9), T.context_for(cls), regs)
    assert fresh.learned_registers() == atom.learned_registers()


@pytest.mark.parametrize("path", PACKAGED, ids=[p.stem for p in PACKAGED])
def test_packaged_molecules_dumped_with_what_their_atoms_learned_check_clean(path: Path) -> None:
    """Every typed atom of a packaged molecule, run on sample inputs, gives registers that
    the dump writes and the checker accepts (no diagnostic the original does not have)."""
    module = parse(path.read_text())
    learned, meta = {}, {}
    for mol in module.molecules:
        meta[mol.name] = {"trials": 3, "fitness": {g.name: 0.5 for g in module.molecules
                                                   if g.kind == "game"}}
        for a in mol.atoms:
            cls = T.REGISTRY[a.transfer.type_name]
            if cls.name == "expr":
                continue
            params = cls.with_defaults({p.name: n.from_literal(p.value)
                                        for p in a.transfer.params})
            atom = T.make(cls, np.random.default_rng(3), params)
            T.run(atom, T.input_stream(cls, 60, seed=4))
            if (regs := atom.learned_registers()):
                learned[f"{mol.name}.{a.name}"] = regs
    out = with_learned(module, learned, meta)
    back = parse(print_module(out))
    assert back == out
    assert _codes(back) == _codes(module)
    for key, regs in learned.items():
        mol, atom = key.split(".")
        got = _registers(back, mol, atom)
        assert all(np.array_equal(np.asarray(got[k], float), np.asarray(v, float))
                   for k, v in regs.items())


finite = st.floats(allow_nan=False, allow_infinity=False)
values = st.recursive(st.one_of(finite, st.integers(-10**9, 10**9)),
                      lambda inner: st.lists(inner, max_size=4), max_leaves=12)


@PROPERTY
@given(weights=st.lists(finite, max_size=12), extra=values,
       fitness=st.dictionaries(st.sampled_from(["surprise", "a", "b_2"]), finite, max_size=3),
       trials=st.integers(0, 10**6))
def test_any_finite_values_round_trip_bit_for_bit(weights, extra, fitness, trials) -> None:
    module = parse(SMALL)
    out = with_learned(module, {"learner.model": {"weights": weights, "extra": extra}},
                       {"learner": {"trials": trials, "fitness": fitness}})
    back = parse(print_module(out))
    assert back == out
    regs = _registers(back, "learner", "model")
    assert [math.copysign(1, x) for x in regs["weights"]] == \
        [math.copysign(1, x) for x in weights] and list(regs["weights"]) == weights
    meta = {e.key: n.from_literal(e.value) for e in back.molecule("learner").meta}
    assert meta["trials"] == trials and meta["fitness"] == fitness
    # the checker knows the registers of forward_model: `extra` is not one of them
    codes = _codes(back)
    assert codes == ["E0119"]


@pytest.mark.parametrize(("registers", "meta", "message"), [
    ({"learner.nobody": {"weights": [1.0]}}, None, "no atom `learner.nobody`"),
    ({"model": {"weights": [1.0]}}, None, "no atom `model`"),
    ({"learner.model": {"weights": [math.nan]}}, None, "not finite"),
    ({"learner.model": {"weights": [math.inf]}}, None, "not finite"),
    ({"learner.model": {"bad name": [1.0]}}, None, "not a name"),
    ({"learner.model": {"weights": object()}}, None, "no text form"),
    ({}, {"nobody": {"trials": 1}}, "no molecule `nobody`"),
    ({}, {"learner": {"fitness": {"not a key": 1.0}}}, "not a name"),
])
def test_bad_values_are_refused_with_a_clear_error(registers, meta, message) -> None:
    with pytest.raises(ValueError, match=message):
        with_learned(parse(SMALL), registers, meta)
