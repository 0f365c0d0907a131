"""The per-batch memo variation checks its offspring with (``molc.dsl.memo``): it never changes
a result. Along chains of random mutants sharing one memo (as a generation's offspring do),
``check``, ``shape_errors`` and the printed size are those computed without it."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from molc.dsl import nodes as n
from molc.dsl.checker import check
from molc.dsl.memo import Memo
from molc.dsl.mutate import Env, NotApplicable, mutate
from molc.dsl.parser import parse
from molc.dsl.printer import print_module, printed_size
from molc.dsl.shapes import shape_errors
from molc.interpreter.bodies.nao_spec import nao_body_spec
from molc.stdlib_atoms import standard_registry

MOLECULES = sorted((Path(__file__).parent.parent / "molecules").glob("*.mol"))


@pytest.fixture(scope="module")
def env() -> Env:
    return Env(standard_registry(plugins=False), nao_body_spec())


@pytest.mark.parametrize("path", MOLECULES, ids=lambda p: p.stem)
def test_a_memo_changes_no_result_along_a_chain_of_mutants(path: Path, env: Env) -> None:
    module = parse(path.read_text())           # with spans, as a parsed population is
    memo = Memo(env.registry, env.body)
    kept = Env(env.registry, env.body, memo)
    rng, plain_rng = np.random.default_rng(5), np.random.default_rng(5)
    plain = module
    for _ in range(12):
        for m in (module, parse(print_module(module))):   # shared nodes, and fresh ones
            assert check(m, env.registry, env.body, memo=memo) == check(m, env.registry, env.body)
            assert shape_errors(m, env.registry, env.body, memo) == \
                shape_errors(m, env.registry, env.body)
            assert printed_size(m) == len(print_module(m).encode("utf-8"))
        try:
            module = mutate(module, rng, None, kept).module
            plain = mutate(plain, plain_rng, None, env).module
        except NotApplicable:
            break
        assert print_module(module) == print_module(plain)   # the same mutants


def test_a_memo_serves_only_its_registry_and_body(env: Env) -> None:
    from molc.interpreter.bodies import get_body_spec
    memo = Memo(env.registry, env.body)
    assert memo.serves(env.registry, env.body)
    assert not memo.serves(env.registry, get_body_spec("arm"))
    atom = n.Atom("a", n.ExprTransfer(n.Num(1.0)))
    memo.put("t", atom, 3, key="k")
    assert memo.get("t", atom, "k") == 3 and memo.get("t", atom) is None
    twin = n.Atom("a", n.ExprTransfer(n.Num(1.0)))
    assert twin == atom and memo.get("t", twin, "k") is None   # by identity, not by value


def test_printed_size_of_edge_modules() -> None:
    for text in ("", "# only a comment\n", "language 1\n"):
        module = parse(text) if text else n.Module(molecules=())
        assert printed_size(module) == len(print_module(module).encode("utf-8"))
