"""The browser app in a real headless Chromium (Debian's, through Playwright).

One test walks through what a user does: select Baseline and play (the payload moves along
the path), draw a path with four clicks on the canvas (the server holds a path through the
clicked ground points), add a bump and change the ground friction (both reach MuJoCo).
Screenshots of each step go to ``test-artifacts/``; ``UPDATE_SCREENSHOT=1`` also refreshes
``docs/screenshot.png``.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import playwright.sync_api as playwright_api
import pytest

from app.model import scene as model_scene
from app.paths import TrackedPath
from app.ui.server import App
from tests.support import FakeClock, advance_runner, run_until
from tests.support import wait_for as shared_wait_for
from tests.test_handover_browser import canvas_box

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--disable-quic", "--no-first-run"]
ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "test-artifacts"

if not os.path.exists(CHROMIUM):  # fail, do not skip: `make system-deps` installs it
    pytest.fail(f"{CHROMIUM} is missing: apt-get install -y chromium (make system-deps)",
                pytrace=False)


def wait_for(cond, timeout: float = 60.0, what: str = "condition"):
    return shared_wait_for(cond, timeout, what, poll=0.05)


def rendered(page) -> None:
    """Wait until the page has drawn two more frames (what it shows is on the canvas)."""
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => "
                  "requestAnimationFrame(r)))")


def distance_to_polyline(p, pts: np.ndarray) -> float:
    a, b = pts[:-1], pts[1:]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
    return float(np.hypot(*(a + t[:, None] * ab - p).T).min())


def pixel_ray_ground(cam, u: float, v: float) -> np.ndarray:
    """Where the ray through canvas pixel (u, v) meets z = 0, from the client's reported
    camera (OpenCV convention: +z forward, +x right, +y down; fov is vertical)."""
    w, h = cam.image_width, cam.image_height
    f = (h / 2) / math.tan(cam.fov / 2)
    d_cam = np.array([(u - w / 2) / f, (v - h / 2) / f, 1.0])
    wq = np.asarray(cam.wxyz, dtype=float)
    from viser import transforms as vtf

    d = vtf.SO3(wq).as_matrix() @ d_cam
    o = np.asarray(cam.position, dtype=float)
    t = -o[2] / d[2]
    return (o + t * d)[:2]


@pytest.fixture()
def app(tmp_path):
    paths_dir = tmp_path / "paths"
    paths_dir.mkdir()
    for name in ("gradual_sine.csv", "straight_5m.csv"):
        shutil.copy(ROOT / "paths" / name, paths_dir / name)
    sys.setswitchinterval(0.001)
    # The physics and the teleop timeout run on a clock that only the test moves: the
    # simulation advances exactly as far as each step needs, however slow the page is.
    a = App(TrackedPath.from_file(paths_dir / "gradual_sine.csv"), port=0,
            policy_file=str(tmp_path / "no_policy.pt"), paths_dir=str(paths_dir),
            verbose=False, load_policy_async=False, clock=FakeClock()).start()
    yield a
    a.stop()


def test_browser_walkthrough(app):
    ARTIFACTS.mkdir(exist_ok=True)
    runner, clock = app.runner, app.runner.clock
    with playwright_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(90_000)  # a hang guard: the machine may be busy
            page.goto(app.url)
            page.get_by_text("You have control").wait_for(timeout=120_000)
            panel = wait_for(lambda: next(iter(app.panels.values()), None), what="a client")
            # viser's own "software WebGL" notice would cover the canvas.
            close = page.locator("#webgl-software-rendering .mantine-Notification-closeButton")
            if close.count():
                close.click()

            # 1. Baseline + Play: the payload moves along the path (the camera follows it).
            follow = page.locator('xpath=//label[text()="Camera follows the payload"]'
                                  '/ancestor::div[contains(@class,"mantine-Flex-root")][1]'
                                  '//input[@type="checkbox"]')
            follow.check()
            wait_for(lambda: panel._follow, what="camera follow on")
            start = app.runner.snapshot.payload_pos.copy()
            page.get_by_role("button", name="Baseline", exact=True).click()
            wait_for(lambda: app.runner.snapshot.mode == "baseline", what="baseline mode")
            page.get_by_role("button", name="Play", exact=True).click()
            wait_for(lambda: runner.snapshot.running, what="Play")
            run_until(runner, clock, lambda: runner.snapshot.progress > 1.0, limit=10.0,
                      what="the payload to move 1 m along the path")
            snap = app.runner.snapshot
            moved = float(np.hypot(*(snap.payload_pos[:2] - start[:2])))
            assert moved > 0.9
            path = snap.path
            assert distance_to_polyline(snap.payload_pos[:2], path.points) < 0.05
            assert snap.metrics["geo_cte_rmse"] < 0.05
            assert not snap.dropped
            # The UI thread moves the camera on its next pass (later on a busy machine);
            # the payload stands still meanwhile (the runner's clock is the test's).
            wait_for(lambda: np.hypot(*(np.asarray(panel.client.camera.look_at)[:2]
                                        - app.runner.snapshot.payload_pos[:2])) < 0.3,
                     what="the camera to follow the payload")
            advance_runner(runner, clock, 1.0)  # another second of plots
            rendered(page)
            page.screenshot(path=str(ARTIFACTS / "ui_1_baseline.png"))
            follow.uncheck()
            wait_for(lambda: not panel._follow, what="camera follow off")
            page.get_by_role("button", name="Pause", exact=True).click()
            wait_for(lambda: not app.runner.snapshot.running, what="pause")

            # 2. Draw mode: four clicks on a top-down view.
            page.get_by_role("tab", name="Path").click()
            t_draw = time.time()
            page.get_by_role("button", name="Draw", exact=True).click()
            wait_for(lambda: app.drawer.active, what="draw mode")
            cam = panel.client.camera
            pts = app.runner.snapshot.path.points
            centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
            # Draw switches to a top view of the path: wait until the browser has it, then
            # override it.
            wait_for(lambda: cam.update_timestamp > t_draw
                     and np.allclose(np.asarray(cam.look_at)[:2], centre, atol=1e-3),
                     what="the browser to report Draw's top view")
            t_set = time.time()
            cam.position = (2.0, -1e-3, 7.0)
            cam.look_at = (2.0, 0.0, 0.0)
            wait_for(lambda: cam.update_timestamp > t_set and abs(cam.position[2] - 7.0) < 1e-3
                     and abs(cam.look_at[0] - 2.0) < 1e-3,
                     what="the browser to report the top-down camera")
            # The browser reports its canvas with the camera, which may lag a layout change
            # (the tab switch): wait until it has the shape the page shows.
            box = canvas_box(page, cam)
            rendered(page)
            # A gentle zigzag in the part of the canvas that no panel covers (the GUI floats
            # at the right).
            fractions = [(0.06, 0.51), (0.22, 0.49), (0.38, 0.51), (0.54, 0.49)]
            targets = []
            for fu, fv in fractions:
                targets.append(pixel_ray_ground(cam, fu * cam.image_width, fv * cam.image_height))
                page.mouse.click(box["x"] + fu * box["width"], box["y"] + fv * box["height"])
                n = len(targets)
                wait_for(lambda n=n: len(app.drawer.points) >= n, timeout=10,
                         what=f"click {n} to reach the server")
            targets = np.array(targets)
            draft = app.drawer.draft()
            assert len(draft) == 4
            metres_per_pixel = 2 * 7.0 * math.tan(cam.fov / 2) / box["height"]  # page pixels
            assert np.abs(draft - targets).max() < 2 * metres_per_pixel, (draft, targets)
            wait_for(lambda: app.server.scene.get_handle_by_name("/draft/points") is not None,
                     what="the draft in the scene")
            rendered(page)
            page.screenshot(path=str(ARTIFACTS / "ui_2_drawing.png"))
            page.get_by_role("button", name="Finish", exact=True).click()
            wait_for(lambda: app.runner.snapshot.path.source == "drawn path",
                     what="the drawn path on the server")
            drawn = app.runner.snapshot.path
            assert np.allclose(drawn.points[0], draft[0], atol=1e-6)
            assert np.allclose(drawn.points[-1], draft[-1], atol=1e-6)
            # Each click is kept: the path passes near every one (the 0.8 m rounding of
            # these corners cuts them by up to ~0.14 m, depending on where the top view put
            # the clicks in the world; a dropped or moved corner is metres away).
            for t in targets:
                assert distance_to_polyline(t, drawn.points) < 0.2, t
            assert drawn.spacing == pytest.approx(0.005, rel=0.05)
            # The robots were placed at the new start.
            snap = app.runner.snapshot
            assert np.hypot(*(snap.payload_pos[:2] - targets[0])) < 0.05
            rendered(page)
            page.screenshot(path=str(ARTIFACTS / "ui_3_drawn_path.png"))

            # 3. A bump ahead and a new ground friction reach MuJoCo.
            page.get_by_role("tab", name="Disturb").click()
            page.get_by_role("button", name="On path ahead", exact=True).click()
            bumps = wait_for(lambda: app.runner.snapshot.bumps, what="a bump")
            i, bx, by, _, bh, _ = bumps[0]
            world = app.runner.world
            mocap = app.runner.call(
                lambda r: r.world.data.mocap_pos[
                    r.world.model.body_mocapid[r.world.model.body(f"bump{i}").id]].copy())
            assert np.allclose(mocap, [bx, by, bh - model_scene.BUMP_RADIUS], atol=1e-9)
            assert np.hypot(bx - targets[0][0], by - targets[0][1]) > 1.0  # ahead, on the path
            assert distance_to_polyline(np.array([bx, by]), drawn.points) < 1e-3
            row = page.locator('xpath=//label[text()="Ground friction"]/ancestor::div'
                               '[contains(@class,"mantine-Flex-root")][1]')
            field = row.locator("input.mantine-NumberInput-input")
            field.fill("0.35")
            field.press("Enter")
            ground = world.model.geom("ground").id
            wait_for(lambda: abs(world.model.geom_friction[ground, 0] - 0.35) < 1e-9,
                     what="ground friction 0.35 in MuJoCo")
            bump_geom = world.model.geom(f"bump{i}").id
            assert world.model.geom_friction[bump_geom, 0] == pytest.approx(0.35)
            page.get_by_role("tab", name="Run").click()
            page.get_by_role("button", name="Play", exact=True).click()
            wait_for(lambda: runner.snapshot.running, what="Play")
            run_until(runner, clock, lambda: runner.snapshot.progress > 0.4, limit=5.0,
                      what="the pair to start along the drawn path")
            rendered(page)
            page.screenshot(path=str(ARTIFACTS / "ui_4_disturbances.png"))

            # 4. W during the Baseline run changes nothing (a stray key must not end a demo)
            #    but a note; in Manual, picked on purpose, hold W: every keydown, auto-repeats
            #    included, refreshes the 0.5 s drive; releasing stops it. (The swiftshader
            #    page is too slow here to hold a key at a real repeat rate; test_ui.py holds
            #    the drive at 10 Hz server-side; the teleop page holds it for real,
            #    test_teleop_page.py.)
            page.keyboard.press("w")
            page.get_by_text("Keys drive in Manual mode").first.wait_for(timeout=30_000)
            assert app.runner.snapshot.mode == "baseline" and app.runner.snapshot.running
            assert app.runner.snapshot.teleop_stick == (0.0, 0.0)
            page.get_by_role("button", name="Manual", exact=True).click()
            wait_for(lambda: app.runner.snapshot.mode == "manual", what="Manual")
            yaw = app.runner.snapshot.planar[0][2]
            x0 = app.runner.snapshot.planar[0][:2].copy()
            drives = []
            real_drive = app.actions.drive

            def counting_drive(cid, forward, turn, hold=False):
                drives.append((forward, turn, hold))
                return real_drive(cid, forward, turn, hold)

            app.actions.drive = counting_drive
            try:
                page.keyboard.down("w")
                wait_for(lambda: app.runner.snapshot.mode == "manual"
                         and app.runner.snapshot.teleop_stick == (1.0, 0.0), what="W to drive")
                for _ in range(5):
                    page.keyboard.down("w")  # Playwright sends these with repeat = true
                page.keyboard.up("w")
                wait_for(lambda: len(drives) >= 6, what="the repeats to reach the server")
                assert set(drives) == {(1.0, 0.0, False)}
                # The keys reached the server with the runner's clock standing still: the
                # drive lasts the 0.5 s timeout of clock time from then, and stops.
                took = run_until(runner, clock,
                                 lambda: runner.snapshot.teleop_stick == (0.0, 0.0),
                                 limit=2.0, what="the drive to stop after the key is released")
                assert took == pytest.approx(0.5, abs=0.06)
                advance_runner(runner, clock, 0.5)  # the ramp down
            finally:
                app.actions.drive = real_drive
            moved = app.runner.snapshot.planar[0][:2] - x0
            assert moved @ np.array([math.cos(yaw), math.sin(yaw)]) > 0.08
            assert not app.ui_errors, app.ui_errors
            assert app.runner.alive
        finally:
            browser.close()
    if os.environ.get("UPDATE_SCREENSHOT"):
        (ROOT / "docs").mkdir(exist_ok=True)
        shutil.copy(ARTIFACTS / "ui_1_baseline.png", ROOT / "docs" / "screenshot.png")
