"""Build the MuJoCo scene: ground, two Diablos from the project URDF, a payload, a bump pool.

The compiled model is the one description of the robots: what is simulated and what the
browser draws. MuJoCo drops URDF visuals by default; here they are kept, as mesh geoms that
never collide (``contype = conaffinity = 0``) in their own group, :data:`VISUAL_GROUP`; the
collision primitives go to :data:`COLLISION_GROUP`. Body masses and inertias come from the
URDF's inertials, so the visuals change nothing in the dynamics.

``mujoco.MjSpec`` adds what the URDF cannot say:

* the pitch lock of the paper's simulator: the base gets slide x/y/z, yaw and roll joints
  instead of a free joint, so the planar pose is read straight from ``qpos``;
* actuators: PD position servos on hip and knee, velocity servos on the wheels;
* contact settings: collision bits so that wheels touch the ground and bumps, the payload
  touches the cross bars, the torsos touch each other, and nothing touches its own robot;
  geom priority so that the ground's and the payload's friction are the ones that count.

Everything that the user can change while the simulation runs (bumps, frictions, payload
mass and size) is a model field edit on this one compiled model, so the state is never lost.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from app.model import dimensions as D
from app.model.urdf import ASSETS, URDF_PATH

ROBOTS = ("ego", "follower")
TIMESTEP = 0.005

# Geom groups: what the browser draws (VISUAL_GROUP) and what only collides.
VISUAL_GROUP, COLLISION_GROUP = 2, 3

# Collision bits.
BIT_WORLD, BIT_WHEEL, BIT_TORSO, BIT_BAR, BIT_PAYLOAD = 1, 2, 4, 8, 16

LEG_KP, LEG_KV, LEG_TORQUE = 1000.0, 100.0, 80.0
# Rotor inertia of the hip and knee motors (kg m^2), reflected onto the joint. Without it a
# leg off the ground (one wheel lifted by a bump while the roll levelling moves its targets)
# has a mode of almost no inertia: its servo, saturated at LEG_TORQUE, drove it unstable
# within 20 ms (qvel 1.8e3, then NaN) at the 5 ms step. 0.001 already cures it.
LEG_ARMATURE = 0.005
WHEEL_KV, WHEEL_TORQUE = 6.0, 15.0

BUMP_POOL = 8
BUMP_RADIUS = 0.25  # rounded bumps: a buried cylinder of this radius
BUMP_PARK_Z = -5.0

GROUND_FRICTION = 0.8
PAYLOAD_FRICTION = 0.6
PAYLOAD_RGBA = (0.80, 0.59, 0.33, 1.0)
BUMP_RGBA = (0.98, 0.78, 0.16, 1.0)


@dataclass(frozen=True)
class PayloadSpec:
    """A box payload: full size (x along travel, y, z) in metres and mass in kg."""

    size: tuple[float, float, float]
    mass: float
    name: str = "custom"

    def __post_init__(self) -> None:
        if len(self.size) != 3 or not all(math.isfinite(s) and s > 0 for s in self.size):
            raise ValueError(f"payload size must be three positive numbers, got {self.size}")
        if not (math.isfinite(self.mass) and 0 < self.mass <= 50):
            raise ValueError(f"payload mass must be in (0, 50] kg, got {self.mass}")
        if self.size[0] > 4 or self.size[1] > 2 or self.size[2] > 1:
            raise ValueError(f"payload size {self.size} is larger than 4 x 2 x 1 m")


PAYLOADS = {
    "S1": PayloadSpec((1.75, 0.14, 0.06), 1.8, "S1"),
    "S2": PayloadSpec((1.00, 0.08, 0.20), 2.0, "S2"),
}


def payload_spec(name: str) -> PayloadSpec:
    try:
        return PAYLOADS[name]
    except KeyError:
        raise ValueError(f"payload: unknown payload {name!r}, expected one of "
                         f"{', '.join(PAYLOADS)} or a custom size and mass") from None


def bump_mocap_pose(x: float, y: float, yaw: float, height: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Position and quaternion of a bump's mocap body: the buried cylinder's axis under
    (x, y), ``height`` of it above the ground, turned by ``yaw`` (the direction of travel)."""
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.array([0.0, 0.0, 1.0]), float(yaw))
    return np.array([x, y, height - BUMP_RADIUS], dtype=float), quat


def box_inertia(mass: float, size) -> np.ndarray:
    x, y, z = size
    return mass / 12 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])


def _urdf_with_visuals() -> str:
    """The project URDF with MuJoCo's extension that keeps the visual meshes (resolved from
    the assets folder, since the XML is parsed from a string)."""
    tag = '<robot name="diablo">'
    text = URDF_PATH.read_text()
    if tag not in text:
        raise ValueError(f"{URDF_PATH}: no {tag} element")
    ext = f'<mujoco><compiler discardvisual="false" meshdir="{ASSETS}"/></mujoco>'
    return text.replace(tag, tag + ext, 1)


def _robot_spec() -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_string(_urdf_with_visuals())
    base = spec.body("base_link")
    for name, kind, axis in (
        ("x", mujoco.mjtJoint.mjJNT_SLIDE, (1, 0, 0)),
        ("y", mujoco.mjtJoint.mjJNT_SLIDE, (0, 1, 0)),
        ("z", mujoco.mjtJoint.mjJNT_SLIDE, (0, 0, 1)),
        ("yaw", mujoco.mjtJoint.mjJNT_HINGE, (0, 0, 1)),
        ("roll", mujoco.mjtJoint.mjJNT_HINGE, (1, 0, 0)),
    ):
        base.add_joint(name=name, type=kind, axis=axis)
    for geom in spec.geoms:
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH:  # a visual: drawn, never touches
            geom.contype = geom.conaffinity = 0
            geom.group = VISUAL_GROUP
    # Name the URDF's unnamed collision geoms and set their contact bits.
    for body_name, geom_name, contype, conaffinity in (
        ("base_link", "torso", BIT_TORSO, BIT_WORLD | BIT_TORSO),
        ("bar_front", "bar_front", BIT_BAR, 0),
        ("bar_rear", "bar_rear", BIT_BAR, 0),
        ("wheel_left", "wheel_left", BIT_WHEEL, BIT_WORLD),
        ("wheel_right", "wheel_right", BIT_WHEEL, BIT_WORLD),
    ):
        (geom,) = [g for g in spec.body(body_name).geoms
                   if g.type != mujoco.mjtGeom.mjGEOM_MESH]
        geom.name = geom_name
        geom.contype, geom.conaffinity = contype, conaffinity
        geom.group = COLLISION_GROUP
        geom.priority = 0
        geom.friction = [0.1, 0.005, 0.0001]
    for side in ("left", "right"):
        for joint in ("hip", "knee"):
            act = spec.add_actuator(name=f"{joint}_{side}", target=f"{joint}_{side}",
                                    trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.set_to_position(kp=LEG_KP, kv=LEG_KV)
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-LEG_TORQUE, LEG_TORQUE]
            spec.joint(f"{joint}_{side}").armature = LEG_ARMATURE
        act = spec.add_actuator(name=f"wheel_{side}", target=f"wheel_{side}",
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_velocity(kv=WHEEL_KV)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-WHEEL_TORQUE, WHEEL_TORQUE]
        spec.joint(f"wheel_{side}").damping = [0.01, 0, 0]
    return spec


def build_spec(payload: PayloadSpec = PAYLOADS["S1"], spacing: float = 0.55) -> mujoco.MjSpec:
    """The full scene; robots start at the origin (ego) and ``spacing`` behind (follower)."""
    spec = mujoco.MjSpec()
    spec.modelname = "diablo_pair"
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    spec.visual.global_.offwidth = 640
    world = spec.worldbody
    world.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                   contype=BIT_WORLD, conaffinity=0, priority=1,
                   friction=[GROUND_FRICTION, 0.005, 0.0001], rgba=[0.55, 0.6, 0.62, 1])
    world.add_light(pos=[0, 0, 6], dir=[0, 0, -1])
    for i in range(BUMP_POOL):
        bump = world.add_body(name=f"bump{i}", mocap=True, pos=[0, 0, BUMP_PARK_Z - i])
        bump.add_geom(name=f"bump{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                      size=[BUMP_RADIUS, 0.5, 0], quat=[math.sqrt(0.5), math.sqrt(0.5), 0, 0],
                      contype=BIT_WORLD, conaffinity=0, priority=1,
                      friction=[GROUND_FRICTION, 0.005, 0.0001], rgba=list(BUMP_RGBA))

    # The base's slide joints measure from the body's own position, so the robots are
    # attached at the origin and qpos holds the absolute pose (World.reset places them).
    z0 = D.hip_height(D.LEG_MAX)
    for name in ROBOTS:
        spec.attach(_robot_spec(), prefix=f"{name}/", frame=world.add_frame())

    half = np.asarray(payload.size) / 2
    pz = z0 + D.BAR_TOP_Z + half[2]
    body = world.add_body(name="payload", pos=[-spacing / 2, 0, pz])
    body.add_freejoint(name="payload")
    body.add_geom(name="payload", type=mujoco.mjtGeom.mjGEOM_BOX, size=half.tolist(),
                  mass=payload.mass, contype=BIT_PAYLOAD,
                  conaffinity=BIT_WORLD | BIT_TORSO | BIT_BAR, priority=1,
                  friction=[PAYLOAD_FRICTION, 0.005, 0.0001], rgba=list(PAYLOAD_RGBA))
    return spec


def build_model(payload: PayloadSpec = PAYLOADS["S1"], spacing: float = 0.55) -> mujoco.MjModel:
    return build_spec(payload, spacing).compile()


def kinematic_hash(model: mujoco.MjModel) -> str:
    """sha256 of what places the drawn geoms: the body tree, the joints and where each geom
    sits on its body (not sizes: the payload's and the bumps' change while running). Two
    models with the same hash draw the same scene from the same qpos."""
    h = hashlib.sha256()
    for name in ("body_parentid", "body_pos", "body_quat", "jnt_type", "jnt_bodyid",
                 "jnt_qposadr", "jnt_pos", "jnt_axis", "geom_type", "geom_bodyid",
                 "geom_group", "geom_pos", "geom_quat", "mesh_vertnum"):
        a = np.ascontiguousarray(getattr(model, name))
        h.update(name.encode())
        h.update(a.astype(a.dtype.newbyteorder("<")).tobytes())
    return h.hexdigest()
