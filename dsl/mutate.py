"""Variation operators on the syntax tree (paper, "Replication and Mutation of Actor Atoms",
"Replication and Mutation of Game Atoms"; DESIGN.md, "Variation operators").

Every operator takes a module and a ``numpy.random.Generator`` and returns a *new* module (trees
are immutable), built so that it passes ``check`` and prints to text that re-parses to itself;
the molecule it changed records the operator, the change, its parent id and its generation in
``meta``. A-type operators copy one atom (the copy writes new keys; readers of the parent's keys,
games included, get the copy's keys as competing sources), M-type ones duplicate a molecule.
Reflex molecules may grow by copies but never lose what is innate; frozen ones never change.

Targeted variation: :func:`mutate` takes the ``molecule`` (and, for the operators that act on an
atom, the ``atom``) to act on; without them the site is drawn at random. A molecule's id is
derived from its lineage and content (BLAKE2b of the parent's id, the operator and the printed
molecule), so the same parent varied the same way has the same id in every run and process.
Fresh names keep one counter suffix whatever the depth of the lineage (a copy of ``x_c1`` is
``x_c2``, not ``x_c1_c1``). A mutant is never beyond what ``check`` accepts for size
(:data:`MAX_MUTANT_BYTES` printed, and the E0014 limits): the operator refuses with
:class:`TooLarge` instead.
"""
from __future__ import annotations

import dataclasses
import hashlib
import re
from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

import numpy as np

from ..stdlib_atoms.contract import AtomType, ParamKind
from ..stdlib_atoms.registry import AtomRegistry
from . import nodes as n
from .bodyspec import BodySpec
from .limits import MAX_ATOMS_PER_MOLECULE, MAX_EXPR_DEPTH, MAX_EXPR_NODES, expr_depth
from .params import param_value, written_keys
from .expressions import ARITHMETIC_OPS, BUILTIN_NAMES, COMPARISON_OPS, FUNCTIONS, LOGIC_OPS
from .parser import MAX_BYTES
from .printer import expr as expr_text
from .printer import print_molecule, printed_size
from .memo import Memo
from .shapes import Shape, compatible, shape_errors, typed_params

KEYWORDS = frozenset("language actor game atom meta fitness expr in out reg when max min true "
                     "false and or not".split())


#: The largest printed mutant an operator makes: 7/8 of the file limit (E0009), leaving room for
#: the comment lines ``molc mutants`` heads a mutant with and the learned registers of a dump.
MAX_MUTANT_BYTES = MAX_BYTES - MAX_BYTES // 8


class NotApplicable(Exception):
    """The operator has no site in this module (e.g. GP on a module without expressions)."""


class TooLarge(NotApplicable):
    """The mutant would be beyond a size limit of the language (the printed file, atoms per
    molecule, expression size or depth), so the operator refused it; the module is unchanged.
    A subclass of :class:`NotApplicable`: a caller that skips inapplicable operators skips these
    too (with ``op`` None, :func:`mutate` tries another operator, e.g. a deletion)."""


@dataclass(frozen=True)
class Target:
    """Where an operator acts: a molecule name, and an atom name in it (None: drawn at random)."""

    molecule: str | None = None
    atom: str | None = None


@dataclass(frozen=True)
class Mutant:
    module: n.Module
    op: str
    description: str
    molecule: str


@dataclass(frozen=True)
class Env:
    """What operators need to know beyond the tree: atom types and the body's keys; and,
    optionally, a memo of atom shapes for a batch of mutants of one population
    (:class:`~molc.dsl.memo.Memo`: it saves work, never changes a mutant)."""

    registry: AtomRegistry
    body: BodySpec
    memo: Memo | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Operator:
    name: str
    family: str  # "A-type", "M-type", "deletion"
    doc: str
    apply: Callable[[n.Module, np.random.Generator, Env, Target], tuple[n.Module, str, str]]


# ---------------------------------------------------------------- helpers

def _pick(rng: np.random.Generator, items: Sequence):
    if not items:
        raise NotApplicable("nothing to choose from")
    return items[int(rng.integers(len(items)))]


def _all_keys(module: n.Module, env: Env) -> set[str]:
    keys = set(env.body.sensors) | set(env.body.motors) | set(env.body.aliases)
    for mol in module.molecules:
        for atom in mol.atoms:
            keys.update(written_keys(atom, env.registry, env.memo))
            keys.update(s.key for i in atom.inputs for s in i.sources)
        if mol.fitness:
            keys.add(mol.fitness.key)
    return keys


_SUFFIX = re.compile(r"(?:_[cdxo][0-9]+)+$")


def _fresh(base: str, taken: set[str], tag: str) -> str:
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
    return {env.body.resolve(k) for mol in module.molecules for atom in mol.atoms
            for k in written_keys(atom, env.registry, env.memo)}


def _readable_keys(module: n.Module, env: Env, exclude: Iterable[str] = ()) -> list[str]:
    """Keys an input may be bound to: the body's sensors and what some atom writes (a motor key
    no atom writes only ever holds its start target, so a reader of it reads a constant)."""
    keys = set(env.body.sensors) | _written(module, env)
    return sorted(keys - set(exclude))


def _sibling_key(key: str, module: n.Module, env: Env, rng: np.random.Generator,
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
        pool = _readable_keys(module, env, exclude)
    return _pick(rng, pool or _readable_keys(module, env, exclude))


def _sensor_pool(key: str, env: Env, exclude: set[str],
                 accepts: tuple[Shape, ...] | None) -> list[str]:
    """The sensors :func:`_sibling_key` prefers for the sensor ``key``: those not excluded whose
    shape ``accepts`` takes (None: any; empty: ``key``'s own shape), of every family."""
    wanted = accepts if accepts is None or accepts else (tuple(env.body.sensors[key].shape),)
    return sorted(s for s, spec in env.body.sensors.items() if s not in exclude and (
        wanted is None or any(compatible(tuple(spec.shape), w) for w in wanted)))


def _accepted_shapes(atom: n.Atom, name: str, env: Env) -> tuple[Shape, ...] | None:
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


def _mutable_molecules(module: n.Module, target: Target = Target()) -> list[n.Molecule]:
    return [m for m in module.molecules if "frozen" not in m.tags
            and (target.molecule is None or m.name == target.molecule)]


def _atom_sites(module: n.Module, pred: Callable[[n.Molecule, n.Atom], bool] = lambda m, a: True,
                target: Target = Target()):
    return [(m, a) for m in _mutable_molecules(module, target) for a in m.atoms
            if (target.atom is None or a.name == target.atom) and pred(m, a)]


def _set_molecule(module: n.Module, old: n.Molecule, new: n.Molecule) -> n.Module:
    return n.replace(module, molecules=tuple(new if m is old else m for m in module.molecules),
                     span=module.span)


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


def _lineage(mol: n.Molecule, op: str, change: str) -> n.Molecule:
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


def _wire_copy(module: n.Module, renames: dict[str, str]) -> n.Module:
    """Every reader of a parent key also gets the copy's key as a competing source (games too:
    "game atoms that observe the memory location of the parent actor atom must also be modified
    to observe the memory location of the offspring")."""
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
        if "frozen" in mol.tags:
            mols.append(mol)
            continue
        atoms = tuple(n.replace(a, inputs=tuple(add_sources(i) for i in a.inputs))
                      if any(s.key in renames for i in a.inputs for s in i.sources) else a
                      for a in mol.atoms)
        mols.append(n.replace(mol, atoms=atoms) if atoms != mol.atoms else mol)
    return n.replace(module, molecules=tuple(mols))


def _copy_atom(module: n.Module, mol: n.Molecule, atom: n.Atom, env: Env, tag: str,
               made_by: str) -> tuple[n.Atom, dict[str, str]]:
    """A copy of ``atom`` with a fresh name and fresh output keys (not yet in the tree)."""
    taken_keys = _all_keys(module, env)
    names = {a.name for a in mol.atoms}
    new_name = _fresh(atom.name, names, tag)
    renames = {}
    outs = []
    for o in atom.outputs:
        new_key = _fresh(o.key, taken_keys, tag)
        renames[o.key] = new_key
        outs.append(n.Output(o.name, new_key))
    copy = n.Atom(new_name, atom.transfer, atom.inputs, tuple(outs), atom.registers,
                  atom.condition, n.meta_set((), "made_by", n.String(made_by)))
    return n.strip_spans(copy), renames


def _insert_copy(module: n.Module, mol: n.Molecule, parent: n.Atom, copy: n.Atom,
                 renames: dict[str, str]) -> tuple[n.Module, n.Molecule]:
    atoms = []
    for a in mol.atoms:
        atoms.append(a)
        if a is parent:
            atoms.append(copy)
    new_mol = n.replace(mol, atoms=tuple(atoms))
    module = _set_molecule(module, mol, new_mol)
    module = _wire_copy(module, renames)
    return module, next(m for m in module.molecules if m.name == mol.name)


def _finish(module: n.Module, mol_name: str | None, op: str,
            change: str) -> tuple[n.Module, str, str]:
    """What an operator returns: the new tree, the change, the molecule that carries the
    lineage (``mutate`` makes the tree canonical, then stamps that molecule)."""
    return module, change, mol_name or ""


def _clean(x: n.Node) -> n.Node:
    if isinstance(x, n.Unary) and x.op == "-" and isinstance(x.operand, n.Num):
        return n.Num(-x.operand.value)
    return x if x.span is None else n.replace(x)


def _canonical(module: n.Module, parent: n.Module, memo: Memo | None = None) -> n.Module:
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
    """``n.transform(mol, _clean)``, kept in ``memo`` (a parsed population's molecules carry
    spans, and each mutant of it would walk every one of them again)."""
    clean = memo.get("canonical", mol) if memo is not None else None
    if clean is None:
        clean = n.transform(mol, _clean)
        if memo is not None:
            memo.put("canonical", mol, clean)
    return clean


def literal_for(kind: ParamKind, value) -> n.Literal:
    """A Python parameter value back as the literal its kind is written with."""
    if kind in (ParamKind.ENUM, ParamKind.JOINT):
        return n.Symbol(value)
    if kind is ParamKind.STR:
        return n.String(value)
    if kind is ParamKind.JOINTS:
        return n.ListLit(tuple(n.Symbol(v) for v in value))
    if kind is ParamKind.KEYS:
        return n.ListLit(tuple(n.String(v) for v in value))
    if kind is ParamKind.FLOATS:
        return n.ListLit(tuple(n.Number(float(v)) for v in value))
    if kind is ParamKind.FLOAT:
        return n.Number(float(value))
    if kind is ParamKind.INT:
        return n.Number(int(value))
    if kind is ParamKind.BOOL:
        return n.Bool(bool(value))
    raise TypeError(kind)


def _params_of(atom: n.Atom, t: type[AtomType]) -> dict:
    assert isinstance(atom.transfer, n.TypedTransfer)
    out = {}
    for p in atom.transfer.params:
        spec = t.param(p.name)
        if spec is not None:
            out[p.name] = param_value(spec, p.value)[0]
    return out


def _with_params(tr: n.TypedTransfer, t: type[AtomType], values: dict) -> n.TypedTransfer:
    params = list(tr.params)
    for name, value in values.items():
        spec = t.param(name)
        if spec is None:
            continue
        lit = literal_for(spec.kind, value)
        i = next((k for k, p in enumerate(params) if p.name == name), None)
        if i is None:
            params.append(n.Param(name, lit))
        elif params[i].value != lit:
            params[i] = n.Param(name, lit)
    return n.replace(tr, params=tuple(params))


# ---------------------------------------------------------------- genetic programming on expressions

def _scope(atom: n.Atom) -> list[str]:
    return sorted({i.name for i in atom.inputs} | {r.name for r in atom.registers} | {"t"})


def _paths(e: n.Expr, path: tuple[int, ...] = ()) -> list[tuple[tuple[int, ...], n.Expr]]:
    out = [(path, e)]
    for i, c in enumerate(_kids(e)):
        out.extend(_paths(c, path + (i,)))
    return out


def _value_paths(e: n.Expr, path: tuple[int, ...] = ()) -> list[tuple[tuple[int, ...], n.Expr]]:
    """:func:`_paths` without what lies inside an index: in `v[0]` the 0 is a position, not a
    constant to perturb or a subtree to replace (`v[0.02169]` means nothing)."""
    out = [(path, e)]
    for i, c in enumerate(_kids(e)):
        if not (isinstance(e, n.Index) and i == 1):
            out.extend(_value_paths(c, path + (i,)))
    return out


def _kids(e: n.Expr) -> list[n.Expr]:
    if isinstance(e, n.Binary):
        return [e.left, e.right]
    if isinstance(e, n.Unary):
        return [e.operand]
    if isinstance(e, n.Index):
        return [e.target, e.index]
    if isinstance(e, (n.Call, n.Vector)):
        return list(e.args if isinstance(e, n.Call) else e.items)
    return []


def _with_kids(e: n.Expr, kids: list[n.Expr]) -> n.Expr:
    if isinstance(e, n.Binary):
        return n.replace(e, left=kids[0], right=kids[1])
    if isinstance(e, n.Unary):
        return n.replace(e, operand=kids[0])
    if isinstance(e, n.Index):
        return n.replace(e, target=kids[0], index=kids[1])
    if isinstance(e, n.Call):
        return n.replace(e, args=tuple(kids))
    if isinstance(e, n.Vector):
        return n.replace(e, items=tuple(kids))
    return e


def _replace_at(e: n.Expr, path: tuple[int, ...], new: n.Expr) -> n.Expr:
    if not path:
        return new
    kids = _kids(e)
    kids[path[0]] = _replace_at(kids[path[0]], path[1:], new)
    return _with_kids(e, kids)


def random_expr(rng: np.random.Generator, names: Sequence[str], depth: int = 2) -> n.Expr:
    """A small random expression over ``names`` (GP's "grow" initialisation)."""
    if depth <= 0 or rng.random() < 0.3:
        if names and rng.random() < 0.7:
            return n.Var(_pick(rng, list(names)))
        return n.Num(_round(float(rng.normal(0.0, 1.0))))
    choice = rng.random()
    if choice < 0.6:
        op = _pick(rng, ARITHMETIC_OPS)
        return n.Binary(op, random_expr(rng, names, depth - 1), random_expr(rng, names, depth - 1))
    unary = [f for f, spec in FUNCTIONS.items() if 1 in spec.arities]
    return n.Call(_pick(rng, sorted(unary)), (random_expr(rng, names, depth - 1),))


def _round(v: float) -> float:
    return float(f"{v:.4g}")


def gp_point(e: n.Expr, scope: Sequence[str], rng: np.random.Generator) -> tuple[n.Expr, str]:
    """Point mutation: one operator, function or variable for another of the same arity."""
    sites = [(p, x) for p, x in _paths(e)
             if isinstance(x, (n.Binary, n.Call)) or (isinstance(x, n.Var) and len(scope) > 1)]
    path, node = _pick(rng, sites)
    if isinstance(node, n.Binary):
        group = next(g for g in (ARITHMETIC_OPS, COMPARISON_OPS, LOGIC_OPS) if node.op in g)
        new: n.Expr = n.replace(node, op=_pick(rng, [o for o in group if o != node.op]))
    elif isinstance(node, n.Call):
        peers = sorted(f for f, spec in FUNCTIONS.items()
                       if len(node.args) in spec.arities and f != node.func)
        if not peers:
            raise NotApplicable(f"no function like {node.func}")
        new = n.replace(node, func=_pick(rng, peers))
    else:
        new = n.Var(_pick(rng, [s for s in scope if s != node.name]))
    return _replace_at(e, path, new), f"point: `{expr_text(node)}` -> `{expr_text(new)}`"


def gp_subtree(e: n.Expr, scope: Sequence[str], rng: np.random.Generator) -> tuple[n.Expr, str]:
    """Subtree mutation: a random subtree (not an index) replaced by a new, different one."""
    path, node = _pick(rng, _value_paths(e))
    for _ in range(REDRAWS):
        new = random_expr(rng, scope, depth=2)
        if new != node:
            return _replace_at(e, path, new), f"subtree: `{expr_text(node)}` -> `{expr_text(new)}`"
    raise NotApplicable(f"no new subtree for `{expr_text(node)}`")


def gp_constant(e: n.Expr, scope: Sequence[str], rng: np.random.Generator) -> tuple[n.Expr, str]:
    """Constant perturbation: one number (never an index) moved by a Gaussian step."""
    sites = [(p, x) for p, x in _value_paths(e) if isinstance(x, n.Num)]
    path, node = _pick(rng, sites)
    for _ in range(REDRAWS):
        value = _round(node.value + float(rng.normal(0.0, 0.1 * abs(node.value) + 0.1)))
        if value != node.value:
            new = n.Num(value)
            return _replace_at(e, path, new), f"constant: {expr_text(node)} -> {expr_text(new)}"
    raise NotApplicable(f"the constant {expr_text(node)} does not move")


#: How many times an operator redraws a change that would change nothing before it gives up.
REDRAWS = 16

GP_OPS = {"gp_point": gp_point, "gp_subtree": gp_subtree, "gp_constant": gp_constant}


# ---------------------------------------------------------------- A-type operators

def _generic(atom: n.Atom, module: n.Module, env: Env, rng: np.random.Generator,
             own_keys: Iterable[str]) -> tuple[n.Atom, str]:
    """Generic mutation of a copy: the identity (or, where the type allows, the number) of its
    inputs and of its optional outputs."""
    t = env.registry.get(atom.transfer.type_name)
    choices = []
    if atom.inputs:
        choices.append("rebind")
    variadic = t is not None and (t.variadic_inputs or isinstance(atom.transfer, n.ExprTransfer))
    if variadic:
        choices.append("add_input")
    used = set()
    if isinstance(atom.transfer, n.ExprTransfer):
        used = {x.name for x in atom.transfer.expr.walk() if isinstance(x, n.Var)}
    if atom.condition is not None:
        used |= {x.name for x in atom.condition.walk() if isinstance(x, n.Var)}
    declared = {p.name: p for p in t.inputs} if t else {}
    droppable = [i for i in atom.inputs if i.name not in used and
                 (i.name not in declared or declared[i.name].optional)]
    if droppable:
        choices.append("drop_input")
    if t is not None and isinstance(atom.transfer, n.TypedTransfer):
        unbound = [p for p in t.outputs if p.optional and atom.output(p.name) is None]
        if unbound:
            choices.append("add_output")
    if not choices:
        raise NotApplicable(f"atom {atom.name} has no inputs or outputs to vary")
    what = _pick(rng, choices)
    own = set(own_keys)
    if what == "rebind":
        inp = _pick(rng, atom.inputs)
        k = int(rng.integers(len(inp.sources)))
        old = inp.sources[k]
        key = _sibling_key(old.key, module, env, rng, own | {s.key for s in inp.sources},
                           _accepted_shapes(atom, inp.name, env))
        sources = inp.sources[:k] + (n.Source(key, old.strength),) + inp.sources[k + 1:]
        new_inp = n.replace(inp, sources=sources)
        return (n.replace(atom, inputs=tuple(new_inp if i is inp else i for i in atom.inputs)),
                f"input {inp.name}: {old.key} -> {key}")
    if what == "add_input":
        taken = {i.name for i in atom.inputs} | {r.name for r in atom.registers} | \
            set(BUILTIN_NAMES) | KEYWORDS | set(declared)
        name = _fresh("in", taken, "x") if "x" not in taken else _fresh("x", taken, "")
        key = _pick(rng, _readable_keys(module, env, own))
        new_inp = n.Input(name, (n.Source(key),))
        return n.replace(atom, inputs=atom.inputs + (new_inp,)), f"new input {name} <- {key}"
    if what == "drop_input":
        inp = _pick(rng, droppable)
        return (n.replace(atom, inputs=tuple(i for i in atom.inputs if i is not inp)),
                f"dropped input {inp.name}")
    port = _pick(rng, unbound)
    taken_keys = _all_keys(module, env)
    key = _fresh(f"{atom.name}/{port.name}", taken_keys, "o")
    return (n.replace(atom, outputs=atom.outputs + (n.Output(port.name, key),)),
            f"new output {port.name} -> {key}")


def op_atom_copy(module: n.Module, rng: np.random.Generator, env: Env,
                 target: Target = Target()):
    """A-type replication: copy an atom's whole tuple, with generic mutation of its inputs or
    outputs; the copy writes new keys that the parent's readers get as competing sources."""
    mol, atom = _pick(rng, _atom_sites(module, target=target))
    copy, renames = _copy_atom(module, mol, atom, env, "c", f"atom_copy of {atom.name}")
    copy, what = _generic(copy, module, env, rng, renames.values())
    module, mol = _insert_copy(module, mol, atom, copy, renames)
    return _finish(module, mol.name, "atom_copy",
                   f"copied atom {atom.name} of {mol.name} as {copy.name}; {what}")


def _specific(atom: n.Atom, env: Env, rng: np.random.Generator) -> tuple[n.Transfer, str]:
    """The atom's transfer after its type's specific mutation: a GP operator for an expression
    (subtree replacement when the one drawn has no site), the type's own operator otherwise.
    A mutation that leaves every parameter's value as it was is redrawn; :class:`NotApplicable`
    if none changes anything (a type without mutable parameters)."""
    if isinstance(atom.transfer, n.ExprTransfer):
        fn = GP_OPS[_pick(rng, sorted(GP_OPS))]
        try:
            new_expr, what = fn(atom.transfer.expr, _scope(atom), rng)
        except NotApplicable:
            new_expr, what = gp_subtree(atom.transfer.expr, _scope(atom), rng)
        return n.ExprTransfer(new_expr), what
    t = env.registry[atom.transfer.type_name]
    before = _params_of(atom, t)
    for _ in range(REDRAWS):
        result = t.mutate(before, rng, env.body.joints)
        if t.with_defaults(dict(result.params)) != t.with_defaults(before):
            return _with_params(atom.transfer, t, dict(result.params)), result.description
    raise NotApplicable(f"the specific mutation of {atom.name} changes nothing")


def op_atom_specific(module: n.Module, rng: np.random.Generator, env: Env,
                     target: Target = Target()):
    """A-type replication with the atom type's specific mutation on the copy (a hill climber's
    step size, acceptance or direction; which joints a motor atom drives; GP for expressions)."""
    mol, atom = _pick(rng, _atom_sites(module, target=target))
    copy, renames = _copy_atom(module, mol, atom, env, "c", f"atom_specific of {atom.name}")
    transfer, what = _specific(atom, env, rng)
    copy = n.replace(copy, transfer=transfer)
    module, mol = _insert_copy(module, mol, atom, copy, renames)
    return _finish(module, mol.name, "atom_specific",
                   f"copied atom {atom.name} of {mol.name} as {copy.name}; {what}")


def _gp_operator(name: str):
    fn = GP_OPS[name]

    def apply(module: n.Module, rng: np.random.Generator, env: Env, target: Target = Target()):
        sites = _atom_sites(module, lambda m, a: isinstance(a.transfer, n.ExprTransfer), target)
        if name == "gp_constant":
            sites = [(m, a) for m, a in sites if any(isinstance(x, n.Num)
                                                     for _, x in _value_paths(a.transfer.expr))]
        if name == "gp_point":
            sites = [(m, a) for m, a in sites if any(isinstance(x, (n.Binary, n.Call))
                                                     for x in a.transfer.expr.walk())
                     or len(_scope(a)) > 1]
        mol, atom = _pick(rng, sites)
        copy, renames = _copy_atom(module, mol, atom, env, "c", f"{name} of {atom.name}")
        new_expr, what = fn(atom.transfer.expr, _scope(atom), rng)
        copy = n.replace(copy, transfer=n.ExprTransfer(new_expr))
        module, mol = _insert_copy(module, mol, atom, copy, renames)
        return _finish(module, mol.name, name,
                       f"copied atom {atom.name} of {mol.name} as {copy.name}; {what}")
    apply.__doc__ = fn.__doc__
    return apply


def op_crossover(module: n.Module, rng: np.random.Generator, env: Env,
                 target: Target = Target()):
    """A-type crossover (Fig. 3b): a copy of one atom that takes half its parameters from another
    atom of the same type, or, for expressions, a subtree of the other's expression."""
    sites = _atom_sites(module, target=target)
    pairs = [(m, a, b) for m, a in sites for m2, b in
             ((mm, bb) for mm in module.molecules for bb in mm.atoms)
             if b is not a and a.transfer.type_name == b.transfer.type_name]
    # only pairs that can make a copy unlike its parent: expressions that differ somewhere (or
    # have several subtrees to swap), types whose parameters differ in value somewhere
    pairs = [(m, a, b) for m, a, b in pairs if _crossable(a, b, env)]
    mol, a, b = _pick(rng, pairs)
    copy, renames = _copy_atom(module, mol, a, env, "x", f"crossover of {a.name} and {b.name}")
    if isinstance(a.transfer, n.ExprTransfer):
        scope = _scope(a)
        for _ in range(REDRAWS):
            path, node = _pick(rng, _value_paths(a.transfer.expr))
            _, donor = _pick(rng, _paths(b.transfer.expr))
            donor = n.transform(donor, lambda x: n.Var(_pick(rng, scope))
                                if isinstance(x, n.Var) and x.name not in scope else x)
            if donor != node:
                break
        else:
            raise NotApplicable(f"no subtree of {b.name} changes {a.name}")
        new_expr = _replace_at(a.transfer.expr, path, donor)
        copy = n.replace(copy, transfer=n.ExprTransfer(new_expr))
        what = f"took `{expr_text(donor)}` from {b.name}"
    else:
        t = env.registry[a.transfer.type_name]
        pa, pb = _params_of(a, t), _params_of(b, t)
        fa, fb = t.with_defaults(pa), t.with_defaults(pb)
        differ = sorted(k for k in fb if fb[k] != fa.get(k))
        # each differing parameter from b with probability 1/2, at least one
        taken = [k for k in differ if rng.random() < 0.5] or [_pick(rng, differ)]
        mixed = dict(pa) | {k: fb[k] for k in taken}
        copy = n.replace(copy, transfer=_with_params(a.transfer, t, mixed))
        what = f"parameters {', '.join(taken)} from {b.name}"
    module, mol = _insert_copy(module, mol, a, copy, renames)
    return _finish(module, mol.name, "crossover",
                   f"crossed atom {a.name} of {mol.name} with {b.name} as {copy.name}; {what}")


def _crossable(a: n.Atom, b: n.Atom, env: Env) -> bool:
    """Whether a crossover of ``a`` with ``b`` can change ``a``."""
    if isinstance(a.transfer, n.ExprTransfer):
        return a.transfer.expr != b.transfer.expr or len(_value_paths(a.transfer.expr)) > 1
    t = env.registry.get(a.transfer.type_name)
    if t is None:
        return False
    return t.with_defaults(_params_of(a, t)) != t.with_defaults(_params_of(b, t))


# ---------------------------------------------------------------- M-type: duplication and divergence

def _diverge(mol: n.Molecule, module: n.Module, env: Env,
             rng: np.random.Generator) -> tuple[n.Molecule, str]:
    """One in-place change in a duplicated molecule: a parameter, an input, an expression, or,
    for a game, the direction of its fitness ("minimise instead of maximise")."""
    options = ["specific", "rebind"]
    if mol.kind == "game":
        options.append("goal")
    kind = _pick(rng, options)
    if kind == "goal" and mol.fitness is not None:
        goal = "min" if mol.fitness.goal == "max" else "max"
        return (n.replace(mol, fitness=n.replace(mol.fitness, goal=goal)),
                f"fitness {mol.fitness.goal} -> {goal}")
    atom = _pick(rng, mol.atoms)
    if kind == "rebind" and atom.inputs:
        new_atom, what = _generic(atom, module, env, rng, ())
    else:
        transfer, what = _specific(atom, env, rng)
        new_atom = n.replace(atom, transfer=transfer)
    atoms = tuple(new_atom if a is atom else a for a in mol.atoms)
    return n.replace(mol, atoms=atoms), f"atom {atom.name}: {what}"


def _replicate(module: n.Module, mol: n.Molecule,
               env: Env) -> tuple[n.Module, n.Molecule, dict[str, str]]:
    """``module`` with a copy of ``mol`` right after it: a fresh molecule name, every key its
    atoms write renamed (what it reads from itself stays inside the copy), the readers elsewhere
    wired to the copy's keys too. The copy carries the parent's id (its lineage is not yet
    stamped) and no ``reflex`` tag. Returns the module, the copy and the key renames."""
    taken_keys = _all_keys(module, env)
    names = {m.name for m in module.molecules}
    new_name = _fresh(mol.name, names, "d")
    # the body's motors stay as they are: the copy drives the same body (a motor key renamed
    # would be a key the body lacks, E0110)
    internal = {k for a in mol.atoms for k in (o.key for o in a.outputs)
                if env.body.resolve(k) not in env.body.motors}
    renames = {k: _fresh(k, taken_keys, "d") for k in sorted(internal)}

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
    others = _wire_copy(n.replace(module, molecules=tuple(m for m in module.molecules
                                                          if m is not mol)), renames)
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
    out = _canonical(out, module, env.memo)
    copy = out.molecule(copy.name)
    out = _set_molecule(out, copy, _lineage(copy, "replicate", (
        f"replicated molecule {name} as {copy.name} ({len(renames)} keys renamed)")))
    _refuse_oversize(out, "replicate", module, env.memo)
    return out, copy.name


def stamp_offspring(mol: n.Molecule, parent: n.Molecule, op: str, change: str) -> n.Molecule:
    """``mol`` stamped as the one-step child of ``parent`` whatever steps made it (a replicate
    then an operator on it): the parent's meta, then its lineage (id, parents, generation, op,
    change), so an offspring's ``parents`` name an id its store knows."""
    meta = parent.meta
    if not isinstance(n.meta_get(meta, "id"), n.String):  # an innate molecule: named by its name
        meta = n.meta_set(meta, "id", n.String(parent.name))
    return _lineage(n.replace(mol, meta=meta), op, change)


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
    return _canonical(_set_molecule(module, mol, new), module, env.memo), what


def op_duplicate(module: n.Module, rng: np.random.Generator, env: Env,
                 target: Target = Target()):
    """M-type: duplicate a whole molecule to a disconnected place (every key its atoms write is
    renamed), let the games that observe it observe the copy too, then diverge the copy."""
    if target.molecule is None:
        mol = _pick(rng, _mutable_molecules(module) or list(module.molecules))
    else:  # as when every molecule is frozen: a frozen one may be copied (it never changes)
        mol = _pick(rng, [m for m in module.molecules if m.name == target.molecule])
    out, copy, renames = _replicate(module, mol, env)
    diverged, what = _diverge(copy, out, env, rng)
    out = _set_molecule(out, copy, diverged)
    return _finish(out, copy.name, "duplicate",
                   f"duplicated molecule {mol.name} as {copy.name} ({len(renames)} keys renamed); "
                   f"diverged: {what}")


# ---------------------------------------------------------------- deletion

def op_delete(module: n.Module, rng: np.random.Generator, env: Env,
              target: Target = Target()):
    """Deletion, so that molecules can shrink as well as grow: an atom (never an innate atom of
    a reflex), a competing source, or a whole molecule that nothing else depends on."""
    sites = []
    for mol in _mutable_molecules(module, target):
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
    what, mol, atom, extra = _pick(rng, sites)
    if what == "molecule":
        others = tuple(m for m in module.molecules if m is not mol)
        out = _drop_sources(n.replace(module, molecules=others), _keys_of(mol.atoms, env))
        # the lineage goes on a molecule that remains (one that lost a source, if any)
        changed = [m for m, was in zip(out.molecules, others) if m != was and "frozen" not in m.tags]
        target = (changed or _mutable_molecules(out) or [None])[0]
        return _finish(out, target.name if target else None, "delete",
                       f"deleted molecule {mol.name}")
    if what == "atom":
        new_mol = n.replace(mol, atoms=tuple(a for a in mol.atoms if a is not atom))
        out = _drop_sources(_set_molecule(module, mol, new_mol), _keys_of([atom], env))
        return _finish(out, mol.name, "delete", f"deleted atom {atom.name} of {mol.name}")
    inp, s = extra
    new_inp = n.replace(inp, sources=tuple(x for x in inp.sources if x is not s))
    new_atom = n.replace(atom, inputs=tuple(new_inp if i is inp else i for i in atom.inputs))
    new_mol = n.replace(mol, atoms=tuple(new_atom if a is atom else a for a in mol.atoms))
    return _finish(_set_molecule(module, mol, new_mol), mol.name, "delete",
                   f"deleted source {s.key} of input {inp.name} of atom {atom.name}")


def _keys_of(atoms: Iterable[n.Atom], env: Env) -> set[str]:
    return {k for a in atoms for k in (o.key for o in a.outputs)}


def _removable(module: n.Module, env: Env, atoms: Sequence[n.Atom]) -> bool:
    """Whether removing ``atoms`` leaves every remaining read satisfied: each reader of their
    keys keeps another readable source, and no fitness line loses its key."""
    gone = {id(a) for a in atoms}
    lost = _keys_of(atoms, env)
    still = {env.body.resolve(k) for m in module.molecules for a in m.atoms if id(a) not in gone
             for k in written_keys(a, env.registry, env.memo)}
    lost -= still
    if not lost:
        return True
    readable = still | set(env.body.sensors)  # a motor key nothing writes holds a constant
    for m in module.molecules:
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
    def fix(x: n.Node) -> n.Node:
        if isinstance(x, n.Input) and any(s.key in lost for s in x.sources):
            kept = tuple(s for s in x.sources if s.key not in lost)
            return n.replace(x, sources=kept or x.sources)
        return x
    if not isinstance(node, n.Module):
        return n.transform(node, fix)
    # only the molecules that read a lost key change (the same tree as transforming the whole
    # module, without walking every molecule of a population)
    mols = tuple(n.transform(m, fix) if any(s.key in lost for a in m.atoms for i in a.inputs
                                            for s in i.sources) else m
                 for m in node.molecules)
    if all(a is b for a, b in zip(mols, node.molecules)):
        return node
    return dataclasses.replace(node, molecules=mols)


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
    lost = _keys_of(mol.atoms, env)
    innate = [m.name for m in module.molecules if m.reflex for a in m.atoms
              if n.meta_get(a.meta, "made_by") is None and any(i.sources[0].key in lost
                                                               for i in a.inputs)]
    if innate:  # a reflex never loses what is innate (its atoms' first sources)
        raise NotApplicable(f"molecule {name} writes an innate source of reflex {innate[0]}")
    # only the readers are rebuilt (a population's module is large, its readers are few)
    others = tuple(_drop_sources(m, lost) if any(s.key in lost for a in m.atoms
                                                 for i in a.inputs for s in i.sources) else m
                   for m in module.molecules if m is not mol)
    return n.replace(module, molecules=others)


# ---------------------------------------------------------------- the table

OPERATORS: dict[str, Operator] = {op.name: op for op in (
    Operator("atom_copy", "A-type", op_atom_copy.__doc__ or "", op_atom_copy),
    Operator("atom_specific", "A-type", op_atom_specific.__doc__ or "", op_atom_specific),
    Operator("gp_point", "A-type", gp_point.__doc__ or "", _gp_operator("gp_point")),
    Operator("gp_subtree", "A-type", gp_subtree.__doc__ or "", _gp_operator("gp_subtree")),
    Operator("gp_constant", "A-type", gp_constant.__doc__ or "", _gp_operator("gp_constant")),
    Operator("crossover", "A-type", op_crossover.__doc__ or "", op_crossover),
    Operator("duplicate", "M-type", op_duplicate.__doc__ or "", op_duplicate),
    Operator("delete", "deletion", op_delete.__doc__ or "", op_delete),
)}


def mutate(module: n.Module, rng: np.random.Generator, op: str | None, env: Env,
           attempts: int = 8, molecule: str | None = None, atom: str | None = None) -> Mutant:
    """One one-step mutant of ``module`` on ``env`` (registry and body: no default here, the
    language knows no body). With ``op`` None an operator is drawn at random among those that
    apply. ``molecule`` (a name) and ``atom`` (an atom name in it, or ``"mol.atom"``) say where
    to act; None draws the site at random. A mutant that would add a shape error (e.g. a vector
    rewired into a scalar port) is redrawn. Raises :class:`NotApplicable` when none (or not
    ``op``) applies there, :class:`TooLarge` (a kind of NotApplicable) when every mutant tried
    would be beyond the size limits, ``KeyError`` for an unknown operator, molecule or atom."""
    if op is not None and op not in OPERATORS:
        raise KeyError(op)
    target = _target(module, molecule, atom)
    names = [op] if op else sorted(OPERATORS)
    too_large: TooLarge | None = None
    clean = not shape_errors(module, env.registry, env.body, env.memo)
    for _ in range(attempts):
        name = names[int(rng.integers(len(names)))] if op is None else op
        try:
            new, description, changed = OPERATORS[name].apply(module, rng, env, target)
            new = _canonical(new, module, env.memo)
            if changed:
                new = _set_molecule(new, new.molecule(changed),
                                    _lineage(new.molecule(changed), name, description))
            _refuse_oversize(new, name, module, env.memo)
        except TooLarge as exc:
            too_large = exc
            continue
        except NotApplicable:
            continue
        if clean and shape_errors(new, env.registry, env.body, env.memo):
            continue  # e.g. a vector rewired into a scalar port: try another site
        return Mutant(new, name, description, changed)
    if too_large is not None:
        raise too_large
    where = f" in molecule {target.molecule}" if target.molecule else ""
    where += f" at atom {target.atom}" if target.atom else ""
    raise NotApplicable(f"no site for {'operator ' + op if op else 'any operator'}{where} in this "
                        "module")


def _target(module: n.Module, molecule: str | None, atom: str | None) -> Target:
    """The checked :class:`Target` (an unknown molecule or atom is a ``KeyError``)."""
    if atom is not None and molecule is None and "." in atom:
        molecule, atom = atom.split(".", 1)
    if molecule is not None and module.molecule(molecule) is None:
        raise KeyError(f"no molecule {molecule!r} in this module")
    if atom is not None:
        owners = [m.name for m in module.molecules if m.atom(atom) is not None
                  and (molecule is None or m.name == molecule)]
        if not owners:
            raise KeyError(f"no atom {atom!r}" + (f" in molecule {molecule!r}" if molecule else ""))
        if len(owners) > 1:
            raise KeyError(f"atom {atom!r} is in several molecules ({', '.join(owners)}); "
                           "name the molecule")
        molecule = owners[0]
    return Target(molecule, atom)


def _molecule_bytes(mol: n.Molecule, memo: Memo) -> int:
    size = memo.get("bytes", mol)
    if size is None:
        size = len(print_molecule(mol).encode("utf-8"))
        memo.put("bytes", mol, size)
    return size


def _refuse_oversize(module: n.Module, op: str, parent: n.Module,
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

