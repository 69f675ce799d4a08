"""ROS 1 bridge (optional dependency: rospy). ``python -m app drive replay|live|sim``.

- :mod:`app.ros.env`: importing rospy (Debian's or /opt/ros), message helpers.
- :mod:`app.ros.safety`: command limits and the pose/command watchdogs (no ROS needed).
- :mod:`app.ros.bridge`: the three loops (replay, live, sim) on a :class:`RosNode`.
- :mod:`app.ros.drive`: the command line.
- :mod:`app.ros.probe`: small rospy tools (echo topics to JSON lines, publish poses or
  twists) for tests and for checking a setup by hand.
"""
