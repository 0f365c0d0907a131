"""Bodies: protocol conformance, the NAO model against its facts, determinism, physics effects."""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from molc.interpreter.bodies import (BODY_NAMES, check_body, export_urdf, get_body_spec, make_body,
                                     nao_body_spec, planar_arm_spec)
from molc.interpreter.bodies.nao_spec import load_nao_facts
from molc.interpreter.bodies.vision import image_to_pixel

FACTS = load_nao_facts()
JOINTS = {j["name"]: j for j in FACTS["joints"]}
NAOQI = FACTS["actuated_joint_names_naoqi_order"]


@pytest.fixture
def nao_fixed():
    body = make_body("nao", mode="fixed")
    yield body
    body.close()


@pytest.fixture
def nao_free():
    body = make_body("nao", mode="free")
    yield body
    body.close()


# -- package boundary ------------------------------------------------------------------------

def test_import_does_not_load_pybullet():
    code = ("import sys, molc.interpreter.bodies as b; b.get_body_spec('nao'); b.make_body('arm');"
            "b.export_urdf('free'); assert 'pybullet' not in sys.modules, 'pybullet imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_specs_and_unknown_names():
    assert get_body_spec("nao") is nao_body_spec()
    assert get_body_spec("arm") is planar_arm_spec()
    assert set(BODY_NAMES) == {"nao", "arm"}
    with pytest.raises(ValueError, match="unknown body"):
        get_body_spec("r2d2")
    with pytest.raises(ValueError, match="unknown body"):
        make_body("r2d2")


# -- conformance -----------------------------------------------------------------------------

@pytest.mark.parametrize("options", [{}, {"obstacle": True}, {"noise": 0.01}])
def test_arm_conforms(options):
    assert check_body(make_body("arm", **options)) == []


@pytest.mark.parametrize("mode", ["fixed", "free"])
def test_nao_conforms(mode):
    assert check_body(make_body("nao", mode=mode, obstacle=True)) == []


def test_checker_reports_a_broken_body():
    class Broken:
        spec = planar_arm_spec()
        time = 0.0
        commands: dict = {}

        def reset(self, seed):
            return self.read()

        def read(self):
            return {"sense/Shoulder": float("nan")}

        def write(self, commands):
            pass

        def step(self):
            pass

        def close(self):
            raise RuntimeError("twice")

    problems = check_body(Broken())
    text = "\n".join(problems)
    assert "missing" in text and "not finite" in text and "expected ValueError" in text
    assert "not clipped" in text and "close() is not idempotent" in text


# -- the arm ---------------------------------------------------------------------------------

def test_arm_tracks_and_is_fast_enough_to_matter():
    arm = make_body("arm")
    arm.write({"motor/Shoulder": 0.5, "motor/Elbow": 1.0})
    for _ in range(200):
        arm.step()
    r = arm.read()
    assert r["sense/Shoulder"] == pytest.approx(0.5, abs=1e-6)
    assert r["sense/Elbow"] == pytest.approx(1.0, abs=1e-6)
    assert r["sense/time"] == pytest.approx(2.0)
    # velocity limit: Shoulder at most 2 rad/s
    arm.write({"motor/Shoulder": -2.0})
    arm.step()
    assert abs(arm.read()["sense/Shoulder/velocity"]) <= 2.0 + 1e-9


def test_arm_obstacle_blocks_elbow():
    free, blocked = make_body("arm"), make_body("arm", obstacle=True)
    for b in (free, blocked):
        b.write({"motor/Elbow": 2.2})
        for _ in range(200):
            b.step()
    assert free.read()["sense/Elbow"] == pytest.approx(2.2, abs=1e-6)
    assert blocked.read()["sense/Elbow"] == pytest.approx(1.2)
    assert blocked.read()["sense/Elbow/velocity"] == 0.0


def test_arm_camera_sees_ball_and_hand():
    arm = make_body("arm")
    seen = [arm.reset(s)["vision/ball/visible"] for s in range(20)]
    assert sum(seen) >= 10  # the ball is usually in view; Pan finds the others
    r = arm.reset(3)
    assert r["vision/hand/visible"] == 1.0
    assert np.all(np.abs(r["vision/hand"]) <= 1.0)
    # pan right (clockwise seen from above): the hand moves left in the image
    u0 = r["vision/hand"][0]
    arm.write({"motor/Pan": -0.3})
    for _ in range(50):
        arm.step()
    assert arm.read()["vision/hand"][0] < u0


# -- the NAO URDF against the facts ------------------------------------------------------------

@pytest.mark.parametrize("mode", ["free", "fixed"])
def test_urdf_joints_limits_and_mass(mode):
    root = ET.fromstring(export_urdf(mode))
    joints = root.findall("joint")
    assert [j.get("name") for j in joints] == NAOQI
    revolute = [j for j in joints if j.get("type") == "revolute"]
    assert len(revolute) == (26 if mode == "free" else 14)
    for j in revolute:
        f, lim = JOINTS[j.get("name")], j.find("limit")
        assert float(lim.get("lower")) == f["lower"] and float(lim.get("upper")) == f["upper"]
        assert float(lim.get("velocity")) == f["velocity"] and float(lim.get("effort")) == f["effort"]
        assert [float(v) for v in j.find("axis").get("xyz").split()] == f["axis"]
    links = root.findall("link")
    assert all(l.find("inertial") is not None for l in links)  # nao_facts §7: else 1 kg each
    mass = sum(float(l.find("inertial/mass").get("value")) for l in links)
    assert mass == pytest.approx(FACTS["source"]["total_mass_kg"], rel=1e-6)
    assert not any("Finger" in l.get("name") or "Thumb" in l.get("name") for l in links)


def test_urdf_mass_as_pybullet_sees_it():
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

    client = BulletClient(connection_mode=pybullet.DIRECT)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "nao.urdf")
            with open(path, "w") as fh:
                fh.write(export_urdf("free"))
            rid = client.loadURDF(path, flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        n = client.getNumJoints(rid)
        mass = sum(client.getDynamicsInfo(rid, i)[0] for i in range(-1, n))
        names = [client.getJointInfo(rid, i)[1].decode() for i in range(n)]
        limits = {client.getJointInfo(rid, i)[1].decode(): client.getJointInfo(rid, i)[8:12]
                  for i in range(n)}
    finally:
        client.disconnect()
    assert mass == pytest.approx(FACTS["source"]["total_mass_kg"], rel=1e-6)
    assert names == NAOQI
    for name, (lo, hi, effort, vel) in limits.items():
        f = JOINTS[name]
        assert (lo, hi, effort, vel) == pytest.approx((f["lower"], f["upper"], f["effort"], f["velocity"]))


def test_nao_body_reports_the_model(nao_free):
    assert nao_free.total_mass == pytest.approx(5.3054, rel=1e-6)
    r = nao_free.read()
    for name in NAOQI:
        lo, hi = JOINTS[name]["lower"], JOINTS[name]["upper"]
        # The reset state is the settled stance: a joint held at its limit (ElbowRoll starts
        # at its upper limit) rests a few 1e-5 rad into PyBullet's soft limit under gravity.
        assert lo - 2e-4 <= r[f"sense/{name}"] <= hi + 2e-4


# -- determinism, clipping, coupling -----------------------------------------------------------

def _run(body, seed, ticks=200):
    body.reset(seed)
    cmd = {"motor/LShoulderPitch": 0.6, "motor/LElbowRoll": -1.0, "motor/HeadYaw": 0.4,
           "motor/LHand": 0.7, "motor/LHipYawPitch": -0.2}
    for t in range(ticks):
        if t == 50:
            body.write(cmd)
        body.step()
    return body.read()


@pytest.mark.parametrize("mode", ["fixed", "free"])
def test_nao_deterministic_byte_for_byte(mode):
    a_body = make_body("nao", mode=mode)
    b_body = make_body("nao", mode=mode)
    try:
        a, b, c = _run(a_body, 7), _run(b_body, 7), _run(a_body, 7)
        for key in a:
            assert np.asarray(a[key]).tobytes() == np.asarray(b[key]).tobytes() == np.asarray(c[key]).tobytes(), key
        balls7 = a_body.object_positions()["red_ball"]
        _run(a_body, 8)  # another seed jitters the balls
        assert not np.array_equal(balls7, a_body.object_positions()["red_ball"])
    finally:
        a_body.close()
        b_body.close()


def _trace(body, seed, ticks=120):
    """Every reading of every tick of a run that presses the left forearm into the obstacle."""
    body.reset(seed)
    out = []
    for t in range(ticks):
        if t % 40 == 0:
            body.write({"motor/LElbowRoll": -1.5 + 0.01 * t, "motor/LShoulderPitch": 0.3 - 0.005 * t,
                        "motor/HeadPitch": 0.4, "motor/LHipYawPitch": -0.1})
        body.step()
        out.append({k: np.asarray(v).tobytes() for k, v in body.read().items()})
    return out


@pytest.mark.parametrize("mode", ["fixed", "free"])
def test_nao_reset_restores_a_fresh_world(mode):
    """A reset restores the saved world instead of rebuilding it: the run after a restore, in a
    world that already ran (contacts with the bar, the table, the floor), is the run of a freshly
    built body reset with the same seed, reading for reading."""
    used = make_body("nao", mode=mode, obstacle=True, seed=1)
    fresh = make_body("nao", mode=mode, obstacle=True, seed=5)
    try:
        _trace(used, 3)
        after_restore = _trace(used, 5)
        assert after_restore == _trace(fresh, 5)
        assert after_restore == _trace(used, 5)
        assert after_restore != _trace(used, 6)  # the seed still jitters the balls
        used.rebuild(5)
        assert _trace(used, 5) == after_restore
    finally:
        used.close()
        fresh.close()


def test_nao_clipping_unknown_keys_and_aliases(nao_fixed):
    nao_fixed.write({"motor/LElbowRoll": 5.0, "motor/HeadPitch": -9.0})
    assert nao_fixed.commands["motor/LElbowRoll"] == JOINTS["LElbowRoll"]["upper"]
    assert nao_fixed.commands["motor/HeadPitch"] == JOINTS["HeadPitch"]["lower"]
    for _ in range(100):
        nao_fixed.step()
    r = nao_fixed.read()
    assert r["sense/HeadPitch"] == pytest.approx(JOINTS["HeadPitch"]["lower"], abs=0.01)
    with pytest.raises(ValueError, match="no motor key"):
        nao_fixed.write({"motor/RHipYawPitch": 0.1})  # coupled: commanded through LHipYawPitch
    with pytest.raises(ValueError, match="no motor key"):
        nao_fixed.write({"motor/Tail": 0.1})
    nao_fixed.write({"Device/SubDeviceList/HeadYaw/Position/Actuator/Value": 0.5})
    assert nao_fixed.commands["motor/HeadYaw"] == 0.5


def test_nao_velocity_limit_is_enforced(nao_fixed):
    nao_fixed.write({"motor/HeadYaw": 2.0})
    speeds = []
    for _ in range(30):
        nao_fixed.step()
        speeds.append(abs(nao_fixed.read()["sense/HeadYaw/velocity"]))
    assert max(speeds) <= JOINTS["HeadYaw"]["velocity"] * 1.01
    assert max(speeds) > 0.9 * JOINTS["HeadYaw"]["velocity"]


def test_coupled_hip(nao_free):
    nao_free.write({"motor/LHipYawPitch": -0.4})
    for _ in range(60):
        nao_free.step()
    r = nao_free.read()
    assert r["sense/LHipYawPitch"] == pytest.approx(-0.4, abs=0.03)
    assert r["sense/RHipYawPitch"] == pytest.approx(r["sense/LHipYawPitch"], abs=0.02)


# -- physics effects ---------------------------------------------------------------------------

def _elbow_after(obstacle, target):
    body = make_body("nao", mode="fixed", obstacle=obstacle)
    try:
        body.write({"motor/LElbowRoll": target})
        for _ in range(100):
            body.step()
        return body.read()["sense/LElbowRoll"]
    finally:
        body.close()


def test_obstacle_stops_left_elbow():
    lo = JOINTS["LElbowRoll"]["lower"]
    for target in (-0.9, -1.2, lo):
        assert _elbow_after(False, target) == pytest.approx(target, abs=0.01)
        blocked = _elbow_after(True, target)
        assert blocked > target + 0.25, (target, blocked)
    # short of the obstacle, it does not matter
    assert _elbow_after(True, -0.3) == pytest.approx(-0.3, abs=0.01)


def test_camera_projection_agrees_with_render(nao_fixed):
    nao_fixed.write({"motor/HeadYaw": 0.3, "motor/HeadPitch": 0.45})
    for _ in range(100):
        nao_fixed.step()
    fast = nao_fixed.read()
    w, h = 320, 240
    img = nao_fixed.camera_image(w, h)
    assert img.shape == (h, w, 3) and img.dtype == np.uint8
    seen = nao_fixed.salient_from_image(img)
    assert fast["vision/red_ball/visible"] == seen["vision/red_ball/visible"] == 1.0
    r_fast = np.array(image_to_pixel(fast["vision/red_ball"], h, w))
    r_seen = np.array(image_to_pixel(seen["vision/red_ball"], h, w))
    assert np.linalg.norm(r_fast - r_seen) < 3.0  # pixels
    assert fast["vision/salient/visible"] == 1.0
    assert fast["vision/LHand/visible"] in (0.0, 1.0)


def test_free_standing_holds_then_falls(nao_free):
    for _ in range(100):  # 1 s, no commands: the zero pose is held by the servos
        nao_free.step()
    r = nao_free.read()
    assert r["sense/fall"] == 0.0
    assert abs(r["sense/imu/angle/x"]) < 0.1 and abs(r["sense/imu/angle/y"]) < 0.1
    weight = r["sense/fsr/LFoot/total"] + r["sense/fsr/RFoot/total"]
    assert weight == pytest.approx(5.3054, rel=0.1)  # kg, as ALMemory's FSR keys
    assert r["sense/imu/accel/z"] == pytest.approx(9.81, abs=1.0)  # convention: +g upright
    assert r["sense/com"][2] == pytest.approx(0.30, abs=0.03)
    nao_free.write({"motor/LHipPitch": -1.5, "motor/RHipPitch": -1.5})  # fold forward
    for _ in range(300):
        nao_free.step()
    assert nao_free.read()["sense/fall"] == 1.0


def test_push_makes_it_fall(nao_free):
    nao_free.push((0.0, 80.0, 0.0), ticks=10)
    fell = False
    for _ in range(300):
        nao_free.step()
        fell = fell or nao_free.read()["sense/fall"] == 1.0
    assert fell
    nao_free.reset(0)
    assert nao_free.read()["sense/fall"] == 0.0


def test_gui_without_display_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="display"):
        make_body("nao", gui=True)


def test_closed_body_refuses_work():
    body = make_body("nao", mode="fixed", scene="none")
    reader = body.reader(["sense/LElbowRoll", "sense/time"])
    reader()
    body.close()
    body.close()
    with pytest.raises(RuntimeError, match="closed"):
        body.step()
    with pytest.raises(RuntimeError, match="closed"):
        reader()


def test_balls_are_within_left_arm_reach(nao_fixed):
    """Inverse kinematics of the left arm alone brings the hand to the top of every ball."""
    body, client = nao_fixed, nao_fixed._client
    arm = ["LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "LWristYaw"]
    movable = body._revolute
    lo = [JOINTS[n]["lower"] for n in movable]
    hi = [JOINTS[n]["upper"] for n in movable]
    for name in ("red_ball", "blue_ball", "green_ball"):
        body.reset(0)
        top = body.object_positions()[name] + np.array([0.0, 0.0, 0.035])
        q = client.calculateInverseKinematics(
            body.robot, body._hands["L"], top.tolist(), lowerLimits=lo, upperLimits=hi,
            jointRanges=[h - l for l, h in zip(lo, hi)], restPoses=[0.0] * len(lo), maxNumIterations=200)
        body.write({f"motor/{n}": v for n, v in zip(movable, q) if n in arm})
        for _ in range(150):
            body.step()
        assert np.linalg.norm(body.read()["sense/hand/L"] - top) < 0.04, name


def test_rendered_vision_agrees_with_projection_for_the_visible_ball() -> None:
    """vision="render" finds the balls in a rendered top-camera image; where the red ball is in
    plain view the two paths agree to a few pixels of the 160 x 120 image."""
    from molc.interpreter.bodies import make_body
    proj = make_body("nao", mode="fixed", seed=3)
    rend = make_body("nao", mode="fixed", seed=3, vision="render")
    try:
        for body in (proj, rend):
            body.write({"motor/HeadYaw": 0.3, "motor/HeadPitch": 0.45})
            for _ in range(100):
                body.step()
        a, b = proj.read(["vision/red_ball"]), rend.read(["vision/red_ball"])
        assert a["vision/red_ball/visible"] == 1.0 and b["vision/red_ball/visible"] == 1.0
        # 2/160 of the image width is one pixel in normalised coordinates
        assert np.max(np.abs(a["vision/red_ball"] - b["vision/red_ball"])) < 4 * 2 / 120
    finally:
        proj.close()
        rend.close()


def test_fixed_balls_stay_put_and_start_pose_is_applied() -> None:
    from molc.interpreter.bodies import make_body
    body = make_body("nao", mode="fixed", balls="fixed", start_pose={"LShoulderPitch": 1.2},
                     seed=1)
    try:
        before = body.object_positions()["red_ball"].copy()
        assert body.read(["sense/LShoulderPitch"])["sense/LShoulderPitch"] == \
            pytest.approx(1.2, abs=1e-6)
        # sweep the arm through the balls' place
        body.write({"motor/LShoulderPitch": -0.2, "motor/LShoulderRoll": 0.3})
        for _ in range(150):
            body.step()
        assert np.allclose(body.object_positions()["red_ball"], before, atol=1e-9)
    finally:
        body.close()
    with pytest.raises(ValueError):
        make_body("nao", balls="glued")
    with pytest.raises(ValueError):
        make_body("nao", start_pose={"LElbowRol": 0.0})


# -- the per-program sensor reader -------------------------------------------------------------

def _bits(value):
    """What the reader promises: the same Python type, dtype, shape and bytes as read()."""
    a = np.asarray(value)
    return type(value), a.dtype.str, a.shape, a.tobytes()


def _assert_reader_is_read(body, keys, ticks=5, seed=3):
    """reader(keys)() == [read(keys)[k] ...] bitwise, ticking, and across a reset made after the
    reader was built (the NAO's read has no side effects, so the two can be interleaved)."""
    spec = body.spec
    canon = [spec.resolve(k) for k in keys]
    reader = body.reader(keys)

    def same():
        got, ref = reader(), body.read(canon)
        assert isinstance(got, list) and len(got) == len(keys)
        assert [_bits(v) for v in got] == [_bits(ref[k]) for k in canon], keys

    body.write({"motor/LElbowRoll": -1.0, "motor/HeadYaw": 0.3, "motor/HeadPitch": 0.45,
                "motor/LShoulderPitch": 0.4, "motor/LHipYawPitch": -0.2})
    same()
    for _ in range(ticks):
        body.step()
        same()
    body.reset(seed)
    same()
    body.write({"motor/LElbowRoll": -0.5})
    for _ in range(ticks):
        body.step()
        same()
    if hasattr(body, "rebuild"):  # a new world: the reader built before it reads the new one
        body.rebuild(seed)
        for _ in range(2):
            same()
            body.step()


NAO_SUBSETS = [
    ["sense/LElbowRoll"],
    ["sense/LElbowRoll", "sense/time"],
    ["sense/time", "sense/fall"],
    ["sense/LElbowRoll/velocity", "sense/HeadYaw", "sense/LElbowRoll", "sense/fall", "sense/time"],
    ["sense/LKneePitch", "sense/LKneePitch/velocity", "sense/RHipYawPitch"],  # rigid in fixed mode
    ["Device/SubDeviceList/LElbowRoll/Position/Sensor/Value", "sense/LElbowRoll", "sense/LElbowRoll"],
    ["sense/imu/angle", "sense/HeadYaw", "sense/imu/accel/z", "sense/fsr/LFoot/total", "sense/com"],
    ["sense/hand/L", "sense/time", "sense/hand/R"],
]
VISION_SUBSETS = [
    ["vision/red_ball", "vision/red_ball/visible", "sense/HeadYaw", "vision/salient"],
    ["sense/LElbowRoll", "vision/LHand/visible", "vision/LHand", "sense/imu/gyro", "sense/time"],
]


@pytest.mark.parametrize("mode", ["fixed", "free"])
@pytest.mark.parametrize("vision", [False, True])
def test_nao_reader_is_read(mode, vision):
    body = make_body("nao", mode=mode, obstacle=True)
    try:
        for keys in VISION_SUBSETS if vision else NAO_SUBSETS:
            _assert_reader_is_read(body, keys)
        _assert_reader_is_read(body, sorted(body.spec.sensors), ticks=2)  # every key at once
    finally:
        body.close()


def test_nao_reader_with_rendered_vision():
    body = make_body("nao", mode="fixed", vision="render", seed=3)
    try:
        _assert_reader_is_read(body, VISION_SUBSETS[0], ticks=2)
    finally:
        body.close()


def _full_com(body) -> np.ndarray:
    """The centre of mass from one query of every link (the definition the fast path keeps)."""
    pb = body._pb
    rows = [pb.getBasePositionAndOrientation(body.robot)[0]] + [
        s[0] for s in pb.getLinkStates(body.robot, list(range(pb.getNumJoints(body.robot))),
                                       computeForwardKinematics=1)]
    return body._masses @ np.array(rows) / body.total_mass


@pytest.mark.parametrize("mode", ["fixed", "free"])
def test_nao_link_reads_are_bitwise_the_full_query(mode):
    """The centre of mass (fixed mode reads only the links below a revolute joint and keeps
    the others' rows), the hands and the vision (only their links asked for): bitwise the
    values from a query of every link, while the arms and head move, across resets and after
    a rebuilt world."""
    with make_body("nao", mode=mode, seed=1) as body:
        reader = body.reader(["sense/LElbowRoll", "sense/com"])
        seen = ["sense/hand/L", "sense/hand/R", "vision/red_ball", "vision/LHand"]
        moved = []
        for episode in range(3):
            if episode == 2:
                body.rebuild(5)
            else:
                body.reset(episode)
            for tick in range(40):
                body.write({"motor/LShoulderPitch": -1.0 + 0.05 * tick, "motor/HeadYaw": 0.5,
                            "motor/RElbowRoll": 0.8, "motor/LElbowRoll": -1.2})
                body.step()
                full = _full_com(body)
                assert body.read(["sense/com"])["sense/com"].tobytes() == full.tobytes()
                assert reader()[1].tobytes() == full.tobytes()
                links = body._pb.getLinkStates(body.robot, body._all_links,
                                               computeForwardKinematics=1)
                hands = {f"{h}Hand": np.array(links[body._hands[h]][4]) for h in "LR"}
                balls = {n: np.array(body._pb.getBasePositionAndOrientation(b)[0])
                         for n, b in body.scene.balls.items()}
                want = {"sense/hand/L": hands["LHand"], "sense/hand/R": hands["RHand"],
                        **body.vision({**hands, **balls}, links[body._head])}
                got = body.read(seen)
                assert all(np.asarray(got[k]).tobytes() == np.asarray(want[k]).tobytes()
                           for k in seen)
                moved.append(full)
        assert not np.array_equal(moved[0], moved[39])  # the arms moved the centre of mass


def test_nao_reader_values_are_plain():
    """Joint angles stay Python floats (not numpy scalars); arrays are arrays."""
    with make_body("nao", mode="fixed") as body:
        angle, t, com = body.reader(["sense/LElbowRoll", "sense/time", "sense/com"])()
        assert type(angle) is float and type(t) is float and t == 0.0
        assert isinstance(com, np.ndarray) and com.shape == (3,)
        body.step()
        assert body.reader(["sense/time"])() == [0.01]


def test_nao_reader_survives_a_rebuilt_world():
    """The reader looks its body and joint ids up again after each world build (rebuild), so
    it stays right even when a rebuilt world numbers its bodies differently."""
    with make_body("nao", mode="fixed") as body:
        keys = ["sense/LElbowRoll", "sense/HeadYaw"]
        reader = body.reader(keys)
        body.write({"motor/LElbowRoll": -1.0})
        for _ in range(30):
            body.step()
        before, robot = reader(), body.robot
        load = body._pb.loadURDF  # from now on an extra body comes first: the robot's id moves
        body._pb.loadURDF = lambda *a, **kw: (body._pb.createMultiBody(0.1), load(*a, **kw))[1]
        body.rebuild(0)
        assert body.robot != robot
        after = reader()
        assert after != before and after == [body.read(keys)[k] for k in keys]
        _assert_reader_is_read(body, keys + ["sense/hand/L"], ticks=2)


@pytest.mark.parametrize("keys", [["sense/Tail"], ["motor/LElbowRoll"], ["sense/time", "vision/cat"]])
def test_reader_rejects_unknown_keys_when_built(nao_fixed, keys):
    from molc.interpreter.bodies.protocol import sensor_reader

    for make in (nao_fixed.reader, make_body("arm").reader,
                 lambda k: sensor_reader(_FakeBody(), k)):
        with pytest.raises(ValueError, match="no sensor key"):
            make(keys)


def test_reader_after_close_raises_like_read():
    body = make_body("nao", mode="fixed", scene="none")
    reader = body.reader(["sense/LElbowRoll", "sense/time"])
    reader()
    body.close()
    with pytest.raises(RuntimeError, match="closed"):
        body.read(["sense/LElbowRoll"])
    with pytest.raises(RuntimeError, match="closed"):
        reader()
    arm = make_body("arm")  # nothing to release: read and reader both keep working
    arm_reader = arm.reader(["sense/Elbow"])
    arm.close()
    assert arm_reader() == [arm.read()["sense/Elbow"]]


ARM_SUBSETS = [["sense/Elbow"], ["sense/Elbow", "sense/time"],
               ["vision/ball", "vision/hand/visible", "sense/hand", "vision/hand", "sense/Pan/velocity"],
               ["vision/ball/visible", "sense/Shoulder", "sense/Shoulder"],
               sorted(planar_arm_spec().sensors)]


@pytest.mark.parametrize("options", [{}, {"obstacle": True}, {"noise": 0.01}])
def test_arm_reader_is_read(options):
    """Two arms on the same seed, one read through read(), one through the reader: the same run
    bitwise, noise included (the reader draws it as read does)."""
    for keys in ARM_SUBSETS:
        a, b = make_body("arm", seed=5, **options), make_body("arm", seed=5, **options)
        reader = b.reader(keys)
        got, want = [], []
        for t in range(60):
            if t in (0, 20):
                cmd = {"motor/Elbow": 2.2 - t / 20, "motor/Pan": -0.3 + t / 40, "motor/Shoulder": 0.4}
                a.write(cmd)
                b.write(cmd)
            if t == 40:
                a.reset(9)
                b.reset(9)
            got.append([_bits(v) for v in reader()])
            ref = a.read(keys)  # once per tick, as the reader: each read draws the noise
            want.append([_bits(ref[k]) for k in keys])
            a.step()
            b.step()
        assert got == want, keys


class _FakeBody:
    """A body without ``reader``: a counter and a constant vector."""

    spec = planar_arm_spec()

    def __init__(self):
        self.reads = []
        self.ticks = 0

    def read(self, keys=None):
        self.reads.append(list(keys))
        return {"sense/time": self.ticks * 0.01, "sense/hand": np.array([1.0, 2.0]),
                "sense/Elbow": 0.3, "sense/Shoulder": 0.0}

    def step(self):
        self.ticks += 1


def test_sensor_reader_falls_back_to_read():
    from molc.interpreter.bodies.protocol import sensor_reader

    fake = _FakeBody()
    reader = sensor_reader(fake, ["sense/time", "sense/hand"])
    assert fake.reads == []  # nothing read until called
    t0, hand = reader()
    fake.step()
    assert reader()[0] == 0.01 and t0 == 0.0
    assert np.array_equal(hand, [1.0, 2.0])
    assert fake.reads == [["sense/time", "sense/hand"]] * 2


def test_sensor_reader_uses_the_bodys_reader_but_not_a_wrappers_inner_one():
    """A wrapper that overrides read and hands the rest on (the behaviour tests' recorders)
    must still see every read: the inner body's reader would bypass it."""
    from molc.interpreter.bodies.protocol import sensor_reader

    class Recorder:
        def __init__(self, body):
            self.body, self.log = body, []

        def read(self, keys=None):
            self.log.append(keys)
            return self.body.read(keys)

        def __getattr__(self, name):
            return getattr(self.body, name)

    arm = make_body("arm")
    calls = []
    arm.read = lambda keys=None, _read=arm.read: calls.append(keys) or _read(keys)
    sensor_reader(arm, ["sense/Elbow"])()
    assert calls == []  # the body's own reader: read is not called
    rec = Recorder(arm)
    assert sensor_reader(rec, ["sense/Elbow"])() == [arm.read()["sense/Elbow"]]
    assert rec.log == [["sense/Elbow"]]


def test_checker_reports_a_reader_that_disagrees():
    from molc.interpreter.bodies import PlanarArmBody

    class Stale(PlanarArmBody):
        def reader(self, keys):
            first = self.read(keys)  # frozen at construction: wrong after a step
            return lambda: [first[self.spec.resolve(k)] for k in keys]

    class Numpy(PlanarArmBody):
        def reader(self, keys):
            inner = super().reader(keys)
            return lambda: [np.float64(v) if isinstance(v, float) else v for v in inner()]

    class Lenient(PlanarArmBody):
        def reader(self, keys):
            return lambda: [self.read()[k] for k in keys if k in self.spec.sensors]

    assert any("disagrees bitwise" in p for p in check_body(Stale()))
    assert any("disagrees bitwise" in p for p in check_body(Numpy()))
    text = "\n".join(check_body(Lenient()))
    assert "unknown key" in text


def test_step_with_a_push_pending_then_without():
    """The lean step: a push of n ticks is the same as n one-tick pushes, then plain stepping."""
    force = (0.0, 40.0, 0.0)
    runs = []
    for how in ("none", "three ticks", "one tick thrice"):
        with make_body("nao", mode="free", scene="none") as body:
            if how == "three ticks":
                body.push(force, ticks=3)
            for t in range(10):
                if how == "one tick thrice" and t < 3:
                    body.push(force, ticks=1)
                body.step()
            assert body._push_ticks == 0
            runs.append(body.read(["sense/imu/angle", "sense/com"]))
    assert not np.array_equal(runs[0]["sense/com"], runs[1]["sense/com"])
    for key in runs[1]:
        assert _bits(runs[1][key]) == _bits(runs[2][key]), key
