"""Diablo dimensions and masses (DESIGN.md, section 2), the one place they are written down.

Frames: the base link's origin sits on the hip axis, midway between the hips; x forward,
y left, z up (REP 103). Joint zero is a straight, vertical leg; the hip (j1) and knee (j2)
turn about +y, and j2 = -2 j1 keeps the wheel under the hip, so the hip-to-wheel leg length
is ``2 * LINK * cos(j1)``.
"""

from __future__ import annotations

import math

BASE_MASS = 11.639
BASE_INERTIA = (0.0716, 0.1627, 0.1467)
BASE_BOX = (0.24, 0.31, 0.1945)  # collision box of the torso (x, y, z)
BASE_BOX_CENTER_Z = 0.04725  # bottom at -0.05 below the hip axis, top under the cross bars

HIP_HOUSING_MASS = 1.3837
HIP_HOUSING_Y = 0.18755
HIP_HOUSING_RADIUS = 0.05
HIP_HOUSING_LENGTH = 0.06

LINK = 0.140  # thigh and shank length
THIGH_MASS = 0.10382
SHANK_MASS = 0.18218
THIGH_Y = 0.025  # lateral offset hip -> knee
WHEEL_RADIUS = 0.0934
WHEEL_WIDTH = 0.051
WHEEL_MASS = 2.9494
WHEEL_INERTIA = (0.00693, 0.01257, 0.00693)  # about x, y (the axle), z
TRACK_WIDTH = 0.4825
SHANK_Y = TRACK_WIDTH / 2 - HIP_HOUSING_Y - THIGH_Y  # lateral offset knee -> wheel

BAR_SIZE = (0.02, 0.57, 0.02)
BAR_X = 0.1
BAR_TOP_Z = 0.1645
BAR_MASS = 0.01

# Joint limits (rad). The paper's simulator used j1 28.82..71.97 deg and j2 -143.95..-57.64
# deg; they are widened so that both of the paper's leg lengths, 0.14 m and 0.27 m, are
# reachable with j2 = -2 j1 and links of 0.14 m.
HIP_LIMITS = (math.radians(10.0), math.radians(72.0))
KNEE_LIMITS = (math.radians(-144.0), math.radians(-20.0))

LEG_MAX = 0.27
LEG_MID = 0.14
LEG_RANGE = (0.14, 0.27)
LEG_HEIGHTS = {"max": LEG_MAX, "mid": LEG_MID}

TOTAL_MASS = (
    BASE_MASS
    + 2 * (HIP_HOUSING_MASS + THIGH_MASS + SHANK_MASS + WHEEL_MASS)
    + 2 * BAR_MASS
)

# Limits of the real robot (low-speed mode).
MAX_FORWARD = 1.0
MAX_YAW_RATE = 5.0


def hip_angle_for_leg(length: float) -> float:
    """Hip angle j1 that gives the hip-to-wheel ``length`` with j2 = -2 j1."""
    return math.acos(length / (2 * LINK))


def leg_length_for_hip(j1: float) -> float:
    return 2 * LINK * math.cos(j1)


def hip_height(leg_length: float) -> float:
    """Height of the hip axis above flat ground for a given leg length."""
    return leg_length + WHEEL_RADIUS
