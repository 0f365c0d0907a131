"""Pictures of molecules and runs: ``molc plot`` (a trace over time), ``molc graph`` (a
molecule as a graph) and ``molc video`` (a rendered trial).

Why: the only other way to see what the robot did is to read the JSON trace by hand.

* **Plot**: the JSON-lines trace of ``molc run --trace`` is read tolerantly (unknown fields and
  records are skipped, so a newer trace still plots): each tick record's ``sensors`` and
  ``writes`` give one series per key; trials are laid end to end on one time axis and marked.
  Game scores per trial come from trial records that carry ``scores`` when the trace has them,
  else from the games of the molecules given (the last value of a game's fitness key in the
  trial, negated for ``min``: what the runtime scores).
* **Graph**: atoms are nodes (shape and colour by type, game atoms in another colour), grouped
  by molecule; a key is an edge from its writer to each reader, labelled with the key (and the
  normalised strength where the reader's input has competing sources); body keys are nodes of
  their own. The DOT text is generated here; PNG and SVG come from Graphviz's ``dot`` where
  it is installed, else from matplotlib (a layered drawing of the same :class:`GraphModel`).
* **Video**: a trial runs headless through :func:`molc.api.evaluate` on a body made here; a
  trace sink (the runtime's per-tick trace hook, no change to the runtime) takes a frame at the
  stated frame rate of simulated time: on the NAO with PyBullet's TinyRenderer from a fixed
  camera on the robot and the table; on the planar arm (no PyBullet) drawn with matplotlib
  from above.

Matplotlib is used through ``Figure`` and the Agg canvas only (never ``pyplot``), so nothing
here sets a global backend or opens a window.
"""
from __future__ import annotations

import fnmatch
import io
import json
import math
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

#: panels drawn when no keys are asked for (the rest are listed as omitted)
DEFAULT_PANELS = 8


class PictureError(Exception):
    """A problem with the user's input (a trace that is no trace, an unknown key, no ``dot``):
    one line for the CLI, exit 2."""


# ---------------------------------------------------------------- reading a trace

@dataclass
class TrialSpan:
    """One trial of a trace: its index, where it starts on the plot's time axis, its ticks."""

    trial: int
    offset: float
    duration: float = 0.0
    ticks: int = 0


@dataclass
class Trace:
    """A trace read for plotting: per key, per trial, (time in the trial, value) samples."""

    series: dict[str, dict[int, list[tuple[float, Any]]]] = field(default_factory=dict)
    trials: list[TrialSpan] = field(default_factory=list)
    #: trial -> game -> score, from trial records of the trace (empty when it has none)
    scores: dict[int, dict[str, float]] = field(default_factory=dict)
    version: Any = None
    tick_seconds: float = 0.01
    #: lines that were not JSON (left out)
    skipped: int = 0

    def keys(self) -> list[str]:
        return list(self.series)

    def last_value(self, key: str, trial: int) -> Any:
        samples = self.series.get(key, {}).get(trial)
        return samples[-1][1] if samples else None


def _value(v: Any) -> Any:
    """A trace value as a float or a 1-d float array (None and non-numbers: NaN)."""
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, list):
        try:
            return np.array([math.nan if x is None else float(x) for x in v], dtype=float)
        except (TypeError, ValueError):
            return math.nan
    return math.nan


def _writes(rec: Mapping[str, Any]) -> Iterable[tuple[str, Any]]:
    """``writes`` as (key, value): lists ``[key, value, writer]`` or objects with key/value."""
    for w in rec.get("writes") or ():
        if isinstance(w, (list, tuple)) and len(w) >= 2 and isinstance(w[0], str):
            yield w[0], w[1]
        elif isinstance(w, Mapping) and isinstance(w.get("key"), str):
            yield w["key"], w.get("value")


def read_trace(lines: Iterable[str], name: str = "trace") -> Trace:
    """Read a JSON-lines trace. Tick records (with ``tick``) give samples of their
    ``sensors`` and ``writes`` (a key written twice in a tick: the last value); records with a
    ``scores`` mapping give a trial's game scores; a ``version`` or ``schema`` field anywhere is
    kept; anything else is skipped, lines that are not JSON too (a last line cut short by a
    killed run, other output on the same stream: counted in :attr:`Trace.skipped`). A trace
    without any tick record is a :class:`PictureError`."""
    tr = Trace()
    spans: dict[int, TrialSpan] = {}
    last_time: dict[int, float] = {}
    first_bad = ""
    for lineno, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            tr.skipped += 1
            first_bad = first_bad or f"; {name}:{lineno} is not a JSON line ({exc.msg})"
            continue
        if not isinstance(rec, dict):
            continue
        for vk in ("version", "schema_version", "trace_version"):
            if vk in rec and tr.version is None:
                tr.version = rec[vk]
        trial = rec.get("trial", 0)
        if not isinstance(trial, int) or isinstance(trial, bool):
            continue
        if isinstance(rec.get("scores"), Mapping):
            tr.scores[trial] = {str(g): (math.nan if s is None else float(s))
                                for g, s in rec["scores"].items()
                                if s is None or isinstance(s, (int, float))}
        tick = rec.get("tick")
        if not isinstance(tick, int) or isinstance(tick, bool):
            continue
        t = rec.get("time")
        t = float(t) if isinstance(t, (int, float)) else tick * tr.tick_seconds
        span = spans.setdefault(trial, TrialSpan(trial, 0.0))
        span.ticks += 1
        last_time[trial] = t
        samples: dict[str, Any] = {}
        sensors = rec.get("sensors")
        if isinstance(sensors, Mapping):
            samples.update((str(k), v) for k, v in sensors.items())
        for k, v in _writes(rec):
            samples[k] = v
        for k, v in samples.items():
            tr.series.setdefault(k, {}).setdefault(trial, []).append((t, _value(v)))
    if not spans:
        raise PictureError(f"{name}: no tick records, nothing to plot{first_bad} (molc plot "
                           "reads the JSON lines `molc run --trace FILE` writes)")
    offset = 0.0
    for trial in sorted(spans):
        span = spans[trial]
        span.offset = offset
        span.duration = last_time[trial] + tr.tick_seconds
        offset += span.duration
        tr.trials.append(span)
    return tr


@dataclass(frozen=True)
class GameKey:
    """What scores a game: its name, its fitness key (canonical) and ``max`` or ``min``."""

    name: str
    key: str
    goal: str


def game_keys(program: Any) -> list[GameKey]:
    """The games of a built :class:`~molc.interpreter.compiler.Program`."""
    return [GameKey(g.name, g.fitness_key, g.goal) for g in program.games]


def trial_scores(trace: Trace, games: Sequence[GameKey] = ()) -> dict[int, dict[str, float]]:
    """Trial -> game -> score: the trace's own trial records where it has them, else the last
    value of each game's fitness key in the trial (its mean for a vector; negated for
    ``min``; NaN when the key was not written in the trial)."""
    out: dict[int, dict[str, float]] = {}
    for span in trace.trials:
        if span.trial in trace.scores:
            out[span.trial] = dict(trace.scores[span.trial])
            continue
        row: dict[str, float] = {}
        for g in games:
            v = trace.last_value(g.key, span.trial)
            x = math.nan if v is None else float(np.mean(v))
            row[g.name] = -x if g.goal == "min" and math.isfinite(x) else x
        if row:
            out[span.trial] = row
    return out


def choose_keys(trace: Trace, wanted: Sequence[str], games: Sequence[GameKey] = (),
                limit: int = DEFAULT_PANELS) -> tuple[list[str], list[str]]:
    """The keys to plot and the ones left out. ``wanted``: keys or shell patterns
    (``motor/*``), in order; a name matching nothing is a :class:`PictureError`. Without
    ``wanted``: the games' fitness keys, then motor keys, then the other keys, ``limit`` in
    all."""
    keys = trace.keys()
    if wanted:
        chosen: list[str] = []
        for w in wanted:
            hits = [k for k in keys if k == w] or [k for k in keys if fnmatch.fnmatchcase(k, w)]
            if not hits:
                shown = ", ".join(keys[:12]) + (", ..." if len(keys) > 12 else "")
                raise PictureError(f"no key {w!r} in the trace; it has: {shown or 'no keys'}")
            chosen += [k for k in hits if k not in chosen]
        return chosen, []
    fitness = [g.key for g in games if g.key in trace.series]
    rest = [k for k in keys if k not in fitness]
    ordered = list(dict.fromkeys(fitness + [k for k in rest if k.startswith("motor/")] + rest))
    return ordered[:limit], ordered[limit:]


def _fmt(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.4g}"


def plot_trace(trace: Trace, out: Path, keys: Sequence[str],
               scores: Mapping[int, Mapping[str, float]], title: str = "",
               games: Sequence[GameKey] = ()) -> dict[str, Any]:
    """Draw one panel per key over the trials' common time axis (each trial's segment drawn
    as the held value memory had, trials separated by dashed lines and labelled), and a last
    panel with the table of game scores per trial; write PNG to ``out``. Returns what was
    written (for ``--json``)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not trace.trials:
        raise PictureError("the trace has no tick records: nothing to plot")
    fit_of = {g.key: g for g in games}
    score_games = sorted({g for row in scores.values() for g in row})
    n = len(keys) + (1 if score_games else 0)
    table_height = 0.35 + 0.22 * len(score_games)
    heights = [1.9] * len(keys) + ([table_height] if score_games else [])
    fig = Figure(figsize=(10, sum(heights) + 1.0), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(max(n, 1), 1, squeeze=False, height_ratios=heights or None)[:, 0]
    for ax in axes[1:len(keys)]:
        ax.sharex(axes[0])
    colours = [f"C{i}" for i in range(10)]
    for ax, key in zip(axes, keys):
        for span in trace.trials:
            samples = trace.series.get(key, {}).get(span.trial, [])
            if not samples:
                continue
            # memory holds a value until it is written again or the trial ends
            samples = samples + [(span.duration, samples[-1][1])]
            t = np.array([s[0] for s in samples]) + span.offset
            width = max(np.size(s[1]) for s in samples)
            v = np.full((len(samples), width), np.nan)
            for row, (_, x) in enumerate(samples):
                x = np.atleast_1d(np.asarray(x, dtype=float))
                v[row, :x.size] = x
            for c in range(width):
                lbl = f"[{c}]" if width > 1 and span is trace.trials[0] else None
                ax.plot(t, v[:, c], drawstyle="steps-post", color=colours[c % 10], lw=1.2,
                        label=lbl, marker="." if len(t) < 3 else None)
        head = key
        g = fit_of.get(key)
        if g is not None:
            per = ", ".join(f"{_fmt(scores.get(s.trial, {}).get(g.name, math.nan))}"
                            for s in trace.trials[:8])
            head += f"   (fitness of game {g.name}, {g.goal}; scores: {per}" + \
                (", ...)" if len(trace.trials) > 8 else ")")
        ax.set_title(head, loc="left", fontsize=9)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=7, ncol=4)
        _mark_trials(ax, trace)
        ax.tick_params(labelsize=8)
    if keys:
        axes[len(keys) - 1].set_xlabel("simulated time (s), trials end to end", fontsize=9)
        axes[0].set_title(title, loc="right", fontsize=9)
        top = axes[0].secondary_xaxis("top")
        every = math.ceil(len(trace.trials) / 12)  # at most 12 trial labels
        named = trace.trials[::every]
        top.set_xticks([s.offset + s.duration / 2 for s in named],
                       [f"trial {s.trial}" for s in named], fontsize=8)
    if score_games:
        _score_table(axes[-1], trace, scores, score_games)
    fig.savefig(out, format="png")
    return {"out": str(out), "keys": list(keys), "trials": len(trace.trials),
            "scores": {str(t): dict(row) for t, row in scores.items()}}


def _mark_trials(ax: Any, trace: Trace) -> None:
    for span in trace.trials[1:]:
        ax.axvline(span.offset, color="0.4", ls="--", lw=0.8)
    if trace.trials:
        last = trace.trials[-1]
        ax.set_xlim(0.0, last.offset + last.duration)


def _score_table(ax: Any, trace: Trace, scores: Mapping[int, Mapping[str, float]],
                 games: Sequence[str], most: int = 10) -> None:
    """The last panel: a table of game scores, one row per game, one column per trial (the
    first ``most`` trials, then the mean over all trials)."""
    ax.axis("off")
    shown = trace.trials[:most]
    cols = [f"trial {s.trial}" for s in shown] + [f"mean of {len(trace.trials)}"]
    rows = []
    for g in games:
        vals = [scores.get(s.trial, {}).get(g, math.nan) for s in trace.trials]
        finite = [v for v in vals if math.isfinite(v)]
        rows.append([g] + [_fmt(v) for v in vals[:most]]
                    + [_fmt(float(np.mean(finite))) if finite else "-"])
    table = ax.table(cellText=rows, colLabels=["game"] + cols, loc="upper center",
                     cellLoc="right")
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    ax.set_title("game scores per trial (signed: higher is better)", loc="left", fontsize=9)


# ---------------------------------------------------------------- a molecule as a graph

#: node shape per atom type family (the rest: box)
_SHAPES = {"sensor": "invhouse", "motor": "house", "expr": "box", "accumulate": "cylinder",
           "delay": "cds"}
_ACTOR_FILL = ("#dbe9f6", "#c6dbef", "#e5f5e0", "#fdd0a2", "#dadaeb", "#fee6ce", "#d9f0d3")
_GAME_FILL = "#fcbba1"


def dot_quote(text: str) -> str:
    """A DOT double-quoted string: backslashes, quotes and line breaks escaped."""
    s = str(text).replace("\\", "\\\\").replace('"', '\\"')
    s = s.replace("\r\n", "\\n").replace("\n", "\\n").replace("\r", "\\n")
    return f'"{s}"'


def _type_fill(type_name: str) -> str:
    """A stable colour per atom type (the same type, the same colour, in every graph)."""
    import zlib
    return _ACTOR_FILL[zlib.crc32(type_name.encode()) % len(_ACTOR_FILL)]


@dataclass
class GraphNode:
    """A node of a molecule graph: its DOT attributes, the molecule (cluster) it sits in, and
    its role in the layout (``atom``, ``fitness``, ``sensor``, ``motor``, ``dangling``,
    ``sink``)."""

    id: str
    role: str
    attrs: dict[str, str]
    cluster: int | None = None

    @property
    def label(self) -> str:
        return self.attrs.get("label", self.id)


@dataclass
class GraphCluster:
    """A molecule's box: its label, whether it is a game, whether it is a reflex."""

    label: str
    game: bool
    reflex: bool


@dataclass
class GraphModel:
    """A built program as nodes, clusters and edges (src, dst, label, competing strength), the
    one description both the DOT text and the matplotlib drawing are made from."""

    title: str
    clusters: list[GraphCluster] = field(default_factory=list)
    nodes: dict[str, GraphNode] = field(default_factory=dict)
    edges: list[tuple[str, str, str, float | None]] = field(default_factory=list)


def graph_model(program: Any, title: str = "") -> GraphModel:
    """The graph of a built program: one cluster per molecule, atoms as nodes, body keys as
    nodes of their own, keys written and read as edges writer -> reader (a competing source
    carries its initial strength, normalised), a game's fitness key as a node."""
    spec = program.spec
    body_keys = set(spec.sensors) | set(spec.motors)
    slot_keys = program.slot_keys
    writers: dict[str, list[str]] = {}
    for a in program.atoms:
        for s in a.out_slots.values():
            writers.setdefault(slot_keys[s], []).append(a.id)
    reads: list[tuple[str, str, str, float | None]] = []  # key, reader, input, strength
    for a in program.atoms:
        for ci in a.inputs:
            for key, w in zip(ci.keys, ci.strengths):
                reads.append((key, a.id, ci.name, w if ci.competing else None))
    read_keys = {k for k, *_ in reads}
    fitness = {g.fitness_key: g for g in program.games}
    model = GraphModel(title)

    def node(nid: str, role: str, cluster: int | None = None, **attrs: str) -> None:
        model.nodes[nid] = GraphNode(nid, role, attrs, cluster)

    for ci, mol in enumerate(program.module.molecules):
        game = mol.kind == "game"
        tags = " ".join(mol.tags)
        model.clusters.append(GraphCluster(f"{mol.kind} {mol.name}" + (f" [{tags}]" if tags else ""),
                                           game, bool(mol.reflex)))
        for a in (x for x in program.atoms if x.molecule == mol.name):
            label = f"{a.name} = {a.type_name}" + ("\n(initiator)" if a.initiator else "")
            node(f"atom:{a.id}", "atom", ci, label=label, shape=_SHAPES.get(a.type_name, "box"),
                 fillcolor=_GAME_FILL if game else _type_fill(a.type_name),
                 color="#67000d" if game else "#08306b")
        if game and mol.fitness is not None:
            g = next(x for x in program.games if x.name == mol.name)
            node(f"fitness:{g.name}", "fitness", ci, label=f"fitness {g.goal}\n{g.fitness_key}",
                 shape="doubleoctagon", fillcolor="#ef3b2c", fontcolor="white")
    for key in sorted(k for k in (read_keys | set(writers)) if k in body_keys):
        node(f"key:{key}", "sensor" if key in spec.sensors else "motor", label=key,
             shape="ellipse", fillcolor="#eeeeee", color="#737373")
    for key in sorted(read_keys - set(writers) - body_keys):
        node(f"key:{key}", "dangling", label=f"{key}\n(nothing writes it)", shape="ellipse",
             style="dashed", fillcolor="white")
    for key in sorted(set(writers) - read_keys - body_keys - set(fitness)):
        node(f"key:{key}", "sink", label=key, shape="plaintext", fillcolor="white")

    def edge(src: str, dst: str, label: str, w: float | None = None) -> None:
        assert src in model.nodes and dst in model.nodes, (src, dst)
        model.edges.append((src, dst, label, w))

    for key, reader, inp, w in reads:
        if key in body_keys or key not in writers:
            edge(f"key:{key}", f"atom:{reader}", key if w is not None else "", w)
            continue
        for wr in writers[key]:
            edge(f"atom:{wr}", f"atom:{reader}", key, w)
    for key, ids in sorted(writers.items()):
        for wr in ids:
            if key in body_keys:
                edge(f"atom:{wr}", f"key:{key}", "")
            elif key not in read_keys and key not in fitness:
                edge(f"atom:{wr}", f"key:{key}", "")
    for key, g in fitness.items():
        for wr in writers.get(key, []):
            edge(f"atom:{wr}", f"fitness:{g.name}", key)
        if key in body_keys:
            edge(f"key:{key}", f"fitness:{g.name}", "")
    return model


def graph_dot(program: Any, title: str = "") -> str:
    """The DOT text of a built program: one cluster per molecule (games in red tones, reflexes
    with a bold border), atoms as nodes labelled ``name = type``, body keys as grey nodes, keys
    written and read as edges writer -> reader (label: the key; ``s=0.50`` on a competing
    source: its initial strength, normalised), a game's fitness key as a double octagon."""
    return model_dot(graph_model(program, title))


def model_dot(model: GraphModel) -> str:
    """The DOT text of a :class:`GraphModel` (see :func:`graph_dot`)."""
    title = model.title
    lines = ["digraph molecules {",
             "  graph [rankdir=LR, fontname=Helvetica, fontsize=11, labelloc=t, "
             f"label={dot_quote(title)}];",
             "  node [fontname=Helvetica, fontsize=10, style=filled];",
             "  edge [fontname=Helvetica, fontsize=8];"]

    def node(n: GraphNode, indent: str) -> None:
        body = ", ".join(f"{k}={dot_quote(v)}" for k, v in n.attrs.items())
        lines.append(f"{indent}{dot_quote(n.id)} [{body}];")

    for ci, cl in enumerate(model.clusters):
        lines.append(f"  subgraph {dot_quote(f'cluster_{ci}')} {{")
        lines.append(f"    label={dot_quote(cl.label)};")
        lines.append(f"    style={dot_quote('rounded,filled,bold' if cl.reflex else 'rounded,filled')};")
        lines.append(f"    fillcolor={dot_quote('#fff5f0' if cl.game else '#f7fbff')};")
        lines.append(f"    color={dot_quote('#cb181d' if cl.game else '#2171b5')};")
        for n in model.nodes.values():
            if n.cluster == ci:
                node(n, "    ")
        lines.append("  }")
    for n in model.nodes.values():
        if n.cluster is None:
            node(n, "  ")
    for src, dst, label, w in model.edges:
        text = label if w is None else f"{label}\ns={w:.2f}"
        extra = ', style="bold", color="#d94801"' if w is not None else ""
        lines.append(f"  {dot_quote(src)} -> {dot_quote(dst)} [label={dot_quote(text)}{extra}];")
    return "\n".join(lines + ["}"]) + "\n"


def render_dot(dot: str, fmt: str) -> bytes:
    """PNG or SVG bytes of DOT text through Graphviz's ``dot``; :class:`PictureError` when the
    program is not on PATH or fails."""
    exe = shutil.which("dot")
    if exe is None:
        raise PictureError(f"--format {fmt} needs Graphviz's `dot` program, which is not on "
                           "PATH; install Graphviz, or use --format dot for the DOT text")
    try:
        done = subprocess.run([exe, f"-T{fmt}"], input=dot.encode("utf-8"),
                              capture_output=True, timeout=120, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise PictureError(f"`dot -T{fmt}` could not run: {exc}") from None
    if done.returncode != 0:
        first = (done.stderr.decode("utf-8", "replace").strip().splitlines() or ["no message"])[0]
        raise PictureError(f"`dot -T{fmt}` failed: {first}")
    return done.stdout


# ---------------------------------------------------------------- a graph without Graphviz

#: inches: gaps between columns (beyond the widest edge label) and rows, and molecule padding
_COL_GAP, _ROW_GAP, _PAD = 0.35, 0.22, 0.18


def _graph_layers(model: GraphModel) -> dict[str, int]:
    """A column per node, from the data flow: body sensors (and keys nothing writes) in column
    0, each atom one right of the deepest atom it reads (longest path; edges that close a cycle
    are left out), motors and unread keys in the last column."""
    succ: dict[str, list[str]] = {n: [] for n in model.nodes}
    for src, dst, *_ in model.edges:
        succ[src].append(dst)
    inner = {n for n, v in model.nodes.items() if v.role in ("atom", "fitness")}
    # depth-first order over the atoms: an edge to a node still on the stack closes a cycle
    order: list[str] = []
    state: dict[str, int] = {}
    back: set[tuple[str, str]] = set()
    for root in model.nodes:
        if root in state:
            continue
        stack = [(root, iter(succ[root]))]
        state[root] = 1
        while stack:
            n, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                stack.pop()
                state[n] = 2
                order.append(n)
            elif state.get(nxt) == 1:
                back.add((n, nxt))
            elif nxt not in state:
                state[nxt] = 1
                stack.append((nxt, iter(succ[nxt])))
    depth = {n: 1 if n in inner else 0 for n in model.nodes}  # column 0: the body's
    for n in reversed(order):  # a topological order of the graph without its back edges
        for m in succ[n]:
            if (n, m) not in back and m in inner:
                depth[m] = max(depth[m], depth[n] + 1)
    # the motors' column of their own comes right after the deepest atom writing one of them;
    # deeper actor atoms move one column right (games sit below the actors, clear of the
    # motors, and keep their columns); a motor key nothing writes sits with the sensors
    ends = {n for n, v in model.nodes.items() if v.role in ("motor", "sink")}
    written = {d for s, d, *_ in model.edges if d in ends}
    last = max([depth[s] for s, d, *_ in model.edges if d in ends] + [0]) + 1
    games = {i for i, c in enumerate(model.clusters) if c.game}
    for n, v in model.nodes.items():
        if n in inner and depth[n] >= last and v.cluster not in games:
            depth[n] += 1
        elif n in written:
            depth[n] = last
        elif n not in inner:
            depth[n] = 0
    return depth


def _text_inches(fig: Any, renderer: Any, text: str, size: float) -> tuple[float, float]:
    """Width and height (inches) of ``text`` at ``size`` points in a box, as drawn."""
    t = fig.text(0, 0, text, fontsize=size, ha="center", va="center",
                 bbox={"boxstyle": "round,pad=0.3"})
    box = t.get_bbox_patch()
    t.update_bbox_position_size(renderer)
    ext = box.get_window_extent(renderer)
    t.remove()
    return ext.width / fig.dpi, ext.height / fig.dpi


def _bezier(x0: float, y0: float, x1: float, y1: float, rad: float,
            n: int = 101) -> tuple[np.ndarray, np.ndarray]:
    """Points along the curve matplotlib's ``arc3,rad=RAD`` draws (a quadratic Bezier), in
    the graph's inches (y down)."""
    cx, cy = (x0 + x1) / 2 - rad * (y1 - y0), (y0 + y1) / 2 + rad * (x1 - x0)
    t = np.linspace(0.0, 1.0, n)
    return ((1 - t) ** 2 * x0 + 2 * (1 - t) * t * cx + t ** 2 * x1,
            (1 - t) ** 2 * y0 + 2 * (1 - t) * t * cy + t ** 2 * y1)


def _crossings(curve: tuple[np.ndarray, np.ndarray],
               rects: Sequence[tuple[float, float, float, float]]) -> int:
    """How many points of a curve fall in the boxes (centre x, centre y, half width, half
    height)."""
    px, py = curve
    return sum(int(np.count_nonzero((abs(px - cx) < hw) & (abs(py - cy) < hh)))
               for cx, cy, hw, hh in rects)


def graph_figure(model: GraphModel, dpi: int = 110) -> Any:
    """The molecule graph drawn with matplotlib in layers from left to right (sensors, atoms by
    depth, motors), one shaded box per molecule (actors blue, games red, stacked from the top:
    actors first), the DOT's colours, edges writer -> reader labelled with their keys,
    competing sources bold orange with their strengths. For machines without Graphviz."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyBboxPatch

    fig = Figure(dpi=dpi)
    FigureCanvasAgg(fig)
    renderer = fig.canvas.get_renderer()
    size = {n: _text_inches(fig, renderer, v.label, 9) for n, v in model.nodes.items()}
    layer = _graph_layers(model)
    ncols = max(layer.values(), default=0) + 1
    labels = {(s, d): (lab if w is None else f"{lab}\ns={w:.2f}")
              for s, d, lab, w in model.edges}
    lab_size = {e: (_text_inches(fig, renderer, t, 7) if t else (0.0, 0.0))
                for e, t in labels.items()}
    lab_w = {e: wh[0] for e, wh in lab_size.items()}
    col_w = [max([size[n][0] for n in model.nodes if layer[n] == c] + [0.5]) for c in range(ncols)]
    gap = [max([lab_w[(s, d)] for s, d in lab_w if layer[s] == c and layer[d] > c] + [0.3])
           + _COL_GAP for c in range(ncols)]
    x_at = [sum(col_w[:c]) + sum(gap[:c]) + col_w[c] / 2 for c in range(ncols)]

    # rows: one band per molecule (actors above games), the body's columns beside them
    ordered = sorted(range(len(model.clusters)), key=lambda i: model.clusters[i].game)
    y: dict[str, float] = {}
    band: dict[int, tuple[float, float]] = {}
    top = 0.45 if model.title else 0.1
    cursor = top
    for ci in ordered:
        cursor += 0.28  # the molecule's label
        members = [n for n, v in model.nodes.items() if v.cluster == ci]
        lowest = cursor
        for c in range(ncols):
            yy = cursor
            for n in (m for m in members if layer[m] == c):
                y[n] = yy + size[n][1] / 2
                yy += size[n][1] + _ROW_GAP
            lowest = max(lowest, yy - _ROW_GAP)
        band[ci] = (cursor - 0.28, lowest + _PAD)
        cursor = lowest + _PAD + 0.3
    height = max(cursor, top + 0.5)

    # body keys and loose keys: beside the atoms they feed or come from, spread evenly
    outside = [n for n, v in model.nodes.items() if v.cluster is None]
    near: dict[str, list[float]] = {n: [] for n in outside}
    for s, d, *_ in model.edges:
        if s in near and d in y:
            near[s].append(y[d])
        if d in near and s in y:
            near[d].append(y[s])
    for c in sorted({layer[n] for n in outside}):
        col = sorted((n for n in outside if layer[n] == c),
                     key=lambda n: float(np.mean(near[n])) if near[n] else height)
        need = sum(size[n][1] + _ROW_GAP for n in col)
        yy = max(top, min(float(np.mean([float(np.mean(near[n])) for n in col if near[n]]
                                        or [height / 2])) - need / 2, height - need))
        for n in col:
            y[n] = yy + size[n][1] / 2
            yy += size[n][1] + _ROW_GAP
        height = max(height, yy)
    width = sum(col_w) + sum(gap[:-1]) + 0.2
    fig.set_size_inches(width + 0.4, height + 0.2)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(-0.2, width + 0.2)
    ax.set_ylim(height + 0.2, 0)  # inches from the top
    ax.axis("off")
    if model.title:
        ax.text(0, 0.2, model.title, fontsize=11, fontweight="bold", va="center")

    titles: list[tuple[float, float, float, float]] = []  # the molecules' titles, as boxes
    for ci, (y0, y1) in band.items():
        cl = model.clusters[ci]
        members = [n for n, v in model.nodes.items() if v.cluster == ci]
        if not members:
            continue
        x0 = min(x_at[layer[n]] - size[n][0] / 2 for n in members) - _PAD
        x1 = max(x_at[layer[n]] + size[n][0] / 2 for n in members) + _PAD
        title_w = _text_inches(fig, renderer, cl.label, 9)[0]
        x1 = max(x1, x0 + title_w + 0.1)
        titles.append((x0 + 0.08 + title_w / 2, y0 + 0.14, title_w / 2, 0.08))
        colour = "#cb181d" if cl.game else "#2171b5"
        ax.add_patch(FancyBboxPatch((x0, y0), x1 - x0, y1 - y0, boxstyle="round,pad=0,rounding_size=0.08",
                                    facecolor="#fff5f0" if cl.game else "#f7fbff",
                                    edgecolor=colour, linewidth=2.2 if cl.reflex else 1.0, zorder=1))
        ax.text(x0 + 0.08, y0 + 0.14, cl.label, fontsize=9, color=colour, va="center",
                fontweight="bold" if cl.reflex else "normal", zorder=2)

    boxes = {}
    rects = {n: (x_at[layer[n]], y[n], size[n][0] / 2 + 0.03, size[n][1] / 2 + 0.03)
             for n in model.nodes}

    def others(s: str, d: str) -> list[tuple[float, float, float, float]]:
        """The boxes an edge from ``s`` to ``d`` should not cross: the other nodes."""
        return [r for n, r in rects.items() if n not in (s, d)]

    for n, v in model.nodes.items():
        a = v.attrs
        style = "round,pad=0.3" if a.get("shape") != "ellipse" else "round4,pad=0.3"
        t = ax.text(x_at[layer[n]], y[n], v.label, fontsize=9, ha="center", va="center",
                    color=a.get("fontcolor", "black"), zorder=3,
                    bbox={"boxstyle": style, "facecolor": a.get("fillcolor", "white"),
                          "edgecolor": a.get("color", "#444444"),
                          "linestyle": "--" if a.get("style") == "dashed" else "-",
                          "linewidth": 0 if a.get("shape") == "plaintext" else 1.0})
        boxes[n] = t.get_bbox_patch()
    placed: list[tuple[float, float, float, float]] = []  # edge labels drawn so far
    for s, d, lab, w in model.edges:
        x0, y0, x1, y1 = x_at[layer[s]], y[s], x_at[layer[d]], y[d]
        forward = layer[d] > layer[s]
        # straight where that crosses no node, else the bow (about 0.35 inch, up or down)
        # that crosses fewest; a backward (or same-column) edge always bows
        bow = 0.7 / max(math.hypot(x1 - x0, y1 - y0), 0.7)
        rad = min(([0.0] if forward else []) + [-bow, bow],
                  key=lambda r: _crossings(_bezier(x0, y0, x1, y1, r), others(s, d)))
        colour = "#d94801" if w is not None else "#525252"
        ax.annotate("", xy=(x1, y1), xytext=(x0, y0), zorder=4,
                    arrowprops={"arrowstyle": "-|>", "color": colour,
                                "linewidth": 1.8 if w is not None else 0.8,
                                "connectionstyle": f"arc3,rad={rad}", "patchA": boxes[s],
                                "patchB": boxes[d], "shrinkA": 1, "shrinkB": 1})
        text = labels[(s, d)]
        if text:
            # the label sits where the edge crosses the gap right of its writer's column
            # (a backward edge's: the middle of its curve)
            px, py = _bezier(x0, y0, x1, y1, rad)
            at = len(px) // 2
            if forward:
                at = int(np.argmin(np.abs(px - (x_at[layer[s]] + col_w[layer[s]] / 2
                                                + gap[layer[s]] / 2))))
            # the point along the edge where the label covers fewest other labels, nodes and
            # titles, the nearest such to the preferred one
            hw, hh = lab_size[(s, d)][0] / 2, lab_size[(s, d)][1] / 2
            grown = [(cx, cy, rw + hw, rh + hh) for cx, cy, rw, rh in
                     placed + list(rects.values()) + titles]
            at = min(range(5, len(px) - 5), key=lambda i: (_crossings(
                (px[i:i + 1], py[i:i + 1]), grown), abs(i - at)))
            lx, ly = px[at], py[at]
            placed.append((lx, ly, hw, hh))
            ax.text(lx, ly, text, fontsize=7, ha="center", va="center", color=colour, zorder=5,
                    bbox={"boxstyle": "round,pad=0.1", "facecolor": "white", "edgecolor": "none",
                          "alpha": 0.85})
    return fig


def render_graph(model: GraphModel, fmt: str, dot: str) -> tuple[bytes, str]:
    """PNG or SVG bytes of a molecule graph and the renderer that drew it: Graphviz's ``dot``
    where it is on PATH, else :func:`graph_figure` (matplotlib)."""
    if shutil.which("dot") is not None:
        return render_dot(dot, fmt), "Graphviz dot"
    import matplotlib
    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # SVG text stays text (searchable)
        graph_figure(model).savefig(buf, format=fmt)
    return buf.getvalue(), "matplotlib (Graphviz's `dot` is not on PATH)"


# ---------------------------------------------------------------- video

@dataclass(frozen=True)
class Camera:
    """The fixed camera of a NAO video: yaw and pitch (degrees, PyBullet's convention) and
    distance (m) around a target at the left arm above the table's edge: seen from above
    and in front, the forearm's sweep (ElbowRoll turns it in the horizontal plane) shows."""

    yaw: float = 120.0
    pitch: float = -62.0
    distance: float = 0.85
    fov: float = 50.0


def parse_camera(text: str) -> Camera:
    """``YAW,PITCH,DISTANCE`` (degrees, degrees, metres) as a :class:`Camera`."""
    parts = [p.strip() for p in text.split(",")]
    try:
        yaw, pitch, dist = (float(p) for p in parts)
    except ValueError:
        raise PictureError(f"--camera {text!r} is not YAW,PITCH,DISTANCE (three numbers)") \
            from None
    if not all(math.isfinite(x) for x in (yaw, pitch, dist)) or dist <= 0:
        raise PictureError(f"--camera {text!r}: finite angles and a positive distance")
    return Camera(yaw, pitch, dist)


class NaoRenderer:
    """Frames of a NAO body from a fixed camera with PyBullet's TinyRenderer (no display)."""

    def __init__(self, body: Any, width: int, height: int, camera: Camera = Camera()) -> None:
        import pybullet
        self._p = pybullet
        self.body, self.width, self.height = body, width, height
        # the body's PyBullet client: the id NaoBody's BulletClient was given (no public handle)
        self._cid = body._client._client
        x, y, z = (float(v) for v in body._torso0)
        target = [x + 0.08, y + 0.06, z]  # the left arm, over the table's edge
        self._view = pybullet.computeViewMatrixFromYawPitchRoll(
            target, camera.distance, camera.yaw, camera.pitch, 0.0, 2, physicsClientId=self._cid)
        self._proj = pybullet.computeProjectionMatrixFOV(camera.fov, width / height, 0.05, 6.0,
                                                         physicsClientId=self._cid)

    def frame(self) -> np.ndarray:
        p = self._p
        _, _, rgba, _, _ = p.getCameraImage(
            self.width, self.height, viewMatrix=self._view, projectionMatrix=self._proj,
            shadow=0, renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self._cid)
        img = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)
        return img[:, :, :3].copy()


class ArmRenderer:
    """Frames of the planar arm seen from above, drawn with matplotlib (Agg): links, hand,
    target ball, the elbow's obstacle range and the camera's pan direction."""

    def __init__(self, body: Any, width: int, height: int) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from molc.interpreter.bodies.planar_arm import CAMERA_POS, LINKS
        self.body, self.width, self.height = body, width, height
        self._links, self._cam = LINKS, CAMERA_POS
        self._fig = Figure(figsize=(width / 100, height / 100), dpi=100)
        self._canvas = FigureCanvasAgg(self._fig)
        self._ax = self._fig.add_axes((0, 0, 1, 1))

    def frame(self) -> np.ndarray:
        ax, b = self._ax, self.body
        ax.clear()
        reach = sum(self._links) * 1.15
        aspect = self.width / self.height
        ax.set_xlim(-reach * aspect + 0.2, reach * aspect + 0.2)
        ax.set_ylim(-reach, reach)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.set_facecolor("white")
        shoulder, elbow, pan = (float(q) for q in b._q)  # the joint angles (no public getter)
        l1, l2 = self._links
        e = (l1 * math.cos(shoulder), l1 * math.sin(shoulder))
        h = b.hand()
        if b.obstacle:
            lo, hi = b.obstacle_range
            from matplotlib.patches import Wedge
            ax.add_patch(Wedge(e, l2 * 1.05, math.degrees(shoulder + lo),
                               math.degrees(shoulder + hi), color="0.8"))
        cx, cy = self._cam[0], self._cam[1]
        ax.plot([cx, cx + 0.12 * math.cos(pan)], [cy, cy + 0.12 * math.sin(pan)], color="0.3",
                lw=2)
        ax.plot([cx], [cy], "s", color="0.3", ms=8)
        bx, by = (float(v) for v in b.ball)
        ax.plot([bx], [by], "o", color="#d62728", ms=14)
        ax.plot([0, e[0], h[0]], [0, e[1], h[1]], "-o", color="#1f77b4", lw=6, ms=9,
                mec="#08306b")
        ax.text(0.01, 0.02, f"t = {b.time:.2f} s", transform=ax.transAxes, fontsize=9)
        self._canvas.draw()
        rgba = np.asarray(self._canvas.buffer_rgba())
        return rgba[:, :, :3].copy()


class FrameTap(io.TextIOBase):
    """The runtime's per-tick trace stream, used as a clock: each tick record's simulated time
    decides whether a frame is taken (one frame each ``1 / fps`` seconds, from the first tick of
    every trial); frames go to ``sink``. The trace text itself is dropped."""

    def __init__(self, render: Callable[[], np.ndarray], sink: Callable[[np.ndarray], None],
                 fps: float) -> None:
        self.render, self.sink, self.period = render, sink, 1.0 / fps
        self.frames = 0
        self._trial: Any = None
        self._next = 0.0

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:  # type: ignore[override]
        for line in text.splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if not isinstance(rec, dict) or not isinstance(rec.get("tick"), int):
                continue
            t = rec.get("time")
            t = float(t) if isinstance(t, (int, float)) else 0.0
            if rec.get("trial") != self._trial:
                self._trial, self._next = rec.get("trial"), t
            if t + 1e-9 >= self._next:
                self.sink(self.render())
                self.frames += 1
                self._next += self.period
        return len(text)


class VideoWriter:
    """Frames to an ``.mp4`` (H.264 through imageio-ffmpeg, streamed) or ``.gif`` (Pillow
    through imageio, kept until closed)."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path, self.fps = path, fps
        self.kind = path.suffix.lower()
        if self.kind not in (".mp4", ".gif"):
            raise PictureError(f"--out {path}: the video must be .mp4 or .gif")
        self._frames: list[np.ndarray] = []
        self._writer: Any = None
        if self.kind == ".mp4":
            try:
                import imageio.v2 as iio2
                import imageio_ffmpeg  # noqa: F401 - present, or MP4 cannot be written
            except ImportError:
                raise PictureError("an .mp4 needs the imageio-ffmpeg package; install it or "
                                   "write a .gif") from None
            self._writer = iio2.get_writer(str(path), format="FFMPEG", mode="I", fps=fps,
                                           codec="libx264", quality=7, macro_block_size=8,
                                           ffmpeg_log_level="error")

    def add(self, frame: np.ndarray) -> None:
        if self._writer is not None:
            self._writer.append_data(frame)
        else:
            self._frames.append(frame)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            return
        if not self._frames:
            return
        import imageio.v3 as iio
        iio.imwrite(self.path, np.stack(self._frames), extension=".gif",
                    duration=1000.0 / self.fps, loop=0)


def record_video(program: Any, body_options: Mapping[str, Any], out: Path, *, seed: int = 0,
                 trials: int = 1, seconds: float = 10.0, fps: float = 25.0,
                 size: tuple[int, int] = (480, 360), camera: Camera = Camera(),
                 progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Run ``trials`` trials of ``program`` headless (:func:`molc.api.evaluate`, the pipeline of
    ``molc run``, on a body made here) and write a frame each ``1 / fps`` seconds of simulated
    time to ``out`` (so the video plays in real time). Returns what was written and the run's
    results (``evaluation``: the :class:`~molc.api.Evaluation`)."""
    from molc.api import BodyError, evaluate
    from molc.interpreter.bodies import make_body

    if not (math.isfinite(fps) and fps > 0):
        raise PictureError(f"--fps {fps}: a positive frame rate")
    width, height = size
    writer = VideoWriter(out, fps)
    opts = {k: v for k, v in body_options.items() if k != "gui"}
    try:
        body = make_body(program.spec.name, seed=seed, **opts)
    except (ValueError, RuntimeError) as exc:
        raise BodyError(str(exc)) from exc
    try:
        renderer: Any = NaoRenderer(body, width, height, camera) \
            if program.spec.name == "nao" else ArmRenderer(body, width, height)
        tap = FrameTap(renderer.frame, writer.add, fps)
        try:
            result = evaluate(program, seed=seed, trials=trials, seconds=seconds, trace=tap,
                              progress=progress, live_body=body)
        finally:
            writer.close()
    finally:
        body.close()
    if tap.frames == 0:
        raise PictureError("the run ended before its first tick: no frame to write")
    return {"out": str(out), "frames": tap.frames, "fps": fps, "width": width,
            "height": height, "body": program.spec.name, "trials": trials,
            "seconds": seconds, "evaluation": result}
