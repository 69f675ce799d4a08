"""Geometry of polylines: arc length, uniform resampling, curvature, and the exact sampling
of arc-line chains behind the generators and the corner rounding."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.arrays import namespace
from app.geometry import wrap_angle
from app.paths.io import MAX_PATH_POINTS, PathError, validate_points


def _arc_length(pts: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])


def _interp_xy(s: np.ndarray, pts: np.ndarray, query) -> np.ndarray:
    xp = namespace(pts)
    return xp.stack([xp.interp(query, s, pts[:, 0]), xp.interp(query, s, pts[:, 1])], axis=-1)


def _sample_count(length: float, spacing: float) -> int:
    """Number of segments for uniform sampling; refuses to exceed the point limit."""
    if not spacing > 0:
        raise ValueError(f"spacing must be > 0, got {spacing}")
    n = max(1, round(float(length) / spacing))
    if n + 1 > MAX_PATH_POINTS:
        raise PathError(
            f"spacing {spacing:g} m is too small for a {length:.3g} m path "
            f"({n + 1} points, limit {MAX_PATH_POINTS})"
        )
    return n


def resample(points, spacing: float) -> np.ndarray:
    """Resample a polyline uniformly in arc length, keeping the first and last points exactly.

    The actual spacing is ``length / round(length / spacing)``, within half a spacing of the
    request over the whole path.
    """
    if not spacing > 0:
        raise ValueError(f"spacing must be > 0, got {spacing}")
    pts = validate_points(points)
    s = _arc_length(pts)
    n = _sample_count(s[-1], spacing)
    out = _interp_xy(s, pts, np.linspace(0.0, s[-1], n + 1))
    out[0], out[-1] = pts[0], pts[-1]
    return out


def curvature(points, window: float = 0.1) -> np.ndarray:
    """Signed curvature (1/m, left turn positive) at each point.

    Measured as the change of chord heading across ``window`` metres of arc length, between
    box-filtered positions ``m(s - h) -> m(s) -> m(s + h)`` (``h = window / 2``, at least one
    median segment; ``m`` is the mean position over ``h`` metres of arc). The filter keeps
    millimetre noise on a dense recorded or hand-drawn path from dominating, and adds no bias
    on an arc (the means of a circle lie on a concentric circle at the same angles). Near the
    ends the window is shifted inwards rather than shrunk.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
        raise ValueError(f"expected an (N >= 2, 2) array, got shape {pts.shape}")
    s = _arc_length(pts)
    length = s[-1]
    if len(pts) == 2 or length <= 0:
        return np.zeros(len(pts))
    h = max(window / 2.0, float(np.median(np.diff(s))))
    h = min(h, length / 3.0)
    integral = _position_integral(pts, s)

    def mean_at(q: np.ndarray) -> np.ndarray:
        return (integral(q + h / 2) - integral(q - h / 2)) / h

    c = np.clip(s, 1.5 * h, length - 1.5 * h)
    pa, pc, pb = mean_at(c - h), mean_at(c), mean_at(c + h)
    yaw1 = np.arctan2(pc[:, 1] - pa[:, 1], pc[:, 0] - pa[:, 0])
    yaw2 = np.arctan2(pb[:, 1] - pc[:, 1], pb[:, 0] - pc[:, 0])
    return wrap_angle(yaw2 - yaw1) / h


def _position_integral(pts: np.ndarray, s: np.ndarray):
    """``I(q) = integral of position ds from 0 to q`` along the polyline (exact, vectorised)."""
    seg = np.diff(pts, axis=0)
    seg_len = np.diff(s)
    at_vertex = np.concatenate([np.zeros((1, 2)),
                                np.cumsum(0.5 * (pts[1:] + pts[:-1]) * seg_len[:, None], 0)])
    unit = seg / seg_len[:, None]

    def integral(q: np.ndarray) -> np.ndarray:
        j = np.clip(np.searchsorted(s, q, side="right") - 1, 0, len(seg) - 1)
        u = (q - s[j])[:, None]
        return at_vertex[j] + u * pts[j] + 0.5 * u * u * unit[j]

    return integral




def _arc_line(pieces: Sequence[tuple[float, float]], spacing: float,
              start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Sample a chain of ``(length, curvature)`` pieces (lines: curvature 0) exactly.

    The chain starts at ``start = (x, y, yaw)`` and is sampled uniformly in arc length.
    """
    lengths = np.array([p[0] for p in pieces], dtype=np.float64)
    kappas = np.array([p[1] for p in pieces], dtype=np.float64)
    if (lengths < 0).any():
        raise ValueError("piece lengths must be >= 0")
    starts = np.concatenate([[0.0], np.cumsum(lengths)])
    x0, y0, yaw0 = (np.empty(len(pieces)) for _ in range(3))
    x, y, yaw = start
    for i, (length, k) in enumerate(zip(lengths, kappas, strict=True)):
        x0[i], y0[i], yaw0[i] = x, y, yaw
        (x, y), yaw = _advance(x, y, yaw, k, length), yaw + k * length
    n = _sample_count(starts[-1], spacing)
    s = np.linspace(0.0, starts[-1], n + 1)
    idx = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(pieces) - 1)
    return np.stack(_advance(x0[idx], y0[idx], yaw0[idx], kappas[idx], s - starts[idx]), axis=-1)


def _advance(x, y, yaw, k, u):
    """Position after ``u`` metres on a circle of curvature ``k`` (a line when ``k == 0``)."""
    k = np.asarray(k, dtype=np.float64)
    straight = np.abs(k) < 1e-12
    ks = np.where(straight, 1.0, k)
    end = yaw + k * u
    px = np.where(straight, x + u * np.cos(yaw), x + (np.sin(end) - np.sin(yaw)) / ks)
    py = np.where(straight, y + u * np.sin(yaw), y - (np.cos(end) - np.cos(yaw)) / ks)
    return px, py
