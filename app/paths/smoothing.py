"""Smoothing a hand-drawn polyline into a path the pair can follow (curvature <= 1 / R).

The polyline is simplified (Ramer-Douglas-Peucker), then each corner is rounded with a
circular fillet of radius >= R between its two straight legs. A corner whose fillet does not
fit on its legs is, in this order:

- merged with its neighbour when both turn the same way (one wider turn where the outer
  legs meet);
- rounded together with its neighbours when removing it moves the path less than R / 2 away
  from the clicked point (a gentle corner on short legs);
- otherwise kept: the path goes to the clicked corner and loops around at radius R (the
  shortest Dubins path from the corner, heading in, back to the corner, heading out: a
  "keyhole" turn for a sharp U-turn), so a turn is never dropped.

:func:`smooth_path` says what it did in ``notes`` (one line each, for the user); the start
and end points are kept exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from app.geometry import wrap_angle
from app.paths.geometry import _arc_line, curvature
from app.paths.io import MIN_PATH_LENGTH, PathError, validate_points

TWO_PI = 2.0 * math.pi
_SIGN = {"L": 1.0, "S": 0.0, "R": -1.0}


@dataclass
class Smoothed:
    points: np.ndarray  # (N, 2), sampled every ``spacing`` metres
    notes: list[str] = field(default_factory=list)  # what was done to which corner
    loops: int = 0  # corners kept as a loop


# ------------------------------------------------------------------------------ Dubins
def _mod2pi(a: float) -> float:
    return a - TWO_PI * math.floor(a / TWO_PI)


def _dubins_words(alpha: float, beta: float, d: float) -> dict[str, tuple[float, float, float]]:
    """Normalised segment lengths of the six Dubins words (Shkel and Lumelsky's
    formulas, in the start pose's frame rotated onto the line to the goal)."""
    sa, sb, ca, cb = math.sin(alpha), math.sin(beta), math.cos(alpha), math.cos(beta)
    cab = math.cos(alpha - beta)
    out: dict[str, tuple[float, float, float]] = {}
    p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
    if p2 >= 0:
        tmp = math.atan2(cb - ca, d + sa - sb)
        out["LSL"] = (_mod2pi(-alpha + tmp), math.sqrt(p2), _mod2pi(beta - tmp))
    p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
    if p2 >= 0:
        tmp = math.atan2(ca - cb, d - sa + sb)
        out["RSR"] = (_mod2pi(alpha - tmp), math.sqrt(p2), _mod2pi(-beta + tmp))
    p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
    if p2 >= 0:
        p = math.sqrt(p2)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out["LSR"] = (_mod2pi(-alpha + tmp), p, _mod2pi(-beta + tmp))
    p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
    if p2 >= 0:
        p = math.sqrt(p2)
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out["RSL"] = (_mod2pi(alpha - tmp), p, _mod2pi(beta - tmp))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
    if abs(tmp) <= 1:
        p = _mod2pi(TWO_PI - math.acos(tmp))
        t = _mod2pi(alpha - math.atan2(ca - cb, d - sa + sb) + p / 2)
        out["RLR"] = (t, p, _mod2pi(alpha - beta - t + p))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    if abs(tmp) <= 1:
        p = _mod2pi(TWO_PI - math.acos(tmp))
        t = _mod2pi(-alpha - math.atan2(ca - cb, d + sa - sb) + p / 2)
        out["LRL"] = (t, p, _mod2pi(beta - alpha - t + p))
    return out


def dubins(p0, h0: float, p1, h1: float, radius: float) -> list[tuple[float, float]]:
    """The shortest path from pose (p0, h0) to pose (p1, h1) with curvature <= 1/radius,
    as ``(length, curvature)`` pieces for :func:`app.paths._arc_line`."""
    dx, dy = float(p1[0] - p0[0]), float(p1[1] - p0[1])
    dist = math.hypot(dx, dy)
    theta = _mod2pi(math.atan2(dy, dx)) if dist > 0 else 0.0
    words = _dubins_words(_mod2pi(h0 - theta), _mod2pi(h1 - theta), dist / radius)
    word, segs = min(words.items(), key=lambda kv: sum(kv[1]))
    return [(s * radius, _SIGN[c] / radius) for c, s in zip(word, segs, strict=True) if s > 0]


# ---------------------------------------------------------------------------- corners
def _rdp_keep(pts: np.ndarray, tolerance: float) -> np.ndarray:
    """Indices kept by Ramer-Douglas-Peucker simplification (the endpoints always)."""
    keep = np.zeros(len(pts), dtype=bool)
    keep[[0, -1]] = True
    stack = [(0, len(pts) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, ab = pts[i], pts[j] - pts[i]
        rel = pts[i + 1:j] - a
        norm = math.hypot(*ab)
        if norm > 0:
            dist = np.abs(ab[0] * rel[:, 1] - ab[1] * rel[:, 0]) / norm
        else:
            dist = np.hypot(rel[:, 0], rel[:, 1])
        k = int(np.argmax(dist))
        if dist[k] > tolerance:
            keep[i + 1 + k] = True
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return np.flatnonzero(keep)


def _tangent_length(radius: float, turn: np.ndarray) -> np.ndarray:
    """Distance from a corner to the fillet's tangent points (inf for a U-turn)."""
    half = np.abs(turn) / 2.0
    return np.where(half < np.pi / 2 - 1e-6, radius * np.tan(np.minimum(half, 1.5)), np.inf)


def _geometry(verts: np.ndarray):
    seg = np.diff(verts, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    return seg_len, heading, wrap_angle(np.diff(heading))


def _point_segment(p, a, b) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-18), 0.0, 1.0))
    return float(np.hypot(*(a + t * ab - p)))


def _intersect(p0, p1, p2, p3) -> np.ndarray | None:
    """Where the ray p0->p1 (beyond p1) meets the ray p3->p2 (beyond p2), if it does."""
    u, w = p1 - p0, p3 - p2
    u, w = u / np.hypot(*u), w / np.hypot(*w)
    det = u[0] * w[1] - u[1] * w[0]
    if abs(det) < 1e-12:
        return None
    rhs = p2 - p1
    t = (rhs[0] * w[1] - rhs[1] * w[0]) / det
    r = -(u[0] * rhs[1] - u[1] * rhs[0]) / det
    return p1 + t * u if t >= 0 and r >= 0 else None


class _Corners:
    """The vertices being rounded, the click each came from and whether it is a loop."""

    def __init__(self, verts: np.ndarray, ids: np.ndarray, radius: float, shown: float):
        self.verts, self.ids = verts.copy(), ids.copy()
        self.loop = np.zeros(len(verts), dtype=bool)
        self.radius, self.shown = radius, shown  # the radius used, the one users asked for
        self.keep_tol = 0.5 * shown
        self.notes: list[str] = []

    def _delete(self, k: int) -> None:
        self.verts = np.delete(self.verts, k, axis=0)
        self.ids = np.delete(self.ids, k)
        self.loop = np.delete(self.loop, k)

    def drop_collinear(self) -> None:
        while len(self.verts) > 2:
            _, _, turn = _geometry(self.verts)
            flat = np.flatnonzero((np.abs(turn) < 1e-6) & ~self.loop[1:-1])
            if not len(flat):
                return
            self._delete(int(flat[0]) + 1)

    def fillet_lengths(self, turn: np.ndarray) -> np.ndarray:
        inner = np.where(self.loop[1:-1], 0.0, _tangent_length(self.radius, turn))
        return np.concatenate([[0.0], inner, [0.0]])

    def fix(self, j: int, turn: np.ndarray, d: np.ndarray) -> None:
        """Make segment ``j`` fit its fillets: merge, round over or loop a corner."""
        v, last = self.verts, len(self.verts) - 1
        a, b = j, j + 1
        if 0 < a and b < last and not (self.loop[a] or self.loop[b]):
            ta, tb = turn[a - 1], turn[b - 1]
            if np.sign(ta) == np.sign(tb) and abs(ta) + abs(tb) < np.pi - 1e-3:
                merged = _intersect(v[a - 1], v[a], v[b], v[b + 1])
                if merged is not None:
                    self.verts = np.concatenate([v[:a], merged[None], v[b + 1:]])
                    self.ids = np.delete(self.ids, b)
                    self.loop = np.delete(self.loop, b)
                    return
        if a == 0:
            k = b
        elif b == last:
            k = a
        else:
            k = a if d[a] >= d[b] else b
        deg = abs(math.degrees(float(turn[k - 1])))
        click = int(self.ids[k]) + 1
        if _point_segment(v[k], v[k - 1], v[k + 1]) <= self.keep_tol:
            self._delete(k)
            self.notes.append(f"corner {click} ({deg:.0f}°) is rounded together with its "
                              f"neighbours")
        else:
            self.loop[k] = True
            self.notes.append(f"corner {click} ({deg:.0f}°) is too tight for the "
                              f"{self.shown:g} m turning radius: the path loops around it")

    def pieces(self) -> list[tuple[float, float]]:
        """Arc-line pieces: legs, fillets (grown into spare leg length) and loops."""
        while True:
            self.drop_collinear()
            if len(self.verts) == 2:
                return [(float(math.hypot(*(self.verts[1] - self.verts[0]))), 0.0)]
            seg_len, heading, turn = _geometry(self.verts)
            d = self.fillet_lengths(turn)
            ratio = (d[:-1] + d[1:]) / seg_len
            worst = int(np.argmax(ratio))
            if ratio[worst] <= 1.0:
                break
            self.fix(worst, turn, d)
        slack = seg_len - d[:-1] - d[1:]
        grow = np.where(self.loop[1:-1], 0.0, 0.5 * np.minimum(slack[:-1], slack[1:]))
        d_in = d[1:-1] + grow
        d = np.concatenate([[0.0], d_in, [0.0]])
        out: list[tuple[float, float]] = []
        for j, length in enumerate(seg_len):
            out.append((float(max(length - d[j] - d[j + 1], 0.0)), 0.0))
            k = j + 1
            if k == len(seg_len):
                break
            if self.loop[k]:
                out += dubins(self.verts[k], float(heading[j]), self.verts[k],
                              float(heading[k]), self.radius)
            else:
                r = d_in[j] / math.tan(abs(float(turn[j])) / 2.0)
                out.append((float(r * abs(turn[j])), float(np.sign(turn[j]) / r)))
        return out


def smooth_path(points, min_turn_radius: float = 0.8, spacing: float = 0.005, *,
                tolerance: float = 0.02, source: str = "drawn path") -> Smoothed:
    """Round the corners of a hand-drawn polyline (see the module docstring)."""
    if not min_turn_radius > 0:
        raise ValueError(f"min_turn_radius must be > 0, got {min_turn_radius}")
    pts = validate_points(points, source)
    ids = _rdp_keep(pts, tolerance)
    simple = pts[ids]
    limit = 1.0 / min_turn_radius
    for margin in (1.01, 1.05, 1.2, 1.5):
        corners = _Corners(simple, ids, min_turn_radius * margin, min_turn_radius)
        pieces = corners.pieces()
        verts = corners.verts
        if len(verts) == 2 and np.hypot(*(verts[1] - verts[0])) < MIN_PATH_LENGTH:
            raise PathError(f"{source}: turns back on itself; draw the turn wider")
        heading = math.atan2(verts[1, 1] - verts[0, 1], verts[1, 0] - verts[0, 0])
        out = _arc_line(pieces, spacing, (float(verts[0, 0]), float(verts[0, 1]), heading))
        out[-1] = verts[-1]  # remove float drift from integrating the pieces
        if np.abs(curvature(out)).max() <= limit:
            notes = list(corners.notes)
            loops = int(corners.loop.sum())
            drawn = float(np.hypot(*np.diff(simple, axis=0).T).sum())
            made = float(np.hypot(*np.diff(out, axis=0).T).sum())
            if loops:
                notes.append(f"the path is {made:.1f} m long (drawn: {drawn:.1f} m)")
            return Smoothed(validate_points(out, source), notes, loops)
    raise PathError(f"{source}: could not smooth to a turn radius of {min_turn_radius:g} m")


def smooth_polyline(points, min_turn_radius: float = 0.8, spacing: float = 0.005, *,
                    tolerance: float = 0.02, source: str = "drawn path") -> np.ndarray:
    """The points of :func:`smooth_path`."""
    return smooth_path(points, min_turn_radius, spacing, tolerance=tolerance,
                       source=source).points


__all__ = ["Smoothed", "dubins", "smooth_path", "smooth_polyline"]
