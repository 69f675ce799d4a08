"""Training: the vectorised env, a short real PPO run, export parity, policy file errors."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.control.policy import PolicyController, PolicyError
from app.rl.env import EnvConfig, VecPathEnv
from app.task import OBS_DIM

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "policies"


def test_env_shapes_limits_and_autoreset():
    env = VecPathEnv(EnvConfig(num_envs=6, num_workers=1, obs_noise=0.0, action_noise=0.0))
    obs = env.reset()
    assert obs.shape == (6, OBS_DIM) and np.isfinite(obs).all()
    # Robot distance starts inside the band; the previous action starts at zero.
    assert ((obs[:, 0] > 0.5) & (obs[:, 0] < 1.75)).all()
    assert np.allclose(obs[:, 3:8], 0.0)
    # A huge action is clamped to the paper's limits in the previous-action slots.
    obs, rew, done, timeout, info = env.step(np.full((6, 5), 9.0))
    live = ~done
    assert np.allclose(obs[live, 3:8], [0.5, 1.0, 0.5, 0.5, 1.0])
    assert rew.shape == (6,) and (rew >= 0).all()
    # Driving apart ends episodes (bad distance) and they restart by themselves.
    ended = np.zeros(6, dtype=bool)
    for _ in range(150):
        obs, rew, done, timeout, info = env.step(np.tile([0.5, 0.0, -0.5, 0.0, 0.0], (6, 1)))
        ended |= done
    assert ended.all()
    assert ((obs[:, 0] > 0.5) & (obs[:, 0] < 1.75)).all()
    env.close()


def test_two_iteration_training_run_from_the_command_line(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "app", "train", "--iterations", "2", "--num-envs", "8",
         "--workers", "2", "--log-dir", str(tmp_path), "--no-progress"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["env_steps"] == 2 * 8 * 48
    for name in ("policy.pt", "policy.onnx", "final.pt", "curve.jsonl", "config.json"):
        assert (tmp_path / name).is_file(), name
    assert not (tmp_path / "policy.onnx.data").exists()  # the ONNX file stands alone
    _assert_onnx_matches_torch(tmp_path / "policy.pt", tmp_path / "policy.onnx", n=200)
    # Resume: a new run continues from the checkpoint's iteration and weights.
    resumed = tmp_path / "resumed"
    proc = subprocess.run(
        [sys.executable, "-m", "app", "train", "--iterations", "1", "--num-envs", "4",
         "--workers", "1", "--log-dir", str(resumed), "--resume", str(tmp_path / "final.pt"),
         "--no-progress"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    first = json.loads((resumed / "curve.jsonl").read_text().splitlines()[0])
    assert first["iteration"] == 1  # the 2-iteration run saved iteration 1


def _assert_onnx_matches_torch(pt: Path, onnx_file: Path, n: int = 1000):
    import onnxruntime as ort
    import torch

    module = torch.jit.load(str(pt))
    sess = ort.InferenceSession(str(onnx_file), providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    assert inp.name == "obs" and list(inp.shape) == [1, OBS_DIM]
    rng = np.random.default_rng(0)
    obs = rng.normal(0.0, 1.0, (n, OBS_DIM)).astype(np.float32)
    worst = 0.0
    with torch.inference_mode():
        for row in obs:
            a_t = module(torch.from_numpy(row[None])).numpy()
            (a_o,) = sess.run(None, {"obs": row[None]})
            assert a_o.shape == (1, 5)
            worst = max(worst, float(np.abs(a_t - a_o).max()))
    assert worst <= 1e-5, worst


def test_shipped_policy_onnx_agrees_with_torch():
    _assert_onnx_matches_torch(SHIPPED / "policy.pt", SHIPPED / "policy.onnx", n=1000)


def test_shipped_policy_card_is_complete():
    card = json.loads((SHIPPED / "policy.json").read_text())
    for key in ("observation", "action", "config", "training", "git_commit", "results"):
        assert key in card, key
    assert len(card["observation"]) == OBS_DIM and len(card["action"]) == 5
    assert card["training"]["env_steps"] > 0 and card["training"]["wall_clock_s"] > 0


def test_missing_and_corrupt_policy_files_give_clear_errors(tmp_path):
    with pytest.raises(PolicyError, match="no policy file"):
        PolicyController.load(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a policy")
    with pytest.raises(PolicyError, match="not a usable TorchScript policy") as err:
        PolicyController.load(bad)
    assert "\n" not in str(err.value)
    # From the command line: one line on stderr, exit status 2, no traceback.
    proc = subprocess.run([sys.executable, "-m", "app", "eval", "--path",
                           str(ROOT / "paths" / "straight_5m.csv"), "--controller", "policy",
                           "--policy", str(bad)], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
