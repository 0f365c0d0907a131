"""A third-party distribution adds an atom type through the ``molc.atoms`` entry-point group.

The session fixture pip-installs ``tests/plugin_pkg`` (a copy, so no build files land in the
repository) into the running interpreter's environment, offline (``--no-index``; the package
builds with its own standard-library PEP 517 backend), and uninstalls it afterwards.
"""
from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from molc.stdlib_atoms import standard_registry
from molc.stdlib_atoms.registry import AtomRegistry, AtomRegistryError

PLUGIN = Path(__file__).parent / "plugin_pkg"
DIST = "molc-example-plugin"


def _pip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pip", *args], capture_output=True, text=True)


@pytest.fixture(scope="session")
def installed_plugin(tmp_path_factory: pytest.TempPathFactory):
    src = tmp_path_factory.mktemp("plugin") / "plugin_pkg"
    shutil.copytree(PLUGIN, src)
    done = _pip("install", "--no-deps", "--no-build-isolation", "--no-index", "--quiet", str(src))
    if done.returncode != 0:
        pytest.fail(f"installing the example plug-in failed:\n{done.stdout}\n{done.stderr}")
    importlib.invalidate_caches()
    yield DIST
    _pip("uninstall", "--yes", "--quiet", DIST)
    importlib.invalidate_caches()
    sys.modules.pop("molc_example_plugin", None)


def test_standard_registry_loads_the_installed_plugin(installed_plugin: str) -> None:
    registry = standard_registry()
    assert "clipped_gain" in registry
    cls = registry["clipped_gain"]
    a = cls(cls.with_defaults({}), np.random.default_rng(0))
    assert a.step({"x": 0.3}, 0.0) == {"value": pytest.approx(0.6)}
    assert a.step({"x": 5.0}, 0.0) == {"value": 1.0}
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
