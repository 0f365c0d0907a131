"""``molc graph``: a built program as a graph, and its DOT text.

Atoms are nodes (shape and colour by type, game atoms in another colour), grouped by molecule; a
key is an edge from its writer to each reader, labelled with the key (and the normalised strength
where the reader's input has competing sources); body keys are nodes of their own. The DOT text
is generated here; PNG and SVG come from Graphviz's ``dot`` where it is installed, else from
matplotlib (:mod:`~molc.pictures.graph_drawing`, a layered drawing of the same
:class:`GraphModel`).

Why: a molecule's data flow (who reads whose keys) is hard to see in its text.
"""
from __future__ import annotations

import io
import shutil
import subprocess
from dataclasses import dataclass, field
from typing import Any

from .errors import PictureError
from .graph_drawing import graph_figure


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
