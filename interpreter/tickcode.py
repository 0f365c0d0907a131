"""The tick loop of one trial, written as Python specialised to the compiled program.

The interpreter must cost little beside the physics it drives (a fixed-torso NAO tick is ~80 µs
of PyBullet), and a generic loop pays per atom for what never changes during a trial: which
slots an atom reads, which ports it writes, who reads them, whether it has a condition, is a
motor writer, ends the trial. So, per trial, :func:`trial_source` writes the loop as Python, one
function per actor atom (gather its inputs, test its condition, step it, check and write its
outputs, trigger the readers) and a ``run`` with the starters and the games inline, every slot,
writer id and reader a literal, conditions over floats inlined as arithmetic; it is compiled
once per distinct source, with code only for the actor atoms the trial can fire (:func:`reachable`).
This is the only engine. ``benchmarks/bench_interpreter.py`` measures it beside a plain loop over
per-atom closures (``benchmarks/closure_loop.py``): the closures cost nothing to build, but each
tick costs more (README, "What the interpreter costs").

The source is registered with :mod:`linecache` under ``<molc trial HASH>``, so a traceback
through it shows the generated lines; each atom's block starts with a comment naming the atom,
its type and its ``.mol`` position (``# m.model = forward_model  at .mol 4:3``), and so does
the line that calls its step.

The fault boundary (module doc of :mod:`.runtime`): everything an atom does in a tick (its
condition, its step, the checks of what it returned, the writes) runs inside one ``try``; any
``BaseException`` but ``KeyboardInterrupt`` goes to the Runner's ``raised``, which disables the
atom. An output that cannot be written (not a mapping, an unknown port, not a finite number or
array, wider than the width cap, a shape the body key does not take) goes to ``problem`` before
anything is written. When a tick takes longer than the step budget, the next ticks time every
step (``timed``) until a tick is under budget again, so the usual tick pays for one clock call.

What is generated is only our own code: slot numbers and writer ids are ints, ports, names and
keys enter as ``repr`` string literals, the conditions' arithmetic comes from
:func:`molc.dsl.expressions.scalar_source`, and everything else (the atoms, memory's lists, the
Runner's callbacks) is an object in the namespace of the ``exec``. The semantics are exactly
those of the module doc of :mod:`.runtime`; the per-tick flags are tick stamps
(``fired_at[i] == tick``), not lists rebuilt every tick.
"""
from __future__ import annotations

import hashlib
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


def output_ports(a: CompiledAtom) -> frozenset[str]:
    """The ports ``a`` may return: those it writes, and those its type declares (an output the
    molecule leaves unbound is dropped)."""
    return frozenset(a.out_slots) | {o.name for o in a.cls.outputs}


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


def _lines_read(k: int, slot: int) -> list[str]:
    """Input ``k`` into its local ``x{k}`` from ``slot`` (NaN while unwritten)."""
    return [f"x{k} = values[{slot}]", f"if x{k} is None:", f"    x{k} = NAN"]


def _lines_write(slot: int, wid: int, v: str, pad: str) -> list[str]:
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
                trace: bool) -> list[str]:
    """Write ``v``, the value of ``a``'s output ``port``, to slot ``s``: provenance, trace,
    motor command, and the readers it triggers."""
    lines = _lines_write(s, a.writer, "v", "")
    if trace:
        lines.append(f"writes.append([{p.memory.key_of(s)!r}, jsonable(v), {a.id!r}])")
    if a.kind != "actor":
        return lines
    motor = p.motor_slots.get(s)
    if motor is not None:
        lines += [f"motors[{motor!r}] = float(v)", f"motor_writers.add({a.id!r})"]
    for r in p.readers.get(s, ()):
        if r in starters:
            continue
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
    """``# molecule.atom = type  at .mol line:col``: the comment heading an atom's code."""
    return f"# {a.id} = {a.type_name}  at .mol {a.where}"


def _atom_block(a: CompiledAtom, p: Program, starters: set[int], trace: bool,
                pad: str) -> list[str]:
    """Fire atom ``a``, leaving in ``out`` its outputs mapping (or None), or SKIP if it did not
    fire: gather its inputs (a condition inlined over floats first reads only its own), test
    its condition, step it, check its outputs can be written, write them with their
    provenance, trigger their readers; all inside the fault boundary."""
    i = a.index
    out: list[str] = []
    names = [ci.name for ci in a.inputs]
    inline = None
    if all(len(ci.slots) == 1 for ci in a.inputs):
        # a condition inlined over floats reads its own inputs first: the others are read
        # only when it holds (a gated atom's condition fails on most ticks)
        inline = _inline_condition(a, names) if a.condition is not None else None
        first = inline[0] if inline is not None else list(range(len(a.inputs)))
        for k in first:
            out += _lines_read(k, a.inputs[k].slots[0])
        env = "{" + ", ".join(f"{name!r}: x{k}" for k, name in enumerate(names)) + "}"
    elif a.kind != "actor":  # a game's competing input: its strongest written source, in the
        for k, ci in enumerate(a.inputs):  # trial's order (ORDER{i}_{k}, the Runner's plan)
            if len(ci.slots) == 1:
                out += _lines_read(k, ci.slots[0])
            else:
                out += [f"x{k} = NAN",
                        f"for s in ORDER{i}_{k}:",
                        "    if last_writer[s] != -1:",
                        f"        x{k} = values[s]",
                        "        break"]
        env = "{" + ", ".join(f"{name!r}: x{k}" for k, name in enumerate(names)) + "}"
    else:  # an actor's competing input: drawn by strength, held per episode (Runner._inputs)
        out.append(f"env = inputs(A{i}, True)")
        env = "env"
    body: list[str] = []  # what runs when the condition holds
    if env != "env":
        body.append(f"env = {env}")
    body += ["if timing:",
             f"    out = timed(A{i}, tick, STEP{i}, env, t)",
             "else:",
             f"    out = STEP{i}(env, t)  {_where(a)}",
             "if type(out) is not dict and out is not None:",
             f"    out = mapping(A{i}, tick, out)",
             "if out and out is not SKIP:"]
    general = ["for port, v in out.items():",
               f"    if type(v) is not float or v - v != 0.0 or port not in PORTS{i}:",
               f"        bad = problem(A{i}, port, v)",
               "        if bad is not None:",
               f"            out = fault(A{i}, tick, bad)",
               "            break"]
    if a.out_slots:
        general += ["else:", "    for port, v in out.items():"]
    first = True
    for port, s in a.out_slots.items():
        general.append(f"        {'if' if first else 'elif'} port == {port!r}:")
        first = False
        general += ["            " + line for line in _port_write(a, p, port, s, starters, trace)]
    ports = output_ports(a)
    if len(ports) == 1 and len(a.out_slots) == 1 and set(a.out_slots) == ports:
        # the common case, one port and a finite float on it: no loop over the mapping
        (port, s), = a.out_slots.items()
        body += [f"    if len(out) == 1 and type(v := out.get({port!r})) is float and "
                 "v - v == 0.0:",
                 *("        " + line for line in _port_write(a, p, port, s, starters, trace)),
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
            regs = f"**REGS{i}, " if a.registers else ""
            cenv = f"{{'t': t, {regs}**{env}}}"
        call = f"COND{i}({cenv})"
        test = ["if not (c != 0.0 and c == c if type(c) is float else holds(c)):",
                "    out = SKIP"]
        if inline is None:
            out += [f"c = {call}", *test, "else:", *("    " + line for line in body)]
        else:  # the inline value is a finite float: the condition holds unless it is 0
            first, guard, lines = inline
            rest = [line for k in range(len(names)) if k not in first
                    for line in _lines_read(k, a.inputs[k].slots[0])]
            out += [f"if {guard}:", *("    " + line for line in lines),
                    "else:", *("    " + line for line in rest), f"    c = {call}",
                    "    c = 1.0 if (c != 0.0 and c == c if type(c) is float else holds(c)) "
                    "else 0.0",
                    "if c == 0.0:", "    out = SKIP",
                    "else:", *("    " + line for line in rest),
                    *("    " + line for line in body)]
    out = [_where(a), "try:", *("    " + line for line in out),
           "except BaseException as exc:",
           f"    out = raised(A{i}, tick, exc)"]
    return [pad + line for line in out]


def trial_source(p: Program, starters: list[int], sensor_slots: list[int], body_writer: int,
                 trace: bool, episodes: bool, progress: bool) -> str:
    """The source of ``run(ticks) -> (the last tick, the id of the atom that ended the trial or
    None)``: the trial's tick loop, with these starters (fired first, inline, every tick), and
    the calls for tracing, path-evolution episodes and progress only when wanted."""
    starter_set = set(starters)
    reach = reachable(p, starters) - starter_set
    lines: list[str] = []
    for i in sorted(reach):  # what the breadth-first propagation calls
        lines += [f"def f{i}(tick, t):",
                  *_atom_block(p.atoms[i], p, starter_set, trace, "    "), "    return out"]
    fire = ", ".join(f"f{a.index}" if a.index in reach else "None" for a in p.atoms)
    lines += [f"FIRE = [{fire}]",
              "def run(ticks):",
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
    for k, s in enumerate(sensor_slots):
        lines += _lines_write(s, body_writer, f"readings[{k}]", pad)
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
        lines += [f"{pad}if not disabled[{i}] and budget > 0:",
                  f"{pad}    budget -= 1",
                  *_atom_block(a, p, starter_set, trace, pad + "    "),
                  f"{pad}    if out is not SKIP:",
                  f"{pad}        acts += 1"]
        if a.ends_trial:
            lines += [f"{pad}        if out is not None:",
                      f"{pad}            end = {a.id!r}"]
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
    for g in p.games:
        for gi in g.atoms:
            ga = p.atoms[gi]
            lines += [f"{pad}if not disabled[{gi}]:",
                      *_atom_block(ga, p, starter_set, trace, pad + "    ")]
            if ga.ends_trial:
                lines += [f"{pad}    if out is not SKIP and out is not None:",
                          f"{pad}        end = {ga.id!r}"]
    pad = "        "
    lines += [f"{pad}if notify:",
              f"{pad}    mem_notify(notify)",
              f"{pad}    notify.clear()",
              f"{pad}if motors:",
              f"{pad}    body_write(motors)",
              f"{pad}    motors.clear()",
              f"{pad}body_step()"]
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
              "    return tick, end"]
    return "\n".join(lines) + "\n"


class _Codes:
    """The compiled trial loops by source, the most recent :data:`KEPT` of them, each with its
    source in :mod:`linecache` (removed with it, so evolving programs do not pile up)."""

    KEPT = 64

    def __init__(self) -> None:
        self._codes: OrderedDict[str, Any] = OrderedDict()

    def get(self, source: str) -> Any:
        code = self._codes.get(source)
        if code is not None:
            self._codes.move_to_end(source)
            return code
        name = f"<molc trial {hashlib.blake2b(source.encode(), digest_size=6).hexdigest()}>"
        code = compile(source, name, "exec")
        linecache.cache[name] = (len(source), None, source.splitlines(True), name)
        self._codes[source] = code
        while len(self._codes) > self.KEPT:
            _, old = self._codes.popitem(last=False)
            linecache.cache.pop(old.co_filename, None)
        return code


_CODES = _Codes()


def _code(source: str) -> Any:
    """The compiled trial loop of ``source`` (compiled once while it is among the recent)."""
    return _CODES.get(source)


def build_trial(p: Program, starters: list[int], sensor_slots: list[int], body_writer: int,
                state: TickState, helpers: dict[str, Any], trace: bool, episodes: bool,
                progress: bool) -> Callable[[int], tuple[int, str | None]]:
    """Compile (cached by source; the source itself kept by the program, see
    :attr:`Program.trial_sources`) and bind the tick loop of one trial. ``helpers`` gives the
    Runner's objects and callbacks: ``body``, ``read``, ``inputs``, ``raised``, ``fault``,
    ``mapping``, ``problem``, ``timed``, ``budgets``, ``holds``, ``jsonable``, ``saw``,
    ``disabled``, ``SKIP``, ``NAN``, ``MAX_ACTIVATIONS``, ``STEP_BUDGET``, ``order`` (a game
    atom's competing input -> its sources' slots in the order it reads them), and as wanted
    ``path_tick``, ``trace_tick``, ``progress``."""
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
    for a in p.atoms:  # per-atom names: a global lookup is cheaper than a subscript
        ns.update({f"A{a.index}": a, f"STEP{a.index}": a.instance.step,
                   f"COND{a.index}": a.condition, f"REGS{a.index}": dict(a.registers),
                   f"PORTS{a.index}": output_ports(a)})
    order = helpers["order"]
    for g in p.games:  # the trial's order of each competing game input's sources
        for gi in g.atoms:
            for k, ci in enumerate(p.atoms[gi].inputs):
                if len(ci.slots) > 1:
                    ns[f"ORDER{gi}_{k}"] = order(p.atoms[gi], k)
    key = (tuple(starters), p.games, tuple(sensor_slots), body_writer, trace, episodes, progress)
    source = p.trial_sources.get(key)
    if source is None:
        source = p.trial_sources[key] = trial_source(p, starters, sensor_slots, body_writer,
                                                     trace, episodes, progress)
    exec(_code(source), ns)
    return ns["run"]
