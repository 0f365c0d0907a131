"""Long-term memory (issue 10, item 6): the fixation criterion (streaks, resets, restartable from
its history), transfer to LTM (frozen, never mutated), the LTM's text with learned registers
and its round trip through ``load_ltm``, and the loader's errors."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from molc.api import evaluate
from molc.dsl import nodes as n
from molc.dsl.diagnostics import MolError
from molc.dsl.mutate import Env, NotApplicable, mutate
from molc.dsl.parser import parse
from molc.evolve.ltm import Fixation, fit_ltm, load_ltm, ltm_text, to_ltm, winners
from molc.interpreter.bodies.nao_spec import nao_body_spec
from molc.stdlib_atoms import standard_registry

ROOT = Path(__file__).parent.parent
RESISTANCE = ROOT / "molecules" / "reacting_to_resistance.mol"


def _module() -> n.Module:
    return parse(RESISTANCE.read_text(), str(RESISTANCE))


def _plain(mol: n.Molecule, id_: str) -> n.Molecule:
    """``mol`` as an evolved molecule: no tags, a ``meta id``."""
    return n.replace(mol, tags=(), meta=n.meta_set(mol.meta, "id", n.String(id_)))


# ---------------------------------------------------------------- fixation

def test_a_streak_of_k_generations_fixes_and_restarts() -> None:
    f = Fixation(3)
    assert [f.update({"actor": "a"}) for _ in range(3)] == [[], [], ["a"]]
    assert f.streaks == {}
    assert [f.update({"actor": "a"}) for _ in range(3)] == [[], [], ["a"]]  # counted afresh


def test_a_new_best_or_no_best_breaks_the_streak() -> None:
    f = Fixation(3)
    seq = ["a", "a", "b", "b", "b"]
    assert [f.update({"actor": x}) for x in seq] == [[], [], [], [], ["b"]]
    f = Fixation(3)
    assert [f.update(b) for b in ({"actor": "a"}, {"actor": "a"}, {"actor": None},
                                  {"actor": "a"}, {}, {"actor": "a"}, {"actor": "a"},
                                  {"actor": "a"})] == [[], [], [], [], [], [], [], ["a"]]
    assert f.streaks == {}


def test_kinds_have_their_own_streaks() -> None:
    f = Fixation(2)
    assert f.update({"actor": "a", "game": "g"}) == []
    assert f.streaks == {"actor": ("a", 1), "game": ("g", 1)}
    assert f.update({"game": "g", "actor": "a"}) == ["a", "g"]     # kinds in name order
    assert f.update({"actor": "a", "game": "h"}) == []
    assert f.update({"actor": "b", "game": "h"}) == ["h"]
    assert f.streaks == {"actor": ("b", 1)}


def test_one_generation_fixes_at_once_and_bad_k_is_refused() -> None:
    assert Fixation(1).update({"actor": "a", "game": None}) == ["a"]
    for bad in (0, -1, 2.5, True, "3"):
        with pytest.raises(ValueError):
            Fixation(bad)  # type: ignore[arg-type]


def test_winners_are_the_best_candidates_of_each_kind() -> None:
    module = _module()
    actor = _plain(module.molecule("reacting_to_resistance"), "rr-b")
    other = n.replace(actor, name="copy", meta=n.meta_set(actor.meta, "id", n.String("rr-a")))
    reflex = n.replace(actor, name="innate", tags=("reflex",))
    frozen = n.replace(actor, name="old", tags=("frozen",))
    game = module.molecule("elbow_learning_progress")          # no id: its name stands for it
    mols = [actor, other, reflex, frozen, game, module.molecule("elbow_surprise")]
    fitness = {"reacting_to_resistance": 1.0, "copy": 0.5, "innate": 9.0, "old": 9.0,
               "elbow_learning_progress": -2.0, "elbow_surprise": 5.0}
    assert winners(mols, fitness) == {"actor": "rr-b", "game": "elbow_learning_progress"}
    fitness["copy"] = 1.0                                       # a tie: the smaller id
    assert winners(mols, fitness) == winners(mols[::-1], fitness) == \
        {"actor": "rr-a", "game": "elbow_learning_progress"}
    assert winners(mols, {**fitness, "copy": math.nan, "elbow_learning_progress": math.nan}) \
        == {"actor": "rr-b", "game": None}
    assert winners([], {}) == {"actor": None, "game": None}


def _by_definition(history: list[dict], k: int) -> list[list[str]]:
    """x moves to LTM at generation g iff it was best of its kind in generations g-k+1 .. g and
    no molecule of that kind moved in generations g-k+1 .. g-1."""
    out: list[list[str]] = []
    moved: dict[str, list[int]] = {}
    for g, best in enumerate(history):
        now = []
        for kind in sorted(best):
            x = best[kind]
            window = range(g - k + 1, g + 1)
            if x is not None and g - k + 1 >= 0 \
                    and all(history[h].get(kind) == x for h in window) \
                    and not any(h in window for h in moved.get(kind, [])):
                now.append(x)
                moved.setdefault(kind, []).append(g)
        out.append(now)
    return out


histories = st.lists(st.fixed_dictionaries({}, optional={
    "actor": st.sampled_from([None, "a", "b"]), "game": st.sampled_from([None, "g", "h"])}),
    max_size=30)


@settings(derandomize=True, deadline=None, database=None, max_examples=200)
@given(history=histories, k=st.integers(1, 5), cut=st.integers(0, 30))
def test_fixation_is_its_definition_and_restartable(history: list[dict], k: int,
                                                    cut: int) -> None:
    uninterrupted = Fixation(k)
    transfers = [uninterrupted.update(b) for b in history]
    assert transfers == _by_definition(history, k)
    # a resumed run: a fresh criterion replays the stored history up to the cut, then goes on
    cut = min(cut, len(history))
    resumed, replayed = Fixation.replay(history[:cut], k)
    assert replayed == transfers[:cut]
    assert [resumed.update(b) for b in history[cut:]] == transfers[cut:]
    assert resumed.streaks == uninterrupted.streaks


# ---------------------------------------------------------------- transfer

def test_to_ltm_freezes_once_keeps_the_id_and_refuses_reflexes() -> None:
    module = _module()
    mol = _plain(module.molecule("reacting_to_resistance"), "rr-0011")
    frozen = to_ltm(mol)
    assert frozen.tags == ("frozen",)
    assert n.meta_get(frozen.meta, "id") == n.String("rr-0011")
    assert n.replace(frozen, tags=()) == mol
    assert to_ltm(frozen) == frozen
    with pytest.raises(ValueError, match="reflex"):
        to_ltm(module.molecule("reacting_to_resistance"))


def test_an_ltm_molecule_is_never_mutated() -> None:
    module = _module()
    frozen = to_ltm(_plain(module.molecule("reacting_to_resistance"), "rr-1"))
    module = n.replace(module, molecules=(frozen,) + module.molecules[1:])
    env = Env(standard_registry(plugins=False), nao_body_spec())
    applied = 0
    for seed in range(40):
        try:
            m = mutate(module, np.random.default_rng(seed), None, env)
        except NotApplicable:
            continue
        applied += 1
        assert m.module.molecule(frozen.name) == frozen
    assert applied > 30


# ---------------------------------------------------------------- the LTM's text

@pytest.fixture(scope="module")
def learned() -> dict[str, dict[str, dict]]:
    """What the atoms of reacting_to_resistance learned in a short run, as ltm_text takes it."""
    e = evaluate(RESISTANCE.read_text(), {"mode": "fixed"}, seed=1, trials=1, seconds=0.5)
    states: dict[str, dict[str, dict]] = {}
    for key, regs in e.learned_registers.items():
        mol, atom = key.split(".")
        states.setdefault(mol, {})[atom] = regs
    assert states["reacting_to_resistance"]["model"]["weights"]
    return states


def test_ltm_text_round_trip(tmp_path: Path, learned: dict) -> None:
    module = _module()
    mols = [_plain(m, f"{m.name}-{i:016x}") for i, m in enumerate(module.molecules)]
    text = ltm_text(mols, learned)
    path = tmp_path / "ltm.mol"
    path.write_text(text)
    registry, body = standard_registry(plugins=False), nao_body_spec()
    loaded = load_ltm(path, registry, body)
    assert [m.name for m in loaded] == [m.name for m in mols]
    assert all(m.tags == ("frozen",) for m in loaded)
    assert [n.meta_get(m.meta, "id") for m in loaded] == [n.meta_get(m.meta, "id") for m in mols]
    assert ltm_text(loaded, None) == text
    assert loaded == list(parse(text).molecules)
    # the registers are the learned values, bit for bit
    model = loaded[0].atom("model")
    regs = {r.name: n.from_literal(r.value) for r in model.registers}
    want = learned["reacting_to_resistance"]["model"]
    assert regs == {k: tuple(v) for k, v in want.items()}
    # without states, no registers; the same molecules otherwise
    bare = load_ltm(_write(tmp_path, "bare.mol", ltm_text(mols, None)), registry, body)
    assert [n.replace(m, atoms=tuple(n.replace(a, registers=()) for a in m.atoms))
            for m in loaded] == bare


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_values_text_cannot_carry_are_left_out_and_unknown_atoms_refused() -> None:
    mol = _plain(_module().molecule("reacting_to_resistance"), "rr-2")
    text = ltm_text([mol], {mol.name: {"climb": {"best": [math.nan]}}})
    assert "reg best" not in text and "frozen" in text
    with pytest.raises(ValueError, match="no atom"):
        ltm_text([mol], {mol.name: {"nope": {"best": [0.5]}}})


def test_a_game_fixed_without_its_actor_loads(tmp_path: Path) -> None:
    game = _plain(_module().molecule("elbow_surprise"), "es-1")
    loaded = load_ltm(_write(tmp_path, "g.mol", ltm_text([game], None)), None, "nao")
    assert loaded == [to_ltm(game)]



#: an LTM exported from a run on the arm: a game part of which read a key of that run's
#: population (`gone/...`), an actor with a competing source there, and a game built on it alone
FOREIGN = """language 1
actor act frozen {
  atom drive = motor(joints=[Shoulder]) {
    in command <- act/command | gone/command
  }
  atom make = expr 0.1 {
    out value -> act/command
  }
}
game half frozen {
  atom own = accumulate(op=path) {
    in x <- sense/hand
    out value -> half/path
  }
  atom theirs = accumulate(op=path) {
    in x <- gone/path
    out value -> half/theirs
  }
  fitness max <- half/path
}
game built frozen {
  atom step = accumulate(op=sum) {
    in x <- half/theirs
    out value -> built/sum
  }
  fitness max <- built/sum
}
"""


def test_an_ltm_read_of_a_past_population_is_dropped_to_what_runs_here(tmp_path: Path) -> None:
    from molc.interpreter.bodies import get_body_spec
    registry, body = standard_registry(), get_body_spec("arm")
    loaded = load_ltm(_write(tmp_path, "ltm.mol", FOREIGN), registry, body)
    kept, notes = fit_ltm(loaded, [], registry, body)
    by_name = {m.name: m for m in kept}
    assert sorted(by_name) == ["act", "half"]  # `built` read only what `theirs` wrote
    (drive, _) = by_name["act"].atoms
    assert [s.key for s in drive.inputs[0].sources] == ["act/command"]
    assert [a.name for a in by_name["half"].atoms] == ["own"]
    assert any("gone/command" in x for x in notes) and any("`built` left out" in x for x in notes)
    # what is left checks as a module of its own, and nothing is changed a second time
    from molc.api import check
    assert not [d for d in check(n.Module(molecules=tuple(kept)), registry, body, "<ltm>")
                if d.is_error]
    again, more = fit_ltm(kept, [], registry, body)
    assert again == kept and more == []
    # a molecule of the new run that writes the key keeps the read
    writer = parse("language 1\ngame w {\n  atom p = accumulate(op=path) {\n"
                   "    in x <- sense/hand\n    out value -> gone/path\n  }\n"
                   "  fitness max <- gone/path\n}\n").molecules[0]
    kept, _ = fit_ltm(loaded, [writer], registry, body)
    assert sorted(m.name for m in kept) == ["act", "built", "half"]


BROKEN = {
    "syntax": ("language 1\ngame g {\n  atom t = accumulate(op=sum) {\n    in x <- sense/time\n",
               "E0003", 3),
    "type": ("language 1\ngame g {\n  atom t = accumulat(op=sum) {\n    in x <- sense/time\n"
             "    out value -> g/t\n  }\n  fitness max <- g/t\n}\n", "E0101", 3),
    "sensor": ("language 1\ngame g {\n  atom t = accumulate(op=sum) {\n    in x <- sense/Nope\n"
               "    out value -> g/t\n  }\n  fitness max <- g/t\n}\n", "E0108", 4),
    "fitness": ("language 1\ngame g {\n  atom t = accumulate(op=sum) {\n    in x <- sense/time\n"
                "    out value -> g/t\n  }\n  fitness max <- other/t\n}\n", "E0108", 7),
    "empty": ("language 1\n", "E0011", 1),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_load_ltm_of_a_broken_file_is_a_mol_error(tmp_path: Path, case: str) -> None:
    text, code, line = BROKEN[case]
    path = _write(tmp_path, f"{case}.mol", text)
    with pytest.raises(MolError) as info:
        load_ltm(path, None, "nao")
    first = info.value.diagnostics[0]
    assert (first.code, first.line, first.file) == (code, line, str(path))
    assert f"{path}:{line}:" in str(info.value)


def test_load_ltm_of_a_missing_file_is_an_os_error(tmp_path: Path) -> None:
    with pytest.raises(OSError):
        load_ltm(tmp_path / "missing.mol", None, "nao")
