"""Semantic errors and warnings: the sem_* files of the bad-input corpus (each a clean molecule
with one defect, pinned by expected.json: the full set of codes, the position of the first with
the code the file is named after, the did-you-mean help), plus the limits generated here."""
from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from molc.api import check
from molc.dsl import nodes as n
from molc.dsl.checker import MAX_ATOMS_PER_MOLECULE, MAX_EXPR_NODES
from molc.dsl.diagnostics import CODES, ERROR, WARNING, MolError
from molc.dsl.parser import parse
from molc.dsl.printer import print_module

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import strategies as S  # noqa: E402
from test_syntax_errors import MANIFEST, check_entry, run  # noqa: E402

CORPUS = HERE / "bad_inputs"
SEMANTIC = sorted(f for f in MANIFEST if f.startswith("sem_"))
BASELINE = (CORPUS / "sem_clean_baseline.mol").read_text("utf-8")
#: codes that no committed file shows, because the input must be generated (too big, too deep)
GENERATED = {"E0009", "E0010", "E0014"}


@pytest.mark.parametrize("name", SEMANTIC)
def test_semantic_corpus(name):
    data = (CORPUS / name).read_bytes()
    diags, source, stage, seconds = run(data, name)
    want = MANIFEST[name]
    if not want["codes"]:
        assert diags == [], [d.render(source) for d in diags]
        return
    primary = check_entry(name, want, diags, source, stage)
    assert primary.severity == (WARNING if primary.code.startswith("W") else ERROR)
    for d in diags:
        assert d.file == name
        assert d.severity == (WARNING if d.code.startswith("W") else ERROR), d


def test_baseline_is_clean():
    """Every sem_* file is the baseline with one defect: the baseline itself has none."""
    assert check(parse(BASELINE)) == []


def test_corpus_covers_every_code():
    seen = {c for w in MANIFEST.values() for c in w["codes"]}
    semantic = {c for c in CODES if c.startswith(("E01", "W02"))}
    assert semantic <= seen, sorted(semantic - seen)
    assert set(CODES) - GENERATED <= seen, sorted(set(CODES) - GENERATED - seen)
    for code in semantic:  # each one has a file of its own, where it is the point
        assert any(f.startswith(f"sem_{code}_") for f in MANIFEST), code


def test_diagnostics_sorted_and_all_reported_at_once():
    name = "sem_many_errors_at_once.mol"
    diags, source, _, _ = run((CORPUS / name).read_bytes(), name)
    assert [(d.line, d.col) for d in diags] == sorted((d.line, d.col) for d in diags)
    assert len([d for d in diags if d.is_error]) >= 6


# ---------------------------------------------------------------- generated limits

def test_molecule_with_too_many_atoms_is_E0014():
    atoms = "".join(f"  atom a{i} = sensor() {{\n    in x <- sense/HeadYaw\n    out value -> "
                    f"k/a{i}\n  }}\n" for i in range(MAX_ATOMS_PER_MOLECULE + 1))
    text = "actor big {\n" + atoms + "}\n"
    diags, source, stage, seconds = run(text, "big.mol")
    assert stage == "check"
    e14 = [d for d in diags if d.code == "E0014"]
    assert len(e14) == 1 and (e14[0].line, e14[0].col) == (1, 1)


def test_expression_with_too_many_nodes_is_E0014():
    text = ("actor a {\n  atom e = expr sum([" + ", ".join(["x"] * MAX_EXPR_NODES) + "]) {\n"
            "    in x <- sense/HeadYaw\n    out value -> a/e\n  }\n}\n")
    diags, source, stage, seconds = run(text, "wide.mol")
    assert stage == "check"
    assert [(d.code, d.line, d.col) for d in diags if d.is_error] == [("E0014", 2, 3)]


def test_checker_reports_depth_of_built_trees_as_E0010():
    e: n.Expr = n.Var("x")
    for _ in range(150):
        e = n.Unary("-", e)
    atom = n.Atom("e", n.ExprTransfer(e), (n.Input("x", (n.Source("sense/HeadYaw"),)),),
                  (n.Output("value", "a/e"),))
    module = n.Module((n.Molecule("actor", "a", (atom,)),))
    assert "E0010" in {d.code for d in check(module)}
    with pytest.raises(MolError):
        parse(print_module(module))


def test_unsupported_version_is_E0013():
    d = check(parse("language 7\nactor a {\n}\n"))
    assert [x.code for x in d] == ["E0013"]
    assert "7" in d[0].message and d[0].help == "write `language 1`"


# ---------------------------------------------------------------- properties

@settings(derandomize=True, deadline=None, database=None, max_examples=60,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(S.valid_modules())
def test_generated_valid_modules_have_no_errors(module):
    text = print_module(module)
    diags = check(parse(text))
    assert not [d for d in diags if d.is_error], "\n".join(d.render(text) for d in diags)
    assert all(re.fullmatch(r"W02\d\d", d.code) for d in diags)


@settings(derandomize=True, deadline=None, database=None, max_examples=60,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(S.modules())
def test_check_never_raises_on_random_trees(module):
    """Random syntax trees mean nothing: check reports, never raises."""
    for d in check(module):
        assert d.code in CODES
        d.render(print_module(module))
