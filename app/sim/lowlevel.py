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
from types import SimpleNamespace

import numpy as np

from app.arrays import namespace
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
_GAIN_TOLERANCE = np.array(0.002)  # m of ramped leg length before the gains are rescheduled
_SIDES = np.array([0.5, -0.5])  # left and right share of the levelling difference
# The same constants as 0-d arrays for the batched step: numpy converts a Python float
# operand on every call, which costs as much as the arithmetic on a few slots.
_ZERO, _LEG_MIN, _LEG_MAX = np.array(0.0), np.array(LEG_ABS_MIN), np.array(LEG_ABS_MAX)
_SPAN_LO, _SPAN_HI = np.array(-_LEVEL_SPAN), np.array(_LEVEL_SPAN)
_BIAS_LO, _BIAS_HI = np.array(-0.02), np.array(0.02)  # m: the integral action's bound
_COS_LO, _COS_HI = np.array(_COS_MIN), np.array(_COS_MAX)
_INV_2LINK_A, _WHEEL_RADIUS = np.array(_INV_2LINK), np.array(D.WHEEL_RADIUS)
_WHEEL_SIDES = np.array([-_HALF_TRACK, _HALF_TRACK])  # left, right wheel: v -/+ this * w


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _clamp(x: np.ndarray, lo, hi, xp=np) -> np.ndarray:
    """``np.clip`` (the same values) without its Python-level wrapper, which costs more than
    the arithmetic on a handful of slots."""
    return xp.minimum(xp.maximum(x, lo), hi)


_CONSTANTS = ("_ZERO", "_LEG_MIN", "_LEG_MAX", "_SPAN_LO", "_SPAN_HI", "_BIAS_LO", "_BIAS_HI",
              "_COS_LO", "_COS_HI", "_INV_2LINK_A", "_WHEEL_RADIUS", "_WHEEL_SIDES", "_SIDES",
              "_GAIN_TOLERANCE")


def _constants(xp) -> SimpleNamespace:
    """The module's array constants, as arrays of ``xp`` (numpy's are these very objects)."""
    g = globals()
    return SimpleNamespace(**{k.strip("_"): g[k] if xp is np else xp.asarray(g[k])
                              for k in _CONSTANTS})


@dataclass
class LowLevelConfig:
    max_accel: float = 2.0  # m/s^2, forward speed ramp
    max_yaw_accel: float = 8.0  # rad/s^2
    max_forward: float = D.MAX_FORWARD
    max_yaw_rate: float = D.MAX_YAW_RATE
    roll_levelling: bool = True
    # Levelling gain and filter: 0.6 of the roll removed per period behind a 0.5 low-pass
    # oscillated in closed loop (the base rolling +/-0.3-0.46 rad at 2-3 Hz once a bump
    # started it, while a policy steered): the shipped preview policy then completed 33% of
    # the training's bumped episodes (1-3 cm), 100% with no levelling at all, and 100% with
    # these values. They still halve the RMS roll over a bump under one wheel.
    roll_gain: float = 0.15  # fraction of the measured roll removed per control period
    roll_deadband: float = 0.006  # rad: the levelling ignores roll this small (no chatter)
    roll_filter: float = 1.0  # weight of the newest roll sample in the low-pass filter
    leg_integral_gain: float = 0.2  # fraction of the leg-length error added per period
    leg_rate: float = 0.3  # m/s: leg height changes are ramped (a drop makes the payload hop)


class FirmwareBatch:
    """The low-level controllers of ``n`` robots (slots), as arrays over the slots.

    Each slot has its own parameters (:meth:`configure`, from a :class:`LowLevelConfig`) and
    state: the ramped twist (v, w), the filtered roll, the levelling difference (left minus
    right leg length), the integral action per leg, the user's leg target, the ramped leg
    target the legs follow, and the leg length the joint gains were last scheduled for.
    """

    # Every array of state and parameters, one row per slot (copy_slots copies them).
    ARRAYS = ("twist", "roll", "level_diff", "bias", "leg_target", "leg", "gain_leg",
              "_twist_lo", "_twist_hi", "_dtwist_lo", "_dtwist_hi", "_levelling",
              "_roll_filter", "_roll_deadband", "_roll_step", "_dleg_lo", "_dleg_hi",
              "_leg_gain")

    def __init__(self, n: int, control_dt: float, xp=np):
        """``xp``: numpy, or an :func:`app.arrays.namespace` of torch tensors on a device
        (the Warp env's firmware, stepped there with the same code)."""
        self.n = n
        self.dt = control_dt
        self.xp, self._k = xp, _constants(xp)
        zeros = xp.zeros
        self.twist = zeros((n, 2))  # ramped (v, w): what the wheels are asked for
        self.roll = zeros(n)  # low-passed base roll
        self.level_diff = zeros(n)  # left minus right leg length
        self.bias = zeros((n, 2))  # integral action per leg (left, right)
        self.leg_target = zeros(n) + D.LEG_MAX  # what the user asked for
        self.leg = zeros(n) + D.LEG_MAX  # the ramped target the legs follow
        self.gain_leg = zeros(n) - 1.0  # the leg length the gains were scheduled for
        # Parameters, per slot (bounds as (lower, upper) pairs: no negation per step).
        self._twist_lo, self._twist_hi = zeros((n, 2)), zeros((n, 2))
        self._dtwist_lo, self._dtwist_hi = zeros((n, 2)), zeros((n, 2))
        self._levelling = zeros(n, dtype=bool) | True
        self._all_levelling = True
        self._roll_filter = zeros(n)
        self._roll_deadband = zeros(n)
        self._roll_step = zeros(n)  # roll_gain * track width
        self._dleg_lo, self._dleg_hi = zeros(n), zeros(n)
        self._leg_gain = zeros((n, 1))
        self.configure(slice(None), LowLevelConfig())

    def configure(self, slots: slice, config: LowLevelConfig) -> None:
        """Take ``config``'s parameters for ``slots`` (a World does at every reset)."""
        c, dt, xp = config, self.dt, self.xp
        limit = xp.asarray(np.array([c.max_forward, c.max_yaw_rate]))
        step = xp.asarray(np.array([c.max_accel * dt, c.max_yaw_accel * dt]))
        self._twist_lo[slots], self._twist_hi[slots] = -limit, limit
        self._dtwist_lo[slots], self._dtwist_hi[slots] = -step, step
        self._levelling[slots] = bool(c.roll_levelling)
        self._all_levelling = bool(self._levelling.all())
        self._roll_filter[slots] = c.roll_filter
        self._roll_deadband[slots] = c.roll_deadband
        self._roll_step[slots] = c.roll_gain * D.TRACK_WIDTH
        self._dleg_lo[slots], self._dleg_hi[slots] = -c.leg_rate * dt, c.leg_rate * dt
        self._leg_gain[slots] = c.leg_integral_gain

    def copy_slots(self, source: FirmwareBatch, source_slots: slice, slots: slice) -> None:
        """Take state and parameters of ``slots`` from ``source``'s ``source_slots``; one of
        them may hold numpy arrays where the other holds tensors (the Warp backend)."""
        for name in self.ARRAYS:
            value = getattr(source, name)[source_slots]
            if self.xp is np and not isinstance(value, np.ndarray):
                value = value.cpu().numpy()
            getattr(self, name)[slots] = self.xp.asarray(value)
        self._all_levelling = bool(self._levelling.all())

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
        xp, k = self.xp, self._k
        # Twist: ramp towards the clamped command, then differential-drive kinematics.
        twist = self.twist[slots]
        twist += _clamp(_clamp(twist_cmd, self._twist_lo[slots], self._twist_hi[slots], xp)
                        - twist, self._dtwist_lo[slots], self._dtwist_hi[slots], xp)
        # (v - h, v + h) with h = half the track times w; (-h) * w is -(h * w) exactly.
        wheels = (twist[:, :1] + k.WHEEL_SIDES * twist[:, 1:]) / k.WHEEL_RADIUS
        level = self._level(slots, roll)
        hips, leg = self._legs(slots, level, measured)
        # Gains follow the ramped leg length, not the new target: mid-height gains on a
        # still-straight leg make it chatter and blow up.
        gain_leg = self.gain_leg[slots]
        regain = xp.abs(leg - gain_leg) > k.GAIN_TOLERANCE
        if xp.count_nonzero(regain):
            gain_leg[regain] = leg[regain]
        return wheels, hips, regain

    def _level(self, slots: slice, roll: np.ndarray) -> np.ndarray:
        """Roll levelling: integral action on the filtered roll outside a deadband (small
        roll is leg and contact noise, and integrating it makes a near-straight leg
        chatter); without levelling the legs keep equal lengths. Returns the new levelling
        difference of ``slots``."""
        xp, k = self.xp, self._k
        levelling = None if self._all_levelling else self._levelling[slots]
        filt = self.roll[slots]
        new = filt + self._roll_filter[slots] * (roll - filt)
        filt = new if levelling is None else xp.where(levelling, new, filt)
        self.roll[slots] = filt
        excess = xp.abs(filt) - self._roll_deadband[slots]
        level = self.level_diff[slots]
        stepped = _clamp(level - self._roll_step[slots] * xp.tan(xp.copysign(excess, filt)),
                         k.SPAN_LO, k.SPAN_HI, xp)
        level = xp.where(excess > k.ZERO, stepped, level)
        if levelling is not None:
            level = xp.where(levelling, level, k.ZERO)
        self.level_diff[slots] = level
        return level

    def _legs(self, slots: slice, level: np.ndarray, measured: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """Leg length: ramp the target, split the levelling over the two legs, integral
        action. Returns the hip angles (k, 2) and the ramped leg lengths (k,)."""
        xp, k = self.xp, self._k
        leg = self.leg[slots]
        leg += _clamp(self.leg_target[slots] - leg, self._dleg_lo[slots], self._dleg_hi[slots],
                      xp)
        lr = leg[:, None] + k.SIDES * level[:, None]  # (left, right)
        # Keep both legs reachable, preserving the difference (the levelling) first.
        shift = (xp.maximum(k.ZERO, xp.maximum(lr[:, 0], lr[:, 1]) - k.LEG_MAX)
                 - xp.maximum(k.ZERO, k.LEG_MIN - xp.minimum(lr[:, 0], lr[:, 1])))
        lr = _clamp(lr - shift[:, None], k.LEG_MIN, k.LEG_MAX, xp)
        # Integral action with anti-windup: the command never goes past what the joint
        # limits allow (integrating into the hip limit at full height makes the leg bounce).
        bias = self.bias[slots]
        bias[:] = _clamp(bias + self._leg_gain[slots] * (lr - measured),
                         xp.maximum(k.BIAS_LO, k.LEG_MIN - lr),
                         xp.minimum(k.BIAS_HI, k.LEG_MAX - lr), xp)
        hips = xp.arccos(_clamp((lr + bias) * k.INV_2LINK_A, k.COS_LO, k.COS_HI, xp))
        return hips, leg

    def gain_scale(self, slots) -> np.ndarray:
        """Leg joint gain scale for the current (ramped) leg length of ``slots`` (see
        ``_GAIN_REF``)."""
        xp = self.xp
        s = xp.sin(xp.arccos(_clamp(self.leg[slots] * _INV_2LINK, _COS_MIN, _COS_MAX, xp)))
        return _clamp((s / _GAIN_REF) ** 2, 0.02, 2.0, xp)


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
    """Hip-to-wheel distance from the hip and knee angles (floats, arrays or tensors)."""
    xp = namespace(j1)
    dx = D.LINK * (xp.sin(j1) + xp.sin(j1 + j2))
    dz = D.LINK * (xp.cos(j1) + xp.cos(j1 + j2))
    return xp.hypot(dx, dz)


def validate_leg_length(value: float, name: str = "height") -> float:
    lo, hi = D.LEG_RANGE
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{name}: leg height must be within {lo}..{hi} m, got {value!r}")
    return float(value)
