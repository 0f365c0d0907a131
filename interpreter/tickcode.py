"""The tick loop of one trial, specialised to the compiled program: in C, or as generated Python.

The interpreter must cost little beside the physics it drives (a fixed-torso NAO tick is ~80 µs
of PyBullet), and a generic loop pays per atom for what never changes during a trial: which
slots an atom reads, which ports it writes, who reads them, whether it has a condition, is a
motor writer, ends the trial. So, per trial, either

* the C engine (``interpreter/_engine.c``, an optional extension built at install) is given the
  program as plain tables (:func:`_engine_spec`) and runs the whole trial loop, or
* :func:`trial_source` writes the same loop as Python, one function per actor atom (gather its
  inputs, test its condition, step it, check and write its outputs, trigger the readers) and a
  ``run`` with the starters and the games inline, every slot, writer id and reader a literal,
  conditions over floats inlined as arithmetic; it is compiled once per distinct source.

What is generated is only our own code: slot numbers and writer ids are ints, ports, names and
keys enter as ``repr`` string literals, the conditions' arithmetic comes from
:func:`molc.dsl.expressions.scalar_source`, and everything else (the atoms, memory's lists, the
Runner's callbacks) is an object in the namespace of the ``exec``. The semantics are exactly
those of the module doc of :mod:`.runtime`; the per-tick flags are tick stamps
(``fired_at[i] == tick``), not lists rebuilt every tick. The tests hold the two engines to the
same traces, byte for byte.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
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


def _lines_write(slot: int, wid: int, v: str, pad: str) -> list[str]:
    """Store ``v`` in ``slot`` with its provenance (as WorkingMemory.write_slot does)."""
    return [f"{pad}values[{slot}] = {v}",
            f"{pad}if last_writer[{slot}] != {wid}:",
            f"{pad}    saw(seen, {slot}, {wid})",
            f"{pad}    last_writer[{slot}] = {wid}",
            f"{pad}last_tick[{slot}] = tick",
            f"{pad}if subs[{slot}]:",
            f"{pad}    notify.append(({slot}, {v}))"]


def _inline_condition(a: CompiledAtom, names: list[str]) -> tuple[str, list[str]] | None:
    """The condition of ``a`` as inline code over its input locals (``x0``...) and ``t`` when
    those it reads hold Python floats: (the guard testing that, the lines setting ``c``), or
    None (a vector expression, or one reading a register)."""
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
    return guard, [*lines, f"c = {result}"]


def _atom_block(a: CompiledAtom, p: Program, starters: set[int], trace: bool,
                pad: str) -> list[str]:
    """Fire atom ``a``, leaving in ``out`` its outputs mapping (or None), or SKIP if it did not
    fire: gather its inputs, test its condition, step it, check every output is finite, write
    them with their provenance, trigger their readers."""
    i = a.index
    out: list[str] = []
    names = [ci.name for ci in a.inputs]
    if all(len(ci.slots) == 1 for ci in a.inputs):
        for k, ci in enumerate(a.inputs):
            out += [f"x{k} = values[{ci.slots[0]}]",
                    f"if x{k} is None:",
                    f"    x{k} = NAN"]
        env = "{" + ", ".join(f"{name!r}: x{k}" for k, name in enumerate(names)) + "}"
    else:  # a competing input: drawn by strength, held per episode (Runner._inputs)
        out.append(f"env = inputs(A{i}, {a.kind == 'actor'})")
        env = "env"
    body: list[str] = []  # what runs when the condition holds
    if env != "env":
        body.append(f"env = {env}")
    body += ["try:",
             f"    out = STEP{i}(env, t)",
             "except Exception as exc:",
             f"    raised(A{i}, tick, exc)",
             "    out = SKIP",
             "if out and out is not SKIP:",
             "    for port, v in out.items():",
             "        if not (v - v == 0.0 if type(v) is float else finite(v)):",
             f"            non_finite(A{i}, tick, port, v)",
             "            out = SKIP",
             "            break"]
    if a.out_slots:
        body += ["    else:",
                 "        for port, v in out.items():"]
    first = True
    for port, s in a.out_slots.items():
        body.append(f"            {'if' if first else 'elif'} port == {port!r}:")
        first = False
        w = "                "
        body += _lines_write(s, a.writer, "v", w)
        if trace:
            body.append(f"{w}writes.append([{p.memory.key_of(s)!r}, jsonable(v), {a.id!r}])")
        if a.kind != "actor":
            continue
        motor = p.motor_slots.get(s)
        if motor is not None:
            body += [f"{w}motors[{motor!r}] = float(v)",
                     f"{w}motor_writers.add({a.id!r})"]
        for r in p.readers.get(s, ()):
            if r in starters:
                continue
            body += [f"{w}if not disabled[{r}]:",
                     f"{w}    if fired_at[{r}] == tick:",
                     f"{w}        if pending_at[{r}] != tick + 1:",
                     f"{w}            pending_at[{r}] = tick + 1",
                     f"{w}            next_pending.append({r})",
                     f"{w}    elif queued_at[{r}] != tick:",
                     f"{w}        queue.append({r})",
                     f"{w}        queued_at[{r}] = tick"]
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
        inline = _inline_condition(a, names) if env != "env" else None
        if inline is None:
            out.append(f"c = {call}")
        else:
            guard, lines = inline
            out += [f"if {guard}:", *("    " + line for line in lines), "else:", f"    c = {call}"]
        out += ["if not (c != 0.0 and c == c if type(c) is float else holds(c)):",
                "    out = SKIP",
                "else:", *("    " + line for line in body)]
    return [pad + line for line in out]


def trial_source(p: Program, starters: list[int], sensor_slots: list[int], body_writer: int,
                 trace: bool, episodes: bool, progress: bool) -> str:
    """The source of ``run(ticks) -> (the last tick, the id of the atom that ended the trial or
    None)``: the trial's tick loop, with these starters (fired first, inline, every tick), and
    the calls for tracing, path-evolution episodes and progress only when wanted (the C
    engine's ``run`` is the same loop)."""
    starter_set = set(starters)
    lines: list[str] = []
    for a in p.atoms:  # what the breadth-first propagation calls
        if a.kind == "actor" and a.index not in starter_set:
            lines += [f"def f{a.index}(tick, t):",
                      *_atom_block(a, p, starter_set, trace, "    "), "    return out"]
    fire = ", ".join(f"f{a.index}" if a.kind == "actor" and a.index not in starter_set
                     else "None" for a in p.atoms)
    lines += [f"FIRE = [{fire}]",
              "def run(ticks):",
              "    tick = 0",
              "    end = None",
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
                  f"{pad}        activations[0] += 1"]
        if a.ends_trial:
            lines += [f"{pad}        if out is not None:",
                      f"{pad}            end = {a.id!r}"]
    lines += [f"{pad}head = 0",
              f"{pad}while head < len(queue) and budget > 0:",
              f"{pad}    i = queue[head]",
              f"{pad}    head += 1",
              f"{pad}    queued_at[i] = -1",
              f"{pad}    if fired_at[i] == tick or disabled[i]:",
              f"{pad}        continue",
              f"{pad}    budget -= 1",
              f"{pad}    out = FIRE[i](tick, t)",
              f"{pad}    if out is SKIP:",
              f"{pad}        continue",
              f"{pad}    fired_at[i] = tick",
              f"{pad}    activations[0] += 1",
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
    if progress:
        lines += [f"{pad}if tick % 50 == 49:",
                  f"{pad}    progress(50)"]
    lines += [f"{pad}if end is not None:",
              f"{pad}    break",
              "    return tick, end"]
    return "\n".join(lines) + "\n"


@lru_cache(maxsize=256)
def _code(source: str) -> Any:
    return compile(source, "<molc trial>", "exec")


def c_engine() -> Any:
    """The C engine's type, or None where the optional extension was not built."""
    try:
        from ._engine import Engine
    except ImportError:
        return None
    return Engine


def _engine_spec(p: Program, starters: list[int], sensor_slots: list[int], body_writer: int,
                 state: TickState, helpers: dict[str, Any], trace: bool) -> dict[str, Any]:
    """What the C engine is built from: memory's lists, the Runner's callbacks, and per atom
    its inputs (None: competing, gathered by ``inputs``), outputs and readers."""
    values, last_writer, last_tick, seen, subs = p.memory.tick_lists()
    starter_set = set(starters)

    def atom(a: CompiledAtom) -> dict[str, Any]:
        actor = a.kind == "actor"
        simple = all(len(ci.slots) == 1 for ci in a.inputs)
        return {"atom": a, "id": a.id, "step": a.instance.step, "cond": a.condition,
                "regs": dict(a.registers) or None, "writer": a.writer, "actor": actor,
                "ends": a.ends_trial,
                "inputs": [(ci.name, ci.slots[0]) for ci in a.inputs] if simple else None,
                "outputs": [(port, p.memory.key_of(s), s, p.motor_slots.get(s) if actor else None,
                             tuple(r for r in p.readers.get(s, ()) if r not in starter_set)
                             if actor else ()) for port, s in a.out_slots.items()]}
    return {"values": values, "last_writer": last_writer, "last_tick": last_tick, "seen": seen,
            "subs": subs, "notify": state.notify, "motors": state.motors,
            "motor_writers": state.motor_writers, "writes": state.writes if trace else None,
            "body_writer": body_writer, "sensor_slots": sensor_slots, "starters": starters,
            "games": [gi for g in p.games for gi in g.atoms], "atoms": [atom(a) for a in p.atoms],
            **{k: helpers[k] for k in ("disabled", "saw", "raised", "non_finite", "holds",
                                       "finite", "inputs", "jsonable")},
            "max_activations": helpers["MAX_ACTIVATIONS"]}


def build_trial(p: Program, starters: list[int], sensor_slots: list[int], body_writer: int,
                state: TickState, helpers: dict[str, Any], trace: bool, episodes: bool,
                progress: bool, engine: str = "auto") -> Callable[[int], tuple[int, str | None]]:
    """Compile (cached by source) and bind the tick loop of one trial. ``helpers`` gives the
    Runner's objects and callbacks: ``body``, ``read``, ``inputs``, ``raised``, ``non_finite``,
    ``holds``, ``finite``, ``jsonable``, ``saw``, ``disabled``, ``SKIP``, ``NAN``,
    ``MAX_ACTIVATIONS``, and as wanted ``path_tick``, ``trace_tick``, ``progress``.
    ``engine``: "c" (the C engine; an error if it was not built), "python" (generated code), or
    "auto" (C where built)."""
    mem = p.memory
    body = helpers["body"]
    Engine = c_engine() if engine in ("auto", "c") else None
    if engine == "c" and Engine is None:
        raise RuntimeError("the C engine (molc.interpreter._engine) was not built")
    if Engine is not None:
        core = Engine(_engine_spec(p, starters, sensor_slots, body_writer, state, helpers,
                                   trace))
        optional = [helpers["trace_tick"] if trace else None,
                    helpers["path_tick"] if episodes else None,
                    helpers["progress"] if progress else None]

        def run(ticks: int) -> tuple[int, str | None]:
            try:
                return core.run(ticks, body, helpers["read"], mem.lock, mem.notify, *optional)
            finally:
                state.activations[0] = core.activations
        return run
    values, last_writer, last_tick, seen, subs = mem.tick_lists()
    n = len(p.atoms)
    ns: dict[str, Any] = {
        "__builtins__": {"len": len, "sorted": sorted, "float": float, "type": type,
                         "range": range, "Exception": Exception},
        "lock": mem.lock, "values": values, "last_writer": last_writer, "last_tick": last_tick,
        "seen": seen, "subs": subs, "notify": state.notify, "motors": state.motors,
        "writes": state.writes, "motor_writers": state.motor_writers,
        "activations": state.activations, "mem_notify": mem.notify,
        "body_write": body.write, "body_step": body.step,
        "A": p.atoms, "ENDS": [a.ends_trial for a in p.atoms],
        "fired_at": [-1] * n, "queued_at": [-1] * n, "pending_at": [-1] * n,
        "queue": [], "pending": [], "next_pending": [], **SCALAR_HELPERS, **helpers}
    for a in p.atoms:  # per-atom names: a global lookup is cheaper than a subscript
        ns.update({f"A{a.index}": a, f"STEP{a.index}": a.instance.step,
                   f"COND{a.index}": a.condition, f"REGS{a.index}": dict(a.registers)})
    exec(_code(trial_source(p, starters, sensor_slots, body_writer, trace, episodes, progress)),
         ns)
    return ns["run"]
