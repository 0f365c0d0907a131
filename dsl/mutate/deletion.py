"""Deletion, so that molecules can shrink as well as grow: an atom, a competing source, or a
whole molecule nothing else depends on (never what is innate in a reflex); and selection's
death of a molecule (:func:`remove_molecule`) for the evolution loop.

Why a module of its own: both need the same test of what may go (every remaining read keeps
a source) and the same clean-up of the sources that read what went.
"""
from __future__ import annotations

import dataclasses
from typing import Iterable, Sequence

import numpy as np

from .. import nodes as n
from ..params import written_keys
from .core import Env, NotApplicable, Target, finish, mutable_molecules, pick, set_molecule
from .keys import molecule_keys


def op_delete(module: n.Module, rng: np.random.Generator, env: Env,
              target: Target = Target()):
    """Deletion, so that molecules can shrink as well as grow: an atom (never an innate atom of
    a reflex), a competing source, or a whole molecule that nothing else depends on."""
    sites = []
    for mol in mutable_molecules(module, target):
        for atom in mol.atoms:
            if target.atom is not None and atom.name != target.atom:
                continue
            innate = mol.reflex and n.meta_get(atom.meta, "made_by") is None
            if not innate and len(mol.atoms) > 1 and _removable(module, env, [atom]):
                sites.append(("atom", mol, atom, None))
            for inp in atom.inputs:
                if len(inp.sources) > 1:
                    for s in inp.sources[1:] if mol.reflex else inp.sources:
                        sites.append(("source", mol, atom, (inp, s)))
        if (target.atom is None and not mol.reflex and len(module.molecules) > 1
                and _removable(module, env, mol.atoms)):
            sites.append(("molecule", mol, None, None))
    what, mol, atom, extra = pick(rng, sites)
    if what == "molecule":
        others = tuple(m for m in module.molecules if m is not mol)
        out = _drop_sources(n.replace(module, molecules=others), _keys_of(mol.atoms))
        # the lineage goes on a molecule that remains (one that lost a source, if any)
        changed = [m for m, was in zip(out.molecules, others) if m != was and "frozen" not in m.tags]
        target = (changed or mutable_molecules(out) or [None])[0]
        return finish(out, target.name if target else None,
                      f"deleted molecule {mol.name}")
    if what == "atom":
        new_mol = n.replace(mol, atoms=tuple(a for a in mol.atoms if a is not atom))
        out = _drop_sources(set_molecule(module, mol, new_mol), _keys_of([atom]))
        return finish(out, mol.name, f"deleted atom {atom.name} of {mol.name}")
    inp, s = extra
    new_inp = n.replace(inp, sources=tuple(x for x in inp.sources if x is not s))
    new_atom = n.replace(atom, inputs=tuple(new_inp if i is inp else i for i in atom.inputs))
    new_mol = n.replace(mol, atoms=tuple(new_atom if a is atom else a for a in mol.atoms))
    return finish(set_molecule(module, mol, new_mol), mol.name,
                  f"deleted source {s.key} of input {inp.name} of atom {atom.name}")


def _keys_of(atoms: Iterable[n.Atom]) -> set[str]:
    return {k for a in atoms for k in (o.key for o in a.outputs)}


def _removable(module: n.Module, env: Env, atoms: Sequence[n.Atom]) -> bool:
    """Whether removing ``atoms`` leaves every remaining read satisfied: each reader of their
    keys keeps another readable source, and no fitness line loses its key."""
    gone = {id(a) for a in atoms}
    lost = _keys_of(atoms)
    still: set[str] = set()
    for m in module.molecules:   # what the atoms that stay write (kept per molecule)
        if any(id(a) in gone for a in m.atoms):
            still.update(env.body.resolve(k) for a in m.atoms if id(a) not in gone
                         for k in written_keys(a, env.registry, env.memo))
        else:
            still |= molecule_keys(m, env)[1]
    lost -= still
    if not lost:
        return True
    readable = still | set(env.body.sensors)  # a motor key nothing writes holds a constant
    for m in module.molecules:
        if lost.isdisjoint(molecule_keys(m, env)[0]):
            continue   # it neither reads nor scores what is lost
        if m.fitness and m.fitness.key in lost and not all(id(a) in gone for a in m.atoms):
            return False
        for a in m.atoms:
            if id(a) in gone:
                continue
            for i in a.inputs:
                if any(s.key in lost for s in i.sources):
                    if "frozen" in m.tags or not any(env.body.resolve(s.key) in readable
                                                     for s in i.sources):
                        return False
    return True


def _drop_sources(node: n.Module | n.Molecule, lost: set[str]) -> n.Module | n.Molecule:
    if not isinstance(node, n.Module):
        return _drop_in(node, lost)
    # only the molecules that read a lost key change (the same tree as transforming the whole
    # module, without walking every molecule of a population)
    mols = tuple(_drop_in(m, lost) if any(s.key in lost for a in m.atoms for i in a.inputs
                                          for s in i.sources) else m
                 for m in node.molecules)
    if all(a is b for a, b in zip(mols, node.molecules)):
        return node
    return dataclasses.replace(node, molecules=mols)


def _drop_in(mol: n.Molecule, lost: set[str]) -> n.Molecule:
    """``mol`` without the sources that read ``lost`` keys (an input keeps them if they are all
    it has): ``n.transform`` of its inputs, rebuilding only the atoms and inputs that change
    (a game's input observing a population has hundreds of sources)."""
    atoms = []
    for a in mol.atoms:
        inputs = tuple(n.replace(i, sources=tuple(s for s in i.sources if s.key not in lost)
                                 or i.sources)
                       if any(s.key in lost for s in i.sources) else i for i in a.inputs)
        changed = any(x is not y for x, y in zip(inputs, a.inputs))
        atoms.append(dataclasses.replace(a, inputs=inputs) if changed else a)
    if all(x is y for x, y in zip(atoms, mol.atoms)):
        return mol
    return dataclasses.replace(mol, atoms=tuple(atoms))


def remove_molecule(module: n.Module, name: str, env: Env) -> n.Module:
    """Molecule ``name`` out of the module (selection's death), the sources that read its keys
    dropped from the other molecules as a deletion of a molecule does. ``KeyError`` for an
    unknown molecule; :class:`NotApplicable` for a reflex or frozen one (never erased), or when
    a molecule would be left reading nothing (an input whose only sources it writes, a frozen
    reader, a fitness line on its key) or a reflex would lose an innate source."""
    mol = module.molecule(name)
    if mol is None:
        raise KeyError(f"no molecule {name!r} in this module")
    if mol.reflex or "frozen" in mol.tags:
        raise NotApplicable(f"molecule {name} is {'a reflex' if mol.reflex else 'frozen'}")
    if not _removable(module, env, mol.atoms):
        raise NotApplicable(f"molecule {name} is the only source of a read elsewhere")
    lost = _keys_of(mol.atoms)
    innate = [m.name for m in module.molecules if m.reflex for a in m.atoms
              if n.meta_get(a.meta, "made_by") is None and any(i.sources[0].key in lost
                                                               for i in a.inputs)]
    if innate:  # a reflex never loses what is innate (its atoms' first sources)
        raise NotApplicable(f"molecule {name} writes an innate source of reflex {innate[0]}")
    # only the readers are rebuilt (a population's module is large, its readers are few)
    others = tuple(m if lost.isdisjoint(molecule_keys(m, env)[0]) else _drop_sources(m, lost)
                   for m in module.molecules if m is not mol)
    return n.replace(module, molecules=others)
