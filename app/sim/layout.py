"""Where the robots' and the payload's coordinates live in ``qpos``: the one place that
knows the model's address bookkeeping.

Each robot's base has slide x, y, z, then yaw and roll hinges (the pitch lock, see
:mod:`app.model.scene`), so its planar pose is read straight from ``qpos``; the payload has a
free joint (x, y, z, then the quaternion w, x, y, z).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from app.model.scene import ROBOTS
from app.sim.lowlevel import leg_joint_targets

SIDES = ("left", "right")


@dataclass(frozen=True)
class QposLayout:
    """qpos and dof addresses of one compiled scene (the same for every payload and spacing)."""

    nq: int
    base: tuple[int, ...]  # per robot: x; y, z, yaw, roll follow
    legs: tuple[tuple[int, int, int, int], ...]  # per robot: hip_l, knee_l, hip_r, knee_r
    wheels: tuple[tuple[int, int], ...]  # per robot: wheel_l, wheel_r (qpos)
    wheel_dofs: tuple[tuple[int, int], ...]  # per robot: wheel_l, wheel_r (qvel)
    payload: int  # x, y, z, qw, qx, qy, qz follow

    @classmethod
    def of(cls, model: mujoco.MjModel) -> QposLayout:
        def qadr(name: str) -> int:
            return int(model.jnt_qposadr[model.joint(name).id])

        return cls(
            nq=int(model.nq),
            base=tuple(qadr(f"{r}/x") for r in ROBOTS),
            legs=tuple((qadr(f"{r}/hip_left"), qadr(f"{r}/knee_left"), qadr(f"{r}/hip_right"),
                        qadr(f"{r}/knee_right")) for r in ROBOTS),
            wheels=tuple(tuple(qadr(f"{r}/wheel_{s}") for s in SIDES) for r in ROBOTS),
            wheel_dofs=tuple(tuple(int(model.jnt_dofadr[model.joint(f"{r}/wheel_{s}").id])
                                   for s in SIDES) for r in ROBOTS),
            payload=qadr("payload"),
        )

    def qpos_from_poses(self, qpos0: np.ndarray, ego, follower, payload, legs) -> np.ndarray:
        """``qpos0`` with the bases and the payload at (x, y, z, roll, pitch, yaw) poses and
        both legs of each robot at its length (m); wheel angles stay as in ``qpos0``. For
        recordings without qpos (session files of version 1)."""
        q = np.array(qpos0, dtype=float)
        for a, pose, leg, adr in zip(self.base, (ego, follower), legs, self.legs, strict=True):
            x, y, z, roll, _, yaw = (float(v) for v in pose)
            q[a:a + 5] = [x, y, z, yaw, roll]
            j1, j2 = leg_joint_targets(float(leg))
            q[list(adr)] = [j1, j2, j1, j2]
        a = self.payload
        q[a:a + 3] = payload[:3]
        quat = np.zeros(4)
        # (roll, pitch, yaw) as WorldState reads them: R = Rz(yaw) Ry(pitch) Rx(roll).
        mujoco.mju_euler2Quat(quat, np.asarray(payload[3:6], dtype=float), "XYZ")
        q[a + 3:a + 7] = quat
        return q
