"""A mutant's lineage and canonical form: the id a molecule gets from its parent's id, the
operator and its printed content (the same in every run and process), the meta stamp of a child
(id, parents, generation, op, change), and the span-free tree that prints and re-parses to
itself.

Why a module of its own: :func:`~molc.dsl.mutate.operators.mutate`, the loop's replication
(:func:`~molc.dsl.mutate.duplication.replicate`) and its offspring (:func:`stamp_offspring`)
stamp molecules the same way.
"""
from __future__ import annotations

import dataclasses
import hashlib

from .. import nodes as n
from ..memo import Memo
from ..printer import print_molecule


def molecule_id(mol: n.Molecule, parent: str, op: str) -> str:
    """A molecule's id from its lineage and content: its name and 64 bits of BLAKE2b over the
    parent's id, the operator and the printed molecule without its id (same lineage, same
    content, same id, in every process; a collision is as likely as in any 64-bit hash)."""
    content = print_molecule(n.replace(mol, meta=tuple(e for e in mol.meta if e.key != "id")))
    h = hashlib.blake2b(digest_size=8)
    for part in (parent, op, content):
        h.update(part.encode("utf-8"))
        h.update(b"\0")
    return f"{mol.name}-{h.hexdigest()}"


def stamp_lineage(mol: n.Molecule, op: str, change: str) -> n.Molecule:
    """Stamp ``mol`` as the child of its former self: new id, parent, generation, operator."""
    old_id = n.meta_get(mol.meta, "id")
    parent = old_id.value if isinstance(old_id, n.String) else mol.name
    gen = n.meta_get(mol.meta, "generation")
    generation = gen.value + 1 if isinstance(gen, n.Number) and isinstance(gen.value, int) else 1
    meta = n.meta_set(mol.meta, "id", n.String(""))  # first, as before; the hash leaves it out
    meta = n.meta_set(meta, "parents", n.ListLit((n.String(parent),)))
    meta = n.meta_set(meta, "generation", n.Number(generation))
    meta = n.meta_set(meta, "op", n.String(op))
    meta = n.meta_set(meta, "change", n.String(change))
    mol = n.replace(mol, meta=meta)
    return n.replace(mol, meta=n.meta_set(meta, "id", n.String(molecule_id(mol, parent, op))))


def stamp_offspring(mol: n.Molecule, parent: n.Molecule, op: str, change: str) -> n.Molecule:
    """``mol`` stamped as the one-step child of ``parent`` whatever steps made it (a replicate
    then an operator on it): the parent's meta, then its lineage (id, parents, generation, op,
    change), so an offspring's ``parents`` name an id its store knows."""
    meta = parent.meta
    if not isinstance(n.meta_get(meta, "id"), n.String):  # an innate molecule: named by its name
        meta = n.meta_set(meta, "id", n.String(parent.name))
    return stamp_lineage(n.replace(mol, meta=meta), op, change)


def _clean(x: n.Node) -> n.Node:
    if isinstance(x, n.Unary) and x.op == "-" and isinstance(x.operand, n.Num):
        return n.Num(-x.operand.value)
    return x if x.span is None else n.replace(x)


def canonical(module: n.Module, parent: n.Module, memo: Memo | None = None) -> n.Module:
    """``module`` without spans and with negated numbers folded (so that it prints and re-parses
    to itself: :func:`n.strip_spans` and :func:`n.normalize` in one pass that keeps clean
    subtrees as they are). A molecule the operator left as it was in ``parent`` and that has no
    span (an operator's own output, canonical already) is not walked at all: a lineage pays for
    what changed, not for the whole file at every step (a hand-built tree should be
    :func:`n.normalize` d)."""
    kept = {id(m) for m in parent.molecules if m.span is None}
    mols = tuple(m if id(m) in kept else _clean_molecule(m, memo) for m in module.molecules)
    return n.replace(n.transform(n.replace(module, molecules=()), _clean), molecules=mols)


def _clean_molecule(mol: n.Molecule, memo: Memo | None) -> n.Molecule:
    """``n.transform(mol, _clean)``, kept in ``memo`` per molecule and per atom (a parsed
    population's molecules carry spans, and each mutant of it would walk every one of them
    again; a reader rewired to a copy's keys is a new molecule of mostly the same atoms)."""
    if memo is None:
        return n.transform(mol, _clean)
    clean = memo.get("canonical", mol)
    if clean is None:
        atoms = tuple(_clean_atom(a, memo) for a in mol.atoms)
        shell = dataclasses.replace(mol, atoms=())
        if all(a is b for a, b in zip(atoms, mol.atoms)) and _is_clean(shell):
            clean = mol
        else:
            clean = dataclasses.replace(n.transform(shell, _clean), atoms=atoms)
        memo.put("canonical", mol, clean)
    return clean


def _clean_atom(atom: n.Atom, memo: Memo) -> n.Atom:
    clean = memo.get("canonical", atom)
    if clean is None:
        clean = atom if _is_clean(atom) else n.transform(atom, _clean)
        memo.put("canonical", atom, clean)
    return clean


def _is_clean(node: n.Node) -> bool:
    """Whether ``transform(node, _clean)`` is ``node`` itself: no span and no negated number
    anywhere (the sources of an input, hundreds for a game observing a population, are only
    looked at for a span)."""
    stack = [node]
    while stack:
        x = stack.pop()
        if x.span is not None or isinstance(x, n.Unary) and x.op == "-" and \
                isinstance(x.operand, n.Num):
            return False
        if isinstance(x, n.Input):
            if any(s.span is not None for s in x.sources):
                return False
            continue
        stack.extend(x.children())
    return True
