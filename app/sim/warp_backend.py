"""MuJoCo Warp physics for a batch of :class:`~app.sim.world.World` objects (``[gpu]`` extra).

The worlds keep their compiled MjSpec build and do the resets and randomisation (payload,
frictions, heights, bumps, actuator delay) on the host. :class:`WarpPhysics` copies each
world's model fields that differ between worlds (the payload's size, mass and inertia,
frictions, leg gains and what ``mj_setConst`` derives from them) into per-world batched fields
of one ``mujoco_warp`` model, and then steps everything on the Warp device
(:meth:`WarpPhysics.step_device`): the follower conversion and the robots' firmware (the same
:class:`~app.sim.lowlevel.FirmwareBatch` code on torch tensors), the gain schedule, the
actuator delay and the four physics steps of a control period, reading the state through
torch views of Warp's arrays. Nothing goes to the host per period but what the caller asks for;
the training env (app/rl/env.py) computes observation, reward and terminations there too
(:class:`~app.task.PathTask` on tensors), and a reset copies only the reset worlds.

:meth:`WarpPhysics.step` is the same step for host callers: it also writes the state back into
each world's ``MjData`` (tests/test_warp.py compares it with the C engine). Warp also runs on
the CPU (slowly: a correctness path); on a GPU the same code steps thousands of worlds.
"""

from __future__ import annotations

import math

import numpy as np

from app.arrays import namespace
from app.model import scene
from app.sim.batch import (
    CONTROL_DT,
    DECIMATION,
    firmware_targets,
    planar_poses_of,
    twists_from_commands,
    unstable_error,
)
from app.sim.lowlevel import FirmwareBatch
from app.sim.world import World

# Model fields that differ between training worlds (checked by a test against every field
# that mujoco_warp can batch): World edits the first group, mj_setConst derives the rest.
BATCHED_FIELDS = ("body_mass", "body_inertia", "geom_size", "geom_aabb", "geom_rbound",
                  "geom_friction", "actuator_gainprm", "actuator_biasprm",
                  "body_subtreemass", "body_invweight0", "dof_invweight0", "light_poscom0")
# State copied between MjData and the Warp data (what mj_step reads and writes).
_STATE = ("qpos", "qvel", "act", "qacc_warmstart", "mocap_pos", "mocap_quat")


def available() -> bool:
    try:
        import mujoco_warp  # noqa: F401
    except ImportError:
        return False
    return True


class WarpPhysics:
    """Steps ``worlds`` (one structure, per-world parameters) with Warp, on ``device``."""

    def __init__(self, worlds: list[World], device: str | None = None,
                 nconmax: int = 64, njmax: int = 400):
        try:
            import warp as wp

            wp.config.quiet = True  # older warp-lang; 1.20 has log levels instead
            wp.config.log_level = getattr(wp, "LOG_WARNING", 30)
            import mujoco_warp as mjw
        except ImportError as exc:
            raise ImportError("--backend warp needs the optional extra: "
                              "pip install -e '.[gpu]' (mujoco-warp)") from exc
        import torch

        self.wp, self.mjw = wp, mjw
        self.worlds = worlds
        self.n = n = len(worlds)
        self.device = device or ("cuda" if wp.is_cuda_available() else "cpu")
        self.torch_device = str(wp.device_to_torch(self.device))
        self.xp = namespace(torch.zeros(0, device=self.torch_device))
        w0 = self.w0 = worlds[0]
        m0 = w0.model
        with wp.ScopedDevice(self.device):
            self.model = mjw.put_model(m0, batch_sizes={f: n for f in BATCHED_FIELDS})
            self.data = mjw.put_data(m0, w0.data, nworld=n, nconmax=nconmax, njmax=njmax)
        # Zero-copy torch views of what the step reads and writes (float32, on the device).
        self.view = {f: wp.to_torch(getattr(self.data, f)) for f in _STATE + ("ctrl", "time")}
        self._gainprm = wp.to_torch(self.model.actuator_gainprm)
        self._biasprm = wp.to_torch(self.model.actuator_biasprm)
        self.firmware = FirmwareBatch(2 * n, CONTROL_DT, xp=self.xp)
        self._ctrl_prev = self.xp.zeros((n, m0.nu))
        self._delay = self.xp.zeros(n, dtype=int)
        self._leg_acts = self.xp.asarray(np.array([a[:4] for a in w0._act_list]))
        # What we last wrote into each world's MjData: a reset changes both.
        self._written = np.full(n, np.nan)
        self._qpos = np.full((n, m0.nq), np.nan)
        self.sync(np.arange(n))

    # ------------------------------------------------------------------------- copies
    def _set(self, obj, name: str, rows: np.ndarray, values: np.ndarray) -> None:
        arr = getattr(obj, name)
        host = arr.numpy()
        host[rows] = np.asarray(values).reshape((len(rows),) + host.shape[1:])
        arr.assign(host)

    def sync(self, rows) -> None:
        """Copy the model fields, the state, the firmware and the last targets of worlds
        ``rows`` to the device (after a reset or any edit made through World)."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        if not len(rows):
            return
        ws = [self.worlds[i] for i in rows]
        for f in BATCHED_FIELDS:
            self._set(self.model, f, rows, np.stack([getattr(w.model, f) for w in ws]))
        for f in _STATE:
            self._set(self.data, f, rows, np.stack([getattr(w.data, f) for w in ws]))
        self._set(self.data, "time", rows, np.array([w.data.time for w in ws]))
        for i, w in zip(rows.tolist(), ws, strict=True):
            self.firmware.copy_slots(w._fw, w._slots, slice(2 * i, 2 * i + 2))
        # The device schedules the leg gains (the host model's may be stale): again from
        # the firmware's own leg length at the next step.
        self.firmware.gain_leg[self.xp.asarray(np.concatenate([2 * rows, 2 * rows + 1]))] = -1.0
        xp = self.xp
        idx = xp.asarray(rows)
        self._ctrl_prev[idx] = xp.asarray(np.stack([w._ctrl_prev for w in ws]))
        self.view["ctrl"][idx] = xp.asarray(np.stack([w.data.ctrl for w in ws])).float()
        self._delay[idx] = xp.asarray(np.array([w._delay_steps for w in ws]))
        self._written[rows] = [w.data.time for w in ws]
        self._qpos[rows] = [w.data.qpos for w in ws]

    # ------------------------------------------------------------------------ stepping
    def qpos(self):
        """Every world's qpos (n, nq) as a float64 tensor on the device."""
        return self.view["qpos"].double()

    def poses(self, qpos=None):
        """(n, 3, 3) planar poses and (n,) payload heights, on the device."""
        q = self.qpos() if qpos is None else qpos
        return planar_poses_of(self.w0, q), q[:, self.w0._payload_qadr + 2]

    def step_device(self, commands, follower_conversion: str = "adjoint"):
        """One control period of every world for the policy's 5-vectors, a float64 tensor
        (n, 5) on the device; returns a bool tensor, True where the physics became unstable
        (that world is reset on the host to its own start and copied back)."""
        xp, q = self.xp, self.qpos()
        twists, _ = twists_from_commands(self.w0, q, commands, follower_conversion)
        ctrl = self._firmware(q, twists)
        ctrl32, prev32 = ctrl.float(), self._ctrl_prev.float()
        with self.wp.ScopedDevice(self.device):
            for k in range(DECIMATION):
                # The actuator delay: the first ``delay`` physics steps keep the old targets.
                self.view["ctrl"].copy_(xp.where((k < self._delay)[:, None], prev32, ctrl32))
                self.mjw.step(self.model, self.data)
        self._ctrl_prev = ctrl
        v = self.view
        crashed = ~(xp.isfinite(v["qpos"]).all(dim=1) & xp.isfinite(v["qvel"]).all(dim=1))
        if bool(crashed.any()):
            bad = crashed.nonzero().reshape(-1).cpu().numpy()
            for i in bad.tolist():
                self.worlds[i].reset()  # like World._advance
            self.sync(bad)
        return crashed

    def _firmware(self, q, twists):
        """The robots' firmware on the device: the actuator targets (n, nu); reschedules the
        leg gains in the batched model (World._set_leg_gains on the host)."""
        ctrl, regain = firmware_targets(self.w0, self.firmware, slice(None), q, twists)
        if bool(regain.any()):
            slot = regain.nonzero().reshape(-1)
            scale = self.firmware.gain_scale(slot).float()[:, None]
            world, acts = (slot // 2)[:, None], self._leg_acts[slot % 2]
            self._gainprm[world, acts, 0] = scene.LEG_KP * scale
            self._biasprm[world, acts, 1] = -scene.LEG_KP * scale
            self._biasprm[world, acts, 2] = -scene.LEG_KV * scale
        return ctrl

    def _stale(self) -> np.ndarray:
        """Worlds whose MjData changed behind our back (a reset: new time and positions).
        Model edits alone (World.set_payload_friction ...) need an explicit :meth:`sync`."""
        times = np.array([w.data.time for w in self.worlds])
        qpos = np.stack([w.data.qpos for w in self.worlds])
        return np.flatnonzero((times != self._written) | (qpos != self._qpos).any(axis=1))

    def step(self, commands: np.ndarray, follower_conversion: str = "adjoint"
             ) -> list[str | None]:
        """:meth:`step_device` for host callers with numpy commands (n, 5): picks up worlds
        reset on the host first, and writes the state back into each world's ``MjData``.
        Returns each world's physics error (None, or a message after the world was reset),
        like :meth:`World.step`."""
        self.sync(self._stale())
        t0 = np.array([w.data.time for w in self.worlds])
        cmd = self.xp.asarray(np.asarray(commands, dtype=float))
        crashed = self.step_device(cmd, follower_conversion).cpu().numpy()
        state = {f: self.view[f].cpu().numpy().astype(np.float64) for f in _STATE}
        times = self.view["time"].cpu().numpy()
        ctrl = self._ctrl_prev.cpu().numpy()
        errors: list[str | None] = []
        for i, w in enumerate(self.worlds):
            d = w.data
            if not crashed[i]:
                for f in _STATE:
                    getattr(d, f)[:] = state[f][i]
                d.time = float(times[i])
                w._ctrl_prev[:] = d.ctrl
                d.ctrl[:] = ctrl[i]
                w._fw.copy_slots(self.firmware, slice(2 * i, 2 * i + 2), w._slots)
                w._state = None
            self._written[i] = d.time
            self._qpos[i] = d.qpos
            errors.append(unstable_error(t0[i]) if crashed[i] else None)
        return errors


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Largest position (m) and yaw (rad) difference between planar poses (..., 3)."""
    dyaw = np.abs((a[..., 2] - b[..., 2] + math.pi) % (2 * math.pi) - math.pi)
    return float(np.hypot(*(a[..., :2] - b[..., :2]).reshape(-1, 2).T).max()), float(dyaw.max())
