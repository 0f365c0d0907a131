"""Trial cost that follows the trial: the games that cannot observe the trial's molecule (static
reachability over the key graph, body keys counted) do not step and are not credited, and the
results of those that can are what they are without the others; path evolution rewards a route
by the games that observe its molecule only."""
from __future__ import annotations

import io
import json
import pickle
from pathlib import Path

import pytest

from molc.api import load_module
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.compiler import compile_module
from molc.interpreter.runtime import AtomFault, Runner, TrialResult
from molc.stdlib_atoms import standard_registry

ROOT = Path(__file__).resolve().parents[1]
REGISTRY = standard_registry()
FIG4 = (ROOT / "molecules" / "reacting_to_resistance.mol").read_text()
#: a molecule and its game that share no key with Fig. 4's (the head, not the elbow)
UNRELATED = """
actor looking {
  atom look = sensor(mode=raw) {
    in x <- sense/HeadYaw
    out value -> head/yaw
  }
  atom turn = hill_climber(sigma=0.2, goal=max, hold=10) {
    in reward <- head/yaw
    out params -> head/command
  }
  atom drive = motor(joints=[HeadYaw]) {
    in command <- head/command
  }
}

game head_turned {
  atom total = accumulate(op=sum) {
    in x <- head/yaw
    out value -> head_turned/total
  }
  fitness max <- head_turned/total
}
"""


def _program(text: str, body: str = "nao"):
    spec = get_body_spec(body)
    module, _ = load_module(text, "t.mol", REGISTRY, spec)
    return compile_module(module, REGISTRY, spec)


def _run(program, trials: int, seconds: float, body: str = "nao", **kw):
    trace = io.StringIO()
    b = make_body(body, mode="fixed", obstacle=True) if body == "nao" else make_body(body)
    try:
        runner = Runner(program, b, seed=3, trace=trace, **kw)
        runner.run(trials, seconds)
    finally:
        b.close()
    return runner, [json.loads(line) for line in trace.getvalue().splitlines()[1:]]  # header


def test_observers_follow_the_key_graph():
    p = _program(FIG4 + UNRELATED)
    names = [g.name for g in p.games]
    assert [names[i] for i in p.observers["reacting_to_resistance"]] == [
        "elbow_surprise", "elbow_learning_progress"]
    assert [names[i] for i in p.observers["looking"]] == ["head_turned"]
    assert p.observers[None] == ()
    # a game reading a body key observes every molecule (the body is written every trial)
    q = _program(FIG4 + UNRELATED.replace("in x <- head/yaw\n    out value -> head_turned",
                                          "in x <- sense/HeadYaw\n    out value -> head_turned"))
    assert [g.name for g in q.games if q.games.index(g) in q.observers["reacting_to_resistance"]] \
        == ["elbow_surprise", "elbow_learning_progress", "head_turned"]


def test_transitive_observers_through_triggered_atoms_and_games():
    """A write triggers its readers in other molecules, and a game reading another game's key
    observes what that game observes."""
    text = """language 1
actor a {
  atom s = sensor(mode=raw) {
    in x <- sense/Elbow
    out value -> a/s
  }
}
actor c {
  atom z = sensor(mode=raw) {
    in x <- sense/Shoulder
    out value -> c/z
  }
}
actor b {
  atom f = expr 2 * x {
    in x <- a/s
    out value -> b/f
  }
}
game gb {
  atom t = accumulate(op=sum) {
    in x <- b/f
    out value -> gb/t
  }
  fitness max <- gb/t
}
game gg {
  atom t = expr y {
    in y <- gb/t
    out value -> gg/t
  }
  fitness max <- gg/t
}
game alone {
  atom t = accumulate(op=sum) {
    in x <- c/z
    out value -> alone/t
  }
  fitness max <- alone/t
}
"""
    p = _program(text, body="arm")
    assert [p.games[i].name for i in p.observers["a"]] == ["gb", "gg"]
    assert [p.games[i].name for i in p.observers["c"]] == ["alone"]
    assert [p.games[i].name for i in p.observers["b"]] == ["gb", "gg"]  # b's routes' rewards


def test_unrelated_game_is_skipped_and_results_unchanged():
    """Fig. 4 with an unrelated molecule and game: the Fig. 4 trial's scores, credits and trace
    are the single-molecule file's; the unrelated game does not step in it, nor Fig. 4's games
    in the unrelated molecule's trial."""
    alone, alone_trace = _run(_program(FIG4), 1, 1.0)
    both, both_trace = _run(_program(FIG4 + UNRELATED), 2, 1.0)
    a, b = alone.trials[0], both.trials[0]
    assert b.molecule == "reacting_to_resistance" and both.trials[1].molecule == "looking"
    assert b.scores == a.scores and b.credited == a.credited
    assert set(b.scores) == {"elbow_surprise", "elbow_learning_progress"}
    assert set(both.trials[1].scores) == {"head_turned"}
    assert both.trials[1].credited["head_turned"] == ["looking.drive", "looking.look",
                                                      "looking.turn"]
    assert b.activations == a.activations and b.ticks == a.ticks == 100
    own = alone.sensor_keys
    first = [t for t in both_trace if t["trial"] == 0]
    assert len(first) == len(alone_trace) == 100
    for x, y in zip(alone_trace, first):
        assert x["writes"] == y["writes"]
        assert {k: y["sensors"][k] for k in own} == x["sensors"]
    assert not any(w[2].startswith("head_turned.") for t in first for w in t["writes"])
    assert any(w[2].startswith("head_turned.") for t in both_trace if t["trial"] == 1
               for w in t["writes"])


ROUTES = """language 1
actor m {
  atom s = sensor(mode=raw) {
    in x <- sense/Elbow
    out value -> m/x
  }
  atom y = expr 1 - x {
    in x <- m/x
    out value -> m/y
  }
}
actor n {
  atom a = expr v {
    in v <- m/x | m/y
    out value -> n/out
  }
  atom drive = motor(joints=[Elbow]) {
    in command <- n/out
  }
}
game g_n {
  atom t = accumulate(op=sum) {
    in x <- n/out
    out value -> g_n/t
  }
  fitness max <- g_n/t
}
"""
#: a game that steps in m's trials (it observes m) but does not observe n, whose route it would
#: otherwise reward: its score grows every tick
G_M = """
game g_m {
  atom t = accumulate(op=sum) {
    in x <- m/x
    out value -> g_m/t
  }
  fitness max <- g_m/t
}
"""


def test_route_rewarded_by_the_games_observing_its_molecule_only():
    p = _program(ROUTES + G_M, body="arm")
    assert [p.games[i].name for i in p.observers["m"]] == ["g_n", "g_m"]
    assert [p.games[i].name for i in p.observers["n"]] == ["g_n"]
    with_gm, _ = _run(p, 3, 1.0, body="arm", episode=10)
    without, _ = _run(_program(ROUTES, body="arm"), 3, 1.0, body="arm", episode=10)
    assert set(with_gm.trials[0].scores) == {"g_n", "g_m"}
    assert with_gm.path_episodes and with_gm.path_episodes == without.path_episodes
    assert with_gm.strengths("n.a") == without.strengths("n.a")


def test_program_and_results_pickle():
    p = _program(FIG4 + UNRELATED)
    q = pickle.loads(pickle.dumps(p))
    assert [a.id for a in q.atoms] == [a.id for a in p.atoms]
    assert q.observers == p.observers and q.slot_keys == p.slot_keys
    runner, trace = _run(p, 1, 0.3)
    again, trace_again = _run(q, 1, 0.3)
    assert trace == trace_again
    tr = runner.trials[0]
    assert isinstance(tr, TrialResult) and pickle.loads(pickle.dumps(tr)) == tr
    fault = AtomFault("m", "a", 3, 5, 7, "step raised ValueError: x")
    assert pickle.loads(pickle.dumps(fault)) == fault
    assert runner.instances["reacting_to_resistance.climb"] is \
        runner.p.atom("reacting_to_resistance.climb").instance


def test_a_run_does_not_change_the_program():
    p = _program(ROUTES, body="arm")
    before = pickle.dumps(p.atoms[2].inputs[0].strengths)
    runner, _ = _run(p, 2, 1.0, body="arm", episode=10)
    assert runner.strengths("n.a")["v"] != {"m/x": 0.5, "m/y": 0.5}
    assert pickle.dumps(p.atoms[2].inputs[0].strengths) == before
    fresh, _ = _run(p, 2, 1.0, body="arm", episode=10)
    assert fresh.path_episodes == runner.path_episodes


@pytest.mark.parametrize("seed", [0, 1])
def test_program_bind_gives_independent_runs(seed):
    p = _program(FIG4)
    a, b = p.bind(seed), p.bind(seed)
    assert a.memory is not b.memory
    assert a.atom("reacting_to_resistance.climb").instance is not \
        b.atom("reacting_to_resistance.climb").instance


def test_scores_read_lazily_give_the_episodes_of_scores_read_every_tick():
    """Path evolution reads the game scores only when an episode starts or ends: the same
    rewards as reading them at the end of every tick."""
    p = _program(ROUTES + G_M, body="arm")
    runs = []
    for lazy in (True, False):
        b = make_body("arm")
        try:
            r = Runner(p, b, seed=3, episode=7)
            assert r._lazy_scores
            r._lazy_scores = lazy
            r.run(3, 1.0)
        finally:
            b.close()
        runs.append(r.path_episodes)
    assert runs[0] == runs[1] and len(runs[0]) > 10
