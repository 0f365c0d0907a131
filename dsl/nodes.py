"""The typed syntax tree of the molecule language.

Nodes are frozen dataclasses whose children are tuples, so a tree is immutable and hashable and
every variation operator builds a new tree (``dataclasses.replace``). Each node carries the
``Span`` of the text it came from; spans take no part in equality, so ``parse(print(t)) == t``.
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, TypeVar, Union

LANGUAGE_VERSION = 1


@dataclass(frozen=True)
class Span:
    """Where a node stands in its source: 1-based line and column, end exclusive."""

    line: int
    col: int
    end_line: int
    end_col: int


_SPAN = field(default=None, compare=False, repr=False, kw_only=True)


@functools.cache
def _field_names(cls: type) -> tuple[str, ...]:
    """The names of a node class's fields, in order (``dataclasses.fields`` builds them anew
    on every call, and every walk of a tree asks at every node)."""
    return tuple(f.name for f in dataclasses.fields(cls))


@functools.cache
def _plain(cls: type) -> bool:
    """Whether ``dataclasses.replace`` of a ``cls`` only sets fields: every field is an
    ``__init__`` argument, nothing runs after ``__init__``, the fields live in ``__dict__``."""
    return (all(f.init for f in dataclasses.fields(cls)) and not hasattr(cls, "__post_init__")
            and not hasattr(cls, "__slots__") and cls.__init__ is not object.__init__)


def _replaced(node: Any, changes: dict[str, Any]) -> Any:
    """``dataclasses.replace(node, **changes)``, made by copying its fields when its class is
    plain (:func:`_plain`): a tree's transforms replace every node, and ``replace`` calls the
    frozen ``__init__``, a ``setattr`` per field."""
    cls = type(node)
    names = _field_names(cls)
    if not _plain(cls) or len(node.__dict__) != len(names) or not changes.keys() <= set(names):
        return dataclasses.replace(node, **changes)
    new = object.__new__(cls)
    fields = new.__dict__
    fields.update(node.__dict__)
    fields.update(changes)
    return new


@dataclass(frozen=True)
class Node:
    span: Span | None = _SPAN
    #: comments on the lines before a statement, and one after it on its last line; like spans
    #: they take no part in equality, but the printer keeps them, so ``molc fmt`` loses nothing
    comments: tuple[str, ...] = field(default=(), compare=False, repr=False, kw_only=True)
    trailing: tuple[str, ...] = field(default=(), compare=False, repr=False, kw_only=True)

    def children(self) -> Iterator["Node"]:
        for name in _field_names(type(self)):
            value = getattr(self, name)
            if isinstance(value, Node):
                yield value
            elif isinstance(value, tuple):
                for item in value:
                    if isinstance(item, Node):
                        yield item
                    elif isinstance(item, tuple):  # (name, literal) pairs
                        yield from (x for x in item if isinstance(x, Node))

    def walk(self) -> Iterator["Node"]:
        """This node and all its descendants, depth first, in source order."""
        stack: list[Node] = [self]
        while stack:
            node = stack.pop()
            yield node
            stack.extend(reversed(list(node.children())))


# ---------------------------------------------------------------- literals (params, registers, meta)

@dataclass(frozen=True)
class Number(Node):
    value: int | float  # an int when written without a point or exponent


@dataclass(frozen=True)
class Bool(Node):
    value: bool


@dataclass(frozen=True)
class String(Node):
    value: str


@dataclass(frozen=True)
class Symbol(Node):
    """A bare word: an enum choice (``goal=max``) or a joint name (``LElbowRoll``)."""

    value: str


@dataclass(frozen=True)
class ListLit(Node):
    items: tuple["Literal", ...]


@dataclass(frozen=True)
class MapLit(Node):
    items: tuple[tuple[str, "Literal"], ...]


Literal = Union[Number, Bool, String, Symbol, ListLit, MapLit]


# ---------------------------------------------------------------- expressions

@dataclass(frozen=True)
class Num(Node):
    value: float


@dataclass(frozen=True)
class Var(Node):
    name: str


@dataclass(frozen=True)
class Vector(Node):
    items: tuple["Expr", ...]


@dataclass(frozen=True)
class Unary(Node):
    op: str  # "-" or "not"
    operand: "Expr"


@dataclass(frozen=True)
class Binary(Node):
    op: str  # + - * / % ** < <= > >= == != and or
    left: "Expr"
    right: "Expr"


@dataclass(frozen=True)
class Index(Node):
    target: "Expr"
    index: "Expr"


@dataclass(frozen=True)
class Call(Node):
    func: str
    args: tuple["Expr", ...]


Expr = Union[Num, Var, Vector, Unary, Binary, Index, Call]
EXPR_TYPES = (Num, Var, Vector, Unary, Binary, Index, Call)


# ---------------------------------------------------------------- structure

@dataclass(frozen=True)
class Param(Node):
    name: str
    value: Literal


@dataclass(frozen=True)
class TypedTransfer(Node):
    """T given by an atom type of the registry: ``hill_climber(sigma=0.1)``."""

    type_name: str
    params: tuple[Param, ...] = ()

    def param(self, name: str) -> Param | None:
        return next((p for p in self.params if p.name == name), None)


@dataclass(frozen=True)
class ExprTransfer(Node):
    """T given by an expression over the inputs: ``expr (actual - predicted) ** 2``."""

    expr: Expr

    type_name = "expr"


Transfer = Union[TypedTransfer, ExprTransfer]


@dataclass(frozen=True)
class Source(Node):
    """One route into an input; several make competing sources, weighed by ``strength``."""

    key: str
    strength: float | None = None


@dataclass(frozen=True)
class Input(Node):
    name: str
    sources: tuple[Source, ...]


@dataclass(frozen=True)
class Output(Node):
    name: str
    key: str


@dataclass(frozen=True)
class Register(Node):
    name: str
    value: Literal


@dataclass(frozen=True)
class MetaEntry(Node):
    key: str
    value: Literal


@dataclass(frozen=True)
class Atom(Node):
    """The paper's atom tuple {i, r, T, o}: inputs, registers, transfer, outputs (and the
    activation condition). Its fitness f is runtime data; dumps carry it in ``meta``."""

    name: str
    transfer: Transfer
    inputs: tuple[Input, ...] = ()
    outputs: tuple[Output, ...] = ()
    registers: tuple[Register, ...] = ()
    condition: Expr | None = None
    meta: tuple[MetaEntry, ...] = ()

    def input(self, name: str) -> Input | None:
        return next((i for i in self.inputs if i.name == name), None)

    def output(self, name: str) -> Output | None:
        return next((o for o in self.outputs if o.name == name), None)


@dataclass(frozen=True)
class Fitness(Node):
    """A game's fitness output: the key whose value scores an actor, and its direction."""

    goal: str  # "max" or "min"
    key: str


@dataclass(frozen=True)
class Molecule(Node):
    kind: str  # "actor" or "game"
    name: str
    atoms: tuple[Atom, ...] = ()
    tags: tuple[str, ...] = ()
    fitness: Fitness | None = None
    meta: tuple[MetaEntry, ...] = ()

    def atom(self, name: str) -> Atom | None:
        return next((a for a in self.atoms if a.name == name), None)

    @property
    def reflex(self) -> bool:
        return "reflex" in self.tags


@dataclass(frozen=True)
class Module(Node):
    """A whole ``.mol`` file. ``footer`` holds comments after the last statement."""

    molecules: tuple[Molecule, ...] = ()
    version: int | None = LANGUAGE_VERSION
    footer: tuple[str, ...] = field(default=(), compare=False, repr=False)

    def molecule(self, name: str) -> Molecule | None:
        return next((m for m in self.molecules if m.name == name), None)


# ---------------------------------------------------------------- helpers

N = TypeVar("N", bound=Node)


def replace(node: N, **changes: Any) -> N:
    """A copy of ``node`` with ``changes``; the span is dropped (the text no longer exists)."""
    changes.setdefault("span", None)
    return _replaced(node, changes)


def meta_get(entries: tuple[MetaEntry, ...], key: str) -> Literal | None:
    return next((e.value for e in entries if e.key == key), None)


def meta_set(entries: tuple[MetaEntry, ...], key: str, value: Literal) -> tuple[MetaEntry, ...]:
    """``entries`` with ``key`` set to ``value`` (replacing in place, or appended)."""
    out, found = [], False
    for e in entries:
        if e.key == key:
            out.append(MetaEntry(key, value))
            found = True
        else:
            out.append(e)
    if not found:
        out.append(MetaEntry(key, value))
    return tuple(out)


def to_literal(value: Any) -> Literal:
    """A Python value as a literal node (bare words for str; use ``String`` for quoted text)."""
    if isinstance(value, Node):
        return value  # type: ignore[return-value]
    if isinstance(value, bool):
        return Bool(value)
    if isinstance(value, (int, float)):
        return Number(value)
    if isinstance(value, str):
        return Symbol(value)
    if isinstance(value, (tuple, list)):
        return ListLit(tuple(to_literal(v) for v in value))
    if isinstance(value, dict):
        return MapLit(tuple((k, to_literal(v)) for k, v in value.items()))
    raise TypeError(f"no literal for {value!r}")


def from_literal(lit: Literal) -> Any:
    """The Python value of a literal: numbers, bools and strings as such, bare words as str,
    lists as tuples, maps as dicts."""
    if isinstance(lit, (Number, Bool, String, Symbol)):
        return lit.value
    if isinstance(lit, ListLit):
        return tuple(from_literal(x) for x in lit.items)
    if isinstance(lit, MapLit):
        return {k: from_literal(v) for k, v in lit.items}
    raise TypeError(f"not a literal: {lit!r}")


def normalize(node: N) -> N:
    """The canonical form of a tree: ``-`` applied to a number is that negative number (what
    the parser makes of ``-2``). Operators call this so that their trees print and re-parse
    to themselves."""
    def fold(x: Node) -> Node:
        if isinstance(x, Unary) and x.op == "-" and isinstance(x.operand, Num):
            return Num(-x.operand.value, span=x.span)
        return x
    return transform(node, fold)


def strip_spans(node: N) -> N:
    """The same tree with every span removed (for debugging and hashing by structure)."""
    return transform(node, lambda n: _replaced(n, {"span": None}))


def transform(node: N, fn: Callable[[Node], Node]) -> N:
    """Rebuild ``node`` bottom-up, applying ``fn`` to every node after its children.

    This is the one transformer protocol of the project: the checker, the printer and the
    variation operators all see trees through ``walk``/``transform`` (or a ``Visitor``)."""
    changes = {}
    for name in _field_names(type(node)):
        if name == "span":
            continue
        value = getattr(node, name)
        if isinstance(value, (Node, tuple)):  # (a name, a number: nothing to rebuild)
            new = _transform_value(value, fn)
            if new is not value:
                changes[name] = new
    rebuilt = _replaced(node, changes) if changes else node
    return fn(rebuilt)  # type: ignore[return-value]


def _transform_value(value: Any, fn: Callable[[Node], Node]) -> Any:
    if isinstance(value, Node):
        return transform(value, fn)
    if isinstance(value, tuple):
        items = []
        changed = False
        for v in value:
            if isinstance(v, (Node, tuple)):
                new = _transform_value(v, fn)
                changed = changed or new is not v
                v = new
            items.append(v)
        return tuple(items) if changed else value
    return value


class Visitor:
    """Dispatch on node class: ``visit_Atom(node)`` etc.; ``generic_visit`` visits children."""

    def visit(self, node: Node) -> Any:
        method = getattr(self, "visit_" + type(node).__name__, self.generic_visit)
        return method(node)

    def generic_visit(self, node: Node) -> Any:
        for child in node.children():
            self.visit(child)
        return None
