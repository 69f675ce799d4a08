"""Issue 11, hand-over in a real headless Chromium (Debian's, through Playwright): a
browser drags the drive ball and holds it; another client (a real websocket client) takes
control and the pair stops within the teleop timeout, whatever the browser does next. The
browser takes control back, opens a replay and its tab is closed without pressing Close:
the live scene comes back for everyone and control passes on, with a note of what the new
driver inherited."""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np
import playwright.sync_api as playwright_api
import pytest

from app.paths import TrackedPath, save_path, straight
from app.ui.scene import HANDLE_HEIGHT
from app.ui.server import App
from app.ui.wsclient import ProbeClient
from tests.support import wait_for, wait_for_gui

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--disable-quic", "--no-first-run"]
CANVAS = 'canvas[data-engine^="three.js"]'

if not os.path.exists(CHROMIUM):  # fail, do not skip: `make system-deps` installs it
    pytest.fail(f"{CHROMIUM} is missing: apt-get install -y chromium (make system-deps)",
                pytrace=False)


def canvas_box(page, cam) -> dict:
    """The canvas's box on the page, once the camera's report has caught up with the layout.

    viser reports the canvas's drawing buffer (``image_width``/``image_height``): the page
    box times its adaptive pixel ratio, 1 normally and down to 0.75 while frames are slow (a
    busy machine, software WebGL). So the report and the page agree in shape, not always in
    size; page points come from fractions of the reported image (:func:`to_pixel`)."""
    canvas = page.locator(CANVAS)

    def settled():
        box = canvas.bounding_box()
        sx, sy = cam.image_width / box["width"], cam.image_height / box["height"]
        return box if abs(sx - sy) < 0.01 and 0.7 < sx < 1.01 else None

    return wait_for(settled, what="the camera to report the canvas's shape")


def to_pixel(cam, box, p) -> tuple[float, float]:
    """Where world point ``p`` appears on the page, on the canvas at ``box`` of the client
    whose camera is ``cam`` (OpenCV convention: +z forward, +x right, +y down; fov is
    vertical; computed in the reported image, then scaled to the box)."""
    from viser import transforms as vtf

    r = vtf.SO3(np.asarray(cam.wxyz, dtype=float)).as_matrix()
    q = r.T @ (np.asarray(p, dtype=float) - np.asarray(cam.position, dtype=float))
    w, h = cam.image_width, cam.image_height
    f = (h / 2) / math.tan(cam.fov / 2)
    u, v = w / 2 + f * q[0] / q[2], h / 2 + f * q[1] / q[2]
    return box["x"] + u * box["width"] / w, box["y"] + v * box["height"] / h


def straight_app(tmp_path, **kwargs) -> App:
    """A started app on a 5 m straight path, no policy, files in ``tmp_path``."""
    paths_dir = tmp_path / "paths"
    paths_dir.mkdir()
    save_path(paths_dir / "straight_5m.csv", straight(5.0))
    sys.setswitchinterval(0.001)
    return App(TrackedPath.from_file(paths_dir / "straight_5m.csv"), port=0,
               policy_file=str(tmp_path / "no_policy.pt"), paths_dir=str(paths_dir),
               verbose=False, load_policy_async=False,
               sessions_dir=str(tmp_path / "sessions"), **kwargs).start()


@pytest.fixture()
def app(tmp_path):
    a = straight_app(tmp_path)
    yield a
    a.stop()


def test_handover_while_dragging_and_while_replaying(app):
    # A short recorded run to replay later.
    app.runner.set_mode("baseline").result(5)
    app.runner.play().result(5)
    wait_for(lambda: app.runner.snapshot.time > 1.0, what="a run to record")
    app.runner.pause().result(5)
    app.runner.place_at_start().result(5)
    session = app.recorder.file.name
    app.new_recording()
    with playwright_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        other = None
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(90_000)  # a hang guard: the machine may be busy
            # A fixed pixel ratio below 1 (what viser's adaptive one drops to on a busy
            # machine): the canvas's reported image is smaller than its page box.
            page.goto(app.url + "?fixedDpr=0.75")
            page.get_by_text("You have control").wait_for(timeout=30_000)
            a_id = app.lock.owner
            panel = app.panels[a_id]
            close = page.locator("#webgl-software-rendering .mantine-Notification-closeButton")
            if close.count():
                close.click()
            app.actions.set_mode(a_id, "manual")  # the drive ball shows in Manual mode
            cam = panel.client.camera
            t_set = time.time()
            ego = app.runner.snapshot.planar[0]
            cam.position = (ego[0] - 0.5, ego[1] - 2.5, 2.0)
            cam.look_at = (ego[0] + 0.3, ego[1], HANDLE_HEIGHT)
            wait_for(lambda: cam.update_timestamp > t_set
                     and abs(cam.position[2] - 2.0) < 1e-3, what="the browser's camera")
            time.sleep(0.5)
            box = canvas_box(page, cam)
            x0, y0 = to_pixel(cam, box, (ego[0], ego[1], HANDLE_HEIGHT))
            x1, _ = to_pixel(cam, box, (ego[0] + 0.8, ego[1], HANDLE_HEIGHT))

            # 1. The browser drags the ball forward and holds it still.
            page.mouse.move(x0, y0)
            page.mouse.down()
            page.mouse.move(x1, y0, steps=6)
            wait_for(lambda: app.holdings.drag_holder == a_id
                     and app.runner.snapshot.teleop_stick[0] > 0.15, what="the drag to drive")
            time.sleep(0.8)  # held still past the 0.5 s timeout: it keeps driving
            assert app.runner.snapshot.teleop_stick[0] > 0.15
            assert app.runner.snapshot.ego_twist[0] > 0.02

            # 2. Another client takes control: the drive ends within the timeout.
            other = ProbeClient(app.ws_url())
            b_id = wait_for(lambda: [c for c in app.panels if c != a_id], what="client B")[0]
            wait_for_gui(other, app, "B's GUI")
            other.click("Take control")
            wait_for(lambda: app.runner.snapshot.teleop_stick == (0.0, 0.0), timeout=60,
                     what="the drive to end at the take-over")
            assert app.lock.owner == b_id and app.holdings.drag_holder is None
            page.mouse.move(x1 + 40, y0, steps=3)  # A still dragging
            page.mouse.up()
            time.sleep(0.3)
            assert app.runner.snapshot.teleop_stick == (0.0, 0.0)
            wait_for(lambda: abs(app.runner.snapshot.ego_twist[0]) < 1e-3, timeout=60,
                     what="the pair to stop")
            page.get_by_text("Watching.").first.wait_for(timeout=10_000)

            # 3. A takes control back and replays the session in the shared scene.
            page.get_by_role("button", name="Take control").click()
            wait_for(lambda: app.lock.owner == a_id, what="A's control")
            page.get_by_role("tab", name="Sessions").click()
            page.get_by_role("combobox", name="Session").click()
            page.get_by_role("option", name=session).click()
            wait_for(lambda: panel.replay.file_dd.value == session, what="the selection")
            page.get_by_role("button", name="Open", exact=True).click()
            wait_for(lambda: panel.replay.replay is not None and not app._live_scene,
                     what="A's replay to hold the scene")
            assert app.holdings.replay_holder == a_id

            # 4. A's tab is closed without pressing Close.
            page.close()
            wait_for(lambda: app._live_scene, timeout=60, what="the live scene to come back")
            wait_for(lambda: app.lock.owner == b_id, timeout=60, what="control to pass to B")
            assert app.holdings.replay_holder is None and panel.replay.replay is None
            wait_for(lambda: any("took over" in n.get("body", "") for n in other.notifications),
                     what="B's note of what it inherited")
            assert app.runner.alive and not app.ui_errors
        finally:
            if other is not None:
                other.close()
            browser.close()
