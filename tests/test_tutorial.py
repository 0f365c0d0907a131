"""docs/tutorial.md works as written (issue 13, item 9): its files are written and its shell
blocks run, in order, in a fresh directory; each command exits as the tutorial says (0 unless
its line ends in ``# exits N``). Commands the CLI does not have yet are skipped with a reason."""
from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

TUTORIAL = Path(__file__).parent.parent / "docs" / "tutorial.md"
README = Path(__file__).parent.parent / "README.md"
#: what a command writes, and how its file starts (magic numbers)
PICTURES = {"plot": ("plot.png", b"\x89PNG"), "video": ("trial.gif", b"GIF8")}


def blocks(text: str) -> tuple[dict[str, str], list[str]]:
    """The tutorial's files (a block after ``<!-- file: NAME -->``) and its shell command lines."""
    files: dict[str, str] = {}
    commands: list[str] = []
    for m in re.finditer(r"(?:<!-- file: (\S+) -->\n)?```(\w*)\n(.*?)```", text, re.S):
        name, lang, body = m.groups()
        if name:
            files[name] = body
        elif lang == "shell":
            commands += [line for line in body.splitlines() if line.strip()]
    return files, commands


def _cli_commands() -> set[str]:
    out = subprocess.run([sys.executable, "-m", "molc", "--help"], capture_output=True, text=True)
    section = out.stdout.split("Commands:", 1)[1]
    return {line.split()[0] for line in section.splitlines() if line.strip()}


def _run_tutorial(tmp: Path) -> tuple[list[str], list[str]]:
    files, commands = blocks(TUTORIAL.read_text(encoding="utf-8"))
    for name, body in files.items():
        (tmp / name).write_text(body, encoding="utf-8")
    available = _cli_commands()
    ran, missing = [], []
    for line in commands:
        expect = re.search(r"#\s*exits (\d+)", line)
        args = shlex.split(line, comments=True)
        assert args[0] == "molc", line
        if args[1] not in available:
            missing.append(line)
            continue
        out = subprocess.run([sys.executable, "-m", "molc", *args[1:]], cwd=tmp,
                             capture_output=True, text=True, timeout=600)
        code = int(expect.group(1)) if expect else 0
        assert out.returncode == code, f"{line}\n{out.stdout}\n{out.stderr}"
        if args[1] in PICTURES:
            name, magic = PICTURES[args[1]]
            data = (tmp / name).read_bytes()
            assert data.startswith(magic) and len(data) > 1000, line
        ran.append(line)
    return ran, missing


@pytest.mark.slow
def test_the_tutorial_runs_as_written(tmp_path: Path) -> None:
    ran, missing = _run_tutorial(tmp_path)
    assert {shlex.split(c)[1] for c in ran} >= {"body", "check", "fmt", "run", "mutants"}
    assert not [c for c in missing if shlex.split(c)[1] not in PICTURES], missing
    assert (tmp_path / "learned.mol").read_text().count("reg best") == 1  # what persists
    assert len(list((tmp_path / "mutants").glob("mutant-*.mol"))) == 5
    if missing:
        pytest.skip(f"not in this molc yet (issue 13, item 1, written meanwhile): {missing}")


def test_the_tutorial_is_linked_and_its_files_are_its_own() -> None:
    files, commands = blocks(TUTORIAL.read_text(encoding="utf-8"))
    assert set(files) == {"reach.mol", "no_start.mol"}
    assert "docs/tutorial.md" in README.read_text(encoding="utf-8")
    assert any("E0126" in c for c in commands)  # the initiator rule is shown failing
