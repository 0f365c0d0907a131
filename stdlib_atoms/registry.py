"""The atom registry: an object mapping type names to :class:`AtomType` subclasses.

No module-level registry exists: each caller builds one (``standard_registry()``), so tests and
tools can hold registries with different plug-ins side by side. Third-party packages add types
through the ``molc.atoms`` entry-point group; a plug-in that fails to load is an error, never
silently dropped.
"""
from __future__ import annotations

import difflib
from importlib import metadata
from typing import Callable, Iterable, Iterator, TypeVar

from .contract import AtomType

ENTRY_POINT_GROUP = "molc.atoms"
T = TypeVar("T", bound=type)


class AtomRegistryError(Exception):
    """A type that cannot be registered, or a plug-in that fails to load."""


class AtomRegistry:
    """Atom types by name. ``register`` is also a class decorator."""

    def __init__(self, types: Iterable[type[AtomType]] = ()) -> None:
        self._types: dict[str, type[AtomType]] = {}
        for t in types:
            self.register(t)

    def register(self, cls: T) -> T:
        if not (isinstance(cls, type) and issubclass(cls, AtomType)):
            raise AtomRegistryError(f"{cls!r} is not an AtomType subclass")
        name = cls.name
        if not name or not name.isidentifier():
            raise AtomRegistryError(f"atom type {cls.__qualname__} has no valid `name`")
        if name in self._types and self._types[name] is not cls:
            raise AtomRegistryError(f"atom type {name!r} is registered twice "
                                    f"({self._types[name].__module__} and {cls.__module__})")
        self._types[name] = cls
        return cls

    def get(self, name: str) -> type[AtomType] | None:
        return self._types.get(name)

    def __getitem__(self, name: str) -> type[AtomType]:
        return self._types[name]

    def __contains__(self, name: object) -> bool:
        return name in self._types

    def __iter__(self) -> Iterator[type[AtomType]]:
        return iter(sorted(self._types.values(), key=lambda t: t.name))

    def __len__(self) -> int:
        return len(self._types)

    def names(self) -> list[str]:
        return sorted(self._types)

    def suggest(self, name: str, n: int = 3) -> list[str]:
        return difflib.get_close_matches(name, self.names(), n=n, cutoff=0.6)

    def load_entry_points(self, group: str = ENTRY_POINT_GROUP) -> list[str]:
        """Register the types that installed distributions advertise. An entry point names an
        AtomType subclass, or a callable taking the registry. Returns the loaded names."""
        loaded = []
        for ep in metadata.entry_points(group=group):
            try:
                obj = ep.load()
            except Exception as exc:  # a broken plug-in is reported, not dropped
                raise AtomRegistryError(
                    f"atom plug-in {ep.name!r} ({ep.value}) failed to load: {exc}") from exc
            if isinstance(obj, type) and issubclass(obj, AtomType):
                self.register(obj)
            elif callable(obj):
                register_fn: Callable[[AtomRegistry], object] = obj
                register_fn(self)
            else:
                raise AtomRegistryError(
                    f"atom plug-in {ep.name!r} ({ep.value}) is neither an AtomType nor a callable")
            loaded.append(ep.name)
        return loaded
