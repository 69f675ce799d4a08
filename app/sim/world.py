"""The headless simulation API that the browser, evaluation and training all drive.

One :class:`World` is one MuJoCo model and data: two Diablos, the payload, a pool of bumps.
``step`` advances one 50 Hz control period (4 physics steps) from either the policy's
5-vector command or two body twists; ``state`` reads poses, wheel speeds and contacts.
Disturbances (bumps, frictions, payload mass and size, leg heights) are model edits that
keep the robots' state.

``step`` runs the functions of :mod:`app.sim.batch` for a batch of one world; worlds that
share a firmware batch (a training worker's) step together there, the same as alone.
"""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np

from app import geometry
from app.limits import LIMITS, WORLD_RADIUS
from app.model import dimensions as D
from app.model import scene
from app.model.scene import PayloadSpec
from app.sim.batch import ACTION_LIMITS as ACTION_LIMITS  # re-exported, as DECIMATION
from app.sim.batch import (
    CONTROL_DT,
    advance,
    check_conversion,
    planar_poses_of,
    run_firmware,
    twists_from_commands,
    write_ctrl,
)
from app.sim.batch import DECIMATION as DECIMATION
from app.sim.config import SimConfig, _check_friction, _float_list, resolve_height
from app.sim.layout import QposLayout
from app.sim.lowlevel import (
    FirmwareBatch,
    LowLevelConfig,
    RobotFirmware,
    leg_joint_targets,
    measured_leg_length,
)
from app.sim.spring import Spring, clamp_target
from app.sim.state import Bump, StepInfo, WorldState, _quat_to_rpy

DROP_Z = 0.2
ROBOTS = scene.ROBOTS


class World:
    """Two Diablos and a payload. Not thread-safe: one thread steps it.

    Its robots' firmware state lives in slots ``2 index`` and ``2 index + 1`` of
    ``firmware`` (a batch shared with other worlds, see :mod:`app.sim.batch`), or of its own
    batch of two. ``lowlevel`` (the firmware's parameters) takes effect at every reset.
    """

    def __init__(self, config: SimConfig | None = None,
                 lowlevel: LowLevelConfig | None = None, *,
                 firmware: FirmwareBatch | None = None, index: int = 0):
        self.config = (config or SimConfig()).validate()
        self.model = scene.build_model(self.config.payload_spec(), self.config.spacing)
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)
        m = self.model
        self.lowlevel_config = lowlevel or LowLevelConfig()
        if firmware is None:
            firmware, index = FirmwareBatch(len(ROBOTS), CONTROL_DT), 0
        if not 0 <= index < firmware.n // 2:
            raise ValueError(f"index: world {index} has no slots in a firmware batch of "
                             f"{firmware.n}")
        self._fw, self._index = firmware, index
        self._slots = slice(2 * index, 2 * index + 2)
        self.firmware = [RobotFirmware(firmware, 2 * index + r) for r in range(len(ROBOTS))]
        self.layout = QposLayout.of(m)
        self._base_qadr = np.array(self.layout.base)  # x y z yaw roll
        self._leg_qadr = np.array(self.layout.legs)
        self._wheel_dadr = np.array(self.layout.wheel_dofs)
        self._payload_qadr = self.layout.payload
        self._payload_body = m.body("payload").id
        self._payload_geom = m.geom("payload").id
        self._ground_geoms = [m.geom("ground").id] + [m.geom(f"bump{i}").id
                                                      for i in range(scene.BUMP_POOL)]
        self._robot_geoms = {r: [m.geom(f"{r}/{g}").id for g in ("torso", "bar_front",
                                                                   "bar_rear")]
                             for r in ROBOTS}
        # Actuators per robot: legs hip_l, knee_l, hip_r, knee_r; wheels left, right.
        self._leg_act = np.array([[m.actuator(f"{r}/{j}_{s}").id for s in ("left", "right")
                                   for j in ("hip", "knee")] for r in ROBOTS])
        self._wheel_act = np.array([[m.actuator(f"{r}/wheel_{s}").id
                                     for s in ("left", "right")] for r in ROBOTS])
        # qpos columns the batched code reads: (x, y, yaw) per robot, roll per robot, and
        # (robot, side, hip/knee) of the legs.
        self._pose_cols = self._base_qadr[:, None] + np.array([0, 1, 3])
        self._roll_cols = self._base_qadr + 4
        self._leg_cols = self._leg_qadr.reshape(2, 2, 2)
        self._act_list = [self._leg_act[r].tolist() + self._wheel_act[r].tolist()
                          for r in range(2)]
        # The firmware's targets per robot come as (hip_l, hip_r, knee_l, knee_r, wheel_l,
        # wheel_r); this puts them in actuator order (app/sim/batch.py run_firmware).
        block = np.concatenate([self._leg_act[:, 0::2], self._leg_act[:, 1::2],
                                self._wheel_act], axis=1).ravel()
        if sorted(block.tolist()) != list(range(m.nu)):
            raise RuntimeError("the scene's actuators are not the robots' legs and wheels")
        self._ctrl_order = np.argsort(block)
        self._bump_mocap = [m.body_mocapid[m.body(f"bump{i}").id] for i in range(scene.BUMP_POOL)]
        self.bumps: dict[int, Bump] = {}
        self._ctrl_prev = np.zeros(m.nu)
        self._commanded = np.zeros((2, 2))  # (v, w) per robot before the ramp
        self._dropped_lateral = 0.0
        self._state: WorldState | None = None
        self.spring: Spring | None = None  # the mouse spring, while a body is grabbed
        self.rng = np.random.default_rng(self.config.seed)
        self.reset(self.config)

    # ----------------------------------------------------------------- reset & config
    def reset(self, config: SimConfig | None = None, seed: int | None = None) -> WorldState:
        """Put the pair and the payload at the start; keeps bumps. Rebuilds only if the
        spacing changed (the payload and frictions are model edits)."""
        config = (config or self.config)
        if seed is not None:
            config = replace(config, seed=seed)
        config.validate()
        self.spring = None  # mj_resetData clears its force
        if config.spacing != self.config.spacing:
            self.model = scene.build_model(config.payload_spec(), config.spacing)
            self.data = mujoco.MjData(self.model)
            self._scratch = mujoco.MjData(self.model)
            for i, b in list(self.bumps.items()):
                self._place_bump(i, b)
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self._apply_payload(config.payload_spec(), move=False)
        self.set_payload_friction(config.payload_friction)
        self.set_ground_friction(config.ground_friction)
        self.lowlevel_config.roll_levelling = config.roll_levelling
        self._fw.configure(self._slots, self.lowlevel_config)
        self._delay_steps = round(config.actuator_delay / scene.TIMESTEP)

        heights = [resolve_height(config.height)]
        heights.append(resolve_height(config.follower_height, "follower_height")
                       if config.follower_height is not None else heights[0])
        self._fw.reset(self._slots, heights)
        self._place_pair(config, heights)
        worlds = [self]  # the firmware at rest: no previous targets for the delay
        ctrl = run_firmware(worlds, d.qpos[None], np.zeros((1, 2, 2)), np.zeros(1))
        write_ctrl(worlds, ctrl, set_prev=True)
        mujoco.mj_forward(m, d)
        self._dropped_lateral = 0.0
        # Let the payload settle on the bars before time zero.
        mujoco.mj_step(m, d, nstep=10)
        d.time = 0.0
        self._state = None
        return self.state()

    def _place_pair(self, config: SimConfig, heights: list[float]) -> None:
        """qpos of the robots at the start (legs at ``heights``) and of the payload centred
        between them, resting on the bar tops."""
        q = self.data.qpos
        sx, sy, syaw = config.start
        half = config.spacing / 2
        offsets = [(half + config.ego_offset[0], config.ego_offset[1]),
                   (-half + config.follower_offset[0], config.follower_offset[1])]
        poses = geometry.compose(np.array([sx, sy, syaw]),
                                 np.array([[ox, oy, 0.0] for ox, oy in offsets]))
        for r in range(2):
            a = self._base_qadr[r]
            q[a:a + 5] = [poses[r, 0], poses[r, 1], D.hip_height(heights[r]), syaw, 0.0]
            j1, j2 = leg_joint_targets(heights[r])
            q[self._leg_qadr[r]] = [j1, j2, j1, j2]
        spec = self._payload
        pz = [D.hip_height(h) + D.BAR_TOP_Z for h in heights]
        pitch = math.atan2(pz[1] - pz[0], config.spacing)
        centre = 0.5 * (poses[0, :2] + poses[1, :2])
        pyaw = math.atan2(poses[0, 1] - poses[1, 1], poses[0, 0] - poses[1, 0])
        a = self._payload_qadr
        q[a:a + 3] = [centre[0], centre[1], 0.5 * sum(pz) + spec.size[2] / 2 + 1e-3]
        quat = np.zeros(4)
        mujoco.mju_euler2Quat(quat, [0.0, pitch, pyaw], "xyz")
        q[a + 3:a + 7] = quat

    # ----------------------------------------------------------------------- stepping
    def step(self, command=None, *, ego_twist=None, follower_twist=None,
             follower_conversion: str = "adjoint") -> StepInfo:
        """One control period. ``command`` is the policy's 5-vector (v_e, w_e, v_fx, v_fy,
        w_f), clamped to the paper's limits; or give two body twists (v, w) directly.
        ``follower_conversion`` turns the command's follower part into its body twist: the
        SE(2) adjoint, or the paper node's formula (:func:`geometry.follower_command`)."""
        worlds = [self]
        ctrl = self._command(command, ego_twist, follower_twist, follower_conversion)
        err = advance(worlds, ctrl)[0][0]
        t, (ve, we), (vf, wf) = self._twists, *self._commanded.tolist()
        return StepInfo((float(t[0, 0]), float(t[0, 1])), (float(t[1, 0]), float(t[1, 1])),
                        self._dropped_lateral, err, ego_command=(ve, we),
                        follower_command=(vf, wf))

    def apply_command(self, command=None, *, ego_twist=None, follower_twist=None,
                      follower_conversion: str = "adjoint") -> float:
        """:meth:`step` without the physics (app/sim/warp_backend.py steps that): the
        firmware writes ``data.ctrl``; returns the lateral velocity that was dropped."""
        write_ctrl([self], self._command(command, ego_twist, follower_twist, follower_conversion))
        return self._dropped_lateral

    def _command(self, command, ego_twist, follower_twist, conversion: str) -> np.ndarray:
        """The checked arguments of :meth:`step` through the firmware: ``ctrl`` (1, nu)."""
        check_conversion(conversion)
        q = self.data.qpos[None]
        if command is not None:
            if ego_twist is not None or follower_twist is not None:
                raise ValueError("command: give a 5-vector or body twists, not both")
            cmd = np.array([_float_list(command, 5, "command")])
            return run_firmware([self], q, *twists_from_commands(self, q, cmd, conversion))
        ev = self._twist_arg(ego_twist, "ego_twist")
        fv = self._twist_arg(follower_twist, "follower_twist")
        return run_firmware([self], q, np.array([[ev, fv]]), np.zeros(1))

    @staticmethod
    def _twist_arg(value, name: str) -> list[float]:
        return [0.0, 0.0] if value is None else _float_list(value, 2, name)

    @property
    def _twists(self) -> np.ndarray:
        """(2, 2): the (v, w) per robot the firmware executes, after its ramp (a view)."""
        return self._fw.twist[self._slots]

    def _set_leg_gains(self, r: int, scale: float) -> None:
        """Gain scheduling on the leg target: the same vertical stiffness at every height."""
        m = self.model
        ids = self._act_list[r][:4]
        m.actuator_gainprm[ids, 0] = scene.LEG_KP * scale
        m.actuator_biasprm[ids, 1] = -scene.LEG_KP * scale
        m.actuator_biasprm[ids, 2] = -scene.LEG_KV * scale

    # ------------------------------------------------------------------------ reading
    @property
    def time(self) -> float:
        return float(self.data.time)

    def planar_poses(self) -> np.ndarray:
        """(3, 3): ego, follower, payload as (x, y, yaw); the fast path for controllers."""
        return planar_poses_of(self, self.data.qpos[None])[0]

    def state(self) -> WorldState:
        if self._state is not None:
            return self._state
        d = self.data
        q = d.qpos
        robots = []
        for r in range(2):
            a = self._base_qadr[r]
            robots.append(np.array([q[a], q[a + 1], q[a + 2], q[a + 4], 0.0,
                                    geometry.wrap_angle(q[a + 3])]))
        a = self._payload_qadr
        roll, pitch, yaw = _quat_to_rpy(q[a + 3:a + 7])
        payload = np.array([q[a], q[a + 1], q[a + 2], roll, pitch, yaw])
        legs = q[self._leg_cols]
        lengths = measured_leg_length(legs[..., 0], legs[..., 1])
        on = {r: False for r in ROBOTS}
        ground = False
        if d.ncon:
            pairs = d.contact.geom[: d.ncon]
            mine = pairs[(pairs == self._payload_geom).any(axis=1)]
            other = mine.sum(axis=1) - self._payload_geom
            for r in ROBOTS:
                on[r] = bool(np.isin(other, self._robot_geoms[r]).any())
            ground = bool(np.isin(other, self._ground_geoms).any())
        self._state = WorldState(
            time=float(d.time), qpos=q.copy(), ego=robots[0], follower=robots[1],
            payload=payload,
            wheel_speeds=d.qvel[self._wheel_dadr].copy(), leg_lengths=lengths,
            body_twists=self._twists.copy(), dropped_lateral=self._dropped_lateral,
            payload_on=on, dropped=bool(payload[2] < DROP_Z or ground))
        return self._state

    # ------------------------------------------------------------------- disturbances
    def set_ground_friction(self, mu: float) -> None:
        mu = _check_friction(mu, "ground_friction")
        self.model.geom_friction[self._ground_geoms, 0] = mu
        self.config = replace(self.config, ground_friction=mu)

    def set_payload_friction(self, mu: float) -> None:
        mu = _check_friction(mu, "payload_friction")
        self.model.geom_friction[self._payload_geom, 0] = mu
        self.config = replace(self.config, payload_friction=mu)

    @property
    def _payload(self) -> PayloadSpec:
        return self.config.payload_spec()

    def set_payload(self, payload: str | PayloadSpec | None = None, *,
                    size=None, mass: float | None = None) -> PayloadSpec:
        """Change the payload while running: a named one, or a new size and/or mass."""
        base = (scene.payload_spec(payload) if isinstance(payload, str)
                else payload or self._payload)
        spec = PayloadSpec(size=tuple(float(s) for s in (size if size is not None
                                                          else base.size)),
                           mass=float(mass if mass is not None else base.mass),
                           name=base.name if size is None and mass is None else "custom")
        self._apply_payload(spec, move=True)
        self.config = replace(self.config, payload=spec.name if spec.name in scene.PAYLOADS
                              else self.config.payload, payload_size=spec.size,
                              payload_mass=spec.mass)
        return spec

    def _apply_payload(self, spec: PayloadSpec, move: bool) -> None:
        m, d = self.model, self.data
        g, b = self._payload_geom, self._payload_body
        old_half_z = float(m.geom_size[g, 2])
        half = np.asarray(spec.size) / 2
        m.geom_size[g] = half
        m.geom_rbound[g] = float(np.linalg.norm(half))
        m.geom_aabb[g] = np.concatenate([np.zeros(3), half])
        m.body_mass[b] = spec.mass
        m.body_inertia[b] = scene.box_inertia(spec.mass, spec.size)
        # Recompute what the compiler derives from masses (invweight0 sets the contact
        # regularisation; stale, a lighter payload's contacts go unstable). It works in the
        # qpos0 configuration, so it gets a scratch MjData, not the live one.
        mujoco.mj_setConst(m, self._scratch)
        if move:  # keep the bottom face where it was
            d.qpos[self._payload_qadr + 2] += half[2] - old_half_z
            mujoco.mj_forward(m, d)
        self._state = None

    def set_leg_height(self, height: float | str, robot: str = "both") -> None:
        if robot not in ("ego", "follower", "both"):
            raise ValueError(f"robot: expected 'ego', 'follower' or 'both', got {robot!r}")
        h = resolve_height(height)
        for r in {"ego": [0], "follower": [1], "both": [0, 1]}[robot]:
            self.firmware[r].leg_target = h

    def grab(self, body: str, point) -> None:
        """Grab ``body`` (payload, ego, follower) at world ``point`` with the mouse spring;
        it pulls from the next step on, towards the target :meth:`pull` sets."""
        self.spring = Spring.grab(self.model, self.data, body, point)

    def pull(self, target) -> None:
        """Move the spring's target (kept inside the arena, see :func:`clamp_target`)."""
        if self.spring is not None:
            self.spring.target = clamp_target(target)

    def release(self) -> None:
        """Let go of the spring: no applied force from now on."""
        self.spring = None
        self.data.xfrc_applied[:] = 0.0

    def add_bump(self, x: float, y: float, yaw: float = 0.0, height: float = 0.03,
                 length: float = 1.0) -> int:
        """A rounded speed bump (a buried cylinder) centred at (x, y), its long axis at
        ``yaw + pi/2`` (``yaw`` is the direction of travel over it). Returns its id."""
        for name, v in (("x", x), ("y", y), ("yaw", yaw)):
            if not math.isfinite(v):
                raise ValueError(f"{name}: must be finite, got {v!r}")
        if math.hypot(x, y) > WORLD_RADIUS:
            raise ValueError(f"x, y: a bump must be within {WORLD_RADIUS:g} m of the origin")
        (h_lo, h_hi), (l_lo, l_hi) = LIMITS["bump_height"].physical, LIMITS["bump_length"].physical
        if not (math.isfinite(height) and h_lo <= height <= h_hi):
            raise ValueError(f"height: bump height must be in {h_lo:g}..{h_hi:g} m, "
                             f"got {height!r}")
        if not (math.isfinite(length) and l_lo <= length <= l_hi):
            raise ValueError(f"length: bump length must be in {l_lo:g}..{l_hi:g} m, "
                             f"got {length!r}")
        free = [i for i in range(scene.BUMP_POOL) if i not in self.bumps]
        if not free:
            raise ValueError(f"bumps: at most {scene.BUMP_POOL} bumps at a time")
        bump = Bump(float(x), float(y), float(yaw), float(height), float(length))
        self._place_bump(free[0], bump)
        self.bumps[free[0]] = bump
        return free[0]

    def _place_bump(self, i: int, b: Bump) -> None:
        m, d = self.model, self.data
        g = m.geom(f"bump{i}").id
        m.geom_size[g, 1] = b.length / 2
        m.geom_rbound[g] = math.hypot(scene.BUMP_RADIUS, b.length / 2)
        m.geom_aabb[g, 3:] = [scene.BUMP_RADIUS, scene.BUMP_RADIUS, b.length / 2]
        mid = self._bump_mocap[i]
        d.mocap_pos[mid], d.mocap_quat[mid] = scene.bump_mocap_pose(b.x, b.y, b.yaw, b.height)
        self._state = None

    def remove_bump(self, bump_id: int) -> None:
        if bump_id not in self.bumps:
            raise ValueError(f"bump_id: no bump {bump_id!r}")
        del self.bumps[bump_id]
        mid = self._bump_mocap[bump_id]
        self.data.mocap_pos[mid] = [0, 0, scene.BUMP_PARK_Z - bump_id]

    def clear_bumps(self) -> None:
        for i in list(self.bumps):
            self.remove_bump(i)
