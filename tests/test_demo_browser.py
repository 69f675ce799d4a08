"""Demo mode's kiosk page in a real headless Chromium: what a big screen shows with
``--demo`` (the title, the caption and live errors; the controls folded, the metrics hidden;
the camera on the pair), and the caption following the demo to its second lap. The physics
runs on a clock only the test moves. A screenshot goes to ``test-artifacts/``."""

from __future__ import annotations

import sys

import numpy as np
import playwright.sync_api as playwright_api
import pytest

from app.paths import TrackedPath, straight
from app.ui.server import App
from tests.support import FakeClock
from tests.test_demo import run_demo_until
from tests.test_ui_browser import ARGS, ARTIFACTS, CHROMIUM, rendered, wait_for


@pytest.fixture()
def kiosk_app(tmp_path):
    sys.setswitchinterval(0.001)
    a = App(TrackedPath(straight(2.0), "short_straight.csv"), port=0,
            policy_file=str(tmp_path / "no_policy.pt"), paths_dir=str(tmp_path),
            verbose=False, load_policy_async=False, clock=FakeClock(), kiosk=True).start()
    a.demo.pause_s = 0.5
    yield a
    a.stop()


def test_kiosk_page_shows_the_demo_and_follows_it(kiosk_app):
    app = kiosk_app
    runner, clock = app.runner, app.runner.clock
    app.demo.set(on=True, controller="baseline").result(5)
    ARTIFACTS.mkdir(exist_ok=True)
    with playwright_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 720})
            page.set_default_timeout(90_000)  # a hang guard: the machine may be busy
            page.goto(app.url)
            page.get_by_text("Two Diablo robots carrying a payload").wait_for(timeout=120_000)
            page.get_by_text("Baseline (pure pursuit) · path short_straight.csv").wait_for(
                timeout=60_000)
            page.get_by_text("CTE").first.wait_for(timeout=60_000)
            # viser's own "software WebGL" notice would cover the caption.
            close = page.locator("#webgl-software-rendering .mantine-Notification-closeButton")
            if close.count():
                close.click()
            # Folded: no controls, no metrics over the canvas.
            assert not page.get_by_role("button", name="STOP").is_visible()
            assert not page.get_by_text("Cross-track error (m)").is_visible()
            panel = next(iter(app.panels.values()))
            assert panel.demo.kiosk and panel.demo.camera.mode == "kiosk"
            # The camera chases the pair: it looks at the payload.
            run_demo_until(runner, clock, lambda: runner.snapshot.progress > 0.5, limit=10.0)
            cam = panel.client.camera
            wait_for(lambda: np.hypot(*(np.asarray(cam.look_at)[:2]
                                        - runner.snapshot.payload_pos[:2])) < 0.05,
                     what="the camera on the payload")
            # No one touches it: the lap ends, the demo starts the next one.
            run_demo_until(runner, clock, lambda: app.demo.state.laps >= 1
                           and runner.snapshot.running, limit=40.0)
            page.get_by_text("lap 2").wait_for(timeout=60_000)
            rendered(page)
            page.screenshot(path=str(ARTIFACTS / "demo_kiosk.png"))
        finally:
            browser.close()
    assert not app.ui_errors and not runner.ticker_errors
