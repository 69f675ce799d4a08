"""ROS message definitions and the messages of a session, as plain dicts.

:func:`session_messages` turns a :class:`~app.session.format.Session` into the time-ordered
stream of (topic, log time, message) that every exporter writes, so MCAP and the ROS 1 bag
carry the same messages. Messages are nested dicts with ROS field names; the writers encode
them (``mcap-ros2-support`` for CDR, ``rosbags`` for ROS 1).

The ROS 2 definitions (``ros2msg`` text with dependencies, as rosbag2 stores them) are
written out here so the MCAP writer needs no ROS installation. ``motion_msgs/MotionCtrl``
follows DDT's Diablo SDK (``motion_msgs/msg/MotionCtrl``: ``bool mode_mark``,
``MovementCtrlData value`` of float64 forward, left, up, roll, pitch, leg_split, and
``MovementCtrlMode mode`` of six bools).
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from app.model import dimensions as D
from app.session import topics as T
from app.session.format import Session, dumps

SEP = "=" * 80 + "\n"

# Base definitions (ROS 2 names; package-relative type references spelled out).
BASE_DEFS: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    "nav_msgs/Path": "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
    "std_msgs/MultiArrayDimension": "string label\nuint32 size\nuint32 stride\n",
    "std_msgs/MultiArrayLayout": "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n",
    "std_msgs/Float32MultiArray": "std_msgs/MultiArrayLayout layout\nfloat32[] data\n",
    "std_msgs/String": "string data\n",
    "motion_msgs/MovementCtrlData": ("float64 forward\nfloat64 left\nfloat64 up\nfloat64 roll\n"
                                     "float64 pitch\nfloat64 leg_split\n"),
    "motion_msgs/MovementCtrlMode": ("bool pitch_ctrl_mode\nbool roll_ctrl_mode\n"
                                     "bool height_ctrl_mode\nbool stand_mode\nbool jump_mode\n"
                                     "bool split_mode\n"),
    "motion_msgs/MotionCtrl": ("bool mode_mark\nmotion_msgs/MovementCtrlData value\n"
                               "motion_msgs/MovementCtrlMode mode\n"),
}


def _deps(name: str, seen: list[str]) -> list[str]:
    for line in BASE_DEFS[name].splitlines():
        typ = line.split()[0].rstrip("[]")
        if "/" in typ and typ not in seen:
            seen.append(typ)
            _deps(typ, seen)
    return seen


def ros2_msgdef(ros2_type: str) -> str:
    """Full ``ros2msg`` text of ``pkg/msg/Type`` with its dependencies appended."""
    pkg, _, name = ros2_type.split("/")
    short = f"{pkg}/{name}"
    text = BASE_DEFS[short]
    for dep in _deps(short, []):
        text += SEP + f"MSG: {dep}\n" + BASE_DEFS[dep]
    return text


def ros1_msgdefs() -> dict[str, str]:
    """ROS 1 definitions of the custom types (for a typestore): ``pkg/msg/Type`` -> text."""
    return {f"motion_msgs/msg/{n}": BASE_DEFS[f"motion_msgs/{n}"]
            for n in ("MovementCtrlData", "MovementCtrlMode", "MotionCtrl")}


# ----------------------------------------------------------------------------- builders
def stamp(t_unix: float) -> dict:
    sec = math.floor(t_unix)
    nsec = int(round((t_unix - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return {"sec": int(sec), "nanosec": nsec}


def header(t_unix: float, frame: str = T.FRAME_ID) -> dict:
    return {"stamp": stamp(t_unix), "frame_id": frame}


def twist(v: float, w: float) -> dict:
    return {"linear": {"x": float(v), "y": 0.0, "z": 0.0},
            "angular": {"x": 0.0, "y": 0.0, "z": float(w)}}


def quaternion(roll: float, pitch: float, yaw: float) -> dict:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return {"x": sr * cp * cy - cr * sp * sy, "y": cr * sp * cy + sr * cp * sy,
            "z": cr * cp * sy - sr * sp * cy, "w": cr * cp * cy + sr * sp * sy}


def rpy(q) -> tuple[float, float, float]:
    """Roll, pitch, yaw from a quaternion with x, y, z, w attributes or keys."""
    get = (lambda k: q[k]) if isinstance(q, dict) else (lambda k: getattr(q, k))
    x, y, z, w = get("x"), get("y"), get("z"), get("w")
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def pose_stamped(t_unix: float, pose6) -> dict:
    x, y, z, roll, pitch, yaw = (float(v) for v in pose6)
    return {"header": header(t_unix),
            "pose": {"position": {"x": x, "y": y, "z": z},
                     "orientation": quaternion(roll, pitch, yaw)}}


def path_msg(t_unix: float, points: np.ndarray) -> dict:
    pts = np.asarray(points, float)
    seg = np.diff(pts, axis=0)
    yaw = np.arctan2(seg[:, 1], seg[:, 0]) if len(seg) else np.zeros(0)
    yaw = np.concatenate([yaw, yaw[-1:]]) if len(yaw) else np.zeros(len(pts))
    return {"header": header(t_unix),
            "poses": [pose_stamped(t_unix, (p[0], p[1], 0.0, 0.0, 0.0, a))
                      for p, a in zip(pts, yaw, strict=True)]}


def float_array(label_fields, values) -> dict:
    data = [float(v) for v in values]
    return {"layout": {"dim": [{"label": ",".join(label_fields), "size": len(data),
                                "stride": len(data)}], "data_offset": 0},
            "data": data}


def string(text: str) -> dict:
    return {"data": text}


def leg_to_up(height: float) -> float:
    """DDT's ``value.up`` from the leg height: 0.5 at mid (0.14 m), 1.0 at max (0.27 m)."""
    if not math.isfinite(height):
        return 1.0
    up = 0.5 + 0.5 * (height - D.LEG_MID) / (D.LEG_MAX - D.LEG_MID)
    return min(1.0, max(0.0, up))


def motion_ctrl(v: float, w: float, leg: float) -> dict:
    """A value-mode MotionCtrl (``mode_mark`` false: the SDK reads ``value``)."""
    return {"mode_mark": False,
            "value": {"forward": float(v), "left": float(w), "up": leg_to_up(leg),
                      "roll": 0.0, "pitch": 0.0, "leg_split": 0.0},
            "mode": {"pitch_ctrl_mode": False, "roll_ctrl_mode": False,
                     "height_ctrl_mode": True, "stand_mode": True, "jump_mode": False,
                     "split_mode": False}}


def _event_payload(ev) -> str:
    data = {k: v for k, v in ev.data.items() if k != "points"}
    if ev.kind == "path" and "points" in ev.data:
        data["n_points"] = len(ev.data["points"])
    return dumps({"kind": ev.kind, "t": ev.t, **data})


def session_messages(session: Session, motion: bool = True
                     ) -> Iterator[tuple[str, int, dict]]:
    """(topic, log time ns, message) for every message of the session, in time order.

    Per sample (50 Hz): /cmd_vel, /cmd_vel_follower, the three mocap poses, the action, the
    errors, the observation and (``motion``) the two MotionCtrl commands. /path at t = 0 and
    on every change; one /diablo_pair/events message per event. Stamps are t0_unix + t.
    """
    t0 = session.t0_unix
    ns = lambda t: int(round((t0 + t) * 1e9))  # noqa: E731
    events = sorted(session.events, key=lambda e: (e.index, e.t))
    paths = session.header.get("path") or {}
    if paths.get("points"):
        yield T.PATH, ns(0.0), path_msg(t0, paths["points"])
    k = 0
    n = len(session)
    for i in range(n + 1):
        while k < len(events) and (events[k].index <= i or i == n):
            ev = events[k]
            k += 1
            if ev.kind == "path" and ev.data.get("points"):
                yield T.PATH, ns(ev.t), path_msg(t0 + ev.t, ev.data["points"])
            yield T.EVENTS, ns(ev.t), string(_event_payload(ev))
        if i == n:
            break
        t = float(session.t[i])
        tu = t0 + t
        stamp_ns = ns(t)
        ce, cf = session.cmd_ego[i], session.cmd_follower[i]
        yield T.CMD_EGO, stamp_ns, twist(ce[0], ce[1])
        yield T.CMD_FOLLOWER, stamp_ns, twist(cf[0], cf[1])
        yield T.POSE_EGO, stamp_ns, pose_stamped(tu, session.ego[i])
        yield T.POSE_FOLLOWER, stamp_ns, pose_stamped(tu, session.follower[i])
        yield T.POSE_BOX, stamp_ns, pose_stamped(tu, session.payload[i])
        yield T.ACTION, stamp_ns, float_array(T.ACTION_FIELDS, session.action[i])
        yield T.ERRORS, stamp_ns, float_array(
            T.ERROR_FIELDS, [*session.errors[i], session.nearest[i], session.progress[i]])
        yield T.OBSERVATION, stamp_ns, float_array(T.OBS_FIELDS, session.obs[i])
        if motion:
            leg = session.leg[i]
            yield T.MOTION_EGO, stamp_ns, motion_ctrl(ce[0], ce[1], leg[0])
            yield T.MOTION_FOLLOWER, stamp_ns, motion_ctrl(cf[0], cf[1], leg[1])
