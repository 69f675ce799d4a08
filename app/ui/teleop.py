"""Manual twist teleop as a :class:`Controller`: hold to drive, stop on release.

The browser has no key-up events, so a drive command lives for :attr:`TeleopConfig.timeout`
seconds (0.5 s, diff_drive_controller's default) unless refreshed: a held key refreshes it
through keyboard auto-repeat, a pad button press drives for one timeout, and a mouse drag on
the drive handle holds it until the drag ends. Commands reach the robots at the fixed
50 Hz control rate, through linear, interruptible acceleration ramps.

The follower either keeps formation (it steers towards the ego like a trailer and holds
the spacing) or is driven by its own relative twist (the policy's v_fx, v_fy, w_f). Either
way, when the drive stops the whole pair stops.

All methods are called on the physics thread (the runner's command queue), so there is no
locking here.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from app import geometry
from app.control.base import ControlInput, Controller, command_from_body_twists
from app.task import ACTION_LIMITS

FOLLOWER_MODES = ("formation", "relative")


@dataclass
class TeleopConfig:
    timeout: float = 0.5  # s without a refresh before the drive stops
    max_v: float = 0.3  # m/s at full stick
    max_w: float = 0.6  # rad/s at full stick
    accel: float = 1.0  # m/s^2 ramp on linear commands
    yaw_accel: float = 3.0  # rad/s^2 ramp on angular commands
    spacing: float = 0.55  # m, the formation's robot distance
    k_distance: float = 2.0  # (m/s) per m of spacing error
    k_heading: float = 3.0  # (rad/s) per rad the follower points away from the ego
    dt: float = 0.02


def _clamp(x: float, lo: float, hi: float) -> float:
    if not math.isfinite(x):
        return 0.0
    return lo if x < lo else hi if x > hi else x


def _ramp(current: float, target: float, step: float) -> float:
    return current + _clamp(target - current, -step, step)


def formation_twist(poses: np.ndarray, ego_v: float, spacing: float,
                    k_distance: float = 2.0, k_heading: float = 3.0) -> tuple[float, float]:
    """The follower's body twist (v, w) that keeps it ``spacing`` behind the ego, pointing
    at it (a trailer): forward at the ego's speed projected on the line between them, plus
    a spacing correction, and turning towards the ego."""
    rel = geometry.relative(poses[1], poses[0])  # ego in the follower's frame
    alpha = math.atan2(rel[1], rel[0])
    dist = math.hypot(rel[0], rel[1])
    v = ego_v * math.cos(alpha) + k_distance * (dist - spacing)
    w = k_heading * alpha
    return (_clamp(v, -ACTION_LIMITS[0], ACTION_LIMITS[0]),
            _clamp(w, -ACTION_LIMITS[1], ACTION_LIMITS[1]))


class TeleopController(Controller):
    name = "manual"

    def __init__(self, config: TeleopConfig | None = None, clock=time.monotonic):
        self.config = config or TeleopConfig()
        self.clock = clock
        self.follower_mode = "formation"
        self.relative = (0.0, 0.0, 0.0)  # v_fx, v_fy, w_f (the follower's own twist)
        self._stick = (0.0, 0.0)  # forward, turn in [-1, 1]
        self._deadline = -math.inf
        self._held = False
        self._cmd = np.zeros(5)  # the ramped command (v_e, w_e, v_fx, v_fy, w_f)
        self._follower = (0.0, 0.0)  # ramped follower body twist (formation mode)

    # --------------------------------------------------------------- driver intent
    def drive(self, forward: float, turn: float, hold: bool = False) -> None:
        """Drive with the stick at (forward, turn) in [-1, 1] for one timeout; ``hold``
        keeps it until :meth:`release` (a mouse drag)."""
        self._stick = (_clamp(float(forward), -1.0, 1.0), _clamp(float(turn), -1.0, 1.0))
        self._held = bool(hold)
        self._deadline = self.clock() + self.config.timeout

    def release(self) -> None:
        """Stop driving (the ramps bring the robots to rest)."""
        self._held = False
        self._deadline = -math.inf
        self._stick = (0.0, 0.0)

    def stop(self) -> None:
        """The big STOP: everything to zero now, including the follower's relative twist."""
        self.release()
        self.relative = (0.0, 0.0, 0.0)
        self._cmd[:] = 0.0
        self._follower = (0.0, 0.0)

    def set_limits(self, max_v: float | None = None, max_w: float | None = None) -> None:
        if max_v is not None:
            self.config.max_v = _clamp(float(max_v), 0.0, float(ACTION_LIMITS[0]))
        if max_w is not None:
            self.config.max_w = _clamp(float(max_w), 0.0, float(ACTION_LIMITS[1]))

    def set_follower(self, mode: str | None = None, relative=None) -> None:
        if mode is not None:
            if mode not in FOLLOWER_MODES:
                raise ValueError(f"follower mode: expected one of {', '.join(FOLLOWER_MODES)}, "
                                 f"got {mode!r}")
            self.follower_mode = mode
        if relative is not None:
            lim = ACTION_LIMITS[2:]
            vals = [float(v) for v in relative]
            if len(vals) != 3:
                raise ValueError("relative twist: need 3 numbers (v_fx, v_fy, w_f)")
            self.relative = tuple(_clamp(v, -lo, lo) for v, lo in zip(vals, lim, strict=True))

    @property
    def active(self) -> bool:
        return self._held or self.clock() < self._deadline

    @property
    def stick(self) -> tuple[float, float]:
        return self._stick if self.active else (0.0, 0.0)

    @property
    def target(self) -> tuple[float, float]:
        """The ego twist the driver asks for now (before the ramps)."""
        f, t = self.stick
        return f * self.config.max_v, t * self.config.max_w

    # ------------------------------------------------------------------ controller
    def reset(self) -> None:
        self.release()
        self._cmd[:] = 0.0
        self._follower = (0.0, 0.0)

    def act(self, inp: ControlInput) -> np.ndarray:
        c = self.config
        active = self.active
        if not active:
            self._stick = (0.0, 0.0)
        tv, tw = self.target
        dv, dw = c.accel * c.dt, c.yaw_accel * c.dt
        v = _ramp(self._cmd[0], tv, dv)
        w = _ramp(self._cmd[1], tw, dw)
        if self.follower_mode == "relative":
            rel = self.relative if active else (0.0, 0.0, 0.0)
            out = np.array([v, w,
                            _ramp(self._cmd[2], rel[0], dv),
                            _ramp(self._cmd[3], rel[1], dv),
                            _ramp(self._cmd[4], rel[2], dw)])
        else:
            if active or abs(v) > 1e-9 or abs(w) > 1e-9:
                fv, fw = formation_twist(inp.poses, v, c.spacing, c.k_distance, c.k_heading)
            else:
                fv, fw = 0.0, 0.0
            fv = _ramp(self._follower[0], fv, dv)
            fw = _ramp(self._follower[1], fw, dw)
            self._follower = (fv, fw)
            out = command_from_body_twists(inp.poses, (v, w), (fv, fw))
        self._cmd = np.clip(out, -ACTION_LIMITS, ACTION_LIMITS)
        return self._cmd.copy()
