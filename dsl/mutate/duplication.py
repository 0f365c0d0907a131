"""M-type operators (paper, "Replication and Mutation of Game Atoms"; duplication and
divergence): a whole molecule copied to a disconnected place (every key its atoms write
renamed, the games that observe it observing the copy too), then one change in the copy; and
the two halves on their own for the evolution loop (:func:`replicate`, :func:`diverge`).

Why a module of its own: these act on a molecule, not an atom, and are what ``molc evolve``
replicates selected parents with.
"""
from __future__ import annotations

import numpy as np

from .. import nodes as n
from .atom_ops import generic_mutation, specific_mutation
from .core import Env, NotApplicable, Target, finish, mutable_molecules, pick, set_molecule
from .keys import all_keys, fresh, wire_copy
from .lineage import canonical, stamp_lineage
from .size import refuse_oversize


def _diverge(mol: n.Molecule, module: n.Module, env: Env,
             rng: np.random.Generator) -> tuple[n.Molecule, str]:
    """One in-place change in a duplicated molecule: a parameter, an input, an expression, or,
    for a game, the direction of its fitness ("minimise instead of maximise")."""
    options = ["specific", "rebind"]
    if mol.kind == "game":
        options.append("goal")
    kind = pick(rng, options)
    if kind == "goal" and mol.fitness is not None:
        goal = "min" if mol.fitness.goal == "max" else "max"
        return (n.replace(mol, fitness=n.replace(mol.fitness, goal=goal)),
                f"fitness {mol.fitness.goal} -> {goal}")
    atom = pick(rng, mol.atoms)
    if kind == "rebind" and atom.inputs:
        new_atom, what = generic_mutation(atom, module, env, rng, ())
    else:
        transfer, what = specific_mutation(atom, env, rng)
        new_atom = n.replace(atom, transfer=transfer)
    atoms = tuple(new_atom if a is atom else a for a in mol.atoms)
    return n.replace(mol, atoms=atoms), f"atom {atom.name}: {what}"


def _replicate(module: n.Module, mol: n.Molecule,
               env: Env) -> tuple[n.Module, n.Molecule, dict[str, str]]:
    """``module`` with a copy of ``mol`` right after it: a fresh molecule name, every key its
    atoms write renamed (what it reads from itself stays inside the copy), the readers elsewhere
    wired to the copy's keys too. The copy carries the parent's id (its lineage is not yet
    stamped) and no ``reflex`` tag. Returns the module, the copy and the key renames."""
    taken_keys = all_keys(module, env)
    names = {m.name for m in module.molecules}
    new_name = fresh(mol.name, names, "d")
    # the body's motors stay as they are: the copy drives the same body (a motor key renamed
    # would be a key the body lacks, E0110)
    internal = {k for a in mol.atoms for k in (o.key for o in a.outputs)
                if env.body.resolve(k) not in env.body.motors}
    renames = {k: fresh(k, taken_keys, "d") for k in sorted(internal)}

    def rekey(node: n.Node) -> n.Node:
        if isinstance(node, n.Source) and node.key in renames:
            return n.replace(node, key=renames[node.key])
        if isinstance(node, n.Output) and node.key in renames:
            return n.replace(node, key=renames[node.key])
        if isinstance(node, n.Fitness) and node.key in renames:
            return n.replace(node, key=renames[node.key])
        return node

    copy = n.transform(n.strip_spans(mol), rekey)
    parent_id = n.meta_get(mol.meta, "id")
    copy = n.replace(copy, name=new_name, tags=tuple(t for t in copy.tags if t != "reflex"),
                     meta=n.meta_set(copy.meta, "id", parent_id if isinstance(parent_id, n.String)
                                     else n.String(mol.name)))
    # what the original reads from itself stays inside the copy; readers elsewhere get both
    others = wire_copy(n.replace(module, molecules=tuple(m for m in module.molecules
                                                         if m is not mol)), renames, env)
    index = module.molecules.index(mol)
    mols = list(others.molecules)
    mols.insert(index, mol)
    mols.insert(index + 1, copy)
    return n.replace(module, molecules=tuple(mols)), copy, renames


def replicate(module: n.Module, name: str, env: Env) -> tuple[n.Module, str]:
    """An exact copy of molecule ``name`` under a fresh name, placed right after it (the first
    half of duplication and divergence; the loop's replication of a selected parent): every key
    its atoms write is renamed, the readers of those keys elsewhere (games included) get the
    copy's keys as competing sources, the copy loses the ``reflex`` tag and its lineage is
    stamped with op ``replicate``. Returns the new module and the copy's name. ``KeyError`` for
    an unknown molecule, :class:`TooLarge` when the copy would pass the size limits."""
    mol = module.molecule(name)
    if mol is None:
        raise KeyError(f"no molecule {name!r} in this module")
    out, copy, renames = _replicate(module, mol, env)
    out = canonical(out, module, env.memo)
    copy = out.molecule(copy.name)
    out = set_molecule(out, copy, stamp_lineage(copy, "replicate", (
        f"replicated molecule {name} as {copy.name} ({len(renames)} keys renamed)")))
    refuse_oversize(out, "replicate", module, env.memo)
    return out, copy.name


def diverge(module: n.Module, name: str, env: Env,
            rng: np.random.Generator) -> tuple[n.Module, str]:
    """The divergence step of duplication on molecule ``name`` (one change in place: a
    parameter, an input, an expression, a game's goal); its lineage is left to the caller.
    Returns the new module and the change. ``KeyError`` for an unknown molecule,
    :class:`NotApplicable` for a frozen one."""
    mol = module.molecule(name)
    if mol is None:
        raise KeyError(f"no molecule {name!r} in this module")
    if "frozen" in mol.tags:
        raise NotApplicable(f"molecule {name} is frozen")
    new, what = _diverge(mol, module, env, rng)
    return canonical(set_molecule(module, mol, new), module, env.memo), what


def op_duplicate(module: n.Module, rng: np.random.Generator, env: Env,
                 target: Target = Target()):
    """M-type: duplicate a whole molecule to a disconnected place (every key its atoms write is
    renamed), let the games that observe it observe the copy too, then diverge the copy."""
    if target.molecule is None:
        mol = pick(rng, mutable_molecules(module) or list(module.molecules))
    else:  # as when every molecule is frozen: a frozen one may be copied (it never changes)
        mol = pick(rng, [m for m in module.molecules if m.name == target.molecule])
    out, copy, renames = _replicate(module, mol, env)
    diverged, what = _diverge(copy, out, env, rng)
    out = set_molecule(out, copy, diverged)
    return finish(out, copy.name,
                  f"duplicated molecule {mol.name} as {copy.name} ({len(renames)} keys renamed); "
                  f"diverged: {what}")
