"""Where a browser's camera looks: the start view, the top view, following the payload, and
the kiosk view's chase camera.

Both panels are docked (the metrics on the left, the controls on the right, see
:class:`~app.ui.server.App`), so the 3D canvas is exactly the part of the window nobody
covers: a view centred on its look-at point frames the pair in what people can see (with
the controls floating over the canvas, the pair used to sit at the panel's edge).

:func:`start_view` and :func:`kiosk_view` are pure functions (the tests check them);
:class:`CameraMan` moves one client's camera from the UI thread.
"""

from __future__ import annotations

import math
import time

import numpy as np

from app.geometry import wrap_angle

KIOSK_PERIOD = 0.05  # s between kiosk camera updates (20 Hz)
KIOSK_TURN_TAU = 1.5  # s, how slowly the chase camera swings round after the pair
KIOSK_AZIMUTH = 0.6  # rad off straight behind (a three-quarter view)
KIOSK_ELEVATION = 0.5  # rad above the horizon
PAIR_EXTENT = 1.3  # m, nose of the ego to the tail of the follower


def start_view(pose: tuple[float, float, float]) -> tuple[tuple, tuple]:
    """(position, look_at) behind and a little to the right of the pair at ``pose`` (its
    start), looking at a point just ahead of it so the pair and the path ahead share the
    centre of the view."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    look = (x + 0.8 * c, y + 0.8 * s, 0.2)
    return (x - 3.2 * c + 1.4 * s, y - 3.2 * s - 1.4 * c, 1.9), look


def top_view(points: np.ndarray) -> tuple[tuple, tuple]:
    """(position, look_at) straight down on ``points``, high enough to see them all."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = (lo + hi) / 2
    height = max(hi[0] - lo[0], hi[1] - lo[1], 3.0) * 0.9
    cx, cy = float(centre[0]), float(centre[1])
    return (cx, cy - 1e-3, float(height)), (cx, cy, 0.0)


def kiosk_distance(payload_length: float, fov: float) -> float:
    """How far the chase camera stays so the whole payload and both robots fit the view
    with room around them (``fov``: the client's vertical field of view, rad)."""
    extent = max(payload_length, PAIR_EXTENT) + 0.5
    half = math.tan(min(max(fov, 0.3), 2.5) / 2)
    return min(max(0.75 * extent / half, 2.5), 15.0)


def kiosk_view(centre, heading: float, payload_length: float, fov: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) of the chase camera: behind the pair (``heading``: where it is
    going), a little to the side and above, looking at the payload's ``centre``."""
    d = kiosk_distance(payload_length, fov)
    az = heading + math.pi + KIOSK_AZIMUTH
    look = np.array([float(centre[0]), float(centre[1]), 0.3])
    offset = d * np.array([math.cos(KIOSK_ELEVATION) * math.cos(az),
                           math.cos(KIOSK_ELEVATION) * math.sin(az),
                           math.sin(KIOSK_ELEVATION)])
    return look + offset, look


class CameraMan:
    """One client's camera: still, following the payload (keeping the user's angle), or
    the kiosk chase camera. Called from the UI thread."""

    def __init__(self, camera):
        self.camera = camera
        self.mode = "still"  # still, follow, kiosk
        self._prev: np.ndarray | None = None
        self._heading: float | None = None
        self._t = 0.0

    def set_mode(self, mode: str) -> None:
        self.mode = mode
        self._prev = None
        self._heading = None

    def place(self, position, look_at) -> None:
        cam = self.camera
        cam.position = tuple(float(v) for v in position)
        cam.look_at = tuple(float(v) for v in look_at)

    def sync(self, snap) -> None:
        if self.mode == "follow":
            self._follow(snap)
        elif self.mode == "kiosk":
            self._kiosk(snap)

    def _follow(self, snap) -> None:
        p = snap.payload_pos
        if self._prev is not None and np.linalg.norm(p - self._prev) < 0.005:
            return
        cam = self.camera
        offset = np.asarray(cam.position) - np.asarray(cam.look_at)
        if not np.isfinite(offset).all() or np.linalg.norm(offset) < 1e-6:
            offset = np.array([-2.5, -2.5, 2.0])
        target = np.array([p[0], p[1], 0.3])
        self.place(target + offset, target)
        self._prev = p.copy()

    def _kiosk(self, snap) -> None:
        now = time.monotonic()
        if now - self._t < KIOSK_PERIOD:
            return
        dt, self._t = now - self._t, now
        yaw = float(snap.planar[2][2])
        if self._heading is None:
            self._heading = yaw
        else:  # swing round smoothly: a chase camera that jerks with the payload is sickening
            turn = float(wrap_angle(yaw - self._heading)) * min(1.0, dt / KIOSK_TURN_TAU)
            self._heading = float(wrap_angle(self._heading + turn))
        fov = float(getattr(self.camera, "fov", 1.0) or 1.0)
        pos, look = kiosk_view(snap.payload_pos, self._heading, snap.payload_size[0], fov)
        self.place(pos, look)


__all__ = ["CameraMan", "kiosk_distance", "kiosk_view", "start_view", "top_view"]
