"""What the tests of evolution runs compare: a run's store as text and its dumps as bytes, and
`molc evolve` invoked in-process."""
from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner, Result

from molc.cli import cli
from molc.evolve.store import RunStore, dump_for_identity


def identity(directory: Path) -> str:
    """The run store of ``directory`` as text (two runs are the same run when these are equal)."""
    with RunStore.open(directory, readonly=True) as store:
        return dump_for_identity(store)


def dumps(directory: Path) -> dict[str, bytes]:
    """Every .mol dump under ``directory`` by its relative path."""
    return {str(p.relative_to(directory)): p.read_bytes()
            for p in sorted(directory.rglob("*.mol"))}


def evolve(*args: str) -> Result:
    """`molc evolve ARGS` in this process."""
    return CliRunner().invoke(cli, ["evolve", *args], catch_exceptions=False)
