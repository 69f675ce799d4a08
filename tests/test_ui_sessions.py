"""The app records every run; sessions replay in the shared scene (drivers only) and
download as MCAP, ROS bag or CSV."""

from __future__ import annotations

import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest

from app.paths import TrackedPath
from app.session.replay import Replay
from app.ui.server import App
from tests.test_ui import ROOT, connect, wait_for


@pytest.fixture()
def recording_app(tmp_path):
    paths_dir = tmp_path / "paths"
    paths_dir.mkdir()
    shutil.copy(ROOT / "paths" / "straight_5m.csv", paths_dir / "straight_5m.csv")
    a = App(TrackedPath.from_file(paths_dir / "straight_5m.csv"), port=0,
            policy_file=str(tmp_path / "missing.pt"), paths_dir=str(paths_dir),
            verbose=False, load_policy_async=False,
            sessions_dir=str(tmp_path / "sessions")).start()
    yield a
    a.stop()


def test_app_records_replays_and_downloads(recording_app, tmp_path):
    app = recording_app
    a = app.actions
    c1, first = connect(app, 0)
    c2, second = connect(app, 1)
    try:
        a.set_mode(first, "baseline")
        a.play(first)
        wait_for(lambda: app.runner.snapshot.time > 1.0, what="the run to go")
        a.set_ground_friction(first, 0.5)
        wait_for(lambda: app.runner.snapshot.time > 1.5)
        first_file = app.recorder.file
        panel1, panel2 = app.panels[first], app.panels[second]
        assert panel2.new_rec.disabled and not panel1.new_rec.disabled  # drivers only
        new = app.new_recording()
        assert new != first_file and app.recorder.file == new
        # The closed session holds the run: 50 Hz samples, the friction event.
        replay = Replay.load(first_file)
        assert len(replay) >= 50
        kinds = [e.kind for e in replay.events_between(0.0, replay.duration + 1)]
        assert "config" in kinds or "ground_friction" in kinds, kinds
        panel1.replay.refresh()
        assert first_file.name in panel1.replay.file_dd.options
        # A watcher's replay is refused (it would take over everyone's scene).
        panel2.replay.refresh()
        panel2.replay.file_dd.value = first_file.name
        panel2.replay._guarded(panel2.replay.open_selected)
        assert panel2.replay.replay is None and "Not done" in panel2.replay.status.content
        assert app._live_scene
        # The driver replays it: the live scene pauses, frames are drawn, Close resumes.
        panel1.replay.file_dd.value = first_file.name
        panel1.replay._guarded(panel1.replay.open_selected)
        assert panel1.replay.replay is not None and not app._live_scene
        panel1.replay.seek(0.5 * panel1.replay.replay.duration)
        panel1.replay._guarded(lambda: panel1.replay._on_playback("Close"))
        assert app._live_scene
        # Anyone can download; the session being recorded is refused.
        sent = []
        client = SimpleNamespace(send_file_download=lambda name, data, **kw: sent.append((name,
                                                                                   data)))
        for fmt in ("MCAP", "ROS bag", "CSV"):
            panel2.replay._guarded(lambda fmt=fmt: panel2.replay._download(
                SimpleNamespace(client=client, target=SimpleNamespace(value=fmt))))
        assert [Path(n).suffix for n, _ in sent][:2] == [".mcap", ".bag"]
        assert all(len(d) > 1000 for _, d in sent)
        panel2.replay.refresh()
        panel2.replay.file_dd.value = app.recorder.file.name
        panel2.replay._guarded(lambda: panel2.replay._download(
            SimpleNamespace(client=client, target=SimpleNamespace(value="MCAP"))))
        assert "Not done" in panel2.replay.status.content and len(sent) == 3
        assert app.runner.alive and not app.ui_errors
    finally:
        c2.stop()
        c1.stop()
