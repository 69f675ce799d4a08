"""The vectorised training environment: many Worlds, the shared PathTask, two processes.

Each worker process owns a slice of the worlds and steps them with MuJoCo; observation,
reward and terminations come from :class:`app.task.PathTask` (the same code the browser
and ``eval`` use), batched over all of a worker's worlds (a joined path), and the same
action pipeline (``sanitize_action``, ``perturb_action``) and observation noise. The main
process only sees arrays, so PPO runs there while the workers are idle, and vice versa.

What a step returns per world: the actor's input (the layout's, with noise), the critic's
(noiseless, privileged: ``app.layouts.CRITIC``), the reward, done, time-out (a time limit,
not a failure: PPO bootstraps it), and for every episode that ended a row of
``EPISODE_FIELDS`` (its return, length, cause and the sum of every reward term), so training
logs what happened without reading any learner's internals.

Domain randomisation at every reset (DESIGN.md, the paper): payload friction 0.4-0.7 and
mass 1.0-2.15 kg, payload size around S1 (and, as documented in the policy card, around S2
for a third of the episodes), leg height 0.14-0.27 m, start anywhere along the path with
lateral and heading offsets, small offsets of each robot, actuator delay 0-20 ms, Gaussian
noise on observations and actions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from app import paths as P
from app.layouts import CRITIC, actor_dim, layout
from app.model import dimensions as D
from app.rl.routes import REVERSALS, TRAIN, U_TURNS, routes
from app.rl.workers import WorkerPool
from app.side import side_state
from app.sim.batch import planar_poses_of, step_worlds
from app.sim.lowlevel import FirmwareBatch
from app.sim.world import CONTROL_DT, SimConfig, World
from app.task import (
    ACT_DIM,
    FAILURE_PENALTY,
    FORMATION_SCALE,
    PREV_ACTION,
    SPEED_CAP,
    PathTask,
    TaskConfig,
    node_action_from_follower_speed,
    observation_noise,
    perturb_action,
    precise_settings,
    sanitize_action,
    yaw_rates_from_delta,
)

GRADUAL_SINE = P.load_path(P.__file__.replace("app/paths/__init__.py", "paths/gradual_sine.csv"))
TERM_NAMES = ("track", "speed", "smooth", "formation", "balance", "heading", "positive",
              "penalty_bad_distance",
              "penalty_dropped", "penalty_off_path", "before_clip", "total")
CAUSES = ("success", "dropped", "off_path", "bad_distance", "timeout", "physics")
EPISODE_FIELDS = ("return", "length") + CAUSES + tuple(f"term_{t}" for t in TERM_NAMES)


PATH_DRAWS = ("world", "episode")  # EnvConfig.path_draw
TRAINING_ROUTES = 30  # generated routes in the default training set


def training_paths(seed: int = 0, count: int = TRAINING_ROUTES, reversals: int = 0,
                   u_turns: int = 0) -> list[tuple[str, np.ndarray]]:
    """The paper's training path (and its mirror), ``count`` generated routes (turns
    down to 0.8 m radius, S-bends, U-turns, lane changes; app/rl/routes.py),
    ``reversals`` routes of back-to-back opposite arcs (routes.reversal_pieces) and
    ``u_turns`` serpentines of 180-degree turns (routes.u_turn_pieces). None of them is an
    evaluation path; validation uses another seed stream."""
    mirror = GRADUAL_SINE * [1.0, -1.0]
    return [("gradual_sine", GRADUAL_SINE), ("gradual_sine_mirrored", mirror),
            *routes(count, seed, TRAIN), *routes(reversals, seed, REVERSALS),
            *routes(u_turns, seed, U_TURNS)]


@dataclass
class EnvConfig:
    num_envs: int = 128
    num_workers: int = 2
    layout: str = "paper"  # app/layouts.py: the actor's inputs and the follower conversion
    reward: str = "precise"  # app/task.py: "paper" or "precise"
    distance_weight: float = 0.0  # precise: the formation term's share (task.reward_terms)
    balance_weight: float = 0.0  # precise: the yaw balance term's share (task.reward_terms)
    heading_weight: float = 0.0  # precise: the steep heading term's share (task.reward_terms)
    speed_cap: float = SPEED_CAP  # precise: m/s along the path it pays for (task.reward_terms)
    failure_penalty: float = FAILURE_PENALTY  # precise: the failing step's cost
    closing_scale: float = FORMATION_SCALE  # precise: m, the formation term below 0.55 m
    obs_noise: float = 0.005  # sigma (m, rad, m/s): the paper's 0.05 swamps cm tracking
    action_noise: float = 0.02
    payload_friction: tuple[float, float] = (0.4, 0.7)
    payload_mass: tuple[float, float] = (1.0, 2.15)
    s2_fraction: float = 1 / 3  # episodes with an S2-like payload
    size_jitter: float = 0.1  # relative
    leg_height: tuple[float, float] = D.LEG_RANGE
    # This share of resets stands the robots at exactly one end of leg_height (the paper's
    # max and mid, which eval, validation and the app's presets use), not uniformly inside
    # it. Why: near full extension the pair behaves differently (policies/TRAINING_LOG.md:
    # robots that hold 0.535 m apart at 0.265 m close to under 0.5 m at 0.269 m), and a
    # uniform draw puts 3% of the episodes there.
    edge_height_fraction: float = 0.0
    lateral_offset: float = 0.15  # m, start offset across the path
    heading_offset: float = 0.15  # rad
    robot_offset: float = 0.04  # m, each robot's own start offset
    end_margin: float = 3.0  # m: starts are drawn from [0, length - end_margin]
    # Which path an episode follows: "world", world i always path i mod len(paths) (so no
    # more paths than worlds are driven); "episode", each reset draws one uniformly.
    path_draw: str = "world"
    time_limit: float = 60.0
    # Bumps: this share of episodes gets 1-2 bumps across the path ahead of its start, 1.2-2
    # m long (Table II's are 1.2 m), so that both wheels meet the rounded top, not the end.
    bump_fraction: float = 0.0
    bump_height: tuple[float, float] = (0.01, 0.03)
    bump_skew: float = 0.15  # rad, off square across the path
    seed: int = 0
    backend: str = "mujoco"  # or "warp": app/sim/warp_backend.py (the [gpu] extra)
    # "relative": the policy outputs the follower's twist relative to the ego (v_fx, v_fy,
    # w_f); "speed": its forward speed v_f instead, mapped to the node's outputs by
    # task.node_action_from_follower_speed (paper layout only; exported with the network);
    # "speed_side": that, and the side of the path carried in the node's unused v_fx - v_fy
    # (app/side.py), the actor reading the estimate as one more input.
    follower_action: str = "relative"
    # "absolute": the policy outputs the yaw rates w_e, w_f; "delta": their change from the
    # last command sent (task.yaw_rates_from_delta; speed and speed_side only, exported with
    # the network like the follower map).
    yaw_rate: str = "absolute"
    # speed_side only: how the side estimate predicts the payload's sideways motion
    # (app/side.py SIDE_MOTIONS; exported with the network).
    side_motion: str = "heading"
    # speed_side only: how the first step's guess of the side is held (app/side.py
    # SIDE_STARTS; exported with the network).
    side_start: str = "guess"
    paths: list[tuple[str, np.ndarray]] = field(default_factory=training_paths)


class WorldBatch:
    """A slice of the training worlds, stepped in this process.

    With ``backend="warp"`` every array here is a torch tensor on the Warp device: the
    physics, firmware, action pipeline, observation noise, task and episode bookkeeping run
    there (the same functions, app/arrays.py), and only the resets go through the host (the
    reset worlds' World objects, then their rows are copied to the device)."""

    def __init__(self, config: EnvConfig, env_ids: np.ndarray):
        self.config = config
        self.layout = layout(config.layout)
        self.ids = np.asarray(env_ids)
        self.n = len(self.ids)
        self.rng = np.random.default_rng([config.seed, int(self.ids[0])])
        task_cfg = TaskConfig(time_limit=config.time_limit, reward=config.reward,
                              **precise_settings(config))
        self.path_objs = [P.TrackedPath(pts, name) for name, pts in config.paths]
        self.path_of = self.ids % len(self.path_objs)
        # The worlds share one firmware batch: their robots' firmware is one numpy
        # computation per step (app/sim/batch.py).
        firmware = FirmwareBatch(2 * self.n, CONTROL_DT)
        self.worlds = [World(SimConfig(seed=int(i)), firmware=firmware, index=j)
                       for j, i in enumerate(self.ids)]
        path = P.TrackedPath.joined(self.path_objs)
        self.warp, self.xp, self.noise = None, np, self.rng
        if config.backend == "warp":
            import torch

            from app.sim.warp_backend import WarpPhysics

            self.warp = WarpPhysics(self.worlds)
            self.xp, path = self.warp.xp, path.to_torch(self.warp.torch_device)
            # Its own noise stream (the resets draw from self.rng as on the C engine).
            self.noise = torch.Generator(self.warp.torch_device).manual_seed(
                int(np.random.SeedSequence([config.seed, int(self.ids[0])]).generate_state(1)[0]))
        # One PathTask for all the worlds, whatever path each follows (a joined path): one
        # batched call per step instead of one per path.
        self.task = PathTask(path, self.n, task_cfg, CONTROL_DT, part=self.path_of)
        zeros = self.xp.zeros
        self.actor_obs = zeros((self.n, self.layout.dim))
        self.critic_obs = zeros((self.n, CRITIC.dim))
        self.poses = zeros((self.n, 3, 3))
        self.payload_z = zeros(self.n)
        self.times = zeros(self.n)
        self.ep_return = zeros(self.n)
        self.ep_length = zeros(self.n)
        self.ep_terms = zeros((self.n, len(TERM_NAMES)))

    # -- randomisation ---------------------------------------------------------------------
    def _random_config(self, i: int) -> tuple[float, SimConfig]:
        """The start's arc length and a random world for env ``i``."""
        c, rng = self.config, self.rng
        path = self.path_objs[self.path_of[i]]
        s0 = rng.uniform(0.0, max(0.0, path.length - c.end_margin))
        x, y, yaw = path.pose_at(s0)
        lat = rng.uniform(-c.lateral_offset, c.lateral_offset)
        x, y = x - math.sin(yaw) * lat, y + math.cos(yaw) * lat
        base = (1.75, 0.14, 0.06) if rng.random() >= c.s2_fraction else (1.0, 0.08, 0.2)
        size = tuple(float(v * rng.uniform(1 - c.size_jitter, 1 + c.size_jitter)) for v in base)
        ro = c.robot_offset
        return s0, SimConfig(
            payload="S1", payload_size=size, payload_mass=float(rng.uniform(*c.payload_mass)),
            payload_friction=float(rng.uniform(*c.payload_friction)),
            height=self._random_height(),
            follower_height=None, start=(float(x), float(y),
                                         float(yaw + rng.uniform(-c.heading_offset,
                                                                 c.heading_offset))),
            ego_offset=(float(rng.uniform(0.0, ro)), float(rng.uniform(-ro, ro))),
            follower_offset=(float(rng.uniform(-ro, 0.0)), float(rng.uniform(-ro, ro))),
            actuator_delay=float(rng.choice([0.0, 0.005, 0.01, 0.015, 0.02])),
            seed=int(rng.integers(1 << 31)))

    def _random_height(self) -> float:
        """A leg height: uniform in ``leg_height``, or in ``edge_height_fraction`` of the
        resets one of its ends (no extra draw without them: the other draws stay as they
        were)."""
        c, rng = self.config, self.rng
        if c.edge_height_fraction > 0.0 and rng.random() < c.edge_height_fraction:
            return float(c.leg_height[int(rng.integers(2))])
        return float(rng.uniform(*c.leg_height))

    def _random_bumps(self, i: int, s0: float) -> None:
        """With probability ``bump_fraction``, one or two bumps across env ``i``'s path
        0.5-4 m ahead of the start, each of random height, length and skew."""
        c, rng, world = self.config, self.rng, self.worlds[i]
        world.clear_bumps()
        if c.bump_fraction <= 0.0 or rng.random() >= c.bump_fraction:
            return  # no draw at all without bumps: the other draws stay as they were
        path = self.path_objs[self.path_of[i]]
        for _ in range(int(rng.integers(1, 3))):
            x, y, yaw = path.pose_at(min(s0 + rng.uniform(0.5, 4.0), path.length))
            world.add_bump(x, y, yaw + rng.uniform(-c.bump_skew, c.bump_skew),
                           rng.uniform(*c.bump_height),
                           rng.uniform(1.2, 2.0))

    def _read(self, rows, qpos: np.ndarray | None = None) -> None:
        """Poses, payload height and time of worlds ``rows`` (from their ``qpos`` rows,
        if read already); with Warp, poses and heights from the device."""
        if self.warp is not None:
            poses, z = self.warp.poses()
            self.poses[rows], self.payload_z[rows] = poses[rows], z[rows]
            return
        ws = [self.worlds[i] for i in rows]
        if qpos is None:
            qpos = np.array([w.data.qpos for w in ws])
        w0 = self.worlds[0]
        self.poses[rows] = planar_poses_of(w0, qpos)
        self.payload_z[rows] = qpos[:, w0._payload_qadr + 2]
        self.times[rows] = [w.data.time for w in ws]

    def _store(self, rows: np.ndarray, r) -> None:
        """Actor and critic inputs of ``rows`` from a PathTask result (same order)."""
        self.actor_obs[rows] = self.layout.assemble(r.obs, r.extra)
        self.critic_obs[rows] = CRITIC.assemble(r.obs, r.extra,
                                                self.xp.stack([r.geo_cte, r.geo_he], axis=1))

    def _reset_envs(self, local: np.ndarray) -> None:
        """New random episodes for worlds ``local`` (numpy indices), on the host."""
        if self.config.path_draw == "episode":
            self.path_of[local] = self.rng.integers(len(self.path_objs), size=len(local))
            self.task.set_part(self.xp.asarray(local), self.xp.asarray(self.path_of[local]))
        for i in local:
            s0, config = self._random_config(int(i))
            self.worlds[i].reset(config)
            self._random_bumps(int(i), s0)
        rows = local
        if self.warp is not None:
            self.warp.sync(local)
            rows = self.xp.asarray(local)
            # The episode clock: float64 here (Warp's own is float32).
            self.times[rows] = self.xp.asarray(np.array([self.worlds[i].data.time
                                                         for i in local]))
        self._read(rows)
        self.ep_return[rows] = 0.0
        self.ep_length[rows] = 0.0
        self.ep_terms[rows] = 0.0
        r = self.task.reset(self.poses, self.payload_z, env_ids=rows)
        self._store(rows, _rows(r, rows))

    def _observations(self) -> tuple[np.ndarray, np.ndarray]:
        xp = self.xp
        self.given = observation_noise(self.actor_obs, self.config.obs_noise, self.noise,
                                       exact=PREV_ACTION)
        if self.config.follower_action != "speed_side":
            return xp.copy(self.given), xp.copy(self.critic_obs)
        estimate, self.side = side_state(self.given, self.config.side_motion,
                                         self.config.side_start)
        return (xp.concatenate([self.given, estimate[:, None]], axis=1),
                xp.copy(self.critic_obs))

    def _actions(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(sent, applied): the clipped command and the one the world executes with
        actuation noise. A follower-speed policy's action is mapped to the node's outputs
        from the inputs it was given, and the noise goes on v_f, not on v_fx + v_fy."""
        if self.config.follower_action == "relative":
            sent = sanitize_action(actions)
            return sent, perturb_action(sent, self.config.action_noise, self.noise)
        side = self.side if self.config.follower_action == "speed_side" else None
        if self.config.yaw_rate == "delta":
            actions = yaw_rates_from_delta(actions, self.given)
        own = sanitize_action(actions)
        noisy = perturb_action(own, self.config.action_noise, self.noise)
        return (sanitize_action(node_action_from_follower_speed(own, self.given, side)),
                sanitize_action(node_action_from_follower_speed(noisy, self.given, side)))

    def reset_all(self) -> tuple[np.ndarray, np.ndarray]:
        self._reset_envs(np.arange(self.n))
        return self._observations()

    # -- stepping --------------------------------------------------------------------------
    def _step_worlds(self, applied: np.ndarray, conversion: str) -> np.ndarray:
        """One control period of every world (C MuJoCo here, or all at once with Warp);
        True where the physics had to reset a world."""
        if self.warp is not None:
            crashed = self.warp.step_device(applied, conversion)
            self.times += CONTROL_DT
            self._read(self.xp.arange(self.n))
            return crashed
        errors, qpos = step_worlds(self.worlds, applied, conversion)
        self._read(np.arange(self.n), qpos)
        return np.array([e is not None for e in errors])

    def step(self, actions: np.ndarray):
        """One control period of every world: (actor obs, critic obs, reward, done,
        time-out, ended-episode rows). The returned observations of a world that ended are
        its new episode's first."""
        sent, applied = self._actions(actions)
        conversion = self.layout.follower_conversion
        crashed = self._step_worlds(applied, conversion)
        # The task sees the action that was sent (clipped), as the paper's node does.
        r = self.task.evaluate(self.poses, self.payload_z, self.times, sent)
        xp = self.xp
        self._store(xp.arange(self.n), r)
        reward = xp.copy(r.reward)
        fail = r.dropped | r.off_path | r.bad_distance
        causes = xp.stack([r.success & ~fail, r.dropped, r.off_path, r.bad_distance,
                           r.timeout & ~fail & ~r.success, xp.zeros(self.n, dtype=bool)],
                          axis=1)
        terms = xp.stack([r.reward_terms[t] for t in TERM_NAMES], axis=1)
        # A world the physics had to reset (it says so) ends its episode with no reward:
        # its jump back to the start would read as a huge payload speed.
        reward[crashed] = 0.0
        causes[crashed] = False
        causes[crashed, CAUSES.index("physics")] = True
        done = causes.any(axis=1)
        timeout = xp.copy(causes[:, CAUSES.index("timeout")])
        self.ep_return += reward
        self.ep_length += 1
        self.ep_terms += terms
        ended = xp.flatnonzero(done)
        rows = xp.concatenate([self.ep_return[ended, None], self.ep_length[ended, None],
                               xp.asarray(causes[ended], dtype=float), self.ep_terms[ended]],
                              axis=1)
        if len(ended):  # the resets go through the host (World)
            self._reset_envs(ended if xp is np else ended.cpu().numpy())
        actor, critic = self._observations()
        return actor, critic, reward, done, timeout, rows


def _rows(r, sel: np.ndarray):
    """The ``sel`` rows of a StepResult's obs, extra and geometric errors."""
    return SimpleNamespace(obs=r.obs[sel], extra=r.extra[sel], geo_cte=r.geo_cte[sel],
                           geo_he=r.geo_he[sel])


def split_by_path(num_envs: int, num_paths: int, num_workers: int) -> list[np.ndarray]:
    """World ids per worker: ordered by path, then cut into equal runs, so that each worker
    holds few whole paths (with 128 worlds on 8 paths, 4 each instead of 8 halves)."""
    ids = np.arange(num_envs)
    order = ids[np.lexsort((ids, ids % num_paths))]
    return [np.sort(part) for part in np.array_split(order, min(num_workers, num_envs))]


class VecPathEnv:
    """All training worlds: in-process for one worker, else split over worker processes
    (app/rl/workers.py: shared memory, prompt and certain shutdown). With the Warp backend
    all of them in this process, as one batch on its device: ``device`` names it, and
    :meth:`reset` and :meth:`step` return torch tensors there (numpy arrays otherwise)."""

    def __init__(self, config: EnvConfig | None = None):
        self.config = config or EnvConfig()
        c = self.config
        if c.num_envs < 1 or c.num_workers < 1:
            raise ValueError("num_envs and num_workers must be >= 1")
        if c.backend not in ("mujoco", "warp"):
            raise ValueError(f"backend: 'mujoco' or 'warp', got {c.backend!r}")
        if c.path_draw not in PATH_DRAWS:
            raise ValueError(f"path_draw: one of {', '.join(PATH_DRAWS)}, got {c.path_draw!r}")
        self.num_envs = c.num_envs
        self.num_obs, self.num_actions = actor_dim(c.layout, c.follower_action), ACT_DIM
        self.num_critic_obs = CRITIC.dim
        self.slices = split_by_path(c.num_envs, len(c.paths),
                                    1 if c.backend == "warp" else c.num_workers)
        self._local: WorldBatch | None = None
        self._pool: WorkerPool | None = None
        if len(self.slices) == 1:
            self._local = WorldBatch(c, self.slices[0])
            self.device = (self._local.warp.torch_device if self._local.warp is not None
                           else "cpu")
        else:
            self.device = "cpu"
            dims = {"actions": ACT_DIM, "obs": self.num_obs, "critic": CRITIC.dim,
                    "episode": len(EPISODE_FIELDS)}
            self._pool = WorkerPool(WorldBatch, c, self.slices, dims)

    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        if self._local:
            return self._local.reset_all()
        self._pool.reset()
        a = self._pool.arrays
        return a["obs"].copy(), a["critic"].copy()

    def step(self, actions: np.ndarray):
        """(actor obs, critic obs, reward, done, timeout, ended-episode rows) for every
        world, as fresh arrays (WorldBatch.step)."""
        if self._local and self._local.warp is not None:
            return self._local.step(self._local.xp.asarray(actions, dtype=float))
        actions = np.asarray(actions, dtype=np.float64)
        if self._local:
            return self._local.step(actions)
        self._pool.step(actions)
        a = self._pool.arrays
        done = a["done"].copy()
        return (a["obs"].copy(), a["critic"].copy(), a["reward"].copy(), done,
                a["timeout"].copy(), a["episode"][done].copy())

    @property
    def worker_pids(self) -> list[int]:
        return self._pool.pids if self._pool else []

    def busy_seconds(self) -> np.ndarray | None:
        """Seconds each worker process has spent stepping (None in-process)."""
        return self._pool.busy_seconds() if self._pool else None

    def cpu_seconds(self) -> np.ndarray | None:
        """Each worker process's CPU time so far (None in-process)."""
        return self._pool.cpu_seconds() if self._pool else None

    def close(self) -> None:
        if self._pool:
            self._pool.close()
