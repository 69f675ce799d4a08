"""Paths for the payload: files, geometry, smoothing, generators and the tracked path.

A path is an ``(N, 2)`` float64 array of waypoints (metres, world frame, travel order);
:class:`TrackedPath` is one being followed (nearest waypoint, both tracking errors).

- :mod:`app.paths.io`: CSV files and arrays, validation, :class:`PathError`, file names;
- :mod:`app.paths.geometry`: arc length, resampling, curvature, arc-line chains;
- :mod:`app.paths.smoothing`: a hand-drawn polyline rounded to a minimum turn radius;
- :mod:`app.paths.generators`: straight, arcs, S-curves, sines, lane change, loops;
- :mod:`app.paths.track`: :class:`TrackedPath`;
- :mod:`app.paths.checks`: sanity bounds for the paths users give.

Everything is re-exported here (``from app import paths as P; P.load_path(...)``).
"""

from __future__ import annotations

from app.geometry import wrap_angle
from app.paths.generators import (
    arc,
    figure_eight,
    gradual_sine,
    lab_loop,
    lane_change,
    s_curve,
    sine,
    straight,
    variable_sine,
)
from app.paths.geometry import (
    _advance,
    _arc_length,
    _arc_line,
    _interp_xy,
    _position_integral,
    _sample_count,
    curvature,
    resample,
)
from app.paths.io import (
    MAX_PATH_BYTES,
    MAX_PATH_POINTS,
    MIN_PATH_LENGTH,
    PathError,
    load_path,
    parse_path_text,
    sanitize_path_name,
    save_path,
    validate_points,
)
from app.paths.smoothing import smooth_path, smooth_polyline
from app.paths.track import TrackedPath

__all__ = [
    "MAX_PATH_BYTES",
    "MAX_PATH_POINTS",
    "MIN_PATH_LENGTH",
    "PathError",
    "TrackedPath",
    "arc",
    "curvature",
    "figure_eight",
    "gradual_sine",
    "lab_loop",
    "lane_change",
    "load_path",
    "parse_path_text",
    "resample",
    "s_curve",
    "sanitize_path_name",
    "save_path",
    "sine",
    "smooth_path",
    "smooth_polyline",
    "straight",
    "validate_points",
    "variable_sine",
    "wrap_angle",
    # internals that generators elsewhere (app/rl) and tests build on
    "_advance",
    "_arc_length",
    "_arc_line",
    "_interp_xy",
    "_position_integral",
    "_sample_count",
]
