"""``molc video``: a trial rendered to ``.mp4`` or ``.gif``.

A trial runs headless through :func:`molc.api.evaluate` on a body made here; a trace sink (the
runtime's per-tick trace hook, no change to the runtime) takes a frame at the stated frame rate
of simulated time: on the NAO with PyBullet's TinyRenderer from a fixed camera on the robot and
the table; on the planar arm (no PyBullet) drawn with matplotlib from above.

Why: what a molecule makes the robot do is seen faster than read from its trace.
"""
from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from .errors import PictureError


@dataclass(frozen=True)
class Camera:
    """The fixed camera of a NAO video: yaw and pitch (degrees, PyBullet's convention) and
    distance (m) around a target at the left arm above the table's edge: seen from above
    and in front, the forearm's sweep (ElbowRoll turns it in the horizontal plane) shows."""

    yaw: float = 120.0
    pitch: float = -62.0
    distance: float = 0.85
    fov: float = 50.0


def parse_camera(text: str) -> Camera:
    """``YAW,PITCH,DISTANCE`` (degrees, degrees, metres) as a :class:`Camera`."""
    parts = [p.strip() for p in text.split(",")]
    try:
        yaw, pitch, dist = (float(p) for p in parts)
    except ValueError:
        raise PictureError(f"--camera {text!r} is not YAW,PITCH,DISTANCE (three numbers)") \
            from None
    if not all(math.isfinite(x) for x in (yaw, pitch, dist)) or dist <= 0:
        raise PictureError(f"--camera {text!r}: finite angles and a positive distance")
    return Camera(yaw, pitch, dist)


class NaoRenderer:
    """Frames of a NAO body from a fixed camera with PyBullet's TinyRenderer (no display)."""

    def __init__(self, body: Any, width: int, height: int, camera: Camera = Camera()) -> None:
        import pybullet
        self._p = pybullet
        self.body, self.width, self.height = body, width, height
        # the body's PyBullet client: the id NaoBody's BulletClient was given (no public handle)
        self._cid = body._client._client
        x, y, z = (float(v) for v in body._torso0)
        target = [x + 0.08, y + 0.06, z]  # the left arm, over the table's edge
        self._view = pybullet.computeViewMatrixFromYawPitchRoll(
            target, camera.distance, camera.yaw, camera.pitch, 0.0, 2, physicsClientId=self._cid)
        self._proj = pybullet.computeProjectionMatrixFOV(camera.fov, width / height, 0.05, 6.0,
                                                         physicsClientId=self._cid)

    def frame(self) -> np.ndarray:
        p = self._p
        _, _, rgba, _, _ = p.getCameraImage(
            self.width, self.height, viewMatrix=self._view, projectionMatrix=self._proj,
            shadow=0, renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self._cid)
        img = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)
        return img[:, :, :3].copy()


class ArmRenderer:
    """Frames of the planar arm seen from above, drawn with matplotlib (Agg): links, hand,
    target ball, the elbow's obstacle range and the camera's pan direction."""

    def __init__(self, body: Any, width: int, height: int) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from molc.interpreter.bodies.planar_arm import CAMERA_POS, LINKS
        self.body, self.width, self.height = body, width, height
        self._links, self._cam = LINKS, CAMERA_POS
        self._fig = Figure(figsize=(width / 100, height / 100), dpi=100)
        self._canvas = FigureCanvasAgg(self._fig)
        self._ax = self._fig.add_axes((0, 0, 1, 1))

    def frame(self) -> np.ndarray:
        ax, b = self._ax, self.body
        ax.clear()
        reach = sum(self._links) * 1.15
        aspect = self.width / self.height
        ax.set_xlim(-reach * aspect + 0.2, reach * aspect + 0.2)
        ax.set_ylim(-reach, reach)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.set_facecolor("white")
        shoulder, elbow, pan = (float(q) for q in b._q)  # the joint angles (no public getter)
        l1, l2 = self._links
        e = (l1 * math.cos(shoulder), l1 * math.sin(shoulder))
        h = b.hand()
        if b.obstacle:
            lo, hi = b.obstacle_range
            from matplotlib.patches import Wedge
            ax.add_patch(Wedge(e, l2 * 1.05, math.degrees(shoulder + lo),
                               math.degrees(shoulder + hi), color="0.8"))
        cx, cy = self._cam[0], self._cam[1]
        ax.plot([cx, cx + 0.12 * math.cos(pan)], [cy, cy + 0.12 * math.sin(pan)], color="0.3",
                lw=2)
        ax.plot([cx], [cy], "s", color="0.3", ms=8)
        bx, by = (float(v) for v in b.ball)
        ax.plot([bx], [by], "o", color="#d62728", ms=14)
        ax.plot([0, e[0], h[0]], [0, e[1], h[1]], "-o", color="#1f77b4", lw=6, ms=9,
                mec="#08306b")
        ax.text(0.01, 0.02, f"t = {b.time:.2f} s", transform=ax.transAxes, fontsize=9)
        self._canvas.draw()
        rgba = np.asarray(self._canvas.buffer_rgba())
        return rgba[:, :, :3].copy()


class FrameTap(io.TextIOBase):
    """The runtime's per-tick trace stream, used as a clock: each tick record's simulated time
    decides whether a frame is taken (one frame each ``1 / fps`` seconds, from the first tick of
    every trial); frames go to ``sink``. The trace text itself is dropped."""

    def __init__(self, render: Callable[[], np.ndarray], sink: Callable[[np.ndarray], None],
                 fps: float) -> None:
        self.render, self.sink, self.period = render, sink, 1.0 / fps
        self.frames = 0
        self._trial: Any = None
        self._next = 0.0

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:  # type: ignore[override]
        for line in text.splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if not isinstance(rec, dict) or not isinstance(rec.get("tick"), int):
                continue
            t = rec.get("time")
            t = float(t) if isinstance(t, (int, float)) else 0.0
            if rec.get("trial") != self._trial:
                self._trial, self._next = rec.get("trial"), t
            if t + 1e-9 >= self._next:
                self.sink(self.render())
                self.frames += 1
                self._next += self.period
        return len(text)


class VideoWriter:
    """Frames to an ``.mp4`` (H.264 through imageio-ffmpeg, streamed) or ``.gif`` (Pillow
    through imageio, kept until closed)."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path, self.fps = path, fps
        self.kind = path.suffix.lower()
        if self.kind not in (".mp4", ".gif"):
            raise PictureError(f"--out {path}: the video must be .mp4 or .gif")
        self._frames: list[np.ndarray] = []
        self._writer: Any = None
        if self.kind == ".mp4":
            try:
                import imageio.v2 as iio2
                import imageio_ffmpeg  # noqa: F401 - present, or MP4 cannot be written
            except ImportError:
                raise PictureError("an .mp4 needs the imageio-ffmpeg package; install it or "
                                   "write a .gif") from None
            self._writer = iio2.get_writer(str(path), format="FFMPEG", mode="I", fps=fps,
                                           codec="libx264", quality=7, macro_block_size=8,
                                           ffmpeg_log_level="error")

    def add(self, frame: np.ndarray) -> None:
        if self._writer is not None:
            self._writer.append_data(frame)
        else:
            self._frames.append(frame)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            return
        if not self._frames:
            return
        import imageio.v3 as iio
        iio.imwrite(self.path, np.stack(self._frames), extension=".gif",
                    duration=1000.0 / self.fps, loop=0)


def record_video(program: Any, body_options: Mapping[str, Any], out: Path, *, seed: int = 0,
                 trials: int = 1, seconds: float = 10.0, fps: float = 25.0,
                 size: tuple[int, int] = (480, 360), camera: Camera = Camera(),
                 progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Run ``trials`` trials of ``program`` headless (:func:`molc.api.evaluate`, the pipeline of
    ``molc run``, on a body made here) and write a frame each ``1 / fps`` seconds of simulated
    time to ``out`` (so the video plays in real time). Returns what was written and the run's
    results (``evaluation``: the :class:`~molc.api.Evaluation`)."""
    from molc.api import BodyError, evaluate
    from molc.interpreter.bodies import make_body

    if not (math.isfinite(fps) and fps > 0):
        raise PictureError(f"--fps {fps}: a positive frame rate")
    width, height = size
    writer = VideoWriter(out, fps)
    opts = {k: v for k, v in body_options.items() if k != "gui"}
    try:
        body = make_body(program.spec.name, seed=seed, **opts)
    except (ValueError, RuntimeError) as exc:
        raise BodyError(str(exc)) from exc
    try:
        renderer: Any = NaoRenderer(body, width, height, camera) \
            if program.spec.name == "nao" else ArmRenderer(body, width, height)
        tap = FrameTap(renderer.frame, writer.add, fps)
        try:
            result = evaluate(program, seed=seed, trials=trials, seconds=seconds, trace=tap,
                              progress=progress, live_body=body)
        finally:
            writer.close()
    finally:
        body.close()
    if tap.frames == 0:
        raise PictureError("the run ended before its first tick: no frame to write")
    return {"out": str(out), "frames": tap.frames, "fps": fps, "width": width,
            "height": height, "body": program.spec.name, "trials": trials,
            "seconds": seconds, "evaluation": result}
