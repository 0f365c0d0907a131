"""The tick loop of one trial, generated as Python source from the compiled program.

The interpreter must cost little beside the physics it drives (a fixed-torso NAO tick is ~80 µs
of PyBullet), and a generic loop pays per atom for what never changes during a trial: which
slots an atom reads, which ports it writes, who reads them, whether it has a condition, is a
motor writer, ends the trial. So the Runner writes, per trial, one function per atom (``f3``:
gather its inputs, test its condition, step it, check and write its outputs, trigger the
readers) and one ``tick`` function (write the sensor readings, propagate activation breadth
first, step the games), with every slot, writer id and reader as a literal, and compiles them.

What is generated is only our own code: slot numbers and writer ids are ints, ports, names
and keys enter as ``repr`` string literals, and everything else (the atoms, their compiled
conditions, memory's lists) is an object in the namespace of the ``exec``; nothing of a
molecule's text is compiled. The semantics are exactly those of the module doc of
:mod:`.runtime` (its tests and the byte-for-byte trace comparisons hold them); the per-tick
flags are tick stamps (``fired_at[i] == tick``) rather than lists rebuilt every tick.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Callable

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


def _atom_source(a: CompiledAtom, p: Program, starters: set[int], trace: bool) -> list[str]:
    i = a.index
    out = [f"def f{i}(tick, t):"]
    names = [ci.name for ci in a.inputs]
    if all(len(ci.slots) == 1 for ci in a.inputs):
        for k, ci in enumerate(a.inputs):
            out += [f"    x{k} = values[{ci.slots[0]}]",
                    f"    if x{k} is None:",
                    f"        x{k} = NAN"]
        env = "{" + ", ".join(f"{name!r}: x{k}" for k, name in enumerate(names)) + "}"
    else:  # a competing input: drawn by strength, held per episode (Runner._inputs)
        out.append(f"    env = inputs(A{i}, {a.kind == 'actor'})")
        env = "env"
    if a.condition is not None:
        # registers, then the inputs, over the built-in `t`; when the condition fails (the
        # common case of a gated atom) only its own environment is built
        if env != "env" and not a.registers and "t" not in names:
            cenv = env[:-1] + (", " if names else "") + "'t': t}"
        else:
            regs = f"**REGS{i}, " if a.registers else ""
            cenv = f"{{'t': t, {regs}**{env}}}"
        out += [f"    c = COND{i}({cenv})",
                "    if not (c != 0.0 and c == c if type(c) is float else holds(c)):",
                "        return SKIP"]
    if env != "env":
        out.append(f"    env = {env}")
    out += ["    try:",
            f"        out = STEP{i}(env, t)",
            "    except Exception as exc:",
            f"        raised(A{i}, tick, exc)",
            "        return SKIP",
            "    if not out:",
            "        return out",
            "    for port, v in out.items():",
            "        if not (v - v == 0.0 if type(v) is float else finite(v)):",
            f"            non_finite(A{i}, tick, port, v)",
            "            return SKIP"]
    if a.out_slots:
        out.append("    for port, v in out.items():")
    first = True
    for port, s in a.out_slots.items():
        out.append(f"        {'if' if first else 'elif'} port == {port!r}:")
        first = False
        out += _lines_write(s, a.writer, "v", "            ")
        if trace:
            out.append(f"            writes.append([{p.memory.key_of(s)!r}, jsonable(v), "
                       f"{a.id!r}])")
        if a.kind != "actor":
            continue
        motor = p.motor_slots.get(s)
        if motor is not None:
            out += [f"            motors[{motor!r}] = float(v)",
                    f"            motor_writers.add({a.id!r})"]
        for r in p.readers.get(s, ()):
            if r in starters:
                continue
            out += [f"            if not disabled[{r}]:",
                    f"                if fired_at[{r}] == tick:",
                    f"                    if pending_at[{r}] != tick + 1:",
                    f"                        pending_at[{r}] = tick + 1",
                    f"                        next_pending.append({r})",
                    f"                elif queued_at[{r}] != tick:",
                    f"                    queue.append({r})",
                    f"                    queued_at[{r}] = tick"]
    out.append("    return out")
    return out


def tick_source(p: Program, starters: list[int], sensor_slots: list[int], body_writer: int,
                trace: bool) -> str:
    """The source of ``tick(tick, t, readings) -> the id of the atom ending the trial, or
    None`` and of its per-atom functions, for one trial with these starters."""
    starter_set = set(starters)
    lines: list[str] = []
    for a in p.atoms:
        lines += _atom_source(a, p, starter_set, trace)
    lines += ["def tick(tick, t, readings):",
              "    end = None",
              "    with lock:"]
    for k, s in enumerate(sensor_slots):
        lines += _lines_write(s, body_writer, f"readings[{k}]", "        ")
    lines += ["        queue.clear()"]
    for i in starters:
        lines += [f"        if not disabled[{i}]:",
                  f"            queue.append({i})",
                  f"            queued_at[{i}] = tick"]
    lines += ["        if pending:",  # triggered last tick after they had fired: index order
              "            for i in sorted(pending):",
              "                if queued_at[i] != tick:",
              "                    queue.append(i)",
              "                    queued_at[i] = tick",
              "            pending.clear()",
              "        head = 0",
              "        budget = MAX_ACTIVATIONS",
              "        while head < len(queue) and budget > 0:",
              "            i = queue[head]",
              "            head += 1",
              "            queued_at[i] = -1",
              "            if fired_at[i] == tick or disabled[i]:",
              "                continue",
              "            budget -= 1",
              "            out = FIRE[i](tick, t)",
              "            if out is SKIP:",
              "                continue",
              "            fired_at[i] = tick",
              "            activations[0] += 1",
              "            if ENDS[i] and out is not None:",
              "                end = A[i].id",
              "        pending.extend(next_pending)",
              "        next_pending.clear()",
              "        # the games observe memory"]
    for g in p.games:
        for gi in g.atoms:
            ga = p.atoms[gi]
            lines += [f"        if not disabled[{gi}]:",
                      f"            out = f{gi}(tick, t)"]
            if ga.ends_trial:
                lines += ["            if out is not SKIP and out is not None:",
                          f"                end = {ga.id!r}"]
    lines.append("    return end")
    return "\n".join(lines) + "\n"


@lru_cache(maxsize=256)
def _code(source: str) -> Any:
    return compile(source, "<molc tick>", "exec")


def build_tick(p: Program, starters: list[int], sensor_slots: list[int], body_writer: int,
               state: TickState, helpers: dict[str, Any], trace: bool
               ) -> Callable[[int, float, list[Any]], str | None]:
    """Compile (cached by source) and bind the tick function of one trial. ``helpers`` gives
    the Runner's callbacks: ``inputs``, ``raised``, ``non_finite``, ``holds``, ``finite``,
    ``jsonable``, ``saw``, ``disabled``, ``SKIP``, ``NAN``, ``MAX_ACTIVATIONS``."""
    mem = p.memory
    values, last_writer, last_tick, seen, subs = mem.tick_lists()
    n = len(p.atoms)
    ns: dict[str, Any] = {
        "__builtins__": {"len": len, "sorted": sorted, "float": float, "type": type,
                         "Exception": Exception},
        "lock": mem.lock, "values": values, "last_writer": last_writer, "last_tick": last_tick,
        "seen": seen, "subs": subs, "notify": state.notify, "motors": state.motors,
        "writes": state.writes, "motor_writers": state.motor_writers,
        "activations": state.activations,
        "A": p.atoms, "ENDS": [a.ends_trial for a in p.atoms],
        "fired_at": [-1] * n, "queued_at": [-1] * n, "pending_at": [-1] * n,
        "queue": [], "pending": [], "next_pending": [], **helpers}
    for a in p.atoms:  # per-atom names: a global lookup is cheaper than a subscript
        ns.update({f"A{a.index}": a, f"STEP{a.index}": a.instance.step,
                   f"COND{a.index}": a.condition, f"REGS{a.index}": dict(a.registers)})
    exec(_code(tick_source(p, starters, sensor_slots, body_writer, trace)), ns)
    ns["FIRE"] = [ns[f"f{i}"] for i in range(n)]
    return ns["tick"]
