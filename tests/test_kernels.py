"""Tick kernels (:class:`molc.stdlib_atoms.contract.TickKernel`) give bit for bit what the
protocol gives: for every atom type that offers one, the same molecules run through the real
tick code with the kernels and with them withdrawn (``tick_kernel`` -> None), on a scripted
body whose readings mix ordinary floats with NaN, +-inf, +-BIG and beyond, signed zeros (ties
of a running min or max), subnormals, NumPy scalars, ints and vectors (and a key never
written), and whose clock goes NaN and inf on some ticks; an atom's state is also broken on
purpose mid-trial (a fault). Compared: the trace (every write of every tick), every slot of
working memory with its writer and tick, every atom's full state, the commands, the faults and
the trial results; and the kernels answered (fewer steps were called)."""
from __future__ import annotations

import io
import itertools
import math
import pickle
from typing import Any

import numpy as np
import pytest

from molc.api import build, load_strict
from molc.interpreter.bodies import get_body_spec
from molc.interpreter.runtime import Runner
from molc.interpreter.trace import TraceWriter
from molc.stdlib_atoms import standard_registry
from molc.stdlib_atoms.contract import ParamKind

R = standard_registry(plugins=False)
SPEC = get_body_spec("arm")
BIG = 1e12
TICKS, TRIALS = 300, 2

#: the params each kernel is tried with (structure x values); every type that offers a kernel
#: must be here (test_every_kernel_is_covered)
PARAMS: dict[str, list[dict[str, Any]]] = {
    "sensor": [{"mode": m, "scale": s, "offset": o} for m in ("raw", "scale", "zscore")
               for s, o in ((1.0, 0.0), (2.5, -0.5), (-1e6, 3.0))],
    "accumulate": [{"op": op, "window": w, "seconds": s}
                   for op in R["accumulate"].param("op").choices
                   for w, s in ((0, 0.0), (0, 1.5), (0, 0.05), (5, 0.0))],
}


def _kernel(name: str, params: dict[str, Any]):
    cls = R[name]
    return cls.tick_kernel(cls.with_defaults(params),
                           {p.name: f"x{k}" for k, p in enumerate(cls.inputs)})


def test_every_kernel_is_covered():
    """A type offering a kernel for any choice of its enums is in PARAMS, and each type in
    PARAMS offers one for some of its params there (so the comparisons below test kernels)."""
    for name in R.names():
        cls = R[name]
        enums = [p for p in cls.params if p.kind is ParamKind.ENUM]
        offers = any(_kernel(name, dict(zip([p.name for p in enums], combo))) is not None
                     for combo in itertools.product(*(p.choices for p in enums)))
        assert offers == (name in PARAMS), name
    for name, grid in PARAMS.items():
        assert any(_kernel(name, params) is not None for params in grid), name


EDGES: list[Any] = [0.0, -0.0, 5e-324, -5e-324, 1.5, -2.25, BIG, -BIG, 1.0000001e12, -1e13,
                    1e308, -1e308, math.inf, -math.inf, math.nan, np.float64(0.5),
                    np.float64(math.nan), 3, np.array([0.25]), np.array([math.nan]),
                    np.array([1.0, -2.0]), np.array([math.inf, 0.5]), np.array([2e12, 1.0])]


def _stream(rng: np.random.Generator, n: int, ties: list[float]) -> list[Any]:
    """Ties of signed zeros first (a running min or max then meets 0.0 against -0.0), then
    runs of ordinary floats (where the kernels answer) broken by edge values."""
    out: list[Any] = [ties[int(i)] for i in rng.integers(len(ties), size=20)]
    while len(out) < n:
        out += [float(x) for x in rng.normal(0.0, 2.0, int(rng.integers(1, 12)))]
        out += [EDGES[int(i)] for i in rng.integers(len(EDGES), size=int(rng.integers(1, 4)))]
    return out[:n]


class ScriptBody:
    """The arm's keys, read from scripted streams (new ones each trial, seeded); commands
    recorded; the clock is the tick's time but NaN and inf on some ticks."""

    spec = SPEC

    def __init__(self, seed: int) -> None:
        self._seed, self._trials = seed, 0
        self._streams: dict[str, list[Any]] = {}
        self._clock: list[float] = []
        self._ticks = 0
        self.commands: dict[str, float] = {}
        self.sent: list[tuple[int, dict[str, float]]] = []

    def reset(self, seed: int) -> dict[str, Any]:
        rng = np.random.default_rng([self._seed, self._trials])
        ties = [0.0, -0.0, 0.5] if self._trials % 2 == 0 else [0.0, -0.0, -0.5]
        self._streams.update({k: _stream(rng, TICKS + 1, ties) for k in SPEC.sensors})
        self._clock[:] = [k * SPEC.tick_seconds for k in range(TICKS + 1)]
        for k in rng.integers(TICKS, size=8):
            self._clock[int(k)] = math.nan if k % 2 else math.inf
        self._trials += 1
        self._ticks = 0
        return {}

    @property
    def time(self) -> float:
        return self._clock[self._ticks]

    def reader(self, keys: list[str]):
        keys = [SPEC.resolve(k) for k in keys]
        return lambda: [self._streams[k][self._ticks] for k in keys]

    def write(self, commands: dict[str, float]) -> None:
        self.sent.append((self._ticks, dict(commands)))

    def step(self) -> None:
        self._ticks += 1

    def close(self) -> None:
        pass


def _mol_params(cls: Any, params: dict[str, Any]) -> str:
    def show(spec: Any, v: Any) -> str:
        return v if spec.kind is ParamKind.ENUM else repr(v)
    return ", ".join(f"{k}={show(cls.param(k), v)}" for k, v in params.items())


def _source(name: str, params: dict[str, Any]) -> str:
    """The type in a game reading body keys (NaN, vectors...) and in the actor, where its
    first output triggers an expr atom and feeds a game's accumulate (kernel to kernel)."""
    cls = R[name]
    keys = ["sense/Elbow", "sense/Shoulder", "sense/Pan"]
    ins = "\n".join(f"    in {p.name} <- {keys[k % 3]}" for k, p in enumerate(cls.inputs))
    late = "\n".join(f"    in {p.name} <- a/late" for p in cls.inputs)
    first = cls.outputs[0].name

    def outs(prefix: str) -> str:
        return "\n".join(f"    out {p.name} -> {prefix}/{p.name}" for p in cls.outputs)
    atom = f"{name}({_mol_params(cls, params)})"
    return f"""language 1
actor a {{
  atom k = {atom} {{
{ins}
{outs("a")}
  }}
  atom r = expr v * 2.0 {{
    in v <- a/{first}
    out value -> a/r
  }}
  atom never = expr v {{
    in v <- sense/Elbow
    out value -> a/late
    when t < -1
  }}
}}
game g {{
  atom k = {atom} {{
{ins}
{outs("g")}
  }}
  atom sum = accumulate(op=sum) {{
    in x <- a/{first}
    out value -> g/sum
  }}
  atom unwritten = {atom} {{
{late}
{outs("g/unwritten")}
  }}
  fitness max <- g/{first}
}}
"""


def bits(v: Any) -> bytes:
    """A value's type, shape and bytes: equal only when bit for bit the same."""
    if v is None:
        return b"None"
    a = np.asarray(v)
    return type(v).__name__.encode() + str(a.shape).encode() + a.astype(np.float64).tobytes()


def _run(text: str, seed: int, traced: bool, break_at: int | None,
         calls: dict[int, int]) -> tuple[dict[str, Any], dict[str, int]]:
    """What the run did, compared; and how many times each atom's ``step`` was called (from
    ``calls``: id of the instance -> calls)."""
    program = build(load_strict(text, registry=R, body=SPEC).module, SPEC, R)
    body = ScriptBody(seed)
    buf = io.StringIO()
    runner = Runner(program, body, seed=seed, trace=TraceWriter(buf) if traced else None)
    ticks = [0]

    def progress(n: int) -> None:  # every 50 ticks, inside the trial's loop
        ticks[0] += n
        if ticks[0] == break_at:  # a state that the step and the kernel both raise on
            state = runner.atom_state("a.k")
            if state is not None and "_sum" in state["attrs"]:
                state["attrs"]["_sum"] = None
                runner.set_atom_state("a.k", state)
    runner.progress = progress
    results = runner.run(TRIALS, TICKS * SPEC.tick_seconds)
    mem = runner.mem
    slots = [(k, bits(v), w, t) for k, (v, w, t) in
             ((k, mem.slot_entry(s)) for s, k in enumerate(program.slot_keys))]
    steps = {a.id: calls.pop(id(runner.instances[a.id]), 0) for a in program.atoms}
    return {"trace": buf.getvalue(), "slots": slots, "sent": repr(body.sent),
            "states": {a.id: pickle.dumps(runner.atom_state(a.id)) for a in program.atoms},
            "faults": [(f.molecule, f.atom, f.tick, f.message) for f in runner.faults],
            "results": repr([r.to_json() for r in results])}, steps


CASES = [(name, params) for name, grid in PARAMS.items() for params in grid]


@pytest.mark.parametrize("name,params", CASES,
                         ids=[f"{n}-{'-'.join(map(str, p.values()))}" for n, p in CASES])
def test_kernel_is_the_protocol_bit_for_bit(name, params, monkeypatch):
    cls = R[name]
    text = _source(name, params)
    calls: dict[int, int] = {}
    step = cls.step

    def counted(self, inputs, t):
        calls[id(self)] = calls.get(id(self), 0) + 1
        return step(self, inputs, t)
    monkeypatch.setattr(cls, "step", counted)
    seed = CASES.index((name, params))
    offers = _kernel(name, params) is not None
    for traced, break_at in ((True, None), (False, 100)):
        got, with_kernel = _run(text, seed, traced, break_at, calls)
        with monkeypatch.context() as m:
            m.setattr(cls, "tick_kernel", classmethod(lambda c, p, i: None))
            want, protocol = _run(text, seed, traced, break_at, calls)
        for k in want:
            assert got[k] == want[k], (k, traced)
        # a kernel answers the ordinary floats (most ticks, unless only the trial's first
        # seconds count) and leaves the rest to step (an unwritten input: every tick)
        for atom in ("a.k", "g.k", "g.unwritten"):
            if offers and atom != "g.unwritten":
                limit = 1.0 if params.get("seconds") else 0.5
                assert with_kernel[atom] < protocol[atom] * limit, (atom, with_kernel, protocol)
            else:
                assert with_kernel[atom] == protocol[atom] > 0, (atom, with_kernel, protocol)
    if params.get("op") == "sum" and params["window"] == 0 and params["seconds"] != 0.05:
        assert [f for f in got["faults"] if f[:2] == ("a", "k")], got["faults"]  # the break
