"""The browser scene is drawn from the MuJoCo model: its visual meshes are geoms of the
compiled model, and every drawn geom sits in the viser scene where MuJoCo has it."""

from __future__ import annotations

import mujoco
import numpy as np
import viser

from app.model import scene
from app.sim.layout import QposLayout
from app.sim.world import World, _quat_to_rpy


def _world_pose(server: viser.ViserServer, name: str) -> np.ndarray:
    """A node's world transform: the product of its own and its parents' local poses."""
    T = np.eye(4)
    parts = name.strip("/").split("/")
    for k in range(1, len(parts) + 1):
        h = server.scene.get_handle_by_name("/" + "/".join(parts[:k]))
        Tk = np.eye(4)
        Tk[:3, :3] = viser.transforms.SO3(np.asarray(h.wxyz)).as_matrix()
        Tk[:3, 3] = h.position
        T = T @ Tk
    return T


def _random_qpos(world: World, rng: np.random.Generator) -> np.ndarray:
    q = world.data.qpos.copy()
    lay = world.layout
    for a, legs, wheels in zip(lay.base, lay.legs, lay.wheels, strict=True):
        q[a:a + 5] = [*rng.uniform(-3, 3, 2), rng.uniform(0.2, 0.5), *rng.uniform(-3, 3, 2)]
        q[list(legs)] = rng.uniform(-1.2, 1.2, 4)
        q[list(wheels)] = rng.uniform(-40, 40, 2)
    quat = rng.normal(size=4)
    q[lay.payload:lay.payload + 7] = [*rng.uniform(-3, 3, 3), *(quat / np.linalg.norm(quat))]
    return q


def test_the_compiled_model_carries_the_visual_meshes():
    m = scene.build_model()
    assert m.nmesh == 18  # nine meshes per robot
    meshes = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    assert len(meshes) == 30
    for g in meshes:
        assert m.geom_contype[g] == m.geom_conaffinity[g] == 0, m.geom(g).name
        assert m.geom_group[g] == scene.VISUAL_GROUP
    drawn = {int(m.geom_group[g]) for g in range(m.ngeom) if g not in meshes}
    assert scene.VISUAL_GROUP not in drawn  # collision shapes and the rest: other groups


def test_every_drawn_geom_is_where_mujoco_has_it():
    from app.ui.model_scene import ModelScene

    world = World()
    m, d = world.model, world.data
    server = viser.ViserServer(port=0, verbose=False)
    try:
        view = ModelScene(server, m)
        visual = [g for g in view.geoms if m.geom_group[g] == scene.VISUAL_GROUP]
        assert len(visual) == 30 and m.geom("payload").id in view.geoms
        rng = np.random.default_rng(12)
        for _ in range(4):
            q = _random_qpos(world, rng)
            view.update(q)
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            for g in view.geoms:
                T = _world_pose(server, view.geom_node(g))
                name = m.geom(g).name
                assert np.allclose(T[:3, 3], d.geom_xpos[g], atol=1e-6), name
                assert np.allclose(T[:3, :3], d.geom_xmat[g].reshape(3, 3), atol=1e-6), name
    finally:
        server.stop()


def test_only_poses_that_changed_are_sent():
    from app.ui.model_scene import ModelScene

    world = World()
    server = viser.ViserServer(port=0, verbose=False)
    try:
        view = ModelScene(server, world.model)
        q = world.data.qpos.copy()
        view.update(q)
        sent = []
        wire = server.scene._websock_interface
        real = wire.queue_message
        wire.queue_message = lambda msg: (sent.append(msg), real(msg))[1]
        view.update(q)
        assert [type(msg).__name__ for msg in sent if hasattr(msg, "name")] == []
        q[world.layout.wheels[0][0]] += 0.5  # only the ego's left wheel turns
        view.update(q)
        moved = [(type(msg).__name__, msg.name) for msg in sent if hasattr(msg, "name")]
        assert moved == [("SetOrientationMessage", view.nodes[world.model.body(
            "ego/wheel_left").id])]
    finally:
        server.stop()


def test_qpos_from_recorded_poses_round_trips():
    """Version 1 session files have poses, not qpos: the layout rebuilds one."""
    world = World()
    s = world.state()
    layout = QposLayout.of(world.model)
    q = layout.qpos_from_poses(world.model.qpos0, s.ego, s.follower, s.payload,
                               s.leg_lengths[:, 0])
    a = layout.payload
    assert np.allclose(q[a:a + 3], s.payload[:3])
    assert np.allclose(_quat_to_rpy(q[a + 3:a + 7]), s.payload[3:6], atol=1e-9)
    for r, base in enumerate(layout.base):
        assert np.allclose(q[base:base + 2], world.data.qpos[base:base + 2])
        assert np.allclose(q[list(layout.legs[r])], world.data.qpos[list(layout.legs[r])],
                           atol=2e-3)


def _drawn_poses(server: viser.ViserServer, view) -> dict[str, np.ndarray]:
    """World pose and visibility of every drawn geom's node."""
    out = {}
    for g in view.geoms:
        name = view.geom_node(g)
        body = view.frames[int(view.model.geom_bodyid[g])]
        out[name] = (_world_pose(server, name), bool(body.visible))
    return out


def test_a_replay_frame_is_the_live_frame_it_recorded(tmp_path):
    from app.paths import TrackedPath, straight
    from app.session.recorder import Recorder
    from app.session.replay import Replay
    from app.ui.drawing import PathDrawer
    from app.ui.replay_panel import FrameCache, snapshot_from_frame
    from app.ui.runner import SimRunner
    from app.ui.scene import SceneView

    runner = SimRunner(TrackedPath(straight(5.0), "straight"))  # not started: commands run here
    runner.set_mode("baseline").result()
    runner.set_leg_height("mid", "follower").result()
    runner.add_bump_ahead(1.0).result()
    runner.set_payload(None, size=(1.5, 0.12, 0.05), mass=1.5).result()
    server = viser.ViserServer(port=0, verbose=False)
    try:
        scene = SceneView(server, PathDrawer(), runner.world.model)
        recorder = Recorder(tmp_path / "run.session.jsonl")
        runner.call(lambda r: recorder.attach(r.episode))
        live = {}
        for k in range(40):
            runner.step_once().result()
            scene.sync(runner.snapshot)
            if k % 13 == 0:
                live[k] = _drawn_poses(server, scene.bodies)
        recorder.close()
        cache = FrameCache(Replay.load(tmp_path / "run.session.jsonl"))
        assert not cache.replay.warnings
        for k, want in live.items():
            scene.sync(snapshot_from_frame(cache, k, runner.snapshot, seq=10**9 + k))
            got = _drawn_poses(server, scene.bodies)
            assert got.keys() == want.keys()
            assert [n for n, (_, shown) in got.items() if "bump" in n and shown] == ["/bump0/bump0"]
            assert np.allclose(scene.payload.dimensions, (1.5, 0.12, 0.05))
            for name, (T, visible) in want.items():
                assert got[name][1] == visible, name
                assert np.allclose(got[name][0], T, atol=1e-6), (k, name)
    finally:
        server.stop()
