"""The language reads one way: ``dsl/`` imports the atom contract and its own modules, never the
interpreter (issue 8, point 10), and it has no default body or registry."""
from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

from molc.dsl import checker, mutate

DSL = Path(checker.__file__).parent


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            out.append("." * node.level + (node.module or ""))
        elif isinstance(node, ast.Import):
            out.extend(a.name for a in node.names)
    return out


@pytest.mark.parametrize("path", sorted(DSL.rglob("*.py")), ids=lambda p: str(p.relative_to(DSL)))
def test_language_never_imports_the_interpreter(path):
    bad = [m for m in _imports(path) if "interpreter" in m or m.lstrip(".").startswith("front")
           or m.startswith("molc.front")]
    assert bad == []


def test_compiler_and_mutator_do_not_import_the_checker():
    root = DSL.parent
    for path in (root / "interpreter" / "compiler.py", *sorted((DSL / "mutate").glob("*.py"))):
        assert not [m for m in _imports(path) if m.endswith("checker")], path


def test_check_and_mutate_need_a_body_and_a_registry():
    for fn, names in ((checker.check, ("registry", "body")), (mutate.mutate, ("env",))):
        params = inspect.signature(fn).parameters
        for name in names:
            assert params[name].default is inspect.Parameter.empty, (fn.__name__, name)
