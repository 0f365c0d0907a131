"""A third-party distribution adds an atom type through the ``molc.atoms`` entry-point group.

The session fixture pip-installs ``tests/plugin_pkg`` (a copy, so no build files land in the
repository) into the running interpreter's environment, offline (``--no-index``; the package
builds with its own standard-library PEP 517 backend), and uninstalls it afterwards.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from molc.stdlib_atoms import standard_registry
from molc.stdlib_atoms.registry import AtomRegistry, AtomRegistryError

def test_standard_registry_loads_the_installed_plugin(installed_plugin: str) -> None:
    registry = standard_registry()
    assert "clipped_gain" in registry
    cls = registry["clipped_gain"]
    a = cls(cls.with_defaults({}), np.random.default_rng(0))
    assert a.step({"x": 0.3}, 0.0) == {"value": pytest.approx(0.6)}
    assert a.step({"x": 5.0}, 0.0) == {"value": 1.0}
    b = cls(cls.with_defaults({}), np.random.default_rng(1))  # the contract's state, for free
    b.set_state(a.get_state())
    assert b.step({"x": 0.2}, 0.0) == a.step({"x": 0.2}, 0.0) and b.learned_registers() == {}
    # without plug-ins, or in another registry, the type is absent: no global state
    assert "clipped_gain" not in standard_registry(plugins=False)
    assert "hill_climber" in registry and len(registry) == len(standard_registry(False)) + 1


def test_plugin_is_visible_to_a_fresh_interpreter(installed_plugin: str) -> None:
    code = ("from molc.stdlib_atoms import standard_registry; "
            "print('clipped_gain' in standard_registry())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


def test_a_plugin_that_fails_to_load_is_an_error_not_dropped(monkeypatch) -> None:
    from importlib import metadata

    class Broken:
        name, value = "broken", "no_such_module_xyz:Atom"

        def load(self):
            raise ImportError("No module named 'no_such_module_xyz'")

    monkeypatch.setattr(metadata, "entry_points", lambda group: [Broken()])
    with pytest.raises(AtomRegistryError, match="broken"):
        AtomRegistry().load_entry_points()


def test_a_mol_file_uses_the_plugin_type(installed_plugin: str, tmp_path: Path) -> None:
    """The checker, the CLI and the interpreter all see the plug-in's type."""
    from click.testing import CliRunner

    from molc.api import check_source
    from molc.cli import cli
    from molc.interpreter.bodies import get_body_spec
    arm = get_body_spec("arm")
    source = ("language 1\n\nactor gain_elbow {\n"
              "  atom g = clipped_gain(gain=3.0, limit=0.5) {\n"
              "    in x <- sense/Elbow\n    out value -> arm/target\n  }\n"
              "  atom drive = motor(joints=[Elbow]) {\n    in command <- arm/target\n  }\n}\n")
    diags, _ = check_source(source, "plugin.mol", body=arm)
    assert [d.code for d in diags] == ["W0206"], [d.render(source) for d in diags]  # no game
    f = tmp_path / "plugin.mol"
    f.write_text(source)
    runner = CliRunner()
    assert runner.invoke(cli, ["check", "--body", "arm", str(f)]).exit_code == 0
    result = runner.invoke(cli, ["run", str(f), "--body", "arm", "--seconds", "0.5", "--json"])
    assert result.exit_code == 0, result.output
    # without the plug-in the same file is an unknown atom type
    diags, _ = check_source(source, "plugin.mol", registry=standard_registry(plugins=False),
                            body=arm)
    assert [d.code for d in diags if d.is_error] == ["E0101"]
