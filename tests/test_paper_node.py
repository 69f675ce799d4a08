"""The shipped ONNX in the paper's own real-robot node.

The node is rebuilt here from its facts (DESIGN.md, "The paper's real-robot node"), not from
app code: poses as mocap gives them (yaw from the quaternion, in (-pi, pi]), the nearest
waypoint over the whole path, the unsigned cross-track error, nothing wrapped, the previous
action after the clip, onnxruntime on input ``obs`` (1 x 17), and the node's own formula
for the follower's forward speed. It drives the simulator with the two body twists, as the
robots would get them on /cmd_vel and /cmd_vel_follower.
"""

import math
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from app import paths as P
from app.control.policy import PolicyController
from app.episode import sim_config_for
from app.evaluate import run_episode
from app.sim.world import World

ROOT = Path(__file__).resolve().parents[1]
ONNX = ROOT / "policies" / "policy.onnx"
CLIP = np.array([0.5, 1.0, 0.5, 0.5, 1.0])


def _in_frame(origin, point):
    x, y, yaw = origin
    dx, dy = point[0] - x, point[1] - y
    return math.cos(yaw) * dx + math.sin(yaw) * dy, -math.sin(yaw) * dx + math.cos(yaw) * dy


def node_inputs(ego, fol, box, path_xy, prev):
    """The node's 17 inputs and its nearest-waypoint index; poses are (x, y, yaw)."""
    d = np.hypot(path_xy[:, 0] - box[0], path_xy[:, 1] - box[1])
    i = int(np.argmin(d))
    j = min(i + 1, len(path_xy) - 1)
    desired = math.atan2(path_xy[j, 1] - path_xy[i, 1], path_xy[j, 0] - path_xy[i, 0])
    e_h, e_c = desired - box[2], float(d[i])
    d_r = math.hypot(ego[0] - fol[0], ego[1] - fol[1])
    obs = [d_r, e_h, e_c, *prev, ego[2] - box[2], box[2] - fol[2], *_in_frame(ego, box),
           *_in_frame(box, fol), ego[2] - fol[2], *_in_frame(ego, fol)]
    return np.array(obs, dtype=np.float32), i, e_c


def node_follower_speed(ego, fol, a):
    xe, ye, yaw_e = ego
    xf, yf, _ = fol
    v_fx, v_fy, w_f = a[2], a[3], a[4]
    d = yaw_e - fol[2]
    big_a, big_c = math.cos(d), math.sin(-d)
    b = w_f * (yf * math.cos(yaw_e) + xe * math.sin(yaw_e) - ye * math.cos(yaw_e)
               - xf * math.sin(yaw_e))
    dd = w_f * (xe * math.cos(yaw_e) - xf * math.cos(yaw_e) + ye * math.sin(yaw_e)
                - yf * math.sin(yaw_e))
    return ((v_fx + v_fy) - (b + dd)) / (big_a + big_c)


def run_node(path: P.TrackedPath, max_steps: int = 4000) -> dict:
    world = World(sim_config_for(path, "S1", "max", 0))
    sess = ort.InferenceSession(str(ONNX), providers=["CPUExecutionProvider"])
    prev = np.zeros(5)
    errors = []
    for _ in range(max_steps):
        s = world.state()
        ego, fol, box = ((p[0], p[1], p[5]) for p in (s.ego, s.follower, s.payload))
        obs, i, e_c = node_inputs(ego, fol, box, path.points, prev)
        if i >= len(path.points) - 2 or s.dropped:
            break
        errors.append(e_c)
        (out,) = sess.run(None, {"obs": obs[None]})
        a = np.clip(out[0].astype(float), -CLIP, CLIP)
        prev = a
        world.step(ego_twist=(a[0], a[1]),
                   follower_twist=(node_follower_speed(ego, fol, a), a[4]))
    return {"dropped": world.state().dropped, "arrived": i >= len(path.points) - 2,
            "cte_rmse": float(np.sqrt(np.mean(np.square(errors)))), "steps": len(errors)}


def test_shipped_onnx_drives_the_pair_in_the_papers_node():
    # An unseen path whose heading stays inside (-pi/2, pi/2), where the node's unwrapped
    # angles agree with ours.
    path = P.TrackedPath(P.sine(length=8.0, amplitude=0.5, wavelength=6.0, spacing=0.005), "sine")
    node = run_node(path)
    ours = run_episode(path, PolicyController.load(ROOT / "policies" / "policy.pt"))
    assert node["arrived"] and not node["dropped"], node
    assert ours["completed"] and not ours["dropped"]
    assert abs(node["cte_rmse"] - ours["cte_rmse"]) <= 0.1 * ours["cte_rmse"], (node, ours)


def test_node_inputs_match_the_observation_where_angles_need_no_wrapping():
    from app.task import PathTask

    path = P.TrackedPath(P.sine(length=6.0, amplitude=0.4, wavelength=5.0, spacing=0.005))
    world = World(sim_config_for(path))
    task = PathTask(path)
    s = world.state()
    r = task.reset(world.planar_poses()[None], np.array([s.payload[2]]))
    for _ in range(60):
        world.step([0.3, 0.2, 0.3, 0.0, 0.2], follower_conversion="paper_node")
        s = world.state()
        r = task.evaluate(world.planar_poses()[None], np.array([s.payload[2]]),
                          np.array([s.time]), np.array([[0.3, 0.2, 0.3, 0.0, 0.2]]))
    ego, fol, box = ((p[0], p[1], p[5]) for p in (s.ego, s.follower, s.payload))
    obs, _, _ = node_inputs(ego, fol, box, path.points, [0.3, 0.2, 0.3, 0.0, 0.2])
    assert np.allclose(obs, r.obs[0], atol=1e-5), (obs, r.obs[0])
    # The simulator's paper-node conversion is the node's formula.
    from app.geometry import paper_node_follower_speed

    a = [0.3, 0.2, 0.25, 0.05, 0.3]
    assert paper_node_follower_speed(ego, fol, a[2:]) == pytest.approx(
        node_follower_speed(ego, fol, a))
