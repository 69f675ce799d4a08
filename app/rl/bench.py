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
percent, the wall-clock figures measure the neighbours. The limit's raw rate is measured in
turns with the env (``train_bench``), and ``ratio_two_core_slices`` gives each turn's ratio.
"""

from __future__ import annotations

import os
import statistics
import time

import mujoco
import numpy as np

from app.bench import cpu_times, driving_world, raw_steps, steal_share
from app.rl.env import EnvConfig, VecPathEnv
from app.sim.world import DECIMATION


def train_bench(seconds: float = 10.0, num_envs: int = 128, workers: int = 2,
                backend: str = "mujoco", slices: int = 5) -> dict:
    """The env's steps and the raw ``mj_step`` rate measured in turns (``slices`` of each,
    the env's ``seconds / slices`` long, the raw one 40% of that, in the main process
    while the workers sleep), so both see the same core speed: on this virtual machine it
    moved by half between runs a minute apart, and a limit measured before the env ran
    (best of five short runs) put the ratio anywhere in 0.57-0.85 for the same code."""
    world = driving_world()
    scratch = mujoco.MjData(world.model)
    env = VecPathEnv(EnvConfig(num_envs=num_envs, num_workers=workers, backend=backend))
    env_steps = env_wall = cpu = raw_n = raw_wall = 0.0
    ratios, raw_rates = [], []
    try:
        env.reset()
        rng = np.random.default_rng(0)
        base = np.array([0.4, 0.0, 0.4, 0.0, 0.0])
        for _ in range(5):  # warm up
            env.step(base + rng.normal(0, 0.05, (num_envs, 5)))
        busy0, cpu0 = env.busy_seconds(), env.cpu_seconds()
        stolen0 = cpu_times()
        for _ in range(slices):
            n, w = raw_steps(world, scratch, 0.4 * seconds / slices)
            raw_n, raw_wall = raw_n + n, raw_wall + w
            main0, steps, t0 = time.process_time(), 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds / slices:
                env.step(base + rng.normal(0, 0.05, (num_envs, 5)))
                steps += num_envs
            wall = time.perf_counter() - t0
            cpu += time.process_time() - main0
            env_steps, env_wall = env_steps + steps, env_wall + wall
            raw_rates.append(n / w)
            ratios.append(steps / wall / (2 * n / w / DECIMATION))
        steal = steal_share(stolen0, cpu_times())
        busy = None if busy0 is None else ((env.busy_seconds() - busy0) / env_wall).round(3)
        if cpu0 is not None:
            cpu += float((env.cpu_seconds() - cpu0).sum())
    finally:
        env.close()
    rate, raw = env_steps / env_wall, raw_n / raw_wall
    limit = raw / DECIMATION
    return {
        "train_env_steps_per_s": round(rate, 1),
        "physics_limit_env_steps_per_s": round(limit, 1),
        "ratio": round(rate / limit, 3),
        "ratio_per_core": round(rate / limit / workers, 3),
        "two_core_limit": round(2 * limit, 1),
        "ratio_two_core": round(rate / (2 * limit), 3),
        "ratio_two_core_slices": [round(r, 3) for r in ratios],
        "ratio_two_core_median": round(statistics.median(ratios), 3),
        "worker_busy": None if busy is None else busy.tolist(),
        "cpu_us_per_env_step": round(cpu / env_steps * 1e6, 1),
        "cpu_bound_ratio_two_core": round(2 / (cpu / env_steps) / (2 * limit), 3),
        "backend": backend,
        "num_envs": num_envs,
        "workers": workers,
        "cpu_count": os.cpu_count(),
        "raw_mj_step_per_s": round(raw, 1),
        "raw_mj_step_per_s_slices": [round(r, 1) for r in raw_rates],
        "cpu_steal": steal,
    }
