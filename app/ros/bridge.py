"""The ROS 1 bridge's three loops, each at 50 Hz on a :class:`RosNode`.

- :func:`run_replay`: a recorded session's commands to the robots (/cmd_vel,
  /cmd_vel_follower), paced by the clock.
- :func:`run_live`: the paper's deployment loop: mocap poses -> PathTask observation ->
  a controller (policy, baseline, or anything with ``act``, e.g. the browser's teleop) ->
  the 5-vector -> body twists (the follower's through the SE(2) adjoint) -> the robots.
- :func:`run_sim`: the simulator *as* the robots: it publishes the mocap poses on the real
  topic names and drives the robots with whatever arrives on /cmd_vel and /cmd_vel_follower.

Safety, in every loop: twists are clamped to :class:`~app.ros.safety.TwistLimits`; commands
go to zero whenever a needed pose is older than the watchdog timeout (0.2 s) or was never
seen, and the loop resumes when poses return; on exit, Ctrl-C (KeyboardInterrupt), SIGTERM
or any error, zero twists are sent several times before the node shuts down. In sim mode
the watchdog is on the commands instead: a robot whose command is older than 0.2 s stops.

Pacing and watchdog ages use the ``clock`` argument (:class:`~app.ros.safety.Clock`: the
monotonic clock and ``time.sleep`` by default), so a test can run a loop on a clock it
controls and check the 50 Hz and the 0.2 s in that clock's time.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Callable

import numpy as np

from app import geometry
from app.control.base import ControlInput, Controller
from app.paths import TrackedPath
from app.ros.env import (
    import_ros,
    make_array,
    make_path,
    make_twist,
    pose6_from_msg,
    wait_for_master,
)
from app.ros.safety import MONOTONIC, WATCHDOG_TIMEOUT, Clock, TwistLimits, Watchdog
from app.session import topics as T
from app.task import PathTask, TaskConfig, sanitize_action

RATE_HZ = 50.0
STOP_REPEATS = 5
DEFAULT_LIMITS = TwistLimits()


def log(msg: str) -> None:
    print(f"drive: {msg}", file=sys.stderr, flush=True)


class Ticker:
    """Absolute-deadline pacing: the average rate is exact even when a tick runs late."""

    def __init__(self, rate: float = RATE_HZ, speed: float = 1.0, clock: Clock = MONOTONIC):
        self.period = 1.0 / (rate * speed)
        self.clock = clock
        self.next = clock.now()

    def wait(self) -> None:
        self.next += self.period
        delay = self.next - self.clock.now()
        if delay > 0:
            self.clock.sleep(delay)
        elif delay < -0.1:  # far behind (a stall): start afresh rather than burst
            self.next = self.clock.now()


class RosNode:
    """One rospy node with the bridge's publishers and subscribers."""

    def __init__(self, name: str = "diablo_pair", wait_master: float = 10.0, ros=None):
        self.ros = ros or import_ros()
        wait_for_master(self.ros, wait_master)
        self.rospy = self.ros.rospy
        self.rospy.init_node(name, anonymous=True, disable_signals=True)
        self._pubs: dict[str, object] = {}
        self.poses: dict[str, tuple] = {}  # topic -> (x, y, z, roll, pitch, yaw)
        self.twists: dict[str, tuple[float, float]] = {}
        self._subs = []

    def publisher(self, topic: str, cls, latch: bool = False, queue: int = 10):
        if topic not in self._pubs:
            self._pubs[topic] = self.rospy.Publisher(topic, cls, queue_size=queue, latch=latch)
        return self._pubs[topic]

    def subscribe_poses(self, topics, watchdog: Watchdog | None = None) -> None:
        for topic in topics:
            def cb(msg, topic=topic):
                self.poses[topic] = pose6_from_msg(msg)
                if watchdog is not None:
                    watchdog.feed(topic)
            self._subs.append(self.rospy.Subscriber(topic, self.ros.PoseStamped, cb,
                                                    queue_size=1))

    def subscribe_twists(self, topics, watchdog: Watchdog | None = None) -> None:
        for topic in topics:
            def cb(msg, topic=topic):
                self.twists[topic] = (msg.linear.x, msg.angular.z)
                if watchdog is not None:
                    watchdog.feed(topic)
            self._subs.append(self.rospy.Subscriber(topic, self.ros.Twist, cb, queue_size=1))

    def wait_subscribers(self, topics, timeout: float) -> list[str]:
        """Wait until every topic has a subscriber; returns those still without one."""
        deadline = time.monotonic() + timeout
        while True:
            missing = [t for t in topics if self._pubs[t].get_num_connections() == 0]
            if not missing or time.monotonic() >= deadline:
                return missing
            time.sleep(0.05)

    def shutdown(self, reason: str = "done") -> None:
        try:
            self.rospy.signal_shutdown(reason)
        except Exception:  # noqa: BLE001 - shutting down anyway
            pass


class CommandOut:
    """The two command publishers, through the limits; remembers what it sent last."""

    def __init__(self, node: RosNode, limits: TwistLimits, clock: Clock = MONOTONIC):
        self.node = node
        self.limits = limits
        self.clock = clock
        self.pub = {T.CMD_EGO: node.publisher(T.CMD_EGO, node.ros.Twist),
                    T.CMD_FOLLOWER: node.publisher(T.CMD_FOLLOWER, node.ros.Twist)}
        self.last = ((0.0, 0.0), (0.0, 0.0))

    def send(self, ego, follower) -> tuple[tuple[float, float], tuple[float, float]]:
        e = self.limits.clamp(*ego)
        f = self.limits.clamp(*follower)
        ros = self.node.ros
        self.pub[T.CMD_EGO].publish(make_twist(ros, *e))
        self.pub[T.CMD_FOLLOWER].publish(make_twist(ros, *f))
        self.last = (e, f)
        return e, f

    def stop(self, repeats: int = STOP_REPEATS) -> None:
        """Zero twists, several times 20 ms apart (a lost message must not leave a robot
        moving), then a pause so the publisher threads deliver them."""
        for _ in range(repeats):
            try:
                self.send((0.0, 0.0), (0.0, 0.0))
            except Exception:  # noqa: BLE001 - keep trying the others
                pass
            self.clock.sleep(0.02)
        self.clock.sleep(0.1)


def _sigterm_as_interrupt() -> None:
    def handler(signum, frame):
        raise KeyboardInterrupt
    try:
        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: the caller handles stopping
        pass


class _StaleReporter:
    def __init__(self, timeout: float):
        self.timeout = timeout
        self.stopped = False

    def update(self, stale: list[str]) -> bool:
        """True while stopped; logs the change of state once."""
        if stale and not self.stopped:
            log(f"watchdog: no pose on {', '.join(stale)} for {self.timeout}s: "
                f"robots stopped")
        elif not stale and self.stopped:
            log("watchdog: poses back, resuming")
        self.stopped = bool(stale)
        return self.stopped


# ------------------------------------------------------------------------------- replay
def run_replay(node: RosNode, session, *, limits: TwistLimits = DEFAULT_LIMITS,
               watchdog_timeout: float = WATCHDOG_TIMEOUT, use_watchdog: bool = True,
               speed: float = 1.0, start: float = 0.0, end: float | None = None,
               loop: bool = False, wait: float = 10.0,
               should_stop: Callable[[], bool] = lambda: False,
               clock: Clock = MONOTONIC) -> int:
    """Publish the recorded commanded twists at 50 Hz (``speed`` x the recorded rate of
    samples: at speed 2 every other sample). The timeline pauses while the watchdog has the
    robots stopped. Returns 0 when the recording has been played."""
    if len(session) == 0:
        raise ValueError(f"{session.file}: the session has no samples to replay")
    if not (math.isfinite(speed) and 0.05 <= speed <= 10.0):
        raise ValueError(f"--speed: must be within 0.05..10, got {speed!r}")
    out = CommandOut(node, limits, clock)
    robots = [T.POSE_EGO, T.POSE_FOLLOWER]
    dog = Watchdog(robots, watchdog_timeout, clock.now)
    if use_watchdog:
        node.subscribe_poses(robots, dog)
    t = session.t
    lo = int(np.searchsorted(t, start - 1e-9))
    hi = len(t) if end is None else int(np.searchsorted(t, end + 1e-9, side="right"))
    if lo >= hi:
        raise ValueError(f"--start/--end: no samples between {start} and {end} s")
    _sigterm_as_interrupt()
    try:
        missing = node.wait_subscribers([T.CMD_EGO, T.CMD_FOLLOWER], wait)
        if missing:
            log(f"nobody subscribes to {', '.join(missing)} yet; publishing anyway")
        if use_watchdog:
            _wait_poses(dog, wait, should_stop, clock)
        log(f"replaying {session.file.name}: samples {lo}..{hi - 1} "
            f"({(hi - lo) / (RATE_HZ * speed):.1f} s)")
        ticker = Ticker(RATE_HZ, clock=clock)
        reporter = _StaleReporter(watchdog_timeout)
        pos = float(lo)
        while not should_stop():
            if use_watchdog and reporter.update(dog.stale()):
                out.send((0.0, 0.0), (0.0, 0.0))
            else:
                i = int(pos)
                out.send(session.cmd_ego[i], session.cmd_follower[i])
                pos += speed
                if pos >= hi:
                    if not loop:
                        break
                    pos = float(lo)
            ticker.wait()
        return 0
    finally:
        out.stop()


def _wait_poses(dog: Watchdog, wait: float, should_stop, clock: Clock = MONOTONIC) -> None:
    deadline = clock.now() + wait
    while dog.stale():
        if should_stop():
            return
        if clock.now() >= deadline:
            raise RuntimeError(f"no mocap poses on {', '.join(dog.stale())} within {wait:.0f}"
                               f" s (use --no-watchdog to replay without mocap)")
        clock.sleep(0.02)


# --------------------------------------------------------------------------------- live
def _planar(p6) -> list[float]:
    return [p6[0], p6[1], p6[5]]


def _end_reason(result) -> str:
    return ("goal reached" if result.success[0] else
            "payload off the path" if result.off_path[0] else
            "robot distance out of range" if result.bad_distance[0] else
            "payload dropped")


def _publish_errors(ros, pub_errors, r) -> list[float]:
    """Publish the task's errors (and nearest waypoint, progress); returns the four errors."""
    errs = [float(r.paper_cte[0]), float(r.paper_he[0]), float(r.geo_cte[0]),
            float(r.geo_he[0])]
    pub_errors.publish(make_array(ros, T.ERROR_FIELDS,
                                  [*errs, int(r.nearest[0]), float(r.progress[0])]))
    return errs


def _live_outputs(node: RosNode, path: TrackedPath):
    """The live loop's publishers (action, errors; the path latched) and its task."""
    pub_action = node.publisher(T.ACTION, node.ros.Float32MultiArray)
    pub_errors = node.publisher(T.ERRORS, node.ros.Float32MultiArray)
    node.publisher(T.PATH, node.ros.Path, latch=True).publish(make_path(node.ros, path.points))
    return pub_action, pub_errors, PathTask(path, 1, TaskConfig(time_limit=math.inf))


def _switch(get: Callable[[], Controller], ctrl: Controller, recorder) -> Controller:
    """The controller to use now (the browser's mode switch may have changed it)."""
    current = get()
    if current is not ctrl:
        current.reset()
        log(f"live: controller -> {current.name}")
        if recorder is not None:
            recorder.event("mode", controller=current.name)
    return current


def _observe(node: RosNode, task: PathTask, result, t: float, action: np.ndarray):
    """The latest mocap poses (6-vectors by topic, planar poses) and the task's step."""
    p6 = {k: node.poses[k] for k in T.POSE_TOPICS}
    poses = np.array([_planar(p6[k]) for k in T.POSE_TOPICS])
    z = np.array([p6[T.POSE_BOX][2]])
    if result is None:
        return p6, poses, task.reset(poses[None], z)
    return p6, poses, task.evaluate(poses[None], z, np.array([t]), action[None])


def _record_live(recorder, t: float, action, commands, p6, errs, r) -> None:
    e, f, lateral = commands
    recorder.record(t=t, action=action, cmd_ego=e, cmd_follower=f, ego=p6[T.POSE_EGO],
                    follower=p6[T.POSE_FOLLOWER], payload=p6[T.POSE_BOX], errors=errs,
                    lateral=lateral, nearest=int(r.nearest[0]), progress=float(r.progress[0]),
                    obs=r.obs[0], dropped=bool(r.dropped[0]))


def run_live(node: RosNode, controller: Controller | Callable[[], Controller],
             path: TrackedPath, *,
             limits: TwistLimits = DEFAULT_LIMITS, watchdog_timeout: float = WATCHDOG_TIMEOUT,
             recorder=None, duration: float | None = None, wait: float = 10.0,
             stop_at_end: bool = True, should_stop: Callable[[], bool] = lambda: False,
             clock: Clock = MONOTONIC) -> int:
    """The deployment loop on real mocap poses. ``controller`` is a Controller, or a
    function returning the current one (the browser's mode switch). Ends (robots stopped)
    when the task ends (goal reached, payload off the path, robots too close or far,
    payload dropped) unless ``stop_at_end`` is false, after ``duration`` s, or on Ctrl-C.
    Returns 0 at the goal or after ``duration``, 3 when the task failed."""
    get = controller if callable(controller) and not isinstance(controller, Controller) \
        else (lambda: controller)
    out = CommandOut(node, limits, clock)
    dog = Watchdog(T.POSE_TOPICS, watchdog_timeout, clock.now)
    node.subscribe_poses(T.POSE_TOPICS, dog)
    pub_action, pub_errors, task = _live_outputs(node, path)
    _sigterm_as_interrupt()
    ctrl = get()
    if recorder is not None:
        recorder.begin(path=path, controller=ctrl.name, extra={
            "mode": "drive-live", "limits": [limits.max_forward, limits.max_yaw]})
    status = 0
    try:
        _wait_poses(dog, wait, should_stop, clock)
        log(f"live: {ctrl.name} on {path.source}; Ctrl-C stops the robots")
        ctrl.reset()
        ticker = Ticker(RATE_HZ, clock=clock)
        reporter = _StaleReporter(watchdog_timeout)
        result = None
        action = np.zeros(5)
        t = 0.0
        while not should_stop():
            if reporter.update(dog.stale()):
                out.send((0.0, 0.0), (0.0, 0.0))
                ticker.wait()
                continue
            ctrl = _switch(get, ctrl, recorder)
            p6, poses, result = _observe(node, task, result, t, action)
            if stop_at_end and bool(result.done[0]):
                log(f"live: task ended ({_end_reason(result)}); robots stopped")
                status = 0 if result.success[0] else 3
                break
            raw = ctrl.act(ControlInput(t, poses, result.obs[0], path, result.extra[0]))
            action = sanitize_action(np.asarray(raw, float).reshape(5))
            bvx, bw, bvy = geometry.follower_command(ctrl.follower_conversion, poses[0],
                                                     poses[1], action[2:])
            e, f = out.send((action[0], action[1]), (bvx, bw))
            pub_action.publish(make_array(node.ros, T.ACTION_FIELDS, action))
            r = result
            errs = _publish_errors(node.ros, pub_errors, r)
            t += 1.0 / RATE_HZ
            if recorder is not None:
                _record_live(recorder, t, action, (e, f, bvy), p6, errs, r)
            if duration is not None and t >= duration - 1e-9:
                break
            ticker.wait()
        return status
    finally:
        out.stop()


__all__ = ["RosNode", "CommandOut", "Ticker", "run_replay", "run_live", "wait_for_master"]
