"""How alike two molecules are: the measure by which long-term memory penalises the population
(Fernando & Vasas 2013, "Transfer of Stable Actor and Game Molecules to Long Term Memory": "a
molecule similarity function ... punishes molecules in the population in proportion to their
similarity to molecules already in long-term memory").

A molecule is first made into a **canonical tree** that keeps what it computes and drops what
only names it, so that a copy cannot escape the penalty by renaming:

- the root is the molecule's kind; its children are its atoms and, for a game, its fitness line
  (``fitness max`` over the key it reads). Names of the molecule and of its atoms, tags
  (``reflex``, ``frozen``: status, not function), ``meta``, comments, spans, ``reg`` lines
  (learned values) and source strengths (path evolution's learned weights) are left out;
- an atom is its transfer (the type with its parameters sorted by name, or the expression), its
  inputs with their sources, its outputs and its ``when`` condition. The port names of a typed
  atom are the type's own vocabulary and stay; the names an ``expr`` atom binds (its inputs and
  registers used as variables) are variables, so they become ``v0, v1, ...`` in the order the
  expression first uses them;
- a key the molecule writes itself (an ``out`` line that is not a body key) is **internal**: its
  name is replaced by a description of what computes it, e.g. ``@sensor.value(x<-sense/LElbowRoll)``
  (the writer's type and port and, :data:`KEY_DEPTH` levels up the data flow, the keys it
  reads). Such a label does not depend on names or on the order of atoms, and a local change
  (one rewired input, one new atom) changes only the labels just downstream of it. Body keys
  (``sense/...``, ``motor/...``) and keys the molecule reads from others stay as they are: they
  mean something;
- atoms are sorted by their canonical subtree, so the order they are written in does not count.

The **distance** is a tree edit distance with unit costs (insert, delete, relabel a node) that
treats the atoms of a molecule as a set: atoms are matched one to one by an optimal assignment
(Hungarian algorithm, ``scipy.optimize.linear_sum_assignment``) whose cost for a pair is the
ordered tree edit distance between the two atom subtrees (Zhang & Shasha 1989), an unmatched
atom costs its size, and the root and the fitness line are compared directly. This is the edit
distance restricted to mappings that send atoms to atoms: an upper bound of the unordered tree
edit distance (which is NP-hard), exact when atoms correspond, and free of the artefacts an
ordered distance has when a mutation moves an atom in the sorted order. It is a metric (tested:
identity, symmetry, triangle inequality) on atoms within :data:`EXACT_LIMIT`.

Why no library: ``benchmarks/bench_similarity.py`` measured, side by side in one run, one
ordered distance over the whole canonical tree with ``zss`` and with ``apted`` (the packages the
issue names) against this scheme: per pair of packaged molecules ``zss`` took 16-34 times and
``apted`` 9-14 times as long, and for a 16-atom molecule against its parent 50-60 and 14-15
times (over a second and half a second a pair on a loaded machine: a population times an LTM
cannot afford that every generation). Inside the scheme, the atom distances from ``zss`` (the
same numbers) took 5-10 times as long as the short Zhang & Shasha loop here (``zss`` builds an
operation object per cell), so the loop is written out (it is checked against the recursive
definition of the distance in the tests) and molc needs no new dependency. :func:`penalties`
also prunes with a cheap lower bound of the distance and can keep its cache across
generations.

``similarity(a, b) = max(0, 1 - d / max(|A|, |B|))`` with ``|T|`` the number of nodes: 1 exactly
when the canonical trees are equal, symmetric, in [0, 1] (``d`` can exceed the larger size only
for molecules with almost nothing in common, hence the clamp).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from collections import Counter
from typing import Callable, Mapping, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from molc.dsl import nodes as n
from molc.dsl.bodyspec import BodySpec
from molc.dsl.expressions import BUILTIN_NAMES
from molc.dsl.printer import literal as literal_text

#: How far up the data flow an internal key's label looks (0: only its writer's type and port).
#: Measured on one-step mutants of the packaged molecules: with 0, a reader cannot tell which
#: sensor feeds it and unrelated molecules look alike (a fifth of mutants were nearer to some
#: unrelated molecule than to their parent); 1 and 2 separate every mutant from every unrelated
#: molecule alike, and 1 keeps labels short and a change's ripple to one step downstream.
KEY_DEPTH = 1

#: The key namespaces every body of the project reserves (``BodySpec.reserved_prefixes`` of the
#: NAO and of the planar arm, tested): without a body spec, keys under them are body keys (and
#: ALMemory aliases such as ``Device/...`` are not resolved: give the body to compare those).
BODY_PREFIXES = ("motor/", "sense/", "vision/")

#: The largest product of two atom subtrees' sizes whose distance is computed exactly. Zhang &
#: Shasha grows as the product times the trees' depths: two expressions of 250 nodes take a
#: fraction of a second, two of 1,500 (what the 8 KiB bloat bound still lets through) minutes.
#: Beyond it the distance is a lower bound (:func:`tree_distance`): such atoms look more alike
#: than they are, which only ever raises a penalty.
EXACT_LIMIT = 250 * 250

#: Entries (atom pairs and annotated atoms) a cache of :func:`penalties` may hold before it is
#: emptied: some 200 bytes each, so tens of megabytes at most in a long run.
CACHE_LIMIT = 200_000


@dataclass(frozen=True)
class Tree:
    """A node of a canonical tree: a label and its ordered children (hashable, comparable)."""

    label: str
    children: tuple["Tree", ...] = ()
    size: int = field(default=0, compare=False, repr=False)
    _hash: int = field(default=0, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", 1 + sum(c.size for c in self.children))
        object.__setattr__(self, "_hash", hash((self.label, self.children)))

    def __hash__(self) -> int:
        return self._hash


@dataclass(frozen=True)
class Canonical:
    """A molecule's canonical tree in the parts the distance compares."""

    root: str                       # "actor" / "game"
    atoms: tuple[Tree, ...]         # sorted
    fitness: Tree | None

    @property
    def size(self) -> int:
        return 1 + sum(a.size for a in self.atoms) + (self.fitness.size if self.fitness else 0)

    def tree(self) -> Tree:
        """The whole canonical tree as one :class:`Tree`."""
        return Tree(self.root, self.atoms + ((self.fitness,) if self.fitness else ()))


# ---------------------------------------------------------------- the canonical tree

def _is_body(key: str, body: BodySpec | None) -> bool:
    if body is not None:
        return body.owns(key)
    return key.startswith(BODY_PREFIXES)


def _resolve(key: str, body: BodySpec | None) -> str:
    return body.resolve(key) if body is not None else key


def _expr_tree(e: n.Expr, names: Mapping[str, str]) -> Tree:
    if isinstance(e, n.Num):
        return Tree(f"#{e.value!r}")
    if isinstance(e, n.Var):
        return Tree(names.get(e.name, e.name))
    if isinstance(e, n.Vector):
        return Tree("[]", tuple(_expr_tree(x, names) for x in e.items))
    if isinstance(e, n.Unary):
        return Tree(e.op, (_expr_tree(e.operand, names),))
    if isinstance(e, n.Binary):
        return Tree(e.op, (_expr_tree(e.left, names), _expr_tree(e.right, names)))
    if isinstance(e, n.Index):
        return Tree("[i]", (_expr_tree(e.target, names), _expr_tree(e.index, names)))
    if isinstance(e, n.Call):
        return Tree(e.func + "()", tuple(_expr_tree(x, names) for x in e.args))
    raise TypeError(f"not an expression: {e!r}")


def _variables(atom: n.Atom) -> dict[str, str]:
    """An ``expr`` atom's bound names -> ``v0, v1, ...`` in the order of first use (the
    expression, then the condition); inputs it never uses all get ``v_`` (they are alike)."""
    if not isinstance(atom.transfer, n.ExprTransfer):
        return {}
    bound = {i.name for i in atom.inputs} | {r.name for r in atom.registers}
    order: list[str] = []
    for e in (atom.transfer.expr, atom.condition):
        if e is None:
            continue
        for node in e.walk():
            if isinstance(node, n.Var) and node.name in bound and node.name not in order \
                    and node.name not in BUILTIN_NAMES:
                order.append(node.name)
    out = {name: f"v{i}" for i, name in enumerate(order)}
    for inp in atom.inputs:
        out.setdefault(inp.name, "v_")
    return out


class _Keys:
    """Labels of a molecule's keys: internal keys described by what computes them."""

    def __init__(self, mol: n.Molecule, body: BodySpec | None) -> None:
        self.body = body
        self.writers: dict[str, list[tuple[n.Atom, str]]] = {}
        for atom in mol.atoms:
            for o in atom.outputs:
                if not _is_body(o.key, body):
                    self.writers.setdefault(o.key, []).append((atom, o.name))
        self._memo: dict[tuple[str, int], str] = {}

    def label(self, key: str, depth: int = KEY_DEPTH) -> str:
        if key not in self.writers:
            return _resolve(key, self.body)
        memo = self._memo.get((key, depth))
        if memo is None:
            memo = "|".join(sorted(self._writer(a, port, depth) for a, port in self.writers[key]))
            self._memo[(key, depth)] = memo
        return memo

    def _writer(self, atom: n.Atom, port: str, depth: int) -> str:
        head = f"@{atom.transfer.type_name}.{port}"
        if depth == 0:
            return head
        typed = isinstance(atom.transfer, n.TypedTransfer)
        parts = sorted((f"{i.name}<-" if typed else "") +
                       ",".join(sorted(self.label(s.key, depth - 1) for s in i.sources))
                       for i in atom.inputs)
        return head + "(" + ";".join(parts) + ")"


def _param_text(lit: n.Literal, keys: _Keys) -> str:
    """A parameter's literal, with any quoted string that names an internal key labelled."""
    if isinstance(lit, n.String) and lit.value in keys.writers:
        return repr(keys.label(lit.value))
    if isinstance(lit, n.ListLit):
        return "[" + ", ".join(_param_text(x, keys) for x in lit.items) + "]"
    return literal_text(lit)


def _atom_tree(atom: n.Atom, keys: _Keys) -> Tree:
    names = _variables(atom)
    kids: list[Tree] = []
    if isinstance(atom.transfer, n.ExprTransfer):
        kids.append(Tree("expr", (_expr_tree(atom.transfer.expr, names),)))
    else:
        kids.extend(Tree(f"{p.name}={_param_text(p.value, keys)}")
                    for p in sorted(atom.transfer.params, key=lambda p: p.name))
    inputs = [Tree("in:" + names.get(i.name, i.name),
                   tuple(Tree(x) for x in sorted(keys.label(s.key) for s in i.sources)))
              for i in atom.inputs]
    kids.extend(sorted(inputs, key=_sort_key))
    kids.extend(sorted((Tree("out:" + o.name, (Tree(keys.label(o.key)),)) for o in atom.outputs),
                       key=_sort_key))
    if atom.condition is not None:
        kids.append(Tree("when", (_expr_tree(atom.condition, names),)))
    return Tree("atom:" + atom.transfer.type_name, tuple(kids))


def _sort_key(t: Tree) -> tuple:
    return (t.label, tuple(_sort_key(c) for c in t.children))


def canonical(mol: n.Molecule, body: BodySpec | None = None) -> Canonical:
    """The canonical tree of ``mol`` (see the module docstring). ``body``: the body spec whose
    keys (and aliases) are body keys; None: keys under :data:`BODY_PREFIXES`."""
    keys = _Keys(mol, body)
    atoms = tuple(sorted((_atom_tree(a, keys) for a in mol.atoms), key=_sort_key))
    fitness = None
    if mol.fitness is not None:
        fitness = Tree("fitness:" + mol.fitness.goal, (Tree(keys.label(mol.fitness.key)),))
    return Canonical(mol.kind, atoms, fitness)


# ---------------------------------------------------------------- the distance

def _annotate(t: Tree) -> tuple[list[str], list[int], list[int]]:
    """Postorder labels, the leftmost leaf descendant of each node, and the keyroots (the
    nodes whose leftmost leaf differs from their parent's), as Zhang & Shasha number them."""
    labels: list[str] = []
    lld: list[int] = []
    stack: list[tuple[Tree, int]] = [(t, 0)]
    firsts: list[int | None] = [None]   # per open node: the leftmost leaf of its first child
    while stack:
        node, k = stack.pop()
        if k < len(node.children):
            stack.append((node, k + 1))
            stack.append((node.children[k], 0))
            firsts.append(None)
            continue
        first = firsts.pop()
        i = len(labels)
        labels.append(node.label)
        lld.append(i if first is None else first)
        if firsts and firsts[-1] is None:
            firsts[-1] = lld[i]
    last: dict[int, int] = {}
    for i, leftmost in enumerate(lld):
        last[leftmost] = i
    return labels, lld, sorted(last.values())


def _ted(a: tuple[list[str], list[int], list[int]],
         b: tuple[list[str], list[int], list[int]]) -> int:
    """Zhang & Shasha's ordered tree edit distance with unit costs, on annotated trees (why it
    is written out: the module docstring): ``td[i][j]`` is the distance between the subtrees
    rooted at postorder nodes i and j, filled keyroot pair by keyroot pair through the forest
    distances ``fd`` of their leftmost paths."""
    lab1, l1, kr1 = a
    lab2, l2, kr2 = b
    td = [[0] * len(lab2) for _ in lab1]
    for i in kr1:
        li = l1[i]
        for j in kr2:
            lj = l2[j]
            cols = range(1, j - lj + 2)
            fd = [list(range(j - lj + 2))]
            for x in range(1, i - li + 2):
                ix = li + x - 1
                lx, lab, tdi = l1[ix], lab1[ix], td[ix]
                prev = fd[x - 1]
                row = [x] + [0] * (j - lj + 1)
                fd.append(row)
                if lx == li:   # a path from i's leftmost leaf: both trees may end at a root
                    for y in cols:
                        jy = lj + y - 1
                        if l2[jy] == lj:
                            v = prev[y - 1] + (lab != lab2[jy])
                            if prev[y] + 1 < v:
                                v = prev[y] + 1
                            if row[y - 1] + 1 < v:
                                v = row[y - 1] + 1
                            row[y] = tdi[jy] = v
                        else:
                            v = fd[0][l2[jy] - lj] + tdi[jy]
                            if prev[y] + 1 < v:
                                v = prev[y] + 1
                            if row[y - 1] + 1 < v:
                                v = row[y - 1] + 1
                            row[y] = v
                else:
                    fp = fd[lx - li]
                    for y in cols:
                        jy = lj + y - 1
                        v = fp[l2[jy] - lj] + tdi[jy]
                        if prev[y] + 1 < v:
                            v = prev[y] + 1
                        if row[y - 1] + 1 < v:
                            v = row[y - 1] + 1
                        row[y] = v
    return td[-1][-1]


def tree_distance(a: Tree, b: Tree, cache: dict | None = None) -> int:
    """The ordered tree edit distance (unit costs: insert, delete, relabel) between two trees.
    ``cache``: a dict kept across calls (annotations and distances of pairs already seen).

    Past :data:`EXACT_LIMIT` (the product of the sizes) the label-multiset lower bound stands
    in for it, at least 1 between different trees, so different trees never compare equal."""
    if a == b:
        return 0
    if a.size * b.size > EXACT_LIMIT:
        return max(1, _tree_bound(a, b, {}))
    if cache is None:
        return _ted(_annotate(a), _annotate(b))
    hit = cache.get((a, b))
    if hit is None:
        ann_a = cache.get(a)
        if ann_a is None:
            ann_a = cache[a] = _annotate(a)
        ann_b = cache.get(b)
        if ann_b is None:
            ann_b = cache[b] = _annotate(b)
        hit = cache[(a, b)] = cache[(b, a)] = _ted(ann_a, ann_b)
    return hit


def distance(a: Canonical, b: Canonical, cache: dict | None = None) -> int:
    """The edit distance between two canonical trees, atoms matched as a set (module doc).
    ``cache``: a dict kept across calls to reuse the distances of atom pairs."""
    return _matched(a, b, lambda x, y: tree_distance(x, y, cache))


def _matched(a: Canonical, b: Canonical, ted: Callable[[Tree, Tree], int]) -> int:
    """Root, fitness line and the best matching of the atoms, atom pairs costing ``ted``."""
    d = int(a.root != b.root)
    if a.fitness is None or b.fitness is None:
        d += (a.fitness.size if a.fitness else 0) + (b.fitness.size if b.fitness else 0)
    else:
        d += ted(a.fitness, b.fitness)
    if not a.atoms or not b.atoms:
        return d + sum(t.size for t in a.atoms + b.atoms)
    # deleting every atom and inserting every atom costs sum |a| + sum |b|; matching a with b
    # instead saves |a| + |b| - ted(a, b) >= 0, so the best matching maximises the saving (and
    # matching min(m, n) pairs is never worse than leaving one more unmatched)
    size_a = np.array([t.size for t in a.atoms])
    size_b = np.array([t.size for t in b.atoms])
    cost = np.array([[ted(x, y) for y in b.atoms] for x in a.atoms])
    rows, cols = linear_sum_assignment(cost - size_a[:, None] - size_b[None, :])
    d += int(size_a.sum() + size_b.sum())
    d += int((cost[rows, cols] - size_a[rows] - size_b[cols]).sum())
    return d


def similarity_of(a: Canonical, b: Canonical, cache: dict | None = None) -> float:
    """:func:`similarity` of two canonical trees."""
    if a == b:
        return 1.0
    return max(0.0, 1.0 - distance(a, b, cache) / max(a.size, b.size))


def similarity(a: n.Molecule, b: n.Molecule, body: BodySpec | None = None) -> float:
    """How alike ``a`` and ``b`` are, in [0, 1]: 1 iff their canonical trees are equal;
    symmetric; consistent renaming of molecule, atom, variable or internal key names, the order
    of atoms, ``meta``, comments and registers do not change it. ``body``: see
    :func:`canonical`."""
    return similarity_of(canonical(a, body), canonical(b, body))


def _labels(t: Tree) -> Counter:
    bag: Counter = Counter()
    stack = [t]
    while stack:
        x = stack.pop()
        bag[x.label] += 1
        stack.extend(x.children)
    return bag


def _tree_bound(a: Tree, b: Tree, bags: dict) -> int:
    """A lower bound of ``tree_distance(a, b)``: a mapping pairs each node at most once, and a
    node left out or paired with another label costs 1, so ``d >= max(|a|, |b|) - common``
    with ``common`` the labels the two trees share (as multisets)."""
    if a == b:
        return 0
    for t in (a, b):
        if t not in bags:
            bags[t] = _labels(t)
    common = sum((bags[a] & bags[b]).values())
    return max(a.size, b.size) - common


def distance_bound(a: Canonical, b: Canonical, bags: dict | None = None) -> int:
    """A lower bound of :func:`distance` at a fraction of its cost (each atom pair's distance
    replaced by :func:`_tree_bound`, so the best matching can only cost less)."""
    bags = {} if bags is None else bags
    return _matched(a, b, lambda x, y: _tree_bound(x, y, bags))


def penalties(population: Sequence[n.Molecule], ltm: Sequence[n.Molecule],
              body: BodySpec | None = None, cache: dict | None = None) -> dict[str, float]:
    """Molecule name -> its largest similarity to an LTM molecule of the same kind (0.0 when
    there is none): the penalty in proportion to which long-term memory lowers its fitness.

    Exact, but it computes few similarities in full: the LTM molecules are tried in the order
    of an upper bound of their similarity (from :func:`distance_bound`), and once the best
    found is at least the next bound the rest cannot beat it. ``cache``: a dict the caller keeps
    across generations (the atom pairs of molecules seen before are not computed again); it is
    emptied when it holds more than :data:`CACHE_LIMIT` entries, so it stays bounded. The
    result never depends on it."""
    if cache is None:
        cache = {}
    elif len(cache) > CACHE_LIMIT:
        cache.clear()
    bags: dict = {}
    memory: dict[str, list[Canonical]] = {}
    for m in ltm:
        memory.setdefault(m.kind, []).append(canonical(m, body))
    out: dict[str, float] = {}
    for mol in population:
        trees = memory.get(mol.kind, [])
        best = 0.0
        if trees:
            c = canonical(mol, body)
            bounds = sorted(((1.0 - distance_bound(c, t, bags) / max(c.size, t.size), i)
                             for i, t in enumerate(trees)), reverse=True)
            for bound, i in bounds:
                if bound <= best:
                    break
                best = max(best, similarity_of(c, trees[i], cache))
        out[mol.name] = best
    return out
