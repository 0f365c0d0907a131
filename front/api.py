"""The Python API: the pipeline the CLI runs, as functions each usable on its own.

>>> from molc.api import load, build, evaluate
>>> loaded = load(text, "my.mol")                 # text -> checked module + diagnostics
>>> program = build(loaded.module, "nao")         # module -> immutable program graph
>>> result = evaluate(program, {"mode": "fixed"}, seed=1, trials=3, seconds=2.0)
>>> result.fitness, result.faults, result.learned_state   # all plain data: they pickle

``load`` never raises for a problem in the input (it is in ``Loaded.diagnostics``);
``load_strict`` raises :class:`MolError`. ``evaluate`` also takes the text itself, and a learned
state taken from an earlier evaluation to continue from it. ``Evaluation.dump`` gives the
module with what the run learned written as ``reg`` lines and what it measured as ``meta``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence, TextIO, Union

from molc.dsl import nodes
from molc.dsl import checker as _checker
from molc.dsl.budget import Budget
from molc.dsl.diagnostics import Diagnostic, MolError
from molc.dsl.parser import decode, parse
from molc.dsl.printer import print_module

__all__ = ["parse", "check", "check_source", "format_source", "load_module", "print_module",
           "Diagnostic", "MolError", "nodes", "Loaded", "load", "load_strict", "build",
           "evaluate", "Evaluation", "NoInitiator", "BodyError", "Budget"]

#: a body named (``"nao"``, ``"arm"``) or described by its spec
BodyLike = Union[str, Any]


def _spec(body: BodyLike):
    if isinstance(body, str):
        from molc.interpreter.bodies import get_body_spec
        return get_body_spec(body)
    return body


def _registry(registry):
    if registry is None:
        from molc.stdlib_atoms import standard_registry
        return standard_registry()
    return registry


def _defaults(registry, body):
    """The API's defaults (the language layer has none): the standard registry, the NAO."""
    return _registry(registry), _spec("nao" if body is None else body)


def check(module: nodes.Module, registry=None, body=None, filename: str = "<string>",
          budget: Budget | None = None) -> list[Diagnostic]:
    """Every problem in ``module``, sorted by position (standard registry, the NAO and the
    default :class:`Budget` unless given)."""
    registry, body = _defaults(registry, body)
    return _checker.check(module, registry, body, filename, budget)


def check_source(source: str | bytes, filename: str = "<string>", registry=None,
                 body=None, budget: Budget | None = None) -> tuple[list[Diagnostic], str | None]:
    """Parse and check; returns every diagnostic (syntax errors included) and the decoded text
    (None when the bytes were not text), never raising for a problem in the input."""
    try:
        text = decode(source, filename)
        module = parse(text, filename)
    except MolError as exc:
        return list(exc.diagnostics), exc.source
    return check(module, registry, body, filename, budget), text


def format_source(source: str | bytes, filename: str = "<string>") -> str:
    """The canonical text of a file (raises :class:`MolError` on a syntax error)."""
    return print_module(parse(source, filename))


def load_module(source: str | bytes, filename: str = "<string>", registry=None, body=None,
                strict: bool = True, budget: Budget | None = None) -> tuple[nodes.Module, str]:
    """Parse and check; with ``strict``, raise :class:`MolError` if there is any error."""
    text = decode(source, filename)
    module = parse(text, filename)
    if strict:
        diags: Sequence[Diagnostic] = [d for d in check(module, registry, body, filename,
                                                         budget) if d.is_error]
        if diags:
            raise MolError(diags, text)
    return module, text


# ---------------------------------------------------------------- the pipeline

@dataclass(frozen=True)
class Loaded:
    """What :func:`load` read: the module (None when the text did not parse), every
    diagnostic, and the decoded text (None when the bytes were not text). Pickles."""

    filename: str
    text: str | None
    module: nodes.Module | None
    diagnostics: tuple[Diagnostic, ...]

    @property
    def errors(self) -> tuple[Diagnostic, ...]:
        return tuple(d for d in self.diagnostics if d.is_error)

    @property
    def ok(self) -> bool:
        """Whether the module can be built: it parsed and has no error."""
        return self.module is not None and not self.errors

    def raise_for_errors(self) -> nodes.Module:
        """The module, or :class:`MolError` with the errors."""
        if not self.ok:
            raise MolError(self.errors, self.text)
        assert self.module is not None
        return self.module


def load(source: str | bytes, filename: str = "<string>", registry=None,
         body: BodyLike = "nao", budget: Budget | None = None) -> Loaded:
    """Text (or bytes) to a checked module with its diagnostics, against ``registry`` (default:
    the standard one with plug-ins) and ``body`` (a name or a spec); never raises for a problem
    in the input. ``budget``: the cost budget of the check (default :class:`Budget`)."""
    registry, spec = _defaults(registry, body)
    try:
        text = decode(source, filename)
    except MolError as exc:
        return Loaded(filename, exc.source, None, exc.diagnostics)
    try:
        module = parse(text, filename)
    except MolError as exc:
        return Loaded(filename, text, None, exc.diagnostics)
    return Loaded(filename, text, module, tuple(check(module, registry, spec, filename, budget)))


def load_strict(source: str | bytes, filename: str = "<string>", registry=None,
                body: BodyLike = "nao", budget: Budget | None = None) -> Loaded:
    """:func:`load`, raising :class:`MolError` if the text has any error."""
    loaded = load(source, filename, registry, body, budget)
    loaded.raise_for_errors()
    return loaded


def build(module: nodes.Module, spec: BodyLike = "nao", registry=None, seed: int = 0):
    """A checked module to its immutable :class:`~molc.interpreter.compiler.Program` graph on a
    body (``seed`` is the default root of its runs' seed tree). Raises
    :class:`~molc.interpreter.compiler.CompileError` for a module the checker would refuse."""
    from molc.interpreter.compiler import compile_module
    return compile_module(module, _registry(registry), _spec(spec), seed=seed)


class NoInitiator(ValueError):
    """The program has no initiator, so no trial can start (a problem in the molecules)."""


class BodyError(ValueError):
    """The body cannot be made with the options given (an unknown joint in a start pose, a GUI
    without a display): a usage error, not a problem in the molecules."""


@dataclass(frozen=True)
class Evaluation:
    """What a run measured and what its atoms learned, as plain data (it pickles).

    ``fitness``: actor molecule -> game -> mean score over the trials it was credited in
    (signed: higher is better); ``scores``: the same books, one score per trial (NaN where a
    game was credited but unset). ``learned_state``: ``{"atoms": {atom id: get_state()},
    "strengths": {atom id: {input: {source key: strength}}}}``, which :func:`evaluate` takes
    back to continue exactly where this run stopped. ``learned_registers``: what defines each
    atom as ``reg`` values (the text form, see :meth:`dump`)."""

    body: str
    seed: int
    seconds: float
    trials: tuple[Any, ...]                      # TrialResult
    fitness: dict[str, dict[str, float]]
    scores: dict[str, dict[str, list[float]]]
    faults: tuple[Any, ...]                      # AtomFault
    learned_state: dict[str, Any] = field(repr=False)
    learned_registers: dict[str, dict[str, Any]] = field(repr=False)

    def to_json(self) -> dict[str, Any]:
        """The results as JSON-ready data (write it with ``molc.jsonout.dumps``: unset scores,
        NaN here, are ``null`` there)."""
        return {"body": self.body, "seed": self.seed, "fitness": self.fitness,
                "trials": [t.to_json() for t in self.trials],
                "faults": [f.to_json() for f in self.faults]}

    def dump(self, module: nodes.Module) -> nodes.Module:
        """``module`` (the one evaluated) with its atoms' learned registers as ``reg`` lines and,
        on each actor molecule, ``meta { trials = N  fitness = { game = mean } }``: running the
        dump starts from what was learned. Values text cannot carry (NaN, inf) are left out."""
        from molc.dsl.dump import with_learned
        registers = {aid: {k: v for k, v in regs.items() if _finite(v)}
                     for aid, regs in self.learned_registers.items()}
        registers = {aid: regs for aid, regs in registers.items() if regs}
        meta: dict[str, dict[str, Any]] = {}
        for mol in module.molecules:
            if mol.kind != "actor":
                continue
            n_trials = sum(1 for t in self.trials if t.molecule == mol.name)
            entry: dict[str, Any] = {"trials": n_trials}
            scores = {g: v for g, v in self.fitness.get(mol.name, {}).items() if _finite(v)}
            if scores:
                entry["fitness"] = scores
            meta[mol.name] = entry
        return with_learned(module, registers, meta)


def _finite(v: Any) -> bool:
    """Whether text can carry ``v``: no NaN or infinity anywhere in it."""
    if hasattr(v, "tolist"):
        v = v.tolist()
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, (list, tuple)):
        return all(_finite(x) for x in v)
    if isinstance(v, Mapping):
        return all(_finite(x) for x in v.values())
    return True


def evaluate(program_or_text: Any, body_options: Mapping[str, Any] | None = None, seed: int = 0,
             trials: int = 1, seconds: float = 10.0,
             learned_state: Mapping[str, Any] | None = None, *, body: BodyLike = "nao",
             registry=None, filename: str = "<string>", trace: TextIO | None = None,
             progress: Callable[[int], None] | None = None, live_body: Any = None,
             runner_options: Mapping[str, Any] | None = None) -> Evaluation:
    """Run ``trials`` trials of at most ``seconds`` each and return the books.

    ``program_or_text``: a :class:`Program` (from :func:`build`, on its own body), or ``.mol``
    text or bytes (loaded strictly on ``body``: :class:`MolError` for errors). ``body_options``
    are the body's options (``make_body``: ``mode``, ``gui``, ``obstacle``, ``start_pose``, ...);
    the body is reset for trial k from the run's seed tree. ``learned_state``: an
    :attr:`Evaluation.learned_state` to start from. ``live_body``: a body the caller made (and
    closes) instead of one built here. ``trace``: per-tick JSON lines are written to it.
    Raises :class:`NoInitiator` when no trial can start."""
    from molc.interpreter.bodies import make_body
    from molc.interpreter.compiler import Program
    from molc.interpreter.runtime import Runner
    if isinstance(program_or_text, Program):
        program = program_or_text
    else:
        module = load_strict(program_or_text, filename, registry, body).module
        program = build(module, body, registry, seed)
    if not program.initiators:
        raise NoInitiator("no actor atom reads only body keys, so no trial can start (an "
                          "initiator reads only sensor or motor keys)")
    own = live_body is None
    live = live_body
    if own:
        try:
            live = make_body(program.spec.name, seed=seed, **dict(body_options or {}))
        except (ValueError, RuntimeError) as exc:
            raise BodyError(str(exc)) from exc
    try:
        runner = Runner(program, live, seed=seed, trace=trace, progress=progress,
                        **dict(runner_options or {}))
        if learned_state is not None:
            _set_learned(runner, learned_state)
        runner.run(trials, seconds)
    finally:
        if own:
            live.close()
    return _books(runner, program.spec.name, seed, seconds)


def _set_learned(runner: Any, state: Mapping[str, Any]) -> None:
    """Set an :attr:`Evaluation.learned_state` on a runner's atoms before its first trial."""
    import numpy as np
    for aid, st in (state.get("atoms") or {}).items():
        inst = runner.instances.get(aid)
        if inst is None:
            raise ValueError(f"the learned state names atom `{aid}`, which the program lacks")
        inst.set_state(st)
    for aid, inputs in (state.get("strengths") or {}).items():
        atom = runner.p.atom(aid)
        for ci in atom.inputs:
            if ci.name in inputs:
                ci.strengths = np.array([float(inputs[ci.name][k]) for k in ci.keys])


def _books(runner: Any, body: str, seed: int, seconds: float) -> Evaluation:
    import numpy as np
    program = runner.program
    scores = runner.fitness_scores()
    # through the fault boundary: an atom that raises here is faulted and left out
    atoms = {aid: st for aid in runner.instances if (st := runner.atom_state(aid)) is not None}
    strengths = {a.id: runner.strengths(a.id) for a in program.atoms
                 if any(len(ci.slots) > 1 for ci in a.inputs)}
    registers = {aid: dict(regs) for aid in runner.instances
                 if (regs := runner.atom_registers(aid)) is not None}
    fitness = {m: {g: float(np.mean(v)) for g, v in gs.items()} for m, gs in scores.items()}
    return Evaluation(body, seed, seconds, tuple(runner.trials), fitness, scores,
                      tuple(runner.faults), {"atoms": atoms, "strengths": strengths},
                      {aid: regs for aid, regs in registers.items() if regs})
