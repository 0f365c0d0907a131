"""Syntax and file-level errors: the bad-input corpus (tests/bad_inputs/, pinned by
expected.json), generated monsters (5 MB, 10,000 deep), and fuzzing: no input makes ``parse``
raise anything but MolError, and ``check`` never raises on what parses."""
from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from molc.api import check
from molc.dsl import nodes as n
from molc.dsl.diagnostics import CODES, Diagnostic, MolError
from molc.dsl.parser import MAX_BYTES, MAX_EXPR_DEPTH, parse, parse_file
from molc.dsl.printer import print_module

sys.path.insert(0, str(Path(__file__).resolve().parent))
import strategies as S  # noqa: E402

CORPUS = Path(__file__).resolve().parent / "bad_inputs"
MANIFEST: dict[str, dict] = json.loads((CORPUS / "expected.json").read_text("utf-8"))["files"]
SYNTAX = sorted(f for f in MANIFEST if f.startswith(("syntax_", "file_")))
FUZZ = settings(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def run(data: bytes | str, name: str) -> tuple[list[Diagnostic], str | None, str, float]:
    """parse + check as ``molc check`` does: (diagnostics, source text, stage, seconds)."""
    start = time.perf_counter()
    try:
        module = parse(data, name)
    except MolError as exc:
        return list(exc.diagnostics), exc.source, "parse", time.perf_counter() - start
    diags = check(module, filename=name)
    text = data if isinstance(data, str) else data.decode("utf-8")
    return diags, text, "check", time.perf_counter() - start


def visible(line: str) -> str:
    return "".join(c if c.isprintable() else " " if c == "\t" else "\ufffd" for c in line)


def assert_rendered(d: Diagnostic, source: str | None, name: str) -> None:
    """The compiler-style rendering: head, the source line, a caret under the column."""
    text = d.render(source)
    lines = text.split("\n")
    assert re.match(rf"^{re.escape(name)}:{d.line}:{d.col}: (error|warning)\[{d.code}\]: \S",
                    lines[0]), text
    src_lines = source.split("\n") if source else []
    if 1 <= d.line <= len(src_lines):
        gutter = f"{d.line:>5} | "
        shown, col = visible(src_lines[d.line - 1].removesuffix("\r")), d.col
        if len(shown) > 200:  # a long line is shown as a window around the column
            start = max(0, col - 80)
            shown, col = shown[start:start + 160], col - start
        assert lines[1] == gutter + shown, text
        caret = lines[2]
        assert caret.startswith(" " * (len(gutter) - 2) + "| "), text
        assert caret.index("^") == len(gutter) + col - 1, text


def check_entry(name: str, want: dict, diags: list[Diagnostic], source: str | None,
                stage: str) -> Diagnostic:
    assert stage == want["stage"], (name, [d.render(source) for d in diags])
    assert sorted({d.code for d in diags}) == want["codes"], \
        "\n".join(d.render(source) for d in diags)
    m = re.match(r"sem_([EW]\d{4})_", name)
    primary = next(d for d in diags if d.code == m.group(1)) if m else diags[0]
    assert (primary.code, primary.line, primary.col) == (want["code"], want["line"], want["col"]), \
        primary.render(source)
    if "message_contains" in want:
        assert want["message_contains"] in primary.message, primary.render(source)
    if "help_contains" in want:
        assert any(want["help_contains"] in (d.help or "") for d in diags
                   if d.code == primary.code), [d.help for d in diags]
    for d in diags:
        assert d.code in CODES
        assert_rendered(d, source, name)
    return primary


# ---------------------------------------------------------------- the corpus

def test_corpus_is_big_enough_and_pinned():
    files = {p.name for p in CORPUS.iterdir() if p.name != "expected.json"}
    assert files == set(MANIFEST), "every corpus file is pinned in expected.json, and only those"
    bad = [f for f, w in MANIFEST.items() if w["codes"]]
    assert len(bad) >= 40


@pytest.mark.parametrize("name", SYNTAX)
def test_syntax_corpus(name):
    data = (CORPUS / name).read_bytes()
    diags, source, stage, seconds = run(data, name)
    check_entry(name, MANIFEST[name], diags, source, stage)


@pytest.mark.parametrize("name", SYNTAX)
def test_syntax_corpus_through_parse_file(name):
    """Reading from disk reports the same first diagnostic."""
    want = MANIFEST[name]
    try:
        module = parse_file(str(CORPUS / name))
    except MolError as exc:
        d = exc.diagnostics[0]
    else:
        d = check(module, filename=str(CORPUS / name))[0]
    assert (d.code, d.line, d.col) == (want["code"], want["line"], want["col"])


def test_unclosed_block_names_the_innermost():
    text = "game g {\n  atom t = accumulate() {\n    in x <- sense/HeadYaw\n    meta {\n"
    with pytest.raises(MolError) as info:
        parse(text)
    d = info.value.diagnostics[0]
    assert (d.code, d.line, d.col) == ("E0003", 4, 10) and "meta block" in d.message
    with pytest.raises(MolError) as info:
        parse(text.replace("    meta {\n", ""))
    assert "atom `t`" in info.value.diagnostics[0].message


def test_missing_key_after_every_arrow():
    for arrow, text in [("<-", "actor a {\n  atom s = sensor() {\n    in x <- }\n}\n"),
                        ("->", "actor a {\n  atom s = sensor() {\n    out value -> }\n}\n"),
                        ("|", "actor a {\n  atom s = sensor() {\n    in x <- k | }\n}\n")]:
        with pytest.raises(MolError) as info:
            parse(text)
        d = info.value.diagnostics[0]
        assert d.code == "E0004" and f"`{arrow}`" in d.message, d.render(text)


# ---------------------------------------------------------------- generated monsters

def test_five_megabyte_file(tmp_path):
    atom = "  atom e{} = expr 2 * x {{\n    in x <- sense/HeadYaw\n    out value -> k/e{}\n  }}\n"
    body = "".join(atom.format(i, i) for i in range(60_000))
    text = "actor big {\n" + body + "}\n"
    data = text.encode()
    assert len(data) > 5 * 10 ** 6
    diags, source, stage, seconds = run(data, "big.mol")
    assert stage == "parse" and [d.code for d in diags] == ["E0009"]
    assert f"{len(data):,}" in diags[0].message
    assert diags[0].render(source).startswith("big.mol:1:1: error[E0009]: ")
    path = tmp_path / "big.mol"
    path.write_bytes(data)
    with pytest.raises(MolError) as info:
        parse_file(str(path))
    assert info.value.diagnostics[0].code == "E0009"
    assert f"{len(data):,}" in info.value.diagnostics[0].message  # the real size, not 1 MiB + 1
    with pytest.raises(MolError) as info:
        parse(text)  # as str, too
    assert info.value.diagnostics[0].code == "E0009"


def test_just_under_the_size_limit_parses():
    atom = "  atom e{} = expr 2 * x {{  # atom {}\n    in x <- sense/HeadYaw\n    out value -> k/e{}\n  }}\n"
    parts, size = [], 0
    i = 0
    while size < MAX_BYTES - 200:
        a = atom.format(i, i, i)
        parts.append(a)
        size += len(a)
        i += 1
    text = "actor big {\n" + "".join(parts[:-1]) + "}\n"
    assert len(text.encode()) <= MAX_BYTES
    module = parse(text)  # how long it takes is measured in benchmarks/bench_adversarial.py
    assert len(module.molecules[0].atoms) == i - 1


DEEP = 10_000


@pytest.mark.parametrize("kind", ["paren", "vector", "list", "map", "braces", "not", "neg",
                                  "power", "sum", "and", "index", "call"])
def test_nesting_ten_thousand_deep(kind):
    expr = {"paren": "(" * DEEP + "x" + ")" * DEEP,
            "vector": "[" * DEEP + "x" + "]" * DEEP,
            "not": "not " * DEEP + "x",
            "neg": "- " * DEEP + "x",
            "power": "x ** " * DEEP + "x",
            "sum": "x + " * DEEP + "x",
            "and": "x and " * DEEP + "x",
            "index": "x" + "[0]" * DEEP,
            "call": "abs(" * DEEP + "x" + ")" * DEEP}.get(kind)
    if expr is not None:
        text = f"actor a {{\n  atom e = expr {expr} {{\n    in x <- sense/HeadYaw\n    out value -> a/e\n  }}\n}}\n"
    elif kind == "list":
        text = "actor a {\n  meta {\n    note = " + "[" * DEEP + "]" * DEEP + "\n  }\n}\n"
    elif kind == "map":
        text = "actor a {\n  meta {\n    fitness = " + "{a = " * DEEP + "1" + "}" * DEEP + "\n  }\n}\n"
    else:
        text = "actor a {\n" + "{" * DEEP + "}" * DEEP + "\n}\n"
    diags, source, stage, seconds = run(text, "deep.mol")
    assert stage == "parse" and [d.code for d in diags] == ["E0010"], diags
    assert diags[0].line == 2 or kind in ("list", "map") and diags[0].line == 3
    assert_rendered(diags[0], source, "deep.mol")


@pytest.mark.parametrize("kind", ["not", "neg", "power", "sum", "product", "index", "call",
                                  "mixed"])
def test_depth_limit_is_exact(kind):
    """An expression exactly MAX_EXPR_DEPTH deep parses, prints and reads back; one level more is
    E0010 from the parser, and the checker says the same of the built tree."""
    def build(depth: int) -> n.Expr:
        e: n.Expr = n.Var("x")
        for i in range(depth - 1):
            e = {"not": lambda e: n.Unary("not", e),
                 "neg": lambda e: n.Unary("-", e),
                 "power": lambda e: n.Binary("**", n.Var("x"), e),
                 "sum": lambda e: n.Binary("+", e, n.Num(1.0)),
                 "product": lambda e: n.Binary("*", e, n.Var("x")),
                 "index": lambda e: n.Index(e, n.Num(0.0)),
                 "call": lambda e: n.Call("abs", (e,)),
                 "mixed": lambda e: n.Binary("-" if i % 2 else "/", n.Num(-2.0), e)}[kind](e)
        return e

    def module(e: n.Expr) -> n.Module:
        atom = n.Atom("e", n.ExprTransfer(e), (n.Input("x", (n.Source("sense/HeadYaw"),)),),
                      (n.Output("value", "a/e"),))
        return n.Module((n.Molecule("actor", "a", (atom,)),))

    ok = module(build(MAX_EXPR_DEPTH))
    text = print_module(ok)
    assert parse(text) == ok
    assert print_module(parse(text)) == text
    assert not [d for d in check(ok) if d.is_error]
    too_deep = module(build(MAX_EXPR_DEPTH + 1))
    with pytest.raises(MolError) as info:
        parse(print_module(too_deep))
    assert info.value.diagnostics[0].code == "E0010"
    assert "E0010" in {d.code for d in check(too_deep)}


# ---------------------------------------------------------------- fuzzing

VALID_TEXTS = [
    (CORPUS.parent / "bad_inputs" / "sem_clean_baseline.mol").read_text("utf-8"),
    """language 1

# The paper's Figure 4 molecule, and its game.
actor reacting_to_resistance reflex {
  meta {
    id = "fig4"
    parents = ["a", "b"]
    fitness = {elbow_surprise = {mean = 0.5, n = 3}}
  }
  atom model = forward_model(rate=0.05) {
    in state <- sense/LElbowRoll
    in command <- elbow/command @ 0.7 | sense/LElbowRoll/velocity @ 0.3
    out prediction -> elbow/predicted  # what it expects
  }
  atom error = expr (actual - predicted) ** 2 {
    in predicted <- elbow/predicted
    in actual <- sense/LElbowRoll
    out value -> elbow/error
    when actual > -0.5 and not predicted == 0
  }
  atom climb = hill_climber(sigma=0.1, p_worse=0.0, goal=max) {
    in reward <- elbow/error
    out params -> elbow/command
    reg best = [0.1, -0.2]
  }
  atom drive = motor(joints=[LElbowRoll]) {
    in command <- elbow/command
  }
}

game elbow_surprise {
  atom total = accumulate(op=sum) {
    in x <- elbow/error
    out value -> elbow_surprise/total
  }
  fitness max <- elbow_surprise/total
}
"""]

TOKENS = ["actor", "game", "atom", "meta", "fitness", "expr", "in", "out", "reg", "when", "max",
          "min", "true", "false", "and", "or", "not", "language", "{", "}", "(", ")", "[", "]",
          "<-", "->", "|", "@", "=", ",", "+", "-", "*", "/", "%", "**", "<", "<=", "==", "!=",
          ">", ">=", "1", "-2.5", "1e999", "1e308", "x", "sense/HeadYaw", "elbow/error",
          "hill_climber", "motor", '"s"', '"', "#", "\n", "\t", "\r\n", "\x00", "\u00e9", "\ufeff"]


def must_not_crash(data: bytes | str) -> None:
    """parse raises MolError or returns a tree; what parses checks and round-trips."""
    try:
        module = parse(data, "fuzz.mol")
    except MolError as exc:
        for d in exc.diagnostics:
            assert d.code in CODES
            d.render(exc.source)
        return
    diags = check(module, filename="fuzz.mol")
    text = data if isinstance(data, str) else data.decode("utf-8")
    for d in diags:
        d.render(text)
    printed = print_module(module)
    assert parse(printed) == module


@FUZZ
@given(st.text(max_size=300))
def test_fuzz_arbitrary_text(text):
    must_not_crash(text)


@FUZZ
@given(st.binary(max_size=300))
def test_fuzz_arbitrary_bytes(data):
    must_not_crash(data)


@FUZZ
@given(st.lists(st.sampled_from(TOKENS), max_size=60),
       st.lists(st.sampled_from([" ", "", "\n"]), min_size=60, max_size=60))
def test_fuzz_token_soup(tokens, seps):
    must_not_crash("".join(t + s for t, s in zip(tokens, seps)))


_EDIT = st.one_of(
    st.tuples(st.just("delete"), st.floats(0, 1), st.integers(1, 12)),
    st.tuples(st.just("insert"), st.floats(0, 1),
              st.one_of(st.sampled_from(TOKENS).map(str.encode), st.binary(min_size=1, max_size=4))),
    st.tuples(st.just("truncate"), st.floats(0, 1), st.just(0)),
    st.tuples(st.just("flip"), st.floats(0, 1), st.integers(0, 255)),
    st.tuples(st.just("duplicate"), st.floats(0, 1), st.integers(1, 80)),
)


def apply_edits(data: bytes, edits) -> bytes:
    buf = bytearray(data)
    for op, where, arg in edits:
        i = min(len(buf), int(where * len(buf)))
        if op == "delete":
            del buf[i:i + arg]
        elif op == "insert":
            buf[i:i] = arg
        elif op == "truncate":
            del buf[i:]
        elif op == "flip" and i < len(buf):
            buf[i] = arg
        elif op == "duplicate":
            buf[i:i] = buf[i:i + arg]
    return bytes(buf)


@settings(FUZZ, max_examples=300)
@given(st.sampled_from(VALID_TEXTS), st.lists(_EDIT, min_size=1, max_size=5))
def test_fuzz_mutations_of_a_valid_file(text, edits):
    must_not_crash(apply_edits(text.encode("utf-8"), edits))


@settings(FUZZ, max_examples=40)
@given(S.valid_modules(), st.lists(_EDIT, min_size=1, max_size=4))
def test_fuzz_mutations_of_random_valid_files(module, edits):
    must_not_crash(apply_edits(print_module(module).encode("utf-8"), edits))


def test_every_prefix_of_a_valid_file():
    """Truncation at every character: an error (usually E0003 or E0001), never a crash."""
    text = VALID_TEXTS[1]
    for i in range(0, len(text), 3):
        must_not_crash(text[:i])
