"""Issue 13 in a real headless Chromium (Debian's, through Playwright): a Ctrl-drag on a
robot grabs it with the spring and pulls it, mouse-up lets go; while another client
replays a session, the browser shows the replay banner; a download is saved on one click.
The physics runs on a clock only the test moves."""

from __future__ import annotations

import contextlib
import time

import numpy as np
import playwright.sync_api as playwright_api
import pytest

from app.ui.wsclient import ProbeClient
from tests.support import FakeClock, advance_runner, wait_for_gui
from tests.support import wait_for as shared_wait_for
from tests.test_handover_browser import ARGS, CHROMIUM, canvas_box, straight_app, to_pixel


def wait_for(cond, timeout: float = 90.0, what: str = "condition"):
    """A generous hang guard: a browser on a busy machine can take long."""
    return shared_wait_for(cond, timeout, what, poll=0.05)


@pytest.fixture()
def app(tmp_path):
    a = straight_app(tmp_path, clock=FakeClock())
    yield a
    a.stop()


def test_ctrl_drag_grabs_a_robot_and_a_second_client_sees_the_replay(app):
    runner, clock = app.runner, app.runner.clock
    runner.set_mode("baseline").result(5)  # a short recorded run to replay
    runner.play().result(5)
    advance_runner(runner, clock, 1.0)
    runner.pause().result(5)
    runner.place_at_start().result(5)
    session = app.recorder.file.name
    app.new_recording()
    with playwright_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        other = None
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(90_000)  # a hang guard: the machine may be busy
            page.goto(app.url)
            page.get_by_text("You have control").wait_for(timeout=120_000)
            a_id = app.lock.owner
            close = page.locator("#webgl-software-rendering .mantine-Notification-closeButton")
            if close.count():  # viser's "software WebGL" notice (it covers no robot here)
                with contextlib.suppress(playwright_api.Error):
                    close.click(timeout=10_000)
            app.actions.set_mode(a_id, "idle")  # nothing drives: only the spring moves it
            app.actions.play(a_id)
            cam = app.panels[a_id].client.camera
            e0 = runner.world.state().ego.copy()
            t_set = time.time()
            cam.position = (e0[0] + 0.3, e0[1] - 2.2, 1.0)
            cam.look_at = (e0[0] + 0.3, e0[1], 0.35)
            wait_for(lambda: cam.update_timestamp > t_set
                     and abs(cam.position[1] - (e0[1] - 2.2)) < 1e-3
                     and abs(cam.position[2] - 1.0) < 1e-3, what="the browser's camera")
            views = app.scene.bodies
            torso = views.model.geom("ego/base_link_body_visual").id

            # 1. Ctrl-drag the ego forward (screen right is +x, its heading) and hold.
            def grabbed() -> bool:
                push = runner.snapshot.push
                return push is not None and push.target[0] > e0[0] + 0.2

            # What the server got of each gesture, for the failure message: whether the drag
            # reached it at all, was refused (and why), or stopped short.
            seen: list[str] = []
            on_drag, tell = app.grabs.on_drag, app.grabs.tell

            def watch_drag(event, body: str) -> None:
                seen.append(f"{event.phase} {body}")
                on_drag(event, body)

            def watch_tell(cid: int, text: str) -> None:
                seen.append(f"told {text!r}")
                tell(cid, text)

            app.grabs.on_drag, app.grabs.tell = watch_drag, watch_tell
            tries = 4
            for attempt in range(tries):
                # The browser hit-tests the drawn meshes at mouse-down: on a busy machine
                # the first gesture can come before the robot's mesh is drawn there, and
                # then no drag starts at all. Each try waits for two new frames (drawn from
                # the new camera) and measures the canvas again.
                page.evaluate("() => new Promise(r => requestAnimationFrame(() => "
                              "requestAnimationFrame(r)))")
                x0, y0 = to_pixel(cam, canvas_box(page, cam), views.data.geom_xpos[torso])
                page.mouse.move(x0, y0)
                page.keyboard.down("Control")
                page.mouse.down()
                page.mouse.move(x0 + 160, y0, steps=8)
                try:
                    wait_for(grabbed, timeout=30.0 if attempt < tries - 1 else 90.0,
                             what="the grab")
                    break
                except AssertionError:
                    if attempt == tries - 1:
                        push = runner.snapshot.push
                        raise AssertionError(
                            f"no grab in {tries} tries at ({x0:.0f}, {y0:.0f}) px; the server "
                            f"got {seen[-10:] or 'no drag event'}; push "
                            f"{np.round(push.target, 3).tolist() if push else None}") from None
                    seen.append(f"try {attempt + 2}")
                    page.mouse.up()
                    page.keyboard.up("Control")
                    wait_for(lambda: runner.snapshot.push is None, what="no grab left")
            assert runner.snapshot.push.body == "ego" and app.holdings.spring_holder == a_id
            advance_runner(runner, clock, 2.0)
            assert runner.world.state().ego[0] - e0[0] > 0.03  # pulled forward
            assert 0 < runner.snapshot.push.newtons <= 80.0 + 1e-6
            page.mouse.up()
            page.keyboard.up("Control")
            wait_for(lambda: runner.snapshot.push is None, what="mouse-up to let go")
            advance_runner(runner, clock, 0.1)
            assert not runner.world.data.xfrc_applied.any()

            # 2. Another client takes control and replays the session: the banner shows.
            other = ProbeClient(app.ws_url())
            wait_for_gui(other, app, "the other client's GUI")
            other.click("Take control")
            wait_for(lambda: app.lock.owner != a_id, what="the take-over")
            other.set_value("Session", session, "GuiDropdownMessage")
            wait_for(lambda: app.panels[app.lock.owner].replay.file_dd.value == session,
                     what="its pick")
            other.click("Open")
            wait_for(lambda: app.replay_view.banner(), what="the replay on the server")
            page.get_by_text(f"Replay of {session} at t =").wait_for(timeout=90_000)

            # 3. One click on CSV saves the file (no notification link to click).
            page.get_by_role("tab", name="Sessions").click()
            page.get_by_role("combobox", name="Session").click()
            page.get_by_role("option", name=session).click()
            wait_for(lambda: app.panels[a_id].replay.file_dd.value == session,
                     what="the browser's pick")
            with page.expect_download(timeout=90_000) as download:
                page.get_by_role("button", name="CSV", exact=True).click()
            assert download.value.suggested_filename.endswith(".csv")
            other.click("Playback", "Close")
            page.get_by_text("Replay of").wait_for(state="hidden", timeout=90_000)
            assert np.isfinite(runner.world.state().ego).all() and not app.ui_errors
        finally:
            if other is not None:
                other.close()
            browser.close()
