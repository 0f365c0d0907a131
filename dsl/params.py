"""Parameter values and written keys of an atom, read from the tree: shared by the checker,
the compiler and the mutator, so neither of the latter reaches into the checker.
"""
from __future__ import annotations

from typing import Any

from ..stdlib_atoms.contract import AtomType, ParamKind, ParamSpec
from ..stdlib_atoms.registry import AtomRegistry
from . import nodes as n
from .memo import Memo


_NO_IMPLICIT_WRITES = AtomType.implicit_writes.__func__


def written_keys(atom: n.Atom, registry: AtomRegistry, memo: Memo | None = None) -> list[str]:
    """The keys an atom writes: its ``out`` lines and what its type writes implicitly
    (``memo``: kept there for a batch of modules, :class:`~molc.dsl.memo.Memo`)."""
    if memo is not None and memo.registry is registry:
        known = memo.get("written", atom)
        if known is None:
            known = tuple(_written_keys(atom, registry))
            memo.put("written", atom, known)
        return list(known)
    return _written_keys(atom, registry)


def _written_keys(atom: n.Atom, registry: AtomRegistry) -> list[str]:
    keys = [o.key for o in atom.outputs]
    t = registry.get(atom.transfer.type_name)
    if t is not None and isinstance(atom.transfer, n.TypedTransfer) and _writes_implicitly(t):
        values = {p.name: v for p in atom.transfer.params
                  if (spec := t.param(p.name)) is not None
                  and (v := param_value(spec, p.value)[0]) is not None}
        try:
            keys.extend(t.implicit_writes(t.with_defaults(values)))
        except Exception:  # a bad parameter is reported by the parameter rule
            pass
    return keys


def _writes_implicitly(t: type[AtomType]) -> bool:
    """Whether ``t`` overrides :meth:`AtomType.implicit_writes` (whose default writes nothing
    whatever the parameters): only then are its parameters read, which the checker and the
    mutator would otherwise do for every atom of a module, many times per offspring."""
    return getattr(t.implicit_writes, "__func__", None) is not _NO_IMPLICIT_WRITES


def param_value(spec: ParamSpec, lit: n.Literal) -> tuple[Any, str | None]:
    """The Python value of ``lit`` for ``spec``, or None and why it is written wrongly."""
    k = spec.kind
    bare = {ParamKind.ENUM, ParamKind.JOINT}
    if k in bare:
        if isinstance(lit, n.String):
            return None, f"expects a bare word, not a string: write {lit.value} without quotes"
        if not isinstance(lit, n.Symbol):
            return None, ("expects one of " + ", ".join(spec.choices)) if spec.choices \
                else "expects a joint name"
        return lit.value, None
    if k is ParamKind.STR:
        return (lit.value, None) if isinstance(lit, n.String) else (None, "expects a quoted string")
    if k in (ParamKind.JOINTS, ParamKind.FLOATS, ParamKind.KEYS):
        if not isinstance(lit, n.ListLit):
            return None, "expects a list in [ ]"
        item_type = {ParamKind.JOINTS: n.Symbol, ParamKind.FLOATS: n.Number,
                     ParamKind.KEYS: n.String}[k]
        for item in lit.items:
            if not isinstance(item, item_type):
                return None, {ParamKind.JOINTS: "expects a list of joint names",
                              ParamKind.FLOATS: "expects a list of numbers",
                              ParamKind.KEYS: 'expects a list of quoted keys'}[k]
        return tuple(i.value for i in lit.items), None
    if k in (ParamKind.FLOAT, ParamKind.INT):
        if not isinstance(lit, n.Number):
            return None, "expects a number" if k is ParamKind.FLOAT else "expects a whole number"
        return lit.value, None
    if k is ParamKind.BOOL:
        return (lit.value, None) if isinstance(lit, n.Bool) else (None, "expects true or false")
    return None, "has a kind the checker does not know"  # pragma: no cover
