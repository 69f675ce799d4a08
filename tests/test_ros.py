"""The ROS 1 bridge against a real master, and exports read back by independent readers.

The tests start Debian's ``roscore`` on a free port themselves (ROS_MASTER_URI), and run
every ROS node as its own process: ``python -m app drive ...`` and the rospy probes in
``app.ros.probe``. Nothing is skipped: without roscore or rospy the tests fail and say what
to install (``make system-deps`` / ``.ci/run`` install them).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from pathlib import Path

import numpy as np
import pytest

from app.session.export import export_session
from app.session.format import SessionError, load_session
from app.session.messages import rpy
from tests.support import default_sigint

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "paths" / "straight_5m.csv"
ROS_DIST = "/usr/lib/python3/dist-packages"
CTRL_C_GRACE = 60.0  # s a drive process may take to stop on Ctrl-C (a busy machine)
MAX_DROPPED = 5  # messages a test tolerates losing between two processes under load
INSTALL = ("install Debian's ROS 1: apt-get install ros-core python3-rospy python3-rosbag "
           "python3-geometry-msgs python3-nav-msgs (`make system-deps` does it)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ros_env(tmp_path_factory):
    """A running roscore on a free port; yields the environment for ROS processes."""
    roscore = shutil.which("roscore")
    if roscore is None:
        pytest.fail(f"roscore not found: {INSTALL}")
    port = _free_port()
    home = tmp_path_factory.mktemp("ros_home")
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_HOME=str(home),
               ROS_IP="127.0.0.1", PYTHONUNBUFFERED="1")
    env.pop("ROS_HOSTNAME", None)
    proc = subprocess.Popen([roscore, "-p", str(port)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True)
    master = xmlrpc.client.ServerProxy(env["ROS_MASTER_URI"])
    deadline = time.monotonic() + 30
    while True:
        try:
            master.getPid("/test")
            break
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                err = proc.stderr.read().decode(errors="replace")[-500:] if proc.poll() else ""
                proc.kill()
                pytest.fail(f"roscore did not start on port {port}: {err}")
            time.sleep(0.2)
    yield env
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(30)
    except (subprocess.TimeoutExpired, ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5)


def _start(args, env, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *args], cwd=ROOT, env=env,
                            preexec_fn=default_sigint,
                            stdout=kw.pop("stdout", subprocess.PIPE),
                            stderr=kw.pop("stderr", subprocess.PIPE), text=True, **kw)


def _stop(proc: subprocess.Popen, sig=signal.SIGTERM, timeout: float = 30) -> str:
    """Stop a helper process (``sig``, then SIGKILL after ``timeout``); its output."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return (out or "") + (err or "")


def _interrupt(proc: subprocess.Popen, timeout: float = CTRL_C_GRACE) -> str:
    """Ctrl-C a drive process and return its output. A busy machine gets plenty of time to
    shut down cleanly; a process that ignores SIGINT (still running after that) fails."""
    assert proc.poll() is None, f"exited before Ctrl-C: {_stop(proc)}"
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"still running {timeout:.0f} s after Ctrl-C: {out}{err}"
                             ) from None
    log = (out or "") + (err or "")
    assert proc.returncode in (0, 130), f"exit status {proc.returncode} on Ctrl-C: {log}"
    return log


def _wait_file(path: Path, proc: subprocess.Popen, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            raise AssertionError(f"helper exited early: {_stop(proc)}")
        assert time.monotonic() < deadline, f"timed out waiting for {path}"
        time.sleep(0.05)


def _messages(file: Path, topic: str) -> list[dict]:
    if not file.exists():
        return []
    lines = file.read_text().splitlines()
    if lines and not lines[-1].endswith("}"):
        lines.pop()  # being written
    return [m for m in map(json.loads, lines) if m["topic"] == topic]


def _settle(file: Path, want: dict[str, int], quiet: float = 1.0,
            timeout: float = 30.0) -> None:
    """After the publisher is gone: wait until the echo file holds ``want[topic]`` messages
    per topic, or has not grown for ``quiet`` s (the rest were dropped under load)."""
    size, since, t0 = -1, time.monotonic(), time.monotonic()
    while time.monotonic() - t0 < timeout:
        if all(len(_messages(file, t)) >= n for t, n in want.items()):
            return
        now_size = file.stat().st_size if file.exists() else 0
        if now_size != size:
            size, since = now_size, time.monotonic()
        elif time.monotonic() - since > quiet:
            return
        time.sleep(0.05)


def _is_subsequence(got: list, expected: list) -> bool:
    """``got`` is ``expected`` with some items left out (and nothing added or reordered)."""
    it = iter(expected)
    return all(any(g == e for e in it) for g in got)


def _subscribed(env: dict, topic: str) -> bool:
    """The master lists a subscriber for ``topic``."""
    master = xmlrpc.client.ServerProxy(env["ROS_MASTER_URI"])
    _, _, (_, subscribers, _) = master.getSystemState("/test")
    return any(t == topic and nodes for t, nodes in subscribers)


def _wait(cond, what: str, timeout: float = 60.0, procs=()) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        for p in procs:
            if p.poll() is not None:
                raise AssertionError(f"exited while waiting for {what}: {_stop(p)}")
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def _recorded(file: Path):
    """The session recorded so far (None before its header is on disk)."""
    try:
        return load_session(file)
    except SessionError:
        return None


@pytest.fixture(scope="module")
def session_file(tmp_path_factory) -> Path:
    """A 12.6 s baseline run recorded through `eval --record`."""
    from app.__main__ import main

    out = tmp_path_factory.mktemp("sessions") / "run.session.jsonl"
    assert main(["eval", "--path", str(STRAIGHT), "--record", str(out)]) == 0
    return out


# ---------------------------------------------------------------------------------- replay
# Messages cross process boundaries here, so the tests compare streams as ordered
# subsequences (a message lost under load is the transport's, not the bridge's) and wait on
# files and on the master instead of sleeping. Rates and the exact 0.2 s are checked in
# clock time, without ROS, in tests/test_bridge.py.
STOP_REPEATS = 5


def test_replay_publishes_the_recorded_twists_in_order(ros_env, session_file, tmp_path):
    session = load_session(session_file)
    echo_out, ready = tmp_path / "echo.jsonl", tmp_path / "ready"
    echo = _start(["-m", "app.ros.probe", "echo", "/cmd_vel", "/cmd_vel_follower",
                   "--out", str(echo_out), "--ready", str(ready), "--duration", "300"], ros_env)
    poses = _start(["-m", "app.ros.probe", "poses", "--duration", "300"], ros_env)
    n = int((session.t <= 4.0 + 1e-9).sum())
    assert n == 200
    try:
        _wait_file(ready, echo)
        replay = subprocess.run([sys.executable, "-m", "app", "drive", "replay",
                                 str(session_file), "--end", "4"], cwd=ROOT, env=ros_env,
                                capture_output=True, text=True, timeout=180)
        assert replay.returncode == 0, replay.stderr
        _settle(echo_out, {"/cmd_vel": n + STOP_REPEATS, "/cmd_vel_follower": n + STOP_REPEATS})
    finally:
        _stop(echo)
        _stop(poses)
    for topic, recorded in (("/cmd_vel", session.cmd_ego), ("/cmd_vel_follower",
                                                           session.cmd_follower)):
        msgs = _messages(echo_out, topic)
        got = [(m["v"], m["w"]) for m in msgs]
        expected = [tuple(r) for r in recorded[:n]] + [(0.0, 0.0)] * STOP_REPEATS
        assert _is_subsequence(got, expected), topic
        assert len(got) >= len(expected) - MAX_DROPPED, f"{topic}: {len(got)} messages"
        assert all(m["vy"] == 0.0 for m in msgs)
        assert expected[n - 1] != (0.0, 0.0) and got[-1] == (0.0, 0.0), "zeros on exit"


def test_watchdog_zeroes_commands_when_poses_stop(ros_env, session_file, tmp_path):
    echo_out, ready, stamp = tmp_path / "echo.jsonl", tmp_path / "ready", tmp_path / "stamp"
    echo = _start(["-m", "app.ros.probe", "echo", "/cmd_vel", "/cmd_vel_follower",
                   "--out", str(echo_out), "--ready", str(ready), "--duration", "300"], ros_env)
    drive = poses = None
    try:
        _wait_file(ready, echo)
        drive = _start(["-m", "app", "drive", "replay", str(session_file), "--loop",
                        "--wait", "120"], ros_env)
        _wait(lambda: _subscribed(ros_env, "/mocap_node/DiabloFollower/pose"),
              "the replay to subscribe to the mocap poses", procs=[drive])
        poses = _start(["-m", "app.ros.probe", "poses", "--duration", "2.5", "--linger", "300",
                        "--stamp-file", str(stamp)], ros_env)
        _wait_file(stamp, poses)
        last_pose = json.loads(stamp.read_text())["last_publish_wall"]

        def zeros_after_the_poses() -> int:
            msgs = _messages(echo_out, "/cmd_vel")
            return sum(m["v"] == 0.0 and m["w"] == 0.0 for m in msgs if m["wall"] > last_pose)

        _wait(lambda: zeros_after_the_poses() >= 30, "zero commands after the poses stopped",
              procs=[drive])
        log = _interrupt(drive)  # Ctrl-C
        assert "watchdog" in log
    finally:
        for p in (drive, poses, echo):
            if p is not None and p.poll() is None:
                _stop(p)
    for topic in ("/cmd_vel", "/cmd_vel_follower"):
        msgs = _messages(echo_out, topic)
        moving = [m for m in msgs if m["v"] != 0.0 and m["wall"] < last_pose]
        assert len(moving) > 20, f"{topic}: the replay drove while poses arrived"
        # Once the poses have stopped and the first zero is out, only zeros follow (the
        # watchdog's, then Ctrl-C's), and they keep coming.
        first = next(i for i, m in enumerate(msgs)
                     if m["wall"] > last_pose and m["v"] == 0.0 and m["w"] == 0.0)
        stopped = msgs[first:]
        assert len(stopped) >= 25 and all(m["v"] == 0.0 and m["w"] == 0.0 for m in stopped)


# ------------------------------------------------------------------------------------ sim
def test_sim_mode_obeys_cmd_vel_from_a_separate_rospy_process(ros_env, tmp_path):
    record = tmp_path / "sim.session.jsonl"
    sim = _start(["-m", "app", "drive", "sim", "--path", str(STRAIGHT), "--record",
                  str(record)], ros_env)
    try:
        out = tmp_path / "twist.json"
        twist = subprocess.run([sys.executable, "-m", "app.ros.probe", "twist", "--v", "0.3",
                                "--follower", "--duration", "2", "--after", "1",
                                "--watch-out", str(out)], cwd=ROOT, env=ros_env,
                               capture_output=True, text=True, timeout=180)
        assert twist.returncode == 0, twist.stdout + twist.stderr

        def samples_after_the_commands() -> int:
            s = _recorded(record)
            driven = np.flatnonzero(s.cmd_ego[:, 0] > 0) if s is not None else []
            return len(s) - 1 - driven[-1] if len(driven) else 0

        _wait(lambda: samples_after_the_commands() >= 100,  # 2 s of sim time
              "the sim to run on after the commands stopped", procs=[sim])
    finally:
        log = _interrupt(sim)
    r = json.loads(out.read_text())
    # What the rospy process saw on the mocap topic: the ego moved forward, not sideways.
    assert r["at_stop"][0] - r["before"][0] > 0.2
    assert abs(r["at_stop"][1] - r["before"][1]) < 0.05
    # The sim recorded the commands it obeyed: exactly the probe's, on both robots.
    assert "recorded" in log
    s = load_session(record)
    driven = s.cmd_ego[:, 0] > 0
    assert s.complete and driven.sum() >= 50
    np.testing.assert_allclose(s.cmd_ego[driven, 0], 0.3)
    # The two robots' commands are two topics: each is obeyed from the control period it
    # arrives in, so on a busy machine one may start or stop a period after the other.
    follower = s.cmd_follower[:, 0] > 0
    np.testing.assert_allclose(s.cmd_follower[follower, 0], 0.3)
    both = np.flatnonzero(driven & follower)
    assert len(both) >= driven.sum() - 4 and np.all(np.diff(both) == 1)
    assert np.count_nonzero(follower & ~driven) <= 4
    first, last = np.flatnonzero(driven)[[0, -1]]
    # In sim time: the ego drove at up to 0.3 m/s while commanded ...
    moved = s.ego[last, 0] - s.ego[first, 0]
    assert 0.5 * 0.3 * driven.sum() * 0.02 < moved < 0.3 * (last - first + 1) * 0.02 + 0.02
    assert abs(s.ego[last, 1] - s.ego[first, 1]) < 0.05
    # ... and the command watchdog stopped it after the commands stopped: zero commands
    # from each robot's last on (the follower's may come a period after the ego's), a few
    # cm of overshoot, then at rest.
    follower_last = np.flatnonzero(follower)[-1]
    assert abs(int(follower_last) - int(last)) <= 4
    assert not s.cmd_ego[last + 1:].any() and not s.cmd_follower[follower_last + 1:].any()
    assert s.ego[-1, 0] - s.ego[last, 0] < 0.12
    assert np.ptp(s.ego[-25:, 0]) < 0.005


def test_live_mode_drives_the_simulated_robots_through_ros(ros_env, tmp_path):
    """The deployment loop (baseline on mocap poses) against the simulator as the robots."""
    sim = _start(["-m", "app", "drive", "sim", "--path", str(STRAIGHT)], ros_env)
    record = tmp_path / "live.session.jsonl"
    try:
        live = subprocess.run([sys.executable, "-m", "app", "drive", "live", "--path",
                               str(STRAIGHT), "--controller", "baseline", "--duration", "3",
                               "--record", str(record)], cwd=ROOT, env=ros_env,
                              capture_output=True, text=True, timeout=180)
        assert live.returncode == 0, live.stderr
    finally:
        _interrupt(sim)
    s = load_session(record)
    assert s.complete and len(s) == 150 and s.header["source"] == "drive-live"
    assert s.progress[-1] > 0.5, "the payload advanced along the path"
    assert np.abs(s.errors[:, 2]).max() < 0.05
    assert (np.abs(s.cmd_ego) <= [1.0, 5.0]).all()
    np.testing.assert_allclose(s.cmd_ego, s.action[:, :2])


# ------------------------------------------------------------------------------ no master
def test_drive_without_a_master_says_so(tmp_path, session_file):
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{_free_port()}",
               ROS_HOME=str(tmp_path))
    r = subprocess.run([sys.executable, "-m", "app", "drive", "replay", str(session_file),
                        "--wait", "1"], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "no ROS master" in r.stderr


def test_drive_without_rospy_says_how_to_install(monkeypatch, session_file, capsys):
    from app.ros import drive, env

    for name in ("rospy", "rosgraph", "geometry_msgs", "geometry_msgs.msg"):
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setattr(env, "ROS_PYTHON_DIRS", ())
    assert drive.main(["replay", str(session_file)]) == 2
    err = capsys.readouterr().err
    assert "needs rospy" in err and "apt install" in err


def test_drive_help_is_useful(capsys):
    from app.ros import drive

    with pytest.raises(SystemExit):
        drive.main(["--help"])
    out = capsys.readouterr().out
    for word in ("replay", "live", "sim", "/cmd_vel"):
        assert word in out
    with pytest.raises(SystemExit):
        drive.main(["live", "--help"])
    assert "--watchdog" in capsys.readouterr().out


def test_limits_and_watchdog():
    from app.ros.safety import TwistLimits, Watchdog

    lim = TwistLimits()
    assert lim.clamp(3.0, -9.0) == (1.0, -5.0)
    assert lim.clamp(float("nan"), 1.0) == (0.0, 0.0)
    assert TwistLimits(0.5, 1.0).clamp(0.7, 0.3) == (0.5, 0.3)
    with pytest.raises(ValueError):
        TwistLimits(2.0, 1.0)
    clock = [0.0]
    dog = Watchdog(["a", "b"], 0.2, clock=lambda: clock[0])
    assert dog.stale() == ["a", "b"]
    dog.feed("a")
    dog.feed("b")
    clock[0] = 0.19
    assert dog.ok()
    dog.feed("b")
    clock[0] = 0.21
    assert dog.stale() == ["a"]


# ------------------------------------------------------------------ exports read back
def _events_session(tmp_path) -> Path:
    from app.control.baseline import BaselineController
    from app.episode import Episode, sim_config_for
    from app.paths import TrackedPath
    from app.session.recorder import Recorder
    from app.sim.world import World
    from app.task import TaskConfig

    path = TrackedPath.from_file(STRAIGHT)
    ep = Episode(World(sim_config_for(path)), path, BaselineController(path),
                 TaskConfig.for_evaluation(path))
    file = tmp_path / "ev.session.jsonl"
    rec = Recorder(file)
    rec.attach(ep)
    for k in range(150):
        if k == 30:
            ep.world.set_ground_friction(0.5)
        if k == 60:
            ep.world.set_leg_height("mid")
            ep.event("leg_height", value="mid")
        if k == 90:
            ep.set_path(TrackedPath(path.points[::2], "half"))
        ep.step()
    rec.close()
    return file


def _expected(s) -> dict:
    n = len(s)
    counts = {t: n for t in ("/cmd_vel", "/cmd_vel_follower", "/mocap_node/DiabloEgo/pose",
                             "/mocap_node/DiabloFollower/pose", "/mocap_node/Box/pose",
                             "/diablo_pair/action", "/diablo_pair/errors",
                             "/diablo_pair/observation", "/ego/diablo/MotionCmd",
                             "/follower/diablo/MotionCmd")}
    counts["/path"] = 1 + sum(e.kind == "path" for e in s.events)
    counts["/diablo_pair/events"] = len(s.events)
    return counts


ROSBAG_READER = r"""
import json, sys
import rosbag
out = {"counts": {}, "types": {}, "cmd": [], "cmdf": [], "box": [], "action": [],
       "up": [], "events": [], "stamps": []}
with rosbag.Bag(sys.argv[1]) as bag:
    info = bag.get_type_and_topic_info().topics
    out["types"] = {k: v.msg_type for k, v in info.items()}
    for topic, msg, t in bag.read_messages():
        out["counts"][topic] = out["counts"].get(topic, 0) + 1
        if topic == "/cmd_vel":
            out["cmd"].append([msg.linear.x, msg.angular.z])
        elif topic == "/cmd_vel_follower":
            out["cmdf"].append([msg.linear.x, msg.angular.z])
        elif topic == "/mocap_node/Box/pose":
            p, q = msg.pose.position, msg.pose.orientation
            out["box"].append([p.x, p.y, p.z, q.x, q.y, q.z, q.w])
            out["stamps"].append(msg.header.stamp.to_sec())
            assert msg.header.frame_id == "world"
        elif topic == "/diablo_pair/action":
            out["action"].append(list(msg.data))
        elif topic == "/ego/diablo/MotionCmd":
            out["up"].append(msg.value.up)
        elif topic == "/diablo_pair/events":
            out["events"].append(json.loads(msg.data)["kind"])
print(json.dumps(out))
"""


def _ros_python() -> tuple[list[str], dict]:
    """Debian's own python with its rosbag, or ours with Debian's packages on the path."""
    if os.path.exists("/usr/bin/python3"):
        probe = subprocess.run(["/usr/bin/python3", "-c", "import rosbag"],
                               capture_output=True)
        if probe.returncode == 0:
            return ["/usr/bin/python3"], dict(os.environ)
    env = dict(os.environ, PYTHONPATH=ROS_DIST)
    return [sys.executable], env


def _quat_yaw(q) -> float:
    return rpy({"x": q[0], "y": q[1], "z": q[2], "w": q[3]})[2]


def test_exported_bag_reads_back_with_ros_rosbag(tmp_path):
    s = load_session(_events_session(tmp_path))
    out = tmp_path / "ev.bag"
    result = export_session(s.file, "bag", out)
    assert result["messages"] == _expected(s)
    cmd, env = _ros_python()
    r = subprocess.run([*cmd, "-c", ROSBAG_READER, str(out)], capture_output=True, text=True,
                       env=env, timeout=120)
    assert r.returncode == 0, f"ROS's rosbag could not read the bag ({INSTALL}): {r.stderr}"
    got = json.loads(r.stdout)
    assert got["counts"] == _expected(s)
    assert got["types"]["/cmd_vel"] == "geometry_msgs/Twist"
    assert got["types"]["/mocap_node/Box/pose"] == "geometry_msgs/PoseStamped"
    assert got["types"]["/path"] == "nav_msgs/Path"
    assert got["types"]["/ego/diablo/MotionCmd"] == "motion_msgs/MotionCtrl"
    np.testing.assert_array_equal(np.array(got["cmd"]), s.cmd_ego)
    np.testing.assert_array_equal(np.array(got["cmdf"]), s.cmd_follower)
    box = np.array(got["box"])
    np.testing.assert_array_equal(box[:, :3], s.payload[:, :3])
    yaw = np.array([_quat_yaw(q) for q in box[:, 3:]])
    np.testing.assert_allclose(yaw, s.payload[:, 5], atol=1e-9)
    np.testing.assert_allclose(np.array(got["action"]), s.action, atol=1e-6)  # float32
    np.testing.assert_allclose(np.diff(got["stamps"]), 0.02, atol=1e-6)
    assert got["up"][0] == 1.0 and got["up"][-1] == 0.5  # max height, then mid
    assert got["events"] == [e.kind for e in s.events]


def test_exported_mcap_reads_back_with_rosbags(tmp_path):
    from rosbags.highlevel import AnyReader

    s = load_session(_events_session(tmp_path))
    out = tmp_path / "ev.mcap"
    result = export_session(s.file, "mcap", out)
    assert result["messages"] == _expected(s)
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    cmd, box, motion, errors, paths = [], [], [], [], []
    with AnyReader([out]) as reader:
        for conn, _, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            types[conn.topic] = conn.msgtype
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/cmd_vel":
                cmd.append([msg.linear.x, msg.angular.z])
            elif conn.topic == "/mocap_node/Box/pose":
                p = msg.pose.position
                box.append([p.x, p.y, p.z])
                assert msg.header.frame_id == "world"
            elif conn.topic == "/follower/diablo/MotionCmd":
                motion.append([msg.value.forward, msg.value.left, msg.value.up,
                               msg.mode_mark])
            elif conn.topic == "/diablo_pair/errors":
                errors.append(list(msg.data))
                assert msg.layout.dim[0].label.startswith("paper_cte,paper_he")
            elif conn.topic == "/path":
                paths.append(len(msg.poses))
    assert counts == _expected(s)
    assert types["/cmd_vel"] == "geometry_msgs/msg/Twist"
    assert types["/ego/diablo/MotionCmd"] == "motion_msgs/msg/MotionCtrl"
    np.testing.assert_array_equal(np.array(cmd), s.cmd_ego)
    np.testing.assert_array_equal(np.array(box), s.payload[:, :3])
    motion = np.array(motion, dtype=float)
    np.testing.assert_array_equal(motion[:, :2], s.cmd_follower)
    assert not motion[:, 3].any()
    np.testing.assert_allclose(np.array(errors)[:, :4], s.errors, atol=1e-6)
    assert paths == [len(p) for _, _, p, _ in s.paths()]


BROWSER_LIVE = r"""
import sys, threading, time
from app.paths import TrackedPath
from app.ros import drive
from app.ros.bridge import RosNode, run_live
from app.session.recorder import Recorder

path = TrackedPath.from_file(sys.argv[1])
app = drive.browser_controller_app(path, sys.argv[3], 0)
get = drive.app_controller_getter(app)
assert get().name == "manual", get().name
stop = threading.Event()

def press_w():  # what holding W in the browser does: the key fires again and again
    while not stop.is_set():
        app.runner.teleop_drive(1.0, 0.0)
        time.sleep(0.1)

threading.Thread(target=press_w, daemon=True).start()
node = RosNode("browser_live", wait_master=10)
recorder = Recorder(sys.argv[2], source="drive-live")
try:
    rc = run_live(node, get, path, duration=3.0, recorder=recorder)
finally:
    stop.set()
    recorder.close()
    node.shutdown()
    app.stop()
print("rc", rc)
"""


def test_live_mode_with_the_browsers_teleop(ros_env, tmp_path):
    """`drive live --controller browser`: the web app's Manual mode drives the robots (the
    simulator as the robots) over ROS; its own simulation stays paused."""
    script = tmp_path / "browser_live.py"
    script.write_text(BROWSER_LIVE)
    record = tmp_path / "teleop.session.jsonl"
    sim = _start(["-m", "app", "drive", "sim", "--path", str(STRAIGHT)], ros_env)
    try:
        env = dict(ros_env, PYTHONPATH=str(ROOT))
        live = subprocess.run([sys.executable, str(script), str(STRAIGHT), str(record),
                               str(tmp_path / "no_policy.pt")], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=180)
        assert live.returncode == 0 and "rc 0" in live.stdout, live.stdout + live.stderr
    finally:
        _interrupt(sim)
    s = load_session(record)
    assert s.complete and len(s) == 150
    assert s.header["controller"] == "manual"
    assert s.cmd_ego[:, 0].max() > 0.2, "the teleop's forward command reached /cmd_vel"
    assert s.progress[-1] > 0.3, "the payload advanced on the simulated robots"
