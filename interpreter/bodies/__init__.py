"""Bodies: the robots a molecule runs on, behind one protocol (``protocol.Body``).

Importing this package is cheap and side-effect free: PyBullet is imported only when a NAO is
built (``make_body("nao")``), so the checker and the fast arm body never pay for it.
"""
from __future__ import annotations

from typing import Any, Callable

from .nao_spec import nao_body_spec
from .planar_arm import PlanarArmBody, planar_arm_spec
from .protocol import Body, check_body, sensor_reader
from ...dsl.bodyspec import BodySpec, KeySpec

BODY_NAMES = ("nao", "arm")

_SPECS: dict[str, Callable[[], BodySpec]] = {"nao": nao_body_spec, "arm": planar_arm_spec}


def get_body_spec(name: str) -> BodySpec:
    """The static key namespace of body ``name`` (no simulator started)."""
    try:
        return _SPECS[name]()
    except KeyError:
        raise ValueError(f"unknown body {name!r}; known bodies: {', '.join(BODY_NAMES)}") from None


def make_body(name: str, **options: Any) -> Body:
    """Build body ``name`` with its options (see ``NaoBody`` / ``PlanarArmBody``)."""
    if name == "arm":
        return PlanarArmBody(**options)
    if name == "nao":
        from .nao import NaoBody  # lazy: imports pybullet

        return NaoBody(**options)
    raise ValueError(f"unknown body {name!r}; known bodies: {', '.join(BODY_NAMES)}")


def export_urdf(mode: str = "free") -> str:
    """The generated NAO URDF text (``molc body nao --urdf``); needs no simulator."""
    from .nao_urdf import export_urdf as _export

    return _export(mode)


__all__ = ["BODY_NAMES", "Body", "BodySpec", "KeySpec", "PlanarArmBody", "check_body",
           "export_urdf", "get_body_spec", "make_body", "nao_body_spec", "planar_arm_spec",
           "sensor_reader"]
