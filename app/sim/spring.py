"""The mouse spring: a damped spring from a grabbed point on a body to a target point.

:class:`~app.sim.world.World` owns it (``grab``, ``pull``, ``release``) and applies it at the
start of every control period as the body's ``xfrc_applied``; nothing else writes or clears
``xfrc_applied``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

STIFFNESS = 150.0  # N/m
DAMPING = 20.0  # N s/m
MAX_FORCE = 80.0  # N
BODIES = {"payload": "payload", "ego": "ego/base_link", "follower": "follower/base_link"}


@dataclass
class Spring:
    body: int  # MuJoCo body id
    local: np.ndarray  # the grabbed point in the body's frame
    target: np.ndarray  # world
    point: np.ndarray  # the grabbed point in the world, as of the last apply

    @classmethod
    def grab(cls, model: mujoco.MjModel, data: mujoco.MjData, body: str, point) -> Spring:
        """Grab ``body`` (payload, ego, follower) at world ``point``."""
        try:
            bid = model.body(BODIES[body]).id
        except (KeyError, ValueError):
            raise ValueError(f"push: unknown body {body!r}") from None
        p = np.asarray(point, dtype=float)
        local = data.xmat[bid].reshape(3, 3).T @ (p - data.xpos[bid])
        return cls(bid, local, p.copy(), p.copy())

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Write the spring's force (and its torque about the body's centre of mass) as the
        only applied wrench."""
        b = self.body
        point = data.xpos[b] + data.xmat[b].reshape(3, 3) @ self.local
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, b, vel, 0)
        force = STIFFNESS * (self.target - point) - DAMPING * vel[3:]
        n = float(np.linalg.norm(force))
        if n > MAX_FORCE:
            force *= MAX_FORCE / n
        data.xfrc_applied[:] = 0.0
        data.xfrc_applied[b, :3] = force
        data.xfrc_applied[b, 3:] = np.cross(point - data.xipos[b], force)
        self.point = point
