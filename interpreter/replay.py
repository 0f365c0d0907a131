"""Deferred games (module doc of :mod:`.runtime`, "Games"): games only observe, so the game
atoms no atom stepping live reads (:func:`~.tickcode.deferred_games`) do not step in the tick.
The tick loop records, once a tick, what they would read (a row); :class:`Replays` steps them
over those rows at the end of the trial, when path evolution reads a score mid-trial, or when
enough rows are in, atom by atom, every writer of a key before its readers: a whole series at
once where the atom's type batches it (``AtomType.step_series``), else row by row through the
atom's own tick code (``fire(tick, t, row)``, :mod:`.tickcode`). Inputs, outputs, faults and
learned state are those of stepping live (``tests/test_deferred_games.py``).
"""
from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from ..stdlib_atoms.contract import WIDTH_CAP, AtomType
from .compiler import LiveAtom
from .memory import saw
from .tickcode import CHUNK, ROWS_BYTES, Deferred, TickState, deferred_games, output_ports

if TYPE_CHECKING:
    from .runtime import Runner

NAN = math.nan


def _writable(vs: list[Any]) -> bool:
    """Whether every value is a finite Python float, or every one a finite float64 vector of
    one width within the cap: what a batch holds as a rule, tested in C loops (else each
    value is looked at as a step's outputs are)."""
    kinds = set(map(type, vs)) if vs else None
    if kinds == {float}:
        try:
            return math.isfinite(math.fsum(vs))
        except OverflowError:  # finite values whose exact sum overflows
            return True
    if kinds == {np.ndarray}:
        try:
            stack = np.stack(vs)
        except ValueError:  # shapes that differ
            return False
        return stack.dtype == np.float64 and stack.ndim == 2 and \
            stack.shape[1] <= WIDTH_CAP and bool(np.isfinite(stack).all())
    return False


def _write(lists: tuple[Any, ...], s: int, v: Any, wid: int, tick: int,
           notify: list[tuple[int, Any]]) -> None:
    """Store ``v`` in slot ``s`` with its provenance, as the tick code writes (:mod:`.tickcode`),
    and queue it for the key's subscribers, if any."""
    values, last_writer, last_tick, seen, subs = lists
    values[s] = v
    if last_writer[s] != wid:
        saw(seen, s, wid)
        last_writer[s] = wid
    last_tick[s] = tick
    if subs[s]:
        notify.append((s, v))


class Replays:
    """A Runner's deferred games: the plan of each trial's molecule, and the trial's rows (the
    list the tick loop appends to), replayed by calling it. It acts on the Runner's books
    (faults, budgets, the disabled atoms): the Runner is its only user."""

    def __init__(self, runner: "Runner") -> None:
        self.runner = runner
        self.plans: dict[tuple[Any, ...], Deferred] = {}
        self.plan = Deferred()
        self.rows: list[tuple[Any, ...]] = []  # the rows not yet replayed
        self.first = 0  # the tick of the first
        self.chunk = [CHUNK]  # rows that make a replay (fewer when they hold wide vectors)
        self.state = TickState()  # the trial's (its deferred atoms' functions, its namespace)
        self.active = False  # a replay under way (its faults go among the trial's by tick)
        self.ports: dict[int, frozenset[str]] = {}  # atom -> the ports it may write

    def start(self, molecule: str | None, games: tuple[Any, ...], traced: bool,
              state: TickState) -> Deferred:
        """A trial starts: its plan (none when traced: a trace is written tick by tick), no
        rows yet."""
        self.rows, self.first, self.state = [], 0, state
        self.chunk[0] = CHUNK
        self.plan = Deferred() if traced else self.plan_for(molecule, games)
        return self.plan

    def plan_for(self, molecule: str | None, games: tuple[Any, ...]) -> Deferred:
        """The trial's deferred game atoms (:func:`~.tickcode.deferred_games`), made once per
        molecule while its games' atoms stay enabled and their keys unsubscribed."""
        r = self.runner
        subs = r.mem.tick_lists()[4]
        atoms = [i for g in games for i in g.atoms]
        key = (molecule, tuple(i for i in atoms if r.disabled[i]),
               tuple(s for i in atoms for s in r.p.atoms[i].out_slots.values() if subs[s]))
        plan = self.plans.get(key)
        if plan is None:
            plan = self.plans[key] = deferred_games(r.p, games, r.disabled,
                                                    lambda s: bool(subs[s]))
        return plan

    def size_rows(self) -> None:
        """Fewer rows to a replay while the latest holds wide vectors: about
        :data:`~.tickcode.ROWS_BYTES` recorded at most (a vector per tick read by a deferred
        game is held until its replay)."""
        row = self.rows[-1]
        size = 8 * len(row) + sum(v.nbytes for v in row if type(v) is np.ndarray)
        self.chunk[0] = max(1, min(CHUNK, ROWS_BYTES // size))

    def __call__(self) -> None:
        """Step the deferred game atoms over the rows recorded since the last replay (module
        doc, "Games"), atom by atom, writers before readers (:class:`~.tickcode.Deferred`): a
        whole series at once where the atom's type batches it (``AtomType.step_series``, for
        an atom without a condition that does not read its own keys), else row by row through
        its own code, as the live loop would have called it. A series step that raises faults
        the atom at the first row's tick; one that takes more CPU than the step budget times
        its rows, at the last row's tick, with nothing of it written."""
        rows, runner = self.rows, self.runner
        if not rows:
            return
        tick0, n = self.first, len(rows)
        state, deferred = self.state, self.plan
        ns = state.namespace
        timing = ns.get("timing", False)
        values = runner.mem.tick_lists()[0]
        times: list[float] | None = None
        columns: dict[Any, Any] = {}  # the recorded columns (_batched)
        held: dict[int, list[Any]] = {}  # slot -> what it held after each row (later readers)
        # a key read by an atom before its writer in the games' order: what it held before
        lagged = set(deferred.lagged)
        start = {s: values[s] for _, s in lagged}

        def held_for(a: LiveAtom, s: int) -> list[Any]:
            """What ``a`` reads of deferred key ``s`` row by row (the tick before's, lagged)."""
            h = held[s]
            return [start[s], *h[:-1]] if (a.index, s) in lagged else h
        self.active = True
        try:
            for i in deferred.atoms:
                a = runner.p.atoms[i]
                outs = [s for s in a.out_slots.values() if s in deferred.read]
                if runner.disabled[i]:  # it writes nothing: its keys hold what they held
                    held.update((s, [values[s]] * n) for s in outs)
                    continue
                if a.condition is None and i not in deferred.self_reading and \
                        type(a.instance).step_series is not AtomType.step_series:
                    if times is None:
                        times = [row[0] for row in rows]
                    if self._batched(a, tick0, rows, times, columns, held, held_for, outs,
                                     values):
                        continue
                self._row_by_row(a, state.deferred[i], tick0, rows, held, held_for, outs,
                                 values, ns)
        finally:
            self.active = False
            ns["timing"] = timing
            rows.clear()
            self.first = tick0 + n

    def _batched(self, a: LiveAtom, tick0: int, rows: list[tuple[Any, ...]],
                 times: list[float], columns: dict[Any, Any],
                 held: dict[int, list[Any]], held_for: Callable[[LiveAtom, int], list[Any]],
                 outs: list[int], values: list[Any]) -> bool:
        """Deferred atom ``a`` over the rows by its type's ``step_series``; False if the type
        declined (nothing changed). Its outputs are checked row by row as a step's are, and a
        row that cannot be written faults the atom there (the rows before it are written)."""
        series: dict[str, list[Any]] = {}
        mine = self.plan.columns(a.index)
        if not columns:  # every recorded column (the rows transposed), once per replay
            columns.update(enumerate(zip(*rows)))
        for k, ci in enumerate(a.inputs):
            j = mine.get(k)
            if j is None:  # from the deferred atom that writes it, replayed before it
                col = [NAN if v is None else v for v in held_for(a, ci.slots[0])]
            elif j == 0:  # its strongest source written by then, recorded or deferred
                col, missing = [NAN] * len(rows), range(len(rows))
                mixed = self.plan.mixed  # (its columns are this plan's)
                order = mixed.get((a.index, k))
                if order is None:
                    order = mixed[(a.index, k)] = self.plan.sources_of(
                        self.runner._order(a, k))
                for s, c in order:
                    src, still = held_for(a, s) if c == 0 else columns[c], []
                    for r in missing:
                        v = src[r]
                        if v is None:
                            still.append(r)
                        else:
                            col[r] = v
                    missing = still
                    if not missing:
                        break
            else:  # (as a list, NaN where unwritten: made once, beside the column as recorded)
                col = columns.get(("nan", j))
                if col is None:
                    raw = columns[j]
                    col = columns[("nan", j)] = [NAN if v is None else v for v in raw] \
                        if type(None) in set(map(type, raw)) else list(raw)
            series[ci.name] = col
        n = len(rows)
        c0 = time.process_time()
        try:
            got = a.instance.step_series(series, times)
        except BaseException as exc:  # the fault boundary: KeyboardInterrupt goes on
            self.runner._raised(a, tick0, exc)
            return True
        if got is None:
            return False
        took = time.process_time() - c0
        if took > self.runner.step_budget * n:  # slower a row than a step may be: nothing written
            self.runner._fault(a, tick0 + n - 1, f"a series step of {n} rows took {took:.3g} s of "
                                          f"CPU, over the per-step budget of "
                                          f"{self.runner.step_budget:g} s a row")
            held.update((s, [values[s]] * n) for s in outs)
            return True
        ports = self.ports.get(a.index)
        if ports is None:
            ports = self.ports[a.index] = output_ports(a)
        stop, why = n, None  # the first row that cannot be written
        full: set[str] = set()  # the ports with a writable value on every row
        for port, vs in got.items():
            if port not in ports or len(vs) != n:
                stop, why = 0, (f"step_series gave {len(vs)} values on {port!r} for {n} rows"
                                if port in ports else self.runner._problem(a, port, 0.0))
                break
            if _writable(vs):  # the common case, tested in C
                full.add(port)
                continue
            for r in range(stop):
                v = vs[r]
                if v is not None and (type(v) is not float or v - v != 0.0):
                    bad = self.runner._problem(a, port, v)
                    if bad is not None:
                        stop, why = r, bad
                        break
        lists = self.runner.mem.tick_lists()
        wid = a.writer
        for port, s in a.out_slots.items():
            vs = got.get(port)
            if vs is None:
                continue
            every = stop == n and (port in full or type(None) not in set(map(type, vs)))
            last = n - 1 if every else \
                next((r for r in range(stop - 1, -1, -1) if vs[r] is not None), None)
            if s in outs:
                if every:
                    h = list(vs)
                else:
                    h, v = [], values[s]
                    for r in range(n):
                        if r < stop and vs[r] is not None:
                            v = vs[r]
                        h.append(v)
                held[s] = h
            if last is not None:
                _write(lists, s, vs[last], wid, tick0 + last, self.state.notify)
        if why is not None:
            self.runner._fault(a, tick0 + stop, why)
        for s in outs:
            held.setdefault(s, [values[s]] * n)
        return True

    def _row_by_row(self, a: LiveAtom, fire: Callable[..., Any], tick0: int,
                    rows: list[tuple[Any, ...]], held: dict[int, list[Any]],
                    held_for: Callable[[LiveAtom, int], list[Any]], outs: list[int],
                    values: list[Any], ns: dict[str, Any]) -> None:
        """Deferred atom ``a`` over the rows through its generated ``fire``: the slots it reads
        from the deferred atoms before it set, row by row, to what they held; a row whose
        call takes longer than the step budget makes the next ones time the step, as a slow
        tick does in the live loop; the memory budgets looked at every 50 rows."""
        mine = self.plan.columns(a.index)
        inner = [(s, held_for(a, s)) for k, ci in enumerate(a.inputs) if not mine.get(k)
                 for s in ci.slots if s in held]
        caps = [(s, []) for s in outs]
        disabled, i = self.runner.disabled, a.index
        clock, budget = time.perf_counter, self.runner.step_budget
        last = clock()
        for r, row in enumerate(rows):
            if not disabled[i]:
                for s, h in inner:
                    values[s] = h[r]
                fire(tick0 + r, row[0], row)
                now = clock()
                ns["timing"] = now - last > budget
                last = now
                if r % 50 == 49:
                    self.runner._grown(tick0 + r)
            for s, c in caps:
                c.append(values[s])
        for s, _ in inner:  # (a lagged key was set to its rows shifted by one)
            values[s] = held[s][-1]
        held.update(caps)
