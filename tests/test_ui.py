"""The browser app below the browser: the scene's robot view, the control lock with real
websocket clients, manual driving, and bad input from clients (server-level calls into the
same callbacks the GUI uses). The physics runner and the teleop controller on their own are
tests/test_runner.py. None of it needs a trained policy."""

from __future__ import annotations

import shutil
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
import viser
from viser import UploadedFile

from app.paths import MAX_PATH_BYTES, TrackedPath
from app.ui.actions import UserError
from app.ui.clients import ControlLock, NotInControl
from app.ui.drawing import PathDrawer, ground_point
from app.ui.panel_keys import key_drive
from app.ui.server import App, main
from app.ui.wsclient import BackgroundClients
from tests.support import FakeClock, advance_runner, run_until, wait_for

ROOT = Path(__file__).resolve().parents[1]


def ev(cid, value=None):
    """A GUI event as viser hands it to a callback."""
    return SimpleNamespace(client_id=cid, client=None, target=SimpleNamespace(value=value))


def _app(tmp_path, **kw) -> App:
    paths_dir = tmp_path / "paths"
    paths_dir.mkdir()
    for name in ("straight_5m.csv", "lane_change.csv"):
        shutil.copy(ROOT / "paths" / name, paths_dir / name)
    return App(TrackedPath.from_file(paths_dir / "straight_5m.csv"), port=0,
               policy_file=str(tmp_path / "missing.pt"), paths_dir=str(paths_dir),
               verbose=False, load_policy_async=False, **kw).start()


@pytest.fixture()
def clocked_app(tmp_path):
    """The app with its physics and teleop timeout on a clock that only the test moves."""
    clock = FakeClock()
    a = _app(tmp_path, clock=clock)
    yield a, clock
    a.stop()


@pytest.fixture()
def app(tmp_path):
    a = _app(tmp_path)
    yield a
    a.stop()


def connect(app, n_before: int) -> tuple[BackgroundClients, int]:
    """A headless websocket client; returns it and its client id."""
    c = BackgroundClients(f"ws://127.0.0.1:{app.port}", 1).start()
    wait_for(lambda: len(app.panels) > n_before, what="the client to connect")
    cid = max(app.panels)
    wait_for(lambda: app.panels[cid]._owner_state is not None, what="its panel")
    return c, cid


# ------------------------------------------------------------------------------- scene
def test_ground_point_and_drawer():
    assert ground_point((0, 0, 5), (0.6, 0.0, -0.8)) == pytest.approx((3.75, 0.0))
    assert ground_point((0, 0, 5), (0, 0, 1)) is None  # looking up
    assert ground_point((0, 0, 5), (1, 0, -1e-12)) is None  # parallel
    assert ground_point((0, 0, 5), (1, 0, -0.01)) is None  # beyond 50 m
    assert ground_point((0, 0, float("nan")), (0, 0, -1)) is None
    d = PathDrawer()
    d.start(1)
    for p in [(0, 0), (1.5, 0.3), (3.0, 0.0)]:
        d.add_point(p)
    d.undo()
    d.add_point((3.0, 0.2))
    path = d.finish(0.1)
    assert not d.active and path.points[0] == pytest.approx([0, 0])
    assert path.spacing == pytest.approx(0.1, rel=0.1)


def test_control_lock():
    lock = ControlLock()
    changes = []
    lock.on_change(changes.append)
    assert lock.connect(1) and not lock.connect(2)
    with pytest.raises(NotInControl):
        lock.check(2)
    lock.take(2)
    lock.check(2)
    with pytest.raises(NotInControl):
        lock.check(1)
    with pytest.raises(NotInControl):
        lock.check(None)
    lock.disconnect(2)  # the driver leaves: control passes to the remaining client
    assert lock.owner == 1
    lock.disconnect(1)
    assert lock.owner is None
    assert changes == [1, 2, 1, None]


# ------------------------------------------------------------------------------- clients
def test_second_client_sees_the_current_state_and_must_take_control(app):
    a = app.actions
    c1, first = connect(app, 0)
    try:
        assert app.lock.owner == first
        a.set_mode(first, "baseline")
        a.set_ground_friction(first, 0.4)
        a.play(first)
        wait_for(lambda: app.runner.snapshot.time > 1.0)
        c2, second = connect(app, 1)
        try:
            # It sees the world as it is now: the robots where they are, the settings.
            def near():
                got = c2.stats[0].positions.get("/ego/base_link")
                now = app.runner.snapshot.planar[0]
                return got is not None and np.hypot(got[0] - now[0], got[1] - now[1]) < 0.05
            wait_for(near, what="the late client to receive the ego's current pose")
            assert app.runner.snapshot.planar[0][0] > 0.4
            panel2 = app.panels[second]
            wait_for(lambda: panel2.ground_mu.value == pytest.approx(0.4),
                     what="its friction slider to show 0.4")
            assert panel2._owner_state is False
            assert panel2.ground_mu.disabled and panel2.mode_btns["idle"].disabled
            assert not panel2.run_group.visible and panel2.take_btn.visible
            assert "Watching" in panel2.lock_md.content
            # It cannot drive: the server refuses, whatever the browser sends.
            with pytest.raises(NotInControl):
                a.set_ground_friction(second, 1.2)
            with pytest.raises(NotInControl):
                a.pause(second)
            with pytest.raises(NotInControl):
                a.drive(second, 1.0, 0.0)
            panel2.ground_mu.value = 1.2  # as if its browser sent it anyway
            panel2._guard(lambda cid, e: a.set_ground_friction(cid, 1.2),
                          ("ground_mu",))(ev(second, 1.2))
            panel2._guard(panel2._on_run)(ev(second, "Pause"))  # its Pause button
            assert app.runner.snapshot.running
            assert app.runner.world.config.ground_friction == pytest.approx(0.4)
            wait_for(lambda: panel2.ground_mu.value == pytest.approx(0.4),
                     what="its slider to be put back")
            # Taking control (the button's callback) moves the lock.
            panel2._guard(lambda cid, e: panel2._take(cid))(ev(second))
            assert app.lock.owner == second
            a.set_ground_friction(second, 1.2)
            assert app.runner.world.config.ground_friction == pytest.approx(1.2)
            with pytest.raises(NotInControl):
                a.set_ground_friction(first, 0.3)
            wait_for(lambda: app.panels[first]._owner_state is False)
            wait_for(lambda: panel2._owner_state is True and not panel2.ground_mu.disabled)
            assert not panel2.take_btn.visible and panel2.run_group.visible
        finally:
            c2.stop()
        # The driver left: control goes back to the remaining client.
        wait_for(lambda: app.lock.owner == first, what="control to be released")
        assert app.runner.alive and not app.ui_errors
    finally:
        c1.stop()


def test_bad_input_leaves_the_app_running_and_consistent(app, tmp_path):
    a = app.actions
    c1, cid = connect(app, 0)
    panel = app.panels[cid]
    notes = []
    panel.notify = lambda title, body, color="red": notes.append((title, body))
    try:
        before = app.runner.snapshot.path
        # Unparsable, wrongly shaped and oversized uploads: a notification, nothing changes.
        for name, content in [("junk.csv", b"\xff\xfe\x00garbage"),
                              ("words.csv", b"x,y\n1,2\nthree,4\n"),
                              ("one.csv", b"x,y\n1,2\n"),
                              ("header.csv", b"a,b\n1,2\n3,4\n"),
                              ("big.csv", b"x,y\n" + b"0" * (MAX_PATH_BYTES + 1))]:
            with pytest.raises(UserError):
                a.upload_path(cid, name, content)
            panel._guard(panel._on_upload)(ev(cid, UploadedFile(name, content)))
            assert notes[-1][0] == "Not done" and name in notes[-1][1]
            assert "\n" not in notes[-1][1]
        assert app.runner.snapshot.path is before
        # A good upload works.
        panel._guard(panel._on_upload)(ev(cid, UploadedFile("ok.csv", b"x,y\n0,0\n1,0\n2,0.1\n")))
        assert app.runner.snapshot.path.source == "ok.csv"
        before = app.runner.snapshot.path

        # A one-point drawing cannot be finished; a ray into the sky adds nothing.
        panel._guard(lambda c, e: a.draw_start(c))(ev(cid))
        a.draw_click(cid, (0, 0, 5), (0.1, 0.0, -1.0))
        with pytest.raises(UserError, match="two points"):
            a.draw_finish(cid, "dense (0.005 m)")
        panel._guard(panel._on_draw)(ev(cid, "Finish"))
        assert "two points" in notes[-1][1]
        with pytest.raises(UserError):
            a.draw_click(cid, (0, 0, 5), (0.0, 0.0, 1.0))
        with pytest.raises(UserError):
            a.draw_finish(cid, "wiggly")
        assert app.drawer.active and len(app.drawer.points) == 1
        assert app.runner.snapshot.path is before

        # Extreme slider values are clamped (what a tampered browser could send).
        g = panel._guard
        g(lambda c, e: a.set_ground_friction(c, e.target.value))(ev(cid, 1e9))
        g(lambda c, e: a.set_payload_friction(c, e.target.value))(ev(cid, -3.0))
        g(lambda c, e: a.set_speed(c, e.target.value))(ev(cid, 1e6))
        g(lambda c, e: a.set_leg_height(c, e.target.value, "ego"))(ev(cid, 9.0))
        g(lambda c, e: a.set_bump_height(c, e.target.value))(ev(cid, 99.0))
        g(lambda c, e: a.set_teleop_limits(c, max_v=e.target.value))(ev(cid, 1e3))
        for s in panel.rel:
            s.value = 40.0
        g(panel._on_relative)(ev(cid))
        snap = app.runner.snapshot
        w = app.runner.world
        assert w.model.geom_friction[w.model.geom("ground").id, 0] == 2.0
        assert w.model.geom_friction[w.model.geom("payload").id, 0] == 0.05
        assert snap.speed == 4.0 and snap.leg_targets[0] == pytest.approx(0.27)
        assert snap.teleop_max[0] == 0.5 and snap.relative_twist == (0.5, 0.5, 1.0)
        assert a.bump_height == 0.05
        bid = a.bump_ahead(cid)
        assert w.bumps[bid].height == pytest.approx(0.05)
        # Not-a-number is refused and the widget put back.
        n = len(notes)
        panel.ground_mu.value = float("nan")
        g(lambda c, e: a.set_ground_friction(c, e.target.value), ("ground_mu",))(
            ev(cid, float("nan")))
        assert len(notes) == n + 1
        assert w.model.geom_friction[w.model.geom("ground").id, 0] == 2.0
        assert panel.ground_mu.value == 2.0
        for bad in ("../../etc/passwd", "nope.csv"):
            with pytest.raises(UserError):
                a.load_path(cid, bad)
        with pytest.raises(UserError):
            a.set_payload(cid, "S9")
        with pytest.raises(UserError):
            a.remove_bump(cid, "x")
        with pytest.raises(UserError):
            a.set_leg_height(cid, 0.2, "both legs")
        assert app.runner.alive and not app.ui_errors

        # A second client, then the drawing client leaves mid-drawing.
        c2, other = connect(app, 1)
        try:
            a.draw_click(cid, (1, 0, 5), (0.0, 0.1, -1.0))
            assert len(app.drawer.points) == 2
            wait_for(lambda: app.server.scene.get_handle_by_name("/draft/points") is not None)
            c1.stop()
            wait_for(lambda: app.lock.owner == other, what="control to pass on")
            assert not app.drawer.active and app.drawer.points == []
            wait_for(lambda: app.server.scene.get_handle_by_name("/draft/points") is None,
                     what="the draft to disappear")
            assert app.runner.snapshot.path is before
            assert app.runner.alive and not app.ui_errors
            app.actions.play(other)
            wait_for(lambda: app.runner.snapshot.time > 0.2)
        finally:
            c2.stop()
    finally:
        c1.stop()


def test_path_tools_save_load_place_and_bumps(app, tmp_path):
    a = app.actions
    c1, cid = connect(app, 0)
    try:
        assert a.list_paths() == ["lane_change.csv", "straight_5m.csv"]
        p = a.load_path(cid, "lane_change.csv")
        assert app.runner.snapshot.path is p
        snap = app.runner.snapshot
        assert np.hypot(*(snap.payload_pos[:2] - p.points[0])) < 0.05
        target = a.save_path(cid, "../My Path!")
        assert target.name == "my_path.csv" and target.parent == a.paths_dir
        assert TrackedPath.from_file(target).points == pytest.approx(p.points)
        with pytest.raises(UserError, match="exists"):
            a.save_path(cid, "my path")
        with pytest.raises(UserError):
            a.save_path(cid, "///")
        # A bump where the user clicks, across the path there.
        a.arm_bump_click(cid)
        x0, y0 = p.points[300]
        bid = a.bump_click(cid, (x0, y0, 4.0), (0.0, 0.0, -1.0))
        b = app.runner.world.bumps[bid]
        assert (b.x, b.y) == pytest.approx((x0, y0))
        assert b.yaw == pytest.approx(p.tangent_yaw[p.nearest_index((x0, y0))])
        with pytest.raises(UserError):  # one click per arming
            a.bump_click(cid, (x0, y0, 4.0), (0.0, 0.0, -1.0))
        bid2 = a.bump_ahead(cid)
        panel = app.panels[cid]
        wait_for(lambda: len(panel.bump_dd.options) == 2, what="the bump list")
        panel.bump_dd.value = panel.bump_dd.options[0]
        panel._guard(panel._on_bump_remove)(ev(cid, "Remove"))
        assert set(app.runner.world.bumps) == {bid2}
        shown = app.server.scene.get_handle_by_name(f"/bump{bid2}")
        wait_for(lambda: not app.server.scene.get_handle_by_name(f"/bump{bid}").visible,
                 what="the removed bump to disappear")
        assert shown.visible
        panel._guard(panel._on_bump_remove)(ev(cid, "Clear all"))
        assert not app.runner.world.bumps
        # Payload presets and a custom one, through the panel.
        panel.payload_dd.value = "custom"
        panel.payload_size.value = (1.0, 0.12, 0.05)
        panel.payload_mass.value = 2.5
        panel._guard(panel._on_payload)(ev(cid))
        m = app.runner.world.model
        assert np.allclose(m.geom_size[m.geom("payload").id], [0.5, 0.06, 0.025])
        panel._guard(panel._on_leg_both)(ev(cid, "mid 0.14"))
        assert app.runner.snapshot.leg_targets == (pytest.approx(0.14), pytest.approx(0.14))
        a.place_at_start(cid)
        assert not app.runner.snapshot.running
    finally:
        c1.stop()


def test_keyboard_and_pad_drive_manual_mode(clocked_app):
    """A driving key changes nothing outside Manual (a stray key must not end a policy or
    baseline run); in Manual, key auto-repeats keep a drive on, one press drives for the
    0.5 s timeout, then the robots ramp to rest: all in the runner's clock time, which only
    this test moves."""
    app, clock = clocked_app
    runner, a = app.runner, app.actions
    c1, cid = connect(app, 0)
    try:
        panel = app.panels[cid]
        drive = panel._guard(lambda c, e: key_drive(panel, c, 1.0, 0.0))  # the W key's callback
        a.set_mode(cid, "baseline")
        a.play(cid)
        drive(SimpleNamespace(client_id=cid))
        runner.call(lambda r: None)  # anything the key queued has run
        snap = runner.snapshot
        assert snap.mode == "baseline" and snap.running and snap.teleop_stick == (0.0, 0.0)
        a.pause(cid)
        a.set_mode(cid, "manual")  # on purpose
        drive(SimpleNamespace(client_id=cid))
        wait_for(lambda: runner.snapshot.mode == "manual" and runner.snapshot.running
                 and runner.snapshot.teleop_stick == (1.0, 0.0), what="driving")
        for _ in range(10):  # 1 s of auto-repeat, every 0.1 s: the drive stays on
            advance_runner(runner, clock, 0.1)
            assert runner.snapshot.teleop_stick == (1.0, 0.0)
            drive(SimpleNamespace(client_id=cid))
            runner.call(lambda r: None)  # the (unawaited) drive has reached the runner
        assert runner.snapshot.ego_twist[0] == pytest.approx(0.3)  # ramped to full stick
        advance_runner(runner, clock, 0.45)  # no repeat for 0.45 s: still driving
        assert runner.snapshot.teleop_stick == (1.0, 0.0)
        advance_runner(runner, clock, 0.1)  # 0.55 s: the drive has timed out
        assert runner.snapshot.teleop_stick == (0.0, 0.0)
        took = run_until(runner, clock, lambda: abs(runner.snapshot.ego_twist[0]) < 1e-6,
                         limit=1.0, what="the robots to stop")
        assert took == pytest.approx(0.25, abs=0.06)  # the 1 m/s^2 ramp down from 0.3 m/s
        panel._guard(panel._on_pad)(ev(cid, "◀"))  # a pad press drives for one timeout
        wait_for(lambda: runner.snapshot.teleop_stick == (0.0, 1.0), what="the pad press")
        advance_runner(runner, clock, 0.45)
        assert runner.snapshot.teleop_stick == (0.0, 1.0)
        assert runner.snapshot.ego_twist[1] > 0.1
        panel._guard(lambda c, e: a.stop(c))(ev(cid))  # STOP
        assert runner.snapshot.teleop_stick == (0.0, 0.0)
        assert runner.call(lambda r: not r.teleop.act(r.episode.control_input()).any())
    finally:
        c1.stop()


# ------------------------------------------------------------------------------- CLI, bench
@pytest.mark.parametrize("argv, words", [
    (["--port", "eighty"], "invalid int"),
    (["--port", "70000"], "--port"),
    (["--bogus"], "unrecognized"),
    (["--path", "no/such.csv"], "file not found"),
    (["--demo-cycle"], "needs --demo"),
    (["--demo", "--demo-controller", "manual"], "invalid choice"),
])
def test_serve_cli_errors_are_one_line(argv, words, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error:") and words in err


@pytest.mark.parametrize("mode", ["baseline", "manual"])
def test_ui_bench_reports_its_numbers(mode):
    """The bench runs and reports its figures; what they are on this machine is for `python
    -m app bench --ui` to say, not for a test (they depend on the machine's load)."""
    from app.ui.bench import TARGET_MISSED, TARGET_RTF, TARGET_UPDATES, ui_bench

    r = ui_bench(clients=2, seconds=3.0, warmup=2.0, mode=mode)
    assert r["clients"] == 2 and r["controller"] == mode and r["speed"] == 1.0
    assert r["control_periods"] > 0 and 0.0 < r["realtime_factor"] <= 1.05
    assert 0 <= r["missed_deadlines"] <= r["control_periods"]
    assert r["missed_deadline_fraction"] == pytest.approx(
        r["missed_deadlines"] / r["control_periods"], abs=1e-5)
    assert r["max_lateness_ms"] >= 0.0
    rates = r["updates_per_s_per_client"]
    assert 0 < rates["min"] <= rates["mean"]  # every client received scene updates
    assert r["scene_syncs_per_s"] > 0 and r["bytes_per_s_per_client"] > 0
    assert 0.0 < r["physics_cpu_share"] <= 1.0
    assert r["targets"] == {"missed_deadline_fraction": f"< {TARGET_MISSED}",
                            "updates_per_s_per_client": f">= {TARGET_UPDATES:g}",
                            "realtime_factor": f">= {TARGET_RTF}"}
    assert r["ok"] == (r["missed_deadline_fraction"] < TARGET_MISSED
                       and rates["min"] >= TARGET_UPDATES
                       and r["realtime_factor"] >= TARGET_RTF)
    assert not r["client_errors"] and not r["ui_errors"]


def test_drag_handle_drives_payload_drag_pushes_camera_follows(clocked_app):
    app, clock = clocked_app
    runner = app.runner
    c1, cid = connect(app, 0)
    try:
        a = app.actions
        a.set_mode(cid, "manual")
        e = runner.snapshot.planar[0]
        grab = (e[0], e[1], 0.75)

        def drag(phase, dx=0.0, dy=0.0, who=cid):
            return SimpleNamespace(client_id=who, phase=phase, start_position=grab,
                                   end_position=(grab[0] + dx, grab[1] + dy, grab[2]))

        app.on_handle_drag(drag("start"))
        app.on_handle_drag(drag("update", dx=0.4))  # full stick forward (heading +x)
        forward = pytest.approx((1.0, 0.0), abs=1e-3)
        wait_for(lambda: runner.snapshot.teleop_stick == forward, what="the drag")
        wait_for(lambda: runner.snapshot.running, what="the drag to start the run")
        advance_runner(runner, clock, 0.8)  # past the 0.5 s timeout: a held drag drives on
        assert runner.snapshot.teleop_stick == forward
        assert runner.snapshot.running and runner.snapshot.ego_twist[0] > 0.1
        app.on_handle_drag(drag("update", dy=-0.2))  # half right turn
        wait_for(lambda: runner.snapshot.teleop_stick == pytest.approx((0.0, -0.5), abs=1e-3))
        app.on_handle_drag(drag("end"))
        wait_for(lambda: runner.snapshot.teleop_stick == (0.0, 0.0), what="release")

        # Another client's drag does nothing (a round trip: anything it queued has run).
        app.on_handle_drag(drag("update", dx=0.4, who=cid + 100))
        runner.call(lambda r: None)
        assert runner.snapshot.teleop_stick == (0.0, 0.0)

        # Pulling the payload sideways with the mouse spring.
        p = runner.snapshot.payload_pos
        app.on_payload_drag(SimpleNamespace(client_id=cid, phase="start",
                                            start_position=tuple(p), end_position=tuple(p)))
        app.on_payload_drag(SimpleNamespace(client_id=cid, phase="update",
                                            start_position=tuple(p),
                                            end_position=(p[0], p[1] + 0.3, p[2])))
        wait_for(lambda: runner.snapshot.push is not None, what="the spring")
        run_until(runner, clock, lambda: runner.snapshot.payload_pos[1] > p[1] + 0.01,
                  limit=2.0, what="the payload to move towards the mouse")
        app.on_payload_drag(SimpleNamespace(client_id=cid, phase="end", start_position=p,
                                            end_position=p))
        wait_for(lambda: runner.snapshot.push is None)

        # Camera follow: the camera's target tracks the payload.
        panel = app.panels[cid]
        panel.follow.value = True
        panel._on_follow(ev(cid, True))
        a.set_mode(cid, "baseline")
        a.play(cid)
        t0 = runner.snapshot.time
        run_until(runner, clock, lambda: runner.snapshot.time > t0 + 0.5, limit=1.0,
                  what="0.5 s of baseline driving")
        wait_for(lambda: abs(panel.client.camera.look_at[0]
                             - runner.snapshot.payload_pos[0]) < 0.05,
                 what="the camera to follow")
    finally:
        c1.stop()


def test_scene_puts_every_link_where_mujoco_has_it(runner):
    """The rendered robots (frame poses in the viser scene) match MuJoCo's bodies."""
    from app.ui.scene import SceneView

    runner.set_leg_height("mid", "ego").result(5)  # the two robots differ
    runner.set_mode("baseline").result(5)
    runner.play().result(5)
    wait_for(lambda: runner.snapshot.time > 1.0)
    assert runner.snapshot.pause_reason == "", runner.snapshot.pause_reason
    runner.pause().result(5)
    server = viser.ViserServer(port=0, verbose=False)
    try:
        view = SceneView(server, PathDrawer(), runner.world.model)
        snap = runner.snapshot
        assert view.sync(snap, runner.trail())
        d, m = runner.world.data, runner.world.model
        # mj_step leaves xpos one physics step behind qpos: recompute (on the physics thread).
        runner.call(lambda r: mujoco.mj_kinematics(r.world.model, r.world.data))
        assert np.array_equal(snap.qpos, d.qpos)

        def world_pose(name: str) -> np.ndarray:
            T = np.eye(4)
            parts = name.strip("/").split("/")
            for k in range(1, len(parts) + 1):
                h = server.scene.get_handle_by_name("/" + "/".join(parts[:k]))
                Tk = np.eye(4)
                Tk[:3, :3] = viser.transforms.SO3(h.wxyz).as_matrix()
                Tk[:3, 3] = h.position
                T = T @ Tk
            return T

        for robot in ("ego", "follower"):
            for side in ("left", "right"):
                chain = (f"/{robot}/base_link/hip_housing_{side}/thigh_{side}/shank_{side}/"
                         f"wheel_{side}")
                T = world_pose(chain)
                body = m.body(f"{robot}/wheel_{side}").id
                assert np.allclose(T[:3, 3], d.xpos[body], atol=1e-6), (robot, side)
                assert np.allclose(T[:3, :3], d.xmat[body].reshape(3, 3), atol=1e-6)
        T = world_pose("/payload")
        assert np.allclose(T[:3, 3], d.xpos[m.body("payload").id], atol=1e-9)
        assert not view.sync(snap)  # nothing new: nothing sent
    finally:
        server.stop()


def test_a_failing_controller_pauses_the_run_instead_of_killing_it(runner):
    from app.control.base import Controller

    class Broken(Controller):
        name = "broken"

        def act(self, inp):
            raise RuntimeError("boom\nsecond line")

    def install(r):
        r.controllers["idle"] = Broken()
        r.switch_mode("idle")

    runner.call(install)
    runner.play().result(5)
    wait_for(lambda: not runner.snapshot.running, what="the run to stop")
    assert runner.snapshot.pause_reason == "Stopped: RuntimeError: boom"
    assert runner.alive
    runner.set_mode("baseline").result(5)
    runner.play().result(5)
    wait_for(lambda: runner.snapshot.time > 0.2)


def test_another_source_can_take_over_the_scene(app):
    """The hooks a replay uses: pause the live scene, show other snapshots, resume."""
    from dataclasses import replace

    app.runner.set_mode("baseline").result(5)
    app.runner.play().result(5)
    passes = []  # the UI loop asks for the clients once on every pass
    real_get_clients = app.server.get_clients
    app.server.get_clients = lambda: passes.append(1) or real_get_clients()

    def ui_passes(k: int, what: str) -> None:
        n, t0 = len(passes), app.runner.snapshot.time
        wait_for(lambda: len(passes) >= n + k and app.runner.snapshot.time > t0, what=what)

    app.pause_live_scene()
    ui_passes(2, "a UI pass after the pause")  # one that began before it has finished
    live = app.runner.snapshot
    qpos = live.qpos.copy()
    for a in app.runner.world.layout.base:
        qpos[a + 1] += 3.0  # both robots 3 m to the left
    frozen = replace(live, seq=10**9, mode="replay", qpos=qpos)
    app.show_snapshot(frozen)
    ego = app.server.scene.get_handle_by_name("/ego/base_link")
    y = qpos[app.runner.world.layout.base[0] + 1]
    assert ego.position[1] == pytest.approx(y)
    ui_passes(5, "UI passes while the live run goes on")
    assert ego.position[1] == pytest.approx(y)  # the live scene held off
    app.resume_live_scene()
    wait_for(lambda: abs(ego.position[1] - app.runner.snapshot.planar[0][1]) < 0.05,
             what="the live scene to come back")


def test_declared_controls_make_check_and_sync_their_widgets(app):
    """Each slider and checkbox of app/ui/controls.py: its widget has the spec's label and
    the limit's range; what a browser sends goes through the spec (a value that is not a
    number is refused and the widget put back); the widget shows the shared value."""
    from app.limits import LIMITS
    from app.ui.controls import SLIDERS, TOGGLES

    c1, cid = connect(app, 0)
    try:
        panel = app.panels[cid]
        notes = []
        panel.notify = lambda title, body, color="red": notes.append(title)
        for spec in SLIDERS.values():
            handle = getattr(panel, spec.name)
            lo, hi, step, _ = LIMITS[spec.limit].shown
            assert handle.label == spec.label
            assert (handle.min, handle.max, handle.step) == pytest.approx((lo, hi, step))
            (callback,) = handle._impl.update_cb
            shown = spec.shown(panel, app.runner.snapshot)
            handle.value = hi  # as if the browser sent "not a number"
            callback(ev(cid, "not a number"))
            assert notes[-1] == "Not done", spec.name
            wait_for(lambda h=handle, v=shown: h.value == pytest.approx(v),
                     what=f"{spec.name} to be put back")
            callback(ev(cid, hi))  # a good value reaches the simulation and shows
            wait_for(lambda s=spec, h=handle: h.value == pytest.approx(
                s.shown(panel, app.runner.snapshot)), what=f"{spec.name} to follow")
        assert app.runner.snapshot.speed == 4.0 and app.runner.snapshot.ground_friction == 2.0
        assert app.actions.bump_height == pytest.approx(0.05)
        (toggle,) = panel.noise._impl.update_cb
        toggle(ev(cid, True))
        assert app.runner.snapshot.noise and TOGGLES["noise"].shown(panel, app.runner.snapshot)
        # A watcher's widget sends nothing: the one access check refuses it.
        c2, other = connect(app, 1)
        try:
            (callback,) = app.panels[other].ground_mu._impl.update_cb
            callback(ev(other, 0.3))
            assert app.runner.snapshot.ground_friction == 2.0
        finally:
            c2.stop()
    finally:
        c1.stop()


def test_every_action_that_changes_something_checks_the_control_lock():
    import inspect

    from app.ui.actions import Actions

    lock = ControlLock()
    lock.connect(1)
    actions = Actions(SimpleNamespace(), lock, PathDrawer())
    free = {"take_control", "drop_drafts", "client_left", "release", "push_move", "push_end",
            "list_paths"}  # no lock needed (or is_owner inside: a drag may outlive control)
    for name, fn in inspect.getmembers(Actions, inspect.isfunction):
        if name.startswith("_") or name in free:
            continue
        with pytest.raises(NotInControl):
            fn(actions, 2, *([None] * (len(inspect.signature(fn).parameters) - 2)))
