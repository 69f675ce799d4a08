"""``python -m app train``: PPO (rsl-rl-lib's PPO, the paper's library) on :class:`VecPathEnv`.

The loop is written out here (rollout, returns, update, log, checkpoint) on rsl-rl's public
PPO API, so what is logged comes from the environment's own episode records, never from a
learner's internals. The defaults are the paper's hyper-parameters (DESIGN.md): actor and
critic MLPs 512-256-128 ELU, clip 0.2, gamma 0.99, lambda 0.95, entropy 0.001, lr 3e-4
with the KL-adaptive schedule (desired KL 0.01), 5 epochs x 4 mini-batches, 48 steps per
env. What differs, and why (policy card): 128 worlds on two CPU cores instead of 4096 on a
GPU; a fixed input normalisation instead of a running one (the running one made PPO
collapse); an asymmetric critic (privileged, noiseless inputs); a per-action initial std
and a forward-speed output bias at the start; a choice of reward (``--reward``).
"""

from __future__ import annotations

import json
import random
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from rsl_rl.algorithms import PPO
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from app.layouts import CRITIC, actor_normalisation, mirror
from app.rl.env import CAUSES, EPISODE_FIELDS, TERM_NAMES, EnvConfig, VecPathEnv
from app.rl.imitation import ImitationConfig, collect_demonstrations, fit_actor
from app.rl.policy_export import export

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class PPOConfig:
    num_steps_per_env: int = 48
    hidden_dims: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    # v_e, w_e, v_fx, v_fy, w_f: about a fifth of each limit
    init_std: tuple[float, ...] = (0.1, 0.2, 0.1, 0.1, 0.2)
    output_bias: tuple[float, ...] = (0.25, 0.0, 0.25, 0.0, 0.0)  # start: both drive forward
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
    save_interval: int = 50
    # None: rsl-rl learns the action std (it grew from 0.1 to 0.23 over 8 M steps here, so
    # the behaviour policy got noisier as tracking had to get more precise). A number: the
    # std is not learned but annealed linearly from init_std to init_std * std_final over
    # the run (its iterations or --max-minutes, whichever ends first).
    std_final: float | None = None
    # The fraction of the run by which the annealed std reaches std_final; it stays there
    # for the rest. Paper-layout runs that held the final std from three quarters on
    # completed far more validation episodes than runs annealed to the end, and tracked
    # less precisely (policies/TRAINING_LOG.md).
    std_anneal_end: float = 1.0
    # A mirror-symmetric actor (app.rl.model.MirrorSymmetric): it answers a left turn
    # exactly as the mirrored right one. Without it every paper-layout policy here failed
    # most left 0.8 m U-turns and completed every right one.
    symmetric: bool = False

    def std_at(self, progress: float) -> list[float]:
        """The scheduled action std at ``progress`` (0..1) of the run."""
        annealed = min(max(progress, 0.0) / self.std_anneal_end, 1.0)
        frac = 1.0 - annealed * (1.0 - float(self.std_final))
        return [v * frac for v in self.init_std]

    def runner_cfg(self, layout_name: str, follower_action: str = "relative") -> dict:
        """rsl-rl's configuration dictionary (actor: the layout; critic: privileged)."""
        offset, scale = actor_normalisation(layout_name, follower_action)
        model = {"class_name": "app.rl.model:ScaledMLPModel",
                 "hidden_dims": list(self.hidden_dims), "activation": self.activation}
        sym = {"mirror": mirror(layout_name, follower_action)} if self.symmetric else {}
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
            "multi_gpu": None,
            "actor": {**model, "input_offset": offset, "input_scale": scale,
                      "init_std_per_output": list(self.init_std),
                      "output_bias": list(self.output_bias), **sym,
                      "distribution_cfg": {"class_name": "GaussianDistribution",
                                           "init_std": 1.0,
                                           "learn_std": self.std_final is None}},
            "critic": {**model, "input_offset": list(CRITIC.offset),
                       "input_scale": list(CRITIC.scale)},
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
    iterations: int = 1500
    seed: int = 0
    env: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    warm_start: bool = False  # behaviour-clone the reactive teacher first (imitation.py)
    imitation: ImitationConfig = field(default_factory=ImitationConfig)
    critic_warmup: int = 0  # PPO iterations with the actor frozen; the CLI's default is 30
    # with --warm-start (no warm start: nothing to warm up)
    max_minutes: float | None = None  # stop (cleanly: checkpoint, export) after this wall time
    # torch threads for the PPO update, while the workers wait for the next rollout (the
    # rollout's own inference always uses one): more than 1 only with cores free then (not
    # beside a second run or tests, where OpenMP's spin-waiting made updates 50x slower)
    learner_threads: int = 1


class RslVecEnv(VecEnv):
    """rsl-rl's VecEnv interface over :class:`VecPathEnv` (tensors on its device: the CPU, or
    the Warp backend's). ``ended`` holds the rows (EPISODE_FIELDS, numpy) of the episodes
    that ended on the last step."""

    def __init__(self, env: VecPathEnv, time_limit: float):
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = int(time_limit / 0.02)
        self.device = env.device
        self.on_device = env.config.backend == "warp"  # the env takes and gives tensors
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long,
                                              device=self.device)
        self.cfg = {"num_envs": self.num_envs}
        self._obs = self._tensors(*env.reset())
        self.ended = np.zeros((0, len(EPISODE_FIELDS)))

    def _tensors(self, actor: np.ndarray, critic: np.ndarray) -> TensorDict:
        return TensorDict({"policy": torch.as_tensor(actor, dtype=torch.float32),
                           "critic": torch.as_tensor(critic, dtype=torch.float32)},
                          batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor):
        actions = actions.detach()
        actor, critic, rew, done, timeout, ended = self.env.step(
            actions if self.on_device else actions.cpu().numpy())
        self._obs = self._tensors(actor, critic)
        self.ended = ended.cpu().numpy() if self.on_device else ended
        self.episode_length_buf += 1
        d = torch.as_tensor(done, device=self.device)
        self.episode_length_buf[d] = 0
        extras = {"time_outs": torch.as_tensor(timeout, dtype=torch.float32)}
        return (self._obs, torch.as_tensor(rew, dtype=torch.float32), d.to(torch.long), extras)


def episode_summary(rows: np.ndarray) -> dict:
    """Means over the episodes that ended in one iteration: return, length, the share of
    each cause, and each reward term per step."""
    if not len(rows):
        return {"episodes": 0}
    col = {k: rows[:, j] for j, k in enumerate(EPISODE_FIELDS)}
    steps = np.maximum(col["length"], 1)
    out = {"episodes": len(rows), "mean_return": float(col["return"].mean()),
           "mean_episode_length": float(col["length"].mean())}
    out.update({f"rate_{c}": float(col[c].mean()) for c in CAUSES})
    out.update({f"term_{t}": float((col[f"term_{t}"] / steps).mean()) for t in TERM_NAMES})
    return out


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


def build_algorithm(venv: RslVecEnv, config: TrainConfig) -> PPO:
    with _quiet():
        return PPO.construct_algorithm(venv.get_observations(),
                                       venv, config.ppo.runner_cfg(config.env.layout,
                                                                  config.env.follower_action),
                                       venv.device)


def save_checkpoint(alg: PPO, it: int, file: Path, config: TrainConfig,
                    std_progress: float = 0.0) -> None:
    """``std_progress``: how far the std schedule had got (0..1), for a resume to go on."""
    torch.save({**alg.save(), "iter": it, "config": config_dict(config),
                "std_progress": std_progress}, file)


def rollout(alg: PPO, venv: RslVecEnv, obs: TensorDict, steps: int
            ) -> tuple[TensorDict, np.ndarray]:
    """Collect ``steps`` transitions per env into PPO's storage and compute the returns;
    gives the last observation and the records of the episodes that ended."""
    ended = []
    with torch.inference_mode():
        for _ in range(steps):
            actions = alg.act(obs)
            obs, rewards, dones, extras = venv.step(actions)
            alg.process_env_step(obs, rewards, dones, extras)
            ended.append(venv.ended)
        alg.compute_returns(obs)
    return obs, np.concatenate(ended)


class RunLog:
    """curve.jsonl, TensorBoard and the progress bar of one training run."""

    def __init__(self, log_dir: Path, iterations: int, progress: bool):
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        self.file = log_dir / "curve.jsonl"
        self.writer = SummaryWriter(str(log_dir))
        self.bar = tqdm(total=iterations, desc="train", file=sys.stderr, disable=not progress)

    def add(self, row: dict) -> None:
        with open(self.file, "a") as f:
            f.write(json.dumps(row) + "\n")
        it = row["iteration"]
        for k, v in row.items():
            if isinstance(v, float | int) and k != "iteration":
                self.writer.add_scalar(k, v, it)
        for j, v in enumerate(row["action_std"]):
            self.writer.add_scalar(f"action_std/{j}", v, it)
        self.bar.set_postfix(ret=f"{row.get('mean_return', float('nan')):.1f}",
                             ok=f"{row.get('rate_success', float('nan')):.2f}")
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()
        self.writer.close()


def _start(alg: PPO, config: TrainConfig, log_dir: Path, resume: Path | None
           ) -> tuple[int, float]:
    """Load a checkpoint or warm-start, or neither. Gives the next iteration and how far
    the std schedule had got: a resumed run goes on from there, it does not restart it."""
    if resume is not None:
        loaded = torch.load(str(resume), weights_only=False, map_location="cpu")
        alg.load(loaded, None, True)
        if "std_progress" in loaded:
            return int(loaded["iter"]) + 1, float(loaded["std_progress"])
        return int(loaded["iter"]) + 1, progress_of_std(config.ppo, alg)
    if config.warm_start:
        _warm_start(alg, config, log_dir)
    return 0, 0.0


def progress_of_std(ppo: PPOConfig, alg: PPO) -> float:
    """The schedule progress (0..1) that gives the actor's current std: read from a
    checkpoint saved before checkpoints recorded it."""
    if ppo.std_final is None or ppo.std_final >= 1.0:
        return 0.0
    std = alg.actor.distribution.std_param.detach().reshape(-1, len(ppo.init_std))[0]
    frac = float((std / torch.as_tensor(ppo.init_std)).mean())
    return min(max((1.0 - frac) / (1.0 - ppo.std_final), 0.0), 1.0) * ppo.std_anneal_end


def resume_mismatch(resume: Path, config: TrainConfig) -> str | None:
    """Why ``resume`` cannot continue as ``config`` (a different network), or None."""
    try:
        saved = torch.load(str(resume), weights_only=False, map_location="cpu")["config"]
    except Exception as exc:  # noqa: BLE001 - any unreadable file is reported the same way
        return f"{resume} is not a training checkpoint ({type(exc).__name__})"
    for part, key, default in (("env", "layout", None), ("env", "follower_action", "relative"),
                               ("env", "yaw_rate", "absolute"),
                               ("env", "side_motion", "heading"), ("env", "side_start", "guess"),
                               ("ppo", "symmetric", False),
                               ("ppo", "hidden_dims", (512, 256, 128))):
        was = saved.get(part, {}).get(key, default)
        now = getattr(getattr(config, part), key)
        if isinstance(was, list):
            was, now = tuple(was), tuple(now)
        if was is not None and was != now:
            return f"{resume} was trained with {key} = {was!r}, this run has {now!r}"
    return None


def train(config: TrainConfig, log_dir: Path, resume: Path | None = None,
          progress: bool = True) -> dict:
    """Train; returns the run's summary. Ctrl+C or SIGTERM (``KeyboardInterrupt``) ends the
    run like ``max_minutes`` does, after closing the workers: the last finished iteration is
    saved as ``final.pt`` and exported, and the summary's ``stopped`` says why it ended."""
    seed_everything(config.seed)
    # One thread: the update is small, and with more torch threads than free cores (the
    # workers, a second run, tests) OpenMP's spin-waiting made updates 50x slower here.
    torch.set_num_threads(1)
    log_dir.mkdir(parents=True, exist_ok=True)
    (log_dir / "config.json").write_text(json.dumps(config_dict(config), indent=1))
    env = VecPathEnv(config.env)
    start = time.time()
    try:
        venv = RslVecEnv(env, config.env.time_limit)
        alg = build_algorithm(venv, config)
        start_it, std_progress = _start(alg, config, log_dir, resume)
        log = RunLog(log_dir, config.iterations, progress)
        try:
            last_it, stopped, std_progress = _iterate(alg, venv, config, log, log_dir,
                                                      start_it, start, resume, std_progress)
        finally:
            log.close()
    finally:
        env.close()
    final = None
    if last_it >= start_it:  # an interrupted run keeps what it learned
        final = log_dir / "final.pt"
        save_checkpoint(alg, last_it, final, config, std_progress)
        export(alg, log_dir, config.env.layout, config.env.follower_action,
               config.env.yaw_rate, config.env.side_motion, config.env.side_start)
    steps_per_it = config.ppo.num_steps_per_env * config.env.num_envs
    wall, done_its = time.time() - start, last_it - start_it + 1
    summary = {"iterations": done_its, "last_iteration": last_it,
               "env_steps": (last_it + 1) * steps_per_it, "wall_s": wall,
               "env_steps_per_s": done_its * steps_per_it / wall, "stopped": stopped,
               "checkpoint": str(final) if final else None}
    (log_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def _iterate(alg: PPO, venv: RslVecEnv, config: TrainConfig, log: RunLog, log_dir: Path,
             start_it: int, start: float, resume: Path | None, std_progress: float
             ) -> tuple[int, str, float]:
    """The PPO iterations; returns the last finished one, why the loop ended
    (``iterations``, ``max_minutes`` or ``interrupted: ...``) and the std schedule's
    progress. ``std_progress``: the progress it starts from (a resumed run's), the rest
    of the schedule spread over this run's iterations and minutes."""
    steps_per_it = config.ppo.num_steps_per_env * config.env.num_envs
    obs, last_it, progress = venv.get_observations(), start_it - 1, std_progress
    warmup = config.critic_warmup if resume is None and config.warm_start else 0
    try:
        for it in range(start_it, start_it + config.iterations):
            frozen = it - start_it < warmup  # the critic learns the warm start's values first
            if config.ppo.std_final is not None:
                progress = std_progress + (1.0 - std_progress) * run_progress(
                    config, it - start_it, time.time() - start)
                set_action_std(alg, config.ppo.std_at(progress))
            for p in alg.actor.parameters():
                p.requires_grad_(not frozen)
            t0 = time.time()
            obs, ended = rollout(alg, venv, obs, config.ppo.num_steps_per_env)
            t1 = time.time()
            # The std that collected these samples (a scheduled std is reset every
            # iteration, but the update still moves it a little).
            std = alg.get_policy().output_std.detach().reshape(-1, 5).mean(0)
            torch.set_num_threads(config.learner_threads)
            losses = alg.update()
            torch.set_num_threads(1)
            if frozen:
                alg.learning_rate = config.ppo.learning_rate  # the KL schedule ran idle
            # Finished once updated: a signal while it is logged or saved keeps it (its
            # curve line may already be written, and final.pt must then hold it too).
            last_it = it
            log.add({"iteration": it, "env_steps": (it + 1) * steps_per_it,
                     "wall_s": time.time() - start, "collect_s": t1 - t0,
                     "learn_s": time.time() - t1, "learning_rate": float(alg.learning_rate),
                     "action_std": [round(float(v), 4) for v in std],
                     **{f"loss_{k}": float(v) for k, v in losses.items()},
                     **episode_summary(ended)})
            if (it + 1) % config.ppo.save_interval == 0:
                save_checkpoint(alg, it, log_dir / f"model_{it}.pt", config, progress)
                export(alg, log_dir / f"export_{it}", config.env.layout,
                       config.env.follower_action, config.env.yaw_rate,
                       config.env.side_motion, config.env.side_start)
            if config.max_minutes and time.time() - start > 60 * config.max_minutes:
                return last_it, "max_minutes", progress
    except KeyboardInterrupt as exc:
        # An update cut short leaves valid weights; the iteration's log line is missing.
        return last_it, f"interrupted: {exc or 'Ctrl+C'}", progress
    return last_it, "iterations", progress


def run_progress(config: TrainConfig, done_iterations: int, wall_s: float) -> float:
    """How far through the run (0..1): iterations or wall time, whichever is further."""
    p = done_iterations / max(1, config.iterations)
    if config.max_minutes:
        p = max(p, wall_s / (60.0 * config.max_minutes))
    return min(p, 1.0)


def set_action_std(alg: PPO, std: list[float]) -> None:
    """Set the actor's (not learned) exploration std."""
    with torch.no_grad():
        alg.actor.distribution.std_param.copy_(torch.as_tensor(std))


def _warm_start(alg: PPO, config: TrainConfig, log_dir: Path) -> None:
    t0 = time.time()
    obs, act = collect_demonstrations(config.env, config.imitation)
    mse = fit_actor(alg.actor, obs, act, config.imitation)
    info = {"samples": len(obs), "mse": mse, "wall_s": time.time() - t0}
    (log_dir / "imitation.json").write_text(json.dumps(info, indent=1))
    print(f"warm start: {len(obs)} demonstrations, mse {mse:.5f}, {info['wall_s']:.0f} s",
          file=sys.stderr)


class _quiet:
    """Silence rsl-rl's model printouts."""

    def __enter__(self):
        import contextlib
        import io

        self._cm = contextlib.redirect_stdout(io.StringIO())
        return self._cm.__enter__()

    def __exit__(self, *exc):
        return self._cm.__exit__(*exc)


def config_dict(config: TrainConfig) -> dict:
    d = asdict(config)
    d["env"].pop("paths", None)
    d["env"]["paths"] = [name for name, _ in config.env.paths]
    return d
