"""The NAO's sensor reads as main had them before the "reads" task made them cheaper (frozen
copies of the ``NaoBody`` reading methods it changed and of ``vision.project_many``, session 10): the
reference ``tests/test_nao_reads.py`` holds the new readers to, bit for bit, and that
``benchmarks/bench_physics.py --reads`` times them against. Not to be edited: it is the old
arithmetic, kept as it was."""
from __future__ import annotations

import math
from itertools import chain
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from molc.interpreter.bodies.nao import _COM_OF, FSR_XY, GRAVITY, TICK, NaoBody, _Groups
from molc.interpreter.bodies.nao_spec import FSR_CELLS
from molc.interpreter.bodies.protocol import Readings, Value
from molc.interpreter.bodies.scene import BALL_COLOURS
from molc.interpreter.bodies.vision import NEAR, TAN_H, TAN_V


def _project_many(cam_pos: np.ndarray, cam_rot: np.ndarray,
                 points: np.ndarray) -> list[tuple[np.ndarray, bool]]:
    """:func:`project` for an (n, 3) array of points, in one matrix product."""
    if len(points) == 0:
        return []
    d = (np.asarray(points, float) - cam_pos) @ cam_rot  # rows: camera-frame coordinates
    out = []
    for (x, y, z) in d.tolist():
        if x <= NEAR:
            out.append((np.zeros(2), False))
            continue
        u, v = -y / x / TAN_H, z / x / TAN_V
        if abs(u) > 1.0 or abs(v) > 1.0:
            out.append((np.zeros(2), False))
        else:
            out.append((np.array([u, v]), True))
    return out


class ReferenceNao(NaoBody):
    """A :class:`NaoBody` that reads with the old code (same world, same physics). What the
    task left as it was is NaoBody's own: ``read``, ``reader`` (compiling with the
    old ``_compile_reader``), ``_Groups``, ``torso_pose``, ``camera_pose``, ``object_positions``, ``_com_array``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._ref_com_rows: Any = None  # set before the base class's first reset reads
        super().__init__(*args, **kwargs)

    def _fsr(self, foot: str) -> np.ndarray:
        c = self._pb
        cells = np.zeros(4)
        contacts = c.getContactPoints(bodyA=self.robot, linkIndexA=self._ankles[foot])
        if not contacts:
            return cells
        st = c.getLinkState(self.robot, self._ankles[foot], computeForwardKinematics=1)
        pos, rot = np.array(st[4]), np.array(c.getMatrixFromQuaternion(st[5])).reshape(3, 3)
        (xf, yl), (_, yr), (xr, _), _ = FSR_XY[foot]
        for cp in contacts:
            x, y, _ = rot.T @ (np.array(cp[5]) - pos)
            s = min(max((x - xr) / (xf - xr), 0.0), 1.0)
            t = min(max((y - yr) / (yl - yr), 0.0), 1.0)
            f = cp[9] / GRAVITY
            cells += f * np.array([s * t, s * (1 - t), (1 - s) * t, (1 - s) * (1 - t)])
        return cells

    def _com(self) -> np.ndarray:
        """``sense/com``: the mass-weighted mean of the base's and every link's CoM. In fixed
        mode the base and the links that only fixed joints tie to it never move, so their rows
        are read once per world built and only the links below a revolute joint are asked for
        (the query's cost grows with the links it reports); the rows go into the same array
        the full query fills, so the value is bitwise the one of a full query (tested)."""
        if not self._fixed:  # ndarray.dot: matmul's BLAS product without the ufunc's dispatch
            return self._masses.dot(self._com_array()) / self.total_mass
        if self._ref_com_rows is None or self._ref_com_rows[0] != self._builds:
            moving = [i for i in self._all_links if self._moves(i)]
            coms = self._com_array()
            # the moving rows' elements in the flattened array (a view of it): one assignment
            # of the flat coordinates is a third of the cost of assigning the rows' tuples
            where = np.array([3 * (i + 1) + k for i in moving for k in range(3)], dtype=np.intp)
            self._ref_com_rows = (self._builds, coms, moving, where, coms.reshape(-1))
        else:
            _, coms, moving, where, flat = self._ref_com_rows
            states = self._pb.getLinkStates(self.robot, moving, computeForwardKinematics=1)
            flat[where] = np.fromiter(chain.from_iterable(map(_COM_OF, states)), np.float64,
                                      where.size)
        return self._masses.dot(self._ref_com_rows[1]) / self.total_mass

    def _read(self, want: "_Groups") -> Readings:
        """:meth:`read` of the key families ``want`` names (a reader makes its own once)."""
        self._check_open()
        c, out = self._pb, {}
        if want.joints:
            states = c.getJointStates(self.robot, self._rev_idx)
            measured = {n: st for n, st in zip(self._revolute, states)}
            for n in self._facts:
                st = measured.get(n)
                out[f"sense/{n}"] = float(st[0]) if st else self._q0[n]
                out[f"sense/{n}/velocity"] = float(st[1]) if st else 0.0
        out["sense/time"] = self.time
        if want.com:
            out["sense/com"] = self._com()
        if want.imu:
            pos, rot = self.torso_pose()
            roll = math.atan2(rot[2, 1], rot[2, 2])
            pitch = -math.asin(max(-1.0, min(1.0, rot[2, 0])))
            yaw = math.atan2(rot[1, 0], rot[0, 0])
            gyro = rot.T @ np.array(c.getBaseVelocity(self.robot)[1])
            accel = rot.T @ (self._acc + np.array([0.0, 0.0, GRAVITY]))
            for key, vec in (("angle", np.array([roll, pitch, yaw])), ("accel", accel),
                             ("gyro", gyro)):
                out[f"sense/imu/{key}"] = vec
                for axis, v in zip("xyz", vec):
                    out[f"sense/imu/{key}/{axis}"] = float(v)
        if want.fsr:
            for foot in ("LFoot", "RFoot"):
                cells = self._fsr(foot)
                out[f"sense/fsr/{foot}"] = cells
                out[f"sense/fsr/{foot}/total"] = float(cells.sum())
                for cell, v in zip(FSR_CELLS, cells):
                    out[f"sense/fsr/{foot}/{cell}"] = float(v)
        out["sense/fall"] = 1.0 if self._fallen else 0.0
        if want.hands or want.vision:  # only the links wanted: the query costs per link
            links = c.getLinkStates(self.robot, [self._hands["L"], self._hands["R"], self._head]
                                    if want.vision else [self._hands["L"], self._hands["R"]],
                                    computeForwardKinematics=1)
            objects = {"LHand": np.array(links[0][4]), "RHand": np.array(links[1][4])}
            out["sense/hand/L"], out["sense/hand/R"] = objects["LHand"], objects["RHand"]
            if want.vision:
                for name, bid in self.scene.balls.items():
                    objects[name] = np.array(c.getBasePositionAndOrientation(bid)[0])
                out.update(self.vision(objects, links[2]))
                if self.vision_mode == "render":
                    out.update(self.salient_from_image(self.camera_image(160, 120)))
        return out

    def _compile_reader(self, canon: Sequence[str], again: Callable[[], list[Value]]
                        ) -> Callable[[], list[Value]]:
        """The reader's function for the current world (robot id and joint indices baked in):
        while the body is open and that world stands, one call reads; else ``again()``."""
        rid, pb = self.robot, self._pb
        revolute = set(self._revolute)
        plan: list[tuple[str, Any, int]] = []  # (kind, joint index / constant / key, column)
        wanted: list[int] = []  # PyBullet indices of the revolute joints read, in query order
        slow: list[str] = []  # keys left to read(): IMU, FSRs, hands, vision
        for key in canon:
            name = key[len("sense/"):] if key.startswith("sense/") else ""
            col = 0  # getJointState's column: 0 angle, 1 velocity
            if name.endswith("/velocity"):
                name, col = name[:-len("/velocity")], 1
            if key in ("sense/time", "sense/fall"):
                plan.append((key, None, 0))
            elif name in revolute:
                j = self._joint_index[name]
                if j not in wanted:
                    wanted.append(j)
                plan.append(("joint", wanted.index(j), col))
            elif name in self._facts:  # a leg joint made rigid in fixed mode: read's constants
                plan.append(("const", self._q0[name] if col == 0 else 0.0, 0))
            elif key == "sense/com":  # read's own function, without read's dict around it
                plan.append(("com", None, 0))
            else:
                slow.append(key)
                plan.append(("slow", key, 0))
        # One joint: getJointState's own tuple; several: getJointStates' tuple of tuples. The
        # reading is one list display, generated from the plan (the interpreter calls it every
        # tick): each key is the same expression `read` uses, so the values are bitwise equal.
        single = len(wanted) == 1
        items: list[str] = []
        consts: dict[str, Any] = {}
        for kind, what, col in plan:
            if kind == "sense/time":
                items.append("body._ticks * TICK")  # == self.time
            elif kind == "sense/fall":
                items.append("(1.0 if body._fallen else 0.0)")
            elif kind == "joint":
                items.append(f"s[{col}]" if single else f"s[{what}][{col}]")
            elif kind == "com":
                items.append("com()")
            elif kind == "const":
                consts[f"c{len(consts)}"] = what
                items.append(f"c{len(consts) - 1}")
            else:
                items.append(f"r[{what!r}]")
        lines = ["def run():", "    if body._closed or body._builds != WORLD:",
                 "        return again()"]
        if wanted:
            lines.append("    s = query(rid, arg)")
        if slow:
            lines.append("    r = read(slow)")
        lines.append("    return [" + ", ".join(items) + "]")
        ns: dict[str, Any] = {"__builtins__": {}, "body": self, "TICK": TICK, "rid": rid,
                              "query": pb.getJointState if single else pb.getJointStates,
                              "arg": wanted[0] if single else wanted, "read": self._read,
                              "slow": _Groups(slow), "com": self._com, "WORLD": self._builds,
                              "again": again, **consts}
        exec(compile("\n".join(lines) + "\n", "<molc nao reader>", "exec"), ns)
        run: Callable[[], list[Value]] = ns["run"]
        run.world = self._builds  # type: ignore[attr-defined]
        return run

    def vision(self, objects: Mapping[str, np.ndarray] | None = None, head_state: Any = None) -> Readings:
        """``vision/*`` keys by projecting object centres through the top camera (fast path)."""
        objects = self.object_positions() if objects is None else objects
        cam_pos, cam_rot = self.camera_pose(head_state)
        names = [n for n in ("red_ball", "blue_ball", "green_ball", "LHand", "RHand") if n in objects]
        projected = dict(zip(names, _project_many(cam_pos, cam_rot, np.array([objects[n] for n in names]))))
        out: Readings = {}
        best: tuple[float, str] | None = None
        for name in ("red_ball", "blue_ball", "green_ball", "LHand", "RHand"):
            uv, vis = projected.get(name, (np.zeros(2), False))
            out[f"vision/{name}"] = uv
            out[f"vision/{name}/visible"] = 1.0 if vis else 0.0
            if vis and name in BALL_COLOURS:
                d = float(uv @ uv)
                if best is None or d < best[0]:
                    best = (d, name)
        out["vision/salient"] = np.array(out[f"vision/{best[1]}"]) if best else np.zeros(2)
        out["vision/salient/visible"] = 1.0 if best else 0.0
        return out
