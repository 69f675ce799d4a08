"""Path generators. All start at the origin heading +x."""

from __future__ import annotations

import math

import numpy as np

from app.paths.geometry import _arc_line, resample


def straight(length: float = 5.0, spacing: float = 0.005) -> np.ndarray:
    """A straight line along +x."""
    return _arc_line([(length, 0.0)], spacing)


def arc(radius: float, angle: float, spacing: float = 0.1) -> np.ndarray:
    """A constant-curvature arc; ``angle`` > 0 turns left (counter-clockwise)."""
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius}")
    return _arc_line([(radius * abs(angle), math.copysign(1.0 / radius, angle))], spacing)


def s_curve(radius: float = 3.0, angle: float = math.pi / 3, lead: float = 1.0,
            spacing: float = 0.005) -> np.ndarray:
    """Straight, arc left by ``angle``, arc right by ``angle``, straight (ends heading +x)."""
    k = 1.0 / radius
    length = radius * angle
    return _arc_line([(lead, 0.0), (length, k), (length, -k), (lead, 0.0)], spacing)


def figure_eight(radius: float = 2.0, crossing: float = math.pi / 3,
                 spacing: float = 0.005) -> np.ndarray:
    """A closed figure-eight: two loops of ``radius`` joined by straights that cross.

    The straights cross at the origin at angle ``crossing``; the path starts there heading
    +x, turns right around the first loop, crosses the start and turns left around the
    second. Length ``4 R cot(b) + 2 R (pi + 2 b)`` with ``b = (pi - crossing) / 2``
    (25.6 m for the defaults).
    """
    if not 0 < crossing < math.pi:
        raise ValueError(f"crossing must be in (0, pi), got {crossing}")
    beta = (math.pi - crossing) / 2.0
    line = radius / math.tan(beta)
    loop = radius * (math.pi + 2.0 * beta)
    k = 1.0 / radius
    pieces = [(line, 0.0), (loop, -k), (2.0 * line, 0.0), (loop, k), (line, 0.0)]
    out = _arc_line(pieces, spacing)
    out[-1] = 0.0  # closed: the end is the start
    return out


def _graph_path(x: np.ndarray, y: np.ndarray, spacing: float) -> np.ndarray:
    """Resample the dense graph ``y(x)`` uniformly in arc length."""
    return resample(np.stack([x, y], axis=-1), spacing)


def _smoothstep(t: np.ndarray) -> np.ndarray:
    """Quintic 0 -> 1 with zero slope and zero second derivative at both ends."""
    t = np.clip(t, 0.0, 1.0)
    return t ** 3 * (10.0 + t * (-15.0 + 6.0 * t))


def variable_sine(length: float = 14.0, amplitude: tuple[float, float] = (0.7, 0.35),
                  wavelength: tuple[float, float] = (10.0, 6.0), lead_in: float = 1.0,
                  ramp: float = 7.0, spacing: float = 0.005) -> np.ndarray:
    """``y = A(x) sin(phase(x))`` after a straight lead-in; amplitude and wavelength vary
    linearly from their first to their second value over ``length`` (in x).

    The amplitude fades in over ``ramp`` metres (a quintic: zero slope and curvature where
    the wave starts), so the path starts at the origin heading +x. A short ramp adds
    curvature; the defaults (the unseen test path) keep the radius >= 2.5 m.
    """
    dx = spacing / 8.0
    x = np.arange(0.0, length + dx / 2, dx)
    u = np.clip(x - lead_in, 0.0, None)
    frac = np.clip(u / max(length - lead_in, 1e-9), 0.0, 1.0)
    amp = amplitude[0] + (amplitude[1] - amplitude[0]) * frac
    lam = wavelength[0] + (wavelength[1] - wavelength[0]) * frac
    phase = np.concatenate([[0.0], np.cumsum(2.0 * np.pi / lam[1:] * np.diff(u))])
    fade = _smoothstep(u / ramp) if ramp > 0 else np.ones_like(u)
    return _graph_path(x, amp * np.sin(phase) * fade, spacing)


def sine(length: float = 10.0, amplitude: float = 0.3, wavelength: float = 5.0,
         spacing: float = 0.005) -> np.ndarray:
    """A sine wave along +x, its amplitude faded in over the first wavelength.

    Curvature peaks near ``amplitude * (2 pi / wavelength)**2`` (radius ~1.9 m by default).
    """
    return variable_sine(length, (amplitude, amplitude), (wavelength, wavelength),
                         lead_in=0.0, ramp=wavelength, spacing=spacing)


def gradual_sine(length: float = 20.0, amplitude: tuple[float, float] = (0.3, 0.8),
                 wavelength: float = 18.0, lead_in: float = 2.0,
                 spacing: float = 0.005) -> np.ndarray:
    """A sine of growing amplitude after a straight, shaped like the paper's training path
    (``paths/gradual_sine.csv``) and meant for variants of it."""
    return variable_sine(length, amplitude, (wavelength, wavelength), lead_in=lead_in,
                         ramp=wavelength / 4.0, spacing=spacing)


def lane_change(offset: float = 1.0, length: float = 6.0, lead: float = 1.0,
                spacing: float = 0.005) -> np.ndarray:
    """Shift sideways by ``offset`` (left when > 0) over ``length`` metres of x."""
    dx = spacing / 8.0
    x = np.arange(0.0, 2.0 * lead + length + dx / 2, dx)
    return _graph_path(x, offset * _smoothstep((x - lead) / length), spacing)


def lab_loop(radius: float = 2.0, spacing: float = 0.005) -> np.ndarray:
    """A bump that fits the paper's 5 m x 2 m lab (x in [0, 4.34], y in [0, 0.49]).

    A closed loop cannot fit: turning 180 degrees at the 1.5 m minimum radius needs 3 m of
    width. Instead, between 0.25 m straights, arcs of ``radius`` turn left by ``a``, right
    by ``2a`` and left by ``a`` (``a = 1 / radius`` rad, 4 m of arcs): a 0.5 m sidestep and
    back that turns both ways and ends on the x axis heading +x.
    """
    turn = 1.0 / radius
    k = 1.0 / radius
    arcs = [(radius * turn, k), (2.0 * radius * turn, -k), (radius * turn, k)]
    return _arc_line([(0.25, 0.0), *arcs, (0.25, 0.0)], spacing)
