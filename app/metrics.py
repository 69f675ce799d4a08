"""Tracking metrics (RMSE and max of cross-track and heading errors) and the paper's tables.

The headline names (``cte_rmse``, ``he_rmse``, ``cte_max``, ``he_max``) are the paper's
metric (nearest waypoint, see :meth:`app.paths.TrackedPath.paper_errors`); the ``geo_`` ones use
the projection onto the polyline (:meth:`app.paths.TrackedPath.geometric_errors`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.geometry import wrap_angle

__all__ = [
    "PAPER_TABLE_I",
    "PAPER_TABLE_II",
    "PAPER_TABLE_I_HARDWARE",
    "ErrorSample",
    "TrackingMetrics",
    "rmse",
]


@dataclass
class ErrorSample:
    """Errors at one control step (metres and radians)."""

    t: float
    paper_cte: float
    paper_he: float
    geo_cte: float
    geo_he: float


def rmse(values) -> float:
    """Root mean square of ``values``; NaN when empty."""
    v = np.asarray(values, dtype=np.float64).ravel()
    return float(np.sqrt(np.mean(v * v))) if v.size else math.nan


class _Running:
    """Running sum of squares and max of |x|: O(1) per sample."""

    __slots__ = ("max_abs", "sum_sq")

    def __init__(self) -> None:
        self.sum_sq = 0.0
        self.max_abs = 0.0

    def add(self, x: float) -> None:
        self.sum_sq += x * x
        self.max_abs = max(self.max_abs, abs(x))

    def add_many(self, x: np.ndarray) -> None:
        if len(x):
            self.sum_sq += float(np.dot(x, x))
            self.max_abs = max(self.max_abs, float(np.abs(x).max()))

    def rmse(self, n: int) -> float:
        return math.sqrt(self.sum_sq / n) if n else math.nan

    def max(self, n: int) -> float:
        return self.max_abs if n else math.nan


_FIELDS = ("paper_cte", "paper_he", "geo_cte", "geo_he")
_SUMMARY_NAMES = {"paper_cte": "cte", "paper_he": "he", "geo_cte": "geo_cte", "geo_he": "geo_he"}


class TrackingMetrics:
    """Accumulates errors over an episode; heading errors are wrapped to [-pi, pi) first."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.samples = 0
        self.last: ErrorSample | None = None
        self._acc = {name: _Running() for name in _FIELDS}

    def add(self, t: float, paper_cte: float, paper_he: float, geo_cte: float,
            geo_he: float) -> ErrorSample:
        """Record one step; returns the sample as stored (heading errors wrapped)."""
        sample = ErrorSample(float(t), float(paper_cte), float(wrap_angle(paper_he)),
                             float(geo_cte), float(wrap_angle(geo_he)))
        for name in _FIELDS:
            self._acc[name].add(getattr(sample, name))
        self.samples += 1
        self.last = sample
        return sample

    def add_many(self, t, paper_cte, paper_he, geo_cte, geo_he) -> None:
        """:meth:`add` for arrays of steps at once (a recording being replayed)."""
        cols = {"paper_cte": np.asarray(paper_cte, dtype=float),
                "paper_he": np.asarray(wrap_angle(np.asarray(paper_he, dtype=float))),
                "geo_cte": np.asarray(geo_cte, dtype=float),
                "geo_he": np.asarray(wrap_angle(np.asarray(geo_he, dtype=float)))}
        n = len(cols["paper_cte"])
        if n == 0:
            return
        for name in _FIELDS:
            self._acc[name].add_many(cols[name])
        self.samples += n
        self.last = ErrorSample(float(np.asarray(t)[-1]), *(float(cols[k][-1]) for k in _FIELDS))

    def summary(self) -> dict[str, float | int]:
        """``cte_rmse, he_rmse, cte_max, he_max`` (paper metric), the ``geo_`` versions and
        ``samples``; values are NaN when nothing was recorded."""
        n = self.samples
        out: dict[str, float | int] = {}
        for name in _FIELDS:
            key = _SUMMARY_NAMES[name]
            out[f"{key}_rmse"] = self._acc[name].rmse(n)
            out[f"{key}_max"] = self._acc[name].max(n)
        out["samples"] = n
        return out


# The paper's Table I (RMSE; metres for CTE, radians for HE), keyed by
# (payload, height, path kind). Simulation figures are our bar to beat.
PAPER_TABLE_I: dict[tuple[str, str, str], dict[str, float]] = {
    ("S1", "max", "variable"): {"cte": 0.0402, "he": 0.101},
    ("S1", "max", "constant"): {"cte": 0.2568, "he": 0.1018},
    ("S1", "mid", "variable"): {"cte": 0.2098, "he": 0.0771},
    ("S1", "mid", "constant"): {"cte": 0.2795, "he": 0.0841},
    ("S2", "max", "variable"): {"cte": 0.2413, "he": 0.0571},
    ("S2", "max", "constant"): {"cte": 0.2531, "he": 0.0979},
    ("S2", "mid", "variable"): {"cte": 0.1197, "he": 0.0601},
    ("S2", "mid", "constant"): {"cte": 0.2323, "he": 0.0698},
}

# The hardware columns of the same table.
PAPER_TABLE_I_HARDWARE: dict[tuple[str, str, str], dict[str, float]] = {
    ("S1", "max", "variable"): {"cte": 0.144, "he": 0.1113},
    ("S1", "max", "constant"): {"cte": 0.2842, "he": 0.063},
    ("S1", "mid", "variable"): {"cte": 0.1013, "he": 0.1501},
    ("S1", "mid", "constant"): {"cte": 0.316, "he": 0.0918},
    ("S2", "max", "variable"): {"cte": 0.1482, "he": 0.2207},
    ("S2", "max", "constant"): {"cte": 0.3102, "he": 0.1781},
    ("S2", "mid", "variable"): {"cte": 0.1948, "he": 0.2367},
    ("S2", "mid", "constant"): {"cte": 0.3113, "he": 0.1293},
}

# Bumpy surface, straight line, hardware (RMSE), keyed by the `--bumps` value.
PAPER_TABLE_II: dict[str, dict[str, float]] = {
    "single": {"cte": 0.3463, "he": 0.1823},
    "dual": {"cte": 0.5205, "he": 0.2802},
}
