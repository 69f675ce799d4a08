"""Every action a browser client can take, checked on the server.

Each method takes the acting client's id first, checks the control lock, validates and
clamps its input, and queues the change on the physics thread. Refusals raise
:class:`~app.ui.clients.NotInControl` or :class:`UserError` (a ValueError with a one-line
message for a notification); nothing changes then. Panels call these; so do the tests.
"""

from __future__ import annotations

import math
from pathlib import Path as FsPath

import numpy as np

from app.paths import MAX_PATH_BYTES, Path, PathError, parse_path_text, sanitize_path_name
from app.paths import save_path as _save_path
from app.ui.clients import ControlLock
from app.ui.drawing import SPACINGS, PathDrawer
from app.ui.runner import RunnerError, SimRunner

RESULT_TIMEOUT = 5.0


class UserError(ValueError):
    """Bad input from a client (one line)."""


def _num(value, name: str, lo: float, hi: float) -> float:
    """A finite float clamped to [lo, hi]."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UserError(f"{name}: not a number ({value!r})") from None
    if not math.isfinite(v):
        raise UserError(f"{name}: not a finite number")
    return min(max(v, lo), hi)


class Actions:
    def __init__(self, runner: SimRunner, lock: ControlLock, drawer: PathDrawer,
                 paths_dir: str | FsPath = "paths"):
        self.runner = runner
        self.lock = lock
        self.drawer = drawer
        self.paths_dir = FsPath(paths_dir)
        self.bump_height = 0.03
        self.place_bump_armed: int | None = None  # client whose next click places a bump
        self.paths_version = 0  # bumps when a path is saved (the panels refresh their list)

    def _wait(self, fut):
        try:
            return fut.result(RESULT_TIMEOUT)
        except RunnerError as exc:
            raise UserError(str(exc)) from None

    # ------------------------------------------------------------------ lock
    def take_control(self, cid: int) -> None:
        self.lock.take(cid)

    def client_left(self, cid: int) -> None:
        """A client disconnected: drop its drawing and its drive, release its lock."""
        was_owner = self.lock.is_owner(cid)
        if self.drawer.owner == cid:
            self.drawer.cancel()
        if self.place_bump_armed == cid:
            self.place_bump_armed = None
        if was_owner:
            self.runner.teleop_release()
            self.runner.push_end()
        self.lock.disconnect(cid)

    # ------------------------------------------------------------------ run
    def set_mode(self, cid: int, mode: str) -> None:
        self.lock.check(cid)
        self._wait(self.runner.set_mode(str(mode)))

    def play(self, cid: int) -> None:
        self.lock.check(cid)
        self._wait(self.runner.play())

    def pause(self, cid: int) -> None:
        self.lock.check(cid)
        self._wait(self.runner.pause())

    def step(self, cid: int) -> None:
        self.lock.check(cid)
        self._wait(self.runner.step_once())

    def reset(self, cid: int) -> None:
        self.lock.check(cid)
        self._wait(self.runner.reset())

    def set_speed(self, cid: int, speed) -> float:
        self.lock.check(cid)
        v = _num(speed, "speed", 0.25, 4.0)
        self._wait(self.runner.set_speed(v))
        return v

    # ------------------------------------------------------------------ manual drive
    def drive(self, cid: int, forward, turn, hold: bool = False) -> None:
        self.lock.check(cid)
        f = _num(forward, "forward", -1.0, 1.0)
        t = _num(turn, "turn", -1.0, 1.0)
        self.runner.teleop_drive(f, t, hold)  # no wait: key repeats must stay cheap

    def release(self, cid: int) -> None:
        if self.lock.is_owner(cid):
            self.runner.teleop_release()

    def stop(self, cid: int) -> None:
        """The big STOP works for the client in control; anyone else is told to take it."""
        self.lock.check(cid)
        self._wait(self.runner.teleop_stop())

    def set_teleop_limits(self, cid: int, max_v=None, max_w=None) -> tuple:
        self.lock.check(cid)
        v = None if max_v is None else _num(max_v, "max speed", 0.0, 0.5)
        w = None if max_w is None else _num(max_w, "max turn rate", 0.0, 1.0)
        self._wait(self.runner.teleop_limits(v, w))
        return v, w

    def set_follower(self, cid: int, mode: str | None = None, relative=None) -> None:
        self.lock.check(cid)
        rel = None
        if relative is not None:
            vals = list(relative)
            if len(vals) != 3:
                raise UserError("relative twist: need 3 numbers")
            rel = (_num(vals[0], "v_fx", -0.5, 0.5), _num(vals[1], "v_fy", -0.5, 0.5),
                   _num(vals[2], "w_f", -1.0, 1.0))
        self._wait(self.runner.teleop_follower(mode, rel))

    # ------------------------------------------------------------------ mouse spring
    def push_start(self, cid: int, body: str, point) -> None:
        self.lock.check(cid)
        self.runner.push_start(body, [_num(v, "point", -1e3, 1e3) for v in point])

    def push_move(self, cid: int, target) -> None:
        if self.lock.is_owner(cid):
            t = [_num(v, "target", -1e3, 1e3) for v in target]
            t[2] = max(t[2], 0.0)
            self.runner.push_move(t)

    def push_end(self, cid: int) -> None:
        if self.lock.is_owner(cid):
            self.runner.push_end()

    # ------------------------------------------------------------------ paths
    def list_paths(self) -> list[str]:
        try:
            return sorted(p.name for p in self.paths_dir.glob("*.csv") if p.is_file())
        except OSError:
            return []

    def load_path(self, cid: int, name: str) -> Path:
        self.lock.check(cid)
        name = str(name)
        if name not in self.list_paths():  # only files listed in paths/, no traversal
            raise UserError(f"{name}: no such path in {self.paths_dir}/")
        try:
            path = Path.from_file(self.paths_dir / name)
        except PathError as exc:
            raise UserError(str(exc)) from None
        self._wait(self.runner.set_path(path))
        return path

    def upload_path(self, cid: int, filename: str, content: bytes) -> Path:
        self.lock.check(cid)
        name = FsPath(str(filename or "upload.csv")).name[:80] or "upload.csv"
        if not isinstance(content, bytes | bytearray):
            raise UserError(f"{name}: not a file")
        if len(content) > MAX_PATH_BYTES:
            raise UserError(f"{name}: file is too large ({len(content)} bytes, "
                            f"limit {MAX_PATH_BYTES})")
        try:
            text = bytes(content).decode("utf-8-sig")
        except UnicodeDecodeError:
            raise UserError(f"{name}: not a UTF-8 text file") from None
        try:
            path = Path(parse_path_text(text, name), name)
        except PathError as exc:
            raise UserError(str(exc)) from None
        self._wait(self.runner.set_path(path))
        return path

    def place_at_start(self, cid: int) -> None:
        self.lock.check(cid)
        self._wait(self.runner.place_at_start())

    def save_path(self, cid: int, name: str) -> FsPath:
        self.lock.check(cid)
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
    def draw_start(self, cid: int) -> None:
        self.lock.check(cid)
        self.place_bump_armed = None
        self.drawer.start(cid)

    def draw_click(self, cid: int, origin, direction) -> tuple[float, float]:
        self.lock.check(cid)
        if not self.drawer.active or self.drawer.owner != cid:
            raise UserError("drawing: press Draw first")
        try:
            return self.drawer.add_ray(origin, direction)
        except PathError as exc:
            raise UserError(str(exc)) from None

    def draw_undo(self, cid: int) -> None:
        self.lock.check(cid)
        self.drawer.undo()

    def draw_clear(self, cid: int) -> None:
        self.lock.check(cid)
        self.drawer.clear()

    def draw_cancel(self, cid: int) -> None:
        self.lock.check(cid)
        self.drawer.cancel()

    def draw_finish(self, cid: int, spacing_label: str = "dense (0.005 m)") -> Path:
        self.lock.check(cid)
        if not self.drawer.active:
            raise UserError("drawing: press Draw first")
        spacing = SPACINGS.get(spacing_label)
        if spacing is None:
            raise UserError(f"spacing: expected one of {', '.join(SPACINGS)}")
        try:
            path = self.drawer.finish(spacing, "drawn path")
        except (PathError, ValueError) as exc:
            raise UserError(str(exc)) from None
        self._wait(self.runner.set_path(path))
        return path

    # ------------------------------------------------------------------ disturbances
    def set_bump_height(self, cid: int, height_cm) -> float:
        self.lock.check(cid)
        self.bump_height = _num(height_cm, "bump height", 1.0, 5.0) / 100.0
        return self.bump_height

    def bump_ahead(self, cid: int, distance: float = 1.5) -> int:
        self.lock.check(cid)
        return self._wait(self.runner.add_bump_ahead(distance, self.bump_height))

    def arm_bump_click(self, cid: int) -> None:
        self.lock.check(cid)
        if self.drawer.active:
            raise UserError("finish or cancel the drawing first")
        self.place_bump_armed = cid

    def bump_click(self, cid: int, origin, direction) -> int:
        self.lock.check(cid)
        from app.ui.drawing import ground_point

        if self.place_bump_armed != cid:
            raise UserError("press 'Bump at click' first")
        p = ground_point(origin, direction)
        if p is None:
            raise UserError("bump: that click does not hit the ground near the scene")
        self.place_bump_armed = None
        return self._wait(self.runner.add_bump(p[0], p[1], None, self.bump_height))

    def remove_bump(self, cid: int, bump_id) -> None:
        self.lock.check(cid)
        try:
            i = int(bump_id)
        except (TypeError, ValueError):
            raise UserError(f"no bump {bump_id!r}") from None
        self._wait(self.runner.remove_bump(i))

    def clear_bumps(self, cid: int) -> None:
        self.lock.check(cid)
        self._wait(self.runner.clear_bumps())

    def set_ground_friction(self, cid: int, mu) -> float:
        self.lock.check(cid)
        v = _num(mu, "ground friction", 0.05, 2.0)
        self._wait(self.runner.set_ground_friction(v))
        return v

    def set_payload_friction(self, cid: int, mu) -> float:
        self.lock.check(cid)
        v = _num(mu, "payload friction", 0.05, 2.0)
        self._wait(self.runner.set_payload_friction(v))
        return v

    def set_payload(self, cid: int, name: str, size=None, mass=None) -> None:
        self.lock.check(cid)
        if name in ("S1", "S2"):
            self._wait(self.runner.set_payload(name))
            return
        if name != "custom":
            raise UserError(f"payload: expected S1, S2 or custom, got {name!r}")
        vals = list(size if size is not None else ())
        if len(vals) != 3:
            raise UserError("payload size: need 3 numbers (x, y, z)")
        sz = (_num(vals[0], "payload length", 0.1, 3.0), _num(vals[1], "payload width", 0.02, 1.0),
              _num(vals[2], "payload height", 0.01, 0.5))
        m = _num(mass, "payload mass", 0.1, 20.0)
        self._wait(self.runner.set_payload(None, size=sz, mass=m))

    def set_leg_height(self, cid: int, height, robot: str = "both") -> None:
        self.lock.check(cid)
        if robot not in ("ego", "follower", "both"):
            raise UserError(f"robot: expected ego, follower or both, got {robot!r}")
        h = height if height in ("max", "mid") else _num(height, "leg height", 0.14, 0.27)
        self._wait(self.runner.set_leg_height(h, robot))

    def set_noise(self, cid: int, on: bool) -> None:
        self.lock.check(cid)
        self._wait(self.runner.set_noise(bool(on)))


def bumps_for_dropdown(bumps) -> list[str]:
    return [f"{i}: {100 * h:.1f} cm at ({x:.2f}, {y:.2f})" for i, x, y, _, h, _ in bumps]


def bump_id_from_label(label: str) -> int:
    try:
        return int(str(label).split(":", 1)[0])
    except ValueError:
        raise UserError(f"no bump {label!r}") from None


__all__ = ["Actions", "UserError", "bumps_for_dropdown", "bump_id_from_label", "np"]
