"""Small rospy tools for checking a setup (and for the tests), each its own node.

  python -m app.ros.probe echo /cmd_vel /cmd_vel_follower --out msgs.jsonl [--duration S]
      one JSON line per message: topic, receive times (monotonic and wall), fields
  python -m app.ros.probe poses [--rate 100] [--duration S] [--linger S] [--stamp-file F]
      publish still mocap poses for the pair (ego ahead of the follower), then stop
  python -m app.ros.probe twist --v 0.3 --w 0 [--follower] [--duration S] [--watch-out F]
      publish a twist at 50 Hz on /cmd_vel (and /cmd_vel_follower), recording the ego's
      mocap pose before, during and after
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time

from app.ros.env import import_ros, make_pose, make_twist, pose6_from_msg, wait_for_master
from app.session import topics as T


def _node(ros, name: str) -> None:
    wait_for_master(ros, 15.0)
    ros.rospy.init_node(name, anonymous=True, disable_signals=True)


def _stop_on_term() -> dict:
    flag = {"stop": False}

    def handler(signum, frame):
        flag["stop"] = True
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    return flag


def _fields(msg) -> dict:
    if hasattr(msg, "linear"):
        return {"v": msg.linear.x, "vy": msg.linear.y, "w": msg.angular.z}
    if hasattr(msg, "pose"):
        return {"pose": list(pose6_from_msg(msg)),
                "stamp": msg.header.stamp.to_sec(), "frame": msg.header.frame_id}
    if hasattr(msg, "poses"):
        return {"n_poses": len(msg.poses)}
    if hasattr(msg, "layout"):
        return {"label": msg.layout.dim[0].label if msg.layout.dim else "",
                "data": list(msg.data)}
    return {"data": getattr(msg, "data", None)}


def echo(args) -> int:
    ros = import_ros()
    _node(ros, "probe_echo")
    flag = _stop_on_term()
    classes = {T.CMD_EGO: ros.Twist, T.CMD_FOLLOWER: ros.Twist, T.PATH: ros.Path,
               T.ERRORS: ros.Float32MultiArray, T.ACTION: ros.Float32MultiArray,
               T.EVENTS: ros.String}
    fh = open(args.out, "a", buffering=1) if args.out else sys.stdout

    def cb(msg, topic):
        line = {"topic": topic, "recv": time.monotonic(), "wall": time.time(), **_fields(msg)}
        fh.write(json.dumps(line) + "\n")

    for topic in args.topics:
        ros.rospy.Subscriber(topic, classes.get(topic, ros.PoseStamped), cb, callback_args=topic,
                             queue_size=100)
    if args.ready:
        open(args.ready, "w").close()
    end = time.monotonic() + args.duration
    while not flag["stop"] and time.monotonic() < end:
        time.sleep(0.02)
    fh.flush()
    ros.rospy.signal_shutdown("done")
    return 0


def poses(args) -> int:
    ros = import_ros()
    _node(ros, "probe_poses")
    flag = _stop_on_term()
    pubs = {t: ros.rospy.Publisher(t, ros.PoseStamped, queue_size=10) for t in T.POSE_TOPICS}
    still = {T.POSE_EGO: (0.275, 0.0, 0.36, 0.0, 0.0, 0.0),
             T.POSE_FOLLOWER: (-0.275, 0.0, 0.36, 0.0, 0.0, 0.0),
             T.POSE_BOX: (0.0, 0.0, 0.56, 0.0, 0.0, 0.0)}
    end = time.monotonic() + args.duration
    period = 1.0 / args.rate
    nxt = time.monotonic()
    last = None
    while not flag["stop"] and time.monotonic() < end:
        stamp = ros.rospy.Time.now()
        for t, p in still.items():
            pubs[t].publish(make_pose(ros, p, stamp))
        last = time.time()
        nxt += period
        time.sleep(max(0.0, nxt - time.monotonic()))
    if args.stamp_file:
        with open(args.stamp_file, "w") as fh:
            json.dump({"last_publish_wall": last}, fh)
    end = time.monotonic() + args.linger
    while not flag["stop"] and time.monotonic() < end:
        time.sleep(0.02)
    ros.rospy.signal_shutdown("done")
    return 0


def twist(args) -> int:
    ros = import_ros()
    _node(ros, "probe_twist")
    flag = _stop_on_term()
    seen: list[tuple[float, list[float]]] = []

    def cb(msg):
        seen.append((time.time(), list(pose6_from_msg(msg))))

    ros.rospy.Subscriber(T.POSE_EGO, ros.PoseStamped, cb, queue_size=10)
    pub_e = ros.rospy.Publisher(T.CMD_EGO, ros.Twist, queue_size=10)
    pub_f = ros.rospy.Publisher(T.CMD_FOLLOWER, ros.Twist, queue_size=10)
    deadline = time.monotonic() + 15.0
    while not seen or pub_e.get_num_connections() == 0 or (
            args.follower and pub_f.get_num_connections() == 0):
        if time.monotonic() > deadline or flag["stop"]:
            print(json.dumps({"error": "no pose or no subscriber"}))
            return 1
        time.sleep(0.02)
    time.sleep(0.2)
    before = seen[-1][1]
    t_start = time.time()
    end = time.monotonic() + args.duration
    nxt = time.monotonic()
    while not flag["stop"] and time.monotonic() < end:
        pub_e.publish(make_twist(ros, args.v, args.w))
        if args.follower:
            pub_f.publish(make_twist(ros, args.v, args.w))
        nxt += 0.02
        time.sleep(max(0.0, nxt - time.monotonic()))
    t_stop = time.time()
    at_stop = seen[-1][1]
    time.sleep(args.after)
    result = {"before": before, "at_stop": at_stop, "after": seen[-1][1],
              "t_start": t_start, "t_stop": t_stop,
              "trace": [(t, p[0], p[1]) for t, p in seen if t >= t_start - 0.1]}
    out = json.dumps(result)
    if args.watch_out:
        with open(args.watch_out, "w") as fh:
            fh.write(out)
    else:
        print(out)
    ros.rospy.signal_shutdown("done")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.ros.probe", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="tool", required=True)
    e = sub.add_parser("echo", help="write messages as JSON lines")
    e.add_argument("topics", nargs="+")
    e.add_argument("--out")
    e.add_argument("--duration", type=float, default=3600.0)
    e.add_argument("--ready", help="create this file once subscribed")
    s = sub.add_parser("poses", help="publish still mocap poses")
    s.add_argument("--rate", type=float, default=100.0)
    s.add_argument("--duration", type=float, default=3600.0)
    s.add_argument("--linger", type=float, default=0.0, help="stay up this long afterwards")
    s.add_argument("--stamp-file", help="write the wall time of the last pose here")
    t = sub.add_parser("twist", help="publish a twist, watching the ego's pose")
    t.add_argument("--v", type=float, default=0.3)
    t.add_argument("--w", type=float, default=0.0)
    t.add_argument("--follower", action="store_true", help="send it to the follower too")
    t.add_argument("--duration", type=float, default=2.0)
    t.add_argument("--after", type=float, default=1.0, help="keep watching this long")
    t.add_argument("--watch-out", help="write the result JSON here (default stdout)")
    args = p.parse_args(argv)
    return {"echo": echo, "poses": poses, "twist": twist}[args.tool](args)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
