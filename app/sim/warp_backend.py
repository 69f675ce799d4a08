"""MuJoCo Warp physics for a batch of :class:`~app.sim.world.World` objects (``[gpu]`` extra).

The worlds keep everything but the physics: the same compiled MjSpec build, their resets and
randomisation (payload, frictions, heights, bumps, actuator delay) and the robots' firmware
(:func:`~app.sim.batch.apply_commands`, batched as for the C engine). :class:`WarpPhysics`
copies each world's model fields that differ between worlds (the payload's size, mass and
inertia, frictions, leg gains and what ``mj_setConst`` derives from them) into per-world
batched fields of one ``mujoco_warp`` model, steps all worlds' four physics steps per control
period at once, and writes the state back into each world's ``MjData``, so observation,
reward and terminations still come from the one :class:`~app.task.PathTask`.

Warp also runs on the CPU (slowly: a correctness path, tested in tests/test_warp.py); on a
GPU the same code steps thousands of worlds. The host copies per control step (commands in,
poses out) remain: the task is numpy code.
"""

from __future__ import annotations

import math

import numpy as np

from app.sim.batch import DECIMATION, apply_commands
from app.sim.world import World

# Model fields that differ between training worlds (checked by a test against every field
# that mujoco_warp can batch): World edits the first group, mj_setConst derives the rest.
BATCHED_FIELDS = ("body_mass", "body_inertia", "geom_size", "geom_aabb", "geom_rbound",
                  "geom_friction", "actuator_gainprm", "actuator_biasprm",
                  "body_subtreemass", "body_invweight0", "dof_invweight0", "light_poscom0")
_GAIN_FIELDS = ("actuator_gainprm", "actuator_biasprm")
# State copied between MjData and the Warp data (what mj_step reads and writes).
_STATE = ("qpos", "qvel", "act", "qacc_warmstart", "mocap_pos", "mocap_quat")


def available() -> bool:
    try:
        import mujoco_warp  # noqa: F401
    except ImportError:
        return False
    return True


class WarpPhysics:
    """Steps the physics of ``worlds`` (one structure, per-world parameters) with Warp."""

    def __init__(self, worlds: list[World], device: str | None = None,
                 nconmax: int = 64, njmax: int = 400):
        try:
            import warp as wp

            wp.config.quiet = True
            import mujoco_warp as mjw
        except ImportError as exc:
            raise ImportError("--backend warp needs the optional extra: "
                              "pip install -e '.[gpu]' (mujoco-warp)") from exc
        self.wp, self.mjw = wp, mjw
        self.worlds = worlds
        self.n = len(worlds)
        self.device = device or ("cuda" if wp.is_cuda_available() else "cpu")
        m0 = worlds[0].model
        with wp.ScopedDevice(self.device):
            self.model = mjw.put_model(m0, batch_sizes={f: self.n for f in BATCHED_FIELDS})
            self.data = mjw.put_data(m0, worlds[0].data, nworld=self.n, nconmax=nconmax,
                                     njmax=njmax)
        self._nu = m0.nu
        # What we last wrote into each world's MjData: a reset changes both.
        self._written = np.full(self.n, np.nan)
        self._qpos = np.full((self.n, m0.nq), np.nan)
        self.sync(np.arange(self.n))

    # ------------------------------------------------------------------------- copies
    def _set(self, obj, name: str, rows: np.ndarray, values: np.ndarray) -> None:
        arr = getattr(obj, name)
        host = arr.numpy()
        host[rows] = np.asarray(values).reshape((len(rows),) + host.shape[1:])
        arr.assign(host)

    def sync(self, rows: np.ndarray) -> None:
        """Copy the model fields and the state of worlds ``rows`` to the device (after a
        reset or any edit made through World)."""
        rows = np.asarray(rows)
        if not len(rows):
            return
        ws = [self.worlds[i] for i in rows]
        for f in BATCHED_FIELDS:
            self._set(self.model, f, rows, np.stack([getattr(w.model, f) for w in ws]))
        for f in _STATE:
            self._set(self.data, f, rows, np.stack([getattr(w.data, f) for w in ws]))
        self._set(self.data, "time", rows, np.array([w.data.time for w in ws]))
        self._written[rows] = [w.data.time for w in ws]
        self._qpos[rows] = [w.data.qpos for w in ws]

    def _stale(self) -> np.ndarray:
        """Worlds whose MjData changed behind our back (a reset: new time and positions).
        Model edits alone (World.set_payload_friction ...) need an explicit :meth:`sync`."""
        times = np.array([w.data.time for w in self.worlds])
        qpos = np.stack([w.data.qpos for w in self.worlds])
        return np.flatnonzero((times != self._written) | (qpos != self._qpos).any(axis=1))

    # ------------------------------------------------------------------------ stepping
    def step(self, commands: np.ndarray, follower_conversion: str = "adjoint"
             ) -> list[str | None]:
        """One control period for every world with the policy's 5-vectors; returns each
        world's physics error (None, or a message after the world was reset), like
        :meth:`World.step`."""
        self.sync(self._stale())
        ctrl_new = np.empty((self.n, self._nu))
        ctrl_old = np.empty((self.n, self._nu))
        delay = np.empty(self.n, dtype=np.int64)
        apply_commands(self.worlds, commands, follower_conversion)
        for i, w in enumerate(self.worlds):
            ctrl_new[i], ctrl_old[i], delay[i] = w.data.ctrl, w._ctrl_prev, w._delay_steps
        # Leg gains follow the ramped leg length (World._set_leg_gains): copy them every
        # period, they are small.
        for f in _GAIN_FIELDS:
            self._set(self.model, f, np.arange(self.n),
                      np.stack([getattr(w.model, f) for w in self.worlds]))
        t0 = np.array([w.data.time for w in self.worlds])
        with self.wp.ScopedDevice(self.device):
            for k in range(DECIMATION):
                # The actuator delay: the first ``delay`` physics steps keep the old targets.
                ctrl = np.where((k < delay)[:, None], ctrl_old, ctrl_new)
                self.data.ctrl.assign(ctrl)
                self.mjw.step(self.model, self.data)
        state = {f: getattr(self.data, f).numpy() for f in _STATE}
        times = self.data.time.numpy()
        errors: list[str | None] = []
        for i, w in enumerate(self.worlds):
            d = w.data
            if not (np.isfinite(state["qpos"][i]).all() and np.isfinite(state["qvel"][i]).all()):
                w.reset()  # like World._advance; synced before the next step
                self._written[i] = np.nan
                errors.append(f"physics became unstable (NaN) near t={t0[i]:.2f} s; "
                              "the world was reset")
                continue
            for f in _STATE:
                getattr(d, f)[:] = state[f][i]
            d.ctrl[:] = ctrl_new[i]
            d.time = float(times[i])
            w._state = None
            self._written[i] = d.time
            self._qpos[i] = d.qpos
            errors.append(None)
        return errors


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Largest position (m) and yaw (rad) difference between planar poses (..., 3)."""
    dyaw = np.abs((a[..., 2] - b[..., 2] + math.pi) % (2 * math.pi) - math.pi)
    return float(np.hypot(*(a[..., :2] - b[..., :2]).reshape(-1, 2).T).max()), float(dyaw.max())
