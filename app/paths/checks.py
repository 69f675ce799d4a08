"""Sanity bounds for the paths users give (files, uploads, drawings), with clear messages.

A file can be perfectly valid CSV and still be a path nobody can drive: a tenth of a metre
long (it "completes" at t = 0), waypoints metres apart (the nearest-waypoint error jumps
past the off-path limit), or a billion metres from the origin (the 3D view goes blank,
the follow camera breaks and the physics blows up). :func:`check_user_path` refuses those
with a :class:`~app.paths.PathError` that says what to change; the bounds are in
:mod:`app.limits`.
"""

from __future__ import annotations

import numpy as np

from app.limits import PATH_MAX_GAP, PATH_MAX_LENGTH, PATH_MIN_LENGTH, WORLD_RADIUS
from app.paths.io import MAX_PATH_POINTS, PathError
from app.paths.track import TrackedPath


class OutsideWorld(PathError):
    """A path that lies (partly) beyond :data:`~app.limits.WORLD_RADIUS`."""


def check_world(path: TrackedPath) -> None:
    """Refuse a path with a waypoint farther than WORLD_RADIUS from the origin."""
    r = np.hypot(path.points[:, 0], path.points[:, 1])
    i = int(np.argmax(r))
    if r[i] > WORLD_RADIUS:
        x, y = path.points[i]
        raise OutsideWorld(f"{path.source}: waypoint {i + 1} at ({x:.4g}, {y:.4g}) m is "
                           f"{r[i]:.3g} m from the origin; the simulated world is "
                           f"{WORLD_RADIUS:g} m around it (shift the path towards 0, 0)")


def fill_gaps(path: TrackedPath, spacing: float = 0.1) -> tuple[TrackedPath, list[str]]:
    """The same polyline with waypoints added where they are more than PATH_MAX_GAP apart
    (every ``spacing`` metres along the segment), and a note saying so."""
    pts = path.points
    gaps = np.hypot(*np.diff(pts, axis=0).T)
    if gaps.max() <= PATH_MAX_GAP:
        return path, []
    out = [pts[:1]]
    for a, b, g in zip(pts[:-1], pts[1:], gaps, strict=True):
        n = max(1, int(np.ceil(g / spacing))) if g > PATH_MAX_GAP else 1
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    filled = np.concatenate(out)
    if len(filled) > MAX_PATH_POINTS:
        raise PathError(f"{path.source}: waypoints up to {gaps.max():.2f} m apart and too "
                        f"long to fill in ({len(filled)} points, limit {MAX_PATH_POINTS})")
    note = (f"waypoints up to {gaps.max():.2f} m apart: filled in every {spacing:g} m "
            f"along the same lines")
    return TrackedPath(filled, path.source), [note]


def prepare_user_path(path: TrackedPath) -> tuple[TrackedPath, list[str]]:
    """:func:`fill_gaps` then :func:`check_user_path`: a path a user gave, ready to run."""
    check_world(path)
    filled, notes = fill_gaps(path)
    return check_user_path(filled), notes


def check_user_path(path: TrackedPath, world: bool = True) -> TrackedPath:
    """Refuse a path outside the world (unless ``world`` is False: the caller reports that
    as a simulation failure), shorter than PATH_MIN_LENGTH, longer than PATH_MAX_LENGTH or
    with waypoints more than PATH_MAX_GAP apart."""
    if world:
        check_world(path)
    if path.length < PATH_MIN_LENGTH:
        raise PathError(f"{path.source}: the path is {path.length:.2f} m long; it must be at "
                        f"least {PATH_MIN_LENGTH:g} m (the run ends within 0.3 m of the end)")
    if path.length > PATH_MAX_LENGTH:
        raise PathError(f"{path.source}: the path is {path.length:.0f} m long, more than "
                        f"{PATH_MAX_LENGTH:g} m")
    gaps = np.hypot(*np.diff(path.points, axis=0).T)
    j = int(np.argmax(gaps))
    if gaps[j] > PATH_MAX_GAP:
        raise PathError(f"{path.source}: waypoints {j + 1} and {j + 2} are {gaps[j]:.2f} m "
                        f"apart; at most {PATH_MAX_GAP:g} m is allowed (resample the path, "
                        f"e.g. every 0.1 m)")
    return path


__all__ = ["OutsideWorld", "check_user_path", "check_world", "fill_gaps", "prepare_user_path"]
