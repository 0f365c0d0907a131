"""The NAO's world: ground plane, a table, three coloured balls, an optional elbow obstacle.

Everything is placed relative to the torso's start position (``torso0``), in the torso frame at
the zero pose (x forward, y left, z up), so the same scene fits the fixed and the free robot.

* Table: a chest-high table, its top level with the torso origin (33 cm above the floor), from
  12 cm in front of the torso (the toes end at ~10 cm, nao_facts §5) to 42 cm; the arms at the
  zero pose pass 7.5 cm above it. Lower tables put the balls below the top camera's view: its
  lowest ray is ~54° below horizontal even with HeadPitch at its 0.51 rad limit (nao_facts §2, §4).
* Balls (radius 3 cm, 50 g): on the table at torso-frame (x, y) listed in :data:`BALL_XY`,
  0.21–0.23 m from the left shoulder (shoulder at (0, 0.098, 0.1); shoulder to gripper frame is
  0.22 m plus ~3 cm of fingers, nao_facts §2), visible to the top camera with HeadPitch ≈ 0.45
  and a HeadYaw towards them.
* Obstacle: two static vertical bars standing on the table. The *stop* stands 8 cm from the left
  elbow in the direction LElbowRoll = -0.9 rad: with the arm at the zero pose the forearm meets it
  at LElbowRoll ≈ -0.5, so targets beyond that are not reached. The *guide* stands just outside
  the left upper arm. It is needed because the contact's moment about the shoulder-roll axis
  always exceeds its moment about the elbow (0.105 cos θ + d vs d), and the NAO's two efforts
  are close (1.78 vs 1.53 N·m, nao_facts §2), so without it the shoulder yields first and the arm
  swings round the stop. Both bars leave the arm free to pitch up and down.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .vision import BALL_RGB

BALL_COLOURS = tuple(BALL_RGB)
BALL_RADIUS = 0.03
BALL_MASS = 0.05
TABLE_TOP_Z = 0.0
TABLE_X = (0.12, 0.42)
TABLE_Y = (-0.25, 0.40)
BALL_XY = {"red_ball": (0.20, 0.10), "blue_ball": (0.18, 0.18), "green_ball": (0.19, -0.01)}
LEFT_ELBOW = (0.105, 0.113, 0.1)  # torso frame, zero pose (nao_facts §2 FK: 0 + 0.105, 0.098 + 0.015)
OBSTACLE_ANGLE = -0.9
OBSTACLE_DIST = 0.08
BAR_HALF = (0.01, 0.01, 0.15)  # bars from the table top (z 0) to z 0.30 in the torso frame
#: Guide bar beside the upper arm: the LBicep capsule (r 0.025 on y = 0.098) ends at y 0.123.
GUIDE_XY = (0.07, 0.136)


@dataclass
class Scene:
    """Body ids of the things in the world (PyBullet unique ids in the body's own client)."""

    plane: int
    table: int | None = None
    obstacle: tuple[int, ...] = ()
    balls: dict[str, int] = field(default_factory=dict)


def obstacle_positions() -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Torso-frame centres of the stop bar and the guide bar."""
    ex, ey, _ = LEFT_ELBOW
    z = TABLE_TOP_Z + BAR_HALF[2]
    stop = (ex + OBSTACLE_DIST * float(np.cos(OBSTACLE_ANGLE)),
            ey + OBSTACLE_DIST * float(np.sin(OBSTACLE_ANGLE)), z)
    return stop, (*GUIDE_XY, z)


def build_scene(client: Any, torso0: np.ndarray, table: bool, obstacle: bool,
                rng: np.random.Generator, jitter: float, fixed_balls: bool = False) -> Scene:
    """Create the scene in ``client``; ball positions jitter uniformly by ±``jitter`` metres.
    With ``fixed_balls`` the balls are static bodies (mass 0): touched, they stay put."""
    p = client
    import pybullet

    plane_col = p.createCollisionShape(pybullet.GEOM_PLANE)
    plane_vis = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=[5, 5, 0.001], rgbaColor=[0.55, 0.55, 0.58, 1])
    scene = Scene(plane=p.createMultiBody(0, plane_col, plane_vis, [0, 0, 0]))
    p.changeDynamics(scene.plane, -1, lateralFriction=1.0)
    x0, y0, z0 = (float(v) for v in torso0)
    if table:
        top = z0 + TABLE_TOP_Z
        half = [(TABLE_X[1] - TABLE_X[0]) / 2, (TABLE_Y[1] - TABLE_Y[0]) / 2, top / 2]
        centre = [x0 + sum(TABLE_X) / 2, y0 + sum(TABLE_Y) / 2, top / 2]
        col = p.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        vis = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=[0.62, 0.48, 0.33, 1])
        scene.table = p.createMultiBody(0, col, vis, centre)
        p.changeDynamics(scene.table, -1, lateralFriction=0.8)
        col = p.createCollisionShape(pybullet.GEOM_SPHERE, radius=BALL_RADIUS)
        for name in BALL_COLOURS:
            bx, by = BALL_XY[name]
            dx, dy = rng.uniform(-jitter, jitter, 2) if jitter > 0 else (0.0, 0.0)
            vis = p.createVisualShape(pybullet.GEOM_SPHERE, radius=BALL_RADIUS,
                                      rgbaColor=[*BALL_RGB[name], 1])
            bid = p.createMultiBody(0.0 if fixed_balls else BALL_MASS, col, vis,
                                    [x0 + bx + dx, y0 + by + dy, top + BALL_RADIUS])
            p.changeDynamics(bid, -1, lateralFriction=0.8, rollingFriction=0.002, spinningFriction=0.002)
            scene.balls[name] = bid
    if obstacle:
        col = p.createCollisionShape(pybullet.GEOM_BOX, halfExtents=list(BAR_HALF))
        vis = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=list(BAR_HALF), rgbaColor=[0.2, 0.2, 0.2, 1])
        scene.obstacle = tuple(p.createMultiBody(0, col, vis, [x0 + ox, y0 + oy, z0 + oz])
                               for ox, oy, oz in obstacle_positions())
    return scene
