"""Known answers for the tracking metrics, through Path errors and TrackingMetrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app import paths
from app.metrics import (
    PAPER_TABLE_I,
    PAPER_TABLE_II,
    ErrorSample,
    TrackingMetrics,
    rmse,
)


def _run(path: paths.TrackedPath, xy: np.ndarray, yaw: np.ndarray) -> dict:
    """Feed a payload trajectory through both error metrics, one sample at a time."""
    metrics = TrackingMetrics()
    hint = None
    for t, (p, a) in enumerate(zip(xy, yaw, strict=True)):
        cte, he, hint = path.paper_errors(p, a, hint=hint, window=None if hint is None else 1.0)
        gcte, ghe, _ = path.geometric_errors(p, a, hint=hint, window=1.0)
        metrics.add(t * 0.02, cte, he, gcte, ghe)
    return metrics.summary()


def test_constant_offset_left_of_straight_path():
    path = paths.TrackedPath(paths.straight(5.0, 0.005))
    x = np.linspace(0.2, 4.8, 231)
    out = _run(path, np.c_[x, np.full_like(x, 0.1)], np.zeros_like(x))
    assert out["cte_rmse"] == pytest.approx(0.1, abs=1e-3)
    assert out["geo_cte_rmse"] == pytest.approx(0.1, abs=1e-3)
    assert out["cte_max"] == pytest.approx(0.1, abs=1e-3)
    assert out["he_rmse"] == pytest.approx(0.0, abs=1e-9)
    assert out["samples"] == 231


def test_geometric_cte_sign():
    path = paths.TrackedPath(paths.straight(5.0, 0.005))
    left, _, _ = path.geometric_errors([2.0, 0.1], 0.0)
    right, _, _ = path.geometric_errors([2.0, -0.1], 0.0)
    assert left == pytest.approx(0.1)
    assert right == pytest.approx(-0.1)
    # Heading along -x: the left side is now -y.
    back = paths.TrackedPath(paths.straight(5.0, 0.005)[::-1])
    assert back.geometric_errors([2.0, -0.1], math.pi)[0] == pytest.approx(0.1)


def test_constant_heading_offset():
    path = paths.TrackedPath(paths.straight(5.0, 0.005))
    x = np.linspace(0.2, 4.8, 100)
    out = _run(path, np.c_[x, np.zeros_like(x)], np.full_like(x, 0.2))
    assert out["he_rmse"] == pytest.approx(0.2, abs=1e-9)
    assert out["geo_he_rmse"] == pytest.approx(0.2, abs=1e-9)
    assert out["he_max"] == pytest.approx(0.2, abs=1e-9)
    # Sign: desired heading minus yaw.
    assert path.paper_errors([1.0, 0.0], 0.2)[1] == pytest.approx(-0.2)


def test_heading_error_wraps_near_pi():
    path = paths.TrackedPath(paths.straight(5.0, 0.005)[::-1])  # heading pi
    _, he, _ = path.paper_errors([2.0, 0.0], -math.pi + 0.01)
    _, ghe, _ = path.geometric_errors([2.0, 0.0], -math.pi + 0.01)
    assert abs(he) == pytest.approx(0.01, abs=1e-9)
    assert abs(ghe) == pytest.approx(0.01, abs=1e-9)
    metrics = TrackingMetrics()
    metrics.add(0.0, 0.0, 2 * math.pi - 0.01, 0.0, -2 * math.pi + 0.01)
    assert metrics.summary()["he_rmse"] == pytest.approx(0.01)
    assert metrics.summary()["geo_he_max"] == pytest.approx(0.01)


def test_sparse_path_floor_of_the_paper_metric():
    """On a 0.1 m-spaced path a payload exactly on it reads up to 0.05 m (paper), ~0 (geo)."""
    path = paths.TrackedPath(paths.straight(5.0, 0.1))
    x = np.linspace(0.5, 4.5, 401)
    xy = np.c_[x, np.zeros_like(x)]
    cte, _, _ = path.paper_errors(xy, 0.0)
    gcte, _, s_proj = path.geometric_errors(xy, 0.0)
    assert cte.max() == pytest.approx(0.05, abs=1e-6)
    assert np.abs(gcte).max() < 1e-9
    np.testing.assert_allclose(s_proj, x, atol=1e-9)
    out = _run(path, xy, np.zeros_like(x))
    assert out["cte_rmse"] == pytest.approx(0.05 / math.sqrt(3), rel=0.02)
    assert out["geo_cte_rmse"] < 1e-9


def test_sparse_arc_geometric_error_between_waypoints():
    radius = 4.0
    path = paths.TrackedPath(paths.arc(radius, 2.1, 0.1))
    theta = np.linspace(0.2, 1.9, 50)
    on_arc = np.c_[radius * np.sin(theta), radius * (1 - np.cos(theta))]
    gcte, ghe, s_proj = path.geometric_errors(on_arc, theta)
    # The chords sit inside the circle by at most r (1 - cos(dtheta / 2)) ~ 0.3 mm.
    assert np.abs(gcte).max() < 5e-4
    assert np.all(gcte <= 1e-12)  # outside a left turn = right of the path
    assert np.abs(ghe).max() < 0.0126  # a chord's heading is within dtheta / 2 of the tangent
    np.testing.assert_allclose(s_proj, radius * theta, atol=2e-3)


def test_empty_summary_is_nan():
    out = TrackingMetrics().summary()
    assert out["samples"] == 0
    for key in ("cte_rmse", "he_rmse", "cte_max", "he_max",
                "geo_cte_rmse", "geo_he_rmse", "geo_cte_max", "geo_he_max"):
        assert math.isnan(out[key])


def test_summary_values_and_reset():
    metrics = TrackingMetrics()
    for i, v in enumerate([0.3, -0.4]):
        sample = metrics.add(i, abs(v), v, v, -v)
    assert isinstance(sample, ErrorSample)
    assert metrics.last == sample
    out = metrics.summary()
    assert out["cte_rmse"] == pytest.approx(math.sqrt((0.09 + 0.16) / 2))
    assert out["geo_cte_max"] == pytest.approx(0.4)  # max of |signed cte|
    assert out["he_max"] == pytest.approx(0.4)
    metrics.reset()
    assert metrics.summary()["samples"] == 0


def test_rmse_helper():
    assert rmse([3.0, -4.0]) == pytest.approx(math.sqrt(12.5))
    assert math.isnan(rmse([]))


def test_paper_tables():
    assert len(PAPER_TABLE_I) == 8
    assert PAPER_TABLE_I[("S1", "max", "variable")] == {"cte": 0.0402, "he": 0.101}
    assert PAPER_TABLE_I[("S2", "mid", "constant")] == {"cte": 0.2323, "he": 0.0698}
    assert PAPER_TABLE_II["single"] == {"cte": 0.3463, "he": 0.1823}
    assert PAPER_TABLE_II["dual"] == {"cte": 0.5205, "he": 0.2802}
