"""Issue 14's acceptance property, in the spirit of its audit: generated programs from the
grammar and byte mutants of the packaged molecules go through parse, check, fmt twice and a
re-parse. No exception but :class:`MolError` escapes; fmt is a fixed point; the canonical text
parses to an equal tree, signed zeros included (``0.0 == -0.0`` in Python, so the numbers are
compared by ``repr`` as well). Seeded, with bounded example counts."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from molc.api import check, check_source, format_source
from molc.dsl import nodes as n
from molc.dsl.diagnostics import MolError
from molc.dsl.parser import MAX_BYTES, parse
from molc.dsl.printer import print_module

sys.path.insert(0, str(Path(__file__).resolve().parent))
import strategies as S  # noqa: E402

ROOT = Path(__file__).parent.parent
MOLECULES = sorted((ROOT / "molecules").glob("*.mol"))
PROPERTY = settings(derandomize=True, deadline=None, database=None, max_examples=60,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

#: fragments a mutant splices in: the tokens that broke the front end before, and bytes that
#: are not text
FRAGMENTS = [b"-", b"-0", b"- -", b"0", b"-0.0", b"1e308", b"(", b")", b"[", b"]", b"{", b"}",
             b",", b"#", b'"', b"\n", b"\t", b"\r", b" atom ", b"expr ", b" in x <- a/b ",
             b" out v -> a/b ", b"@ 0.5 |", b"not ", b"**", b"atan2(0, -0)", b"\xff", b"\x00",
             b"\xe2\x80\xa8", b"language 2\n", b"meta { id = 1 }", b"-" * 150]


def numbers(node: n.Node) -> list[str]:
    """Every number of a tree, as repr (so -0.0 and 0.0 differ, and 1 and 1.0)."""
    return [repr(x.value) for x in node.walk() if isinstance(x, (n.Num, n.Number))]


def mutate_bytes(data: bytes, rng: np.random.Generator) -> bytes:
    """One to four random edits: delete, duplicate or move a span, splice in a fragment, or
    overwrite a byte."""
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 5))):
        size = len(b)
        i = int(rng.integers(0, size + 1))
        span = int(rng.integers(1, 40))
        op = int(rng.integers(0, 5))
        if op == 0:
            del b[i:i + span]
        elif op == 1:
            b[i:i] = b[i:i + span]
        elif op == 2:
            j = int(rng.integers(0, size + 1))
            piece = bytes(b[i:i + span])
            del b[i:i + span]
            b[j:j] = piece
        elif op == 3:
            b[i:i] = FRAGMENTS[int(rng.integers(len(FRAGMENTS)))]
        elif size:
            b[min(i, size - 1)] = int(rng.integers(0, 256))
    return bytes(b)


def through_the_front_end(data: bytes) -> str:
    """parse, check, fmt twice and re-parse; returns what happened (for the counts)."""
    diags, _ = check_source(data)  # never raises for a problem in the input
    assert all(d.code for d in diags)
    try:
        module = parse(data)
    except MolError:
        return "refused"
    check(module)
    text = print_module(module)
    if len(text.encode()) > MAX_BYTES:  # fmt refuses it (E0009); cannot happen this small
        return "too large"
    again = parse(text)  # the canonical text of a tree molc read is always readable
    assert again == module, text
    assert numbers(again) == numbers(module), text
    assert print_module(again) == text
    assert format_source(text) == text
    return "read"


@pytest.mark.parametrize("path", MOLECULES, ids=lambda p: p.stem)
def test_byte_mutants_of_the_packaged_molecules(path: Path) -> None:
    data = path.read_bytes()
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([14, len(data)])))
    seen = {"read": 0, "refused": 0, "too large": 0}
    for _ in range(40):
        seen[through_the_front_end(mutate_bytes(data, rng))] += 1
    assert seen["read"] > 0 and seen["refused"] > 0  # both paths were exercised


@PROPERTY
@given(S.modules(), st.integers(0, 2 ** 32 - 1))
def test_generated_programs_and_their_byte_mutants(module, seed) -> None:
    text = print_module(module).encode()
    assert through_the_front_end(text) == "read"
    rng = np.random.Generator(np.random.PCG64(seed))
    through_the_front_end(mutate_bytes(text, rng))


@settings(PROPERTY, max_examples=30)
@given(S.valid_modules(), st.integers(0, 2 ** 32 - 1))
def test_valid_programs_and_their_byte_mutants(module, seed) -> None:
    text = print_module(module).encode()
    assert through_the_front_end(text) == "read"
    rng = np.random.Generator(np.random.PCG64(seed))
    through_the_front_end(mutate_bytes(text, rng))


@settings(PROPERTY, max_examples=200)
@given(S.exprs(numbers=st.sampled_from([0.0, -0.0, 1.0, -1.0, 2.5, -1e300])))
def test_signed_zeros_in_expressions_survive_fmt(e) -> None:
    module = parse("actor m { atom e = expr 0 { out v -> m/e } }")
    atom = module.molecules[0].atoms[0]
    import dataclasses
    tree = dataclasses.replace(module, molecules=(dataclasses.replace(
        module.molecules[0], atoms=(dataclasses.replace(
            atom, transfer=n.ExprTransfer(e)),)),))
    text = print_module(tree)
    again = parse(text)
    assert again == tree and numbers(again) == numbers(tree), text
