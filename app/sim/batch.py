"""Stepping worlds together: the firmware of many worlds as one numpy computation.

A training worker steps dozens of :class:`~app.sim.world.World` objects per control period.
Stepped one by one, each world's firmware arithmetic and the Python around ``mj_step`` cost
about 60 us per period next to about 270 us of ``mj_step`` (this 2-core machine); batched,
under 20 us. Worlds built on one :class:`~app.sim.lowlevel.FirmwareBatch`
(consecutive slots: ``World(..., firmware=batch, index=i)``) run it here for all of them at
once: one batched follower conversion and firmware step, then each world's ``ctrl`` and
``mj_step`` calls (with the actuator delay), then one read of every qpos. A World alone is a
batch of one and steps through the same functions, so alone and batched are bit-identical
(tests/test_world.py).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from app import geometry
from app.arrays import namespace
from app.model import scene
from app.sim.lowlevel import measured_leg_length

if TYPE_CHECKING:
    from app.sim.world import World

CONTROL_DT = 0.02
DECIMATION = round(CONTROL_DT / scene.TIMESTEP)
ACTION_LIMITS = np.array([0.5, 1.0, 0.5, 0.5, 1.0])  # v_e, w_e, v_fx, v_fy, w_f
_NEG_LIMITS = -ACTION_LIMITS
_BAD_STATE = [int(mujoco.mjtWarning.mjWARN_BADQACC), int(mujoco.mjtWarning.mjWARN_BADQPOS),
              int(mujoco.mjtWarning.mjWARN_BADQVEL)]


def step_worlds(worlds: list[World], commands: np.ndarray,
                follower_conversion: str = "adjoint") -> tuple[list[str | None], np.ndarray]:
    """:meth:`World.step` of each of ``worlds`` with its row of ``commands`` (n, 5): the
    same results, cheaper where the worlds hold consecutive slots of one firmware batch (a
    training worker's): their firmware runs as one numpy computation. Returns each world's
    physics error (None, or the message of ``StepInfo.physics_error``) and every
    world's qpos after the period (n, nq)."""
    errors: list[str | None] = []
    qpos = []
    for run, cmd in _runs(worlds, commands, follower_conversion):
        q = _qpos(run)
        twists, lateral = twists_from_commands(run[0], q, cmd, follower_conversion)
        err, q = advance(run, run_firmware(run, q, twists, lateral))
        errors += err
        qpos.append(q)
    return errors, qpos[0] if len(qpos) == 1 else np.concatenate(qpos)


def apply_commands(worlds: list[World], commands: np.ndarray,
                   follower_conversion: str = "adjoint") -> np.ndarray:
    """:meth:`World.apply_command` of each world with its row of ``commands`` (n, 5), batched
    as in :func:`step_worlds`; returns the dropped lateral velocities (n,)."""
    for run, cmd in _runs(worlds, commands, follower_conversion):
        q = _qpos(run)
        twists, lateral = twists_from_commands(run[0], q, cmd, follower_conversion)
        write_ctrl(run, run_firmware(run, q, twists, lateral))
    return np.array([w._dropped_lateral for w in worlds])


def planar_poses_of(world: World, qpos: np.ndarray) -> np.ndarray:
    """(n, 3, 3) planar poses (ego, follower, payload) from qpos rows (n, nq) of worlds
    laid out as ``world`` (every World is)."""
    xp = namespace(qpos)
    out = xp.empty((len(qpos), 3, 3))
    out[:, :2] = qpos[:, world._pose_cols]
    a = world._payload_qadr
    w, x, y, z = qpos[:, a + 3], qpos[:, a + 4], qpos[:, a + 5], qpos[:, a + 6]
    out[:, 2, 0], out[:, 2, 1] = qpos[:, a], qpos[:, a + 1]
    out[:, 2, 2] = xp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return out


def check_conversion(conversion: str) -> None:
    """A ValueError naming the argument unless ``conversion`` is a follower conversion."""
    if conversion not in geometry.FOLLOWER_CONVERSIONS:
        raise ValueError(f"follower_conversion: expected one of "
                         f"{', '.join(geometry.FOLLOWER_CONVERSIONS)}, got {conversion!r}")


def _runs(worlds: list[World], commands, conversion: str):
    """(worlds, their commands) of each run of consecutive firmware slots in ``worlds``,
    the commands checked."""
    check_conversion(conversion)
    cmd = np.asarray(commands, dtype=float)
    if cmd.shape != (len(worlds), 5) or not np.isfinite(cmd).all():
        raise ValueError(f"commands: need {len(worlds)} rows of 5 finite numbers, got "
                         f"shape {cmd.shape}")
    start = 0
    for i in range(1, len(worlds) + 1):
        if (i == len(worlds) or worlds[i]._fw is not worlds[i - 1]._fw
                or worlds[i]._index != worlds[i - 1]._index + 1):
            yield worlds[start:i], cmd[start:i]
            start = i


def _qpos(worlds: list[World]) -> np.ndarray:
    return np.array([w.data.qpos for w in worlds])


def twists_from_commands(w0: World, q: np.ndarray, commands: np.ndarray, conversion: str
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Both robots' body twists (n, robot, (v, w)) and the dropped lateral speeds (n,) from
    the policy's commands (n, 5), clamped to the paper's limits, at poses ``q`` (n, nq)."""
    xp = namespace(commands)
    cmd = xp.minimum(xp.maximum(commands, _NEG_LIMITS), ACTION_LIMITS)
    poses = q[:, w0._pose_cols]
    bvx, bw, lateral = geometry.follower_commands(conversion, poses[:, 0], poses[:, 1],
                                                  cmd[:, 2:])
    twists = xp.empty((len(cmd), 2, 2))
    twists[:, 0] = cmd[:, :2]
    twists[:, 1, 0], twists[:, 1, 1] = bvx, bw
    return twists, lateral


def run_firmware(worlds: list[World], q: np.ndarray, twists: np.ndarray, lateral: np.ndarray
                 ) -> np.ndarray:
    """Run the firmware of ``worlds`` (consecutive slots of one batch) at qpos ``q`` for body
    twists (n, robot, (v, w)); schedules the leg gains and applies the mouse spring. Returns
    the actuator targets (n, nu) for :func:`write_ctrl` or :func:`advance`."""
    w0, n = worlds[0], len(worlds)
    fw = w0._fw
    slots = slice(2 * w0._index, 2 * (w0._index + n))
    ctrl, regain = firmware_targets(w0, fw, slots, q, twists)
    if np.count_nonzero(regain):
        slot = regain.nonzero()[0]
        for s, scale in zip(slot.tolist(), fw.gain_scale(slot + slots.start).tolist(),
                            strict=True):
            worlds[s // 2]._set_leg_gains(s % 2, scale)
    for w, tw, lat in zip(worlds, twists, lateral.tolist(), strict=True):
        w._commanded = tw
        w._dropped_lateral = lat
        if w.spring is not None:
            w.spring.apply(w.model, w.data)
    return ctrl


def firmware_targets(w0: World, fw, slots: slice, q, twists):
    """One firmware step of the robots in ``slots`` of ``fw`` (two per world, laid out as
    ``w0``) at qpos ``q`` (n, nq) for body twists (n, robot, (v, w)): the actuator targets
    (n, nu) and the slots whose leg gains must be rescheduled. numpy or torch (the Warp
    backend's device firmware)."""
    n = len(q)
    legs = q[:, w0._leg_cols]  # (n, robot, side, hip/knee)
    measured = measured_leg_length(legs[..., 0], legs[..., 1]).reshape(2 * n, 2)
    wheels, hips, regain = fw.step(slots, twists.reshape(2 * n, 2),
                                   q[:, w0._roll_cols].reshape(2 * n), measured)
    # Per robot: hips, knees (j2 = -2 j1), wheels; then in actuator order.
    ctrl = fw.xp.concatenate([hips, -2 * hips, wheels], axis=1).reshape(n, -1)
    return ctrl[:, w0._ctrl_order], regain


def unstable_error(t: float) -> str:
    """The physics error of a world reset after its state became NaN near time ``t``."""
    return f"physics became unstable (NaN) near t={t:.2f} s; the world was reset"


def write_ctrl(worlds: list[World], ctrl: np.ndarray, set_prev: bool = False) -> None:
    """Write the actuator targets, keeping the previous ones for the actuator delay (both
    the new ones with ``set_prev``: a reset has no previous targets)."""
    for w, c in zip(worlds, ctrl, strict=True):
        d = w.data
        w._ctrl_prev[:] = c if set_prev else d.ctrl
        d.ctrl[:] = c


def advance(worlds: list[World], ctrl: np.ndarray) -> tuple[list[str | None], np.ndarray]:
    """:func:`write_ctrl`, then one control period of each world's physics: the first
    ``_delay_steps`` physics steps still see the previous targets (the actuator delay), which
    ``data.ctrl`` holds until the new ones are written. Resets a world whose physics became
    unstable. Returns the errors and qpos (n, nq)."""
    t0 = []
    for w, c in zip(worlds, ctrl, strict=True):
        m, d = w.model, w.data
        t0.append(d.time)
        w._ctrl_prev[:] = d.ctrl
        k = w._delay_steps
        if k:
            mujoco.mj_step(m, d, nstep=k)
        d.ctrl[:] = c
        if DECIMATION - k:
            mujoco.mj_step(m, d, nstep=DECIMATION - k)
        w._state = None
    q = _qpos(worlds)
    # MuJoCo resets the data itself on a bad state and counts a warning.
    warn = np.array([w.data.warning.number for w in worlds])[:, _BAD_STATE]
    bad = np.logical_or.reduce(warn, axis=1) | ~np.isfinite(np.add.reduce(q, axis=1))
    errors: list[str | None] = [None] * len(worlds)
    for i in bad.nonzero()[0].tolist():
        errors[i] = unstable_error(t0[i])
        worlds[i].reset()
        q[i] = worlds[i].data.qpos
    return errors, q
