"""Conformance of every registered atom type to the atom contract (``molc.stdlib_atoms.contract``),
in the spirit of Gymnasium's environment checker: declarations validate, ``reset`` restores a
fresh instance, steps give well-shaped finite outputs, mutations give valid params, the same seed
gives the same outputs, and NaN/inf inputs never escape as exceptions or outputs.
"""
from __future__ import annotations

import copy
import math
import subprocess
import sys
import warnings
from typing import Any

import numpy as np
import pytest

from molc.interpreter.bodies.nao_spec import nao_body_spec
from molc.stdlib_atoms import STDLIB_ATOM_TYPES, standard_registry
from molc.stdlib_atoms.contract import AtomContext, AtomType, ParamKind

BODY = nao_body_spec()
JOINTS = BODY.joints
LIMITS = {j: (BODY.motors[f"motor/{j}"].low, BODY.motors[f"motor/{j}"].high)
          for j in JOINTS if f"motor/{j}" in BODY.motors}
REGISTRY = standard_registry(plugins=False)
TYPES = list(REGISTRY)
VEC = 3  # width of vector inputs given to ports of any shape
#: small windows so that fits happen within the short runs of these tests
FAST = {"window": 20, "every": 10, "batch": 10, "hold": 2}


def evaluate(env):  # the trivial compiled expression given to ``expr``
    return sum(float(np.sum(v)) for v in env.values())


def params_for(cls: type[AtomType]) -> dict[str, Any]:
    given: dict[str, Any] = {}
    if cls.param("joints") is not None:
        given["joints"] = ("HeadYaw", "LElbowRoll")
    for name, v in FAST.items():
        spec = cls.param(name)
        if spec is not None and spec.problem(v, JOINTS) is None:
            given[name] = v
    return cls.with_defaults(given)


def context_for(cls: type[AtomType]) -> AtomContext:
    names = tuple(p.name for p in cls.inputs) + (("aux",) if cls.variadic_inputs else ())
    outs = ("result",) if cls.name == "expr" else tuple(p.name for p in cls.outputs)
    return AtomContext(joints=JOINTS, joint_limits=LIMITS, tick_seconds=0.01,
                       input_names=names, output_names=outs)


def make(cls: type[AtomType], rng: np.random.Generator, params: dict | None = None) -> AtomType:
    kw = {"evaluate": evaluate} if cls.name == "expr" else {}
    return cls(params or params_for(cls), rng, context_for(cls), **kw)


def input_stream(cls: type[AtomType], n: int, seed: int = 0) -> list[dict[str, Any]]:
    """Well-shaped, time-varying inputs for every declared port (and one variadic extra)."""
    rng = np.random.default_rng(seed)
    ports = list(cls.inputs) + ([type(cls.inputs[0])("aux", ())] if cls.variadic_inputs and
                                cls.inputs else [])
    if cls.variadic_inputs and not cls.inputs:
        from molc.stdlib_atoms.contract import PortSpec
        ports = [PortSpec("aux", ()), PortSpec("aux2", None)]
    stream = []
    for i in range(n):
        step = {}
        for p in ports:
            if p.name in ("open", "signal", "trigger"):
                step[p.name] = float(rng.random() < 0.5) if p.name != "signal" else 0.0
            elif p.name == "index":
                step[p.name] = float(rng.integers(0, 2))
            elif p.name == "t":
                step[p.name] = 0.01 * i
            elif p.shape == ():
                step[p.name] = float(rng.normal())
            else:
                step[p.name] = rng.normal(size=VEC) + np.sin(0.1 * i)
        stream.append(step)
    return stream


def run(atom: AtomType, stream: list[dict[str, Any]], t0: int = 0) -> list[Any]:
    return [atom.step(inp, 0.01 * (t0 + i)) for i, inp in enumerate(stream)]


def same(a: Any, b: Any) -> bool:
    if a is None or b is None:
        return a is b
    if set(a) != set(b):
        return False
    return all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in a)


def check_finite(outs: list[Any]) -> None:
    for o in outs:
        if o is None:
            continue
        for k, v in o.items():
            arr = np.asarray(v, dtype=float)
            assert arr.ndim <= 1, f"{k} is not a float or 1-D array"
            assert np.all(np.isfinite(arr)), f"{k} = {v!r} is not finite"
            assert np.all(np.abs(arr) <= 1e12), f"{k} = {v!r} exceeds 1e12"


ids = [t.name for t in TYPES]


def test_registry_holds_every_stdlib_type() -> None:
    assert len(REGISTRY) == len(STDLIB_ATOM_TYPES)
    assert {t.name for t in STDLIB_ATOM_TYPES} == set(REGISTRY.names())
    assert standard_registry(plugins=False) is not standard_registry(plugins=False)


def test_importing_the_registry_is_light() -> None:
    code = ("import sys, molc.stdlib_atoms as s; s.standard_registry(plugins=False); "
            "print(','.join(m for m in ('sklearn', 'scipy', 'cma') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


@pytest.mark.parametrize("cls", TYPES, ids=ids)
def test_declarations(cls: type[AtomType]) -> None:
    assert cls.name.isidentifier()
    assert cls.summary and cls.documentation()
    assert cls.roles and cls.roles <= {"actor", "game"}
    names = [p.name for p in cls.params]
    assert len(names) == len(set(names))
    assert len({p.name for p in cls.inputs}) == len(cls.inputs)
    assert len({p.name for p in cls.outputs}) == len(cls.outputs)
    for spec in cls.params:
        if spec.required:
            continue
        assert spec.problem(spec.default, JOINTS) is None, (spec.name, spec.default)
        if spec.kind is ParamKind.ENUM:
            assert spec.default in spec.choices
    full = params_for(cls)
    for spec in cls.params:
        assert spec.problem(full[spec.name], JOINTS) is None


@pytest.mark.parametrize("cls", TYPES, ids=ids)
def test_step_gives_well_shaped_finite_outputs(cls: type[AtomType]) -> None:
    atom = make(cls, np.random.default_rng(1))
    outs = run(atom, input_stream(cls, 80))
    check_finite(outs)
    written = [o for o in outs if o]
    allowed = {p.name for p in cls.outputs} | set(cls.implicit_writes(atom.p))
    if cls.name == "expr":
        allowed = {"result"}
    for o in written:
        assert set(o) <= allowed, set(o) - allowed
        for k, v in o.items():
            port = cls.output(k)
            if port is not None and port.shape == ():
                assert np.ndim(v) == 0, f"{k} should be a scalar"
    if cls.ends_trial:
        assert hasattr(atom, "fired")
    elif any(not p.optional for p in cls.outputs) or cls.implicit_writes(atom.p):
        assert written, "never wrote an output"
    assert isinstance(atom.learned_registers(), dict)


@pytest.mark.parametrize("cls", TYPES, ids=ids)
def test_reset_restores_a_fresh_instance(cls: type[AtomType]) -> None:
    atom = make(cls, np.random.default_rng(2))
    stream = input_stream(cls, 60, seed=3)
    run(atom, stream)
    snapshot = copy.deepcopy(atom.rng)
    atom.reset()
    fresh = make(cls, snapshot)
    a, b = run(atom, stream), run(fresh, stream)
    assert all(same(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("cls", TYPES, ids=ids)
def test_same_seed_same_outputs(cls: type[AtomType]) -> None:
    stream = input_stream(cls, 60, seed=4)
    a = run(make(cls, np.random.default_rng(5)), stream)
    b = run(make(cls, np.random.default_rng(5)), stream)
    assert all(same(x, y) for x, y in zip(a, b))


BAD = [math.nan, math.inf, -math.inf, 1e300, -1e300]


@pytest.mark.parametrize("cls", TYPES, ids=ids)
def test_nan_and_inf_inputs_are_contained(cls: type[AtomType]) -> None:
    rng = np.random.default_rng(6)
    stream = input_stream(cls, 120, seed=7)
    for i, inp in enumerate(stream):
        if i % 3 == 0:
            continue
        for k in list(inp):
            r = rng.random()
            if r < 0.3:
                inp[k] = BAD[int(rng.integers(len(BAD)))]
            elif r < 0.6 and isinstance(inp[k], np.ndarray):
                v = inp[k].copy()
                v[int(rng.integers(v.size))] = BAD[int(rng.integers(len(BAD)))]
                inp[k] = v
    atom = make(cls, np.random.default_rng(8))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no overflow/invalid warning escapes
        outs = run(atom, stream)
    check_finite(outs)
    # a silent, even step: also without any input at all
    check_finite([make(cls, np.random.default_rng(9)).step({}, 0.0)])


def bits(v: Any) -> bytes:
    return np.asarray(v, dtype=float).ravel().tobytes()


@pytest.mark.parametrize("cls", TYPES, ids=ids)
def test_a_float_gives_what_a_one_element_array_gives(cls: type[AtomType]) -> None:
    """Atoms take a plain float (the per-tick common case) by a fast path of their own: it must
    give bit for bit the numbers the array path gives for the same value as a 1-element array
    (floats where the array path gives arrays), and draw the same random numbers."""
    rng = np.random.default_rng(12)
    special = BAD + [0.0, -0.0, 1e12, 5e-324]
    floats = []
    for inp in input_stream(cls, 150, seed=13):
        row = {k: float(v[0]) if isinstance(v, np.ndarray) else v for k, v in inp.items()}
        for k in row:
            if rng.random() < 0.15:
                row[k] = special[int(rng.integers(len(special)))]
        floats.append(row)
    arrays = [{k: np.array([v]) for k, v in row.items()} for row in floats]
    a, b = make(cls, np.random.default_rng(14)), make(cls, np.random.default_rng(14))
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i, (f, arr) in enumerate(zip(floats, arrays)):
            x, y = a.step(f, 0.01 * i), b.step(arr, 0.01 * i)
            assert (x is None) == (y is None), i
            if x is not None:
                assert set(x) == set(y), i
                assert all(bits(x[k]) == bits(y[k]) for k in x), (i, x, y)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state


@pytest.mark.parametrize("cls", TYPES, ids=ids)
def test_specific_mutation_gives_valid_params(cls: type[AtomType]) -> None:
    rng = np.random.default_rng(10)
    params = {k: v for k, v in params_for(cls).items()}
    declared = {p.name for p in cls.params}
    changed = 0
    for _ in range(30):
        m = cls.mutate(params, rng, JOINTS)
        assert isinstance(m.description, str) and m.description
        assert set(m.params) <= declared
        full = cls.with_defaults(m.params)
        for spec in cls.params:
            assert spec.problem(full[spec.name], JOINTS) is None, (spec.name, full[spec.name])
        changed += dict(m.params) != params
        params = dict(m.params)
        # the mutant must still run
        atom = make(cls, np.random.default_rng(11), cls.with_defaults(params))
        check_finite(run(atom, input_stream(cls, 5)))
    if cls.name != "expr" and cls.params:
        assert changed > 0


def test_motor_mutation_swaps_one_joint_for_another() -> None:
    cls = REGISTRY["motor"]
    m = cls.mutate({"joints": ("LElbowRoll",)}, np.random.default_rng(0), JOINTS)
    (j,) = m.params["joints"]
    assert j != "LElbowRoll" and j in JOINTS
    assert j in m.description and "LElbowRoll" in m.description


def test_hill_climber_mutation_can_flip_the_goal() -> None:
    cls = REGISTRY["hill_climber"]
    rng = np.random.default_rng(0)
    descriptions = [cls.mutate({"goal": "max"}, rng).description for _ in range(30)]
    assert any("max -> min" in d for d in descriptions)
    assert any(d.startswith("sigma") for d in descriptions)
    assert any(d.startswith("p_worse") for d in descriptions)


def test_network_mutation_is_gaussian_on_every_weight() -> None:
    cls = REGISTRY["network"]
    atom = make(cls, np.random.default_rng(0), cls.with_defaults({"hidden": 4}))
    atom.step({"a": 0.5, "b": np.array([0.1, -0.2])}, 0.0)
    w = atom.learned_registers()["weights"]
    assert len(w) == cls.weight_count(3, 4, 1)
    m = cls.mutate({"hidden": 4, "weights": w, "sigma": 0.1}, np.random.default_rng(1))
    diff = np.array(m.params["weights"]) - np.array(w)
    assert np.all(diff != 0) and 0.05 < diff.std() < 0.2
    # weights fixed in params reproduce the network whatever the generator
    p = cls.with_defaults({"hidden": 4, "weights": w})
    a = make(cls, np.random.default_rng(5), p).step({"a": 0.5, "b": np.array([0.1, -0.2])}, 0)
    b = atom.step({"a": 0.5, "b": np.array([0.1, -0.2])}, 0.0)
    assert a["value"] == pytest.approx(b["value"], abs=1e-5)


def test_expr_needs_its_compiled_expression_and_uses_registers() -> None:
    cls = REGISTRY["expr"]
    with pytest.raises(TypeError):
        cls({}, np.random.default_rng(0))
    atom = cls({}, np.random.default_rng(0), AtomContext(output_names=("err",)),
               {"k": 2.0}, evaluate=lambda env: env["k"] * (env["a"] - env["b"]) ** 2)
    assert atom.step({"a": 3.0, "b": 1.0}, 0.0) == {"err": 8.0}
    assert cls.mutate({}, np.random.default_rng(0)).description == "see dsl GP operators"
    # an expression that fails or overflows holds the last value
    bad = cls({}, np.random.default_rng(0), evaluate=lambda env: 1.0 / env["a"])
    assert bad.step({"a": 2.0}, 0.0) == {"value": 0.5}
    assert bad.step({"a": 0.0}, 0.0) == {"value": 0.5}
