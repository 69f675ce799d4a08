"""Drawing a path with mouse clicks: each click's ray meets the ground (z = 0) in a waypoint.

A :class:`PathDrawer` holds one draft at a time (the controlling client's). ``finish``
turns the clicked corners into a path the robots can follow: corners rounded to a minimum
turn radius (:func:`app.paths.smoothing.smooth_path`: a turn too tight for it is kept as a loop
around the clicked corner, never dropped, and ``notes`` says so) and sampled densely
(0.005 m, like the paper's variable-curvature paths) or sparsely (0.1 m, like its
constant-curvature ones).
Thread-safe: clicks and buttons arrive on viser's callback threads.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

import numpy as np

from app.limits import MIN_TURN_RADIUS
from app.paths import PathError, TrackedPath
from app.paths.smoothing import smooth_path, smooth_polyline

SPACINGS = {"dense (0.005 m)": 0.005, "sparse (0.1 m)": 0.1}
MAX_DRAFT_POINTS = 200
MAX_REACH = 50.0  # m from the origin: clicks near the horizon are refused


def ground_point(origin, direction, max_reach: float = MAX_REACH) -> tuple[float, float] | None:
    """Where the ray ``origin + t direction`` (t > 0) meets z = 0, or None."""
    try:
        o = np.asarray(origin, dtype=float).reshape(3)
        d = np.asarray(direction, dtype=float).reshape(3)
    except (TypeError, ValueError):
        return None
    if not (np.isfinite(o).all() and np.isfinite(d).all()) or abs(d[2]) < 1e-9:
        return None
    t = -o[2] / d[2]
    if t <= 0:
        return None
    x, y = o[0] + t * d[0], o[1] + t * d[1]
    if math.hypot(x, y) > max_reach:
        return None
    return float(x), float(y)


class PathDrawer:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.active = False
        self.owner: int | None = None
        self.points: list[tuple[float, float]] = []
        self.version = 0  # bumps on every change, for the scene's preview
        self.notes: list[str] = []  # what smoothing did to the last finished drawing

    def _changed(self) -> None:
        self.version += 1

    def start(self, client_id: int | None) -> None:
        with self._lock:
            self.active = True
            self.owner = client_id
            self.points = []
            self._changed()

    def cancel(self) -> None:
        with self._lock:
            self.active = False
            self.owner = None
            self.points = []
            self._changed()

    def add_ray(self, origin, direction) -> tuple[float, float]:
        p = ground_point(origin, direction)
        if p is None:
            raise PathError("drawing: that click does not hit the ground near the scene")
        return self.add_point(p)

    def add_point(self, p) -> tuple[float, float]:
        x, y = float(p[0]), float(p[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise PathError("drawing: not a finite point")
        with self._lock:
            if not self.active:
                raise PathError("drawing: press Draw first")
            if len(self.points) >= MAX_DRAFT_POINTS:
                raise PathError(f"drawing: at most {MAX_DRAFT_POINTS} points")
            if self.points and math.hypot(x - self.points[-1][0], y - self.points[-1][1]) < 0.02:
                raise PathError("drawing: that point is on the previous one")
            self.points.append((x, y))
            self._changed()
            return x, y

    def undo(self) -> None:
        with self._lock:
            if self.points:
                self.points.pop()
                self._changed()

    def clear(self) -> None:
        with self._lock:
            self.points = []
            self._changed()

    def draft(self) -> np.ndarray:
        with self._lock:
            return np.array(self.points, dtype=float).reshape(-1, 2)

    def preview(self, spacing: float = 0.05) -> np.ndarray | None:
        """The smoothed path that Finish would make now (coarse), or None."""
        pts = self.draft()
        if len(pts) < 2:
            return None
        try:
            return smooth_polyline(pts, MIN_TURN_RADIUS, spacing)
        except (PathError, ValueError):
            return None

    def finish(self, spacing: float, name: str = "drawn",
               check: Callable[[TrackedPath], TrackedPath] | None = None) -> TrackedPath:
        """Smooth and sample the draft into a :class:`TrackedPath` (``check`` may refuse it); the
        draft ends on success and is kept on failure (a PathError says why)."""
        pts = self.draft()
        if len(pts) < 2:
            raise PathError(f"drawing: need at least two points, got {len(pts)}")
        if not (isinstance(spacing, float) and spacing > 0):
            raise PathError(f"drawing: bad spacing {spacing!r}")
        smooth = smooth_path(pts, MIN_TURN_RADIUS, spacing, source=name)
        path = TrackedPath(smooth.points, name)
        if check is not None:
            check(path)
        self.notes = smooth.notes
        self.cancel()
        return path
