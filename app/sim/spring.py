"""The mouse spring: a damped spring from a grabbed point on a body to a target point.

As MuJoCo's viewer perturbs a body with Ctrl-drag: the user grabs the payload or either
robot at a point, and a spring pulls that point towards the mouse. :class:`~app.sim.world.World`
owns it (``grab``, ``pull``, ``release``) and applies it at the start of every control
period as the body's ``xfrc_applied``; nothing else writes or clears ``xfrc_applied``.

The force is capped at :data:`app.limits.PUSH_MAX_FORCE` whatever the target (a robot
cannot be thrown), a grab must start on or near the body (:data:`~app.limits.PUSH_GRAB_RADIUS`:
a far-away grab point would turn the capped force into a huge torque), and the target stays
inside the arena (:meth:`clamp_target`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from app.limits import PUSH_GRAB_RADIUS, PUSH_MAX_FORCE, PUSH_MAX_HEIGHT, WORLD_RADIUS

STIFFNESS = 150.0  # N/m
DAMPING = 20.0  # N s/m, on the grabbed point's velocity
MAX_FORCE = PUSH_MAX_FORCE  # N
BODIES = {"payload": "payload", "ego": "ego/base_link", "follower": "follower/base_link"}


@dataclass(frozen=True)
class SpringReading:
    """What the spring does, as of its last apply: for the scene and the panels."""

    body: str  # payload, ego or follower
    point: tuple[float, float, float]  # the grabbed point (world)
    target: tuple[float, float, float]  # where the mouse pulls it (world)
    force: tuple[float, float, float]  # N, applied at ``point`` (capped)

    @property
    def newtons(self) -> float:
        return math.hypot(*self.force)


def _point(value, what: str) -> np.ndarray:
    p = np.asarray(value, dtype=float).reshape(-1)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise ValueError(f"{what}: need three finite coordinates")
    return p


def clamp_target(target) -> np.ndarray:
    """``target`` moved into the arena: within ``WORLD_RADIUS`` of the origin, between the
    ground and ``PUSH_MAX_HEIGHT``."""
    t = _point(target, "push target")
    r = math.hypot(t[0], t[1])
    if r > WORLD_RADIUS:
        t[:2] *= WORLD_RADIUS / r
    t[2] = min(max(t[2], 0.0), PUSH_MAX_HEIGHT)
    return t


@dataclass
class Spring:
    body: int  # MuJoCo body id
    local: np.ndarray  # the grabbed point in the body's frame
    target: np.ndarray  # world
    point: np.ndarray  # the grabbed point in the world, as of the last apply
    name: str = "payload"  # key of BODIES
    force: np.ndarray | None = None  # N, as of the last apply

    @classmethod
    def grab(cls, model: mujoco.MjModel, data: mujoco.MjData, body: str, point) -> Spring:
        """Grab ``body`` (payload, ego, follower) at world ``point``, which must be within
        ``PUSH_GRAB_RADIUS`` of the body."""
        try:
            bid = model.body(BODIES[body]).id
        except (KeyError, ValueError, TypeError):
            raise ValueError(f"push: unknown body {str(body)[:40]!r}") from None
        p = _point(point, "push point")
        if np.linalg.norm(p - data.xpos[bid]) > PUSH_GRAB_RADIUS:
            raise ValueError(f"push: the grabbed point is not on the {body} (more than "
                             f"{PUSH_GRAB_RADIUS:g} m from it)")
        local = data.xmat[bid].reshape(3, 3).T @ (p - data.xpos[bid])
        return cls(bid, local, clamp_target(p), p.copy(), body, np.zeros(3))

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Write the spring's force (and its torque about the body's centre of mass) as the
        only applied wrench. The damping acts on the grabbed point's velocity, so it damps
        the spin a grab off the centre starts as well as the translation."""
        b = self.body
        offset = data.xmat[b].reshape(3, 3) @ self.local
        point = data.xpos[b] + offset
        vel = np.zeros(6)  # (angular, linear) at the body's origin, world orientation
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, b, vel, 0)
        v_point = vel[3:] + np.cross(vel[:3], offset)
        force = STIFFNESS * (self.target - point) - DAMPING * v_point
        n = float(np.linalg.norm(force))
        if not math.isfinite(n):
            force = np.zeros(3)
        elif n > MAX_FORCE:
            force *= MAX_FORCE / n
        data.xfrc_applied[:] = 0.0
        data.xfrc_applied[b, :3] = force
        data.xfrc_applied[b, 3:] = np.cross(point - data.xipos[b], force)
        self.point = point
        self.force = force

    def reading(self) -> SpringReading:
        f = self.force if self.force is not None else np.zeros(3)
        return SpringReading(self.name, tuple(float(v) for v in self.point),
                             tuple(float(v) for v in self.target),
                             tuple(float(v) for v in f))
