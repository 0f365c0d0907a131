"""Hypothesis strategies for molecule syntax trees, reusable by every property test.

Two families:

* :func:`modules` (and :func:`molecules`, :func:`atoms`, :func:`exprs`, :func:`literals`, ...):
  random trees that are *syntactically* valid: ``parse(print_module(t)) == t`` must hold for
  each, but they mean nothing (unknown atom types, keys nobody writes, ...).
* :func:`valid_modules` (and :func:`valid_molecule_sets`): random trees that also pass ``check``
  with zero errors against the standard registry and the NAO body: real atom types with
  parameters drawn from their ``ParamSpec``s, every input bound to a sensor (or an ALMemory alias
  of one) or to a key an earlier atom writes, outputs to fresh keys of their own, and every game
  ends with a fitness line reading a key one of its atoms writes. Warnings (W02xx) may occur.

Expressions are put in the parser's canonical form with :func:`molc.dsl.nodes.normalize`
(``-`` applied to a number is a negative ``Num``). Names avoid the language's keywords.
"""
from __future__ import annotations

import math
import string
from functools import lru_cache

from hypothesis import assume
from hypothesis import strategies as st

from molc.dsl import nodes as n
from molc.dsl.checker import KNOWN_TAGS, MAX_EXPR_DEPTH, check
from molc.dsl.expressions import BUILTIN_NAMES, FUNCTIONS
from molc.dsl.parser import MAX_INT

#: words a name may not be (the grammar's keywords, and the literals/operators spelt as words)
KEYWORDS = frozenset("language actor game atom meta fitness expr in out reg when max min true "
                     "false and or not".split())
#: first segments of keys that the NAO body reserves (a fresh key must avoid them)
RESERVED_ROOTS = frozenset({"sense", "vision", "motor", "Device"})

_FIRST = string.ascii_letters + "_"
_REST = string.ascii_letters + string.digits + "_"


# ---------------------------------------------------------------- names, keys, numbers

@lru_cache(maxsize=None)
def names(max_size: int = 10) -> st.SearchStrategy[str]:
    """A NAME of the grammar that is no keyword."""
    return st.builds(lambda a, b: a + b, st.sampled_from(_FIRST),
                     st.text(_REST, max_size=max_size - 1)).filter(lambda s: s not in KEYWORDS)


@lru_cache(maxsize=None)
def keys() -> st.SearchStrategy[str]:
    """A working-memory KEY: ``name(/segment)*``, ALMemory style."""
    segment = st.text(_REST, min_size=1, max_size=8)
    return st.builds(lambda head, rest: "/".join([head, *rest]), names(8),
                     st.lists(segment, max_size=3))


def finite_floats() -> st.SearchStrategy[float]:
    return st.floats(allow_nan=False, allow_infinity=False)


def ints() -> st.SearchStrategy[int]:
    """Whole numbers the parser accepts (|x| <= MAX_INT)."""
    return st.one_of(st.integers(-1000, 1000), st.integers(-MAX_INT, MAX_INT))


@lru_cache(maxsize=None)
def strings() -> st.SearchStrategy[str]:
    """Text for a quoted string: anything but control characters other than \\n and \\t
    (which the printer escapes) and lone surrogates."""
    return st.text(st.one_of(st.characters(blacklist_categories=("Cc", "Cs")),
                             st.sampled_from('\n\t"\\#{}')), max_size=12)


# ---------------------------------------------------------------- literals

@lru_cache(maxsize=None)
def literals(max_leaves: int = 8) -> st.SearchStrategy[n.Literal]:
    """Parameter, register and metadata values: every literal kind, lists and nested maps."""
    leaves = st.one_of(
        st.builds(n.Number, ints()),
        st.builds(n.Number, finite_floats()),
        st.builds(n.Bool, st.booleans()),
        st.builds(n.String, strings()),
        st.builds(n.Symbol, names()),
    )

    def extend(children):
        return st.one_of(
            st.builds(lambda xs: n.ListLit(tuple(xs)), st.lists(children, max_size=4)),
            st.builds(lambda kv: n.MapLit(tuple(kv)),
                      st.lists(st.tuples(names(), children), max_size=4)),
        )
    return st.recursive(leaves, extend, max_leaves=max_leaves)


# ---------------------------------------------------------------- expressions

_BINARY = ("+", "-", "*", "/", "%", "**", "<", "<=", ">", ">=", "==", "!=", "and", "or")


@lru_cache(maxsize=None)
def exprs(variables: st.SearchStrategy[str] | None = None, *, any_call: bool = True,
          valid_calls: bool = False, max_leaves: int = 12,
          numbers: st.SearchStrategy[float] | None = None) -> st.SearchStrategy[n.Expr]:
    """Random expression trees in canonical form (``normalize``d).

    ``variables`` draws the names of ``Var`` leaves (default: any non-keyword name);
    ``valid_calls`` restricts calls to the functions of the language at one of their arities
    (what the checker accepts); otherwise calls may name anything with any number of arguments
    (``any_call=False`` leaves calls out)."""
    var_names = variables if variables is not None else names()
    nums = numbers if numbers is not None else st.one_of(
        st.integers(-100, 100).map(float), finite_floats(),
        st.floats(-10.0, 10.0, allow_nan=False))
    leaves = st.one_of(st.builds(n.Num, nums), st.builds(n.Var, var_names))
    known = sorted(FUNCTIONS)

    def extend(children):
        options = [
            st.builds(n.Unary, st.sampled_from(("-", "not")), children),
            st.builds(n.Binary, st.sampled_from(_BINARY), children, children),
            st.builds(n.Index, children, children),
            st.builds(lambda xs: n.Vector(tuple(xs)), st.lists(children, max_size=3)),
        ]
        if valid_calls:
            options.append(st.sampled_from(known).flatmap(
                lambda f: st.sampled_from(FUNCTIONS[f].arities).flatmap(
                    lambda k: st.lists(children, min_size=k, max_size=k).map(
                        lambda args: n.Call(f, tuple(args))))))
        elif any_call:
            options.append(st.builds(lambda f, args: n.Call(f, tuple(args)),
                                     st.one_of(st.sampled_from(known), names()),
                                     st.lists(children, max_size=3)))
        return st.one_of(*options)
    return st.recursive(leaves, extend, max_leaves=max_leaves).map(n.normalize)


# ---------------------------------------------------------------- syntactically valid trees

@lru_cache(maxsize=None)
def meta_entries(max_size: int = 3) -> st.SearchStrategy[tuple[n.MetaEntry, ...]]:
    return st.lists(st.builds(n.MetaEntry, names(), literals()), max_size=max_size).map(tuple)


@lru_cache(maxsize=None)
def sources() -> st.SearchStrategy[tuple[n.Source, ...]]:
    """One source, or competing sources with strengths on all, some or none."""
    strength = st.one_of(st.none(), finite_floats(), st.floats(0.0, 1.0))
    return st.lists(st.builds(n.Source, keys(), strength), min_size=1, max_size=3).map(tuple)


@st.composite
def atoms(draw, exprs_: st.SearchStrategy[n.Expr] | None = None) -> n.Atom:
    """An atom: typed (any type name, any params) or expr, with inputs (competing sources),
    outputs, registers, an optional condition and metadata."""
    e = exprs_ if exprs_ is not None else exprs()
    if draw(st.booleans()):
        params = draw(st.lists(st.builds(n.Param, names(), literals()), max_size=4))
        transfer: n.Transfer = n.TypedTransfer(draw(names()), tuple(params))
    else:
        transfer = n.ExprTransfer(draw(e))
    inputs = draw(st.lists(st.builds(n.Input, names(), sources()), max_size=3))
    outputs = draw(st.lists(st.builds(n.Output, names(), keys()), max_size=3))
    registers = draw(st.lists(st.builds(n.Register, names(), literals()), max_size=2))
    condition = draw(st.one_of(st.none(), e))
    return n.Atom(draw(names()), transfer, tuple(inputs), tuple(outputs), tuple(registers),
                  condition, draw(meta_entries(2)))


@st.composite
def molecules(draw) -> n.Molecule:
    kind = draw(st.sampled_from(("actor", "game")))
    fitness = draw(st.one_of(st.none(), st.builds(n.Fitness, st.sampled_from(("max", "min")),
                                                   keys())))
    return n.Molecule(kind, draw(names()), tuple(draw(st.lists(atoms(), max_size=4))),
                      tuple(draw(st.lists(names(), max_size=3))), fitness, draw(meta_entries()))


def modules() -> st.SearchStrategy[n.Module]:
    """Syntactically valid modules (the language version is any whole number the header can
    hold: a module always has one, since the parser fills in the default)."""
    version = st.one_of(st.just(n.LANGUAGE_VERSION), st.integers(0, MAX_INT))
    return st.builds(lambda ms, v: n.Module(tuple(ms), v), st.lists(molecules(), max_size=4),
                     version)


# ---------------------------------------------------------------- trees that pass `check`

@lru_cache(maxsize=1)
def _world():
    from molc.interpreter.bodies.nao_spec import nao_body_spec
    from molc.stdlib_atoms import standard_registry
    return standard_registry(plugins=False), nao_body_spec()


def _number_in(spec, integer: bool) -> st.SearchStrategy[n.Number]:
    lo, hi = spec.low, spec.high
    if integer:
        lo_i = math.ceil(lo) if lo is not None else -1000
        hi_i = math.floor(hi) if hi is not None else 1000
        return st.integers(lo_i, max(lo_i, hi_i)).map(n.Number)
    lo_f = lo if lo is not None else -1e6
    hi_f = hi if hi is not None else 1e6
    return st.one_of(st.floats(lo_f, hi_f, allow_nan=False, allow_infinity=False),
                     st.sampled_from([lo_f, hi_f])).map(n.Number)


def param_literals(spec, joints: tuple[str, ...]) -> st.SearchStrategy[n.Literal]:
    """A literal that ``spec`` accepts (``ParamSpec.problem`` finds nothing wrong)."""
    from molc.stdlib_atoms.contract import ParamKind as K
    k = spec.kind
    if k is K.FLOAT:
        return _number_in(spec, integer=False)
    if k is K.INT:
        return _number_in(spec, integer=True)
    if k is K.BOOL:
        return st.builds(n.Bool, st.booleans())
    if k is K.STR:
        return st.builds(n.String, strings())
    if k is K.ENUM:
        return st.sampled_from(spec.choices).map(n.Symbol)
    if k is K.JOINT:
        return st.sampled_from(joints).map(n.Symbol)
    hi_len = spec.max_len if spec.max_len is not None else spec.min_len + 4
    if k is K.JOINTS:
        return st.lists(st.sampled_from(joints), min_size=max(1, spec.min_len),
                        max_size=max(1, min(hi_len, len(joints))), unique=True).map(
            lambda js: n.ListLit(tuple(n.Symbol(j) for j in js)))
    if k is K.FLOATS:
        return st.lists(_number_in(spec, integer=False), min_size=spec.min_len,
                        max_size=max(spec.min_len, hi_len)).map(lambda xs: n.ListLit(tuple(xs)))
    if k is K.KEYS:
        return st.lists(keys().map(n.String), min_size=spec.min_len,
                        max_size=max(spec.min_len, hi_len)).map(lambda xs: n.ListLit(tuple(xs)))
    raise AssertionError(f"no strategy for parameter kind {k}")


def _register_literal(kind) -> st.SearchStrategy[n.Literal]:
    from molc.stdlib_atoms.contract import ParamSpec
    return param_literals(ParamSpec("r", kind), _world()[1].joints)


#: metadata keys a dump carries, with a strategy for a value of the right type
def _valid_meta_values() -> dict[str, st.SearchStrategy[n.Literal]]:
    text = st.builds(n.String, strings())
    fitness_map = st.lists(st.tuples(names(), st.one_of(
        st.builds(n.Number, finite_floats()),
        st.lists(st.tuples(names(), st.builds(n.Number, finite_floats())), max_size=3).map(
            lambda kv: n.MapLit(tuple(kv))))), max_size=3).map(lambda kv: n.MapLit(tuple(kv)))
    return {
        "id": text, "op": text, "change": text, "made_by": text, "note": text, "source": text,
        "parents": st.lists(text, max_size=3).map(lambda xs: n.ListLit(tuple(xs))),
        "generation": st.integers(0, 10 ** 6).map(n.Number),
        "seed": st.integers(-2 ** 31, 2 ** 31).map(n.Number),
        "fitness": fitness_map,
        "registers": st.lists(st.tuples(names(), literals(4)), max_size=2).map(
            lambda kv: n.MapLit(tuple(kv))),
    }


@st.composite
def valid_meta(draw, max_size: int = 3) -> tuple[n.MetaEntry, ...]:
    values = _valid_meta_values()
    chosen = draw(st.lists(st.sampled_from(sorted(values)), max_size=max_size, unique=True))
    return tuple(n.MetaEntry(k, draw(values[k])) for k in chosen)


def _in_scope(template: n.Expr, scope_names: list[str]) -> n.Expr:
    """Rename the placeholder variables ``_0``, ``_1``, ... of a template into ``scope_names``."""
    def rename(x: n.Node) -> n.Node:
        if isinstance(x, n.Var):
            return n.Var(scope_names[int(x.name[1:]) % len(scope_names)])
        return x
    return n.transform(template, rename)


@lru_cache(maxsize=None)
def _templates(max_leaves: int) -> st.SearchStrategy[n.Expr]:
    return exprs(st.integers(0, 7).map(lambda i: f"_{i}"), valid_calls=True,
                 max_leaves=max_leaves)


def valid_exprs(scope_names: list[str], max_leaves: int = 10) -> st.SearchStrategy[n.Expr]:
    """Expressions the checker accepts in a scope: names from ``scope_names``, known functions
    at a valid arity."""
    return _templates(max_leaves).map(lambda e: _in_scope(e, list(scope_names)))


class _Scope:
    """What a molecule under construction may read, and which keys are taken."""

    def __init__(self, readable: list[str], taken: set[str]) -> None:
        self.readable = readable
        self.taken = taken

    def fresh_key(self, draw, *parts: str) -> str:
        head = draw(names(8).filter(lambda s: s not in RESERVED_ROOTS))
        key = "/".join([head, *parts])
        i = 1
        while key in self.taken:
            key = "/".join([head, *parts]) + f"_{i}"
            i += 1
        self.taken.add(key)
        return key


@st.composite
def _valid_sources(draw, scope: _Scope) -> tuple[n.Source, ...]:
    keys_ = draw(st.lists(st.sampled_from(scope.readable), min_size=1, max_size=3, unique=True))
    if len(keys_) > 1 and draw(st.booleans()):
        weights = draw(st.lists(st.floats(0.0, 1.0), min_size=len(keys_), max_size=len(keys_))
                       .filter(lambda ws: sum(ws) > 0))
        return tuple(n.Source(k, w) for k, w in zip(keys_, weights))
    return tuple(n.Source(k) for k in keys_)


@st.composite
def _valid_typed_atom(draw, t, name: str, scope: _Scope) -> n.Atom:
    registry, body = _world()
    params = []
    for spec in t.params:
        if spec.required or draw(st.integers(0, 2)) == 0:
            params.append(n.Param(spec.name, draw(param_literals(spec, body.joints))))
    # a range given by two parameters: keep it ordered, as a researcher would write it
    by_name = {p.name: p for p in params}
    if "low" in by_name and "high" in by_name:
        lo, hi = by_name["low"].value.value, by_name["high"].value.value
        if lo > hi:
            params = [n.Param(p.name, n.Number(hi if p.name == "low" else lo))
                      if p.name in ("low", "high") else p for p in params]
    params = draw(st.permutations(params))
    inputs = []
    for port in t.inputs:
        if not port.optional or draw(st.booleans()):
            inputs.append(n.Input(port.name, draw(_valid_sources(scope))))
    if t.variadic_inputs and draw(st.integers(0, 3)) == 0:
        taken = {i.name for i in inputs}
        extra = draw(names(6).filter(lambda s: s not in taken))
        inputs.append(n.Input(extra, draw(_valid_sources(scope))))
    outputs = []
    for port in t.outputs:
        if draw(st.integers(0, 3)) > 0:
            outputs.append(n.Output(port.name, scope.fresh_key(draw, name, port.name)))
    registers = []
    for spec in t.registers:
        if draw(st.integers(0, 3)) == 0:
            registers.append(n.Register(spec.name, draw(_register_literal(spec.kind))))
    names_in = [i.name for i in inputs]
    condition = None
    if names_in and draw(st.integers(0, 3)) == 0:
        condition = draw(valid_exprs(names_in + sorted(BUILTIN_NAMES), 6))
    return n.Atom(name, n.TypedTransfer(t.name, tuple(params)), tuple(inputs), tuple(outputs),
                  tuple(registers), condition, draw(valid_meta(2)))


@st.composite
def _valid_expr_atom(draw, name: str, scope: _Scope) -> n.Atom:
    in_names = draw(st.lists(names(6), min_size=1, max_size=3, unique=True))
    inputs = tuple(n.Input(i, draw(_valid_sources(scope))) for i in in_names)
    registers: tuple[n.Register, ...] = ()
    if draw(st.integers(0, 5)) == 0:
        reg = draw(names(6).filter(lambda s: s not in in_names))
        registers = (n.Register(reg, n.Number(draw(st.floats(-10, 10)))),)
    scope_names = in_names + [r.name for r in registers] + sorted(BUILTIN_NAMES)
    e = draw(valid_exprs(scope_names, 10))
    condition = None
    if draw(st.integers(0, 3)) == 0:
        condition = draw(valid_exprs(scope_names, 5))
    out = (n.Output("value", scope.fresh_key(draw, name)),)
    return n.Atom(name, n.ExprTransfer(e), inputs, out, registers, condition, draw(valid_meta(1)))


@st.composite
def valid_molecule(draw, kind: str, name: str, scope: _Scope) -> n.Molecule:
    """One actor or game molecule that passes ``check`` given what ``scope`` makes readable;
    the keys it writes are added to ``scope``."""
    registry, body = _world()
    types = [t for t in registry if kind in t.roles and t.name != "expr"]
    atoms_: list[n.Atom] = []
    atom_names = draw(st.lists(names(8), min_size=1, max_size=5, unique=True))
    for i, aname in enumerate(atom_names):
        if draw(st.integers(0, 2)) == 0:
            atom = draw(_valid_expr_atom(aname, scope))
        else:
            t = draw(st.sampled_from(types))
            atom = draw(_valid_typed_atom(t, aname, scope))
        if kind == "game" and i == len(atom_names) - 1 and not any(
                a.outputs for a in [*atoms_, atom]):
            atom = draw(_valid_expr_atom(aname, scope))  # a game scores a key it writes
        atoms_.append(atom)
        scope.readable.extend(o.key for o in atom.outputs)
    fitness = None
    if kind == "game":
        written = [o.key for a in atoms_ for o in a.outputs]
        fitness = n.Fitness(draw(st.sampled_from(("max", "min"))), draw(st.sampled_from(written)))
    tags = tuple(draw(st.lists(st.sampled_from(sorted(KNOWN_TAGS)), max_size=2, unique=True)))
    return n.Molecule(kind, name, tuple(atoms_), tags, fitness, draw(valid_meta()))


@st.composite
def valid_modules(draw, max_molecules: int = 4) -> n.Module:
    """A module of actors and games that ``check`` passes with zero errors (standard registry,
    NAO body). Inputs read sensors (sometimes by an ALMemory alias) or keys written by earlier
    atoms; outputs write fresh keys; games score a key one of their atoms writes."""
    _, body = _world()
    sensors = sorted(body.sensors)
    aliases = sorted(body.aliases)
    readable = draw(st.lists(st.sampled_from(sensors), min_size=2, max_size=8, unique=True))
    if draw(st.booleans()):
        readable.append(draw(st.sampled_from(aliases)))
    scope = _Scope(readable, set())
    mol_names = draw(st.lists(names(), min_size=1, max_size=max_molecules, unique=True))
    mols = [draw(valid_molecule(draw(st.sampled_from(("actor", "game"))), m, scope))
            for m in mol_names]
    module = n.Module(tuple(mols), n.LANGUAGE_VERSION)
    # the wiring above ignores shapes, initiators and cost: keep the modules those rules pass
    registry, _ = _world()
    assume(not {d.code for d in check(module, registry, body)} & WHOLE_MODULE_CODES)
    return module


#: codes of rules over the whole wiring (shapes along keys, an initiator, the budget)
WHOLE_MODULE_CODES = frozenset({"E0122", "E0123", "E0124", "E0125", "E0126", "E0127", "E0128"})


def depth_ok(e: n.Expr) -> bool:
    """Whether an expression is within the parser's nesting limit."""
    from molc.dsl.checker import expr_depth
    return expr_depth(e) <= MAX_EXPR_DEPTH


__all__ = ["KEYWORDS", "names", "keys", "finite_floats", "ints", "strings", "literals", "exprs", "valid_exprs",
           "meta_entries", "sources", "atoms", "molecules", "modules", "param_literals",
           "valid_meta", "valid_molecule", "valid_modules", "depth_ok"]

