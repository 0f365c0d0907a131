"""The LTM penalty's scale (issue 10, item 6; session 6's fix): it is counted in the fitness
rule's own range, so it keeps its meaning whatever the games' units and does not vanish when
the population ties (the spread of the generation's fitness, the scale before, was 0 exactly
when the population had converged on an LTM molecule's solution)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from molc.dsl.mutate import diverge, replicate
from molc.dsl.parser import parse
from molc.evolve import loop, rules, vary
from molc.evolve.ltm import to_ltm
from molc.evolve.similarity import penalties

ARM = Path(__file__).resolve().parent.parent / "molecules" / "arm" / "sweep.mol"


def _population(kind: str) -> tuple[list, list, str]:
    """On the arm: the population of ``kind`` (its innate molecule, a diverged copy ``copy`` of
    it and another diverged copy), the LTM (an exact copy of ``copy``, frozen) and ``copy``'s
    name. The copy and its LTM twin differ only in their names and keys."""
    _, _, env = loop._env("arm")
    module = parse(ARM.read_text())
    parent = "sweep" if kind == "actor" else "elbow_motion"
    rng = np.random.default_rng(3)
    module, copy = replicate(module, parent, env)
    module, _ = diverge(module, copy, env, rng)
    module, other = replicate(module, parent, env)
    module, _ = diverge(module, other, env, rng)
    module, twin = replicate(module, copy, env)
    pop = [m for m in module.molecules if m.kind == kind and m.name != twin]
    return pop, [to_ltm(module.molecule(twin))], copy


@pytest.mark.parametrize("kind,rule", [("actor", None), *(("game", r) for r in rules.RULES)])
@pytest.mark.parametrize("tie", [0.0, 0.37])
def test_a_tied_population_ranks_the_copy_of_an_ltm_molecule_last(kind: str, rule: str | None,
                                                                   tie: float) -> None:
    pop, ltm, copy = _population(kind)
    similarity = penalties(pop, ltm)
    assert similarity[copy] == 1.0 and all(v < 1.0 for k, v in similarity.items() if k != copy)
    fitness = {m.name: tie for m in pop}
    if kind == "actor":  # every actor tied on the arm's two games
        cells = rules.cells({m.name: {"hand_motion": [tie] * 3, "elbow_motion": [tie] * 3}
                             for m in pop})
        known = rules.actor_range(cells)
        assert known == 2.0
    else:
        known = rules.RANGES.get(rule)
    pen = loop._penalty(fitness, similarity, 0.5, known)
    assert pen[copy] > 0
    selected = {k: v - pen[k] for k, v in fitness.items()}
    assert min(selected, key=selected.get) == copy
    # selection sees it: removed first, never the best
    assert vary._worst_first([m for m in pop if not m.reflex], selected)[0].name == copy
    assert loop._best(selected, lambda _: False) != copy


def test_the_scale_is_the_rule_s_range_and_never_zero() -> None:
    assert rules.penalty_scale([0.2, 0.2, 0.2], rules.RANGES["normalised"]) == 1.0
    assert rules.penalty_scale([0.2, 0.9], rules.RANGES["entropy"]) == math.log2(10)
    assert rules.penalty_scale([3.0, 3.0], None) == 3.0       # variance, tied: its value
    assert rules.penalty_scale([0.0, 0.0], None) == 1.0       # all 0: no units to respect
    assert rules.penalty_scale([math.nan, 2.0, -5.0], None) == 5.0
    assert rules.penalty_scale([], None) == 1.0
    # one unit per game that ranks two actors; a game with one actor ranks nobody
    cells = rules.cells({"a": {"g": [1.0], "h": [2.0]}, "b": {"g": [0.0]}})
    assert rules.actor_range(cells) == 1.0
    assert rules.actor_range(rules.cells({"a": {"g": [1.0]}})) == 1.0
    assert set(rules.RANGES) | {"variance"} == set(rules.RULES)


@settings(derandomize=True, deadline=None, database=None, max_examples=60)
@given(values=st.lists(st.floats(0, 1e6, allow_nan=False), min_size=1, max_size=8),
       sims=st.lists(st.floats(0, 1), min_size=8, max_size=8),
       c=st.sampled_from([1e-3, 0.5, 3.0, 1000.0]))
def test_the_penalty_scales_with_the_rule_s_units(values: list[float], sims: list[float],
                                                  c: float) -> None:
    """``variance`` (no known range): multiplying every f_g by c multiplies the penalties by c,
    so the penalised order is the same in any units; the bounded rules' penalties do not depend
    on the values at all; f_a's range depends only on which games rank two actors, not on any
    game's scores (so not on their units)."""
    names = [f"m{i}" for i in range(len(values))]
    sim = dict(zip(names, sims))
    before = loop._penalty(dict(zip(names, values)), sim, 0.5, None)
    after = loop._penalty({k: c * v for k, v in zip(names, values)}, sim, 0.5, None)
    if max(values) > 0:
        assert after == pytest.approx({k: c * v for k, v in before.items()}, rel=1e-12)
    bounded = loop._penalty(dict(zip(names, values)), sim, 0.5, 1.0)
    assert bounded == loop._penalty({k: c * v for k, v in zip(names, values)}, sim, 0.5, 1.0)
    scores = {a: {"g": [v, v + 1.0], "h": [2 * v]} for a, v in zip(names, values)}
    moved = {a: {"g": [c * x - 7.0 for x in by["g"]], "h": by["h"]} for a, by in scores.items()}
    assert rules.actor_range(rules.cells(scores)) == rules.actor_range(rules.cells(moved))
