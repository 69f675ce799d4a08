"""The robots' firmware and the action pipeline on torch tensors (what the Warp env runs on
its device) give numpy's numbers: FirmwareBatch stepped side by side on both for 200 periods
with random twists, rolls and leg lengths (levelling on some slots, off on others, new leg
targets on the way), and each action function on the same random inputs."""

import numpy as np
import torch

from app import geometry
from app.arrays import namespace
from app.sim.lowlevel import FirmwareBatch, LowLevelConfig, measured_leg_length
from app.task import node_action_from_follower_speed, sanitize_action, yaw_rates_from_delta

XP = namespace(torch.zeros(0))


def test_firmware_batch_on_torch_matches_numpy():
    rng = np.random.default_rng(3)
    n = 12
    on_np, on_torch = FirmwareBatch(n, 0.02), FirmwareBatch(n, 0.02, xp=XP)
    off = LowLevelConfig(roll_levelling=False, max_accel=1.0)
    on_np.configure(slice(4, 8), off)
    on_torch.configure(slice(4, 8), off)
    for k in range(200):
        if k == 50:  # new leg targets: the ramp and the gain schedule move
            targets = rng.uniform(0.14, 0.27, n)
            on_np.leg_target[:] = targets
            on_torch.leg_target[:] = torch.from_numpy(targets)
        twist = rng.normal(0, 0.5, (n, 2))
        roll = rng.normal(0, 0.05, n)
        j1 = rng.uniform(0.3, 1.2, (n, 2))
        measured = measured_leg_length(j1, -2 * j1)
        a = on_np.step(slice(None), twist, roll, measured)
        b = on_torch.step(slice(None), torch.from_numpy(twist), torch.from_numpy(roll),
                          measured_leg_length(torch.from_numpy(j1), torch.from_numpy(-2 * j1)))
        for x, y in zip(a, b, strict=True):
            assert isinstance(y, torch.Tensor)
            np.testing.assert_allclose(x, y.numpy(), rtol=0, atol=1e-12)
        slots = np.flatnonzero(a[2])
        if len(slots):
            np.testing.assert_allclose(on_np.gain_scale(slots),
                                       on_torch.gain_scale(torch.from_numpy(slots)).numpy(),
                                       rtol=0, atol=1e-12)
    for name in FirmwareBatch.ARRAYS:
        np.testing.assert_allclose(getattr(on_np, name), getattr(on_torch, name).numpy(),
                                   rtol=0, atol=1e-12, err_msg=name)
    # copy_slots both ways keeps every array.
    back = FirmwareBatch(n, 0.02)
    back.copy_slots(on_torch, slice(None), slice(None))
    for name in FirmwareBatch.ARRAYS:
        np.testing.assert_array_equal(getattr(back, name), getattr(on_torch, name).numpy())
    assert not back._all_levelling


def test_action_pipeline_on_torch_matches_numpy():
    rng = np.random.default_rng(4)
    raw = rng.normal(0, 0.8, (64, 5))
    raw[3, 1], raw[5, 4] = np.nan, np.inf
    obs = rng.normal(0, 0.3, (64, 17))
    side = rng.normal(0, 0.05, 64)
    t = torch.from_numpy
    np.testing.assert_array_equal(sanitize_action(raw), sanitize_action(t(raw)).numpy())
    for s in (None, side):
        np.testing.assert_allclose(
            node_action_from_follower_speed(raw, obs, s),
            node_action_from_follower_speed(t(raw), t(obs), None if s is None else t(s)).numpy(),
            rtol=0, atol=1e-12)
    np.testing.assert_allclose(yaw_rates_from_delta(raw, obs),
                               yaw_rates_from_delta(t(raw), t(obs)).numpy(), rtol=0, atol=0)
    ego, fol, rel = (rng.normal(0, 1, (64, 3)) for _ in range(3))
    for conversion in geometry.FOLLOWER_CONVERSIONS:
        for x, y in zip(geometry.follower_commands(conversion, ego, fol, rel),
                        geometry.follower_commands(conversion, t(ego), t(fol), t(rel)),
                        strict=True):
            np.testing.assert_allclose(x, y.numpy(), rtol=0, atol=1e-12)
