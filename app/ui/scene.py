"""The shared 3D scene and its sync from a :class:`~app.ui.runner.Snapshot`.

Everyone sees the same scene (server-scoped nodes). The robots, the payload and the bumps
are the MuJoCo model's own geoms (:class:`~app.ui.model_scene.ModelScene`), posed from the
snapshot's ``qpos`` through ``mj_kinematics``: live and in replay alike. :meth:`SceneView.sync`
is called by the UI thread at up to 50 Hz and sends only what changed, in one atomic
update: the bodies' poses every new physics state; the path, bumps, payload box and drawing
preview when their version changes; the trail at 5 Hz.
"""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np
import viser

from app.model import scene as model_scene
from app.sim.spring import BODIES, MAX_FORCE
from app.ui.drawing import PathDrawer
from app.ui.model_scene import ModelScene
from app.ui.snapshot import Snapshot
from app.ui.text import plain

PATH_COLOR = (40, 110, 220)
DRAFT_COLOR = (230, 60, 60)
PREVIEW_COLOR = (240, 150, 40)
TRAIL_COLOR = (30, 170, 90)
HANDLE_COLOR = (255, 120, 0)
MAX_PATH_SEGMENTS = 4000
MAX_WAYPOINT_MARKS = 300
TRAIL_PERIOD = 0.2  # s
HANDLE_HEIGHT = 0.75  # m above the ground
SPRING_COLOR = (220, 30, 200)
FORCE_COLOR = (230, 40, 40)
ARROW_M_PER_N = 0.01  # the force arrow's length: 80 N is 0.8 m


def force_arrow(point: np.ndarray, force: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Line segments (K, 2, 3) of an arrow for ``force`` (N) applied at ``point``, and the
    arrow's tip."""
    n = float(np.linalg.norm(force))
    tip = point + force * ARROW_M_PER_N
    if n < 1e-6:
        return np.array([[point, point]], dtype=np.float32), tip
    u = force / n
    side = np.cross(u, (0.0, 0.0, 1.0))
    if np.linalg.norm(side) < 1e-3:
        side = np.cross(u, (1.0, 0.0, 0.0))
    side /= np.linalg.norm(side)
    head = min(0.08, 0.4 * n * ARROW_M_PER_N)
    back = tip - head * u
    segs = [[point, tip], [tip, back + 0.5 * head * side], [tip, back - 0.5 * head * side]]
    return np.array(segs, dtype=np.float32), tip


def _segments(points: np.ndarray, z: float, max_segments: int) -> np.ndarray:
    """(N-1, 2, 3) line segments through ``points`` (decimated to ``max_segments``)."""
    pts = np.asarray(points, dtype=float)
    if len(pts) > max_segments + 1:
        idx = np.unique(np.linspace(0, len(pts) - 1, max_segments + 1).round().astype(int))
        pts = pts[idx]
    p3 = np.column_stack([pts, np.full(len(pts), z)])
    return np.stack([p3[:-1], p3[1:]], axis=1).astype(np.float32)


def grabbable_geoms(view: ModelScene) -> dict[int, str]:
    """The drawn geoms of the bodies the mouse spring may grab, with the body each belongs to
    (a robot's wheel grabs that robot)."""
    m = view.model
    roots = {m.body(name).id: key for key, name in BODIES.items()}
    return {g: roots[int(m.body_rootid[m.geom_bodyid[g]])] for g in view.geoms
            if int(m.body_rootid[m.geom_bodyid[g]]) in roots}


class SceneView:
    def __init__(self, server: viser.ViserServer, drawer: PathDrawer, model: mujoco.MjModel):
        self.server = server
        self.drawer = drawer
        sc = server.scene
        sc.set_up_direction("+z")
        sc.add_grid("/ground", width=60.0, height=60.0, cell_size=0.5, section_size=2.0,
                    plane_color=(236, 238, 240), plane_opacity=1.0, shadow_opacity=0.2,
                    cell_color=(205, 208, 212), section_color=(160, 165, 172),
                    position=(0.0, 0.0, -0.001))
        self.bodies = ModelScene(server, model)
        self._payload_geom = self.bodies.model.geom("payload").id
        self.grabbable = grabbable_geoms(self.bodies)  # geom -> payload, ego or follower
        self._announced: dict[int, object] = {}  # geom -> node last handed to on_body_created
        self.nearest = sc.add_icosphere("/nearest", radius=0.035, color=(220, 40, 40),
                                        position=(0.0, 0.0, 0.01))
        self.handle = sc.add_icosphere("/drive_handle", radius=0.07, color=HANDLE_COLOR,
                                       opacity=0.85, visible=False)
        self._bump_key = None
        self._path_version = -1
        self._draft_version = -1
        self._trail_t = 0.0
        self._trail_n = None
        self._seq = -1
        self._push_label = None  # the force's label while a body is grabbed
        self._caption = None
        self._handle_visible = False
        self.updates = 0  # scene syncs that sent new poses

    # -------------------------------------------------------------------- parts
    @property
    def payload(self) -> viser.SceneNodeHandle:
        return self.bodies.handles[self._payload_geom]

    def _sync_bodies(self, snap: Snapshot) -> None:
        view = self.bodies
        view.set_geom_size("payload", np.asarray(snap.payload_size) / 2)
        self.announce_grabbable()
        view.update(snap.qpos)

    def announce_grabbable(self) -> None:
        """Hand every new node of a grabbable body to :meth:`on_body_created` (the payload's
        box is re-created when its size changes)."""
        for g, body in self.grabbable.items():
            handle = self.bodies.handles[g]
            if self._announced.get(g) is not handle:
                self._announced[g] = handle
                self.on_body_created(handle, body)

    def on_body_created(self, handle, body: str) -> None:
        """Hook: the app attaches the mouse-spring drag to each node of the payload and the
        robots here (:class:`~app.ui.grab.Grabs`)."""

    def _sync_path(self, snap: Snapshot) -> None:
        if snap.path_version == self._path_version:
            return
        self._path_version = snap.path_version
        pts = snap.path.points
        sc = self.server.scene
        sc.add_line_segments("/path/line", _segments(pts, 0.004, MAX_PATH_SEGMENTS),
                             colors=PATH_COLOR, thickness=0.012)
        step = max(1, int(math.ceil(len(pts) / MAX_WAYPOINT_MARKS)))
        marks = pts[::step]
        if step > 1 and not np.array_equal(marks[-1], pts[-1]):
            marks = np.vstack([marks, pts[-1:]])
        sc.add_point_cloud("/path/waypoints",
                           np.column_stack([marks, np.full(len(marks), 0.006)]).astype(
                               np.float32),
                           colors=PATH_COLOR, point_size=0.025, point_shape="circle")
        sc.add_icosphere("/path/start", radius=0.05, color=(40, 180, 60),
                         position=(*pts[0], 0.01))
        sc.add_icosphere("/path/end", radius=0.05, color=(200, 40, 40),
                         position=(*pts[-1], 0.01))

    def _sync_bumps(self, snap: Snapshot) -> None:
        """The model's pool of bump bodies: placed, sized and shown as the snapshot says."""
        key = snap.bumps
        if key == self._bump_key:
            return
        self._bump_key = key
        view = self.bodies
        live = {b[0]: b for b in key}
        for i in range(model_scene.BUMP_POOL):
            bump = live.get(i)
            view.set_visible(f"bump{i}", bump is not None)
            if bump is not None:
                _, x, y, yaw, height, length = bump
                view.set_mocap(f"bump{i}", *model_scene.bump_mocap_pose(x, y, yaw, height))
                view.set_geom_size(f"bump{i}", (model_scene.BUMP_RADIUS, length / 2, 0.0))

    def _sync_draft(self) -> None:
        d = self.drawer
        if d.version == self._draft_version:
            return
        self._draft_version = d.version
        sc = self.server.scene
        pts = d.draft()
        if not d.active or len(pts) == 0:
            for name in ("/draft/points", "/draft/line", "/draft/preview"):
                sc.remove_by_name(name)
            return
        sc.add_point_cloud("/draft/points",
                           np.column_stack([pts, np.full(len(pts), 0.02)]).astype(np.float32),
                           colors=DRAFT_COLOR, point_size=0.08, point_shape="circle")
        if len(pts) >= 2:
            sc.add_line_segments("/draft/line", _segments(pts, 0.015, 1000), colors=DRAFT_COLOR,
                                 thickness=0.01)
            preview = d.preview()
            if preview is not None:
                sc.add_line_segments("/draft/preview", _segments(preview, 0.012, 2000),
                                     colors=PREVIEW_COLOR, thickness=0.025)
            else:
                sc.remove_by_name("/draft/preview")
        else:
            sc.remove_by_name("/draft/line")
            sc.remove_by_name("/draft/preview")

    def sync_trail(self, trail: np.ndarray) -> None:
        now = time.monotonic()
        if now - self._trail_t < TRAIL_PERIOD:
            return
        self._trail_t = now
        key = (len(trail), tuple(trail[-1]) if len(trail) else None)
        if key == self._trail_n:
            return
        self._trail_n = key
        sc = self.server.scene
        if len(trail) < 2:
            sc.remove_by_name("/trail")
            return
        sc.add_line_segments("/trail", _segments(trail, 0.008, 3000), colors=TRAIL_COLOR,
                             thickness=0.015)

    def _sync_push(self, snap: Snapshot) -> None:
        """The mouse spring: a thin line from the grabbed point to the mouse, the applied
        force as an arrow from the grabbed point, and its size in newtons."""
        sc = self.server.scene
        push = snap.push
        if push is None:
            if self._push_label is not None:
                for name in ("/push/spring", "/push/force"):
                    sc.remove_by_name(name)
                self._push_label.remove()
                self._push_label = None
            return
        a, b = np.asarray(push.point), np.asarray(push.target)
        sc.add_line_segments("/push/spring", np.array([[a, b]], dtype=np.float32),
                             colors=SPRING_COLOR, thickness=0.006)
        segs, tip = force_arrow(a, np.asarray(push.force))
        sc.add_line_segments("/push/force", segs, colors=FORCE_COLOR, thickness=0.02)
        n = push.newtons
        text = f"{push.body}: {n:.0f} N" + (" (max)" if n >= MAX_FORCE - 0.5 else "")
        if self._push_label is None:
            self._push_label = sc.add_label("/push/label", text, position=tuple(tip),
                                            anchor="bottom-left")
        else:
            self._push_label.text = text
            self._push_label.position = tuple(tip)

    def caption(self, text: str | None, position=(0.0, 0.0, 1.0)) -> None:
        """A line of plain text in the scene above ``position`` (e.g. "Replay of ..." for a
        kiosk view without panels); None removes it."""
        if text is None:
            if self._caption is not None:
                self._caption.remove()
                self._caption = None
            return
        text, pos = plain(text), tuple(float(v) for v in position)
        if self._caption is None:
            self._caption = self.server.scene.add_label("/caption", text, position=pos,
                                                        anchor="bottom-center")
        else:
            self._caption.text = text
            self._caption.position = pos

    def force_resend(self) -> None:
        """Send everything again on the next sync (after showing another source)."""
        self._seq = -1
        self._path_version = None
        self._bump_key = None
        self._trail_n = None
        self._trail_t = 0.0
        self.bodies.resend()

    # -------------------------------------------------------------------- sync
    def sync(self, snap: Snapshot, trail: np.ndarray | None = None) -> bool:
        """Bring the scene up to ``snap``; returns whether new poses were sent."""
        with self.server.atomic():
            self._sync_path(snap)
            self._sync_draft()
            if trail is not None:
                self.sync_trail(trail)
            if snap.seq == self._seq:
                return False
            self._seq = snap.seq
            self._sync_bumps(snap)
            self._sync_bodies(snap)
            i = min(snap.nearest, len(snap.path.points) - 1)
            self.nearest.position = (*snap.path.points[i], 0.012)
            manual = snap.mode == "manual"
            if manual != self._handle_visible:
                self.handle.visible = manual
                self._handle_visible = manual
            if manual:
                e = snap.planar[0]
                self.handle.position = (e[0], e[1], HANDLE_HEIGHT)
            self._sync_push(snap)
        self.updates += 1
        return True
