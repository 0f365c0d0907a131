"""Static shapes: which keys hold a scalar and which a vector of what size, before running.

Shapes come from what is known without running: the body's key shapes, each atom type's
``output_shapes`` hook (its declared ports, its ``size`` parameter, the shape of an input),
``constant`` values and ``expr`` results inferred from their inputs (vector literals, indexing,
reductions). Anything else is unknown (None) and never reported: no false errors. A key written
by several atoms with different shapes is unknown too.

Scalar and size-1 vectors are interchangeable (a 1-element array reads as its number).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Container, Iterator, Mapping

from . import nodes as n
from .diagnostics import Diagnostic
from .memo import Memo
from .params import param_value

if TYPE_CHECKING:
    from .checker import Context

Shape = tuple[int, ...]
UNKNOWN: None = None

#: expression functions that act elementwise on one argument (result: the argument's shape)
ELEMENTWISE = frozenset({"abs", "sqrt", "exp", "log", "tanh", "sigmoid", "sin", "cos", "sign"})
#: functions whose value is one number whatever their arguments
REDUCTIONS = frozenset({"sum", "mean", "norm", "dot", "dist"})


def size(shape: Shape) -> int:
    out = 1
    for d in shape:
        out *= d
    return out


def compatible(a: Shape | None, b: Shape | None) -> bool:
    """Whether a value of shape ``a`` may stand where ``b`` is expected (unknown always may)."""
    return a is None or b is None or a == b or size(a) == size(b) == 1


def show(shape: Shape | None) -> str:
    if shape is None:
        return "a value of unknown shape"
    return "a scalar" if size(shape) == 1 and len(shape) <= 1 else f"a {size(shape)}-vector"


def join(a: Shape | None, b: Shape | None) -> Shape | None:
    """The shape of a key two writes of shapes ``a`` and ``b`` may leave."""
    if a is None or b is None:
        return None
    if a == b:
        return a
    return a if size(a) == size(b) == 1 else None


def _broadcast(*shapes: Shape | None) -> Shape | None:
    """The expression language's elementwise rule: scalars (and 1-vectors) broadcast, vectors
    of unequal length are cut to the shortest."""
    if any(s is None for s in shapes):
        return None
    long = [size(s) for s in shapes if size(s) != 1]  # type: ignore[arg-type]
    return (min(long),) if long else ()


@dataclass
class IndexProblem:
    node: n.Index
    length: int
    index: int


@dataclass
class ExprShapes:
    """Infers the shape of expressions in one scope (an atom's inputs and registers)."""

    scope: Mapping[str, Shape | None]
    problems: list[IndexProblem] = field(default_factory=list)

    def of(self, e: n.Expr) -> Shape | None:
        # iterative post-order: expressions may nest as deep as the parser allows
        done: dict[int, Shape | None] = {}
        stack: list[tuple[n.Expr, bool]] = [(e, False)]
        while stack:
            node, ready = stack.pop()
            kids = list(node.children())
            if not ready and kids:
                stack.append((node, True))
                stack.extend((c, False) for c in kids)
                continue
            done[id(node)] = self._node(node, [done[id(c)] for c in kids])
        return done[id(e)]

    def _node(self, e: n.Expr, kids: list[Shape | None]) -> Shape | None:
        if isinstance(e, n.Num):
            return ()
        if isinstance(e, n.Var):
            return self.scope.get(e.name, () if e.name in ("t", "pi") else None)
        if isinstance(e, n.Vector):
            if any(k is None for k in kids):
                return None
            return (sum(size(k) for k in kids),)  # type: ignore[arg-type]
        if isinstance(e, n.Unary):
            return kids[0]
        if isinstance(e, n.Binary):
            return _broadcast(*kids)
        if isinstance(e, n.Index):
            target = kids[0]
            i = constant_index(e.index)
            if target is not None and len(target) == 1 and i is not None and \
                    not 0 <= i < size(target):  # a scalar indexes as itself
                self.problems.append(IndexProblem(e, size(target), i))
            return ()
        if isinstance(e, n.Call):
            if e.func in ELEMENTWISE:
                return kids[0] if kids else None
            if e.func in REDUCTIONS or e.func in ("min", "max") and len(kids) == 1:
                return ()
            if e.func in ("min", "max", "atan2", "clip", "select"):
                return _broadcast(*kids)
        return None


def constant_index(e: n.Expr) -> int | None:
    """The index a constant index expression selects (rounded as the evaluator rounds)."""
    sign = 1
    while isinstance(e, n.Unary) and e.op == "-":
        sign, e = -sign, e.operand
    if isinstance(e, n.Num) and abs(e.value) < 1e15:
        return int(round(sign * e.value))
    return None


def literal_shape(lit: Any) -> Shape | None:
    v = n.from_literal(lit)
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return ()
    if isinstance(v, tuple):
        return (len(v),)
    return None


def typed_params(cls: Any, atom: n.Atom, joints: tuple[str, ...]) -> dict[str, Any] | None:
    """The atom's parameters with defaults filled in, or None if one is written wrongly."""
    values = {}
    if isinstance(atom.transfer, n.TypedTransfer):
        for p in atom.transfer.params:
            spec = cls.param(p.name)
            if spec is None:
                return None
            v, problem = param_value(spec, p.value)
            if problem is not None or spec.problem(v, joints) is not None:
                return None
            values[p.name] = v
    full = cls.with_defaults(values)
    return None if any(p.required and p.name not in full for p in cls.params) else full


@dataclass
class AtomShapes:
    inputs: dict[str, Shape | None]
    outputs: dict[str, Shape | None]
    params: dict[str, Any] | None
    index_problems: list[IndexProblem]


@dataclass
class ShapeInfo:
    """Shapes of every key and of every atom's ports after inference."""

    keys: dict[str, Shape | None]
    atoms: dict[int, AtomShapes]  # by id() of the atom node


def infer(ctx: "Context") -> ShapeInfo:
    """Propagate shapes over the key graph until nothing changes (a worklist: a key's shape
    only moves from unset to a shape to unknown, so it ends). With a memo, a module that
    shares most of its molecules with one inferred before is composed from per-molecule
    results where that gives the worklist's own result (:func:`_compose`)."""
    where = list(ctx.atoms())
    memo = ctx.usable_memo
    if memo is None:
        return _infer(ctx, where)
    atoms = tuple(w.atom for w in where)   # the result is a function of these, in this order
    info = memo.get_group("shapes", atoms)
    if info is None:
        info = _compose(ctx, memo, atoms)
        if info is None:
            info = _infer(ctx, where)
        memo.put_group("shapes", atoms, info)
    return info


def _infer(ctx: "Context", where: list) -> ShapeInfo:
    return _run(ctx, where, ctx.writers)[0]


def _run(ctx: "Context", where: list, written: Container[str]) -> tuple[ShapeInfo, set[str]]:
    """The worklist over the atoms ``where`` (``written``: the keys some atom of the module
    writes, so that a key read and not in it is unknown): the shapes, and the keys whose shape
    changed after it was first set (for :func:`_compose`)."""
    body = ctx.body
    keys: dict[str, Shape | None] = {k: tuple(s.shape) for k, s in
                                     (*body.sensors.items(), *body.motors.items())}
    readers: dict[str, list[int]] = {}
    for i, w in enumerate(where):
        for inp in w.atom.inputs:
            for s in inp.sources:
                readers.setdefault(body.resolve(s.key), []).append(i)
    for key in readers:
        if key not in keys and key not in written:
            keys[key] = UNKNOWN  # read but never written: reported by E0108
    result: dict[int, AtomShapes] = {}
    done: set[int] = set()
    queue = deque(range(len(where)))
    moved: set[str] = set()

    def ready(i: int) -> bool:
        return all(body.resolve(s.key) in keys for inp in where[i].atom.inputs
                   for s in inp.sources)

    body_keys = body.sensors.keys() | body.motors.keys()

    def run(i: int) -> None:
        done.add(i)
        for key in _update(ctx, where[i].atom, keys, result, body_keys, moved):
            queue.extend(readers.get(key, ()))

    while True:
        while queue:
            i = queue.popleft()
            if i in done or ready(i):
                run(i)
        waiting = next((i for i in range(len(where)) if i not in done), None)
        if waiting is None:
            break
        run(waiting)  # in a cycle: its unset inputs count as unknown
    return ShapeInfo(keys, result), moved


@dataclass(frozen=True)
class _Ports:
    """What a molecule's atoms read and write, keys resolved, the body's keys left out."""

    reads: frozenset[str]
    writes: frozenset[str]          # with the keys its types write implicitly
    outputs: tuple[tuple[int, str], ...]   # (atom index in the molecule, key) of `out` lines


def _ports(ctx: "Context", memo: Memo, mol: n.Molecule, body_keys: set[str]) -> _Ports:
    got = memo.get_group("shape_ports", mol.atoms)
    if got is None:
        from .params import written_keys
        res = ctx.body.resolve
        got = _Ports(
            frozenset(k for a in mol.atoms for i in a.inputs for s in i.sources
                      if (k := res(s.key)) not in body_keys),
            frozenset(k for a in mol.atoms for w in written_keys(a, ctx.registry, memo)
                      if (k := res(w)) not in body_keys),
            tuple((j, k) for j, a in enumerate(mol.atoms) for o in a.outputs
                  if (k := res(o.key)) not in body_keys))
        memo.put_group("shape_ports", mol.atoms, got)
    return got


def _alone(ctx: "Context", memo: Memo, group: list[n.Molecule],
           writes: Container[str]) -> tuple[dict[str, Shape | None], dict[int, AtomShapes], set[str]]:
    """The worklist on the atoms of ``group`` alone (``writes``: the keys they write): their
    keys (the body's left out), their atoms' shapes and the keys that changed once set."""
    atoms = group[0].atoms if len(group) == 1 else tuple(a for m in group for a in m.atoms)
    got = memo.get_group("shapes_alone", atoms)
    if got is None:
        from .checker import Where
        info, moved = _run(ctx, [Where(m, a) for m in group for a in m.atoms], writes)
        body = ctx.body
        own = {k: v for k, v in info.keys.items() if k not in body.sensors and k not in body.motors}
        got = (own, info.atoms, moved)
        memo.put_group("shapes_alone", atoms, got)
    return got


#: the most molecules upstream of one (itself included) for which :func:`_compose` keeps the
#: worklist's result on them alone; a molecule with more (a game observing every actor) is
#: evaluated atom by atom instead
MAX_UPSTREAM = 8


def _upstream(i: int, ports: list[_Ports], writers: dict[str, set[int]]) -> list[int] | None:
    """Molecule ``i`` and every molecule that writes what one of them reads or writes, in
    module order; None past :data:`MAX_UPSTREAM`."""
    seen, todo = {i}, [i]
    while todo:
        p = ports[todo.pop()]
        for k in (*p.reads, *p.writes):
            for j in writers.get(k, ()):
                if j not in seen:
                    seen.add(j)
                    if len(seen) > MAX_UPSTREAM:
                        return None
                    todo.append(j)
    return sorted(seen)


def _compose(ctx: "Context", memo: Memo, atoms: tuple[n.Atom, ...]) -> ShapeInfo | None:
    """The worklist's result for the whole module, composed from results kept per group of
    molecules, or None where this cannot be shown to be the same.

    Why it is the same: a set of molecules that nothing outside it writes into (every writer
    of a key it reads or writes is in it) is *upstream-closed*; the worklist's steps on its
    atoms, in their order, are those it takes on the set alone (nothing outside changes its
    keys or queues its atoms, and a pick of a waiting atom picks its lowest waiting atom
    whenever it picks one of its atoms). So a molecule's shapes are those of the worklist on
    its upstream molecules alone, kept per group. The molecules with many upstream (games that
    observe every actor) are evaluated once per atom in module order on final shapes, which is
    what the worklist gives when each of their atoms comes after every writer of what it reads,
    each key they write has one `out` line, and the other keys they read never change once set:
    each atom then first runs when all its inputs hold their final shapes, is never picked while
    waiting (a writer before it is waiting too), and every later run sees the same inputs.
    Anything else (an atom node twice in the module, a read of a key only a type writes
    implicitly) falls back to the worklist."""
    if len(set(map(id, atoms))) != len(atoms):
        return None
    body = ctx.body
    body_keys = body.sensors.keys() | body.motors.keys()
    mols = ctx.module.molecules
    ports = [_ports(ctx, memo, m, body_keys) for m in mols]
    writers: dict[str, set[int]] = {}
    outputs: dict[str, list[int]] = {}   # key -> global atom indexes of its `out` lines
    start = 0
    starts = []
    for i, (m, p) in enumerate(zip(mols, ports)):
        starts.append(start)
        for k in p.writes:
            writers.setdefault(k, set()).add(i)
        for j, k in p.outputs:
            outputs.setdefault(k, []).append(start + j)
        start += len(m.atoms)
    keys: dict[str, Shape | None] = {k: tuple(s.shape) for k, s in
                                     (*body.sensors.items(), *body.motors.items())}
    result: dict[int, AtomShapes] = {}
    moved: set[str] = set()
    many: list[int] = []
    for i, p in enumerate(ports):
        for k in p.reads:
            if k not in writers:
                keys[k] = UNKNOWN
        up = _upstream(i, ports, writers)
        if up is None:
            many.append(i)
            continue
        own, shapes, changed = _alone(ctx, memo, [mols[j] for j in up], ports[i].writes
                                      if len(up) == 1 else
                                      set().union(*(ports[j].writes for j in up)))
        keys.update(own)
        result.update({id(a): shapes[id(a)] for a in mols[i].atoms})
        moved |= changed
    res = body.resolve
    for i in many:
        for j, atom in enumerate(mols[i].atoms):
            at = starts[i] + j
            for inp in atom.inputs:
                for s in inp.sources:
                    k = res(s.key)
                    if k not in body_keys and k in writers:
                        written = outputs.get(k)
                        if not written or max(written) >= at or k in moved:
                            return None   # implicit only, written later, or not final
            ins = _input_shapes(atom, keys, res)
            known = _known_shapes(ctx, memo, atom, ins)
            outs = dict(known[0])
            result[id(atom)] = AtomShapes(ins, outs, known[1], list(known[2]))
            for o in atom.outputs:
                k = res(o.key)
                if k in body_keys:
                    continue
                if len(outputs[k]) != 1:
                    return None
                keys[k] = outs.get(o.name, UNKNOWN)
    return ShapeInfo(keys, result)


def _input_shapes(atom: n.Atom, keys: Mapping[str, Shape | None],
                  resolve: Any) -> dict[str, Shape | None]:
    """Each input's shape: the join of its sources' keys' shapes (an unset key is unknown)."""
    ins: dict[str, Shape | None] = {}
    for inp in atom.inputs:
        shape: Shape | None = ()
        for k, s in enumerate(inp.sources):
            got = keys.get(resolve(s.key), UNKNOWN)
            shape = got if k == 0 else join(shape, got)
        ins[inp.name] = shape
    return ins


def _known_shapes(ctx: "Context", memo: Memo | None, atom: n.Atom,
                  ins: dict[str, Shape | None]) -> tuple:
    """:func:`_atom_shapes`, kept in ``memo`` by the atom and its input shapes."""
    seen = tuple(ins.items())
    known = memo.get("shapes", atom, seen) if memo is not None else None
    if known is None:
        known = _atom_shapes(ctx, atom, ins)
        if memo is not None:
            memo.put("shapes", atom, known, seen)
    return known


def _update(ctx: "Context", atom: n.Atom, keys: dict[str, Shape | None],
            result: dict[int, AtomShapes], body_keys: set[str], moved: set[str]) -> list[str]:
    """(Re)compute one atom's shapes; the keys whose shape changed (``body_keys``: the body's
    sensors and motors, whose shapes are the body's; ``moved`` gets those that had one)."""
    body = ctx.body
    ins = _input_shapes(atom, keys, body.resolve)
    known = _known_shapes(ctx, ctx.usable_memo, atom, ins)
    outs, params, problems = dict(known[0]), known[1], list(known[2])
    old = result.get(id(atom))
    if old is not None:  # monotone: a recomputation can only make an output less known
        outs = {k: join(v, old.outputs.get(k, v)) for k, v in outs.items()}
    result[id(atom)] = AtomShapes(ins, outs, params, problems)
    changed = []
    for o in atom.outputs:
        key = body.resolve(o.key)
        if key in body_keys:
            continue
        shape = outs.get(o.name, UNKNOWN)
        if key in keys:  # another writer, or this one before
            shape = join(keys[key], shape)
        if key not in keys or keys[key] != shape:
            if key in keys:
                moved.add(key)
            keys[key] = shape
            changed.append(key)
    return changed


def _atom_shapes(ctx: "Context", atom: n.Atom, ins: dict[str, Shape | None]) -> tuple:
    """One atom's output shapes, parameters and index problems for input shapes ``ins`` (a
    function of the atom, ``ins``, the registry and the body only: :class:`~molc.dsl.memo.Memo`)."""
    body = ctx.body
    cls = ctx.atom_type(atom)
    outs: dict[str, Shape | None] = {}
    params = None
    problems: list[IndexProblem] = []
    if cls is not None and isinstance(atom.transfer, n.ExprTransfer):
        scope = dict(ins)
        scope.update({r.name: literal_shape(r.value) for r in atom.registers})
        inferer = ExprShapes(scope)
        value = inferer.of(atom.transfer.expr)
        if atom.condition is not None:
            inferer.of(atom.condition)
        outs = {o.name: value for o in atom.outputs}
        problems = inferer.problems
    elif cls is not None:
        params = typed_params(cls, atom, tuple(body.joints))
        if params is not None:
            try:
                outs = dict(cls.output_shapes(params, ins))
            except Exception:  # noqa: BLE001 - a hook that trips is the same as unknown
                outs = {}
        if atom.condition is not None:
            inferer = ExprShapes({**ins, **{r.name: literal_shape(r.value)
                                            for r in atom.registers}})
            inferer.of(atom.condition)
            problems = inferer.problems
    return outs, params, problems


# ---------------------------------------------------------------- the rules

def shape_problems(ctx: "Context") -> Iterator[Diagnostic]:
    """E0122 writes whose shape the key does not have, E0123 inputs of the wrong shape, E0124
    vector fitness keys, E0125 constant indexes out of bounds."""
    info = ctx.shapes
    memo = ctx.usable_memo
    if memo is not None:  # a module whose atoms, fitness lines and shapes were found clean
        nodes = (*(w.atom for w in ctx.atoms()),
                 *(m.fitness for m in ctx.module.molecules if m.fitness is not None))
        if memo.get_group("shapes_clean", nodes) is info:
            return
    found = False
    for d in _shape_problems(ctx, info, memo):
        found = True
        yield d
    if memo is not None and not found:
        memo.put_group("shapes_clean", nodes, info)


def _shape_problems(ctx: "Context", info: ShapeInfo, memo: Memo | None) -> Iterator[Diagnostic]:
    for mol in ctx.module.molecules:
        got = tuple(info.atoms.get(id(a)) for a in mol.atoms)
        if memo is not None:
            # the same shape objects come from the same run on the same upstream-closed
            # molecules (:func:`_compose`), so the keys the molecule reads hold the same shapes
            clean = memo.get_group("shapes_clean_molecule", mol.atoms)
            if clean is not None and all(a is b for a, b in zip(clean, got)):
                continue
        found = False
        for atom, atom_got in zip(mol.atoms, got):
            if atom_got is not None:
                for d in _atom_shape_problems(ctx, info, memo, atom, atom_got):
                    found = True
                    yield d
        if memo is not None and not found:
            memo.put_group("shapes_clean_molecule", mol.atoms, got)
    yield from _fitness_shapes(ctx, info)


def _atom_shape_problems(ctx: "Context", info: ShapeInfo, memo: Memo | None, atom: n.Atom,
                         got: AtomShapes) -> Iterator[Diagnostic]:
    body = ctx.body
    for o in atom.outputs:
        key = body.resolve(o.key)
        spec = body.sensors.get(key) or body.motors.get(key)
        shape = got.outputs.get(o.name)
        if spec is not None and not compatible(shape, tuple(spec.shape)):
            fix = ("write one number: index the vector (`v[0]`) or reduce it (`mean(v)`, "
                   "`norm(v)`); to command several joints, write the vector to a key of "
                   "your own and bind it to a `motor` atom's `command`"
                   if size(tuple(spec.shape)) == 1 else
                   f"write {show(tuple(spec.shape))}, e.g. a vector literal `[a, b]`")
            yield ctx.diag("E0122", f"atom `{atom.name}` writes {show(shape)} to `{o.key}`, "
                           f"which holds {show(tuple(spec.shape))} on the {body.name}", o,
                           help=fix)
    cls = ctx.atom_type(atom)
    if cls is not None and got.params is not None and \
            not isinstance(atom.transfer, n.ExprTransfer):
        accepted = memo.get("accepted", atom) if memo is not None else None
        if accepted is None:  # a function of the atom (its parameters) alone
            try:
                accepted = cls.input_shapes(got.params)
            except Exception:  # noqa: BLE001 - a hook that trips accepts anything
                accepted = {}
            if memo is not None:
                memo.put("accepted", atom, accepted)
        for inp in atom.inputs:
            want = accepted.get(inp.name)
            if not want:
                continue
            for s in inp.sources:
                shape = info.keys.get(body.resolve(s.key))
                if shape is not None and not any(compatible(shape, x) for x in want):
                    wants = " or ".join(show(x) for x in want)
                    yield ctx.diag("E0123", f"input `{inp.name}` of `{atom.name}` "
                                   f"({cls.name}) expects {wants}, but `{s.key}` holds "
                                   f"{show(shape)}", s,
                                   help="reduce or pick with an `expr` atom in between, e.g. "
                                   "`expr mean(v)` or `expr v[0]`" if size(want[0]) == 1
                                   else f"feed it a key that holds {wants}")
    for p in got.index_problems:
        yield ctx.diag("E0125", f"index {p.index} is out of bounds for {show((p.length,))} "
                       f"in atom `{atom.name}`", p.node,
                       help=f"valid indexes are 0 to {p.length - 1}; the evaluator would "
                       "clamp it silently")


def _fitness_shapes(ctx: "Context", info: ShapeInfo) -> Iterator[Diagnostic]:
    body = ctx.body
    for mol in ctx.module.molecules:
        if mol.fitness is None:
            continue
        shape = info.keys.get(body.resolve(mol.fitness.key))
        if shape is not None and size(shape) > 1:
            yield ctx.diag("E0124", f"the fitness of `{mol.name}` reads `{mol.fitness.key}`, "
                           f"which holds {show(shape)}; a fitness is one number", mol.fitness,
                           help="reduce it in the game with an `expr` atom (e.g. `mean(v)`, "
                           "`norm(v)` or `v[0]`) and score that key; a vector the checker "
                           "cannot see is averaged at run time")


def initiator_problems(ctx: "Context") -> Iterator[Diagnostic]:
    """E0126 when no actor atom reads only body keys (so no trial could start; a file of games
    alone is a library of games, not an error), W0206 for a file without games (nothing would
    be scored)."""
    mols = ctx.module.molecules
    if not any(m.atoms for m in mols):  # nothing to run yet (E0011 for a file without any)
        return
    body = ctx.body
    body_keys = set(body.sensors) | set(body.motors)
    actors = [m for m in mols if m.kind == "actor"]
    if actors and not any(all(body.resolve(s.key) in body_keys for i in a.inputs for s in i.sources)
                 for m in actors for a in m.atoms):
        yield ctx.diag("E0126", "no actor atom reads only body keys, so no trial can start",
                       actors[0], help="a trial starts at an initiator: an actor atom whose "
                       "inputs are all sensor or motor keys (or none), e.g. `in x <- "
                       "sense/time`; `molc body` lists the keys")
    if not any(m.kind == "game" for m in mols):
        yield ctx.diag("W0206", "the file has no game molecule, so nothing scores its actors",
                       mols[0], severity="warning",
                       help="add a `game NAME { ... fitness max <- KEY }`, or run the actors "
                       "together with a file of games")


def shape_errors(module: n.Module, registry: Any, body: Any,
                 memo: Memo | None = None) -> list[Diagnostic]:
    """The shape errors of ``module`` alone (E0122-E0125), for the mutator: a mutant that
    would add one is not made. ``memo``: see :class:`~molc.dsl.memo.Memo`."""
    from .checker import Context
    return list(shape_problems(Context(module, registry, body, memo=memo)))
