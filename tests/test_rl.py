"""Training: the vectorised env and its transition bookkeeping, a short real PPO run, export
parity, the shipped policies and their cards, policy file errors."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from app.control.policy import PolicyController, PolicyError
from app.layouts import CRITIC, LAYOUTS
from app.rl.env import CAUSES, EPISODE_FIELDS, EnvConfig, VecPathEnv, WorldBatch
from app.rl.train import (
    PPOConfig,
    RslVecEnv,
    TrainConfig,
    build_algorithm,
    run_progress,
    set_action_std,
)
from app.task import ACTION_LIMITS, OBS_DIM

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "policies"
QUIET = dict(obs_noise=0.0, action_noise=0.0)


def test_env_shapes_limits_and_autoreset():
    env = VecPathEnv(EnvConfig(num_envs=6, num_workers=1, **QUIET))
    obs, critic = env.reset()
    assert obs.shape == (6, OBS_DIM) and critic.shape == (6, CRITIC.dim)
    assert np.isfinite(obs).all() and np.allclose(obs, critic[:, :OBS_DIM])
    # Robot distance starts inside the band; the previous action starts at zero.
    assert ((obs[:, 0] > 0.5) & (obs[:, 0] < 1.75)).all()
    assert np.allclose(obs[:, 3:8], 0.0)
    # A huge action is clamped to the paper's limits in the previous-action slots.
    obs, critic, rew, done, timeout, ended = env.step(np.full((6, 5), 9.0))
    live = ~done
    assert np.allclose(obs[live, 3:8], [0.5, 1.0, 0.5, 0.5, 1.0])
    assert rew.shape == (6,) and ended.shape[1] == len(EPISODE_FIELDS)
    # Driving apart ends episodes (bad distance) and they restart by themselves.
    was_done = np.zeros(6, dtype=bool)
    for _ in range(150):
        obs, critic, rew, done, timeout, ended = env.step(
            np.tile([0.5, 0.0, -0.5, 0.0, 0.0], (6, 1)))
        was_done |= done
    assert was_done.all()
    assert ((obs[:, 0] > 0.5) & (obs[:, 0] < 1.75)).all()
    env.close()


def test_transition_bookkeeping_lines_up_on_the_reset_step():
    """Reward, done and time-out of a step belong to the episode that ended; the returned
    observation is the next episode's first; the episode record sums what was returned."""
    cfg = EnvConfig(num_envs=4, num_workers=1, time_limit=0.5, **QUIET)
    batch = WorldBatch(cfg, np.arange(4))
    batch.reset_all()
    drive = np.tile([0.2, 0.0, 0.2, 0.0, 0.0], (4, 1))
    returns = np.zeros(4)
    for k in range(1, 26):
        obs, critic, rew, done, timeout, ended = batch.step(drive)
        returns += rew
        if k < 25:
            assert not done.any()
            assert np.allclose(obs[:, 3:8], drive)  # previous action = what was sent
    # Step 25 reaches 0.5 s: every episode times out (bootstrapped, not a failure) ...
    assert done.all() and timeout.all()
    rows = {f: ended[:, j] for j, f in enumerate(EPISODE_FIELDS)}
    assert (rows["length"] == 25).all() and (rows["timeout"] == 1).all()
    assert rows["return"] == pytest.approx(returns)
    assert sum(rows[c].sum() for c in CAUSES) == 4  # exactly one cause per episode
    # ... and the observation returned with it is the new episode's: previous action zero.
    assert np.allclose(obs[:, 3:8], 0.0) and np.allclose(critic[:, 3:8], 0.0)
    assert (batch.ep_length == 0).all() and (batch.ep_return == 0).all()


def test_failure_is_terminal_not_a_time_out():
    cfg = EnvConfig(num_envs=2, num_workers=1, **QUIET)
    batch = WorldBatch(cfg, np.arange(2))
    batch.reset_all()
    for _ in range(200):
        _, _, rew, done, timeout, ended = batch.step(np.tile([0.5, 0, -0.5, 0, 0], (2, 1)))
        if done.any():
            break
    assert done.any() and not timeout[done].any()
    row = dict(zip(EPISODE_FIELDS, ended[0], strict=True))
    cause = next(c for c in CAUSES if row[c] == 1)
    assert cause in ("dropped", "off_path", "bad_distance"), row
    assert row[f"term_penalty_{cause}"] >= 1  # the episode's sum of that 0/1 term
    assert rew[done][0] < 0  # the precise reward's failure penalty is not clipped away


def test_training_bumps_lie_across_the_path_ahead_and_change_each_episode():
    cfg = EnvConfig(num_envs=6, num_workers=1, bump_fraction=1.0, time_limit=0.3, **QUIET)
    batch = WorldBatch(cfg, np.arange(6))
    batch.reset_all()
    first = []
    for i, world in enumerate(batch.worlds):
        path = batch.path_objs[batch.path_of[i]]
        assert 1 <= len(world.bumps) <= 2
        for b in world.bumps.values():
            lo, hi = cfg.bump_height
            assert lo <= b.height <= hi and 1.2 <= b.length <= 2.0
            s_bump = path.s[path.nearest_index(np.array([[b.x, b.y]]))[0]]
            s_start = path.s[path.nearest_index(batch.poses[i, 2:3, :2])[0]]
            assert 0.2 < s_bump - s_start < 4.4 or s_bump >= path.length - 0.01
        first.append(sorted((b.x, b.y) for b in world.bumps.values()))
    drive = np.tile([0.3, 0.0, 0.3, 0.0, 0.0], (6, 1))
    for _ in range(15):  # 0.3 s: every episode times out and restarts with new bumps
        batch.step(drive)
    again = [sorted((b.x, b.y) for b in w.bumps.values()) for w in batch.worlds]
    assert all(a != b for a, b in zip(first, again, strict=True))
    # Without the flag no world has a bump.
    plain = WorldBatch(EnvConfig(num_envs=6, num_workers=1, **QUIET), np.arange(6))
    plain.reset_all()
    assert not any(w.bumps for w in plain.worlds)


def one_ppo_iteration(venv: RslVecEnv, alg) -> None:
    """A rollout of num_steps_per_env steps and one PPO update."""
    obs = venv.get_observations()
    with torch.inference_mode():
        for _ in range(PPOConfig.num_steps_per_env):
            actions = alg.act(obs)
            obs, rew, dones, extras = venv.step(actions)
            alg.process_env_step(obs, rew, dones, extras)
        alg.compute_returns(obs)
    alg.update()


def test_input_normalisation_is_fixed_through_ppo_updates():
    """The running normaliser made fine-tuning collapse (policy card): ours never moves."""
    cfg = TrainConfig(env=EnvConfig(num_envs=8, num_workers=1))
    env = VecPathEnv(cfg.env)
    try:
        venv = RslVecEnv(env, cfg.env.time_limit)
        alg = build_algorithm(venv, cfg)
        before = alg.actor.obs_normalizer.scale.clone(), alg.critic.obs_normalizer.offset.clone()
        one_ppo_iteration(venv, alg)
        assert torch.equal(alg.actor.obs_normalizer.scale, before[0])
        assert torch.equal(alg.critic.obs_normalizer.offset, before[1])
        assert torch.allclose(alg.actor.obs_normalizer.scale,
                              torch.tensor(LAYOUTS["paper"].scale))
    finally:
        env.close()


def test_scheduled_action_std_follows_the_schedule_and_is_not_learned():
    """--std-final: PPO updates leave the std alone; the schedule sets it per iteration."""
    ppo = PPOConfig(std_final=0.25)
    assert ppo.std_at(0.0) == list(ppo.init_std)
    assert np.allclose(ppo.std_at(1.0), np.asarray(ppo.init_std) * 0.25)
    assert np.allclose(ppo.std_at(0.5), np.asarray(ppo.init_std) * 0.625)
    early = PPOConfig(std_final=0.25, std_anneal_end=0.5)  # final by half-way, then stays
    assert np.allclose(early.std_at(0.25), np.asarray(ppo.init_std) * 0.625)
    assert np.allclose(early.std_at(0.5), early.std_at(0.9))
    assert np.allclose(early.std_at(0.9), np.asarray(ppo.init_std) * 0.25)
    cfg = TrainConfig(iterations=4, env=EnvConfig(num_envs=8, num_workers=1), ppo=ppo)
    assert run_progress(cfg, 2, 0.0) == 0.5
    cfg.max_minutes = 1.0
    assert run_progress(cfg, 1, 45.0) == 0.75  # wall time is further through than iterations
    env = VecPathEnv(cfg.env)
    try:
        venv = RslVecEnv(env, cfg.env.time_limit)
        alg = build_algorithm(venv, cfg)
        set_action_std(alg, ppo.std_at(0.5))
        one_ppo_iteration(venv, alg)
        assert torch.allclose(alg.actor.distribution.std_param,
                              torch.tensor(ppo.std_at(0.5), dtype=torch.float32))
    finally:
        env.close()


def test_two_iteration_training_run_exports_logs_and_resumes(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "app", "train", "--iterations", "2", "--num-envs", "8",
         "--workers", "2", "--learner-threads", "2", "--log-dir", str(tmp_path),
         "--hidden-dims", "64,32", "--gamma", "0.995", "--std-final", "0.5", "--no-progress"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["learner_threads"] == 2 and config["ppo"]["hidden_dims"] == [64, 32]
    assert config["ppo"]["gamma"] == 0.995
    weights = [p for p in torch.jit.load(str(tmp_path / "policy.pt")).parameters()
               if p.dim() == 2]
    assert [w.shape[0] for w in weights] == [64, 32, 5]  # the exported actor has those layers
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["env_steps"] == 2 * 8 * 48
    for name in ("policy.pt", "policy.onnx", "final.pt", "curve.jsonl", "config.json",
                 "layout.json"):
        assert (tmp_path / name).is_file(), name
    assert not (tmp_path / "policy.onnx.data").exists()  # the ONNX file stands alone
    _assert_onnx_matches_torch(tmp_path / "policy.pt", tmp_path / "policy.onnx", n=200)
    row = json.loads((tmp_path / "curve.jsonl").read_text().splitlines()[-1])
    for key in ("learning_rate", "action_std", "loss_value", "loss_surrogate", "env_steps"):
        assert key in row, key
    assert len(row["action_std"]) == 5
    assert list(tmp_path.glob("events.out.tfevents.*"))  # TensorBoard
    # Resume: a new run continues from the checkpoint's iteration, weights and std
    # schedule (half-way after these 2 of 2 iterations), not from the schedule's start;
    # a checkpoint saved before they recorded the schedule gives the same from its std.
    old = torch.load(str(tmp_path / "final.pt"), weights_only=False)
    assert old.pop("std_progress") == 0.5
    torch.save(old, tmp_path / "old.pt")
    for name in ("final.pt", "old.pt"):
        resumed = tmp_path / f"resumed-{name}"
        proc = subprocess.run(
            [sys.executable, "-m", "app", "train", "--iterations", "1", "--num-envs", "4",
             "--workers", "1", "--log-dir", str(resumed), "--resume", str(tmp_path / name),
             "--hidden-dims", "64,32", "--std-final", "0.5", "--no-progress"], cwd=ROOT,
            capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        first = json.loads((resumed / "curve.jsonl").read_text().splitlines()[0])
        assert first["iteration"] == 2  # the 2-iteration run ended with iteration 1
        # The std the samples were drawn with: 0.1 * 0.75 at half-way. An old checkpoint
        # holds the std after the update, which moves a scheduled std a little.
        tol = 1e-6 if name == "final.pt" else 0.01
        assert first["action_std"] == pytest.approx(row["action_std"], abs=tol), name
        assert first["action_std"][0] == pytest.approx(0.075, abs=tol)
    # Another network cannot continue it: refused in one line before any training.
    proc = subprocess.run(
        [sys.executable, "-m", "app", "train", "--iterations", "1", "--resume",
         str(tmp_path / "final.pt"), "--log-dir", str(tmp_path / "refused"), "--no-progress"],
        cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "hidden_dims" in proc.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "refused").exists()


def test_train_reversal_routes_join_the_training_paths():
    from app.rl.train_cli import _parser, config_from_args

    names = [n for n, _ in config_from_args(_parser().parse_args(
        ["--reversal-routes", "4", "--u-turn-routes", "2"])).env.paths]
    usual = [n for n, _ in config_from_args(_parser().parse_args([])).env.paths]
    assert len(usual) == 32 and names == usual + [f"reversal_0_{i}" for i in range(4)] + [
        "u_turn_0_0", "u_turn_0_1"]


def test_train_routes_and_s2_share_set_the_training_worlds():
    """``--routes N`` draws N routes from the training stream (the first 30 are the default
    set's); ``--s2-fraction`` is the share of resets with an S2-like payload."""
    from app.rl.env import EnvConfig, WorldBatch
    from app.rl.train_cli import _parser, config_from_args

    usual = [n for n, _ in config_from_args(_parser().parse_args([])).env.paths]
    cfg = config_from_args(_parser().parse_args(
        ["--routes", "40", "--reversal-routes", "2", "--s2-fraction", "1"])).env
    names = [n for n, _ in cfg.paths]
    assert names[:32] == usual and len(names) == 44
    assert names[32:42] == [f"train_0_{i}" for i in range(30, 40)]
    assert cfg.s2_fraction == 1.0
    penalised = config_from_args(_parser().parse_args(["--failure-penalty", "40"])).env
    assert penalised.failure_penalty == 40.0
    batch = WorldBatch(EnvConfig(num_envs=2, num_workers=1, failure_penalty=40.0,
                                 paths=cfg.paths[:1]), np.arange(2))
    assert batch.task.config.failure_penalty == 40.0
    sizes = []
    for share in (1.0, 0.0):
        batch = WorldBatch(EnvConfig(num_envs=8, num_workers=1, s2_fraction=share,
                                     paths=cfg.paths[:3]), np.arange(8))
        sizes.append([batch._random_config(i)[1].payload_size for i in range(8)])
    assert all(s[0] < 1.2 and s[2] > 0.15 for s in sizes[0])  # S2: 1.0 x 0.08 x 0.2
    assert all(s[0] > 1.5 and s[2] < 0.07 for s in sizes[1])  # S1: 1.75 x 0.14 x 0.06


def test_train_edge_heights_stand_the_robots_at_the_papers_two_heights():
    """``--edge-heights SHARE``: that share of resets at exactly 0.27 or 0.14 m; without it
    the draws are the uniform ones they always were (no extra draw)."""
    from app.paths import straight
    from app.rl.env import EnvConfig, WorldBatch
    from app.rl.train_cli import _parser, config_from_args

    assert config_from_args(_parser().parse_args(
        ["--edge-heights", "0.5"])).env.edge_height_fraction == 0.5
    paths = [("s", straight(5.0, 0.005))]

    def heights(share: float) -> list[float]:
        batch = WorldBatch(EnvConfig(num_envs=4, num_workers=1, edge_height_fraction=share,
                                     paths=paths), np.arange(4))
        return [batch._random_config(i % 4)[1].height for i in range(40)]
    edges = heights(1.0)
    assert set(edges) == {0.14, 0.27}
    uniform = heights(0.0)
    assert all(0.14 <= h <= 0.27 for h in uniform) and len(set(uniform)) == 40
    assert uniform == heights(0.0)  # the same seed, the same draws


def test_train_flag_errors_are_one_line(monkeypatch, capsys):
    from app.rl import train_cli

    # In-process (30 interpreter starts are minutes on a loaded machine); a flag that
    # slipped through would reach train(), which fails the test instead of training.
    monkeypatch.setattr(train_cli, "train", _refuse_to_train)
    for flag, value in (("--seed", "-1"), ("--learner-threads", "0"),
                        ("--distance-weight", "2"), ("--distance-weight", "0.2 --reward paper"),
                        ("--bumps", "1.5"), ("--bumps", "nan"), ("--yaw-rate", "delta"),
                        ("--yaw-rate", "integral"), ("--hidden-dims", "0,64"),
                        ("--hidden-dims", "64,x"), ("--hidden-dims", "8,8,8,8,8"), ("--gamma", "1"),
                        ("--gamma", "nan"), ("--reversal-routes", "-1"),
                        ("--reversal-routes", "5 --paths straight"), ("--routes", "0"),
                        ("--routes", "301"), ("--routes", "40 --paths straight"),
                        ("--routes", "100 --reversal-routes 40"), ("--path-draw", "random"),
                        ("--reversal-routes", "120"), ("--u-turn-routes", "-1"),
                        ("--u-turn-routes", "201"), ("--u-turn-routes", "3 --paths straight"),
                        ("--u-turn-routes", "100"),
                        ("--s2-fraction", "1.5"), ("--s2-fraction", "nan"),
                        ("--failure-penalty", "-1"), ("--edge-heights", "2"),
                        ("--failure-penalty", "30 --reward paper"),
                        ("--speed-cap", "0.05"),
                        ("--speed-cap", "nan"), ("--speed-cap", "0.3 --reward paper"),
                        ("--side-motion", "midpoint"), ("--side-motion", "sideways"),
                        ("--side-start", "probation"), ("--side-start", "trust"),
                        ("--std-anneal-end", "0"), ("--std-anneal-end", "nan"),
                        ("--std-anneal-end", "0.75"), ("--closing-scale", "0.5"),
                        ("--closing-scale", "0"), ("--closing-scale", "0.01 --reward paper")):
        with pytest.raises(SystemExit) as stopped:
            train_cli.main([flag, *value.split()])
        err = capsys.readouterr().err
        assert stopped.value.code == 2 and flag in err, (flag, value, err)
        assert len(err.strip().splitlines()[-1]) < 200
    # The real entry point says the same in one line.
    proc = subprocess.run([sys.executable, "-m", "app", "train", "--seed", "-1"], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and proc.stderr.strip().splitlines()[-1].endswith(
        "--seed: must be >= 0")


def _refuse_to_train(*args, **kwargs):
    raise AssertionError("a bad flag reached train()")


def _assert_onnx_matches_torch(pt: Path, onnx_file: Path, n: int = 1000):
    import onnxruntime as ort

    module = torch.jit.load(str(pt))
    sess = ort.InferenceSession(str(onnx_file), providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    dim = inp.shape[1]
    assert inp.name == "obs" and list(inp.shape) == [1, dim] and dim in (17, 26)
    rng = np.random.default_rng(0)
    lay = next(lay for lay in LAYOUTS.values() if lay.dim == dim)
    obs = (np.asarray(lay.offset) + rng.normal(0.0, 1.0, (n, dim)) * np.asarray(lay.scale)
           ).astype(np.float32)
    worst = 0.0
    with torch.inference_mode():
        for row in obs:
            a_t = module(torch.from_numpy(row[None])).numpy()
            (a_o,) = sess.run(None, {"obs": row[None]})
            assert a_o.shape == (1, 5)
            worst = max(worst, float(np.abs(a_t - a_o).max()))
    assert worst <= 1e-5, worst


@pytest.mark.parametrize("folder", ["", "preview"])
def test_shipped_policy_onnx_agrees_with_torch_and_card_is_complete(folder):
    d = SHIPPED / folder
    if folder and not (d / "policy.pt").exists():
        pytest.skip("no preview policy shipped")
    _assert_onnx_matches_torch(d / "policy.pt", d / "policy.onnx", n=500)
    card = json.loads((d / "policy.json").read_text())
    for key in ("layout", "reward", "action", "config", "training", "git_commit", "results"):
        assert key in card, key
    lay = LAYOUTS[card["layout"]["name"]]
    assert card["layout"]["inputs"] == list(lay.inputs) and len(card["action"]) == 5
    assert card["training"]["env_steps"] > 0 and card["training"]["wall_clock_s"] > 0
    assert PolicyController.load(d / "policy.pt").layout is lay


def test_missing_and_corrupt_policy_files_give_clear_errors(tmp_path):
    with pytest.raises(PolicyError, match="no policy file"):
        PolicyController.load(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a policy")
    with pytest.raises(PolicyError, match="not a usable TorchScript policy") as err:
        PolicyController.load(bad)
    assert "\n" not in str(err.value)
    # A policy that loads but returns a tuple: one line naming the file.
    class Pair(torch.nn.Module):
        def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            return x[:, :5], x[:, :5]

    pair = tmp_path / "pair.pt"
    torch.jit.script(Pair()).save(str(pair))
    with pytest.raises(PolicyError, match="pair.pt.*tuple") as err:
        PolicyController.load(pair)
    assert "\n" not in str(err.value)
    # From the command line: one line on stderr, exit status 2, no traceback.
    proc = subprocess.run([sys.executable, "-m", "app", "eval", "--path",
                           str(ROOT / "paths" / "straight_5m.csv"), "--controller", "policy",
                           "--policy", str(bad)], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_follower_speed_action_is_the_paper_nodes_formula_inverted(tmp_path):
    """--follower-action speed: the map (numpy in the env, torch in the export) gives
    v_fx, v_fy that the node's own formula turns back into the asked follower speed."""
    from app.geometry import paper_node_follower_speed
    from app.rl.model import FollowerSpeedHead
    from app.task import node_action_from_follower_speed, observation, yaw_rates_from_delta

    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(300):
        ego = rng.uniform([-5, -5, -np.pi], [5, 5, np.pi])
        fol = np.r_[ego[:2] + rng.normal(0, 0.6, 2), ego[2] + rng.normal(0, 0.5)]
        pay = np.r_[(ego[:2] + fol[:2]) / 2, ego[2]]
        obs = observation(np.array([[ego, fol, pay]]), [0.01], [0.02], np.zeros((1, 5)))[0]
        d = obs[14]
        if abs(np.cos(d) - np.sin(d)) < 0.05:  # the node's singularity: nothing to invert
            continue
        # Raw outputs, often beyond the limits: the node clips them, so the map must too
        # (an unclipped w_f of 1.3 once sent the follower at 10 m/s in a left turn).
        raw = rng.uniform(-1.6, 1.6, 5) * ACTION_LIMITS
        own = np.clip(raw, -ACTION_LIMITS, ACTION_LIMITS)
        node = node_action_from_follower_speed(raw, obs)
        assert node[2] == node[3] and node[4] == own[4] and np.all(node[:2] == own[:2])
        if abs(node[2]) >= ACTION_LIMITS[2]:  # v_fx, v_fy themselves clipped: not invertible
            continue
        v_f = paper_node_follower_speed(tuple(ego), tuple(fol), (node[2], node[3], node[4]))
        assert v_f == pytest.approx(own[2], abs=1e-9)
        # The exported head (torch), with a policy that outputs ``own`` whatever it reads:
        head = FollowerSpeedHead(_Constant(raw))
        t = head(torch.as_tensor(obs[None], dtype=torch.float64))[0].numpy()
        assert np.allclose(t, node, atol=1e-12)
        # --yaw-rate delta: the head adds the previous w_e, w_f as training's map does.
        obs[[4, 7]] = rng.uniform(-1.0, 1.0, 2)
        delta = FollowerSpeedHead(_Constant(raw), "delta")
        t = delta(torch.as_tensor(obs[None], dtype=torch.float64))[0].numpy()
        assert np.allclose(t, node_action_from_follower_speed(yaw_rates_from_delta(raw, obs),
                                                              obs), atol=1e-12)
        assert t[1] == pytest.approx(np.clip(raw[1] + obs[4], -1, 1), abs=1e-12)
        checked += 1
    assert checked > 150
    proc = subprocess.run(
        [sys.executable, "-m", "app", "train", "--iterations", "1", "--num-envs", "4",
         "--workers", "1", "--follower-action", "speed", "--yaw-rate", "delta",
         "--log-dir", str(tmp_path), "--no-progress"], cwd=ROOT, capture_output=True,
        text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    card = json.loads((tmp_path / "layout.json").read_text())
    assert card["follower_action"] == "speed" and card["yaw_rate"] == "delta"
    _assert_onnx_matches_torch(tmp_path / "policy.pt", tmp_path / "policy.onnx", n=100)
    module = torch.jit.load(str(tmp_path / "policy.pt"))
    out = module(torch.as_tensor(np.asarray(LAYOUTS["paper"].offset)[None], dtype=torch.float32))
    assert out.shape == (1, 5) and out[0, 2] == out[0, 3]  # v_fx = v_fy: the map's output
    # A checkpoint exported again (after a fix to the export) is the same network and head.
    again = tmp_path / "again"
    proc = subprocess.run([sys.executable, "-m", "app.rl.policy_export",
                           str(tmp_path / "final.pt"), "--out", str(again)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads((again / "layout.json").read_text()) == \
        json.loads((tmp_path / "layout.json").read_text())
    x = torch.as_tensor(np.random.default_rng(4).normal(0, 0.3, (50, OBS_DIM))
                        + np.asarray(LAYOUTS["paper"].offset), dtype=torch.float32)
    assert torch.equal(torch.jit.load(str(again / "policy.pt"))(x), module(x))
    _assert_onnx_matches_torch(again / "policy.pt", again / "policy.onnx", n=50)
    bad = subprocess.run([sys.executable, "-m", "app.rl.policy_export",
                          str(tmp_path / "layout.json"), "--out", str(tmp_path / "no")],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    bad = subprocess.run([sys.executable, "-m", "app.rl.policy_export",
                          str(tmp_path / "final.pt"), "--out", str(tmp_path / "no"),
                          "--side-start", "probation"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "speed_side" in bad.stderr, bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and not (tmp_path / "no").exists()
    bad = subprocess.run([sys.executable, "-m", "app", "train", "--layout", "preview",
                          "--follower-action", "speed"], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "--follower-action" in bad.stderr


class _Constant(torch.nn.Module):
    def __init__(self, value) -> None:
        super().__init__()
        self.value = torch.as_tensor(value, dtype=torch.float64)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.value.expand(obs.shape[0], -1)


def test_ship_takes_a_numbered_export_or_the_runs_final_policy(tmp_path):
    from app.rl.ship import chosen_export

    (tmp_path / "summary.json").write_text(json.dumps({"last_iteration": 1633}))
    assert chosen_export(tmp_path, "final") == (tmp_path, 1633, tmp_path / "final.pt")
    assert chosen_export(tmp_path, "export_1499") == (tmp_path / "export_1499", 1499,
                                                      tmp_path / "model_1499.pt")


def test_path_draw_episode_drives_more_paths_than_worlds(capsys):
    """``--path-draw episode``: each reset draws the path it follows, and the task measures
    the errors against that path; the default keeps world i on path i mod the set's size.
    The CLI then takes a set larger than ``--num-envs``, which it refuses otherwise."""
    from app.rl.routes import TRAIN, routes
    from app.rl.train_cli import _check_training_set, _parser, config_from_args

    def e_c_matches_the_path_followed(batch: WorldBatch) -> None:
        for i in range(batch.n):
            path = batch.path_objs[batch.path_of[i]]
            xy = batch.poses[i, 2:3, :2]
            nearest = path.points[path.nearest_index(xy)[0]]
            assert abs(batch.actor_obs[i, 2] - np.hypot(*(nearest - xy[0]))) < 1e-9
            assert batch.task.part[i] == batch.path_of[i]
            assert batch.task._length[i] == path.length

    paths = routes(6, 0, TRAIN, length=5.0)
    seen = {"world": set(), "episode": set()}
    for draw in seen:
        cfg = EnvConfig(num_envs=2, num_workers=1, path_draw=draw, time_limit=0.1,
                        paths=paths, **QUIET)
        batch = WorldBatch(cfg, np.arange(2))
        batch.reset_all()
        for _ in range(60):  # 0.1 s episodes: a reset every 5 steps, 12 per world
            seen[draw].update((i, int(p)) for i, p in enumerate(batch.path_of))
            e_c_matches_the_path_followed(batch)
            batch.step(np.tile([0.2, 0.0, 0.2, 0.0, 0.0], (2, 1)))
    assert seen["world"] == {(0, 0), (1, 1)}
    assert len({p for _, p in seen["episode"]}) == 6  # every path driven by 2 worlds
    with pytest.raises(ValueError, match="path_draw"):
        VecPathEnv(EnvConfig(num_envs=2, num_workers=1, path_draw="random", paths=paths))
    p = _parser()
    _check_training_set(p, p.parse_args(["--routes", "200", "--path-draw", "episode"]))
    assert config_from_args(p.parse_args(["--path-draw", "episode"])).env.path_draw == "episode"
    with pytest.raises(SystemExit):
        _check_training_set(p, p.parse_args(["--routes", "200"]))
    assert "--path-draw episode" in capsys.readouterr().err
