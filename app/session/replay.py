"""Replay a recorded session: frames by index or time, for the browser's timeline.

::

    replay = Replay.load("runs/demo.session.jsonl")
    replay.duration                  # s
    len(replay)                      # frames (one per 50 Hz sample)
    f = replay.frame_at(12.3)        # the frame shown at t = 12.3 s (scrubbing)
    f.qpos                           # MuJoCo's qpos: the scene draws it via mj_kinematics
    f.ego, f.follower, f.payload     # (x, y, z, roll, pitch, yaw)
    replay.scene_at(12.3)            # path points, bumps, payload size, frictions then
    replay.events_between(12.0, 12.3)

The replay never steps physics: a frame's ``qpos`` (recorded since format version 2) goes
through ``mj_kinematics`` in the same scene code that draws the live simulation, so it draws
exactly what was simulated. Files without recorded qpos (version 1, the ROS bridge's) or
recorded with a model of another layout get one built from the recorded poses and leg
heights (wheels unturned). ``scene_at``
rebuilds what the scene looked like at a time from the header and the recorded events
(paths, bumps, payload size and frictions), so a panel can redraw the path and bumps when
the user scrubs.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import lru_cache

import mujoco
import numpy as np

from app.model import dimensions as D
from app.model.scene import build_model, kinematic_hash
from app.session.format import Event, Session, load_session
from app.sim.layout import QposLayout


@lru_cache(maxsize=1)
def _model() -> tuple[mujoco.MjModel, str]:
    """The scene's model (its qpos layout and rest pose are the same for every payload) and
    its :func:`~app.model.scene.kinematic_hash`."""
    model = build_model()
    return model, kinematic_hash(model)


@dataclass(frozen=True)
class Frame:
    index: int
    t: float
    ego: np.ndarray  # (6,) x, y, z, roll, pitch, yaw
    follower: np.ndarray
    payload: np.ndarray
    action: np.ndarray  # (5,)
    cmd_ego: np.ndarray  # (2,) v, w as commanded
    cmd_follower: np.ndarray
    paper_cte: float
    paper_he: float
    geo_cte: float
    geo_he: float
    progress: float
    leg: np.ndarray  # (2,) leg height targets
    dropped: bool
    qpos: np.ndarray  # MuJoCo's qpos of the scene model


class Replay:
    """A loaded session with random access by frame index or time."""

    def __init__(self, session: Session):
        self.session = session
        self.times = session.t
        self._paths = session.paths()
        self._events = sorted(session.events, key=lambda e: (e.t, e.index))
        self._event_t = np.array([e.t for e in self._events])
        self._recorded_qpos = self._check_model()

    def _check_model(self) -> bool:
        """Whether the recorded qpos can be drawn with this app's model (a warning if not,
        or if the model changed since)."""
        s = self.session
        if s.qpos is None:
            return False
        model, digest = _model()
        recorded = s.header.get("model") or {}
        if s.qpos.shape[1] != model.nq:
            s.warnings.append(f"{s.file}: recorded with a model of {s.qpos.shape[1]} qpos "
                              f"(this one has {model.nq}); drawn from the recorded poses")
            return False
        if recorded.get("sha256") not in (None, digest):
            s.warnings.append(f"{s.file}: recorded with another version of the robot model; "
                              f"drawn with this one")
        return True

    @classmethod
    def load(cls, file: str | os.PathLike, limit: int | None = None) -> Replay:
        """Load a session file (a truncated last line is skipped, see ``warnings``), of at
        most ``limit`` bytes (default: the `export` limit)."""
        return cls(load_session(file) if limit is None else load_session(file, limit))

    # --------------------------------------------------------------------------- basics
    def __len__(self) -> int:
        return len(self.session)

    @property
    def duration(self) -> float:
        """Time of the last frame (the first is at 0.02 s)."""
        return self.session.duration

    @property
    def start(self) -> float:
        return float(self.times[0]) if len(self) else 0.0

    @property
    def rate_hz(self) -> float:
        return self.session.rate_hz

    @property
    def warnings(self) -> list[str]:
        return self.session.warnings

    @property
    def header(self) -> dict:
        return self.session.header

    @property
    def events(self) -> list[Event]:
        return list(self._events)

    # --------------------------------------------------------------------------- frames
    def frame(self, index: int) -> Frame:
        """Frame ``index`` (negative counts from the end, like a list)."""
        n = len(self)
        if n == 0:
            raise IndexError("the session has no frames")
        if index < 0:
            index += n
        if not 0 <= index < n:
            raise IndexError(f"frame {index} out of range (0..{n - 1})")
        s = self.session
        e = s.errors[index]
        return Frame(index=index, t=float(s.t[index]), ego=s.ego[index], follower=s.follower[index],
                     payload=s.payload[index], action=s.action[index], cmd_ego=s.cmd_ego[index],
                     cmd_follower=s.cmd_follower[index], paper_cte=float(e[0]),
                     paper_he=float(e[1]), geo_cte=float(e[2]), geo_he=float(e[3]),
                     progress=float(s.progress[index]), leg=s.leg[index],
                     dropped=bool(s.dropped[index]), qpos=self.qpos(index))

    def qpos(self, index: int) -> np.ndarray:
        """MuJoCo's qpos at frame ``index``: as recorded, or built from the recorded poses
        and legs when the file has none."""
        s = self.session
        if self._recorded_qpos and np.isfinite(s.qpos[index]).all():
            return s.qpos[index]
        m, _ = _model()
        legs = [float(v) if math.isfinite(v) else D.LEG_MAX for v in s.leg[index]]
        return QposLayout.of(m).qpos_from_poses(m.qpos0, s.ego[index], s.follower[index],
                                                s.payload[index], legs)

    def index_at(self, t: float) -> int:
        """The last frame at or before ``t`` (clamped to the first and last frames)."""
        n = len(self)
        if n == 0:
            raise IndexError("the session has no frames")
        if not math.isfinite(t):
            raise ValueError(f"t: must be finite, got {t!r}")
        i = int(np.searchsorted(self.times, t + 1e-9, side="right")) - 1
        return min(max(i, 0), n - 1)

    def frame_at(self, t: float) -> Frame:
        return self.frame(self.index_at(t))

    def frames(self, start: float = 0.0, end: float | None = None, step: int = 1):
        """Frames from ``start`` to ``end`` (s), every ``step``-th."""
        if len(self) == 0:
            return
        lo = self.index_at(start)
        hi = len(self) - 1 if end is None else self.index_at(end)
        for i in range(lo, hi + 1, max(1, int(step))):
            yield self.frame(i)

    def series(self, name: str) -> np.ndarray:
        """A whole column for plots: t, paper_cte, paper_he, geo_cte, geo_he, progress, or
        any :class:`~app.session.format.Session` array (ego, action, cmd_ego, ...)."""
        cols = {"paper_cte": 0, "paper_he": 1, "geo_cte": 2, "geo_he": 3}
        if name in cols:
            return self.session.errors[:, cols[name]]
        value = getattr(self.session, name, None)
        if not isinstance(value, np.ndarray):
            raise KeyError(f"no series {name!r}")
        return value

    # --------------------------------------------------------------------------- scene
    def path_at(self, t: float) -> np.ndarray | None:
        """Path points (N, 2) in effect at ``t`` (None if the recording has no path)."""
        current = None
        for pt, _, points, _ in self._paths:
            if pt <= t + 1e-9 or current is None:
                current = points
        return current

    def events_between(self, t0: float, t1: float) -> list[Event]:
        """Events with t0 < t <= t1 (what to flash while playing from t0 to t1)."""
        lo = int(np.searchsorted(self._event_t, t0, side="right"))
        hi = int(np.searchsorted(self._event_t, t1, side="right"))
        return self._events[lo:hi]

    def scene_at(self, t: float) -> dict:
        """The scene at ``t``: path points, bumps, payload size/mass, frictions, controller.

        Built from the header and then every event up to ``t`` in order: ``path``,
        ``bumps`` (a full list), ``config`` (changed fields) and ``mode``."""
        h = self.session.header
        config = dict(h.get("config") or {})
        bumps = list(h.get("bumps") or [])
        controller = h.get("controller", "")
        for ev in self._events:
            if ev.t > t + 1e-9:
                break
            if ev.kind == "bumps" and isinstance(ev.data.get("bumps"), list):
                bumps = list(ev.data["bumps"])
            elif ev.kind == "config" and isinstance(ev.data.get("changed"), dict):
                config.update(ev.data["changed"])
            elif ev.kind == "reset" and isinstance(ev.data.get("config"), dict):
                config = dict(ev.data["config"])
            elif ev.kind == "mode" and ev.data.get("controller"):
                controller = ev.data["controller"]
        path = self.path_at(t)
        size, mass = config.get("payload_size"), config.get("payload_mass")
        if size is None or mass is None:
            try:
                from app.model.scene import payload_spec

                spec = payload_spec(str(config.get("payload", "S1")))
                size = spec.size if size is None else size
                mass = spec.mass if mass is None else mass
            except ValueError:
                pass
        return {"t": t, "path": path, "bumps": bumps, "config": config,
                "payload_size": list(size) if size is not None else None,
                "payload_mass": mass,
                "payload_friction": config.get("payload_friction"),
                "ground_friction": config.get("ground_friction"),
                "controller": controller}
