"""The NAO H25 V5 in PyBullet: the project's main body.

Configuration, chosen for speed and stated (DESIGN.md "What physics costs"):

* one control tick = 10 ms (NAO's DCM cycle) = ``substeps`` calls of ``stepSimulation`` with
  ``fixedTimeStep`` = 10 ms / ``substeps`` (default: 1 in ``mode="fixed"``, i.e. 100 Hz; 2 in ``mode="free"``,
  i.e. 200 Hz: at 100 Hz the free robot does not hold its stance), ``solver_iterations`` = 10 (PyBullet's default 50
  costs ~2x for no visible gain here);
* ``mode="fixed"``: torso fixed in the air (soles 1 cm above the plane) in front of the table, the 12 leg joints are *fixed*
  joints in the URDF (14 DoF: head + arms), so stepping is cheap; ``mode="free"``: 26 revolute
  joints, standing on a plane;
* every revolute joint is under ``POSITION_CONTROL`` with ``maxVelocity`` = its URDF velocity
  and ``force`` = its URDF effort, passed explicitly (PyBullet does not enforce URDF limits,
  nao_facts §7); position control replaces PyBullet's default velocity motor on every joint, so
  none is left running. ``RHipYawPitch`` gets the same target as ``LHipYawPitch`` (one physical
  motor, nao_facts §1; PyBullet ignores ``<mimic>``, §7) — commanded identically rather than by
  a gear constraint, which would be a velocity-level constraint needing drift correction;
* no self-collision (the primitive shell overlaps at the joints; the robot collides with the
  plane, table, balls and obstacle); the soles' contact is compliant and its friction anchored
  (``SOLE_STIFFNESS``), so the free stance comes to rest instead of rocking;
* a robot nothing moves stands still: the world is run to rest at its start pose when built
  (``SETTLE_TICKS``: 0.5 s fixed, 5 s free) and that is the state every trial starts from;
* deterministic: the world is built once (with ``deterministicOverlappingPairs``), settled, and
  its state saved; ``reset(seed)`` restores it (PyBullet ``restoreState``, well under 1 ms where
  a rebuild costs ~10 ms fixed, ~0.3 s free with its settling), applies the start pose's motor targets again (motor settings are not
  part of a saved state) and puts the balls where ``seed`` jitters them (``ball_jitter``): the
  same run as in a freshly built world, bit for bit (tested).

Sensor conventions (keys from :func:`nao_body_spec`):

* ``sense/imu/angle`` = (roll, pitch, yaw) of the torso frame (PyBullet Euler, Z-Y-X), AngleY > 0
  when leaning forward; ``sense/imu/gyro`` = torso angular velocity in the torso frame;
  ``sense/imu/accel`` = specific force (acceleration minus gravity) at the accelerometer (nao_facts
  §5 position) in the torso frame, finite-differenced over a tick: **+9.81 on z when upright and
  still** (the convention of the ROS ``nao_lola`` message text; the sign on the real robot is not
  settled by our sources, nao_facts §5);
* ``sense/fsr/<Foot>`` = normal contact force on the foot ÷ 9.81 (kg, as ALMemory), each contact
  shared bilinearly between the four cells (FSR positions from nao_facts §5);
* ``sense/hand/{L,R}`` = world position of the ``l_gripper``/``r_gripper`` frame;
  ``sense/com`` = mass-weighted mean of the link CoMs (world);
* ``sense/fall`` = 1 (latched until reset) in free mode once the torso tilts more than 45° or the
  torso frame drops below 0.18 m; always 0 in fixed mode;
* ``vision/<obj>`` = pinhole projection of the object's centre through CameraTop (nao_facts §4
  pose, 60.9° x 47.6° FOV), x right / y up in [-1, 1]; (0, 0) and ``visible`` 0 when outside
  the field of view (no occlusion test on this fast path). ``vision/salient`` = the visible
  ball nearest the image centre. :meth:`NaoBody.camera_image` renders the real picture and
  :func:`salient_from_image` recovers the balls from it by colour.
"""
from __future__ import annotations

import contextlib
import functools
import math
import os
import struct
import sys
import tempfile
from itertools import chain
from operator import itemgetter
from typing import Any, Callable, Collection, Iterator, Mapping, Sequence

import numpy as np

from .nao_spec import FSR_CELLS, nao_body_spec
from .nao_urdf import frame_offset, merged_inertials, nao_urdf
from .protocol import Readings, Value, resolve_commands, sensor_keys
from .scene import BALL_COLOURS, BALL_RADIUS, BALL_XY, TABLE_TOP_Z, Scene, build_scene
from .vision import HFOV_DEG, VFOV_DEG, project_many, projection_matrix, salient_from_image

GRAVITY = 9.81
TICK = 0.01  # NAO DCM cycle (nao_facts / DESIGN.md "Time")
#: Torso height when the soles touch the plane at the zero pose: l_sole is at z -0.33301 in the
#: torso frame (nao_facts §5.1, derived FK); 0.5 mm clearance.
STAND_HEIGHT = 0.33301 + 0.0005
#: FSR cell positions (x, y) in the ankle frame, nao_facts §5 (doc 1-14 "FSRs"), order FSR_CELLS.
FSR_XY = {
    "LFoot": ((0.07025, 0.0299), (0.07025, -0.0231), (-0.03025, 0.0299), (-0.02965, -0.0191)),
    "RFoot": ((0.07025, 0.0231), (0.07025, -0.0299), (-0.03025, 0.0191), (-0.02965, -0.0299)),
}
ACCEL_XYZ = (-0.008, 0.00606, 0.027)  # accelerometer in the torso frame, nao_facts §5
FALL_TILT = math.radians(45.0)
FALL_HEIGHT = 0.18
_COM_OF = itemgetter(0)  # a link state's first field: its centre of mass, world frame
#: The soles' contact (the NAO's rubber pads): compliant rather than rigid, and anchored
#: friction. Rigid soles with sliding friction under 10 solver iterations leave the two-footed
#: stance (a closed loop through the floor) rocking by ~0.1 rad for ever, so a robot that is
#: commanded nothing scored 0.4 m of CoM path in 10 s; compliant, anchored soles come to rest.
#: 3e4 N/m (critical damping of the 5.3 kg robot ~800 N s/m, this is ~0.4 of it) sinks each
#: of the ~7 contact points ~0.25 mm under the robot's weight.
SOLE_STIFFNESS = 3.0e4
SOLE_DAMPING = 3.0e2
#: Control ticks the world runs, at its start pose, before its state is saved as the reset
#: state: every trial then starts from rest. The free stance's slowest mode (a lean on the
#: soles) takes ~5 s to die out below 1e-4 m of CoM path per 10 s trial; the held arms of the
#: fixed torso sag once under gravity, within 0.5 s (measured, ``tests/test_nao_settle.py``).
SETTLE_TICKS = {"fixed": 50, "free": 500}
#: How far inside its limits a joint's servo is aimed (rad): below what the NAO's 12-bit joint
#: encoders resolve (0.1 deg = 1.7e-3 rad), so a command at a limit still reads as the limit.
LIMIT_MARGIN = 1.0e-3


#: The keys of the families a read computes together, in the order their functions give them.
_IMU_KEYS = tuple(k for v in ("angle", "accel", "gyro")
                  for k in (f"sense/imu/{v}", *(f"sense/imu/{v}/{a}" for a in "xyz")))
_FEET = ("LFoot", "RFoot")
_FSR_KEYS = tuple(k for foot in _FEET for k in (f"sense/fsr/{foot}", f"sense/fsr/{foot}/total",
                                                *(f"sense/fsr/{foot}/{c}" for c in FSR_CELLS)))
_SEEN = ("red_ball", "blue_ball", "green_ball", "LHand", "RHand")  # what vision/* projects
_VISION_KEYS = (*(k for n in _SEEN for k in (f"vision/{n}", f"vision/{n}/visible")),
                "vision/salient", "vision/salient/visible")
_UP_G = np.array([0.0, 0.0, GRAVITY])  # the accelerometer's reading of gravity (world)
#: the bytes of PyBullet's answers a kept value was computed from: equal floats are not
#: enough (0.0 == -0.0), equal bytes are
_PACK_BASE = struct.Struct("10d").pack  # base position, orientation, angular velocity
_PACK_LINK = struct.Struct("7d").pack  # a link frame's position and orientation


def _fresh(imu: list[Value]) -> list[Value]:
    """The IMU values with their three arrays copied (a reading's arrays are its own)."""
    out = list(imu)
    out[0], out[4], out[8] = out[0].copy(), out[4].copy(), out[8].copy()
    return out


@contextlib.contextmanager
def _c_stdout_silenced() -> Iterator[None]:
    """Send file descriptor 1 to /dev/null for the duration (C-level prints included)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # no real stdout (captured, closed)
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


class _Bound:
    """PyBullet functions bound to one client id, resolved once (``BulletClient.__getattr__``
    builds a new partial on every call, a measurable share of a tick)."""

    def __init__(self, pybullet: Any, client_id: int) -> None:
        self._pb, self._cid = pybullet, client_id

    def __getattr__(self, name: str) -> Any:
        fn = functools.partial(getattr(self._pb, name), physicsClientId=self._cid)
        setattr(self, name, fn)
        return fn


class NaoBody:
    """NAO H25 V5 in PyBullet behind the :class:`~molc.interpreter.bodies.protocol.Body` protocol.

    Options: ``mode`` ("fixed" | "free"), ``gui`` (open the PyBullet GUI; needs a display),
    ``scene`` ("table" | "none"), ``obstacle`` (a bar that stops the left forearm part-way through
    LElbowRoll's range), ``substeps``, ``solver_iterations``, ``ball_jitter`` (m, seeded),
    ``position_gain`` (PyBullet's servo gain; 0.3 holds the free-standing robot upright where
    the default 0.1 lets it sag ~0.13 rad onto its toes), ``seed`` (for the first reset),
    ``vision`` ("projection": object centres projected through the top camera, fast;
    "render": the balls found by colour in a rendered 160 x 120 top-camera image (NAOqi's
    kQQVGA), realistic: occlusion and the image's pixels count; the hands stay projected),
    ``balls`` ("loose": 50 g balls a touch can push away; "fixed": balls mounted in place, a
    reaching target that stays put), ``start_pose`` (joint -> angle at reset, clipped to the
    limits; the others start at the zero pose).
    """

    def __init__(self, mode: str = "fixed", gui: bool = False, scene: str = "table",
                 obstacle: bool = False, substeps: int | None = None, solver_iterations: int = 10,
                 ball_jitter: float = 0.01, position_gain: float = 0.3, seed: int = 0,
                 vision: str = "projection", balls: str = "loose",
                 start_pose: Mapping[str, float] | None = None) -> None:
        if mode not in ("fixed", "free"):
            raise ValueError(f"NAO mode must be 'fixed' or 'free', got {mode!r}")
        if scene not in ("table", "none"):
            raise ValueError(f"NAO scene must be 'table' or 'none', got {scene!r}")
        if vision not in ("projection", "render"):
            raise ValueError(f"NAO vision must be 'projection' or 'render', got {vision!r}")
        self.vision_mode = vision
        if balls not in ("loose", "fixed"):
            raise ValueError(f"NAO balls must be 'loose' or 'fixed', got {balls!r}")
        self.balls = balls
        self.start_pose = dict(start_pose or {})
        if substeps is None:
            substeps = 1 if mode == "fixed" else 2
        if substeps < 1 or solver_iterations < 1:
            raise ValueError("substeps and solver_iterations must be >= 1")
        import pybullet  # lazy: importing the bodies package must not load PyBullet
        from pybullet_utils.bullet_client import BulletClient

        if gui and os.name != "nt" and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            raise RuntimeError("NaoBody(gui=True) needs a display (DISPLAY is not set); "
                               "use gui=False for headless runs")
        self._p = pybullet
        with _c_stdout_silenced():  # PyBullet prints "argv[0]=" from C, which breaks --json
            self._client: Any = BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
        self._pb: Any = _Bound(pybullet, self._client._client)
        # The client lives as long as the body (reset rebuilds the world inside it), so the
        # bound stepSimulation can be resolved once.
        self._step_sim: Callable[[], Any] = self._pb.stepSimulation
        self.spec = nao_body_spec()
        self.mode, self.scene_name, self.obstacle = mode, scene, bool(obstacle)
        self.substeps, self.solver_iterations = int(substeps), int(solver_iterations)
        self._substeps = range(self.substeps)
        self._fixed = mode == "fixed"
        self.ball_jitter = float(ball_jitter)
        self.position_gain = float(position_gain)
        self._urdf = nao_urdf(mode=mode, visuals=True)
        self._facts = {j["name"]: j for j in nao_spec_joints()}
        unknown = sorted(set(self.start_pose) - set(self._facts))
        if unknown:
            raise ValueError(f"start_pose names no NAO joint: {', '.join(unknown)}")
        self._cam_link, self._cam_T = frame_offset("CameraTop_frame")
        self._closed = False
        self._builds = 0  # worlds built so far: readers re-resolve body and joint ids on change
        self._saved: int | None = None  # the saved state of the world as built, see reset
        #: the centre of mass of the current world: (build, links, function); see _com_plan
        self._com_rows: tuple[int, list[int], Callable[[Sequence[Any]], np.ndarray]] | None = None
        #: fixed mode's IMU values and the bytes of what they were computed from (see _imu)
        self._imu_kept: tuple[tuple[int, bytes, bytes], list[Value]] | None = None
        #: the camera pose and the bytes of the head's link state it is of (see _camera)
        self._camera_kept: tuple[bytes, np.ndarray, np.ndarray] | None = None
        #: joint -> the target its position motor holds in this world (see _apply)
        self._applied: dict[str, float] = {}
        #: the readers made, by their canonical keys (see reader)
        self._readers: dict[tuple[str, ...], Callable[[], list[Value]]] = {}
        self.reset(seed)

    # -- world construction -------------------------------------------------------------------
    def _build(self) -> None:
        """Build robot and scene from scratch, the balls at their nominal places."""
        c, p = self._pb, self._p
        self._builds += 1
        self._applied = {}  # a new world: its motors are set below
        c.resetSimulation()
        c.setGravity(0.0, 0.0, -GRAVITY)
        # Substeps are explicit stepSimulation calls: with PyBullet's numSubSteps the reported
        # contact forces come out divided by the substep count (measured), which breaks the FSRs.
        c.setPhysicsEngineParameter(fixedTimeStep=TICK / self.substeps,
                                    numSolverIterations=self.solver_iterations,
                                    deterministicOverlappingPairs=1)
        fixed = self.mode == "fixed"
        self._torso0 = np.array([0.0, 0.0, STAND_HEIGHT + (0.01 if fixed else 0.0)])
        with tempfile.TemporaryDirectory(prefix="molc_nao_") as tmp:
            path = os.path.join(tmp, "nao.urdf")
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(self._urdf)
            self.robot = c.loadURDF(path, self._torso0.tolist(), [0, 0, 0, 1], useFixedBase=fixed,
                                    flags=p.URDF_USE_INERTIA_FROM_FILE)
        rid = self.robot
        self._joint_index: dict[str, int] = {}
        self._link_index: dict[str, int] = {}
        self._revolute: list[str] = []
        for i in range(c.getNumJoints(rid)):
            info = c.getJointInfo(rid, i)
            name, jtype, link = info[1].decode(), info[2], info[12].decode()
            self._joint_index[name] = i
            self._link_index[link] = i
            if jtype == p.JOINT_REVOLUTE:
                self._revolute.append(name)
        self._rev_idx = [self._joint_index[n] for n in self._revolute]
        for sole in ("l_ankle", "r_ankle"):
            c.changeDynamics(rid, self._link_index[sole], contactStiffness=SOLE_STIFFNESS,
                             contactDamping=SOLE_DAMPING, frictionAnchor=1)
        n_links = c.getNumJoints(rid)
        inertials = merged_inertials()  # URDF masses: a fixed base reports mass 0 in PyBullet
        self._masses = np.array([inertials["torso"][0]] + [inertials[c.getJointInfo(rid, i)[12].decode()][0]
                                                          for i in range(n_links)])
        self.total_mass = float(self._masses.sum())
        base_info = c.getDynamicsInfo(rid, -1)
        # The base pose PyBullet reports is its inertial frame; precompute the torso link frame
        # and the accelerometer point relative to it.
        inv_p, inv_o = c.invertTransform(base_info[3], base_info[4])
        self._base_inv = (inv_p, inv_o)
        r_inv = np.array(c.getMatrixFromQuaternion(inv_o)).reshape(3, 3)
        self._inv_p, self._r_inv = np.array(inv_p), r_inv
        self._acc_in = np.array(inv_p) + r_inv @ np.array(ACCEL_XYZ)
        # Start pose: the zero pose clipped to the limits (ElbowRoll excludes 0, nao_facts §7).
        self._q0 = {n: float(np.clip(self.start_pose.get(n, 0.0), self._facts[n]["lower"],
                                     self._facts[n]["upper"])) for n in self._facts}
        for n in self._revolute:
            c.resetJointState(rid, self._joint_index[n], self._q0[n], 0.0)
        self._targets: dict[str, float] = {f"motor/{n}": self._q0[n] for n in self.spec.joints}
        for n in self._revolute:
            self._apply(n, self._q0[n])
        self.scene: Scene = build_scene(c, self._torso0, table=self.scene_name == "table",
                                        obstacle=self.obstacle, rng=np.random.default_rng(0),
                                        jitter=0.0,
                                        fixed_balls=self.balls == "fixed")
        self._ankles = {"LFoot": self._link_index["l_ankle"], "RFoot": self._link_index["r_ankle"]}
        self._hands = {"L": self._link_index["l_gripper"], "R": self._link_index["r_gripper"]}
        self._head = self._link_index[self._cam_link]
        self._all_links = list(range(n_links))
        self._balls_seen = [(n, self.scene.balls[n]) for n in _SEEN if n in self.scene.balls]
        for _ in range(SETTLE_TICKS[self.mode] * self.substeps):  # to rest, see SETTLE_TICKS
            self._step_sim()

    def rebuild(self, seed: int) -> Readings:
        """Build the world from scratch, save it, and reset: for a world changed in a way a
        restore does not undo (bodies added through the client). Readers follow the new ids."""
        self._check_open()
        self._saved = None
        return self.reset(seed)

    def _restore(self, rng: np.random.Generator) -> None:
        """The saved world, its start pose's targets, and the balls jittered by ``rng`` (drawn
        as a build at jittered places would: per ball in colour order, dx then dy)."""
        c = self._pb
        c.restoreState(self._saved)
        self._targets = {f"motor/{n}": self._q0[n] for n in self.spec.joints}
        for n in self._revolute:
            self._apply(n, self._q0[n])
        x0, y0, z0 = (float(v) for v in self._torso0)
        jitter = self.ball_jitter
        for name in BALL_COLOURS:
            bid = self.scene.balls.get(name)
            if bid is None:
                continue
            bx, by = BALL_XY[name]
            dx, dy = rng.uniform(-jitter, jitter, 2) if jitter > 0 else (0.0, 0.0)
            c.resetBasePositionAndOrientation(
                bid, [x0 + bx + dx, y0 + by + dy, z0 + TABLE_TOP_Z + BALL_RADIUS], [0, 0, 0, 1])

    def _apply(self, joint: str, target: float) -> None:
        f = self._facts[joint]
        # A servo aimed exactly at a limit fights PyBullet's limit constraint and chatters
        # (measured: 0.4 rad of ElbowRoll path in 10 s with the arm raised, free mode); aimed
        # LIMIT_MARGIN inside, it rests.
        target = min(max(target, f["lower"] + LIMIT_MARGIN), f["upper"] - LIMIT_MARGIN)
        # A motor already holding this target is left alone: setting it again changes nothing
        # (restoreState restores positions and velocities, not motors), and a trial's reset
        # then sets only the few motors the trial moved, not all of them (~3.5 µs a call).
        if self._applied.get(joint) == target:
            return
        self._applied[joint] = target
        self._pb.setJointMotorControl2(
            self.robot, self._joint_index[joint], self._p.POSITION_CONTROL, targetPosition=target,
            maxVelocity=float(f["velocity"]), force=float(f["effort"]), positionGain=self.position_gain)

    # -- protocol -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._ticks * TICK

    @property
    def commands(self) -> Mapping[str, float]:
        return dict(self._targets)

    def reset(self, seed: int) -> Readings:
        """Back to the world as built (restored, see the module doc); ``seed`` jitters the ball
        positions. Returns the first readings."""
        self._check_open()
        if self._saved is None:
            self._build()
            self._saved = self._pb.saveState()
        self._restore(np.random.default_rng(seed))
        self._ticks = 0
        self._fallen = False
        self._push_force, self._push_ticks = np.zeros(3), 0
        self._acc_v = self._accel_point_velocity()[0]
        self._acc = np.zeros(3)
        return self.read()

    def write(self, commands: Mapping[str, float]) -> None:
        """Set joint targets (clipped to the JSON limits); unknown keys raise ``ValueError``.

        ``motor/LHipYawPitch`` drives both hip yaw-pitch joints. In fixed mode leg commands are
        recorded in :attr:`commands` but have no effect (the legs are rigid).
        """
        self._check_open()
        for key, value in resolve_commands(self.spec, commands).items():
            if self._targets.get(key) == value:
                continue
            self._targets[key] = value
            joint = key[len("motor/"):]
            if joint in self._joint_index and joint in self._revolute:
                self._apply(joint, value)
                if joint == "LHipYawPitch" and "RHipYawPitch" in self._revolute:
                    self._apply("RHipYawPitch", value)

    def step(self) -> None:
        """One 10 ms control tick (``substeps`` physics steps), then the IMU and fall bookkeeping.

        The interpreter calls this every tick, so the common case (no push pending) is only the
        bare ``stepSimulation`` calls plus a counter: a fixed-torso tick costs ~70 µs of physics.
        """
        if self._closed:
            self._check_open()
        if self._push_ticks > 0:
            self._step_pushed()
        else:
            step_sim = self._step_sim
            for _ in self._substeps:
                step_sim()
        self._ticks += 1
        if self._fixed:
            return  # the torso does not move: accel = gravity, never falls
        v, r_in, bpos = self._accel_point_velocity()
        self._acc = (v - self._acc_v) / TICK
        self._acc_v = v
        if not self._fallen:
            up_z = float(r_in[2] @ self._r_inv[:, 2])  # torso z axis, world z component
            height = bpos[2] + float(r_in[2] @ self._inv_p)
            if up_z < math.cos(FALL_TILT) or height < FALL_HEIGHT:
                self._fallen = True

    def _step_pushed(self) -> None:
        """The physics steps of a tick with a push pending: the force before every substep."""
        pb = self._pb
        for _ in self._substeps:
            pos, _ = self.torso_pose()
            pb.applyExternalForce(self.robot, -1, self._push_force.tolist(), pos.tolist(),
                                  self._p.WORLD_FRAME)
            self._step_sim()
        self._push_ticks -= 1

    def push(self, force: tuple[float, float, float], ticks: int = 1) -> None:
        """Apply a world-frame force (N) at the torso origin during the next ``ticks`` ticks.

        For perturbation experiments (and the fall test); deterministic like everything else.
        """
        self._push_force = np.asarray(force, dtype=float).reshape(3)
        self._push_ticks = max(0, int(ticks))

    def close(self) -> None:
        """Disconnect the physics client; idempotent."""
        if not self._closed:
            self._closed = True
            try:
                self._client.disconnect()
            except self._p.error:
                pass

    def __enter__(self) -> "NaoBody":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- sensing ------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("this NaoBody is closed")

    def pose(self) -> dict[str, Any]:
        """The whole pose, for a trace that replays a trial: every joint's angle (rad, the
        26 joints of the spec's order; a rigid leg of fixed mode at its start angle) and, free
        standing, the base as PyBullet holds it (position x, y, z in m and orientation
        quaternion x, y, z, w: ``resetBasePositionAndOrientation`` takes them back). Reads
        only; no noise, no side effect."""
        self._check_open()
        c = self._pb
        measured = dict(zip(self._revolute, (st[0] for st in c.getJointStates(
            self.robot, self._rev_idx))))
        joints = {n: float(measured.get(n, self._q0[n])) for n in self._facts}
        base = None
        if self.mode != "fixed":
            pos, orn = c.getBasePositionAndOrientation(self.robot)
            base = [float(v) for v in (*pos, *orn)]
        return {"joints": joints, "base": base}

    def torso_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and 3x3 rotation of the torso (URDF link) frame."""
        c = self._pb
        bpos, born = c.getBasePositionAndOrientation(self.robot)
        r_in = np.array(c.getMatrixFromQuaternion(born)).reshape(3, 3)
        return np.array(bpos) + r_in @ self._inv_p, r_in @ self._r_inv

    def _accel_point_velocity(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World velocity of the accelerometer point, base rotation, base (CoM) position."""
        c = self._pb
        bpos, born = c.getBasePositionAndOrientation(self.robot)
        (vx, vy, vz), (wx, wy, wz) = c.getBaseVelocity(self.robot)
        r_in = np.array(c.getMatrixFromQuaternion(born)).reshape(3, 3)
        rx, ry, rz = r_in @ self._acc_in
        v = np.array([vx + wy * rz - wz * ry, vy + wz * rx - wx * rz, vz + wx * ry - wy * rx])
        return v, r_in, bpos

    def link_frame(self, link: str) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation of a URDF link frame (``torso`` or any actuated child)."""
        if link == "torso":
            return self.torso_pose()
        st = self._pb.getLinkState(self.robot, self._link_index[link], computeForwardKinematics=1)
        return np.array(st[4]), np.array(self._pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)

    def camera_pose(self, head_state: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """CameraTop world position and rotation (columns: forward x, left y, up z)."""
        if head_state is None:
            pos, rot = self.link_frame(self._cam_link)
        else:
            pos = np.array(head_state[4])
            rot = np.array(self._pb.getMatrixFromQuaternion(head_state[5])).reshape(3, 3)
        return pos + rot @ self._cam_T[:3, 3], rot @ self._cam_T[:3, :3]

    def object_positions(self) -> dict[str, np.ndarray]:
        """World positions of the vision objects that exist (balls of the scene and both hands)."""
        c = self._pb
        out = {name: np.array(c.getBasePositionAndOrientation(bid)[0]) for name, bid in self.scene.balls.items()}
        for hand, idx in self._hands.items():
            out[f"{hand}Hand"] = np.array(c.getLinkState(self.robot, idx, computeForwardKinematics=1)[4])
        return out

    def _fsr(self, foot: str, contacts: Sequence[Any], ankle: Any = None) -> list[Value]:
        """One foot's FSR values (its part of ``_FSR_KEYS``: the cells, their total, each cell)
        from its ``contacts``; ``ankle``: its link state when a shared query has it. The cells
        accumulate in Python floats: each is the sum, contact by contact, of the same IEEE
        products the array expression ``cells += f * [s t, ...]`` made (elementwise ops round
        alike); the frame change stays NumPy's (a matrix-vector product by hand can differ in
        the last bit)."""
        if not contacts:  # the sum of four +0.0 is +0.0
            return [np.zeros(4), 0.0, 0.0, 0.0, 0.0, 0.0]
        c = self._pb
        st = ankle or c.getLinkState(self.robot, self._ankles[foot], computeForwardKinematics=1)
        pos, rot = np.array(st[4]), np.array(c.getMatrixFromQuaternion(st[5])).reshape(3, 3)
        rt = rot.T
        (xf, yl), (_, yr), (xr, _), _ = FSR_XY[foot]
        fl = fr = rl = rr = 0.0
        for cp in contacts:
            x, y, _ = (rt @ (np.array(cp[5]) - pos)).tolist()
            s = min(max((x - xr) / (xf - xr), 0.0), 1.0)
            t = min(max((y - yr) / (yl - yr), 0.0), 1.0)
            f = cp[9] / GRAVITY
            fl += f * (s * t)
            fr += f * (s * (1 - t))
            rl += f * ((1 - s) * t)
            rr += f * ((1 - s) * (1 - t))
        cells = np.array([fl, fr, rl, rr])
        return [cells, float(cells.sum()), fl, fr, rl, rr]

    def _fsr_values(self, states: Sequence[Any] | None = None,
                    ankles: tuple[int, int] | None = None) -> list[Value]:
        """The FSR keys' values (``_FSR_KEYS`` order); ``ankles``: where the feet's link states
        are in ``states``, a query made for other keys. Each foot's contacts are a query of
        their own: one query of all the robot's would build the tuples of every other contact
        too (the arm on the obstacle, a fallen robot's), which costs more than it saves."""
        query, rid = self._pb.getContactPoints, self.robot
        left, right = self._ankles["LFoot"], self._ankles["RFoot"]
        return self._fsr("LFoot", query(bodyA=rid, linkIndexA=left),
                         states[ankles[0]] if ankles else None) + \
            self._fsr("RFoot", query(bodyA=rid, linkIndexA=right),
                      states[ankles[1]] if ankles else None)

    def _imu(self) -> list[Value]:
        """The IMU keys' values (``_IMU_KEYS`` order). They depend only on the base's pose and
        spin and the last tick's acceleration: in fixed mode (a base that never moves) they are
        kept and given again while those inputs are the same bytes (fresh arrays each time)."""
        c, rid = self._pb, self.robot
        bpos, born = c.getBasePositionAndOrientation(rid)
        spin = c.getBaseVelocity(rid)[1]
        if self._fixed:
            key = (self._builds, _PACK_BASE(*bpos, *born, *spin), self._acc.tobytes())
            kept = self._imu_kept
            if kept is not None and kept[0] == key:
                return _fresh(kept[1])
        rot = np.array(c.getMatrixFromQuaternion(born)).reshape(3, 3) @ self._r_inv  # torso_pose's
        (r00, _, _), (r10, _, _), (r20, r21, r22) = rot.tolist()
        roll = math.atan2(r21, r22)
        pitch = -math.asin(max(-1.0, min(1.0, r20)))
        yaw = math.atan2(r10, r00)
        accel = rot.T @ (self._acc + _UP_G)
        gyro = rot.T @ np.array(spin)
        out = [np.array([roll, pitch, yaw]), roll, pitch, yaw,
               accel, *accel.tolist(), gyro, *gyro.tolist()]
        if self._fixed:
            self._imu_kept = (key, _fresh(out))
        return out

    def _com_plan(self) -> tuple[int, list[int], Callable[[Sequence[Any]], np.ndarray]]:
        """This world's centre of mass: (build, the links read per tick, the function of their
        states). In fixed mode the base and the links that only fixed joints tie to it never
        move, so their rows are read once per world built and only the links below a revolute
        joint are asked for (the query's cost grows with the links it reports). The rows go
        into the same array a full query fills, so the value is bitwise the one of a full
        query (tested)."""
        if self._com_rows is None or self._com_rows[0] != self._builds:
            links = [i for i in self._all_links if self._moves(i)] if self._fixed \
                else list(self._all_links)
            coms = self._com_array()
            # the moving rows' elements in the flattened array (a view of it): one assignment
            # of the flat coordinates is a third of the cost of assigning the rows' tuples
            where = np.array([3 * (i + 1) + k for i in links for k in range(3)], dtype=np.intp)
            flat, n, total = coms.reshape(-1), where.size, self.total_mass
            dot = self._masses.dot  # matmul's BLAS product without the ufunc's dispatch
            base = None if self._fixed else functools.partial(
                self._pb.getBasePositionAndOrientation, self.robot)

            def com(states: Sequence[Any]) -> np.ndarray:
                if base is not None:
                    flat[:3] = base()[0]
                flat[where] = np.fromiter(chain.from_iterable(map(_COM_OF, states)), np.float64, n)
                return dot(coms) / total
            self._com_rows = (self._builds, links, com)
        return self._com_rows

    def _com(self, states: Sequence[Any] | None = None) -> np.ndarray:
        """``sense/com``: the mass-weighted mean of the base's and every link's CoM, from
        ``states`` (a query that begins with :meth:`_com_plan`'s links) or a query of its own."""
        _, links, com = self._com_plan()
        return com(self._pb.getLinkStates(self.robot, links, computeForwardKinematics=1)
                   if states is None else states)

    def _com_array(self) -> np.ndarray:
        """The CoMs of the base and of every link (world), one row each."""
        c = self._pb
        return np.array([c.getBasePositionAndOrientation(self.robot)[0]] +
                        [s[0] for s in c.getLinkStates(self.robot, self._all_links,
                                                       computeForwardKinematics=1)])

    def _moves(self, link: int) -> bool:
        """Whether a joint that is not fixed lies between ``link`` and the base."""
        c, fixed = self._pb, self._p.JOINT_FIXED
        while link != -1:
            info = c.getJointInfo(self.robot, link)
            if info[2] != fixed:
                return True
            link = info[16]
        return False

    def _links_plan(self, want: "_Groups") -> tuple[list[int], dict[str, int]]:
        """The one ``getLinkStates`` a read of ``want`` makes (this world's link indices) and
        where the hands (``L``, ``R``), the head and the ankles (``LFoot``, ``RFoot``) are in
        its answer: the centre of mass's links first (:meth:`_com`), the hands and the head
        added. A link's state is the same whichever query reports it (the forward kinematics
        of the same joint state, tested). No query when only the FSRs want links: they ask
        for a foot's only when it touches something."""
        links: list[int] = list(self._com_plan()[1]) if want.com else []
        if want.hands or want.vision:
            seen = (self._hands["L"], self._hands["R"]) + ((self._head,) if want.vision else ())
            for link in seen:
                if link not in links:
                    links.append(link)
        where = {name: links.index(i) for name, i in (*self._hands.items(), ("head", self._head),
                                                      *self._ankles.items()) if i in links}
        return links, where

    def read(self, keys: Collection[str] | None = None) -> Readings:
        """Every key of :func:`nao_body_spec` (or, with ``keys``, at least those), from the
        current simulator state. Asking only for what a program reads is the interpreter's fast
        path: joint angles cost one query, the link-state query behind the centre of mass, the
        hands and the camera is paid only when one of those is wanted (and once for them all)."""
        return self._read(_Groups(keys))

    def _read(self, want: "_Groups") -> Readings:
        """:meth:`read` of the key families ``want`` names, from the functions a reader calls."""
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
        links, where = self._links_plan(want)
        states = c.getLinkStates(self.robot, links, computeForwardKinematics=1) if links else ()
        if want.com:
            out["sense/com"] = self._com(states)
        if want.imu:
            out.update(zip(_IMU_KEYS, self._imu()))
        if want.fsr:
            ankles = (where["LFoot"], where["RFoot"]) if "LFoot" in where else None
            out.update(zip(_FSR_KEYS, self._fsr_values(states, ankles)))
        out["sense/fall"] = 1.0 if self._fallen else 0.0
        if want.hands or want.vision:
            out["sense/hand/L"] = np.array(states[where["L"]][4])
            out["sense/hand/R"] = np.array(states[where["R"]][4])
            if want.vision:
                out.update(zip(_VISION_KEYS, self._vision_values(
                    states[where["L"]][4], states[where["R"]][4], states[where["head"]])))
        return out

    def reader(self, keys: Sequence[str]) -> Callable[[], list[Value]]:
        """A function returning the current values of exactly ``keys``, in order, bitwise equal to
        ``[read(keys)[k] for k in keys]`` (aliases resolved; an unknown key raises ``ValueError``
        here, not per call).

        The interpreter reads the same keys every tick, and ``read`` pays ~13 µs for one joint
        (all joint states and a ~50-entry dict): the reader asks PyBullet only for the wanted
        joints (one ``getJointState(s)`` call), ``sense/time`` and ``sense/fall`` cost nothing,
        and each other family (centre of mass, IMU, FSRs, hands, vision) is computed once per
        call by the function ``read`` uses, the links they need in one query. It stays valid
        across ``reset`` (body and joint ids are looked up again after a rebuild) and raises
        like ``read`` once the body is closed.
        """
        canon = tuple(sensor_keys(self.spec, keys))
        made = self._readers.get(canon)  # a reader holds no state: every run shares one
        if made is not None:
            return made
        current: list[Callable[[], list[Value]]] = []  # the function for the latest world

        def again() -> list[Value]:
            """A closed body raises; a rebuilt world gets its function (the first one returned
            keeps coming here, a check more per call, after a rebuild)."""
            self._check_open()
            if current[0].world != self._builds:  # type: ignore[attr-defined]
                current[0] = self._compile_reader(canon, again)
            return current[0]()

        current.append(self._compile_reader(canon, again))
        self._readers[canon] = current[0]
        return current[0]

    def _compile_reader(self, canon: Sequence[str], again: Callable[[], list[Value]]
                        ) -> Callable[[], list[Value]]:
        """The reader's function for the current world (robot id and joint indices baked in):
        while the body is open and that world stands, one call reads; else ``again()``."""
        rid, pb = self.robot, self._pb
        revolute = set(self._revolute)
        plan: list[tuple[str, Any, int]] = []  # (kind, joint index / constant / key, column)
        wanted: list[int] = []  # PyBullet indices of the revolute joints read, in query order
        families = {"imu": _IMU_KEYS, "fsr": _FSR_KEYS, "vision": _VISION_KEYS}
        for key in canon:
            name = key[len("sense/"):] if key.startswith("sense/") else ""
            col = 0  # getJointState's column: 0 angle, 1 velocity
            if name.endswith("/velocity"):
                name, col = name[:-len("/velocity")], 1
            if key in ("sense/time", "sense/fall", "sense/com", "sense/hand/L", "sense/hand/R"):
                plan.append((key, None, 0))
            elif name in revolute:
                j = self._joint_index[name]
                if j not in wanted:
                    wanted.append(j)
                plan.append(("joint", wanted.index(j), col))
            elif name in self._facts:  # a leg joint made rigid in fixed mode: read's constants
                plan.append(("const", self._q0[name] if col == 0 else 0.0, 0))
            else:
                family = next(f for f, ks in families.items() if key in ks)
                plan.append((family, families[family].index(key), 0))
        want = _Groups(canon)
        links, where = self._links_plan(want)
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
            elif kind == "sense/com":
                items.append("m")
            elif kind in ("sense/hand/L", "sense/hand/R"):
                items.append(f"array(L[{where[kind[-1]]}][4])")
            elif kind == "const":
                consts[f"c{len(consts)}"] = what
                items.append(f"c{len(consts) - 1}")
            else:
                items.append(f"{kind[0]}[{what}]")
        lines = ["def run():", "    if body._closed or body._builds != WORLD:",
                 "        return again()"]
        if wanted:
            lines.append("    s = query(rid, arg)")
        if links:
            lines.append("    L = links(rid, LINKS, computeForwardKinematics=1)")
        if want.com:
            lines.append("    m = com(L)")
        if want.imu:
            lines.append("    i = imu()")
        if want.fsr:
            lines.append("    f = fsr(L, ANKLES)" if "LFoot" in where else "    f = fsr()")
        if want.vision:
            lines.append(f"    v = vision(L[{where['L']}][4], L[{where['R']}][4], "
                         f"L[{where['head']}])")
        lines.append("    return [" + ", ".join(items) + "]")
        ns: dict[str, Any] = {"__builtins__": {}, "body": self, "TICK": TICK, "rid": rid,
                              "query": pb.getJointState if single else pb.getJointStates,
                              "arg": wanted[0] if single else wanted, "links": pb.getLinkStates,
                              "LINKS": links, "ANKLES": (where.get("LFoot"), where.get("RFoot")),
                              "com": self._com_plan()[2] if want.com else None,
                              "imu": self._imu, "fsr": self._fsr_values,
                              "vision": self._vision_values, "array": np.array,
                              "WORLD": self._builds, "again": again, **consts}
        exec(compile("\n".join(lines) + "\n", "<molc nao reader>", "exec"), ns)
        run: Callable[[], list[Value]] = ns["run"]
        run.world = self._builds  # type: ignore[attr-defined]
        return run

    def _camera(self, head_state: Any) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`camera_pose` of ``head_state``, kept while the head's link state is the same
        bytes (a still head; nothing outside gets these arrays)."""
        key = _PACK_LINK(*head_state[4], *head_state[5])
        kept = self._camera_kept
        if kept is None or kept[0] != key:
            kept = self._camera_kept = (key, *self.camera_pose(head_state))
        return kept[1], kept[2]

    def _vision_values(self, hand_l: Sequence[float], hand_r: Sequence[float],
                       head_state: Any) -> list[Value]:
        """The vision keys' values (``_VISION_KEYS`` order) as ``read`` has them, for the hands
        at ``hand_l``, ``hand_r`` (world) and the head's link state: the projection, and in
        ``vision="render"`` mode the balls found in the rendered image instead."""
        where = self._pb.getBasePositionAndOrientation
        out = self._projected([(name, where(bid)[0]) for name, bid in self._balls_seen] +
                              [("LHand", hand_l), ("RHand", hand_r)], head_state)
        if self.vision_mode == "render":
            found = self.salient_from_image(self.camera_image(160, 120))
            out = [found.get(k, v) for k, v in zip(_VISION_KEYS, out)]
        return out

    def _projected(self, objects: Sequence[tuple[str, Sequence[float]]], head_state: Any
                   ) -> list[Value]:
        """:meth:`vision`'s values, in ``_VISION_KEYS`` order, of ``objects`` (name, world
        position; those that exist, in ``_SEEN`` order)."""
        cam_pos, cam_rot = self._camera(head_state)
        projected = project_many(cam_pos, cam_rot, np.array([p for _, p in objects]))
        out: list[Value] = []
        best: tuple[float, int] | None = None
        k = 0
        for name in _SEEN:
            if k < len(objects) and objects[k][0] == name:
                uv, vis = projected[k]
                k += 1
            else:
                uv, vis = np.zeros(2), False
            out += (uv, 1.0 if vis else 0.0)
            if vis and name in BALL_COLOURS:  # ndarray.dot: matmul's own ddot for 1-D, no ufunc
                d = float(uv.dot(uv))
                if best is None or d < best[0]:
                    best = (d, len(out) - 2)
        out += (np.array(out[best[1]]), 1.0) if best else (np.zeros(2), 0.0)
        return out

    def vision(self, objects: Mapping[str, np.ndarray] | None = None, head_state: Any = None) -> Readings:
        """``vision/*`` keys by projecting object centres through the top camera (fast path)."""
        objects = self.object_positions() if objects is None else objects
        if head_state is None:
            head_state = self._pb.getLinkState(self.robot, self._head, computeForwardKinematics=1)
        return dict(zip(_VISION_KEYS, self._projected(
            [(n, objects[n]) for n in _SEEN if n in objects], head_state)))

    def camera_image(self, width: int = 320, height: int = 240) -> np.ndarray:
        """RGB image (height x width x 3, uint8) from CameraTop, rendered with TinyRenderer.

        The projection uses the real 60.9° x 47.6° field of view whatever the aspect ratio, so
        pixel positions agree with the ``vision/*`` fast path.
        """
        self._check_open()
        cam_pos, cam_rot = self.camera_pose()
        view = self._pb.computeViewMatrix(cam_pos.tolist(), (cam_pos + cam_rot[:, 0]).tolist(),
                                              cam_rot[:, 2].tolist())
        _, _, rgba, _, _ = self._pb.getCameraImage(
            width, height, viewMatrix=view, projectionMatrix=projection_matrix(),
            shadow=0, renderer=self._p.ER_TINY_RENDERER, flags=self._p.ER_NO_SEGMENTATION_MASK)
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    def salient_from_image(self, rgb: np.ndarray) -> Readings:
        """``vision/*`` ball keys recovered from a rendered image by colour thresholding."""
        return salient_from_image(rgb)


def nao_spec_joints() -> list[dict[str, Any]]:
    """The 26 actuated joints of the facts file (name, limits, velocity, effort...)."""
    from .nao_spec import load_nao_facts

    facts = load_nao_facts()
    names = set(facts["actuated_joint_names_naoqi_order"])
    return [j for j in facts["joints"] if j["name"] in names]


class _Groups:
    """Which families of sensor keys a read must compute (all of them when ``keys`` is None)."""

    __slots__ = ("joints", "com", "imu", "fsr", "hands", "vision")

    def __init__(self, keys: Collection[str] | None) -> None:
        if keys is None:
            self.joints = self.com = self.imu = self.fsr = self.hands = self.vision = True
        else:
            roots = {k.split("/")[1] if k.startswith("sense/") else k.split("/")[0] for k in keys}
            self.com = "com" in roots
            self.imu = "imu" in roots
            self.fsr = "fsr" in roots
            self.hands = "hand" in roots
            self.vision = "vision" in roots
            self.joints = bool(roots - {"com", "imu", "fsr", "hand", "vision", "time", "fall"})


__all__ = ["NaoBody", "HFOV_DEG", "VFOV_DEG", "salient_from_image"]
