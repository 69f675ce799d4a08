"""One Diablo in the viser scene, from the project URDF, with cheap per-frame updates.

viser's ``ViserUrdf.update_cfg`` re-runs the URDF's forward kinematics and re-sends every
joint frame (about 1.5 ms per robot per update); here the scene tree mirrors the kinematic
tree (one frame per link, its meshes under it), and an update sends only the orientation of
the joints that moved: the pose of a revolute joint's child is ``origin * R(axis, q)``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
import viser
import viser.transforms as vtf
import yourdfpy

from app.model.urdf import URDF_PATH

ANGLE_EPS = 1e-4  # rad: smaller joint moves are not sent


def _quat_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    s = np.sin(angle / 2)
    return np.array([np.cos(angle / 2), *(axis * s)])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


_URDF_CACHE: dict[str, yourdfpy.URDF] = {}


def load_urdf(path: Path = URDF_PATH) -> yourdfpy.URDF:
    key = str(path)
    if key not in _URDF_CACHE:
        _URDF_CACHE[key] = yourdfpy.URDF.load(key, build_scene_graph=True, load_meshes=True)
    return _URDF_CACHE[key]


class RobotView:
    """Scene nodes of one robot under ``root`` (e.g. ``/ego``)."""

    def __init__(self, server: viser.ViserServer, root: str, joint_names: tuple[str, ...],
                 urdf: yourdfpy.URDF | None = None):
        self.server = server
        self.root = root
        urdf = urdf or load_urdf()
        self.frame = server.scene.add_frame(root, show_axes=False)
        joints_by_child = {j.child: j for j in urdf.robot.joints}
        paths: dict[str, str] = {}

        def link_path(link: str) -> str:
            if link not in paths:
                j = joints_by_child.get(link)
                paths[link] = (f"{root}/{link}" if j is None
                               else f"{link_path(j.parent)}/{link}")
            return paths[link]

        self._joint_frames: dict[str, viser.FrameHandle] = {}
        self._joint_info: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        server.scene.add_frame(link_path(urdf.base_link), show_axes=False)
        # Frames in tree order (parents first).
        for link in sorted((lk.name for lk in urdf.robot.links),
                           key=lambda n: link_path(n).count("/")):
            j = joints_by_child.get(link)
            if j is None:
                continue
            origin = j.origin if j.origin is not None else np.eye(4)
            q0 = vtf.SO3.from_matrix(origin[:3, :3]).wxyz
            frame = server.scene.add_frame(link_path(link), show_axes=False, wxyz=q0,
                                           position=origin[:3, 3])
            if j.type in ("revolute", "continuous"):
                axis = np.asarray(j.axis if j.axis is not None else (1, 0, 0), dtype=float)
                self._joint_frames[j.name] = frame
                self._joint_info[j.name] = (q0, axis / np.linalg.norm(axis))
        for name in urdf.scene.graph.nodes_geometry:
            mesh = urdf.scene.geometry[name]
            assert isinstance(mesh, trimesh.Trimesh)
            link = urdf.scene.graph.transforms.parents[name]
            mesh = mesh.copy()
            mesh.apply_transform(urdf.get_transform(name, link))
            server.scene.add_mesh_trimesh(f"{link_path(link)}/{name}", mesh)
        missing = [n for n in joint_names if n not in self._joint_frames]
        if missing:
            raise ValueError(f"URDF has no joints {missing}")
        self.joint_names = tuple(joint_names)
        self._sent = np.full(len(joint_names), np.nan)

    def update(self, position, wxyz, joints: np.ndarray) -> None:
        """Set the base pose and the joint angles (in ``joint_names`` order)."""
        self.frame.position = np.asarray(position, dtype=float)
        self.frame.wxyz = np.asarray(wxyz, dtype=float)
        for k, name in enumerate(self.joint_names):
            q = float(joints[k])
            if abs(q - self._sent[k]) < ANGLE_EPS:
                continue
            self._sent[k] = q
            q0, axis = self._joint_info[name]
            self._joint_frames[name].wxyz = _quat_mul(q0, _quat_axis_angle(axis, q))

    def set_visible(self, visible: bool) -> None:
        self.frame.visible = visible
