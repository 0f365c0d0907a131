"""Run trials of compiled molecules on a body (paper, "Action Selection Method" and "Actor
Molecule Fitness Assessment Loop").

Semantics chosen (where the paper leaves room):

* **Initiator**: at the start of a trial every atom is inactive; the initiator (see
  :mod:`.compiler`) picked least often so far (ties: module order) is chosen, and its actor
  molecule is the trial's molecule. The chosen initiator *and the other initiators of the same
  molecule* fire every tick (they are the molecule's sensory entry points; without them a
  molecule with several, like Fig. 6's, could not run). Each counts as activated. The
  Runner's ``initiators`` (molecule names; None: all) limits which molecules' initiators may
  be chosen: evolution's units of work start trials only from their own molecules.
* **Firing**: a non-initiator actor atom fires when triggered, i.e. one of its input sources was
  written by an atom (body writes do not trigger) this tick, or in the previous tick after the
  atom had already fired; and its ``when`` condition holds (a failing condition consumes the
  trigger). Propagation is breadth first from the initiators; every atom fires at most once per
  tick and the tick's activations are capped (``4 × number of atoms``), so a cycle circulates
  one loop per tick and never hangs a tick.
* **Competing sources** (paper, "Replication and Mutation of Actor Atoms": the routes of a
  bypass "compete for control"): an actor atom's input with several sources reads *one* of
  them, chosen at random with probability proportional to its strength among the sources
  written so far (the Runner's own generator, seeded from ``seed``: same seed, same choices),
  and holds that choice for an *episode* of ``episode`` ticks (or until the trial ends), so
  that each route acts long enough to show what it does; NaN while no source was written.
  Game atoms read their strongest written source (ties: source order) and do not learn.
* **Path evolution** (Oja's rule, reward-modulated; Fernando, Vasas et al. 2011): at the end of
  an episode in which the atom fired, the reward R "obtained by the downstream atom" is the
  change over the episode of the sum of the signed fitness values (negated for ``min``; games
  whose fitness was not yet written at the episode's start are left out) of the games that
  observe the atom's molecule (:mod:`.compiler`, "Observers"; not every game of the program:
  in a population a route is not rewarded by unrelated games), i.e. how much the molecule's
  game score improved while that route was in control. With a running
  baseline b and scale s per input (exponential means, rate 0.2, of R and of |R - b|: the
  reward is centred and scale-free whatever the game's units), r = tanh((R - b) / s), x the
  one-hot vector of the route used and y = w·x: ``w += eta * r * y * (x - y * w)``; strengths
  are then clipped to >= ``min_strength`` (a weak route is still tried now and then) and
  normalised to sum 1 (``eta`` 0: path evolution off, the strengths stay as written, a route
  of strength 0 is never drawn). :meth:`Runner.strengths` reads them; :attr:`Runner.path_episodes`
  records every episode (trial, atom, input, source key, ticks, R).
* **Games**: the games that can observe the trial's molecule (:mod:`.compiler`, "Observers":
  static reachability from its writes over the key graph, body keys counted) step every tick
  (module order) after the actors, on memory; the others cannot see anything written in the
  trial, do not step, and are left out of the trial's scores and credits, so a trial costs
  what its molecule and its games cost, not what the whole population does.
  **Deferred games**: games only observe, so a game atom whose keys nothing stepping live reads
  (no actor atom, no game atom that steps live, no subscriber; it does not end the trial; it
  writes no body key and no key another atom writes) steps over recorded rows instead of in
  the tick (:func:`~.tickcode.deferred_games`): each tick the loop records what such atoms
  would read after the actors fired, and they step over those rows at the end of the trial,
  when path evolution reads a score mid-trial, or every :data:`~.tickcode.CHUNK` rows (fewer
  when the rows hold wide vectors: :data:`~.tickcode.ROWS_BYTES`) (:mod:`.replay`), atom by
  atom, every writer of a key before its readers (a key read
  before its writer in the games' order is read, as live, as the tick before left it; atoms
  that read each other in a cycle step live). A type may step the whole series at once
  (``AtomType.step_series``, bit for bit its steps); an atom with a condition, or whose type
  declines the rows, steps row by row through its own tick code. What they read, write, learn
  and report (faults at their tick, among the trial's in tick order) is what stepping live
  gives; what differs is when their code runs: the memory budgets see a deferred atom's state
  when it replays, and a slow row makes its next rows time the step; a subscriber to a key
  that came during the trial hears its value when it replays (from the next trial on, every
  tick: a subscribed key is not deferred). A traced run steps every game live (the trace is
  written tick by tick). At the
  trial's end a game's score is its fitness key's value (negated for ``min``). It is credited to
  the actor atoms responsible for the keys the game observed: the writers of those keys seen in
  the trial, followed upstream through their inputs' writers; a body key's responsible atoms
  are the actor atoms that wrote motor commands in the trial.
* **Learning across trials**: actor atoms keep their learned state across trials (they are the
  same individuals, still learning: a forward model's weights, a climber's incumbent, a Q
  table), and their transient working state starts afresh at every trial (``start_trial``:
  the attributes a type names in ``AtomType.transient``, i.e. what describes the trial under
  way, such as a delay line's samples, an accumulator, the windows of the information
  measures, a value held over NaN, a model's last regressors): nothing of the previous
  trial's world leaks into the first ticks of the next, whose world was reset (an atom that
  cannot have changed since its last ``start_trial``, as it could not step in the trials
  between and its state was not set, is not called again: that would change nothing). Game atoms are
  reset entirely at the start of every trial they step in. Per type, ``molc atoms TYPE`` says
  what it keeps and what starts afresh (``AtomType.keeps`` and ``afresh``). All of this per-run state (memory, instances, strengths) is the Runner's
  :class:`~.compiler.LiveProgram`; the :class:`~.compiler.Program` is never changed by a run.
* **Seeds** (:mod:`.seeds`, one tree per run): each atom's generator is the stream
  ``("atom", molecule, atom)`` (:mod:`.compiler`), the body of trial k is reset with an int
  drawn from ``("body", "trial", k)`` (:func:`body_seed`; so run s trial 1 is not run s+1
  trial 0), path evolution draws from ``("path",)``.
* **Faults** (the per-atom fault boundary): an atom is reported (molecule, atom, line:col,
  tick, message) and disabled for the rest of the run, and the run goes on, when a call into it
  (its condition, ``step``, a game's ``reset`` at a trial's start) raises anything but
  ``KeyboardInterrupt`` (``SystemExit`` and ``MemoryError`` included), or when what it returns
  cannot be written: not a mapping, a port it does not have, a value that is not a finite number
  or array, an array wider than :data:`MAX_WIDTH` elements, or a shape the body key it goes to
  does not take (a vector into a joint's motor key). Nothing of a faulty output is written.
* **Run-time budgets** (they hold whatever ``check`` let through): the width cap above (an
  ``expr [b, b]`` that doubles every tick is faulted when it passes it); time per step (an atom
  whose step takes more than ``step_budget`` seconds of CPU is faulted: a tick whose atoms took
  longer than that in wall time makes the next ticks time every step, until a tick is back under
  it); and memory: every 250 ticks one atom's state is sized in turn (arrays, buffers,
  containers), and when the process has grown by ``state_budget`` since the last look (polled
  every 50 ticks) every atom's is; an atom holding more than ``state_budget`` bytes, then the largest while the growth
  since the run began is over ``memory_budget``, are faulted and their state freed. A ``MemoryError`` inside an atom
  faults that atom and frees its state; a reserve of :data:`RESERVE_BYTES`, held during trials,
  is released first so that the fault handler has memory to work with (and again when
  :meth:`Runner.run` returns, for the report written after it).

The tick loop that carries out these rules is generated Python, specialised to the program once
per trial (:mod:`.tickcode`); this module keeps the books around it.
"""
from __future__ import annotations

import gc
import math
import mmap
import os
import reprlib
import sys
import time
import traceback
from collections import deque
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..dsl.expressions import holds
from . import seeds
from .bodies.protocol import Body, sensor_reader
from ..stdlib_atoms.contract import WIDTH_CAP, AtomType
from .compiler import LiveAtom, Program
from .memory import BODY, NO_WRITER, saw
from .replay import Replays
from .tickcode import TickState, TrialCodes, build_trial, output_ports, reachable
from .trace import as_writer

NAN = math.nan
_SKIP = object()  # an atom that did not fire (its condition failed, or it faulted)
#: the width cap: the most elements one output value may have (a NAO key has at most 4)
MAX_WIDTH = WIDTH_CAP
#: default per-step budget, seconds of CPU (a tick is 10 ms of simulated time)
STEP_BUDGET = 0.25
#: default most bytes one atom's state may hold
STATE_BUDGET = 256 << 20
#: memory held back for the fault handler and the report, released on a MemoryError
RESERVE_BYTES = 16 << 20
_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096
_short = reprlib.Repr()
_short.maxstring, _short.maxother, _short.maxlist = 60, 60, 8


@dataclass(frozen=True)
class AtomFault:
    molecule: str
    atom: str
    line: int | None
    col: int | None
    tick: int
    message: str
    #: the exception's traceback (the atom's own code), if it raised
    traceback: str = field(default="", compare=False, repr=False)

    def __str__(self) -> str:
        pos = f"{self.line}:{self.col}" if self.line is not None else "?:?"
        return (f"{pos}: atom `{self.atom}` of `{self.molecule}` disabled at tick {self.tick}: "
                f"{self.message}")

    def to_json(self) -> dict[str, Any]:
        return {"molecule": self.molecule, "atom": self.atom, "line": self.line, "col": self.col,
                "tick": self.tick, "message": self.message, "traceback": self.traceback}


@dataclass
class TrialResult:
    trial: int
    initiator: str | None
    molecule: str | None
    ticks: int
    seconds: float
    ended_by: str                      # "time" or the id of the ends_trial atom
    scores: dict[str, float]           # game -> score (signed: higher is better), for the
    credited: dict[str, list[str]]     # games that stepped (module doc) -> actor atom ids
    activations: int = 0

    def to_json(self) -> dict[str, Any]:
        return {"trial": self.trial, "initiator": self.initiator, "molecule": self.molecule,
                "ticks": self.ticks, "seconds": self.seconds, "ended_by": self.ended_by,
                "scores": self.scores, "credited": self.credited,
                "activations": self.activations}


def body_seed(seed: int | np.random.SeedSequence, trial: int) -> int:
    """The int the body of trial ``trial`` of a run seeded ``seed`` (or the root of its tree)
    is reset with: 63 bits of the stream ``("body", "trial", trial)`` of the run's seed tree."""
    word = seeds.stream(seed, "body", "trial", trial).generate_state(1, np.uint64)[0]
    return int(word) >> 1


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
    if type(v) is np.ndarray and v.dtype == np.float64 and v.size <= 8:
        return all(x - x == 0.0 for x in v.ravel().tolist())  # a short vector: no ufuncs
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

    def __init__(self, program: Program, body: Body, seed: int | None = None, eta: float = 0.1,
                 max_activations: int | None = None, trace: Any = None,
                 progress: Callable[[int], None] | None = None, episode: int = 50,
                 min_strength: float = 0.02, step_budget: float = STEP_BUDGET,
                 state_budget: int = STATE_BUDGET, memory_budget: int | None = None,
                 initiators: Collection[str] | None = None,
                 codes: TrialCodes | None = None) -> None:
        #: the immutable program graph, and this run's state on it (memory, instances,
        #: strengths): ``seed`` (default: the program's) is the root of the run's seed tree
        self.program = program
        self.seed = program.seed if seed is None else seed
        #: the root of the run's tree, made once: every stream of the run is a child of it
        self._root = seeds.root(self.seed)
        self.p = program.bind(self._root)
        self.body = body
        self.mem = self.p.memory
        self.eta = eta
        self.episode = max(1, int(episode))
        self.min_strength = float(min_strength)
        self.max_activations = max_activations or 4 * max(1, len(program.atoms))
        self.trace = as_writer(trace)  # a text stream or a TraceWriter (:mod:`.trace`)
        self.progress = progress
        #: the run-time budgets (module doc): CPU seconds per step, bytes of state per atom,
        #: bytes the process may grow by during the run (default: half the memory available)
        self.step_budget = float(step_budget)
        self.state_budget = int(state_budget)
        self.memory_budget = int(memory_budget) if memory_budget is not None else \
            _default_memory_budget()
        self._build = build_trial  # the tick loop's builder (benchmarks/ swap in others)
        #: the compiled tick code (:class:`~.tickcode.TrialCodes`): give one that outlives the
        #: Runner (as evolution's workers do) to compile code that recurs only once
        self.codes = TrialCodes() if codes is None else codes
        self._reserve: mmap.mmap | None = None  # held during trials (module doc)
        self._rss_start = self._rss_sized = _rss()
        self._statm: int | None = None  # /proc/self/statm during a trial
        self._sweep = 0  # the atom whose state the budgets size next
        self.disabled = [False] * len(program.atoms)
        #: the actor atoms whose transient state is as ``start_trial`` left it: none of them has
        #: stepped or been set since, so calling it again would change nothing (it gives the
        #: transient attributes what ``reset`` gives them), and a trial's start skips them
        self._afresh: set[int] = set()
        facts = program.derived.get("runner")
        if facts is None:
            facts = program.derived["runner"] = _Facts.of(program)
        self._index, self._actor_ids = facts.index, facts.actor_ids
        self._trial_games: list[int] = []  # indexes into program.games of the trial's games
        self._reward_games: dict[int, list[int]] = {}  # atom -> positions in _trial_games
        self._visible: frozenset[int] = frozenset()  # slots the trial may write
        #: (trial's molecule, atom) -> its inputs' plan (a function of the slots a trial of
        #: that molecule may write, and of game strengths, which never move): made once
        self._plans: dict[tuple[str | None, int], list[tuple[str, int, Any]]] = {}
        #: the deferred games: their plan per trial's molecule, the trial's rows, the replay
        self._replays = Replays(self)
        #: atom id -> its live instance (learned state included; built when first looked up)
        self.instances: Mapping[str, AtomType] = _Instances(self.p.atoms,
                                                            self._replays.twins.touch)
        self._trial_faults = 0  # faults before the trial under way
        self._molecule: str | None = None  # the trial's molecule
        self._read, self._written = self.mem.read_slot, self.mem.slot_written
        self._scores_fresh = False
        self._lazy_scores = facts.lazy_scores
        #: positions in _trial_games of the games some route's reward reads (the only scores
        #: path evolution computes each tick)
        self._scored: list[int] = []
        #: molecules with an actor atom that has a competing input (routes path evolution moves)
        self._routed = facts.routed
        self.faults: list[AtomFault] = []
        self.activation_counts = {i: 0 for i in program.initiators}
        self.initiators = initiators
        #: (actor atom id, game) -> per-trial scores
        self.atom_scores: dict[tuple[str, str], list[float]] = {}
        self.trials: list[TrialResult] = []
        # path evolution: the Runner's own stream of the run's seed tree
        self._rng = seeds.generator(seeds.stream(self._root, "path"))
        #: (atom index, input index) -> [source used, game scores at its start, ticks, fired]
        self._episodes: dict[tuple[int, int], list[Any]] = {}
        self._baselines: dict[tuple[int, int], list[float]] = {}  # -> [b, s]
        self._scores_now: list[float] = []
        #: one row per closed episode: (trial, atom id, input, source key, ticks, reward R)
        self.path_episodes: list[tuple[int, str, str, str, int, float]] = []
        # only the sensor keys some atom reads are read from the body and written to memory
        # each tick: a NAO read of every key costs more than its physics step
        self._sensor_slots = list(facts.sensor_slots)
        self._sensor_keys = [k for k, _ in self._sensor_slots]
        self._reader: tuple[Body, Callable[[], list[Any]]] | None = None  # (body, its reader)
        self._slot_lists = self.mem.tick_lists()[:2]  # memory's values and writers (a trial's)
        self._competing = facts.competing
        #: slot -> the body's spec of its key, for the shape an output into it must have
        self._body_keys = facts.body_keys

    # ------------------------------------------------------------- public
    @property
    def initiators(self) -> frozenset[str] | None:
        """The actor molecules whose initiators may start trials (None: every molecule's).
        It may be changed between trials: a unit of evolution's assessment starts trials only
        from its own molecules, and stops giving trials to those whose fitness is stable."""
        return self._allowed

    @initiators.setter
    def initiators(self, names: Collection[str] | None) -> None:
        if names is None:
            self._allowed: frozenset[str] | None = None
            return
        if isinstance(names, str):
            raise TypeError("initiators is a collection of molecule names, not one string")
        allowed = frozenset(names)
        actors = {self.program.atoms[i].molecule for i in self.program.actors}
        unknown = sorted(allowed - actors)
        if unknown:
            raise ValueError(f"initiators names no actor molecule of the program: "
                             f"{', '.join(unknown)}")
        self._allowed = allowed

    def run(self, trials: int, seconds: float) -> list[TrialResult]:
        """``trials`` trials; then the memory reserve goes back, for the report to use."""
        try:
            return [self.run_trial(seconds) for _ in range(trials)]
        finally:
            self._reserve = None

    def fitness_scores(self) -> dict[str, dict[str, list[float]]]:
        """Per actor molecule per game, the score of every trial the molecule was credited in
        (NaN where the game was credited but unset)."""
        out: dict[str, dict[str, list[float]]] = {}
        for tr in self.trials:
            for game, ids in tr.credited.items():
                score = float(tr.scores.get(game, NAN))
                for mol in sorted({self.p.atoms[self._index[i]].molecule for i in ids}):
                    out.setdefault(mol, {}).setdefault(game, []).append(score)
        return out

    def fitness_table(self) -> dict[str, dict[str, float]]:
        """Mean trial score per actor molecule per game (trials where the molecule was
        credited)."""
        return {m: {g: (float(np.mean(v)) if v else NAN) for g, v in gs.items()}
                for m, gs in self.fitness_scores().items()}

    def strengths(self, atom_id: str) -> dict[str, dict[str, float]]:
        """The current strengths of the competing sources of ``atom_id``'s inputs (path
        evolution): input name -> {source key: strength}; inputs with one source are left out."""
        a = self.p.atoms[self._index[atom_id]]
        return {ci.name: {k: float(w) for k, w in zip(ci.keys, ci.strengths)}
                for ci in a.inputs if len(ci.slots) > 1}

    def atom_state(self, atom_id: str) -> dict[str, Any] | None:
        """The full state (``get_state()``) of an atom, inside the fault boundary: None (and the
        atom faulted) if it raises; None for an atom already disabled."""
        return self._call(atom_id, "get_state")

    def atom_registers(self, atom_id: str) -> dict[str, Any] | None:
        """``learned_registers()`` of an atom, inside the fault boundary (as :meth:`atom_state`)."""
        return self._call(atom_id, "learned_registers")

    def set_atom_state(self, atom_id: str, state: Mapping[str, Any]) -> bool:
        """``set_state(state)`` of an atom, inside the fault boundary (a state it refuses faults
        it, as a step that raises would); whether it was set."""
        return self._call(atom_id, "set_state", state) is not _SKIP

    def _call(self, atom_id: str, method: str, *args: Any) -> Any:
        """``method(*args)`` of an atom inside the fault boundary: what it returned, or None
        (_SKIP when it takes arguments) if it raised or was already disabled."""
        a = self.p.atoms[self._index[atom_id]]
        self._afresh.discard(a.index)  # (a call may change it)
        self._replays.twins.touch(a.index)
        failed = _SKIP if args else None
        if self.disabled[a.index]:
            return failed
        try:
            return getattr(a.instance, method)(*args)
        except BaseException as exc:  # noqa: BLE001 - the fault boundary; KeyboardInterrupt goes on
            self._raised(a, len(self.trials), exc, method)
            return failed

    @property
    def sensor_keys(self) -> list[str]:
        """The body keys the program reads, the only ones read from the body each tick."""
        return list(self._sensor_keys)

    def stable(self, atom_id: str, game: str, **kw: Any) -> bool:
        return stably_approximated(self.atom_scores.get((atom_id, game), []), **kw)

    # ------------------------------------------------------------- a trial
    def _fault(self, a: LiveAtom, tick: int, message: str, tb: str = "") -> Any:
        """Report ``a`` and disable it for the rest of the run; the tick code's SKIP."""
        self._replays.twins.touch(a.index)  # (its twins go on from where it was)
        self.disabled[a.index] = True
        s = a.node.span
        k = len(self.faults)
        if self._replays.active:  # among the trial's faults by its tick, as live stepping has it
            while k > self._trial_faults and self.faults[k - 1].tick > tick:
                k -= 1
        self.faults.insert(k, AtomFault(a.molecule, a.name, s.line if s else None,
                                        s.col if s else None, tick, message, tb))
        return _SKIP

    def _raised(self, a: LiveAtom, tick: int, exc: BaseException, call: str = "step") -> Any:
        """The fault boundary's handler: any exception but ``KeyboardInterrupt`` from a call
        into ``a`` is a fault of ``a``; after a ``MemoryError`` its state is freed."""
        if isinstance(exc, KeyboardInterrupt):
            raise exc
        if isinstance(exc, MemoryError):
            self._reserve = None  # room for the report; taken back when memory allows
            self._replays.twins.touch(a.index)
            _free_state(a)
            gc.collect()
        try:
            tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)[-8:])
        except MemoryError:
            tb = ""
        msg = str(exc)
        msg = msg if len(msg) <= 300 else msg[:300] + "..."
        return self._fault(a, tick, f"{call} raised {type(exc).__name__}: {msg}", tb)

    def _mapping(self, a: LiveAtom, tick: int, out: Any) -> Any:
        """What a step returned that is not a dict: a mapping is copied, anything else faults."""
        if out is _SKIP:  # the step was timed and faulted
            return out
        if isinstance(out, Mapping):
            return dict(out)
        return self._fault(a, tick, f"step returned {type(out).__name__} "
                                    f"{_short.repr(out)}, not a mapping of its outputs")

    def _problem(self, a: LiveAtom, port: Any, v: Any) -> str | None:
        """Why output ``port`` = ``v`` of ``a`` cannot be written, or None if it can."""
        ports = output_ports(a)
        if port not in ports:
            return (f"wrote to {_short.repr(port)}, which is not one of its outputs "
                    f"({', '.join(sorted(ports)) or 'none'})")
        if type(v) is float:
            return None if v - v == 0.0 else f"emitted a non-finite value on `{port}`: {v!r}"
        try:
            size = np.size(v)
        except Exception:  # noqa: BLE001 - a value numpy cannot even measure
            size = -1
        if size > MAX_WIDTH:
            return (f"emitted {size} elements on `{port}`, over the width cap of "
                    f"{MAX_WIDTH}")
        if not _finite(v):
            try:
                np.asarray(v, dtype=float)
            except Exception:  # noqa: BLE001 - not a number at all
                return (f"emitted a value that is not a number on `{port}`: "
                        f"{type(v).__name__} {_short.repr(v)}")
            return f"emitted a non-finite value on `{port}`: {_short.repr(v)}"
        ks = self._body_keys.get(a.out_slots.get(port, -1))
        if ks is not None and np.shape(v) != tuple(ks.shape):
            what = "a scalar" if not ks.shape else f"shape {tuple(ks.shape)}"
            return (f"emitted shape {np.shape(v)} on `{port}`, but body key `{ks.key}` takes "
                    f"{what}")
        return None

    def _timed(self, a: LiveAtom, tick: int, step: Callable[..., Any], env: Any,
               t: float) -> Any:
        """``step(env, t)`` timed in CPU seconds: over ``step_budget``, a fault."""
        c0 = time.process_time()
        out = step(env, t)
        took = time.process_time() - c0
        if took > self.step_budget:
            return self._fault(a, tick, f"step took {took:.3g} s of CPU, over the per-step "
                                        f"budget of {self.step_budget:g} s")
        return out

    def _budgets(self, tick: int) -> None:
        """Every 50 ticks: the memory budgets (module doc). The process's size is cheap to read
        (every atom is sized when it grew); every 250 ticks one atom's state is sized in turn
        (10-40 µs each)."""
        self._take_reserve()
        if self._replays.rows:
            self._replays.size_rows()
        atoms = self.p.atoms
        if atoms and tick % 250 == 249:
            a = atoms[self._sweep % len(atoms)]
            self._sweep += 1
            if not self.disabled[a.index]:
                self._replays.twins.settle(a.index)
                size = _state_bytes(a.instance)
                if size > self.state_budget:
                    self._fault(a, tick, f"its state holds {size / 2**20:.1f} MiB, over the "
                                         f"budget of {self.state_budget / 2**20:g} MiB")
                    _free_state(a)
        self._grown(tick)

    def _grown(self, tick: int) -> None:
        """The memory budgets' check of the process's growth (:meth:`_budgets`): every atom's
        state sized, and the over-budget ones faulted, when it grew."""
        rss = self._rss()
        if rss - self._rss_sized < self.state_budget and \
                rss - self._rss_start <= self.memory_budget:
            return
        self._replays.twins.settle_all()
        sizes = sorted(((_state_bytes(a.instance), a.index) for a in self.p.atoms
                        if not self.disabled[a.index]), reverse=True)
        over = rss - self._rss_start - self.memory_budget
        for size, i in sizes:
            if size <= self.state_budget and over <= 0:
                break
            a = self.p.atoms[i]
            why = f"its state holds {size / 2**20:.1f} MiB, over the budget of " \
                f"{self.state_budget / 2**20:g} MiB" if size > self.state_budget else \
                f"the run grew by {(rss - self._rss_start) / 2**20:.0f} MiB, over its memory " \
                f"budget of {self.memory_budget / 2**20:.0f} MiB, and its state is the largest " \
                f"({size / 2**20:.1f} MiB)"
            self._fault(a, tick, why)
            _free_state(a)
            over -= size
        gc.collect()
        self._rss_sized = self._rss()

    def _take_reserve(self) -> None:
        """Hold :data:`RESERVE_BYTES` back again, if memory allows (:func:`_reserve`)."""
        if self._reserve is None:
            try:
                self._reserve = _reserve()
            except (MemoryError, OSError):
                pass

    def _rss(self) -> int:
        """The process's resident size in bytes, from a kept /proc/self/statm (a read is ~1 µs;
        opening it, ~15): its peak where there is no /proc."""
        fd = self._statm
        if fd is None:
            return _rss()
        try:
            return int(os.pread(fd, 64, 0).split()[1]) * _PAGE
        except (OSError, ValueError, IndexError):
            return _rss()

    def _inputs(self, a: LiveAtom, learn: bool) -> dict[str, Any]:
        """The environment of an actor atom with a competing input (module doc, "Competing
        sources"), by a plan made once per trial: only the sources the trial may write are
        candidates (the others stay unwritten). A game atom's are read by the tick loop itself,
        in the order :meth:`_order` gives."""
        plan = self._plan_of(a, learn)
        values, writers = self._slot_lists  # memory's, read as read_slot and slot_written do
        env: dict[str, Any] = {}
        for name, kind, what in plan:
            if kind == 0:  # one source
                v = values[what]
                env[name] = NAN if v is None else v
            elif kind == 1:  # a game's: the strongest written source
                v = NAN
                for s in what:
                    if writers[s] != NO_WRITER:
                        v = values[s]
                        break
                env[name] = v
            else:  # an actor's: drawn by strength, held for an episode
                env[name] = self._route(a, *what)
        return env

    def _order(self, a: LiveAtom, k: int) -> tuple[int, ...]:
        """The slots game atom ``a``'s competing input ``k`` reads in this trial, in the order
        it prefers them (the tick loop reads the first written)."""
        return tuple(self._plan_of(a, False)[k][2])

    def _plan_of(self, a: LiveAtom, learn: bool) -> list[tuple[str, int, Any]]:
        """:meth:`_plan`, made once per trial's molecule and atom (``learn``: an actor atom's,
        whose competing sources are drawn; a game atom's are read strongest first)."""
        key = (self._molecule, a.index)
        plan = self._plans.get(key)
        if plan is None:
            plan = self._plans[key] = self._plan(a, learn)
        return plan

    def _plan(self, a: LiveAtom, learn: bool) -> list[tuple[str, int, Any]]:
        plan: list[tuple[str, int, Any]] = []
        for k, ci in enumerate(a.inputs):
            if len(ci.slots) == 1:
                plan.append((ci.name, 0, ci.slots[0]))
                continue
            candidates = [j for j, s in enumerate(ci.slots) if s in self._visible]
            if learn:
                plan.append((ci.name, 2, (k, candidates)))
            else:  # strength first, then source order (game strengths do not move)
                order = sorted(candidates, key=lambda j: (-float(ci.strengths[j]), j))
                plan.append((ci.name, 1, [ci.slots[j] for j in order]))
        return plan

    def _route(self, a: LiveAtom, k: int, candidates: list[int]) -> Any:
        """The value of competing input ``k`` of actor atom ``a`` through this episode's route."""
        ci, written = a.inputs[k], self._written
        slots = ci.slots
        ep = self._episodes.get((a.index, k))
        if ep is None or not written(slots[ep[0]]):
            live = [j for j in candidates if written(slots[j])]
            if not live:
                return NAN
            w = np.array([ci.strengths[j] for j in live], dtype=float)
            j = live[int(self._rng.choice(len(live), p=w / w.sum()))] \
                if len(live) > 1 else live[0]
            ep = [j, list(self._now()), 0, False]
            self._episodes[(a.index, k)] = ep
        ep[3] = True
        return self._read(slots[ep[0]])

    def _now(self) -> list[float]:
        """The game scores as they stand (computed when first asked for since the last tick)."""
        if not self._scores_fresh:
            self._scores_now = self._game_scores()
            self._scores_fresh = True
        return self._scores_now

    def _path_tick(self, trial: int) -> None:
        """Path evolution's per-tick bookkeeping (module doc): episodes that reach their
        length end, and Oja's rule runs on their strengths. The scores are read only when an
        episode starts or ends, unless an actor atom or the body can write a fitness key (then
        every tick, as their value between two ticks could differ from the tick's end)."""
        if not self._episodes:
            return
        self._scores_fresh = False
        if not self._lazy_scores:
            self._now()
        for key in list(self._episodes):
            ep = self._episodes[key]
            ep[2] += 1
            if ep[2] >= self.episode:
                self._close_episode(key, trial)

    def run_trial(self, seconds: float) -> TrialResult:
        """One trial (see the module doc). Floating-point warnings are silenced once for the
        whole trial, not per atom: atoms must contain NaN and overflow themselves."""
        self._take_reserve()
        try:
            self._statm = os.open("/proc/self/statm", os.O_RDONLY)
        except (OSError, AttributeError):
            self._statm = None
        try:
            with np.errstate(all="ignore"):
                return self._run_trial(seconds)
        finally:
            if self._statm is not None:
                os.close(self._statm)
                self._statm = None

    def _run_trial(self, seconds: float) -> TrialResult:
        p, mem, body = self.p, self.mem, self.body
        trial = len(self.trials)
        self._trial_faults = len(self.faults)
        body.reset(body_seed(self._root, trial))
        mem.clear()
        mem.clear_provenance()
        self._slot_lists = mem.tick_lists()[:2]  # valid until the next clear
        # the trial's initiator, its molecule, and the games that can observe it
        allowed = self._allowed
        live = [i for i in p.initiators if not self.disabled[i]
                and (allowed is None or p.atoms[i].molecule in allowed)]
        chosen = min(live, key=lambda i: (self.activation_counts[i], p.initiators.index(i))) \
            if live else None
        molecule = p.atoms[chosen].molecule if chosen is not None else None
        self._trial_games = list(p.observers[molecule])
        games = tuple(p.games[k] for k in self._trial_games)
        self._reward_games = {}
        self._visible = p.visible[molecule]
        self._molecule = molecule
        routed_observers = {g for m in self._routed for g in p.observers[m]}
        self._scored = [pos for pos, g in enumerate(self._trial_games) if g in routed_observers]
        reset = [i for g in games for i in g.atoms if not self.disabled[i]]
        self._replays.twins.new_trial(set(reset))
        for gi in reset:
            try:
                p.atoms[gi].instance.reset()
            except BaseException as exc:  # the fault boundary: KeyboardInterrupt goes on
                self._raised(p.atoms[gi], 0, exc, "reset")
        afresh = self._afresh  # (an atom not built yet is as reset, so start_trial, leaves it)
        for ai in (i for i in self.program.actors if not self.disabled[i] and i not in afresh
                   and p.atoms[i].built):
            try:  # the actors' transient state starts afresh (module doc, "Learning across trials")
                p.atoms[ai].instance.start_trial()
                afresh.add(ai)
            except BaseException as exc:  # the fault boundary: KeyboardInterrupt goes on
                self._raised(p.atoms[ai], 0, exc, "start_trial")
        starters = [i for i in live if p.atoms[i].molecule == molecule]
        afresh -= reachable(p, starters)  # the atoms that may step in this trial
        for i in starters:
            self.activation_counts[i] += 1
        ticks = int(round(seconds / p.spec.tick_seconds))
        body_w = mem.writer_id(BODY)
        commands = dict(body.commands)
        mem.write_slots(((s, commands[k]) for s, k in p.motor_slots.items() if k in commands),
                        body_w, -1)
        self._episodes.clear()
        self._scores_now, self._scores_fresh = self._game_scores(), True
        ended_by = "time"
        sensor_keys = self._sensor_keys
        trace = self.trace
        state = TickState()
        replays = self._replays
        deferred = replays.start(molecule, games, trace is not None, state)
        if self._reader is None or self._reader[0] is not body:  # valid across resets
            self._reader = (body, sensor_reader(body, sensor_keys))
        helpers = {"body": body, "read": self._reader[1],
                   "inputs": self._inputs, "raised": self._raised, "fault": self._fault,
                   "mapping": self._mapping, "problem": self._problem, "timed": self._timed,
                   "budgets": self._budgets, "holds": holds, "jsonable": _jsonable, "saw": saw,
                   "disabled": self.disabled, "SKIP": _SKIP, "NAN": NAN,
                   "MAX_ACTIVATIONS": self.max_activations, "STEP_BUDGET": self.step_budget,
                   "path_tick": lambda: self._path_tick(trial), "progress": self.progress,
                   "order": self._order, "codes": self.codes, "rows": replays.rows,
                   "replay": replays, "chunk": replays.chunk, "size_rows": replays.size_rows}
        if trace is not None:  # the schema is :mod:`.trace`'s
            record = trace.recorder(trial, sensor_keys, body, self.seed)

            def trace_tick(tick: int, t: float, readings: list[Any]) -> None:
                record(tick, t, readings, state.writes)
            helpers["trace_tick"] = trace_tick
        run = self._build(p.with_games(games), starters, [s for _, s in self._sensor_slots],
                          body_w, state, helpers, trace is not None, self._competing,
                          self.progress is not None, deferred)
        tick, end = run(ticks)
        replays()
        if state.notify:  # what the replay wrote for a subscriber who came during the trial
            mem.notify(state.notify)
            state.notify.clear()
        if end is not None:
            ended_by = end
        done = tick + 1 if ticks else 0
        if self._competing:
            self._scores_now, self._scores_fresh = self._game_scores(), True
            for key in list(self._episodes):
                self._close_episode(key, trial)
        if self.progress is not None:
            self.progress(done % 50 if ended_by == "time" else ticks - (done - done % 50))
        scores: dict[str, float] = {}
        credited: dict[str, list[str]] = {}
        writers, upstream = self._writers(state.motor_writers), {}
        for g in games:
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
            ids = self._responsible(g.observed, writers, upstream)
            credited[g.name] = ids
            if math.isfinite(score):
                for aid in ids:
                    self.atom_scores.setdefault((aid, g.name), []).append(score)
        result = TrialResult(trial, p.atoms[chosen].id if chosen is not None else None, molecule,
                             done, round(done * p.spec.tick_seconds, 9), ended_by, scores,
                             credited, state.activations[0])
        self.trials.append(result)
        return result

    # ------------------------------------------------------------- helpers
    def _game_scores(self) -> list[float]:
        """The trial's games' signed fitness values now, in the order of ``_trial_games``
        (NaN while unwritten or not finite, and for the games no route's reward reads)."""
        if self._replays.rows:
            self._replays()
        out = [NAN] * len(self._trial_games)
        games = self.p.games
        for pos in self._scored:
            g = games[self._trial_games[pos]]
            v = self.mem.read_slot(g.fitness_slot)
            x = NAN
            if v is not None:
                try:
                    x = float(np.mean(v))
                except (TypeError, ValueError):
                    x = NAN
            out[pos] = -x if g.goal == "min" else x
        return out

    def _close_episode(self, key: tuple[int, int], trial: int) -> None:
        """End the episode of competing input ``key``; Oja's rule on its strengths."""
        j, start, ticks, fired = self._episodes.pop(key)
        if not fired or ticks == 0:
            return
        ai, k = key
        mine = self._reward_games.get(ai)
        if mine is None:  # the trial's games that observe the atom's molecule
            observers = set(self.p.observers.get(self.p.atoms[ai].molecule, ()))
            mine = self._reward_games[ai] = [pos for pos, gi in enumerate(self._trial_games)
                                             if gi in observers]
        now = self._now()
        R = sum(now[pos] - start[pos] for pos in mine
                if math.isfinite(start[pos]) and math.isfinite(now[pos]))
        ci = self.p.atoms[ai].inputs[k]
        self.path_episodes.append((trial, self.p.atoms[ai].id, ci.name, ci.keys[j], ticks,
                                   float(R)))
        st = self._baselines.get(key)  # [baseline, scale]
        if st is None:  # the first episode only sets the baseline and the scale
            self._baselines[key] = [float(R), abs(float(R))]
            return
        b, s = st
        dev = R - b
        r = math.tanh(dev / s) if s > 1e-12 else 0.0
        st[0], st[1] = b + 0.2 * dev, s + 0.2 * (abs(dev) - s)
        if r == 0.0 or self.eta == 0.0:  # eta 0: path evolution off, strengths as written
            return
        w = ci.strengths
        x = np.zeros_like(w)
        x[j] = 1.0
        y = float(w @ x)
        w = w + self.eta * r * y * (x - y * w)
        w = np.maximum(w, self.min_strength)
        ci.strengths = w / w.sum()

    def _responsible(self, observed: tuple[int, ...], writers: Callable[[int], set[str]],
                     upstream: dict[Any, Any]) -> list[str]:
        """The actor atoms responsible for the slots ``observed`` (module doc, "Games"): their
        writers seen in the trial (``writers``), followed upstream through those atoms'
        inputs; sorted. ``upstream``: slot -> its own, found once for all the trial's games
        (the games of a population observe many slots in common, copies of a game the same)."""
        ids = upstream.get(observed)
        if ids is None:
            found: set[str] = set()
            for s in observed:
                got = upstream.get(s)
                if got is None:
                    got = upstream[s] = self._upstream(s, writers)
                found |= got
            ids = upstream[observed] = sorted(found)
        return list(ids)

    def _upstream(self, slot: int, writers: Callable[[int], set[str]]) -> frozenset[str]:
        """The actor atoms responsible for ``slot`` (:meth:`_responsible`)."""
        actor_ids, atoms = self._actor_ids, self.p.atoms
        found: set[str] = set()
        seen_slots: set[int] = set()
        stack = [slot]
        while stack:
            s = stack.pop()
            if s in seen_slots:
                continue
            seen_slots.add(s)
            for w in writers(s):
                i = actor_ids.get(w)
                if i is None or w in found:
                    continue
                found.add(w)
                for ci in atoms[i].inputs:
                    stack.extend(ci.slots)
        return frozenset(found)

    def _writers(self, motor_writers: set[str]) -> Callable[[int], set[str]]:
        """Slot -> the writers seen of it in the trial that just ended (a body key that is not
        a motor key: the actor atoms that wrote motor commands), each looked up once for all
        the trial's games."""
        p, mem = self.p, self.mem
        known: dict[int, set[str]] = {}

        def writers(s: int) -> set[str]:
            got = known.get(s)
            if got is None:
                got = known[s] = motor_writers if s in p.body_slots and \
                    s not in p.motor_slots else mem.slot_writers(s)
            return got
        return writers


@dataclass(frozen=True)
class _Facts:
    """What a :class:`Runner` looks up in its program, worked out once per program
    (:attr:`~.compiler.Program.derived`): every unit of a generation runs the same one."""

    index: Mapping[str, int]         # atom id -> index
    actor_ids: Mapping[str, int]     # actor atom id -> index
    #: no actor atom and no body key can write a fitness key (path evolution reads the scores
    #: only when an episode starts or ends)
    lazy_scores: bool
    routed: frozenset[str]           # molecules with an actor atom that has a competing input
    sensor_slots: tuple[tuple[str, int], ...]  # the sensor keys some atom reads, and slots
    competing: bool                  # some atom has a competing input
    body_keys: Mapping[int, Any]     # slot -> the body's spec of its key

    @classmethod
    def of(cls, program: Program) -> "_Facts":
        actor_written = {s for i in program.actors
                         for s in program.atoms[i].out_slots.values()}
        read = {s for a in program.atoms for ci in a.inputs for s in ci.slots}
        slot = dict(zip(program.slot_keys, range(len(program.slot_keys))))
        spec = program.spec
        return cls(
            {a.id: a.index for a in program.atoms},
            {program.atoms[i].id: i for i in program.actors},
            not any(g.fitness_slot in actor_written or g.fitness_slot in program.body_slots
                    for g in program.games),
            frozenset(program.atoms[i].molecule for i in program.actors
                      if any(len(ci.slots) > 1 for ci in program.atoms[i].inputs)),
            tuple((k, s) for k, s in program.sensor_slots if s in read),
            any(len(ci.slots) > 1 for a in program.atoms for ci in a.inputs),
            {slot[spec.resolve(k)]: ks for k, ks in (*spec.sensors.items(),
                                                     *spec.motors.items())})


def _reserve() -> mmap.mmap:
    """:data:`RESERVE_BYTES` of address space, mapped private and never touched. A
    ``MemoryError`` comes from an allocation the limits refuse (``RLIMIT_AS``, or the commit
    limit under strict overcommit), and both count a mapping from the moment it is made, so
    unmapping it gives the handler that much room; zero-filling it (a ``bytearray``: ~2.5 ms
    of page faults per trial's unit) would only make it resident."""
    return mmap.mmap(-1, RESERVE_BYTES, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)


class _Instances(Mapping[str, AtomType]):
    """Atom id -> the run's live instance, built when first looked up (:class:`LiveAtom`)."""

    def __init__(self, atoms: list[LiveAtom], touch: Callable[[int], None]) -> None:
        self._atoms = {a.id: a for a in atoms}
        self._touch = touch  # (a deferred game's twin is brought up to date first)

    def __getitem__(self, atom_id: str) -> AtomType:
        a = self._atoms[atom_id]
        self._touch(a.index)
        return a.instance

    def __contains__(self, atom_id: object) -> bool:
        return atom_id in self._atoms

    def __iter__(self) -> Any:
        return iter(self._atoms)

    def __len__(self) -> int:
        return len(self._atoms)


def _rss() -> int:
    """The process's resident size in bytes (Linux: /proc; elsewhere its peak)."""
    try:
        with open("/proc/self/statm", "rb") as f:
            return int(f.read().split()[1]) * _PAGE
    except (OSError, ValueError, IndexError, AttributeError):
        import resource
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak if sys.platform == "darwin" else peak * 1024


def _default_memory_budget() -> int:
    """Half the memory available now (Linux: MemAvailable; else 2 GiB), and at most half the
    address space an ``RLIMIT_AS`` leaves the process."""
    budget = 2 << 30
    try:
        with open("/proc/meminfo", "rb") as f:
            for line in f:
                if line.startswith(b"MemAvailable:"):
                    budget = int(line.split()[1]) * 1024 // 2
        with open("/proc/self/statm", "rb") as f:
            size = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        import resource
        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft != resource.RLIM_INFINITY:
            budget = min(budget, max(0, soft - size) // 2)
    except (OSError, ValueError, IndexError, ImportError, AttributeError):
        pass
    return budget


_SCALARS = (float, int, bool, complex, type(None), np.generic)
_CONTAINERS = (list, tuple, deque, set, frozenset)


def _state_bytes(obj: Any, depth: int = 0) -> int:
    """About how many bytes ``obj`` holds: arrays' buffers, bytes and strings, and containers
    with what they hold (the first 64 elements sampled, scaled to the length), 4 levels deep;
    an object's attributes are followed two levels down (the atom, and e.g. a model it keeps)."""
    if isinstance(obj, np.ndarray):
        return int(obj.nbytes) if obj.base is None else 0
    if isinstance(obj, _SCALARS) or depth > 4:
        return 0
    if isinstance(obj, (bytes, bytearray, str)):
        return len(obj)
    if isinstance(obj, dict):
        n, items = len(obj), obj.values()
    elif isinstance(obj, _CONTAINERS):
        n, items = len(obj), obj
    else:
        d = getattr(obj, "__dict__", None)
        if type(d) is not dict or depth > 1 or callable(obj):
            return 0
        return sum(_state_bytes(v, depth + 1) for k, v in d.items() if k != "context")
    if n == 0:
        return sys.getsizeof(obj)
    sample = [x for _, x in zip(range(64), items)]
    return int(sys.getsizeof(obj) + sum(_state_bytes(x, depth + 1) for x in sample)
               * n / len(sample))


def _free_state(a: LiveAtom) -> None:
    """Drop what a faulted atom holds (it never steps again)."""
    try:
        d = vars(a.instance)
    except TypeError:
        return
    keep = {k: d[k] for k in ("p", "context", "initial_registers") if k in d}
    d.clear()
    d.update(keep)


def run_trial(program: Program, body: Body, seconds: float, seed: int = 0,
              **kw: Any) -> TrialResult:
    """One trial of ``program`` on ``body`` (a fresh :class:`Runner`)."""
    return Runner(program, body, seed=seed, **kw).run_trial(seconds)
