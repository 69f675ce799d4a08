"""The physics thread of the browser app.

:class:`SimRunner` owns the :class:`~app.episode.Episode` (world, path, controller) and is the
only code that touches it once started. It steps the simulation in real time (50 Hz control
periods, 0.25x-4x), never waits on the network, and executes every UI action as a command
from a thread-safe queue between two steps. After each step or command it publishes an
immutable :class:`Snapshot` that the UI thread reads without locks.

Pacing and deadline accounting use the runner's ``clock`` (``time.perf_counter`` unless one
is injected; the teleop's 0.5 s drive timeout reads the same clock): control period k is
released at ``t0 + k * dt / speed`` of clock time and must be finished by the release of
period k + 1; each period finished later counts as missed. More than 0.25 s behind (a
stall), the runner starts afresh from now instead of catching up in a burst. A test can
hand in a clock it advances itself (by at most 0.25 s at a time) and get exactly
``floor(elapsed * speed / dt) + 1`` periods of a run, whatever the machine's load.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field, replace
from typing import Any

import mujoco
import numpy as np

from app.control.base import ControlInput, Controller, IdleController
from app.control.baseline import BaselineController
from app.episode import Episode, sim_config_for
from app.model import dimensions as D
from app.model import scene as model_scene
from app.paths import Path
from app.sim.world import CONTROL_DT, SimConfig, World, resolve_height
from app.task import OBS_DIM, TaskConfig
from app.ui.teleop import TeleopConfig, TeleopController

MODES = ("policy", "baseline", "manual", "idle", "external")
MODE_LABELS = {"policy": "Policy", "baseline": "Baseline", "manual": "Manual", "idle": "Idle",
               "external": "External"}
EXTERNAL_REASON = "needs the ROS bridge"
AUTONOMOUS = ("policy", "baseline")
SPEED_RANGE = (0.25, 4.0)
NOISE_SIGMA = 0.05  # the paper's observation and action noise
HISTORY_SECONDS = 60.0
TRAIL_SPACING = 0.02  # m between trail points
TRAIL_POINTS = 3000
ROBOTS = ("ego", "follower")
PUSH_STIFFNESS = 150.0  # N/m of the mouse spring
PUSH_DAMPING = 20.0  # N s/m
PUSH_MAX_FORCE = 80.0  # N


class RunnerError(ValueError):
    """A command the runner refused (one line, shown to the user)."""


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
    path: Path
    path_version: int
    policy_error: str | None
    policy_source: str | None
    teleop_stick: tuple[float, float]
    teleop_max: tuple[float, float]
    follower_mode: str
    relative_twist: tuple[float, float, float]
    push: tuple | None  # (grab point, target) in world coordinates while the mouse pushes
    message: str


@dataclass
class RunnerStats:
    steps: int = 0
    missed: int = 0
    cpu_s: float = 0.0
    wall_s: float = 0.0
    max_lateness_s: float = 0.0
    _wall0: float = field(default=0.0, repr=False)
    _cpu0: float = field(default=0.0, repr=False)

    def as_dict(self) -> dict:
        return {"steps": self.steps, "missed": self.missed,
                "missed_deadline_fraction": self.missed / self.steps if self.steps else 0.0,
                "physics_cpu_s": self.cpu_s, "wall_s": self.wall_s,
                "physics_cpu_share": self.cpu_s / self.wall_s if self.wall_s > 0 else 0.0,
                "max_lateness_ms": 1e3 * self.max_lateness_s}


class _Ring:
    """Fixed-size ring buffers of float columns."""

    def __init__(self, size: int, columns: int):
        self.data = np.zeros((size, columns))
        self.n = 0
        self.i = 0

    def clear(self) -> None:
        self.n = self.i = 0

    def add(self, row) -> None:
        self.data[self.i] = row
        self.i = (self.i + 1) % len(self.data)
        self.n = min(self.n + 1, len(self.data))

    def last(self):
        return self.data[(self.i - 1) % len(self.data)] if self.n else None

    def ordered(self) -> np.ndarray:
        if self.n < len(self.data):
            return self.data[:self.n].copy()
        return np.concatenate([self.data[self.i:], self.data[:self.i]])


def _finite(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise RunnerError(f"{name}: not a number ({value!r})") from None
    if not math.isfinite(v):
        raise RunnerError(f"{name}: not a finite number ({value!r})")
    return v


class SimRunner:
    """Runs one episode in real time on its own thread; see the module docstring."""

    def __init__(self, path: Path, *, policy_file: str | None = None, payload: str = "S1",
                 height: float | str = "max", seed: int = 0, mode: str | None = None,
                 load_policy_async: bool = False,
                 clock: Callable[[], float] = time.perf_counter):
        self.clock = clock
        self._release: float | None = None  # the next period's release (clock time)
        self._q: queue.Queue = queue.Queue()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._running = False
        self._speed = 1.0
        self._pause_reason = "Press Play to start"
        self._message = ""
        self._seq = 0
        self._drops = 0
        self._path_version = 0
        self._noise = False
        self._push: dict | None = None
        self.stats = RunnerStats()
        self._stats_lock = threading.Lock()
        self._hist_lock = threading.Lock()
        self._history = _Ring(int(HISTORY_SECONDS / CONTROL_DT), 5)  # t, pcte, phe, gcte, ghe
        self._trail = _Ring(TRAIL_POINTS, 2)

        config = sim_config_for(path, payload, height, seed)
        self.world = World(config)
        self.task_config = TaskConfig(time_limit=1e9)
        self.teleop = TeleopController(TeleopConfig(spacing=config.spacing), clock=clock)
        self.controllers: dict[str, Controller] = {
            "baseline": BaselineController(path), "manual": self.teleop,
            "idle": IdleController()}
        self.policy_file = policy_file
        self.policy_error: str | None = "no policy file given" if policy_file is None else None
        self.policy_source: str | None = None
        if policy_file is not None:
            if load_policy_async:
                self.policy_error = "loading the policy..."
            else:
                self._load_policy()
        self._mode = mode or ("policy" if "policy" in self.controllers else "baseline")
        if self._mode not in self.controllers:
            self._mode = "baseline"
        self.episode = Episode(self.world, path, self.controllers[self._mode], self.task_config)
        self._leg = [resolve_height(config.height)] * 2
        self._last_step = None
        self._async_policy = load_policy_async and policy_file is not None
        self._record_history()
        self._publish()

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> SimRunner:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="physics", daemon=True)
            self._thread.start()
            if self._async_policy:
                threading.Thread(target=self._load_policy_in_background, name="policy-load",
                                 daemon=True).start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._q.put(None)
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _load_policy(self) -> None:
        from app.control.policy import PolicyController, PolicyError

        try:
            ctrl = PolicyController.load(self.policy_file)
        except PolicyError as exc:
            self.policy_error = str(exc)
            return
        except Exception as exc:  # torch missing or broken: still a one-line reason
            self.policy_error = f"{self.policy_file}: cannot load the policy ({exc})"
            return
        self.controllers["policy"] = ctrl
        self.policy_error = None
        self.policy_source = ctrl.source

    def _load_policy_in_background(self) -> None:
        from app.control.policy import PolicyController, PolicyError

        try:
            ctrl, err = PolicyController.load(self.policy_file), None
            # TorchScript optimises on the first calls (tens of ms): do them here, not in
            # the physics thread's first control periods.
            warm = ControlInput(0.0, np.zeros((3, 3)), np.zeros(OBS_DIM), None)
            for _ in range(5):
                ctrl.act(warm)
        except PolicyError as exc:
            ctrl, err = None, str(exc)
        except Exception as exc:
            ctrl, err = None, f"{self.policy_file}: cannot load the policy ({exc})"

        def install(r: SimRunner) -> None:
            r.policy_error = err
            if ctrl is not None:
                r.controllers["policy"] = ctrl
                r.policy_source = ctrl.source
                if r._mode == "baseline" and not r._running and r.episode.steps == 0:
                    r._set_mode("policy")

        self.submit(install)

    # ---------------------------------------------------------------- commands
    def submit(self, fn: Callable[[SimRunner], Any]) -> Future:
        """Run ``fn(runner)`` on the physics thread between steps; the future gets its
        result or its exception. Before :meth:`start` (or after :meth:`stop`) it runs now."""
        fut: Future = Future()
        if not self.alive or threading.current_thread() is self._thread:
            self._execute(fn, fut)
        else:
            self._q.put((fn, fut))
        return fut

    def call(self, fn: Callable[[SimRunner], Any], timeout: float = 5.0):
        """:meth:`submit` and wait for the result (re-raises the command's error)."""
        return self.submit(fn).result(timeout)

    def _execute(self, fn, fut: Future) -> None:
        if not fut.set_running_or_notify_cancel():
            return
        try:
            result = fn(self)
        except Exception as exc:
            self._publish()  # before the caller wakes: it then sees the new state
            fut.set_exception(exc)
        else:
            self._publish()
            fut.set_result(result)

    def _drain(self, timeout: float | None) -> None:
        """Execute queued commands; wait up to ``timeout`` for the first one."""
        try:
            item = self._q.get(timeout=timeout) if timeout else self._q.get_nowait()
        except queue.Empty:
            return
        while item is not None:
            self._execute(*item)
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                return

    # ---------------------------------------------------------------- the loop
    def _loop(self) -> None:
        cpu0, wall0 = time.thread_time(), self.clock()
        with self._stats_lock:
            self.stats = RunnerStats(_wall0=wall0, _cpu0=cpu0)
        while not self._stop.is_set():
            if not self._running:
                self._drain(0.05)
                self._update_cpu()
                continue
            now = self.clock()
            if self._release is None:  # just started: period 0 is released now
                self._release = now
            release = self._release
            if now < release:
                self._drain(release - now)
                continue
            self._drain(None)
            if not self._running or self._stop.is_set():
                continue
            period = CONTROL_DT / self._speed
            try:
                self._step()
            except Exception as exc:  # a controller or model error: stop, say why, live on
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                self._pause(f"Stopped: {type(exc).__name__}: {first[:160]}")
                self._publish()
            done = self.clock()
            deadline = release + period
            with self._stats_lock:
                self.stats.steps += 1
                late = done - deadline
                if late > 0:
                    self.stats.missed += 1
                    self.stats.max_lateness_s = max(self.stats.max_lateness_s, late)
            # far behind (a debugger, a stall): resynchronise rather than burst
            self._release = done if done - deadline > 0.25 else deadline
            self._update_cpu()

    @property
    def next_period_at(self) -> float | None:
        """The clock time at which the next control period is due; None while paused or
        before the first period of a run. The runner has caught up with its clock when
        this is later than ``clock()``."""
        return self._release if self._running else None

    def _update_cpu(self) -> None:
        with self._stats_lock:
            self.stats.cpu_s = time.thread_time() - self.stats._cpu0
            self.stats.wall_s = self.clock() - self.stats._wall0

    def reset_stats(self) -> None:
        """Start the deadline and CPU accounting afresh (the bench calls it)."""
        def do(r: SimRunner) -> None:
            with r._stats_lock:
                r.stats = RunnerStats(_wall0=r.clock(), _cpu0=time.thread_time())
        self.call(do)

    def stats_dict(self) -> dict:
        with self._stats_lock:
            return self.stats.as_dict()

    # ---------------------------------------------------------------- stepping
    def _step(self) -> None:
        self._apply_push()
        st = self.episode.step()
        self._last_step = st
        if st.info.physics_error:
            self.episode.reset(self._reset_config())
            self._pause(st.info.physics_error)
        s = self.world.state()
        self._record_history()
        r = self.episode.last
        if s.dropped:
            self._drops += 1
            self._pause(f"Payload dropped at t={s.time:.1f} s: press Reset")
        elif bool(r.success[0]) and self._mode in AUTONOMOUS:
            self._pause(f"Reached the end of the path at t={s.time:.1f} s")
        self._publish()

    def _record_history(self) -> None:
        r = self.episode.last
        s = self.world.state()
        with self._hist_lock:
            if self.episode.steps > 0:
                self._history.add((s.time, r.paper_cte[0], r.paper_he[0], r.geo_cte[0],
                                   r.geo_he[0]))
            last = self._trail.last()
            xy = s.payload[:2]
            if last is None or math.hypot(xy[0] - last[0], xy[1] - last[1]) >= TRAIL_SPACING:
                self._trail.add(xy)

    def _clear_history(self) -> None:
        with self._hist_lock:
            self._history.clear()
            self._trail.clear()
        self._record_history()

    def history(self) -> np.ndarray:
        """(N, 5): t, paper CTE, paper HE, geometric CTE, geometric HE (last 60 s)."""
        with self._hist_lock:
            return self._history.ordered()

    def trail(self) -> np.ndarray:
        """(N, 2): the payload's recent positions, 2 cm apart."""
        with self._hist_lock:
            return self._trail.ordered()

    def _pause(self, reason: str) -> None:
        self._running = False
        self._pause_reason = reason
        self.teleop.stop()

    # ---------------------------------------------------------------- snapshot
    @property
    def snapshot(self) -> Snapshot:
        return self._snapshot

    def _publish(self) -> None:
        w = self.world
        s = w.state()
        r = self.episode.last
        info = self._last_step.info if self._last_step is not None else None
        spec = w.config.payload_spec()
        path = self.episode.path
        progress = float(r.progress[0])
        self._seq += 1
        self._snapshot = Snapshot(
            seq=self._seq, time=w.time, steps=self.episode.steps, running=self._running,
            speed=self._speed, mode=self._mode, pause_reason=self._pause_reason,
            qpos=s.qpos, payload_pos=s.payload[:3].copy(), payload_size=tuple(spec.size),
            payload_mass=float(spec.mass), payload_name=spec.name,
            planar=w.planar_poses(),
            command=(self._last_step.command.copy() if self._last_step is not None
                     else np.zeros(5)),
            ego_twist=info.ego_twist if info else (0.0, 0.0),
            follower_twist=info.follower_twist if info else (0.0, 0.0),
            dropped_lateral=float(info.dropped_lateral) if info else 0.0,
            paper_cte=float(r.paper_cte[0]), paper_he=float(r.paper_he[0]),
            geo_cte=float(r.geo_cte[0]), geo_he=float(r.geo_he[0]),
            nearest=int(r.nearest[0]), progress=progress,
            completion=min(1.0, max(0.0, progress / path.length)) if path.length else 0.0,
            metrics=self.episode.metrics.summary(), drops=self._drops, dropped=s.dropped,
            success=bool(r.success[0]), off_path=bool(r.off_path[0]),
            bad_distance=bool(r.bad_distance[0]),
            ground_friction=w.config.ground_friction,
            payload_friction=w.config.payload_friction,
            leg_targets=(float(w.firmware[0].leg_target), float(w.firmware[1].leg_target)),
            noise=self._noise,
            bumps=tuple((i, b.x, b.y, b.yaw, b.height, b.length)
                        for i, b in sorted(w.bumps.items())),
            path=path, path_version=self._path_version,
            policy_error=self.policy_error, policy_source=self.policy_source,
            teleop_stick=self.teleop.stick,
            teleop_max=(self.teleop.config.max_v, self.teleop.config.max_w),
            follower_mode=self.teleop.follower_mode, relative_twist=self.teleop.relative,
            push=((tuple(self._push["point"]), tuple(self._push["target"]))
                  if self._push else None),
            message=self._message,
        )

    # ---------------------------------------------------------------- actions
    # Each public method below is thread-safe: it queues the change for the physics thread
    # and returns a Future (``.result()`` raises RunnerError on a refused command).

    def play(self) -> Future:
        def do(r: SimRunner) -> None:
            if r.world.state().dropped:
                raise RunnerError("the payload has dropped: press Reset first")
            if not r._running:
                r._release = None  # pace from now: no burst after a pause
            r._running = True
            r._pause_reason = ""
        return self.submit(do)

    def pause(self, reason: str = "Paused") -> Future:
        def do(r: SimRunner) -> None:
            r._running = False
            r._pause_reason = reason
        return self.submit(do)

    def step_once(self) -> Future:
        def do(r: SimRunner) -> None:
            if r._running:
                raise RunnerError("pause before stepping")
            if r.world.state().dropped:
                raise RunnerError("the payload has dropped: press Reset first")
            r._step()
        return self.submit(do)

    def reset(self) -> Future:
        def do(r: SimRunner) -> None:
            r._reset_to_start()
            r._message = "Reset to the start of the path"
        return self.submit(do)

    def _reset_config(self) -> SimConfig:
        c = self.world.config
        return replace(c, start=self.episode.path.start_pose(), height=self._leg[0],
                       follower_height=self._leg[1])

    def _reset_to_start(self) -> None:
        self._push = None
        self.world.data.xfrc_applied[:] = 0.0
        self.episode.reset(self._reset_config())
        self.teleop.stop()
        self._last_step = None
        if self._pause_reason.startswith("Payload dropped"):
            self._pause_reason = "Press Play to start"
        self._clear_history()

    def set_speed(self, speed: float) -> Future:
        v = _finite(speed, "speed")
        v = min(max(v, SPEED_RANGE[0]), SPEED_RANGE[1])

        def do(r: SimRunner) -> None:
            r._speed = v
        return self.submit(do)

    def set_mode(self, mode: str) -> Future:
        return self.submit(lambda r: r._set_mode(mode))

    def _set_mode(self, mode: str) -> None:
        if mode == "external":
            raise RunnerError(f"External control {EXTERNAL_REASON}")
        if mode == "policy" and "policy" not in self.controllers:
            raise RunnerError(f"Policy unavailable: {self.policy_error}")
        if mode not in self.controllers:
            raise RunnerError(f"mode: expected one of {', '.join(MODES)}, got {mode!r}")
        if mode == self._mode:
            return
        self.teleop.stop()
        self._mode = mode
        self.episode.set_controller(self.controllers[mode])

    def set_path(self, path: Path, place: bool = True) -> Future:
        """Use ``path``; ``place`` puts the robots at its start (and pauses)."""
        if not isinstance(path, Path):
            raise RunnerError("path: not a Path")

        def do(r: SimRunner) -> None:
            r.episode.set_path(path)
            if isinstance(r.controllers["baseline"], BaselineController):
                r.controllers["baseline"].path = path
            r._path_version += 1
            if place:
                r._running = False
                r._pause_reason = "New path: press Play"
                r._reset_to_start()
            else:
                r._clear_history()
            r._message = f"Path: {path.source}"
        return self.submit(do)

    def place_at_start(self) -> Future:
        def do(r: SimRunner) -> None:
            r._running = False
            r._pause_reason = "At the start of the path: press Play"
            r._reset_to_start()
        return self.submit(do)

    # -- disturbances
    def add_bump(self, x: float, y: float, yaw: float | None = None, height: float = 0.03,
                 length: float = 1.2) -> Future:
        x, y = _finite(x, "x"), _finite(y, "y")
        h = min(max(_finite(height, "height"), 0.01), 0.05)
        length = min(max(_finite(length, "length"), 0.2), 3.0)
        if abs(x) > 100 or abs(y) > 100:
            raise RunnerError("bump: the point is too far away (over 100 m)")

        def do(r: SimRunner) -> int:
            path = r.episode.path
            a = yaw
            if a is None:  # across the path at its nearest point
                a = float(path.tangent_yaw[path.nearest_index((x, y))])
            try:
                i = r.world.add_bump(x, y, float(a), h, length)
            except ValueError as exc:
                raise RunnerError(str(exc)) from None
            r.episode.event("bump", id=i, x=x, y=y, yaw=float(a), height=h, length=length)
            r._message = f"Bump {i}: {100 * h:.1f} cm at ({x:.2f}, {y:.2f})"
            return i
        return self.submit(do)

    def add_bump_ahead(self, distance: float = 1.5, height: float = 0.03) -> Future:
        """A bump across the path ``distance`` metres ahead of the payload."""
        d = min(max(_finite(distance, "distance"), 0.3), 20.0)
        h = min(max(_finite(height, "height"), 0.01), 0.05)

        def do(r: SimRunner) -> int:
            path = r.episode.path
            s = min(float(r.episode.last.progress[0]) + d, path.length)
            x, y = path.point_at(s)
            i = min(int(np.searchsorted(path.s, s)), len(path) - 1)
            try:
                bid = r.world.add_bump(float(x), float(y), float(path.tangent_yaw[i]), h, 1.2)
            except ValueError as exc:
                raise RunnerError(str(exc)) from None
            r.episode.event("bump", id=bid, x=float(x), y=float(y),
                            yaw=float(path.tangent_yaw[i]), height=h, length=1.2)
            r._message = f"Bump {bid}: {100 * h:.1f} cm, {d:.1f} m ahead"
            return bid
        return self.submit(do)

    def remove_bump(self, bump_id: int) -> Future:
        def do(r: SimRunner) -> None:
            try:
                r.world.remove_bump(int(bump_id))
            except (ValueError, TypeError):
                raise RunnerError(f"no bump {bump_id!r}") from None
            r.episode.event("bump_removed", id=int(bump_id))
        return self.submit(do)

    def clear_bumps(self) -> Future:
        def do(r: SimRunner) -> None:
            r.world.clear_bumps()
            r.episode.event("bumps_cleared")
        return self.submit(do)

    def set_ground_friction(self, mu: float) -> Future:
        mu = min(max(_finite(mu, "ground friction"), 0.05), 2.0)

        def do(r: SimRunner) -> None:
            r.world.set_ground_friction(mu)
            r.episode.event("friction", surface="ground", value=mu)
        return self.submit(do)

    def set_payload_friction(self, mu: float) -> Future:
        mu = min(max(_finite(mu, "payload friction"), 0.05), 2.0)

        def do(r: SimRunner) -> None:
            r.world.set_payload_friction(mu)
            r.episode.event("friction", surface="payload", value=mu)
        return self.submit(do)

    def set_payload(self, name: str | None = None, size=None, mass: float | None = None
                    ) -> Future:
        if name is not None and name not in model_scene.PAYLOADS:
            raise RunnerError(f"payload: expected one of {', '.join(model_scene.PAYLOADS)}")
        if size is not None:
            size = [_finite(v, "payload size") for v in size]
            if len(size) != 3:
                raise RunnerError("payload size: need 3 numbers (x, y, z)")
            size = tuple(min(max(v, lo), hi) for v, lo, hi in
                         zip(size, (0.1, 0.02, 0.01), (3.0, 1.0, 0.5), strict=True))
        if mass is not None:
            mass = min(max(_finite(mass, "payload mass"), 0.1), 20.0)

        def do(r: SimRunner) -> None:
            try:
                spec = r.world.set_payload(name, size=size, mass=mass)
            except ValueError as exc:
                raise RunnerError(str(exc)) from None
            r.episode.event("payload", name=spec.name, size=list(spec.size), mass=spec.mass)
            r._message = (f"Payload {spec.name}: {' x '.join(f'{v:.2f}' for v in spec.size)} m, "
                          f"{spec.mass:.2f} kg")
        return self.submit(do)

    def set_leg_height(self, height: float | str, robot: str = "both") -> Future:
        if robot not in ("ego", "follower", "both"):
            raise RunnerError(f"robot: expected ego, follower or both, got {robot!r}")
        if isinstance(height, str):
            if height not in D.LEG_HEIGHTS:
                raise RunnerError(f"height: expected max, mid or metres, got {height!r}")
            h = D.LEG_HEIGHTS[height]
        else:
            h = min(max(_finite(height, "leg height"), D.LEG_RANGE[0]), D.LEG_RANGE[1])

        def do(r: SimRunner) -> None:
            r.world.set_leg_height(h, robot)
            for i, name in enumerate(ROBOTS):
                if robot in (name, "both"):
                    r._leg[i] = h
            r.episode.event("leg_height", robot=robot, height=h)
        return self.submit(do)

    def set_noise(self, on: bool) -> Future:
        def do(r: SimRunner) -> None:
            r._noise = bool(on)
            sigma = NOISE_SIGMA if on else 0.0
            r.task_config.obs_noise = sigma
            r.task_config.action_noise = sigma
            r.episode.task.config.obs_noise = sigma
            r.episode.task.config.action_noise = sigma
            r.episode.event("noise", obs=sigma, action=sigma)
        return self.submit(do)

    # -- manual drive
    def teleop_drive(self, forward: float, turn: float, hold: bool = False) -> Future:
        f, t = _finite(forward, "forward"), _finite(turn, "turn")
        return self.submit(lambda r: r.teleop.drive(f, t, hold))

    def teleop_release(self) -> Future:
        return self.submit(lambda r: r.teleop.release())

    def teleop_stop(self) -> Future:
        """The big STOP: zero every command now; autonomous modes switch to Idle."""
        def do(r: SimRunner) -> None:
            r.teleop.stop()
            if r._mode in AUTONOMOUS:
                r._set_mode("idle")
            r._push = None
            r.world.data.xfrc_applied[:] = 0.0
            r._message = "STOP"
        return self.submit(do)

    def teleop_limits(self, max_v: float | None = None, max_w: float | None = None) -> Future:
        v = None if max_v is None else _finite(max_v, "max speed")
        w = None if max_w is None else _finite(max_w, "max turn rate")
        return self.submit(lambda r: r.teleop.set_limits(v, w))

    def teleop_follower(self, mode: str | None = None, relative=None) -> Future:
        rel = None if relative is None else [_finite(v, "relative twist") for v in relative]

        def do(r: SimRunner) -> None:
            try:
                r.teleop.set_follower(mode, rel)
            except ValueError as exc:
                raise RunnerError(str(exc)) from None
        return self.submit(do)

    # -- the mouse spring
    def push_start(self, body: str, point) -> Future:
        """Grab ``body`` (payload, ego, follower) at world ``point`` with a spring."""
        p = [_finite(v, "point") for v in point]

        def do(r: SimRunner) -> None:
            m, d = r.world.model, r.world.data
            names = {"payload": "payload", "ego": "ego/base_link", "follower": "follower/base_link"}
            try:
                bid = m.body(names[body]).id
            except (KeyError, ValueError):
                raise RunnerError(f"push: unknown body {body!r}") from None
            local = d.xmat[bid].reshape(3, 3).T @ (np.asarray(p) - d.xpos[bid])
            r._push = {"body": bid, "local": local, "point": np.asarray(p),
                       "target": np.asarray(p)}
        return self.submit(do)

    def push_move(self, target) -> Future:
        t = [_finite(v, "target") for v in target]

        def do(r: SimRunner) -> None:
            if r._push is not None:
                r._push["target"] = np.asarray(t)
        return self.submit(do)

    def push_end(self) -> Future:
        def do(r: SimRunner) -> None:
            r._push = None
            r.world.data.xfrc_applied[:] = 0.0
        return self.submit(do)

    def _apply_push(self) -> None:
        p = self._push
        if p is None:
            return
        d = self.world.data
        b = p["body"]
        point = d.xpos[b] + d.xmat[b].reshape(3, 3) @ p["local"]
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.world.model, d, mujoco.mjtObj.mjOBJ_BODY, b, vel, 0)
        force = PUSH_STIFFNESS * (p["target"] - point) - PUSH_DAMPING * vel[3:]
        n = float(np.linalg.norm(force))
        if n > PUSH_MAX_FORCE:
            force *= PUSH_MAX_FORCE / n
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[b, :3] = force
        d.xfrc_applied[b, 3:] = np.cross(point - d.xipos[b], force)
        p["point"] = point


__all__ = ["SimRunner", "Snapshot", "RunnerError", "MODES", "MODE_LABELS", "EXTERNAL_REASON"]
