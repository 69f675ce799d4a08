"""Session recording, the session file, export errors and replay (no ROS needed)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from app.__main__ import main as app_main
from app.control.base import IdleController
from app.control.baseline import BaselineController
from app.episode import Episode, sim_config_for
from app.paths import TrackedPath
from app.session.export import ExportError, export_session
from app.session.format import SessionBusy, SessionError, is_being_recorded, load_session
from app.session.recorder import Recorder, RecorderError
from app.session.replay import Replay
from app.sim.world import World
from app.task import TaskConfig
from tests.support import wait_for

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "paths" / "straight_5m.csv"
SINE = ROOT / "paths" / "gradual_sine.csv"


def _episode(path_file=STRAIGHT, controller=None) -> Episode:
    path = TrackedPath.from_file(path_file)
    world = World(sim_config_for(path))
    return Episode(world, path, controller or BaselineController(path),
                   TaskConfig.for_evaluation(path))


def record_demo(file, steps: int = 150) -> Path:
    """A short baseline run with one of each kind of event."""
    ep = _episode()
    rec = Recorder(file)
    rec.attach(ep)
    for k in range(steps):
        if k == 20:
            ep.set_controller(BaselineController(ep.path))
        if k == 40:
            ep.world.set_ground_friction(0.6)
            ep.event("ground_friction", value=0.6)
        if k == 60:
            ep.world.add_bump(2.0, 0.0, 0.0, 0.03, 1.2)
            ep.event("bump_added", x=2.0, y=0.0)
        if k == 80:
            ep.world.set_payload_friction(0.5)
        ep.step()
    rec.close()
    return Path(file)


def _gapless(t: np.ndarray) -> bool:
    return bool(len(t) > 1 and np.allclose(np.diff(t), 0.02, atol=1e-6))


# ------------------------------------------------------------------------------ recording
def test_eval_record_writes_a_complete_session(tmp_path, capsys):
    out = tmp_path / "eval.session.jsonl"
    rc = app_main(["eval", "--path", str(STRAIGHT), "--record", str(out), "--json"])
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    s = load_session(out)
    assert s.complete and not s.warnings
    assert len(s) == result["steps"] and s.footer["samples"] == result["steps"]
    assert _gapless(s.t) and abs(s.t[0] - 0.02) < 1e-9
    np.testing.assert_allclose(s.t, s.sim_t)
    # The commanded ego twist is the action's ego part; poses and errors are recorded.
    np.testing.assert_allclose(s.cmd_ego, s.action[:, :2])
    assert s.ego.shape == (len(s), 6) and s.obs.shape == (len(s), 17)
    assert np.isfinite(s.errors).all() and np.isfinite(s.cmd_follower).all()
    assert s.header["controller"] == "baseline" and len(s.header["path"]["points"]) > 100
    assert s.header["config"]["payload"] == "S1"
    # The recorded errors are the ones eval reports.
    cte = s.errors[:, 0]
    assert abs(float(np.sqrt(np.mean(cte ** 2))) - result["cte_rmse"]) < 1e-5
    assert not is_being_recorded(out)


def test_recorder_records_events_and_scene_changes(tmp_path):
    file = record_demo(tmp_path / "demo.session.jsonl")
    s = load_session(file)
    kinds = [e.kind for e in s.events]
    for kind in ("mode", "ground_friction", "bump_added", "config", "bumps"):
        assert kind in kinds, kinds
    changed = {k for e in s.events if e.kind == "config" for k in e.data["changed"]}
    assert {"ground_friction", "payload_friction"} <= changed
    mode = next(e for e in s.events if e.kind == "mode")
    assert mode.index == 20 and abs(mode.t - 0.4) < 1e-6 and mode.data["controller"]
    replay = Replay(s)
    assert replay.scene_at(0.1)["ground_friction"] == pytest.approx(0.8)
    assert replay.scene_at(0.1)["bumps"] == []
    later = replay.scene_at(2.0)
    assert later["ground_friction"] == pytest.approx(0.6)
    assert len(later["bumps"]) == 1 and later["bumps"][0]["x"] == pytest.approx(2.0)
    assert later["payload_size"] == pytest.approx([1.75, 0.14, 0.06])


def test_recorder_records_payload_changes_path_changes_and_drops(tmp_path):
    ep = _episode()
    rec = Recorder(tmp_path / "drop.session.jsonl")
    rec.attach(ep)
    ep.step()
    ep.world.set_payload("S2")
    ep.set_path(TrackedPath(np.column_stack([np.linspace(0, 3, 50), np.zeros(50)]), "line3"))
    for _ in range(400):  # the follower backs away: the payload falls
        ep.step(np.array([0.5, 0.0, -0.5, 0.0, 0.0]))
        if ep.world.state().dropped:
            break
    for _ in range(5):
        ep.step(np.zeros(5))
    rec.close()
    s = load_session(tmp_path / "drop.session.jsonl")
    kinds = [e.kind for e in s.events]
    assert kinds.count("dropped") == 1 and "path" in kinds
    payload = [e for e in s.events if e.kind == "config" and "payload_size" in e.data["changed"]]
    assert payload and payload[0].data["changed"]["payload_size"] == pytest.approx([1.0, 0.08,
                                                                                   0.2])
    assert s.dropped[-1] and not s.dropped[0]
    replay = Replay(s)
    assert len(replay.path_at(replay.duration)) == 50
    assert len(replay.path_at(0.0)) > 50
    assert replay.scene_at(replay.duration)["payload_size"] == pytest.approx([1.0, 0.08, 0.2])


def test_time_continues_across_resets(tmp_path):
    ep = _episode()
    rec = Recorder(tmp_path / "reset.session.jsonl")
    rec.attach(ep)
    for _ in range(30):
        ep.step()
    ep.reset()
    for _ in range(30):
        ep.step()
    rec.close()
    s = load_session(tmp_path / "reset.session.jsonl")
    assert len(s) == 60 and _gapless(s.t)
    assert s.sim_t[30] == pytest.approx(0.02)
    reset = next(e for e in s.events if e.kind == "reset")
    assert reset.index == 30 and reset.data["config"]["payload"] == "S1"


def test_on_step_leaves_encoding_and_writing_to_the_recorder_thread(tmp_path):
    """What keeps recording cheap for the physics thread: on_step only queues a row; the
    JSON encoding and the disk writes happen on the recorder's own thread."""
    import threading

    ep = _episode()
    rec = Recorder(tmp_path / "cost.session.jsonl")
    threads: dict[str, set[str]] = {"line": set(), "write": set()}
    real_line, real_write = rec._line, rec._write

    def line(item):
        threads["line"].add(threading.current_thread().name)
        return real_line(item)

    def write(data):
        threads["write"].add(threading.current_thread().name)
        real_write(data)

    rec._line, rec._write = line, write
    rec.attach(ep)
    for _ in range(200):
        ep.step()
    ep.remove_listener(rec)
    rec.close()
    here = threading.current_thread().name
    assert threads["line"] and threads["write"], "the recorder encoded and wrote"
    assert here not in threads["line"] | threads["write"], threads
    assert len(load_session(tmp_path / "cost.session.jsonl")) == 200


def test_memory_is_bounded_when_the_disk_stalls(tmp_path):
    ep = _episode()
    rec = Recorder(tmp_path / "stall.session.jsonl", max_pending=50)
    import threading

    gate = threading.Event()
    real_write = rec._write

    def stalled(data):
        gate.wait(10)
        real_write(data)

    rec._write = stalled
    rec.attach(ep)
    for _ in range(300):
        ep.step()
    assert len(rec._pending) <= 50 + 10  # samples plus a few events
    gate.set()
    summary = rec.close()
    assert summary["dropped_samples"] > 0
    s = load_session(tmp_path / "stall.session.jsonl")
    gap = [e for e in s.events if e.kind == "recording_gap"]
    assert gap and sum(e.data["dropped_samples"] for e in gap) == summary["dropped_samples"]
    assert len(s) + summary["dropped_samples"] == 300


def test_second_recorder_on_the_same_file_is_refused(tmp_path):
    file = tmp_path / "one.session.jsonl"
    rec = Recorder(file)
    with pytest.raises(SessionBusy, match="already being recorded"):
        Recorder(file)
    rec.close()


def test_recording_into_a_missing_folder_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(RecorderError, match="does not exist"):
        Recorder(tmp_path / "nope" / "x.session.jsonl")
    rc = app_main(["eval", "--path", str(STRAIGHT), "--record",
                   str(tmp_path / "nope" / "x.session.jsonl")])
    err = capsys.readouterr().err
    assert rc == 2 and "does not exist" in err and len(err.strip().splitlines()) == 1


KILL_SCRIPT = textwrap.dedent("""
    import sys, time
    import numpy as np
    from app.control.baseline import BaselineConfig, BaselineController
    from app.episode import Episode, sim_config_for
    from app.paths import TrackedPath
    from app.session.recorder import Recorder
    from app.sim.world import World
    from app.task import TaskConfig

    path = TrackedPath.from_file(sys.argv[2])
    ep = Episode(World(sim_config_for(path)), path,
                 BaselineController(path, BaselineConfig(speed=0.15)),
                 TaskConfig(time_limit=1e9))
    rec = Recorder(sys.argv[1])
    rec.attach(ep)
    period = 0.02 / float(sys.argv[3])  # faster than real time, paced
    t0 = time.monotonic()
    k = 0
    while True:
        k += 1
        if k == 500:
            ep.event("mode", controller="baseline")
        ep.step()
        t = ep.world.time
        if k % 50 == 0:
            print(f"{t:.2f}", flush=True)
        delay = t0 + k * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
""")


def test_sigkill_at_61s_keeps_the_first_60s_complete(tmp_path):
    file = tmp_path / "killed.session.jsonl"
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, str(file), str(SINE), "5"],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)
    killed_at = None
    try:
        for line in proc.stdout:
            if float(line) >= 61.0:
                proc.send_signal(signal.SIGKILL)
                killed_at = float(line)
                break
    finally:
        proc.kill()
        proc.wait(10)
    assert killed_at is not None and proc.returncode == -signal.SIGKILL
    s = load_session(file)  # a truncated last line is fine, anything else raises
    assert not s.complete
    first = s.t <= 60.0 + 1e-9
    assert first.sum() == 3000, f"{first.sum()} samples in the first 60 s"
    assert _gapless(s.t) and s.t[0] == pytest.approx(0.02)
    assert s.t[-1] >= 60.0
    assert np.isfinite(s.ego[first]).all() and np.isfinite(s.cmd_ego[first]).all()
    assert any(e.kind == "mode" for e in s.events)
    # Every 50 Hz stream of the export has its 3000 messages in the first 60 s.
    from mcap.reader import make_reader

    out = export_session(file, "mcap")["out"]
    limit = int(round((s.t0_unix + 60.0) * 1e9)) + 1000
    counts: dict[str, int] = {}
    with open(out, "rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages():
            if message.log_time <= limit:
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
    streams = {k: v for k, v in counts.items() if k not in ("/path", "/diablo_pair/events")}
    assert len(streams) == 10 and set(streams.values()) == {3000}, counts


# ----------------------------------------------------------------------- damaged sessions
@pytest.fixture(scope="module")
def good_session(tmp_path_factory) -> Path:
    return record_demo(tmp_path_factory.mktemp("good") / "good.session.jsonl", steps=100)


@pytest.mark.parametrize("cut", [1, 7, 200, 541])
def test_truncated_session_loads_what_is_complete(good_session, tmp_path, cut):
    data = good_session.read_bytes()
    lines = data.split(b"\n")
    # Cut inside the last complete sample line (a crash mid-write).
    keep = b"\n".join(lines[:80])
    cut_line = lines[80][: max(1, min(cut, len(lines[80]) - 1))]
    bad = tmp_path / "trunc.session.jsonl"
    bad.write_bytes(keep + b"\n" + cut_line)
    s = load_session(bad)
    assert s.warnings and "line 81" in s.warnings[0] and "interrupted" in s.warnings[0]
    full = load_session(good_session)
    n_samples = sum(1 for ln in lines[1:80] if ln.startswith(b'{"k":"s"'))
    assert len(s) == n_samples
    np.testing.assert_array_equal(s.cmd_ego, full.cmd_ego[:n_samples])


@pytest.mark.parametrize("damage, pattern", [
    (lambda lines: lines[:10] + [b"this is not json"] + lines[10:], r"line 11: corrupt"),
    (lambda lines: lines[:5] + [b'{"k":"s","t":1.0}'] + lines[5:], r"line 6: sample without"),
    (lambda lines: lines[:5] + [b'{"k":"s","t":1.0,"a":[1,2],"ce":[0,0],"cf":[0,0],'
                                b'"e":[0,0,0,0,0,0],"f":[0,0,0,0,0,0],"p":[0,0,0,0,0,0],'
                                b'"err":[0,0,0,0]}'] + lines[5:], r"line 6: field 'a'"),
    (lambda lines: [b'{"hello": 1}'] + lines[1:], r"line 1: not a diablo-pair session"),
    (lambda lines: [lines[0].replace(b'"version":2', b'"version":99')] + lines[1:],
     r"version 99 is newer"),
    (lambda lines: [b"\x89PNG\r\n\x1a\n\x00\x00garbage"], r"line 1: not a diablo-pair"),
    (lambda lines: [], r"empty file"),
    (lambda lines: lines + [lines[0]], r"second header|after the end"),
])
def test_corrupt_sessions_raise_one_line_errors(good_session, tmp_path, damage, pattern):
    lines = good_session.read_bytes().rstrip(b"\n").split(b"\n")
    bad = tmp_path / "bad.session.jsonl"
    bad.write_bytes(b"\n".join(damage(lines)) + (b"\n" if damage(lines) else b""))
    with pytest.raises(SessionError, match=pattern) as info:
        load_session(bad)
    msg = str(info.value)
    assert str(bad) in msg and "\n" not in msg


def test_missing_session_file(tmp_path):
    with pytest.raises(SessionError, match="no such session file"):
        load_session(tmp_path / "nope.session.jsonl")


@pytest.mark.parametrize("fmt", ["mcap", "bag", "csv"])
def test_export_of_a_corrupt_session_fails_cleanly(good_session, tmp_path, capsys, fmt):
    lines = good_session.read_bytes().split(b"\n")
    bad = tmp_path / "bad.session.jsonl"
    original = b"\n".join(lines[:30] + [b"{garbage"] + lines[30:])
    bad.write_bytes(original)
    rc = app_main(["export", str(bad), "--to", fmt])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("error: ") and "line 31" in err and str(bad) in err
    assert len(err.splitlines()) == 1
    assert bad.read_bytes() == original
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.session.jsonl"]


def test_export_of_a_truncated_session_warns_and_exports(good_session, tmp_path, capsys):
    bad = tmp_path / "cut.session.jsonl"
    bad.write_bytes(good_session.read_bytes()[:-300])
    rc = app_main(["export", str(bad), "--to", "mcap"])
    captured = capsys.readouterr()
    assert rc == 0 and "warning:" in captured.err and (tmp_path / "cut.mcap").is_file()


# --------------------------------------------------------------------------- export errors
def _make_unwritable(folder: Path):
    """Return an undo function. Root ignores permissions, so as root use chattr +i."""
    if os.geteuid() != 0:
        folder.chmod(0o555)
        return lambda: folder.chmod(0o755)
    chattr = shutil.which("chattr")
    assert chattr, "chattr is needed to make a folder unwritable for root"
    subprocess.run([chattr, "+i", str(folder)], check=True)
    return lambda: subprocess.run([chattr, "-i", str(folder)], check=True)


@pytest.mark.parametrize("fmt", ["mcap", "bag", "csv"])
def test_export_to_an_unwritable_folder(good_session, tmp_path, capsys, fmt):
    out_dir = tmp_path / "locked"
    out_dir.mkdir()
    before = good_session.read_bytes()
    undo = _make_unwritable(out_dir)
    try:
        with pytest.raises(ExportError, match="not writable"):
            export_session(good_session, fmt, out_dir / f"x.{fmt}")
        rc = app_main(["export", str(good_session), "--to", fmt, "--out",
                       str(out_dir / f"x.{fmt}")])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and "not writable" in err and len(err.splitlines()) == 1
        assert list(out_dir.iterdir()) == []
    finally:
        undo()
    assert good_session.read_bytes() == before and load_session(good_session).complete


def test_export_to_a_missing_folder_or_onto_the_session(good_session, tmp_path):
    with pytest.raises(ExportError, match="does not exist"):
        export_session(good_session, "bag", tmp_path / "no" / "x.bag")
    with pytest.raises(ExportError, match="session file itself"):
        export_session(good_session, "csv", good_session)


def test_export_while_recording_is_refused_and_the_recording_continues(tmp_path, capsys):
    file = tmp_path / "live.session.jsonl"
    ep = _episode()
    rec = Recorder(file)
    rec.attach(ep)
    for _ in range(50):
        ep.step()
    assert is_being_recorded(file)
    for fmt in ("mcap", "bag", "csv"):
        with pytest.raises(SessionBusy, match="still being recorded"):
            export_session(file, fmt)
        rc = app_main(["export", str(file), "--to", fmt])
        err = capsys.readouterr().err
        assert rc == 2 and "still being recorded" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["live.session.jsonl"]
    for _ in range(50):
        ep.step()
    rec.close()
    s = load_session(file)
    assert len(s) == 100 and s.complete and _gapless(s.t)
    assert export_session(file, "mcap")["messages"]["/cmd_vel"] == 100


# ------------------------------------------------------------------------- export formats
def test_csv_export_paper_layout(good_session, tmp_path, capsys):
    src = tmp_path / "run.session.jsonl"
    shutil.copy(good_session, src)
    assert app_main(["export", str(src), "--to", "csv"]) == 0
    assert "run.csv" in capsys.readouterr().out
    s = load_session(src)
    import csv

    with open(tmp_path / "run.csv") as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    assert head[:6] == ["t", "sim_t", "ego_pose_x", "ego_pose_y", "ego_pose_z", "ego_pose_yaw"]
    for group in ("follower_pose_x", "box_pose_yaw", "states_robot_distance", "actions_v_e",
                  "errors_cte", "errors_he", "cmd_follower_w"):
        assert group in head
    assert len(rows) == len(s) + 1
    i = head.index("actions_w_e")
    assert float(rows[5][i]) == pytest.approx(s.action[4, 1], abs=1e-6)
    meta = json.loads((tmp_path / "run.meta.json").read_text())
    assert meta["samples"] == len(s) and meta["column_order"] == head
    assert meta["config"]["payload"] == "S1" and meta["events"]

    assert app_main(["export", str(src), "--to", "csv", "--split"]) == 0
    folder = tmp_path / "run_csv"
    shapes = {"ego_pose.csv": 4, "follower_pose.csv": 4, "box_pose.csv": 4,
              "states.csv": 17, "actions.csv": 5, "errors.csv": 2}
    for name, cols in shapes.items():
        table = np.loadtxt(folder / name, delimiter=",")
        assert table.shape == (len(s), cols), name
    np.testing.assert_allclose(np.loadtxt(folder / "actions.csv", delimiter=","), s.action)
    assert json.loads((folder / "metadata.json").read_text())["files"]["states.csv"]


# ---------------------------------------------------------------------------------- replay
def test_replay_api(good_session):
    replay = Replay.load(good_session)
    assert len(replay) == 100 and replay.duration == pytest.approx(2.0)
    assert replay.index_at(-5.0) == 0 and replay.index_at(99.0) == 99
    assert replay.index_at(1.0) == 49 and replay.frame_at(1.0).t == pytest.approx(1.0)
    assert replay.index_at(1.009) == 49 and replay.index_at(1.02) == 50
    f = replay.frame(-1)
    assert f.index == 99 and f.ego.shape == (6,) and f.payload.shape == (6,)
    with pytest.raises(IndexError):
        replay.frame(100)
    frames = list(replay.frames(0.5, 0.6))
    assert [fr.index for fr in frames] == [24, 25, 26, 27, 28, 29]
    assert replay.series("paper_cte").shape == (100,)
    events = replay.events_between(0.0, 1.0)
    assert [e.kind for e in events][:1] == ["mode"]
    assert all(0.0 < e.t <= 1.0 for e in events)
    assert replay.path_at(0.5).shape[1] == 2 and replay.header["controller"] == "baseline"


def test_sessions_carry_qpos_and_version_1_files_still_load(good_session, tmp_path):
    s = load_session(good_session)
    assert s.header["version"] == 2 and s.header["model"]["nq"] == s.qpos.shape[1]
    assert np.isfinite(s.qpos).all()
    replay = Replay.load(good_session)
    assert not replay.warnings
    np.testing.assert_array_equal(replay.frame(50).qpos, s.qpos[50])
    # The same recording as version 1 wrote it: no qpos, no model in the header.
    lines = good_session.read_text().splitlines()
    head = json.loads(lines[0])
    head["version"] = 1
    del head["model"]
    old = [json.dumps(head)]
    for line in lines[1:]:
        obj = json.loads(line)
        obj.pop("q", None)
        old.append(json.dumps(obj))
    v1 = tmp_path / "v1.session.jsonl"
    v1.write_text("\n".join(old) + "\n")
    s1 = load_session(v1)
    assert s1.qpos is None and len(s1) == len(s)
    f = Replay.load(v1).frame(50)
    # Built from the poses and legs: close to the recorded qpos, but for the wheel angles
    # (not in version 1 files) and the legs (targets, not measured angles).
    layout = World().layout
    wheels = [a for pair in layout.wheels for a in pair]
    legs = [a for four in layout.legs for a in four]
    rest = np.setdiff1d(np.arange(len(f.qpos)), wheels + legs)
    np.testing.assert_allclose(f.qpos[rest], s.qpos[50][rest], atol=1e-5)
    np.testing.assert_allclose(f.qpos[legs], s.qpos[50][legs], atol=0.02)


def test_idle_session_has_no_motion(tmp_path):
    ep = _episode(controller=IdleController())
    with Recorder(tmp_path / "idle.session.jsonl") as rec:
        rec.attach(ep)
        for _ in range(10):
            ep.step()
    s = load_session(tmp_path / "idle.session.jsonl")
    assert len(s) == 10 and np.all(s.cmd_ego == 0) and np.all(s.cmd_follower == 0)


def test_replay_panel_plays_a_session_into_the_scene(good_session, tmp_path):
    """The browser's replay panel (app/ui/replay_panel.py) on a real viser server."""
    import viser

    from app.ui.drawing import PathDrawer
    from app.ui.replay_panel import ReplayPanel
    from app.ui.runner import SimRunner
    from app.ui.scene import SceneView

    sessions = tmp_path / "sessions"
    sessions.mkdir()
    shutil.copy(good_session, sessions / "demo.session.jsonl")
    runner = SimRunner(TrackedPath.from_file(STRAIGHT))
    server = viser.ViserServer(port=0, verbose=False)
    try:
        scene = SceneView(server, PathDrawer(), runner.world.model)
        shown = []

        def show(snap):
            shown.append(snap)
            scene.sync(snap)

        panel = ReplayPanel(server.gui, sessions_dir=sessions, template=lambda: runner.snapshot,
                            show=show)
        assert panel.sessions() == ["demo.session.jsonl"]
        panel.file_dd.value = "demo.session.jsonl"
        panel.open_selected()
        s = load_session(good_session)
        panel.seek(1.5)
        snap = shown[-1]
        assert snap.mode == "replay" and snap.time == pytest.approx(1.5)
        np.testing.assert_allclose(snap.planar[0], s.ego[74, [0, 1, 5]])
        ego = server.scene.get_handle_by_name("/ego/base_link")
        np.testing.assert_allclose(ego.position, s.ego[74, :3], atol=1e-6)
        np.testing.assert_allclose(snap.planar[2], s.payload[74, [0, 1, 5]])
        assert snap.ground_friction == pytest.approx(0.6) and len(snap.bumps) == 1
        n = len(shown)
        panel.play()
        wait_for(lambda: len(shown) > n and shown[-1].time > 1.5, what="replayed frames")
        panel.pause()
        panel.close()
        assert panel.replay is None
    finally:
        server.stop()
