"""Issue 13, hold-to-drive on the teleop page (/teleop) in a real headless Chromium (Debian's,
through Playwright), against the real server and MuJoCo.

The physics and the teleop's 0.5 s timeout run on a clock only the test moves
(tests/support.FakeClock): while a key or the pad is held, the test moves that clock on
0.1 s only after a fresh drive from the page has reached the server, so the 2 s hold is
2 s of simulated time however slowly the browser runs, and the stop after the key-up is
measured in simulated time. Nothing here asserts on wall-clock time."""

from __future__ import annotations

import asyncio
import concurrent.futures
import http.client
import json
import math
import os
import sys

import numpy as np
import playwright.sync_api as playwright_api
import pytest
import websockets

from app.paths import TrackedPath, save_path, straight
from app.ui.access import AccessConfig
from app.ui.server import App
from app.ui.teleop_link import BURST, SOCKET_PATH
from app.ui.wsclient import ProbeClient
from tests.support import FakeClock, advance_runner
from tests.support import wait_for as shared_wait_for

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--disable-quic", "--no-first-run",
        "--disable-background-timer-throttling", "--disable-renderer-backgrounding"]
CHUNK = 0.1  # s of clock time per step while held (the page refreshes before each)
STOP_WITHIN = 0.6  # s of simulated time from key-up to rest

if not os.path.exists(CHROMIUM):  # fail, do not skip: `make system-deps` installs it
    pytest.fail(f"{CHROMIUM} is missing: apt-get install -y chromium (make system-deps)",
                pytrace=False)

FAKE_PAD = """
(() => {
  const pad = { id: "Test pad (STANDARD GAMEPAD)", index: 0, connected: true,
    mapping: "standard", timestamp: 0, axes: [0, 0, 0, 0],
    buttons: Array.from({ length: 17 }, () => ({ pressed: false, touched: false, value: 0 })) };
  window.__pad = pad;
  window.__setPad = (axes, down, connected) => {
    pad.axes = axes;
    pad.buttons = pad.buttons.map((_, i) => {
      const on = down.includes(i);
      return { pressed: on, touched: on, value: on ? 1 : 0 };
    });
    pad.connected = connected;
    pad.timestamp += 1;
  };
  Object.defineProperty(navigator, "getGamepads", {
    configurable: true, value: () => [pad.connected ? pad : null, null, null, null] });
})();
"""
LB, B, Y, START = 4, 1, 3, 9


def run_async(make_coro):
    """Run a coroutine to its end in a thread of its own (Playwright's sync API keeps an
    event loop in this one)."""
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        return pool.submit(lambda: asyncio.run(make_coro())).result(300)


def wait_for(cond, timeout: float = 60.0, what: str = "condition"):
    return shared_wait_for(cond, timeout, what, poll=0.01)


def make_app(tmp_path, clock=None, access=None) -> App:
    paths_dir = tmp_path / "paths"
    paths_dir.mkdir(exist_ok=True)
    save_path(paths_dir / "straight_5m.csv", straight(5.0))
    sys.setswitchinterval(0.001)
    kw = {"clock": clock} if clock is not None else {}
    return App(TrackedPath.from_file(paths_dir / "straight_5m.csv"), port=0,
               policy_file=str(tmp_path / "no_policy.pt"), paths_dir=str(paths_dir),
               verbose=False, load_policy_async=False, access=access, **kw).start()


@pytest.fixture(scope="module")
def browser():
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture()
def clocked(tmp_path):
    clock = FakeClock()
    app = make_app(tmp_path, clock)
    yield app, clock
    app.stop()


def open_page(browser, url: str, init_script: str | None = None):
    """A fresh browser context on ``url`` (the teleop page), once it has the server's state."""
    ctx = browser.new_context(viewport={"width": 900, "height": 900})
    if init_script:
        ctx.add_init_script(init_script)
    page = ctx.new_page()
    page.set_default_timeout(90_000)  # a hang guard: the machine may be busy
    page.goto(url)
    page.wait_for_function("() => window.teleop && window.teleop.state !== null",
                           timeout=60_000)
    return ctx, page


def page_state(page) -> dict:
    return page.evaluate("() => window.teleop.state")


def ticks(page) -> int:
    return page.evaluate("() => window.teleop.stats.ticks")


def let_page_tick(page, n: int = 5) -> None:
    """Wait until the page has polled its inputs ``n`` more times (whatever it sends)."""
    t0 = ticks(page)
    wait_for(lambda: ticks(page) >= t0 + n, what=f"{n} page ticks")


def ego_xy(app) -> np.ndarray:
    return app.runner.snapshot.planar[0][:2].copy()


def forward_of(app) -> np.ndarray:
    yaw = app.runner.snapshot.planar[0][2]
    return np.array([math.cos(yaw), math.sin(yaw)])


def hold_and_sample(app, clock, seconds: float = 2.0) -> list[tuple[float, float, float]]:
    """While the page holds a drive: move the clock on CHUNK at a time, each time after a
    fresh drive from the page has reached the server. Returns (sim time, distance along
    the start heading, commanded ego speed) after each chunk."""
    link, runner = app.teleop_link, app.runner
    start, ahead = ego_xy(app), forward_of(app)
    samples = []
    for _ in range(round(seconds / CHUNK)):
        n = link.counts["moving"]
        wait_for(lambda n=n: link.counts["moving"] > n, what="a fresh drive from the page")
        advance_runner(runner, clock, CHUNK)
        snap = runner.snapshot
        assert snap.teleop_stick != (0.0, 0.0), "the drive stopped while held"
        samples.append((snap.time, float((ego_xy(app) - start) @ ahead), snap.ego_twist[0]))
    return samples


def assert_moved_throughout(samples, max_v: float) -> None:
    times = [s[0] for s in samples]
    assert times[-1] - times[0] == pytest.approx(CHUNK * (len(samples) - 1), abs=0.03)
    dist = [s[1] for s in samples]
    steps = np.diff(dist)  # 0.1 s apart; about 0.03 m at full speed (0.3 m/s)
    assert (steps > 0).all() and (steps[2:] > 0.015).all(), \
        f"the pair did not keep moving: {np.round(steps, 4)}"
    assert dist[-1] > 0.45  # about 0.3 m/s for 2 s, less the ramp up
    assert all(abs(s[2] - max_v) < 1e-6 for s in samples[4:])  # full stick after the ramp


def sim_time_to_rest(app, clock) -> float:
    """Move the clock on until both robots' commands are zero and they stand still;
    the simulated time that took."""
    runner = app.runner
    t0 = runner.snapshot.time
    prev = np.array([runner.snapshot.planar[i][:2] for i in (0, 1)])
    while True:
        advance_runner(runner, clock, 0.02, 0.02)
        snap = runner.snapshot
        now = np.array([snap.planar[i][:2] for i in (0, 1)])
        speed = np.linalg.norm(now - prev, axis=1).max() / 0.02
        prev = now
        if max(map(abs, (*snap.ego_twist, *snap.follower_twist))) < 1e-9 and speed < 0.02:
            return snap.time - t0
        assert snap.time - t0 < 2.0, "the pair has not stopped"


def released(app, before: int) -> None:
    """The page has sent a release and the drive has ended, with the clock standing still
    (so it is the release that ended it, not the 0.5 s timeout)."""
    link, clock_then = app.teleop_link, app.runner.clock()
    wait_for(lambda: link.counts["release"] > before, what="the page's release")
    wait_for(lambda: app.runner.snapshot.teleop_stick == (0.0, 0.0), what="the drive to end")
    assert app.runner.clock() == clock_then


# ------------------------------------------------------------------------------ keyboard
def test_one_key_down_drives_for_the_whole_hold_and_key_up_stops(clocked, browser):
    app, clock = clocked
    link, runner = app.teleop_link, app.runner
    ctx, page = open_page(browser, app.url + "/teleop")
    try:
        assert page_state(page)["control"]  # the first driver gets control
        page.get_by_text("You have control").wait_for()
        page.keyboard.down("w")  # no Manual yet: refused, nothing moves or switches
        wait_for(lambda: link.refused > 0, what="the refusal outside Manual")
        page.get_by_text("press Switch to Manual").first.wait_for()
        page.keyboard.up("w")
        assert runner.snapshot.mode == "baseline" and not runner.snapshot.running
        page.get_by_role("button", name="Switch to Manual").click()
        wait_for(lambda: runner.snapshot.mode == "manual", what="Manual")

        page.evaluate("() => { window.__prevented = [];"
                      " window.addEventListener('keydown', e => window.__prevented.push("
                      "[e.code, e.defaultPrevented])); }")
        page.keyboard.down("w")  # one key-down, no auto-repeat, held 2 s
        wait_for(lambda: runner.snapshot.running, what="the drive to start the run")
        samples = hold_and_sample(app, clock, 2.0)
        assert_moved_throughout(samples, runner.snapshot.teleop_max[0])
        assert page.evaluate("() => window.__prevented") == [["KeyW", True]]
        n = link.counts["release"]
        page.keyboard.up("w")
        released(app, n)
        took = sim_time_to_rest(app, clock)
        assert took <= STOP_WITHIN, f"stopped {took:.2f} s of sim time after key-up"
        assert link.counts["release"] == n + 1

        # Arrow keys drive too and do nothing else on the page (no scrolling, no focus).
        page.keyboard.down("ArrowLeft")
        wait_for(lambda: runner.snapshot.teleop_stick == (0.0, 1.0), what="ArrowLeft")
        n = link.counts["release"]
        page.keyboard.up("ArrowLeft")
        released(app, n)
        assert ["ArrowLeft", True] in page.evaluate("() => window.__prevented")
        # Losing focus lets go of a held key.
        page.keyboard.down("s")
        wait_for(lambda: runner.snapshot.teleop_stick == (-1.0, 0.0), what="S")
        n = link.counts["release"]
        page.evaluate("() => window.dispatchEvent(new Event('blur'))")
        released(app, n)
        page.keyboard.up("s")
        assert not link.errors and not app.ui_errors and runner.alive
    finally:
        ctx.close()


# ------------------------------------------------------------------------------ gamepad
def set_pad(page, axes=(0.0, 0.0, 0.0, 0.0), down=(), connected=True) -> None:
    page.evaluate("([a, d, c]) => window.__setPad(a, d, c)", [list(axes), list(down),
                                                             connected])


def test_gamepad_deadman_deadzone_stop_and_follower_mode(clocked, browser):
    app, clock = clocked
    link, runner = app.teleop_link, app.runner
    ctx, page = open_page(browser, app.url + "/teleop", FAKE_PAD)
    try:
        page.get_by_text("Test pad").first.wait_for()
        set_pad(page, down=[START])  # Start: Manual, on purpose
        wait_for(lambda: runner.snapshot.mode == "manual", what="Start to pick Manual")
        set_pad(page)
        runner.play().result(5)
        advance_runner(runner, clock, 1.0)  # the pair settles on its wheels at the start
        still = ego_xy(app)

        set_pad(page, axes=(0.0, -1.0, 0.0, 0.0))  # stick full forward, deadman released
        let_page_tick(page)
        advance_runner(runner, clock, 1.0)
        set_pad(page, axes=(0.05, -0.06, 0.0, 0.0), down=[LB])  # deadman, stick in deadzone
        let_page_tick(page)
        advance_runner(runner, clock, 1.0)
        assert link.counts["moving"] == 0 and link.counts["drive"] == 0
        assert page.evaluate("() => window.teleop.stats.drives") == 0
        assert np.linalg.norm(ego_xy(app) - still) < 0.005
        assert runner.snapshot.teleop_stick == (0.0, 0.0)
        assert runner.snapshot.ego_twist == (0.0, 0.0)

        set_pad(page, axes=(0.0, -1.0, 0.0, 0.0), down=[LB])  # deadman + stick: drive
        assert_moved_throughout(hold_and_sample(app, clock, 2.0), runner.snapshot.teleop_max[0])
        n = link.counts["release"]
        set_pad(page, axes=(0.0, -1.0, 0.0, 0.0))  # deadman let go, stick still pushed
        released(app, n)
        took = sim_time_to_rest(app, clock)
        assert took <= STOP_WITHIN, f"stopped {took:.2f} s of sim time after the deadman"

        set_pad(page, axes=(-0.7, 0.0, 0.0, 0.0), down=[LB])  # left: turn left, scaled
        wait_for(lambda: runner.snapshot.teleop_stick[1] > 0.6, what="the turn")
        assert runner.snapshot.teleop_stick == (0.0, pytest.approx((0.7 - 0.1) / 0.9, abs=2e-3))
        n = link.counts["release"]
        set_pad(page, axes=(-0.7, 0.0, 0.0, 0.0), down=[LB], connected=False)  # unplugged
        released(app, n)
        set_pad(page, axes=(0.0, -1.0, 0.0, 0.0), down=[LB])  # back, LB still held: latched
        let_page_tick(page)
        assert runner.snapshot.teleop_stick == (0.0, 0.0)
        set_pad(page, axes=(0.0, -1.0, 0.0, 0.0))  # let go of LB and press it again
        let_page_tick(page, 2)
        set_pad(page, axes=(0.0, -1.0, 0.0, 0.0), down=[LB])
        wait_for(lambda: runner.snapshot.teleop_stick == (1.0, 0.0), what="driving again")

        set_pad(page, axes=(0.0, -1.0, 0.0, 0.0), down=[LB, B])  # B: STOP
        wait_for(lambda: link.counts["stop"] == 1, what="STOP")
        assert runner.snapshot.teleop_stick == (0.0, 0.0)
        let_page_tick(page)  # LB and the stick still held: STOP latched them
        assert runner.snapshot.teleop_stick == (0.0, 0.0)
        set_pad(page, down=[Y])  # Y: the next follower mode
        wait_for(lambda: runner.snapshot.follower_mode == "relative", what="the follower mode")
        set_pad(page)
        assert not link.errors and not app.ui_errors and runner.alive
    finally:
        ctx.close()


# ------------------------------------------------------------------------------ the lock
def test_a_page_without_control_cannot_drive_until_it_takes_control(clocked, browser):
    app, clock = clocked
    link, runner = app.teleop_link, app.runner
    tab = ProbeClient(app.ws_url())  # a browser tab of the main page: it has control
    wait_for(lambda: app.lock.owner is not None and app.lock.owner >= 0, what="the tab")
    tab_id = app.lock.owner
    ctx, page = open_page(browser, app.url + "/teleop")
    try:
        wait_for(lambda: any('href="/teleop"' in t for t in tab.texts()),
                 what="the main panel's link to the teleop page")
        app.actions.set_mode(tab_id, "manual")
        state = page_state(page)
        tab_name = app.names.name(tab_id)  # a random two-word name (app/ui/names.py)
        assert not state["control"] and state["may_take"] and state["owner"] == tab_name
        page.get_by_text(f"{tab_name} has control").wait_for()
        page.keyboard.down("w")
        wait_for(lambda: link.refused > 0, what="the refusal")
        page.get_by_text("another client has control").first.wait_for()
        page.keyboard.up("w")
        assert runner.snapshot.teleop_stick == (0.0, 0.0) and not runner.snapshot.running

        page.get_by_role("button", name="Take control").click()
        wait_for(lambda: app.lock.owner == -1, what="the page to take control")
        wait_for(lambda: any("teleop page 1** has control" in t for t in tab.texts()),
                 what="the tab to be told")
        page.keyboard.down("w")
        wait_for(lambda: runner.snapshot.teleop_stick == (1.0, 0.0), what="the page driving")
        refused = link.refused
        tab.click("Take control")  # taken back while W is held: the drive ends now
        wait_for(lambda: app.lock.owner == tab_id, what="the tab to take control back")
        wait_for(lambda: runner.snapshot.teleop_stick == (0.0, 0.0), what="the drive to end")
        wait_for(lambda: link.refused > refused + 2, what="the page's drives refused")
        assert runner.snapshot.teleop_stick == (0.0, 0.0)
        page.get_by_text(f"{tab_name} has control").wait_for()
        page.keyboard.up("w")

        page.get_by_role("button", name="Take control").click()  # and again; then it leaves
        wait_for(lambda: app.lock.owner == -1, what="the page to take control")
        page.keyboard.down("w")
        wait_for(lambda: runner.snapshot.teleop_stick == (1.0, 0.0), what="the page driving")
        ctx.close()  # the page goes with W held: the drive ends at once, control passes on
        wait_for(lambda: app.lock.owner == tab_id, what="control back to the tab")
        assert runner.snapshot.teleop_stick == (0.0, 0.0)
        assert not link.errors and not app.ui_errors
    finally:
        ctx.close()
        tab.close()


def _get(app, path: str) -> http.client.HTTPResponse:
    conn = http.client.HTTPConnection("127.0.0.1", app.port, timeout=10)
    conn.request("GET", path)
    return conn.getresponse()


def _ws_refused(app, path: str) -> int | None:
    async def go():
        try:
            async with websockets.connect(f"ws://127.0.0.1:{app.port}{path}"):
                return None
        except websockets.InvalidStatus as exc:
            return exc.response.status_code
    return run_async(go)


def test_a_viewer_link_watches_only_and_no_link_gets_nothing(tmp_path, browser):
    acc = AccessConfig(token="driver-token-0123456789", viewer_token="viewer-token-0123456789")
    app = make_app(tmp_path, access=acc)
    runner, link = app.runner, app.teleop_link
    base = f"http://127.0.0.1:{app.port}"
    try:
        assert _get(app, "/teleop").status == 401
        assert _get(app, "/teleop/teleop.js").status == 401
        assert _ws_refused(app, SOCKET_PATH) == 401
        r = _get(app, f"/teleop?token={acc.viewer_token}")
        assert r.status == 303 and r.getheader("Location") == "/teleop"
        assert "HttpOnly" in r.getheader("Set-Cookie")
        assert _get(app, f"/teleop?token={acc.token}").getheader("Location") == "/teleop"

        vctx, viewer = open_page(browser, f"{base}/teleop?token={acc.viewer_token}")
        dctx, driver = open_page(browser, f"{base}/teleop?token={acc.token}")
        try:
            assert viewer.url == f"{base}/teleop"  # the token left the address bar
            v = page_state(viewer)
            assert v["role"] == "viewer" and not v["control"] and not v["may_take"]
            viewer.get_by_text("view-only link").wait_for()
            assert viewer.get_by_role("button", name="Take control").is_hidden()
            wait_for(lambda: page_state(driver)["control"], what="the driver page's control")
            driver.get_by_role("button", name="Switch to Manual").click()
            wait_for(lambda: runner.snapshot.mode == "manual", what="Manual")

            # The viewer sends what it likes over its own websocket (its cookie goes along).
            replies = viewer.evaluate("""() => new Promise((resolve) => {
                const ws = new WebSocket(`ws://${location.host}/teleop/ws`);
                const got = [];
                ws.onmessage = (e) => { const m = JSON.parse(e.data);
                  if (m.type === 'error') got.push(m.text);
                  if (got.length >= 3) { ws.close(); resolve(got); } };
                ws.onopen = async () => {
                  for (const m of [{type: 'take'}, {type: 'drive', forward: 1, turn: 0},
                                   {type: 'mode', mode: 'manual'}]) {
                    ws.send(JSON.stringify(m));
                    await new Promise(r => setTimeout(r, 400));
                  } };
            })""")
            assert "watching only" in replies[0] and len(replies) == 3
            assert app.lock.owner == -2  # the driver page (the viewer page is -1)
            viewer.keyboard.down("w")
            n = link.refused
            wait_for(lambda: link.refused > n + 1, what="the viewer's drives refused")
            assert runner.snapshot.teleop_stick == (0.0, 0.0) and not runner.snapshot.running
            viewer.keyboard.up("w")
            driver.keyboard.down("w")  # the driver link drives
            wait_for(lambda: runner.snapshot.teleop_stick == (1.0, 0.0), what="the driver")
            driver.keyboard.up("w")
        finally:
            vctx.close()
            dctx.close()
        assert not link.errors and not app.ui_errors
    finally:
        app.stop()


# ------------------------------------------------------------------------------ bad input
def test_bad_websocket_messages_are_refused_or_clamped_and_the_app_lives_on(clocked):
    app, clock = clocked
    link, runner = app.teleop_link, app.runner
    link.clock = clock  # the message allowance stands still with the test's clock
    url = f"ws://127.0.0.1:{app.port}{SOCKET_PATH}"
    bad = ["not json", '{"type": "drive", "forward": NaN, "turn": 0}',
           '{"type": "drive", "forward": 1e400, "turn": 0}',
           '{"type": "drive", "forward": 1, "turn": 0, "hold": true}',
           '{"type": "teleport", "x": 5}', '{"type": "mode", "mode": "policy"}',
           '{"type": "drive", "forward": "1", "turn": 0}', "[" * 300, b"\x00\x01binary",
           json.dumps({"type": "stop", "pad": "x" * 5000})]

    async def talk() -> tuple[list[str], tuple]:
        errors = []
        async with websockets.connect(url) as ws:
            for m in bad:
                await ws.send(m)
                while True:  # one error each (the page's states come in between)
                    reply = json.loads(await asyncio.wait_for(ws.recv(), 30))
                    if reply["type"] == "error":
                        errors.append(reply["text"])
                        break
                await asyncio.sleep(0.3)  # errors to one page are spaced 0.25 s apart
            await ws.send(json.dumps({"type": "mode", "mode": "manual"}))
            await ws.send(json.dumps({"type": "drive", "forward": 1e308, "turn": -9e9}))
            await asyncio.to_thread(
                wait_for, lambda: runner.snapshot.teleop_stick != (0.0, 0.0), 30, "a drive")
            stick = runner.snapshot.teleop_stick
            for _ in range(200):  # a flood: most are dropped, none does harm
                await ws.send(json.dumps({"type": "drive", "forward": 0.5, "turn": 0}))
            await ws.send(json.dumps({"type": "release"}))  # always honoured
            await asyncio.to_thread(wait_for, lambda: link.counts["release"] == 1, 30,
                                    "the release after the flood")
        return errors, stick

    errors, stick = run_async(talk)
    assert len(errors) == len(bad) and all("\n" not in e for e in errors)
    assert stick == (1.0, -1.0)  # huge values clamped to the stick's range
    # the bad ones, and the flood beyond the allowance (the mode and the first drive used 2)
    assert link.counts["drive"] == BURST - 1
    assert link.rejected == len(bad) + 200 - (BURST - 2)
    assert runner.snapshot.teleop_stick == (0.0, 0.0)

    async def oversized() -> int | None:  # past the server's message limit: disconnected
        async with websockets.connect(url, max_size=None) as ws:
            await ws.send("x" * (3 * 1024 * 1024))
            try:
                while True:
                    await asyncio.wait_for(ws.recv(), 30)
            except websockets.ConnectionClosed as exc:
                return exc.rcvd.code if exc.rcvd else None

    assert run_async(oversized) == 1009
    wait_for(lambda: not link.sessions and app.lock.owner is None, what="the pages to go")
    assert runner.alive and not link.errors and not app.ui_errors
    advance_runner(runner, clock, 0.1)  # the physics still steps
    assert _get(app, "/teleop").status == 200
