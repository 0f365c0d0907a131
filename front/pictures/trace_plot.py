"""``molc plot``: a JSON-lines trace of ``molc run --trace`` as one panel per key over time.

The trace is read tolerantly (unknown fields and records are skipped, so a newer trace still
plots): each tick record's ``sensors`` and ``writes`` give one series per key; trials are laid
end to end on one time axis and marked. Game scores per trial come from trial records that carry
``scores`` when the trace has them, else from the games of the molecules given (the last value
of a game's fitness key in the trial, negated for ``min``: what the runtime scores).

Why: the only other way to see what the robot did is to read the JSON trace by hand.
"""
from __future__ import annotations

import fnmatch
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .errors import PictureError


#: panels drawn when no keys are asked for (the rest are listed as omitted)
DEFAULT_PANELS = 8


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
