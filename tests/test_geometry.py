"""Property tests for app/geometry.py (SE(2) poses, twists and the adjoint)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from app import geometry as G

SETTINGS = settings(max_examples=80, deadline=None)

coord = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False, allow_infinity=False)
speed = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
rate = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)

poses = st.builds(lambda x, y, t: np.array([x, y, t]), coord, coord, angle)
twists = st.builds(lambda vx, vy, w: np.array([vx, vy, w]), speed, speed, rate)
# Follower poses in the ego frame near the formation (a metre or so away).
near_poses = st.builds(lambda x, y, t: np.array([x, y, t]),
                       st.floats(-1.5, 1.5), st.floats(-1.0, 1.0), angle)

IDENTITY = np.zeros(3)


def assert_pose_close(a, b, tol=1e-9):
    a, b = np.asarray(a, float), np.asarray(b, float)
    np.testing.assert_allclose(a[..., :2], b[..., :2], atol=tol, rtol=0)
    dyaw = np.abs(G.wrap_angle(a[..., 2] - b[..., 2]))
    assert np.all(dyaw < tol), f"yaw differs by {dyaw}: {a} vs {b}"


# ------------------------------------------------------------------ wrap_angle
@SETTINGS
@given(st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False))
@example(math.pi)
@example(-math.pi)
@example(np.nextafter(-math.pi, -math.inf))  # -pi - 4.4e-16 (e.g. a sum of yaws)
@example(np.nextafter(math.pi, math.inf))
@example(3 * math.pi)
@example(-1e-300)
def test_wrap_angle_range_and_congruence(a):
    w = float(G.wrap_angle(a))
    assert -math.pi <= w < math.pi, f"wrap_angle({a!r}) = {w!r} is outside [-pi, pi)"
    # Same angle: differs from the input by a multiple of 2 pi.
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


@SETTINGS
@given(st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False))
@example(np.nextafter(-math.pi, -math.inf))
@example(-math.pi)
def test_wrap_angle_idempotent(a):
    w = G.wrap_angle(a)
    assert float(G.wrap_angle(w)) == pytest.approx(float(w), abs=1e-12)


@SETTINGS
@given(st.floats(-math.pi + 1e-9, math.pi - 1e-9))
def test_wrap_angle_keeps_angles_in_range(a):
    assert float(G.wrap_angle(a)) == pytest.approx(a, abs=1e-12)


def test_wrap_angle_arrays():
    a = np.array([[0.0, 4.0], [-4.0, 7 * math.pi]])
    w = G.wrap_angle(a)
    assert w.shape == a.shape
    assert np.all((w >= -math.pi) & (w < math.pi))


# ------------------------------------------------------- compose / inverse / relative
@SETTINGS
@given(poses)
def test_inverse_composes_to_identity(a):
    assert_pose_close(G.compose(a, G.inverse(a)), IDENTITY)
    assert_pose_close(G.compose(G.inverse(a), a), IDENTITY)
    assert_pose_close(G.inverse(G.inverse(a)), a)


@SETTINGS
@given(poses)
def test_identity_is_neutral(a):
    assert_pose_close(G.compose(a, IDENTITY), a)
    assert_pose_close(G.compose(IDENTITY, a), a)


@SETTINGS
@given(poses, poses, poses)
def test_compose_associative(a, b, c):
    assert_pose_close(G.compose(G.compose(a, b), c), G.compose(a, G.compose(b, c)), 1e-8)


@SETTINGS
@given(poses, poses)
def test_inverse_of_product(a, b):
    assert_pose_close(G.inverse(G.compose(a, b)), G.compose(G.inverse(b), G.inverse(a)), 1e-8)


@SETTINGS
@given(poses, poses)
def test_relative_is_inverse_compose(a, b):
    rel = G.relative(a, b)
    assert_pose_close(rel, G.compose(G.inverse(a), b), 1e-8)
    assert_pose_close(G.compose(a, rel), b, 1e-8)
    assert_pose_close(G.relative(b, a), G.inverse(rel), 1e-8)
    assert_pose_close(G.relative(a, a), IDENTITY)


def test_compose_matches_matrices():
    rng = np.random.default_rng(1)

    def mat(p):
        c, s = math.cos(p[2]), math.sin(p[2])
        return np.array([[c, -s, p[0]], [s, c, p[1]], [0, 0, 1.0]])

    for _ in range(50):
        a = rng.uniform([-5, -5, -math.pi], [5, 5, math.pi])
        b = rng.uniform([-5, -5, -math.pi], [5, 5, math.pi])
        m = mat(a) @ mat(b)
        assert_pose_close(G.compose(a, b), [m[0, 2], m[1, 2], math.atan2(m[1, 0], m[0, 0])])


def test_batched_matches_single():
    rng = np.random.default_rng(2)
    a = rng.uniform([-5, -5, -math.pi], [5, 5, math.pi], size=(7, 3))
    b = rng.uniform([-5, -5, -math.pi], [5, 5, math.pi], size=(7, 3))
    t = rng.uniform(-1, 1, size=(7, 3))
    for fn in (G.compose, G.relative):
        out = fn(a, b)
        assert out.shape == (7, 3)
        for i in range(7):
            np.testing.assert_array_equal(out[i], fn(a[i], b[i]))
    np.testing.assert_allclose(G.transform_twist(a, t),
                               np.stack([G.transform_twist(a[i], t[i]) for i in range(7)]))
    assert G.adjoint(a).shape == (7, 3, 3)


# ------------------------------------------------------------------ twists, adjoint
@SETTINGS
@given(poses, twists)
def test_adjoint_matrix_equals_transform_twist(a, t):
    np.testing.assert_allclose(G.adjoint(a) @ t, G.transform_twist(a, t), atol=1e-12)


@SETTINGS
@given(poses, poses)
def test_adjoint_is_a_homomorphism(a, b):
    np.testing.assert_allclose(G.adjoint(G.compose(a, b)), G.adjoint(a) @ G.adjoint(b),
                               atol=1e-9)
    np.testing.assert_allclose(G.adjoint(G.inverse(a)), np.linalg.inv(G.adjoint(a)),
                               atol=1e-9)


@SETTINGS
@given(near_poses, twists)
def test_follower_body_twist_and_relative_twist_are_inverses(t_ef, v):
    body = G.follower_body_twist(t_ef, v)
    np.testing.assert_allclose(G.relative_twist(t_ef, body), v, atol=1e-12)
    rel = G.relative_twist(t_ef, v)
    np.testing.assert_allclose(G.follower_body_twist(t_ef, rel), v, atol=1e-12)


@SETTINGS
@given(poses, poses, twists)
def test_the_follower_conversion_in_world_poses_is_the_adjoint(ego, follower, rel):
    v, w, lateral = G.follower_command("adjoint", tuple(ego), tuple(follower), tuple(rel))
    assert all(isinstance(x, float) for x in (v, w, lateral))
    array = G.follower_body_twist(G.relative(ego, follower), rel)
    np.testing.assert_allclose([v, lateral, w], array, atol=1e-9)


@SETTINGS
@given(st.lists(st.tuples(poses, poses, twists), min_size=1, max_size=5))
def test_batched_follower_commands_match_the_scalar_ones(rows):
    """The simulation's batched conversion (every world at once) against the scalar one."""
    ego, fol, rel = (np.array([r[i] for r in rows], dtype=float) for i in range(3))
    for conversion in G.FOLLOWER_CONVERSIONS:
        got = np.stack(G.follower_commands(conversion, ego, fol, rel), axis=1)
        want = [G.follower_command(conversion, tuple(e), tuple(f), tuple(v))
                for e, f, v in zip(ego, fol, rel, strict=True)]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_aligned_follower_forward_motion_is_its_own():
    """Follower straight behind the ego, same heading: relative (v, 0, 0) is body (v, 0, 0)."""
    np.testing.assert_allclose(G.follower_body_twist([-0.55, 0, 0], [0.5, 0, 0]),
                               [0.5, 0, 0], atol=1e-15)


# --------------------------------------------------------------- integration
@SETTINGS
@given(poses, twists, st.floats(0.0, 1.0))
def test_integrate_body_twist_composes_over_time(p, t, dt):
    """exp(V (s + u)) = exp(V s) exp(V u), and dt = 0 is the identity."""
    once = G.integrate_body_twist(p, t, dt)
    twice = G.integrate_body_twist(G.integrate_body_twist(p, t, dt / 2), t, dt / 2)
    assert_pose_close(once, twice, 1e-7)
    assert_pose_close(G.integrate_body_twist(p, t, 0.0), p)


@settings(max_examples=30, deadline=None)
@given(poses, twists)
def test_integrate_body_twist_matches_euler(p, t):
    dt, n = 0.5, 5000
    q = np.array(p, float)
    h = dt / n
    for _ in range(n):
        c, s = math.cos(q[2]), math.sin(q[2])
        q = q + h * np.array([c * t[0] - s * t[1], s * t[0] + c * t[1], t[2]])
    assert_pose_close(G.integrate_body_twist(p, t, dt), q, 2e-3)


def _spatial_step(t_ef, v_ego_frame, h):
    """dT/dt = [V] T: the twist is given in the (fixed) ego frame."""
    return G.compose(G.integrate_body_twist(IDENTITY, v_ego_frame, h), t_ef)


@settings(max_examples=50, deadline=None)
@given(near_poses, twists)
def test_relative_twist_integrates_like_converted_body_twist(t0, v_rel):
    """The key physical property: with the ego fixed, the follower's pose in the ego frame
    moved by the relative twist (a twist in the ego frame) equals the pose moved by the
    converted body twist, re-converted at every small step as the simulation does."""
    duration, n = 0.2, 200
    h = duration / n
    spatial, body = t0.copy(), t0.copy()
    for _ in range(n):
        spatial = _spatial_step(spatial, v_rel, h)
        body = G.integrate_body_twist(body, G.follower_body_twist(body, v_rel), h)
    # 1e-7, not 1e-9: integrate_body_twist's (1 - cos w) / w loses digits for |w dt| just
    # above its 1e-9 series cut-off (an error of ~1e-8 relative per step).
    assert_pose_close(spatial, body, 1e-7)
    # Both equal the closed form exp(V t) T0 ...
    assert_pose_close(body, G.compose(G.integrate_body_twist(IDENTITY, v_rel, duration), t0),
                      1e-7)
    # ... and the body twist converted once at the start (it is constant along the motion).
    assert_pose_close(body, G.integrate_body_twist(t0, G.follower_body_twist(t0, v_rel),
                                                   duration), 1e-7)


@settings(max_examples=40, deadline=None)
@given(near_poses, twists)
def test_relative_twist_integrates_like_body_twist_euler(t0, v_rel):
    """The same with explicit Euler on dT/dt = [V] T against Euler on dT/dt = T [V_f]."""
    duration, n = 0.2, 1000
    h = duration / n
    s, b = t0.copy(), t0.copy()
    for _ in range(n):
        # Spatial: the follower's origin moves by v + w x p in the ego frame.
        s = s + h * np.array([v_rel[0] - v_rel[2] * s[1], v_rel[1] + v_rel[2] * s[0],
                              v_rel[2]])
        vf = G.follower_body_twist(b, v_rel)
        c, sn = math.cos(b[2]), math.sin(b[2])
        b = b + h * np.array([c * vf[0] - sn * vf[1], sn * vf[0] + c * vf[1], vf[2]])
    assert_pose_close(s, b, 1e-3)


@SETTINGS
@given(near_poses, speed, speed)
def test_translational_relative_twist_moves_follower_in_ego_frame(t0, vx, vy):
    """A relative twist without rotation translates the follower in the ego frame by
    (vx, vy) t, whatever the follower's own heading."""
    duration = 0.2
    body = G.integrate_body_twist(t0, G.follower_body_twist(t0, [vx, vy, 0.0]), duration)
    assert_pose_close(body, t0 + np.array([vx, vy, 0.0]) * duration, 1e-9)


@SETTINGS
@given(near_poses, twists, poses)
def test_relative_twist_equal_to_ego_twist_keeps_formation(t_ef, v_ego, ego0):
    """Both robots moving: commanding the follower the ego's own twist (in the ego frame)
    is a rigid motion of the pair, so the relative pose stays put."""
    ego = ego0.copy()
    follower = G.compose(ego0, t_ef)
    h = 0.002
    for _ in range(100):
        v_f = G.follower_body_twist(G.relative(ego, follower), v_ego)
        ego = G.integrate_body_twist(ego, v_ego, h)
        follower = G.integrate_body_twist(follower, v_f, h)
    assert_pose_close(G.relative(ego, follower), t_ef, 1e-8)
