"""Demo mode and the real-time read-out, on clocks the tests move: the demo loops a path
by itself (twice, nobody touching it), restarts after a drop, cycles through paths/, lets
keys drive only in Manual, ends on STOP; its caption says what is shown; the measured
real-time factor and its text; the kiosk camera frames the whole payload."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest

from app.paths import TrackedPath, straight
from app.ui import readouts
from app.ui.camera import kiosk_distance, kiosk_view, start_view
from app.ui.demo import DemoLoop, DemoState, PathCycle, caption, height_text
from app.ui.demo_panel import demo_line, live_errors
from app.ui.realtime import RealTimeMeter, rtf_text
from app.ui.runner import SimRunner
from app.ui.text import md
from tests.support import FakeClock, advance_runner, caught_up, wait_for

ROOT = Path(__file__).resolve().parents[1]
PAUSE = 1.0  # s between laps in these tests


def _passes(runner, n: int = 2) -> None:
    """Round trips through the physics loop: its tickers (the demo) ran since."""
    for _ in range(n):
        runner.call(lambda r: None)


def run_demo_until(runner, clock: FakeClock, cond, limit: float, chunk: float = 0.1) -> float:
    """Advance the clock ``chunk`` at a time, letting the runner step and the demo tick
    after each, until ``cond()``; fail after ``limit`` s of clock time."""
    t0 = clock.t
    while not cond():
        assert clock.t - t0 <= limit, f"not within {limit} s of the runner's clock"
        clock.advance(chunk)
        wait_for(lambda: caught_up(runner), what="the runner to catch up with its clock")
        _passes(runner)
    return clock.t - t0


@pytest.fixture()
def demo_runner(tmp_path):
    """A baseline runner on a 2 m straight, on a fake clock, with a demo loop."""
    clock = FakeClock()
    path = TrackedPath(straight(2.0), "short_straight")
    runner = SimRunner(path, policy_file=str(tmp_path / "missing.pt"), clock=clock,
                       mode="baseline")
    demo = DemoLoop(runner, pause_s=PAUSE)
    runner.start()
    yield runner, clock, demo
    runner.stop()


def test_demo_loops_the_path_twice_without_anyone_touching_it(demo_runner):
    runner, clock, demo = demo_runner
    demo.set(on=True).result(5)
    assert runner.snapshot.running and demo.state.phase == "running"
    assert demo.state.controller == "baseline"  # no policy here: the mode there was
    run_demo_until(runner, clock, lambda: demo.state.laps >= 1, limit=40.0)
    # The lap ended at the end of the path; the demo waits PAUSE, then restarts.
    assert not runner.snapshot.running and demo.state.phase == "restarting"
    assert runner.snapshot.pause_reason.startswith("Reached the end")
    ended = runner.paused_at
    run_demo_until(runner, clock, lambda: runner.snapshot.running, limit=PAUSE + 1.0)
    assert clock.t - ended >= PAUSE
    snap = runner.snapshot
    assert snap.progress < 0.5 and snap.time < 0.5  # from the start again
    assert snap.pause_reason == ""  # the old end's text went with it
    run_demo_until(runner, clock, lambda: demo.state.laps >= 2, limit=40.0)
    run_demo_until(runner, clock, lambda: runner.snapshot.running, limit=PAUSE + 1.0)
    st = demo.state
    assert st.laps == 2 and st.restarts == 0 and st.on and st.last_end == "end"
    assert not runner.ticker_errors


def test_demo_restarts_after_a_drop_and_respects_a_pause(demo_runner):
    runner, clock, demo = demo_runner

    def knock_off(r):
        m, d = r.world.model, r.world.data
        a = m.jnt_qposadr[m.joint("payload").id]
        d.qpos[a:a + 3] = [d.qpos[a], d.qpos[a + 1] + 1.5, 0.1]
        mujoco.mj_forward(m, d)

    demo.set(on=True).result(5)
    advance_runner(runner, clock, 0.2)
    runner.call(knock_off)
    run_demo_until(runner, clock, lambda: runner.snapshot.dropped, limit=5.0)
    assert runner.snapshot.pause_reason.startswith("Payload dropped")
    run_demo_until(runner, clock, lambda: runner.snapshot.running, limit=PAUSE + 1.0)
    snap = runner.snapshot
    assert not snap.dropped and demo.state.restarts == 1 and demo.state.last_end == "drop"
    # Someone pauses: the demo waits for Play instead of restarting.
    runner.pause().result(5)
    run_demo_until(runner, clock, lambda: demo.state.phase == "paused", limit=1.0)
    advance_runner(runner, clock, 3 * PAUSE)
    _passes(runner)
    assert not runner.snapshot.running and demo.state.phase == "paused"
    # STOP (Idle) ends the demo.
    runner.teleop_stop().result(5)
    run_demo_until(runner, clock, lambda: not demo.state.on, limit=1.0)
    assert "STOP" in demo.state.note


def test_keys_drive_only_in_manual_during_the_demo(demo_runner):
    runner, clock, demo = demo_runner
    assert demo.keys_allowed("baseline")  # no demo: a key takes over, as before
    demo.set(on=True).result(5)
    assert not demo.keys_allowed("baseline") and not demo.keys_allowed("policy")
    runner.set_mode("manual").result(5)  # the driver chose Manual on purpose
    assert demo.keys_allowed("manual")
    run_demo_until(runner, clock, lambda: demo.state.phase == "running", limit=1.0)
    assert runner.snapshot.mode == "manual"  # the demo does not take it back


def test_demo_cycles_through_the_path_files(tmp_path, demo_runner):
    runner, clock, demo = demo_runner
    paths = tmp_path / "paths"
    paths.mkdir()
    for name in ("lab_loop.csv", "straight_5m.csv"):
        shutil.copy(ROOT / "paths" / name, paths / name)
    (paths / "broken.csv").write_text("x,y\n0,0\n")  # skipped, not shown
    cycle = PathCycle(paths, lambda: sorted(p.name for p in paths.glob("*.csv")))
    assert cycle.after(runner.episode.path).source == "lab_loop.csv"  # not listed: first
    assert cycle.after(TrackedPath(straight(2.0), "lab_loop.csv")).source == "straight_5m.csv"
    assert cycle.after(TrackedPath(straight(2.0), "straight_5m.csv")).source == "lab_loop.csv"
    demo.paths = cycle
    runner.add_bump(1.0, 0.0).result(5)
    demo.set(on=True, cycle=True).result(5)
    run_demo_until(runner, clock, lambda: demo.state.laps >= 1, limit=40.0)
    run_demo_until(runner, clock, lambda: runner.snapshot.running, limit=PAUSE + 1.0)
    snap = runner.snapshot
    assert snap.path.source == "lab_loop.csv" and snap.progress < 0.5
    assert snap.bumps == ()  # the old path's bump went with it


def test_caption_says_what_is_shown(demo_runner):
    runner, clock, demo = demo_runner
    snap = runner.snapshot
    text = caption(snap, "S1, 1.72 kg")
    assert text == ("Baseline (pure pursuit) · path short_straight (2.0 m) · payload "
                    "S1, 1.72 kg · height max 0.27 m")
    demo.set(on=True).result(5)
    assert caption(runner.snapshot, "S1, 1.72 kg", demo.state).endswith(" · lap 1")
    assert height_text((0.14, 0.14)) == "mid 0.14 m"
    assert height_text((0.27, 0.2)) == "ego max 0.27 m, follower 0.20 m"
    restarting = DemoState(on=True, phase="restarting", restart_at=12.0, last_end="drop",
                           restarts=1)
    assert demo_line(restarting, 10.0) == "Demo: payload dropped, restarting in 2 s"
    assert demo_line(DemoState(on=True, phase="running", laps=3), 0.0) == "Demo: 3 laps done"
    assert demo_line(DemoState(note="stopped (STOP or Idle)"), 0.0) == \
        "Demo off (stopped \\(STOP or Idle\\))."
    live = live_errors(runner.snapshot, "0.85x — behind real time")
    assert "CTE **" in live and "HE **" in live and live.endswith("0\\.85x — behind real time")


# ------------------------------------------------------------------------------ real time
def test_realtime_meter_and_its_text():
    m = RealTimeMeter(window=5.0)
    assert m.factor() is None
    t = 100.0
    for _ in range(100):  # 2 s at 1x: 20 ms of sim per 20 ms of clock
        t += 0.02
        m.add(t, 0.02)
    assert m.factor(t) == pytest.approx(1.0)
    for _ in range(500):  # then 10 s at 35 ms per period: the window forgets the 1x part
        t += 0.035
        m.add(t, 0.02)
    assert m.factor(t) == pytest.approx(0.02 / 0.035, rel=1e-3)
    # A stall counts while it lasts: 5 s of simulation progress over 7 s of clock.
    assert m.factor(t + 2.0) == pytest.approx(m.factor(t) * 5.0 / 7.0, rel=0.02)
    m.restart()
    assert m.factor(t) is None
    assert rtf_text(None, 1.0) == ""
    assert rtf_text(1.0, 1.0) == "1.00x real time"
    assert rtf_text(0.985, 1.0) == "0.98x real time"  # within the 3% it is not "behind"
    assert rtf_text(0.85, 1.0) == "0.85x — behind real time"
    assert rtf_text(1.7, 2.0) == "1.70x — behind the 2x asked"
    assert rtf_text(2.0, 2.0) == "2.00x real time"


def test_runner_measures_its_realtime_factor_on_its_clock(clocked_runner):
    runner, clock = clocked_runner
    runner.set_mode("baseline").result(5)
    runner.play().result(5)
    assert runner.realtime_factor() is None  # not enough yet
    advance_runner(runner, clock, 6.0)  # (past the window: the start may come late)
    assert runner.realtime_factor() == pytest.approx(1.0, abs=0.01)
    # Steps that take 35 ms of clock time each: 20 ms of simulation per 35 ms.
    real_step = runner._step

    def slow_step() -> None:
        real_step()
        clock.advance(0.035)

    runner.pause().result(5)
    runner._step = slow_step
    runner.play().result(5)  # (a pause starts the window afresh)
    assert runner.realtime_factor() is None
    wait_for(lambda: runner.realtime_factor() is not None, what="a figure")
    f = runner.realtime_factor()
    runner.pause().result(5)
    runner._step = real_step
    assert f == pytest.approx(0.02 / 0.035, abs=0.03)
    text = rtf_text(f, 1.0)
    assert text == f"{f:.2f}x — behind real time"
    status = readouts._status(runner.snapshot, text)  # the panel's status line: in bold
    assert f"· **{md(text)}**" in status
    assert "· 1\\.00x real time" in readouts._status(runner.snapshot, rtf_text(1.0, 1.0))
    assert runner.realtime_factor() is None  # paused: not behind


# ------------------------------------------------------------------------------ camera
def test_kiosk_camera_frames_the_whole_payload_from_behind():
    fov = 1.0
    for length in (1.75, 1.0, 3.0):
        pos, look = kiosk_view((2.0, 1.0, 0.5), math.pi / 2, length, fov)
        d = float(np.linalg.norm(pos - look))
        assert d == pytest.approx(kiosk_distance(length, fov))
        # The payload's ends (along the heading) are inside the vertical field of view
        # from there, with room to spare (the horizontal one is wider on any screen).
        for end in (+length / 2, -length / 2):
            p = np.array([2.0, 1.0 + end, 0.3])
            ray, axis = p - pos, (look - pos) / d
            angle = math.acos(float(ray @ axis) / float(np.linalg.norm(ray)))
            assert angle < 0.8 * fov / 2
        assert pos[1] < look[1]  # behind: the pair drives along +y, away from the camera
    assert kiosk_distance(3.0, fov) > kiosk_distance(1.0, fov)
    # The start view looks along the path at the pair, from behind it.
    (px, py, pz), (lx, ly, lz) = start_view((0.0, 0.0, 0.0))
    assert px < 0 < lx and pz > lz and abs(ly) < 1e-9
