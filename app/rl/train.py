"""``python -m app train``: PPO (rsl-rl-lib, the paper's library) on :class:`VecPathEnv`.

The defaults are the paper's hyper-parameters (DESIGN.md): actor and critic MLPs 512-256-128
ELU, clip 0.2, gamma 0.99, lambda 0.95, entropy 0.001, lr 3e-4 with the KL-adaptive
schedule (desired KL 0.01), 5 epochs x 4 mini-batches, 48 steps per env. What differs is the
scale: 128 worlds on two CPU cores instead of 4096 on a GPU.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import random
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from app.rl.env import EnvConfig, VecPathEnv
from app.rl.imitation import ImitationConfig, collect_demonstrations, fit_actor

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class PPOConfig:
    num_steps_per_env: int = 48
    hidden_dims: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    init_std: float = 0.25
    clip_param: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    entropy_coef: float = 0.001
    learning_rate: float = 3e-4
    schedule: str = "adaptive"
    desired_kl: float = 0.01
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    value_loss_coef: float = 1.0
    max_grad_norm: float = 1.0
    obs_normalization: bool = True
    save_interval: int = 50

    def runner_cfg(self) -> dict:
        model = {"class_name": "MLPModel", "hidden_dims": list(self.hidden_dims),
                 "activation": self.activation, "obs_normalization": self.obs_normalization}
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "save_interval": self.save_interval,
            "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
            "logger": "tensorboard",
            "check_for_nan": True,
            "actor": {**model, "distribution_cfg": {"class_name": "GaussianDistribution",
                                                    "init_std": self.init_std}},
            "critic": dict(model),
            "algorithm": {
                "class_name": "PPO", "clip_param": self.clip_param, "gamma": self.gamma,
                "lam": self.lam, "entropy_coef": self.entropy_coef,
                "learning_rate": self.learning_rate, "schedule": self.schedule,
                "desired_kl": self.desired_kl, "num_learning_epochs": self.num_learning_epochs,
                "num_mini_batches": self.num_mini_batches,
                "value_loss_coef": self.value_loss_coef, "max_grad_norm": self.max_grad_norm,
                "use_clipped_value_loss": True,
            },
        }


@dataclass
class TrainConfig:
    iterations: int = 3000
    seed: int = 0
    env: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    warm_start: bool = False  # behaviour-clone the baseline first (app/rl/imitation.py)
    imitation: ImitationConfig = field(default_factory=ImitationConfig)
    critic_warmup: int = 0  # PPO iterations with the actor frozen (after a warm start)


class RslVecEnv(VecEnv):
    """rsl_rl's VecEnv interface over :class:`VecPathEnv` (CPU tensors)."""

    def __init__(self, env: VecPathEnv, time_limit: float):
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = int(time_limit / 0.02)
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long)
        self.device = "cpu"
        self.cfg = {"num_envs": self.num_envs}
        self._obs = torch.as_tensor(env.reset(), dtype=torch.float32)
        self.stats = {"episodes": 0, "success": 0, "dropped": 0, "off_path": 0,
                      "bad_distance": 0}

    def get_observations(self) -> TensorDict:
        return TensorDict({"policy": self._obs}, batch_size=[self.num_envs])

    def step(self, actions: torch.Tensor):
        obs, rew, done, timeout, info = self.env.step(actions.detach().cpu().numpy())
        self._obs = torch.as_tensor(obs, dtype=torch.float32)
        self.episode_length_buf += 1
        d = torch.as_tensor(done)
        self.episode_length_buf[d] = 0
        ended = info[done]
        self.stats["episodes"] += int(done.sum())
        for j, key in enumerate(("success", "dropped", "off_path", "bad_distance")):
            self.stats[key] += int(ended[:, j].sum())
        extras = {"time_outs": torch.as_tensor(timeout, dtype=torch.float32)}
        if done.any():
            extras["log"] = {f"Episode/{k}": float(ended[:, j].mean()) for j, k in
                             enumerate(("success", "dropped", "off_path", "bad_distance"))}
        return (self.get_observations(), torch.as_tensor(rew, dtype=torch.float32),
                d.to(torch.long), extras)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def git_commit() -> str:
    try:
        import subprocess

        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, timeout=5).stdout.strip()
    except OSError:
        return "unknown"


def train(config: TrainConfig, log_dir: Path, resume: Path | None = None,
          progress: bool = True) -> dict:
    from tqdm import tqdm

    seed_everything(config.seed)
    torch.set_num_threads(2)  # the workers are idle while PPO updates
    log_dir.mkdir(parents=True, exist_ok=True)
    (log_dir / "config.json").write_text(json.dumps(config_dict(config), indent=1))
    env = VecPathEnv(config.env)
    venv = RslVecEnv(env, config.env.time_limit)
    runner = OnPolicyRunner(venv, config.ppo.runner_cfg(), str(log_dir), device="cpu")
    if resume is not None:
        runner.load(str(resume))
    elif config.warm_start:
        t0 = time.time()
        obs, act = collect_demonstrations(config.env, config.imitation)
        mse = fit_actor(runner.alg.actor, obs, act, config.imitation)
        info = {"samples": len(obs), "mse": mse, "wall_s": time.time() - t0}
        (log_dir / "imitation.json").write_text(json.dumps(info, indent=1))
        print(f"warm start: {len(obs)} demonstrations, mse {mse:.5f}, "
              f"{info['wall_s']:.0f} s", file=sys.stderr)
        export(runner, log_dir / "warm_start")
    curve: list[dict] = []
    start = time.time()
    bar = tqdm(total=config.iterations, desc="train", file=sys.stderr, disable=not progress)
    log_file = open(log_dir / "train.log", "a")  # noqa: SIM115
    original_log = runner.logger.log

    def log(it, *args, **kwargs):
        with contextlib.redirect_stdout(io.StringIO()) as buf:
            original_log(it, *args, **kwargs)
        log_file.write(buf.getvalue())
        log_file.flush()
        lg = runner.logger
        mean_reward = float(np.mean(lg.rewbuffer)) if len(lg.rewbuffer) else float("nan")
        mean_len = float(np.mean(lg.lenbuffer)) if len(lg.lenbuffer) else float("nan")
        st = venv.stats
        row = {"iteration": it, "env_steps": int(lg.tot_timesteps), "wall_s": time.time() - start,
               "mean_reward": mean_reward, "mean_episode_length": mean_len,
               "success_rate": st["success"] / max(st["episodes"], 1),
               "drop_rate": st["dropped"] / max(st["episodes"], 1)}
        curve.append(row)
        for k in st:
            st[k] = 0
        with open(log_dir / "curve.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
        bar.set_postfix(reward=f"{mean_reward:.1f}", len=f"{mean_len:.0f}",
                        ok=f"{row['success_rate']:.2f}")
        bar.update(1)

    runner.logger.log = log
    try:
        warmup = min(config.critic_warmup, config.iterations) if resume is None else 0
        if warmup:
            # The critic starts from nothing: let it learn the warm-started policy's values
            # before the policy gradient moves the actor.
            actor_params = list(runner.alg.actor.parameters())
            for p in actor_params:
                p.requires_grad_(False)
            runner.learn(warmup)
            for p in actor_params:
                p.requires_grad_(True)
            runner.alg.learning_rate = config.ppo.learning_rate  # the KL schedule ran idle
            for group in runner.alg.optimizer.param_groups:
                group["lr"] = config.ppo.learning_rate
            runner.current_learning_iteration += 1
        if config.iterations - warmup:
            runner.learn(config.iterations - warmup)
    finally:
        bar.close()
        log_file.close()
        env.close()
    wall = time.time() - start
    final = log_dir / "final.pt"
    runner.save(str(final))
    export(runner, log_dir)
    summary = {"iterations": config.iterations, "env_steps": curve[-1]["env_steps"] if curve
               else 0, "wall_s": wall, "env_steps_per_s": (curve[-1]["env_steps"] / wall)
               if curve else 0.0, "checkpoint": str(final)}
    (log_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def config_dict(config: TrainConfig) -> dict:
    d = asdict(config)
    d["env"].pop("paths", None)
    d["env"]["paths"] = [name for name, _ in config.env.paths]
    return d


def export(runner: OnPolicyRunner, out_dir: Path) -> None:
    """TorchScript (policy.pt: normaliser + MLP, deterministic) and ONNX (input ``obs``,
    1 x 17 float32; output ``actions``, 1 x 5), the ONNX as one self-contained file."""
    import onnx

    runner.export_policy_to_jit(str(out_dir), "policy.pt")
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        runner.export_policy_to_onnx(str(out_dir), "policy.onnx")
    onnx_path = out_dir / "policy.onnx"
    model = onnx.load(str(onnx_path))
    onnx.save_model(model, str(onnx_path), save_as_external_data=False)
    (out_dir / "policy.onnx.data").unlink(missing_ok=True)
    onnx.checker.check_model(str(onnx_path))


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m app train", description=__doc__)
    p.add_argument("--iterations", type=int, default=TrainConfig.iterations)
    p.add_argument("--num-envs", type=int, default=EnvConfig.num_envs)
    p.add_argument("--workers", type=int, default=EnvConfig.num_workers)
    p.add_argument("--backend", choices=("mujoco", "warp"), default=EnvConfig.backend,
                   help="physics engine: C MuJoCo, or MuJoCo Warp (pip install -e '.[gpu]')")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--log-dir", default=None, help="default runs/<timestamp>")
    p.add_argument("--resume", help="checkpoint (.pt) to continue from")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--warm-start", action="store_true",
                   help="behaviour-clone the baseline before PPO (see app/rl/imitation.py)")
    p.add_argument("--demo-steps", type=int, default=ImitationConfig.steps,
                   help="control steps per worker of baseline demonstrations")
    p.add_argument("--critic-warmup", type=int, default=20,
                   help="PPO iterations with the actor frozen after a warm start")
    p.add_argument("--init-std", type=float, default=None,
                   help="initial action std (default 0.25, 0.05 with --warm-start)")
    p.add_argument("--learning-rate", type=float, default=PPOConfig.learning_rate)
    p.add_argument("--schedule", choices=("adaptive", "fixed"), default=PPOConfig.schedule)
    p.add_argument("--save-interval", type=int, default=PPOConfig.save_interval)
    args = p.parse_args(argv)
    if args.iterations < 1 or args.num_envs < 1 or args.workers < 1:
        raise ValueError("--iterations, --num-envs and --workers must be >= 1")
    resume = Path(args.resume) if args.resume else None
    if resume is not None and not resume.is_file():
        raise ValueError(f"--resume: no checkpoint at {resume}")
    log_dir = Path(args.log_dir or ROOT / "runs" / time.strftime("%Y%m%d-%H%M%S"))
    init_std = args.init_std or (0.05 if args.warm_start else PPOConfig.init_std)
    config = TrainConfig(iterations=args.iterations, seed=args.seed,
                         env=EnvConfig(num_envs=args.num_envs, num_workers=args.workers,
                                       seed=args.seed, backend=args.backend),
                         ppo=PPOConfig(init_std=init_std, learning_rate=args.learning_rate,
                                       schedule=args.schedule,
                                       save_interval=args.save_interval),
                         warm_start=args.warm_start,
                         imitation=ImitationConfig(steps=args.demo_steps, seed=args.seed,
                                                   workers=args.workers,
                                                   envs_per_worker=max(
                                                       1, args.num_envs // args.workers)),
                         critic_warmup=args.critic_warmup if args.warm_start else 0)
    summary = train(config, log_dir, resume, progress=not args.no_progress)
    print(json.dumps(summary))
    return 0

