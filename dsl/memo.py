"""Work kept across the modules of a batch: the variation of a generation checks one module per
offspring, each differing from the last in a molecule or two. Trees are immutable and copied on
write, so every atom and molecule an operator did not change is the same node object in the
next module, and what is a function of that node alone (its shapes for given input shapes, its
expression diagnostics, its printed size) need not be computed again.
"""
from __future__ import annotations

from typing import Any, Hashable

from . import nodes as n


class Memo:
    """Per-node results by table (``"shapes"``, ``"bytes"``, ``"canonical"``, ...), and per
    group of nodes (a module's or a molecule's atoms: composed shapes, recorded diagnostics),
    keyed by the node's identity (the node is held, so its id is not reused while the memo lives) and an
    optional key. A result must be a function of the node, the key, the registry and the body
    only, so a memo serves one registry and body (:meth:`serves`; callers ignore it for others)
    and never changes a result, only how often it is computed. Made per batch and dropped with
    it (:func:`molc.evolve.vary.vary` makes one per generation), so it stays bounded."""

    def __init__(self, registry: Any, body: Any) -> None:
        self.registry, self.body = registry, body
        self._tables: dict[str, dict[int, tuple[n.Node, dict[Hashable, Any]]]] = {}
        self._groups: dict[str, dict[tuple[int, ...], tuple[tuple[n.Node, ...], Any]]] = {}

    def serves(self, registry: Any, body: Any) -> bool:
        return registry is self.registry and body is self.body

    def get(self, table: str, node: n.Node, key: Hashable = None) -> Any:
        """The stored result, or None."""
        held = self._tables.get(table, {}).get(id(node))
        return held[1].get(key) if held is not None and held[0] is node else None

    def put(self, table: str, node: n.Node, value: Any, key: Hashable = None) -> None:
        rows = self._tables.setdefault(table, {})
        held = rows.get(id(node))
        if held is None or held[0] is not node:
            held = rows[id(node)] = (node, {})
        held[1][key] = value

    def get_group(self, table: str, nodes: tuple[n.Node, ...]) -> Any:
        """The result stored for exactly these node objects in this order (e.g. the shapes of
        a module's atoms, which a mutant and its stamped offspring share), or None."""
        held = self._groups.get(table, {}).get(tuple(map(id, nodes)))
        # the nodes held keep their ids: no other live node has one of them
        return held[1] if held is not None else None

    def put_group(self, table: str, nodes: tuple[n.Node, ...], value: Any) -> None:
        self._groups.setdefault(table, {})[tuple(map(id, nodes))] = (nodes, value)
