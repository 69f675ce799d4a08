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
    body_twists: np.ndarray  # executed (v, w) per robot, as commanded to the firmware
    dropped_lateral: float  # follower lateral velocity the action asked for but cannot do
    payload_on: dict[str, bool]
    dropped: bool

    def planar(self, name: str) -> np.ndarray:
        p = getattr(self, name)
        return np.array([p[0], p[1], p[5]])


@dataclass
class StepInfo:
    ego_twist: tuple[float, float]
    follower_twist: tuple[float, float]
    dropped_lateral: float
    physics_error: str | None = None


def _quat_to_rpy(q) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
