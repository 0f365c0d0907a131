"""A small pure-Python planar arm with a pan camera: the fast body for tests and tutorials.

Why it exists: a NAO trial costs milliseconds per tick in PyBullet; this body has the same
protocol, the same kind of keys (``sense/<Joint>``, ``vision/<obj>`` in [-1, 1] image
coordinates) and a resistance to react to, at tens of thousands of ticks per second.

Model (all SI units; the arm moves in the horizontal x-y plane, z up):

* ``Shoulder`` at the origin, upper arm 0.30 m; ``Elbow``, forearm 0.25 m; the hand is the tip.
  Angles are relative (elbow 0 = straight), counter-clockwise positive seen from above.
* ``Pan``: yaw of a camera on a post at (-0.35, 0, 0.35), pitched down 0.6 rad, with the NAO top
  camera's field of view (60.9° x 47.6°, nao_facts §4) so image coordinates feel the same.
* Each joint is position-controlled: velocity = clip((target - angle) / tau, ±vmax), tau = 50 ms,
  then integrated per 10 ms tick and held inside the joint limits.
* ``obstacle=True`` places a rigid stop in the elbow's range (``obstacle_range``): an elbow
  moving into it stops at its edge with zero velocity, whatever the command.
* The target ball lies on the plane at a seeded position within reach.
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, Callable, Collection, Mapping, Sequence

import numpy as np

from .protocol import Readings, Value, resolve_commands, sensor_keys
from ...dsl.bodyspec import BodySpec, KeySpec

#: name, lower, upper (rad), max velocity (rad/s), initial angle
ARM_JOINTS = (
    ("Shoulder", -2.0, 2.0, 2.0, 0.0),
    ("Elbow", 0.0, 2.6, 3.0, 0.3),
    ("Pan", -1.0, 1.0, 3.0, 0.0),
)
LINKS = (0.30, 0.25)
TAU = 0.05
TICK = 0.01
CAMERA_POS = (-0.35, 0.0, 0.35)
CAMERA_PITCH = 0.6
#: NAO top camera field of view (nao_facts §4: 60.9° H, 47.6° V).
TAN_HALF_H = math.tan(math.radians(60.9) / 2)
TAN_HALF_V = math.tan(math.radians(47.6) / 2)
VISION_OBJECTS = ("ball", "hand")


@lru_cache(maxsize=1)
def planar_arm_spec() -> BodySpec:
    """Sensor and motor keys of the planar arm, known without building it."""
    sensors: dict[str, KeySpec] = {}
    motors: dict[str, KeySpec] = {}
    for name, lo, hi, vmax, _ in ARM_JOINTS:
        sensors[f"sense/{name}"] = KeySpec(f"sense/{name}", (), f"measured angle of {name}", lo, hi, "rad")
        sensors[f"sense/{name}/velocity"] = KeySpec(
            f"sense/{name}/velocity", (), f"angular velocity of {name}", -vmax, vmax, "rad/s")
        motors[f"motor/{name}"] = KeySpec(
            f"motor/{name}", (), f"target angle of {name} (clipped, at most {vmax} rad/s)", lo, hi, "rad")
    sensors["sense/time"] = KeySpec("sense/time", (), "seconds since the trial began", unit="s")
    sensors["sense/hand"] = KeySpec("sense/hand", (2,), "hand (arm tip) position in the plane", unit="m")
    for obj in VISION_OBJECTS:
        sensors[f"vision/{obj}"] = KeySpec(
            f"vision/{obj}", (2,), f"camera image coordinates of the {obj}, x right and y up, each "
            "in [-1, 1], (0, 0) = image centre; (0, 0) when not visible", -1.0, 1.0, "image")
        sensors[f"vision/{obj}/visible"] = KeySpec(
            f"vision/{obj}/visible", (), f"1 when the {obj} is in the camera's field of view", 0.0, 1.0)
    return BodySpec(name="arm", sensors=sensors, motors=motors,
                    joints=tuple(j[0] for j in ARM_JOINTS), tick_seconds=TICK,
                    doc="planar 2-link arm with a pan camera (pure Python)")


class PlanarArmBody:
    """The ``arm`` body. Options: ``obstacle`` (bool), ``obstacle_range`` (elbow rad interval),
    ``noise`` (std of Gaussian noise on joint angle readings, rad; seeded by ``reset``)."""

    def __init__(self, obstacle: bool = False, obstacle_range: tuple[float, float] = (1.2, 1.8),
                 noise: float = 0.0, seed: int = 0) -> None:
        lo, hi = obstacle_range
        if not lo < hi:
            raise ValueError(f"obstacle_range must be (low, high) with low < high, got {obstacle_range}")
        if noise < 0:
            raise ValueError(f"noise must be >= 0, got {noise}")
        self.spec = planar_arm_spec()
        self.obstacle = bool(obstacle)
        self.obstacle_range = (float(lo), float(hi))
        self.noise = float(noise)
        self._lo = [j[1] for j in ARM_JOINTS]
        self._hi = [j[2] for j in ARM_JOINTS]
        self._vmax = [j[3] for j in ARM_JOINTS]
        self._keys = [f"motor/{j[0]}" for j in ARM_JOINTS]
        self._closed = False
        self.reset(seed)

    # -- protocol ---------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._ticks * TICK

    @property
    def commands(self) -> Mapping[str, float]:
        return dict(zip(self._keys, self._target))

    @property
    def ball(self) -> np.ndarray:
        """World position of the target ball (x, y) on the plane."""
        return np.array(self._ball)

    def reset(self, seed: int) -> Readings:
        """Back to the initial pose; the ball's position and the sensor noise come from ``seed``."""
        self._rng = np.random.default_rng(seed)
        r = self._rng.uniform(0.25, 0.50)
        a = self._rng.uniform(-0.9, 0.9)
        self._ball = (r * math.cos(a), r * math.sin(a))
        self._q = [j[4] for j in ARM_JOINTS]
        self._v = [0.0, 0.0, 0.0]
        self._target = list(self._q)
        self._ticks = 0
        return self.read()

    def write(self, commands: Mapping[str, float]) -> None:
        """Set joint targets; clipped to the joint limits, unknown keys raise ``ValueError``."""
        for key, value in resolve_commands(self.spec, commands).items():
            self._target[self._keys.index(key)] = value

    def step(self) -> None:
        """One 10 ms tick of velocity-limited first-order tracking (plus the elbow stop)."""
        q, v, tgt = self._q, self._v, self._target
        for i in range(3):
            vel = (tgt[i] - q[i]) / TAU
            vm = self._vmax[i]
            vel = vm if vel > vm else (-vm if vel < -vm else vel)
            new = q[i] + vel * TICK
            if new < self._lo[i]:
                new = self._lo[i]
            elif new > self._hi[i]:
                new = self._hi[i]
            if i == 1 and self.obstacle:
                lo, hi = self.obstacle_range
                if lo < new < hi or (q[i] <= lo and new >= hi) or (q[i] >= hi and new <= lo):
                    new = lo if q[i] <= lo else hi  # stopped at the edge it came from
            v[i] = (new - q[i]) / TICK
            q[i] = new
        self._ticks += 1

    def pose(self) -> dict[str, Any]:
        """The whole pose (for a trace that replays a trial): each joint's true angle (rad,
        without the reading noise); the arm has no free base."""
        return {"joints": {j[0]: float(q) for j, q in zip(ARM_JOINTS, self._q)}, "base": None}

    def hand(self) -> tuple[float, float]:
        """Forward kinematics of the arm tip."""
        s, e = self._q[0], self._q[1]
        return (LINKS[0] * math.cos(s) + LINKS[1] * math.cos(s + e),
                LINKS[0] * math.sin(s) + LINKS[1] * math.sin(s + e))

    def project(self, x: float, y: float, z: float = 0.0) -> tuple[float, float, bool]:
        """Pinhole projection of a world point into the pan camera: (u, v, visible)."""
        pan = self._q[2]
        cp, sp, cy, sy = math.cos(CAMERA_PITCH), math.sin(CAMERA_PITCH), math.cos(pan), math.sin(pan)
        fwd = (cp * cy, cp * sy, -sp)
        right = (sy, -cy, 0.0)
        up = (right[1] * fwd[2] - right[2] * fwd[1], right[2] * fwd[0] - right[0] * fwd[2],
              right[0] * fwd[1] - right[1] * fwd[0])
        d = (x - CAMERA_POS[0], y - CAMERA_POS[1], z - CAMERA_POS[2])
        depth = d[0] * fwd[0] + d[1] * fwd[1] + d[2] * fwd[2]
        if depth <= 1e-6:
            return 0.0, 0.0, False
        u = (d[0] * right[0] + d[1] * right[1] + d[2] * right[2]) / depth / TAN_HALF_H
        w = (d[0] * up[0] + d[1] * up[1] + d[2] * up[2]) / depth / TAN_HALF_V
        if abs(u) > 1.0 or abs(w) > 1.0:
            return 0.0, 0.0, False
        return u, w, True

    def read(self, keys: Collection[str] | None = None) -> Readings:
        """All sensor keys of :func:`planar_arm_spec` (noise, if any, on joint angles only);
        ``keys`` is accepted for the protocol's sake: everything here is cheap."""
        out: Readings = {}
        names = ("Shoulder", "Elbow", "Pan")
        noise = self._rng.normal(0.0, self.noise, 3) if self.noise > 0 else (0.0, 0.0, 0.0)
        for i, name in enumerate(names):
            out[f"sense/{name}"] = float(self._q[i] + noise[i])
            out[f"sense/{name}/velocity"] = float(self._v[i])
        out["sense/time"] = self.time
        hx, hy = self.hand()
        out["sense/hand"] = np.array([hx, hy])
        for obj, (x, y) in (("ball", self._ball), ("hand", (hx, hy))):
            u, w, vis = self.project(x, y)
            out[f"vision/{obj}"] = np.array([u, w])
            out[f"vision/{obj}/visible"] = 1.0 if vis else 0.0
        return out

    def reader(self, keys: Sequence[str]) -> Callable[[], list[Value]]:
        """A function returning the current values of exactly ``keys``, in order, bitwise equal to
        ``[read(keys)[k] for k in keys]``; an unknown key raises ``ValueError`` here.

        ``read`` builds every key; the reader computes the hand and the projections only when
        wanted. It draws the joint noise exactly as ``read`` does (three normals per call when
        ``noise`` > 0, whatever the keys), so a run is the same with either. Like ``read`` it
        keeps working after ``close`` (there is nothing to release) and across ``reset``.
        """
        names = [j[0] for j in ARM_JOINTS]
        plan: list[tuple[str, int | str]] = []  # (what, joint index or vision object) per key
        for key in sensor_keys(self.spec, keys):
            if key in ("sense/time", "sense/hand"):
                plan.append((key, 0))
            elif key.startswith("vision/"):
                obj, _, visible = key[len("vision/"):].partition("/")
                plan.append(("visible" if visible else "image", obj))
            else:
                name, _, velocity = key[len("sense/"):].partition("/")
                plan.append(("velocity" if velocity else "angle", names.index(name)))
        objects = {obj for what, obj in plan if what in ("image", "visible")}
        need_hand = "hand" in objects or ("sense/hand", 0) in plan
        zero = (0.0, 0.0, 0.0)

        def read_keys() -> list[Value]:
            noise = self._rng.normal(0.0, self.noise, 3) if self.noise > 0 else zero
            hx, hy = self.hand() if need_hand else (0.0, 0.0)
            seen = {obj: self.project(*(self._ball if obj == "ball" else (hx, hy)))
                    for obj in objects}
            out: list[Value] = []
            for what, arg in plan:
                if what == "angle":
                    out.append(float(self._q[arg] + noise[arg]))  # type: ignore[index]
                elif what == "velocity":
                    out.append(float(self._v[arg]))  # type: ignore[index]
                elif what == "sense/time":
                    out.append(self.time)
                elif what == "sense/hand":
                    out.append(np.array([hx, hy]))
                elif what == "visible":
                    out.append(1.0 if seen[arg][2] else 0.0)  # type: ignore[index]
                else:
                    u, w, _ = seen[arg]  # type: ignore[index]
                    out.append(np.array([u, w]))
            return out

        return read_keys

    def close(self) -> None:
        """Nothing to release; idempotent."""
        self._closed = True
