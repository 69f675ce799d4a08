"""What :class:`~app.sim.world.World` reports: its state, a step's info, a bump."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Bump:
    x: float
    y: float
    yaw: float
    height: float
    length: float


@dataclass
class WorldState:
    """A snapshot; poses are (x, y, z, roll, pitch, yaw) in the world frame; ``qpos`` is a
    copy of MuJoCo's (what the browser draws, through ``mj_kinematics``)."""

    time: float
    qpos: np.ndarray
    ego: np.ndarray
    follower: np.ndarray
    payload: np.ndarray
    wheel_speeds: np.ndarray  # (2 robots, left/right) rad/s
    leg_lengths: np.ndarray  # (2 robots, left/right) m
    body_twists: np.ndarray  # executed (v, w) per robot: the firmware's, after its ramp
    dropped_lateral: float  # follower lateral velocity the action asked for but cannot do
    payload_on: dict[str, bool]
    dropped: bool

    def planar(self, name: str) -> np.ndarray:
        p = getattr(self, name)
        return np.array([p[0], p[1], p[5]])

    @property
    def payload_slip(self) -> np.ndarray:
        """(along, across) m: the payload on the bars (:func:`payload_on_bars`)."""
        return payload_on_bars(self.ego, self.follower, self.payload)


def payload_on_bars(ego, follower, payload) -> np.ndarray:
    """Where the payload's centre sits on the bars: (along, across) in metres in the
    carrying frame, whose origin is midway between the two bases and whose x axis points
    from the follower to the ego. It starts at about (0, 0) and moves as the payload slips.
    Poses are (..., 6) arrays (x, y, z, roll, pitch, yaw), so a whole recording at once
    works too; returns (..., 2)."""
    e, f, p = (np.asarray(a, dtype=float) for a in (ego, follower, payload))
    mid = 0.5 * (e[..., :2] + f[..., :2])
    axis = e[..., :2] - f[..., :2]
    norm = np.maximum(np.hypot(axis[..., 0], axis[..., 1]), 1e-9)
    ux, uy = axis[..., 0] / norm, axis[..., 1] / norm
    dx, dy = p[..., 0] - mid[..., 0], p[..., 1] - mid[..., 1]
    return np.stack([dx * ux + dy * uy, -dx * uy + dy * ux], axis=-1)


@dataclass
class StepInfo:
    ego_twist: tuple[float, float]
    follower_twist: tuple[float, float]
    dropped_lateral: float
    physics_error: str | None = None
    # The twists the firmware was given this period (the controller's, after the command's
    # clamp and the follower conversion), before its acceleration ramp; the two above are
    # what it executed after the ramp.
    ego_command: tuple[float, float] = (0.0, 0.0)
    follower_command: tuple[float, float] = (0.0, 0.0)


def _quat_to_rpy(q) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
