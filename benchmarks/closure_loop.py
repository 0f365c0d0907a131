"""The alternative measured against molc's tick loop (generated code, ``interpreter/tickcode.py``):
the same trial loop written as a plain loop over per-atom closures, made per trial with no
``compile``. Same semantics and traces (checked while it was measured); not part of molc.
``bench_interpreter.py`` swaps it in through the Runner's private ``_build``."""
from __future__ import annotations

import time
from typing import Any, Callable

from molc.interpreter.compiler import CompiledAtom, Program
from molc.interpreter.tickcode import Deferred, TickState, output_ports


def build_trial(p: Program, starters: list[int], sensor_slots: list[int], body_writer: int,
                state: TickState, helpers: dict[str, Any], trace: bool, episodes: bool,
                progress: bool, deferred: Deferred = Deferred()
                ) -> Callable[[int], tuple[int, str | None]]:
    """The same contract as :func:`.tickcode.build_trial`, but every game steps live (a
    Runner given this loop must defer none: ``bench_interpreter`` sees to it)."""
    if deferred.atoms:
        raise ValueError("the closure loop steps every game live: defer none")
    mem = p.memory
    body = helpers["body"]
    values, last_writer, last_tick, seen, subs = mem.tick_lists()
    n = len(p.atoms)
    fired_at, queued_at, pending_at = [-1] * n, [-1] * n, [-1] * n
    queue: list[int] = []
    pending: list[int] = []
    next_pending: list[int] = []
    notify, motors, writes = state.notify, state.motors, state.writes
    motor_writers, activations = state.motor_writers, state.activations
    disabled = helpers["disabled"]
    SKIP, NAN = helpers["SKIP"], helpers["NAN"]
    raised, fault, mapping, problem = (helpers[k] for k in ("raised", "fault", "mapping",
                                                            "problem"))
    timed, holds, inputs, saw, jsonable = (helpers[k] for k in ("timed", "holds", "inputs",
                                                                "saw", "jsonable"))
    timing = [False]
    starter_set = set(starters)

    def make(a: CompiledAtom) -> Callable[[int, float], Any]:
        step = a.instance.step
        simple = all(len(ci.slots) == 1 for ci in a.inputs)
        ins = tuple((ci.name, ci.slots[0]) for ci in a.inputs)
        actor = a.kind == "actor"
        cond = a.condition
        regs = dict(a.registers)
        ports = output_ports(a)
        wid, aid = a.writer, a.id
        outs = {port: (s, p.motor_slots.get(s) if actor else None,
                       tuple(r for r in p.readers.get(s, ()) if r not in starter_set)
                       if actor else (), mem.key_of(s)) for port, s in a.out_slots.items()}

        def fire(tick: int, t: float) -> Any:
            try:
                if simple:
                    env = {}
                    for name, s in ins:
                        v = values[s]
                        env[name] = NAN if v is None else v
                else:
                    env = inputs(a, actor)
                if cond is not None:
                    c = cond({"t": t, **regs, **env})
                    if not (c != 0.0 and c == c if type(c) is float else holds(c)):
                        return SKIP
                out = timed(a, tick, step, env, t) if timing[0] else step(env, t)
                if out is None:
                    return None
                if type(out) is not dict:
                    out = mapping(a, tick, out)
                    if out is SKIP:
                        return out
                for port, v in out.items():
                    if type(v) is not float or v - v != 0.0 or port not in ports:
                        bad = problem(a, port, v)
                        if bad is not None:
                            return fault(a, tick, bad)
                for port, v in out.items():
                    w = outs.get(port)
                    if w is None:
                        continue
                    s, motor, readers, key = w
                    values[s] = v
                    if last_writer[s] != wid:
                        saw(seen, s, wid)
                        last_writer[s] = wid
                    last_tick[s] = tick
                    if subs[s]:
                        notify.append((s, v))
                    if trace:
                        writes.append([key, jsonable(v), aid])
                    if motor is not None:
                        motors[motor] = float(v)
                        motor_writers.add(aid)
                    for r in readers:
                        if not disabled[r]:
                            if fired_at[r] == tick:
                                if pending_at[r] != tick + 1:
                                    pending_at[r] = tick + 1
                                    next_pending.append(r)
                            elif queued_at[r] != tick:
                                queue.append(r)
                                queued_at[r] = tick
                return out
            except BaseException as exc:  # the fault boundary
                return raised(a, tick, exc)
        return fire

    fires = [make(a) for a in p.atoms]
    ends = [a.id if a.ends_trial else None for a in p.atoms]
    games = [gi for g in p.games for gi in g.atoms]
    read, lock, clock = helpers["read"], mem.lock, time.perf_counter
    budget_max, step_budget = helpers["MAX_ACTIVATIONS"], helpers["STEP_BUDGET"]
    body_write, body_step, mem_notify = body.write, body.step, mem.notify
    budgets = helpers["budgets"]
    path_tick = helpers["path_tick"] if episodes else None
    trace_tick = helpers["trace_tick"] if trace else None
    progress_cb = helpers["progress"] if progress else None

    def run(ticks: int) -> tuple[int, str | None]:
        tick = 0
        end = None
        last = clock()
        for tick in range(ticks):
            t = body.time
            readings = read()
            with lock:
                for k, s in enumerate(sensor_slots):
                    v = readings[k]
                    values[s] = v
                    if last_writer[s] != body_writer:
                        saw(seen, s, body_writer)
                        last_writer[s] = body_writer
                    last_tick[s] = tick
                    if subs[s]:
                        notify.append((s, v))
                queue.clear()
                if pending:
                    for i in sorted(pending):
                        queue.append(i)
                        queued_at[i] = tick
                    pending.clear()
                budget = budget_max
                for i in starters:
                    if not disabled[i] and budget > 0:
                        budget -= 1
                        out = fires[i](tick, t)
                        if out is not SKIP:
                            activations[0] += 1
                            if ends[i] is not None and out is not None:
                                end = ends[i]
                head = 0
                while head < len(queue) and budget > 0:
                    i = queue[head]
                    head += 1
                    queued_at[i] = -1
                    if fired_at[i] == tick or disabled[i]:
                        continue
                    budget -= 1
                    out = fires[i](tick, t)
                    if out is SKIP:
                        continue
                    fired_at[i] = tick
                    activations[0] += 1
                    if ends[i] is not None and out is not None:
                        end = ends[i]
                if next_pending:
                    pending.extend(next_pending)
                    next_pending.clear()
                for gi in games:  # the games observe memory
                    if not disabled[gi]:
                        out = fires[gi](tick, t)
                        if ends[gi] is not None and out is not SKIP and out is not None:
                            end = ends[gi]
            if notify:
                mem_notify(notify)
                notify.clear()
            if motors:
                body_write(motors)
                motors.clear()
            body_step()
            if path_tick is not None:
                path_tick()
            if trace_tick is not None:
                trace_tick(tick, t, readings)
                writes.clear()
            if tick % 50 == 49:
                budgets(tick)
                if progress_cb is not None:
                    progress_cb(50)
            now = clock()
            timing[0] = now - last > step_budget
            last = now
            if end is not None:
                break
        return tick, end
    return run
