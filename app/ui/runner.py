"""The physics thread of the browser app: the real-time loop and its command queue.

:class:`SimRunner` owns the :class:`~app.episode.Episode` (world, path, controller) and is the
only code that touches it once started. It steps the simulation in real time (50 Hz control
periods, 0.25x-4x), never waits on the network, and executes every UI action as a command
from a thread-safe queue between two steps (the commands are
:class:`~app.ui.commands.RunnerCommands`). After each step or command it publishes an
immutable :class:`~app.ui.snapshot.Snapshot` that the UI thread reads without locks. The
recent history (error plots, trail) is an episode listener, :mod:`app.ui.history`.

Pacing and deadline accounting use the runner's ``clock`` (``time.perf_counter`` unless one
is injected; the teleop's 0.5 s drive timeout reads the same clock): control period k is
released at ``t0 + k * dt / speed`` of clock time and must be finished by the release of
period k + 1; each period finished later counts as missed. More than 0.25 s behind (a
stall), the runner starts afresh from now instead of catching up in a burst. A test can
hand in a clock it advances itself (by at most 0.25 s at a time) and get exactly
``floor(elapsed * speed / dt) + 1`` periods of a run, whatever the machine's load.
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from app.control.base import Controller, IdleController
from app.control.baseline import BaselineController
from app.control.policy import load_policy
from app.episode import Episode, EpisodeStep, sim_config_for
from app.paths import TrackedPath
from app.sim.world import CONTROL_DT, SimConfig, World, resolve_height
from app.task import TaskConfig
from app.ui.commands import (
    AUTONOMOUS,
    EXTERNAL_REASON,
    MODES,
    RunnerCommands,
    RunnerError,
)
from app.ui.history import RecentHistory
from app.ui.realtime import RealTimeMeter
from app.ui.snapshot import RunStatus, Snapshot, take_snapshot
from app.ui.teleop import TeleopConfig, TeleopController

MODE_LABELS = {"policy": "Policy", "baseline": "Baseline", "manual": "Manual", "idle": "Idle",
               "external": "External"}
STALL = 0.25  # s behind the clock: start afresh instead of catching up
MESSAGE_SECONDS = 6.0  # s of clock time a one-off message ("Bump 2 ...") stays up
Ticker = Callable[["SimRunner", float], None]


def one_torch_thread() -> None:
    """One intra-op thread for torch on the calling thread. torch's OpenMP settings are
    per thread: ``torch.set_num_threads(1)`` where the policy was loaded does not reach
    the physics thread, whose every policy call then woke a team of spinning OpenMP
    threads (about 4 ms of CPU per 0.1 ms call, the app below real time). Without torch
    imported (no policy) there is nothing to set."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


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


class SimRunner(RunnerCommands):
    """Runs one episode in real time on its own thread; see the module docstring."""

    def __init__(self, path: TrackedPath, *, policy_file: str | None = None, payload: str = "S1",
                 height: float | str = "max", seed: int = 0, mode: str | None = None,
                 load_policy_async: bool = False,
                 clock: Callable[[], float] = time.perf_counter):
        self.clock = clock
        self._release = 0.0  # the next period's release (clock time; set by each Play)
        self._q: queue.Queue = queue.Queue()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._seq = 0
        self.status = RunStatus()
        self.stats = RunnerStats()
        self._stats_lock = threading.Lock()
        self.meter = RealTimeMeter()  # the measured real-time factor (the panel shows it)
        self._meter_speed = 1.0
        # Called on the physics thread with the clock time at every pass of its loop,
        # running or paused (demo mode's loop lives there); errors go to ticker_errors.
        self.tickers: list[Ticker] = []
        self.ticker_errors: list[str] = []
        self.paused_at: float | None = None  # clock time of the last pause
        self.pause_kind = ""  # why: end, drop, error or user (demo mode restarts)
        self._message = ("", 0.0)  # the message shown and since when (clock time)

        config = sim_config_for(path, payload, height, seed)
        self.world = World(config)
        self.task_config = TaskConfig(time_limit=1e9)
        self.teleop = TeleopController(TeleopConfig(spacing=config.spacing), clock=clock)
        self.controllers: dict[str, Controller] = {
            "baseline": BaselineController(path), "manual": self.teleop,
            "idle": IdleController()}
        self.policy_file = policy_file
        self._async_policy = load_policy_async and policy_file is not None
        if policy_file is None:
            self.status.policy_error = "no policy file given"
        elif self._async_policy:
            self.status.policy_error = "loading the policy..."
        else:
            self.install_policy(*load_policy(policy_file), switch=False)
        mode = mode or ("policy" if "policy" in self.controllers else "baseline")
        self.status.mode = mode if mode in self.controllers else "baseline"
        self.episode = Episode(self.world, path, self.controllers[self.status.mode],
                               self.task_config)
        self.recent = RecentHistory().attach(self.episode)
        self.legs = [resolve_height(config.height)] * 2  # leg targets a reset keeps
        self._last_step: EpisodeStep | None = None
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

    def _load_policy_in_background(self) -> None:
        ctrl, err = load_policy(self.policy_file, warm_calls=5)
        self.submit(lambda r: r.install_policy(ctrl, err, switch=True))

    def install_policy(self, ctrl: Controller | None, error: str | None, switch: bool) -> None:
        """Use a loaded policy (or say why there is none); ``switch`` makes it the mode if
        nothing has run yet."""
        self.status.policy_error = error
        if ctrl is None:
            return
        one_torch_thread()  # (on the physics thread when loaded in the background)
        self.controllers["policy"] = ctrl
        self.status.policy_source = ctrl.source
        if (switch and self.status.mode == "baseline" and not self.status.running
                and self.episode.steps == 0):
            self.switch_mode("policy")

    # ---------------------------------------------------------------- the queue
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
        one_torch_thread()  # the policy runs here
        cpu0, wall0 = time.thread_time(), self.clock()
        with self._stats_lock:
            self.stats = RunnerStats(_wall0=wall0, _cpu0=cpu0)
        while not self._stop.is_set():
            self._tick()
            if not self.status.running:
                self._drain(0.05)
                self._update_cpu()
                continue
            now = self.clock()
            release = self._release
            if now < release:
                self._drain(release - now)
                continue
            self._drain(None)
            if not self.status.running or self._stop.is_set():
                continue
            self._period(release, CONTROL_DT / self.status.speed)
            self._update_cpu()

    def _tick(self) -> None:
        """Between periods: age the message, run the tickers."""
        now = self.clock()
        text = self.status.message
        if text != self._message[0]:
            self._message = (text, now)
        elif text and now - self._message[1] > MESSAGE_SECONDS:
            self.status.message = ""
            self._message = ("", now)
            self._publish()
        for fn in list(self.tickers):
            try:
                fn(self, now)
            except Exception as exc:  # a ticker's bug must not stop the physics
                if len(self.ticker_errors) < 100:
                    self.ticker_errors.append(f"{type(exc).__name__}: {exc}")

    def _period(self, release: float, period: float) -> None:
        """One control period released at ``release``, and its deadline accounting."""
        if self.status.speed != self._meter_speed:
            self._meter_speed = self.status.speed
            self.meter.restart()
        try:
            self._step()
        except Exception as exc:  # a controller or model error: stop, say why, live on
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            self.pause_now(f"Stopped: {type(exc).__name__}: {first[:160]}", kind="error")
            self._publish()
        done = self.clock()
        self.meter.add(done, CONTROL_DT)
        deadline = release + period
        with self._stats_lock:
            self.stats.steps += 1
            late = done - deadline
            if late > 0:
                self.stats.missed += 1
                self.stats.max_lateness_s = max(self.stats.max_lateness_s, late)
        # far behind (a debugger, a stall): resynchronise rather than burst
        self._release = done if late > STALL else deadline

    def pace_from_now(self) -> None:
        """Release period 0 now (at Play): it is due at once, so until it is stepped the
        runner is behind its clock."""
        self._release = self.clock()
        self.meter.restart()  # a pause is not time lost

    def realtime_factor(self) -> float | None:
        """The measured real-time factor (sim s per clock s, last few seconds); None
        while paused or before there is enough to tell."""
        return self.meter.factor(self.clock()) if self.status.running else None

    @property
    def next_period_at(self) -> float | None:
        """The clock time at which the next control period is due; None while paused. The
        runner has caught up with its clock when this is later than ``clock()``."""
        return self._release if self.status.running else None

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
        """One control period now."""
        st = self.episode.step()
        self._last_step = st
        if st.info.physics_error:
            self.episode.reset(self._reset_config())
            self.pause_now(st.info.physics_error, kind="error")
        s = self.world.state()
        if s.dropped:
            self.status.drops += 1
            self.pause_now(f"Payload dropped at t={s.time:.1f} s: press Reset", kind="drop")
        elif bool(self.episode.last.success[0]) and self.status.mode in AUTONOMOUS:
            self.pause_now(f"Reached the end of the path at t={s.time:.1f} s", kind="end")
        self._publish()

    def pause_now(self, reason: str, stop_teleop: bool = True, kind: str = "user") -> None:
        self.status.running = False
        self.status.pause_reason = reason
        self.paused_at, self.pause_kind = self.clock(), kind
        if stop_teleop:
            self.teleop.stop()

    def switch_mode(self, mode: str) -> None:
        if mode == "external":
            raise RunnerError(f"External control {EXTERNAL_REASON}")
        if mode == "policy" and "policy" not in self.controllers:
            raise RunnerError(f"Policy unavailable: {self.status.policy_error}")
        if mode not in self.controllers:
            raise RunnerError(f"mode: expected one of {', '.join(MODES)}, got {mode!r}")
        if mode == self.status.mode:
            return
        self.teleop.stop()
        self.status.mode = mode
        self.episode.set_controller(self.controllers[mode])

    def _reset_config(self) -> SimConfig:
        return replace(self.world.config, start=self.episode.path.start_pose(),
                       height=self.legs[0], follower_height=self.legs[1])

    def reset_to_start(self, pause_reason: str | None = None) -> None:
        """Put the pair at the start of the path (keeping leg heights and bumps); with a
        ``pause_reason``, pause too."""
        if pause_reason is not None:
            self.status.running = False
            self.status.pause_reason = pause_reason
        self.episode.reset(self._reset_config())  # the world lets go of the spring
        self.teleop.stop()
        self._last_step = None
        if pause_reason is None and not self.status.running:
            # what the pause said ("Reached the end... t=12.7 s") is about the old run
            self.status.pause_reason = "Press Play to start"
            self.pause_kind = "user"

    # ---------------------------------------------------------------- what the UI reads
    @property
    def snapshot(self) -> Snapshot:
        return self._snapshot

    def _publish(self) -> None:
        self._seq += 1
        self._snapshot = take_snapshot(self._seq, self.status, self.episode, self._last_step,
                                       self.teleop)

    def history(self) -> np.ndarray:
        """(N, len(COLUMNS)) of :mod:`app.ui.history`: t, paper CTE, paper HE, geometric
        CTE, geometric HE, the robots' commanded and executed twists, the robot distance
        and the payload on the bars (last 60 s)."""
        return self.recent.rows()

    def trail(self) -> np.ndarray:
        """(N, 2): the payload's recent positions, 2 cm apart."""
        return self.recent.trail()


__all__ = ["SimRunner", "Snapshot", "RunnerError", "MODES", "MODE_LABELS", "EXTERNAL_REASON"]
