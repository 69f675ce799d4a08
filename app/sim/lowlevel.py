"""The robots' own low-level controller: what the Diablo firmware does for the paper.

Body twist (v, w) -> wheel speed targets by differential-drive kinematics, through linear
acceleration ramps (a step in wheel speed saturates the wheel torque and spins the wheels);
leg length -> hip/knee targets with j2 = -2 j1, with a slow integral against the load's sag;
roll levelling, which lengthens one leg and shortens the other to keep the base level when
one wheel is on a bump.

It runs once per 50 Hz control period for every robot. :class:`FirmwareBatch` holds the
state of many robots ("slots") as arrays and steps any contiguous run of them in one numpy
computation: a training worker's batch of worlds shares one (two slots per world), so the
firmware costs a few dozen numpy calls per control period for all of its worlds instead of
a few hundred float operations per world; a standalone :class:`~app.sim.world.World` owns
one of two slots. The same code serves both, so a world behaves the same alone or batched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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
_HALF_TRACK = 0.5 * D.TRACK_WIDTH
_GAIN_TOLERANCE = 0.002  # m of ramped leg length before the gains are rescheduled
_SIDES = np.array([0.5, -0.5])  # left and right share of the levelling difference
_WHEEL_SIDES = np.array([-1.0, 1.0])  # left and right wheel: v -/+ half the track times w


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _clamp(x: np.ndarray, lo, hi) -> np.ndarray:
    """``np.clip`` (the same values) without its Python-level wrapper, which costs more than
    the arithmetic on a handful of slots."""
    return np.minimum(np.maximum(x, lo), hi)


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


class FirmwareBatch:
    """The low-level controllers of ``n`` robots (slots), as arrays over the slots.

    Each slot has its own parameters (:meth:`configure`, from a :class:`LowLevelConfig`) and
    state: the ramped twist (v, w), the filtered roll, the levelling difference (left minus
    right leg length), the integral action per leg, the user's leg target, the ramped leg
    target the legs follow, and the leg length the joint gains were last scheduled for.
    """

    def __init__(self, n: int, control_dt: float):
        self.n = n
        self.dt = control_dt
        self.twist = np.zeros((n, 2))  # ramped (v, w): what the wheels are asked for
        self.roll = np.zeros(n)  # low-passed base roll
        self.level_diff = np.zeros(n)  # left minus right leg length
        self.bias = np.zeros((n, 2))  # integral action per leg (left, right)
        self.leg_target = np.full(n, D.LEG_MAX)  # what the user asked for
        self.leg = np.full(n, D.LEG_MAX)  # the ramped target the legs follow
        self.gain_leg = np.full(n, -1.0)  # the leg length the gains were scheduled for
        # Parameters, per slot; products are taken here as the scalar code took them.
        self._twist_limit = np.zeros((n, 2))
        self._twist_step = np.zeros((n, 2))
        self._levelling = np.ones(n, dtype=bool)
        self._roll_filter = np.zeros(n)
        self._roll_deadband = np.zeros(n)
        self._roll_step = np.zeros(n)  # roll_gain * track width
        self._leg_step = np.zeros(n)
        self._leg_gain = np.zeros(n)
        self.configure(slice(None), LowLevelConfig())

    def configure(self, slots: slice, config: LowLevelConfig) -> None:
        """Take ``config``'s parameters for ``slots`` (a World does at every reset)."""
        c, dt = config, self.dt
        self._twist_limit[slots] = (c.max_forward, c.max_yaw_rate)
        self._twist_step[slots] = (c.max_accel * dt, c.max_yaw_accel * dt)
        self._levelling[slots] = bool(c.roll_levelling)
        self._roll_filter[slots] = c.roll_filter
        self._roll_deadband[slots] = c.roll_deadband
        self._roll_step[slots] = c.roll_gain * D.TRACK_WIDTH
        self._leg_step[slots] = c.leg_rate * dt
        self._leg_gain[slots] = c.leg_integral_gain

    def reset(self, slots: slice, leg_target) -> None:
        """Zero the state of ``slots``, legs at ``leg_target`` (one or one per slot); the
        gains are rescheduled at the next :meth:`step`."""
        self.twist[slots] = 0.0
        self.roll[slots] = 0.0
        self.level_diff[slots] = 0.0
        self.bias[slots] = 0.0
        self.leg_target[slots] = leg_target
        self.leg[slots] = leg_target
        self.gain_leg[slots] = -1.0

    def step(self, slots: slice, twist_cmd: np.ndarray, roll: np.ndarray,
             measured: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control period of ``slots`` (k of them): ``twist_cmd`` (k, 2) body twists
        (v, w), ``roll`` (k,) base roll, ``measured`` (k, 2) leg lengths (left, right).

        Returns (wheel speeds (k, 2) left/right in rad/s, hip angles (k, 2) left/right, the
        knees follow as j2 = -2 j1, and the slots whose joint gains must be rescheduled for
        the current ramped leg length: a bool (k,), see :meth:`gain_scale`)."""
        # Twist: ramp towards the clamped command, then differential-drive kinematics.
        lim, dstep = self._twist_limit[slots], self._twist_step[slots]
        twist = self.twist[slots]
        twist += _clamp(_clamp(twist_cmd, -lim, lim) - twist, -dstep, dstep)
        half = _HALF_TRACK * twist[:, 1:]
        wheels = (twist[:, :1] + _WHEEL_SIDES * half) / D.WHEEL_RADIUS

        # Roll levelling: integral action on the filtered roll outside a deadband (small
        # roll is leg and contact noise, and integrating it makes a near-straight leg
        # chatter); without levelling the legs keep equal lengths.
        levelling = self._levelling[slots]
        filt = self.roll[slots]
        filt = np.where(levelling, filt + self._roll_filter[slots] * (roll - filt), filt)
        self.roll[slots] = filt
        excess = np.abs(filt) - self._roll_deadband[slots]
        level = self.level_diff[slots]
        stepped = _clamp(level - self._roll_step[slots] * np.tan(np.copysign(excess, filt)),
                         -_LEVEL_SPAN, _LEVEL_SPAN)
        level = np.where(levelling, np.where(excess > 0.0, stepped, level), 0.0)
        self.level_diff[slots] = level

        # Leg length: ramp the target, split the levelling over the two legs.
        leg = self.leg[slots]
        dl = self._leg_step[slots]
        leg += _clamp(self.leg_target[slots] - leg, -dl, dl)
        lr = leg[:, None] + _SIDES * level[:, None]  # (left, right)
        # Keep both legs reachable, preserving the difference (the levelling) first.
        shift = (np.maximum(0.0, np.maximum.reduce(lr, axis=1) - LEG_ABS_MAX)
                 - np.maximum(0.0, LEG_ABS_MIN - np.minimum.reduce(lr, axis=1)))
        lr = _clamp(lr - shift[:, None], LEG_ABS_MIN, LEG_ABS_MAX)
        # Integral action with anti-windup: the command never goes past what the joint
        # limits allow (integrating into the hip limit at full height makes the leg bounce).
        bias = self.bias[slots]
        bias[:] = _clamp(bias + self._leg_gain[slots, None] * (lr - measured),
                         np.maximum(-0.02, LEG_ABS_MIN - lr), np.minimum(0.02, LEG_ABS_MAX - lr))
        hips = np.arccos(_clamp((lr + bias) * _INV_2LINK, _COS_MIN, _COS_MAX))

        # Gains follow the ramped leg length, not the new target: mid-height gains on a
        # still-straight leg make it chatter and blow up.
        gain_leg = self.gain_leg[slots]
        regain = np.abs(leg - gain_leg) > _GAIN_TOLERANCE
        if np.count_nonzero(regain):
            gain_leg[regain] = leg[regain]
        return wheels, hips, regain

    def gain_scale(self, slots) -> np.ndarray:
        """Leg joint gain scale for the current (ramped) leg length of ``slots`` (see
        ``_GAIN_REF``)."""
        s = np.sin(np.arccos(_clamp(self.leg[slots] * _INV_2LINK, _COS_MIN, _COS_MAX)))
        return _clamp((s / _GAIN_REF) ** 2, 0.02, 2.0)


class RobotFirmware:
    """One robot's view of its slot in a :class:`FirmwareBatch` (what ``World.firmware``
    lists): its leg target can be read and set, the rest read."""

    def __init__(self, batch: FirmwareBatch, slot: int):
        self.batch = batch
        self.slot = slot

    @property
    def leg_target(self) -> float:
        return float(self.batch.leg_target[self.slot])

    @leg_target.setter
    def leg_target(self, value: float) -> None:
        self.batch.leg_target[self.slot] = value

    @property
    def leg(self) -> float:
        """The ramped leg target the legs follow."""
        return float(self.batch.leg[self.slot])

    @property
    def v(self) -> float:
        return float(self.batch.twist[self.slot, 0])

    @property
    def w(self) -> float:
        return float(self.batch.twist[self.slot, 1])

    @property
    def level_diff(self) -> float:
        return float(self.batch.level_diff[self.slot])


def leg_joint_targets(length: float) -> tuple[float, float]:
    """Hip and knee angles for a leg length (j2 = -2 j1 keeps the wheel under the hip)."""
    j1 = math.acos(_clip(length / (2 * D.LINK), _COS_MIN, _COS_MAX))
    return j1, -2.0 * j1


def measured_leg_length(j1, j2):
    """Hip-to-wheel distance from the hip and knee angles (floats or arrays)."""
    dx = D.LINK * (np.sin(j1) + np.sin(j1 + j2))
    dz = D.LINK * (np.cos(j1) + np.cos(j1 + j2))
    return np.hypot(dx, dz)


def validate_leg_length(value: float, name: str = "height") -> float:
    lo, hi = D.LEG_RANGE
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{name}: leg height must be within {lo}..{hi} m, got {value!r}")
    return float(value)
