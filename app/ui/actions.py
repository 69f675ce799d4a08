"""Every action a browser client can take, checked on the server.

Each method takes the acting client's id first; the ones that change anything are
:func:`in_control` (the one access check: the client must hold the control lock). They
validate and clamp their input and queue the change on the physics thread. Refusals raise
:class:`~app.ui.clients.NotInControl` or :class:`UserError` (a ValueError with a one-line
message for a notification); nothing changes then. Panels call these; so do the tests.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import TypeVar

from app.limits import LIMITS, UPLOAD_MAX_BYTES, LimitError, choose
from app.paths import PathError, TrackedPath, parse_path_text, sanitize_path_name
from app.paths import save_path as _save_path
from app.paths.checks import check_user_path, prepare_user_path
from app.safefiles import safe_filename
from app.sim.spring import BODIES as SPRING_BODIES
from app.ui import payload_form
from app.ui.clients import ControlLock
from app.ui.drawing import SPACINGS, PathDrawer
from app.ui.runner import RunnerError, SimRunner

RESULT_TIMEOUT = 5.0
LISTED_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}\.csv$")  # what paths/ lists
PAYLOADS = payload_form.CHOICES
ROBOTS = ("ego", "follower", "both")
T = TypeVar("T")


class UserError(ValueError):
    """Bad input from a client (one line)."""


def _num(value, key: str) -> float:
    """A client value, finite and clamped to its range in the table of user limits."""
    try:
        return LIMITS[key].clamp(value)
    except LimitError as exc:
        raise UserError(str(exc)) from None


def _point(value) -> list[float]:
    """A 3D point from a client: three finite numbers, clamped to the arena's coordinates."""
    try:
        vals = list(value)
    except TypeError:
        vals = []
    if len(vals) != 3:
        raise UserError("push: need a 3D point")
    return [_num(v, "coordinate") for v in vals]


def _choose(value, options, what: str) -> str:
    try:
        return choose(value, options, what)
    except LimitError as exc:
        raise UserError(str(exc)) from None


def _prepared(path: TrackedPath) -> tuple[TrackedPath, list[str]]:
    try:
        return prepare_user_path(path)
    except PathError as exc:
        raise UserError(str(exc)) from None


def in_control(method: Callable[..., T]) -> Callable[..., T]:
    """The access check of an action: the acting client (the first argument) must hold the
    control lock, else :class:`~app.ui.clients.NotInControl` and nothing happens."""

    @functools.wraps(method)
    def checked(self: Actions, cid: int, *args, **kwargs) -> T:
        self.lock.check(cid)
        return method(self, cid, *args, **kwargs)

    return checked


class Actions:
    def __init__(self, runner: SimRunner, lock: ControlLock, drawer: PathDrawer,
                 paths_dir: str | Path = "paths"):
        self.runner = runner
        self.lock = lock
        self.drawer = drawer
        self.paths_dir = Path(paths_dir)
        self.bump_height = 0.03
        self.place_bump_armed: int | None = None  # client whose next click places a bump
        self.paths_version = 0  # bumps when a path is saved (the panels refresh their list)
        self.path_notes: list[str] = []  # what was done to the last loaded or uploaded path
        self.demo = None  # the app's DemoLoop (app.ui.demo), when there is one

    def _wait(self, fut):
        try:
            return fut.result(RESULT_TIMEOUT)
        except RunnerError as exc:
            raise UserError(str(exc)) from None

    # ------------------------------------------------------------------ lock
    def take_control(self, cid: int) -> None:
        self.lock.take(cid)

    def drop_drafts(self, cid: int | None) -> None:
        """Drop the drawing and the armed bump click of ``cid`` (it lost control)."""
        if self.drawer.owner == cid:
            self.drawer.cancel()
        if self.place_bump_armed == cid:
            self.place_bump_armed = None

    def client_left(self, cid: int) -> None:
        """A client disconnected: drop its drawing, release its lock (the hand-over ends
        its drive, spring and replay: see :mod:`app.ui.handover`)."""
        self.drop_drafts(cid)
        self.lock.disconnect(cid)

    # ------------------------------------------------------------------ run
    @in_control
    def set_mode(self, cid: int, mode: str) -> None:
        self._wait(self.runner.set_mode(str(mode)))

    @in_control
    def play(self, cid: int) -> None:
        self._wait(self.runner.play())

    @in_control
    def pause(self, cid: int) -> None:
        self._wait(self.runner.pause())

    @in_control
    def step(self, cid: int) -> None:
        self._wait(self.runner.step_once())

    @in_control
    def reset(self, cid: int) -> None:
        self._wait(self.runner.reset())

    @in_control
    def set_demo(self, cid: int, on=None, cycle=None) -> None:
        """Demo mode on or off (looping the path), cycling through paths/ or not."""
        if self.demo is None:
            raise UserError("demo mode is not available here")
        self._wait(self.demo.set(on=None if on is None else bool(on),
                                 cycle=None if cycle is None else bool(cycle)))

    @in_control
    def set_speed(self, cid: int, speed) -> float:
        v = _num(speed, "speed")
        self._wait(self.runner.set_speed(v))
        return v

    # ------------------------------------------------------------------ manual drive
    @in_control
    def drive(self, cid: int, forward, turn, hold: bool = False) -> None:
        f, t = _num(forward, "stick"), _num(turn, "stick")
        self.runner.teleop_drive(f, t, hold)  # no wait: key repeats must stay cheap

    def release(self, cid: int) -> None:
        if self.lock.is_owner(cid):
            self.runner.teleop_release()

    @in_control
    def stop(self, cid: int) -> None:
        """The big STOP works for the client in control; anyone else is told to take it."""
        self._wait(self.runner.teleop_stop())

    @in_control
    def set_teleop_limits(self, cid: int, max_v=None, max_w=None) -> tuple:
        v = None if max_v is None else _num(max_v, "max_v")
        w = None if max_w is None else _num(max_w, "max_w")
        self._wait(self.runner.teleop_limits(v, w))
        return v, w

    @in_control
    def set_follower(self, cid: int, mode: str | None = None, relative=None) -> None:
        rel = None
        if mode is not None:
            mode = _choose(mode, ("formation", "relative"), "follower")
        if relative is not None:
            vals = list(relative) if isinstance(relative, list | tuple) else []
            if len(vals) != 3:
                raise UserError("relative twist: need 3 numbers")
            rel = tuple(_num(v, k) for v, k in zip(vals, ("v_fx", "v_fy", "w_f"), strict=True))
        self._wait(self.runner.teleop_follower(mode, rel))

    # ------------------------------------------------------------------ mouse spring
    @in_control
    def push_start(self, cid: int, body: str, point) -> Future:
        """Grab ``body`` (one of the world's grabbable bodies) at ``point``; the future
        fails if the world refuses (the point is not on the body)."""
        body = _choose(body, tuple(SPRING_BODIES), "push")
        return self.runner.push_start(body, _point(point))

    def push_move(self, cid: int, target) -> None:
        if self.lock.is_owner(cid):
            t = _point(target)
            t[2] = max(t[2], 0.0)
            self.runner.push_move(t)

    def push_end(self, cid: int) -> None:
        if self.lock.is_owner(cid):
            self.runner.push_end()

    # ------------------------------------------------------------------ paths
    def list_paths(self) -> list[str]:
        """The path files in paths/ a client may pick: plain names of regular files (no
        links, no odd characters)."""
        try:
            return sorted(p.name for p in self.paths_dir.glob("*.csv")
                          if LISTED_NAME.match(p.name) and p.is_file() and not p.is_symlink())
        except OSError:
            return []

    @in_control
    def load_path(self, cid: int, name: str) -> TrackedPath:
        name = _choose(name, self.list_paths(), f"path file in {self.paths_dir.name}/")
        try:
            path = TrackedPath(TrackedPath.from_file(self.paths_dir / name).points, name)
        except PathError as exc:
            raise UserError(str(exc).replace(str(self.paths_dir / name), name)) from None
        path, self.path_notes = _prepared(path)
        self._wait(self.runner.set_path(path))
        return path

    @in_control
    def upload_path(self, cid: int, filename: str, content: bytes) -> TrackedPath:
        """A CSV the browser uploaded (its size was bounded while it streamed in, see
        :mod:`app.ui.inbound`); its name is reduced to a harmless one."""
        name = safe_filename(filename)
        if not isinstance(content, bytes | bytearray):
            raise UserError(f"{name}: not a file")
        if len(content) > UPLOAD_MAX_BYTES:
            raise UserError(f"{name}: file is too large ({len(content)} bytes, "
                            f"limit {UPLOAD_MAX_BYTES})")
        try:
            text = bytes(content).decode("utf-8-sig")
        except UnicodeDecodeError:
            raise UserError(f"{name}: not a UTF-8 text file") from None
        try:
            path = TrackedPath(parse_path_text(text, name), name)
        except PathError as exc:
            raise UserError(str(exc)) from None
        path, self.path_notes = _prepared(path)
        self._wait(self.runner.set_path(path))
        return path

    @in_control
    def place_at_start(self, cid: int) -> None:
        self._wait(self.runner.place_at_start())

    @in_control
    def save_path(self, cid: int, name: str) -> Path:
        try:
            stem = sanitize_path_name(str(name))
        except PathError as exc:
            raise UserError(str(exc)) from None
        target = self.paths_dir / f"{stem}.csv"
        if target.exists():
            raise UserError(f"{target.name} exists already: choose another name")
        path = self.runner.snapshot.path
        try:
            self.paths_dir.mkdir(parents=True, exist_ok=True)
            _save_path(target, path.points)
        except (OSError, PathError) as exc:
            raise UserError(f"{target}: cannot save ({exc})") from None
        self.paths_version += 1
        return target

    # -- drawing
    @in_control
    def draw_start(self, cid: int) -> None:
        self.place_bump_armed = None
        self.drawer.start(cid)

    @in_control
    def draw_click(self, cid: int, origin, direction) -> tuple[float, float]:
        if not self.drawer.active or self.drawer.owner != cid:
            raise UserError("drawing: press Draw first")
        try:
            return self.drawer.add_ray(origin, direction)
        except PathError as exc:
            raise UserError(str(exc)) from None

    @in_control
    def draw_undo(self, cid: int) -> None:
        self.drawer.undo()

    @in_control
    def draw_clear(self, cid: int) -> None:
        self.drawer.clear()

    @in_control
    def draw_cancel(self, cid: int) -> None:
        self.drawer.cancel()

    @in_control
    def draw_finish(self, cid: int, spacing_label: str = "dense (0.005 m)") -> TrackedPath:
        """Smooth the drawing into the path (what the smoother did is in
        ``drawer.notes``); a path that breaks the bounds is refused, the drawing kept."""
        if not self.drawer.active:
            raise UserError("drawing: press Draw first")
        spacing = SPACINGS.get(spacing_label) if isinstance(spacing_label, str) else None
        if spacing is None:
            raise UserError(f"spacing: expected one of {', '.join(SPACINGS)}")
        try:
            path = self.drawer.finish(spacing, "drawn path", check=check_user_path)
        except (PathError, ValueError) as exc:
            raise UserError(str(exc)) from None
        self._wait(self.runner.set_path(path))
        return path

    # ------------------------------------------------------------------ disturbances
    @in_control
    def set_bump_height(self, cid: int, height_cm) -> float:
        try:
            self.bump_height = LIMITS["bump_height"].clamp_shown(height_cm)
        except LimitError as exc:
            raise UserError(str(exc)) from None
        return self.bump_height

    @in_control
    def bump_ahead(self, cid: int, distance: float = 1.5) -> int:
        return self._wait(self.runner.add_bump_ahead(distance, self.bump_height))

    @in_control
    def arm_bump_click(self, cid: int) -> None:
        if self.drawer.active:
            raise UserError("finish or cancel the drawing first")
        self.place_bump_armed = cid

    @in_control
    def bump_click(self, cid: int, origin, direction) -> int:
        from app.ui.drawing import ground_point

        if self.place_bump_armed != cid:
            raise UserError("press 'Bump at click' first")
        p = ground_point(origin, direction)
        if p is None:
            raise UserError("bump: that click does not hit the ground near the scene")
        self.place_bump_armed = None
        return self._wait(self.runner.add_bump(p[0], p[1], None, self.bump_height))

    @in_control
    def remove_bump(self, cid: int, bump_id) -> None:
        try:
            i = int(bump_id)
        except (TypeError, ValueError):
            raise UserError(f"no bump {bump_id!r}") from None
        self._wait(self.runner.remove_bump(i))

    @in_control
    def clear_bumps(self, cid: int) -> None:
        self._wait(self.runner.clear_bumps())

    @in_control
    def set_ground_friction(self, cid: int, mu) -> float:
        v = _num(mu, "ground_friction")
        self._wait(self.runner.set_ground_friction(v))
        return v

    @in_control
    def set_payload_friction(self, cid: int, mu) -> float:
        v = _num(mu, "payload_friction")
        self._wait(self.runner.set_payload_friction(v))
        return v

    @in_control
    def set_payload(self, cid: int, name: str, size=None, mass=None) -> str:
        """The payload ``name``, with the form's ``size`` and ``mass`` when given: edited
        values are applied (a custom payload then); returns a note saying so, or ""."""
        name = _choose(name, PAYLOADS, "payload")
        if name in ("S1", "S2") and size is None and mass is None:
            self._wait(self.runner.set_payload(name))
            return ""
        vals = list(size) if isinstance(size, list | tuple) else []
        if len(vals) != 3:
            raise UserError("payload size: need 3 numbers (x, y, z)")
        sz = tuple(_num(v, k) for v, k in zip(
            vals, ("payload_length", "payload_width", "payload_height"), strict=True))
        m = _num(mass, "payload_mass")
        preset = payload_form.exact(sz, m)
        self._wait(self.runner.set_payload(preset) if preset
                   else self.runner.set_payload(None, size=sz, mass=m))
        return payload_form.resolve(name, sz, m)

    @in_control
    def set_leg_height(self, cid: int, height, robot: str = "both") -> None:
        robot = _choose(robot, ROBOTS, "robot")
        h = height if height in ("max", "mid") else _num(height, "leg_height")
        self._wait(self.runner.set_leg_height(h, robot))

    @in_control
    def set_noise(self, cid: int, on: bool) -> None:
        self._wait(self.runner.set_noise(bool(on)))


def bumps_for_dropdown(bumps) -> list[str]:
    return [f"{i}: {100 * h:.1f} cm at ({x:.2f}, {y:.2f})" for i, x, y, _, h, _ in bumps]


def bump_id_from_label(label: str) -> int:
    try:
        return int(str(label).split(":", 1)[0])
    except ValueError:
        raise UserError(f"no bump {label!r}") from None


__all__ = ["Actions", "UserError", "bumps_for_dropdown", "bump_id_from_label", "in_control"]
