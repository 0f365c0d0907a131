"""Deferred games (module doc of :mod:`.runtime`, "Games"): games only observe, so the game
atoms no atom stepping live reads (:func:`~.tickcode.deferred_games`) do not step in the tick.
The tick loop records, once a tick, what they would read (a row); :class:`Replays` steps them
over those rows at the end of the trial, when path evolution reads a score mid-trial, or when
enough rows are in, atom by atom, every writer of a key before its readers: a whole series at
once where the atom's type batches it (``AtomType.step_series``), else row by row through the
atom's own tick code (``fire(tick, t, row)``, :mod:`.tickcode`). Inputs, outputs, faults and
learned state are those of stepping live (``tests/test_deferred_games.py``).

Twins: deferred atoms of a deterministic type (``AtomType.deterministic``) built alike (type,
params, registers, context, expression), in the same state and given the very same input
values (the same objects, so the same bits) would step to the same outputs and the same state:
the first of them steps and the others write its outputs as their own (:class:`Twins`). A
population that grew by duplication holds many such copies of its games.
"""
from __future__ import annotations

import math
import time
from collections import Counter
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from ..stdlib_atoms.contract import WIDTH_CAP, AtomType
from .compiler import LiveAtom
from .memory import saw
from .tickcode import CHUNK, ROWS_BYTES, Deferred, TickState, deferred_games, ports_of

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


class Twins:
    """Deferred game atoms stepped once for several (the module doc, "Twins"). A twin's own
    instance is left behind while the atom that stepped in its place stands for it; it is
    brought up to date (``set_state`` of that atom's state, its own generator kept) only when
    it must step alone or something looks at it: :meth:`touch` before anyone else uses an
    instance, :meth:`stepping` before it steps."""

    def __init__(self, atoms: list[LiveAtom]) -> None:
        self.atoms = atoms
        self.of: dict[int, int] = {}  # a twin -> the atom that stepped in its place
        self.twins: dict[int, set[int]] = {}  # that atom -> its twins
        #: an atom with twins that stepped in this replay -> its state before (theirs, until
        #: they follow it again or step alone)
        self.before: dict[int, dict[str, Any]] = {}
        self.followed: set[int] = set()  # the twins that followed again in this replay

    def follow(self, i: int, rep: int) -> None:
        """Atom ``i`` took ``rep``'s outputs as its own: it is in ``rep``'s state now."""
        old = self.of.get(i)
        if old is not None and old != rep:
            self.twins[old].discard(i)
        self.of[i] = rep
        self.twins.setdefault(rep, set()).add(i)
        self.followed.add(i)

    def stepping(self, i: int) -> None:
        """Atom ``i`` steps (alone, or for its twins): its own state first, and the state its
        twins stand for kept until they follow it again or step alone."""
        self.settle(i)
        if self.twins.get(i) and i not in self.before:
            self.before[i] = self.atoms[i].instance.get_state()

    def settle(self, i: int) -> None:
        """Twin ``i`` brought up to the state it stands for (no twin: nothing to do)."""
        rep = self.of.pop(i, None)
        if rep is None:
            return
        self.twins[rep].discard(i)
        self.followed.discard(i)
        state = self.before.get(rep)
        if state is None:
            state = self.atoms[rep].instance.get_state()
        own = self.atoms[i].instance
        # as stepping alone would have left it, sharing nothing with the other atom (a deep
        # copy passes strings and tuples of numbers on as they are, and a pickle of several
        # states tells shared objects apart): what it holds already where unchanged (an op's
        # name from its own params), a tuple of its own otherwise
        attrs, mine = dict(state["attrs"]), vars(own)
        for k, v in attrs.items():
            if type(v) in (str, tuple) and type(mine.get(k)) is type(v) and mine[k] == v:
                attrs[k] = mine[k]
            elif type(v) is tuple:
                attrs[k] = tuple(list(v))
        own.set_state({**state, "attrs": attrs, "rng": own.rng.bit_generator.state})

    def touch(self, i: int) -> None:
        """Before atom ``i``'s instance is looked at or changed outside its replay: itself and
        its twins settled."""
        self.settle(i)
        for d in list(self.twins.get(i, ())):
            self.settle(d)

    def settle_all(self) -> None:
        """Every twin brought up to date (before every atom's state is sized)."""
        for d in list(self.of):
            self.settle(d)

    def end_replay(self) -> None:
        """A replay is over: a twin that neither followed the atom it stood for again nor
        stepped alone (it was not replayed) is settled to that atom's state before."""
        for d in [d for d, r in self.of.items() if r in self.before and d not in self.followed]:
            self.settle(d)
        self.before.clear()
        self.followed.clear()

    def new_trial(self, reset: set[int]) -> None:
        """A trial starts and the atoms ``reset`` are about to be reset: the other twins are
        settled (a reset gives a twin the state it would have had anyway)."""
        for d in list(self.of):
            if d in reset:
                self.twins[self.of.pop(d)].discard(d)
            else:
                self.settle(d)


class _Pass:
    """One replay's rows and what it made of them so far: the columns (made once for all the
    atoms that read the same), what each deferred key held after each row, the twins' groups."""

    def __init__(self, rows: list[tuple[Any, ...]], tick0: int, values: list[Any],
                 lagged: set[tuple[int, int]]) -> None:
        self.rows, self.tick0, self.n, self.values = rows, tick0, len(rows), values
        self.times: list[float] | None = None
        self.columns: dict[Any, Any] = {}
        self.held: dict[int, list[Any]] = {}  # slot -> what it held after each row
        # a key read by an atom before its writer in the games' order: what it held before
        self.lagged = lagged
        self.start = {s: values[s] for _, s in lagged}
        #: twins: (token, the input values' ids) -> (the atom that stepped, its outputs, the
        #: ports writable on every row, the lists it held or None)
        self.groups: dict[Any, tuple[int, dict[str, list[Any]], set[str], Any]] = {}

    def held_for(self, a: LiveAtom, s: int) -> list[Any]:
        """What ``a`` reads of deferred key ``s`` row by row (the tick before's, lagged)."""
        h = self.held[s]
        return [self.start[s], *h[:-1]] if (a.index, s) in self.lagged else h

    def hold(self, outs: list[int]) -> None:
        """The keys ``outs`` hold what they held, every row (their atom wrote nothing)."""
        self.held.update((s, [self.values[s]] * self.n) for s in outs)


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
        self.twins = Twins(runner.p.atoms)
        #: atom -> what its state is in this trial, for the twins: how it was built while it
        #: stands as reset, then the stepping that put it where it is (no entry: never a twin)
        self.token: dict[int, Any] = {}
        self.kinds: dict[int, Any] = {}  # atom -> how it was built (None: not deterministic)
        self.alike: dict[Deferred, dict[int, Any]] = {}  # plan -> its atoms built alike, kinds
        self.replayed = 0  # replays so far (the tokens of their steps)

    def start(self, molecule: str | None, games: tuple[Any, ...], traced: bool,
              state: TickState) -> Deferred:
        """A trial starts: its plan (none when traced: a trace is written tick by tick), no
        rows yet."""
        self.rows, self.first, self.state = [], 0, state
        self.chunk[0] = CHUNK
        self.plan = Deferred() if traced else self.plan_for(molecule, games)
        # the trial's games were just reset: atoms built alike stand in the same state (an atom
        # built as no other is never a twin)
        alike = self.alike.get(self.plan)
        if alike is None:
            kinds = [(i, k) for i in self.plan.atoms if (k := self._kind(i)) is not None]
            count = Counter(k for _, k in kinds)
            alike = self.alike[self.plan] = {i: k for i, k in kinds if count[k] > 1}
        self.token = dict(alike)
        return self.plan

    def _kind(self, i: int) -> Any:
        """How atom ``i`` was built, if its type is deterministic: what two atoms in the same
        state must share to step alike (None: never a twin)."""
        if i not in self.kinds:
            a = self.runner.p.atoms[i]
            cls = type(a.instance)
            self.kinds[i] = (cls, repr(sorted(a.params.items())),
                             repr(sorted(a.registers.items())), repr(a.context),
                             a.evaluate) if cls.deterministic else None
        return self.kinds[i]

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
            plan = self.plans[key] = deferred_games(
                r.p, games, r.disabled, lambda s: bool(subs[s]),
                lambda gi, k: r._order(r.p.atoms[gi], k))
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
        state, deferred = self.state, self.plan
        ns = state.namespace
        timing = ns.get("timing", False)
        now = _Pass(rows, self.first, runner.mem.tick_lists()[0], set(deferred.lagged))
        self.active = True
        self.replayed += 1
        try:
            for i in deferred.atoms:
                a = runner.p.atoms[i]
                outs = [s for s in a.out_slots.values() if s in deferred.read]
                if runner.disabled[i]:  # it writes nothing: its keys hold what they held
                    now.hold(outs)
                    continue
                if a.condition is None and i not in deferred.self_reading and \
                        type(a.instance).step_series is not AtomType.step_series:
                    if self._batched(a, now, outs):
                        continue
                self.token.pop(i, None)
                self.twins.stepping(i)
                self._row_by_row(a, state.deferred[i], now, outs, ns)
        finally:
            self.active = False
            self.twins.end_replay()
            ns["timing"] = timing
            rows.clear()
            self.first = now.tick0 + now.n

    def _batched(self, a: LiveAtom, now: _Pass, outs: list[int]) -> bool:
        """Deferred atom ``a`` over the rows by its type's ``step_series``; False if the type
        declined (nothing changed). Its outputs are checked row by row as a step's are, and a
        row that cannot be written faults the atom there (the rows before it are written). A
        twin of an atom that stepped cleanly in this replay (same token, the same input
        values) writes that atom's outputs instead of stepping (``now.groups``)."""
        series = self._series(a, now)
        n, i, tick0 = now.n, a.index, now.tick0
        token = self.token.get(i)
        key = None
        if token is not None:
            key = (token, tuple((k, tuple(map(id, v))) for k, v in series.items()))
            group = now.groups.get(key)
            if group is not None:
                rep, got, full, kept = group
                self.twins.follow(i, rep)
                self.token[i] = self.token[rep]
                self._put(a, got, now, n, None, full, outs, kept)  # (kept: the lists it held)
                return True
        self.twins.stepping(i)
        if now.times is None:
            now.times = [row[0] for row in now.rows]
        c0 = time.process_time()
        try:
            got = a.instance.step_series(series, now.times)
        except BaseException as exc:  # the fault boundary: KeyboardInterrupt goes on
            self.token.pop(i, None)
            self.runner._raised(a, tick0, exc)
            now.hold(outs)  # its keys hold what they held
            return True
        if got is None:
            return False
        took = time.process_time() - c0
        self.token.pop(i, None)  # (stepped: a twin again only if cleanly, below)
        if took > self.runner.step_budget * n:  # slower a row than a step may be: nothing written
            self.runner._fault(a, tick0 + n - 1, f"a series step of {n} rows took {took:.3g} s of "
                                          f"CPU, over the per-step budget of "
                                          f"{self.runner.step_budget:g} s a row")
            now.hold(outs)
            return True
        ports = ports_of(self.runner.p, a)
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
        kept = self._put(a, got, now, stop, why, full, outs)
        if key is not None and why is None:
            self.token[i] = (i, self.replayed)
            now.groups[key] = (i, got, full, kept)
        return True

    def _series(self, a: LiveAtom, now: _Pass) -> dict[str, list[Any]]:
        """Deferred atom ``a``'s inputs over the rows, a list each (NaN where unwritten), each
        made once per replay (``now.columns``) for all the atoms that read the same."""
        series: dict[str, list[Any]] = {}
        mine = self.plan.columns(a.index)
        columns, n = now.columns, now.n
        if not columns:  # every recorded column (the rows transposed), once per replay
            columns.update(enumerate(zip(*now.rows)))
        for k, ci in enumerate(a.inputs):
            j = mine.get(k)
            if j is None:  # from the deferred atom that writes it, replayed before it (once
                h = now.held_for(a, ci.slots[0])  # per list: twins hold the same lists)
                col = columns.get(("held", id(h)))
                if col is None:
                    col = columns[("held", id(h))] = [NAN if v is None else v for v in h]
                    columns[("kept", id(h))] = h  # (alive while its id is a key)
            elif j == 0:  # its strongest source written by then, recorded or deferred
                mixed = self.plan.mixed  # (its columns are this plan's)
                order = mixed.get((a.index, k))
                if order is None:
                    order = mixed[(a.index, k)] = self.plan.sources_of(
                        self.runner._order(a, k))
                # (the same for every input with that order and its deferred sources as lagged)
                same = ("mixed", order,
                        tuple((a.index, s) in now.lagged for s, c in order if not c))
                col = columns.get(same)
                if col is None:
                    col = columns[same] = [NAN] * n
                    missing = range(n)
                    for s, c in order:
                        src, still = now.held_for(a, s) if c == 0 else columns[c], []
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
        return series

    def _put(self, a: LiveAtom, got: dict[str, list[Any]], now: _Pass, stop: int,
             why: str | None, full: set[str], outs: list[int],
             shared: dict[str, list[Any]] | None = None) -> dict[str, list[Any]] | None:
        """Write a series step's outputs as ``a``'s: the rows before ``stop`` (``full``: the
        ports writable on every row), each key's last value with its provenance, and what the
        keys later deferred atoms read held after each row; ``why`` faults ``a`` at ``stop``.
        Returns, when every port wrote every row, what each held (for twins, which hold the
        same lists: ``shared``)."""
        lists = self.runner.mem.tick_lists()
        n, values, wid = now.n, now.values, a.writer
        kept: dict[str, list[Any]] | None = {}
        for port, s in a.out_slots.items():
            vs = got.get(port)
            if vs is None:
                continue
            every = stop == n and (port in full or type(None) not in set(map(type, vs)))
            last = n - 1 if every else \
                next((r for r in range(stop - 1, -1, -1) if vs[r] is not None), None)
            if every and kept is not None:
                kept[port] = list(vs) if shared is None else shared[port]
            else:
                kept = None
            if s in outs:
                if every:
                    h = list(vs) if kept is None else kept[port]
                else:
                    h, v = [], values[s]
                    for r in range(n):
                        if r < stop and vs[r] is not None:
                            v = vs[r]
                        h.append(v)
                now.held[s] = h
            if last is not None:
                _write(lists, s, vs[last], wid, now.tick0 + last, self.state.notify)
        if why is not None:
            self.runner._fault(a, now.tick0 + stop, why)
        now.hold([s for s in outs if s not in now.held])
        return kept

    def _row_by_row(self, a: LiveAtom, fire: Callable[..., Any], now: _Pass, outs: list[int],
                    ns: dict[str, Any]) -> None:
        """Deferred atom ``a`` over the rows through its generated ``fire``: the slots it reads
        from the deferred atoms before it set, row by row, to what they held; a row whose
        call takes longer than the step budget makes the next ones time the step, as a slow
        tick does in the live loop; the memory budgets looked at every 50 rows."""
        mine = self.plan.columns(a.index)
        held, values, tick0 = now.held, now.values, now.tick0
        inner = [(s, now.held_for(a, s)) for k, ci in enumerate(a.inputs) if not mine.get(k)
                 for s in ci.slots if s in held]
        caps = [(s, []) for s in outs]
        disabled, i = self.runner.disabled, a.index
        clock, budget = time.perf_counter, self.runner.step_budget
        last = clock()
        for r, row in enumerate(now.rows):
            if not disabled[i]:
                for s, h in inner:
                    values[s] = h[r]
                fire(tick0 + r, row[0], row)
                t = clock()
                ns["timing"] = t - last > budget
                last = t
                if r % 50 == 49:
                    self.runner._grown(tick0 + r)
            for s, c in caps:
                c.append(values[s])
        for s, _ in inner:  # (a lagged key was set to its rows shifted by one)
            values[s] = held[s][-1]
        held.update(caps)
