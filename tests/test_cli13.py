"""Issue 13, items 2-5 and 8: the trace (versioned schema, to stdout, limited keys, the whole
pose for replay), several files run together, ``check -`` and ``check DIR``, results that say
what they mean (n, standard error, stability, negated ``min`` games, the run's settings, JSON
on failure), what atoms keep across trials and what starts afresh, and the small things."""
from __future__ import annotations

import json
import math
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from molc.cli import cli
from molc.interpreter.runtime import stably_approximated
from molc.interpreter.trace import TRACE_VERSION, read_trace

sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_atoms as T  # noqa: E402  (the registry, fixtures and sample inputs of the contract)

ACTORS = """language 1
actor swing {
  atom osc = oscillator(amplitude=0.8, frequency=2.0) {
    in t <- sense/time
    out value -> swing/cmd
  }
  atom drive = motor(joints=[Shoulder, Elbow]) {
    in command <- swing/cmd
  }
}
"""

GAMES = """language 1
game travel {
  atom total = accumulate(op=path) {
    in x <- sense/hand
    out value -> travel/total
  }
  fitness max <- travel/total
}
game effort {
  atom total = accumulate(op=sum) {
    in x <- swing/cmd
    out value -> effort/total
  }
  fitness min <- effort/total
}
"""


def run(*args: str, input: str | None = None):
    return CliRunner().invoke(cli, list(args), input=input, catch_exceptions=False)


@pytest.fixture
def files(tmp_path: Path) -> tuple[str, str]:
    a, g = tmp_path / "actors.mol", tmp_path / "games.mol"
    a.write_text(ACTORS)
    g.write_text(GAMES)
    return str(a), str(g)


def _trace(tmp_path: Path, files, *extra: str, name: str = "t.jsonl"):
    path = tmp_path / name
    res = run("run", *files, "--body", "arm", "--seconds", "0.2", "--trials", "2", "--seed", "3",
              "--trace", str(path), *extra)
    assert res.exit_code == 0, res.output
    return path


# ---------------------------------------------------------------- item 2: the trace

def test_the_trace_has_a_versioned_header_and_one_record_per_tick(tmp_path, files) -> None:
    path = _trace(tmp_path, files)
    header, records = read_trace(path.read_text().splitlines())
    assert header is not None and header["molc_trace"] == TRACE_VERSION == 1
    settings = header["settings"]
    assert settings["body"] == "arm" and settings["seed"] == 3 and settings["trials"] == 2
    assert settings["files"] == list(files) and settings["seconds"] == 0.2
    assert header["tick_seconds"] == 0.01 and header["keys"] is None and header["pose"] is None
    assert len(records) == 40 and [r["trial"] for r in records[::20]] == [0, 1]
    first = records[0]
    assert set(first) == {"trial", "tick", "time", "sensors", "writes"}
    assert first["tick"] == 0 and first["time"] == 0.0 and "sense/hand" in first["sensors"]
    assert ["swing/cmd", first["writes"][0][1], "swing.osc"] == first["writes"][0]
    again = _trace(tmp_path, files, name="again.jsonl")
    assert again.read_bytes() == path.read_bytes()  # same seed, same bytes


def test_read_trace_refuses_an_unknown_version_and_reads_an_old_trace() -> None:
    with pytest.raises(ValueError, match="version"):
        read_trace(['{"molc_trace": 99}'])
    header, records = read_trace(['{"trial": 0, "tick": 0, "time": 0.0, "sensors": {}, '
                                  '"writes": []}'])
    assert header is None and len(records) == 1


def test_trace_to_stdout_sends_the_table_to_stderr(files) -> None:
    res = run("run", *files, "--body", "arm", "--seconds", "0.1", "--trace", "-")
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert json.loads(lines[0])["molc_trace"] == 1 and len(lines) == 11
    assert all("tick" in json.loads(x) for x in lines[1:])
    assert "mean fitness" in res.stderr and "mean fitness" not in res.stdout
    both = run("run", *files, "--body", "arm", "--trace", "-", "--json")
    assert both.exit_code == 2 and "standard output" in both.stderr
    assert json.loads(both.stdout)["ok"] is False  # --json still gets its object


def test_trace_keys_limit_what_is_recorded(tmp_path, files) -> None:
    full = _trace(tmp_path, files, name="full.jsonl")
    small = _trace(tmp_path, files, "--trace-keys", "sense/hand", "--trace-keys", "travel/*",
                   name="small.jsonl")
    header, records = read_trace(small.read_text().splitlines())
    assert header["keys"] == ["sense/hand", "travel/*"]
    assert all(set(r["sensors"]) == {"sense/hand"} for r in records)
    written = {w[0] for r in records for w in r["writes"]}
    assert written == {"travel/total"}
    _, everything = read_trace(full.read_text().splitlines())
    assert [r["sensors"]["sense/hand"] for r in records] == \
        [r["sensors"]["sense/hand"] for r in everything]  # the same run, fewer keys
    assert small.stat().st_size < full.stat().st_size / 2
    bad = run("run", *files, "--body", "arm", "--trace", str(tmp_path / "x"), "--trace-keys",
              "travel/totl")
    assert bad.exit_code == 2 and "travel/total" in bad.output  # did you mean


def test_trace_pose_records_every_joint_after_the_step(tmp_path, files) -> None:
    path = _trace(tmp_path, files, "--trace-pose", name="pose.jsonl")
    header, records = read_trace(path.read_text().splitlines())
    assert header["pose"] == ["Shoulder", "Elbow", "Pan"] and header["base"] is None
    assert all(len(r["pose"]) == 3 for r in records)
    plain = _trace(tmp_path, files, name="plain.jsonl")
    _, without = read_trace(plain.read_text().splitlines())
    assert [r["writes"] for r in records] == [r["writes"] for r in without]  # nothing perturbed
    assert records[5]["pose"] != records[0]["pose"]


REPLAY = """language 1
actor reach {
  atom osc = oscillator(amplitude=0.6, frequency=1.5) {
    in t <- sense/time
    out value -> reach/cmd
  }
  atom drive = motor(joints=[LShoulderPitch, LElbowYaw, LElbowRoll]) {
    in command <- reach/cmd
  }
  atom hand = expr norm(h) {
    in h <- sense/hand/L
    out value -> reach/hand
  }
}
game far {
  atom total = accumulate(op=max) {
    in x <- reach/hand
    out value -> far/total
  }
  fitness max <- far/total
}
"""


def test_a_nao_trial_is_replayed_from_its_pose(tmp_path) -> None:
    """The pose recorded after tick k, set on a fresh NAO, puts the hand where the trial's
    next tick sensed it."""
    from molc.interpreter.bodies import make_body
    f = tmp_path / "reach.mol"
    f.write_text(REPLAY)
    path = tmp_path / "nao.jsonl"
    res = run("run", str(f), "--seconds", "0.3", "--trace", str(path), "--trace-pose")
    assert res.exit_code == 0, res.output
    header, records = read_trace(path.read_text().splitlines())
    assert len(header["pose"]) == 26 and header["base"] is None  # fixed mode: no free base
    body = make_body("nao", mode="fixed")
    try:
        body.reset(0)
        moved = 0
        for before, after in zip(records[:-1], records[1:]):
            for name, angle in zip(header["pose"], before["pose"]):
                if name in body._joint_index:
                    body._pb.resetJointState(body.robot, body._joint_index[name], angle)
            hand = body.read(["sense/hand/L"])["sense/hand/L"]
            assert np.allclose(hand, after["sensors"]["sense/hand/L"], atol=1e-9)
            moved += not np.allclose(hand, records[0]["sensors"]["sense/hand/L"], atol=1e-3)
        assert moved > 10  # the arm moved: the replay follows it
    finally:
        body.close()


def test_a_free_standing_nao_traces_its_base(tmp_path) -> None:
    f = tmp_path / "reach.mol"
    f.write_text(REPLAY)
    path = tmp_path / "free.jsonl"
    res = run("run", str(f), "--mode", "free", "--seconds", "0.05", "--trace", str(path),
              "--trace-pose", "--trace-keys", "far/*")
    assert res.exit_code == 0, res.output
    header, records = read_trace(path.read_text().splitlines())
    assert header["base"] == ["x", "y", "z", "qx", "qy", "qz", "qw"]
    assert all(len(r["base"]) == 7 and r["sensors"] == {} for r in records)
    assert abs(np.linalg.norm(records[0]["base"][3:]) - 1.0) < 1e-9  # a unit quaternion


def test_run_help_documents_the_trace_schema_and_the_results() -> None:
    text = run("run", "--help").output
    for needle in ('"molc_trace": 1', "--trace-keys", "--trace-pose", "standard output",
                   "stably approximated", "negated", "settings"):
        assert needle in text, needle


# ---------------------------------------------------------------- item 3: several files

def test_several_files_run_together(files) -> None:
    res = run("run", *files, "--body", "arm", "--seconds", "0.2", "--json")
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["ok"] is True and data["files"] == list(files)
    assert set(data["fitness"]["swing"]) == {"travel", "effort"}
    only_games = Path(files[1]).with_name("travel.mol")
    only_games.write_text(GAMES.split("game effort")[0])
    alone = run("run", str(only_games), "--body", "arm")  # games alone: no trial can start
    assert alone.exit_code == 1
    assert "no actor molecule can start a trial" in alone.stderr
    assert "molc run actors.mol games.mol" in alone.stderr  # how to fix it


def test_diagnostics_of_several_files_name_their_own_file_and_line(tmp_path, files) -> None:
    broken = tmp_path / "broken.mol"
    broken.write_text(GAMES.replace("in x <- swing/cmd", "in x <- swing/cmdd") +
                      "actor swing {\n  atom c = constant(value=[1.0]) {\n"
                      "    in trigger <- sense/time\n    out value -> other/c\n  }\n}\n")
    res = run("run", files[0], str(broken), "--body", "arm", "--json")
    assert res.exit_code == 1
    data = json.loads(res.stdout)
    assert data["ok"] is False and data["exit_code"] == 1
    by_code = {d["code"]: d for d in data["diagnostics"]}
    e108 = by_code["E0108"]
    assert (e108["file"], e108["line"], e108["col"]) == (str(broken), 11, 13)
    assert e108["help"] == "did you mean `swing/cmd`?"
    clash = by_code["E0107"]
    assert clash["file"] == str(broken) and clash["line"] == 16
    assert f"also defined in {files[0]}:2:1" in clash["message"]
    assert f"{broken}:11:13: error[E0108]" in res.stderr
    text = broken.read_text().splitlines()
    assert text[10][12:].startswith("swing/cmdd") and text[15].startswith("actor swing")


def test_a_syntax_error_in_one_of_several_files_names_that_file(tmp_path, files) -> None:
    bad = tmp_path / "bad.mol"
    bad.write_text("language 1\ngame g {\n  fitness max <-\n}\n")
    res = run("run", files[0], str(bad), "--body", "arm")
    assert res.exit_code == 1 and f"{bad}:4:1: error[" in res.stderr


def test_check_reads_standard_input() -> None:
    res = run("check", "-", "--body", "arm", input=ACTORS + GAMES.replace("language 1\n", ""))
    assert res.exit_code == 0, res.output
    bad = run("check", "-", "--format", "json", input="language 1\nactor a {\n  atom x = nope() {}\n}\n")
    assert bad.exit_code == 1
    diag = json.loads(bad.stdout)["files"][0]
    assert diag["file"] == "<stdin>" and "E0101" in {d["code"] for d in diag["diagnostics"]}


def test_check_a_directory_checks_every_mol_beneath_it(tmp_path) -> None:
    (tmp_path / "sub" / "deeper").mkdir(parents=True)
    (tmp_path / "b.mol").write_text(ACTORS)
    (tmp_path / "sub" / "a.mol").write_text("language 1\nactor a {\n  atom x = nope() {}\n}\n")
    (tmp_path / "sub" / "deeper" / "c.mol").write_text(ACTORS)
    (tmp_path / "notes.txt").write_text("not a molecule")
    res = run("check", str(tmp_path), "--format", "json", "--body", "arm")
    assert res.exit_code == 1
    names = [Path(f["file"]).relative_to(tmp_path).as_posix() for f in json.loads(res.stdout)["files"]]
    assert names == ["b.mol", "sub/a.mol", "sub/deeper/c.mol"]
    text = run("check", str(tmp_path), "--body", "arm")
    assert "checked 3 file(s): 1 error(s)" in text.stderr and "1 file(s) with errors" in text.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    assert run("check", str(empty)).exit_code == 2


# ---------------------------------------------------------------- item 4: results

def test_results_give_n_standard_error_stability_and_negated_min_games(files) -> None:
    res = run("run", *files, "--body", "arm", "--seconds", "0.3", "--trials", "4", "--seed",
              "2", "--json", "--no-obstacle")
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["games"] == {"travel": {"goal": "max", "negated": False},
                             "effort": {"goal": "min", "negated": True}}
    assert data["settings"] == {"files": list(files), "body": "arm", "mode": None,
                                "obstacle": False, "vision": None, "balls": None,
                                "start_pose": None, "seconds": 0.3, "trials": 4, "seed": 2,
                                "molc_version": data["settings"]["molc_version"]}
    assert data["settings"]["molc_version"]
    scores = [t["scores"]["travel"] for t in data["trials"]]
    cell = data["cells"]["swing"]["travel"]
    assert cell["n"] == 4 and cell["unset"] == 0
    assert math.isclose(cell["mean"], np.mean(scores))
    assert math.isclose(cell["sem"], np.std(scores, ddof=1) / 2.0)
    assert cell["stable"] == stably_approximated(scores)
    assert data["cells"]["swing"]["effort"]["mean"] < 0  # negated: the effort was positive
    table = run("run", *files, "--body", "arm", "--seconds", "0.3", "--trials", "2")
    assert "effort (min, negated)" in table.stdout and "n=2" in table.stdout
    assert "±" in table.stdout and "stably" in table.stdout


def test_json_on_failure_is_one_object_with_the_reason(tmp_path) -> None:
    usage = run("run", "--seconds", "nan", "--json")
    assert usage.exit_code == 2
    data = json.loads(usage.stdout)
    assert data["ok"] is False and data["exit_code"] == 2 and "--seconds" in data["error"]
    missing = run("run", str(tmp_path / "none.mol"), "--json")
    assert missing.exit_code == 2 and json.loads(missing.stdout)["exit_code"] == 2
    bad = tmp_path / "bad.mol"
    bad.write_text("language 1\nactor a {\n  atom x = nope() {}\n}\n")
    res = run("run", str(bad), "--json")
    assert res.exit_code == 1
    got = json.loads(res.stdout)
    assert got["exit_code"] == 1 and got["diagnostics"][0]["code"] == "E0101"
    assert got["diagnostics"][0]["file"] == str(bad)


# ---------------------------------------------------------------- item 5: across trials

DELAYED = """language 1
actor swing {
  atom osc = oscillator(amplitude=0.8, frequency=0.7) {
    in t <- sense/time
    out value -> swing/cmd
  }
  atom drive = motor(joints=[Shoulder]) {
    in command <- swing/cmd
  }
  atom before = delay(ticks=1) {
    in x <- sense/hand
    out value -> swing/before
  }
  atom speed = expr norm(now - then) / 0.01 {
    in now <- sense/hand
    in then <- swing/before
    out value -> swing/speed
  }
}
game fastest {
  atom top = accumulate(op=max) {
    in x <- swing/speed
    out value -> fastest/top
  }
  fitness max <- fastest/top
}
"""


def test_a_delay_in_an_actor_does_not_carry_the_last_trial_into_the_next(tmp_path) -> None:
    """Issue 13: a delay carried the previous trial's value into tick 0 of the next and gave a
    speed spike (45.6 m/s for a centre of mass); each trial now starts its delay line afresh."""
    f = tmp_path / "d.mol"
    f.write_text(DELAYED)
    res = run("run", str(f), "--body", "arm", "--seconds", "1.5", "--trials", "3", "--json")
    assert res.exit_code == 0, res.output
    tops = [t["scores"]["fastest"] for t in json.loads(res.stdout)["trials"]]
    assert max(tops) < 1.5 * min(tops), tops  # no spike in trials 1 and 2
    assert math.isclose(tops[0], tops[1], rel_tol=0.05)


COM_SPEED = """language 1
actor mover {
  atom prev = delay(ticks=1) {
    in x <- sense/com
    out value -> mover/prev
  }
  atom speed = expr norm(now - before) / 0.01 {
    in now <- sense/com
    in before <- mover/prev
    out value -> mover/speed
  }
  atom osc = oscillator() {
    in t <- sense/time
    out value -> mover/cmd
  }
  atom m = motor(joints=[LShoulderPitch]) {
    in command <- mover/cmd
  }
}
game com_speed {
  atom top = accumulate(op=max) {
    in x <- mover/speed
    out value -> com_speed/top
  }
  fitness max <- com_speed/top
}
"""


def test_the_issues_centre_of_mass_speed_has_no_spike_on_the_free_nao(tmp_path) -> None:
    f = tmp_path / "com.mol"
    f.write_text(COM_SPEED)
    res = run("run", str(f), "--mode", "free", "--seconds", "1", "--trials", "3", "--json")
    assert res.exit_code == 0, res.output
    tops = [t["scores"]["com_speed"] for t in json.loads(res.stdout)["trials"]]
    assert max(tops) < 0.2, tops  # the carried value gave 1.79 m/s in trial 1 (measured)


TRANSIENT = [cls for cls in T.TYPES if "actor" in cls.roles and cls.transient]


def test_types_that_keep_everything_name_no_transient_state() -> None:
    keep = {cls.name for cls in T.TYPES if not cls.transient}
    assert {"hill_climber", "cmaes", "network", "kmeans", "constant"} <= keep
    assert {"delay", "accumulate", "forward_model", "motor"} <= {c.name for c in TRANSIENT}


@pytest.mark.parametrize("cls", TRANSIENT, ids=lambda c: c.name)
def test_start_trial_resets_exactly_the_transient_state(cls) -> None:
    atom = T.make(cls, np.random.default_rng(5), T.params_for(cls))
    T.run(atom, T.input_stream(cls, 60, seed=1))
    before = atom.get_state()
    atom.start_trial()
    after = atom.get_state()
    fresh = T.make(cls, np.random.default_rng(9), T.params_for(cls)).get_state()["attrs"]
    transient = set(fresh) if cls.transient == ("*",) else set(cls.transient)
    assert transient <= set(fresh), "transient names attributes reset() does not set"
    assert after["rng"] == before["rng"]  # starting a trial draws nothing
    for k, v in after["attrs"].items():
        expect = fresh[k] if k in transient else before["attrs"][k]
        assert pickle.dumps(v) == pickle.dumps(expect), k


@pytest.mark.parametrize("cls", T.TYPES, ids=lambda c: c.name)
def test_the_catalogue_says_what_persists_across_trials(cls) -> None:
    text = run("atoms", cls.name).stdout
    assert "across trials: keeps " in text and "starts afresh: " in text
    entry = json.loads(run("atoms", cls.name, "--json").stdout)[0]
    assert set(entry["across_trials"]) == {"keeps", "afresh"}
    if cls.transient:
        assert not entry["across_trials"]["afresh"].startswith("nothing")


def test_the_runtime_docstring_states_what_persists() -> None:
    from molc.interpreter import runtime
    assert "start afresh" in " ".join(runtime.__doc__.split()) or \
        "starts afresh" in " ".join(runtime.__doc__.split())
    assert "delay line's samples" in " ".join(runtime.__doc__.split())


# ---------------------------------------------------------------- item 8: small things

def test_mutants_list_ops_needs_no_file() -> None:
    res = run("mutants", "--list-ops")
    assert res.exit_code == 0 and "atom_copy" in res.stdout
    none = run("mutants")
    assert none.exit_code == 2 and "--list-ops" in none.output


def test_atoms_suggests_by_prefix_and_body_names_its_argument() -> None:
    res = run("atoms", "hill")
    assert res.exit_code == 2 and "did you mean hill_climber?" in res.output
    body = run("body", "pepper")
    assert body.exit_code == 2 and "no body named pepper" in body.output
    assert "--body" not in body.output


def test_trials_has_help_and_the_arm_prints_no_empty_alias_line() -> None:
    assert "How many trials" in run("run", "--help").output
    arm = run("body", "arm").stdout
    assert "ALMemory aliases" not in arm
    assert "ALMemory aliases, e.g. Device/" in run("body", "nao").stdout


def test_the_atom_catalogue_shows_no_python_internals() -> None:
    text = run("atoms").stdout + run("atoms", "--json").stdout
    for leak in (":meth:", ":func:", ":attr:", ":class:", "constructor keyword", "``",
                 "context.", "molc.dsl"):
        assert leak not in text, leak


def test_an_arrow_the_wrong_way_round_gets_no_chained_comparison_hint(tmp_path) -> None:
    wrong = tmp_path / "w.mol"
    wrong.write_text("language 1\nactor a {\n  atom e = expr x {\n    in x <- sense/time\n"
                     "    out value <- a/y\n  }\n}\n")
    res = run("check", str(wrong))
    assert "expected `->`" in res.stdout and "chain" not in res.stdout
    assert "`out NAME -> KEY`" in res.stdout
    chained = tmp_path / "c.mol"
    chained.write_text("language 1\nactor a {\n  atom e = expr 0 < x < 1 {\n"
                       "    in x <- sense/time\n    out value -> a/y\n  }\n}\n")
    assert "comparisons do not chain" in run("check", str(chained)).stdout
