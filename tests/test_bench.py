"""The benchmarks' CPU-steal reading (a virtual machine's host taking its CPUs), and the
training bench's turns of env and raw physics."""

from __future__ import annotations

from app.bench import cpu_times, steal_share

STAT = """cpu  100 5 50 800 10 0 5 30 0 0
cpu0 50 2 25 400 5 0 2 15 0 0
intr 12345
"""


def test_cpu_times_reads_the_steal_column_of_the_machine_line():
    stolen, total = cpu_times(STAT)
    assert stolen == 30 and total == 100 + 5 + 50 + 800 + 10 + 0 + 5 + 30
    assert cpu_times("intr 1\n") is None


def test_steal_share_is_the_stolen_part_of_the_time_between_two_readings():
    before = cpu_times(STAT)
    after = cpu_times("cpu  160 5 60 830 10 0 5 90 0 0\n")
    assert steal_share(before, after) == round(60 / (60 + 10 + 30 + 60), 3)
    assert steal_share(before, before) is None and steal_share(None, after) is None
    live = cpu_times()  # this machine's own /proc/stat (Linux)
    assert live is not None and 0 <= live[0] <= live[1]


def test_the_training_bench_measures_env_and_raw_physics_in_turns():
    """Each turn's ratio is its env rate over its own raw rate, and the overall ratio is the
    env's steps over the raw rate of all turns together (what the figures are is for
    `python -m app bench --train` to say on an idle machine, not for a test)."""
    from app.rl.bench import train_bench
    from app.sim.world import DECIMATION

    r = train_bench(seconds=1.0, num_envs=4, workers=1, slices=3)
    assert len(r["ratio_two_core_slices"]) == len(r["raw_mj_step_per_s_slices"]) == 3
    assert all(x > 0 for x in r["ratio_two_core_slices"] + r["raw_mj_step_per_s_slices"])
    assert min(r["raw_mj_step_per_s_slices"]) <= r["raw_mj_step_per_s"] <= \
        max(r["raw_mj_step_per_s_slices"])
    limit = r["raw_mj_step_per_s"] / DECIMATION
    assert abs(r["ratio_two_core"] - r["train_env_steps_per_s"] / (2 * limit)) < 2e-3
    assert r["ratio_two_core_median"] == sorted(r["ratio_two_core_slices"])[1]
