"""The interpreter: working memory, compiler, runtime (trials, games, faults), `molc run`."""
from __future__ import annotations

import io
import json
import math
import threading
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from molc.api import load_module
from molc.cli import cli
from molc.interpreter.bodies import get_body_spec, make_body
from molc.interpreter.compiler import compile_module
from molc.interpreter.memory import WorkingMemory
from molc.interpreter.runtime import Runner, stably_approximated
from molc.stdlib_atoms import AtomType, PortSpec, standard_registry

ROOT = Path(__file__).resolve().parents[1]
MOLECULES = sorted((ROOT / "molecules").glob("*.mol"))

ARM_MOL = """language 1
actor wiggle {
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
game total_err {
  atom total = accumulate(op=sum) {
    in x <- w/err
    out value -> total_err/sum
  }
  fitness max <- total_err/sum
}
"""


class NanMaker(AtomType):
    """Emits NaN from its third step on."""

    name = "nan_maker"
    inputs = (PortSpec("x", ()),)
    outputs = (PortSpec("value", ()),)

    def reset(self) -> None:
        self.n = 0

    def step(self, inputs, t):
        self.n += 1
        return {"value": math.nan if self.n >= 3 else 1.0}


def _program(text, body="arm", seed=0, registry=None):
    registry = registry or standard_registry()
    spec = get_body_spec(body)
    module, _ = load_module(text, "t.mol", registry, spec)
    return compile_module(module, registry, spec, seed=seed)


def _run(text, seconds=0.5, trials=1, seed=0, registry=None, trace=None):
    prog = _program(text, seed=seed, registry=registry)
    body = make_body("arm", seed=seed)
    try:
        r = Runner(prog, body, seed=seed, trace=trace)
        r.run(trials, seconds)
    finally:
        body.close()
    return r


# ---------------------------------------------------------------- memory

def test_memory_provenance_and_aliases():
    spec = get_body_spec("nao")
    mem = WorkingMemory(spec)
    mem.insert("a/b", 1.5, writer="mol.atom", tick=7)
    assert mem.get("a/b") == 1.5
    assert tuple(mem.get_entry("a/b")) == (1.5, "mol.atom", 7)
    alias = "Device/SubDeviceList/HeadYaw/Position/Sensor/Value"
    mem.insert(alias, 0.25, tick=1)
    assert mem.get("sense/HeadYaw") == 0.25 and mem.get(alias) == 0.25
    assert mem.slot(alias) == mem.slot("sense/HeadYaw")
    assert mem.get_entry("sense/HeadYaw").writer == "body"
    assert "a/b" in mem.keys() and "sense/HeadYaw" in mem.keys()
    with pytest.raises(KeyError):
        mem.get("never/written")
    seen = []
    unsub = mem.subscribe("a/b", lambda k, v: seen.append((k, v)))
    s = mem.slot("a/b")
    mem.write_slot(s, 2.0, mem.writer_id("other.atom"), 8)
    assert mem.read_slot(s) == 2.0 and seen == [("a/b", 2.0)]
    assert mem.writers_seen("a/b") == {"mol.atom", "other.atom"}
    unsub()
    mem.insert("a/b", 3.0, writer="x.y")
    assert seen == [("a/b", 2.0)]
    arr = np.array([1.0, 2.0])
    mem.insert("v", arr)
    got = mem.get("v")
    got[0] = 99.0
    assert mem.get("v")[0] == 1.0  # getData returns a copy


def test_memory_thread_safety():
    mem = WorkingMemory()
    counts = {"n": 0}
    lock = threading.Lock()

    def cb(k, v):
        with lock:
            counts["n"] += 1
    mem.subscribe("shared", cb)

    def work(w):
        for i in range(2000):
            mem.insert("shared", i, writer=f"w{w}", tick=i)
            mem.insert(f"own/{w}/{i % 10}", i, writer=f"w{w}", tick=i)
            mem.get_entry("shared")
            mem.keys()
    threads = [threading.Thread(target=work, args=(w,)) for w in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert counts["n"] == 8 * 2000
    assert len([k for k in mem.keys() if k.startswith("own/")]) == 80
    assert mem.writers_seen("shared") == {f"w{w}" for w in range(8)}
    value, writer, tick = mem.get_entry("shared")
    assert value == 1999 and tick == 1999 and writer.startswith("w")


# ---------------------------------------------------------------- compiler

@pytest.mark.parametrize("path", MOLECULES, ids=lambda p: p.name)
def test_compiler_binds_every_atom(path):
    registry = standard_registry()
    spec = get_body_spec("nao")
    module, _ = load_module(path.read_bytes(), str(path), registry, spec)
    prog = compile_module(module, registry, spec, seed=3)
    assert len(prog.atoms) == sum(len(m.atoms) for m in module.molecules)
    live = prog.bind()
    for a, la in zip(prog.atoms, live.atoms):
        assert a.cls is registry[a.type_name] and isinstance(la.instance, a.cls)
        assert len(a.inputs) == len(a.node.inputs)
        for ci in la.inputs:
            assert len(ci.slots) == len(ci.node.sources)
            assert abs(ci.strengths.sum() - 1.0) < 1e-9 and (ci.strengths > 0).all()
    assert len(prog.games) == sum(m.kind == "game" for m in module.molecules)
    if any(m.kind == "actor" for m in module.molecules):
        assert prog.initiators


def test_compiler_initiators_and_rngs():
    prog = _program((ROOT / "molecules/reacting_to_resistance.mol").read_text(), body="nao")
    assert [prog.atoms[i].id for i in prog.initiators] == ["reacting_to_resistance.angle"]
    climb = prog.bind().atom("reacting_to_resistance.climb")
    again = _program((ROOT / "molecules/reacting_to_resistance.mol").read_text(), body="nao")
    other = again.bind().atom("reacting_to_resistance.climb").instance
    assert np.array_equal(climb.instance.learned_registers()["best"],
                          other.learned_registers()["best"])


# ---------------------------------------------------------------- runtime

def test_trial_runs_and_credits_provenance():
    r = _run(ARM_MOL, seconds=0.5, trials=3)
    assert [t.ticks for t in r.trials] == [50, 50, 50]
    tr = r.trials[0]
    assert tr.initiator == "wiggle.err"
    assert math.isfinite(tr.scores["total_err"])
    assert tr.credited["total_err"] == ["wiggle.climb", "wiggle.drive", "wiggle.err"]
    assert len(r.atom_scores[("wiggle.err", "total_err")]) == 3
    assert set(r.fitness_table()) == {"wiggle"}
    assert r.mem.get_entry("motor/Elbow").writer == "wiggle.drive"


def test_determinism_same_seed_same_trace():
    def trace(seed):
        buf = io.StringIO()
        _run(ARM_MOL, seconds=0.3, trials=2, seed=seed, trace=buf)
        return buf.getvalue().encode()
    a, b = trace(5), trace(5)
    assert a == b and len(a.splitlines()) == 61  # the header (issue 13), then 60 ticks
    assert json.loads(a.splitlines()[0])["molc_trace"] == 1
    first = json.loads(a.splitlines()[1])
    assert first["tick"] == 0 and any(w[2] == "wiggle.drive" for w in first["writes"])
    assert trace(6) != a


def test_nan_atom_reported_and_run_continues():
    registry = standard_registry()
    registry.register(NanMaker)
    text = ARM_MOL.replace("}\ngame", """  atom bad = nan_maker() {
    in x <- w/err
    out value -> w/bad
  }
}
game""", 1)
    r = _run(text, seconds=0.3, registry=registry)
    assert len(r.faults) == 1
    f = r.faults[0]
    assert (f.molecule, f.atom, f.tick) == ("wiggle", "bad", 2)
    assert (f.line, f.col) == (text.splitlines().index("  atom bad = nan_maker() {") + 1, 3)
    assert "non-finite" in f.message and "14:3" in str(f)
    assert r.trials[0].ticks == 30 and math.isfinite(r.trials[0].scores["total_err"])


def test_cycle_does_not_hang_a_tick():
    text = """language 1
actor loop {
  atom a = expr s {
    in s <- sense/Elbow
    out value -> c/a
  }
  atom b = expr x + y {
    in x <- c/a
    in y <- c/c
    out value -> c/b
  }
  atom c = expr 0.5 * z {
    in z <- c/b
    out value -> c/c
  }
  atom d = expr c {
    in c <- c/c
    in a <- c/a @ 2 | c/b @ 1
    out value -> c/d
  }
}
"""
    r = _run(text, seconds=0.2)
    tr = r.trials[0]
    assert tr.ticks == 20
    assert tr.activations <= 20 * 4 * 4
    assert math.isfinite(float(r.mem.get("c/b")))
    d = r.p.atom("loop.d")
    assert d.inputs[1].strengths[0] > d.inputs[1].strengths[1]


def test_ends_trial_atom_stops_the_trial():
    text = ARM_MOL.replace("}\ngame", """  atom stop = terminate(after=0.1) {
    in signal <- w/err
  }
}
game""", 1)
    r = _run(text, seconds=1.0)
    assert r.trials[0].ended_by == "wiggle.stop" and r.trials[0].ticks < 100


def test_stably_approximated():
    assert not stably_approximated([1.0, 1.0])
    assert stably_approximated([1.0, 1.01, 0.99])
    assert not stably_approximated([1.0, -1.0, 3.0])
    assert stably_approximated([1.0, -1.0] * 10)
    assert not stably_approximated([math.nan] * 5)


def test_reacting_to_resistance_on_nao():
    registry = standard_registry()
    spec = get_body_spec("nao")
    module, _ = load_module((ROOT / "molecules/reacting_to_resistance.mol").read_bytes(),
                            "r.mol", registry, spec)
    prog = compile_module(module, registry, spec, seed=1)
    body = make_body("nao", mode="fixed", obstacle=True, seed=1)
    try:
        r = Runner(prog, body, seed=1)
        tr = r.run_trial(2.0)
    finally:
        body.close()
    assert tr.ticks == 200 and not r.faults
    assert math.isfinite(tr.scores["elbow_surprise"]) and tr.scores["elbow_surprise"] > 0
    assert "reacting_to_resistance.climb" in tr.credited["elbow_surprise"]


# ---------------------------------------------------------------- CLI

def test_cli_run_exit_codes(tmp_path):
    runner = CliRunner()
    good = tmp_path / "good.mol"
    good.write_text(ARM_MOL)
    trace = tmp_path / "trace.jsonl"
    res = runner.invoke(cli, ["run", str(good), "--body", "arm", "--seconds", "0.2", "--trials",
                              "2", "--json", "--trace", str(trace)])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert math.isfinite(out["fitness"]["wiggle"]["total_err"]) and len(out["trials"]) == 2
    assert len(trace.read_text().splitlines()) == 41  # the header (issue 13), then 40 ticks
    res = runner.invoke(cli, ["run", str(good), "--body", "arm", "--seconds", "0.1"])
    assert res.exit_code == 0 and "wiggle" in res.stdout
    bad = tmp_path / "bad.mol"
    bad.write_text(ARM_MOL.replace("hill_climber", "hill_climbr"))
    res = runner.invoke(cli, ["run", str(bad), "--body", "arm"])
    assert res.exit_code == 1 and "Traceback" not in res.output
    assert "hill_climbr" in res.stderr
    res = runner.invoke(cli, ["run", str(good), "--body", "moon"])
    assert res.exit_code == 2


def test_cli_run_default_molecule_on_nao():
    res = CliRunner().invoke(cli, ["run", "--seconds", "0.5", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert math.isfinite(out["fitness"]["reacting_to_resistance"]["elbow_surprise"])


def test_builtin_t_is_the_trial_time_in_expressions_and_conditions() -> None:
    from molc.api import load_module
    from molc.interpreter.bodies import get_body_spec, make_body
    from molc.interpreter.compiler import compile_module
    from molc.interpreter.runtime import Runner
    from molc.stdlib_atoms import standard_registry
    src = ("actor clock {\n  atom now = expr t {\n    in x <- sense/Elbow\n"
           "    out value -> clock/t\n    when t >= 0.2\n  }\n}\n"
           "game g {\n  atom last = accumulate(op=last) {\n    in x <- clock/t\n"
           "    out value -> g/last\n  }\n  fitness max <- g/last\n}\n")
    registry, spec = standard_registry(plugins=False), get_body_spec("arm")
    module, _ = load_module(src, registry=registry, body=spec)
    body = make_body("arm")
    try:
        runner = Runner(compile_module(module, registry, spec), body)
        result = runner.run_trial(0.5)
    finally:
        body.close()
    assert result.scores["g"] == pytest.approx(0.49, abs=0.011)


class Raiser(NanMaker):
    """Raises from its second step on (a broken plug-in)."""

    name = "raiser"

    def step(self, inputs, t):
        self.n += 1
        if self.n >= 2:
            raise ZeroDivisionError("broken on purpose")
        return {"value": 1.0}


FAULTY_ARM_MOL = ARM_MOL.replace("}\ngame", """  atom bad = nan_maker() {
    in x <- w/err
    out value -> w/bad
  }
  atom broken = raiser() {
    in x <- w/err
    out value -> w/broken
  }
  atom gated = expr x * 2 {
    in x <- w/err
    in mix <- w/err @ 2 | w/bad @ 1
    out value -> w/gated
    when t > 0.05 and x >= 0
  }
  atom stop = terminate(after=0.4) {
    in signal <- w/gated
  }
}
game""", 1)

#: (file or text, body, body options, seconds, trials, Runner options)
TRACE_CASES = {
    "reacting": ("reacting_to_resistance.mol", "nao", {"mode": "fixed", "obstacle": True},
                 1.5, 2, {}),
    "orienting": ("orienting_to_objects.mol", "nao", {}, 1.0, 2, {}),
    "reaching": ("visual_reaching.mol", "nao", {"balls": "fixed"}, 1.0, 2, {"episode": 10}),
    "information": ("mutual_information.mol", "nao", {}, 1.0, 2, {}),
    "faults on the arm": (FAULTY_ARM_MOL, "arm", {}, 0.6, 2, {}),
}


def _case_run(case, trace):
    source, body_name, opts, seconds, trials, kw = TRACE_CASES[case]
    text = (ROOT / "molecules" / source).read_text() if source.endswith(".mol") else source
    registry = standard_registry()
    registry.register(NanMaker)
    registry.register(Raiser)
    prog = _program(text, body=body_name, registry=registry)
    body = make_body(body_name, **opts)
    buf = io.StringIO() if trace else None
    try:
        r = Runner(prog, body, seed=3, trace=buf, **kw)
        r.run(trials, seconds)
    finally:
        body.close()
    competing = {a.id: r.strengths(a.id) for a in prog.atoms if r.strengths(a.id)}
    return (buf.getvalue() if trace else None, [t.to_json() for t in r.trials],
            [str(f) for f in r.faults], r.path_episodes, competing, r.atom_scores)


@pytest.mark.parametrize("case", sorted(TRACE_CASES))
def test_tracing_does_not_change_a_run(case):
    """The tick loop with and without its trace calls: the same trials, faults, path evolution
    and fitness books (tracing only observes)."""
    traced, plain = _case_run(case, True), _case_run(case, False)
    assert traced[0] and plain[0] is None
    assert traced[1:] == plain[1:]
    if case == "reaching":
        assert traced[3] and traced[4]  # path evolution ran: episodes closed on competing inputs
    if case == "faults on the arm":
        faults = traced[2]
        assert any("non-finite" in f for f in faults)
        assert any("ZeroDivisionError: broken on purpose" in f for f in faults)
        assert all(t["ended_by"] == "wiggle.stop" for t in traced[1])


def test_generated_tick_code_is_in_tracebacks():
    """Every piece of the trial loop's code is in linecache under its file name, as it was
    written for this program: the lines shown name every atom and its .mol position, so a
    traceback through it shows readable lines."""
    import linecache

    from molc.interpreter import tickcode

    prog = _program(ARM_MOL)
    pieces = tickcode.trial_pieces(prog, prog.initiators, [], 0, False, False, False)
    codes = tickcode.TrialCodes()
    shown = []
    for piece in pieces:
        code = codes.get(piece)
        lines = linecache.getlines(code.co_filename)
        assert code.co_filename.startswith("<molc trial ") and tuple(lines) == piece.shown
        shown.append("".join(lines))
    for a in prog.atoms:
        assert any(f"# {a.id} = {a.type_name}  at .mol {a.where}" in text for text in shown)


def test_atoms_of_one_code_text_each_show_their_own_lines():
    """Two atoms whose code has the same text (a chain of the same expr) share one compile,
    but each has code of its own file name, so a traceback through either shows its lines."""
    import linecache

    from molc.interpreter import tickcode

    prog = _program(ARM_MOL.replace("  atom climb", "  atom again = expr (s - 0.5) ** 2 {\n"
                                    "    in s <- sense/Elbow\n    out value -> w/again\n  }\n"
                                    "  atom use = expr x {\n    in x <- w/again\n"
                                    "    out value -> w/use\n  }\n  atom climb", 1))
    pieces = tickcode.trial_pieces(prog, prog.initiators, [], 0, False, False, False)
    codes = tickcode.TrialCodes()
    err, again = (next(p for p in pieces if p.atom == prog.atom(f"wiggle.{n}").index)
                  for n in ("err", "again"))
    assert err.text == again.text and err.shown != again.shown
    for piece in pieces:  # all bound, as a trial binds them before its first tick
        codes.get(piece)
    assert codes.compiled == len({p.text for p in pieces})
    for piece, name in ((err, "err"), (again, "again")):
        code = codes.get(piece)
        inner = next(c for c in code.co_consts if hasattr(c, "co_consts"))  # make
        fire = next(c for c in inner.co_consts if hasattr(c, "co_consts"))
        assert fire.co_filename == code.co_filename
        shown = "".join(linecache.getlines(code.co_filename))
        assert f"# wiggle.{name} = expr  at .mol" in shown


def test_tick_code_is_compiled_once_wherever_its_atoms_sit():
    """The text of an atom's code names no slot, writer, index or position: a molecule moved
    down the file by another one before it is compiled again only for what is new, and the
    same pieces are found compiled."""
    from molc.interpreter import tickcode

    prog = _program(ARM_MOL)
    moved = _program(ARM_MOL.replace("actor ", "actor other {\n  atom s = expr x * 2.0 {\n"
                                     "    in x <- sense/Elbow\n    out value -> o/x\n  }\n}\n"
                                     "actor ", 1))
    assert len(moved.atoms) == len(prog.atoms) + 1
    codes = tickcode.TrialCodes()
    first = tickcode.trial_pieces(prog, prog.initiators, [], 0, False, False, False)
    for piece in first:
        codes.get(piece)
    assert codes.compiled == len(first)
    starters = [i + 1 for i in prog.initiators]  # the same initiators, one atom further down
    again = tickcode.trial_pieces(moved, starters, [], 0, False, False, False)
    assert [p.values for p in again] != [p.values for p in first]  # other slots and indexes
    for piece in again:
        codes.get(piece)
    assert codes.compiled == len(first) and codes.found == len(again)


def test_an_error_outside_the_atoms_has_a_readable_traceback():
    """A failure of the body (not of an atom) propagates, and its traceback shows the line of
    the generated loop that called it."""
    import traceback

    prog = _program(ARM_MOL)
    body = make_body("arm")

    def broken_step():
        raise RuntimeError("the body broke")
    body.step = broken_step
    try:
        with pytest.raises(RuntimeError, match="the body broke") as info:
            Runner(prog, body).run_trial(0.1)
    finally:
        body.close()
    text = "".join(traceback.format_exception(info.value))
    assert 'File "<molc trial ' in text and "body_step()" in text
