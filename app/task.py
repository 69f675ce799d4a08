"""The path-carrying task: observation, reward and terminations, shared by every front end.

Training (a batch of worlds), evaluation and the browser (one world) all call the same
:class:`PathTask`, so the policy sees the same 17 numbers everywhere. Everything is an array
over a batch of B worlds; a single world is B = 1.

Observation (17), the order of the paper's real-robot ONNX node:
 0 d_r   robot distance                  8 heading of ego relative to payload
 1 e_h   heading error (paper)           9 heading of payload relative to follower
 2 e_c   cross-track error (paper)      10-11 payload position in the ego frame
 3-7     previous action (5)            12-13 follower position in the payload frame
                                        14 ego-follower relative heading
                                        15-16 follower position in the ego frame
``e_c`` is the paper's distance to the nearest waypoint, given the sign of the side the
payload is on (+ left of the path): the unsigned distance leaves the policy guessing which
way to steer. ``e_h`` is wrapped to [-pi, pi].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app import geometry
from app.paths import Path
from app.sim.world import ACTION_LIMITS, DROP_Z

__all__ = ["ACTION_LIMITS", "DROP_Z", "OBS_DIM", "ACT_DIM", "PathTask", "TaskConfig",
           "StepResult", "observation", "reward"]

OBS_DIM = 17
ACT_DIM = 5
OBS_NAMES = (
    "robot_distance", "heading_error", "cross_track_error",
    "prev_v_e", "prev_w_e", "prev_v_fx", "prev_v_fy", "prev_w_f",
    "ego_heading_rel_payload", "payload_heading_rel_follower",
    "payload_x_in_ego", "payload_y_in_ego", "follower_x_in_payload", "follower_y_in_payload",
    "ego_follower_heading", "follower_x_in_ego", "follower_y_in_ego",
)
ACTION_NAMES = ("v_e", "w_e", "v_fx", "v_fy", "w_f")

DISTANCE_LIMITS = (0.5, 1.75)
CTE_LIMIT = 0.5
GOAL_RADIUS = 0.3
TIME_LIMIT = 60.0
SEARCH_WINDOW = 1.0  # m of arc length around the last nearest waypoint


@dataclass
class TaskConfig:
    obs_noise: float = 0.0  # sigma of Gaussian noise on observations (paper: 0.05)
    action_noise: float = 0.0  # sigma on actions
    time_limit: float = TIME_LIMIT

    @classmethod
    def for_evaluation(cls, path: Path) -> TaskConfig:
        """No noise; the paper's 60 s, or 4 s per metre on longer paths (0.25 m/s average)."""
        return cls(time_limit=max(TIME_LIMIT, 4.0 * path.length))


@dataclass
class StepResult:
    """Per-world arrays (B,) of one control step."""

    obs: np.ndarray  # (B, 17) noiseless observation
    reward: np.ndarray
    paper_cte: np.ndarray  # unsigned, the paper's metric
    paper_he: np.ndarray
    geo_cte: np.ndarray  # signed distance to the polyline
    geo_he: np.ndarray
    nearest: np.ndarray  # nearest waypoint index
    progress: np.ndarray  # arc length of the payload's projection
    done: np.ndarray  # any termination
    success: np.ndarray  # within GOAL_RADIUS of the last waypoint
    dropped: np.ndarray
    off_path: np.ndarray  # e_c >= 0.5
    bad_distance: np.ndarray
    timeout: np.ndarray


def observation(poses: np.ndarray, e_c, e_h, prev_action) -> np.ndarray:
    """The 17-vector from planar poses (B, 3, 3) = ego, follower, payload (x, y, yaw)."""
    ego, fol, pay = poses[:, 0], poses[:, 1], poses[:, 2]
    pay_in_ego = geometry.relative(ego, pay)
    fol_in_pay = geometry.relative(pay, fol)
    fol_in_ego = geometry.relative(ego, fol)
    d_r = np.hypot(fol_in_ego[:, 0], fol_in_ego[:, 1])
    return np.concatenate([
        d_r[:, None], np.asarray(e_h)[:, None], np.asarray(e_c)[:, None], prev_action,
        geometry.wrap_angle(ego[:, 2] - pay[:, 2])[:, None],
        geometry.wrap_angle(pay[:, 2] - fol[:, 2])[:, None],
        pay_in_ego[:, :2], fol_in_pay[:, :2], fol_in_ego[:, 2:3], fol_in_ego[:, :2],
    ], axis=1)


def reward(e_c, e_h, v_payload, action, prev_action, d_r, dropped, off_path) -> np.ndarray:
    """The paper's reward (its code): tracking x speed x smoothness, minus sparse penalties,
    clipped at zero."""
    smooth = np.exp(-0.05 * np.linalg.norm(action - prev_action, axis=1))
    r = 4.0 * np.exp(-7.0 * np.abs(e_c)) * np.exp(-3.0 * np.abs(e_h) / np.pi) * v_payload * smooth
    bad_distance = (d_r <= DISTANCE_LIMITS[0]) | (d_r >= DISTANCE_LIMITS[1])
    r = r - 4.0 * bad_distance - 10.0 * dropped - 10.0 * off_path
    return np.maximum(r, 0.0)


class PathTask:
    """Tracks B payloads along one path: errors, observation, reward, terminations."""

    def __init__(self, path: Path, batch: int = 1, config: TaskConfig | None = None,
                 control_dt: float = 0.02):
        self.path = path
        self.batch = batch
        self.config = config or TaskConfig()
        self.dt = control_dt
        self.prev_action = np.zeros((batch, ACT_DIM))
        self._hint = np.zeros(batch, dtype=np.int64)
        self._prev_xy = np.zeros((batch, 2))
        self._last: StepResult | None = None

    def reset(self, poses: np.ndarray, payload_z: np.ndarray, env_ids=None) -> StepResult:
        """Start (some of) the batch afresh; the nearest waypoint is searched globally."""
        ids = np.arange(self.batch) if env_ids is None else np.asarray(env_ids)
        self.prev_action[ids] = 0.0
        xy = poses[ids, 2, :2]
        # Prefer the start of the path (a closed path's start is also its end).
        near_start = self.path.nearest_index(xy, hint=0, window=SEARCH_WINDOW)
        far = np.hypot(*(self.path.points[near_start] - xy).T) > CTE_LIMIT
        self._hint[ids] = np.where(far, self.path.nearest_index(xy), near_start)
        self._prev_xy[ids] = poses[ids, 2, :2]
        return self.evaluate(poses, payload_z, time=np.zeros(self.batch), action=None)

    def evaluate(self, poses: np.ndarray, payload_z, time, action=None) -> StepResult:
        """Errors, observation, reward and terminations after a step with ``action``."""
        xy, yaw = poses[:, 2, :2], poses[:, 2, 2]
        cte, he, idx = self.path.paper_errors(xy, yaw, hint=self._hint, window=SEARCH_WINDOW)
        geo_cte, geo_he, s_proj = self.path.geometric_errors(xy, yaw, hint=idx,
                                                             window=SEARCH_WINDOW)
        self._hint = idx
        signed_cte = np.where(geo_cte >= 0.0, 1.0, -1.0) * cte
        prev = self.prev_action
        act = prev if action is None else np.asarray(action, dtype=float).reshape(self.batch, -1)
        obs = observation(poses, signed_cte, he, act)
        d_r = obs[:, 0]
        # Payload speed along the desired heading, from the change of position.
        vel = (xy - self._prev_xy) / self.dt
        desired = self.path.tangent_yaw[idx]
        v_payload = vel[:, 0] * np.cos(desired) + vel[:, 1] * np.sin(desired)
        self._prev_xy = xy.copy()
        dropped = np.asarray(payload_z) < DROP_Z
        off_path = cte >= CTE_LIMIT
        bad_distance = (d_r <= DISTANCE_LIMITS[0]) | (d_r >= DISTANCE_LIMITS[1])
        # Near the last waypoint *having come along the path* (a closed path starts there).
        success = ((self.path.distance_to_end(xy) <= GOAL_RADIUS)
                   & (s_proj >= self.path.length - 2 * GOAL_RADIUS))
        timeout = np.asarray(time) >= self.config.time_limit
        r = reward(cte, he, v_payload, act, prev, d_r, dropped, off_path)
        if action is not None:
            self.prev_action = act.copy()
        result = StepResult(obs=obs, reward=r, paper_cte=cte, paper_he=he, geo_cte=geo_cte,
                            geo_he=geo_he, nearest=idx, progress=s_proj,
                            done=dropped | off_path | bad_distance | success | timeout,
                            success=success, dropped=dropped, off_path=off_path,
                            bad_distance=bad_distance, timeout=timeout)
        self._last = result
        return result

    def noisy(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The observation a policy gets: with the configured Gaussian noise."""
        s = self.config.obs_noise
        return obs if s <= 0 else obs + rng.normal(0.0, s, obs.shape)

    def perturb_action(self, action: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        s = self.config.action_noise
        return action if s <= 0 else action + rng.normal(0.0, s, np.shape(action))
