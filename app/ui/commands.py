"""The runner's commands: what the UI (and the ROS bridge) can ask the physics thread to do.

Each public method checks its arguments on the caller's thread, then queues the change for
the physics thread with :meth:`~app.ui.runner.SimRunner.submit` and returns a Future
(``.result()`` raises :class:`RunnerError` on a refused command). :class:`RunnerCommands`
is mixed into :class:`~app.ui.runner.SimRunner`, which supplies ``submit`` and the state
the commands change.
"""

from __future__ import annotations

import math
from concurrent.futures import Future
from typing import TYPE_CHECKING

from app.control.baseline import BaselineController
from app.limits import LIMITS, LimitError
from app.model import dimensions as D
from app.model import scene as model_scene
from app.paths import TrackedPath
from app.sim.world import ROBOTS
from app.ui import payload_form

if TYPE_CHECKING:
    from app.ui.runner import SimRunner

MODES = ("policy", "baseline", "manual", "idle", "external")
EXTERNAL_REASON = "needs the ROS bridge"
AUTONOMOUS = ("policy", "baseline")
NOISE_SIGMA = 0.05  # the paper's observation and action noise
BUMP_LENGTH = 1.2  # m, wide enough for both wheels


class RunnerError(ValueError):
    """A command the runner refused (one line, shown to the user)."""


def _finite(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise RunnerError(f"{name}: not a number ({value!r})") from None
    if not math.isfinite(v):
        raise RunnerError(f"{name}: not a finite number ({value!r})")
    return v


def _clamp(key: str, value) -> float:
    """A client value clamped to its range in the one table of user limits."""
    try:
        return LIMITS[key].clamp(value)
    except LimitError as exc:
        raise RunnerError(str(exc)) from None


def _place_bump(r: SimRunner, x: float, y: float, yaw: float, height: float,
                length: float) -> int:
    i = _world_edit(r.world.add_bump, x, y, yaw, height, length)
    r.episode.event("bump", id=i, x=x, y=y, yaw=yaw, height=height, length=length)
    return i


def _world_edit(fn, *args, **kwargs):
    """Call a World method; its ValueError becomes the command's RunnerError."""
    try:
        return fn(*args, **kwargs)
    except ValueError as exc:
        raise RunnerError(str(exc)) from None


class RunnerCommands:
    """Run controls, the controller, the path, disturbances, manual drive, the spring."""

    # -------------------------------------------------------------------- run controls
    def play(self: SimRunner) -> Future:
        def do(r: SimRunner) -> None:
            if r.world.state().dropped:
                raise RunnerError("the payload has dropped: press Reset first")
            if not r.status.running:
                r.pace_from_now()  # no burst after a pause
            r.status.running = True
            r.status.pause_reason = ""
        return self.submit(do)

    def pause(self: SimRunner, reason: str = "Paused") -> Future:
        return self.submit(lambda r: r.pause_now(reason, stop_teleop=False))

    def step_once(self: SimRunner) -> Future:
        def do(r: SimRunner) -> None:
            if r.status.running:
                raise RunnerError("pause before stepping")
            if r.world.state().dropped:
                raise RunnerError("the payload has dropped: press Reset first")
            r._step()
        return self.submit(do)

    def reset(self: SimRunner) -> Future:
        def do(r: SimRunner) -> None:
            r.reset_to_start()
            r.status.message = "Reset to the start of the path"
        return self.submit(do)

    def place_at_start(self: SimRunner) -> Future:
        return self.submit(lambda r: r.reset_to_start("At the start of the path: press Play"))

    def set_speed(self: SimRunner, speed: float) -> Future:
        v = _clamp("speed", speed)

        def do(r: SimRunner) -> None:
            r.status.speed = v
        return self.submit(do)

    def set_mode(self: SimRunner, mode: str) -> Future:
        return self.submit(lambda r: r.switch_mode(mode))

    def set_path(self: SimRunner, path: TrackedPath, place: bool = True) -> Future:
        """Use ``path``; ``place`` puts the robots at its start (and pauses)."""
        if not isinstance(path, TrackedPath):
            raise RunnerError("path: not a TrackedPath")

        def do(r: SimRunner) -> None:
            r.episode.set_path(path)
            if isinstance(r.controllers["baseline"], BaselineController):
                r.controllers["baseline"].path = path
            r.status.path_version += 1
            cleared = len(r.world.bumps)
            if cleared:  # they were placed across the old path
                r.world.clear_bumps()
                r.episode.event("bumps_cleared")
            if place:
                r.reset_to_start("New path: press Play")
            r.status.message = f"Path: {path.source}" + (
                f" (its {cleared} bump{'s' if cleared > 1 else ''} cleared)" if cleared
                else "")
        return self.submit(do)

    # -------------------------------------------------------------------- disturbances
    def add_bump(self: SimRunner, x: float, y: float, yaw: float | None = None,
                 height: float = 0.03, length: float = BUMP_LENGTH) -> Future:
        x, y = _finite(x, "x"), _finite(y, "y")
        h, length = _clamp("bump_height", height), _clamp("bump_length", length)
        if abs(x) > 100 or abs(y) > 100:
            raise RunnerError("bump: the point is too far away (over 100 m)")

        def do(r: SimRunner) -> int:
            path = r.episode.path
            a = yaw
            if a is None:  # across the path at its nearest point
                a = float(path.tangent_yaw[path.nearest_index((x, y))])
            i = _place_bump(r, x, y, float(a), h, length)
            r.status.message = f"Bump {i}: {100 * h:.1f} cm at ({x:.2f}, {y:.2f})"
            return i
        return self.submit(do)

    def add_bump_ahead(self: SimRunner, distance: float = 1.5, height: float = 0.03) -> Future:
        """A bump across the path ``distance`` metres ahead of the payload."""
        d, h = _clamp("bump_ahead", distance), _clamp("bump_height", height)

        def do(r: SimRunner) -> int:
            path = r.episode.path
            here = float(r.episode.last.progress[0])
            s = min(here + d, path.length)  # pose_at clamps to the path's end
            x, y, yaw = path.pose_at(s)
            i = _place_bump(r, x, y, yaw, h, BUMP_LENGTH)
            r.status.message = (f"Bump {i}: {100 * h:.1f} cm, {d:.1f} m ahead" if s == here + d
                                else f"Bump {i}: {100 * h:.1f} cm at the end of the path, "
                                     f"{max(s - here, 0.0):.1f} m ahead")
            return i
        return self.submit(do)

    def remove_bump(self: SimRunner, bump_id: int) -> Future:
        def do(r: SimRunner) -> None:
            try:
                r.world.remove_bump(int(bump_id))
            except (ValueError, TypeError):
                raise RunnerError(f"no bump {bump_id!r}") from None
            r.episode.event("bump_removed", id=int(bump_id))
        return self.submit(do)

    def clear_bumps(self: SimRunner) -> Future:
        def do(r: SimRunner) -> None:
            r.world.clear_bumps()
            r.episode.event("bumps_cleared")
        return self.submit(do)

    def set_ground_friction(self: SimRunner, mu: float) -> Future:
        return self._set_friction("ground", _clamp("ground_friction", mu))

    def set_payload_friction(self: SimRunner, mu: float) -> Future:
        return self._set_friction("payload", _clamp("payload_friction", mu))

    def _set_friction(self: SimRunner, surface: str, mu: float) -> Future:
        def do(r: SimRunner) -> None:
            setter = (r.world.set_ground_friction if surface == "ground"
                      else r.world.set_payload_friction)
            setter(mu)
            r.episode.event("friction", surface=surface, value=mu)
        return self.submit(do)

    def set_payload(self: SimRunner, name: str | None = None, size=None,
                    mass: float | None = None) -> Future:
        if name is not None and name not in model_scene.PAYLOADS:
            raise RunnerError(f"payload: expected one of {', '.join(model_scene.PAYLOADS)}")
        if size is not None:
            size = [_finite(v, "payload size") for v in size]
            if len(size) != 3:
                raise RunnerError("payload size: need 3 numbers (x, y, z)")
            size = tuple(_clamp(k, v) for k, v in
                         zip(("payload_length", "payload_width", "payload_height"), size,
                             strict=True))
        if mass is not None:
            mass = _clamp("payload_mass", mass)

        def do(r: SimRunner) -> None:
            spec = _world_edit(r.world.set_payload, name, size=size, mass=mass)
            r.episode.event("payload", name=spec.name, size=list(spec.size), mass=spec.mass)
            r.status.message = f"Payload {payload_form.label(spec.size, spec.mass)}"
        return self.submit(do)

    def set_leg_height(self: SimRunner, height: float | str, robot: str = "both") -> Future:
        if robot not in ("ego", "follower", "both"):
            raise RunnerError(f"robot: expected ego, follower or both, got {robot!r}")
        if isinstance(height, str):
            if height not in D.LEG_HEIGHTS:
                raise RunnerError(f"height: expected max, mid or metres, got {height!r}")
            h = D.LEG_HEIGHTS[height]
        else:
            h = _clamp("leg_height", height)

        def do(r: SimRunner) -> None:
            r.world.set_leg_height(h, robot)
            for i, name in enumerate(ROBOTS):
                if robot in (name, "both"):
                    r.legs[i] = h
            r.episode.event("leg_height", robot=robot, height=h)
        return self.submit(do)

    def set_noise(self: SimRunner, on: bool) -> Future:
        def do(r: SimRunner) -> None:
            r.status.noise = bool(on)
            sigma = NOISE_SIGMA if on else 0.0
            for config in (r.task_config, r.episode.task.config):
                config.obs_noise = sigma
                config.action_noise = sigma
            r.episode.event("noise", obs=sigma, action=sigma)
        return self.submit(do)

    # -------------------------------------------------------------------- manual drive
    def teleop_drive(self: SimRunner, forward: float, turn: float, hold: bool = False
                     ) -> Future:
        f, t = _finite(forward, "forward"), _finite(turn, "turn")
        return self.submit(lambda r: r.teleop.drive(f, t, hold))

    def teleop_release(self: SimRunner) -> Future:
        return self.submit(lambda r: r.teleop.release())

    def teleop_stop(self: SimRunner) -> Future:
        """The big STOP: zero every command now; autonomous modes switch to Idle."""
        def do(r: SimRunner) -> None:
            r.teleop.stop()
            if r.status.mode in AUTONOMOUS:
                r.switch_mode("idle")
            r.world.release()
            r.status.message = "STOP"
        return self.submit(do)

    def teleop_limits(self: SimRunner, max_v: float | None = None,
                      max_w: float | None = None) -> Future:
        v = None if max_v is None else _finite(max_v, "max speed")
        w = None if max_w is None else _finite(max_w, "max turn rate")
        return self.submit(lambda r: r.teleop.set_limits(v, w))

    def teleop_follower(self: SimRunner, mode: str | None = None, relative=None) -> Future:
        rel = None if relative is None else [_finite(v, "relative twist") for v in relative]

        def do(r: SimRunner) -> None:
            try:
                r.teleop.set_follower(mode, rel)
            except ValueError as exc:
                raise RunnerError(str(exc)) from None
        return self.submit(do)

    # -------------------------------------------------------------------- the mouse spring
    def push_start(self: SimRunner, body: str, point) -> Future:
        """Grab ``body`` (payload, ego, follower) at world ``point`` with a spring."""
        p = [_finite(v, "point") for v in point]
        return self.submit(lambda r: _world_edit(r.world.grab, body, p))

    def push_move(self: SimRunner, target) -> Future:
        t = [_finite(v, "target") for v in target]
        return self.submit(lambda r: _world_edit(r.world.pull, t))

    def push_end(self: SimRunner) -> Future:
        return self.submit(lambda r: r.world.release())
