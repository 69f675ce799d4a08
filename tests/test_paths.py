"""Path files, validation, generators, smoothing and nearest-waypoint search."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app import paths
from app.paths import PathError

PATHS_DIR = Path(__file__).resolve().parent.parent / "paths"
PATH_FILES = sorted(PATHS_DIR.glob("*.csv"))


def _write(tmp_path: Path, text: str, name: str = "p.csv") -> Path:
    file = tmp_path / name
    file.write_text(text, newline="")
    return file


def _error(file) -> str:
    with pytest.raises(PathError) as info:
        paths.load_path(file)
    message = str(info.value)
    assert "\n" not in message
    assert "\r" not in message
    assert message.startswith(f"{file}: ")
    return message


# -- files ------------------------------------------------------------------------------------


def test_load_accepts_crlf_whitespace_and_trailing_lines(tmp_path):
    file = _write(tmp_path, " x , y \r\n0,0\r\n1, 0\r\n1,1\r\n\r\n\n  \n")
    np.testing.assert_array_equal(paths.load_path(file), [[0, 0], [1, 0], [1, 1]])


def test_load_drops_consecutive_duplicates(tmp_path):
    file = _write(tmp_path, "x,y\n0,0\n0,0\n1,0\n1,0\n2,0\n0,0\n")
    np.testing.assert_array_equal(paths.load_path(file), [[0, 0], [1, 0], [2, 0], [0, 0]])


def test_save_load_roundtrip(tmp_path):
    pts = paths.figure_eight(spacing=0.05)
    file = tmp_path / "eight.csv"
    paths.save_path(file, pts)
    assert file.read_text().startswith("x,y\n0.0,0.0\n")
    np.testing.assert_allclose(paths.load_path(file), pts, atol=1e-9)
    with pytest.raises(PathError):
        paths.save_path(tmp_path / "bad.csv", [[0.0, 0.0]])


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("", "empty"),
        ("\n\n  \n", "empty"),
        ("x,y\n", "no points"),
        ("x,y\n1,2\n", "at least two points"),
        ("x,y\n1,2\n1,2\n1,2\n", "same"),
        ("x,y\n0,0\n1,nan\n", "line 3"),
        ("x,y\n0,0\ninf,1\n", "line 3"),
        ("x,y\n0,0\n1,0\n2,abc\n", "line 4: 'abc' is not a number"),
        ("x,y\n0,0\n1,0,5\n", "line 3: expected 2 values"),
        ("x,y\n0,0\n1\n", "line 3: expected 2 values"),
        ("x,y\n0,0\n\n1,0\n", "line 3: empty line"),
        ("a,b\n0,0\n1,0\n", "header"),
        ("0,0\n1,0\n", "header"),
        ("x,y,z\n0,0,0\n", "header"),
        ("x,y\n0,0\n0.0000001,0\n", "too short"),
    ],
)
def test_bad_files(tmp_path, text, expect):
    assert expect in _error(_write(tmp_path, text))


def test_missing_file(tmp_path):
    assert "not found" in _error(tmp_path / "nope.csv")


def test_directory(tmp_path):
    assert "directory" in _error(tmp_path)


def test_binary_file(tmp_path):
    file = tmp_path / "bin.csv"
    file.write_bytes(b"x,y\n\xff\xfe\x00\n")
    assert "UTF-8" in _error(file)


def test_huge_file_is_refused_before_reading(tmp_path):
    file = tmp_path / "huge.csv"
    with open(file, "wb") as fh:
        fh.write(b"x,y\n")
        fh.truncate(paths.MAX_PATH_BYTES + 1)  # sparse: fast to create
    assert "too large" in _error(file)


def test_too_many_points(tmp_path):
    n = paths.MAX_PATH_POINTS + 1
    file = _write(tmp_path, "x,y\n" + "".join(f"{i},0\n" for i in range(n)))
    assert "too many points" in _error(file)


def test_parse_text_names_the_upload():
    with pytest.raises(PathError, match=r"^upload 'mine\.csv': line 2"):
        paths.parse_path_text("x,y\n1,zz\n", "upload 'mine.csv'")


def test_validate_points():
    out = paths.validate_points([[0, 0], [0, 0], [1, 1]])
    assert out.dtype == np.float64
    assert out.shape == (2, 2)
    pts = np.array([[0.0, 0.0], [1.0, 0.0]])
    assert paths.validate_points(pts) is not pts
    for bad, expect in [
        (np.zeros((3, 3)), "shape"),
        ([1, 2, 3], "shape"),
        ([[0, 0], [1, np.nan]], "point 1 is not finite"),
        ([[0, 0], [0, 0]], "same"),
        ("abc", "numbers"),
        (np.zeros((paths.MAX_PATH_POINTS + 1, 2)), "too many"),
    ]:
        with pytest.raises(PathError, match=expect) as info:
            paths.validate_points(bad, source="browser")
        assert str(info.value).startswith("browser: ")


@pytest.mark.parametrize(
    ("name", "expect"),
    [
        ("My Path", "my_path"),
        ("figure-8 v2.csv", "figure-8_v2"),
        ("../../etc/passwd", "etcpasswd"),
        ("..hidden", "hidden"),
        ("--rm -rf", "rm_-rf"),
        ("Ünïcode ok", "ncode_ok"),
        ("a" * 100, "a" * 64),
    ],
)
def test_sanitize_path_name(name, expect):
    assert paths.sanitize_path_name(name) == expect


@pytest.mark.parametrize("name", ["", "   ", "...", "***.csv", "-_-", "日本"])
def test_sanitize_path_name_rejects(name):
    with pytest.raises(PathError):
        paths.sanitize_path_name(name)


# -- geometry ---------------------------------------------------------------------------------


def test_resample():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0], [3.0, 2.0]])
    out = paths.resample(pts, 0.01)
    step = np.hypot(*np.diff(out, axis=0).T)
    assert step.max() <= 0.01 * 1.001
    assert step.min() > 0.01 * 0.9  # chords at the corners
    np.testing.assert_array_equal(out[[0, -1]], pts[[0, -1]])
    assert paths.TrackedPath(out).length == pytest.approx(5.0, abs=0.01)
    with pytest.raises(ValueError, match="spacing"):
        paths.resample(pts, 0.0)


@pytest.mark.parametrize("spacing", [0.005, 0.1])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_curvature_of_an_arc(spacing, sign):
    radius = 3.0
    k = paths.curvature(paths.arc(radius, sign * 1.5, spacing))
    np.testing.assert_allclose(k, sign / radius, rtol=1e-3)  # left turn positive


def test_curvature_of_a_straight_and_a_noisy_line():
    assert np.abs(paths.curvature(paths.straight(2.0))).max() < 1e-9
    rng = np.random.default_rng(0)
    noisy = paths.straight(5.0) + rng.normal(0.0, 2e-4, (1001, 2))
    assert np.abs(paths.curvature(noisy)).max() < 0.3


def test_smooth_right_angle_corner():
    pts = paths.smooth_polyline([[0, 0], [3, 0], [3, 3]], min_turn_radius=0.8, spacing=0.005)
    assert np.abs(paths.curvature(pts)).max() <= 1 / 0.8
    np.testing.assert_allclose(pts[0], [0, 0], atol=0.03)
    np.testing.assert_allclose(pts[-1], [3, 3], atol=0.03)
    step = np.hypot(*np.diff(pts, axis=0).T)
    np.testing.assert_allclose(step, 0.005, rtol=0.01)
    assert paths.TrackedPath(pts).start_pose()[2] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize(
    "polyline",
    [
        [[0, 0], [0.5, 0], [0.5, 0.5], [1, 0.5]],  # corners too close for the radius
        [[0, 0], [2, 0], [2, 2], [0, 2], [0, 0.5]],  # spiral-in
        [[0, 0], [1, 0], [1.3, 0.2], [1.5, 0.6], [1.6, 1.2]],  # several same-way turns
        [[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]],  # closed loop
    ],
)
def test_smooth_polyline_respects_the_radius(polyline):
    pts = paths.smooth_polyline(polyline, min_turn_radius=1.5)
    assert np.abs(paths.curvature(pts)).max() <= 1 / 1.5
    np.testing.assert_allclose(pts[0], polyline[0], atol=0.03)
    np.testing.assert_allclose(pts[-1], polyline[-1], atol=0.03)


def test_smooth_noisy_freehand_stroke():
    rng = np.random.default_rng(1)
    x = np.linspace(0.0, 6.0, 600)
    stroke = np.c_[x, np.sin(x)] + rng.normal(0.0, 0.005, (600, 2))
    pts = paths.smooth_polyline(stroke)
    assert np.abs(paths.curvature(pts)).max() <= 1 / 0.8
    assert np.abs(np.interp(pts[:, 0], x, np.sin(x)) - pts[:, 1]).max() < 0.05


def test_smooth_two_points_is_a_straight_line():
    pts = paths.smooth_polyline([[1.0, 1.0], [2.0, 2.0]], spacing=0.01)
    assert np.abs(paths.curvature(pts)).max() < 1e-9
    np.testing.assert_allclose(pts[[0, -1]], [[1, 1], [2, 2]])


def test_smooth_bad_input():
    for bad in ([[0, 0]], [[0, 0], [0, 0]], [[0, 0], [np.inf, 0]]):
        with pytest.raises(PathError):
            paths.smooth_polyline(bad)


@pytest.mark.parametrize("polyline, turn", [
    ([[0, 0], [1.5, 0], [0.05, 0.07]], 177),  # a sharp U-turn in three clicks (issue 11)
    ([[0, 0], [5, 0], [0, 0]], 180),  # out and back on the same line
    ([[0, 0], [3, 0], [3, 0.3], [0, 0.3]], 174),  # a U narrower than two radii
])
def test_smoothing_never_drops_a_turn(polyline, turn):
    """A turn too tight for the radius is kept as a keyhole loop at the clicked corner
    (and said so), not smoothed away into a short straight."""
    from app.paths.smoothing import smooth_path

    s = smooth_path(polyline, 0.8, 0.005)
    pts = s.points
    assert np.abs(paths.curvature(pts)).max() <= 1 / 0.8
    np.testing.assert_allclose(pts[[0, -1]], np.array(polyline, float)[[0, -1]], atol=1e-6)
    drawn = float(np.hypot(*np.diff(np.array(polyline, float), axis=0).T).sum())
    assert paths.TrackedPath(pts).length > drawn  # nothing was cut short
    # The path still reaches the far corner and turns round there.
    far = np.array(polyline[1] if turn != 174 else polyline[2], float)
    assert np.hypot(*(pts - far).T).min() < 0.05
    heading = np.unwrap(np.arctan2(*np.diff(pts, axis=0).T[::-1]))
    assert abs(abs(heading[-1] - heading[0]) - np.radians(turn)) < np.radians(3) or \
        abs(abs(heading[-1] - heading[0]) - (360 - turn) * np.pi / 180) < np.radians(3)
    assert s.loops == 1 and any("loops around it" in n for n in s.notes), s.notes
    assert any(f"{turn}°" in n for n in s.notes)


def test_dubins_reaches_the_goal_pose():
    from app.paths import _arc_line
    from app.paths.smoothing import dubins

    rng = np.random.default_rng(3)
    for _ in range(50):
        p0, p1 = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)
        h0, h1 = rng.uniform(-np.pi, np.pi, 2)
        pieces = dubins(p0, h0, p1, h1, 0.8)
        assert all(abs(k) <= 1 / 0.8 + 1e-12 for _, k in pieces)
        pts = _arc_line(pieces, 0.001, (p0[0], p0[1], h0))
        assert np.hypot(*(pts[-1] - p1)) < 1e-6


GENERATORS = {
    "straight": paths.straight,
    "arc": lambda: paths.arc(2.0, 1.0, 0.005),
    "sine": paths.sine,
    "gradual_sine": paths.gradual_sine,
    "variable_sine": paths.variable_sine,
    "s_curve": paths.s_curve,
    "lane_change": paths.lane_change,
    "figure_eight": paths.figure_eight,
    "lab_loop": paths.lab_loop,
}


@pytest.mark.parametrize("name", GENERATORS)
def test_generators_are_followable(name):
    pts = GENERATORS[name]()
    path = paths.TrackedPath(pts)
    assert np.abs(paths.curvature(pts)).max() < 1 / 1.5
    np.testing.assert_allclose(pts[0], [0.0, 0.0], atol=1e-12)
    assert path.start_pose()[2] == pytest.approx(0.0, abs=0.01)  # first chord of an arc
    assert path.length <= 30.0
    np.testing.assert_allclose(np.diff(path.s), path.spacing, rtol=1e-3)


def test_lab_loop_fits_the_lab():
    pts = paths.lab_loop()
    extent = pts.max(axis=0) - pts.min(axis=0)
    assert extent[0] <= 5.0
    assert extent[1] <= 2.0


# -- shipped files ----------------------------------------------------------------------------


def test_expected_files_are_shipped():
    names = {f.name for f in PATH_FILES}
    assert {"gradual_sine.csv", "variable_curvature.csv", "constant_curvature.csv",
            "straight_5m.csv", "s_curve.csv", "lane_change.csv", "figure_eight.csv",
            "lab_loop.csv"} <= names


@pytest.mark.parametrize("file", PATH_FILES, ids=lambda f: f.name)
def test_shipped_files_load_and_are_followable(file):
    pts = paths.load_path(file)
    assert file.stat().st_size < 1_000_000
    assert np.abs(paths.curvature(pts)).max() < 1 / 1.5
    assert paths.TrackedPath(pts).length <= 30.0


def test_shipped_spacings():
    dense = paths.TrackedPath(paths.load_path(PATHS_DIR / "variable_curvature.csv"))
    sparse = paths.TrackedPath(paths.load_path(PATHS_DIR / "constant_curvature.csv"))
    train = paths.TrackedPath(paths.load_path(PATHS_DIR / "gradual_sine.csv"))
    assert dense.spacing == pytest.approx(0.005, rel=0.01)
    assert sparse.spacing == pytest.approx(0.1, rel=0.01)
    assert train.spacing == pytest.approx(0.005, rel=0.01)
    assert np.abs(paths.curvature(dense.points)).max() < 1 / 2.5
    assert 12.0 <= dense.length <= 15.0


# -- Path queries -----------------------------------------------------------------------------


def test_path_attributes():
    path = paths.TrackedPath([[0, 0], [1, 0], [1, 1]])
    np.testing.assert_allclose(path.s, [0, 1, 2])
    np.testing.assert_allclose(path.tangent_yaw, [0, math.pi / 2, math.pi / 2])
    assert path.length == 2.0
    assert path.spacing == 1.0
    assert len(path) == 3
    assert path.start_pose() == (0.0, 0.0, 0.0)
    assert path.distance_to_end([1.0, 4.0]) == pytest.approx(3.0)
    np.testing.assert_allclose(path.distance_to_end([[1, 1], [0, 1]]), [0, 1])
    np.testing.assert_allclose(path.point_at(1.5), [1.0, 0.5])
    with pytest.raises(PathError):
        paths.TrackedPath([[0, 0]])


def test_nearest_index_windowed_matches_global():
    path = paths.TrackedPath(paths.variable_sine())
    rng = np.random.default_rng(2)
    hint = rng.integers(0, len(path), 500)
    xy = path.points[hint] + rng.normal(0.0, 0.2, (500, 2))
    drift = np.clip(hint + rng.integers(-100, 100, 500), 0, len(path) - 1)  # a stale hint
    glob = path.nearest_index(xy)
    win = path.nearest_index(xy, hint=drift, window=1.5)
    inside = np.abs(path.s[glob] - path.s[drift]) <= 1.5
    assert inside.mean() > 0.95
    np.testing.assert_array_equal(win[inside], glob[inside])
    # Brute force agrees with the global search.
    brute = np.argmin(((xy[:, None, :] - path.points[None]) ** 2).sum(-1), axis=1)
    np.testing.assert_array_equal(glob, brute)
    assert isinstance(path.nearest_index(xy[0]), int)
    assert path.nearest_index(xy[0], hint=int(drift[0]), window=1.5) == win[0]


def test_windowed_geometric_errors_match_global():
    path = paths.TrackedPath(paths.figure_eight(spacing=0.05))
    rng = np.random.default_rng(3)
    hint = rng.integers(0, len(path), 200)
    xy = path.points[hint] + rng.normal(0.0, 0.05, (200, 2))
    yaw = rng.uniform(-math.pi, math.pi, 200)
    g = path.geometric_errors(xy, yaw)
    w = path.geometric_errors(xy, yaw, hint=hint, window=0.5)
    same = np.abs(g[2] - path.s[hint]) < 0.3  # the global projection lies in the window
    for a, b in zip(g, w, strict=True):
        np.testing.assert_allclose(a[same], b[same], atol=1e-12)
    p = path.paper_errors(xy, yaw, hint=hint, window=0.5)
    assert np.all(p[0] >= 0)
    assert np.all(np.abs(p[1]) <= math.pi)


def test_figure_eight_crossing_follows_the_hint():
    path = paths.TrackedPath(paths.figure_eight())
    second = int(np.argmin(np.abs(path.s - path.length / 2)))  # the crossing, second pass
    np.testing.assert_allclose(path.points[second], [0.0, 0.0], atol=0.01)
    probe = [0.01, 0.002]
    assert path.s[path.nearest_index(probe, hint=3, window=1.0)] < 1.0
    near = path.nearest_index(probe, hint=second - 20, window=1.0)
    assert abs(path.s[near] - path.length / 2) < 0.1
    # The two passes cross at 60 degrees: the windowed heading follows the branch.
    _, he_first, _ = path.paper_errors(probe, 0.0, hint=3, window=1.0)
    _, he_second, _ = path.paper_errors(probe, 0.0, hint=second, window=1.0)
    assert he_first == pytest.approx(0.0, abs=0.01)
    assert he_second == pytest.approx(math.pi / 3, abs=0.01)
    _, ghe, s_proj = path.geometric_errors(probe, 0.0, hint=second, window=1.0)
    assert ghe == pytest.approx(math.pi / 3, abs=0.01)
    assert abs(s_proj - path.length / 2) < 0.1


def test_batch_of_64_on_a_dense_path_searches_only_the_window(monkeypatch):
    """What keeps per-step queries cheap on a dense path (the speed itself is for a bench):
    a hinted batch looks at the waypoints within the window of its hint, not at all of
    them, and finds the nearest of those."""
    path = paths.TrackedPath(paths.gradual_sine())
    rng = np.random.default_rng(4)
    hint = rng.integers(0, len(path), 64)
    xy = path.points[hint] + rng.normal(0.0, 0.05, (64, 2))
    examined = []
    real = path._candidates

    def counting(q, h, window, items, part=None):
        for rows, idx, mask in real(q, h, window, items, part):
            examined.append(int(mask.sum()) if mask is not None else len(rows) * idx.size)
            yield rows, idx, mask

    monkeypatch.setattr(path, "_candidates", counting)
    idx = path.nearest_index(xy, hint=hint, window=0.5)
    per_query = sum(examined) / 64
    assert per_query <= 2 * 0.5 / path.spacing + 3, per_query
    assert len(path) > 20 * per_query
    in_window = np.abs(path.s[None, :] - path.s[hint][:, None]) <= 0.5 + 1e-9
    d2 = np.where(in_window, ((xy[:, None, :] - path.points[None]) ** 2).sum(-1), np.inf)
    np.testing.assert_array_equal(idx, d2.argmin(axis=1))
    examined.clear()
    path.geometric_errors(xy, 0.0, hint=idx, window=0.5)
    assert 0 < sum(examined) / 64 <= 2 * 0.5 / path.spacing + 3


def test_paper_errors_at_the_last_waypoint_use_the_last_segment():
    path = paths.TrackedPath([[0, 0], [1, 0], [2, 1]])
    cte, he, idx = path.paper_errors([2.5, 1.0], 0.0)
    assert idx == 2
    assert cte == pytest.approx(0.5)
    assert he == pytest.approx(math.pi / 4)


def test_geometric_errors_beyond_the_end():
    path = paths.TrackedPath(paths.straight(1.0, 0.1))
    cte, _, s_proj = path.geometric_errors([[2.0, 0.0], [-1.0, -1.0]], [0.0, 0.0])
    np.testing.assert_allclose(np.abs(cte), [1.0, math.sqrt(2)])
    np.testing.assert_allclose(s_proj, [1.0, 0.0])


def test_wrap_angle():
    a = paths.wrap_angle(np.array([0.0, math.pi + 0.1, -math.pi - 0.1, 7 * math.pi]))
    np.testing.assert_allclose(a, [0.0, -math.pi + 0.1, math.pi - 0.1, -math.pi], atol=1e-12)


def test_pose_at_is_the_point_and_the_heading_there():
    path = paths.TrackedPath(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [2.0, 1.0]]), "steps")
    assert path.pose_at(0.0) == pytest.approx((0.0, 0.0, 0.0))
    assert path.pose_at(1.0) == pytest.approx((1.0, 0.0, np.pi / 2))  # on the corner
    assert path.pose_at(1.5) == pytest.approx((1.0, 0.5, 0.0))  # the next waypoint's heading
    assert path.pose_at(99.0) == pytest.approx((2.0, 1.0, 0.0))  # clamped to the end


def test_training_validation_and_test_routes_never_overlap():
    """Three seed streams: a policy is trained on one, chosen on another and reported on a
    third; none of them is a ``table`` path or a file in paths/."""
    from app.rl.routes import TEST, TRAIN, VALIDATION, routes
    from app.rl.validate import validation_paths

    sets = {s: routes(8, 0, s) for s in (TRAIN, VALIDATION, TEST)}
    names = [n for rs in sets.values() for n, _ in rs]
    assert len(set(names)) == len(names)
    firsts = {s: [tuple(np.round(p[5], 6)) for _, p in rs] for s, rs in sets.items()}
    assert not set(firsts[TRAIN]) & set(firsts[VALIDATION])
    assert not set(firsts[TEST]) & (set(firsts[TRAIN]) | set(firsts[VALIDATION]))
    val, test = validation_paths(3), validation_paths(3, test=True)
    assert len(val) == len(test) == 6
    assert all(n.startswith("test_") for n, _ in test)
    for (_, a), (_, b) in zip(val, test, strict=True):
        assert a.shape != b.shape or not np.allclose(a, b)
    # --test --routes-seed K: other routes of the test stream, the same turns.
    other = validation_paths(3, test=True, seed=11)
    assert [n for n, _ in other[:3]] == ["test_11_0", "test_11_1", "test_11_2"]
    assert not {tuple(np.round(p[5], 6)) for _, p in other[:3]} & (
        set(firsts[TRAIN]) | set(firsts[TEST]))
    for (_, a), (_, b) in zip(other[3:], test[3:], strict=True):
        np.testing.assert_array_equal(a, b)


def test_validate_cli_refuses_a_routes_seed_outside_the_test_set(capsys):
    from app.rl.validate import main

    for argv, why in ((["baseline", "--routes-seed", "3"], "with --test"),
                      (["baseline", "--test", "--routes-seed", "-1"], "0..4294967295"),
                      (["baseline", "--turns", "--bumps"], "different sets"),
                      (["baseline", "--turns", "--test", "--routes-seed", "2"], "with --test")):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        assert why in capsys.readouterr().err.splitlines()[-1]


def _reversals(pts: np.ndarray, tighter_than: float) -> int:
    """How often the curvature changes sign between stretches curved tighter than this
    radius."""
    k = paths.curvature(pts)
    signs = np.sign(k[np.abs(k) > 1.0 / tighter_than])
    return int((np.diff(signs) != 0).sum())


def test_reversal_routes_turn_back_and_forth_at_tight_radii_for_training_only():
    """``train --reversal-routes N``: routes of back-to-back opposite arcs at 0.8-1.5 m radius
    from a training-only seed stream, added after the 30 usual routes."""
    from app.rl.env import training_paths
    from app.rl.routes import MIN_RADIUS, REVERSAL_RADIUS, REVERSALS, TRAIN, routes
    from app.rl.validate import validation_paths

    rev, usual = routes(6, 0, REVERSALS), routes(6, 0, TRAIN)
    assert [n for n, _ in rev] == [f"reversal_0_{i}" for i in range(6)]
    counts = [_reversals(p, REVERSAL_RADIUS * 1.05) for _, p in rev]
    assert min(counts) >= 4 and sum(counts) > 3 * sum(_reversals(p, 1.575) for _, p in usual)
    assert max(np.abs(paths.curvature(p)).max() for _, p in rev) <= 1 / MIN_RADIUS * 1.02
    held_out = validation_paths(3) + validation_paths(3, test=True)
    assert not {tuple(np.round(p[5], 6)) for _, p in rev} & {
        tuple(np.round(p[5], 6)) for _, p in usual + held_out}
    with_them = training_paths(reversals=3)
    assert [n for n, _ in with_them] == [n for n, _ in training_paths()] + [
        "reversal_0_0", "reversal_0_1", "reversal_0_2"]


def _turns(pts: np.ndarray, tighter_than: float) -> list[float]:
    """The signed heading change (rad) of each stretch curved tighter than this radius."""
    heading = np.unwrap(np.arctan2(*np.diff(pts, axis=0).T[::-1]))
    k = paths.curvature(pts)[: len(heading) - 1]
    curved = np.abs(k) > 1.0 / tighter_than
    edges = np.flatnonzero(np.diff(np.r_[0, curved.astype(int), 0]))
    return [float(heading[b] - heading[a]) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def test_u_turn_routes_are_serpentines_of_tight_180_degree_turns_for_training_only():
    """``train --u-turn-routes N``: routes of 180-degree turns at 0.8-1.2 m radius, each
    the other way from the last, half of them at 0.1 m spacing, from a training-only seed
    stream, added after the other training routes; a route never runs over itself."""
    from app.rl.env import training_paths
    from app.rl.routes import MIN_RADIUS, TRAIN, U_TURN_RADIUS, U_TURNS, routes
    from app.rl.validate import validation_paths

    made = routes(8, 0, U_TURNS)
    assert [n for n, _ in made] == [f"u_turn_0_{i}" for i in range(8)]
    spacings = [paths.TrackedPath(p).spacing for _, p in made]
    assert all(s == pytest.approx(0.005, rel=0.05) or s == pytest.approx(0.1, rel=0.05)
               for s in spacings)
    assert 2 <= sum(s > 0.05 for s in spacings) <= 6
    for _, p in made:
        turns = _turns(p, U_TURN_RADIUS * 1.05)
        assert len(turns) >= 3
        assert all(abs(abs(t) - math.pi) < 0.25 for t in turns)  # (curvature smears)
        assert all(a * b < 0 for a, b in zip(turns, turns[1:], strict=False))
        assert np.abs(paths.curvature(p)).max() <= 1 / MIN_RADIUS * 1.02
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
        step = max(1, len(p) // 400)
        q, sq = p[::step], s[::step]
        apart = np.abs(sq[:, None] - sq[None]) > 4.0
        assert np.linalg.norm(q[:, None] - q[None], axis=2)[apart].min() > 1.0
    held_out = validation_paths(3) + validation_paths(3, test=True) + routes(6, 0, TRAIN)
    assert not {tuple(np.round(p[5], 6)) for _, p in made} & {
        tuple(np.round(p[5], 6)) for _, p in held_out}
    assert [n for n, _ in training_paths(reversals=1, u_turns=2)] == [
        n for n, _ in training_paths()] + ["reversal_0_0", "u_turn_0_0", "u_turn_0_1"]


def test_the_path_kinds_set_is_new_to_training_and_runs_the_baseline_too():
    """``app.rl.validate --kinds``: path kinds the route generator does not make, dense and
    0.1 m spaced, none tighter than the drawing tool's radius, and the classical baseline
    as a target beside the policies."""
    from app.rl.env import training_paths
    from app.rl.validate import _run, kind_paths, validation_paths, why_not_completed

    kinds = kind_paths()
    names = [n for n, _ in kinds]
    assert len(set(names)) == len(names) == 8 and all(n.startswith("kind_") for n in names)
    seen = {tuple(np.round(p[len(p) // 2], 6)) for _, p in training_paths()
            + validation_paths(3) + validation_paths(3, test=True)}
    assert not seen & {tuple(np.round(p[len(p) // 2], 6)) for _, p in kinds}
    for name, pts in kinds:
        path = paths.TrackedPath(pts, name)
        assert path.spacing == pytest.approx(0.1 if name.endswith("_sparse") else 0.005,
                                             rel=0.05)
    tightest = max(np.abs(paths.curvature(pts)).max() for _, pts in kinds)
    assert 1 / 0.9 < tightest <= 1 / 0.8 * 1.02
    # The figure-eight crosses itself: two far-apart stretches of it pass the origin.
    eight = paths.TrackedPath(dict(kinds)["kind_figure_eight_1m"])
    near = eight.s[np.hypot(*eight.points.T) < 0.01]
    assert near.max() - near.min() > 5.0
    r = _run(("baseline", "short", paths.straight(2.0, 0.005), "S1", "mid", "none"))
    assert r["controller"] == "baseline" and r["completed"] and not r["dropped"]
    assert why_not_completed(r) is None


def test_the_turn_sweep_enters_each_u_turn_after_every_lead_in():
    """``app.rl.validate --turns``: the 0.8 m U-turn left and right, dense and 0.1 m spaced,
    after each of the 11 lead-ins; each path is the straight lead-in, then half a circle of
    0.8 m radius turning the way its name says, and the summary counts the turns over the
    bar."""
    from app.rl.validate import (
        TURN_LEADS,
        U_TURN_BAR,
        VALIDATION_TURN_LEADS,
        _run,
        summarise,
        turn_sweep,
    )

    sweep = turn_sweep()
    names = [n for n, _ in sweep]
    assert len(set(names)) == len(names) == 4 * len(TURN_LEADS) == 44
    assert TURN_LEADS[0] == 1.5 and TURN_LEADS[-1] == 2.5
    # Validation chooses on other lead-ins than the test sweep reports.
    chosen_on = [n for n, _ in turn_sweep(test=False)]
    assert len(chosen_on) == 4 * len(VALIDATION_TURN_LEADS) == 20
    assert not set(chosen_on) & set(names)
    for name, pts in sweep:
        path = paths.TrackedPath(pts, name)
        assert path.spacing == pytest.approx(0.1 if "_sparse" in name else 0.005, rel=0.05)
        lead = float(name.rsplit("_lead", 1)[1])
        heading = np.unwrap(np.arctan2(*np.diff(pts, axis=0).T[::-1]))
        ahead = path.s <= lead - 0.05
        assert np.abs(pts[ahead, 1]).max() < 1e-9  # the lead-in is straight along +x
        turned = heading[-1] - heading[0]
        assert turned == pytest.approx(-math.pi if "_right" in name else math.pi, abs=0.15)
        assert np.abs(paths.curvature(pts)).max() <= 1 / 0.8 * 1.02
    # A real episode of the sweep's first turn, then the summary's count over the bar.
    (name, pts), *_ = sweep
    row = _run(("baseline", name, pts, "S1", "mid", "none"))
    assert row["completed"] and row["cte_max"] < U_TURN_BAR
    wide = {**row, "path": names[-1], "spacing": 0.1, "cte_max": U_TURN_BAR + 0.01}
    summary = summarise("baseline", "turns", [row, wide, {**row, "physics_failed": "NaN"}])
    assert (summary["u_turns"], summary["u_turns_over_bar"], summary["physics_failed"]) == (
        2, 1, 1)
    assert summary["cte_max_u_turn_dense"] == row["cte_max"]
    assert summary["cte_max_u_turn_sparse"] == summary["cte_max_u_turn_right"] == \
        U_TURN_BAR + 0.01


def test_validation_says_why_an_episode_did_not_complete():
    from app.rl.validate import why_not_completed

    row = {"completed": False, "dropped": False, "off_path": False, "bad_distance": True,
           "timeout": False, "robot_distance_min": 0.4993, "robot_distance_max": 0.6107}
    assert why_not_completed(row) == "robots 0.499-0.611 m apart (limits 0.5-1.75 m)"
    assert why_not_completed({**row, "bad_distance": False, "dropped": True}) == \
        "payload dropped"
    assert why_not_completed({**row, "bad_distance": False, "timeout": True}) == "time limit"
    assert why_not_completed({"completed": False, "physics_failed": "NaN"}) == \
        "physics failed"


def test_the_bump_set_puts_bumps_where_it_says():
    """``app.rl.validate --bumps``: Table II's layouts, a bump in the middle of the U-turn's
    arc, skewed bumps of three heights on a route of the test stream; each bump lies across
    the path at its arc length, and an episode over one is run and recorded."""
    from app.episode import BUMP_LAYOUTS, place_bumps
    from app.rl.routes import TEST, routes
    from app.rl.validate import _run, bump_cases
    from app.sim.world import World

    cases = bump_cases()
    assert [b for _, _, b in cases[:2]] == ["single", "dual"]
    assert cases[3][0] == f"bumps_{routes(1, 0, TEST, length=10.0)[0][0]}"
    for name, pts, layout in cases:
        path = paths.TrackedPath(pts, name)
        world = World()
        ids = place_bumps(world, path, layout)
        triples = ([(s, 0.03, 0.0) for s in BUMP_LAYOUTS[layout]] if isinstance(layout, str)
                   else layout)
        assert len(ids) == len(triples)
        for i, (s, height, skew) in zip(ids, triples, strict=True):
            b = world.bumps[i]
            x, y, yaw = path.pose_at(s)
            assert (b.x, b.y, b.height) == pytest.approx((x, y, height))
            assert b.yaw == pytest.approx(yaw + skew)
    turn = paths.TrackedPath(cases[2][1])
    (s_turn, _, _), = cases[2][2]
    assert abs(paths.curvature(turn.points)[np.searchsorted(turn.s, s_turn)]) == \
        pytest.approx(1 / 0.8, rel=0.02)
    proc = subprocess.run([sys.executable, "-m", "app.rl.validate", "baseline", "--test",
                           "--bumps"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.strip().splitlines()[-1].endswith(
        "--test, --kinds, --bumps, --turns, --starts and --choose are different sets: give "
        "one "
        "(--turns --test: the test set's turns)")
    r = _run(("baseline", "bumped", paths.straight(3.0, 0.005), "S1", "max",
              [(1.2, 0.02, 0.2)]))
    assert r["completed"] and r["bumps"] == [(1.2, 0.02, 0.2)]


def test_a_large_hinted_batch_is_searched_in_blocks_with_the_same_answers(monkeypatch):
    """The Warp backend's thousands of worlds are searched a block of rows at a time (the
    candidate matrices stay in the cache): the answers are those of one block, exactly, on a
    joined path too."""
    from app.paths import track

    parts = [paths.TrackedPath(paths.gradual_sine(), "a"),
             paths.TrackedPath(paths.figure_eight(spacing=0.05), "b")]
    path = paths.TrackedPath.joined(parts)
    rng = np.random.default_rng(5)
    part = rng.integers(0, 2, 300)
    hint = np.array([rng.integers(path.part_start[p], path.part_stop[p]) for p in part])
    xy = path.points[hint] + rng.normal(0.0, 0.05, (300, 2))
    yaw = rng.uniform(-math.pi, math.pi, 300)
    whole = (path.paper_errors(xy, yaw, hint=hint, window=1.0, part=part),
             path.geometric_errors(xy, yaw, hint=hint, window=1.0, part=part))
    blocks = []
    real = path._candidates

    def counting(*args, **kwargs):
        for rows, idx, mask in real(*args, **kwargs):
            blocks.append(len(rows))
            yield rows, idx, mask

    monkeypatch.setattr(path, "_candidates", counting)
    monkeypatch.setattr(track, "_WINDOW_CHUNK", 4096)  # about 10 rows of 400 candidates
    chunked = (path.paper_errors(xy, yaw, hint=hint, window=1.0, part=part),
               path.geometric_errors(xy, yaw, hint=hint, window=1.0, part=part))
    assert len(blocks) > 20 and sum(blocks) == 2 * 300  # every row once per search
    for a, b in zip(whole, chunked, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)


def test_validate_lists_a_runs_exports_in_iteration_order(tmp_path):
    """A run folder stands for its exports in iteration order (not name order), every k-th
    of them, the last N, then its final policy; files and ``baseline`` pass as given."""
    from app.rl.validate import _policy_files

    run = tmp_path / "run"
    for n in (9, 10, 100, 49):
        (run / f"export_{n}").mkdir(parents=True)
        (run / f"export_{n}" / "policy.pt").write_bytes(b"")
    (run / "policy.pt").write_bytes(b"")
    names = [f.parent.name for f in _policy_files([str(run)], 1, 0)]
    assert names == ["export_9", "export_10", "export_49", "export_100", "run"]
    assert [f.parent.name for f in _policy_files([str(run)], 2, 0)] == [
        "export_9", "export_49", "run"]
    assert [str(f) for f in _policy_files([str(run), "baseline", "p.pt"], 1, 1)] == [
        str(run / "export_100" / "policy.pt"), str(run / "policy.pt"), "baseline", "p.pt"]


def test_validate_choose_ranks_by_completion_then_swept_turns_then_score(monkeypatch, capsys):
    """``--choose``: each policy's validation set and validation turn sweep; an incomplete
    set loses to any complete one, then fewer swept U-turns over the bar win, then the
    validation score. Both summaries of every policy are printed."""
    import json

    from app.rl import validate as V

    sets = {  # policy: (validation completed of 24, validation score, sweep turns over bar)
        "a.pt": (24, 0.80, 3), "b.pt": (24, 0.95, 0), "c.pt": (24, 0.90, 0),
        "d.pt": (23, 0.50, 0)}
    calls = []

    def fake(policy, count=3, workers=2, test=False, kinds=False, bumps=False, turns=False,
             routes_seed=0):
        calls.append((policy, turns, test))
        completed, score, over = sets[policy]
        if turns:
            return {"set": "turns", "episodes": 80, "completed": 80, "dropped": 0,
                    "u_turns_over_bar": over, "score": 0.1}
        return {"set": "validation", "episodes": 24, "completed": completed, "dropped": 0,
                "u_turns_over_bar": 0, "score": score}

    monkeypatch.setattr(V, "validate", fake)
    assert V.main([*sets, "--choose"]) == 0
    out, err = capsys.readouterr()
    assert err.splitlines()[-1] == "best: c.pt"
    assert [json.loads(line)["set"] for line in out.splitlines()] == ["validation", "turns"] * 4
    assert calls == [(p, turns, False) for p in sets for turns in (False, True)]
    # Without --choose the same validation sets rank by completion, then score alone.
    assert V.main(list(sets)) == 0
    assert capsys.readouterr().err.splitlines()[-1] == "best: a.pt"
    for argv in (["a.pt", "--choose", "--test"], ["a.pt", "--choose", "--turns"]):
        with pytest.raises(SystemExit) as exc:
            V.main(argv)
        assert exc.value.code == 2
        assert "different sets" in capsys.readouterr().err.splitlines()[-1]
