"""The project's own NAO H25 V5 URDF, generated from ``data/nao_joints.json`` (no vendor meshes).

Why generate instead of shipping the ros-naoqi file: that file has 16 finger joints, 28 frame links
without ``<inertial>`` (PyBullet gives each 1 kg: 33.3 kg instead of 5.3 kg, nao_facts §7) and
mesh collisions we may not redistribute. Here:

* the kinematic tree keeps exactly the 26 actuated revolute joints with their NAOqi names,
  origins, axes, limits, velocities and efforts (nao_facts §2, ros-naoqi V50 URDF);
* every other link (fingers, FSR/camera/IMU/touch frames, ``base_link``) is *merged* into its
  nearest actuated ancestor: its mass, CoM and inertia are folded in with the parallel-axis
  theorem at the zero pose, so the total mass stays the JSON's 5.3054 kg and no link lacks an
  ``<inertial>``. The 16 finger links (2 mg each in the source) fold into ``l_wrist``/``r_wrist``
  (their parent: NAOqi drives each hand as one DoF), the FSR frames (2 mg each) into the ankles. The frames' poses stay available via :func:`frame_offset`;
* ``torso`` is the root (nao_facts §7: a massless root would make the body static);
* collision shapes are primitives sized to the shell (the published fallback shapes are
  stick-figure thin); the feet are boxes whose underside is the sole plane, 45.11 mm below the
  ankle frame, covering the FSR cells (nao_facts §6);
* ``mode="fixed"`` turns the 12 leg joints into fixed joints (head + arms = 14 DoF), the cheap
  table-top configuration of DESIGN.md "What physics costs".
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, Iterable

import numpy as np

from .nao_spec import load_nao_facts

ROOT = "torso"
MODES = ("free", "fixed")
LEG_JOINTS = tuple(
    f"{s}{j}" for s in "LR" for j in ("HipYawPitch", "HipRoll", "HipPitch", "KneePitch",
                                       "AnklePitch", "AnkleRoll")
)
#: nao_facts §2: the source's RHand origin z (-0.01213) is a transposition typo of -0.01231.
_ORIGIN_FIXES = {"RHand": (0.05775, 0.0, -0.01231)}
#: The sole plane lies 45.11 mm below the ankle (AnkleRoll) frame (nao_facts §5, §6).
SOLE_Z = -0.04511
FOOT_BOX = (0.16, 0.088, 0.02)  # nao_facts §6 estimate: 0.16 x 0.08..0.09 x 0.015..0.02 m
FOOT_CENTRE = (0.02, 0.004, SOLE_Z + FOOT_BOX[2] / 2)  # y outward for the left foot

_WHITE = (0.88, 0.88, 0.86, 1.0)
_GREY = (0.35, 0.35, 0.38, 1.0)
_ALONG_X = (0.0, math.pi / 2, 0.0)  # URDF capsules/cylinders lie along z; this lays them on x


def _left_shapes() -> dict[str, list[dict[str, Any]]]:
    """Primitive collision shapes of the left side and the trunk, in link frames (metres).

    Sizes are estimates from the NAO's published link lengths (nao_facts §2) and the shell
    (the stick-figure fallback radii of 15 mm are far too thin, nao_facts §6).
    """
    return {
        "torso": [dict(kind="box", size=(0.09, 0.135, 0.18), xyz=(-0.01, 0.0, 0.03), rgba=_WHITE)],
        # Kept behind the top camera (0.05871, 0, 0.06364) so renders never start inside it.
        "Head": [dict(kind="sphere", radius=0.055, xyz=(-0.005, 0.0, 0.05), rgba=_WHITE)],
        "LBicep": [dict(kind="capsule", radius=0.025, length=0.06, xyz=(0.05, 0.0, 0.0),
                        rpy=_ALONG_X, rgba=_WHITE)],
        "LForeArm": [dict(kind="capsule", radius=0.022, length=0.035, xyz=(0.03, 0.0, 0.0),
                          rpy=_ALONG_X, rgba=_WHITE)],
        "l_wrist": [dict(kind="capsule", radius=0.02, length=0.05, xyz=(0.045, 0.0, -0.005),
                         rpy=_ALONG_X, rgba=_GREY)],
        "LThigh": [dict(kind="capsule", radius=0.03, length=0.06, xyz=(0.0, 0.0, -0.05), rgba=_WHITE)],
        "LTibia": [dict(kind="capsule", radius=0.028, length=0.06, xyz=(0.0, 0.0, -0.05), rgba=_WHITE)],
        "l_ankle": [dict(kind="box", size=FOOT_BOX, xyz=FOOT_CENTRE, rgba=_GREY)],
    }


def _mirror_name(link: str) -> str:
    if link.startswith("l_"):
        return "r_" + link[2:]
    if link.startswith("L"):
        return "R" + link[1:]
    return link


def collision_shapes() -> dict[str, list[dict[str, Any]]]:
    """All primitive shapes by link: the left side mirrored (y -> -y) for the right."""
    left = _left_shapes()
    shapes = dict(left)
    for link, items in left.items():
        mirrored = _mirror_name(link)
        if mirrored == link:
            continue
        shapes[mirrored] = [dict(s, xyz=(s["xyz"][0], -s["xyz"][1], s["xyz"][2])) for s in items]
    return shapes


def rpy_matrix(rpy: Iterable[float]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _transform(xyz: Iterable[float], rpy: Iterable[float]) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(rpy)
    t[:3, 3] = list(xyz)
    return t


def _inertia_matrix(i: list[float]) -> np.ndarray:
    ixx, ixy, ixz, iyy, iyz, izz = i
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


@lru_cache(maxsize=1)
def _tree() -> tuple[dict[str, Any], dict[str, Any], dict[str, Any], frozenset[str]]:
    facts = load_nao_facts()
    joints = {j["name"]: j for j in facts["joints"]}
    links = {l["name"]: l for l in facts["links"]}
    by_child = {j["child"]: j for j in facts["joints"]}
    kept = frozenset({ROOT} | {joints[n]["child"] for n in facts["actuated_joint_names_naoqi_order"]})
    return joints, links, by_child, kept


def frame_offset(link: str) -> tuple[str, np.ndarray]:
    """The kept (actuated-chain) link a merged ``link`` rides on and its 4x4 pose in that link.

    Finger joints are taken at 0 (the same convention as the mass merge).
    """
    joints, links, by_child, kept = _tree()
    if link not in links:
        raise KeyError(f"no link {link!r} in nao_joints.json")
    t = np.eye(4)
    while link not in kept:
        j = by_child[link]
        t = _transform(j["xyz"], j["rpy"]) @ t
        link = j["parent"]
    return link, t


@lru_cache(maxsize=1)
def merged_inertials() -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
    """Per kept link: (mass, CoM in link frame, 3x3 inertia about the CoM in link frame).

    Merged links are folded in at the zero pose (parallel-axis theorem). ``base_link`` is a
    massless alias of ``torso`` (nao_facts §1) and simply vanishes.
    """
    joints, links, by_child, kept = _tree()
    parts: dict[str, list[tuple[float, np.ndarray, np.ndarray]]] = {k: [] for k in kept}
    for name, link in links.items():
        if link["mass"] <= 0.0:
            continue
        if name in kept:
            owner, t = name, np.eye(4)
        elif name in by_child:
            owner, t = frame_offset(name)
        else:  # base_link: massless (checked above), parent of the root
            continue
        rot = t[:3, :3]
        com = rot @ np.asarray(link["com"], float) + t[:3, 3]
        inertia = rot @ _inertia_matrix(link["inertia"]) @ rot.T
        parts[owner].append((float(link["mass"]), com, inertia))
    out: dict[str, tuple[float, np.ndarray, np.ndarray]] = {}
    for owner, items in parts.items():
        mass = sum(m for m, _, _ in items)
        com = sum(m * c for m, c, _ in items) / mass
        inertia = np.zeros((3, 3))
        for m, c, i in items:
            d = c - com
            inertia += i + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
        out[owner] = (mass, com, inertia)
    return out


def total_mass() -> float:
    """Sum of the merged link masses (equals the JSON's sum of all link masses)."""
    return sum(m for m, _, _ in merged_inertials().values())


def _f(x: float) -> str:
    return repr(float(x))


def _v(xs: Iterable[float]) -> str:
    return " ".join(_f(x) for x in xs)


def _geometry(s: dict[str, Any]) -> str:
    if s["kind"] == "box":
        return f'<box size="{_v(s["size"])}"/>'
    if s["kind"] == "sphere":
        return f'<sphere radius="{_f(s["radius"])}"/>'
    return f'<{s["kind"]} radius="{_f(s["radius"])}" length="{_f(s["length"])}"/>'


def _link_xml(name: str, visuals: bool) -> str:
    mass, com, inertia = merged_inertials()[name]
    i = inertia
    lines = [f'  <link name="{name}">',
             "    <inertial>",
             f'      <origin xyz="{_v(com)}" rpy="0 0 0"/>',
             f'      <mass value="{_f(mass)}"/>',
             f'      <inertia ixx="{_f(i[0, 0])}" ixy="{_f(i[0, 1])}" ixz="{_f(i[0, 2])}" '
             f'iyy="{_f(i[1, 1])}" iyz="{_f(i[1, 2])}" izz="{_f(i[2, 2])}"/>',
             "    </inertial>"]
    for s in collision_shapes().get(name, []):
        origin = f'<origin xyz="{_v(s["xyz"])}" rpy="{_v(s.get("rpy", (0, 0, 0)))}"/>'
        if visuals:
            lines += ["    <visual>", f"      {origin}", f"      <geometry>{_geometry(s)}</geometry>",
                      f'      <material name="{name}_mat"><color rgba="{_v(s["rgba"])}"/></material>',
                      "    </visual>"]
        lines += ["    <collision>", f"      {origin}", f"      <geometry>{_geometry(s)}</geometry>",
                  "    </collision>"]
    lines.append("  </link>")
    return "\n".join(lines)


def _joint_xml(j: dict[str, Any], fixed: bool) -> str:
    xyz = _ORIGIN_FIXES.get(j["name"], j["xyz"])
    head = f'  <joint name="{j["name"]}" type="{"fixed" if fixed else "revolute"}">'
    body = [f'    <parent link="{j["parent"]}"/>', f'    <child link="{j["child"]}"/>',
            f'    <origin xyz="{_v(xyz)}" rpy="{_v(j["rpy"])}"/>']
    if not fixed:
        body += [f'    <axis xyz="{_v(j["axis"])}"/>',
                 f'    <limit lower="{_f(j["lower"])}" upper="{_f(j["upper"])}" '
                 f'effort="{_f(j["effort"])}" velocity="{_f(j["velocity"])}"/>']
        if "mimic" in j and j["mimic"]:
            # Documentation only: PyBullet ignores <mimic> (nao_facts §7); NaoBody slaves it.
            m = j["mimic"]
            body.append(f'    <mimic joint="{m["joint"]}" multiplier="{_f(m.get("multiplier", 1))}" '
                        f'offset="{_f(m.get("offset", 0))}"/>')
    return "\n".join([head, *body, "  </joint>"])


def nao_urdf(mode: str = "free", visuals: bool = True) -> str:
    """URDF text of the project's NAO: ``"free"`` (26 revolute joints) or ``"fixed"`` (legs fixed).

    ``visuals`` adds visual elements equal to the collision shapes (for GUI and camera renders).
    """
    if mode not in MODES:
        raise ValueError(f"unknown NAO model mode {mode!r}; expected one of {', '.join(MODES)}")
    facts = load_nao_facts()
    joints, _, _, kept = _tree()
    names = facts["actuated_joint_names_naoqi_order"]
    parts = ['<?xml version="1.0"?>',
             "<!-- Generated by molc.interpreter.bodies.nao_urdf from nao_joints.json (ros-naoqi "
             "nao_robot naoV50 URDF facts); primitive shapes, merged frame links. -->",
             f'<robot name="molc_nao_h25_v5_{mode}">']
    ordered = [ROOT] + [joints[n]["child"] for n in names]
    parts += [_link_xml(link, visuals) for link in ordered]
    for n in names:
        parts.append(_joint_xml(joints[n], fixed=(mode == "fixed" and n in LEG_JOINTS)))
    parts.append("</robot>")
    return "\n".join(parts) + "\n"


def export_urdf(mode: str = "free") -> str:
    """What ``molc body nao --urdf`` prints: the generated URDF text for ``mode``."""
    return nao_urdf(mode=mode, visuals=True)
