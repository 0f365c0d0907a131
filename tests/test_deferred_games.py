"""Deferred games (interpreter/runtime.py module doc, "Games"): the game atoms that no live atom
reads run over the rows the tick loop recorded, at the end of the trial or when path evolution
asks for a score, instead of tick by tick. Nothing may tell the two apart: each case runs the
same program twice on the planar arm, deferred and with deferral turned off, and compares
every book the run keeps (trials, scores, faults in order, path episodes and strengths, every
atom's state, memory at the end)."""
from __future__ import annotations

import math
import pickle

import pytest

import molc.interpreter.replay as replay
import molc.interpreter.runtime as rt
from molc.api import build, load_strict
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.tickcode import Deferred
from molc.stdlib_atoms import AtomType, PortSpec, standard_registry


class Breaks(AtomType):
    """A game atom that raises at its 37th step (a fault in the middle of a replay)."""
    name = "breaks"
    inputs = (PortSpec("x", ()),)
    outputs = (PortSpec("value", ()),)

    def reset(self) -> None:
        self.n = 0

    def step(self, inputs, t):
        self.n += 1
        if self.n == 37:
            raise RuntimeError("broken on purpose")
        return {"value": float(self.n)}


class GoesNan(Breaks):
    """A game atom whose output turns non-finite at its 50th step (an output fault)."""
    name = "goes_nan"

    def step(self, inputs, t):
        self.n += 1
        return {"value": math.nan if self.n >= 50 else inputs["x"]}


ACTOR = """language 1
actor sweep {
  atom clock = expr 0.3 * t {
    in t <- sense/time
    out value -> sweep/command
  }
  atom drive = motor(joints=[Shoulder]) {
    in command <- sweep/command
  }
  atom err = expr (s - 0.2) ** 2 {
    in s <- sense/Shoulder
    out value -> sweep/err
  }
}
"""

CHAIN = ACTOR + """
game first {
  atom angles = expr [s, e] {
    in s <- sense/Shoulder
    in e <- sense/Elbow
    out value -> first/angles
  }
  atom moved = accumulate(op=path) {
    in x <- first/angles
    out value -> first/path
  }
  fitness max <- first/path
}
game second {
  atom most = accumulate(op=max) {
    in x <- first/path
    out value -> second/most
  }
  atom late = accumulate(op=mean) {
    in x <- third/sum
    out value -> second/late
  }
  fitness max <- second/most
}
game third {
  atom sum = accumulate(op=sum) {
    in x <- sweep/err
    out value -> third/sum
  }
  fitness min <- third/sum
}
game cycle {
  atom p = accumulate(op=sum) {
    in x <- cycle/q
    out value -> cycle/p
  }
  atom q = expr x + 0.5 * y {
    in x <- cycle/p
    in y <- sweep/err
    out value -> cycle/q
  }
  fitness max <- cycle/p
}
"""

GATED = ACTOR + """
game gated {
  atom big = expr x * 2 {
    in x <- sweep/err
    out value -> gated/big
    when x > 0.01
  }
  atom total = accumulate(op=sum) {
    in x <- gated/big
    out value -> gated/total
  }
  atom progress = learning_progress(window=20) {
    in error <- sweep/err
    out value -> gated/progress
  }
  fitness max <- gated/total
}
"""

FAULTS = ACTOR + """
game breaking {
  atom n = goes_nan() {
    in x <- sense/Elbow
    out value -> breaking/n
  }
  atom b = breaks() {
    in x <- sweep/err
    out value -> breaking/b
  }
  atom total = accumulate(op=sum) {
    in x <- breaking/n
    out value -> breaking/total
  }
  fitness max <- breaking/total
}
"""

COMPETING = ACTOR + """
actor other {
  atom c = constant(value=[0.7]) {
    out value -> other/c
  }
}
game either {
  atom e = accumulate(op=sum) {
    in x <- other/c @ 0.3 | sweep/err @ 0.7
    out value -> either/sum
  }
  fitness max <- either/sum
}
actor late {
  atom l = expr 2 * x {
    in x <- sense/Elbow
    in time <- sense/time
    out value -> late/x
    when time > 0.5
  }
}
game mix {
  atom lone = accumulate(op=sum) {
    in x <- late/x
    out value -> mix/lone
  }
  atom inner = accumulate(op=sum) {
    in x <- sense/Shoulder
    out value -> mix/inner
  }
  atom both = accumulate(op=max) {
    in x <- late/x @ 0.9 | mix/inner @ 0.1
    out value -> mix/both
  }
  fitness max <- mix/both
}
"""

#: an actor reads a game's key, and a game ends the trial: those stay live
LIVE = ACTOR + """
actor reader {
  atom r = expr y {
    in y <- watched/sum
    out value -> reader/y
  }
}
game watched {
  atom sum = accumulate(op=sum) {
    in x <- sweep/err
    out value -> watched/sum
  }
  fitness max <- watched/sum
}
game free {
  atom sum = accumulate(op=sum) {
    in x <- sweep/err
    out value -> free/sum
  }
  fitness max <- free/sum
}
"""

#: the hand's path, a vector read every tick
HAND = ACTOR + """
game hand {
  atom moved = accumulate(op=path) {
    in x <- sense/hand
    out value -> hand/path
  }
  fitness max <- hand/path
}
"""

#: path evolution: competing routes, episodes that read the game's score mid-trial
ROUTES = """language 1
actor routes {
  atom good = constant(value=[0.5]) {
    out value -> r/good
  }
  atom bad = constant(value=[2.0]) {
    out value -> r/bad
  }
  atom drive = motor(joints=[Elbow], mode=absolute) {
    in command <- r/bad @ 0.5 | r/good @ 0.5
  }
  atom err = expr abs(s - 0.5) {
    in s <- sense/Elbow
    out value -> r/err
  }
}
game near {
  atom e = expr x {
    in x <- r/err
    out value -> near/err
  }
  fitness min <- near/err
}
"""


#: games built alike over the same values (twins, stepped once), one that parts from them at
#: 3 s (its preferred source is written from then on: after the first replay, at 256 rows),
#: and games of another molecule that a trial of `sweep` leaves as they were
TWINS = ACTOR[:-len("}\n")] + """  atom late = expr 3 * s {
    in s <- sense/Shoulder
    in time <- sense/time
    out value -> sweep/late
    when time > 3.0
  }
}
actor idle {
  atom k = expr 0.1 * e {
    in e <- sense/Elbow
    out value -> idle/k
  }
}
game copies {
  atom a = accumulate(op=sum) {
    in x <- sweep/err
    out value -> copies/a
  }
  atom b = accumulate(op=sum) {
    in x <- sweep/err
    out value -> copies/b
  }
  atom c = accumulate(op=mean) {
    in x <- sweep/err
    out value -> copies/c
  }
  atom pa = learning_progress(window=20) {
    in error <- copies/a
    out value -> copies/pa
  }
  atom pb = learning_progress(window=20) {
    in error <- copies/b
    out value -> copies/pb
  }
  fitness max <- copies/pa
}
game parted {
  atom d = accumulate(op=sum) {
    in x <- sweep/late @ 0.9 | sweep/err @ 0.1
    out value -> parted/d
  }
  fitness max <- parted/d
}
game still {
  atom e = accumulate(op=max) {
    in x <- idle/k
    out value -> still/e
  }
  atom f = accumulate(op=max) {
    in x <- idle/k
    out value -> still/f
  }
  fitness max <- still/e
}
"""


def _registry():
    registry = standard_registry(plugins=False)
    registry.register(Breaks)
    registry.register(GoesNan)
    return registry


def _program(text: str, seed: int, registry=None):
    """``text`` built for the arm with the test's atom types."""
    registry, spec = registry or _registry(), get_body_spec("arm")
    module = load_strict(text, "t.mol", registry=registry, body=spec).module
    return build(module, spec, registry, seed=seed)


def _defer(monkeypatch, deferred: bool) -> None:
    """Deferral as the runtime does it, or turned off (every game steps live)."""
    monkeypatch.setattr(replay, "deferred_games", _REAL if deferred else
                        (lambda *a, **k: Deferred()))


def _run(text: str, deferred: bool, monkeypatch, trials: int = 3, seconds: float = 1.5,
         seed: int = 3, **kw):
    _defer(monkeypatch, deferred)
    program = _program(text, seed)
    body = make_body("arm", seed=seed)
    seen: list[tuple[str, ...]] = []
    try:
        runner = rt.Runner(program, body, seed=seed, **kw)
        for _ in range(trials):
            runner.run_trial(seconds)
            seen.append(tuple(runner.p.atoms[i].id for i in runner._replays.plan.atoms))
    finally:
        body.close()
    return runner, seen


_REAL = replay.deferred_games


def _books(r) -> bytes:
    mem = r.mem
    states = {aid: r.atom_state(aid) for aid in sorted(r.instances)}
    strengths = {a.id: r.strengths(a.id) for a in r.p.atoms
                 if any(len(ci.slots) > 1 for ci in a.inputs)}
    memory = [(mem.read_slot(s), mem.slot_writers(s)) for s in range(len(r.p.slot_keys))]
    return pickle.dumps((r.trials, r.fitness_scores(), [(f.atom, f.tick, f.message)
                                                          for f in r.faults],
                         r.path_episodes, strengths, states, memory))


def _same(text: str, monkeypatch, **kw) -> tuple[list[tuple[str, ...]], object]:
    a, seen = _run(text, True, monkeypatch, **kw)
    b, none = _run(text, False, monkeypatch, **kw)
    assert all(not s for s in none)
    assert _books(a) == _books(b)
    return seen, a


def test_games_that_read_each_other_are_deferred_in_order(monkeypatch):
    seen, _ = _same(CHAIN, monkeypatch)
    # `second.late` reads `third/sum`, written after it in the games' order (live, the tick
    # before's value): `third.sum` is replayed first, and `second.late` reads its rows shifted
    # by one. `cycle.p` and `cycle.q` read each other: they stay live
    assert set(seen[0]) == {"first.angles", "first.moved", "second.most", "second.late",
                            "third.sum"}
    assert seen[0].index("third.sum") < seen[0].index("second.late")


def test_a_condition_and_the_learning_progress_game(monkeypatch):
    seen, _ = _same(GATED, monkeypatch)
    assert set(seen[0]) == {"gated.big", "gated.total", "gated.progress"}


def test_faults_during_a_replay_keep_their_ticks_and_their_order(monkeypatch):
    seen, r = _same(FAULTS, monkeypatch, trials=2)
    # replayed atom by atom, `n` (first in the games' order) faults before `b` does, but at
    # a later tick: the books keep the order of the ticks
    assert [(f.atom, f.tick) for f in r.faults] == [("b", 36), ("n", 49)]
    assert "breaking.total" in seen[0]


def test_a_game_input_with_competing_sources(monkeypatch):
    # `mix.both` prefers `late/x`, unwritten for the first half second of a trial of `late`,
    # and falls back to a deferred atom's key meanwhile (`lone` reads `late/x` alone)
    seen, _ = _same(COMPETING, monkeypatch, trials=6)
    assert any("either.e" in s for s in seen)
    assert any({"mix.lone", "mix.inner", "mix.both"} <= set(s) for s in seen)


def test_what_an_actor_reads_stays_live(monkeypatch):
    seen, _ = _same(LIVE, monkeypatch)
    assert all("watched.sum" not in s for s in seen)
    assert "free.sum" in seen[0]


def test_path_evolution_reads_the_scores_mid_trial(monkeypatch):
    seen, r = _same(ROUTES, monkeypatch, trials=4, seconds=2.0)
    assert seen[0] == ("near.e",) and len(r.path_episodes) > 4


@pytest.mark.parametrize("seconds", [0.3, 6.0])  # one replay; several (over CHUNK rows)
def test_long_and_short_trials(monkeypatch, seconds):
    _same(CHAIN, monkeypatch, trials=2, seconds=seconds)


def test_a_trace_runs_the_games_live(monkeypatch):
    import io
    _, seen = _run(CHAIN, True, monkeypatch, trials=1, trace=io.StringIO())
    assert seen == [()]


def test_a_population_grown_by_duplicate(monkeypatch):
    """The case deferral is for: copies of the Fig. 4 molecule and its games made by the
    `duplicate` operator on the fixed NAO, whose games read competing sources (the copies'
    keys, some written by other games, before or after them in the games' order)."""
    import numpy as np
    from importlib import resources

    from molc.dsl.mutate import Env, mutate

    registry, spec = standard_registry(plugins=False), get_body_spec("nao")
    text = resources.files("molc.molecules").joinpath("reacting_to_resistance.mol").read_text()
    module = load_strict(text, registry=registry, body=spec).module
    rng = np.random.default_rng(7)
    while sum(m.kind == "actor" for m in module.molecules) < 12:
        module = mutate(module, rng, "duplicate", Env(registry, spec)).module
    program = build(module, spec, registry, seed=1)
    books, seen = [], []
    for deferred in (True, False):
        _defer(monkeypatch, deferred)
        body = make_body("nao", mode="fixed", obstacle=True, seed=1)
        try:
            runner = rt.Runner(program, body, seed=1)
            for _ in range(4):
                runner.run_trial(0.6)
                seen.append(runner._replays.plan)
        finally:
            body.close()
        books.append(_books(runner))
    assert books[0] == books[1]
    assert any(d.lagged for d in seen[:4]) and any(0 in dict(r).values() for d in seen[:4]
                                                   for _, r in d.reads)


class SlowSeries(Breaks):
    """A game atom whose series step burns more CPU a row than the step budget allows."""
    name = "slow_series"

    def step(self, inputs, t):
        self.n += 1
        return {"value": float(self.n)}

    def step_series(self, inputs, times):
        import time
        c0 = time.process_time()
        while time.process_time() - c0 < 0.02 * len(times):
            pass
        self.n += len(times)
        return {"value": [float(k) for k in range(len(times))]}


def test_a_series_step_over_the_step_budget_is_faulted(monkeypatch):
    registry = _registry()
    registry.register(SlowSeries)
    program = _program(ACTOR + """
game slow {
  atom s = slow_series() {
    in x <- sweep/err
    out value -> slow/s
  }
  fitness max <- slow/s
}
""", 0, registry)
    body = make_body("arm", seed=0)
    try:
        runner = rt.Runner(program, body, seed=0, step_budget=0.01)
        runner.run(2, 0.2)
    finally:
        body.close()
    assert [(f.atom, f.tick) for f in runner.faults] == [("s", 19)]
    assert "series step of 20 rows" in runner.faults[0].message
    assert runner.trials[0].scores["slow"] != runner.trials[0].scores["slow"]  # NaN: unwritten


def test_rows_that_hold_much_are_replayed_sooner(monkeypatch):
    """The recorded rows hold what the deferred games read until they are replayed: with a
    byte bound of a few rows' worth (`sense/hand` is a vector), replays come every few ticks,
    and the books are still those of stepping live."""
    monkeypatch.setattr(replay, "ROWS_BYTES", 200)
    calls = []
    call = replay.Replays.__call__
    monkeypatch.setattr(replay.Replays, "__call__",
                        lambda self: (calls.append(len(self.rows)), call(self))[1])
    seen, _ = _same(HAND, monkeypatch, trials=1, seconds=1.0)
    assert "hand.moved" in seen[0]
    sizes = [n for n in calls if n]
    assert max(sizes) <= 200 // (8 * 2 + 16) and len(sizes) > 10  # a row: (t, hand)


def test_a_subscriber_who_comes_during_a_trial_hears_the_replay(monkeypatch):
    """A key is deferred only while nobody subscribes to it; someone who subscribes during a
    trial hears the deferred game's value when it replays, at the trial's end (nothing left
    over for the next trial), and from the next trial on every tick, live."""
    program = _program(HAND, 0)
    body = make_body("arm", seed=0)
    heard: list[tuple[int, float]] = []
    subscribed: list[bool] = []

    def progress(n: int) -> None:  # (after tick 49: during the trial)
        if not subscribed:
            subscribed.append(True)
            runner.mem.subscribe("hand/path",
                                 lambda key, v: heard.append((len(runner.trials), v)))
    try:
        runner = rt.Runner(program, body, seed=0)
        runner.progress = progress
        runner.run_trial(1.0)
        assert runner._replays.plan.atoms  # deferred: nobody had subscribed at its start
        first = [v for trial, v in heard if trial == 0]
        assert first == [runner.mem.read_slot(runner.p.memory.slot("hand/path"))]
        runner.progress = None
        runner.run_trial(1.0)
        assert not runner._replays.plan.atoms  # live, now that someone listens
        second = [v for trial, v in heard if trial == 1]
        assert len(second) == 100 and len(heard) == 101  # a value a tick, none left over
    finally:
        body.close()


def test_twins_step_once_and_part_when_their_inputs_do(monkeypatch):
    """Deferred atoms built alike, in the same state, over the very same values step once
    (replay.Twins): `copies.b` and `parted.d` follow `copies.a`, `copies.pb` follows
    `copies.pa`, `still.f` follows `still.e`. `parted.d` parts at 3 s, in the second replay
    of a 5 s trial: it steps alone from the state `copies.a` had before that replay. The
    twins of `still`, left as they were by a trial of `sweep`, are brought up to date when
    the trial starts; the others when their states are read (the books). Every book is the
    one of stepping live."""
    followed, settled = [], []
    follow, settle = replay.Twins.follow, replay.Twins.settle

    def spy_follow(self, i, rep):
        followed.append((self.atoms[i].id, self.atoms[rep].id))
        follow(self, i, rep)

    def spy_settle(self, i):
        if i in self.of:
            settled.append((self.atoms[i].id, bool(self.before)))
        settle(self, i)
    monkeypatch.setattr(replay.Twins, "follow", spy_follow)
    monkeypatch.setattr(replay.Twins, "settle", spy_settle)
    seen, r = _same(TWINS, monkeypatch, trials=4, seconds=5.0)
    assert {("copies.b", "copies.a"), ("parted.d", "copies.a"), ("copies.pb", "copies.pa"),
            ("still.f", "still.e")} <= set(followed)
    assert not any(twin == "copies.c" or rep == "copies.c" for twin, rep in followed)
    assert ("parted.d", True) in settled  # parted during a replay, from the state before
    assert ("still.f", False) in settled  # (a trial of `sweep` or the books)
    assert {"copies.a", "copies.b", "parted.d", "still.e", "still.f"} <= {
        i for s in seen for i in s}
