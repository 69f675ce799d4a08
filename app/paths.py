"""Paths for the payload: files, generators, smoothing and tracking errors.

A path is an ``(N, 2)`` float64 array of waypoints (metres, world frame, travel order).
Files are CSV with the header ``x,y``. Every problem with a file or an array raises
:class:`PathError` with a one-line message that names the source and the problem, so the
CLI can print it as is (exit status 2) and the browser can show it in a notification.

Two error metrics are provided (see DESIGN.md section 2):

- :meth:`Path.paper_errors`: the paper's metric. Nearest *waypoint* to the payload, distance
  to it, and heading of the segment that starts there. On sparse paths it has a floor (a
  payload exactly on the path, half-way between waypoints 0.1 m apart, reads 0.05 m).
- :meth:`Path.geometric_errors`: projection onto the polyline; signed cross-track error
  (positive when the payload is left of the path, REP 103) and the tangent there.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence

import numpy as np

from app.geometry import wrap_angle

__all__ = [
    "MAX_PATH_BYTES",
    "MAX_PATH_POINTS",
    "Path",
    "PathError",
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
    "smooth_polyline",
    "straight",
    "validate_points",
    "variable_sine",
    "wrap_angle",
]

MAX_PATH_BYTES = 5_000_000
MAX_PATH_POINTS = 200_000
MIN_PATH_LENGTH = 1e-3  # metres; anything shorter is not a path a robot can follow
_DUPLICATE_TOL = 1e-9  # metres; consecutive points closer than this are the same point
_MAX_NAME_LEN = 64
_GLOBAL_CHUNK = 1_000_000  # max query x waypoint pairs evaluated at once


class PathError(ValueError):
    """A bad path file or array. ``str(err)`` is always one line."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).splitlines()))


def _fail(source: str, problem: str) -> PathError:
    return PathError(f"{source}: {problem}")


def _short(text: str, limit: int = 40) -> str:
    """``repr`` of a field for an error message, escaped and truncated."""
    return repr(text if len(text) <= limit else text[:limit] + "...")


# ---------------------------------------------------------------------------------------------
# Files and validation
# ---------------------------------------------------------------------------------------------


def load_path(file: str | os.PathLike) -> np.ndarray:
    """Read a CSV path file (header ``x,y``) into a validated ``(N, 2)`` array. Only a
    regular file of at most :data:`MAX_PATH_BYTES` is read (a FIFO or ``/dev/zero`` is
    refused, not waited on or read for ever)."""
    from app.safefiles import FileRefused, read_limited

    source = os.fspath(file)
    try:
        raw = read_limited(source, MAX_PATH_BYTES)
    except FileRefused as err:
        raise PathError(str(err)) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise _fail(source, "not a UTF-8 text file") from None
    return parse_path_text(text, source)


def parse_path_text(text: str, source: str) -> np.ndarray:
    """Parse the text of a path file; ``source`` names it in error messages."""
    if len(text) > MAX_PATH_BYTES:
        raise _fail(source, f"file is too large (limit {MAX_PATH_BYTES} bytes)")
    text = text.removeprefix("\ufeff")
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise _fail(source, "file is empty")
    header = [field.strip() for field in lines[0].split(",")]
    if header != ["x", "y"]:
        raise _fail(source, f"line 1: expected the header 'x,y', got {_short(lines[0])}")
    rows = lines[1:]
    if not rows:
        raise _fail(source, "no points after the header 'x,y'")
    if len(rows) > MAX_PATH_POINTS:
        raise _fail(source, f"too many points ({len(rows)}, limit {MAX_PATH_POINTS})")
    values = np.empty((len(rows), 2))
    for i, line in enumerate(rows):
        values[i] = _parse_row(line, source, lineno=i + 2)
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise _fail(source, f"line {i + 2}: {_short(rows[i])} is not a finite point")
    return validate_points(values, source)


def _parse_row(line: str, source: str, lineno: int) -> tuple[float, float]:
    fields = line.split(",")
    if len(fields) != 2:
        if not line.strip():
            raise _fail(source, f"line {lineno}: empty line")
        raise _fail(source, f"line {lineno}: expected 2 values (x,y), got {len(fields)}")
    out = []
    for field in fields:
        try:
            out.append(float(field))
        except ValueError:
            raise _fail(source, f"line {lineno}: {_short(field.strip())} is not a number") from None
    return out[0], out[1]


def validate_points(points, source: str = "points") -> np.ndarray:
    """Check an array of waypoints and return a clean float64 copy.

    The copy has consecutive duplicate points removed. Raises :class:`PathError` unless the
    array has shape ``(N, 2)``, is finite, has at least two distinct points and a positive
    length, and is within :data:`MAX_PATH_POINTS`.
    """
    try:
        pts = np.array(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise _fail(source, "not an array of numbers") from None
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise _fail(source, f"expected an (N, 2) array of x,y points, got shape {pts.shape}")
    n = len(pts)
    if n > MAX_PATH_POINTS:
        raise _fail(source, f"too many points ({n}, limit {MAX_PATH_POINTS})")
    if n < 2:
        raise _fail(source, f"need at least two points, got {n}")
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        raise _fail(source, f"point {int(np.argmax(bad))} is not finite (NaN or inf)")
    step = np.hypot(*np.diff(pts, axis=0).T)
    keep = np.concatenate([[True], step > _DUPLICATE_TOL])
    pts = np.ascontiguousarray(pts[keep])
    if len(pts) < 2:
        raise _fail(source, f"all {n} points are the same; need at least two distinct points")
    length = float(step.sum())
    if length < MIN_PATH_LENGTH:
        raise _fail(source, f"path length {length:.3g} m is too short (zero-length path)")
    return pts


def save_path(file: str | os.PathLike, points) -> None:
    """Write a path file (header ``x,y``), validating the points first.

    Values are rounded to 1e-9 m and written with Python's shortest round-trip repr, so
    a reload gives exactly the rounded values and files stay small and readable.
    """
    source = os.fspath(file)
    pts = np.round(validate_points(points, source), 9) + 0.0  # + 0.0 turns -0.0 into 0.0
    body = "".join(f"{x!r},{y!r}\n" for x, y in pts.tolist())
    with open(source, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("x,y\n" + body)


def sanitize_path_name(name: str) -> str:
    """A safe file stem for a user-drawn path saved in ``paths/`` (no ``.csv`` suffix).

    Lowercase letters, digits, ``_`` and ``-`` only; whitespace becomes ``_``; a trailing
    ``.csv`` is dropped; no leading ``-`` (it would read as a CLI option); at most 64 chars.
    """
    stem = str(name).strip()
    if stem.lower().endswith(".csv"):
        stem = stem[:-4]
    stem = re.sub(r"\s+", "_", stem.lower())
    stem = re.sub(r"[^a-z0-9_-]", "", stem).lstrip("-")[:_MAX_NAME_LEN]
    if not stem.strip("_-"):
        raise PathError(f"path name {_short(str(name))}: no usable characters (use a-z, 0-9, _, -)")
    return stem


# ---------------------------------------------------------------------------------------------
# Geometry of polylines
# ---------------------------------------------------------------------------------------------


def _arc_length(pts: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])


def _interp_xy(s: np.ndarray, pts: np.ndarray, query) -> np.ndarray:
    return np.stack([np.interp(query, s, pts[:, 0]), np.interp(query, s, pts[:, 1])], axis=-1)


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


# ---------------------------------------------------------------------------------------------
# Arc-line paths: the exact geometry behind the generators and the corner rounding
# ---------------------------------------------------------------------------------------------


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


def smooth_polyline(points, min_turn_radius: float = 0.8, spacing: float = 0.005, *,
                    tolerance: float = 0.02, source: str = "drawn path") -> np.ndarray:
    """Round a hand-drawn polyline's corners to ``min_turn_radius``: see
    :mod:`app.smoothing` (which keeps every turn, looping around one that is too tight)."""
    from app.smoothing import smooth_polyline as smooth

    return smooth(points, min_turn_radius, spacing, tolerance=tolerance, source=source)



# ---------------------------------------------------------------------------------------------
# Generators. All start at the origin heading +x.
# ---------------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------------
# Path: nearest waypoint and tracking errors
# ---------------------------------------------------------------------------------------------


class Path:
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

    @classmethod
    def from_file(cls, file: str | os.PathLike) -> Path:
        return cls(load_path(file), os.fspath(file))

    def __len__(self) -> int:
        return len(self.points)

    # -- search --------------------------------------------------------------------------------

    def _window(self, hint, window: float, n: int, items: int) -> tuple[np.ndarray, np.ndarray]:
        """Index ranges [lo, hi) of waypoints (or segments) within ``window`` of the hints."""
        h = np.broadcast_to(np.clip(np.asarray(hint, dtype=np.int64), 0, len(self) - 1), (n,))
        centre = self.s[h]
        lo = np.searchsorted(self.s, centre - window, side="left")
        hi = np.searchsorted(self.s, centre + window, side="right")
        if items == len(self) - 1:  # segments: include the ones that straddle the edges
            lo = np.maximum(lo - 1, 0)
            hi = np.minimum(hi, items)
        return lo, np.maximum(hi, lo + 1)

    def _candidates(self, q: np.ndarray, hint, window, items: int):
        """Yield ``(rows, idx, mask)`` blocks: the candidate indices for each query row.

        Without a hint ``idx`` is ``arange(items)`` for every row (processed in chunks);
        with one it is a ``(rows, width)`` matrix of indices and ``mask`` marks the valid ones.
        """
        n = len(q)
        if hint is None or window is None:
            step = max(1, _GLOBAL_CHUNK // items)
            cols = np.arange(items)[None, :]
            for r0 in range(0, n, step):
                yield np.arange(r0, min(n, r0 + step)), cols, None
            return
        if window < 0:
            raise ValueError(f"window must be >= 0, got {window}")
        lo, hi = self._window(hint, float(window), n, items)
        width = int((hi - lo).max())
        idx = lo[:, None] + np.arange(width)[None, :]
        mask = idx < hi[:, None]
        yield np.arange(n), np.minimum(idx, items - 1), mask

    @staticmethod
    def _pick(idx: np.ndarray, d2: np.ndarray, mask) -> tuple[np.ndarray, np.ndarray]:
        """Column of the minimum per row, and the candidate index it stands for."""
        if mask is not None:
            d2 = np.where(mask, d2, np.inf)
        k = d2.argmin(axis=1)
        chosen = idx[0, k] if idx.shape[0] == 1 else idx[np.arange(len(k)), k]
        return k, chosen

    @staticmethod
    def _as_batch(xy) -> tuple[np.ndarray, bool]:
        q = np.asarray(xy, dtype=np.float64)
        single = q.ndim == 1
        q = np.atleast_2d(q)
        if q.ndim != 2 or q.shape[1] != 2:
            raise ValueError(f"xy must have shape (2,) or (B, 2), got {np.shape(xy)}")
        return q, single

    def _nearest(self, q: np.ndarray, hint, window) -> np.ndarray:
        out = np.empty(len(q), dtype=np.int64)
        for rows, idx, mask in self._candidates(q, hint, window, len(self)):
            dx = self._px[idx] - q[rows, 0, None]
            dy = self._py[idx] - q[rows, 1, None]
            out[rows] = self._pick(idx, dx * dx + dy * dy, mask)[1]
        return out

    def nearest_index(self, xy, hint=None, window: float | None = None):
        """Index of the nearest waypoint (Euclidean); see the class docstring for hints."""
        q, single = self._as_batch(xy)
        idx = self._nearest(q, hint, window)
        return int(idx[0]) if single else idx

    # -- errors --------------------------------------------------------------------------------

    def paper_errors(self, xy, yaw, hint=None, window: float | None = None):
        """The paper's errors ``(cte, he, idx)`` for payload position(s) and yaw(s).

        ``idx`` is the nearest waypoint, ``cte`` the distance to it (>= 0) and ``he`` the
        wrapped difference between the heading of segment idx -> idx+1 (the last segment for
        the last waypoint) and the payload yaw.
        """
        q, single = self._as_batch(xy)
        idx = self._nearest(q, hint, window)
        cte = np.hypot(*(q - self.points[idx]).T)
        he = wrap_angle(self.tangent_yaw[idx] - np.asarray(yaw, dtype=np.float64))
        if single:
            return float(cte[0]), float(np.ravel(he)[0]), int(idx[0])
        return cte, np.broadcast_to(he, cte.shape).copy(), idx

    def geometric_errors(self, xy, yaw, hint=None, window: float | None = None):
        """Errors against the polyline itself: ``(cte_signed, he, s_proj)``.

        The payload is projected onto the nearest segment; ``cte_signed`` is the distance to
        the projection, positive when the payload is left of the path; ``he`` is the wrapped
        difference between that segment's heading and the payload yaw; ``s_proj`` is the arc
        length of the projection.
        """
        q, single = self._as_batch(xy)
        seg_idx, t, d2 = self._project(q, hint, window)
        seg = self._seg[seg_idx]
        rel = q - self.points[seg_idx]
        cross = seg[:, 0] * rel[:, 1] - seg[:, 1] * rel[:, 0]
        cte = np.where(cross >= 0, 1.0, -1.0) * np.sqrt(d2)
        he = wrap_angle(self.tangent_yaw[seg_idx] - np.asarray(yaw, dtype=np.float64))
        s_proj = self.s[seg_idx] + t * np.sqrt(self._seg_len2[seg_idx])
        if single:
            return float(cte[0]), float(np.ravel(he)[0]), float(s_proj[0])
        return cte, np.broadcast_to(he, cte.shape).copy(), s_proj

    def _project(self, q: np.ndarray, hint, window):
        """Nearest segment, its parameter t in [0, 1] and the squared distance, per query."""
        best_j = np.empty(len(q), dtype=np.int64)
        best_t = np.empty(len(q))
        best_d2 = np.empty(len(q))
        for rows, idx, mask in self._candidates(q, hint, window, len(self) - 1):
            ax, ay = self._sx[idx], self._sy[idx]
            rx = q[rows, 0, None] - self._px[idx]
            ry = q[rows, 1, None] - self._py[idx]
            t = np.clip((rx * ax + ry * ay) / self._seg_len2[idx], 0.0, 1.0)
            ex, ey = rx - t * ax, ry - t * ay
            d2 = ex * ex + ey * ey
            k, best_j[rows] = self._pick(idx, d2, mask)
            r = np.arange(len(rows))
            best_t[rows] = t[r, k]
            best_d2[rows] = d2[r, k]
        return best_j, best_t, best_d2

    # -- misc ----------------------------------------------------------------------------------

    def distance_to_end(self, xy):
        """Euclidean distance from position(s) to the last waypoint."""
        q, single = self._as_batch(xy)
        d = np.hypot(*(q - self.points[-1]).T)
        return float(d[0]) if single else d

    def point_at(self, s) -> np.ndarray:
        """Point(s) at arc length ``s`` (clamped to the path)."""
        return _interp_xy(self.s, self.points, np.clip(s, 0.0, self.length))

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
