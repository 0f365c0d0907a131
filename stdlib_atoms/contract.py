"""The atom contract: what an atom type declares (for the checker and the mutators) and how it
runs (for the interpreter).

An atom is the paper's tuple {i, r, T, o, f}: an atom *type* supplies T, declares the inputs i it
reads and the outputs o it writes (with shapes), its registers r, its typed parameters, and its
*specific* mutation operator (paper, "Replication and Mutation of Actor Atoms"). The fitness f is
runtime data kept by the interpreter.
"""
from __future__ import annotations

import abc
import copy
import inspect
import enum
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

Value = "float | np.ndarray"


#: the most elements a value may have where the runtime writes it (``interpreter.runtime``'s
#: width cap); a series step declines a batch that would emit a wider one
WIDTH_CAP = 1 << 16

#: :attr:`AtomType.transient` of a type whose whole state starts afresh at every trial
ALL_STATE: tuple[str, ...] = ("*",)


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: Marks a parameter without a default: the molecule must give it.
REQUIRED: Any = _Required()


class ParamKind(str, enum.Enum):
    """How a parameter is written in ``.mol`` text and validated."""

    FLOAT = "float"      # 0.1, 3
    INT = "int"          # 3
    BOOL = "bool"        # true / false
    STR = "str"          # "text"
    ENUM = "enum"        # a bare word from ``choices``: goal=max
    JOINT = "joint"      # a bare joint name of the body: joint=LElbowRoll
    JOINTS = "joints"    # a list of joint names: joints=[LElbowRoll, LShoulderPitch]
    FLOATS = "floats"    # a list of numbers: weights=[0.1, -0.2]
    KEYS = "keys"        # a list of working-memory keys as strings: keys=["sense/HeadYaw"]


@dataclass(frozen=True)
class ParamSpec:
    """A typed parameter of an atom type, with its default and its valid range."""

    name: str
    kind: ParamKind
    default: Any = REQUIRED
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    doc: str = ""
    mutable: bool = True  # whether the default specific mutation may change it
    min_len: int = 0      # for list kinds
    max_len: int | None = None

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def problem(self, value: Any, joints: Sequence[str] = ()) -> str | None:
        """Why ``value`` (a Python value) is not valid for this parameter, or None."""
        k = self.kind
        if k is ParamKind.FLOAT:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return "expects a number"
            return self._range_problem(float(value))
        if k is ParamKind.INT:
            if isinstance(value, bool) or not isinstance(value, int):
                return "expects a whole number"
            return self._range_problem(value)
        if k is ParamKind.BOOL:
            return None if isinstance(value, bool) else "expects true or false"
        if k is ParamKind.STR:
            return None if isinstance(value, str) else "expects a quoted string"
        if k is ParamKind.ENUM:
            if not isinstance(value, str):
                return f"expects one of {', '.join(self.choices)}"
            return None if value in self.choices else f"expects one of {', '.join(self.choices)}"
        if k is ParamKind.JOINT:
            if not isinstance(value, str):
                return "expects a joint name"
            return None if value in joints else "names no joint of the body"
        if k in (ParamKind.JOINTS, ParamKind.FLOATS, ParamKind.KEYS):
            if not isinstance(value, tuple):
                return "expects a list"
            if len(value) < self.min_len:
                return f"expects at least {self.min_len} item(s)"
            if self.max_len is not None and len(value) > self.max_len:
                return f"expects at most {self.max_len} item(s)"
            for item in value:
                if k is ParamKind.JOINTS and (not isinstance(item, str) or item not in joints):
                    return f"item {item!r} names no joint of the body"
                if k is ParamKind.FLOATS:
                    if isinstance(item, bool) or not isinstance(item, (int, float)):
                        return "expects a list of numbers"
                    if (p := self._range_problem(float(item))) is not None:
                        return p
                if k is ParamKind.KEYS and not isinstance(item, str):
                    return "expects a list of quoted keys"
            if k is ParamKind.JOINTS and len(set(value)) != len(value):
                return "lists a joint twice"
            return None
        return f"has an unknown kind {k}"  # pragma: no cover - guarded by the enum

    def _range_problem(self, v: float) -> str | None:
        if not math.isfinite(v):
            return "must be finite"
        if self.low is not None and v < self.low:
            return f"must be at least {self.low:g}"
        if self.high is not None and v > self.high:
            return f"must be at most {self.high:g}"
        return None

    def describe(self) -> str:
        parts = [self.kind.value]
        if self.choices:
            parts = ["|".join(self.choices)]
        if self.low is not None or self.high is not None:
            lo = "-inf" if self.low is None else f"{self.low:g}"
            hi = "inf" if self.high is None else f"{self.high:g}"
            parts.append(f"in [{lo}, {hi}]")
        parts.append("required" if self.required else f"default {self.default!r}")
        return ", ".join(parts)


@dataclass(frozen=True)
class PortSpec:
    """A named input or output of an atom type. ``shape`` () is a scalar, (n,) a vector,
    None any shape (e.g. the same shape as another port)."""

    name: str
    shape: tuple[int, ...] | None = ()
    optional: bool = False
    doc: str = ""


Shape = tuple[int, ...]


def size_shape(size: int) -> Shape:
    """The shape of an output of ``size`` numbers: a scalar for one, else a vector."""
    return () if size == 1 else (int(size),)


#: calibration of the cost models (measured on one core of the development machine; see
#: ``tests/test_budget.py`` for the memory side): bytes and seconds of the common pieces
ATOM_BYTES = 2048          # an atom instance: its object, parameter dict, bound methods
FLOAT_BYTES = 8            # one float in a NumPy array
PYFLOAT_BYTES = 32         # a float object plus the pointer to it (a deque or list slot)
ARRAY_BYTES = 120          # a small NumPy array object, before its data, plus its pointer
STEP_SECONDS = 5e-6        # one step of a simple atom (Python call, dict of outputs)
FLOP_SECONDS = 1e-9        # one float operation of a vectorised NumPy kernel


def value_bytes(size: int) -> int:
    """Memory of one kept sample of ``size`` numbers: a float object, or a small array."""
    return PYFLOAT_BYTES if size <= 1 else ARRAY_BYTES + FLOAT_BYTES * size


@dataclass(frozen=True)
class Cost:
    """What one atom costs, estimated from its parameters and port sizes before it runs:
    ``memory_bytes`` held between steps (buffers, models), ``scratch_bytes`` the most one step
    allocates and frees again, ``step_seconds`` its slowest step (a window's estimate, a refit:
    atoms that work at the same tick are counted as if they coincide)."""

    memory_bytes: float = ATOM_BYTES
    scratch_bytes: float = 0.0
    step_seconds: float = STEP_SECONDS

    def __add__(self, other: "Cost") -> "Cost":
        return Cost(self.memory_bytes + other.memory_bytes,
                    max(self.scratch_bytes, other.scratch_bytes),
                    self.step_seconds + other.step_seconds)


@dataclass(frozen=True)
class RegisterSpec:
    """Internal state r of an atom type that ``reset`` restores and a dump may carry."""

    name: str
    kind: ParamKind = ParamKind.FLOATS
    doc: str = ""


@dataclass(frozen=True)
class Mutation:
    """What a specific mutation did: new parameter values and a sentence for the lineage."""

    params: Mapping[str, Any]
    description: str


@dataclass(frozen=True)
class AtomContext:
    """What an atom instance may know of its surroundings when built."""

    joints: tuple[str, ...] = ()
    joint_limits: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    tick_seconds: float = 0.01
    input_names: tuple[str, ...] = ()   # as bound in the molecule (variadic atoms need them)
    output_names: tuple[str, ...] = ()


class AtomType(abc.ABC):
    """Base class of every atom type. Subclasses declare the contract as class attributes and
    implement :meth:`reset` and :meth:`step`.

    Runtime protocol (used by the interpreter): an instance is built with validated parameters
    (defaults filled in), a private ``numpy.random.Generator`` and an :class:`AtomContext`;
    ``reset()`` clears learned state back to the initial registers; ``step(inputs, t)`` receives
    the current value of every bound input (float or 1-D array) and returns the outputs to write
    (a mapping port -> value), or None to write nothing this tick. Inputs may hold NaN or inf:
    an atom must not raise for them and must not emit them.

    Learned state: :meth:`get_state` / :meth:`set_state` take and set everything an atom
    carries from tick to tick (a value that pickles), so that a run can stop and resume
    exactly; :meth:`learned_registers` is the part that defines the individual, written as
    ``reg`` lines when molecules are dumped. Configuration (``p``, ``context``,
    ``initial_registers``, ``evaluate`` and the names in :attr:`config_attrs`) is not state:
    it comes from the molecule's text. Every other instance attribute is state, so a type
    needs no code of its own unless it holds something that does not deep-copy or pickle.
    """

    #: the name used in ``.mol`` text: ``atom climb = hill_climber(...)``
    name: ClassVar[str] = ""
    params: ClassVar[tuple[ParamSpec, ...]] = ()
    inputs: ClassVar[tuple[PortSpec, ...]] = ()
    outputs: ClassVar[tuple[PortSpec, ...]] = ()
    registers: ClassVar[tuple[RegisterSpec, ...]] = ()
    #: extra input names beyond ``inputs`` are allowed (and passed to ``step``)
    variadic_inputs: ClassVar[bool] = False
    #: which molecule kinds may use the type: "actor", "game"
    roles: ClassVar[frozenset[str]] = frozenset({"actor", "game"})
    #: firing this atom ends the trial (the paper's "special termination atom")
    ends_trial: ClassVar[bool] = False
    #: the algorithm and its source, for ``molc atoms``
    summary: ClassVar[str] = ""
    #: across trials (``molc atoms`` says both): what an actor atom keeps from one trial to
    #: the next (its learned state), and what starts afresh at every trial (transient working
    #: state that describes the trial under way: a delay line's samples, a window of raw
    #: samples, a value held over NaN). ``transient`` names the instance attributes that
    #: :meth:`start_trial` sets back to what :meth:`reset` gives them (:data:`ALL_STATE`: all).
    keeps: ClassVar[str] = "nothing: it learns nothing"
    afresh: ClassVar[str] = "nothing: it holds no state"
    transient: ClassVar[tuple[str, ...]] = ()
    #: what a step gives depends on the params, registers, context, state and inputs alone:
    #: the type never draws from its generator nor looks at anything else (a clock, a file),
    #: and ``reset`` gives the same state whatever came before. Two atoms of such a type built
    #: alike, in the same state and given the same inputs, give the same outputs and end in the
    #: same state, so the deferred games' replay steps them once (``interpreter/replay.py``,
    #: "twins"). A type says so itself; the conformance test over the registry checks it.
    deterministic: ClassVar[bool] = False

    def __init__(self, params: Mapping[str, Any], rng: np.random.Generator,
                 context: AtomContext | None = None,
                 registers: Mapping[str, Any] | None = None) -> None:
        self.p = dict(params)
        self.rng = rng
        self.context = context or AtomContext()
        self.initial_registers = dict(registers or {})
        self.reset()

    # -- declarations used by the checker -------------------------------------------------
    @classmethod
    def param(cls, name: str) -> ParamSpec | None:
        return next((p for p in cls.params if p.name == name), None)

    @classmethod
    def input(cls, name: str) -> PortSpec | None:
        return next((p for p in cls.inputs if p.name == name), None)

    @classmethod
    def output(cls, name: str) -> PortSpec | None:
        return next((p for p in cls.outputs if p.name == name), None)

    @classmethod
    def register_spec(cls, name: str) -> RegisterSpec | None:
        return next((r for r in cls.registers if r.name == name), None)

    @classmethod
    def with_defaults(cls, params: Mapping[str, Any]) -> dict[str, Any]:
        out = {p.name: p.default for p in cls.params if not p.required}
        out.update(params)
        return out

    @classmethod
    def implicit_writes(cls, params: Mapping[str, Any]) -> tuple[str, ...]:
        """Keys the atom writes without an ``out`` line (the motor atom's joint keys)."""
        return ()

    @classmethod
    def output_shapes(cls, params: Mapping[str, Any],
                      inputs: Mapping[str, Shape | None]) -> dict[str, Shape | None]:
        """The shape of each output from the parameters (defaults filled in) and the shapes of
        the bound inputs (None: not known before running). Default: the declared shapes.
        Types whose outputs follow a parameter (``size``) or an input override it."""
        return {p.name: p.shape for p in cls.outputs}

    @classmethod
    def input_shapes(cls, params: Mapping[str, Any]) -> dict[str, tuple[Shape, ...] | None]:
        """The shapes each input accepts (None: any). Default: the declared shape."""
        return {p.name: None if p.shape is None else (p.shape,) for p in cls.inputs}

    @classmethod
    def cost(cls, params: Mapping[str, Any], sizes: Mapping[str, int]) -> Cost:
        """What an instance costs (memory, slowest step), from its parameters (defaults filled
        in) and the number of values on each bound port (``sizes``: input and output port
        names; 1 where unknown). The default is a small stateless atom: each type whose state
        grows with a parameter or a port size overrides it (the checker refuses a file over
        its budget)."""
        width = sum(sizes.values())
        return Cost(ATOM_BYTES + FLOAT_BYTES * width, FLOAT_BYTES * width,
                    STEP_SECONDS + FLOP_SECONDS * width)

    @classmethod
    def documentation(cls) -> str:
        return inspect.cleandoc(cls.__doc__ or "")

    # -- the specific mutation ------------------------------------------------------------
    @classmethod
    def mutate(cls, params: Mapping[str, Any], rng: np.random.Generator,
               joints: Sequence[str] = ()) -> Mutation:
        """The type's specific mutation (paper, "Specific mutations are those explicitly encoded
        within the atom function itself"). The default perturbs one mutable parameter: Gaussian
        for numbers (10 % of the range or of the value), a flip for booleans, another choice for
        enums and joints. Types override it where the paper names something more telling."""
        full = cls.with_defaults(params)
        candidates = [p for p in cls.params if p.mutable and p.kind is not ParamKind.STR
                      and p.kind is not ParamKind.KEYS]
        if not candidates:
            return Mutation(dict(params), "no mutable parameter; unchanged")
        spec = candidates[int(rng.integers(len(candidates)))]
        new = dict(params)
        old = full.get(spec.name)
        value = perturb(spec, old, rng, joints)
        new[spec.name] = value
        return Mutation(new, f"{spec.name}: {_show(old)} -> {_show(value)}")

    # -- runtime --------------------------------------------------------------------------
    def reset(self) -> None:
        """Clear learned state back to the initial registers."""

    def start_trial(self) -> None:
        """A new trial begins (the runtime calls it on every actor atom of the trial; game
        atoms are :meth:`reset` instead): the attributes named in :attr:`transient` get the
        values :meth:`reset` gives them, everything else (what the atom learned, its
        generator's state) carries on. Without transient attributes it does nothing."""
        names = self.transient
        if not names:
            return
        before = dict(vars(self))
        state = self.rng.bit_generator.state
        self.reset()
        fresh = dict(vars(self))
        vars(self).clear()
        vars(self).update(before)
        for k in (fresh if names == ALL_STATE else names):
            if k in fresh:
                setattr(self, k, fresh[k])
            elif k in vars(self):
                delattr(self, k)
        self.rng.bit_generator.state = state

    @abc.abstractmethod
    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any] | None:
        """Compute the outputs for this tick from the current inputs (see the class doc)."""

    def step_series(self, inputs: Mapping[str, Sequence[Any]], times: Sequence[float]
                    ) -> dict[str, list[Any]] | None:
        """n ticks at once, for a game atom the runtime replays over recorded rows (module doc
        of :mod:`molc.interpreter.runtime`, "Games"): ``inputs[name][r]`` and ``times[r]`` are
        what :meth:`step`'s inputs and ``t`` would be at row r (a NaN float where unwritten).
        Returns, per output port, the n values ``step`` would have returned on it (None where
        it returned None or left the port out), leaving the atom in exactly the state n calls
        of ``step`` leave it in; or None, having changed nothing, when it does not batch these
        rows (the runtime then steps them one by one). A batch holds only values the runtime
        writes without complaint (finite floats, finite arrays within the width cap). Only
        atoms without a condition are given a series. The default batches nothing."""
        return None

    # -- learned state ----------------------------------------------------------------------
    #: instance attributes that are configuration, not state: set by the constructor or
    #: rebuilt by ``reset`` from the params alone, left out of :meth:`get_state` (closures that
    #: do not pickle go here). ``rng`` is handled apart: its bit-generator state is taken.
    CONFIG_ATTRS: ClassVar[frozenset[str]] = frozenset(
        {"p", "rng", "context", "initial_registers", "evaluate"})
    #: per-type additions to :attr:`CONFIG_ATTRS`
    config_attrs: ClassVar[tuple[str, ...]] = ()

    def _state_names(self) -> list[str]:
        skip = self.CONFIG_ATTRS | frozenset(self.config_attrs)
        return [k for k in vars(self) if k not in skip]

    def get_state(self) -> dict[str, Any]:
        """The atom's full state: every instance attribute that is not configuration (learned
        parameters, buffers and windows, optimiser internals, counters) as a deep copy, and
        its generator's bit-generator state. The value pickles and shares nothing with the
        live atom; references to the atom's own generator inside it (e.g. an optimiser library
        sampling from it) are kept as a placeholder and rebound by :meth:`set_state`. Taking
        it does not change the atom."""
        memo: dict[int, Any] = {id(self.rng): OWN_GENERATOR}
        attrs = {k: copy.deepcopy(getattr(self, k), memo) for k in self._state_names()}
        return {"type": self.name, "attrs": attrs,
                "rng": copy.deepcopy(self.rng.bit_generator.state)}

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Set a state taken by :meth:`get_state` (on this atom or on another of the same type
        and params): the atom then continues exactly as the one it was taken from. The state
        is copied, so it may be set on several atoms."""
        if not isinstance(state, Mapping) or state.get("type") != self.name or \
                not isinstance(state.get("attrs"), Mapping):
            got = state.get("type") if isinstance(state, Mapping) else type(state).__name__
            raise ValueError(f"not a state of a `{self.name}` atom (got {got!r})")
        memo: dict[int, Any] = {id(OWN_GENERATOR): self.rng}
        attrs = {k: copy.deepcopy(v, memo) for k, v in state["attrs"].items()}
        for k in self._state_names():
            if k not in attrs:
                delattr(self, k)
        for k, v in attrs.items():
            setattr(self, k, v)
        self.rng.bit_generator.state = copy.deepcopy(state["rng"])

    def learned_registers(self) -> dict[str, Any]:
        """What defines the individual, as values for ``reg`` lines of ``.mol`` text: numbers
        and lists of numbers, under names declared in :attr:`registers`, which the
        constructor reads back so that a new atom built with them behaves as this one has
        learned to. Transient working state (e.g. a window of raw samples, the last command
        held over NaN) has no place here; :meth:`get_state` carries it. Before the first step
        an atom returns the registers it was given. The default: no learned registers."""
        return {}


class _OwnGenerator:
    """Stands, inside a taken state, for the atom's own generator (a singleton, also after a
    pickle round trip)."""

    def __reduce__(self) -> str:
        return "OWN_GENERATOR"

    def __deepcopy__(self, memo: dict[int, Any]) -> Any:
        return memo.get(id(self), self)

    def __repr__(self) -> str:
        return "OWN_GENERATOR"


OWN_GENERATOR = _OwnGenerator()


def floats(v: Any) -> tuple[float, ...]:
    """A number or an array as a flat tuple of Python floats (a register value)."""
    return tuple(float(x) for x in np.ravel(v))


def _show(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, tuple):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    return str(v)


def _clip(spec: ParamSpec, v: float) -> float:
    if spec.low is not None:
        v = max(spec.low, v)
    if spec.high is not None:
        v = min(spec.high, v)
    return v


def perturb(spec: ParamSpec, old: Any, rng: np.random.Generator,
            joints: Sequence[str] = ()) -> Any:
    """One random step away from ``old`` that stays valid for ``spec``."""
    k = spec.kind
    if k is ParamKind.FLOAT:
        base = float(old) if old is not REQUIRED and old is not None else 0.0
        if spec.low is not None and spec.high is not None:
            scale = 0.1 * (spec.high - spec.low)
        else:
            scale = 0.1 * abs(base) + 0.01
        step = float(rng.normal(0.0, scale))
        v = _clip(spec, base + step)
        if v == base:  # stuck at a bound: step the other way, so the mutation changes something
            v = _clip(spec, base - step)
        return float(round(v, 6)) if v != 0.0 else 0.0
    if k is ParamKind.INT:
        base = int(old) if isinstance(old, int) else int(spec.low or 0)
        step = int(rng.choice([-1, 1]))
        return int(_clip(spec, base + step)) if (spec.low is None or base + step >= spec.low) and (
            spec.high is None or base + step <= spec.high) else int(_clip(spec, base - step))
    if k is ParamKind.BOOL:
        return not bool(old)
    if k is ParamKind.ENUM:
        others = [c for c in spec.choices if c != old] or list(spec.choices)
        return others[int(rng.integers(len(others)))]
    if k is ParamKind.JOINT:
        others = [j for j in joints if j != old] or [old]
        return others[int(rng.integers(len(others)))]
    if k is ParamKind.JOINTS:
        current = tuple(old or ())
        free = [j for j in joints if j not in current]
        if not current or not free:
            return current
        i = int(rng.integers(len(current)))
        return current[:i] + (free[int(rng.integers(len(free)))],) + current[i + 1:]
    if k is ParamKind.FLOATS:
        items = list(old or ())
        if not items:
            return tuple(items)
        i = int(rng.integers(len(items)))
        scale = 0.1 * abs(items[i]) + 0.01
        items[i] = float(round(_clip(spec, items[i] + float(rng.normal(0.0, scale))), 6))
        return tuple(items)
    return old
