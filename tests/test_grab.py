"""Issue 13, item 4: grab the payload or either robot with the mouse (a spring, as MuJoCo's
viewer does with Ctrl-drag), below the browser: real websocket clients send the drag
messages a browser sends, through viser's own dispatch into the app's handlers, and the
physics runs on a clock only the test moves. The browser itself: tests/test_grab_browser.py.
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from app.limits import PUSH_GRAB_RADIUS, PUSH_MAX_FORCE, PUSH_MAX_HEIGHT, WORLD_RADIUS
from app.paths import TrackedPath
from app.sim.spring import STIFFNESS
from app.sim.world import World
from app.ui.actions import UserError
from app.ui.server import App
from app.ui.wsclient import ProbeClient
from tests.support import FakeClock, advance_runner, run_until, wait_for, wait_for_gui
from tests.test_ui import ROOT

STOP = np.zeros(5)


@pytest.fixture()
def clocked(tmp_path):
    paths_dir = tmp_path / "paths"
    paths_dir.mkdir()
    shutil.copy(ROOT / "paths" / "straight_5m.csv", paths_dir / "straight_5m.csv")
    clock = FakeClock()
    a = App(TrackedPath.from_file(paths_dir / "straight_5m.csv"), port=0,
            policy_file=str(tmp_path / "missing.pt"), paths_dir=str(paths_dir),
            verbose=False, load_policy_async=False, clock=clock).start()
    yield a, clock
    a.stop()


def join(app) -> tuple[ProbeClient, int]:
    before = set(app.panels)
    c = ProbeClient(app.ws_url())
    cid = wait_for(lambda: [i for i in app.panels if i not in before], what="the client")[0]
    wait_for(lambda: app.panels[cid]._owner_state is not None, what="its panel")
    wait_for_gui(c, app)
    return c, cid


def node_of(app, body: str, part: str = "base_link_body_visual") -> str:
    """The scene node of one drawn geom of ``body`` (what a browser's drag names)."""
    bodies = app.scene.bodies
    for g, b in app.scene.grabbable.items():
        if b == body and bodies.model.geom(g).name.endswith(part):
            return bodies.geom_node(g)
    raise KeyError(part)


def grab_point(app, body: str) -> np.ndarray:
    s = app.runner.world.state()
    return np.array(s.payload[:3] if body == "payload" else getattr(s, body)[:3]) + [0, 0, 0.1]


def test_every_part_of_the_three_bodies_is_grabbable_and_nothing_else(clocked):
    app, _ = clocked
    bodies = set(app.scene.grabbable.values())
    assert bodies == {"payload", "ego", "follower"}
    names = [app.scene.bodies.model.geom(g).name for g in app.scene.grabbable]
    assert any("wheel" in n for n in names) and not any(n.startswith("bump") for n in names)
    # each drawn node of them answers a plain drag and a Ctrl-drag
    handle = app.scene.bodies.handles[next(iter(app.scene.grabbable))]
    assert len(handle._impl.drag_cb) == 2


def test_a_grab_on_a_robot_moves_it_and_mouse_up_lets_go(clocked):
    app, clock = clocked
    runner = app.runner
    c, cid = join(app)
    try:
        app.actions.set_mode(cid, "idle")  # nothing drives: only the spring moves it
        app.actions.play(cid)
        e0 = runner.world.state().ego.copy()
        p = grab_point(app, "ego")
        heading = np.array([math.cos(e0[5]), math.sin(e0[5]), 0.0])
        node = node_of(app, "ego")
        c.drag(node, "start", p, p)
        c.drag(node, "update", p, p + 1.0 * heading)  # 1 m ahead: 150 N, capped
        wait_for(lambda: runner.snapshot.push is not None
                 and runner.snapshot.push.target[0] > p[0] + 0.5, what="the spring")
        assert app.holdings.spring_holder == cid and runner.snapshot.push.body == "ego"
        run_until(runner, clock, lambda: (runner.world.state().ego[:2] - e0[:2]) @ heading[:2]
                  > 0.05, limit=3.0, what="the ego to be pulled forward")
        push = runner.snapshot.push
        assert push.newtons == pytest.approx(PUSH_MAX_FORCE, rel=1e-6)  # the cap holds
        f_ego = runner.world.data.xfrc_applied[runner.world.model.body("ego/base_link").id]
        assert np.linalg.norm(f_ego[:3]) == pytest.approx(PUSH_MAX_FORCE, rel=1e-6)
        # the force is drawn for everyone, with its size in newtons
        wait_for(lambda: app.scene._push_label is not None
                 and app.scene._push_label.text == f"ego: {PUSH_MAX_FORCE:.0f} N (max)",
                 what="the force's label")
        wait_for(lambda: "Mouse spring on the ego" in app.panels[cid]._written.get("cmd", ""),
                 what="the panel's read-out")
        # mouse-up: let go, no force from the next period on
        c.drag(node, "end", p, p + heading)
        wait_for(lambda: runner.snapshot.push is None, what="the release")
        advance_runner(runner, clock, 0.1)
        assert not runner.world.data.xfrc_applied.any() and app.holdings.spring_holder is None
        wait_for(lambda: app.scene._push_label is None, what="the drawing to go")

        # A Ctrl-drag (MuJoCo's gesture) on the follower's wheel grabs the follower.
        wheel = node_of(app, "follower", "wheel_left_tyre_visual")
        q = runner.world.state().follower[:3] + [0, 0.2, -0.2]
        c.drag(wheel, "start", q, q, modifier="cmd/ctrl")
        wait_for(lambda: runner.snapshot.push is not None, what="the follower's spring")
        assert runner.snapshot.push.body == "follower"
        c.drag(wheel, "end", q, q, modifier="cmd/ctrl")
        wait_for(lambda: runner.snapshot.push is None, what="its release")
    finally:
        c.close()


def test_the_force_cap_and_the_arena_hold_whatever_is_asked():
    world = World()
    m, d = world.model, world.data
    ego = m.body("ego/base_link").id
    p = world.state().ego[:3] + [0, 0, 0.1]
    world.grab("ego", p)
    for target in ([1e9, 0.0, 0.0], [0.0, 0.0, 1e9], [p[0] + 0.3, p[1], p[2]]):
        world.pull(target)
        world.step(STOP)
        n = float(np.linalg.norm(d.xfrc_applied[ego, :3]))
        assert n <= PUSH_MAX_FORCE * (1 + 1e-9)
        t = world.spring.target
        assert math.hypot(t[0], t[1]) <= WORLD_RADIUS + 1e-9 and 0.0 <= t[2] <= PUSH_MAX_HEIGHT
    assert n < PUSH_MAX_FORCE and n == pytest.approx(STIFFNESS * 0.3, rel=0.3)  # uncapped
    for bad in ([math.nan, 0, 0], [0, 0], "xyz"):
        with pytest.raises(ValueError):
            world.pull(bad)
    world.release()
    far = p + [PUSH_GRAB_RADIUS + 0.5, 0.0, 0.0]
    with pytest.raises(ValueError, match="not on the ego"):
        world.grab("ego", far)  # a far grab point would make a huge torque
    assert world.spring is None
    # 80 N cannot lift a robot: a second of pulling straight up leaves it on its wheels
    world.grab("ego", p)
    world.pull(p + [0, 0, 2.0])
    z0 = world.state().ego[2]
    for _ in range(50):
        world.step(STOP)
    assert abs(world.state().ego[2] - z0) < 0.03


def test_what_a_client_sends_is_checked(clocked):
    app, _ = clocked
    a = app.actions
    c, cid = join(app)
    try:
        p = grab_point(app, "payload")
        with pytest.raises(UserError):
            a.push_start(cid, "ground", p)  # not one of the server's bodies
        for bad in ([math.inf, 0, 0], [0, 0], None, ["x", 0, 0]):
            with pytest.raises(UserError):
                a.push_start(cid, "payload", bad)
            with pytest.raises(UserError):
                a.push_move(cid, bad)
        # A browser's grab far from the body is refused with a note, and holds nothing.
        node = node_of(app, "payload", "payload")
        far = p + [0.0, PUSH_GRAB_RADIUS + 1.0, 0.0]
        c.drag(node, "start", far, far)
        wait_for(lambda: any("not on the payload" in n.get("body", "")
                             for n in c.notifications), what="the refusal")
        wait_for(lambda: app.holdings.spring_holder is None, what="no holder")
        assert app.runner.snapshot.push is None
        # A drag with garbage coordinates changes nothing and the app lives on.
        c.send({"type": "SceneNodeDragMessage", "phase": "start", "name": node,
                "instance_index": None, "start_position": [1e400, 0, 0],
                "start_screen_pos": [0, 0], "end_position": [0, 0, 0],
                "end_screen_pos": [0, 0], "button": "left", "modifier": None, "owner": ""})
        app.runner.call(lambda r: None)
        assert app.runner.snapshot.push is None and app.runner.alive
    finally:
        c.close()


def test_the_grab_ends_on_hand_over_and_on_disconnect(clocked):
    app, clock = clocked
    runner = app.runner
    a, a_id = join(app)
    b, b_id = join(app)
    try:
        assert app.lock.owner == a_id
        app.actions.set_mode(a_id, "idle")
        app.actions.play(a_id)
        node = node_of(app, "ego")
        p = grab_point(app, "ego")
        b.drag(node, "start", p, p)  # B is not in control: refused, told why
        wait_for(lambda: any("grab" in n.get("body", "") for n in b.notifications),
                 what="B's refusal")
        assert runner.snapshot.push is None
        a.drag(node, "start", p, p)
        a.drag(node, "update", p, p + [0.5, 0, 0])
        wait_for(lambda: runner.snapshot.push is not None, what="A's grab")
        b.click("Take control")
        wait_for(lambda: runner.snapshot.push is None, what="the grab to end at the take-over")
        assert app.lock.owner == b_id and app.holdings.spring_holder is None
        wait_for(lambda: any("grab of the ego" in n.get("body", "") for n in b.notifications),
                 what="B's note of what ended")
        a.drag(node, "update", p, p + [0.5, 0, 0])  # A is still dragging: nothing happens
        advance_runner(runner, clock, 0.1)
        assert runner.snapshot.push is None and not runner.world.data.xfrc_applied.any()

        # B grabs and leaves mid-drag: the grab ends with it.
        b.drag(node, "start", p, p)
        b.drag(node, "update", p, p + [0.5, 0, 0])
        wait_for(lambda: runner.snapshot.push is not None, what="B's grab")
        b.close()
        wait_for(lambda: runner.snapshot.push is None, what="the grab to end on disconnect")
        advance_runner(runner, clock, 0.1)
        assert not runner.world.data.xfrc_applied.any() and app.holdings.spring_holder is None
        assert app.lock.owner == a_id and not app.ui_errors
    finally:
        a.close()
        b.close()
