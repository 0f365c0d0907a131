"""A molecule graph drawn with matplotlib, for machines without Graphviz: nodes in columns by
data flow (sensors, atoms by depth, motors), one band per molecule, edges bowed around the nodes
they would cross, labels placed where they cover least.

Why a module of its own: it is a small layout engine (columns, rows, curves, label placement)
that only the fallback of :func:`~molc.pictures.graph.render_graph` needs.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

if TYPE_CHECKING:
    from .graph import GraphModel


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
