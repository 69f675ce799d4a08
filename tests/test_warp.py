"""The MuJoCo Warp backend (the optional ``[gpu]`` extra), on the CPU: the same worlds, the
same commands, the same poses as the C engine within tolerance, and a training run."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco_warp")

from app.rl.env import EnvConfig, WorldBatch  # noqa: E402
from app.sim.warp_backend import BATCHED_FIELDS, WarpPhysics, pose_error  # noqa: E402
from app.sim.world import SimConfig, World  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = [SimConfig(),
           SimConfig(payload="S2", height=0.2, start=(1.0, 2.0, 0.5), actuator_delay=0.01),
           SimConfig(payload_size=(1.6, 0.13, 0.06), payload_mass=2.1, payload_friction=0.45,
                     height=0.16, ego_offset=(0.03, 0.02), actuator_delay=0.005, seed=3)]


def test_every_field_that_differs_between_training_worlds_is_batched():
    from mujoco_warp._src import types, warp_util

    batchable = [f.name for f in dataclasses.fields(types.Model)
                 if warp_util.is_array_spec(f.type) and getattr(f.type, "shape", ())[:1] == ("*",)]
    b = WorldBatch(EnvConfig(num_envs=8), np.arange(8))
    b.reset_all()
    differ = {f for f in batchable if hasattr(b.worlds[0].model, f) and any(
        not np.array_equal(getattr(b.worlds[0].model, f), getattr(w.model, f))
        for w in b.worlds[1:])}
    assert differ and differ <= set(BATCHED_FIELDS), differ - set(BATCHED_FIELDS)


def test_warp_matches_the_c_engine_for_two_seconds():
    """Three differently configured worlds (payloads, heights, frictions, actuator delays),
    the same 5-vector commands through each engine's own firmware loop, 2 s.

    Tolerance 1 cm and 0.03 rad: Warp computes in float32 and its constraint solver differs
    in detail from the C engine's, so contact-rich trajectories drift apart slowly (measured:
    1.5 mm and 0.009 rad after 2 s and 0.6 m of driving). World 0's leg gains used for every
    world show as 2.5-3 cm within 1 s; a wrong payload mass or friction alone moves the poses
    by only 1-3 mm in this gentle drive, which is why the test above checks the batched
    fields themselves."""
    ref = [World(c) for c in CONFIGS]
    twins = [World(c) for c in CONFIGS]
    warp = WarpPhysics(twins, device="cpu")
    worst = (0.0, 0.0)
    for i in range(100):
        w = 0.3 * np.sin(0.05 * i)
        cmd = np.array([0.3, w, 0.3, 0.05 * np.cos(0.05 * i), w])
        for r in ref:
            assert r.step(cmd).physics_error is None
        assert warp.step(np.tile(cmd, (len(twins), 1))) == [None] * len(twins)
        a = np.stack([r.planar_poses() for r in ref])
        b = np.stack([t.planar_poses() for t in twins])
        err = pose_error(a, b)
        worst = (max(worst[0], err[0]), max(worst[1], err[1]))
    moved = np.hypot(*(a[:, 2, :2] - np.array([c.start[:2] for c in CONFIGS])).T)
    assert (moved > 0.4).all(), moved  # they did drive
    assert worst[0] < 0.01 and worst[1] < 0.03, worst


def test_a_reset_world_is_picked_up_by_the_warp_backend():
    twins = [World(c) for c in CONFIGS[:2]]
    warp = WarpPhysics(twins, device="cpu")
    for _ in range(5):
        warp.step(np.tile([0.3, 0.0, 0.3, 0.0, 0.0], (2, 1)))
    twins[1].reset(CONFIGS[2])  # another payload: model fields and state change
    ref = World(CONFIGS[2])
    for _ in range(25):
        warp.step(np.tile([0.3, 0.0, 0.3, 0.0, 0.0], (2, 1)))
        ref.step([0.3, 0.0, 0.3, 0.0, 0.0])
    assert pose_error(ref.planar_poses(), twins[1].planar_poses())[0] < 0.005


def test_two_iteration_training_run_with_the_warp_backend(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "app", "train", "--backend", "warp", "--iterations", "2",
         "--num-envs", "4", "--workers", "1", "--log-dir", str(tmp_path), "--no-progress"],
        cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["env_steps"] == 2 * 4 * 48
    assert json.loads((tmp_path / "config.json").read_text())["env"]["backend"] == "warp"


def test_the_warp_env_runs_on_the_device_and_gives_the_c_engines_episodes():
    """VecPathEnv with the Warp backend: one batch whatever --workers says, torch tensors
    from reset and step (physics, firmware, action pipeline, task and bookkeeping on the
    device), and the same episodes as on the C engine with the same seed: the same start
    draws, the same steps ending them (a 0.6 s time limit, so every world is reset through
    the host twice), within the engines' drift. Poses within the test above's 1 cm and
    0.03 rad at every step; the inputs within 0.03, but the paper's heading error (to the
    next waypoint) within 0.1, since it jumps when the payload passes a waypoint of a
    0.1 m-spaced path a step earlier in one engine (measured 0.046); the per-step reward
    follows the payload's speed over one step, which jitters as the payload settles
    (measured once 0.2 of 0.4-0.6), so its mean difference and the episode returns (1% of
    them, measured) are what is compared."""
    import torch

    from app.rl.env import VecPathEnv

    kw = dict(num_envs=4, obs_noise=0.0, action_noise=0.0, seed=5, layout="paper",
              follower_action="speed_side", reward="precise", balance_weight=0.25,
              time_limit=0.6)
    ref = VecPathEnv(EnvConfig(num_workers=1, **kw))
    env = VecPathEnv(EnvConfig(backend="warp", num_workers=2, **kw))
    assert env.device == "cpu" and env._local is not None  # one in-process batch
    a, b = ref.reset(), env.reset()
    assert all(isinstance(x, torch.Tensor) for x in b)
    np.testing.assert_allclose(a[0], b[0].numpy(), atol=1e-5)  # float32 state on the device
    ended, reward_gap = [], []
    for i in range(75):
        w = 0.2 * np.sin(0.1 * i)
        act = np.tile([0.3, w, 0.3, 0.0, w], (4, 1))
        out_ref = ref.step(act)
        out = env.step(torch.as_tensor(act))
        assert all(isinstance(x, torch.Tensor) for x in out)
        np.testing.assert_array_equal(out_ref[3], out[3].numpy())  # done
        pos, yaw = pose_error(ref._local.poses, env._local.poses.numpy())
        assert pos < 0.01 and yaw < 0.03, (i, pos, yaw)
        gap = np.abs(out_ref[0] - out[0].numpy()).max(axis=0)
        assert gap[1] < 0.1 and np.delete(gap, 1).max() < 0.03, (i, gap)
        reward_gap.append(np.abs(out_ref[2] - out[2].numpy()).mean())
        if out_ref[3].any():
            rows_ref, rows = out_ref[5], out[5].numpy()
            np.testing.assert_array_equal(rows_ref[:, 1:8], rows[:, 1:8])  # length, causes
            np.testing.assert_allclose(rows_ref[:, 0], rows[:, 0], rtol=0.03)
            ended.append(i)
    assert ended == [29, 59], ended
    assert np.mean(reward_gap) < 0.02, np.mean(reward_gap)
