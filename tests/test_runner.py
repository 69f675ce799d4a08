"""The physics runner of the browser app (app/ui/runner.py) and the teleop controller
(app/ui/teleop.py), on clocks the tests move: pacing, run controls, deadline accounting,
commands from other threads, disturbances, and the manual drive's timeout and ramps."""

from __future__ import annotations

import math
import threading
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from app import geometry
from app.episode import Episode, sim_config_for
from app.paths import TrackedPath, straight
from app.sim.world import World
from app.task import TaskConfig
from app.ui.runner import RunnerError
from app.ui.teleop import TeleopConfig, TeleopController
from tests.support import FakeClock, advance_runner, caught_up, wait_for


# ------------------------------------------------------------------------------- runner
def _idle_passes(runner, n: int = 2) -> None:
    """Round trips through the physics thread's loop: after them, anything the runner was
    going to do by the current clock time is done."""
    for _ in range(n):
        runner.call(lambda r: None)


def test_runner_steps_by_its_clock_and_obeys_run_controls(clocked_runner):
    runner, clock = clocked_runner
    dt = 0.02
    assert runner.submit(lambda r: threading.current_thread().name).result(5) == "physics"
    runner.set_mode("baseline").result(5)
    runner.play().result(5)
    # Period 0 is released at Play; then one period per 20 ms of clock time at 1x.
    advance_runner(runner, clock, 1.01)
    _idle_passes(runner)
    snap = runner.snapshot
    assert snap.running and snap.mode == "baseline"
    assert snap.steps == 51 and snap.time == pytest.approx(51 * dt)
    assert snap.progress > 0.1
    # Paused: the clock moves on, the simulation does not.
    runner.pause().result(5)
    frozen = runner.snapshot
    advance_runner(runner, clock, 1.0)
    _idle_passes(runner)
    assert runner.snapshot.time == frozen.time and not runner.snapshot.running
    assert runner.snapshot.steps == frozen.steps
    runner.step_once().result(5)
    assert runner.snapshot.time == pytest.approx(frozen.time + dt)
    assert runner.snapshot.steps == frozen.steps + 1
    runner.play().result(5)
    with pytest.raises(RunnerError, match="pause before stepping"):
        runner.step_once().result(5)
    runner.pause().result(5)
    # Speed is clamped to 0.25x-4x; a non-number is refused.
    runner.set_speed(100).result(5)
    assert runner.snapshot.speed == 4.0
    runner.set_speed(0.0).result(5)
    assert runner.snapshot.speed == 0.25
    with pytest.raises(RunnerError):
        runner.set_speed(float("nan"))
    for speed, seconds, periods in ((2.0, 0.505, 51), (0.25, 1.01, 13), (4.0, 0.2525, 51)):
        runner.set_speed(speed).result(5)
        before = runner.snapshot
        runner.play().result(5)  # after a pause: paced from now, no burst of missed periods
        advance_runner(runner, clock, seconds)
        _idle_passes(runner)
        runner.pause().result(5)
        snap = runner.snapshot
        assert snap.steps - before.steps == periods, speed
        assert snap.time - before.time == pytest.approx(periods * dt), speed
        # sim time per clock time is the speed (to within one period)
        assert abs((snap.time - before.time) - speed * seconds) <= dt
    # A stall (a debugger, a suspended laptop) resynchronises instead of bursting.
    runner.set_speed(1.0).result(5)
    runner.play().result(5)
    advance_runner(runner, clock, 0.01)
    before = runner.snapshot.steps
    clock.advance(10.0)
    wait_for(lambda: caught_up(runner), what="the runner to catch up after the stall")
    _idle_passes(runner)
    assert 1 <= runner.snapshot.steps - before <= 2
    runner.pause().result(5)
    runner.reset().result(5)
    snap = runner.snapshot
    assert snap.time == 0.0 and snap.metrics["samples"] == 0
    assert len(runner.history()) == 0
    assert runner.stats_dict()["steps"] > 51


def test_a_run_just_played_is_not_caught_up_until_period_zero_is_stepped(clocked_runner):
    """Between Play and the loop's release of period 0 the runner is behind its clock: a
    test that moved the clock on then (CI did, once) would lose that time silently."""
    runner, clock = clocked_runner
    runner.set_mode("baseline").result(5)
    # Hold the physics thread before and after the play, all three in one drain of its
    # queue, so the loop cannot step between the play and the check.
    queued, go = threading.Event(), threading.Event()
    before = runner.submit(lambda r: queued.wait(30))
    played = runner.play()
    after = runner.submit(lambda r: go.wait(30))
    queued.set()
    wait_for(lambda: runner.snapshot.running, what="the play")
    assert runner.next_period_at == clock() and not caught_up(runner)
    go.set()
    for fut in (before, played, after):
        fut.result(5)
    wait_for(lambda: caught_up(runner), what="period 0")
    assert runner.snapshot.steps == 1
    advance_runner(runner, clock, 0.1)
    _idle_passes(runner)
    assert runner.snapshot.steps == 6


def test_runner_counts_missed_deadlines_in_clock_time(clocked_runner):
    """The deadline accounting the UI bench reports: a period finished after the release of
    the next one counts as missed, and how late it was is kept."""
    runner, clock = clocked_runner
    cost = [0.0]
    real_step = runner._step

    def step_that_takes_clock_time() -> None:
        real_step()
        clock.advance(cost[0])

    runner._step = step_that_takes_clock_time
    runner.set_mode("baseline").result(5)
    # Steps that take half a period, released on time: none missed.
    cost[0] = 0.01
    runner.reset_stats()
    runner.play().result(5)
    for _ in range(20):
        wait_for(lambda: caught_up(runner), what="a step")
        clock.t = runner.next_period_at + 0.001
    wait_for(lambda: caught_up(runner), what="a step")
    runner.pause().result(5)
    stats = runner.stats_dict()
    assert stats["steps"] == 21 and stats["missed"] == 0
    assert stats["missed_deadline_fraction"] == 0.0 and stats["max_lateness_ms"] == 0.0
    # Steps that take 35 ms at 20 ms periods: every one is late, by 15 ms more each time,
    # until the runner is over 0.25 s behind and starts afresh (at most 255 ms late).
    cost[0] = 0.035
    runner.reset_stats()
    runner.play().result(5)
    wait_for(lambda: runner.stats.steps >= 60, what="60 slow steps")
    runner.pause().result(5)
    stats = runner.stats_dict()
    assert stats["missed"] == stats["steps"] >= 60
    assert stats["missed_deadline_fraction"] == 1.0
    assert stats["max_lateness_ms"] == pytest.approx(255.0, abs=1e-6)
    assert stats["wall_s"] == pytest.approx(clock.t - runner.stats._wall0)


def test_snapshot_is_a_copy(runner):
    runner.set_mode("baseline").result(5)
    snap = runner.snapshot
    pos = snap.payload_pos.copy()
    runner.play().result(5)
    wait_for(lambda: runner.snapshot.time > 0.3)
    assert np.array_equal(snap.payload_pos, pos)
    assert runner.snapshot.payload_pos[0] > pos[0]
    assert snap.qpos.shape == (runner.world.model.nq,)


def test_a_dropped_payload_pauses_and_says_why(runner):
    runner.set_mode("baseline").result(5)

    def knock_off(r):
        m, d = r.world.model, r.world.data
        a = m.jnt_qposadr[m.joint("payload").id]
        d.qpos[a:a + 3] = [d.qpos[a], d.qpos[a + 1] + 1.5, 0.1]
        mujoco.mj_forward(m, d)

    runner.call(knock_off)
    runner.play().result(5)
    wait_for(lambda: not runner.snapshot.running, what="the run to pause")
    snap = runner.snapshot
    assert snap.pause_reason.startswith("Payload dropped")
    assert snap.dropped and snap.drops == 1
    with pytest.raises(RunnerError, match="Reset"):
        runner.play().result(5)
    runner.reset().result(5)
    assert not runner.snapshot.dropped
    runner.play().result(5)
    assert runner.snapshot.running


def test_policy_and_external_modes_say_why_they_are_unavailable(runner):
    snap = runner.snapshot
    assert "no policy file" in snap.policy_error and "\n" not in snap.policy_error
    assert snap.mode == "baseline"
    with pytest.raises(RunnerError, match="Policy unavailable"):
        runner.set_mode("policy").result(5)
    with pytest.raises(RunnerError, match="needs the ROS bridge"):
        runner.set_mode("external").result(5)
    with pytest.raises(RunnerError):
        runner.set_mode("warp").result(5)
    assert runner.snapshot.mode == "baseline"


def test_disturbances_reach_mujoco(runner):
    w = runner.world
    runner.set_ground_friction(0.3).result(5)
    runner.set_payload_friction(0.45).result(5)
    assert w.model.geom_friction[w.model.geom("ground").id, 0] == pytest.approx(0.3)
    assert w.model.geom_friction[w.model.geom("payload").id, 0] == pytest.approx(0.45)
    bid = runner.add_bump_ahead(1.0, 0.02).result(5)
    b = w.bumps[bid]
    assert b.height == pytest.approx(0.02)
    assert b.x == pytest.approx(runner.snapshot.progress + 1.0 + 0.0, abs=0.05)
    runner.set_payload("S2").result(5)
    assert np.allclose(w.model.geom_size[w.model.geom("payload").id], [0.5, 0.04, 0.1])
    runner.set_payload(None, size=(1.2, 0.1, 0.05), mass=1.3).result(5)
    assert runner.snapshot.payload_name == "custom"
    assert w.model.body_mass[w.model.body("payload").id] == pytest.approx(1.3)
    runner.set_leg_height("mid", "follower").result(5)
    assert runner.snapshot.leg_targets == (pytest.approx(0.27), pytest.approx(0.14))
    runner.set_noise(True).result(5)
    assert runner.episode.task.config.obs_noise == pytest.approx(0.05)
    runner.push_start("payload", runner.snapshot.payload_pos).result(5)
    runner.push_move(runner.snapshot.payload_pos + [0, 0.3, 0]).result(5)
    runner.set_mode("idle").result(5)
    runner.step_once().result(5)
    fy = w.data.xfrc_applied[w.model.body("payload").id, 1]
    assert fy > 10.0
    runner.push_end().result(5)
    assert not w.data.xfrc_applied.any()


# ------------------------------------------------------------------------------- teleop
def _inp(poses=None):
    poses = np.array([[0.275, 0, 0], [-0.275, 0, 0], [0, 0, 0]]) if poses is None else poses
    return SimpleNamespace(poses=poses, obs=np.zeros(17), time=0.0, path=None)


def test_teleop_holds_for_the_timeout_then_stops_with_ramps():
    clock = FakeClock(0.0)
    t = TeleopController(TeleopConfig(max_v=0.4, max_w=0.8), clock=clock)
    t.drive(1.0, 0.0)
    cmds = []
    for _ in range(20):  # 0.4 s: the drive stays on, the command ramps at 1 m/s^2
        cmds.append(t.act(_inp())[0])
        clock.t += 0.02
    assert cmds[0] == pytest.approx(0.02)
    assert cmds[-1] == pytest.approx(0.4)
    assert np.all(np.diff(cmds) >= -1e-12)
    clock.t = 0.51  # no refresh within 0.5 s: stop (ramping down)
    v = [t.act(_inp())[0] for _ in range(25)]
    assert v[0] == pytest.approx(0.38) and v[-1] == pytest.approx(0.0)
    # A held drag does not time out until released.
    t.drive(0.0, 1.0, hold=True)
    clock.t += 10.0
    assert t.act(_inp())[1] > 0.0
    t.release()
    for _ in range(30):
        out = t.act(_inp())
    assert out[1] == pytest.approx(0.0)
    # The big STOP is immediate; extreme inputs are clamped.
    t.drive(50.0, -50.0, hold=True)
    assert t.stick == (1.0, -1.0)
    t.act(_inp())
    t.stop()
    assert not t.act(_inp()).any()
    t.set_limits(99, -3)
    assert (t.config.max_v, t.config.max_w) == (0.5, 0.0)


def test_teleop_keeps_formation_in_the_world():
    path = TrackedPath(straight(5.0), "straight")
    world = World(sim_config_for(path))
    tele = TeleopController(TeleopConfig(max_v=0.3, max_w=0.4))
    ep = Episode(world, path, tele, TaskConfig(time_limit=1e9))
    start = world.planar_poses()
    laterals = []
    for _ in range(200):  # 4 s forward and turning left
        tele.drive(1.0, 0.5, hold=True)
        st = ep.step()
        laterals.append(st.info.dropped_lateral)
    poses = world.planar_poses()
    assert not world.state().dropped
    d = math.hypot(*(poses[0, :2] - poses[1, :2]))
    assert abs(d - 0.55) < 0.05
    assert math.hypot(*(poses[0, :2] - start[0, :2])) > 0.6
    assert geometry.wrap_angle(poses[0, 2] - start[0, 2]) > 0.3  # it turned left
    # The follower points at the ego (a trailer): little heading difference to the line.
    rel = geometry.relative(poses[1], poses[0])
    assert abs(math.atan2(rel[1], rel[0])) < 0.25


def test_teleop_relative_twist_only_while_driving():
    clock = FakeClock()
    t = TeleopController(clock=clock)
    t.set_follower("relative", (0.3, 0.2, -0.5))
    out = t.act(_inp())
    assert not out.any()  # not driving: everything stays at zero
    t.drive(0.0, 0.0)
    for _ in range(40):
        out = t.act(_inp())
    assert out[2:] == pytest.approx([0.3, 0.2, -0.5])
    with pytest.raises(ValueError):
        t.set_follower("sideways")
