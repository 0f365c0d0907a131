"""Resource budgets at check time (issue 8, point 9, the static half): every atom type has a cost
model, the checker sums it and refuses a file beyond the budget, naming the costly atoms; the
memory estimates are measured against what the atoms really allocate."""
from __future__ import annotations

import tracemalloc
from importlib import resources

import numpy as np
import pytest
from click.testing import CliRunner

from molc.api import Budget, check, check_source
from molc.dsl.budget import GIB, atom_costs, parse_bytes, total
from molc.dsl.checker import Context
from molc.dsl.parser import parse
from molc.cli import cli
from molc.interpreter.bodies import get_body_spec
from molc.stdlib_atoms import standard_registry
from molc.stdlib_atoms.contract import AtomContext, Cost

REGISTRY = standard_registry(plugins=False)
SCALAR = {"nao": "sense/HeadYaw", "arm": "sense/Elbow"}
JOINT = {"nao": "HeadYaw", "arm": "Elbow"}


def _actor(body: str) -> str:
    return (f"actor a {{\n  atom m = motor(joints=[{JOINT[body]}]) {{\n"
            f"    in command <- {SCALAR[body]}\n  }}\n}}\n")


def _game(body: str, atoms: str, key: str) -> str:
    return _actor(body) + f"game g {{\n{atoms}  fitness max <- {key}\n}}\n"


def _codes(text: str, body: str, budget: Budget | None = None) -> list[str]:
    return sorted({d.code for d in check(parse(text), REGISTRY, get_body_spec(body),
                                         budget=budget) if d.is_error})


@pytest.fixture(params=["arm", "nao"])
def body(request):
    return request.param


# ---------------------------------------------------------------- the issue's reproducers

def test_lzma_compression_progress_over_a_100k_window_is_refused(body):
    text = _game(body, f"  atom c = compression_progress(window=100000, compressor=lzma) {{\n"
                 f"    in x <- {SCALAR[body]}\n    out value -> g/c\n  }}\n", "g/c")
    (d,) = [d for d in check(parse(text), REGISTRY, get_body_spec(body)) if d.is_error]
    assert d.code == "E0128" and "`g.c` (compression_progress" in d.message
    assert "--tick-budget" in d.help
    assert _codes(text.replace("lzma", "zlib").replace("100000", "1000"), body) == []


def test_a_thousand_long_delays_and_windows_are_refused(body):
    delays = "".join(f"  atom d{i} = delay(ticks=100000) {{\n    in x <- {SCALAR[body]}\n"
                     f"    out value -> g/d{i}\n  }}\n" for i in range(1000))
    assert _codes(_game(body, delays, "g/d0"), body) == ["E0105"]  # ticks are capped at 1000
    windows = "".join(f"  atom w{i} = accumulate(op=mean, window=100000) {{\n"
                      f"    in x <- {SCALAR[body]}\n    out value -> g/w{i}\n  }}\n"
                      for i in range(1000))
    diags = [d for d in check(parse(_game(body, windows, "g/w0")), REGISTRY,
                              get_body_spec(body)) if d.is_error]
    assert [d.code for d in diags] == ["E0127"]
    assert "997 more like them" in diags[0].message and "GiB" in diags[0].message
    assert "`g` " in diags[0].notes[0]  # the per-molecule sums


def test_a_thousand_knn_mutual_information_atoms_are_refused(body):
    atoms = "".join(f"  atom i{i} = mutual_information(estimator=knn, window=10000) {{\n"
                    f"    in x <- {SCALAR[body]}\n    in y <- sense/time\n"
                    f"    out value -> g/i{i}\n  }}\n" for i in range(1000))
    assert _codes(_game(body, atoms, "g/i0"), body) == ["E0128"]


def test_a_forward_model_over_a_20k_vector_is_refused(body):
    values = ", ".join(["0"] * 20000)
    atoms = (f"  atom v = constant(value=[{values}]) {{\n    out value -> g/v\n  }}\n"
             "  atom f = forward_model() {\n    in state <- g/v\n    out error -> g/e\n  }\n")
    diags = [d for d in check(parse(_game(body, atoms, "g/e")), REGISTRY, get_body_spec(body))
             if d.is_error]
    # 3.2 GB of covariance, and seconds to update it every tick
    assert [d.code for d in diags] == ["E0127", "E0128"]
    assert all("`g.f` (forward_model" in d.message for d in diags)
    small = atoms.replace(values, ", ".join(["0"] * 200))
    assert _codes(_game(body, small, "g/e"), body) == []


# ---------------------------------------------------------------- the budget as an option

def test_budget_is_an_option_of_the_api_and_the_cli(tmp_path):
    text = _game("arm", "  atom c = compression_progress(window=100000, compressor=lzma) {\n"
                 "    in x <- sense/Elbow\n    out value -> g/c\n  }\n", "g/c")
    assert Budget() == Budget(1 * GIB, 1.0)  # the documented defaults
    assert _codes(text, "arm", Budget(tick_seconds=10.0)) == []
    assert [d.code for d in check_source(text, "x.mol", body=get_body_spec("arm"))[0]] == ["E0128"]
    f = tmp_path / "big.mol"
    f.write_text(text)
    run = CliRunner().invoke
    assert run(cli, ["check", "--body", "arm", str(f)]).exit_code == 1
    assert run(cli, ["check", "--body", "arm", "--tick-budget", "10", str(f)]).exit_code == 0
    assert run(cli, ["check", "--body", "arm", "--memory-budget", "lots", str(f)]).exit_code == 2
    assert run(cli, ["check", "--body", "arm", "--memory-budget", "1KiB", "--tick-budget", "10",
                     str(f)]).exit_code == 1


@pytest.mark.parametrize("text, value", [("1GiB", GIB), ("512 MiB", 512 << 20), ("2G", 2 * GIB),
                                         ("1.5GB", 1_500_000_000), ("1000", 1000)])
def test_parse_bytes(text, value):
    assert parse_bytes(text) == value


@pytest.mark.parametrize("text", ["", "lots", "-1G", "0", "1 XB"])
def test_parse_bytes_refuses(text):
    with pytest.raises(ValueError):
        parse_bytes(text)


def test_packaged_molecules_are_far_under_the_budget():
    spec = get_body_spec("nao")
    for path in resources.files("molc.molecules").iterdir():
        if not path.name.endswith(".mol"):
            continue
        ctx = Context(parse(path.read_text("utf-8")), REGISTRY, spec)
        costs = atom_costs(ctx)
        assert costs, path.name
        whole = total(costs)
        assert whole.memory_bytes < 64 << 20 and whole.step_seconds < 0.05, (path.name, whole)


def test_every_registered_type_has_a_cost_from_its_defaults():
    for cls in REGISTRY:
        params = cls.with_defaults({p.name: ("HeadYaw",) if p.kind.value == "joints" else
                                    p.default for p in cls.params if p.required})
        sizes = {p.name: 3 for p in (*cls.inputs, *cls.outputs)}
        cost = cls.cost(params, sizes)
        assert isinstance(cost, Cost) and cost.memory_bytes > 0 and cost.step_seconds > 0


# ---------------------------------------------------------------- honest estimates

CASES = [  # type, parameters, input widths, ticks stepped (each window filled)
    ("delay", {"ticks": 1000}, {"x": 1}, 1100),
    ("delay", {"ticks": 500}, {"x": 3}, 600),
    ("accumulate", {"window": 3000, "op": "mean"}, {"x": 1}, 3100),
    ("accumulate", {"window": 500, "op": "sum"}, {"x": 3}, 600),
    ("mutual_information", {"window": 1000}, {"x": 2, "y": 2}, 1100),
    ("predictive_information", {"window": 1000}, {"x": 2}, 1100),
    ("forward_model", {}, {"state": 200}, 4),
    ("forward_model", {}, {"state": 60, "command": 40}, 4),
    ("compression_progress", {"window": 500}, {"x": 2}, 9 * 500 + 1),
    ("learning_progress", {"window": 1000}, {"error": 1}, 4100),
]


@pytest.mark.parametrize("name, params, widths, ticks", CASES,
                         ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_memory_estimate_is_within_a_factor_of_two_of_what_is_allocated(name, params, widths,
                                                                       ticks):
    """tracemalloc of building the atom and stepping it until its windows are full: what it
    holds after, and the peak while stepping, against ``memory_bytes`` and
    ``memory_bytes + scratch_bytes``."""
    cls = REGISTRY[name]
    full = cls.with_defaults(params)
    shapes = {k: () if w == 1 else (w,) for k, w in widths.items()}
    sizes = dict(widths)
    sizes.update({k: 1 if v is None or v == () else int(np.prod(v))
                  for k, v in cls.output_shapes(full, shapes).items()})
    est = cls.cost(full, sizes)
    data = np.random.default_rng(1)
    samples = [{k: float(data.normal()) if w == 1 else data.normal(size=w)
                for k, w in widths.items()} for _ in range(64)]
    warm = cls(full, np.random.default_rng(0), AtomContext(input_names=tuple(widths)))
    for t in range(min(ticks, 64)):  # the modules a step imports are not the atom's memory
        warm.step({k: v + 0.0 for k, v in samples[t % 64].items()}, t * 0.01)
    tracemalloc.start()
    try:
        atom = cls(full, np.random.default_rng(0), AtomContext(input_names=tuple(widths)))
        for t in range(ticks):
            atom.step({k: v + 0.0 for k, v in samples[t % 64].items()}, t * 0.01)
        held, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert 0.5 < held / est.memory_bytes < 2.0, (held, est)
    assert 0.5 < peak / (est.memory_bytes + est.scratch_bytes) < 2.0, (peak, est)
