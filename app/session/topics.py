"""ROS topic names, message types and array layouts shared by export and the ROS bridge.

The names are the real setup's (DESIGN.md section 4): a controller written for the real
robots reads and writes the same topics on a recording, on the simulator and on the robots.
"""

from __future__ import annotations

from app.task import ACTION_NAMES, OBS_NAMES

CMD_EGO = "/cmd_vel"
CMD_FOLLOWER = "/cmd_vel_follower"
POSE_EGO = "/mocap_node/DiabloEgo/pose"
POSE_FOLLOWER = "/mocap_node/DiabloFollower/pose"
POSE_BOX = "/mocap_node/Box/pose"
PATH = "/path"
ACTION = "/diablo_pair/action"
ERRORS = "/diablo_pair/errors"
OBSERVATION = "/diablo_pair/observation"
EVENTS = "/diablo_pair/events"
MOTION_EGO = "/ego/diablo/MotionCmd"
MOTION_FOLLOWER = "/follower/diablo/MotionCmd"

POSE_TOPICS = (POSE_EGO, POSE_FOLLOWER, POSE_BOX)
FRAME_ID = "world"

# Float32MultiArray layouts: the one dimension's label lists the fields in order.
ERROR_FIELDS = ("paper_cte", "paper_he", "geo_cte", "geo_he", "nearest_index", "progress")
ACTION_FIELDS = ACTION_NAMES
OBS_FIELDS = OBS_NAMES

# topic -> (ROS 2 type, ROS 1 type, what it carries)
TOPICS: dict[str, tuple[str, str, str]] = {
    CMD_EGO: ("geometry_msgs/msg/Twist", "geometry_msgs/Twist",
              "ego body twist as commanded: linear.x forward m/s, angular.z yaw rate rad/s"),
    CMD_FOLLOWER: ("geometry_msgs/msg/Twist", "geometry_msgs/Twist",
                   "follower body twist as commanded (its own frame), same fields"),
    POSE_EGO: ("geometry_msgs/msg/PoseStamped", "geometry_msgs/PoseStamped",
               "ego base pose, frame world"),
    POSE_FOLLOWER: ("geometry_msgs/msg/PoseStamped", "geometry_msgs/PoseStamped",
                    "follower base pose, frame world"),
    POSE_BOX: ("geometry_msgs/msg/PoseStamped", "geometry_msgs/PoseStamped",
               "payload (box) centre pose, frame world"),
    PATH: ("nav_msgs/msg/Path", "nav_msgs/Path",
           "the reference path, at the start and on every change"),
    ACTION: ("std_msgs/msg/Float32MultiArray", "std_msgs/Float32MultiArray",
             "the raw 5-vector action: " + ", ".join(ACTION_FIELDS)),
    ERRORS: ("std_msgs/msg/Float32MultiArray", "std_msgs/Float32MultiArray",
             "tracking errors: " + ", ".join(ERROR_FIELDS)),
    OBSERVATION: ("std_msgs/msg/Float32MultiArray", "std_msgs/Float32MultiArray",
                  "the policy's 17-vector observation (noiseless)"),
    EVENTS: ("std_msgs/msg/String", "std_msgs/String",
             "one JSON object per event: {\"kind\", \"t\", ...data}"),
    MOTION_EGO: ("motion_msgs/msg/MotionCtrl", "motion_msgs/MotionCtrl",
                 "ego command in DDT's SDK message: value.forward, value.left (yaw rate), "
                 "value.up (leg height, 0.5 mid, 1.0 max)"),
    MOTION_FOLLOWER: ("motion_msgs/msg/MotionCtrl", "motion_msgs/MotionCtrl",
                      "follower command in DDT's SDK message, same fields"),
}

RATE_HZ = 50.0
