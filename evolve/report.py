"""What a run of ``molc evolve`` did, read from its store (``molc report``, ``molc lineage``).

Why: a run directory holds every generation in SQLite; a researcher wants the curve and the
family tree, not SQL. Everything here only reads the store through :class:`RunStore`'s
reading methods (nothing unpickles: safe on any run directory).

* **Table**, one row per generation: population sizes (actors, games, LTM assessed), births
  (offspring made at its end), deaths (removed at its end), transfers to LTM, atom faults,
  trials, best and mean actor fitness f_a, and per game its best and mean F(a, g) over the
  actors credited by it, and its game fitness f_g.
* **Families**: games (and actors) mutate, so a game's id changes along its line of descent.
  Plots group each game with its innate ancestor (the root of its first-parent line,
  :meth:`RunStore.ancestry`): one panel per family, so scores in one panel share their units.
* **Plots** (PNG, matplotlib Agg, no pyplot): ``actor_fitness.png`` (f_a best/mean, then
  per game family the best and mean F(a, g) of each game), ``game_fitness.png`` (f_g per game,
  per family), ``ltm.png`` (population and LTM sizes after each generation), ``lineage.png``
  and ``lineage.dot`` (the surviving molecules and all their ancestors, by generation born).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

#: most games named in a panel's legend (the longest-lived first)
LEGEND = 8


class Report:
    """A run's report data, gathered once from an open store."""

    def __init__(self, store: Any) -> None:
        self.store = store
        self.generations: list[dict] = store.generations()
        self._mol: dict[str, dict] = {}
        self._root: dict[str, str] = {}
        self._names: dict[str, int] | None = None  # name -> molecules of the run with it

    # ------------------------------------------------------------ molecules

    def molecule(self, mid: str) -> dict:
        if mid not in self._mol:
            self._mol[mid] = self.store.molecule(mid)
        return self._mol[mid]

    def root(self, mid: str) -> str:
        """The id of ``mid``'s innate ancestor (the end of its first-parent line)."""
        if mid not in self._root:
            chain = self.store.ancestry(mid)
            for m in chain:
                self._mol.setdefault(m["id"], m)
            self._root[mid] = chain[-1]["id"]
        return self._root[mid]

    def name(self, mid: str) -> str:
        return self.molecule(mid)["name"]

    def label(self, mid: str) -> str:
        """The molecule's name, with the end of its id where the run reused the name (a name
        is unique within a generation, not across a run)."""
        if self._names is None:
            self._names = {}
            for m in self.store.molecules():
                self._names[m["name"]] = self._names.get(m["name"], 0) + 1
        name = self.name(mid)
        return name if self._names.get(name, 0) <= 1 else f"{name} {mid.rsplit('-', 1)[-1][:6]}"

    # ------------------------------------------------------------ the table

    def rows(self) -> list[dict[str, Any]]:
        """One JSON-ready dict per generation (NaN where undefined; ``games``: per game id its
        name, family, best and mean F(a, g) and f_g)."""
        out = []
        for g in self.generations:
            ids = sorted(set(g["names"]) | set(g["best"]) | set(g["f_g"]))
            games = {gid: {"name": g["names"].get(gid) or self.name(gid),
                           "family": self.name(self.root(gid)),
                           "best": g["best"].get(gid, math.nan),
                           "mean": g["mean"].get(gid, math.nan),
                           "f_g": g["f_g"].get(gid, math.nan)} for gid in ids}
            out.append({k: g[k] for k in ("generation", "actors", "games", "ltm", "births",
                                          "deaths", "transfers", "faults", "trials",
                                          "f_a_best", "f_a_mean", "counts")}
                       | {"per_game": games})
        return out

    def ltm_sizes(self) -> list[dict[str, int]]:
        """Per generation, the LTM after it: actors, games (transfers at its end included; an
        LTM loaded with the run counts from the start)."""
        moved = self.store.transfers()
        out = []
        for g in self.generations:
            n = g["generation"]
            kinds = [self.molecule(mid)["kind"] for at, mid in moved if at <= n]
            out.append({"generation": n, "actors": kinds.count("actor"),
                        "games": kinds.count("game")})
        return out

    def to_json(self) -> dict[str, Any]:
        actors, games, ltm = self.store.alive()
        return {"directory": str(self.store.directory), "seed": self.store.seed,
                "options": self.store.options, "generations": self.rows(),
                "ltm": self.ltm_sizes(),
                "alive": {"actors": actors, "games": games, "ltm": ltm},
                "transfers": [{"generation": g, "id": i} for g, i in self.store.transfers()]}

    # ------------------------------------------------------------ the lineage graph

    def lineage(self) -> tuple[list[dict], list[tuple[str, str, str]]]:
        """The surviving molecules (population and LTM after the last generation) and every
        ancestor the store holds: (molecules in the order they entered the run, edges
        ``(parent id, child id, op)``)."""
        actors, games, ltm = self.store.alive()
        stack = list(dict.fromkeys(actors + games + ltm))
        seen: set[str] = set()
        edges: list[tuple[str, str, str]] = []
        while stack:
            mid = stack.pop()
            if mid in seen:
                continue
            seen.add(mid)
            mol = self.molecule(mid)
            for p in mol["parents"]:
                try:
                    self.molecule(p)
                except KeyError:  # a parent from another run (an LTM file)
                    continue
                edges.append((p, mid, mol["op"] or ""))
                stack.append(p)
        order = {mid: i for i, mid in enumerate(self._entry_order(seen))}
        mols = sorted((self.molecule(m) for m in seen), key=lambda m: order[m["id"]])
        return mols, sorted(set(edges), key=lambda e: (order[e[0]], order[e[1]]))

    def _entry_order(self, ids: set[str]) -> list[str]:
        """``ids`` by generation born, then id (stable across processes)."""
        return sorted(ids, key=lambda i: (self.molecule(i)["born"], i))


def _alive(m: Mapping[str, Any]) -> str:
    if m["ltm_at"] is not None:
        return "LTM"
    return "alive" if m["removed"] is None else f"removed after generation {m['removed']}"


# ---------------------------------------------------------------- text

def _num(x: float) -> str:
    """A table number: 4 significant digits; rounding noise of a zero sum (|x| < 1e-12, e.g.
    the mean of centred ranks) shows as 0."""
    if not isinstance(x, (int, float)) or not math.isfinite(x):
        return "-"
    return "0" if abs(x) < 1e-12 else f"{x:.4g}"


def table(report: Report, title: str = "") -> Any:
    """The per-generation table as a :class:`rich.table.Table`."""
    from rich.table import Table
    t = Table(title=title or None)
    for col in ("gen", "actors", "games", "LTM", "births", "deaths", "to LTM", "faults",
                "trials", "f_a best", "f_a mean"):
        t.add_column(col, justify="right")
    t.add_column("per game: F(a, g) best / mean, f_g")
    for r in report.rows():
        games = "\n".join(f"{v['name']}: {_num(v['best'])} / {_num(v['mean'])}, "
                          f"f_g {_num(v['f_g'])}" for v in r["per_game"].values())
        t.add_row(*(str(r[k]) for k in ("generation", "actors", "games", "ltm", "births",
                                         "deaths", "transfers", "faults", "trials")),
                  _num(r["f_a_best"]), _num(r["f_a_mean"]), games or "-")
    return t


def lineage_text(chain: Sequence[Mapping[str, Any]]) -> str:
    """A molecule's line of descent, newest first: generation born, id, kind, name, and the
    operator and change that made each one from its parent."""
    lines = []
    head = chain[0]
    lines.append(f"{head['id']}: {head['kind']} {head['name']}, born in generation "
                 f"{head['born']}, {_alive(head)}" + (" [reflex]" if head["reflex"] else ""))
    for m in chain:
        made = f"{m['op']}: {m['change']}" if m["op"] else "innate"
        more = f" (parents {', '.join(m['parents'])})" if len(m["parents"]) > 1 else ""
        lines.append(f"  gen {m['born']:>4}  {m['id']}  {made}{more}")
    last = chain[-1]
    if last["parents"]:
        lines.append(f"  (its parent {last['parents'][0]} is not in this run)")
    return "\n".join(lines) + "\n"


def lineage_dot(report: Report) -> str:
    """The lineage graph of the surviving molecules as DOT: one rank per generation born,
    actors blue, games red, survivors filled, LTM molecules double-bordered."""
    from molc.pictures import dot_quote
    mols, edges = report.lineage()
    lines = ["digraph lineage {", "  graph [rankdir=TB, fontname=Helvetica];",
             "  node [fontname=Helvetica, fontsize=9, shape=box, style=\"rounded,filled\"];",
             "  edge [fontname=Helvetica, fontsize=7];"]
    by_gen: dict[int, list[str]] = {}
    for m in mols:
        by_gen.setdefault(m["born"], []).append(m["id"])
        alive = m["removed"] is None
        fill = ("#c6dbef" if m["kind"] == "actor" else "#fcbba1") if alive else "white"
        attrs = {"label": f"{m['name']}\n{m['id'].rsplit('-', 1)[-1][:8]}\ngen {m['born']}",
                 "fillcolor": fill, "color": "#2171b5" if m["kind"] == "actor" else "#cb181d"}
        if m["ltm_at"] is not None:
            attrs["peripheries"] = "2"
        if m["reflex"]:
            attrs["penwidth"] = "2.5"
        lines.append(f"  {dot_quote(m['id'])} [" +
                     ", ".join(f"{k}={dot_quote(v)}" for k, v in attrs.items()) + "];")
    for gen, ids in sorted(by_gen.items()):
        lines.append("  { rank=same; " + " ".join(dot_quote(i) + ";" for i in ids) + " }")
    for p, c, op in edges:
        lines.append(f"  {dot_quote(p)} -> {dot_quote(c)} [label={dot_quote(op)}];")
    return "\n".join(lines + ["}"]) + "\n"


# ---------------------------------------------------------------- plots

def _figure(panels: int, height: float = 2.4) -> tuple[Any, list[Any]]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(9, height * panels + 0.6), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = list(fig.subplots(panels, 1, squeeze=False, sharex=True)[:, 0])
    return fig, axes


def _series(report: Report, field: str) -> dict[str, dict[str, list[tuple[int, float]]]]:
    """Family name -> game id -> [(generation, value of ``field``)] (finite values only)."""
    out: dict[str, dict[str, list[tuple[int, float]]]] = {}
    for r in report.rows():
        for gid, v in r["per_game"].items():
            x = v[field]
            if isinstance(x, (int, float)) and math.isfinite(x):
                out.setdefault(v["family"], {}).setdefault(gid, []).append((r["generation"], x))
    return dict(sorted(out.items()))


def _draw_games(ax: Any, report: Report, lines: Mapping[str, Sequence[tuple[int, float]]],
                style: str = "-", label: bool = True, colours: dict[str, str] | None = None
                ) -> None:
    named = sorted(lines, key=lambda g: (-len(lines[g]), g))[:LEGEND]
    for k, (gid, pts) in enumerate(sorted(lines.items())):
        colour = colours.setdefault(gid, f"C{len(colours) % 10}") if colours is not None \
            else f"C{k % 10}"
        xs, ys = zip(*pts)
        ax.plot(xs, ys, style, color=colour, lw=1.4, marker="." if len(xs) < 30 else None,
                label=report.label(gid) if label and gid in named else None)


def _generations_axis(ax: Any) -> None:
    ax.set_xlabel("generation")
    from matplotlib.ticker import MaxNLocator
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def plot_actor_fitness(report: Report, out: Path) -> Path:
    """f_a best and mean, then per game family each game's best (solid) and mean (dashed)
    F(a, g) over generations."""
    best, mean = _series(report, "best"), _series(report, "mean")
    fams = sorted(set(best) | set(mean))
    fig, axes = _figure(1 + len(fams))
    rows = report.rows()
    gens = [r["generation"] for r in rows]
    axes[0].plot(gens, [r["f_a_best"] for r in rows], "-", color="C0", lw=1.6, label="best")
    axes[0].plot(gens, [r["f_a_mean"] for r in rows], "--", color="C0", lw=1.4, label="mean")
    axes[0].set_title("actor fitness f_a (sum over its games of commensurable scores)",
                      loc="left", fontsize=9)
    axes[0].legend(fontsize=7)
    for ax, fam in zip(axes[1:], fams):
        colours: dict[str, str] = {}
        _draw_games(ax, report, best.get(fam, {}), "-", colours=colours)
        _draw_games(ax, report, mean.get(fam, {}), "--", label=False, colours=colours)
        ax.set_title(f"F(a, g) on the games of family {fam}: best (solid), mean over actors "
                     "(dashed)", loc="left", fontsize=9)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, ncol=2)
    _generations_axis(axes[-1])
    fig.savefig(out, format="png")
    return out


def plot_game_fitness(report: Report, out: Path) -> Path:
    """f_g of each game over generations, one panel per game family."""
    fg = _series(report, "f_g")
    fig, axes = _figure(max(1, len(fg)))
    if not fg:
        axes[0].text(0.5, 0.5, "no game fitness recorded (fewer than 2 actors per game?)",
                     ha="center", va="center", transform=axes[0].transAxes)
    for ax, (fam, lines) in zip(axes, fg.items()):
        _draw_games(ax, report, lines)
        ax.set_title(f"game fitness f_g, family {fam}", loc="left", fontsize=9)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, ncol=2)
    _generations_axis(axes[-1])
    fig.savefig(out, format="png")
    return out


def plot_ltm(report: Report, out: Path) -> Path:
    """Population sizes assessed, and the LTM after each generation, by kind."""
    fig, axes = _figure(2, 2.2)
    rows, ltm = report.rows(), report.ltm_sizes()
    gens = [r["generation"] for r in rows]
    axes[0].step(gens, [r["actors"] for r in rows], where="post", color="C0", label="actors")
    axes[0].step(gens, [r["games"] for r in rows], where="post", color="C3", label="games")
    axes[0].set_title("population sizes assessed per generation", loc="left", fontsize=9)
    axes[0].legend(fontsize=7)
    axes[1].step(gens, [x["actors"] for x in ltm], where="post", color="C0", label="actors")
    axes[1].step(gens, [x["games"] for x in ltm], where="post", color="C3", label="games")
    axes[1].step(gens, [x["actors"] + x["games"] for x in ltm], where="post", color="k",
                 lw=1.8, label="all")
    axes[1].set_title("long-term memory after each generation", loc="left", fontsize=9)
    axes[1].legend(fontsize=7)
    _generations_axis(axes[-1])
    fig.savefig(out, format="png")
    return out


def plot_lineage(report: Report, out: Path) -> Path:
    """The lineage graph drawn by generation born (x) with one row per line of descent (y):
    actors blue, games red, survivors filled, LTM molecules ringed, reflexes bold."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    mols, edges = report.lineage()
    rows = _lineage_rows(mols, edges)
    height = min(40.0, max(2.5, 1.0 + 0.3 * len(set(rows.values()))))
    fig = Figure(figsize=(10, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    pos = {m["id"]: (m["born"], rows[m["id"]]) for m in mols}
    for p, c, _ in edges:
        (x0, y0), (x1, y1) = pos[p], pos[c]
        ax.plot([x0, x1], [y0, y1], "-", color="0.6", lw=0.8, zorder=1)
    for m in mols:
        x, y = pos[m["id"]]
        colour = "#2171b5" if m["kind"] == "actor" else "#cb181d"
        alive = m["removed"] is None
        ax.scatter([x], [y], s=70 if m["reflex"] else 40, zorder=3,
                   facecolors=colour if alive else "white", edgecolors=colour,
                   linewidths=2.2 if m["reflex"] else 1.0)
        if m["ltm_at"] is not None:
            ax.scatter([x], [y], s=180, zorder=2, facecolors="none", edgecolors="#238b45",
                       linewidths=1.5)
        ax.annotate(report.label(m["id"]), (x, y), xytext=(5, 2), textcoords="offset points",
                    fontsize=7, color="black" if alive else "0.5")
    ax.set_yticks([])
    ax.margins(x=0.08, y=0.15)
    ax.set_title("lineage of the surviving molecules (blue actors, red games; filled: alive; "
                 "green ring: LTM; bold: reflex)", loc="left", fontsize=9)
    _generations_axis(ax)
    fig.savefig(out, format="png")
    return out


def _lineage_rows(mols: Sequence[Mapping[str, Any]],
                  edges: Sequence[tuple[str, str, str]]) -> dict[str, int]:
    """A row per molecule: a first child stays on its parent's row, later children open new
    rows below (depth first, so a family stays together)."""
    children: dict[str, list[str]] = {}
    first_parent = {}
    for m in mols:
        if m["parents"]:
            first_parent[m["id"]] = m["parents"][0]
    ids = {m["id"] for m in mols}
    for m in mols:  # in birth order
        p = first_parent.get(m["id"])
        if p in ids:
            children.setdefault(p, []).append(m["id"])
    rows: dict[str, int] = {}
    nxt = 0
    for m in mols:
        if m["id"] in rows or first_parent.get(m["id"]) in ids:
            continue
        stack = [(m["id"], None)]
        while stack:
            mid, row = stack.pop()
            if row is None:
                row, nxt = nxt, nxt + 1
            rows[mid] = row
            kids = children.get(mid, [])
            # the first child continues this row; push it last so it is drawn first
            stack.extend((k, None) for k in reversed(kids[1:]))
            if kids:
                stack.append((kids[0], row))
    for m in mols:  # anything left (a cycle of parents would be a store bug): its own row
        if m["id"] not in rows:
            rows[m["id"]], nxt = nxt, nxt + 1
    return {k: -v for k, v in rows.items()}


def write_plots(report: Report, directory: Path) -> list[Path]:
    """Every plot as PNG in ``directory`` (made if missing) and ``lineage.dot``."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = [plot_actor_fitness(report, directory / "actor_fitness.png"),
             plot_game_fitness(report, directory / "game_fitness.png"),
             plot_ltm(report, directory / "ltm.png"),
             plot_lineage(report, directory / "lineage.png")]
    dot = directory / "lineage.dot"
    dot.write_text(lineage_dot(report), encoding="utf-8")
    return paths + [dot]


def find_molecule(store: Any, text: str) -> str:
    """The id ``text`` names: an id, a unique prefix of one, or a molecule name (the latest
    molecule with that name); KeyError with a one-line reason otherwise."""
    try:
        store.molecule(text)
        return text
    except KeyError:
        pass
    mols = store.molecules()
    hits = [m["id"] for m in mols if m["id"].startswith(text)]
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        raise KeyError(f"{text!r} is the start of {len(hits)} ids ({', '.join(hits[:3])}, ...); "
                       "give more of it")
    named = [m["id"] for m in mols if m["name"] == text]
    if named:
        return named[-1]
    raise KeyError(f"no molecule {text!r} in this run (give an id, the start of one, or a name)")
