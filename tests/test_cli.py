"""The ``molc`` command line: exit codes, formats, and the acceptance points of the language
(the innate molecules check clean and are fmt fixed points; mutants are reproducible)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from molc.api import check_source, format_source
from molc.cli import cli

ROOT = Path(__file__).parent.parent
MOLECULES = sorted((ROOT / "molecules").glob("*.mol"))


def run(*args: str):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_innate_molecules_check_clean() -> None:
    result = run("check", *map(str, MOLECULES))
    assert result.exit_code == 0, result.output
    for path in MOLECULES:
        diags, _ = check_source(path.read_bytes(), str(path))
        assert diags == [], [d.render() for d in diags]


@pytest.mark.parametrize("path", MOLECULES, ids=lambda p: p.stem)
def test_fmt_is_a_fixed_point_and_rechecks(path: Path) -> None:
    text = path.read_text()
    formatted = format_source(text, str(path))
    assert formatted == text
    assert format_source(formatted) == formatted
    assert run("fmt", "--check", str(path)).exit_code == 0


def test_check_exit_codes_and_json(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mol"
    bad.write_text("actor a {\n  atom x = hill_climbr() {}\n}\n")
    result = run("check", str(bad), "--format", "json")
    assert result.exit_code == 1
    data = json.loads(result.stdout)
    (d,) = [x for x in data["files"][0]["diagnostics"] if x["severity"] == "error"]
    assert (d["code"], d["line"], d["col"]) == ("E0101", 2, 12)
    assert d["help"] == "did you mean `hill_climber`?"
    text = run("check", str(bad))
    assert f"{bad}:2:12: error[E0101]" in text.output and "^" in text.output
    assert run("check", str(tmp_path / "missing.mol")).exit_code == 2
    assert run("check", "--format", "yaml", str(bad)).exit_code == 2
    assert run("check").exit_code == 2


def test_fmt_write_keeps_comments_and_refuses_broken_files(tmp_path: Path) -> None:
    f = tmp_path / "x.mol"
    f.write_text("# head\nlanguage 1\ngame g { # the game\n atom t = accumulate(op=sum) { in x <- "
                 "sense/LElbowRoll out value -> g/t }  # sum\n fitness max <- g/t }\n")
    assert run("fmt", "--check", str(f)).exit_code == 1
    assert run("fmt", "-w", str(f)).exit_code == 0
    text = f.read_text()
    assert "# head" in text and "# the game" in text and "# sum" in text
    assert run("fmt", "--check", str(f)).exit_code == 0
    broken = tmp_path / "broken.mol"
    broken.write_text("actor a {\n")
    result = run("fmt", "-w", str(broken))
    assert result.exit_code == 1 and "E0003" in result.output
    assert broken.read_text() == "actor a {\n"  # nothing lost


def test_mutants_same_seed_same_bytes(tmp_path: Path) -> None:
    src = str(ROOT / "molecules" / "reacting_to_resistance.mol")
    a, b = tmp_path / "a", tmp_path / "b"
    assert run("mutants", src, "-n", "12", "--seed", "5", "--out", str(a)).exit_code == 0
    assert run("mutants", src, "-n", "12", "--seed", "5", "--out", str(b)).exit_code == 0
    files = sorted(p.name for p in a.iterdir())
    assert files == [f"mutant-{i:03d}.mol" for i in range(1, 13)]
    for name in files:
        text = (a / name).read_text()
        assert text == (b / name).read_text()
        assert text.startswith("# mutant ") and "# operator: " in text and "# change: " in text
        assert run("check", str(a / name)).exit_code == 0
    other = run("mutants", src, "-n", "12", "--seed", "6").stdout
    assert other != run("mutants", src, "-n", "12", "--seed", "5").stdout
    assert "# ===== mutant-001.mol =====" in other


def test_mutants_with_one_operator_and_bad_operator() -> None:
    src = str(ROOT / "molecules" / "reacting_to_resistance.mol")
    out = run("mutants", src, "-n", "3", "--op", "duplicate").stdout
    assert out.count("# operator: duplicate (M-type)") == 3
    assert run("mutants", src, "--op", "nonsense").exit_code == 2
    assert "atom_copy" in run("mutants", src, "--list-ops").stdout


def test_mutants_of_a_broken_file_is_exit_1(tmp_path: Path) -> None:
    f = tmp_path / "x.mol"
    f.write_text("actor a { atom x = nope() {} }\n")
    assert run("mutants", str(f)).exit_code == 1


def test_atoms_catalogue() -> None:
    data = json.loads(run("atoms", "--json").stdout)
    names = {t["name"] for t in data}
    assert {"hill_climber", "forward_model", "motor", "expr", "mutual_information"} <= names
    climber = next(t for t in data if t["name"] == "hill_climber")
    assert {p["name"] for p in climber["params"]} >= {"sigma", "p_worse", "goal"}
    assert "hill_climber" in run("atoms", "hill_climber").stdout
    assert run("atoms", "hill_climbr").exit_code == 2


def test_body_namespace_and_urdf() -> None:
    data = json.loads(run("body", "nao", "--json").stdout)
    keys = {k["key"] for k in data["keys"]}
    assert {"sense/LElbowRoll", "motor/LElbowRoll", "vision/red_ball", "sense/com"} <= keys
    assert "motor/RHipYawPitch" not in keys  # driven by LHipYawPitch
    urdf = run("body", "nao", "--urdf").stdout
    assert urdf.lstrip().startswith("<?xml") or "<robot" in urdf
    assert run("body", "nowhere").exit_code == 2


def test_console_script_never_shows_a_traceback_for_bad_input(tmp_path: Path) -> None:
    f = tmp_path / "g.mol"
    f.write_bytes(b"\xff\xfe\x00garbage")
    proc = subprocess.run([sys.executable, "-m", "molc", "check", str(f)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 1
    assert "Traceback" not in proc.stdout + proc.stderr
    assert "error[E0007]" in proc.stdout


def test_the_readme_example_checks_clean() -> None:
    readme = (ROOT / "README.md").read_text()
    block = readme.split("## The language by example", 1)[1].split("```", 2)[1]
    diags, _ = check_source(block, "README.md")
    assert diags == [], [d.render(block) for d in diags]


def test_run_json_stdout_is_pure_json() -> None:
    """PyBullet prints from C when it connects; `molc run --json` must still be parseable."""
    proc = subprocess.run([sys.executable, "-m", "molc", "run", "--json", "--seconds", "0.5"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["body"] == "nao"
