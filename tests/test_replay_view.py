"""Issue 13, items 5 and 6, below the browser: a replay looks like a replay to everyone
(the banner on a second client), the replaying client's read-outs and plots follow the
replay's time, session lists refresh for every client when a recording closes, downloads
are saved on one click; the new plots (twists, robot distance, payload on the bars) come
from the simulation's own quantities and pause with the run. Real websocket clients
(:class:`~app.ui.wsclient.ProbeClient`) see what a browser would; the physics runs on a
clock only the test moves."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from app.paths import TrackedPath
from app.session.replay import Replay
from app.sim.state import payload_on_bars
from app.ui.history import COL, COLUMNS
from app.ui.plots import PLOTS
from app.ui.replay_view import replay_rows
from app.ui.server import App
from app.ui.text import md
from tests.support import FakeClock, advance_runner, wait_for
from tests.test_grab import join
from tests.test_ui import ROOT


@pytest.fixture()
def recording(tmp_path):
    paths_dir = tmp_path / "paths"
    paths_dir.mkdir()
    shutil.copy(ROOT / "paths" / "straight_5m.csv", paths_dir / "straight_5m.csv")
    clock = FakeClock()
    a = App(TrackedPath.from_file(paths_dir / "straight_5m.csv"), port=0,
            policy_file=str(tmp_path / "missing.pt"), paths_dir=str(paths_dir),
            verbose=False, load_policy_async=False, clock=clock,
            sessions_dir=str(tmp_path / "sessions")).start()
    yield a, clock
    a.stop()


def options(client, label: str) -> list[str]:
    return list(client.widgets[client.find(label, "GuiDropdownMessage")]["props"]["options"])


def banner(client) -> str:
    return next((t for t in client.texts() if "Replay of" in t), "")


def test_payload_on_bars_is_zero_when_centred_and_follows_a_slip():
    ego, fol = np.array([1.0, 2.0, 0, 0, 0, np.pi / 2]), np.array([1.0, 1.45, 0, 0, 0, 0])
    mid = np.array([1.0, 1.725, 0.5, 0, 0, 0])
    assert payload_on_bars(ego, fol, mid) == pytest.approx([0.0, 0.0])
    # 3 cm towards the ego (+y here), 2 cm to its right (+x)
    assert payload_on_bars(ego, fol, mid + [0.02, 0.03, 0, 0, 0, 0]) == pytest.approx(
        [0.03, -0.02])
    many = payload_on_bars(np.stack([ego] * 4), np.stack([fol] * 4), np.stack([mid] * 4))
    assert many.shape == (4, 2)


def test_plots_show_the_simulations_quantities_and_pause_with_the_run(recording):
    app, clock = recording
    runner = app.runner
    c, cid = join(app)
    try:
        app.actions.set_mode(cid, "baseline")
        app.actions.play(cid)
        advance_runner(runner, clock, 2.0)
        app.actions.pause(cid)
        h = runner.history()
        assert h.shape[1] == len(COLUMNS) and len(h) >= 90
        last = runner.episode.last
        s = runner.world.state()
        info = runner._last_step.info
        assert h[-1, COL["distance"]] == pytest.approx(last.obs[0, 0])
        assert h[-1, COL["slip_along"]:] == pytest.approx(s.payload_slip)
        assert h[-1, COL["cmd_ego_v"]:COL["cmd_ego_v"] + 2] == pytest.approx(info.ego_command)
        assert h[-1, COL["exec_follower_v"]:COL["exec_follower_v"] + 2] == pytest.approx(
            info.follower_twist)
        assert h[:, COL["exec_ego_v"]].max() > 0.1  # the baseline drove
        assert 0.5 < h[-1, COL["distance"]] < 0.7
        panel = app.panels[cid]
        v = panel.plots["v"]
        wait_for(lambda: v.data[0][-1] == pytest.approx(h[-1, 0]), what="the speed plot")
        assert len(v.data) == 5 and v.data[2][-1] == pytest.approx(h[-1, COL["exec_ego_v"]])
        assert {p.key for p in PLOTS} == set(panel.plots)
        # Paused: more UI syncs, nothing new to draw.
        sent = {k: p.data[0][-1] for k, p in panel.plots.items()}
        advance_runner(runner, clock, 1.0)
        panel.sync(runner.snapshot, force=True, history=runner.history())
        assert {k: p.data[0][-1] for k, p in panel.plots.items()} == sent
    finally:
        c.close()


def test_replay_banner_plots_session_lists_and_one_click_downloads(recording):
    app, clock = recording
    runner = app.runner
    a, a_id = join(app)
    b, b_id = join(app)
    try:
        app.actions.set_mode(a_id, "baseline")
        app.actions.play(a_id)
        advance_runner(runner, clock, 3.0)
        app.actions.pause(a_id)
        session = app.recorder.file.name
        assert session in options(b, "Session")  # (being recorded: listed, not downloadable)
        # A recording closes: every client's list gets the new one.
        a.click("Start a new recording")
        new = wait_for(lambda: app.recorder.file.name != session and app.recorder.file.name,
                       what="the new recording")
        wait_for(lambda: new in options(b, "Session"), what="B's list to refresh")
        assert session in options(b, "Session")

        # One click on Download: the file is sent to be saved at once (no link to click).
        b.set_value("Session", session, "GuiDropdownMessage")
        wait_for(lambda: app.panels[b_id].replay.file_dd.value == session, what="B's pick")
        b.click("Download", "CSV")
        d = wait_for(lambda: b.downloads, what="the download")[0]
        assert d["filename"].endswith(".csv") and d["save_immediately"] is True

        # A replays it: B (and A) see the banner, the session name escaped.
        a.set_value("Session", session, "GuiDropdownMessage")
        wait_for(lambda: app.panels[a_id].replay.file_dd.value == session, what="A's pick")
        a.click("Open")
        wait_for(lambda: banner(b) and banner(a), what="the replay banner on both clients")
        assert f"Replay of {md(session)} at t = " in banner(b)
        rp = app.panels[a_id].replay
        replay = Replay.load(app.sessions_dir / session)
        t1 = 1.0
        rp.seek(t1)
        i = replay.index_at(t1)
        wait_for(lambda: f"at t = {replay.times[i]:.1f} s" in banner(b), what="the banner's t")
        # ... and in the scene (a kiosk view without panels), as plain text
        assert app.scene._caption.text == f"Replay of {session} at t = {replay.times[i]:.1f} s"

        # A's plots and metrics follow the replay's time; B's stay live.
        pa, pb = app.panels[a_id], app.panels[b_id]
        live_t = runner.history()[-1, 0]
        pa.sync(runner.snapshot, force=True, history=runner.history())
        pb.sync(runner.snapshot, force=True, history=runner.history())
        assert pa.cte_plot.data[0][-1] == pytest.approx(replay.times[i])
        assert pb.cte_plot.data[0][-1] == pytest.approx(live_t) and live_t > replay.times[i]
        rows = replay_rows(replay, 0, i + 1)
        assert pa.plots["v"].data[1][-1] == pytest.approx(rows[-1, COL["cmd_ego_v"]])
        assert pa.plots["distance"].data[1][-1] == pytest.approx(replay.session.obs[i, 0])
        rmse = float(np.sqrt(np.mean(replay.session.errors[:i + 1, 0] ** 2)))
        assert pa.actions.runner.snapshot.metrics["cte_rmse"] != pytest.approx(rmse)
        assert f"{rmse:.3f}" in pa._written["metrics"]
        assert "**Replay**" in pa._written["status"] and "Replay" not in pb._written["status"]

        # Closed: the banner goes for everyone, A's plots are live again.
        rp._on_playback("Close")
        wait_for(lambda: not banner(b) and not banner(a), what="the banner to go")
        assert app.scene._caption is None
        pa.sync(runner.snapshot, force=True, history=runner.history())
        assert pa.cte_plot.data[0][-1] == pytest.approx(live_t)
        assert not app.ui_errors
    finally:
        a.close()
        b.close()


def test_metrics_of_many_steps_at_once_match_one_by_one():
    from app.metrics import TrackingMetrics

    rng = np.random.default_rng(3)
    rows = rng.normal(0.0, 2.0, size=(200, 5))  # heading errors beyond pi get wrapped
    one, many = TrackingMetrics(), TrackingMetrics()
    for r in rows:
        one.add(*r)
    many.add_many(*rows[:120].T)
    many.add_many(*rows[120:].T)
    many.add_many(*rows[:0].T)
    assert many.summary() == pytest.approx(one.summary())
    assert many.last == one.last
