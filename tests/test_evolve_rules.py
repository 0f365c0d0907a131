"""Fitness rules of the Darwinian loop (evolve/rules.py, issue 10 item 3): each rule against its
definition worked by hand, and the invariances that make them fair across games."""
from __future__ import annotations

import json
import math
import sys
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from molc.evolve import rules
from molc.evolve.rules import Cell, actor_fitness, cells, game_fitness
from molc.interpreter.runtime import stably_approximated

NAN = math.nan
PROPS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def close(a: float, b: float, rel: float = 1e-6, abs_: float = 1e-9) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=rel, abs_tol=abs_)


def all_rules(F, scores, parents, previous, seed=0):
    return {r: game_fitness(r, F, scores, parents, previous, np.random.default_rng(seed))
            for r in rules.RULES}


# --- cells ------------------------------------------------------------------------------------

def test_cells_by_hand():
    F = cells({"a": {"g": [1.0, 2.0, 3.0], "h": [5.0]}, "b": {"g": [2.0, 2.0, 2.0, 2.0]}})
    assert F["a"]["g"] == Cell(2.0, 1.0 / math.sqrt(3.0), 3, False)  # sem 0.577 > 0.1 * 2
    assert F["a"]["h"].mean == 5.0 and F["a"]["h"].n == 1 and math.isnan(F["a"]["h"].sem)
    assert not F["a"]["h"].stable
    assert F["b"]["g"] == Cell(2.0, 0.0, 4, True)


def test_cells_leave_out_nan_and_inf_and_keep_empty_rows():
    F = cells({"a": {"g": [1.0, NAN, 3.0, math.inf, -math.inf]}, "b": {"g": [NAN, NAN]}, "c": {}})
    assert F["a"]["g"].n == 2 and F["a"]["g"].mean == 2.0
    assert F["b"] == {} and F["c"] == {}


def test_cells_stability_has_no_n_max_escape():
    noisy = [1.0, -1.0] * 25                      # mean 0: never stable on its standard error
    assert stably_approximated(noisy)             # the runtime's test gives up after 20 trials
    assert not cells({"a": {"g": noisy}})["a"]["g"].stable
    assert cells({"a": {"g": [10.0, 10.5, 9.5]}}, n_min=3)["a"]["g"].stable
    assert not cells({"a": {"g": [10.0, 10.5, 9.5]}}, n_min=4)["a"]["g"].stable
    assert not cells({"a": {"g": [10.0, 10.5, 9.5]}}, rel_sem=0.01)["a"]["g"].stable


@PROPS
@given(st.lists(st.one_of(st.integers(-5, 5).map(float), st.just(NAN)), max_size=30),
       st.integers(1, 6), st.sampled_from([0.0, 0.05, 0.1, 0.5]))
def test_cells_stability_is_the_runtime_test_without_n_max(xs, n_min, rel_sem):
    row = cells({"a": {"g": xs}}, n_min=n_min, rel_sem=rel_sem)["a"]
    finite = [x for x in xs if math.isfinite(x)]
    if not finite:
        assert row == {}
        return
    assert row["g"].n == len(finite)
    assert row["g"].stable == stably_approximated(xs, n_min=n_min, rel_sem=rel_sem,
                                                  n_max=sys.maxsize)


@pytest.mark.parametrize("kw", [{"n_min": 0}, {"rel_sem": -0.1}, {"rel_sem": NAN}])
def test_cells_refuse_bad_settings(kw):
    with pytest.raises(ValueError, match="cells"):
        cells({"a": {"g": [1.0]}}, **kw)


# --- actor fitness ----------------------------------------------------------------------------

def test_actor_fitness_by_hand():
    # g: a 1, b 3, c 3 -> ranks 1, 2.5, 2.5 -> centred -0.5, 0.25, 0.25
    # h: a 10, c -10   -> ranks 2, 1        -> centred  0.5, -0.5; d only on k alone -> 0
    F = cells({"a": {"g": [1.0], "h": [10.0]}, "b": {"g": [3.0]}, "c": {"g": [3.0], "h": [-10.0]},
               "d": {"k": [1e9]}, "e": {}})
    assert actor_fitness(F) == {"a": 0.0, "b": 0.25, "c": -0.25, "d": 0.0, "e": 0.0}


def test_centred_ranks():
    assert rules.centred_ranks([]).tolist() == []
    assert rules.centred_ranks([7.0]).tolist() == [0.0]
    assert rules.centred_ranks([2.0, 2.0, 2.0]).tolist() == [0.0, 0.0, 0.0]
    assert rules.centred_ranks([3.0, 1.0, 2.0, 0.0, 4.0]).tolist() == [0.25, -0.25, 0.0, -0.5, 0.5]


def test_actor_fitness_is_not_bought_by_a_game_with_big_numbers():
    # raw sums a 1000, b 1011, c 20: h's units decide; ranks weigh g and h alike
    F = cells({"a": {"g": [0.0], "h": [1000.0]}, "b": {"g": [10.0], "h": [1001.0]},
               "c": {"g": [20.0], "h": [0.0]}})
    assert actor_fitness(F) == {"a": -0.5, "b": 0.5, "c": 0.0}


# --- synthetic populations for the properties -------------------------------------------------
# Scores are small integers and the affine maps a*x + b use a = k * 2**e and an integer b, so
# every transformed score and every sum of them is exact in binary floating point: the
# properties test the rules' semantics, not the rounding of a*x + b.

noise = st.integers(-3, 3)
nan_or = st.integers(0, 7)                  # 0: the trial left the game unset (NaN)
scale = st.builds(lambda k, e: k * 2.0 ** e, st.integers(1, 64), st.integers(-6, 6))
offset = st.integers(-10_000, 10_000).map(float)


@st.composite
def trials(draw):
    """One actor's scores on one game: its own level plus trial noise, now and then NaN."""
    base = draw(st.integers(-16, 16))
    return [float(base + draw(noise)) if draw(nan_or) else NAN
            for _ in range(draw(st.integers(1, 5)))]


@st.composite
def populations(draw):
    games = [f"g{i}" for i in range(draw(st.integers(1, 3)))]
    actors = [f"a{i}" for i in range(draw(st.integers(1, 8)))]
    scores = {a: {g: draw(trials()) for g in games if draw(nan_or)} for a in actors}
    parents, previous = {}, {}
    for i, a in enumerate(actors):
        kind = draw(st.sampled_from(["none", "alive", "alive", "gone", "gone"]))
        if kind == "alive" and i > 0:
            parents[a] = actors[draw(st.integers(0, i - 1))]
        elif kind == "gone":
            parents[a] = f"p{i}"
            previous[f"p{i}"] = {g: float(draw(st.integers(-20, 20)))
                                 for g in games if draw(st.booleans())}
    return scores, parents, previous, games


def affine(scores, previous, game, a, b):
    s = {act: {g: [a * x + b for x in xs] if g == game else list(xs) for g, xs in row.items()}
         for act, row in scores.items()}
    p = {par: {g: a * v + b if g == game else v for g, v in row.items()}
         for par, row in previous.items()}
    return s, p


@PROPS
@given(populations(), st.data())
def test_rules_are_invariant_to_a_positive_affine_change_of_one_game(pop, data):
    scores, parents, previous, games = pop
    game = data.draw(st.sampled_from(games))
    a, b = data.draw(scale), data.draw(offset)
    s2, p2 = affine(scores, previous, game, a, b)
    before = all_rules(cells(scores), scores, parents, previous)
    after = all_rules(cells(s2), s2, parents, p2)
    for rule in rules.RULES:
        for g in before[rule]:
            if rule == "variance" and g == game:
                assert close(after[rule][g], a * a * before[rule][g]), (rule, g)
            else:
                assert close(after[rule][g], before[rule][g]), (rule, g)


@PROPS
@given(populations(), st.lists(st.tuples(scale, offset), min_size=3, max_size=3))
def test_actor_fitness_is_invariant_to_per_game_affine_changes(pop, maps):
    scores, parents, previous, games = pop
    s2 = scores
    for g, (a, b) in zip(games, maps):
        s2, _ = affine(s2, {}, g, a, b)
    assert actor_fitness(cells(s2)) == actor_fitness(cells(scores))


@PROPS
@given(populations(), st.data())
def test_nan_scores_are_ignored_everywhere(pop, data):
    scores, parents, previous, games = pop
    padded = {a: {g: data.draw(st.permutations(list(xs) + [NAN] * data.draw(st.integers(0, 3))))
                  for g, xs in row.items()} for a, row in scores.items()}
    F, F2 = cells(scores), cells(padded)
    assert repr(F) == repr(F2)                    # repr: a NaN sem equals a NaN sem
    assert actor_fitness(F2) == actor_fitness(F)
    assert all_rules(F2, padded, parents, previous).keys() == all_rules(F, scores, parents,
                                                                        previous).keys()
    for rule, got in all_rules(F2, padded, parents, previous).items():
        want = all_rules(F, scores, parents, previous)[rule]
        assert got.keys() == want.keys()
        assert all(close(got[g], want[g]) for g in got), rule


@PROPS
@given(populations())
def test_rule_ranges(pop):
    scores, parents, previous, games = pop
    got = all_rules(cells(scores), scores, parents, previous)
    bounds = {"variance": (0, math.inf), "normalised": (0, 1), "rechenberg": (0, 1),
              "entropy": (0, math.log2(rules.ENTROPY_BINS)), "random": (0, 1)}
    for rule, (lo, hi) in bounds.items():
        assert all(math.isnan(v) or lo <= v <= hi for v in got[rule].values()), rule
    assert not any(math.isnan(v) for v in got["random"].values())


# --- variance ---------------------------------------------------------------------------------

def test_variance_by_hand():
    F = cells({"a": {"g": [1.0, 3.0], "h": [4.0]}, "b": {"g": [4.0]}, "c": {"g": [6.0, NAN]}})
    got = game_fitness("variance", F, {}, {}, {})
    assert got["g"] == pytest.approx(((2 - 4) ** 2 + 0 + (6 - 4) ** 2) / 3)   # ddof 0
    assert math.isnan(got["h"])                                            # one actor
    assert game_fitness("variance", F, {}, {}, {})["g"] == np.var([2.0, 4.0, 6.0])


def test_variance_scales_with_the_square_of_the_units():
    F = cells({"a": {"g": [1.0]}, "b": {"g": [2.0]}})
    F1000 = cells({"a": {"g": [1000.0]}, "b": {"g": [2000.0]}})
    assert game_fitness("variance", F1000, {}, {}, {})["g"] == \
        1e6 * game_fitness("variance", F, {}, {}, {})["g"]
    assert game_fitness("normalised", F1000, {}, {}, {}) == \
        game_fitness("normalised", F, {}, {}, {})


def test_games_listed_are_those_of_the_cells_and_the_scores():
    scores = {"a": {"g": [1.0], "never": [NAN]}, "b": {"g": [2.0]}}
    for rule in rules.RULES:
        got = game_fitness(rule, cells(scores), scores, {}, {}, np.random.default_rng(1))
        assert sorted(got) == ["g", "never"], rule
        if rule != "random":
            assert math.isnan(got["never"]), rule


# --- normalised -------------------------------------------------------------------------------

def test_normalised_by_hand_with_a_single_trial_actor():
    F = cells({"a": {"g": [1.0, 2.0, 3.0]}, "b": {"g": [4.0, 5.0]}, "c": {"g": [7.0]}})
    s2 = np.var([2.0, 4.5, 7.0], ddof=1)                     # 6.25
    e_a, e_b = 1.0 / 3.0, 0.5 / 2                            # sem^2 = within variance / n
    pooled = (2 * 1.0 + 1 * 0.5) / (2 + 1)                   # within variances 1 and 0.5
    want = 1 - np.mean([e_a, e_b, pooled / 1]) / s2
    assert game_fitness("normalised", F, {}, {}, {})["g"] == pytest.approx(want)
    assert want == pytest.approx(0.924444444)


def test_normalised_edge_cases():
    def f(scores):
        return game_fitness("normalised", cells(scores), scores, {}, {})["g"]
    assert math.isnan(f({"a": {"g": [1.0, 2.0]}}))                          # one actor
    assert math.isnan(f({"a": {"g": [1.0]}, "b": {"g": [5.0]}}))           # noise unknown
    assert f({"a": {"g": [1.0, 3.0]}, "b": {"g": [2.0, 2.0]}}) == 0.0      # equal means
    assert f({"a": {"g": [2.0, 2.0]}, "b": {"g": [2.0, 2.0]}}) == 0.0      # no variance at all
    assert f({"a": {"g": [1.0, 1.0]}, "b": {"g": [3.0, 3.0]}}) == 1.0      # no trial noise
    assert f({"a": {"g": [0.0, 10.0]}, "b": {"g": [1.0, 9.0]}, "c": {"g": [0.0, 11.0]}}) == 0.0
    # a single-trial actor is judged with the pooled within-actor variance of the others
    assert f({"a": {"g": [1.0, 1.0]}, "b": {"g": [3.0, 3.0]}, "c": {"g": [2.0]}}) == 1.0


def test_normalised_grows_with_separation_and_with_trials():
    def f(d, n):
        scores = {"a": {"g": [0.0, 1.0] * n}, "b": {"g": [d, d + 1.0] * n}}
        return game_fitness("normalised", cells(scores), scores, {}, {})["g"]
    assert f(0.5, 2) < f(1.0, 2) < f(3.0, 2)
    assert f(1.0, 2) < f(1.0, 8)


# --- rechenberg -------------------------------------------------------------------------------

def test_rechenberg_with_parents_present_and_absent():
    scores = {"p": {"g": [5.0], "h": [0.0]},
              "c1": {"g": [6.0], "h": [1.0]},     # g: better than p (5); h: better than p (0)
              "c2": {"g": [5.0], "h": [-1.0]},    # g: a tie is not better; h: worse
              "c3": {"g": [1.0]},                  # parent gone: previous says g 0 -> better
              "c4": {"g": [9.0]},                  # parent gone and unknown on g: not counted
              "q": {"g": [100.0]}}                 # not an offspring: not counted
    parents = {"c1": "p", "c2": "p", "c3": "old", "c4": "older"}
    previous = {"old": {"g": 0.0, "h": 50.0}, "older": {"h": 1.0}, "p": {"g": -100.0}}
    got = game_fitness("rechenberg", cells(scores), scores, parents, previous)
    assert got["g"] == pytest.approx(2 / 3)      # c1, c3 better; c2 not; c4 not counted
    assert got["h"] == 0.5                        # c1 better, c2 worse (p's own cell wins)


def test_rechenberg_parent_alive_but_not_on_the_game_uses_previous():
    scores = {"p": {"h": [1.0]}, "c": {"g": [2.0]}}
    F = cells(scores)
    assert game_fitness("rechenberg", F, scores, {"c": "p"}, {"p": {"g": 3.0}})["g"] == 0.0
    assert game_fitness("rechenberg", F, scores, {"c": "p"}, {"p": {"g": 1.0}})["g"] == 1.0
    assert math.isnan(game_fitness("rechenberg", F, scores, {"c": "p"}, {})["g"])


def test_rechenberg_without_offspring_is_nan():
    scores = {"a": {"g": [1.0]}, "b": {"g": [2.0]}}
    assert math.isnan(game_fitness("rechenberg", cells(scores), scores, {}, {})["g"])
    # an offspring that has no cell on the game is not one of its offspring
    assert math.isnan(game_fitness("rechenberg", cells(scores), scores, {"x": "a"}, {})["g"])


# --- entropy ----------------------------------------------------------------------------------

def test_entropy_by_hand():
    # range from all actors: [0, 10], 10 bins of width 1; offspring at 0.5, 0.7, 3.2, 9.9
    scores = {"lo": {"g": [0.0]}, "hi": {"g": [10.0]},
              "k1": {"g": [0.5]}, "k2": {"g": [0.7]}, "k3": {"g": [3.2]}, "k4": {"g": [9.9]}}
    parents = {k: "lo" for k in ("k1", "k2", "k3", "k4")}
    got = game_fitness("entropy", cells(scores), scores, parents, {})["g"]
    p = np.array([2, 1, 1]) / 4
    assert got == pytest.approx(float(-(p * np.log2(p)).sum()))    # 1.5 bits


def test_entropy_edges_and_degenerate_ranges():
    e = rules.binned_entropy
    assert e([0.0, 10.0], 0.0, 10.0) == 1.0                 # the maximum goes in the last bin
    assert e([1.0, 1.0], 0.0, 10.0) == 0.0                  # same bin
    assert e([1.0, 0.999], 0.0, 10.0) == 1.0                # an edge splits them
    assert e([1.0, 1.0 - 1e-9], 0.0, 10.0) == 0.0           # within the edge tolerance: goes up
    assert e([3.0, 3.0, 3.0], 3.0, 3.0) == 0.0              # a point range
    assert e(list(np.arange(10) + 0.5), 0.0, 10.0) == pytest.approx(math.log2(10))
    assert math.isnan(e([], 0.0, 1.0))
    scores = {"a": {"g": [1.0]}, "b": {"g": [2.0]}}
    assert math.isnan(game_fitness("entropy", cells(scores), scores, {}, {})["g"])
    assert game_fitness("entropy", cells(scores), scores, {"b": "a"}, {})["g"] == 0.0


def test_entropy_is_binned_on_the_range_of_all_actors():
    # the same offspring are one bin apart on a wide range, spread apart on a narrow one
    kids = {"k1": {"g": [1.0]}, "k2": {"g": [1.05]}}
    parents = {"k1": "x", "k2": "x"}
    wide = {**kids, "far": {"g": [100.0]}}
    assert game_fitness("entropy", cells(wide), wide, parents, {})["g"] == 0.0
    assert game_fitness("entropy", cells(kids), kids, parents, {})["g"] == 1.0


# --- random and unknown rules -----------------------------------------------------------------

def test_random_rule_is_a_seeded_draw_per_game():
    scores = {"a": {"g": [1.0], "h": [2.0]}, "b": {"k": [3.0]}}
    F = cells(scores)

    def draw(seed, s=scores):
        return game_fitness("random", F, s, {}, {}, np.random.default_rng(seed))
    assert draw(7) == draw(7)
    assert draw(7) != draw(8)
    assert draw(7) == dict(zip(["g", "h", "k"], np.random.default_rng(7).random(3).tolist()))
    reordered = {"b": {"k": [3.0]}, "a": {"h": [2.0], "g": [1.0]}}
    assert draw(7, reordered) == draw(7)
    with pytest.raises(ValueError, match="rng"):
        game_fitness("random", F, scores, {}, {})


def test_unknown_rule_is_refused():
    with pytest.raises(ValueError, match="unknown game fitness rule 'fisher'.*variance"):
        game_fitness("fisher", {}, {}, {}, {})


def test_empty_population():
    assert cells({}) == {}
    assert actor_fitness({}) == {}
    for rule in rules.RULES:
        assert game_fitness(rule, {}, {}, {}, {}, np.random.default_rng(0)) == {}


# --- edge cases -------------------------------------------------------------------------------

def test_huge_scores_do_not_overflow():
    scores = {"a": {"g": [1e300, -1e300, 5e299]}, "b": {"g": [3e307, 2e307]}, "c": {"g": [-1e308]}}
    with warnings.catch_warnings():
        warnings.simplefilter("error")              # no overflow in a sum or a square
        F = cells(scores)
        got = all_rules(F, scores, {"b": "a", "c": "a"}, {})
    assert all(math.isfinite(c.mean) and not math.isinf(c.sem) for row in F.values()
               for c in row.values())
    assert got["variance"]["g"] == math.inf         # the true variance is beyond the floats
    assert 0.99 < got["normalised"]["g"] < 1.0
    assert got["entropy"]["g"] == 1.0 and got["rechenberg"]["g"] == 0.5


@PROPS
@given(populations(), st.integers(-1000, 1000))
def test_a_power_of_two_scale_changes_nothing_but_the_variance_exactly(pop, e):
    # scaling by 2**e is exact in floating point: every rule must give bit-identical results,
    # the variance exactly 4**e times as much (also at 1e300, where a naive sum overflows)
    scores, parents, previous, games = pop
    s2, p2 = scores, previous
    for g in games:
        s2, p2 = affine(s2, p2, g, 2.0 ** e, 0.0)
    F, F2 = cells(scores), cells(s2)
    for a in F:
        for g, c in F[a].items():
            assert F2[a][g] == Cell(math.ldexp(c.mean, e), F2[a][g].sem, c.n, c.stable)
            assert repr(F2[a][g].sem) == repr(rules._ldexp(c.sem, e) if c.n > 1 else NAN)
    assert actor_fitness(F2) == actor_fitness(F)
    before, after = all_rules(F, scores, parents, previous), all_rules(F2, s2, parents, p2)
    for rule in rules.RULES:
        want = {g: rules._ldexp(v, 2 * e) for g, v in before[rule].items()} \
            if rule == "variance" else before[rule]
        assert repr(after[rule]) == repr(want), rule


def test_results_are_plain_python_numbers():
    # the store writes them to SQLite and JSON: no numpy scalars (np.bool_ is not JSON)
    scores = {"a": {"g": np.array([1.0, 2.0, 2.5])}, "b": {"g": (3, 4, 5)}}
    F = cells(scores)
    for row in F.values():
        for c in row.values():
            assert (type(c.mean), type(c.sem), type(c.n), type(c.stable)) == \
                (float, float, int, bool)
    assert all(type(v) is float for v in actor_fitness(F).values())
    for rule, got in all_rules(F, scores, {"b": "a"}, {}).items():
        assert all(type(v) is float for v in got.values()), rule
    json.dumps(all_rules(F, scores, {"b": "a"}, {}))


def test_scores_may_be_lists_tuples_arrays_or_ints():
    want = repr(cells({"a": {"g": [1.0, 2.0, 4.0]}}))
    assert repr(cells({"a": {"g": (1, 2, 4)}})) == want
    assert repr(cells({"a": {"g": np.array([4.0, 1.0, 2.0])}})) == want


def test_results_do_not_depend_on_the_order_of_actors_or_trials():
    scores = {"a": {"g": [0.1, 0.7, 0.2]}, "b": {"g": [0.3, 0.35]}, "c": {"g": [0.9, 0.1, 0.3]},
              "d": {"g": [0.25]}}
    back = {a: {g: list(reversed(xs)) for g, xs in scores[a].items()} for a in reversed(scores)}
    parents = {"b": "a", "d": "c"}
    assert repr(cells(back)) == repr(dict(sorted(cells(scores).items(), reverse=True)))
    assert actor_fitness(cells(back)) == actor_fitness(cells(scores))
    assert repr(all_rules(cells(back), back, parents, {})) == \
        repr(all_rules(cells(scores), scores, parents, {}))


def test_unknown_previous_values_are_not_counted():
    scores = {"c1": {"g": [1.0]}, "c2": {"g": [1.0]}, "c3": {"g": [1.0]}, "c4": {"g": [1.0]}}
    parents = {"c1": "p1", "c2": "p2", "c3": "p3", "c4": "p4"}
    previous = {"p1": {"g": NAN}, "p2": {"g": None}, "p3": {"g": math.inf}, "p4": {"g": 0.0}}
    assert game_fitness("rechenberg", cells(scores), scores, parents, previous)["g"] == 1.0
    del previous["p4"]
    assert math.isnan(game_fitness("rechenberg", cells(scores), scores, parents, previous)["g"])


def test_an_offspring_of_an_offspring_is_compared_with_its_parent_now():
    scores = {"p": {"g": [1.0]}, "c": {"g": [2.0]}, "cc": {"g": [1.5]}}
    got = game_fitness("rechenberg", cells(scores), scores, {"c": "p", "cc": "c"}, {})
    assert got["g"] == 0.5                          # c beats p; cc does not beat c


def test_hand_built_cells_without_scores_are_ignored():
    F = {"a": {"g": Cell(NAN, NAN, 0, False)}, "b": {"g": Cell(1.0, 0.1, 3, True)},
         "c": {"g": Cell(2.0, 0.1, 3, True), "h": Cell(math.inf, NAN, 1, False)}}
    assert actor_fitness(F) == {"a": 0.0, "b": -0.5, "c": 0.5}
    got = all_rules(F, {}, {"a": "b"}, {})
    assert got["variance"] == {"g": 0.25}           # "h" has no usable cell: not listed
    assert math.isnan(got["rechenberg"]["g"]) and math.isnan(got["entropy"]["g"])


def test_games_with_one_actor():
    scores = {"kid": {"g": [3.0, 3.5]}}
    got = all_rules(cells(scores), scores, {"kid": "old"}, {"old": {"g": 1.0}})
    assert math.isnan(got["variance"]["g"]) and math.isnan(got["normalised"]["g"])
    assert got["rechenberg"]["g"] == 1.0                        # against its parent's record
    assert got["entropy"]["g"] == 0.0 and math.copysign(1.0, got["entropy"]["g"]) == 1.0
    assert actor_fitness(cells(scores)) == {"kid": 0.0}


def test_deterministic_rules_leave_the_generator_alone():
    scores = {"a": {"g": [1.0, 2.0]}, "b": {"g": [2.0, 4.0]}}
    for rule in rules.RULES[:-1]:
        rng = np.random.default_rng(5)
        game_fitness(rule, cells(scores), scores, {"b": "a"}, {}, rng)
        assert rng.random() == np.random.default_rng(5).random(), rule


def test_stability_is_relative_to_the_mean_as_in_the_runtime():
    # the runtime's test (sem <= rel_sem * |mean|) is not shift-invariant: the same noise is
    # never stable around 0 and stable around 100; a game centred on 0 spends the budget
    noisy = [-1.0, 1.0, -0.5, 0.5] * 10
    assert not cells({"a": {"g": noisy}})["a"]["g"].stable
    assert cells({"a": {"g": [x + 100.0 for x in noisy]}})["a"]["g"].stable
    assert cells({"a": {"g": [0.0, 0.0, 0.0]}})["a"]["g"].stable     # sem 0 <= 0


@PROPS
@given(st.integers(2, 6), st.integers(2, 5), st.data())
def test_normalised_is_the_anova_reliability_when_trials_are_balanced(m, n, data):
    # equal trial counts: R_g = 1 - MSW / MSB (one-way ANOVA, the reliability ICC(1, n) of the
    # actor means), computed here from the raw scores, independently of the cells
    x = np.array([[data.draw(st.integers(-16, 16)) + data.draw(noise) for _ in range(n)]
                  for _ in range(m)], dtype=float)
    scores = {f"a{i}": {"g": row.tolist()} for i, row in enumerate(x)}
    msb = n * ((x.mean(axis=1) - x.mean()) ** 2).sum() / (m - 1)
    msw = ((x - x.mean(axis=1, keepdims=True)) ** 2).sum() / (m * (n - 1))
    want = 0.0 if msb == 0 else min(1.0, max(0.0, 1.0 - msw / msb))
    assert close(game_fitness("normalised", cells(scores), scores, {}, {})["g"], want)


@PROPS
@given(populations())
def test_actor_fitness_sums_to_zero_and_is_bounded(pop):
    scores, parents, previous, games = pop
    F = cells(scores)
    f = actor_fitness(F)
    assert abs(sum(f.values())) < 1e-9                       # each game's ranks are centred
    assert all(abs(f[a]) <= 0.5 * len(F[a]) for a in f)


@PROPS
@given(populations(), st.data())
def test_doing_better_on_a_game_never_lowers_actor_fitness(pop, data):
    scores, parents, previous, games = pop
    cand = [(a, g) for a, row in scores.items() for g in row]
    if not cand:
        return
    a, g = data.draw(st.sampled_from(cand))
    better = {b: {h: [x + data.draw(st.integers(1, 50)) if (b, h) == (a, g) else x for x in xs]
                  for h, xs in row.items()} for b, row in scores.items()}
    assert actor_fitness(cells(better))[a] >= actor_fitness(cells(scores))[a]


def test_normalised_orders_a_game_and_its_scaled_copy_as_equal():
    """Real-valued scores times 1000 (or any a that is not a power of two) round differently in
    the last bit; selection breaks ties by that bit, so the reliability must not carry it."""
    rng = np.random.default_rng(5)
    for i in range(300):
        a, b = (1000.0, 0.0) if i % 2 else (3.7, -12.5)
        scores = {f"a{j}": {"g": list(rng.gamma(2.0, 0.01, size=int(rng.integers(2, 7)))),
                            "h": []} for j in range(8)}
        for row in scores.values():
            row["h"] = [a * x + b for x in row["g"]]
        got = game_fitness("normalised", cells(scores), scores, {}, {})
        assert got["g"] == got["h"], (i, got)
