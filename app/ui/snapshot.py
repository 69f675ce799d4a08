"""What the UI shows, as of one moment of the physics thread: :class:`Snapshot`.

:func:`take_snapshot` builds it from the world's :class:`~app.sim.world.WorldState` (qpos and
poses), the task's :class:`~app.task.StepResult` (errors, progress, terminations) and the
runner's own :class:`RunStatus`. The scene draws ``qpos`` through ``mj_kinematics``; a replay
builds the same kind of snapshot from a recorded frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.episode import Episode, EpisodeStep
from app.paths import TrackedPath
from app.sim.spring import SpringReading
from app.ui.teleop import TeleopController


@dataclass
class RunStatus:
    """The runner's own state (everything else comes from the episode)."""

    running: bool = False
    speed: float = 1.0
    mode: str = "baseline"
    pause_reason: str = "Press Play to start"
    message: str = ""
    drops: int = 0
    path_version: int = 0
    noise: bool = False
    policy_error: str | None = None
    policy_source: str | None = None


@dataclass(frozen=True)
class Snapshot:
    """Everything the UI shows, as of one moment of the physics thread. Immutable: arrays
    are fresh copies that nobody writes to."""

    seq: int
    time: float
    steps: int
    running: bool
    speed: float
    mode: str
    pause_reason: str
    # What the scene draws (through mj_kinematics) and the poses the panels show.
    qpos: np.ndarray  # MuJoCo's, as of this moment
    payload_pos: np.ndarray  # (3,)
    payload_size: tuple[float, float, float]
    payload_mass: float
    payload_name: str
    planar: np.ndarray  # (3, 3) ego, follower, payload (x, y, yaw)
    # What was commanded.
    command: np.ndarray  # (5,) the applied action
    ego_twist: tuple[float, float]
    follower_twist: tuple[float, float]
    dropped_lateral: float
    # Errors and metrics.
    paper_cte: float
    paper_he: float
    geo_cte: float
    geo_he: float
    nearest: int
    progress: float
    completion: float
    metrics: dict
    drops: int
    dropped: bool
    success: bool
    off_path: bool
    bad_distance: bool
    # Settings.
    ground_friction: float
    payload_friction: float
    leg_targets: tuple[float, float]
    noise: bool
    bumps: tuple  # ((id, x, y, yaw, height, length), ...)
    path: TrackedPath
    path_version: int
    policy_error: str | None
    policy_source: str | None
    teleop_stick: tuple[float, float]
    teleop_max: tuple[float, float]
    follower_mode: str
    relative_twist: tuple[float, float, float]
    push: SpringReading | None  # the mouse spring while a body is grabbed
    message: str


def take_snapshot(seq: int, status: RunStatus, episode: Episode, last: EpisodeStep | None,
                  teleop: TeleopController) -> Snapshot:
    """The snapshot of ``episode`` now; ``last`` is its last step (None before the first)."""
    w = episode.world
    s = w.state()
    r = episode.last
    info = last.info if last is not None else None
    spec = w.config.payload_spec()
    path = episode.path
    progress = float(r.progress[0])
    spring = w.spring
    return Snapshot(
        seq=seq, time=s.time, steps=episode.steps, running=status.running,
        speed=status.speed, mode=status.mode, pause_reason=status.pause_reason,
        qpos=s.qpos, payload_pos=s.payload[:3].copy(), payload_size=tuple(spec.size),
        payload_mass=float(spec.mass), payload_name=spec.name,
        planar=np.array([s.planar("ego"), s.planar("follower"), s.planar("payload")]),
        command=last.command.copy() if last is not None else np.zeros(5),
        ego_twist=info.ego_twist if info else (0.0, 0.0),
        follower_twist=info.follower_twist if info else (0.0, 0.0),
        dropped_lateral=float(info.dropped_lateral) if info else 0.0,
        paper_cte=float(r.paper_cte[0]), paper_he=float(r.paper_he[0]),
        geo_cte=float(r.geo_cte[0]), geo_he=float(r.geo_he[0]),
        nearest=int(r.nearest[0]), progress=progress,
        completion=min(1.0, max(0.0, progress / path.length)) if path.length else 0.0,
        metrics=episode.metrics.summary(), drops=status.drops, dropped=s.dropped,
        success=bool(r.success[0]), off_path=bool(r.off_path[0]),
        bad_distance=bool(r.bad_distance[0]),
        ground_friction=w.config.ground_friction, payload_friction=w.config.payload_friction,
        leg_targets=(float(w.firmware[0].leg_target), float(w.firmware[1].leg_target)),
        noise=status.noise,
        bumps=tuple((i, b.x, b.y, b.yaw, b.height, b.length) for i, b in sorted(w.bumps.items())),
        path=path, path_version=status.path_version,
        policy_error=status.policy_error, policy_source=status.policy_source,
        teleop_stick=teleop.stick, teleop_max=(teleop.config.max_v, teleop.config.max_w),
        follower_mode=teleop.follower_mode, relative_twist=teleop.relative,
        push=spring.reading() if spring is not None else None,
        message=status.message,
    )
