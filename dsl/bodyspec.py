"""Static description of a body's key namespace: what a molecule may read and write.

The checker uses a :class:`BodySpec` to know the sensor and motor keys of a body without
starting a simulator; a running body (``interpreter/bodies/protocol.py``) publishes the same
spec. It lives in the language layer because it is a plain description (names, shapes, bounds)
that the language checks against, so ``dsl/`` never imports the interpreter.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping


@dataclass(frozen=True)
class KeySpec:
    """One working-memory key that a body owns: a sensor it writes or a motor it reads."""

    key: str
    shape: tuple[int, ...] = ()  # () is a scalar
    doc: str = ""
    low: float | None = None  # bounds of a motor command or a sensor reading, when known
    high: float | None = None
    unit: str = ""


@dataclass(frozen=True)
class BodySpec:
    """The reserved namespaces of a body: raw sensor keys (read-only) and motor keys."""

    name: str
    sensors: Mapping[str, KeySpec]
    motors: Mapping[str, KeySpec]
    joints: tuple[str, ...]  # joint names that a ``motor`` atom may command
    aliases: Mapping[str, str] = field(default_factory=dict)  # ALMemory-style name -> key
    tick_seconds: float = 0.01
    doc: str = ""

    def resolve(self, key: str) -> str:
        """The canonical key for ``key`` (an alias such as an ALMemory device path)."""
        return self.aliases.get(key, key)

    def is_sensor(self, key: str) -> bool:
        return self.resolve(key) in self.sensors

    def is_motor(self, key: str) -> bool:
        return self.resolve(key) in self.motors

    def owns(self, key: str) -> bool:
        """Whether ``key`` lies in a namespace the body reserves (sensor or motor prefixes)."""
        k = self.resolve(key)
        return k in self.sensors or k in self.motors or any(
            k.startswith(p) for p in self.reserved_prefixes
        )

    @property
    def reserved_prefixes(self) -> tuple[str, ...]:
        roots = {k.split("/", 1)[0] + "/" for k in (*self.sensors, *self.motors)}
        return tuple(sorted(roots))

    def motor_key(self, joint: str) -> str:
        return f"motor/{joint}"
