"""Benchmarks: ``python -m app bench [--json]``.

Physics: the simulation API's physics steps per second in the full scene with both robots
driving, against plain ``mujoco.mj_step`` on the same compiled model and state, interleaved
and best-of-N so that both see the same machine.
"""

from __future__ import annotations

import math
import time

import mujoco

from app.sim.world import DECIMATION, SimConfig, World


def _driving_command(i: int) -> list[float]:
    w = 0.3 * math.sin(0.02 * i)
    return [0.4, w, 0.4, 0.0, w]


def physics_bench(seconds: float = 4.0, repeats: int = 5) -> dict:
    world = World(SimConfig())
    for i in range(25):
        world.step(_driving_command(i))
    m, d = world.model, world.data
    raw_data = mujoco.MjData(m)
    n_ctrl = max(10, int(seconds / repeats / 0.02 / 4))
    best_api = best_raw = math.inf
    i = 0
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n_ctrl):
            world.step(_driving_command(i))
            i += 1
        best_api = min(best_api, (time.perf_counter() - t) / (n_ctrl * DECIMATION))
        # Raw: the same model from the world's current state and controls.
        mujoco.mj_copyData(raw_data, m, d)
        t = time.perf_counter()
        for _ in range(n_ctrl * DECIMATION):
            mujoco.mj_step(m, raw_data)
        best_raw = min(best_raw, (time.perf_counter() - t) / (n_ctrl * DECIMATION))
    api, raw = 1.0 / best_api, 1.0 / best_raw
    return {
        "physics_steps_per_s": round(api, 1),
        "raw_mj_step_per_s": round(raw, 1),
        "ratio": round(api / raw, 3),
        "realtime_factor": round(api * m.opt.timestep, 1),
        "control_steps_per_s": round(api / DECIMATION, 1),
        "timestep": m.opt.timestep,
        "mujoco": mujoco.__version__,
    }
