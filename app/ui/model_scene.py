"""The browser's view of a compiled MuJoCo model, drawn from the model's own geoms.

After mjviser's approach (viser handles built from the model, moved from ``xpos``/``xquat``):
the scene tree mirrors the kinematic tree, one frame per body that carries a drawn geom (and
its ancestors), each geom a mesh, box, cylinder or sphere under its body's frame at the
geom's pose in the body. :meth:`ModelScene.update` sets ``qpos`` on the view's own
``MjData``, runs ``mj_kinematics`` and sends every body's pose relative to its parent body in
one atomic update; a pose that did not change is not sent, so a fixed link costs nothing and
a hinge's child costs one orientation.

The view keeps its own copy of the model: the sizes of resizable geoms (the payload box, the
bumps' length) and mocap poses (the bumps) are set on it by whoever draws, and never touch the
simulated model.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import mujoco
import numpy as np
import viser

from app.model.scene import VISUAL_GROUP

DRAWN_GROUPS = (0, VISUAL_GROUP)  # the payload and the bumps; the robots' visual meshes
POSE_EPS = 1e-9  # smaller changes of a local pose are not sent

_GEOM = mujoco.mjtGeom


def _rgb(rgba: np.ndarray) -> tuple[int, int, int]:
    return tuple(int(round(255 * float(c))) for c in rgba[:3])


class ModelScene:
    """Viser nodes of a model's drawn geoms (groups ``groups``, planes left out)."""

    def __init__(self, server: viser.ViserServer, model: mujoco.MjModel,
                 groups: tuple[int, ...] = DRAWN_GROUPS):
        self.server = server
        self.model = copy.copy(model)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.geoms = [g for g in range(m.ngeom)
                      if m.geom_group[g] in groups and m.geom_type[g] != _GEOM.mjGEOM_PLANE]
        bodies: set[int] = set()
        for g in self.geoms:
            b = int(m.geom_bodyid[g])
            while b != 0:
                bodies.add(b)
                b = int(m.body_parentid[b])
        self.bodies = sorted(bodies)  # MuJoCo numbers parents before their children
        self.nodes: dict[int, str] = {}
        for b in self.bodies:
            name = m.body(b).name or f"body{b}"
            parent = int(m.body_parentid[b])
            self.nodes[b] = (f"/{name}" if parent == 0
                             else f"{self.nodes[parent]}/{name.rsplit('/', 1)[-1]}")
        self._add_parents()
        self.frames = {b: server.scene.add_frame(self.nodes[b], show_axes=False)
                       for b in self.bodies}
        self.on_geom_added: Callable[[str, viser.SceneNodeHandle], None] = lambda n, h: None
        self.handles: dict[int, viser.SceneNodeHandle] = {}
        for g in self.geoms:
            self.handles[g] = self._add_geom(g)
        self._sent = np.full((m.nbody, 7), np.nan)
        self._visible = {b: True for b in self.bodies}

    def _add_parents(self) -> None:
        """Plain frames for name prefixes that are not bodies (``/ego`` of ``/ego/base_link``)."""
        names = set(self.nodes.values())
        for node in sorted(names):
            parts = node.strip("/").split("/")
            for k in range(1, len(parts)):
                prefix = "/" + "/".join(parts[:k])
                if prefix not in names:
                    self.server.scene.add_frame(prefix, show_axes=False)
                    names.add(prefix)

    def geom_node(self, g: int) -> str:
        name = self.model.geom(g).name.rsplit("/", 1)[-1] or f"geom{g}"
        return f"{self.nodes[int(self.model.geom_bodyid[g])]}/{name}"

    def _add_geom(self, g: int) -> viser.SceneNodeHandle:
        m, sc = self.model, self.server.scene
        kind, size, rgba = m.geom_type[g], m.geom_size[g], m.geom_rgba[g]
        pose = {"position": m.geom_pos[g].copy(), "wxyz": m.geom_quat[g].copy()}
        look = {"color": _rgb(rgba), "opacity": None if rgba[3] >= 1 else float(rgba[3])}
        name = self.geom_node(g)
        if kind == _GEOM.mjGEOM_MESH:
            i = int(m.geom_dataid[g])
            v0, nv = m.mesh_vertadr[i], m.mesh_vertnum[i]
            f0, nf = m.mesh_faceadr[i], m.mesh_facenum[i]
            handle = sc.add_mesh_simple(name, m.mesh_vert[v0:v0 + nv].astype(np.float32),
                                        m.mesh_face[f0:f0 + nf].astype(np.uint32), **look,
                                        **pose)
        elif kind == _GEOM.mjGEOM_BOX:
            handle = sc.add_box(name, dimensions=tuple(2 * size), **look, **pose)
        elif kind == _GEOM.mjGEOM_CYLINDER:
            handle = sc.add_cylinder(name, radius=float(size[0]), height=float(2 * size[1]),
                                     radial_segments=48, **look, **pose)
        elif kind == _GEOM.mjGEOM_SPHERE:
            handle = sc.add_icosphere(name, radius=float(size[0]), **look, **pose)
        else:
            raise ValueError(f"geom {name}: type {kind} is not drawn (mesh, box, cylinder or "
                             f"sphere)")
        self.on_geom_added(name, handle)
        return handle

    # ------------------------------------------------------------------ what changes
    def set_geom_size(self, name: str, size) -> None:
        """Resize a drawn geom (the payload box, a bump); its node is re-created."""
        g = self.model.geom(name).id
        size = np.asarray(size, dtype=float)
        if np.array_equal(self.model.geom_size[g], size):
            return
        self.model.geom_size[g] = size
        self.handles[g].remove()
        self.handles[g] = self._add_geom(g)

    def set_mocap(self, body: str, pos, quat) -> None:
        mid = self.model.body_mocapid[self.model.body(body).id]
        self.data.mocap_pos[mid] = pos
        self.data.mocap_quat[mid] = quat

    def set_visible(self, body: str, visible: bool) -> None:
        b = self.model.body(body).id
        if self._visible[b] != visible:
            self._visible[b] = visible
            self.frames[b].visible = visible

    def resend(self) -> None:
        """Send every pose again on the next update."""
        self._sent[:] = np.nan

    # ------------------------------------------------------------------ per frame
    def update(self, qpos: np.ndarray) -> None:
        """Draw the model at ``qpos`` (and the mocap poses set): ``mj_kinematics``, then each
        body's pose relative to its parent, in one atomic update."""
        d = self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        parent = self.model.body_parentid
        pos, quat = np.zeros(3), np.zeros(4)
        inv_pos, inv_quat = np.zeros(3), np.zeros(4)
        with self.server.atomic():
            for b in self.bodies:
                p = int(parent[b])
                if p == 0:
                    pos[:], quat[:] = d.xpos[b], d.xquat[b]
                else:
                    mujoco.mju_negPose(inv_pos, inv_quat, d.xpos[p], d.xquat[p])
                    mujoco.mju_mulPose(pos, quat, inv_pos, inv_quat, d.xpos[b], d.xquat[b])
                sent = self._sent[b]
                frame = self.frames[b]
                if not np.all(np.abs(pos - sent[:3]) <= POSE_EPS):
                    frame.position = pos.copy()
                    sent[:3] = pos
                if not np.all(np.abs(quat - sent[3:]) <= POSE_EPS):
                    frame.wxyz = quat.copy()
                    sent[3:] = quat
