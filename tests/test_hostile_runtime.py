"""The runtime under hostile molecules and plug-ins (issue 8 points 8-9, issue 14 items 8-9).

Every call into an atom and every output write is inside the per-atom fault boundary, and the
run-time budgets (width cap, CPU time per step, state size) hold on their own: a molecule that
passes ``check`` makes ``molc run`` exit 0 with its faults reported, or exit 1 with a
diagnostic; never exit 3, never a hang, never unbounded memory. The reproducers of the issues
run through ``molc run`` in-process (plug-ins are given through the entry-point lookup); the
corpus of stdlib molecules runs in child processes under an address-space limit and a timeout.
"""
from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from molc.cli import cli
from molc.interpreter import runtime
from molc.stdlib_atoms import AtomType, PortSpec

# ---------------------------------------------------------------- plug-ins that misbehave


class _Plugin(AtomType):
    inputs = (PortSpec("x", ()),)
    outputs = (PortSpec("value", ()),)

    def reset(self) -> None:
        self.n = 0

    def step(self, inputs, t):
        self.n += 1
        return {"value": 1.0}


class ListStep(_Plugin):
    """Returns a list instead of a mapping (issue 14, item 8)."""
    name = "list_step"

    def step(self, inputs, t):
        return [1.0]


class ExitStep(_Plugin):
    """Raises SystemExit(0) in its step: a fault of the atom, not the end of molc."""
    name = "exit_step"

    def step(self, inputs, t):
        raise SystemExit(0)


class TypoPort(_Plugin):
    """Writes a port it does not have."""
    name = "typo_port"

    def step(self, inputs, t):
        return {"valeu": 1.0}


class ResetRaiser(_Plugin):
    """A game atom whose reset raises at a trial's start (not at its construction)."""
    name = "reset_raiser"

    def reset(self) -> None:
        self.resets = getattr(self, "resets", 0) + 1
        if self.resets > 1:
            raise RuntimeError("reset broken on purpose")
        self.n = 0


class OutOfMemory(_Plugin):
    """Runs out of memory in its step."""
    name = "out_of_memory"

    def step(self, inputs, t):
        raise MemoryError()


class BuildExit(_Plugin):
    """Raises SystemExit while it is built."""
    name = "build_exit"

    def reset(self) -> None:
        raise SystemExit(3)


class Hog(_Plugin):
    """Burns 0.4 s of CPU in every step."""
    name = "hog"

    def step(self, inputs, t):
        c0 = time.process_time()
        while time.process_time() - c0 < 0.4:
            pass
        return {"value": 1.0}


class Grower(_Plugin):
    """Keeps 4 KiB more state on every step."""
    name = "grower"

    def reset(self) -> None:
        self.kept = []

    def step(self, inputs, t):
        self.kept.append(b"x" * (1 << 12))
        return {"value": float(len(self.kept))}


PLUGINS = (ListStep, ExitStep, TypoPort, ResetRaiser, OutOfMemory, BuildExit, Hog, Grower)


class _EntryPoint:
    def __init__(self, cls):
        self.name, self.value, self._cls = cls.name, f"tests:{cls.__name__}", cls

    def load(self):
        return self._cls


@pytest.fixture
def plugins(monkeypatch):
    """The misbehaving types, installed as if by a distribution's ``molc.atoms`` entry points."""
    from importlib import metadata
    monkeypatch.setattr(metadata, "entry_points",
                        lambda group=None: [_EntryPoint(c) for c in PLUGINS])


def _arm_molecule(actor_atom: str = "", game_atom: str = "") -> str:
    """An arm molecule with one extra actor atom and/or game atom (reading ``w/err``)."""
    return f"""language 1
actor wiggle {{
  atom err = expr (s - 0.5) ** 2 {{
    in s <- sense/Elbow
    out value -> w/err
  }}
  atom climb = hill_climber(sigma=0.3, goal=max, hold=5) {{
    in reward <- w/err
    out params -> w/command
  }}
  atom drive = motor(joints=[Elbow]) {{
    in command <- w/command
  }}
{actor_atom}
}}
game total_err {{
  atom total = accumulate(op=sum) {{
    in x <- w/err
    out value -> total_err/sum
  }}
{game_atom}
  fitness max <- total_err/sum
}}
"""


def _run(tmp_path, text, *args):
    """``molc run`` on the arm, text then JSON: (exit code, stderr text, the JSON result)."""
    path = tmp_path / "hostile.mol"
    path.write_text(text)
    base = ["run", str(path), "--body", "arm", "--seconds", "0.3", "--trials", "2", *args]
    plain = CliRunner().invoke(cli, base)
    as_json = CliRunner().invoke(cli, [*base, "--json"])
    assert plain.exit_code == as_json.exit_code, (plain.output, as_json.output)
    result = json.loads(as_json.stdout) if as_json.exit_code == 0 else None
    return plain.exit_code, plain.stderr, result


#: issue 8's reproducer: it passed check and crashed molc run with exit 3; the checker now
#: refuses it (E0122), and the runtime faults it on its own (test_hostile_corpus_faults_...)
VECTOR_INTO_MOTOR = "  atom v = expr [s, s] {\n    in s <- sense/Elbow\n    out value -> motor/Elbow\n  }"


def test_a_vector_into_a_scalar_motor_key_is_refused_by_check(tmp_path):
    code, err, _ = _run(tmp_path, _arm_molecule(VECTOR_INTO_MOTOR))
    assert code == 1 and "E0122" in err and "Traceback" not in err


REPRODUCERS = {
    "step returns a list": (
        "  atom l = list_step() {\n    in x <- w/err\n    out value -> w/l\n  }",
        "", "l", "step returned list [1.0], not a mapping of its outputs"),
    "SystemExit in step": (
        "  atom e = exit_step() {\n    in x <- w/err\n    out value -> w/e\n  }",
        "", "e", "step raised SystemExit: 0"),
    "unknown port": (
        "  atom p = typo_port() {\n    in x <- w/err\n    out value -> w/p\n  }",
        "", "p", "wrote to 'valeu', which is not one of its outputs (value)"),
    "MemoryError in step": (
        "  atom m = out_of_memory() {\n    in x <- w/err\n    out value -> w/m\n  }",
        "", "m", "step raised MemoryError"),
    "a game's reset raises at a trial's start": (
        "", "  atom r = reset_raiser() {\n    in x <- w/err\n    out value -> total_err/r\n  }",
        "r", "reset raised RuntimeError: reset broken on purpose"),
}


@pytest.mark.parametrize("case", sorted(REPRODUCERS))
def test_reproducer_is_a_reported_fault_and_the_run_goes_on(plugins, tmp_path, case):
    actor_atom, game_atom, atom, message = REPRODUCERS[case]
    code, err, result = _run(tmp_path, _arm_molecule(actor_atom, game_atom))
    assert code == 0, err
    assert f"atom `{atom}`" in err and message in err
    faults = [f for f in result["faults"] if f["atom"] == atom]
    assert len(faults) == 1 and faults[0]["message"].startswith(message)
    assert faults[0]["line"] is not None and faults[0]["col"] is not None
    # the rest of the molecule ran both trials to the end and was scored
    assert [t["ticks"] for t in result["trials"]] == [30, 30]
    assert all(np.isfinite(t["scores"]["total_err"]) for t in result["trials"])


def test_a_step_that_raises_keeps_its_traceback(plugins, tmp_path):
    _, _, result = _run(tmp_path, _arm_molecule(REPRODUCERS["SystemExit in step"][0]))
    tb = result["faults"][0]["traceback"]
    assert "SystemExit" in tb and "raise SystemExit(0)" in tb  # the plug-in's own line


def test_an_atom_that_cannot_be_built_is_a_diagnostic(plugins, tmp_path):
    code, err, _ = _run(tmp_path, _arm_molecule(
        "  atom b = build_exit() {\n    in x <- w/err\n    out value -> w/b\n  }"))
    assert code == 1 and "cannot build `build_exit`" in err


def test_keyboard_interrupt_is_not_an_atom_fault():
    class Interrupter(_Plugin):
        name = "interrupter"

        def step(self, inputs, t):
            raise KeyboardInterrupt

    prog, body = _program_with(Interrupter)
    try:
        with pytest.raises(KeyboardInterrupt):
            runtime.Runner(prog, body).run_trial(0.3)
    finally:
        body.close()


def _program_with(cls, atom="  atom x = {name}() {{\n    in x <- w/err\n    out value -> w/x\n  }}"):
    from molc.api import load_module
    from molc.interpreter.bodies import get_body_spec, make_body
    from molc.interpreter.compiler import compile_module
    from molc.stdlib_atoms import standard_registry
    registry = standard_registry(plugins=False)
    registry.register(cls)
    spec = get_body_spec("arm")
    module, _ = load_module(_arm_molecule(atom.format(name=cls.name)), registry=registry,
                            body=spec)
    return compile_module(module, registry, spec, seed=0), make_body("arm")


def test_state_is_read_inside_the_fault_boundary():
    class StateRaiser(_Plugin):
        name = "state_raiser"

        def learned_registers(self):
            raise SystemExit(1)

    prog, body = _program_with(StateRaiser)
    try:
        r = runtime.Runner(prog, body)
        r.run_trial(0.1)
        assert r.atom_registers("wiggle.err") == {} and r.atom_state("wiggle.err") is not None
        assert r.atom_registers("wiggle.x") is None
        assert [(f.atom, f.message) for f in r.faults] == [
            ("x", "learned_registers raised SystemExit: 1")]
        assert r.atom_state("wiggle.x") is None  # disabled: not called again
        assert r.run_trial(0.1).ticks == 10
    finally:
        body.close()


def test_a_step_far_over_the_step_budget_is_faulted():
    prog, body = _program_with(Hog)
    try:
        r = runtime.Runner(prog, body, step_budget=0.1)
        tr = r.run_trial(0.3)
    finally:
        body.close()
    assert [f.atom for f in r.faults] == ["x"]
    assert "over the per-step budget of 0.1 s" in r.faults[0].message
    assert tr.ticks == 30  # the rest ran on


def test_state_over_the_state_budget_is_faulted_and_freed():
    prog, body = _program_with(Grower)
    try:
        r = runtime.Runner(prog, body, state_budget=1 << 20)
        r.run_trial(10.0)  # sized in turn at tick 999 at the latest (4th of 5 atoms): 4 MiB
    finally:
        body.close()
    assert [f.atom for f in r.faults] == ["x"]
    assert "over the budget of 1 MiB" in r.faults[0].message
    assert not hasattr(r.instances["wiggle.x"], "kept")  # its state was freed


def test_width_cap_faults_a_vector_that_doubles_every_tick(tmp_path):
    text = _arm_molecule("  atom g = expr [b, b] {\n    in a <- w/err\n    in b <- w/g\n"
                         "    out value -> w/g\n  }")
    code, err, result = _run(tmp_path, text)
    assert code == 0, err
    (fault,) = [f for f in result["faults"] if f["atom"] == "g"]
    assert f"over the width cap of {runtime.MAX_WIDTH}" in fault["message"]


def test_the_reserve_is_released_on_memory_error_and_taken_back():
    prog, body = _program_with(OutOfMemory)
    try:
        r = runtime.Runner(prog, body)
        r.run_trial(0.02)  # faults on tick 0, before the budgets' first look at tick 49
        assert r._reserve is None and r.faults[0].message.startswith("step raised MemoryError")
        r.run_trial(0.6)
        assert r._reserve is not None  # taken back
        r.run(1, 0.1)
        assert r._reserve is None  # given back for the report
    finally:
        body.close()


# ---------------------------------------------------------------- the hostile corpus


def corpus(sense: str, motor: str) -> dict[str, str]:
    """Molecules that pass ``check`` and try to crash, hang or exhaust the runtime."""
    def actor(body: str, name: str = "h") -> str:
        return f"actor {name} {{\n{body}}}\n"

    def game(body: str, key: str, name: str = "g") -> str:
        return f"game {name} {{\n{body}  fitness max <- {key}\n}}\n"

    def init(key: str = "r/t") -> str:
        return f"  atom s = expr sin(x * 1000 + t * 7777) {{ in x <- {sense}  out value -> {key} }}\n"

    def total(key: str) -> str:
        return game(f"  atom tot = accumulate(op=sum) {{ in x <- {key}  out value -> g/sum }}\n",
                    "g/sum")

    def doubling(n: int, last: str = "") -> str:
        return init("r/w0") + "".join(
            f"  atom w{i} = expr [x, x] {{ in x <- r/w{i - 1}  out value -> r/w{i} }}\n"
            for i in range(1, n + 1)) + last
    out = {
        "vector into motor": actor(f"  atom v = expr [s, s] {{ in s <- {sense}  out value -> "
                                   f"{motor} }}\n") + total(sense),
        "doubling every tick": actor(init() + "  atom g = expr [b, b] { in a <- r/t  in b <- r/g"
                                     "  out value -> r/g }\n") + total("r/t"),
        "40 chained doublings": actor(doubling(40)) + total("r/w40"),
        "index past a vector": actor(init() + "  atom v = expr [x, x] { in x <- r/t  out value -> "
                                     "r/v }\n  atom w = expr v[7] { in v <- r/v  out value -> "
                                     "r/w }\n") + total("r/w"),
        "vector fitness": actor(init() + "  atom v = expr [x, x, x] { in x <- r/t  out value -> "
                                "r/v }\n") + total("r/v"),
        "cycle, always true": actor(init() + "  atom a = expr b + 1 { in b <- r/b  in x <- r/t"
                                    "  out value -> r/a  when 1 }\n  atom b = expr a * 2 { in a "
                                    "<- r/a  out value -> r/b  when 1 }\n") + total("r/b"),
        "huge windows": actor(init() + "".join(
            f"  atom d{i} = delay(ticks=1000) {{ in x <- r/t  out value -> r/d{i} }}\n"
            for i in range(50))) + game("".join(
                f"  atom a{i} = accumulate(op=variance, window=100000) {{ in x <- r/d{i % 50}  "
                f"out value -> g/a{i} }}\n" for i in range(200))
                + "  atom tot = accumulate(op=sum) { in x <- g/a0  out value -> g/sum }\n",
                "g/sum"),
        "lzma over a wide vector": actor(doubling(12, "  atom z = expr [x, x, x] { in x <- r/w12"
                                                      "  out value -> r/z }\n"))
        + game("  atom c = compression_progress(window=2, bins=256, compressor=lzma) "
               "{ in x <- r/z  out value -> g/c }\n", "g/c"),
        "rls over a wide vector": actor(doubling(11, "  atom f = forward_model(algorithm=rls) "
                                                     "{ in state <- r/w11  out prediction -> "
                                                     "r/p }\n")) + total("r/p"),
        "thousands of atoms": "".join(actor(init(f"r/m{m}e0") + "".join(
            f"  atom e{i} = expr x * 0.5 + {i} {{ in x <- r/m{m}e{i - 1}  out value -> "
            f"r/m{m}e{i} }}\n" for i in range(1, 1000)), f"h{m}") for m in range(2))
        + total("r/m1e999"),
        "many kNN information games": actor(init()) + game("".join(
            f"  atom m{i} = mutual_information(estimator=knn, window=10000) {{ in x <- r/t  "
            f"in y <- {sense}  out value -> g/m{i} }}\n" for i in range(50))
            + "  atom tot = accumulate(op=sum) { in x <- g/m0  out value -> g/sum }\n", "g/sum"),
    }
    return {k: "language 1\n" + v for k, v in out.items()}


#: the child's address space (the run must stay far inside it) and its time limit
LIMIT_BYTES = 3 << 30
TIMEOUT = 120


def _limited() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT_BYTES, LIMIT_BYTES))


#: the most a corpus run may hold resident
PEAK_BYTES = 1536 << 20
#: ``molc run`` in the child, which reports its peak resident size on its last stderr line
CHILD = ("import atexit, resource, sys\n"
         "atexit.register(lambda: print('peak', resource.getrusage(resource.RUSAGE_SELF)"
         ".ru_maxrss * 1024, file=sys.stderr))\n"
         "from molc.cli import main\nmain(sys.argv[1:])\n")


def _molc_run(path: Path, body: str, seconds: str) -> subprocess.CompletedProcess:
    code = CHILD
    return subprocess.run([sys.executable, "-c", code, "run", str(path), "--body", body,
                           "--seconds", seconds, "--json"], capture_output=True, text=True,
                          timeout=TIMEOUT, preexec_fn=_limited)


def _check_corpus_run(tmp_path: Path, name: str, text: str, body: str, seconds: str) -> None:
    # exit 1: check refuses it (shapes, the cost budget); exit 0: it ran, faults reported
    path = tmp_path / "corpus.mol"
    path.write_text(text)
    out = _molc_run(path, body, seconds)
    assert out.returncode in (0, 1), (name, out.returncode, out.stderr[-2000:])
    last = out.stderr.strip().splitlines()[-1].split()
    assert last[0] == "peak" and int(last[1]) < PEAK_BYTES, (name, last)
    if out.returncode == 0:
        result = json.loads(out.stdout)
        assert result["trials"] and all(t["ticks"] > 0 for t in result["trials"])
    else:
        assert out.stderr.strip() and "Traceback" not in out.stderr


ARM = corpus("sense/Elbow", "motor/Elbow")


#: corpus runs that take seconds even on the arm (parsing 2,000 atoms dominates)
SLOW = {"thousands of atoms"}


@pytest.mark.parametrize("name", [pytest.param(k, marks=pytest.mark.slow) if k in SLOW else k
                                  for k in sorted(ARM)])
def test_hostile_corpus_on_the_arm(tmp_path, name):
    _check_corpus_run(tmp_path, name, ARM[name], "arm", "0.2")


def test_hostile_corpus_faults_what_it_should():
    """The corpus is hostile: the width cap and the shape check catch their molecules (the
    step budget's catch depends on the machine's speed; Hog above holds it to account). The
    runtime holds on its own: these are built without ``check``, which refuses them now."""
    from molc.api import load_module
    from molc.interpreter.bodies import get_body_spec, make_body
    from molc.interpreter.compiler import compile_module
    from molc.stdlib_atoms import standard_registry
    registry = standard_registry(plugins=False)
    spec = get_body_spec("arm")
    expected = {"doubling every tick": "width cap", "40 chained doublings": "width cap",
                "vector into motor": "takes a scalar"}
    for name, what in expected.items():
        module, _ = load_module(ARM[name], registry=registry, body=spec, strict=False)
        body = make_body("arm")
        try:
            r = runtime.Runner(compile_module(module, registry, spec), body)
            r.run_trial(0.3)
        finally:
            body.close()
        assert any(what in f.message for f in r.faults), (name, r.faults)


NAO = corpus("sense/LElbowRoll", "motor/LElbowRoll")


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(NAO))
def test_hostile_corpus_on_the_nao(tmp_path, name):
    _check_corpus_run(tmp_path, name, NAO[name], "nao", "0.3")


def test_out_of_memory_outside_the_atoms_is_not_an_internal_error(monkeypatch, capsys, tmp_path):
    """A MemoryError where no atom is to blame (the body, the trace, the report) is exit 1 with
    one line, never exit 3 with a traceback."""
    import molc.api
    from molc.cli import main

    def exhausted(*args, **kwargs):
        raise MemoryError()
    monkeypatch.setattr(molc.api, "evaluate", exhausted)
    path = tmp_path / "arm.mol"
    path.write_text(_arm_molecule())
    with pytest.raises(SystemExit) as ended:
        main(["run", str(path), "--body", "arm", "--seconds", "0.1"])
    err = capsys.readouterr().err
    assert ended.value.code == 1 and "out of memory" in err and "Traceback" not in err
