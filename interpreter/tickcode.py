"""The tick loop of one trial, written as Python specialised to the compiled program.

The interpreter must cost little beside the physics it drives (a fixed-torso NAO tick is ~80 µs
of PyBullet), and a generic loop pays per atom for what never changes during a trial: which
slots an atom reads, which ports it writes, who reads them, whether it has a condition, is a
motor writer, ends the trial. So, per trial, :func:`trial_pieces` writes the loop as Python, one
function per atom the trial can fire (gather its inputs, test its condition, step it, check and
write its outputs, trigger the readers: the starters, the actor atoms they reach
(:func:`reachable`), the games' atoms) and a ``run`` that calls the starters and the games every
tick and the others through the breadth-first queue, conditions over floats inlined as
arithmetic; the game atoms the Runner defers (:class:`Deferred`) get a function of their own,
``fire(tick, t, row)``, which the Runner's replay calls over the rows the loop records for
them. This is the only engine. ``benchmarks/bench_interpreter.py`` measures it beside a
plain loop over per-atom closures (``benchmarks/closure_loop.py``): the closures cost nothing to
build, but each tick costs more (README, "What the interpreter costs").

Each function is a *piece*: a factory ``make(...)`` whose text names none of what differs
between programs (slot numbers, writer ids, atom indexes and ids, key names and ``.mol``
positions are its arguments, :class:`_Binder`), so an atom's code has the same text wherever the
atom sits in the population. A :class:`TrialCodes` compiles each text once: an evolution worker
keeps one across units and generations, and an atom that survives a generation is not compiled
again (compiling is most of what building a trial costs: ~10 µs per generated line). Binding a
trial is executing the compiled factories with its arguments.

Each piece is registered with :mod:`linecache` under ``<molc trial HASH>``, with the lines of
the program at hand, so a traceback through it shows the generated lines; each atom's code
starts with a comment naming the atom, its type and its ``.mol`` position
(``# m.model = forward_model  at .mol 4:3``), and so does the line that calls its step.

The fault boundary (module doc of :mod:`.runtime`): everything an atom does in a tick (its
condition, its step, the checks of what it returned, the writes) runs inside one ``try``; any
``BaseException`` but ``KeyboardInterrupt`` goes to the Runner's ``raised``, which disables the
atom. An output that cannot be written (not a mapping, an unknown port, not a finite number or
array, wider than the width cap, a shape the body key does not take) goes to ``problem`` before
anything is written. When a tick takes longer than the step budget, the next ticks time every
step (``timed``) until a tick is under budget again, so the usual tick pays for one clock call.

What is generated is only our own code: the generated text holds no value but its structure
(names of ports and inputs as ``repr`` string literals, motor keys, the conditions' arithmetic
from :func:`molc.dsl.expressions.scalar_source`); slot numbers, ids and everything else (the
atoms, memory's lists, the Runner's callbacks) are arguments of the factories or objects in the
namespace of the ``exec``. The semantics are exactly those of the module doc of
:mod:`.runtime`; the per-tick flags are tick stamps (``fired_at[i] == tick``), not lists
rebuilt every tick.
"""
from __future__ import annotations

import hashlib
import heapq
import linecache
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable

from ..dsl.expressions import SCALAR_HELPERS, names_used, scalar_source
from .compiler import CompiledAtom, Program


@dataclass
class TickState:
    """What the generated code and the Runner share during one trial."""
    notify: list[tuple[int, Any]] = field(default_factory=list)   # writes with subscribers
    motors: dict[str, float] = field(default_factory=dict)        # this tick's motor commands
    writes: list[list[Any]] = field(default_factory=list)         # this tick's writes (trace)
    motor_writers: set[str] = field(default_factory=set)
    activations: list[int] = field(default_factory=lambda: [0])
    #: the deferred game atoms' functions ``fire(tick, t, row)`` (:class:`Deferred`), and the
    #: namespace the trial's code runs in (its ``timing`` flag)
    deferred: dict[int, Callable[..., Any]] = field(default_factory=dict)
    namespace: dict[str, Any] = field(default_factory=dict)


def output_ports(a: CompiledAtom) -> frozenset[str]:
    """The ports ``a`` may return: those it writes, and those its type declares (an output the
    molecule leaves unbound is dropped)."""
    return frozenset(a.out_slots) | {o.name for o in a.cls.outputs}


def ports_of(p: Program, a: CompiledAtom) -> frozenset[str]:
    """:func:`output_ports` of ``a``, worked out once per program (every trial's build and
    replay asks)."""
    ports = p.derived.setdefault("output ports", {})
    got = ports.get(a.index)
    if got is None:
        got = ports[a.index] = output_ports(a)
    return got


def reachable(p: Program, starters: list[int]) -> set[int]:
    """The actor atoms a trial with these starters can fire: the starters and, transitively,
    the readers of what they write (only they get code)."""
    seen = set(starters)
    stack = list(starters)
    while stack:
        for s in p.atoms[stack.pop()].out_slots.values():
            for r in p.readers.get(s, ()):
                if r not in seen:
                    seen.add(r)
                    stack.append(r)
    return seen


#: the most rows the tick loop records before it asks for the deferred games' replay (a 2 s
#: trial's 200 are replayed at its end in one go; a long trial's memory stays bounded, and
#: the Runner asks sooner when the rows hold wide vectors: ``chunk``, :data:`ROWS_BYTES`)
CHUNK = 256
#: about the most bytes the recorded rows may hold before they are replayed
ROWS_BYTES = 32 << 20


@dataclass(frozen=True)
class Deferred:
    """The game atoms of a trial that run over recorded rows instead of live (module doc of
    :mod:`.runtime`, "Games"): nothing that steps live reads what they write, so when they step
    cannot change the trial. Each tick the loop records a row: ``t``, then the value of each of
    :attr:`sources` as the games would read it after the actors fired (a slot, or
    ``("slots", (s, ...))``: a game atom's competing input, its strongest written source among
    those slots, the trial's order of them; one column for every input that has that order);
    :attr:`reads` gives, per atom, its inputs read from the row (input k -> column).
    :attr:`atoms` are in the order they are replayed: every writer of a key before its
    readers."""
    atoms: tuple[int, ...] = ()
    sources: tuple[Any, ...] = ()
    reads: tuple[tuple[int, tuple[tuple[int, int], ...]], ...] = ()
    #: (atom, slot): a deferred key it reads that an atom after it in the games' order writes
    #: (live, it reads the value of the tick before: replayed, the writer's rows shifted by one)
    lagged: tuple[tuple[int, int], ...] = ()
    #: the slots the deferred atoms read (their writers keep what they held row by row), and
    #: the atoms that read a key of their own (stepped row by row, never as a series)
    read: frozenset[int] = frozenset()
    self_reading: frozenset[int] = frozenset()

    def __post_init__(self) -> None:  # (lookups made once: a replay asks per atom)
        object.__setattr__(self, "_columns", {gi: dict(r) for gi, r in self.reads})
        object.__setattr__(self, "_slot_columns", {s: j for j, s in enumerate(self.sources, 1)
                                                   if type(s) is int})
        #: (atom, input) -> :meth:`sources_of` its order, kept by the Runner's replays of a
        #: trial's molecule (a plan is made per molecule)
        object.__setattr__(self, "mixed", {})

    def columns(self, atom: int) -> dict[int, int]:
        """Input k -> its column in the row; 0: a competing input with deferred sources, whose
        sources are resolved row by row (:meth:`sources_of`)."""
        return self._columns.get(atom, {})  # type: ignore[attr-defined]

    def sources_of(self, order: tuple[int, ...]) -> tuple[tuple[int, int], ...]:
        """A competing input's sources in the order it prefers them, each with its column (0:
        a deferred atom's key, read from memory)."""
        column = self._slot_columns  # type: ignore[attr-defined]
        return tuple((s, column.get(s, 0)) for s in order)


def deferred_games(p: Program, games: tuple[Any, ...], disabled: list[bool],
                   subscribed: Callable[[int], bool],
                   order_of: Callable[[int, int], tuple[int, ...]]) -> Deferred:
    """The game atoms of ``games`` that can be deferred: not disabled, not ending the trial,
    writing keys that only they write, that no actor or body and no subscriber reads, and that
    no live game atom reads; reading no live game atom's key, and not their own among competing
    sources. They are replayed atom by atom, so a writer before its readers (the games' order
    among those ready); atoms that read each other in a cycle stay live, and so, then, does
    what they read or write. ``order_of(atom, k)``: the slots a game atom's competing input reads
    in the trial, in the order it prefers them (the Runner's, fixed for a trial's molecule);
    the inputs with the same order share a column of the rows, and one slot is that slot's."""
    order = [gi for g in games for gi in g.atoms]
    pos = {gi: k for k, gi in enumerate(order)}
    links = p.derived.get("slot links")  # every atom's, made once per program
    if links is None:
        links = p.derived["slot links"] = _slot_links(p)
    writers, readers, game_fed = links
    # atom -> (input, slot, the trial's game atoms writing it), for the slots they write
    fed: dict[int, list[tuple[int, int, list[int]]]] = {}
    for gi in order:
        fed[gi] = [(k, s, ws) for k, s in game_fed.get(gi, ())
                   if (ws := [w for w in writers[s] if w in pos])]
    deferred = set()
    for gi in order:
        a = p.atoms[gi]
        if disabled[gi] or a.ends_trial:
            continue
        if any(s in p.body_slots or subscribed(s) or
               any(w != gi and (w in pos or p.atoms[w].kind == "actor")
                   for w in writers[s]) or
               any(p.atoms[r].kind == "actor" for r in readers.get(s, ()))
               for s in a.out_slots.values()):
            continue
        if any(gi in ws and len(a.inputs[k].slots) > 1 for k, _, ws in fed[gi]):
            continue  # its own key among competing sources
        deferred.add(gi)

    def demote(queue: list[int]) -> None:
        """What a live game atom reads or writes keeps its game writers and readers live."""
        while queue:
            gi = queue.pop()
            touched = [r for s in p.atoms[gi].out_slots.values() for r in readers.get(s, ())]
            touched += [w for _, _, ws in fed[gi] for w in ws]
            for j in touched:
                if j in deferred:
                    deferred.discard(j)
                    queue.append(j)
    demote([gi for gi in order if gi not in deferred])
    while True:  # replayed writers first (the games' order among the ready); a cycle is live
        after = {gi: {w for _, _, ws in fed[gi] for w in ws if w != gi} for gi in deferred}
        before: dict[int, list[int]] = {}
        for r, ws in after.items():
            for w in ws:
                before.setdefault(w, []).append(r)
        ready = [pos[gi] for gi in deferred if not after[gi]]
        heapq.heapify(ready)
        atoms_: list[int] = []
        while ready:
            gi = order[heapq.heappop(ready)]
            atoms_.append(gi)
            for r in before.get(gi, ()):
                after[r].discard(gi)
                if not after[r]:
                    heapq.heappush(ready, pos[r])
        stuck = [gi for gi in order if gi in deferred and gi not in atoms_]
        if not stuck:
            break
        deferred.difference_update(stuck)
        demote(stuck)
    atoms = tuple(atoms_)
    lagged = tuple((gi, s) for gi in atoms for _, s, ws in fed[gi]
                   if any(pos[w] > pos[gi] for w in ws))
    sources: list[Any] = []
    column: dict[Any, int] = {}

    def col(src: Any) -> int:
        if src not in column:
            sources.append(src)
            column[src] = len(sources)
        return column[src]
    reads = []
    for gi in atoms:
        mine = []
        fed_by = {k for k, _, _ in fed[gi]}
        for k, ci in enumerate(p.atoms[gi].inputs):
            inner = {s for j, s, _ in fed[gi] if j == k} if k in fed_by else ()
            if not inner:  # (the strongest written of one slot: its value, None unwritten)
                slots = ci.slots if len(ci.slots) == 1 else tuple(order_of(gi, k))
                mine.append((k, col(slots[0] if len(slots) == 1 else ("slots", slots))))
            elif len(ci.slots) > 1:  # column 0: its sources' own, resolved row by row
                for s in ci.slots:
                    if s not in inner:
                        col(s)
                mine.append((k, 0))
            # (else: one source, a deferred atom's: read from memory, where it was left)
        reads.append((gi, tuple(mine)))
    read = frozenset(s for gi in atoms for ci in p.atoms[gi].inputs for s in ci.slots)
    self_reading = frozenset(gi for gi in atoms if any(gi in ws for _, _, ws in fed[gi]))
    return Deferred(atoms, tuple(sources), tuple(reads), lagged, read, self_reading)


def _slot_links(p: Program) -> tuple[dict[int, list[int]], dict[int, list[int]],
                                      dict[int, list[tuple[int, int]]]]:
    """Slot -> the atoms that write it; slot -> the atoms that read it (any source); game
    atom -> (input, slot) for each of its sources some game atom writes."""
    writers: dict[int, list[int]] = {}
    readers: dict[int, list[int]] = {}
    for a in p.atoms:
        for s in a.out_slots.values():
            writers.setdefault(s, []).append(a.index)
        for ci in a.inputs:
            for s in ci.slots:
                readers.setdefault(s, []).append(a.index)
    by_games = {s for s, ws in writers.items() if any(p.atoms[w].kind == "game" for w in ws)}
    game_fed = {a.index: [(k, s) for k, ci in enumerate(a.inputs) for s in ci.slots
                          if s in by_games] for a in p.atoms if a.kind == "game"}
    return writers, readers, game_fed


class _Binder:
    """The names a piece's text uses for what varies between programs of the same shape (slot
    numbers, writer ids, atom indexes, atom ids, key names): each distinct value of a kind
    gets the next name, and the piece's factory takes the values as its arguments. So the text
    of an atom's code is the same wherever the atom sits in the population, and is compiled
    once (:class:`TrialCodes`)."""

    def __init__(self) -> None:
        self._names: dict[tuple[str, Any], str] = {}
        self.values: list[Any] = []

    def __call__(self, kind: str, value: Any) -> str:
        name = self._names.get((kind, value))
        if name is None:
            name = self._names[(kind, value)] = f"{kind}{len(self.values)}"
            self.values.append(value)
        return name

    @property
    def names(self) -> list[str]:
        return [f"{kind}{j}" for j, (kind, _) in enumerate(self._names)]


@dataclass(frozen=True)
class _Ref:
    """A factory argument that is another piece's function (by its position in the trial)."""
    piece: int


@dataclass(frozen=True)
class Piece:
    """One compiled unit of a trial's code: ``text`` defines ``make(*args)``, which returns
    the function; ``atom`` (None for the loop) gives its ATOM, STEP, COND, REGS and PORTS;
    ``values`` the rest of its arguments (:class:`_Binder`; a :class:`_Ref` is a function of
    an earlier piece, an ``("order", atom, k)`` a game input's order of sources); ``shown``:
    the lines linecache shows for it (the text with its atom's name and ``.mol`` position),
    under ``filename`` (``<molc trial HASH>``, HASH of those lines: two atoms of one text have
    code of their own name, so a traceback shows the lines of the atom that raised)."""
    text: str
    atom: int | None
    values: tuple[Any, ...]
    shown: tuple[str, ...]

    @classmethod
    def of(cls, text: str, atom: int | None, values: tuple[Any, ...], shown: str) -> "Piece":
        return cls(text, atom, values, tuple(shown.splitlines(True)))

    @property
    def filename(self) -> str:
        digest = hashlib.blake2b("".join(self.shown).encode(), digest_size=6).hexdigest()
        return f"<molc trial {digest}>"


#: what an atom piece's comments say in the compiled text; the lines shown say who and where
_WHO = "@atom@"
_ATOM_ARGS = "ATOM, STEP, COND, REGS, PORTS"


def _lines_read(k: int, slot: str) -> list[str]:
    """Input ``k`` into its local ``x{k}`` from ``slot`` (NaN while unwritten)."""
    return [f"x{k} = values[{slot}]", f"if x{k} is None:", f"    x{k} = NAN"]


def _lines_write(slot: str, wid: str, v: str, pad: str) -> list[str]:
    """Store ``v`` in ``slot`` with its provenance (as WorkingMemory.write_slot does)."""
    return [f"{pad}values[{slot}] = {v}",
            f"{pad}if last_writer[{slot}] != {wid}:",
            f"{pad}    saw(seen, {slot}, {wid})",
            f"{pad}    last_writer[{slot}] = {wid}",
            f"{pad}last_tick[{slot}] = tick",
            f"{pad}if subs[{slot}]:",
            f"{pad}    notify.append(({slot}, {v}))"]


def _inline_condition(a: CompiledAtom, names: list[str]) -> tuple[list[int], str, list[str]] | None:
    """The condition of ``a`` as inline code over its input locals (``x0``...) and ``t`` when
    those it reads hold Python floats: (the inputs it reads, the guard testing that they are
    floats, the lines setting ``c``, a finite float), or None (a vector expression, or one
    reading a register)."""
    cond = a.node.condition
    bind = {"t": "t", **{name: f"x{k}" for k, name in enumerate(names)}}
    used = names_used(cond)
    if used & (set(a.registers) - set(names)):
        return None
    src = scalar_source(cond, bind, "c")
    if src is None:
        return None
    lines, result = src
    floats = sorted({bind[x] for x in used if x in bind})
    guard = " and ".join(f"type({v}) is float" for v in floats) or "True"
    return [k for k, name in enumerate(names) if name in used], guard, [*lines, f"c = {result}"]


def _port_write(a: CompiledAtom, p: Program, port: str, s: int, starters: set[int],
                trace: bool, b: _Binder) -> list[str]:
    """Write ``v``, the value of ``a``'s output ``port``, to slot ``s``: provenance, trace,
    motor command, and the readers it triggers."""
    lines = _lines_write(b("SL", s), b("WR", a.writer), "v", "")
    if trace:
        lines.append(f"writes.append([{b('KY', p.memory.key_of(s))}, jsonable(v), "
                     f"{b('ID', a.id)}])")
    if a.kind != "actor":
        return lines
    motor = p.motor_slots.get(s)
    if motor is not None:
        lines += [f"motors[{motor!r}] = float(v)", f"motor_writers.add({b('ID', a.id)})"]
    for r in p.readers.get(s, ()):
        if r in starters:
            continue
        r = b("AX", r)
        if a.index in starters:  # the starters fire first: no reader has fired yet this tick
            lines += [f"if not disabled[{r}] and queued_at[{r}] != tick:",
                      f"    queue.append({r})",
                      f"    queued_at[{r}] = tick"]
            continue
        lines += [f"if not disabled[{r}]:",
                  f"    if fired_at[{r}] == tick:",
                  f"        if pending_at[{r}] != tick + 1:",
                  f"            pending_at[{r}] = tick + 1",
                  f"            next_pending.append({r})",
                  f"    elif queued_at[{r}] != tick:",
                  f"        queue.append({r})",
                  f"        queued_at[{r}] = tick"]
    return lines


def _where(a: CompiledAtom) -> str:
    """``molecule.atom = type  at .mol line:col``: what an atom's comments name."""
    return f"{a.id} = {a.type_name}  at .mol {a.where}"


def _atom_block(a: CompiledAtom, p: Program, starters: set[int], trace: bool,
                b: _Binder, row: dict[int, int] | None = None) -> list[str]:
    """Fire atom ``a``, leaving in ``out`` its outputs mapping (or None), or SKIP if it did not
    fire: gather its inputs (a condition inlined over floats first reads only its own), test
    its condition, step it, check its outputs can be written, write them with their
    provenance, trigger their readers; all inside the fault boundary. A deferred game atom
    reads input k from column ``row[k]`` of the recorded ``row`` (:class:`Deferred`)."""
    out: list[str] = []
    names = [ci.name for ci in a.inputs]
    row = row or {}

    def read(k: int) -> list[str]:
        if k in row and row[k]:
            return [f"x{k} = row[{row[k]}]", f"if x{k} is None:", f"    x{k} = NAN"]
        if k in row:  # its strongest source written by now: a recorded one, or a deferred one's
            return [f"x{k} = NAN",
                    f"for s, c in {b('MX', ('mixed', a.index, k))}:",
                    "    y = row[c] if c else values[s]",
                    "    if y is not None:",
                    f"        x{k} = y",
                    "        break"]
        return _lines_read(k, b("SL", a.inputs[k].slots[0]))
    inline = None
    if all(len(ci.slots) == 1 or k in row for k, ci in enumerate(a.inputs)):
        # a condition inlined over floats reads its own inputs first: the others are read
        # only when it holds (a gated atom's condition fails on most ticks)
        inline = _inline_condition(a, names) if a.condition is not None else None
        first = inline[0] if inline is not None else list(range(len(a.inputs)))
        for k in first:
            out += read(k)
        env = "{" + ", ".join(f"{name!r}: x{k}" for k, name in enumerate(names)) + "}"
    elif a.kind != "actor":  # a game's competing input: its strongest written source, in the
        for k, ci in enumerate(a.inputs):  # trial's order (the Runner's plan)
            if len(ci.slots) == 1:
                out += _lines_read(k, b("SL", ci.slots[0]))
            else:
                out += [f"x{k} = NAN",
                        f"for s in {b('OR', ('order', a.index, k))}:",
                        "    if last_writer[s] != -1:",
                        f"        x{k} = values[s]",
                        "        break"]
        env = "{" + ", ".join(f"{name!r}: x{k}" for k, name in enumerate(names)) + "}"
    else:  # an actor's competing input: drawn by strength, held per episode (Runner._inputs)
        out.append("env = inputs(ATOM, True)")
        env = "env"
    body: list[str] = []  # what runs when the condition holds
    if env != "env":
        body.append(f"env = {env}")
    body += ["if timing:",
             "    out = timed(ATOM, tick, STEP, env, t)",
             "else:",
             f"    out = STEP(env, t)  # {_WHO}",
             "if type(out) is not dict and out is not None:",
             "    out = mapping(ATOM, tick, out)",
             "if out and out is not SKIP:"]
    general = ["for port, v in out.items():",
               "    if type(v) is not float or v - v != 0.0 or port not in PORTS:",
               "        bad = problem(ATOM, port, v)",
               "        if bad is not None:",
               "            out = fault(ATOM, tick, bad)",
               "            break"]
    if a.out_slots:
        general += ["else:", "    for port, v in out.items():"]
    first = True
    for port, s in a.out_slots.items():
        general.append(f"        {'if' if first else 'elif'} port == {port!r}:")
        first = False
        general += ["            " + line
                    for line in _port_write(a, p, port, s, starters, trace, b)]
    ports = output_ports(a)
    if len(ports) == 1 and len(a.out_slots) == 1 and set(a.out_slots) == ports:
        # the common case, one port and a finite float on it: no loop over the mapping
        (port, s), = a.out_slots.items()
        body += [f"    if len(out) == 1 and type(v := out.get({port!r})) is float and "
                 "v - v == 0.0:",
                 *("        " + line for line in _port_write(a, p, port, s, starters, trace, b)),
                 "    else:", *("        " + line for line in general)]
    else:
        body += ["    " + line for line in general]
    if a.condition is None:
        out += body
    else:
        # registers, then the inputs, over the built-in `t`; when the condition fails (the
        # common case of a gated atom) only its own environment is built
        if env != "env" and not a.registers and "t" not in names:
            cenv = env[:-1] + (", " if names else "") + "'t': t}"
        else:
            regs = "**REGS, " if a.registers else ""
            cenv = f"{{'t': t, {regs}**{env}}}"
        call = f"COND({cenv})"
        test = ["if not (c != 0.0 and c == c if type(c) is float else holds(c)):",
                "    out = SKIP"]
        if inline is None:
            out += [f"c = {call}", *test, "else:", *("    " + line for line in body)]
        else:  # the inline value is a finite float: the condition holds unless it is 0
            first, guard, lines = inline
            rest = [line for k in range(len(names)) if k not in first for line in read(k)]
            out += [f"if {guard}:", *("    " + line for line in lines),
                    "else:", *("    " + line for line in rest), f"    c = {call}",
                    "    c = 1.0 if (c != 0.0 and c == c if type(c) is float else holds(c)) "
                    "else 0.0",
                    "if c == 0.0:", "    out = SKIP",
                    "else:", *("    " + line for line in rest),
                    *("    " + line for line in body)]
    return [f"# {_WHO}", "try:", *("    " + line for line in out),
            "except BaseException as exc:",
            "    out = raised(ATOM, tick, exc)"]


def _factory(b: _Binder, first: str, inner: list[str]) -> str:
    """``def make(first, the binder's names): <inner>; return <the function>``."""
    args = ", ".join(x for x in (first, *b.names) if x)
    return "\n".join([f"def make({args}):", *("    " + line for line in inner)]) + "\n"


def _atom_piece(a: CompiledAtom, p: Program, starters: set[int], trace: bool,
                row: dict[int, int] | None = None) -> Piece:
    """The function ``fire(tick, t) -> out`` of atom ``a`` in a trial with these starters
    (a deferred game atom's: ``fire(tick, t, row)``, reading the columns ``row`` gives). Made
    once per program for all the trials it is the same in: it depends on the starters only
    through whether the atom and its readers are among them (a game atom's not at all)."""
    if a.kind == "actor":
        readers = {r for s in a.out_slots.values() for r in p.readers.get(s, ())}
        key: tuple[Any, ...] = (a.index, trace, a.index in starters,
                                frozenset(readers & starters))
    else:
        key = (a.index, trace, tuple(sorted(row.items())) if row is not None else None)
    made = p.derived.setdefault("atom pieces", {})
    piece = made.get(key)
    if piece is None:
        b = _Binder()
        block = _atom_block(a, p, starters, trace, b, row)
        head = "def fire(tick, t):" if row is None else "def fire(tick, t, row):"
        text = _factory(b, _ATOM_ARGS, [head, *("    " + line for line in block),
                                        "    return out", "return fire"])
        piece = made[key] = Piece.of(text, a.index, tuple(b.values),
                                     text.replace(_WHO, _where(a)))
    return piece


def trial_pieces(p: Program, starters: list[int], sensor_slots: list[int], body_writer: int,
                 trace: bool, episodes: bool, progress: bool,
                 deferred: Deferred = Deferred()) -> tuple[Piece, ...]:
    """The trial's tick loop as pieces (the last, ``run(ticks) -> (the last tick, the id of the
    atom that ended the trial or None)``, calls the others): with these starters (fired first,
    every tick), and the calls for tracing, path-evolution episodes and progress only when
    wanted. Before it: a function per starter, per actor atom the starters can reach
    (:func:`reachable`, what the breadth-first propagation calls through ``FIRE``) and per
    game atom (a deferred one's is called by the Runner's replay: the loop records its row,
    and asks for a replay when ``chunk[0]`` rows are in, at most :data:`CHUNK`)."""
    starter_set = set(starters)
    reach = reachable(p, starters) - starter_set
    pieces = [_atom_piece(p.atoms[i], p, starter_set, trace) for i in sorted(reach)]
    b = _Binder()
    lines = ["def run(ticks):",
             "    global timing",
             "    tick = 0",
             "    end = None",
             "    acts = 0  # the trial's activations, counted in a local",
             "    last = clock()",
             "    for tick in range(ticks):",
             "        t = body.time",
             "        readings = read()",
             "        with lock:"]
    pad = "            "
    wid = b("WR", body_writer)
    for k, s in enumerate(sensor_slots):
        lines += _lines_write(b("SL", s), wid, f"readings[{k}]", pad)
    # the queue: atoms triggered last tick after they had fired (index order), then the
    # readers of what the starters write, in the order written
    lines += [f"{pad}queue.clear()",
              f"{pad}if pending:",
              f"{pad}    for i in sorted(pending):",
              f"{pad}        queue.append(i)",
              f"{pad}        queued_at[i] = tick",
              f"{pad}    pending.clear()",
              f"{pad}budget = MAX_ACTIVATIONS"]
    for i in starters:
        a = p.atoms[i]
        fire = b("FN", _Ref(len(pieces)))
        pieces.append(_atom_piece(a, p, starter_set, trace))
        lines += [f"{pad}if not disabled[{b('AX', i)}] and budget > 0:",
                  f"{pad}    budget -= 1",
                  f"{pad}    out = {fire}(tick, t)",
                  f"{pad}    if out is not SKIP:",
                  f"{pad}        acts += 1"]
        if a.ends_trial:
            lines += [f"{pad}        if out is not None:",
                      f"{pad}            end = {b('ID', a.id)}"]
    # (iterating over the queue sees what the atoms it calls append to it)
    lines += [f"{pad}for i in queue:",
              f"{pad}    if budget <= 0:",
              f"{pad}        break",
              f"{pad}    queued_at[i] = -1",
              f"{pad}    if fired_at[i] == tick or disabled[i]:",
              f"{pad}        continue",
              f"{pad}    budget -= 1",
              f"{pad}    out = FIRE[i](tick, t)",
              f"{pad}    if out is SKIP:",
              f"{pad}        continue",
              f"{pad}    fired_at[i] = tick",
              f"{pad}    acts += 1",
              f"{pad}    if ENDS[i] and out is not None:",
              f"{pad}        end = A[i].id",
              f"{pad}if next_pending:",
              f"{pad}    pending.extend(next_pending)",
              f"{pad}    next_pending.clear()",
              f"{pad}# the games observe memory"]
    later = set(deferred.atoms)
    if later:  # the row of the deferred games: what they would read now
        cells = ["t"]
        for j, src in enumerate(deferred.sources, 1):
            if type(src) is int:
                cells.append(f"values[{b('SL', src)}]")
                continue
            lines += [f"{pad}r{j} = None",
                      f"{pad}for s in {b('OR', src)}:",
                      f"{pad}    if last_writer[s] != -1:",
                      f"{pad}        r{j} = values[s]",
                      f"{pad}        break"]
            cells.append(f"r{j}")
        lines.append(f"{pad}rows.append(({', '.join(cells)},))")
    for g in p.games:
        for gi in g.atoms:
            ga = p.atoms[gi]
            if gi in later:
                continue
            fire = b("FN", _Ref(len(pieces)))
            pieces.append(_atom_piece(ga, p, starter_set, trace))
            lines += [f"{pad}if not disabled[{b('AX', gi)}]:",
                      f"{pad}    out = {fire}(tick, t)"]
            if ga.ends_trial:
                lines += [f"{pad}    if out is not SKIP and out is not None:",
                          f"{pad}        end = {b('ID', ga.id)}"]
    pad = "        "
    lines += [f"{pad}if notify:",
              f"{pad}    mem_notify(notify)",
              f"{pad}    notify.clear()",
              f"{pad}if motors:",
              f"{pad}    body_write(motors)",
              f"{pad}    motors.clear()",
              f"{pad}body_step()"]
    if later:
        for gi in deferred.atoms:
            pieces.append(_atom_piece(p.atoms[gi], p, starter_set, trace,
                                      deferred.columns(gi)))
        lines += [f"{pad}if len(rows) >= chunk[0]:",
                  f"{pad}    replay()",
                  f"{pad}elif tick == 0:",  # the rows' size, then every 50 ticks (budgets)
                  f"{pad}    size_rows()"]
    if episodes:
        lines.append(f"{pad}path_tick()")
    if trace:
        lines += [f"{pad}trace_tick(tick, t, readings)",
                  f"{pad}writes.clear()"]
    lines += [f"{pad}if tick % 50 == 49:",  # the resource budgets, and the progress bar
              f"{pad}    budgets(tick)"]
    if progress:
        lines.append(f"{pad}    progress(50)")
    lines += [f"{pad}now = clock()",  # a slow tick: time every step of the next ones
              f"{pad}timing = now - last > STEP_BUDGET",
              f"{pad}last = now",
              f"{pad}if end is not None:",
              f"{pad}    break",
              "    activations[0] += acts",
              "    return tick, end",
              "return run"]
    text = _factory(b, "", lines)
    pieces.append(Piece.of(text, None, tuple(b.values), text))
    return tuple(pieces)


class TrialCodes:
    """Compiled pieces of trial code: each text compiled once (the most recent :attr:`kept`
    texts), and given each listing it is shown with its own file name in :mod:`linecache`
    (a copy of the code under :attr:`Piece.filename`; the most recent :attr:`kept` names, each
    removed from linecache with it, so evolving programs do not pile up). A piece's text does
    not name what it is bound to (:class:`_Binder`), so it is compiled once for every program
    it recurs in: keep one across runs (a worker of :mod:`molc.evolve.assess` keeps one
    across units and generations) to compile an atom that survives a generation once, not
    once per unit per generation."""

    def __init__(self, kept: int = 1024) -> None:
        self.kept = kept
        self._texts: OrderedDict[str, Any] = OrderedDict()
        self._names: OrderedDict[tuple[str, tuple[str, ...]], Any] = OrderedDict()
        #: how many texts were compiled, and how many pieces found compiled (benchmarks/ and
        #: the tests read them)
        self.compiled = self.found = 0

    def get(self, piece: Piece) -> Any:
        """The code of ``piece``, under its file name, with its lines in linecache."""
        key = (piece.text, piece.shown)
        code = self._names.get(key)
        if code is not None:
            self._names.move_to_end(key)
            self.found += 1
            if code.co_filename not in linecache.cache:  # (linecache.clearcache() was called)
                self._show(code.co_filename, piece)
            return code
        base = self._texts.get(piece.text)
        if base is None:
            base = self._texts[piece.text] = compile(piece.text, piece.filename, "exec")
            self.compiled += 1
            _trim(self._texts, self.kept)
        else:
            self._texts.move_to_end(piece.text)
            self.found += 1
        name = piece.filename
        code = self._names[key] = base if base.co_filename == name else _renamed(base, name)
        self._show(name, piece)
        for old in _trim(self._names, self.kept):  # (a name is its listing's: one per key)
            linecache.cache.pop(old.co_filename, None)
        return code

    @staticmethod
    def _show(name: str, piece: Piece) -> None:
        linecache.cache[name] = (len(piece.text), None, list(piece.shown), name)


def _trim(cache: OrderedDict[Any, Any], kept: int) -> list[Any]:
    """Drop the oldest entries of ``cache`` over ``kept``; what was dropped."""
    dropped = []
    while len(cache) > kept:
        dropped.append(cache.popitem(last=False)[1])
    return dropped


def _renamed(code: Any, name: str) -> Any:
    """``code`` and the code objects it defines, under the file name ``name``."""
    consts = tuple(_renamed(c, name) if isinstance(c, type(code)) else c
                   for c in code.co_consts)
    return code.replace(co_filename=name, co_consts=consts)


def build_trial(p: Program, starters: list[int], sensor_slots: list[int], body_writer: int,
                state: TickState, helpers: dict[str, Any], trace: bool, episodes: bool,
                progress: bool, deferred: Deferred = Deferred()
                ) -> Callable[[int], tuple[int, str | None]]:
    """Bind the tick loop of one trial: its pieces (:func:`trial_pieces`, written once per
    program and kept by it, see :attr:`Program.trial_sources`), compiled through
    ``helpers["codes"]`` (a :class:`TrialCodes`). ``helpers`` gives the Runner's objects and
    callbacks: ``body``, ``read``, ``inputs``, ``raised``, ``fault``, ``mapping``,
    ``problem``, ``timed``, ``budgets``, ``holds``, ``jsonable``, ``saw``, ``disabled``,
    ``SKIP``, ``NAN``, ``MAX_ACTIVATIONS``, ``STEP_BUDGET``, ``order`` (a game atom's competing
    input -> its sources' slots in the order it reads them), and as wanted ``path_tick``,
    ``trace_tick``, ``progress``; with ``deferred`` game atoms, ``rows`` (the list the loop
    records their rows in), ``replay``, ``chunk`` (a one-element list: the rows that make a
    replay) and ``size_rows``. Their functions go to ``state.deferred``."""
    mem = p.memory
    body = helpers["body"]
    values, last_writer, last_tick, seen, subs = mem.tick_lists()
    n = len(p.atoms)
    ns: dict[str, Any] = {
        "__builtins__": {"len": len, "sorted": sorted, "float": float, "type": type,
                         "range": range, "dict": dict, "BaseException": BaseException},
        "lock": mem.lock, "values": values, "last_writer": last_writer, "last_tick": last_tick,
        "seen": seen, "subs": subs, "notify": state.notify, "motors": state.motors,
        "writes": state.writes, "motor_writers": state.motor_writers,
        "activations": state.activations, "mem_notify": mem.notify,
        "body_write": body.write, "body_step": body.step, "clock": time.perf_counter,
        "timing": False, "A": p.atoms, "ENDS": [a.ends_trial for a in p.atoms],
        "fired_at": [-1] * n, "queued_at": [-1] * n, "pending_at": [-1] * n,
        "queue": [], "pending": [], "next_pending": [], **SCALAR_HELPERS, **helpers}
    key = (tuple(starters), p.games, tuple(sensor_slots), body_writer, trace, episodes, progress,
           deferred)
    pieces = p.trial_sources.get(key)
    if pieces is None:
        pieces = p.trial_sources[key] = trial_pieces(p, starters, sensor_slots, body_writer,
                                                     trace, episodes, progress, deferred)
    codes, order = helpers["codes"], helpers["order"]
    made: list[Any] = []
    fire: list[Any] = [None] * n
    for piece in pieces:
        args: list[Any] = []
        if piece.atom is not None:
            a = p.atoms[piece.atom]
            args += [a, a.instance.step, a.condition, dict(a.registers), ports_of(p, a)]
        for v in piece.values:
            if type(v) is _Ref:
                v = made[v.piece]
            elif type(v) is tuple and v[0] == "slots":  # (a deferred input's order)
                v = v[1]
            elif type(v) is tuple:  # ("order" or "mixed", game atom, input)
                v = order(p.atoms[v[1]], v[2]) if v[0] == "order" else \
                    deferred.sources_of(order(p.atoms[v[1]], v[2]))
            args.append(v)
        exec(codes.get(piece), ns)
        made.append(ns.pop("make")(*args))
        if piece.atom is not None:
            fire[piece.atom] = made[-1]
    for i in starters:  # the queue fires only the reachable non-starters
        fire[i] = None
    for g in p.games:
        for gi in g.atoms:
            fire[gi] = None
    ns["FIRE"] = fire
    state.deferred = {i: made[k] for k, piece in enumerate(pieces)
                      if (i := piece.atom) is not None and i in deferred.atoms}
    state.namespace = ns
    return made[-1]
