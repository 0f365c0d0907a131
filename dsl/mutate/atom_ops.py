"""A-type operators (paper, "Replication and Mutation of Actor Atoms"): a copy of one atom with
fresh output keys, placed after its parent, that the parent's readers get as a competing source;
the copy varied by generic mutation (its inputs and outputs), by its type's specific mutation
(parameters, or GP on an expression) or by crossover with another atom of its type.

Why a module of its own: these act on one atom of a molecule; the generic and specific
mutations are also the divergence step of M-type duplication (``duplication``).
"""
from __future__ import annotations

from typing import Iterable

import numpy as np

from ...stdlib_atoms.contract import AtomType, ParamKind
from .. import nodes as n
from ..expressions import BUILTIN_NAMES
from ..params import param_value
from ..printer import expr as expr_text
from .core import REDRAWS, Env, NotApplicable, Target, atom_sites, finish, pick, set_molecule
from .gp import GP_OPS, atom_scope, expr_paths, gp_subtree, replace_at, value_paths
from .keys import accepted_shapes, all_keys, fresh, readable_keys, sibling_key, wire_copy


KEYWORDS = frozenset("language actor game atom meta fitness expr in out reg when max min true "
                     "false and or not".split())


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


def generic_mutation(atom: n.Atom, module: n.Module, env: Env, rng: np.random.Generator,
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
    what = pick(rng, choices)
    own = set(own_keys)
    if what == "rebind":
        inp = pick(rng, atom.inputs)
        k = int(rng.integers(len(inp.sources)))
        old = inp.sources[k]
        key = sibling_key(old.key, module, env, rng, own | {s.key for s in inp.sources},
                          accepted_shapes(atom, inp.name, env))
        sources = inp.sources[:k] + (n.Source(key, old.strength),) + inp.sources[k + 1:]
        new_inp = n.replace(inp, sources=sources)
        return (n.replace(atom, inputs=tuple(new_inp if i is inp else i for i in atom.inputs)),
                f"input {inp.name}: {old.key} -> {key}")
    if what == "add_input":
        taken = {i.name for i in atom.inputs} | {r.name for r in atom.registers} | \
            set(BUILTIN_NAMES) | KEYWORDS | set(declared)
        name = fresh("in", taken, "x") if "x" not in taken else fresh("x", taken, "")
        key = pick(rng, readable_keys(module, env, own))
        new_inp = n.Input(name, (n.Source(key),))
        return n.replace(atom, inputs=atom.inputs + (new_inp,)), f"new input {name} <- {key}"
    if what == "drop_input":
        inp = pick(rng, droppable)
        return (n.replace(atom, inputs=tuple(i for i in atom.inputs if i is not inp)),
                f"dropped input {inp.name}")
    port = pick(rng, unbound)
    taken_keys = all_keys(module, env)
    key = fresh(f"{atom.name}/{port.name}", taken_keys, "o")
    return (n.replace(atom, outputs=atom.outputs + (n.Output(port.name, key),)),
            f"new output {port.name} -> {key}")


def _copy_atom(module: n.Module, mol: n.Molecule, atom: n.Atom, env: Env, tag: str,
               made_by: str) -> tuple[n.Atom, dict[str, str]]:
    """A copy of ``atom`` with a fresh name and fresh output keys (not yet in the tree)."""
    taken_keys = all_keys(module, env)
    names = {a.name for a in mol.atoms}
    new_name = fresh(atom.name, names, tag)
    renames = {}
    outs = []
    for o in atom.outputs:
        new_key = fresh(o.key, taken_keys, tag)
        renames[o.key] = new_key
        outs.append(n.Output(o.name, new_key))
    copy = n.Atom(new_name, atom.transfer, atom.inputs, tuple(outs), atom.registers,
                  atom.condition, n.meta_set((), "made_by", n.String(made_by)))
    return n.strip_spans(copy), renames


def _insert_copy(module: n.Module, mol: n.Molecule, parent: n.Atom, copy: n.Atom,
                 renames: dict[str, str], env: Env) -> tuple[n.Module, n.Molecule]:
    atoms = []
    for a in mol.atoms:
        atoms.append(a)
        if a is parent:
            atoms.append(copy)
    new_mol = n.replace(mol, atoms=tuple(atoms))
    module = set_molecule(module, mol, new_mol)
    module = wire_copy(module, renames, env)
    return module, next(m for m in module.molecules if m.name == mol.name)


def op_atom_copy(module: n.Module, rng: np.random.Generator, env: Env,
                 target: Target = Target()):
    """A-type replication: copy an atom's whole tuple, with generic mutation of its inputs or
    outputs; the copy writes new keys that the parent's readers get as competing sources."""
    mol, atom = pick(rng, atom_sites(module, target=target))
    copy, renames = _copy_atom(module, mol, atom, env, "c", f"atom_copy of {atom.name}")
    copy, what = generic_mutation(copy, module, env, rng, renames.values())
    module, mol = _insert_copy(module, mol, atom, copy, renames, env)
    return finish(module, mol.name,
                  f"copied atom {atom.name} of {mol.name} as {copy.name}; {what}")


def specific_mutation(atom: n.Atom, env: Env, rng: np.random.Generator) -> tuple[n.Transfer, str]:
    """The atom's transfer after its type's specific mutation: a GP operator for an expression
    (subtree replacement when the one drawn has no site), the type's own operator otherwise.
    A mutation that leaves every parameter's value as it was is redrawn; :class:`NotApplicable`
    if none changes anything (a type without mutable parameters)."""
    if isinstance(atom.transfer, n.ExprTransfer):
        fn = GP_OPS[pick(rng, sorted(GP_OPS))]
        try:
            new_expr, what = fn(atom.transfer.expr, atom_scope(atom), rng)
        except NotApplicable:
            new_expr, what = gp_subtree(atom.transfer.expr, atom_scope(atom), rng)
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
    mol, atom = pick(rng, atom_sites(module, target=target))
    copy, renames = _copy_atom(module, mol, atom, env, "c", f"atom_specific of {atom.name}")
    transfer, what = specific_mutation(atom, env, rng)
    copy = n.replace(copy, transfer=transfer)
    module, mol = _insert_copy(module, mol, atom, copy, renames, env)
    return finish(module, mol.name,
                  f"copied atom {atom.name} of {mol.name} as {copy.name}; {what}")


def gp_operator(name: str):
    """The A-type operator of GP function ``name``: copy an ``expr`` atom that has a site for it
    and apply it to the copy's expression."""
    fn = GP_OPS[name]

    def apply(module: n.Module, rng: np.random.Generator, env: Env, target: Target = Target()):
        sites = atom_sites(module, lambda m, a: isinstance(a.transfer, n.ExprTransfer), target)
        if name == "gp_constant":
            sites = [(m, a) for m, a in sites if any(isinstance(x, n.Num)
                                                     for _, x in value_paths(a.transfer.expr))]
        if name == "gp_point":
            sites = [(m, a) for m, a in sites if any(isinstance(x, (n.Binary, n.Call))
                                                     for x in a.transfer.expr.walk())
                     or len(atom_scope(a)) > 1]
        mol, atom = pick(rng, sites)
        copy, renames = _copy_atom(module, mol, atom, env, "c", f"{name} of {atom.name}")
        new_expr, what = fn(atom.transfer.expr, atom_scope(atom), rng)
        copy = n.replace(copy, transfer=n.ExprTransfer(new_expr))
        module, mol = _insert_copy(module, mol, atom, copy, renames, env)
        return finish(module, mol.name,
                      f"copied atom {atom.name} of {mol.name} as {copy.name}; {what}")
    apply.__doc__ = fn.__doc__
    return apply


def op_crossover(module: n.Module, rng: np.random.Generator, env: Env,
                 target: Target = Target()):
    """A-type crossover (Fig. 3b): a copy of one atom that takes half its parameters from another
    atom of the same type, or, for expressions, a subtree of the other's expression."""
    sites = atom_sites(module, target=target)
    pairs = [(m, a, b) for m, a in sites for b in (bb for mm in module.molecules for bb in mm.atoms)
             if b is not a and a.transfer.type_name == b.transfer.type_name]
    # only pairs that can make a copy unlike its parent: expressions that differ somewhere (or
    # have several subtrees to swap), types whose parameters differ in value somewhere
    pairs = [(m, a, b) for m, a, b in pairs if _crossable(a, b, env)]
    mol, a, b = pick(rng, pairs)
    copy, renames = _copy_atom(module, mol, a, env, "x", f"crossover of {a.name} and {b.name}")
    if isinstance(a.transfer, n.ExprTransfer):
        scope = atom_scope(a)
        for _ in range(REDRAWS):
            path, node = pick(rng, value_paths(a.transfer.expr))
            _, donor = pick(rng, expr_paths(b.transfer.expr))
            donor = n.transform(donor, lambda x: n.Var(pick(rng, scope))
                                if isinstance(x, n.Var) and x.name not in scope else x)
            if donor != node:
                break
        else:
            raise NotApplicable(f"no subtree of {b.name} changes {a.name}")
        new_expr = replace_at(a.transfer.expr, path, donor)
        copy = n.replace(copy, transfer=n.ExprTransfer(new_expr))
        what = f"took `{expr_text(donor)}` from {b.name}"
    else:
        t = env.registry[a.transfer.type_name]
        pa, pb = _params_of(a, t), _params_of(b, t)
        fa, fb = t.with_defaults(pa), t.with_defaults(pb)
        differ = sorted(k for k in fb if fb[k] != fa.get(k))
        # each differing parameter from b with probability 1/2, at least one
        taken = [k for k in differ if rng.random() < 0.5] or [pick(rng, differ)]
        mixed = dict(pa) | {k: fb[k] for k in taken}
        copy = n.replace(copy, transfer=_with_params(a.transfer, t, mixed))
        what = f"parameters {', '.join(taken)} from {b.name}"
    module, mol = _insert_copy(module, mol, a, copy, renames, env)
    return finish(module, mol.name,
                  f"crossed atom {a.name} of {mol.name} with {b.name} as {copy.name}; {what}")


def _crossable(a: n.Atom, b: n.Atom, env: Env) -> bool:
    """Whether a crossover of ``a`` with ``b`` can change ``a``."""
    if isinstance(a.transfer, n.ExprTransfer):
        return a.transfer.expr != b.transfer.expr or len(value_paths(a.transfer.expr)) > 1
    t = env.registry.get(a.transfer.type_name)
    if t is None:
        return False
    return t.with_defaults(_params_of(a, t)) != t.with_defaults(_params_of(b, t))
