"""Issue 11 against the real server: second real websocket clients (app.ui.wsclient's
ProbeClient) that send what a spectator or an attacker would, and what must not happen.

Every file is in tmp_path; every client talks to an App on a free port."""

from __future__ import annotations

import http.client
import shutil
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from app.limits import UPLOAD_MAX_BYTES
from app.paths import TrackedPath, save_path, straight
from app.safefiles import safe_filename
from app.ui.access import Access, AccessConfig
from app.ui.server import App
from app.ui.text import md, plain
from app.ui.wsclient import ProbeClient
from tests.support import wait_for, wait_for_gui

EVIL_NAME = """<iframe srcdoc="<script>top.document.title='PWNED'<&#47;script>">.csv"""
GOOD_CSV = b"x,y\n0,0\n1,0\n2,0.1\n3,0.1\n"


def make_app(tmp_path: Path, access: AccessConfig | None = None, sessions=True) -> App:
    paths_dir = tmp_path / "paths"
    paths_dir.mkdir(exist_ok=True)
    save_path(paths_dir / "straight_5m.csv", straight(5.0))
    return App(TrackedPath.from_file(paths_dir / "straight_5m.csv"), port=0,
               policy_file=str(tmp_path / "missing.pt"), paths_dir=str(paths_dir),
               verbose=False, load_policy_async=False,
               sessions_dir=str(tmp_path / "sessions") if sessions else None,
               access=access).start()


@pytest.fixture()
def app(tmp_path):
    a = make_app(tmp_path)
    yield a
    a.stop()


def join(app: App, token: str | None = None, **kw) -> tuple[ProbeClient, int]:
    """A connected ProbeClient and its client id, once its panel is built."""
    before = set(app.panels)
    c = ProbeClient(app.ws_url(token), **kw)
    cid = next(iter(wait_for(lambda: set(app.panels) - before, what="its panel")))
    wait_for(lambda: app.panels[cid]._owner_state is not None, what="its first sync")
    wait_for_gui(c, app)
    return c, cid


def leave(app: App, *clients: ProbeClient) -> None:
    n = len(app.server.get_clients()) - sum(not c.closed.is_set() for c in clients)
    for c in clients:
        c.close()
    wait_for(lambda: len(app.server.get_clients()) <= n, what="the clients to go")


def everything_seen(c: ProbeClient) -> str:
    with c._lock:
        return repr(c.widgets) + repr(c.notifications)


# ------------------------------------------------------------------ the helpers themselves
def test_escape_helper_and_file_name_reduction():
    assert "<" not in md(EVIL_NAME) and ">" not in md(EVIL_NAME)
    assert md("**bold** [x](javascript:y) | a") == \
        r"\*\*bold\*\* \[x\]\(javascript\:y\) \| a"
    assert plain("a\nb\x00c\u202ed") == "a b c d" and len(plain("x" * 500)) == 200
    reduced = safe_filename(EVIL_NAME)
    assert reduced.endswith(".csv") and set(reduced) <= set(
        "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._ -")
    assert safe_filename("../../etc/passwd") == "passwd"
    assert safe_filename("") == "upload.csv" and safe_filename("...") == "upload.csv"
    assert len(safe_filename("a" * 300 + ".csv")) <= 64


def test_which_binds_need_tokens():
    for host in ("127.0.0.1", "127.0.0.2", "::1", "localhost"):
        assert not Access(AccessConfig(host=host)).required, host
    for host in ("0.0.0.0", "::", "10.1.2.3", "192.168.0.7"):
        a = Access(AccessConfig(host=host))
        assert a.required and a.driver_token != a.viewer_token, host
    # A token given on loopback turns tokens on; tokens are checked for shape.
    assert Access(AccessConfig(token="a" * 20)).required
    with pytest.raises(ValueError, match="--token"):
        Access(AccessConfig(host="0.0.0.0", token="short"))
    with pytest.raises(ValueError, match="differ"):
        Access(AccessConfig(host="0.0.0.0", token="t" * 16, viewer_token="t" * 16))


# ------------------------------------------------------------------ 1. the dropdown trick
def test_session_and_path_dropdowns_only_open_the_servers_own_files(app, tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("root:SECRET-HASH:19000:0:99999:7:::\n")
    outside = tmp_path / "elsewhere" / "x.session.jsonl"
    outside.parent.mkdir()
    app.runner.set_mode("baseline").result(5)
    app.runner.play().result(5)
    wait_for(lambda: app.runner.snapshot.time > 0.5, what="a run to record")
    first = app.recorder.file
    app.new_recording()
    shutil.copy(first, outside)
    (app.sessions_dir / "link.session.jsonl").symlink_to(secret)
    driver, d_id = join(app)
    spy, s_id = join(app)
    try:
        assert app.lock.owner == d_id
        for c, cid in ((spy, s_id), (driver, d_id)):
            panel = app.panels[cid].replay
            panel.refresh()
            assert "link.session.jsonl" not in panel.sessions()
            for value in (str(secret), "../secret.txt", str(outside),
                          "../elsewhere/x.session.jsonl", "link.session.jsonl"):
                c.set_value("Session", value)
                wait_for(lambda v=value, p=panel: p.file_dd.value == v,
                         what="the value to arrive")
                for button in ("Open", ("Download", "CSV")):
                    if button == "Open":
                        c.click("Open")
                    else:
                        c.click(*button)
                    wait_for(lambda p=panel: "not one of the choices" in p.status.content,
                             what=f"{value} to be refused")
                    panel.status.content = "-"
                assert panel.replay is None
        # A path dropdown value outside paths/ is refused as well (even for the driver).
        driver.set_value("Path file", "../secret.txt")
        wait_for(lambda: app.panels[d_id].path_dd.value == "../secret.txt")
        driver.click("Load path")
        wait_for(lambda: any("not one of the choices" in n.get("body", "")
                             for n in driver.notifications), what="the refusal")
        assert app.runner.snapshot.path.source.endswith("straight_5m.csv")
        # Nothing of the secret reached anyone; nothing was sent as a download.
        for c in (driver, spy):
            assert "SECRET" not in everything_seen(c)
        assert app.runner.alive and not app.ui_errors
    finally:
        leave(app, driver, spy)


def test_oversized_sessions_are_refused_before_reading(app):
    huge = app.sessions_dir / "huge.session.jsonl"
    with open(huge, "wb") as fh:
        fh.truncate(300_000_000)  # sparse: nothing to read, too large to open
    driver, d_id = join(app)
    try:
        panel = app.panels[d_id].replay
        panel.refresh()
        driver.set_value("Session", "huge.session.jsonl")
        wait_for(lambda: panel.file_dd.value == "huge.session.jsonl")
        driver.click("Open")
        wait_for(lambda: "too large" in panel.status.content, what="the size refusal")
        assert panel.replay is None and app._live_scene
    finally:
        leave(app, driver)


# ------------------------------------------------------------------ 2. HTML in a file name
def test_an_html_file_name_is_reduced_and_escaped_for_everyone(app):
    driver, d_id = join(app)
    watcher, _ = join(app)
    try:
        driver.upload("Upload CSV (x,y)", EVIL_NAME, [GOOD_CSV])
        wait_for(lambda: app.runner.snapshot.path.source != "straight_5m.csv"
                 and not app.runner.snapshot.path.source.endswith("straight_5m.csv"),
                 what="the upload to become the path")
        source = app.runner.snapshot.path.source
        assert "<" not in source and ">" not in source and '"' not in source
        late, _ = join(app)  # a browser that joins later
        wait_for(lambda: any("waypoints" in t and "spacing" in t for t in late.texts()),
                 what="the path text")
        for c in (driver, watcher, late):
            seen = everything_seen(c)
            for bad in ("<iframe", "<script", "srcdoc=\""):
                assert bad not in seen, (bad, c)
        leave(app, late)
    finally:
        leave(app, driver, watcher)


# ------------------------------------------------------------------ 4. streamed uploads
def test_uploads_are_bounded_while_they_stream(app):
    driver, d_id = join(app)
    spy, s_id = join(app)
    gui = app.panels[d_id].client.gui
    before = app.runner.snapshot.path
    part = b"0" * (512 * 1024)
    try:
        # Declared small, streamed large: dropped once past the limit, parts after ignored.
        n = UPLOAD_MAX_BYTES // len(part) + 6
        driver.upload("Upload CSV (x,y)", "big.csv", [part] * n, declared=1000,
                      transfer="liar")
        wait_for(lambda: any("too large" in x.get("body", "") for x in driver.notifications),
                 what="the refusal while streaming")
        assert "liar" not in gui._current_file_upload_states
        # Declared too large: refused at the start, nothing buffered.
        driver.upload("Upload CSV (x,y)", "huge.csv", [part] * 3, declared=300_000_000,
                      transfer="huge")
        time.sleep(0.3)
        assert "huge" not in gui._current_file_upload_states
        # A never-finished upload from a client without control: refused at once.
        spy.upload("Upload CSV (x,y)", "spy.csv", [part] * 4, declared=5 * len(part),
                   transfer="spy")
        wait_for(lambda: any("Take control" in x.get("body", "") for x in spy.notifications),
                 what="the spectator's refusal")
        assert "spy" not in app.panels[s_id].client.gui._current_file_upload_states
        assert app.inbound.dropped_uploads >= 3
        assert app.runner.snapshot.path is before
        # The app is fine: a good upload still works.
        driver.upload("Upload CSV (x,y)", "ok.csv", [GOOD_CSV], transfer="ok")
        wait_for(lambda: app.runner.snapshot.path.source == "ok.csv", what="a good upload")
        assert app.runner.alive and not app.ui_errors
    finally:
        leave(app, driver, spy)


# ------------------------------------------------------------------ commands without control
def test_commands_without_control_change_nothing(app):
    driver, d_id = join(app)
    spy, s_id = join(app)
    try:
        assert app.lock.owner == d_id
        w = app.runner.world
        mu, mode = w.config.ground_friction, app.runner.snapshot.mode
        spy.click("Run", "Play")
        spy.click("Manual")
        spy.click("Idle")
        spy.click("Draw")
        spy.click("Add bump", "On path ahead")
        spy.set_value("Ground friction", 1.7)
        spy.set_value("Speed (x real time)", 4.0)
        spy.click("Start a new recording")
        spy.click("Pad", "▲")
        # Props no browser sends: viser would apply them; the server drops them.
        uuid = spy.find("Ground friction")
        spy.send({"type": "GuiUpdateMessage", "uuid": uuid,
                  "updates": {"disabled": False, "max": 99.0, "update_cb": "x"}})
        time.sleep(0.8)
        snap = app.runner.snapshot
        assert not snap.running and snap.mode == mode and not snap.bumps
        assert w.config.ground_friction == mu and snap.speed == 1.0
        assert not app.drawer.active
        assert app.inbound.dropped_props >= 3
        handle = app.panels[s_id].ground_mu
        assert handle.max == 2.0 and handle.disabled
        assert callable(handle._impl.update_cb[0])
        assert any("Take control" in x.get("body", "") for x in spy.notifications)
        # The driver's commands work.
        driver.click("Manual")
        driver.click("Run", "Play")
        wait_for(lambda: app.runner.snapshot.running and app.runner.snapshot.mode == "manual",
                 what="the driver's commands")
        assert app.runner.alive and not app.ui_errors
    finally:
        leave(app, driver, spy)


# ------------------------------------------------------------------ 3. tokens off loopback
def _http(app: App, path: str, headers: dict | None = None) -> http.client.HTTPResponse:
    conn = http.client.HTTPConnection("127.0.0.1", app.port, timeout=10)
    conn.request("GET", path, headers=headers or {})
    return conn.getresponse()


def test_a_token_is_needed_off_loopback_and_viewers_only_watch(tmp_path):
    app = make_app(tmp_path, AccessConfig(require_token=True), sessions=False)
    try:
        acc = app.access
        # No token or a wrong one: refused at the handshake, nothing at all is sent.
        for token in (None, "wrong-token-123456"):
            c = ProbeClient(app.ws_url(token))
            assert c.refused == 401 and not c.widgets, token
        assert not app.panels and not app.server.get_clients()
        page = _http(app, "/")
        assert page.status == 401 and b"Access link needed" in page.read()
        assert _http(app, "/index.html").status == 401
        # A link with the token: the page sets a cookie and drops the token from the URL.
        r = _http(app, f"/?token={acc.viewer_token}")
        assert r.status == 303 and r.getheader("Location") == "/"
        cookie = r.getheader("Set-Cookie").split(";")[0]
        assert "HttpOnly" in r.getheader("Set-Cookie")
        assert _http(app, "/", {"Cookie": cookie}).status == 200
        # The cookie opens the websocket for the page's own origin, not for another site's.
        own = {"Cookie": cookie, "Origin": f"http://127.0.0.1:{app.port}"}
        evil = ProbeClient(app.ws_url(), headers={**own, "Origin": "http://evil.example"})
        assert evil.refused == 403
        assert ProbeClient(app.ws_url(), headers={"Origin": own["Origin"]}).refused == 401
        mine, _ = join(app, headers=own)
        leave(app, mine)
        # Viewer: watches, cannot take control; driver: may.
        viewer, v_id = join(app, acc.viewer_token)
        assert app.lock.owner is None and app.role(v_id) == "viewer"
        viewer.click("Take control")
        wait_for(lambda: any("watching only" in x.get("body", "")
                             for x in viewer.notifications), what="the viewer's refusal")
        assert app.lock.owner is None
        assert any("view-only link" in t for t in viewer.texts())
        driver, d_id = join(app, acc.driver_token)
        assert app.lock.owner == d_id
        viewer.click("Run", "Play")
        time.sleep(0.3)
        assert not app.runner.snapshot.running
        assert app.url.endswith(f"/?token={acc.driver_token}")
        leave(app, driver, viewer)
    finally:
        app.stop()


def test_open_demo_lets_anyone_watch_but_not_drive(tmp_path):
    app = make_app(tmp_path, AccessConfig(require_token=True, open_demo=True),
                   sessions=False)
    try:
        anon, a_id = join(app)
        assert app.role(a_id) == "viewer" and app.lock.owner is None
        anon.click("Take control")
        time.sleep(0.3)
        assert app.lock.owner is None
        assert [w for w, _ in app.links()][-1] == "anyone may watch"
        leave(app, anon)
    finally:
        app.stop()


def test_loopback_refuses_other_sites_and_rebound_names(app):
    assert ProbeClient(app.ws_url(), headers={"Origin": "http://evil.example"}).refused == 403
    assert _http(app, "/", {"Host": "evil.example"}).status == 403
    ok = _http(app, "/")
    assert ok.status == 200 and ok.getheader("X-Frame-Options") == "DENY"


# ------------------------------------------------------------------ 5, 6. hand-over
def _drag(cid, phase, dx=0.0, grab=(0.0, 0.0, 0.75)):
    return SimpleNamespace(client_id=cid, phase=phase, start_position=grab,
                           end_position=(grab[0] + dx, grab[1], grab[2]))


def test_taking_control_ends_the_old_drivers_drag_and_spring(app):
    a, a_id = join(app)
    b, b_id = join(app)
    try:
        app.actions.set_mode(a_id, "manual")
        e = app.runner.snapshot.planar[0]
        grab = (e[0], e[1], 0.75)
        app.on_handle_drag(_drag(a_id, "start", grab=grab))
        app.on_handle_drag(_drag(a_id, "update", 0.4, grab))
        forward = pytest.approx((1.0, 0.0), abs=1e-3)
        wait_for(lambda: app.runner.snapshot.teleop_stick == forward, what="A's drag")
        time.sleep(0.8)  # longer than the 0.5 s timeout: the held drag keeps driving
        assert app.runner.snapshot.teleop_stick == forward
        p = tuple(app.runner.snapshot.payload_pos)
        app.on_payload_drag(SimpleNamespace(client_id=a_id, phase="start", start_position=p,
                                            end_position=p))
        wait_for(lambda: app.holdings.spring_holder == a_id)
        b.click("Take control")
        wait_for(lambda: app.runner.snapshot.teleop_stick == (0.0, 0.0), timeout=10,
                 what="A's drive to end at the take-over")
        assert app.lock.owner == b_id and app.runner.snapshot.push is None
        # B is told what it took over; A's late drag and release change nothing.
        wait_for(lambda: any("took over" in x.get("body", "") for x in b.notifications),
                 what="B's inherited-state note")
        assert any("Manual mode" in x["body"] for x in b.notifications)
        app.on_handle_drag(_drag(a_id, "update", 0.4, grab))
        app.on_handle_drag(_drag(a_id, "end", 0.4, grab))
        time.sleep(0.3)
        assert app.runner.snapshot.teleop_stick == (0.0, 0.0)
        wait_for(lambda: abs(app.runner.snapshot.ego_twist[0]) < 1e-3, timeout=20,
                 what="the pair to stop")
    finally:
        leave(app, a, b)


def test_take_control_clicked_while_the_panel_is_still_arriving_is_not_refused(
        app, monkeypatch):
    """The browser shows widgets as they arrive, so Take control can be clicked before the
    rest of the panel is sent; it used to be refused ("not connected") in that window."""
    import app.ui.server as server

    taken: list[int] = []

    class ClickedEarly(server.ClientPanel):
        def __init__(self, client, *args, **kw):
            super().__init__(client, *args, **kw)
            if app.lock.owner is not None:  # the second client clicks at once
                self._take(client.client_id)
                taken.append(client.client_id)

    a, a_id = join(app)
    monkeypatch.setattr(server, "ClientPanel", ClickedEarly)
    b, b_id = join(app)
    try:
        assert taken == [b_id] and app.lock.owner == b_id
        wait_for(lambda: app.panels[b_id]._owner_state is True, what="B's panel to say so")
        wait_for(lambda: app.panels[a_id]._owner_state is False, what="A's panel to watch")
    finally:
        leave(app, a, b)


def test_a_replay_ends_when_its_client_goes(app):
    app.runner.set_mode("baseline").result(5)
    app.runner.play().result(5)
    wait_for(lambda: app.runner.snapshot.time > 1.0, what="a run to record")
    first = app.recorder.file
    app.new_recording()
    a, a_id = join(app)
    b, b_id = join(app)
    try:
        panel = app.panels[a_id].replay
        panel.refresh()
        a.set_value("Session", first.name)
        wait_for(lambda: panel.file_dd.value == first.name)
        a.click("Open")
        wait_for(lambda: panel.replay is not None and not app._live_scene,
                 what="A's replay to hold the scene")
        a.click("Playback", "Play")
        wait_for(lambda: panel._thread is not None and panel._thread.is_alive())
        # B cannot draw into the scene meanwhile; A's tab closes without pressing Close.
        a.close()
        wait_for(lambda: app._live_scene, timeout=10, what="the live scene to come back")
        wait_for(lambda: app.lock.owner == b_id, what="control to pass on")
        wait_for(lambda: not panel._thread.is_alive(), timeout=10, what="the replay to stop")
        assert app.holdings.replay_holder is None
        ego = app.server.scene.get_handle_by_name("/ego/base_link")
        wait_for(lambda: abs(ego.position[0] - app.runner.snapshot.planar[0][0]) < 0.05,
                 what="live drawing to resume")
        # The note reaches B's websocket client asynchronously: wait for it.
        wait_for(lambda: any("took over" in x.get("body", "") for x in b.notifications),
                 what="B to be told what it took over")
    finally:
        leave(app, b)


# ------------------------------------------------------------------ 9. paths by mistake
def test_paths_users_make_by_mistake_are_refused_or_kept_whole(app):
    driver, d_id = join(app)
    a = app.actions
    try:
        before = app.runner.snapshot.path
        far = "x,y\n" + "".join(f"{1e9 + 0.1 * i},{1e9}\n" for i in range(50))
        for name, content, words in [
                ("far.csv", far, "from the origin"),
                ("tiny.csv", "x,y\n0,0\n0.08,0\n", "at least 1 m"),
                ("long.csv", "x,y\n" + "".join(f"{-900 + 0.4 * i},0\n" for i in range(4501))
                 + "".join(f"{900 - 0.4 * i},0.4\n" for i in range(4501)), "more than")]:
            driver.upload("Upload CSV (x,y)", name, [content.encode()], transfer=name)
            wait_for(lambda n=name, w=words: any(n in x.get("body", "") and w in x["body"]
                                                 for x in driver.notifications),
                     what=f"{name} to be refused")
        assert app.runner.snapshot.path is before
        # Two clicks 4 px apart (8 cm): refused, the drawing is kept.
        a.draw_start(d_id)
        a.draw_click(d_id, (0.0, 0.0, 5.0), (0.0, 0.0, -1.0))
        a.draw_click(d_id, (0.08, 0.0, 5.0), (0.0, 0.0, -1.0))
        with pytest.raises(ValueError, match="at least 1 m"):
            a.draw_finish(d_id)
        assert app.drawer.active and len(app.drawer.points) == 2
        # A sharp U-turn in three clicks keeps its turn (a loop at the far corner).
        a.draw_clear(d_id)
        for x, y in ((0.0, 0.0), (1.5, 0.0), (0.05, 0.07)):
            a.draw_click(d_id, (x, y, 5.0), (0.0, 0.0, -1.0))
        path = a.draw_finish(d_id)
        assert path.length > 3.0 and app.runner.snapshot.path is path
        assert any("loops around it" in n for n in app.drawer.notes)
        assert app.runner.alive and not app.ui_errors
    finally:
        leave(app, driver)
