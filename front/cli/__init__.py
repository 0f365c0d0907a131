"""The ``molc`` command line: the click group of every command, and the console entry.

Each command (or family of close ones) is a module of this package: check, fmt, mutants,
atoms, body, run, evolve, sweep, draw (plot, graph, video), report (report, lineage); what
they share is :mod:`molc.cli.common`.

Exit codes mean the same in every command: 0 success, 1 problems in the user's molecules (or
``fmt --check`` found files to reformat), 2 a usage error (bad option, missing file, broken
plug-in), 3 an internal error of molc itself (a bug: please report it).
"""
from __future__ import annotations

import sys
import traceback
from typing import Sequence

import click

from molc.cli import atoms, body, check, draw, evolve, fmt, mutants, report, run, sweep
from molc.cli.common import EXIT_INTERNAL, EXIT_PROBLEMS, _echo_err, _problems


@click.group(commands=[check.check, fmt.fmt, mutants.mutants, atoms.atoms, body.body, run.run,
                       evolve.evolve, sweep.sweep_command, draw.plot, draw.graph, draw.video,
                       report.report, report.lineage],
             context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(package_name="molc", prog_name="molc")
def cli() -> None:
    """molc: actor and game molecules of the Darwinian cognitive architecture (Fernando & Vasas
    2013), checked, formatted, mutated and run on a simulated NAO.

    \b
    Typical session:
      molc check molecules/*.mol           static check: syntax, atom types, params, keys, body
      molc fmt -w my.mol                   rewrite a file in the canonical layout
      molc mutants my.mol -n 10 --seed 1   the adjacent possible: ten one-step mutants
      molc run molecules/reacting_to_resistance.mol   run on the NAO, fitness per game
      molc atoms                           the atom catalogue

    Exit codes: 0 ok, 1 problems in the molecules, 2 usage error, 3 internal error.
    """


def main(argv: Sequence[str] | None = None) -> None:
    """Console entry: run the CLI; turn an internal bug into exit 3 with a report."""
    from molc.dsl.diagnostics import MolError
    try:
        cli.main(args=list(argv) if argv is not None else None, prog_name="molc",
                 standalone_mode=True)
    except SystemExit:
        raise
    except KeyboardInterrupt:
        _echo_err("molc: interrupted")
        sys.exit(130)
    except MolError as exc:  # a problem in the user's text that a command did not catch
        _problems(exc)
    except MemoryError:  # outside any atom (those are faulted): the molecules' demand, not a bug
        _echo_err("molc: out of memory: the molecules need more than this machine gives "
                  "(`molc check` estimates their cost; use smaller windows or fewer atoms)")
        sys.exit(EXIT_PROBLEMS)
    except Exception:  # a bug in molc, not in the user's input
        _echo_err("molc: internal error (this is a bug in molc; please report it with the "
                  "command and input)\n" + traceback.format_exc())
        sys.exit(EXIT_INTERNAL)
