"""The semantic checker: small rules with stable codes, all problems reported at once.

Each rule is a function ``rule(ctx) -> Iterable[Diagnostic]`` listed in ``RULES``; ``check``
runs every rule and sorts what they found. Rules see the tree through the shared ``walk``
protocol and the ``Context`` indexes (who writes and who reads each key), never by re-parsing.
"""
from __future__ import annotations

import bisect
import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Callable, Iterable, Iterator

from ..stdlib_atoms.contract import AtomType, ParamKind, ParamSpec
from ..stdlib_atoms.registry import AtomRegistry
from . import nodes as n
from .bodyspec import BodySpec
from .budget import Budget, budget_problems
from .diagnostics import ERROR, WARNING, Diagnostic, sort_key
from .expressions import BUILTIN_NAMES, FUNCTIONS
from .params import param_value, written_keys
from .limits import MAX_ATOMS_PER_MOLECULE, MAX_EXPR_DEPTH, MAX_EXPR_NODES, expr_depth
from .parser import MAX_INT as _parser_max_int
from .memo import Memo
from .shapes import ShapeInfo, infer, initiator_problems, shape_problems

KNOWN_TAGS = {"reflex": "innate: can never be erased from the population",
              "frozen": "in long-term memory: callable, never mutated"}
#: metadata keys an evolved dump carries, with the Python type their value must have
META_KEYS: dict[str, tuple[type, ...]] = {
    "id": (str,), "parents": (tuple,), "generation": (int,), "op": (str,), "change": (str,),
    "fitness": (dict,), "seed": (int,), "made_by": (str,), "note": (str,), "source": (str,),
    "registers": (dict,), "trials": (int,),
    # what the dumps of a run add (molc.evolve.dumps): fitness in the population, LTM, best
    "n": (dict,), "actor_fitness": (float, int), "game_fitness": (float, int),
    "penalty": (float, int), "ltm": (int,), "best_on": (tuple,),
    # the run's generation an offspring was born in (part of its id: molc.evolve.loop)
    "born": (int,),
}
#: diagnostics of one code shown per file; the last says how many more there are (a generated
#: file can repeat one mistake tens of thousands of times, and each costs a did-you-mean)
MAX_PER_CODE = 50
#: names listed in one W0203 message
MAX_LISTED = 5


@dataclass(frozen=True)
class Where:
    """An atom and the molecule it stands in."""

    molecule: n.Molecule
    atom: n.Atom


@dataclass
class Context:
    """A module under check, with indexes that several rules share."""

    module: n.Module
    registry: AtomRegistry
    body: BodySpec
    filename: str = "<string>"
    found: list[Diagnostic] = field(default_factory=list)
    #: how many diagnostics of each code the rules raised (shown or not)
    counts: dict[str, int] = field(default_factory=dict)
    budget: Budget = field(default_factory=Budget)
    #: per-node work kept across the modules of a batch (:class:`~molc.dsl.memo.Memo`)
    memo: Memo | None = None

    @property
    def usable_memo(self) -> Memo | None:
        """The memo if it serves this registry and body, else None."""
        m = self.memo
        return m if m is not None and m.serves(self.registry, self.body) else None

    def diag(self, code: str, message: str, node: n.Node | None, *, severity: str = ERROR,
             help: str | Callable[[], str | None] | None = None,
             notes: tuple[str, ...] = ()) -> Diagnostic:
        """A diagnostic at ``node``. Past ``MAX_PER_CODE`` of one code it is only counted
        (``check`` drops it and says how many more), and a callable ``help`` (a did-you-mean
        search) is called only for a diagnostic that will be shown."""
        self.counts[code] = self.counts.get(code, 0) + 1
        if self.counts[code] > MAX_PER_CODE:
            return _HIDDEN
        if callable(help):
            help = help() or None
        span = node.span if node is not None else None
        line, col = (span.line, span.col) if span else (1, 1)
        end_line, end_col = (span.end_line, span.end_col) if span else (None, None)
        return Diagnostic(code, message, line, col, end_line, end_col, severity, help,
                          self.filename, notes)

    def atoms(self) -> Iterator[Where]:
        memo = self.usable_memo
        for mol in self.module.molecules:
            if memo is None:
                for atom in mol.atoms:
                    yield Where(mol, atom)
                continue
            where = memo.get("where", mol)
            if where is None:
                where = [Where(mol, atom) for atom in mol.atoms]
                memo.put("where", mol, where)
            yield from where

    def atom_type(self, atom: n.Atom) -> type[AtomType] | None:
        return self.registry.get(atom.transfer.type_name)

    @cached_property
    def writers(self) -> dict[str, list[Where]]:
        """Each key written in the module, with the atoms that write it."""
        out: dict[str, list[Where]] = {}
        memo = self.usable_memo
        for mol in self.module.molecules:
            pairs = memo.get("writers", mol) if memo is not None else None
            if pairs is None:
                pairs = [(self.body.resolve(key), Where(mol, a)) for a in mol.atoms
                         for key in written_keys(a, self.registry, self.memo)]
                if memo is not None:
                    memo.put("writers", mol, pairs)
            for key, w in pairs:
                out.setdefault(key, []).append(w)
        return out

    @cached_property
    def readers(self) -> set[str]:
        memo = self.usable_memo
        keys: set[str] = set()
        for mol in self.module.molecules:
            reads = memo.get("reads", mol) if memo is not None else None
            if reads is None:
                reads = frozenset(self.body.resolve(s.key) for a in mol.atoms for i in a.inputs
                                  for s in i.sources)
                if memo is not None:
                    memo.put("reads", mol, reads)
            keys |= reads
        keys |= {self.body.resolve(m.fitness.key) for m in self.module.molecules if m.fitness}
        return keys

    def readable(self, key: str) -> bool:
        k = self.body.resolve(key)
        return k in self.body.sensors or k in self.body.motors or k in self.writers

    def known_keys(self) -> list[str]:
        return [*self.body.sensors, *self.body.motors, *self.writers]

    @cached_property
    def _reserved(self) -> tuple[str, ...]:
        return self.body.reserved_prefixes

    def owns(self, key: str) -> bool:
        """``body.owns``, with the body's prefixes computed once per check, not once per key."""
        k = self.body.resolve(key)
        return k in self.body.sensors or k in self.body.motors or k.startswith(self._reserved)

    @cached_property
    def key_index(self) -> "_Nearby":
        """Every readable key, indexed for did-you-mean (built once, not once per read)."""
        return _Nearby(self.known_keys())

    @cached_property
    def writer_index(self) -> "_Nearby":
        return _Nearby(self.writers)

    @cached_property
    def shapes(self) -> ShapeInfo:
        """The inferred shape of every key and port (see ``shapes.py``)."""
        return infer(self)


class _Nearby:
    """Words indexed for did-you-mean: a few candidates are scanned whole; of many (tens of
    thousands of keys in a generated file), only those next to the word in sorted order and in
    sorted order of the reversed words, which share its longest prefixes and suffixes. So a
    suggestion costs O(log n + window), not a difflib comparison with every key."""

    WINDOW = 64

    def __init__(self, words: Iterable[str]) -> None:
        self.words = sorted(set(words))
        self.reversed = sorted(w[::-1] for w in self.words)

    def near(self, word: str) -> list[str]:
        if len(self.words) <= 8 * self.WINDOW:
            return self.words
        out: set[str] = set()
        for seq, probe, flip in ((self.words, word, False), (self.reversed, word[::-1], True)):
            i = bisect.bisect_left(seq, probe)
            for w in seq[max(0, i - self.WINDOW):i + self.WINDOW]:
                out.add(w[::-1] if flip else w)
        return sorted(out)


#: the largest magnitude of a number given to a parameter without a stated range (the parser's
#: limit for whole numbers): hill_climber(low=-1e308, high=1e308) passed check and could not be
#: built (NumPy refuses a range high - low that overflows)
MAX_PARAM_MAGNITUDE = float(_parser_max_int)


def _magnitude_problem(spec: ParamSpec, value: Any) -> str | None:
    """Why a number of a parameter whose ParamSpec states no bound is too large, or None."""
    if spec.kind not in (ParamKind.FLOAT, ParamKind.FLOATS) or \
            (spec.low is not None and spec.high is not None):
        return None
    bad = next((v for v in (value if isinstance(value, tuple) else (value,))
                if abs(v) > MAX_PARAM_MAGNITUDE), None)
    if bad is None:
        return None
    return (f"is {bad:g}; numbers of a parameter without a stated range must lie within "
            f"±{MAX_PARAM_MAGNITUDE:.0e}")


def _suggest(word: str, candidates: Iterable[str] | _Nearby) -> str | None:
    pool = candidates.near(word) if isinstance(candidates, _Nearby) else list(candidates)
    close = difflib.get_close_matches(word, pool, n=1, cutoff=0.6)
    return f"did you mean `{close[0]}`?" if close else None


# ---------------------------------------------------------------- rules

def _per_atom(ctx: Context, table: str, rule_of: Callable[[Context, Where], Iterable[Diagnostic]],
              key: Callable[[n.Molecule], Any] = lambda m: None) -> Iterator[Diagnostic]:
    """A rule that is a function of each atom (and ``key`` of its molecule) alone. With a memo,
    what it asks ``diag`` for is recorded once per molecule's atoms and replayed through this
    context's ``diag`` (so the counts, the cap and the did-you-mean are as if found anew): a
    batch of mutants shares almost all its molecules (:class:`~molc.dsl.memo.Memo`)."""
    memo = ctx.usable_memo
    for mol in ctx.module.molecules:
        if memo is None:
            for atom in mol.atoms:
                yield from rule_of(ctx, Where(mol, atom))
            continue
        yield from _replayed(ctx, memo, f"{table}/{key(mol)}", mol.atoms, lambda c, m=mol: (
            d for atom in m.atoms for d in rule_of(c, Where(m, atom))))


def _replayed(ctx: Context, memo: Memo, table: str, nodes: tuple[n.Node, ...],
              found: Callable[[Context], Iterable[Diagnostic]]) -> Iterator[Diagnostic]:
    """What ``found`` (a function of ``nodes`` alone) asks ``diag`` for, recorded once in the
    memo and replayed through this context's ``diag``."""
    calls = memo.get_group(table, nodes)
    if calls is None:
        rec = _Recorder(ctx)
        for _ in found(rec):  # type: ignore[arg-type]
            pass
        calls = rec.calls
        memo.put_group(table, nodes, calls)
    for args, kwargs in calls:
        yield ctx.diag(*args, **kwargs)


class _Recorder:
    """A context whose ``diag`` records what it is asked (for :func:`_per_atom`); the rest is
    the context's own (registry, body, atom types). A did-you-mean is worked out at once: it
    is a function of the atom, and its closure may name a loop variable that moves on."""

    def __init__(self, ctx: Context) -> None:
        self._ctx = ctx
        self.calls: list[tuple[tuple, dict]] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._ctx, name)

    def diag(self, *args: Any, **kwargs: Any) -> Diagnostic:
        if callable(kwargs.get("help")):
            kwargs["help"] = kwargs["help"]() or None
        self.calls.append((args, kwargs))
        return _HIDDEN


Rule = Callable[[Context], Iterable[Diagnostic]]
RULES: list[Rule] = []


def rule(fn: Rule) -> Rule:
    RULES.append(fn)
    return fn


@rule
def file_level(ctx: Context) -> Iterator[Diagnostic]:
    if not ctx.module.molecules:
        yield ctx.diag("E0011", "the file holds no actor or game molecule", None,
                       help="start one with `actor NAME {` or `game NAME {`")
    if ctx.module.version not in (None, n.LANGUAGE_VERSION):
        yield ctx.diag("E0013", f"language version {ctx.module.version} is not supported; this "
                       f"molc reads version {n.LANGUAGE_VERSION}", ctx.module,
                       help=f"write `language {n.LANGUAGE_VERSION}`")
    seen: dict[str, n.Molecule] = {}
    for mol in ctx.module.molecules:
        if mol.name in seen:
            first = seen[mol.name].span
            yield ctx.diag("E0107", f"molecule `{mol.name}` is defined twice", mol,
                           notes=(f"first defined at {first.line}:{first.col}",) if first else ())
        else:
            seen[mol.name] = mol


@rule
def molecule_shape(ctx: Context) -> Iterator[Diagnostic]:
    for mol in ctx.module.molecules:
        for tag in mol.tags:
            if tag not in KNOWN_TAGS:
                yield ctx.diag("E0116", f"unknown tag `{tag}`", mol,
                               help=lambda: _suggest(tag, KNOWN_TAGS) or
                               "known tags: " + ", ".join(KNOWN_TAGS))
        if mol.kind == "game" and mol.fitness is None:
            yield ctx.diag("E0113", f"game `{mol.name}` has no fitness output", mol,
                           help="end it with `fitness max <- KEY` (or `min`), KEY written by one "
                           "of its atoms")
        if mol.kind == "actor" and mol.fitness is not None:
            yield ctx.diag("E0121", f"actor `{mol.name}` has a fitness line; only games score",
                           mol.fitness, help="move the scoring atoms into a `game` molecule")
        if len(mol.atoms) > MAX_ATOMS_PER_MOLECULE:
            yield ctx.diag("E0014", f"molecule `{mol.name}` has {len(mol.atoms)} atoms; the limit "
                           f"is {MAX_ATOMS_PER_MOLECULE}", mol)
        seen: dict[str, n.Atom] = {}
        for atom in mol.atoms:
            if atom.name in seen:
                first = seen[atom.name].span
                yield ctx.diag("E0106", f"atom `{atom.name}` is defined twice in `{mol.name}`",
                               atom, notes=(f"first defined at {first.line}:{first.col}",)
                               if first else ())
            else:
                seen[atom.name] = atom
        if mol.fitness is not None and not ctx.readable(mol.fitness.key):
            yield ctx.diag("E0108", f"the fitness reads `{mol.fitness.key}`, which no atom writes",
                           mol.fitness, help=lambda: _suggest(mol.fitness.key, ctx.writer_index))


def _meta_problems(ctx: Context, entries: tuple[n.MetaEntry, ...]) -> Iterator[Diagnostic]:
    seen = set()
    for e in entries:
        if e.key in seen:
            yield ctx.diag("E0117", f"metadata `{e.key}` is given twice", e)
        seen.add(e.key)
        if e.key not in META_KEYS:
            yield ctx.diag("W0204", f"unknown metadata key `{e.key}` (kept as it is)", e,
                           severity=WARNING, help=lambda: _suggest(e.key, META_KEYS))
            continue
        value = n.from_literal(e.value)
        if isinstance(e.value, n.Symbol) or not isinstance(value, META_KEYS[e.key]) or \
                isinstance(value, bool):
            kind = META_KEYS[e.key][0].__name__
            words = {"str": "a quoted string", "int": "a whole number", "tuple": "a list",
                     "dict": "a map {name = value, ...}"}
            yield ctx.diag("E0117", f"metadata `{e.key}` must be {words[kind]}", e.value or e)
        elif e.key == "parents" and not all(isinstance(p, n.String) for p in e.value.items):
            yield ctx.diag("E0117", "metadata `parents` must list quoted ids", e.value)
        elif e.key == "generation" and value < 0:
            yield ctx.diag("E0117", "metadata `generation` cannot be negative", e.value)


@rule
def metadata(ctx: Context) -> Iterator[Diagnostic]:
    memo = ctx.usable_memo
    for mol in ctx.module.molecules:
        if memo is None:
            yield from _meta_problems(ctx, mol.meta)
            for atom in mol.atoms:
                yield from _meta_problems(ctx, atom.meta)
            continue
        # the molecule's entries, then its atoms' (kept apart: a reader rewired to a copy's
        # keys keeps its meta, a stamped offspring its parent's atoms)
        yield from _replayed(ctx, memo, "metadata", mol.meta,
                             lambda c, m=mol: _meta_problems(c, m.meta))
        yield from _replayed(ctx, memo, "atom_metadata", mol.atoms, lambda c, m=mol: (
            d for a in m.atoms for d in _meta_problems(c, a.meta)))


@rule
def atom_types_and_params(ctx: Context) -> Iterator[Diagnostic]:
    # a function of the atom and its molecule's kind (the types' roles)
    yield from _per_atom(ctx, "types_and_params", _types_and_params, lambda m: m.kind)


def _types_and_params(ctx: Context, w: Where) -> Iterator[Diagnostic]:
    atom, tr = w.atom, w.atom.transfer
    t = ctx.atom_type(atom)
    if t is None:
        yield ctx.diag("E0101", f"unknown atom type `{tr.type_name}`", tr,
                       help=lambda: _suggest(tr.type_name, ctx.registry.names())
                       or "`molc atoms` lists the types")
        return
    if w.molecule.kind not in t.roles:
        article = "an" if w.molecule.kind[:1] in "aeiou" else "a"
        yield ctx.diag("E0118", f"atom type `{t.name}` cannot stand in {article} "
                       f"{w.molecule.kind} molecule", tr, help="it may be used in: " + ", ".join(sorted(t.roles)))
    if not isinstance(tr, n.TypedTransfer):
        return
    given: dict[str, n.Param] = {}
    for p in tr.params:
        if p.name in given:
            yield ctx.diag("E0120", f"parameter `{p.name}` is given twice", p)
            continue
        given[p.name] = p
        spec = t.param(p.name)
        if spec is None:
            names = [s.name for s in t.params]
            yield ctx.diag("E0102", f"`{t.name}` has no parameter `{p.name}`", p,
                           help=lambda: _suggest(p.name, names) or
                           ("its parameters: " + ", ".join(names) if names else
                            f"`{t.name}` takes no parameters"))
            continue
        value, problem = param_value(spec, p.value)
        if problem is None:
            problem = spec.problem(value, ctx.body.joints) or _magnitude_problem(spec, value)
            if problem is not None and spec.kind in (ParamKind.JOINT, ParamKind.JOINTS):
                bad = value if isinstance(value, str) else next(
                    (j for j in value if j not in ctx.body.joints), None)
                yield ctx.diag("E0110", f"`{t.name}` parameter `{p.name}`: the "
                               f"{ctx.body.name} has no joint `{bad}`" if bad else
                               f"`{t.name}` parameter `{p.name}` {problem}", p.value,
                               help=lambda: _suggest(str(bad), ctx.body.joints) if bad else None)
                continue
            if problem is not None:
                yield ctx.diag("E0105", f"`{t.name}` parameter `{p.name}` {problem}", p.value,
                               help=lambda: (spec.kind is ParamKind.ENUM and
                                             _suggest(value, spec.choices)) or
                               f"{p.name}: {spec.describe()}")
            continue
        yield ctx.diag("E0104", f"`{t.name}` parameter `{p.name}` {problem}", p.value,
                       help=lambda: (spec.kind is ParamKind.ENUM and
                                     isinstance(p.value, n.Symbol) and
                                     _suggest(p.value.value, spec.choices)) or
                       f"{p.name}: {spec.describe()}")
    for spec in t.params:
        if spec.required and spec.name not in given:
            yield ctx.diag("E0103", f"`{t.name}` needs parameter `{spec.name}`", tr,
                           help=f"{spec.name}: {spec.doc or spec.describe()}")


@rule
def ports(ctx: Context) -> Iterator[Diagnostic]:
    yield from _per_atom(ctx, "ports", _ports)


def _ports(ctx: Context, w: Where) -> Iterator[Diagnostic]:
    atom = w.atom
    for kind, items in (("input", atom.inputs), ("output", atom.outputs),
                        ("register", atom.registers)):
        seen = set()
        for item in items:
            if item.name in seen:
                yield ctx.diag("E0120", f"{kind} `{item.name}` is given twice in atom "
                               f"`{atom.name}`", item)
            seen.add(item.name)
    t = ctx.atom_type(atom)
    if t is None:
        return
    if isinstance(atom.transfer, n.ExprTransfer):
        if len(atom.outputs) != 1:
            yield ctx.diag("E0115", f"expr atom `{atom.name}` must write exactly one output "
                           f"(it has {len(atom.outputs)})", atom,
                           help="add `out value -> KEY`" if not atom.outputs else
                           "split it into one expr atom per output")
        return
    declared_in = [p.name for p in t.inputs]
    for i in atom.inputs:
        if t.input(i.name) is None and not t.variadic_inputs:
            yield ctx.diag("E0115", f"`{t.name}` has no input `{i.name}`", i,
                           help=lambda: _suggest(i.name, declared_in) or
                           ("its inputs: " + ", ".join(declared_in) if declared_in
                            else f"`{t.name}` reads no inputs"))
    for p in t.inputs:
        if not p.optional and atom.input(p.name) is None:
            yield ctx.diag("E0115", f"atom `{atom.name}` ({t.name}) needs input `{p.name}`",
                           atom, help=f"add `in {p.name} <- KEY`")
    declared_out = [p.name for p in t.outputs]
    for o in atom.outputs:
        if t.output(o.name) is None:
            yield ctx.diag("E0115", f"`{t.name}` has no output `{o.name}`", o,
                           help=lambda: _suggest(o.name, declared_out) or
                           ("its outputs: " + ", ".join(declared_out) if declared_out
                            else f"`{t.name}` writes no `out` keys"))
    for r in atom.registers:
        spec = t.register_spec(r.name)
        if spec is None:
            names = [x.name for x in t.registers]
            yield ctx.diag("E0119", f"`{t.name}` has no register `{r.name}`", r,
                           help=lambda: _suggest(r.name, names) or
                           ("its registers: " + ", ".join(names) if names
                            else f"`{t.name}` keeps no registers"))
            continue
        fake = ParamSpec(r.name, spec.kind)
        _, problem = param_value(fake, r.value)
        if problem:
            yield ctx.diag("E0119", f"register `{r.name}` of `{t.name}` {problem}", r.value)


@rule
def sources_and_keys(ctx: Context) -> Iterator[Diagnostic]:
    memo = ctx.usable_memo
    for mol in ctx.module.molecules:
        if memo is None:
            for atom in mol.atoms:
                yield from _sources_of(ctx, atom)
            continue
        # a molecule found clean stays clean while every key it reads is still written (the
        # rest of what its atoms are checked for is a function of them alone)
        reads = memo.get_group("sources_clean", mol.atoms)
        if reads is not None and reads <= ctx.writers.keys():
            continue
        found = False
        for atom in mol.atoms:
            for d in _sources_of(ctx, atom):
                found = True
                yield d
        if not found:
            body = ctx.body
            memo.put_group("sources_clean", mol.atoms, frozenset(
                k for a in mol.atoms for i in a.inputs for s in i.sources
                if (k := body.resolve(s.key)) not in body.sensors and k not in body.motors))
    yield from _several_writers_and_unread(ctx)


def _sources_of(ctx: Context, atom: n.Atom) -> Iterator[Diagnostic]:
    """The sources, strengths and output keys of one atom."""
    body = ctx.body
    for inp in atom.inputs:
        strengths = [s.strength for s in inp.sources]
        given = [s for s in strengths if s is not None]
        if given and len(given) != len(strengths):
            yield ctx.diag("E0114", f"input `{inp.name}` gives strengths to some competing "
                           "sources but not to all", inp,
                           help="write `@ STRENGTH` after every source, or after none")
        elif any(not math.isfinite(s) or s < 0 for s in given):
            bad = next(s for s in inp.sources if s.strength is not None and
                       (not math.isfinite(s.strength) or s.strength < 0))
            yield ctx.diag("E0114", f"strength {bad.strength} of source `{bad.key}` is "
                           "negative", bad, help="strengths are non-negative weights")
        elif given and sum(given) <= 0:
            yield ctx.diag("E0114", f"the strengths of input `{inp.name}` add up to zero",
                           inp, help="give at least one source a positive strength")
        keys_seen = set()
        for s in inp.sources:
            if s.key in keys_seen:
                yield ctx.diag("W0205", f"source `{s.key}` is listed twice in input "
                               f"`{inp.name}`", s, severity=WARNING)
            keys_seen.add(s.key)
            if ctx.readable(s.key):
                continue
            k = body.resolve(s.key)
            if k.startswith("motor/"):
                yield ctx.diag("E0110", f"the {body.name} has no motor `{k}`", s,
                               help=lambda: _suggest(k, body.motors))
            else:
                what = "it is no sensor of the " + body.name if ctx.owns(k) else \
                    f"no atom writes it and it is not a sensor of the {body.name}"
                yield ctx.diag("E0108", f"input `{inp.name}` reads `{s.key}`: {what}", s,
                               help=lambda: _suggest(s.key, ctx.key_index))
    for out in atom.outputs:
        k = body.resolve(out.key)
        if k in body.sensors:
            yield ctx.diag("E0109", f"atom `{atom.name}` writes to the sensor key `{out.key}`",
                           out, help="sensor keys are written by the body only; write to a "
                           "key of your own, e.g. `" + atom.name + "/" + out.name + "`")
        elif k.startswith("motor/") and k not in body.motors:
            yield ctx.diag("E0110", f"the {body.name} has no motor `{k}`", out,
                           help=lambda: _suggest(k, body.motors))
        elif ctx.owns(k) and k not in body.motors:
            yield ctx.diag("E0109", f"`{out.key}` lies in the {body.name}'s sensor "
                           "namespace", out, help="choose a key outside " +
                           ", ".join(p for p in body.reserved_prefixes if p != "motor/"))


def _several_writers_and_unread(ctx: Context) -> Iterator[Diagnostic]:
    body = ctx.body
    for key, ws in ctx.writers.items():
        if len(ws) > 1:
            names = ", ".join(f"{x.molecule.name}.{x.atom.name}" for x in ws[:MAX_LISTED])
            if len(ws) > MAX_LISTED:
                names += f" and {len(ws) - MAX_LISTED:,} more"
            for x in ws[1:]:
                yield ctx.diag("W0203", f"`{key}` is written by several atoms ({names})", x.atom,
                               severity=WARNING, help="the key holds whichever write came "
                               "last in a tick, so its provenance is ambiguous; write a key of "
                               "your own per atom (an A-type copy does so for its `out` lines, "
                               "but a copy of a motor atom drives the same joints as its parent "
                               "and competes for them)")
        if key not in ctx.readers and not ctx.owns(key):
            for x in ws:
                out = next((o for o in x.atom.outputs if body.resolve(o.key) == key), None)
                yield ctx.diag("W0201", f"nothing reads `{key}`", out or x.atom, severity=WARNING)


def _expr_names(ctx: Context, atom: n.Atom, e: n.Expr, what: str) -> Iterator[Diagnostic]:
    scope = {i.name for i in atom.inputs} | {r.name for r in atom.registers} | set(BUILTIN_NAMES)
    count = 0
    for node in e.walk():
        count += 1
        if isinstance(node, n.Var) and node.name not in scope:
            yield ctx.diag("E0111", f"unknown name `{node.name}` in the {what} of atom "
                           f"`{atom.name}`", node, help=lambda: _suggest(node.name, scope) or
                           f"names in scope: {', '.join(sorted(scope))}; bind an input with "
                           f"`in {node.name} <- KEY`")
        elif isinstance(node, n.Call):
            f = FUNCTIONS.get(node.func)
            if f is None:
                yield ctx.diag("E0111", f"unknown function `{node.func}`", node,
                               help=lambda: _suggest(node.func, FUNCTIONS) or
                               "functions: " + ", ".join(sorted(FUNCTIONS)))
            elif len(node.args) not in f.arities:
                want = " or ".join(str(a) for a in f.arities)
                yield ctx.diag("E0112", f"`{node.func}` takes {want} argument(s), not "
                               f"{len(node.args)}", node, help=f"{node.func}: {f.doc}")
    deepest = expr_depth(e)
    if deepest > MAX_EXPR_DEPTH:
        yield ctx.diag("E0010", f"the {what} of atom `{atom.name}` is nested {deepest} deep; the "
                       f"limit is {MAX_EXPR_DEPTH}", atom, help="split it into several atoms")
    if count > MAX_EXPR_NODES:
        yield ctx.diag("E0014", f"the {what} of atom `{atom.name}` has {count} nodes; the limit "
                       f"is {MAX_EXPR_NODES}", atom)


@rule
def expressions(ctx: Context) -> Iterator[Diagnostic]:
    yield from _per_atom(ctx, "expressions", _expressions)


def _expressions(ctx: Context, w: Where) -> Iterator[Diagnostic]:
    """The expression rule for one atom (names, arities, size and depth; unused inputs)."""
    atom = w.atom
    used: set[str] = set()
    if isinstance(atom.transfer, n.ExprTransfer):
        yield from _expr_names(ctx, atom, atom.transfer.expr, "expression")
        used |= {x.name for x in atom.transfer.expr.walk() if isinstance(x, n.Var)}
    if atom.condition is not None:
        yield from _expr_names(ctx, atom, atom.condition, "condition")
        used |= {x.name for x in atom.condition.walk() if isinstance(x, n.Var)}
    if isinstance(atom.transfer, n.ExprTransfer):
        for i in atom.inputs:
            if i.name not in used:
                yield ctx.diag("W0202", f"input `{i.name}` of atom `{atom.name}` is never "
                               "used", i, severity=WARNING)


RULES.extend((shape_problems, initiator_problems, budget_problems))  # in their own modules


# ---------------------------------------------------------------- entry points

def check(module: n.Module, registry: AtomRegistry, body: BodySpec,
          filename: str = "<string>", budget: Budget | None = None,
          memo: Memo | None = None) -> list[Diagnostic]:
    """Every problem in ``module`` on ``body`` with the types of ``registry``, errors and
    warnings, sorted by position. The language has no default body: ``molc.api`` supplies one.
    ``budget`` bounds the estimated memory and tick time (default :class:`Budget`);
    ``memo`` (for a caller that checks many modules sharing most of their nodes, as variation
    does: :class:`~molc.dsl.memo.Memo`) saves work, never changes the result."""
    ctx = Context(module, registry, body, filename, budget=budget or Budget(), memo=memo)
    found: list[Diagnostic] = []
    for r in RULES:
        found.extend(d for d in r(ctx) if d is not _HIDDEN)
    found.sort(key=sort_key)
    return _say_how_many_more(found, ctx.counts)


#: what ``Context.diag`` returns past the cap (a real Diagnostic, so rules may use it freely)
_HIDDEN = Diagnostic("hidden", "not shown")


def _say_how_many_more(found: list[Diagnostic], counts: dict[str, int]) -> list[Diagnostic]:
    """The last diagnostic shown of each capped code notes how many more were found."""
    last = {d.code: i for i, d in enumerate(found)}
    for code, i in last.items():
        more = counts.get(code, 0) - MAX_PER_CODE
        if more > 0:
            d = found[i]
            found[i] = dataclasses.replace(d, notes=d.notes + (
                f"and {more:,} more {d.severity}(s) [{code}] like this, not shown",))
    return found
