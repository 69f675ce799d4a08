"""Benchmarks: ``python -m app bench [--json]``.

Physics: the simulation API's physics steps per second in the full scene with both robots
driving, against plain ``mujoco.mj_step`` on the same compiled model and state, interleaved
and best-of-N so that both see the same machine.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import mujoco

from app.sim.world import DECIMATION, SimConfig, World


def cpu_times(stat_text: str | None = None) -> tuple[float, float] | None:
    """(stolen, total) CPU jiffies of the whole machine from Linux's ``/proc/stat`` (or the
    given text of it); None where there is none. On a virtual machine ``steal`` is the time
    the host gave this machine's CPUs to someone else: a wall-clock benchmark run while it
    is high measures the neighbours, so the benchmarks report its share (``cpu_steal``)."""
    if stat_text is None:
        try:
            stat_text = Path("/proc/stat").read_text()
        except OSError:
            return None
    for line in stat_text.splitlines():
        fields = line.split()
        if fields and fields[0] == "cpu" and len(fields) >= 9:
            jiffies = [float(v) for v in fields[1:9]]  # user .. steal (guest is in user)
            return jiffies[7], sum(jiffies)
    return None


def steal_share(before: tuple[float, float] | None, after: tuple[float, float] | None
                ) -> float | None:
    """The share of CPU time stolen by the host between two :func:`cpu_times` readings."""
    if before is None or after is None or after[1] <= before[1]:
        return None
    return round((after[0] - before[0]) / (after[1] - before[1]), 3)


def _driving_command(i: int) -> list[float]:
    w = 0.3 * math.sin(0.02 * i)
    return [0.4, w, 0.4, 0.0, w]


def driving_world() -> World:
    """The benchmarks' world: the pair driving a gentle weave for half a second."""
    world = World(SimConfig())
    for i in range(25):
        world.step(_driving_command(i))
    return world


def raw_steps(world: World, scratch: mujoco.MjData, seconds: float, burst: int = 40
              ) -> tuple[int, float]:
    """``mj_step`` of the world's model alone, from its current state and controls, for
    about ``seconds``: (steps, wall seconds). The state is restored every ``burst`` steps
    (10 control periods, as :func:`physics_bench` steps): held for longer, the controls
    without the firmware let the pair fall over, a different (and cheaper) simulation."""
    m = world.model
    n, t0 = 0, time.perf_counter()
    copy = 0.0
    while (wall := time.perf_counter() - t0 - copy) < seconds:
        c0 = time.perf_counter()
        mujoco.mj_copyData(scratch, m, world.data)
        copy += time.perf_counter() - c0
        for _ in range(burst):
            mujoco.mj_step(m, scratch)
        n += burst
    return n, wall


def physics_bench(seconds: float = 4.0, repeats: int = 5) -> dict:
    world = driving_world()
    m, d = world.model, world.data
    raw_data = mujoco.MjData(m)
    n_ctrl = max(10, int(seconds / repeats / 0.02 / 4))
    best_api = best_raw = math.inf
    i, stolen0 = 0, cpu_times()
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
    steal = steal_share(stolen0, cpu_times())
    return {
        "physics_steps_per_s": round(api, 1),
        "raw_mj_step_per_s": round(raw, 1),
        "ratio": round(api / raw, 3),
        "realtime_factor": round(api * m.opt.timestep, 1),
        "control_steps_per_s": round(api / DECIMATION, 1),
        "timestep": m.opt.timestep,
        "mujoco": mujoco.__version__,
        "cpu_steal": steal,
    }
