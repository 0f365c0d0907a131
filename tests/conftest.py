"""Shared fixtures: the example third-party atom plug-in, installed for the session."""
from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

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


