"""python -m app drive replay|live|sim: the ROS 1 bridge (needs rospy).

  replay SESSION     publish a recording's commands to the real robots at 50 Hz
  live --path FILE   run the policy or the baseline on real mocap poses (the paper's loop)
  sim --path FILE    the simulator as the robots: mocap poses out, /cmd_vel in

Topics are the real setup's: /cmd_vel and /cmd_vel_follower (geometry_msgs/Twist: linear.x
forward, angular.z yaw rate) and /mocap_node/{DiabloEgo,DiabloFollower,Box}/pose
(geometry_msgs/PoseStamped, frame world). Every mode clamps twists to the robots' limits,
stops the robots when poses stop for 0.2 s, and sends zero twists on exit, Ctrl-C and errors.
"""

from __future__ import annotations

import argparse
import math
import sys

from app.ros.safety import WATCHDOG_TIMEOUT, TwistLimits

MODES = ("replay", "live", "sim")


def _positive(value: str) -> float:
    try:
        v = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {value!r}")
    return v


def _common(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("safety and ROS")
    g.add_argument("--max-forward", type=_positive, default=1.0, metavar="M/S",
                   help="forward speed limit (default 1.0, the robots' low-speed mode)")
    g.add_argument("--max-yaw", type=_positive, default=5.0, metavar="RAD/S",
                   help="yaw rate limit (default 5.0)")
    g.add_argument("--watchdog", type=_positive, default=WATCHDOG_TIMEOUT, metavar="S",
                   help="stop the robots when poses (sim: commands) are older than this "
                        "(default 0.2)")
    g.add_argument("--wait", type=_positive, default=10.0, metavar="S",
                   help="how long to wait for the master, subscribers and first poses "
                        "(default 10)")
    g.add_argument("--node-name", default="diablo_pair_drive", help="rospy node name")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m app drive", description=__doc__,
        epilog="ROS_MASTER_URI picks the master. rospy comes from ROS 1 (Debian: apt install "
               "ros-core python3-rospy python3-geometry-msgs python3-nav-msgs). "
               "Topics: docs/sessions_and_ros.md.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="mode", metavar="MODE", required=True)
    _replay_parser(sub)
    _live_parser(sub)
    _sim_parser(sub)
    return p


def _replay_parser(sub) -> None:
    r = sub.add_parser("replay", help="publish a recorded session's commands to the robots",
                       description="Publish the commanded twists of SESSION on /cmd_vel and "
                                   "/cmd_vel_follower at 50 Hz. The robots' mocap poses must "
                                   "arrive (the watchdog pauses the replay and stops the "
                                   "robots when they stop for 0.2 s) unless --no-watchdog.")
    r.add_argument("session", metavar="SESSION", help="a recording (.session.jsonl)")
    r.add_argument("--speed", type=_positive, default=1.0, help="playback speed (default 1)")
    r.add_argument("--start", type=float, default=0.0, metavar="S", help="start time (s)")
    r.add_argument("--end", type=float, default=None, metavar="S", help="end time (s)")
    r.add_argument("--loop", action="store_true", help="start again at the end")
    r.add_argument("--no-watchdog", action="store_true",
                   help="replay open loop without mocap poses (no pose watchdog)")
    _common(r)


def _live_parser(sub) -> None:
    lv = sub.add_parser("live", help="drive the real robots with a controller on mocap poses",
                        description="The paper's deployment loop: mocap poses -> observation "
                                    "-> controller -> /cmd_vel, /cmd_vel_follower at 50 Hz. "
                                    "Stops the robots at the end of the path, when the task "
                                    "fails (payload off the path, robot distance out of "
                                    "range, payload dropped), after --duration, or on Ctrl-C. "
                                    "--controller browser serves the web app and drives the "
                                    "robots with whatever its mode switch selects (Manual: "
                                    "the browser's teleop pad and keys).")
    lv.add_argument("--path", required=True, help="path file (CSV x,y, world frame)")
    lv.add_argument("--controller", choices=("policy", "baseline", "browser"),
                    default="policy")
    lv.add_argument("--port", type=int, default=8080,
                    help="web app port for --controller browser (127.0.0.1 only)")
    lv.add_argument("--policy", help="policy file (.pt), default policies/policy.pt")
    lv.add_argument("--record", metavar="OUT", help="record the run to this session file")
    lv.add_argument("--duration", type=_positive, default=None, metavar="S",
                    help="stop after this many seconds")
    lv.add_argument("--keep-going", action="store_true",
                    help="do not stop when the task ends (goal, off path, ...)")
    _common(lv)


def _sim_parser(sub) -> None:
    s = sub.add_parser("sim", help="the simulator as the robots (mocap out, /cmd_vel in)",
                       description="Run the simulator in real time as if it were the robots: "
                                   "it publishes the mocap poses on the real topic names and "
                                   "obeys /cmd_vel and /cmd_vel_follower (each robot in its "
                                   "own body frame), so a controller written for the real "
                                   "robots drives it unchanged. A robot whose command is "
                                   "older than --watchdog stops.")
    s.add_argument("--path", required=True, help="path file: the start pose and /path")
    s.add_argument("--payload", choices=("S1", "S2"), default="S1")
    s.add_argument("--height", default="max", help="max, mid or metres")
    s.add_argument("--bumps", default="none", help="none, single or dual")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--record", metavar="OUT", help="record the run to this session file")
    s.add_argument("--duration", type=_positive, default=None, metavar="S",
                   help="quit after this many seconds of sim time")
    s.add_argument("--realtime", type=_positive, default=1.0,
                   help="speed relative to the wall clock (default 1)")
    _common(s)


def _height(value: str):
    return value if value in ("max", "mid") else float(value)


def browser_controller_app(path, policy: str | None, port: int):
    """The web app whose mode switch (and Manual teleop) drives the real robots. Its own
    simulation stays paused: the browser is the control panel, the robots are real."""
    from app.ui.server import DEFAULT_POLICY, App

    app = App(path, port=port, policy_file=policy or DEFAULT_POLICY, verbose=False,
              load_policy_async=False).start()
    app.runner.set_mode("manual").result(5.0)
    app.runner.pause("Driving the real robots over ROS: the simulation is paused").result(5.0)
    print(f"drive: browser control at {app.url} (Manual mode: pad or W/A/S/D)",
          file=sys.stderr)
    return app


def app_controller_getter(app):
    """The controller the browser's mode switch selects now (Idle if it is not available)."""

    def current():
        runner = app.runner
        return runner.controllers.get(runner.snapshot.mode, runner.controllers["idle"])

    return current


def _inputs(args) -> dict:
    """What the mode needs, read and checked before the node starts: the session (replay),
    the path and the controller (live; ``app`` for the browser's), the world (sim)."""
    if args.mode == "replay":
        from app.session.format import load_session

        session = load_session(args.session)
        for w in session.warnings:
            print(f"warning: {w}", file=sys.stderr)
        return {"session": session}
    from app.paths import TrackedPath

    path = TrackedPath.from_file(args.path)
    if args.mode == "live" and args.controller == "browser":
        app = browser_controller_app(path, args.policy, args.port)
        return {"path": path, "app": app, "controller": app_controller_getter(app)}
    if args.mode == "live":
        from app.evaluate import make_controller

        return {"path": path, "controller": make_controller(args.controller, path, args.policy)}
    from app.episode import place_bumps, sim_config_for
    from app.sim.world import World

    world = World(sim_config_for(path, args.payload, _height(args.height), args.seed))
    place_bumps(world, path, args.bumps)
    return {"path": path, "world": world}


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    from app.ros.env import MasterUnavailable, RosUnavailable

    limits = TwistLimits(min(args.max_forward, 1.0), min(args.max_yaw, 5.0))
    if args.max_forward > 1.0 or args.max_yaw > 5.0:
        print("warning: limits above the robots' (1.0 m/s, 5.0 rad/s) are capped there",
              file=sys.stderr)
    recorder = None
    node = None
    app = None
    try:
        # Everything that can fail on user input is checked before the node starts.
        inputs = _inputs(args)
        app = inputs.get("app")
        if getattr(args, "record", None):
            from app.session.recorder import Recorder

            recorder = Recorder(args.record, source=f"drive-{args.mode}")

        from app.ros.bridge import RosNode, run_live, run_replay
        from app.ros.sim_robots import run_sim

        node = RosNode(args.node_name, wait_master=args.wait)
        session, path = inputs.get("session"), inputs.get("path")
        if args.mode == "replay":
            return run_replay(node, session, limits=limits, watchdog_timeout=args.watchdog,
                              use_watchdog=not args.no_watchdog, speed=args.speed,
                              start=args.start, end=args.end, loop=args.loop, wait=args.wait)
        if args.mode == "live":
            return run_live(node, inputs["controller"], path, limits=limits,
                            watchdog_timeout=args.watchdog, recorder=recorder,
                            duration=args.duration, wait=args.wait,
                            stop_at_end=not args.keep_going)
        return run_sim(node, inputs["world"], path, limits=limits, cmd_timeout=args.watchdog,
                       recorder=recorder, duration=args.duration, realtime=args.realtime)
    except (RosUnavailable, MasterUnavailable) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("drive: interrupted; robots stopped", file=sys.stderr)
        return 130
    finally:
        if recorder is not None:
            summary = recorder.close()
            print(f"drive: recorded {summary['samples']} samples to {summary['file']}",
                  file=sys.stderr)
        if node is not None:
            node.shutdown()
        if app is not None:
            app.stop()
