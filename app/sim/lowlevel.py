"""The robots' own low-level controller: what the Diablo firmware does for the paper.

Body twist (v, w) -> wheel speed targets by differential-drive kinematics, through linear
acceleration ramps (a step in wheel speed saturates the wheel torque and spins the wheels);
leg length -> hip/knee targets with j2 = -2 j1, with a slow integral against the load's sag;
roll levelling, which lengthens one leg and shortens the other to keep the base level when
one wheel is on a bump.

It runs once per 50 Hz control period for each robot, in plain floats: it sits on the
physics hot path, where numpy's per-call cost on 2-vectors would dominate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.model import dimensions as D

# What the joint limits allow for the leg length (j1 within HIP_LIMITS).
LEG_ABS_MIN = D.leg_length_for_hip(D.HIP_LIMITS[1]) + 1e-3
LEG_ABS_MAX = D.leg_length_for_hip(D.HIP_LIMITS[0]) - 1e-3
_COS_MIN, _COS_MAX = math.cos(D.HIP_LIMITS[1]), math.cos(D.HIP_LIMITS[0])
# Leg joint gains are tuned for mid height and scaled by (sin j1 / this)^2, which keeps the
# vertical stiffness the same at every leg length: a near-straight leg with mid-height gains
# is stiff enough to chatter at 200 Hz physics.
_GAIN_REF = math.sin(D.hip_angle_for_leg(D.LEG_MID))
_INV_2LINK = 1.0 / (2 * D.LINK)
_LEVEL_SPAN = LEG_ABS_MAX - LEG_ABS_MIN


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


@dataclass
class LowLevelConfig:
    max_accel: float = 2.0  # m/s^2, forward speed ramp
    max_yaw_accel: float = 8.0  # rad/s^2
    max_forward: float = D.MAX_FORWARD
    max_yaw_rate: float = D.MAX_YAW_RATE
    roll_levelling: bool = True
    roll_gain: float = 0.6  # fraction of the measured roll removed per control period
    roll_deadband: float = 0.006  # rad: the levelling ignores roll this small (no chatter)
    roll_filter: float = 0.5  # weight of the newest roll sample in the low-pass filter
    leg_integral_gain: float = 0.2  # fraction of the leg-length error added per period
    leg_rate: float = 0.3  # m/s: leg height changes are ramped (a drop makes the payload hop)


class RobotFirmware:
    """One robot's low-level controller state."""

    def __init__(self, config: LowLevelConfig, control_dt: float):
        self.config = config
        self.dt = control_dt
        self.reset(D.LEG_MAX)

    def reset(self, leg_target: float) -> None:
        self.v = 0.0  # ramped forward speed (what the wheels are asked for)
        self.w = 0.0
        self.level_diff = 0.0  # left minus right leg length
        self.roll = 0.0  # low-passed base roll
        self.bias = [0.0, 0.0]  # integral action per leg
        self.leg_target = leg_target  # what the user asked for
        self.leg = leg_target  # the ramped target the legs follow

    def wheel_speeds(self, v_cmd: float, w_cmd: float) -> tuple[float, float]:
        """Ramp towards the commanded twist; returns (left, right) wheel speeds in rad/s."""
        c = self.config
        v_cmd = _clip(v_cmd, -c.max_forward, c.max_forward)
        w_cmd = _clip(w_cmd, -c.max_yaw_rate, c.max_yaw_rate)
        dv, dw = c.max_accel * self.dt, c.max_yaw_accel * self.dt
        self.v += _clip(v_cmd - self.v, -dv, dv)
        self.w += _clip(w_cmd - self.w, -dw, dw)
        half = 0.5 * D.TRACK_WIDTH * self.w
        return (self.v - half) / D.WHEEL_RADIUS, (self.v + half) / D.WHEEL_RADIUS

    def gain_scale(self) -> float:
        """Leg joint gain scale for the current (ramped) leg length (see ``_GAIN_REF``)."""
        s = math.sin(math.acos(_clip(self.leg * _INV_2LINK, _COS_MIN, _COS_MAX)))
        return _clip((s / _GAIN_REF) ** 2, 0.02, 2.0)

    def legs(self, roll: float, measured_left: float, measured_right: float
             ) -> tuple[float, float]:
        """Hip angles (left, right) from the leg target, the base roll and the measured leg
        lengths; the knees follow as j2 = -2 j1."""
        c = self.config
        if c.roll_levelling:
            # Integral action on the filtered roll outside a deadband: small roll is leg and
            # contact noise, and integrating it makes a near-straight leg chatter.
            self.roll += c.roll_filter * (roll - self.roll)
            excess = abs(self.roll) - c.roll_deadband
            if excess > 0.0:
                step = c.roll_gain * D.TRACK_WIDTH * math.tan(math.copysign(excess, self.roll))
                self.level_diff = _clip(self.level_diff - step, -_LEVEL_SPAN, _LEVEL_SPAN)
        else:
            self.level_diff = 0.0
        dl = c.leg_rate * self.dt
        self.leg += _clip(self.leg_target - self.leg, -dl, dl)
        left = self.leg + 0.5 * self.level_diff
        right = self.leg - 0.5 * self.level_diff
        # Keep both legs reachable, preserving the difference (the levelling) first.
        shift = max(0.0, max(left, right) - LEG_ABS_MAX) - max(0.0, LEG_ABS_MIN - min(left, right))
        left = _clip(left - shift, LEG_ABS_MIN, LEG_ABS_MAX)
        right = _clip(right - shift, LEG_ABS_MIN, LEG_ABS_MAX)
        # Integral action with anti-windup: the command never goes past what the joint
        # limits allow (integrating into the hip limit at full height makes the leg bounce).
        k = c.leg_integral_gain
        bl = self.bias[0] = _clip(self.bias[0] + k * (left - measured_left),
                                  max(-0.02, LEG_ABS_MIN - left), min(0.02, LEG_ABS_MAX - left))
        br = self.bias[1] = _clip(self.bias[1] + k * (right - measured_right),
                                  max(-0.02, LEG_ABS_MIN - right),
                                  min(0.02, LEG_ABS_MAX - right))
        return (math.acos(_clip((left + bl) * _INV_2LINK, _COS_MIN, _COS_MAX)),
                math.acos(_clip((right + br) * _INV_2LINK, _COS_MIN, _COS_MAX)))


def leg_joint_targets(length: float) -> tuple[float, float]:
    """Hip and knee angles for a leg length (j2 = -2 j1 keeps the wheel under the hip)."""
    j1 = math.acos(_clip(length / (2 * D.LINK), _COS_MIN, _COS_MAX))
    return j1, -2.0 * j1


def measured_leg_length(j1: float, j2: float) -> float:
    """Hip-to-wheel distance from the hip and knee angles."""
    dx = D.LINK * (math.sin(j1) + math.sin(j1 + j2))
    dz = D.LINK * (math.cos(j1) + math.cos(j1 + j2))
    return math.hypot(dx, dz)


def validate_leg_length(value: float, name: str = "height") -> float:
    lo, hi = D.LEG_RANGE
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{name}: leg height must be within {lo}..{hi} m, got {value!r}")
    return float(value)
