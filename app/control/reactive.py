"""A feedback controller that sees only the policy's 17 observations.

The classical baseline reads the path ahead (pure pursuit); the policy cannot, it gets the
paper's errors and relative poses. This controller closes the loop on exactly those numbers,
so a network can imitate it exactly (it is the teacher of the PPO warm start), and it shows
what error feedback alone achieves.

* Steering: Stanley-like on the payload. The ego turns to bring its own heading error
  (path heading minus ego yaw = e_h - heading of ego relative to payload) towards
  ``-atan(k_c e_c)``, the heading that closes the cross-track error.
* Formation: the follower follows the leader: it steers at the ego and holds the spacing;
  its body twist goes out as the policy's relative twist through the adjoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app import geometry
from app.control.base import ControlInput, Controller
from app.task import ACTION_LIMITS


@dataclass
class ReactiveConfig:
    speed: float = 0.4
    heading_gain: float = 3.0  # rad/s per rad
    cross_gain: float = 2.5  # 1/m inside the atan
    follow_gain: float = 3.0  # follower: rad/s per rad of bearing to the ego
    spacing: float = 0.55
    spacing_gain: float = 2.0  # (m/s) per m
    slow_on_error: float = 2.0  # speed scale 1 / (1 + k |heading error|)


def reactive_action(obs: np.ndarray, c: ReactiveConfig, signed_cte: float | None = None
                    ) -> np.ndarray:
    """``obs``: the paper's 17 inputs; ``signed_cte``: the side of the path (+ left), which
    the paper's unsigned e_c lacks (without it the unsigned value is used)."""
    d_r, e_h = obs[0], obs[1]
    e_c = obs[2] if signed_cte is None else signed_cte
    ego_rel_payload = obs[8]
    xf, yf, psi = obs[15], obs[16], -obs[14]  # follower in the ego frame (14: yaw_e - yaw_f)
    ego_heading_err = geometry.wrap_angle(e_h - ego_rel_payload)
    steer = float(geometry.wrap_angle(ego_heading_err - math.atan(c.cross_gain * e_c)))
    v_e = c.speed / (1.0 + c.slow_on_error * abs(steer))
    w_e = c.heading_gain * steer
    # The ego seen from the follower.
    cs, sn = math.cos(psi), math.sin(psi)
    ex, ey = -(cs * xf + sn * yf), sn * xf - cs * yf
    bearing = math.atan2(ey, ex)
    v_f = v_e * math.cos(bearing) + c.spacing_gain * (d_r - c.spacing)
    w_f = c.follow_gain * bearing
    rel = geometry.relative_twist(np.array([xf, yf, psi]), np.array([v_f, 0.0, w_f]))
    cmd = np.array([v_e, w_e, rel[0], rel[1], rel[2]])
    return np.clip(cmd, -ACTION_LIMITS, ACTION_LIMITS)


class ReactiveController(Controller):
    name = "reactive"

    def __init__(self, config: ReactiveConfig | None = None):
        self.config = config or ReactiveConfig()

    def act(self, inp: ControlInput) -> np.ndarray:
        signed = None if inp.extra is None else float(inp.extra[0])
        return reactive_action(np.asarray(inp.obs, dtype=float), self.config, signed)
