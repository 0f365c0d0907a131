"""``molc atoms``: the atom catalogue, as text or JSON."""
from __future__ import annotations

from typing import Any, Sequence

import click

from molc.cli.common import _registry, _shape
from molc.jsonout import dumps


@click.command()
@click.argument("names", nargs=-1)
@click.option("--json", "as_json", is_flag=True, help="Machine-readable catalogue.")
def atoms(names: Sequence[str], as_json: bool) -> None:
    """The atom catalogue: every type, its parameters, inputs, outputs and documentation."""
    registry = _registry()
    types = list(registry)
    if names:
        unknown = [x for x in names if x not in registry]
        if unknown:
            hints = {x: _suggest_type(registry, x) for x in unknown}
            raise click.UsageError("unknown atom type(s): " + ", ".join(
                f"{x}" + (f" (did you mean {hints[x][0]}?)" if hints[x] else "") for x in unknown))
        types = [registry[x] for x in names]
    if as_json:
        click.echo(dumps([_atom_json(t) for t in types], indent=2))
        return
    for t in types:
        click.echo(_atom_text(t))


def _suggest_type(registry, name: str) -> list[str]:
    """Atom types ``name`` may mean: those it begins or is part of (``hill`` ->
    ``hill_climber``), then the close spellings (``hill_climbr``)."""
    low = name.lower()
    part = [t for t in registry.names() if t.startswith(low)] + \
        [t for t in registry.names() if low in t and not t.startswith(low)]
    return list(dict.fromkeys(part + registry.suggest(name)))[:3] if len(low) >= 2 else \
        registry.suggest(name)


def _port(p) -> dict[str, Any]:
    return {"name": p.name, "shape": None if p.shape is None else list(p.shape),
            "optional": p.optional, "doc": p.doc}


def _atom_json(t) -> dict[str, Any]:
    def default(v):
        return None if v.__class__.__name__ == "_Required" else (list(v) if isinstance(v, tuple) else v)
    return {
        "name": t.name, "summary": t.summary, "doc": _plain(t.documentation()),
        "across_trials": dict(zip(("keeps", "afresh"), _across_trials(t))),
        "roles": sorted(t.roles), "ends_trial": t.ends_trial, "variadic_inputs": t.variadic_inputs,
        "params": [{"name": p.name, "kind": p.kind.value, "default": default(p.default),
                    "required": p.required, "low": p.low, "high": p.high,
                    "choices": list(p.choices), "doc": p.doc} for p in t.params],
        "inputs": [_port(p) for p in t.inputs], "outputs": [_port(p) for p in t.outputs],
        "registers": [{"name": r.name, "kind": r.kind.value, "doc": r.doc} for r in t.registers],
        "module": t.__module__,
    }


def _atom_text(t) -> str:
    lines = [click.style(t.name, bold=True) + f"  ({', '.join(sorted(t.roles))})"
             + ("  [ends the trial]" if t.ends_trial else "")]
    if t.summary:
        lines.append(f"  {t.summary}")
    for p in t.params:
        lines.append(f"  param  {p.name}: {p.describe()}" + (f"  {p.doc}" if p.doc else ""))
    for p in t.inputs:
        lines.append(f"  in     {p.name}: {_shape(p.shape)}" + (" (optional)" if p.optional else "")
                     + (f"  {p.doc}" if p.doc else ""))
    if t.variadic_inputs:
        lines.append("  in     ...: any further named inputs")
    for p in t.outputs:
        lines.append(f"  out    {p.name}: {_shape(p.shape)}" + (" (optional)" if p.optional else "")
                     + (f"  {p.doc}" if p.doc else ""))
    for r in t.registers:
        lines.append(f"  reg    {r.name}: {r.kind.value}" + (f"  {r.doc}" if r.doc else ""))
    keeps, afresh = _across_trials(t)
    lines.append(f"  across trials: keeps {keeps}; starts afresh: {afresh}"
                 + (" (in a game molecule, everything starts afresh)"
                    if {"actor", "game"} <= set(t.roles) else ""))
    doc = _plain(t.documentation())
    if doc:
        lines.extend("  | " + line for line in doc.splitlines())
    return "\n".join(lines) + "\n"


def _across_trials(t) -> tuple[str, str]:
    """What an atom of type ``t`` keeps from one trial to the next and what starts afresh (a
    plug-in that does not say: what the contract's defaults say)."""
    if "actor" not in t.roles:  # a game atom is reset at every trial
        return "nothing (a game atom is reset at every trial)", "everything"
    return _plain(t.keeps), _plain(t.afresh)


def _plain(text: str) -> str:
    """Documentation as a user reads it: reST markup (````x````, ``:meth:`x```) as `x`."""
    import re
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"`\1`", text)
    return text.replace("``", "`")
