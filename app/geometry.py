"""SE(2) for the planar poses of the robots and the payload.

A pose is ``(x, y, yaw)`` and a twist is ``(vx, vy, wz)``; every function takes arrays of
shape ``(..., 3)`` so the same code serves one world and a batch of training worlds.

The paper's action gives the follower's twist *relative to the ego, in the ego frame*
(eq. 3). Its eq. 4 maps a body twist of the follower F to that twist: ``V_e = Ad(T_EF) V_f``,
so the follower's body command is ``V_f = Ad(T_EF)^-1 V_e = Ad(T_FE) V_e``.
"""

from __future__ import annotations

import numpy as np

from app.arrays import namespace

TAU = 2.0 * np.pi


def wrap_angle(a):
    """Wrap angles to [-pi, pi) (numpy arrays or numbers, or torch tensors)."""
    xp = namespace(a)
    r = (xp.asarray(a) + np.pi) % TAU - np.pi
    # (a + pi) % 2pi rounds up to 2pi for a just below -pi.
    return xp.where(r >= np.pi, r - TAU, r)


def compose(a, b) -> np.ndarray:
    """``a * b``: the pose ``b`` (given in frame ``a``) expressed in the world."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a) -> np.ndarray:
    a = np.asarray(a, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def relative(a, b) -> np.ndarray:
    """Pose of ``b`` in the frame of ``a`` (the paper's eq. 2: ``T_ab = T_a^-1 T_b``)."""
    xp = namespace(a, b)
    a, b = xp.asarray(a, float), xp.asarray(b, float)
    c, s = xp.cos(a[..., 2]), xp.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return xp.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[..., 2] - a[..., 2])],
                    axis=-1)


def adjoint(a) -> np.ndarray:
    """The 3x3 adjoint of SE(2) pose(s): maps twists in frame b to frame a."""
    a = np.asarray(a, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.zeros(a.shape[:-1] + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = c, -s, a[..., 1]
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = s, c, -a[..., 0]
    out[..., 2, 2] = 1.0
    return out


def transform_twist(a, twist) -> np.ndarray:
    """``Ad(a) @ twist`` without building the matrix."""
    a, t = np.asarray(a, float), np.asarray(twist, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    vx = c * t[..., 0] - s * t[..., 1] + a[..., 1] * t[..., 2]
    vy = s * t[..., 0] + c * t[..., 1] - a[..., 0] * t[..., 2]
    return np.stack([vx, vy, t[..., 2]], axis=-1)


def follower_body_twist(ego_to_follower, relative_twist) -> np.ndarray:
    """The follower's body twist from its twist relative to the ego (paper eq. 4)."""
    return transform_twist(inverse(ego_to_follower), relative_twist)


def relative_twist(ego_to_follower, body_twist) -> np.ndarray:
    """Inverse of :func:`follower_body_twist`: the relative twist that gives this body twist."""
    return transform_twist(ego_to_follower, body_twist)


def integrate_body_twist(pose, twist, dt: float) -> np.ndarray:
    """Move ``pose`` by a constant body ``twist`` for ``dt`` (exact SE(2) exponential)."""
    pose, t = np.asarray(pose, float), np.asarray(twist, float)
    w = t[..., 2] * dt
    small = np.abs(w) < 1e-9
    ws = np.where(small, 1.0, w)
    a = np.where(small, 1.0 - w * w / 6, np.sin(ws) / ws)
    b = np.where(small, w / 2, 2.0 * np.sin(ws / 2) ** 2 / ws)
    dx = (a * t[..., 0] - b * t[..., 1]) * dt
    dy = (b * t[..., 0] + a * t[..., 1]) * dt
    return compose(pose, np.stack([dx, dy, w], axis=-1))


def paper_node_follower_speed(ego, follower, rel) -> float:
    """The follower's forward speed as the paper's real-robot node computes it, for one pair
    of world poses (x, y, yaw) and the node's (v_fx, v_fy, w_f); the formula is in
    :func:`follower_commands`.

    Not the SE(2) adjoint: ``((v_fx + v_fy) - (B + D)) / (A + C)`` with d = yaw_e - yaw_f,
    A = cos d, C = sin(-d) and B, D the w_f terms of DESIGN.md ("The paper's real-robot
    node"). Not clamped, as the node sends it (the robots' firmware limits it to its own
    +/-1 m/s); the paper's training environment clamped it to +/-0.5 m/s, and a policy
    trained with that clamp learns to lean on it: in the node it then drives the follower
    faster than in training (measured here: CTE RMSE 0.032 in training's loop, 0.135 in
    the node). It is singular where cos d + sin(-d) = 0, at d = 45 deg and -135 deg (not at
    135 deg as DESIGN.md has it), where this returns 0. A left turn brings d towards 45 deg:
    in a steady turn of radius R with the robots 0.55 m apart, d = 2 asin(0.275 / R), which is
    40 deg at the drawing tool's 0.8 m (an error in v_fx + v_fy is multiplied by 7 there)
    and 45 deg at 0.72 m: the node cannot drive a tighter left turn at all.
    """
    return follower_command("paper_node", ego, follower, rel)[0]


FOLLOWER_CONVERSIONS = ("adjoint", "paper_node")


def follower_commands(conversion: str, ego: np.ndarray, follower: np.ndarray, rel: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`follower_command` for a batch: world poses ``ego`` and ``follower`` (n, 3) and
    relative twists ``rel`` (n, 3) give the follower's (v, w) and the dropped lateral speed,
    each (n,). ``adjoint``: the body twist Ad(T_EF)^-1 rel (:func:`follower_body_twist`, in
    world poses); ``paper_node``: :func:`paper_node_follower_speed`."""
    xp = namespace(ego, rel)
    ex, ey, eyaw = ego[:, 0], ego[:, 1], ego[:, 2]
    fx, fy, fyaw = follower[:, 0], follower[:, 1], follower[:, 2]
    vx, vy, w = rel[:, 0], rel[:, 1], rel[:, 2]
    if conversion == "paper_node":
        d = eyaw - fyaw
        a, c = xp.cos(d), xp.sin(-d)
        ce, se = xp.cos(eyaw), xp.sin(eyaw)
        b = w * (fy * ce + ex * se - ey * ce - fx * se)
        dd = w * (ex * ce - fx * ce + ey * se - fy * se)
        den = a + c
        ok = xp.abs(den) >= 1e-6
        v = xp.where(ok, ((vx + vy) - (b + dd)) / xp.where(ok, den, 1.0), 0.0)
        return v, xp.copy(w), xp.zeros(len(v))
    # T_FE = T_F^-1 T_E: the ego's pose in the follower frame.
    c, s = xp.cos(fyaw), xp.sin(fyaw)
    dx, dy = ex - fx, ey - fy
    px, py = c * dx + s * dy, -s * dx + c * dy
    th = eyaw - fyaw
    ct, st = xp.cos(th), xp.sin(th)
    return ct * vx - st * vy + py * w, xp.copy(w), st * vx + ct * vy - px * w


def follower_command(conversion: str, ego, follower, rel) -> tuple[float, float, float]:
    """The follower's executable body twist (v, w) and the lateral speed it cannot execute,
    from its twist relative to the ego: through the adjoint (ours) or the paper node's
    formula (``paper_node``, which has no lateral part). One pair of world poses; the
    formulas are :func:`follower_commands`'."""
    rows = (np.asarray(x, dtype=float).reshape(1, 3) for x in (ego, follower, rel))
    v, w, lateral = follower_commands(conversion, *rows)
    return float(v[0]), float(w[0]), float(lateral[0])
