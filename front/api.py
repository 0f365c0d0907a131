"""The Python API: what the CLI does, as functions.

>>> from molc.api import parse, check, format_source
"""
from __future__ import annotations

from typing import Sequence

from molc.dsl import nodes
from molc.dsl import checker as _checker
from molc.dsl.budget import Budget
from molc.dsl.diagnostics import Diagnostic, MolError
from molc.dsl.parser import decode, parse
from molc.dsl.printer import print_module

__all__ = ["parse", "check", "check_source", "format_source", "load_module", "print_module",
           "Budget", "Diagnostic", "MolError", "nodes"]


def _defaults(registry, body):
    """The API's defaults (the language layer has none): the standard registry, the NAO."""
    if registry is None:
        from molc.stdlib_atoms import standard_registry
        registry = standard_registry()
    if body is None:
        from molc.interpreter.bodies.nao_spec import nao_body_spec
        body = nao_body_spec()
    return registry, body


def check(module: nodes.Module, registry=None, body=None, filename: str = "<string>",
          budget: Budget | None = None) -> list[Diagnostic]:
    """Every problem in ``module``, sorted by position (standard registry, the NAO and the
    default :class:`Budget` unless given)."""
    registry, body = _defaults(registry, body)
    return _checker.check(module, registry, body, filename, budget)


def check_source(source: str | bytes, filename: str = "<string>", registry=None,
                 body=None, budget: Budget | None = None) -> tuple[list[Diagnostic], str | None]:
    """Parse and check; returns every diagnostic (syntax errors included) and the decoded text
    (None when the bytes were not text), never raising for a problem in the input."""
    try:
        text = decode(source, filename)
        module = parse(text, filename)
    except MolError as exc:
        return list(exc.diagnostics), exc.source
    return check(module, registry, body, filename, budget), text


def format_source(source: str | bytes, filename: str = "<string>") -> str:
    """The canonical text of a file (raises :class:`MolError` on a syntax error)."""
    return print_module(parse(source, filename))


def load_module(source: str | bytes, filename: str = "<string>", registry=None, body=None,
                strict: bool = True, budget: Budget | None = None) -> tuple[nodes.Module, str]:
    """Parse and check; with ``strict``, raise :class:`MolError` if there is any error."""
    text = decode(source, filename)
    module = parse(text, filename)
    if strict:
        diags: Sequence[Diagnostic] = [d for d in check(module, registry, body, filename,
                                                         budget) if d.is_error]
        if diags:
            raise MolError(diags, text)
    return module, text
