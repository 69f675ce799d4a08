"""Import rospy (an optional dependency) and build ROS 1 messages.

rospy is not on PyPI: it comes from the system (Debian's ``python3-rospy``, in
/usr/lib/python3/dist-packages) or from a ROS install (/opt/ros/noetic). :func:`import_ros`
finds it there if the current interpreter does not have it, appending those folders to
``sys.path`` (after the virtual environment's own packages), or raises
:class:`RosUnavailable` with the install command.
"""

from __future__ import annotations

import os
import sys
import types

ROS_PYTHON_DIRS = ("/usr/lib/python3/dist-packages", "/opt/ros/noetic/lib/python3/dist-packages")
INSTALL_HINT = ("install ROS 1's Python client: `sudo apt install ros-core python3-rospy "
                "python3-geometry-msgs python3-nav-msgs` (Debian/Ubuntu), or source "
                "/opt/ros/noetic/setup.bash")


class RosUnavailable(RuntimeError):
    """rospy (or a message package) cannot be imported; the message says how to install."""


class MasterUnavailable(RuntimeError):
    """No ROS master answers at ROS_MASTER_URI."""


def _try_import():
    import geometry_msgs.msg as geometry_msgs  # noqa: F401
    import rospy
    import std_msgs.msg as std_msgs  # noqa: F401

    return rospy


def import_ros() -> types.SimpleNamespace:
    """rospy and the message classes the bridge uses, as one namespace."""
    try:
        _try_import()
    except ImportError:
        extra = [d for d in ROS_PYTHON_DIRS if os.path.isdir(d) and d not in sys.path]
        sys.path.extend(extra)
        try:
            _try_import()
        except ImportError as exc:
            for d in extra:
                sys.path.remove(d)
            raise RosUnavailable(f"`drive` needs rospy, which is not installed "
                                 f"({exc.name or exc}); {INSTALL_HINT}") from None
    import rosgraph
    import rospy
    from geometry_msgs.msg import Pose, PoseStamped, Twist
    from std_msgs.msg import Float32MultiArray, MultiArrayDimension, String

    try:
        from nav_msgs.msg import Path as NavPath
    except ImportError:  # no python3-nav-msgs: generate the class from its definition
        NavPath = _dynamic_nav_path()
    return types.SimpleNamespace(rospy=rospy, rosgraph=rosgraph, Twist=Twist, Pose=Pose,
                                 PoseStamped=PoseStamped, String=String,
                                 Float32MultiArray=Float32MultiArray,
                                 MultiArrayDimension=MultiArrayDimension, Path=NavPath)


def _dynamic_nav_path():
    import genpy.dynamic

    text = ("Header header\ngeometry_msgs/PoseStamped[] poses\n" + "=" * 80 + "\n"
            "MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n" + "=" * 80 + "\n"
            "MSG: geometry_msgs/PoseStamped\nHeader header\ngeometry_msgs/Pose pose\n"
            + "=" * 80 + "\nMSG: geometry_msgs/Pose\ngeometry_msgs/Point position\n"
            "geometry_msgs/Quaternion orientation\n" + "=" * 80 + "\n"
            "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n" + "=" * 80 + "\n"
            "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n")
    return genpy.dynamic.generate_dynamic("nav_msgs/Path", text)["nav_msgs/Path"]


def master_uri() -> str:
    return os.environ.get("ROS_MASTER_URI", "http://localhost:11311")


def wait_for_master(ros, timeout: float) -> None:
    """Return when the master answers, or raise :class:`MasterUnavailable`."""
    import time

    deadline = time.monotonic() + max(0.0, timeout)
    while True:
        if ros.rosgraph.is_master_online():
            return
        if time.monotonic() >= deadline:
            raise MasterUnavailable(f"no ROS master at {master_uri()} (start `roscore`, or "
                                    f"set ROS_MASTER_URI)")
        time.sleep(0.2)


# ---------------------------------------------------------------------------- messages
def make_twist(ros, v: float, w: float):
    msg = ros.Twist()
    msg.linear.x = float(v)
    msg.angular.z = float(w)
    return msg


def make_pose(ros, pose6, stamp=None, frame: str = "world"):
    from app.session.messages import quaternion

    x, y, z, roll, pitch, yaw = (float(v) for v in pose6)
    msg = ros.PoseStamped()
    msg.header.frame_id = frame
    msg.header.stamp = stamp if stamp is not None else ros.rospy.Time.now()
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
    q = quaternion(roll, pitch, yaw)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = q["x"], q["y"], q["z"], q["w"]
    return msg


def pose6_from_msg(msg) -> tuple[float, ...]:
    """(x, y, z, roll, pitch, yaw) from a PoseStamped (or Pose)."""
    from app.session.messages import rpy

    pose = getattr(msg, "pose", msg)
    p = pose.position
    return (p.x, p.y, p.z, *rpy(pose.orientation))


def make_path(ros, points, stamp=None, frame: str = "world"):
    import numpy as np

    pts = np.asarray(points, float)
    msg = ros.Path()
    msg.header.frame_id = frame
    msg.header.stamp = stamp if stamp is not None else ros.rospy.Time.now()
    seg = np.diff(pts, axis=0)
    yaw = np.arctan2(seg[:, 1], seg[:, 0]) if len(seg) else np.zeros(1)
    yaw = np.concatenate([yaw, yaw[-1:]])
    msg.poses = [make_pose(ros, (p[0], p[1], 0.0, 0.0, 0.0, a), msg.header.stamp, frame)
                 for p, a in zip(pts, yaw, strict=False)]
    return msg


def make_array(ros, fields, values):
    msg = ros.Float32MultiArray()
    data = [float(v) for v in values]
    dim = ros.MultiArrayDimension()
    dim.label, dim.size, dim.stride = ",".join(fields), len(data), len(data)
    msg.layout.dim = [dim]
    msg.data = data
    return msg
