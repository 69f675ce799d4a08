"""The mirror-symmetric actor (``train --symmetric``): the sign table matches the physics
(a mirrored world gives the mirrored inputs), the actor is equivariant by construction in
training and in its exports, and the flag's errors are one line."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from app import paths as P
from app.layouts import LAYOUTS, actor_normalisation, mirror
from app.rl.env import EnvConfig, VecPathEnv
from app.rl.routes import routes
from app.rl.train import PPOConfig, RslVecEnv, TrainConfig, build_algorithm
from app.task import PathTask, TaskConfig

ROOT = Path(__file__).resolve().parents[1]
FLIP = np.array([1.0, -1.0, -1.0])  # (x, y, yaw) under the mirror y -> -y


@pytest.mark.parametrize("layout_name, follower_action",
                         [("preview", "relative"), ("paper", "speed")])
def test_a_mirrored_world_gives_the_mirrored_inputs(layout_name, follower_action):
    lay = LAYOUTS[layout_name]
    m = mirror(layout_name, follower_action)
    sign, keep = np.array(m["obs_sign"]), np.array(m["obs_keep"]) > 0
    # Odd inputs have no normalisation offset, so the normalised inputs mirror alike.
    assert np.all(np.asarray(lay.offset)[sign < 0] == 0.0)
    pts = routes(1, 7)[0][1]
    tasks = [PathTask(P.TrackedPath(p), 1, TaskConfig()) for p in (pts, pts * [1.0, -1.0])]
    rng = np.random.default_rng(2)
    path = tasks[0].path
    s = 1.0
    first = True
    for _ in range(60):
        s = min(s + rng.uniform(0.05, 0.15), path.length - 0.5)
        x, y, yaw = path.pose_at(s)
        pay = np.array([x, y, yaw]) + rng.normal(0, [0.05, 0.05, 0.1])
        c, sn = math.cos(pay[2]), math.sin(pay[2])
        poses = np.array([[pay + [0.275 * c, 0.275 * sn, rng.normal(0, 0.1)],
                           pay - [0.275 * c, 0.275 * sn, rng.normal(0, 0.1)], pay]])
        act = rng.uniform(-0.5, 0.5, (1, 5))
        act_m = act * np.array(m["act_sign"])  # (the node's v_fx, v_fy are not read)
        z = np.array([0.55])
        if first:
            for t, p in zip(tasks, (poses, poses * FLIP), strict=True):
                t.reset(p, z)
            first = False
        r = [tasks[0].evaluate(poses, z, [0.1], act),
             tasks[1].evaluate(poses * FLIP, z, [0.1], act_m)]
        a, b = (lay.assemble(x.obs, x.extra)[0] for x in r)
        np.testing.assert_allclose(b[keep], (sign * a)[keep], atol=1e-9)


def _actor(cfg: TrainConfig):
    env = VecPathEnv(cfg.env)
    try:
        return build_algorithm(RslVecEnv(env, cfg.env.time_limit), cfg)
    finally:
        env.close()


@pytest.mark.parametrize("layout_name, follower_action",
                         [("preview", "relative"), ("paper", "speed"), ("paper", "speed_side")])
def test_the_symmetric_actor_answers_the_mirror_with_the_mirrored_action(
        layout_name, follower_action, tmp_path):
    from app.rl.policy_export import export

    cfg = TrainConfig(env=EnvConfig(num_envs=2, num_workers=1, layout=layout_name,
                                    follower_action=follower_action),
                      ppo=PPOConfig(symmetric=True))
    alg = _actor(cfg)
    m = mirror(layout_name, follower_action)
    sign, act = torch.tensor(m["obs_sign"]), torch.tensor(m["act_sign"])
    offset, scale = (np.asarray(v) for v in actor_normalisation(layout_name, follower_action))
    with torch.no_grad():  # a trained-looking network: perturb every weight
        for p in alg.actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    obs = torch.as_tensor(offset + scale * np.random.default_rng(0).normal(0, 1, (64, len(offset))),
                          dtype=torch.float32)
    with torch.no_grad():
        out = alg.actor({"policy": obs})
        out_m = alg.actor({"policy": obs * sign})
    torch.testing.assert_close(out_m, out * act, atol=1e-5, rtol=0)
    assert out.abs().max() > 0.05  # not trivially zero
    if follower_action != "relative":  # the node's previous v_fx, v_fy are not read
        # (speed_side: its export's symmetry is tests/test_side_memory.py's)
        poked = obs.clone()
        poked[:, 5:7] += 0.3
        with torch.no_grad():
            torch.testing.assert_close(alg.actor({"policy": poked}), out)
        return
    export(alg, tmp_path, layout_name, follower_action)
    module = torch.jit.load(str(tmp_path / "policy.pt"))
    with torch.no_grad():
        torch.testing.assert_close(module(obs * sign), module(obs) * act, atol=1e-5, rtol=0)
    assert json.loads((tmp_path / "layout.json").read_text())["mirror_symmetric"] is True
    import onnxruntime as ort

    sess = ort.InferenceSession(str(tmp_path / "policy.onnx"))
    x = obs.numpy()
    a = np.concatenate([sess.run(None, {"obs": row[None]})[0] for row in x])
    b = np.concatenate([sess.run(None, {"obs": row[None]})[0] for row in x * sign.numpy()])
    np.testing.assert_allclose(b, a * act.numpy(), atol=1e-5)


def test_symmetric_flag_errors_are_one_line(tmp_path):
    bad = subprocess.run([sys.executable, "-m", "app", "train", "--symmetric"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--symmetric" in bad.stderr and "speed" in bad.stderr
    assert len(bad.stderr.strip().splitlines()[-1]) < 300
    run = subprocess.run(
        [sys.executable, "-m", "app", "train", "--iterations", "1", "--num-envs", "4",
         "--workers", "1", "--layout", "preview", "--symmetric", "--log-dir", str(tmp_path),
         "--no-progress"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert json.loads((tmp_path / "layout.json").read_text())["mirror_symmetric"] is True
    # Resuming it as another network says so instead of failing on the weights.
    other = subprocess.run(
        [sys.executable, "-m", "app", "train", "--iterations", "1", "--num-envs", "4",
         "--workers", "1", "--layout", "preview", "--log-dir", str(tmp_path / "again"),
         "--resume", str(tmp_path / "final.pt"), "--no-progress"], cwd=ROOT,
        capture_output=True, text=True, timeout=120)
    assert other.returncode == 2 and "symmetric = True" in other.stderr
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    other = subprocess.run(
        [sys.executable, "-m", "app", "train", "--resume", str(junk)], cwd=ROOT,
        capture_output=True, text=True, timeout=120)
    assert other.returncode == 2 and "not a training checkpoint" in other.stderr
