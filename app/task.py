"""The path-carrying task: observation, reward (app/reward.py) and terminations, shared by
every front end.

Training (a batch of worlds), evaluation, the browser and the ROS bridge (one world) all
call the same :class:`PathTask`, so the policy sees the same numbers everywhere. Everything
is an array over a batch of B worlds; a single world is B = 1.

Observation ``obs`` (17): exactly the inputs of the paper's real-robot ONNX node, in its
order and conventions (DESIGN.md, "The paper's real-robot node"):
 0 d_r   robot distance                  8 yaw_e - yaw_p
 1 e_h   heading error (paper)           9 yaw_p - yaw_f
 2 e_c   cross-track error (paper)      10-11 payload position in the ego frame
 3-7     previous action (5, clipped)   12-13 follower position in the payload frame
                                        14 yaw_e - yaw_f
                                        15-16 follower position in the ego frame
``e_c`` is the unsigned distance to the nearest waypoint, as the node passes it. Angles are
wrapped to [-pi, pi] (the node does not wrap; on paths whose heading stays inside
(-pi/2, pi/2) and normal formations the two agree).

``extra`` (9): what a policy may get beyond the paper's inputs (the ``preview`` layout of
:mod:`app.rl.layouts`): the signed cross-track error (+ left of the path) and the path
ahead, four points at PREVIEW_AHEAD metres of arc length past the nearest waypoint, in the
payload frame (x, y each).

One action pipeline (:func:`sanitize_action`, :func:`perturb_action`) and one observation
noise (:func:`observation_noise`) serve every front end: the previous action in the
observation is the clipped action that was sent, never the noisy one the world executed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from app import geometry
from app.arrays import is_torch, namespace
from app.paths import TrackedPath
from app.reward import (  # the reward's names are the task's too (a task has one reward)
    BALANCE_SCALE,
    CLOSING_SCALE_RANGE,
    DISTANCE_LIMITS,
    FAILURE_PENALTY,
    FAILURE_PENALTY_RANGE,
    FORMATION_DISTANCE,
    FORMATION_SCALE,
    HEADING_SCALE,
    PRECISE_SETTINGS,
    REWARDS,
    SPEED_CAP,
    SPEED_CAP_RANGE,
    precise_settings,
    reward_terms,
)
from app.side import split
from app.sim.world import ACTION_LIMITS, DROP_Z

__all__ = ["ACTION_LIMITS", "DROP_Z", "OBS_DIM", "EXTRA_DIM", "ACT_DIM", "PathTask",
           "TaskConfig", "StepResult", "observation", "sanitize_action", "perturb_action",
           "node_action_from_follower_speed", "FOLLOWER_ACTIONS",
           "observation_noise", "REWARDS", "SPEED_CAP", "SPEED_CAP_RANGE",
           "FAILURE_PENALTY", "FAILURE_PENALTY_RANGE", "CLOSING_SCALE_RANGE", "DISTANCE_LIMITS",
           "FORMATION_DISTANCE", "FORMATION_SCALE", "BALANCE_SCALE", "HEADING_SCALE",
           "reward_terms", "precise_settings"]

OBS_DIM = 17
EXTRA_DIM = 9
ACT_DIM = 5
OBS_NAMES = (
    "robot_distance", "heading_error", "cross_track_error",
    "prev_v_e", "prev_w_e", "prev_v_fx", "prev_v_fy", "prev_w_f",
    "ego_heading_rel_payload", "payload_heading_rel_follower",
    "payload_x_in_ego", "payload_y_in_ego", "follower_x_in_payload", "follower_y_in_payload",
    "ego_follower_heading", "follower_x_in_ego", "follower_y_in_ego",
)
PREVIEW_AHEAD = (0.25, 0.5, 1.0, 1.5)  # m of arc length past the nearest waypoint
EXTRA_NAMES = ("signed_cross_track_error",) + tuple(
    f"path_{axis}_{d:g}m_in_payload" for d in PREVIEW_AHEAD for axis in ("x", "y"))
ACTION_NAMES = ("v_e", "w_e", "v_fx", "v_fy", "w_f")

CTE_LIMIT = 0.5
GOAL_RADIUS = 0.3
TIME_LIMIT = 60.0
SEARCH_WINDOW = 1.0  # m of arc length around the last nearest waypoint


def sanitize_action(raw) -> np.ndarray:
    """What is sent: a (..., 5) command with NaN/inf made 0 and clipped to the limits (the
    paper node's clip). The observation's previous action is this. (numpy or torch, like
    every action and noise function here.)"""
    xp = namespace(raw)
    a = xp.nan_to_num(xp.asarray(raw, dtype=float), nan=0.0, posinf=0.0, neginf=0.0)
    return xp.clip(a, -ACTION_LIMITS, ACTION_LIMITS)


FOLLOWER_ACTIONS = ("relative", "speed", "speed_side")
YAW_RATES = ("absolute", "delta")
PREV_ACTION = slice(3, 8)  # the previous action's place in the 17 inputs
# Inputs of the paper node's 17 that its follower formula depends on (OBS_NAMES).
_D, _XFE, _YFE = 14, 15, 16


def node_action_from_follower_speed(action, obs, side=None) -> np.ndarray:
    """The paper node's 5 outputs from a policy's (v_e, w_e, v_f, unused, w_f), where v_f is
    the follower's forward speed itself: the node's formula inverted.

    The node drives the follower at ((v_fx + v_fy) - (B + D)) / (cos d - sin d), with
    B + D = w_f (y_fe - x_fe) (the follower's position in the ego frame, inputs 15-16) and
    d = yaw_e - yaw_f (input 14). Near d = 45 deg (a left turn of 0.8 m radius has 40 deg)
    that divides by almost zero, so a policy whose outputs are v_fx and v_fy must place
    their sum to the millimetre and any exploration or actuation noise on them reaches the
    follower 7x larger. A policy that outputs v_f and this map (exported inside its
    network, so the node is unchanged) sets v_fx = v_fy = ((cos d - sin d) v_f +
    w_f (y_fe - x_fe)) / 2, which the node turns back into v_f exactly.

    ``side`` (a ``speed_side`` policy, app/side.py): the estimate of the signed cross-track
    error to carry in v_fx - v_fy, which the node does not act on.
    """
    xp = namespace(action, obs)
    a = sanitize_action(action)  # the node clips w_f; the map must use the clipped one
    o = xp.asarray(obs, dtype=float)
    d = o[..., _D]
    half = 0.5 * (a[..., 2] * (xp.cos(d) - xp.sin(d)) + a[..., 4] * (o[..., _YFE] - o[..., _XFE]))
    v_fx = v_fy = half
    if side is not None:
        v_fx, v_fy = split(half, xp.asarray(side, dtype=float), float(ACTION_LIMITS[2]))
    return xp.stack([a[..., 0], a[..., 1], v_fx, v_fy, a[..., 4]], axis=-1)


def yaw_rates_from_delta(action, obs) -> np.ndarray:
    """A ``--yaw-rate delta`` policy's (..., 5) output with the previous step's w_e and w_f
    (inputs 4 and 7 of the 17, the clipped command sent) added to its own w_e and w_f: the
    network outputs how much each yaw rate changes, so a steady turn needs no heading error
    to hold its yaw rate. The 17 inputs carry the last command exactly, so the node needs no
    state for this. Tried because the paper-layout policies held the payload 0.13 rad
    behind the path in a steady 0.8 m turn; two seeds with it settled at the same heading
    error (policies/TRAINING_LOG.md): the cause is the payload's yaw on the robots (BALANCE_SCALE),
    not a proportional controller's steady-state error."""
    xp = namespace(action, obs)
    a = xp.copy(xp.asarray(action, dtype=float))
    o = xp.asarray(obs, dtype=float)
    a[..., 1] += o[..., PREV_ACTION.start + 1]
    a[..., 4] += o[..., PREV_ACTION.start + 4]
    return a


def gaussian(rng, sigma: float, like):
    """Noise of ``sigma`` shaped like ``like``: from a numpy Generator, or for a torch
    tensor from a ``torch.Generator`` on its device (the Warp env's)."""
    if not is_torch(like):
        return rng.normal(0.0, sigma, np.shape(like))
    import torch

    return sigma * torch.randn(like.shape, generator=rng, dtype=like.dtype, device=like.device)


def perturb_action(sent: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """What the world executes: the sent action with Gaussian actuation noise, clipped."""
    if sigma <= 0:
        return sent
    return namespace(sent).clip(sent + gaussian(rng, sigma, sent), -ACTION_LIMITS,
                                ACTION_LIMITS)


def observation_noise(x: np.ndarray, sigma: float, rng: np.random.Generator,
                      exact: slice | None = None) -> np.ndarray:
    """Gaussian sensor noise on observations (the same for obs and extra). ``exact``: the
    columns that are not measured (``PREV_ACTION`` in the 17: the node's own last command,
    which it knows exactly, and a ``speed_side`` policy's memory) get none."""
    if sigma <= 0:
        return x
    noise = gaussian(rng, sigma, x)
    if exact is not None:
        noise[..., exact] = 0.0
    return x + noise



@dataclass
class TaskConfig:
    obs_noise: float = 0.0  # sigma of Gaussian noise on observations (paper: 0.05)
    action_noise: float = 0.0  # sigma on actions
    time_limit: float = TIME_LIMIT
    reward: str = "paper"  # "paper" (the paper's code) or "precise" (see reward_terms)
    distance_weight: float = 0.0  # precise only: share of the reward that holds the formation
    balance_weight: float = 0.0  # precise only: share that keeps the payload's yaw balanced
    heading_weight: float = 0.0  # precise only: share that pays for the heading alone
    speed_cap: float = SPEED_CAP  # precise only: m/s along the path beyond which it pays no more
    failure_penalty: float = FAILURE_PENALTY  # precise only: the cost of the failing step
    closing_scale: float = FORMATION_SCALE  # precise only: formation scale below 0.55 m

    def __post_init__(self) -> None:
        if self.reward not in REWARDS:
            raise ValueError(f"reward: expected one of {', '.join(REWARDS)}, got {self.reward!r}")
        for name, (low, high), default, unit in PRECISE_SETTINGS:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and low <= value <= high):
                raise ValueError(f"{name}: must be {low:g} to {high:g}{unit}, got {value!r}")
            if value != default and self.reward != "precise":
                raise ValueError(f"{name}: the paper's reward is kept exactly; use it with "
                                 "the precise reward")

    @classmethod
    def for_evaluation(cls, path: TrackedPath) -> TaskConfig:
        """No noise; the paper's 60 s, or 4 s per metre on longer paths (0.25 m/s average)."""
        return cls(time_limit=max(TIME_LIMIT, 4.0 * path.length))


@dataclass
class StepResult:
    """Per-world arrays (B,) of one control step."""

    obs: np.ndarray  # (B, 17) noiseless observation, the paper node's inputs
    extra: np.ndarray  # (B, 9) signed cross-track error and the path preview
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
    reward_terms: dict[str, np.ndarray] = field(default_factory=dict)


def observation(poses: np.ndarray, e_c, e_h, prev_action) -> np.ndarray:
    """The paper node's 17 inputs from planar poses (B, 3, 3) = ego, follower, payload."""
    xp = namespace(poses)
    ego, fol, pay = poses[:, 0], poses[:, 1], poses[:, 2]
    pay_in_ego = geometry.relative(ego, pay)
    fol_in_pay = geometry.relative(pay, fol)
    fol_in_ego = geometry.relative(ego, fol)
    d_r = xp.hypot(fol_in_ego[:, 0], fol_in_ego[:, 1])
    return xp.concatenate([
        d_r[:, None], xp.asarray(e_h)[:, None], xp.asarray(e_c)[:, None], prev_action,
        geometry.wrap_angle(ego[:, 2] - pay[:, 2])[:, None],
        geometry.wrap_angle(pay[:, 2] - fol[:, 2])[:, None],
        pay_in_ego[:, :2], fol_in_pay[:, :2],
        geometry.wrap_angle(ego[:, 2] - fol[:, 2])[:, None], fol_in_ego[:, :2],
    ], axis=1)


def path_preview(path: TrackedPath, payload: np.ndarray, nearest: np.ndarray,
                 part: np.ndarray | None = None) -> np.ndarray:
    """Points PREVIEW_AHEAD metres past the nearest waypoint, in the payload frame (B, 8);
    past the end the path is continued straight along its last tangent. ``part``: each
    row's part of a joined path (TrackedPath.joined)."""
    xp = namespace(payload)
    s_q = path.s[nearest][:, None] + xp.asarray(PREVIEW_AHEAD)[None, :]
    if part is None:
        length, end_yaw = path.length, path.tangent_yaw[-1]
        pts = path.point_at(xp.minimum(s_q, length).ravel()).reshape(*s_q.shape, 2)
    else:
        length, end_yaw = path.lengths[part][:, None], path.end_yaw[part][:, None]
        rows = xp.repeat(part, s_q.shape[1])
        pts = path.point_at(xp.minimum(s_q, length).ravel(), rows).reshape(*s_q.shape, 2)
    over = xp.maximum(s_q - length, 0.0)
    pts = pts + over[..., None] * xp.stack([xp.cos(end_yaw), xp.sin(end_yaw)], axis=-1)
    d = pts - payload[:, None, :2]
    c, s = xp.cos(payload[:, 2])[:, None], xp.sin(payload[:, 2])[:, None]
    x, y = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
    return xp.stack([x, y], axis=-1).reshape(len(payload), -1)


class PathTask:
    """Tracks B payloads along one path: errors, observation, reward, terminations."""

    def __init__(self, path: TrackedPath, batch: int = 1, config: TaskConfig | None = None,
                 control_dt: float = 0.02, part: np.ndarray | None = None):
        """``path`` may be joined (TrackedPath.joined): ``part`` then says which of its
        paths each of the B worlds follows, and one call evaluates them all. A path on a
        torch device (TrackedPath.to_torch) makes a task whose inputs, state and results are
        tensors there (app/arrays.py: the same code)."""
        self.path = path
        self.batch = batch
        self.xp = xp = namespace(path.points)
        if path.parts > 1 and part is None:
            raise ValueError("PathTask on a joined path needs the part of each world")
        self.part = None if part is None else xp.asarray(part, dtype=xp.int64).reshape(batch)
        self._length = path.length if self.part is None else path.lengths[self.part]
        self.config = config or TaskConfig()
        self.dt = control_dt
        self.prev_action = xp.zeros((batch, ACT_DIM))
        self._hint = xp.zeros(batch, dtype=xp.int64)
        self._prev_xy = xp.zeros((batch, 2))
        self._last: StepResult | None = None

    def set_part(self, env_ids, part) -> None:
        """Worlds ``env_ids`` follow parts ``part`` of the joined path from now on (call it
        before their :meth:`reset`)."""
        xp = self.xp
        ids, part = xp.asarray(env_ids), xp.asarray(part, dtype=xp.int64)
        self.part[ids] = part
        self._length[ids] = self.path.lengths[part]

    def reset(self, poses: np.ndarray, payload_z: np.ndarray, env_ids=None) -> StepResult:
        """Start (some of) the batch afresh; the nearest waypoint is searched globally.
        The returned result is the whole batch's, with the others' state unchanged."""
        xp = self.xp
        ids = xp.arange(self.batch) if env_ids is None else xp.asarray(env_ids)
        self.prev_action[ids] = 0.0
        xy = poses[ids, 2, :2]
        part = None if self.part is None else self.part[ids]
        start = 0 if part is None else self.path.part_start[part]
        # Prefer the start of the path (a closed path's start is also its end).
        near_start = self.path.nearest_index(xy, hint=start, window=SEARCH_WINDOW, part=part)
        off = self.path.points[near_start] - xy
        far = xp.hypot(off[:, 0], off[:, 1]) > CTE_LIMIT
        self._hint[ids] = xp.where(far, self.path.nearest_index(xy, part=part), near_start)
        self._prev_xy[ids] = poses[ids, 2, :2]
        prev_xy = xp.copy(self._prev_xy)
        r = self.evaluate(poses, payload_z, time=xp.zeros(self.batch), action=None)
        self._prev_xy = prev_xy
        return r

    def evaluate(self, poses: np.ndarray, payload_z, time, action=None) -> StepResult:
        """Errors, observation, reward and terminations after a step with ``action`` (the
        sanitized action that was sent; None: no step, the previous action stays)."""
        xp = self.xp
        xy, yaw = poses[:, 2, :2], poses[:, 2, 2]
        cte, he, idx = self.path.paper_errors(xy, yaw, hint=self._hint, window=SEARCH_WINDOW,
                                              part=self.part)
        geo_cte, geo_he, s_proj = self.path.geometric_errors(xy, yaw, hint=idx,
                                                             window=SEARCH_WINDOW, part=self.part)
        self._hint = idx
        signed_cte = xp.where(geo_cte >= 0.0, 1.0, -1.0) * cte
        prev = self.prev_action
        act = prev if action is None else xp.asarray(action, dtype=float).reshape(self.batch, -1)
        obs = observation(poses, cte, he, act)
        extra = xp.concatenate(
            [signed_cte[:, None], path_preview(self.path, poses[:, 2], idx, self.part)], axis=1)
        d_r = obs[:, 0]
        vel = (xy - self._prev_xy) / self.dt
        desired = self.path.tangent_yaw[idx]
        v_along = vel[:, 0] * xp.cos(desired) + vel[:, 1] * xp.sin(desired)
        v_forward = vel[:, 0] * xp.cos(yaw) + vel[:, 1] * xp.sin(yaw)
        self._prev_xy = xp.copy(xy)
        dropped = xp.asarray(payload_z) < DROP_Z
        off_path = cte >= CTE_LIMIT
        bad_distance = (d_r <= DISTANCE_LIMITS[0]) | (d_r >= DISTANCE_LIMITS[1])
        # Near the last waypoint *having come along the path* (a closed path starts there).
        success = ((self.path.distance_to_end(xy, self.part) <= GOAL_RADIUS)
                   & (s_proj >= self._length - 2 * GOAL_RADIUS))
        timeout = xp.asarray(time) >= self.config.time_limit
        terms = reward_terms(self.config.reward, e_c=cte, e_h=he, geo_cte=geo_cte,
                             geo_he=geo_he, v_forward=v_forward, v_along=v_along, action=act,
                             prev_action=prev, d_r=d_r, dropped=dropped, off_path=off_path,
                             imbalance=obs[:, 8] - obs[:, 9],
                             **precise_settings(self.config))
        if action is not None:
            self.prev_action = xp.copy(act)
        result = StepResult(obs=obs, extra=extra, reward=terms["total"], paper_cte=cte,
                            paper_he=he, geo_cte=geo_cte, geo_he=geo_he, nearest=idx,
                            progress=s_proj,
                            done=dropped | off_path | bad_distance | success | timeout,
                            success=success, dropped=dropped, off_path=off_path,
                            bad_distance=bad_distance, timeout=timeout, reward_terms=terms)
        self._last = result
        return result
