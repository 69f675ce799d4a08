"""A path being followed: :class:`TrackedPath` (arc length, headings, nearest-waypoint
queries) and both tracking errors (see DESIGN.md section 2):

- :meth:`TrackedPath.paper_errors`: the paper's metric. Nearest *waypoint* to the payload,
  distance to it, and heading of the segment that starts there. On sparse paths it has a
  floor (a payload exactly on the path, half-way between waypoints 0.1 m apart, reads
  0.05 m).
- :meth:`TrackedPath.geometric_errors`: projection onto the polyline; signed cross-track
  error (positive when the payload is left of the path, REP 103) and the tangent there.

:meth:`TrackedPath.joined` makes one object of several paths ("parts"): each query row then
names its part and is answered against that path alone, in one batched call. A training
worker whose worlds follow 16 different paths evaluates them all at once; the per-call
overhead of numpy on small arrays made one call per path cost more than the physics.

:meth:`TrackedPath.to_torch` copies a path onto a torch device; its batched queries then take
and return tensors there (app/arrays.py: the same code, on the Warp backend's batch).
"""

from __future__ import annotations

import math
import os

import numpy as np

from app.arrays import namespace
from app.geometry import wrap_angle
from app.paths.geometry import _arc_length, _interp_xy
from app.paths.io import load_path, validate_points

_GLOBAL_CHUNK = 1_000_000  # max query x waypoint pairs evaluated at once
# Max query x candidate pairs of a windowed search at once: the candidate matrices then stay
# in the cache. Measured here (CPU time of PathTask.evaluate on the 30 training routes):
# 16 us per world at 512 worlds, 33 us at 4096 in one block (the Warp backend's batch).
_WINDOW_CHUNK = 1 << 18


class TrackedPath:
    """A validated path with arc length, headings and fast nearest-waypoint queries.

    Queries take one position ``(2,)`` or a batch ``(B, 2)``; a single query returns Python
    scalars, a batch returns arrays. ``hint`` (a waypoint index, or one per query) and
    ``window`` (metres of arc length) restrict the search to waypoints with
    ``|s - s[hint]| <= window``: it stops the answer jumping between the branches of a
    self-crossing path and costs O(B * window / spacing) instead of O(B * N).
    """

    def __init__(self, points, source: str = "path"):
        self.points = validate_points(points, source)
        self.source = source
        seg = np.diff(self.points, axis=0)
        self._seg = seg
        # Coordinates as separate contiguous arrays: the windowed searches gather and combine
        # x and y apart, which is several times cheaper than reducing over an axis of 2.
        self._px, self._py = self.points[:, 0].copy(), self.points[:, 1].copy()
        self._sx, self._sy = seg[:, 0].copy(), seg[:, 1].copy()
        self._seg_len2 = (seg ** 2).sum(axis=1)
        self.s = _arc_length(self.points)
        self.length = float(self.s[-1])
        yaw = np.arctan2(seg[:, 1], seg[:, 0])
        self.tangent_yaw = np.concatenate([yaw, yaw[-1:]])
        self.spacing = float(np.median(np.sqrt(self._seg_len2)))
        self._one_part()

    def _one_part(self) -> None:
        """Part bookkeeping of a single path: waypoints [0, N), searched by arc length."""
        n = len(self.points)
        self.parts = 1
        self.part_start = np.array([0])
        self.part_stop = np.array([n])
        self.lengths = np.array([self.length])
        self.end_yaw = self.tangent_yaw[-1:].copy()
        self._part_base = np.zeros(1)
        self._s_key = self.s  # non-decreasing over all waypoints: what searchsorted reads

    @classmethod
    def joined(cls, paths: list[TrackedPath]) -> TrackedPath:
        """Several paths as one object of ``len(paths)`` parts. Arrays indexed by waypoint
        (``points``, ``s``, ``tangent_yaw``) are the parts' concatenated, ``s`` each part's
        own arc length; every query takes ``part`` (one per row) and never leaves it.
        ``length`` is undefined (NaN): read ``lengths[part]``."""
        if not paths:
            raise ValueError("joined: no paths")
        self = cls.__new__(cls)
        self.source = "+".join(p.source for p in paths)
        self.points = np.concatenate([p.points for p in paths])
        self.s = np.concatenate([p.s for p in paths])
        self.tangent_yaw = np.concatenate([p.tangent_yaw for p in paths])
        # Segment i joins waypoints i and i+1; the one from a part's last waypoint to the
        # next part's first is never searched (a zero placeholder of unit length).
        gap = np.zeros((1, 2))
        self._seg = np.concatenate([a for p in paths for a in (p._seg, gap)][:-1])
        self._seg_len2 = np.concatenate([a for p in paths for a in (p._seg_len2, [1.0])][:-1])
        self._px, self._py = self.points[:, 0].copy(), self.points[:, 1].copy()
        self._sx, self._sy = self._seg[:, 0].copy(), self._seg[:, 1].copy()
        counts = np.array([len(p) for p in paths])
        self.parts = len(paths)
        self.part_stop = np.cumsum(counts)
        self.part_start = self.part_stop - counts
        self.lengths = np.array([p.length for p in paths])
        self.length = math.nan
        self.end_yaw = np.array([p.tangent_yaw[-1] for p in paths])
        self.spacing = float(np.median([p.spacing for p in paths]))
        # Each part's arc length shifted past the previous parts' (whole metres apart).
        self._part_base = np.concatenate([[0.0], np.cumsum(np.ceil(self.lengths) + 1.0)[:-1]])
        self._s_key = self.s + np.repeat(self._part_base, counts)
        return self

    # Array attributes: what to_torch copies.
    _ARRAYS = ("points", "s", "tangent_yaw", "_seg", "_seg_len2", "_px", "_py", "_sx", "_sy",
               "part_start", "part_stop", "lengths", "end_yaw", "_part_base", "_s_key")

    def to_torch(self, device="cpu") -> TrackedPath:
        """This path with its arrays as torch tensors on ``device`` (float64 and int64): its
        batched queries then take and return tensors there, with the same answers."""
        import torch

        out = self.__class__.__new__(self.__class__)
        out.__dict__.update(self.__dict__)
        for name in self._ARRAYS:
            setattr(out, name, torch.as_tensor(np.ascontiguousarray(getattr(self, name)),
                                               device=device))
        return out

    def _parts(self, part, n: int, xp=np) -> np.ndarray:
        if part is None:
            if self.parts != 1:
                raise ValueError("a joined path needs the part of each query")
            return xp.zeros(n, dtype=xp.int64)
        part = xp.broadcast_to(xp.asarray(part, dtype=xp.int64), (n,))
        if len(part) and (part.min() < 0 or part.max() >= self.parts):
            raise ValueError(f"part must be in [0, {self.parts}), got {part.min()}..{part.max()}")
        return part

    @classmethod
    def from_file(cls, file: str | os.PathLike) -> TrackedPath:
        return cls(load_path(file), os.fspath(file))

    def __len__(self) -> int:
        return len(self.points)

    # -- search --------------------------------------------------------------------------------

    def _window(self, hint, window: float, n: int, items: int, part: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Index ranges [lo, hi) of waypoints (or segments) within ``window`` of the hints,
        inside each row's part."""
        xp = namespace(part)
        h = xp.broadcast_to(xp.clip(xp.asarray(hint, dtype=xp.int64), 0, len(self) - 1), (n,))
        centre = self._s_key[h]
        lo = xp.searchsorted(self._s_key, centre - window, side="left")
        hi = xp.searchsorted(self._s_key, centre + window, side="right")
        first, stop = self.part_start[part], self.part_stop[part]
        if items == len(self) - 1:  # segments: include the ones that straddle the edges
            lo = xp.maximum(lo - 1, first)
            hi = xp.minimum(hi, stop - 1)
        elif self.parts > 1:
            lo, hi = xp.maximum(lo, first), xp.minimum(hi, stop)
        return lo, xp.maximum(hi, lo + 1)

    def _candidates(self, q: np.ndarray, hint, window, items: int, part=None):
        """Yield ``(rows, idx, mask)`` blocks: the candidate indices for each query row.

        Without a hint ``idx`` is ``arange(items)`` for every row (processed in chunks);
        with one it is a ``(rows, width)`` matrix of indices and ``mask`` marks the valid ones.
        A joined path searches each row's whole part when there is no hint.
        """
        n = len(q)
        xp = namespace(q)
        part = self._parts(part, n, xp)
        if self.parts > 1 and (hint is None or window is None):
            hint, window = self.part_start[part], math.inf
        if hint is None or window is None:
            step = max(1, _GLOBAL_CHUNK // items)
            cols = xp.arange(items)[None, :]
            for r0 in range(0, n, step):
                yield xp.arange(r0, min(n, r0 + step)), cols, None
            return
        if window < 0:
            raise ValueError(f"window must be >= 0, got {window}")
        lo, hi = self._window(hint, float(window), n, items, part)
        step = max(1, _WINDOW_CHUNK // max(1, int((hi - lo).max())))
        for r0 in range(0, n, step):
            rows = xp.arange(r0, min(n, r0 + step))
            width = int((hi[rows] - lo[rows]).max())
            idx = lo[rows, None] + xp.arange(width)[None, :]
            yield rows, xp.minimum(idx, items - 1), idx < hi[rows, None]

    @staticmethod
    def _pick(idx: np.ndarray, d2: np.ndarray, mask) -> tuple[np.ndarray, np.ndarray]:
        """Column of the minimum per row, and the candidate index it stands for."""
        xp = namespace(d2)
        if mask is not None:
            d2 = xp.where(mask, d2, np.inf)
        k = d2.argmin(axis=1)
        chosen = idx[0, k] if idx.shape[0] == 1 else idx[xp.arange(len(k)), k]
        return k, chosen

    @staticmethod
    def _as_batch(xy) -> tuple[np.ndarray, bool]:
        xp = namespace(xy)
        q = xp.asarray(xy, dtype=xp.float64)
        single = q.ndim == 1
        q = xp.atleast_2d(q)
        if q.ndim != 2 or q.shape[1] != 2:
            raise ValueError(f"xy must have shape (2,) or (B, 2), got {tuple(np.shape(xy))}")
        return q, single

    def _nearest(self, q: np.ndarray, hint, window, part=None) -> np.ndarray:
        xp = namespace(q)
        out = xp.empty(len(q), dtype=xp.int64)
        for rows, idx, mask in self._candidates(q, hint, window, len(self), part):
            dx = self._px[idx] - q[rows, 0, None]
            dy = self._py[idx] - q[rows, 1, None]
            out[rows] = self._pick(idx, dx * dx + dy * dy, mask)[1]
        return out

    def nearest_index(self, xy, hint=None, window: float | None = None, part=None):
        """Index of the nearest waypoint (Euclidean); see the class docstring for hints."""
        q, single = self._as_batch(xy)
        idx = self._nearest(q, hint, window, part)
        return int(idx[0]) if single else idx

    # -- errors --------------------------------------------------------------------------------

    def paper_errors(self, xy, yaw, hint=None, window: float | None = None, part=None):
        """The paper's errors ``(cte, he, idx)`` for payload position(s) and yaw(s).

        ``idx`` is the nearest waypoint, ``cte`` the distance to it (>= 0) and ``he`` the
        wrapped difference between the heading of segment idx -> idx+1 (the last segment for
        the last waypoint) and the payload yaw.
        """
        q, single = self._as_batch(xy)
        xp = namespace(q)
        idx = self._nearest(q, hint, window, part)
        d = q - self.points[idx]
        cte = xp.hypot(d[:, 0], d[:, 1])
        he = wrap_angle(self.tangent_yaw[idx] - xp.asarray(yaw, dtype=xp.float64))
        if single:
            return float(cte[0]), float(np.ravel(he)[0]), int(idx[0])
        return cte, xp.copy(xp.broadcast_to(he, cte.shape)), idx

    def geometric_errors(self, xy, yaw, hint=None, window: float | None = None, part=None):
        """Errors against the polyline itself: ``(cte_signed, he, s_proj)``.

        The payload is projected onto the nearest segment; ``cte_signed`` is the distance to
        the projection, positive when the payload is left of the path; ``he`` is the wrapped
        difference between that segment's heading and the payload yaw; ``s_proj`` is the arc
        length of the projection.
        """
        q, single = self._as_batch(xy)
        xp = namespace(q)
        seg_idx, t, d2 = self._project(q, hint, window, part)
        seg = self._seg[seg_idx]
        rel = q - self.points[seg_idx]
        cross = seg[:, 0] * rel[:, 1] - seg[:, 1] * rel[:, 0]
        cte = xp.where(cross >= 0, 1.0, -1.0) * xp.sqrt(d2)
        he = wrap_angle(self.tangent_yaw[seg_idx] - xp.asarray(yaw, dtype=xp.float64))
        s_proj = self.s[seg_idx] + t * xp.sqrt(self._seg_len2[seg_idx])
        if single:
            return float(cte[0]), float(np.ravel(he)[0]), float(s_proj[0])
        return cte, xp.copy(xp.broadcast_to(he, cte.shape)), s_proj

    def _project(self, q: np.ndarray, hint, window, part=None):
        """Nearest segment, its parameter t in [0, 1] and the squared distance, per query."""
        xp = namespace(q)
        best_j = xp.empty(len(q), dtype=xp.int64)
        best_t = xp.empty(len(q))
        best_d2 = xp.empty(len(q))
        for rows, idx, mask in self._candidates(q, hint, window, len(self) - 1, part):
            ax, ay = self._sx[idx], self._sy[idx]
            rx = q[rows, 0, None] - self._px[idx]
            ry = q[rows, 1, None] - self._py[idx]
            t = xp.clip((rx * ax + ry * ay) / self._seg_len2[idx], 0.0, 1.0)
            ex, ey = rx - t * ax, ry - t * ay
            d2 = ex * ex + ey * ey
            k, best_j[rows] = self._pick(idx, d2, mask)
            r = xp.arange(len(rows))
            best_t[rows] = t[r, k]
            best_d2[rows] = d2[r, k]
        return best_j, best_t, best_d2

    # -- misc ----------------------------------------------------------------------------------

    def distance_to_end(self, xy, part=None):
        """Euclidean distance from position(s) to the last waypoint (of each row's part)."""
        q, single = self._as_batch(xy)
        end = self.points[-1] if part is None else self.points[self.part_stop[part] - 1]
        d = q - end
        d = namespace(q).hypot(d[..., 0], d[..., 1])
        return float(d[0]) if single else d

    def point_at(self, s, part=None) -> np.ndarray:
        """Point(s) at arc length ``s`` (clamped to the path, or to each value's part)."""
        xp = namespace(self.points)
        if part is None:
            return _interp_xy(self.s, self.points, xp.clip(s, 0.0, self.length))
        part = xp.asarray(part)
        key = xp.clip(s, 0.0, self.lengths[part]) + self._part_base[part]
        return _interp_xy(self._s_key, self.points, key)

    def pose_at(self, s: float) -> tuple[float, float, float]:
        """``(x, y, yaw)`` at arc length ``s`` (clamped to the path): the point there and the
        heading of the path at the first waypoint at or after it (where bumps go across)."""
        x, y = self.point_at(s)
        i = min(int(np.searchsorted(self.s, s)), len(self) - 1)
        return float(x), float(y), float(self.tangent_yaw[i])

    def start_pose(self) -> tuple[float, float, float]:
        """``(x, y, yaw)`` of the first waypoint, heading along the first segment."""
        x, y = self.points[0]
        return float(x), float(y), float(self.tangent_yaw[0])
