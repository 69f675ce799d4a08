"""Path files and arrays: reading, parsing and validating waypoints, saving, file names.

A path is an ``(N, 2)`` float64 array of waypoints (metres, world frame, travel order).
Files are CSV with the header ``x,y``. Every problem with a file or an array raises
:class:`PathError` with a one-line message that names the source and the problem, so the
CLI can print it as is (exit status 2) and the browser can show it in a notification.
"""

from __future__ import annotations

import os
import re

import numpy as np

MAX_PATH_BYTES = 5_000_000
MAX_PATH_POINTS = 200_000
MIN_PATH_LENGTH = 1e-3  # metres; anything shorter is not a path a robot can follow
_DUPLICATE_TOL = 1e-9  # metres; consecutive points closer than this are the same point
_MAX_NAME_LEN = 64


class PathError(ValueError):
    """A bad path file or array. ``str(err)`` is always one line."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).splitlines()))


def _fail(source: str, problem: str) -> PathError:
    return PathError(f"{source}: {problem}")


def _short(text: str, limit: int = 40) -> str:
    """``repr`` of a field for an error message, escaped and truncated."""
    return repr(text if len(text) <= limit else text[:limit] + "...")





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
