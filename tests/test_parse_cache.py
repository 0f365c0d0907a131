"""``ParseCache`` (the loop's parse of a population, molecule by molecule) gives exactly the
tree :func:`parse` gives: every field compared, spans, comments and footers included (which
``==`` ignores), whatever the layout of the text, and the same errors."""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from molc.dsl import nodes as n
from molc.dsl.diagnostics import MolError
from molc.dsl.parser import ParseCache, parse
from molc.dsl.printer import print_module

sys.path.insert(0, str(Path(__file__).resolve().parent))
import strategies as S  # noqa: E402

MOLECULES = sorted((Path(__file__).resolve().parent.parent / "molecules").rglob("*.mol"))


def same(a, b, path: str = "module") -> None:
    """``a`` and ``b`` are the same tree field by field, the fields ``==`` skips included."""
    assert type(a) is type(b), path
    if isinstance(a, n.Node):
        for f in dataclasses.fields(a):
            same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{path}[{i}]")
    else:
        assert a == b, (path, a, b)


def chunks(text: str) -> list[str]:
    return text.split("\n\n")


@pytest.mark.parametrize("path", MOLECULES, ids=lambda p: p.name)
def test_packaged_files_as_written_and_canonical(path: Path) -> None:
    raw = path.read_text(encoding="utf-8")
    canonical = print_module(parse(raw))
    cache = ParseCache()
    for text in (raw, canonical, canonical):
        same(parse(text, "f.mol"), cache.parse(text, "f.mol"))
    assert cache.found > 0  # the canonical text's molecules were parsed once


def test_a_population_over_generations_reuses_its_molecules() -> None:
    """Molecules dropped, moved and added between texts, as generations do: each text's tree is
    parse's, and only molecules not seen in the text before are parsed."""
    text = print_module(n.Module(tuple(m for p in MOLECULES[:3]
                                       for m in parse(p.read_text()).molecules)))
    head, *mols = chunks(text)
    core, tail = mols[:-3], mols[-3:]
    cache = ParseCache()
    for step in range(6):
        order = core[step % 2:] + core[:step % 2]  # every molecule moves down or up
        order += tail[:3 - max(0, step - 2)]       # and from step 3 on, one more goes
        t = "\n\n".join([head, *order])
        parsed_before = cache.parsed
        same(parse(t, "<population>"), cache.parse(t, "<population>"))
        if step:
            assert cache.parsed == parsed_before  # none new: every molecule found
        for chunk, mol in cache.molecules().items():  # what the dumps' cache is given
            same(parse(chunk).molecules[0], mol)
    assert cache.found >= 5 * len(core)


LAYOUTS = {
    "comments before the header": "# a file\nlanguage 1\n\nactor a {\n  atom x = expr 1 {\n"
                                  "    out value -> k/x\n  }\n}\n",
    "a footer": "language 1\n\nactor a {\n  atom x = expr 1 { out value -> k/x }\n}\n\n# end\n",
    "a comment after a molecule's brace": "language 1\n\nactor a {\n  atom x = expr 1 {\n"
                                          "    out value -> k/x\n  }\n} # after\n\ngame g {\n"
                                          "  atom y = expr 2 { in v <- k/x  out value -> k/y }\n"
                                          "  fitness max <- k/y\n}\n",
    "comment lines after a molecule": "language 1\n\nactor a {\n  atom x = expr 1 { out value"
                                      " -> k/x }\n}\n# of the game\n\ngame g {\n  atom y = "
                                      "expr 2 { in v <- k/x  out value -> k/y }\n  fitness max"
                                      " <- k/y\n}\n",
    "comments before a molecule": "language 1\n\n# the actor\nactor a {\n  # its atom\n  atom x"
                                  " = expr 1 { out value -> k/x }  # trailing\n}\n\n# the game\n"
                                  "game g {\n  atom y = expr 2 { in v <- k/x  out value -> k/y }"
                                  "\n  fitness max <- k/y\n}\n",
    "two molecules in a chunk": "language 1\n\nactor a {\n  atom x = expr 1 { out value -> k/x"
                                " }\n}\nactor b {\n  atom x = expr 1 { out value -> k/z }\n}\n",
    "blank lines": "language 1\n\n\n\nactor a {\n  atom x = expr 1 { out value -> k/x }\n}\n\n"
                   "\nactor b {\n\n  atom x = expr 1 { out value -> k/z }\n}\n",
    "no header": "actor a {\n  atom x = expr 1 { out value -> k/x }\n}\n\nactor b {\n  atom x ="
                 " expr 1 { out value -> k/z }\n}\n",
    "language as a meta key": "language 1\n\nactor a {\n  # c\n  meta {\n    language = 1\n  }\n"
                              "  atom x = expr 1 { out value -> k/x }\n}\n",
    "a version of its own": "language 7\n\nactor a {\n  atom x = expr 1 { out value -> k/x }\n}\n",
    "a header only": "language 1\n",
    "CRLF": "language 1\r\n\r\nactor a {\r\n  atom x = expr 1 { out value -> k/x }\r\n}\r\n",
    "a byte order mark": "\ufefflanguage 1\n\nactor a {\n  atom x = expr 1 { out value -> k/x }"
                         "\n}\n",
}


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_layouts(name: str) -> None:
    text = LAYOUTS[name]
    cache = ParseCache()
    for _ in range(2):
        same(parse(text, "f.mol"), cache.parse(text, "f.mol"))


ERRORS = {
    "a syntax error in a later molecule": "language 1\n\nactor a {\n  atom x = expr 1 { out "
                                          "value -> k/x }\n}\n\nactor b {\n  atom x = = 1\n}\n",
    "a second header": "language 1\n\nlanguage 1\n\nactor a {\n  atom x = expr 1 { out value "
                       "-> k/x }\n}\n",
    "a number out of range": "language 99999999999999999\n\nactor a {\n  atom x = expr 1 {\n"
                             "    out value -> k/x\n  }\n}\n",
    "an unclosed molecule": "language 1\n\nactor a {\n  atom x = expr 1 { out value -> k/x }"
                            "\n\nactor b {\n  atom x = expr 1 { out value -> k/z }\n}\n",
}


@pytest.mark.parametrize("name", sorted(ERRORS))
def test_errors_are_parses(name: str) -> None:
    text = ERRORS[name]
    with pytest.raises(MolError) as whole:
        parse(text, "f.mol")
    with pytest.raises(MolError) as cached:
        ParseCache().parse(text, "f.mol")
    assert [str(d) for d in cached.value.diagnostics] == \
        [str(d) for d in whole.value.diagnostics]


@settings(derandomize=True, deadline=None, database=None, max_examples=60,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(S.modules())
def test_random_modules(module: n.Module) -> None:
    text = print_module(module)
    cache = ParseCache()
    same(parse(text), cache.parse(text))
    head, *rest = chunks(text)
    shuffled = "\n\n".join([head, *reversed(rest)])  # the same molecules, moved
    same(parse(shuffled), cache.parse(shuffled))


@pytest.mark.parametrize("path", MOLECULES, ids=lambda p: p.name)
def test_transforms_copy_nodes_as_dataclasses_replace_does(path: Path) -> None:
    """Transforms (and ``nodes.replace``) copy a node's fields instead of calling the frozen
    ``__init__``: the same node as ``dataclasses.replace`` gives, for every node class."""
    module = parse(path.read_text())
    for x in module.walk():
        for changes in ({"span": None}, {"comments": ("# c",)}):
            want, got = dataclasses.replace(x, **changes), n._replaced(x, dict(changes))
            assert type(got) is type(want) and got.__dict__ == want.__dict__
            assert list(got.__dict__) == list(want.__dict__)
        with pytest.raises(TypeError):
            n._replaced(x, {"no_such_field": 1})
    same(n.strip_spans(module), n.transform(module, lambda x: dataclasses.replace(x, span=None)))
