"""``python -m app bench --train``: training env steps per second next to the physics limit.

The limit is the raw ``mj_step`` rate of the same model (one core) divided by the physics
steps per control period; the training env runs one worker process per core, so its ratio
to the one-core limit can exceed one (``ratio_per_core`` divides by the workers).
``two_core_limit`` is twice the one-core limit (this machine's two cores all on physics) and
``ratio_two_core`` the env's share of it (issue 14 asks for 0.8); ``worker_busy`` is the
fraction of the timed wall clock each worker spent inside ``WorldBatch.step`` (the rest is
waiting for the slower worker, the doorbell and the main process).
``cpu_us_per_env_step`` is the CPU time of the workers and the main process per env step,
and ``cpu_bound_ratio_two_core`` the ratio that rate would give on two otherwise idle cores
with no waiting: a figure that other jobs on the machine disturb far less than the wall
clock (they still slow the caches). ``cpu_steal`` is the share of the machine's CPU time
the host (a virtual machine's) gave to others during the timed run: well above a few
percent, the wall-clock figures measure the neighbours, and the physics limit (best of
five short runs) is then measured in the luckier moments than the env (one long run).
"""

from __future__ import annotations

import os
import time

import numpy as np

from app.bench import cpu_times, physics_bench, steal_share
from app.rl.env import EnvConfig, VecPathEnv
from app.sim.world import DECIMATION


def train_bench(seconds: float = 10.0, num_envs: int = 128, workers: int = 2,
                backend: str = "mujoco") -> dict:
    physics = physics_bench(seconds=min(seconds, 4.0))
    env = VecPathEnv(EnvConfig(num_envs=num_envs, num_workers=workers, backend=backend))
    try:
        env.reset()
        rng = np.random.default_rng(0)
        base = np.array([0.4, 0.0, 0.4, 0.0, 0.0])
        for _ in range(5):  # warm up
            env.step(base + rng.normal(0, 0.05, (num_envs, 5)))
        busy0, cpu0 = env.busy_seconds(), env.cpu_seconds()
        main0, stolen0 = time.process_time(), cpu_times()
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            env.step(base + rng.normal(0, 0.05, (num_envs, 5)))
            steps += num_envs
        wall = time.perf_counter() - t0
        steal = steal_share(stolen0, cpu_times())
        rate = steps / wall
        busy = None if busy0 is None else ((env.busy_seconds() - busy0) / wall).round(3)
        cpu = time.process_time() - main0
        if cpu0 is not None:
            cpu += float((env.cpu_seconds() - cpu0).sum())
    finally:
        env.close()
    limit = physics["raw_mj_step_per_s"] / DECIMATION
    return {
        "train_env_steps_per_s": round(rate, 1),
        "physics_limit_env_steps_per_s": round(limit, 1),
        "ratio": round(rate / limit, 3),
        "ratio_per_core": round(rate / limit / workers, 3),
        "two_core_limit": round(2 * limit, 1),
        "ratio_two_core": round(rate / (2 * limit), 3),
        "worker_busy": None if busy is None else busy.tolist(),
        "cpu_us_per_env_step": round(cpu / steps * 1e6, 1),
        "cpu_bound_ratio_two_core": round(2 / (cpu / steps) / (2 * limit), 3),
        "backend": backend,
        "num_envs": num_envs,
        "workers": workers,
        "cpu_count": os.cpu_count(),
        "raw_mj_step_per_s": physics["raw_mj_step_per_s"],
        "cpu_steal": steal,
    }
