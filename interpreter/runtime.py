"""Run trials of compiled molecules on a body (paper, "Action Selection Method" and "Actor
Molecule Fitness Assessment Loop").

Semantics chosen (where the paper leaves room):

* **Initiator**: at the start of a trial every atom is inactive; the initiator (see
  :mod:`.compiler`) picked least often so far (ties: module order) is chosen, and its actor
  molecule is the trial's molecule. The chosen initiator *and the other initiators of the same
  molecule* fire every tick (they are the molecule's sensory entry points; without them a
  molecule with several, like Fig. 6's, could not run). Each counts as activated.
* **Firing**: a non-initiator actor atom fires when triggered, i.e. one of its input sources was
  written by an atom (body writes do not trigger) this tick, or in the previous tick after the
  atom had already fired; and its ``when`` condition holds (a failing condition consumes the
  trigger). Propagation is breadth first from the initiators; every atom fires at most once per
  tick and the tick's activations are capped (``4 × number of atoms``), so a cycle circulates
  one loop per tick and never hangs a tick.
* **Competing sources**: an input with several sources takes the value of the source with the
  highest strength among those written so far (ties: source order); NaN if none was written.
* **Path evolution** (Oja's rule, reward-modulated): after each tick, for every input with
  several sources of an atom that fired, with x the one-hot vector of the source used and
  y = w·x, ``w += eta * r * y * (x - y * w)``, where r = tanh of the change this tick of the sum
  over games of their signed fitness values (negated for ``min``), i.e. the molecule's game
  score change; strengths are then clipped to >= 1e-6 and normalised to sum 1.
* **Games**: every game atom steps every tick (module order) after the actors, on memory. At the
  trial's end a game's score is its fitness key's value (negated for ``min``). It is credited to
  the actor atoms responsible for the keys the game observed: the writers of those keys seen in
  the trial, followed upstream through their inputs' writers; a body key's responsible atoms
  are the actor atoms that wrote motor commands in the trial.
* **Learning across trials**: actor atoms keep their learned state across trials (they are the
  same individuals, still learning); game atoms are reset at the start of every trial. The body
  is reset with ``seed + trial``.
* **Faults**: an atom whose step raises or emits a non-finite value is reported (molecule, atom,
  line:col) and disabled for the rest of the run; the run goes on.
"""
from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, TextIO

import numpy as np

from ..dsl.expressions import holds
from .bodies.protocol import Body
from .compiler import CompiledAtom, Program
from .memory import BODY

NAN = math.nan


@dataclass(frozen=True)
class AtomFault:
    molecule: str
    atom: str
    line: int | None
    col: int | None
    tick: int
    message: str

    def __str__(self) -> str:
        pos = f"{self.line}:{self.col}" if self.line is not None else "?:?"
        return (f"{pos}: atom `{self.atom}` of `{self.molecule}` disabled at tick {self.tick}: "
                f"{self.message}")

    def to_json(self) -> dict[str, Any]:
        return {"molecule": self.molecule, "atom": self.atom, "line": self.line, "col": self.col,
                "tick": self.tick, "message": self.message}


@dataclass
class TrialResult:
    trial: int
    initiator: str | None
    molecule: str | None
    ticks: int
    seconds: float
    ended_by: str                      # "time" or the id of the ends_trial atom
    scores: dict[str, float]           # game -> score (signed: higher is better)
    credited: dict[str, list[str]]     # game -> actor atom ids credited
    activations: int = 0

    def to_json(self) -> dict[str, Any]:
        return {"trial": self.trial, "initiator": self.initiator, "molecule": self.molecule,
                "ticks": self.ticks, "seconds": self.seconds, "ended_by": self.ended_by,
                "scores": self.scores, "credited": self.credited,
                "activations": self.activations}


def stably_approximated(scores: list[float], n_min: int = 3, rel_sem: float = 0.1,
                        n_max: int = 20) -> bool:
    """Whether a fitness estimate is stable: at least ``n_min`` finite scores and a standard
    error of the mean under ``rel_sem`` × |mean|, or anyway after ``n_max`` trials."""
    xs = [s for s in scores if math.isfinite(s)]
    if len(xs) >= n_max:
        return True
    if len(xs) < max(2, n_min):
        return False
    a = np.asarray(xs, dtype=float)
    sem = float(a.std(ddof=1) / math.sqrt(len(a)))
    return sem <= rel_sem * abs(float(a.mean()))


def _finite(v: Any) -> bool:
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return True
    try:
        return bool(np.all(np.isfinite(np.asarray(v, dtype=float))))
    except (TypeError, ValueError):
        return False


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return [float(x) for x in v.ravel()]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    return float(v)


class Runner:
    """Runs trials of a :class:`Program` on a :class:`Body`, keeping the fitness books."""

    def __init__(self, program: Program, body: Body, seed: int = 0, eta: float = 0.05,
                 max_activations: int | None = None, trace: TextIO | None = None,
                 progress: Callable[[int], None] | None = None) -> None:
        self.p = program
        self.body = body
        self.mem = program.memory
        self.seed = seed
        self.eta = eta
        self.max_activations = max_activations or 4 * max(1, len(program.atoms))
        self.trace = trace
        self.progress = progress
        self.disabled = [False] * len(program.atoms)
        self.faults: list[AtomFault] = []
        self.activation_counts = {i: 0 for i in program.initiators}
        #: (actor atom id, game) -> per-trial scores
        self.atom_scores: dict[tuple[str, str], list[float]] = {}
        self.trials: list[TrialResult] = []
        self._oja_log: list[tuple[int, int, int]] = []
        # only the sensor keys some atom reads are read from the body and written to memory
        # each tick: a NAO read of every key costs more than its physics step
        read = {s for a in program.atoms for ci in a.inputs for s in ci.slots}
        self._sensor_slots = [(k, s) for k, s in program.sensor_slots if s in read]
        self._sensor_keys = [k for k, _ in self._sensor_slots]
        self._competing = any(len(ci.slots) > 1 for a in program.atoms for ci in a.inputs)

    # ------------------------------------------------------------- public
    def run(self, trials: int, seconds: float) -> list[TrialResult]:
        return [self.run_trial(seconds) for _ in range(trials)]

    def fitness_table(self) -> dict[str, dict[str, float]]:
        """Mean trial score per actor molecule per game (trials where the molecule was
        credited)."""
        out: dict[str, dict[str, list[float]]] = {}
        for tr in self.trials:
            for game, ids in tr.credited.items():
                score = tr.scores.get(game, NAN)
                for mol in sorted({self.p.atom(i).molecule for i in ids}):
                    out.setdefault(mol, {}).setdefault(game, []).append(score)
        return {m: {g: (float(np.mean(v)) if v else NAN) for g, v in gs.items()}
                for m, gs in out.items()}

    @property
    def sensor_keys(self) -> list[str]:
        """The body keys the program reads, the only ones read from the body each tick."""
        return list(self._sensor_keys)

    def stable(self, atom_id: str, game: str, **kw: Any) -> bool:
        return stably_approximated(self.atom_scores.get((atom_id, game), []), **kw)

    # ------------------------------------------------------------- a trial
    def _fault(self, a: CompiledAtom, tick: int, message: str) -> None:
        self.disabled[a.index] = True
        s = a.node.span
        self.faults.append(AtomFault(a.molecule, a.name, s.line if s else None,
                                     s.col if s else None, tick, message))

    def _inputs(self, a: CompiledAtom, chosen: list[int] | None) -> dict[str, Any]:
        mem = self.mem
        env: dict[str, Any] = {}
        for k, ci in enumerate(a.inputs):
            slots = ci.slots
            if len(slots) == 1:
                v = mem.read_slot(slots[0])
                env[ci.name] = NAN if v is None else v
                continue
            best, best_w = -1, -1.0
            for j, s in enumerate(slots):
                if mem.slot_written(s) and ci.strengths[j] > best_w:
                    best, best_w = j, float(ci.strengths[j])
            env[ci.name] = NAN if best < 0 else mem.read_slot(slots[best])
            if chosen is not None and best >= 0:
                self._oja_log.append((a.index, k, best))
        return env

    def _fire(self, a: CompiledAtom, tick: int, t: float, writes: list | None) -> tuple[bool, Any]:
        """Step atom ``a``; returns (fired, outputs mapping or None)."""
        env = self._inputs(a, [] if a.kind == "actor" else None)
        if a.condition is not None:
            cenv = dict(a.registers)
            cenv.update(env)
            cenv.setdefault("t", t)  # the built-in name of the language
            if not holds(a.condition(cenv)):
                return False, None
        try:
            out = a.instance.step(env, t)  # run_trial holds np.errstate(all="ignore")
        except Exception as exc:  # noqa: BLE001 - a broken atom is reported, the run goes on
            self._fault(a, tick, f"step raised {type(exc).__name__}: {exc}")
            return False, None
        if out:
            for port, v in out.items():
                if not _finite(v):
                    self._fault(a, tick, f"emitted a non-finite value on `{port}`: {v!r}")
                    return False, None
        return True, out

    def run_trial(self, seconds: float) -> TrialResult:
        """One trial (see the module doc). Floating-point warnings are silenced once for the
        whole trial, not per atom: atoms must contain NaN and overflow themselves."""
        with np.errstate(all="ignore"):
            return self._run_trial(seconds)

    def _run_trial(self, seconds: float) -> TrialResult:
        p, mem, body = self.p, self.mem, self.body
        trial = len(self.trials)
        readings = body.reset(self.seed + trial)
        mem.clear()
        mem.clear_provenance()
        for gi in (i for g in p.games for i in g.atoms):
            p.atoms[gi].instance.reset()
        # the trial's initiator and its molecule
        live = [i for i in p.initiators if not self.disabled[i]]
        chosen = min(live, key=lambda i: (self.activation_counts[i], p.initiators.index(i))) \
            if live else None
        molecule = p.atoms[chosen].molecule if chosen is not None else None
        starters = [i for i in live if p.atoms[i].molecule == molecule]
        for i in starters:
            self.activation_counts[i] += 1
        ticks = int(round(seconds / p.spec.tick_seconds))
        body_w = mem.writer_id(BODY)
        commands = dict(body.commands)
        mem.write_slots(((s, commands[k]) for s, k in p.motor_slots.items() if k in commands),
                        body_w, -1)
        n_atoms = len(p.atoms)
        pending = [False] * n_atoms
        motor_writers: set[str] = set()
        last_total = self._game_total()
        ended_by = "time"
        activations = 0
        tick = 0
        sensor_slots = self._sensor_slots
        sensor_keys = self._sensor_keys
        readers = p.readers
        motor_slots = p.motor_slots
        trace = self.trace
        for tick in range(ticks):
            t = body.time
            readings = body.read(sensor_keys)
            mem.write_slots(((s, readings[k]) for k, s in sensor_slots), body_w, tick)
            writes: list | None = [] if trace is not None else None
            fired = [False] * n_atoms
            queued = [False] * n_atoms
            queue: deque[int] = deque()
            for i in starters:
                if not self.disabled[i]:
                    queue.append(i)
                    queued[i] = True
            for i in range(n_atoms):
                if pending[i] and not queued[i]:
                    queue.append(i)
                    queued[i] = True
            next_pending = [False] * n_atoms
            motors: dict[str, float] = {}
            budget = self.max_activations
            self._oja_log.clear()
            end = None
            while queue and budget > 0:
                i = queue.popleft()
                a = p.atoms[i]
                queued[i] = False
                pending[i] = False
                if fired[i] or self.disabled[i]:
                    continue
                budget -= 1
                ok, out = self._fire(a, tick, t, writes)
                if not ok:
                    continue
                fired[i] = True
                activations += 1
                if a.ends_trial and out is not None:
                    end = a.id
                if not out:
                    continue
                for port, v in out.items():
                    s = a.out_slots.get(port)
                    if s is None:
                        continue
                    mem.write_slot(s, v, a.writer, tick)
                    if writes is not None:
                        writes.append([mem.key_of(s), _jsonable(v), a.id])
                    mk = motor_slots.get(s)
                    if mk is not None:
                        motors[mk] = float(v)
                        motor_writers.add(a.id)
                    for r in readers.get(s, ()):
                        if self.disabled[r] or r in starters:
                            continue
                        if fired[r]:
                            next_pending[r] = True
                        elif not queued[r]:
                            queue.append(r)
                            queued[r] = True
            pending = next_pending
            # the games observe memory
            for g in p.games:
                for gi in g.atoms:
                    ga = p.atoms[gi]
                    if self.disabled[gi]:
                        continue
                    ok, out = self._fire(ga, tick, t, writes)
                    if not ok or not out:
                        if ok and ga.ends_trial and out is not None:
                            end = ga.id
                        continue
                    if ga.ends_trial:
                        end = ga.id
                    for port, v in out.items():
                        s = ga.out_slots.get(port)
                        if s is not None:
                            mem.write_slot(s, v, ga.writer, tick)
                            if writes is not None:
                                writes.append([mem.key_of(s), _jsonable(v), ga.id])
            if motors:
                body.write(motors)
            body.step()
            if self._competing:  # path evolution needs the game-score change of the tick
                total = self._game_total()
                if self._oja_log:
                    self._oja(total - last_total)
                last_total = total
            if trace is not None:
                sensed = {k: _jsonable(readings[k]) for k in sensor_keys}
                trace.write(json.dumps({"trial": trial, "tick": tick, "time": t,
                                        "sensors": sensed, "writes": writes}) + "\n")
            if self.progress is not None and tick % 50 == 49:
                self.progress(50)
            if end is not None:
                ended_by = end
                break
        done = tick + 1 if ticks else 0
        if self.progress is not None:
            self.progress(done % 50 if ended_by == "time" else ticks - (done - done % 50))
        scores: dict[str, float] = {}
        credited: dict[str, list[str]] = {}
        for g in p.games:
            v, w, _ = mem.slot_entry(g.fitness_slot)
            score = NAN
            if v is not None and w >= 0:
                try:
                    score = float(np.mean(v))
                except (TypeError, ValueError):
                    score = NAN
                if g.goal == "min":
                    score = -score
            scores[g.name] = score
            ids = self._responsible(g.observed, motor_writers)
            credited[g.name] = ids
            if math.isfinite(score):
                for aid in ids:
                    self.atom_scores.setdefault((aid, g.name), []).append(score)
        result = TrialResult(trial, p.atoms[chosen].id if chosen is not None else None, molecule,
                             done, round(done * p.spec.tick_seconds, 9), ended_by, scores,
                             credited, activations)
        self.trials.append(result)
        return result

    # ------------------------------------------------------------- helpers
    def _game_total(self) -> float:
        total = 0.0
        for g in self.p.games:
            v = self.mem.read_slot(g.fitness_slot)
            if v is None:
                continue
            x = float(np.mean(v))
            if math.isfinite(x):
                total += -x if g.goal == "min" else x
        return total

    def _oja(self, delta: float) -> None:
        r = math.tanh(delta)
        if r == 0.0:
            return
        for ai, k, j in self._oja_log:
            ci = self.p.atoms[ai].inputs[k]
            w = ci.strengths
            x = np.zeros_like(w)
            x[j] = 1.0
            y = float(w @ x)
            w = w + self.eta * r * y * (x - y * w)
            w = np.maximum(w, 1e-6)
            ci.strengths = w / w.sum()

    def _responsible(self, observed: list[int], motor_writers: set[str]) -> list[str]:
        p, mem = self.p, self.mem
        actor_ids = {p.atoms[i].id: i for i in p.actors}
        found: list[str] = []
        seen_slots: set[int] = set()
        stack = list(observed)
        while stack:
            s = stack.pop()
            if s in seen_slots:
                continue
            seen_slots.add(s)
            writers = motor_writers if s in p.body_slots and s not in p.motor_slots else \
                mem.slot_writers(s)
            for w in sorted(writers):
                i = actor_ids.get(w)
                if i is None or w in found:
                    continue
                found.append(w)
                for ci in p.atoms[i].inputs:
                    stack.extend(ci.slots)
        return sorted(found)


def run_trial(program: Program, body: Body, seconds: float, seed: int = 0,
              **kw: Any) -> TrialResult:
    """One trial of ``program`` on ``body`` (a fresh :class:`Runner`)."""
    return Runner(program, body, seed=seed, **kw).run_trial(seconds)
