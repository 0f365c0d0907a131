"""Pictures of runs and molecules (issue 13, item 1): ``molc plot``, ``molc graph`` and
``molc video`` write valid images with content, headless."""
from __future__ import annotations

import json
import math
import os
import re
import stat
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from molc import pictures as P
from molc.pictures import graph_drawing
from molc.api import build, load_strict
from molc.cli import cli

ROOT = Path(__file__).parent.parent
FIG4 = ROOT / "molecules" / "reacting_to_resistance.mol"
PNG = b"\x89PNG\r\n\x1a\n"

# A planar-arm molecule that moves (a sine on each joint), with a competing source, scored by
# the path of the hand: fast, and its frames must change.
WAVE = """language 1

actor wave {
  atom drive = expr [sin(t * 4.0), 1.3 + sin(t * 6.0)] {
    in t <- sense/time
    out value -> wave/cmd
  }
  atom slow = expr c * 0.5 {
    in c <- wave/cmd
    out value -> wave/slow
  }
  atom shoulder = expr c[0] {
    in c <- wave/cmd @ 0.75 | wave/slow @ 0.25
    out value -> motor/Shoulder
  }
  atom elbow = expr c[1] {
    in c <- wave/cmd
    out value -> motor/Elbow
  }
}

game hand_path {
  atom moved = accumulate(op=path) {
    in x <- sense/hand
    out value -> hand_path/path
  }
  fitness max <- hand_path/path
}

game low_elbow {
  atom last = expr e {
    in e <- sense/Elbow
    out value -> low_elbow/e
  }
  fitness min <- low_elbow/e
}
"""


def run(*args: str):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


@pytest.fixture()
def wave(tmp_path: Path) -> Path:
    f = tmp_path / "wave.mol"
    f.write_text(WAVE)
    return f


def _image(path: Path) -> np.ndarray:
    import imageio.v3 as iio
    return np.asarray(iio.imread(path))


def _frames(path: Path) -> list[np.ndarray]:
    import imageio.v2 as iio2
    reader = iio2.get_reader(str(path))
    try:
        return [np.asarray(f) for f in reader]
    finally:
        reader.close()


def _lines(*records: dict) -> list[str]:
    return [json.dumps(r) + "\n" for r in records]


# ---------------------------------------------------------------- the trace

def test_read_trace_is_tolerant_and_lays_trials_end_to_end() -> None:
    lines = _lines(
        {"version": 2, "schema": "molc-trace", "kind": "header"},
        {"trial": 0, "tick": 0, "time": 0.0, "sensors": {"sense/time": 0.0},
         "writes": [["a/x", 1.0, "m.a"], ["a/v", [1.0, 2.0], "m.b"]], "future": {"x": 1}},
        {"trial": 0, "tick": 1, "time": 0.01, "sensors": {"sense/time": 0.01},
         "writes": [["a/x", 2.0, "m.a"], ["a/x", 3.0, "m.a"]]},
        {"trial": 0, "kind": "end", "scores": {"g": 5.0, "h": None}},
        {"trial": 1, "tick": 0, "time": 0.0, "sensors": {"sense/time": 0.0},
         "writes": [{"key": "a/x", "value": True, "writer": "m.a"}]},
    ) + ["\n", "[1, 2]\n"]
    tr = P.read_trace(lines)
    assert tr.version == 2
    assert [(s.trial, s.offset, s.ticks) for s in tr.trials] == [(0, 0.0, 2), (1, 0.02, 1)]
    assert tr.series["a/x"][0] == [(0.0, 1.0), (0.01, 3.0)]  # the last write of a tick
    assert tr.series["a/x"][1] == [(0.0, 1.0)]
    assert list(tr.series["a/v"][0][0][1]) == [1.0, 2.0]
    assert tr.scores[0]["g"] == 5.0 and math.isnan(tr.scores[0]["h"])
    # the trace's own scores win; a trial without them is scored from the fitness key
    games = [P.GameKey("g", "a/x", "min")]
    assert P.trial_scores(tr, games) == {0: {"g": 5.0, "h": tr.scores[0]["h"]}, 1: {"g": -1.0}}


def test_read_trace_leaves_out_lines_that_are_not_json() -> None:
    """A last line cut short (a killed run) or other output mixed in is left out and counted;
    a file with no tick record at all is refused, naming its first bad line."""
    tr = P.read_trace(['{"trial": 0, "tick": 0, "sensors": {"s/a": 1}}\n', "{oops\n",
                       '{"trial": 0, "tick": 1, "sens'], "t.jsonl")
    assert tr.skipped == 2 and tr.trials[0].ticks == 1
    with pytest.raises(P.PictureError, match=r"t.jsonl: no tick records, nothing to plot; "
                                             r"t.jsonl:2 is not a JSON line"):
        P.read_trace(['{"version": 2}\n', "{oops\n"], "t.jsonl")


def test_choose_keys_patterns_defaults_and_unknown_keys() -> None:
    recs = [{"trial": 0, "tick": 0, "time": 0.0,
             "sensors": {"sense/a": 0.0, "sense/b": 1.0},
             "writes": [["x/y", 1.0, "m.a"], ["motor/J", 0.1, "m.m"], ["g/fit", 2.0, "g.t"]]}]
    tr = P.read_trace(_lines(*recs))
    games = [P.GameKey("g", "g/fit", "max")]
    assert P.choose_keys(tr, [], games, limit=3) == (["g/fit", "motor/J", "sense/a"],
                                                     ["sense/b", "x/y"])
    assert P.choose_keys(tr, ["sense/*", "x/y", "sense/a"])[0] == ["sense/a", "sense/b", "x/y"]
    with pytest.raises(P.PictureError, match="no key 'nope' in the trace; it has: sense/a"):
        P.choose_keys(tr, ["nope"])


# ---------------------------------------------------------------- molc plot

def test_plot_of_a_real_trace_is_an_image_with_the_scores(tmp_path: Path, wave: Path) -> None:
    trace = tmp_path / "t.jsonl"
    done = run("run", str(wave), "--body", "arm", "--seconds", "0.5", "--trials", "2",
               "--trace", str(trace), "--json")
    assert done.exit_code == 0, done.output
    fitness = json.loads(done.stdout)["fitness"]["wave"]
    out = tmp_path / "t.png"
    done = run("plot", str(trace), "--mol", str(wave), "--body", "arm", "--out", str(out),
               "--json")
    assert done.exit_code == 0, done.output
    info = json.loads(done.stdout)
    assert info["out"] == str(out) and info["trials"] == 2
    assert info["keys"][:2] == ["hand_path/path", "low_elbow/e"]  # fitness keys first
    assert len(info["keys"]) == 8 and info["omitted"]
    # the per-trial scores are what the run scored (min games negated)
    for game in ("hand_path", "low_elbow"):
        mean = np.mean([info["scores"][t][game] for t in ("0", "1")])
        assert mean == pytest.approx(fitness[game], rel=1e-9)
    assert out.read_bytes()[:8] == PNG
    img = _image(out)
    assert img.shape[0] > 800 and img.shape[1] == 1000
    assert img[..., :3].std() > 20  # not blank: lines, text, a table


def test_plot_keys_option_and_default_out(tmp_path: Path, wave: Path) -> None:
    trace = tmp_path / "run.jsonl"
    assert run("run", str(wave), "--body", "arm", "--seconds", "0.3", "--trace",
               str(trace)).exit_code == 0
    done = run("plot", str(trace), "--keys", "motor/*", "-k", "sense/hand")
    assert done.exit_code == 0, done.output
    assert (tmp_path / "run.png").read_bytes()[:8] == PNG
    assert "3 key(s) over 1 trial(s); no game scores (the trace has none: give --mol" \
        in done.stderr


def test_plot_errors_are_one_line_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.jsonl"
    bad.write_text("not json\n")
    for args in (["plot", str(bad)], ["plot", str(tmp_path / "missing.jsonl")]):
        done = run(*args)
        assert done.exit_code == 2, done.output
        assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.output
    empty = tmp_path / "empty.jsonl"
    empty.write_text("")
    done = run("plot", str(empty))
    assert done.exit_code == 2 and "no tick records" in done.stderr
    assert "not a JSON line" in run("plot", str(bad)).stderr
    good = tmp_path / "g.jsonl"
    good.write_text(json.dumps({"trial": 0, "tick": 0, "time": 0.0, "sensors": {"s/a": 1}}))
    done = run("plot", str(good), "--keys", "s/b")
    assert done.exit_code == 2 and "no key 's/b'" in done.stderr


# ---------------------------------------------------------------- molc graph

def _dot_structure(dot: str) -> tuple[set[str], list[tuple[str, str]], int]:
    """Check DOT text by hand: braces balanced outside quoted strings; returns the declared
    node ids, the edges, and the number of clusters."""
    depth, in_str, esc = 0, False, False
    for ch in dot:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
            assert depth >= 0, "a closing brace without its opening one"
    assert depth == 0 and not in_str
    q = r'"((?:[^"\\]|\\.)*)"'
    nodes = set(re.findall(rf"^\s*{q} \[", dot, re.M))
    edges = re.findall(rf"^\s*{q} -> {q} \[", dot, re.M)
    clusters = len(re.findall(r'subgraph "cluster_', dot))
    return nodes, edges, clusters


def test_graph_dot_declares_every_node_of_every_edge(wave: Path) -> None:
    done = run("graph", str(wave), "--body", "arm")
    assert done.exit_code == 0, done.output
    nodes, edges, clusters = _dot_structure(done.stdout)
    assert clusters == 3
    assert edges and all(a in nodes and b in nodes for a, b in edges)
    assert ("atom:wave.drive", "atom:wave.shoulder") in edges
    assert ("key:sense/time", "atom:wave.drive") in edges          # a body key is a node
    assert ("atom:wave.shoulder", "key:motor/Shoulder") in edges
    assert ("atom:hand_path.moved", "fitness:hand_path") in edges
    assert 'label="wave/cmd\\ns=0.75"' in done.stdout               # competing sources
    assert 'label="wave/slow\\ns=0.25"' in done.stdout
    game_line = next(x for x in done.stdout.splitlines() if '"atom:hand_path.moved" [' in x)
    actor_line = next(x for x in done.stdout.splitlines() if '"atom:wave.drive" [' in x)
    assert 'fillcolor="#fcbba1"' in game_line and 'fillcolor="#fcbba1"' not in actor_line


@pytest.mark.parametrize("path", sorted((ROOT / "molecules").glob("*.mol")), ids=lambda p: p.stem)
def test_graph_of_every_packaged_molecule_parses(path: Path) -> None:
    program = build(load_strict(path.read_bytes(), str(path)).module, "nao")
    nodes, edges, clusters = _dot_structure(P.graph_dot(program, 'a "title"\\'))
    assert clusters == len(program.module.molecules)
    assert {f"atom:{a.id}" for a in program.atoms} <= nodes
    assert all(a in nodes and b in nodes for a, b in edges)


def test_dot_quote_escapes() -> None:
    assert P.dot_quote('a"b\\c\nd') == '"a\\"b\\\\c\\nd"'


def test_graph_png_without_dot_is_drawn_by_matplotlib(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))  # no `dot` here
    out = tmp_path / "g.png"
    done = run("graph", str(FIG4), "--format", "png", "--out", str(out))
    assert done.exit_code == 0, done.output
    assert done.stderr.strip().splitlines() == [
        "drawn by matplotlib (Graphviz's `dot` is not on PATH)"]
    assert out.read_bytes().startswith(PNG)


@pytest.mark.parametrize("path", sorted((ROOT / "molecules").glob("*.mol")), ids=lambda p: p.stem)
def test_graph_fallback_png_and_svg_of_every_packaged_molecule(path: Path, tmp_path: Path,
                                                                monkeypatch) -> None:
    """Without `dot`, matplotlib draws every packaged molecule: a PNG with content (not a
    blank page) and an SVG that parses, with a text element naming each atom."""
    import xml.etree.ElementTree as ET
    monkeypatch.setenv("PATH", str(tmp_path))
    program = build(load_strict(path.read_bytes(), str(path)).module, "nao")
    model = P.graph_model(program, path.name)
    data, renderer = P.render_graph(model, "png", P.model_dot(model))
    assert renderer.startswith("matplotlib") and data.startswith(PNG)
    (tmp_path / "g.png").write_bytes(data)
    img = _image(tmp_path / "g.png")[..., :3].astype(float)
    assert img.shape[0] > 200 and img.shape[1] > 400 and img.std() > 20
    svg, _ = P.render_graph(model, "svg", "")
    texts = [el.text or "" for el in ET.fromstring(svg).iter("{http://www.w3.org/2000/svg}text")]
    for a in program.atoms:
        assert any(t.startswith(f"{a.name} = {a.type_name}") for t in texts), a.id
    for g in program.games:
        assert any(g.fitness_key in t for t in texts), g.name


def test_graph_layers_follow_the_data_flow() -> None:
    """Sensors left, each atom right of what it reads, motors right after their writers,
    and a cycle (error -> climb -> model -> error in Fig. 4) still gets columns."""
    program = build(load_strict(WAVE, "wave.mol", body="arm").module, "arm")
    model = P.graph_model(program)
    layer = graph_drawing._graph_layers(model)
    assert layer["key:sense/time"] == 0 and layer["key:sense/hand"] == 0
    assert layer["atom:wave.drive"] == 1 and layer["atom:wave.slow"] == 2
    assert layer["atom:wave.shoulder"] == 3 == layer["atom:wave.elbow"] + 1
    assert layer["key:motor/Shoulder"] == layer["key:motor/Elbow"] == 4
    assert layer["fitness:hand_path"] == layer["atom:hand_path.moved"] + 1
    fig4 = P.graph_model(build(load_strict(FIG4.read_bytes(), str(FIG4)).module, "nao"))
    layer = graph_drawing._graph_layers(fig4)
    for src, dst, *_ in fig4.edges:
        if fig4.nodes[dst].role == "motor" or fig4.nodes[src].role == "sensor":
            assert layer[dst] > layer[src], (src, dst)
    assert len({layer[n] for n in fig4.nodes}) >= 5


def test_graph_svg_goes_through_dot(tmp_path: Path, monkeypatch) -> None:
    """Where `dot` exists (here a stand-in script that wraps its input), its output is written."""
    fake = tmp_path / "dot"
    fake.write_text("#!/bin/sh\n[ \"$1\" = -Tsvg ] || exit 3\nprintf '<svg>'; cat; printf '</svg>'\n")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{tmp_path}{os.pathsep}{os.environ.get('PATH', '')}")
    out = tmp_path / "g.svg"
    done = run("graph", str(FIG4), "--format", "svg", "--out", str(out))
    assert done.exit_code == 0, done.output
    text = out.read_text()
    assert text.startswith("<svg>digraph molecules {") and text.endswith("}\n</svg>")
    assert done.stderr.strip().splitlines() == ["drawn by Graphviz dot"]


# ---------------------------------------------------------------- molc video

def test_arm_video_gif_frames_have_content_and_move(tmp_path: Path, wave: Path) -> None:
    out = tmp_path / "arm.gif"
    done = run("video", str(wave), "--body", "arm", "--seconds", "0.6", "--fps", "10",
               "--size", "160x120", "--out", str(out), "--json")
    assert done.exit_code == 0, done.output
    info = json.loads(done.stdout)
    assert (info["frames"], info["width"], info["height"]) == (6, 160, 120)
    assert info["fitness"]["wave"]["hand_path"] > 0
    frames = _frames(out)
    assert len(frames) == 6 and frames[0].shape[:2] == (120, 160)
    assert all(f[..., :3].std() > 10 for f in frames)
    assert np.abs(frames[0][..., :3].astype(int) - frames[-1][..., :3]).mean() > 1.0


def test_nao_video_gif_and_mp4(tmp_path: Path) -> None:
    """The packaged default (Fig. 4 moves the elbow) through TinyRenderer: frames not blank,
    and the first and the last differ; the MP4 (imageio-ffmpeg) has the same frames."""
    gif = tmp_path / "nao.gif"
    args = ["--seconds", "0.4", "--fps", "5", "--size", "160x120"]
    done = run("video", *args, "--out", str(gif))
    assert done.exit_code == 0, done.output
    frames = _frames(gif)
    assert len(frames) == 2
    assert all(f[..., :3].std() > 10 for f in frames)
    assert np.abs(frames[0][..., :3].astype(int) - frames[-1][..., :3]).max() > 40
    pytest.importorskip("imageio_ffmpeg")
    mp4 = tmp_path / "nao.mp4"
    done = run("video", *args, "--out", str(mp4), "--json")
    assert done.exit_code == 0, done.output
    assert mp4.read_bytes()[4:8] == b"ftyp"
    movie = _frames(mp4)
    assert len(movie) == 2 and movie[0].shape == (120, 160, 3)
    assert all(f.std() > 10 for f in movie)


def test_video_usage_errors(tmp_path: Path, wave: Path) -> None:
    for extra in (["--out", str(tmp_path / "v.avi")], ["--out", str(tmp_path / "v.gif"),
                                                       "--size", "big"],
                  ["--out", str(tmp_path / "v.gif"), "--camera", "1,2"],
                  ["--out", str(tmp_path / "no" / "v.gif")]):
        done = run("video", str(wave), "--body", "arm", *extra)
        assert done.exit_code == 2, (extra, done.output)
        assert "Traceback" not in done.output
    bad = tmp_path / "bad.mol"
    bad.write_text("actor a {\n  atom x = hill_climbr() {}\n}\n")
    assert run("video", str(bad), "--out", str(tmp_path / "v.gif")).exit_code == 1


def test_frame_tap_takes_frames_at_the_frame_rate_of_simulated_time() -> None:
    """One frame each 1/fps s of simulated time from the first tick of every trial (30 fps on
    10 ms ticks: ticks 0, 4, 7, 10, ...), whatever else the trace stream carries."""
    taken: list[tuple[int, int]] = []
    now = {"trial": 0, "tick": 0}
    tap = P.FrameTap(lambda: np.zeros((2, 2, 3), np.uint8),
                     lambda f: taken.append((now["trial"], now["tick"])), fps=30)
    tap.write('{"version": 2}\n')
    for trial in range(2):
        for tick in range(100):
            now.update(trial=trial, tick=tick)
            tap.write(json.dumps({"trial": trial, "tick": tick, "time": round(tick * 0.01, 9),
                                  "sensors": {}, "writes": []}) + "\n")
    assert tap.frames == 60 and len(taken) == 60
    assert [t for tr, t in taken if tr == 0][:5] == [0, 4, 7, 10, 14]
    assert [t for tr, t in taken if tr == 1][:2] == [0, 4]
