"""A warm start for PPO: behaviour cloning of a feedback teacher, with noise injection.

PPO from scratch at the paper's settings needs about 98 M samples (the paper's GPU run); two
CPU cores give about 10 M in the time budget, and our from-scratch run plateaued (see the
policy card). So the actor is first fitted to a teacher's actions on states from the
randomised training env, where the executed action carries extra noise (DART-style noise
injection widens the states it sees), and PPO with the paper's reward then fine-tunes it.

The teacher is :class:`app.control.reactive.ReactiveController`, which reads only the
paper's 17 observations and the signed cross-track error (noiseless, from the critic's
inputs), so its actions are nearly a function the network can represent (the path-reading
baseline is not: cloned, it drifts off curves it cannot see coming). Optional: the shipped
policy is trained by PPO from scratch (policy card).
"""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from app.control.base import ControlInput
from app.control.reactive import ReactiveController
from app.rl.env import EnvConfig, WorldBatch
from app.task import ACTION_LIMITS, OBS_DIM


@dataclass
class ImitationConfig:
    steps: int = 1000  # control steps per worker
    envs_per_worker: int = 64
    workers: int = 2
    extra_action_noise: float = 0.05  # on top of the env's own action noise
    epochs: int = 8
    batch_size: int = 512
    learning_rate: float = 1e-3
    seed: int = 0


def _collect(config: EnvConfig, env_ids, steps: int, extra_noise: float, seed: int):
    batch = WorldBatch(config, np.asarray(env_ids))
    rng = np.random.default_rng(seed)
    obs, critic = batch.reset_all()
    teachers = [ReactiveController() for _ in range(batch.n)]
    xs, ys = [], []
    for _ in range(steps):
        labels = np.stack([
            teachers[i].act(ControlInput(batch.times[i], batch.poses[i], critic[i, :OBS_DIM],
                                         batch.path_objs[batch.path_of[i]],
                                         critic[i, OBS_DIM:]))
            for i in range(batch.n)])
        xs.append(obs.astype(np.float32))
        ys.append(labels.astype(np.float32))
        executed = np.clip(labels + rng.normal(0.0, extra_noise, labels.shape),
                           -ACTION_LIMITS, ACTION_LIMITS)
        obs, critic, _, done, _, _ = batch.step(executed)
        for i in np.flatnonzero(done):
            teachers[i].reset()
    return np.concatenate(xs), np.concatenate(ys)


def collect_demonstrations(env: EnvConfig, cfg: ImitationConfig) -> tuple[np.ndarray, np.ndarray]:
    ctx = mp.get_context("spawn")
    jobs = [(env, np.arange(w * cfg.envs_per_worker, (w + 1) * cfg.envs_per_worker), cfg.steps,
             cfg.extra_action_noise, cfg.seed + w) for w in range(cfg.workers)]
    # An executor, not a Pool: a Pool waits for ever on the task of a worker that died; this
    # raises BrokenProcessPool at once.
    with ProcessPoolExecutor(cfg.workers, mp_context=ctx) as pool:
        parts = list(pool.map(_collect, *zip(*jobs, strict=True)))
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def fit_actor(actor, obs: np.ndarray, actions: np.ndarray, cfg: ImitationConfig) -> float:
    """Fit the actor (ScaledMLPModel: fixed input scaling + MLP) to (obs, action) pairs by
    MSE on the mean action; returns the final mean squared error."""
    import torch

    torch.manual_seed(cfg.seed)
    x = torch.as_tensor(obs, dtype=torch.float32)
    y = torch.as_tensor(actions, dtype=torch.float32)
    norm = actor.obs_normalizer
    opt = torch.optim.Adam(actor.mlp.parameters(), lr=cfg.learning_rate)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.epochs)
    n = len(x)
    loss = torch.tensor(0.0)
    for _ in range(cfg.epochs):
        perm = torch.randperm(n)
        for k in range(0, n, cfg.batch_size):
            idx = perm[k:k + cfg.batch_size]
            with torch.no_grad():
                xn = norm(x[idx])
            pred = actor.mlp(xn)[:, : y.shape[1]]
            loss = torch.nn.functional.mse_loss(pred, y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
        sched.step()
    with torch.no_grad():
        xn = norm(x)
        return float(torch.nn.functional.mse_loss(actor.mlp(xn)[:, : y.shape[1]], y))
