"""The standard atom library of molc: the atom types the paper names (Fernando & Vasas 2013,
"Design for a Darwinian Brain, Part 2"), one idea per module, and :func:`standard_registry`.

Third-party atom types join through the ``molc.atoms`` entry-point group (see
:mod:`molc.stdlib_atoms.registry`).
"""
from __future__ import annotations

from .contract import (REQUIRED, AtomContext, AtomType, Mutation, ParamKind, ParamSpec, PortSpec,
                       RegisterSpec, perturb)
from .games import GAME_TYPES
from .information import INFORMATION_TYPES
from .models import MODEL_TYPES
from .optimisers import OPTIMISER_TYPES
from .plumbing import PLUMBING_TYPES
from .registry import ENTRY_POINT_GROUP, AtomRegistry, AtomRegistryError
from .unsupervised import UNSUPERVISED_TYPES

#: every atom type of the standard library, in catalogue order
STDLIB_ATOM_TYPES: tuple[type[AtomType], ...] = (
    PLUMBING_TYPES + MODEL_TYPES + OPTIMISER_TYPES + UNSUPERVISED_TYPES + INFORMATION_TYPES
    + GAME_TYPES)


def standard_registry(plugins: bool = True) -> AtomRegistry:
    """A new registry holding every standard atom type, plus (when ``plugins``) the types that
    installed distributions advertise in the ``molc.atoms`` entry-point group. A plug-in that
    fails to load raises :class:`AtomRegistryError`."""
    registry = AtomRegistry()
    for cls in STDLIB_ATOM_TYPES:
        registry.register(cls)
    if plugins:
        registry.load_entry_points()
    return registry


__all__ = ["REQUIRED", "AtomContext", "AtomType", "Mutation", "ParamKind", "ParamSpec", "PortSpec",
           "RegisterSpec", "perturb", "AtomRegistry", "AtomRegistryError", "ENTRY_POINT_GROUP",
           "STDLIB_ATOM_TYPES", "standard_registry"]
