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


# ---------------------------------------------------------------- run: usage errors, JSON, dump

def _strict(text: str):
    """JSON that a strict parser accepts (no NaN, no Infinity)."""
    def refuse(name: str):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("args, says", [
    (["--seconds", "nan"], "--seconds"),
    (["--seconds", "-1"], "--seconds"),
    (["--seed", "-1"], "--seed"),
    (["--start-pose", "LElbowRoll=nan"], "not a finite number"),
    (["--start-pose", "LElbowRoll=1e308"], "moves within"),
    (["--start-pose", "LElbowRoll"], "JOINT=ANGLE"),
    (["--trace", "{tmp}/missing/t.jsonl"], "does not exist"),
    (["--trace", "{tmp}/afile/t.jsonl"], "is not a directory"),
    (["--trace", "{tmp}"], "directory"),
    (["--dump", "{tmp}/missing/out.mol"], "does not exist"),
    (["--dump", "{tmp}/afile/out.mol"], "is not a directory"),
])
def test_run_usage_errors_are_one_line_and_exit_2(tmp_path: Path, args: list[str],
                                                  says: str) -> None:
    (tmp_path / "afile").write_text("x")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    result = CliRunner().invoke(cli, ["run", "--seconds", "0.1", *args])
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert says in result.output and "Traceback" not in result.output
    assert not (tmp_path / "missing").exists()


@pytest.mark.skipif(not hasattr(__import__("os"), "geteuid") or __import__("os").geteuid() == 0,
                    reason="root may write anywhere")
def test_run_into_an_unwritable_directory_is_exit_2(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    for opt in ("--trace", "--dump"):
        result = CliRunner().invoke(cli, ["run", "--seconds", "0.1", opt, str(locked / "x")])
        assert result.exit_code == 2 and "permission denied" in result.output


@pytest.mark.parametrize("display", [None, ":4321"])
def test_run_gui_without_a_display_is_a_usage_error(monkeypatch, display: str | None) -> None:
    """Issue 8: `--gui` without a display was an internal error with a traceback (and with a
    DISPLAY that cannot be reached, PyBullet ends the process itself)."""
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if display is None:
        monkeypatch.delenv("DISPLAY", raising=False)
    else:
        monkeypatch.setenv("DISPLAY", display)
    monkeypatch.setattr(sys, "platform", "linux")
    result = CliRunner().invoke(cli, ["run", "--seconds", "0.1", "--gui"])
    assert result.exit_code == 2, result.output
    assert "--gui needs a display" in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_run_json_is_strict_an_unset_score_is_null() -> None:
    """Issue 14, item 12: `molc run --seconds 0` on the default molecule wrote a bare NaN."""
    proc = subprocess.run([sys.executable, "-m", "molc", "run", "--seconds", "0", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    data = _strict(proc.stdout)
    assert data["trials"][0]["scores"]["elbow_surprise"] is None


def _fig4_file(tmp_path: Path, keep_weights: bool) -> Path:
    text = (ROOT / "molecules" / "reacting_to_resistance.mol").read_text()
    if not keep_weights:
        text = "\n".join(x for x in text.splitlines() if "reg weights" not in x) + "\n"
    f = tmp_path / "scratch.mol"
    f.write_text(text)
    return f


def test_run_dump_carries_what_the_forward_model_learned(tmp_path: Path) -> None:
    """Issue 8: the Fig. 4 forward model learnt from scratch in one run predicts better (a
    lower sum of squared prediction errors, the elbow_surprise score) in the first trial of the
    next run from its dump than from the original file, also with the climber's learned
    incumbent left out (so only the model's learning differs)."""
    scratch = _fig4_file(tmp_path, keep_weights=False)
    out = tmp_path / "out.mol"
    first = run("run", str(scratch), "--seconds", "10", "--json", "--dump", str(out))
    assert first.exit_code == 0, first.output
    dumped = out.read_text()
    assert run("check", str(out)).exit_code == 0
    assert "reg weights = [" in dumped and "trials = 1" in dumped
    assert "fitness = {elbow_surprise = " in dumped

    def surprise(path: Path) -> float:
        res = run("run", str(path), "--seconds", "10", "--json")
        assert res.exit_code == 0, res.output
        return _strict(res.stdout)["trials"][0]["scores"]["elbow_surprise"]
    original = surprise(scratch)
    assert original == _strict(first.stdout)["trials"][0]["scores"]["elbow_surprise"]
    model_only = tmp_path / "model_only.mol"
    model_only.write_text("\n".join(x for x in dumped.splitlines() if "reg best" not in x) + "\n")
    assert surprise(out) < 0.6 * original
    assert surprise(model_only) < 0.6 * original
