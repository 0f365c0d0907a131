"""Which keys a mutant reads and writes: fresh names for copies (one counter suffix whatever the
depth of a lineage), the keys an input may be bound to, the rewiring draw (a sensor for a sensor
its port takes), and the wiring of a copy's keys into the parent's readers.

Why a module of its own: A-type copies, M-type duplicates and their divergence all rename and
rebind keys the same way; the paper's rules for that ("input from shoulder angle not elbow
angle", readers of the parent observe the offspring too) are here once.
"""
from __future__ import annotations

import re
from typing import Iterable

import numpy as np

from .. import nodes as n
from ..params import written_keys
from ..shapes import Shape, compatible, typed_params
from .core import Env, pick


def molecule_keys(mol: n.Molecule, env: Env) -> tuple[frozenset[str], frozenset[str]]:
    """The keys ``mol`` names (written, read, scored: as written) and the keys it writes
    (resolved), kept in the env's memo per molecule: a population's module is scanned for them
    at every offspring, and all but a molecule or two are the last one's."""
    memo = env.memo if env.memo is not None and env.memo.serves(env.registry, env.body) \
        else None
    got = memo.get("mutate_keys", mol) if memo is not None else None
    if got is None:
        written = [k for atom in mol.atoms for k in written_keys(atom, env.registry, env.memo)]
        names = set(written)
        names.update(s.key for atom in mol.atoms for i in atom.inputs for s in i.sources)
        if mol.fitness:
            names.add(mol.fitness.key)
        got = (frozenset(names), frozenset(env.body.resolve(k) for k in written))
        if memo is not None:
            memo.put("mutate_keys", mol, got)
    return got


def all_keys(module: n.Module, env: Env) -> set[str]:
    """Every key the module and the body name (a fresh key must be none of them)."""
    keys = set(env.body.sensors) | set(env.body.motors) | set(env.body.aliases)
    for mol in module.molecules:
        keys |= molecule_keys(mol, env)[0]
    return keys


_SUFFIX = re.compile(r"(?:_[cdxo][0-9]+)+$")


def fresh(base: str, taken: set[str], tag: str) -> str:
    """A name not in ``taken``: ``base`` without the suffixes operators add, then ``_{tag}N``
    with the first free N (so names do not grow with the depth of a lineage)."""
    stem = _SUFFIX.sub("", base) if tag else base
    if not stem or stem.endswith("/"):
        stem = base
    i = 1
    while f"{stem}_{tag}{i}" in taken:
        i += 1
    name = f"{stem}_{tag}{i}"
    taken.add(name)
    return name


def _written(module: n.Module, env: Env) -> set[str]:
    return set().union(*(molecule_keys(mol, env)[1] for mol in module.molecules))


def readable_keys(module: n.Module, env: Env, exclude: Iterable[str] = ()) -> list[str]:
    """Keys an input may be bound to: the body's sensors and what some atom writes (a motor key
    no atom writes only ever holds its start target, so a reader of it reads a constant)."""
    keys = set(env.body.sensors) | _written(module, env)
    return sorted(keys - set(exclude))


def sibling_key(key: str, module: n.Module, env: Env, rng: np.random.Generator,
                exclude: Iterable[str], accepts: tuple[Shape, ...] | None) -> str:
    """Another readable key, preferably of the same kind (a sensor for a sensor, a motor for a
    motor: the paper's "input from shoulder angle not elbow angle, or from foot motor"). A
    sensor is replaced, 70 % of the time, by another sensor of any family (``sense/``,
    ``vision/``) that the reading port takes: ``accepts`` are the shapes it takes (None: any,
    as an ``accumulate`` measures the motion of a vector of any length; empty: the old key's
    shape, for an ``expr`` atom whose result shape follows its inputs). So the CoG game's
    ``sense/com`` can become a ball's retinal position or a joint angle (the paper's adjacent
    games 4 and 5) in one step; before session 6 the draw kept the old key's first path
    component and its exact shape, which left only the other 3-vector sensors. The other 30 %
    draw uniformly over every readable key, whatever its shape (``mutate`` redraws a mutant
    with a shape error)."""
    exclude = set(exclude) | {key}
    k = env.body.resolve(key)
    if k in env.body.sensors and rng.random() < 0.7:
        pool = _sensor_pool(k, env, exclude, accepts)
    elif k in env.body.motors and rng.random() < 0.7:
        written = _written(module, env)
        pool = sorted(m for m in env.body.motors if m not in exclude and m in written)
    else:
        pool = readable_keys(module, env, exclude)
    return pick(rng, pool or readable_keys(module, env, exclude))


def _sensor_pool(key: str, env: Env, exclude: set[str],
                 accepts: tuple[Shape, ...] | None) -> list[str]:
    """The sensors :func:`sibling_key` prefers for the sensor ``key``: those not excluded whose
    shape ``accepts`` takes (None: any; empty: ``key``'s own shape), of every family."""
    wanted = accepts if accepts is None or accepts else (tuple(env.body.sensors[key].shape),)
    return sorted(s for s, spec in env.body.sensors.items() if s not in exclude and (
        wanted is None or any(compatible(tuple(spec.shape), w) for w in wanted)))


def accepted_shapes(atom: n.Atom, name: str, env: Env) -> tuple[Shape, ...] | None:
    """The shapes input ``name`` of ``atom`` takes by its type (None: any), or ``()`` where the
    type does not say (an ``expr`` atom, an undeclared input, parameters written wrongly)."""
    t = env.registry.get(atom.transfer.type_name)
    if t is None or not isinstance(atom.transfer, n.TypedTransfer):
        return ()
    params = typed_params(t, atom, tuple(env.body.joints))
    if params is None:
        return ()
    try:
        accepted = t.input_shapes(params)
    except Exception:  # noqa: BLE001 - a hook that trips says nothing (as in the checker)
        return ()
    return accepted[name] if name in accepted else ()


def wire_copy(module: n.Module, renames: dict[str, str],
              env: Env | None = None) -> n.Module:
    """Every reader of a parent key also gets the copy's key as a competing source (games too:
    "game atoms that observe the memory location of the parent actor atom must also be modified
    to observe the memory location of the offspring"). With ``env``, the molecules that name
    none of the parent keys are passed over by their kept keys (:func:`molecule_keys`)."""
    if not renames:
        return module

    def add_sources(inp: n.Input) -> n.Input:
        extra = []
        for s in inp.sources:
            new_key = renames.get(s.key)
            if new_key and all(x.key != new_key for x in inp.sources):
                extra.append(n.Source(new_key, s.strength))
        return n.replace(inp, sources=inp.sources + tuple(extra)) if extra else inp

    mols = []
    for mol in module.molecules:
        if "frozen" in mol.tags or env is not None and \
                renames.keys().isdisjoint(molecule_keys(mol, env)[0]):
            mols.append(mol)
            continue
        atoms = tuple(n.replace(a, inputs=tuple(add_sources(i) for i in a.inputs))
                      if any(s.key in renames for i in a.inputs for s in i.sources) else a
                      for a in mol.atoms)
        mols.append(n.replace(mol, atoms=atoms) if atoms != mol.atoms else mol)
    return n.replace(module, molecules=tuple(mols))
