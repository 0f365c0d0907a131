"""The NAO H25 V5's static key namespace, derived from the published facts in ``nao_joints.json``.

Joint names, limits and velocities come from the ros-naoqi V50 URDF (see the JSON's ``source``).
Key names follow ALMemory (``../shared/nao/almemory.md``) in a short form; the full ALMemory device
paths are accepted as aliases.
"""
from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from typing import Any

from ...dsl.bodyspec import BodySpec, KeySpec

#: Objects whose retinotopic image coordinates the top camera reports (the scene's salient things).
VISION_OBJECTS = ("salient", "red_ball", "blue_ball", "green_ball", "LHand", "RHand")
#: RHipYawPitch is driven by the LHipYawPitch motor (one physical motor, URDF ``<mimic>``).
COUPLED_JOINTS = {"RHipYawPitch": "LHipYawPitch"}
FSR_CELLS = ("FrontLeft", "FrontRight", "RearLeft", "RearRight")


def load_nao_facts() -> dict[str, Any]:
    """The project's copy of ``shared/nao/nao_joints.json`` (package data)."""
    text = resources.files("molc.interpreter.bodies").joinpath("data/nao_joints.json").read_text()
    return json.loads(text)


@lru_cache(maxsize=1)
def nao_body_spec() -> BodySpec:
    """Sensor and motor keys of the NAO, known without a simulator."""
    facts = load_nao_facts()
    by_name = {j["name"]: j for j in facts["joints"]}
    joint_names = tuple(facts["actuated_joint_names_naoqi_order"])
    sensors: dict[str, KeySpec] = {}
    motors: dict[str, KeySpec] = {}
    aliases: dict[str, str] = {}
    dev = "Device/SubDeviceList"
    for name in joint_names:
        j = by_name[name]
        lo, hi = float(j["lower"]), float(j["upper"])
        unit = "0 closed .. 1 open" if name.endswith("Hand") else "rad"
        sensors[f"sense/{name}"] = KeySpec(f"sense/{name}", (), f"measured angle of {name}", lo, hi, unit)
        sensors[f"sense/{name}/velocity"] = KeySpec(
            f"sense/{name}/velocity", (), f"angular velocity of {name}",
            -float(j["velocity"]), float(j["velocity"]), "rad/s")
        aliases[f"{dev}/{name}/Position/Sensor/Value"] = f"sense/{name}"
        if name in COUPLED_JOINTS:
            continue
        motors[f"motor/{name}"] = KeySpec(
            f"motor/{name}", (), f"target angle of {name} (clipped to limits, at most "
            f"{j['velocity']:.2f} rad/s)", lo, hi, unit)
        aliases[f"{dev}/{name}/Position/Actuator/Value"] = f"motor/{name}"

    def add(key: str, shape: tuple[int, ...], doc: str, unit: str = "", alias: str | None = None):
        sensors[key] = KeySpec(key, shape, doc, unit=unit)
        if alias:
            aliases[alias] = key

    add("sense/time", (), "seconds since the trial began", "s")
    add("sense/com", (3,), "whole-body centre of mass in the world frame", "m")
    add("sense/imu/angle", (3,), "torso AngleX, AngleY, AngleZ (on-board fusion)", "rad")
    add("sense/imu/accel", (3,), "accelerometer X, Y, Z in the torso frame (gravity included)", "m/s^2")
    add("sense/imu/gyro", (3,), "gyrometer X, Y, Z in the torso frame", "rad/s")
    for axis in "XYZ":
        for fam, key in (("Angle", "angle"), ("Accelerometer", "accel"), ("Gyroscope", "gyro")):
            aliases[f"{dev}/InertialSensor/{fam}{axis}/Sensor/Value"] = f"sense/imu/{key}/{axis.lower()}"
            add(f"sense/imu/{key}/{axis.lower()}", (), f"{fam}{axis} of the inertial unit")
    for foot in ("LFoot", "RFoot"):
        add(f"sense/fsr/{foot}", (4,), f"{foot} FSR cells {', '.join(FSR_CELLS)}", "kg")
        add(f"sense/fsr/{foot}/total", (), f"{foot} total weight on the FSRs", "kg",
            f"{dev}/{foot}/FSR/TotalWeight/Sensor/Value")
        for cell in FSR_CELLS:
            add(f"sense/fsr/{foot}/{cell}", (), f"{foot} FSR {cell}", "kg",
                f"{dev}/{foot}/FSR/{cell}/Sensor/Value")
    add("sense/fall", (), "1 when the free-standing robot has fallen, else 0")
    for hand in ("L", "R"):
        add(f"sense/hand/{hand}", (3,), f"{hand} hand position in the world frame", "m")
    for obj in VISION_OBJECTS:
        add(f"vision/{obj}", (2,), f"top-camera image coordinates of {obj}, x right and y up, "
            "each in [-1, 1]; (0, 0) is the image centre", "image")
        add(f"vision/{obj}/visible", (), f"1 when {obj} is in the top camera's field of view")
    return BodySpec(
        name="nao",
        sensors=sensors,
        motors=motors,
        joints=tuple(n for n in joint_names if n not in COUPLED_JOINTS),
        aliases=aliases,
        tick_seconds=0.01,
        doc="Aldebaran NAO H25 V5 (project model from shared/nao facts)",
    )
