"""The ROS bridge's loops (app/ros/bridge.py) on a clock the test controls, without ROS.

A fake node stands in for rospy (publishers record what they send and when, subscriptions
are fed by the test) and a :class:`~tests.support.FakeClock` stands in for time: the loops'
``sleep`` moves it, and mocap poses or commands "arrive" as it moves. So the 50 Hz, the
0.2 s watchdog and the pausing replay timeline are checked exactly, in clock time, however
busy the machine is. tests/test_ros.py runs the same loops against a real roscore.
"""

from __future__ import annotations

from collections import defaultdict
from types import SimpleNamespace

import numpy as np
import pytest

from app.control.base import Controller
from app.paths import TrackedPath, straight
from app.ros.bridge import STOP_REPEATS, Ticker, run_live, run_replay
from app.ros.safety import Clock
from app.ros.sim_robots import run_sim
from app.session import topics as T
from tests.support import FakeClock

DT = 0.02
STILL = {T.POSE_EGO: (0.275, 0.0, 0.36, 0.0, 0.0, 0.0),
         T.POSE_FOLLOWER: (-0.275, 0.0, 0.36, 0.0, 0.0, 0.0),
         T.POSE_BOX: (0.0, 0.0, 0.56, 0.0, 0.0, 0.0)}


def _vec() -> SimpleNamespace:
    return SimpleNamespace(x=0.0, y=0.0, z=0.0)


def _header() -> SimpleNamespace:
    return SimpleNamespace(frame_id="", stamp=None)


def fake_ros(clock: FakeClock) -> SimpleNamespace:
    """Just enough of rospy and the message classes for app.ros.env's message builders."""
    return SimpleNamespace(
        Twist=lambda: SimpleNamespace(linear=_vec(), angular=_vec()),
        PoseStamped=lambda: SimpleNamespace(
            header=_header(), pose=SimpleNamespace(
                position=_vec(), orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0))),
        Path=lambda: SimpleNamespace(header=_header(), poses=[]),
        Float32MultiArray=lambda: SimpleNamespace(layout=SimpleNamespace(dim=[]), data=[]),
        MultiArrayDimension=SimpleNamespace,
        rospy=SimpleNamespace(Time=SimpleNamespace(now=clock)))


class FakeNode:
    """A RosNode without ROS: ``sent[topic]`` is a list of (clock time, message)."""

    def __init__(self, clock: FakeClock):
        self.clock = clock
        self.ros = fake_ros(clock)
        self.sent: dict[str, list] = defaultdict(list)
        self.poses: dict[str, tuple] = {}
        self.twists: dict[str, tuple[float, float]] = {}
        self._dogs: dict[str, object] = {}

    def publisher(self, topic: str, cls, latch: bool = False, queue: int = 10):
        return SimpleNamespace(publish=lambda msg: self.sent[topic].append((self.clock.t, msg)))

    def subscribe_poses(self, topics, watchdog=None) -> None:
        self._dogs.update({t: watchdog for t in topics})

    def subscribe_twists(self, topics, watchdog=None) -> None:
        self._dogs.update({t: watchdog for t in topics})

    def wait_subscribers(self, topics, timeout: float) -> list[str]:
        return []

    def deliver(self, topic: str, value, at: float) -> None:
        """A message on a subscribed topic, received at clock time ``at``."""
        (self.twists if topic.startswith("/cmd_vel") else self.poses)[topic] = value
        if self._dogs.get(topic) is not None:
            self._dogs[topic].feed(topic, now=at)

    def twists_on(self, topic: str) -> tuple[np.ndarray, np.ndarray]:
        """Times and (v, w) of what went out on ``topic``."""
        rows = self.sent[topic]
        return (np.array([t for t, _ in rows]),
                np.array([(m.linear.x, m.angular.z) for _, m in rows]))


def arriving(clock: FakeClock, node: FakeNode, values: dict, windows) -> None:
    """``values`` arrive at 100 Hz during each clock-time window [start, end)."""
    def hook(old: float, new: float) -> None:
        for start, end in windows:
            if new >= start and old < end:
                at = min(new, end)
                for topic, value in values.items():
                    node.deliver(topic, value, at)
    clock.on_advance(hook)


def clocked() -> tuple[FakeClock, Clock]:
    fake = FakeClock()
    return fake, Clock(now=fake, sleep=fake.sleep)


def _is_zero(rows: np.ndarray) -> np.ndarray:
    return ~rows.any(axis=1)


class _Session:
    """What run_replay reads of a recorded session: 200 distinct, non-zero commands."""

    def __init__(self, n: int = 200):
        k = np.arange(1, n + 1)
        self.t = DT * k
        self.cmd_ego = np.stack([0.001 * k, np.full(n, 0.01)], axis=1)
        self.cmd_follower = np.stack([0.002 * k, np.full(n, -0.01)], axis=1)
        self.file = SimpleNamespace(name="fake.session.jsonl")

    def __len__(self) -> int:
        return len(self.t)


class _Recorder:
    def __init__(self):
        self.rows: list[dict] = []

    def begin(self, **kw) -> None:
        self.header = kw

    def record(self, **kw) -> None:
        self.rows.append(kw)


# ------------------------------------------------------------------------------------ tests
def test_ticker_paces_in_clock_time_and_restarts_after_a_stall():
    fake, clock = clocked()
    ticker = Ticker(50.0, clock=clock)
    t0 = fake.t
    for _ in range(10):
        ticker.wait()
    assert fake.t == pytest.approx(t0 + 10 * DT)
    fake.advance(1.0)  # a stall: no burst of 50 ticks to catch up
    before = fake.t
    ticker.wait()
    assert fake.t == before  # late: no sleep, starts afresh from now
    ticker.wait()
    assert fake.t == pytest.approx(before + DT)
    assert Ticker(50.0, speed=2.0, clock=clock).period == pytest.approx(DT / 2)


def test_replay_watchdog_zeroes_after_0_2_s_and_the_timeline_waits(capsys):
    fake, clock = clocked()
    node = FakeNode(fake)
    session = _Session()
    t0 = fake.t
    last_pose, back = t0 + 2.005, t0 + 3.005  # the mocap stops for a second
    arriving(fake, node, STILL, [(t0, last_pose), (back, float("inf"))])
    assert run_replay(node, session, clock=clock) == 0
    for topic, recorded in ((T.CMD_EGO, session.cmd_ego),
                            (T.CMD_FOLLOWER, session.cmd_follower)):
        t, sent = node.twists_on(topic)
        body, stop = slice(0, len(t) - STOP_REPEATS), slice(len(t) - STOP_REPEATS, None)
        # 50 Hz of clock time throughout, stopped or not; zeros to end with.
        np.testing.assert_allclose(np.diff(t[body]), DT, atol=1e-9)
        assert _is_zero(sent[stop]).all()
        zero = _is_zero(sent[body])
        stopped = t[body][zero]
        # Zeros from the first tick more than 0.2 s after the last pose, until poses return.
        assert last_pose + 0.2 < stopped[0] <= last_pose + 0.2 + DT
        assert stopped[-1] < back + DT
        assert len(stopped) == pytest.approx((back - last_pose - 0.2) / DT, abs=1)
        assert zero[np.flatnonzero(zero)[0]:np.flatnonzero(zero)[-1] + 1].all()
        # Every recorded command went out once, in order: the timeline paused meanwhile.
        np.testing.assert_array_equal(sent[body][~zero], recorded)
    err = capsys.readouterr().err
    assert "watchdog: no pose" in err and "poses back, resuming" in err


def test_sim_command_watchdog_stops_a_robot_0_2_s_after_its_commands_stop():
    from app.episode import sim_config_for
    from app.sim.world import World

    fake, clock = clocked()
    node = FakeNode(fake)
    path = TrackedPath(straight(5.0), "straight")
    world = World(sim_config_for(path))
    t0 = fake.t
    last_cmd = t0 + 2.005
    arriving(fake, node, {T.CMD_EGO: (0.3, 0.0), T.CMD_FOLLOWER: (0.3, 0.0)},
             [(t0, last_cmd)])
    rec = _Recorder()
    assert run_sim(node, world, path, recorder=rec, duration=5.0, clock=clock) == 0
    assert len(rec.rows) == 250 and rec.rows[-1]["t"] == pytest.approx(5.0)
    # One physics step and one pose per 20 ms of clock time.
    t_pose = np.array([t for t, _ in node.sent[T.POSE_EGO]])
    assert len(t_pose) == 251  # the start pose, then one per step
    step_t = t_pose[1:]  # the clock time at which each step read the commands
    np.testing.assert_allclose(np.diff(step_t), DT, atol=1e-9)
    cmd = np.array([r["cmd_ego"] for r in rec.rows])
    cmd_f = np.array([r["cmd_follower"] for r in rec.rows])
    driven = cmd[:, 0] > 0
    np.testing.assert_array_equal(cmd_f[:, 0] > 0, driven)
    np.testing.assert_allclose(cmd[driven], [[0.3, 0.0]] * driven.sum())
    # Obeyed while the latest command is at most 0.2 s old, zero from then on.
    assert not driven[0]  # nothing received yet
    assert driven[1:].tolist() == sorted(driven[1:].tolist(), reverse=True)
    assert step_t[driven][-1] <= last_cmd + 0.2 < step_t[~driven][-1]
    assert step_t[np.flatnonzero(driven)[-1] + 1] <= last_cmd + 0.2 + DT
    # The simulated ego drove forward, then came to rest (sim time, deterministic).
    x = np.array([r["ego"][0] for r in rec.rows])
    y = np.array([r["ego"][1] for r in rec.rows])
    stop = np.flatnonzero(driven)[-1]
    assert 0.45 < x[stop] - x[0] < 0.3 * driven.sum() * DT + 0.01
    assert abs(y[stop] - y[0]) < 0.05
    assert x[-1] - x[stop] < 0.12 and np.ptp(x[-50:]) < 0.005  # at rest 2 s after


def test_live_watchdog_stops_the_robots_and_resumes_with_the_poses():
    fake, clock = clocked()
    node = FakeNode(fake)
    path = TrackedPath(straight(5.0), "straight")
    t0 = fake.t
    last_pose, back = t0 + 1.005, t0 + 1.505
    arriving(fake, node, STILL, [(t0, last_pose), (back, float("inf"))])

    class Constant(Controller):
        name = "constant"

        def reset(self) -> None:
            pass

        def act(self, inp) -> np.ndarray:
            return np.array([0.2, 0.1, 0.0, 0.0, 0.0])

    rec = _Recorder()
    assert run_live(node, Constant(), path, duration=2.0, recorder=rec, clock=clock) == 0
    assert len(rec.rows) == 100  # 2 s of control, not counting the stopped time
    t, sent = node.twists_on(T.CMD_EGO)
    body = slice(0, len(t) - STOP_REPEATS)
    np.testing.assert_allclose(np.diff(t[body]), DT, atol=1e-9)
    zero = _is_zero(sent[body])
    np.testing.assert_allclose(sent[body][~zero], [[0.2, 0.1]] * (~zero).sum())
    stopped = t[body][zero]
    assert last_pose + 0.2 < stopped[0] <= last_pose + 0.2 + DT
    assert stopped[-1] < back + DT and not zero[-1]
    assert len(stopped) == pytest.approx((back - last_pose - 0.2) / DT, abs=1)
    assert _is_zero(sent[len(t) - STOP_REPEATS:]).all()
    assert len(node.sent[T.ACTION]) == 100
