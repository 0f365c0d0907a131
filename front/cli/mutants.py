"""``molc mutants``: one-step mutants of a molecule file (the adjacent possible)."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import click

from molc.cli.common import EXIT_PROBLEMS, FileUsageError, _body_spec, _echo_err, _os_reason, \
    _problems, _read, _registry, _writable_dir


@click.command()
@click.argument("file", required=False, type=click.Path(dir_okay=False))
@click.option("-n", "count", type=click.IntRange(1, 100000), default=10, show_default=True,
              help="How many one-step mutants.")
@click.option("--seed", type=click.IntRange(0, None), default=0, show_default=True,
              help="Same seed, same mutants, byte for byte (a whole number >= 0).")
@click.option("--op", "op", default=None,
              help="Use only this operator (see --list-ops); default: any that applies.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Write mutant-001.mol ... into this directory instead of stdout.")
@click.option("--body", default="nao", show_default=True, help="Body of the molecules.")
@click.option("--list-ops", is_flag=True, help="List the variation operators and exit.")
def mutants(file: str | None, count: int, seed: int, op: str | None, out_dir: str | None, body: str,
            list_ops: bool) -> None:
    """Write N one-step mutants of FILE: the adjacent possible, as complete .mol files.

    Each mutant is headed by comments naming the operator and what it changed, like the paper's
    lists of one-step mutants (Fig. 4). Operators: A-type atom copy with generic mutation,
    specific mutation, GP point/subtree/constant, crossover; M-type duplication; deletion.
    """
    from molc.api import load_module
    from molc.dsl.diagnostics import MolError
    from molc.dsl.mutate import OPERATORS, Env, NotApplicable, mutate
    from molc.dsl.printer import print_module
    import numpy as np
    if list_ops:
        for o in OPERATORS.values():
            first = " ".join(o.doc.split())
            click.echo(f"{o.name:14} {o.family:9} {first}")
        return
    if file is None:
        raise click.UsageError("missing argument FILE (the molecules to mutate); "
                               "`molc mutants --list-ops` needs none")
    if op is not None and op not in OPERATORS:
        raise click.BadParameter(f"unknown operator {op!r}; choose from "
                                 + ", ".join(OPERATORS), param_hint="--op")
    env = Env(_registry(), _body_spec(body))
    try:
        module, text = load_module(_read(file), file, registry=env.registry, body=env.body,
                                   strict=True)
    except MolError as exc:
        _problems(exc)
    children = np.random.SeedSequence(seed).spawn(count)
    if out_dir:
        _writable_dir(out_dir, "--out")
    width = max(3, len(str(count)))
    for i, child in enumerate(children, start=1):
        rng = np.random.Generator(np.random.PCG64(child))
        try:
            m = mutate(module, rng, op, env)
        except NotApplicable as exc:
            _echo_err(f"molc: {exc}")
            sys.exit(EXIT_PROBLEMS)
        head = (f"# mutant {i} of {count}: {os.path.basename(file)}, seed {seed}\n"
                f"# operator: {m.op} ({OPERATORS[m.op].family})\n"
                f"# change: {m.description}\n")
        body_text = head + print_module(m.module)
        name = f"mutant-{i:0{width}d}.mol"
        if out_dir:
            try:
                Path(out_dir, name).write_text(body_text, encoding="utf-8")
            except OSError as exc:
                raise FileUsageError(f"cannot write {Path(out_dir, name)}: "
                                     f"{_os_reason(exc)}") from None
        else:
            click.echo(f"# ===== {name} =====")
            click.echo(body_text)
    if out_dir:
        _echo_err(f"wrote {count} mutant(s) to {out_dir}")
