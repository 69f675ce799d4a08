"""A classical baseline: pure pursuit for each robot plus formation keeping.

Each robot follows the path itself with pure pursuit; the ego aims to be half the spacing
ahead of the payload's projection and the follower half behind, and a spacing correction
speeds one up and slows the other. The follower's body twist goes out through the SE(2)
adjoint as the policy's relative twist, so the baseline is interchangeable with the policy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.control.base import ControlInput, Controller, command_from_body_twists
from app.paths import TrackedPath
from app.task import ACTION_LIMITS, SEARCH_WINDOW


@dataclass
class BaselineConfig:
    speed: float = 0.4  # m/s cruise
    lookahead: float = 0.45  # m, pure pursuit
    spacing: float = 0.55  # m, arc length between the robots
    spacing_gain: float = 3.0  # (m/s) per m of spacing error
    centre_gain: float = 0.0  # (m/s) per m the payload is off the robots' midpoint
    slow_down: float = 0.8  # m before the end where the speed starts to fall


class BaselineController(Controller):
    name = "baseline"

    def __init__(self, path: TrackedPath | None = None, config: BaselineConfig | None = None):
        self.config = config or BaselineConfig()
        self.path = path
        self._hint: int | None = None  # payload's nearest waypoint, kept between steps

    def reset(self) -> None:
        self._hint = None

    def _point(self, path: TrackedPath, s: np.ndarray) -> np.ndarray:
        """Point at arc length s, extended straight beyond both ends."""
        pts = path.point_at(s)
        before, after = s < 0.0, s > path.length
        t0, t1 = path.tangent_yaw[0], path.tangent_yaw[-1]
        pts = np.where(before[:, None], path.points[0] + s[:, None] * [np.cos(t0), np.sin(t0)],
                       pts)
        return np.where(after[:, None], path.points[-1] + (s - path.length)[:, None]
                        * [np.cos(t1), np.sin(t1)], pts)

    def act(self, inp: ControlInput) -> np.ndarray:
        path = inp.path or self.path
        if path is None:
            return np.zeros(5)
        c = self.config
        poses = inp.poses
        # Search near the payload's last waypoint, so that a closed or self-crossing path
        # does not put the follower (behind the start) at the end of the loop.
        if self._hint is None:
            self._hint = path.nearest_index(poses[2, :2], hint=0, window=SEARCH_WINDOW)
        self._hint = path.nearest_index(poses[2, :2], hint=self._hint, window=SEARCH_WINDOW)
        _, _, s = path.geometric_errors(poses[:, :2], poses[:, 2], hint=self._hint,
                                        window=SEARCH_WINDOW)
        s = np.asarray(s, dtype=float)
        # Robots beyond either end project onto the end: measure along the end tangent.
        for i in range(2):
            for end, yaw, sign in ((0, path.tangent_yaw[0], -1), (-1, path.tangent_yaw[-1], 1)):
                d = poses[i, :2] - path.points[end]
                along = d[0] * np.cos(yaw) + d[1] * np.sin(yaw)
                at_end = s[i] >= path.length - 1e-9 if end == -1 else s[i] <= 1e-9
                if at_end and sign * along > 0:
                    s[i] = (path.length if end == -1 else 0.0) + along
        s_e, s_f, s_p = s
        remaining = path.length - s_p
        v0 = c.speed * float(np.clip(remaining / c.slow_down, 0.15, 1.0))
        spacing_err = (s_e - s_f) - c.spacing
        centre_err = s_p - 0.5 * (s_e + s_f)  # payload ahead of the midpoint: ego slows
        v_e = v0 - 0.5 * c.spacing_gain * spacing_err - c.centre_gain * centre_err
        v_f = v0 + 0.5 * c.spacing_gain * spacing_err + c.centre_gain * centre_err
        targets = self._point(path, np.array([s_e, s_f]) + c.lookahead)
        twists = []
        for i, v in ((0, v_e), (1, v_f)):
            x, y, yaw = poses[i]
            dx, dy = targets[i] - (x, y)
            ty = -np.sin(yaw) * dx + np.cos(yaw) * dy
            curvature = 2.0 * ty / max(dx * dx + dy * dy, 1e-6)
            v = float(np.clip(v, 0.0, ACTION_LIMITS[0]))
            twists.append((v, float(np.clip(v * curvature, -1.0, 1.0))))
        return command_from_body_twists(poses, twists[0], twists[1])
