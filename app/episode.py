"""An episode: one World, one PathTask, one controller, stepped one control period at a time.

``eval``, ``table``, the browser app and recordings all run episodes through this class, so
the observation, the metrics and the order of operations are the same everywhere.
"""

from __future__ import annotations

import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from app.control.base import ControlInput, Controller
from app.metrics import TrackingMetrics
from app.paths import TrackedPath
from app.sim.world import SimConfig, StepInfo, World
from app.task import (
    PREV_ACTION,
    PathTask,
    StepResult,
    TaskConfig,
    observation_noise,
    perturb_action,
    sanitize_action,
)

BUMP_LAYOUTS = {"none": (), "single": (2.0,), "dual": (1.5, 3.0)}  # arc length of each bump
BUMP_HEIGHT = 0.03
S1_MASS_RANGE = (1.5, 2.15)


def sim_config_for(path: TrackedPath, payload: str = "S1", height: float | str = "max",
                   seed: int = 0, **overrides) -> SimConfig:
    """A world at the start of ``path``; S1's mass is drawn from the paper's range by seed."""
    mass = None
    if payload == "S1":
        mass = float(np.random.default_rng(seed).uniform(*S1_MASS_RANGE))
    return SimConfig(payload=payload, payload_mass=mass, height=height,
                     start=path.start_pose(), seed=seed, **overrides).validate()


def place_bumps(world: World, path: TrackedPath,
                layout: str | Sequence[tuple[float, float, float]],
                height: float = BUMP_HEIGHT) -> list[int]:
    """Bumps across the path (wide enough for both wheels): a layout name of
    :data:`BUMP_LAYOUTS` (its arc lengths, ``height`` each), or a sequence of
    (arc length, height, skew) triples, the skew (rad) turning a bump off square."""
    if isinstance(layout, str):
        if layout not in BUMP_LAYOUTS:
            raise ValueError(f"bumps: expected one of {', '.join(BUMP_LAYOUTS)}, "
                             f"got {layout!r}")
        layout = [(s, height, 0.0) for s in BUMP_LAYOUTS[layout]]
    ids = []
    for s, h, skew in layout:
        x, y, yaw = path.pose_at(min(s, path.length))
        ids.append(world.add_bump(x, y, yaw + skew, h, 1.2))
    return ids


class EpisodeListener(Protocol):
    """Gets every step and every event of an episode (the recorder, the UI's plots)."""

    def on_step(self, episode: Episode, step: EpisodeStep) -> None: ...

    def on_event(self, episode: Episode, kind: str, data: dict) -> None: ...


@dataclass
class EpisodeStep:
    info: StepInfo
    result: StepResult  # batch of one
    command: np.ndarray
    done: bool


@dataclass
class Episode:
    world: World
    path: TrackedPath
    controller: Controller
    task_config: TaskConfig = field(default_factory=TaskConfig)

    def __post_init__(self) -> None:
        self.task = PathTask(self.path, 1, self.task_config)
        self.metrics = TrackingMetrics()
        self.rng = np.random.default_rng(self.world.config.seed)
        self.steps = 0
        self.last: StepResult | None = None
        self.listeners: list[EpisodeListener] = []
        self._begin()

    def add_listener(self, listener: EpisodeListener) -> None:
        self.listeners.append(listener)

    def remove_listener(self, listener: EpisodeListener) -> None:
        if listener in self.listeners:
            self.listeners.remove(listener)

    def event(self, kind: str, **data) -> None:
        """Tell the listeners that something happened (mode change, bump, friction...)."""
        for listener in list(self.listeners):
            listener.on_event(self, kind, data)

    def _begin(self) -> None:
        s = self.world.state()
        self.last = self.task.reset(self.world.planar_poses()[None], np.array([s.payload[2]]))
        self.metrics.reset()
        d_r = float(self.last.obs[0, 0])
        self.distance_range = [d_r, d_r]  # the robots' distance, lowest and highest so far
        self.steps = 0
        self.controller.reset()

    def reset(self, config: SimConfig | None = None) -> None:
        self.world.reset(config)
        self.rng = np.random.default_rng(self.world.config.seed)
        self._begin()
        self.event("reset")

    def set_path(self, path: TrackedPath) -> None:
        self.path = path
        self.task = PathTask(path, 1, self.task_config)
        self._begin()
        self.event("path", points=path.points.tolist(), source=path.source)

    def set_controller(self, controller: Controller) -> None:
        """Switch controllers without a reset (the robots keep moving)."""
        self.controller = controller
        controller.reset()
        self.event("mode", controller=controller.name)

    def control_input(self) -> ControlInput:
        sigma = self.task_config.obs_noise
        obs = observation_noise(self.last.obs[0], sigma, self.rng, exact=PREV_ACTION)
        extra = observation_noise(self.last.extra[0], sigma, self.rng)
        return ControlInput(self.world.time, self.world.planar_poses(), obs, self.path, extra)

    def step(self, command=None) -> EpisodeStep:
        """Advance one control period with the controller's command (or ``command``)."""
        cmd = self.controller.act(self.control_input()) if command is None else command
        sent = sanitize_action(np.asarray(cmd, dtype=float).reshape(5))
        applied = perturb_action(sent, self.task_config.action_noise, self.rng)
        info = self.world.step(applied,
                               follower_conversion=self.controller.follower_conversion)
        s = self.world.state()
        r = self.task.evaluate(self.world.planar_poses()[None], np.array([s.payload[2]]),
                               np.array([s.time]), sent[None])
        self.last = r
        self.steps += 1
        self.metrics.add(s.time, float(r.paper_cte[0]), float(r.paper_he[0]),
                         float(r.geo_cte[0]), float(r.geo_he[0]))
        d_r, span = float(r.obs[0, 0]), self.distance_range
        span[0], span[1] = min(span[0], d_r), max(span[1], d_r)
        done = bool(r.done[0]) or s.dropped
        step = EpisodeStep(info, r, sent, done)
        for listener in list(self.listeners):
            listener.on_step(self, step)
        return step

    def run(self, max_steps: int | None = None) -> dict:
        """Run to termination; returns the metrics summary."""
        t0 = _time.perf_counter()
        limit = max_steps or int(self.task_config.time_limit / 0.02) + 1
        for _ in range(limit):
            if self.step().done:
                break
        return self.summary(_time.perf_counter() - t0)

    def summary(self, wall: float | None = None) -> dict:
        r = self.last
        out = self.metrics.summary()
        out.update(
            dropped=bool(r.dropped[0]) or self.world.state().dropped,
            completed=bool(r.success[0]),
            off_path=bool(r.off_path[0]),
            bad_distance=bool(r.bad_distance[0]),
            timeout=bool(r.timeout[0]),
            robot_distance_min=round(self.distance_range[0], 4),
            robot_distance_max=round(self.distance_range[1], 4),
            sim_time_s=round(self.world.time, 3),
            steps=self.steps,
        )
        if wall is not None:
            out["wall_time_s"] = round(wall, 3)
        return out
