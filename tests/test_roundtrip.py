"""The printer and the parser are inverses: ``parse(print_module(t)) == t`` for random trees,
printing is idempotent, and ``molc fmt`` (parse, then print) keeps every comment and all
metadata."""
from __future__ import annotations

import re
import sys
from collections import Counter
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from molc.api import check
from molc.dsl import nodes as n
from molc.dsl.parser import parse
from molc.dsl.printer import expr as print_expr
from molc.dsl.printer import literal as print_literal
from molc.dsl.printer import print_module

sys.path.insert(0, str(Path(__file__).resolve().parent))
import strategies as S  # noqa: E402

PROPERTY = settings(derandomize=True, deadline=None, database=None, max_examples=80,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def fmt(text: str) -> str:
    return print_module(parse(text))


def comments_of(text: str) -> Counter:
    """The comments of a text (outside strings), as a multiset."""
    from molc.dsl.parser import _SCAN
    return Counter(m.group().rstrip() for m in _SCAN.finditer(text) if m.group().startswith("#"))


# ---------------------------------------------------------------- trees

@PROPERTY
@given(S.modules())
def test_random_syntax_trees_round_trip(module):
    text = print_module(module)
    again = parse(text)
    assert again == module, text
    assert print_module(again) == text


@PROPERTY
@given(S.valid_modules())
def test_random_valid_trees_round_trip(module):
    text = print_module(module)
    again = parse(text)
    assert again == module, text
    assert print_module(again) == text
    assert not [d for d in check(again) if d.is_error]


@settings(PROPERTY, max_examples=300)
@given(S.exprs())
def test_expressions_round_trip(e):
    """Fewest parentheses, same structure: every expression reads back as itself."""
    atom = n.Atom("e", n.ExprTransfer(e), condition=e)
    module = n.Module((n.Molecule("actor", "a", (atom,)),))
    text = print_module(module)
    back = parse(text).molecules[0].atoms[0]
    assert back.transfer.expr == e, print_expr(e)
    assert back.condition == e
    assert print_expr(back.transfer.expr) == print_expr(e)


@settings(PROPERTY, max_examples=200)
@given(S.literals())
def test_literals_round_trip(lit):
    module = n.Module((n.Molecule("actor", "a", meta=(n.MetaEntry("v", lit),)),))
    back = parse(print_module(module)).molecules[0].meta[0].value
    assert back == lit, print_literal(lit)
    assert type(back) is type(lit)
    if isinstance(lit, n.Number):  # 5 stays an int, 5.0 a float
        assert type(back.value) is type(lit.value)


def test_canonical_text_is_a_fixed_point():
    messy = ("language 1 actor   a reflex{atom e=expr(x+1)*(2)  {out value->a/e in x<-sense/HeadYaw"
             "} meta{id=\"m\"}}")
    once = fmt(messy)
    assert fmt(once) == once
    assert "atom e = expr (x + 1) * 2 {" in once


def test_negative_numbers_are_canonical():
    """`-2` is the number -2, and the printer writes `- -2` and `(-2) ** x` so they read back."""
    for text, want in [("- 2", n.Num(-2.0)), ("--2", n.Num(2.0)), ("-(2)", n.Num(-2.0)),
                       ("(-2) ** x", n.Binary("**", n.Num(-2.0), n.Var("x"))),
                       ("-2 ** x", n.Unary("-", n.Binary("**", n.Num(2.0), n.Var("x")))),
                       ("x - -2", n.Binary("-", n.Var("x"), n.Num(-2.0)))]:
        e = parse(f"actor a {{\n  atom e = expr {text} {{}}\n}}\n").molecules[0].atoms[0].transfer.expr
        assert e == want, text
        assert e == n.normalize(e)


# ---------------------------------------------------------------- comments and metadata

COMMENTED = """# preamble: what this file is
language 1

# the actor
actor a reflex {  # on the head line
  meta {
    # before an entry
    id = "a1"  # after an entry
    fitness = {g = {mean = 0.5, runs = [1, 2.5, -3]}, h = 1}
  }
  # before the atom
  atom e = expr (x - y) ** 2 {  # on the atom line
    in x <- sense/HeadYaw  # after an input
    # before the input y
    in y <- sense/HeadPitch @ 0.25 | a/other @ 0.75
    out value -> a/e  # after an output
    reg acc = 0
    when x > 0  # after the condition
    meta {
      note = "a # inside a string is no comment"
    }
  }
  atom other = sensor(mode=scale, scale=2.0) {
    in x <- sense/HeadYaw
    out value -> a/other
  }  # after an atom
}  # after the molecule

game g {
  atom t = accumulate(op=mean) {
    in x <- a/e
    out value -> g/t
  }
  # before the fitness
  fitness min <- g/t  # after the fitness
}
# footer 1
# footer 2
"""


def test_fmt_keeps_every_comment():
    out = fmt(COMMENTED)
    assert comments_of(out) == comments_of(COMMENTED)
    assert "a # inside a string is no comment" in out
    assert fmt(out) == out
    assert parse(out) == parse(COMMENTED)


def test_fmt_keeps_comments_on_their_statements():
    out = fmt(COMMENTED).splitlines()

    def line_with(text):
        return next(x for x in out if text in x)
    assert "in x <- sense/HeadYaw" in line_with("# after an input")
    assert "out value -> a/e" in line_with("# after an output")
    assert "fitness min <- g/t" in line_with("# after the fitness")
    assert 'id = "a1"' in line_with("# after an entry")
    assert out.index(line_with("# before the atom")) + 1 == out.index(line_with("atom e ="))
    assert out.index(line_with("# before the input y")) + 1 == \
        out.index(line_with("in y <- sense/HeadPitch"))
    assert out[-2:] == ["# footer 1", "# footer 2"]


def test_fmt_keeps_metadata():
    module = parse(COMMENTED)
    again = parse(fmt(COMMENTED))
    a, a2 = module.molecule("a"), again.molecule("a")
    assert a2.meta == a.meta
    assert n.from_literal(n.meta_get(a2.meta, "fitness")) == \
        {"g": {"mean": 0.5, "runs": (1, 2.5, -3)}, "h": 1}
    assert a2.atom("e").meta == a.atom("e").meta
    assert a2.atom("e").registers == a.atom("e").registers
    assert [s.strength for s in a2.atom("e").input("y").sources] == [0.25, 0.75]
    assert a2.tags == ("reflex",)


@settings(PROPERTY, max_examples=60)
@given(S.modules(), st.data())
def test_random_comments_survive_fmt(module, data):
    """Comments put at random line ends and between random lines of a printed module are all
    in the formatted text, and formatting that text again changes nothing."""
    lines = print_module(module).split("\n")
    out = []
    for i, line in enumerate(lines):
        if data.draw(st.integers(0, 4), label=f"before {i}") == 0:
            out.append(f"# c{i} before")
        if line and data.draw(st.integers(0, 3), label=f"after {i}") == 0:
            line += f"  # c{i} after"
        out.append(line)
    text = "\n".join(out)
    formatted = fmt(text)
    assert comments_of(formatted) == comments_of(text), formatted
    assert parse(formatted) == module
    assert fmt(formatted) == formatted


@PROPERTY
@given(S.valid_modules())
def test_valid_metadata_survives_fmt(module):
    again = parse(fmt(print_module(module)))
    for m, m2 in zip(module.molecules, again.molecules):
        assert m2.meta == m.meta and m2.tags == m.tags
        for a, a2 in zip(m.atoms, m2.atoms):
            assert a2.meta == a.meta and a2.registers == a.registers


def test_printer_output_is_stable_text():
    """One canonical layout: two-space indents, one statement a line, a blank line between
    molecules, a final newline."""
    out = fmt(COMMENTED)
    assert out.endswith("\n") and not out.endswith("\n\n")
    assert all(not re.match(r"^( {2})* \S", line) for line in out.splitlines())
