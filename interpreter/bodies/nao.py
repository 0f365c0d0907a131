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
        #: fixed mode's CoM rows: (build, the rows array, moving links, where their
        #: coordinates are in the flattened array, that flat view); see _com
        self._com_rows: tuple[int, np.ndarray, list[int], np.ndarray, np.ndarray] | None = None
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
        if self._com_rows is None or self._com_rows[0] != self._builds:
            moving = [i for i in self._all_links if self._moves(i)]
            coms = self._com_array()
            # the moving rows' elements in the flattened array (a view of it): one assignment
            # of the flat coordinates is a third of the cost of assigning the rows' tuples
            where = np.array([3 * (i + 1) + k for i in moving for k in range(3)], dtype=np.intp)
            self._com_rows = (self._builds, coms, moving, where, coms.reshape(-1))
        else:
            _, coms, moving, where, flat = self._com_rows
            states = self._pb.getLinkStates(self.robot, moving, computeForwardKinematics=1)
            flat[where] = np.fromiter(chain.from_iterable(map(_COM_OF, states)), np.float64,
                                      where.size)
        return self._masses.dot(self._com_rows[1]) / self.total_mass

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

    def read(self, keys: Collection[str] | None = None) -> Readings:
        """Every key of :func:`nao_body_spec` (or, with ``keys``, at least those), from the
        current simulator state. Asking only for what a program reads is the interpreter's fast
        path: joint angles cost one query, the link-state query behind the centre of mass, the
        hands and the camera is paid only when one of those is wanted."""
        return self._read(_Groups(keys))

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

    def reader(self, keys: Sequence[str]) -> Callable[[], list[Value]]:
        """A function returning the current values of exactly ``keys``, in order, bitwise equal to
        ``[read(keys)[k] for k in keys]`` (aliases resolved; an unknown key raises ``ValueError``
        here, not per call).

        The interpreter reads the same keys every tick, and ``read`` pays ~13 µs for one joint
        (all joint states and a ~50-entry dict): the reader asks PyBullet only for the wanted
        joints (one ``getJointState(s)`` call), ``sense/time`` and ``sense/fall`` cost nothing,
        ``sense/com`` is read's own function, and every other key (IMU, FSRs, hands, vision) is
        computed by one ``read`` of just those keys per call. It stays valid across ``reset`` (body and joint ids are looked up
        again after a rebuild) and raises like ``read`` once the body is closed.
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
        projected = dict(zip(names, project_many(cam_pos, cam_rot, np.array([objects[n] for n in names]))))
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
