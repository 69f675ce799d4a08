"""The one controller interface: read a :class:`ControlInput`, return the 5-vector command.

Every controller (policy, baseline, manual teleop, an external one over ROS) emits the
policy's action: ego body twist (v_e, w_e) and the follower's twist relative to the ego in
the ego frame (v_fx, v_fy, w_f). Whatever drives the robots is interchangeable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app import geometry
from app.paths import TrackedPath
from app.task import ACTION_LIMITS


@dataclass
class ControlInput:
    time: float
    poses: np.ndarray  # (3, 3): ego, follower, payload as (x, y, yaw)
    obs: np.ndarray  # (17,) the paper node's inputs (with noise if the task adds it)
    path: TrackedPath | None
    extra: np.ndarray | None = None  # (9,) signed cross-track error + path preview (task.py)


class Controller:
    name = "controller"
    # How the follower's part of the command becomes its body twist (geometry.follower_command):
    # a policy trained for the paper's node says "paper_node" in its card.
    follower_conversion = "adjoint"

    def reset(self) -> None:
        """Forget internal state (a new episode or a new path)."""

    def act(self, inp: ControlInput) -> np.ndarray:
        raise NotImplementedError


class IdleController(Controller):
    name = "idle"

    def act(self, inp: ControlInput) -> np.ndarray:
        return np.zeros(5)


def command_from_body_twists(poses: np.ndarray, ego: tuple[float, float],
                             follower: tuple[float, float]) -> np.ndarray:
    """The 5-vector that makes the robots execute these body twists (v, w): the follower's
    part is its body twist mapped to the ego frame (the inverse of the paper's eq. 4)."""
    rel = geometry.relative_twist(geometry.relative(poses[0], poses[1]),
                                  np.array([follower[0], 0.0, follower[1]]))
    cmd = np.array([ego[0], ego[1], rel[0], rel[1], rel[2]])
    return np.clip(cmd, -ACTION_LIMITS, ACTION_LIMITS)
