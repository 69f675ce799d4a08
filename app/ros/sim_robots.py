"""``drive sim``: the simulator as the robots. It publishes the mocap poses on the real
topic names and obeys /cmd_vel and /cmd_vel_follower (each robot in its own body frame), so
a controller written for the real robots drives it unchanged."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from app import geometry
from app.paths import TrackedPath
from app.ros.bridge import (
    DEFAULT_LIMITS,
    RATE_HZ,
    RosNode,
    Ticker,
    _publish_errors,
    _sigterm_as_interrupt,
    log,
)
from app.ros.env import make_path, make_pose
from app.ros.safety import MONOTONIC, WATCHDOG_TIMEOUT, Clock, TwistLimits, Watchdog
from app.session import topics as T
from app.task import ACTION_LIMITS, PathTask, TaskConfig


def _begin_sim_recording(recorder, world, path: TrackedPath) -> None:
    from dataclasses import asdict

    recorder.begin(config=world.config, path=path, controller="ros",
                   bumps=[{"id": i, **asdict(b)} for i, b in sorted(world.bumps.items())],
                   leg=[fw.leg_target for fw in world.firmware],
                   extra={"mode": "drive-sim", "lowlevel": asdict(world.lowlevel_config)})


def _commands(node: RosNode, dog: Watchdog, limits: TwistLimits, timeout: float,
              now: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """The ego's and the follower's latest twists, clamped; zero once older than
    ``timeout``."""
    def twist(topic: str) -> tuple[float, float]:
        if dog.age(topic, now) > timeout:
            return (0.0, 0.0)
        return limits.clamp(*node.twists.get(topic, (0.0, 0.0)))

    return twist(T.CMD_EGO), twist(T.CMD_FOLLOWER)


def _record_sim(recorder, t: float, world, action, commands, info, errs, r) -> None:
    s = world.state()
    recorder.record(t=t, sim_t=s.time, action=action, cmd_ego=commands[0],
                    cmd_follower=commands[1], exec_ego=info.ego_twist,
                    exec_follower=info.follower_twist, ego=s.ego, follower=s.follower,
                    payload=s.payload, errors=errs, nearest=int(r.nearest[0]),
                    progress=float(r.progress[0]), obs=r.obs[0],
                    leg=[fw.leg_target for fw in world.firmware], dropped=s.dropped)


def run_sim(node: RosNode, world, path: TrackedPath, *, limits: TwistLimits = DEFAULT_LIMITS,
            cmd_timeout: float = WATCHDOG_TIMEOUT, recorder=None,
            duration: float | None = None, realtime: float = 1.0,
            should_stop: Callable[[], bool] = lambda: False, clock: Clock = MONOTONIC) -> int:
    """The simulator as the robots: publish mocap poses (and errors) at 50 Hz of clock time
    (``realtime`` x), step the world with the latest twists from /cmd_vel and
    /cmd_vel_follower; a robot whose command is older than ``cmd_timeout`` of clock time
    gets zero."""
    if not (math.isfinite(realtime) and 0.1 <= realtime <= 10.0):
        raise ValueError(f"--realtime: must be within 0.1..10, got {realtime!r}")
    ros = node.ros
    dog = Watchdog([T.CMD_EGO, T.CMD_FOLLOWER], cmd_timeout, clock.now)
    node.subscribe_twists([T.CMD_EGO, T.CMD_FOLLOWER], dog)
    pubs = {k: node.publisher(k, ros.PoseStamped) for k in T.POSE_TOPICS}
    pub_errors = node.publisher(T.ERRORS, ros.Float32MultiArray)
    node.publisher(T.PATH, ros.Path, latch=True).publish(make_path(ros, path.points))
    task = PathTask(path, 1, TaskConfig(time_limit=math.inf))
    s = world.state()
    result = task.reset(world.planar_poses()[None], np.array([s.payload[2]]))
    if recorder is not None:
        _begin_sim_recording(recorder, world, path)
    _sigterm_as_interrupt()

    def publish(state) -> None:
        stamp = ros.rospy.Time.now()
        for topic, pose in zip(T.POSE_TOPICS, (state.ego, state.follower, state.payload),
                               strict=True):
            pubs[topic].publish(make_pose(ros, pose, stamp))

    log(f"sim: publishing mocap poses, obeying {T.CMD_EGO} and {T.CMD_FOLLOWER} "
        f"(timeout {cmd_timeout}s); Ctrl-C quits")
    publish(s)
    ticker = Ticker(RATE_HZ, realtime, clock)
    k = 0
    while not should_stop():
        e, f = _commands(node, dog, limits, cmd_timeout, clock.now())
        pre = world.planar_poses()
        info = world.step(ego_twist=e, follower_twist=f)
        if info.physics_error:
            log(f"sim: physics error ({info.physics_error}); resetting the world")
            world.reset()
            task.reset(world.planar_poses()[None], np.array([world.state().payload[2]]))
        s = world.state()
        k += 1
        rel = geometry.relative_twist(geometry.relative(pre[0], pre[1]),
                                      np.array([f[0], 0.0, f[1]]))
        action = np.array([e[0], e[1], rel[0], rel[1], rel[2]])
        result = task.evaluate(world.planar_poses()[None], np.array([s.payload[2]]),
                               np.array([s.time]), np.clip(action, -ACTION_LIMITS,
                                                           ACTION_LIMITS)[None])
        publish(s)
        r = result
        errs = _publish_errors(ros, pub_errors, r)
        if recorder is not None:
            _record_sim(recorder, k / RATE_HZ, world, action, (e, f), info, errs, r)
        if duration is not None and k / RATE_HZ >= duration - 1e-9:
            break
        ticker.wait()
    return 0


__all__ = ["run_sim"]
