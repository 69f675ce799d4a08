"""Demo mode: the chosen controller loops the path (or cycles through ``paths/``) unattended.

:class:`DemoLoop` is a ticker of the physics runner (:attr:`SimRunner.tickers`): it runs on
the physics thread between control periods, on the runner's clock, so a test drives it with
simulated time. While it is on:

- a run that ended by itself (end of the path, a drop, an error, or "lost": off the path or
  the robots too far apart for :data:`LOST_SECONDS`, or no progress for
  :data:`STUCK_SECONDS`) is reset to the start after :data:`PAUSE_SECONDS` and played again,
  on the next file of ``paths/`` when cycling;
- a pause someone asked for is respected (the demo waits for Play);
- Manual stays Manual if the driver chose it (keys drive only then, see
  :meth:`DemoLoop.keys_allowed`); STOP or Idle ends the demo;
- with the policy asked for and still loading, the first lap waits for it; a policy that
  cannot load gives way to the baseline, and the caption says so.

:func:`caption` is the one-line description of what is shown (controller, path, payload,
height) that the kiosk view and the panel print.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from app.model import dimensions as D
from app.paths import PathError, TrackedPath
from app.paths.checks import prepare_user_path
from app.ui.commands import AUTONOMOUS

if TYPE_CHECKING:
    from app.ui.runner import SimRunner
    from app.ui.snapshot import Snapshot

PAUSE_SECONDS = 3.0  # s between the end of a lap and the next
LOST_SECONDS = 3.0  # s off the path (or out of formation) before the lap is given up
STUCK_SECONDS = 20.0  # s without 5 cm of progress before the lap is given up
MAX_ERRORS = 3  # errors in a row (no lap finished between) before the demo gives up
RESTART_KINDS = ("end", "drop", "lost", "error")
CONTROLLER_LABELS = {"policy": "PPO policy", "baseline": "Baseline (pure pursuit)",
                     "manual": "Manual", "idle": "Idle", "external": "External"}


@dataclass(frozen=True)
class DemoState:
    """What the demo is doing; replaced whole (the UI thread reads it without a lock)."""

    on: bool = False
    cycle: bool = False
    controller: str = "policy"  # asked for at the start of the demo
    phase: str = "off"  # off, waiting (for the policy), running, paused, restarting
    laps: int = 0  # runs that reached the end of the path
    restarts: int = 0  # runs that ended any other way (drop, lost, error)
    restart_at: float | None = None  # clock time of the next restart
    last_end: str = ""  # how the last run ended: end, drop, lost, error
    note: str = ""  # e.g. "policy unavailable: showing the baseline"


class PathCycle:
    """The next path file of a directory after the current one (sorted, wrapping)."""

    def __init__(self, paths_dir: str | Path, names: Callable[[], list[str]]):
        self.paths_dir = Path(paths_dir)
        self.names = names  # the files a client may pick (Actions.list_paths)

    def after(self, current: TrackedPath) -> TrackedPath | None:
        names = self.names()
        if not names:
            return None
        here = Path(str(current.source)).name
        start = names.index(here) + 1 if here in names else 0
        for k in range(len(names)):
            name = names[(start + k) % len(names)]
            try:
                path = TrackedPath(TrackedPath.from_file(self.paths_dir / name).points, name)
                return prepare_user_path(path)[0]
            except (PathError, OSError, ValueError):
                continue  # a bad file in paths/ is skipped, not shown
        return None


class DemoLoop:
    """See the module docstring. ``set`` is thread-safe; the rest runs on the physics
    thread."""

    def __init__(self, runner: SimRunner, paths: PathCycle | None = None,
                 pause_s: float = PAUSE_SECONDS):
        self.runner = runner
        self.paths = paths
        self.pause_s = pause_s
        self.state = DemoState()
        self._errors = 0
        self._lost_since: float | None = None
        self._progress = (0.0, 0.0)  # (best progress, clock time it was reached)
        runner.tickers.append(self.tick)

    @property
    def on(self) -> bool:
        return self.state.on

    def keys_allowed(self, mode: str) -> bool:
        """Whether a key press may drive (and switch to Manual): always outside the demo;
        in the demo only once the driver chose Manual on purpose."""
        return not self.state.on or mode == "manual"

    def set(self, on: bool | None = None, cycle: bool | None = None,
            controller: str | None = None) -> Future:
        """Turn the demo on or off, cycling through ``paths/`` or not, with ``controller``
        (policy or baseline; the current autonomous mode by default)."""
        if controller is not None and controller not in AUTONOMOUS:
            raise ValueError(f"demo controller: expected policy or baseline, got "
                             f"{controller!r}")
        return self.runner.submit(lambda r: self._set(r, on, cycle, controller))

    # ------------------------------------------------------------------ physics thread
    def _set(self, r: SimRunner, on, cycle, controller) -> None:
        st = self.state
        if cycle is not None:
            st = replace(st, cycle=bool(cycle))
        if on is False:
            self.state = replace(st, on=False, phase="off", restart_at=None, note="")
            return
        if on and not st.on:
            wanted = controller or (r.status.mode if r.status.mode in AUTONOMOUS
                                    else "policy")
            st = replace(st, on=True, controller=wanted, phase="waiting", laps=0,
                         restarts=0, restart_at=None, last_end="", note="")
            self._errors = 0
            self.state = st
            self._start(r, r.clock())
            return
        self.state = st

    def _choose_controller(self, r: SimRunner) -> bool:
        """Put the asked-for controller in charge; False while the policy still loads."""
        st = self.state
        if r.status.mode == "manual":
            return True  # chosen on purpose: the demo resets, the driver drives
        wanted = st.controller
        if wanted == "policy" and "policy" not in r.controllers:
            if (r.status.policy_error or "").startswith("loading"):
                return False
            self.state = replace(st, controller="baseline",
                                 note=f"policy unavailable ({r.status.policy_error}): "
                                      "showing the baseline")
            wanted = "baseline"
        r.switch_mode(wanted)
        return True

    def _start(self, r: SimRunner, now: float) -> None:
        """Play from where the pair is (or from the start, after an ended run)."""
        if not self._choose_controller(r):
            self.state = replace(self.state, phase="waiting")
            return
        if r.world.state().dropped or r.pause_kind in RESTART_KINDS:
            r.reset_to_start()
        if not r.status.running:
            r.play()  # on the physics thread: runs now
        self._watch_reset(now)
        self.state = replace(self.state, phase="running", restart_at=None)

    def _restart(self, r: SimRunner, now: float) -> None:
        path = None
        if self.state.cycle and self.paths is not None:
            path = self.paths.after(r.episode.path)
        r.pause_kind = "user"  # the old end is dealt with
        if path is not None:
            r.set_path(path)  # on the physics thread: runs now (resets, clears the bumps)
        else:
            r.reset_to_start()
        self._start(r, now)

    def _watch_reset(self, now: float) -> None:
        self._lost_since = None
        self._progress = (0.0, now)

    def _watch(self, r: SimRunner, now: float) -> None:
        """Give a running autonomous lap up once it is lost or stuck."""
        last = r.episode.last
        if bool(last.off_path[0]) or bool(last.bad_distance[0]):
            self._lost_since = now if self._lost_since is None else self._lost_since
        else:
            self._lost_since = None
        progress = float(last.progress[0])
        if progress > self._progress[0] + 0.05:
            self._progress = (progress, now)
        t = r.world.time
        if self._lost_since is not None and now - self._lost_since >= LOST_SECONDS:
            r.pause_now(f"Demo: lost the path at t={t:.1f} s", kind="lost")
        elif now - self._progress[1] >= STUCK_SECONDS:
            r.pause_now(f"Demo: no progress for {STUCK_SECONDS:.0f} s at t={t:.1f} s",
                        kind="lost")

    def tick(self, r: SimRunner, now: float) -> None:
        st = self.state
        if not st.on:
            return
        mode = r.status.mode
        if mode == "idle":  # STOP (or Idle) ends the demo
            self.state = replace(st, on=False, phase="off", restart_at=None,
                                 note="stopped (STOP or Idle)")
            return
        if st.phase == "waiting":
            self._start(r, now)
            return
        if r.status.running:
            if mode in AUTONOMOUS:
                self._watch(r, now)
            if st.phase != "running":
                self.state = replace(st, phase="running", restart_at=None)
            return
        kind = r.pause_kind
        if kind not in RESTART_KINDS:
            if st.phase != "paused":
                self.state = replace(st, phase="paused", restart_at=None)
            return
        if st.phase != "restarting":  # the run just ended: count it, restart soon
            self._errors = self._errors + 1 if kind == "error" else 0
            st = replace(st, phase="restarting", last_end=kind,
                         laps=st.laps + (kind == "end"),
                         restarts=st.restarts + (kind != "end"),
                         restart_at=(r.paused_at or now) + self.pause_s)
            if self._errors >= MAX_ERRORS:
                st = replace(st, on=False, phase="off", restart_at=None,
                             note=f"stopped after {MAX_ERRORS} errors in a row")
            self.state = st
        if st.on and st.restart_at is not None and now >= st.restart_at:
            self._restart(r, now)


# ---------------------------------------------------------------------- captions
def height_text(legs: tuple[float, float]) -> str:
    def one(h: float) -> str:
        for name, v in D.LEG_HEIGHTS.items():
            if abs(h - v) < 5e-4:
                return f"{name} {v:.2f} m"
        return f"{h:.2f} m"

    a, b = legs
    return one(a) if abs(a - b) < 5e-4 else f"ego {one(a)}, follower {one(b)}"


def caption(snap: Snapshot, payload: str, state: DemoState | None = None) -> str:
    """What is shown, in plain words (the caller escapes it for Markdown): controller,
    path, payload (``payload``: its shown name and mass), leg height, and the demo's lap."""
    path = Path(str(snap.path.source)).name or "drawn path"
    text = (f"{CONTROLLER_LABELS.get(snap.mode, snap.mode)} · path {path} "
            f"({snap.path.length:.1f} m) · payload {payload} · height "
            f"{height_text(snap.leg_targets)}")
    if state is not None and state.on:
        text += f" · lap {state.laps + state.restarts + 1}"
    return text


__all__ = ["DemoLoop", "DemoState", "PathCycle", "caption", "height_text", "PAUSE_SECONDS"]
