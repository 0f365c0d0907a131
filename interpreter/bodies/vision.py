"""NAO top-camera geometry: pinhole projection (fast path) and colour blobs (image path).

Both paths share the image convention of ``vision/<obj>`` keys: x right, y up, each in [-1, 1],
(0, 0) at the image centre; pixel (row 0, col 0) is the top-left corner of a rendered image.
"""
from __future__ import annotations

import math

import numpy as np

#: CameraTop field of view, nao_facts §4 (doc "NAO - Video camera": 60.9° H, 47.6° V).
HFOV_DEG = 60.9
VFOV_DEG = 47.6
NEAR, FAR = 0.01, 100.0  # qibullet's NAO camera clip planes (nao_facts §4)
TAN_H = math.tan(math.radians(HFOV_DEG) / 2)
TAN_V = math.tan(math.radians(VFOV_DEG) / 2)

#: Colour of each ball (RGB 0..1) and the channel that dominates it.
BALL_RGB = {"red_ball": (0.9, 0.08, 0.08), "blue_ball": (0.08, 0.15, 0.9), "green_ball": (0.08, 0.8, 0.12)}
_CHANNEL = {"red_ball": 0, "green_ball": 1, "blue_ball": 2}


def project(cam_pos: np.ndarray, cam_rot: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, bool]:
    """Image coordinates of a world ``point`` for a camera looking along its frame's +x.

    ``cam_rot`` columns are the camera's forward (x), left (y) and up (z) axes in the world.
    Returns ((0, 0), False) when the point is behind the near plane or outside the FOV.
    """
    d = cam_rot.T @ (np.asarray(point, float) - cam_pos)
    if d[0] <= NEAR:
        return np.zeros(2), False
    u = -d[1] / d[0] / TAN_H
    v = d[2] / d[0] / TAN_V
    if abs(u) > 1.0 or abs(v) > 1.0:
        return np.zeros(2), False
    return np.array([u, v]), True


def project_many(cam_pos: np.ndarray, cam_rot: np.ndarray,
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


def projection_matrix() -> list[float]:
    """OpenGL projection (column-major, as PyBullet wants) with the real H and V FOV."""
    a, b = (FAR + NEAR) / (NEAR - FAR), 2 * FAR * NEAR / (NEAR - FAR)
    m = np.array([[1 / TAN_H, 0, 0, 0], [0, 1 / TAN_V, 0, 0], [0, 0, a, b], [0, 0, -1, 0]])
    return m.T.flatten().tolist()


def pixel_to_image(row: float, col: float, height: int, width: int) -> np.ndarray:
    """Pixel centre -> image coordinates (x right, y up, [-1, 1])."""
    return np.array([2 * (col + 0.5) / width - 1, 1 - 2 * (row + 0.5) / height])


def image_to_pixel(uv: np.ndarray, height: int, width: int) -> tuple[float, float]:
    """Image coordinates -> (row, col) of the pixel grid (fractional)."""
    return (1 - uv[1]) * height / 2 - 0.5, (uv[0] + 1) * width / 2 - 0.5


def ball_masks(rgb: np.ndarray) -> dict[str, np.ndarray]:
    """Boolean mask per ball: pixels whose ball channel clearly dominates the other two.

    A ratio test rather than fixed levels, so shaded sides of a ball still count; the table
    (wood), floor (grey) and robot (white/grey) never pass it.
    """
    img = np.asarray(rgb, dtype=np.int32)
    out = {}
    for name in BALL_RGB:
        ch = _CHANNEL[name]
        main = img[:, :, ch]
        others = np.max(np.delete(img, ch, axis=2), axis=2)
        out[name] = (main > 40) & (main > 2 * others + 10)
    return out


def salient_from_image(rgb: np.ndarray, min_pixels: int = 3) -> dict[str, np.ndarray | float]:
    """``vision/<ball>``, ``.../visible`` and ``vision/salient`` found by colour in ``rgb``.

    Each ball's position is its blob centroid; ``salient`` is the visible ball nearest the
    image centre (same rule as the projection path).
    """
    h, w = rgb.shape[:2]
    out: dict[str, np.ndarray | float] = {}
    best: tuple[float, str] | None = None
    for name, mask in ball_masks(rgb).items():
        rows, cols = np.nonzero(mask)
        if rows.size >= min_pixels:
            uv = pixel_to_image(rows.mean(), cols.mean(), h, w)
            out[f"vision/{name}"], out[f"vision/{name}/visible"] = uv, 1.0
            d = float(uv @ uv)
            if best is None or d < best[0]:
                best = (d, name)
        else:
            out[f"vision/{name}"], out[f"vision/{name}/visible"] = np.zeros(2), 0.0
    out["vision/salient"] = np.array(out[f"vision/{best[1]}"]) if best else np.zeros(2)
    out["vision/salient/visible"] = 1.0 if best else 0.0
    return out
