"""The size limits a mutant stays within: an operator refuses (:class:`TooLarge`) a mutant
``check`` would refuse for its size (E0009, E0014, E0010) or whose printed text would pass
:data:`MAX_MUTANT_BYTES`.

Why a module of its own: the one-step driver and the loop's replication both refuse
oversized mutants, measuring only the molecules that changed.
"""
from __future__ import annotations

from .. import nodes as n
from ..limits import MAX_ATOMS_PER_MOLECULE, MAX_EXPR_DEPTH, MAX_EXPR_NODES, expr_depth
from ..memo import Memo
from ..parser import MAX_BYTES
from ..printer import print_molecule, printed_size
from .core import TooLarge


#: The largest printed mutant an operator makes: 7/8 of the file limit (E0009), leaving room for
#: the comment lines ``molc mutants`` heads a mutant with and the learned registers of a dump.
MAX_MUTANT_BYTES = MAX_BYTES - MAX_BYTES // 8


def _molecule_bytes(mol: n.Molecule, memo: Memo) -> int:
    size = memo.get("bytes", mol)
    if size is None:
        size = len(print_molecule(mol).encode("utf-8"))
        memo.put("bytes", mol, size)
    return size


def refuse_oversize(module: n.Module, op: str, parent: n.Module,
                    memo: Memo | None = None) -> None:
    """Raise :class:`TooLarge` if ``check`` would refuse ``module`` for its size (E0009, E0014,
    E0010) or its printed text would pass :data:`MAX_MUTANT_BYTES` (molecules the operator left
    as they were in ``parent`` are not measured again)."""
    for mol in module.molecules:
        if any(mol is p for p in parent.molecules):
            continue
        if len(mol.atoms) > MAX_ATOMS_PER_MOLECULE:
            raise TooLarge(f"{op}: molecule {mol.name} would have {len(mol.atoms)} atoms (limit "
                           f"{MAX_ATOMS_PER_MOLECULE})")
        for a in mol.atoms:
            exprs = [a.condition] if a.condition is not None else []
            if isinstance(a.transfer, n.ExprTransfer):
                exprs.append(a.transfer.expr)
            for e in exprs:
                size = sum(1 for _ in e.walk())
                if size > MAX_EXPR_NODES or expr_depth(e) > MAX_EXPR_DEPTH:
                    raise TooLarge(f"{op}: an expression of atom {a.name} of {mol.name} would "
                                   f"have {size} nodes, {expr_depth(e)} deep (limits "
                                   f"{MAX_EXPR_NODES}, {MAX_EXPR_DEPTH})")
    size = printed_size(module, None if memo is None else lambda m: _molecule_bytes(m, memo))
    if size > MAX_MUTANT_BYTES:
        raise TooLarge(f"{op}: the mutant would print to {size:,} bytes (operators stop at "
                       f"{MAX_MUTANT_BYTES:,}; files are limited to {MAX_BYTES:,})")
