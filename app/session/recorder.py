"""The session recorder: every control step at 50 Hz, written to disk as it goes.

Usage (``eval --record``, the browser, the ROS bridge)::

    recorder = Recorder("runs/demo.session.jsonl")
    recorder.attach(episode)      # writes the header, listens to steps and events
    ...                           # run the episode; the UI may call episode.event(...)
    summary = recorder.close()    # footer line, fsync, releases the file

The physics thread only copies a few numbers per step into a bounded queue (about 20 us);
a writer thread turns them into JSON lines and appends them with ``os.write``: at least every
``flush_interval`` (0.25 s) of wall time or every 25 samples (0.5 s of sim time), whichever
comes first, and ``fsync``s at least every 0.5 s. A crash (even SIGKILL) loses at most the
last half second. If the disk stalls, at most ``max_pending`` samples (60 s) wait in memory;
beyond that samples are dropped and counted (a ``recording_gap`` event says how many).

Events come from :meth:`Episode.event` (mode, path, reset and whatever the UI sends) and from
the recorder's own watch of the world after every step: ``config`` (frictions, payload size
and mass, heights: the changed fields), ``bumps`` (the full list after a change) and
``dropped`` (the payload fell), so a recording is complete even if the UI forgets an event.
"""

from __future__ import annotations

import collections
import math
import os
import socket
import stat
import threading
import time
from dataclasses import asdict, is_dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from app.geometry import follower_command
from app.model.scene import kinematic_hash
from app.session.format import (
    FORMAT,
    QPOS_DESCRIPTION,
    QPOS_KEY,
    SAMPLE_FIELDS,
    VERSION,
    SessionBusy,
    dumps,
    lock_for_recording,
)

QPOS_DIGITS = 8  # decimals of the recorded qpos (a replay draws it to 1e-8)
WAKE_SAMPLES = 25  # wake the writer after this many samples (0.5 s of sim time)
FSYNC_INTERVAL = 0.5  # s of wall time
MAX_PENDING_EVENTS = 10_000


class RecorderError(OSError):
    """The session file cannot be created or written (one line, names the file)."""


def _num(v: float, digits: int = 6) -> str:
    """A JSON number rounded to ``digits`` decimals (null if not finite)."""
    v = float(v)
    return repr(round(v, digits)) if math.isfinite(v) else "null"


def _vec(values, digits: int = 6) -> str:
    return "[" + ",".join([_num(v, digits) for v in values]) + "]"


def _config_dict(config) -> dict:
    if config is None:
        return {}
    if is_dataclass(config):
        return asdict(config)
    return dict(config)


def _bumps(world) -> list[dict]:
    return [{"id": i, **asdict(b)} for i, b in sorted(world.bumps.items())]


def _model(world) -> dict:
    """The header's ``model``: what a replay needs to draw the recorded qpos."""
    spec = world.config.payload_spec()
    return {"nq": int(world.model.nq), "sha256": kinematic_hash(world.model),
            "build": {"payload": asdict(spec), "spacing": world.config.spacing}}


class Recorder:
    """Writes one session file. Use as an episode listener via :meth:`attach`, or feed it
    with :meth:`begin`, :meth:`record` and :meth:`event` (the ROS bridge does)."""

    def __init__(self, file: str | os.PathLike, *, source: str = "app",
                 flush_interval: float = 0.25, max_pending: int = 3000):
        self.file = Path(file)
        self.source = source
        self.flush_interval = float(flush_interval)
        self.max_pending = int(max_pending)
        parent = self.file.parent
        if not parent.is_dir():
            raise RecorderError(f"{self.file}: cannot record, folder {parent} does not exist")
        if self.file.is_dir():
            raise RecorderError(f"{self.file}: cannot record, it is a folder")
        try:  # non-blocking: a FIFO without a reader fails here instead of hanging
            fd = os.open(self.file, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_NONBLOCK,
                         0o644)
        except OSError as exc:
            raise RecorderError(f"{self.file}: cannot record ({exc.strerror or exc})") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):  # a device, a FIFO: never written to
            os.close(fd)
            raise RecorderError(f"{self.file}: cannot record, not a regular file")
        os.set_blocking(fd, True)
        try:
            lock_for_recording(fd, self.file)
            os.ftruncate(fd, 0)
        except SessionBusy:
            os.close(fd)
            raise
        except OSError as exc:
            os.close(fd)
            raise RecorderError(f"{self.file}: cannot record ({exc.strerror or exc})") from None
        self._fd = fd
        self._lock = threading.Lock()
        self._pending: collections.deque = collections.deque()
        self._pending_samples = 0
        self._pending_events = 0
        self._wake = threading.Event()
        self._stopping = False
        self._active = True
        self._begun = False
        self.error: BaseException | None = None
        self.samples = 0  # samples accepted
        self.events = 0
        self.dropped_samples = 0
        self._unreported_gap = 0
        self.written_samples = 0
        self.last_t = 0.0
        self._offset = 0.0
        self._episode = None
        self._pre: tuple | None = None  # planar (x, y, yaw) of ego and follower before a step
        self._config = None
        self._bumps_seen: dict = {}
        self._dropped = False
        self._legs: tuple | None = None
        self._t_start = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="session-writer", daemon=True)
        self._thread.start()

    # ---------------------------------------------------------------------------- public
    @property
    def active(self) -> bool:
        return self._active

    @property
    def duration(self) -> float:
        """Recording time of the last sample (s)."""
        return self.last_t

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def begin(self, *, config=None, path=None, controller: str = "", bumps=None,
              leg=None, task=None, extra: dict | None = None, t0_unix: float | None = None
              ) -> None:
        """Write the header. ``path`` is an :class:`app.paths.TrackedPath` or (N, 2) points."""
        if self._begun:
            raise RuntimeError("Recorder.begin: the header is already written")
        self._begun = True
        points, source = None, ""
        if path is not None:
            points = np.asarray(getattr(path, "points", path), float).tolist()
            source = str(getattr(path, "source", ""))
        t0 = time.time() if t0_unix is None else float(t0_unix)
        head = {
            "k": "header", "format": FORMAT, "version": VERSION, "rate_hz": 50.0,
            "created": datetime.fromtimestamp(t0, UTC).isoformat(timespec="seconds"),
            "t0_unix": t0, "source": self.source, "host": socket.gethostname(),
            "controller": controller, "config": _config_dict(config),
            "task": _config_dict(task), "path": {"points": points, "source": source},
            "bumps": list(bumps or []), "leg": list(leg) if leg is not None else None,
            "fields": {**{k: d for k, (_, d) in SAMPLE_FIELDS.items()},
                       QPOS_KEY: QPOS_DESCRIPTION},
        }
        if extra:
            head.update(extra)
        self._push(("h", head), sample=False)

    def attach(self, episode) -> None:
        """Record ``episode`` from now on: header from its world, then every step/event."""
        w = episode.world
        s = w.state()
        self._episode = episode
        self._offset = -float(s.time)
        self._pre = ((s.ego[0], s.ego[1], s.ego[5]), (s.follower[0], s.follower[1],
                                                      s.follower[5]))
        self._config = w.config
        self._bumps_seen = dict(w.bumps)
        self._dropped = bool(s.dropped)
        self._legs = (w.firmware[0].leg_target, w.firmware[1].leg_target)
        self.begin(config=w.config, path=episode.path, controller=episode.controller.name,
                   bumps=_bumps(w), leg=list(self._legs), task=episode.task_config,
                   extra={"lowlevel": asdict(w.lowlevel_config), "model": _model(w),
                          "initial": {"ego": s.ego.tolist(), "follower": s.follower.tolist(),
                                      "payload": s.payload.tolist()}})
        episode.add_listener(self)

    def detach(self) -> None:
        if self._episode is not None:
            self._episode.remove_listener(self)
            self._episode = None

    def record(self, *, t: float, action, cmd_ego, cmd_follower, ego, follower, payload,
               errors, exec_ego=None, exec_follower=None, lateral: float = 0.0,
               sim_t: float | None = None, wall: float | None = None, nearest: int = -1,
               progress: float = math.nan, obs=None, leg=(math.nan, math.nan),
               dropped: bool = False) -> None:
        """One sample from values (the ROS bridge's loops). Poses are 6-vectors."""
        row = (self.samples, float(t), float(t if sim_t is None else sim_t),
               time.time() if wall is None else float(wall),
               [float(v) for v in action], [float(v) for v in cmd_ego],
               [float(v) for v in cmd_follower],
               [float(v) for v in (cmd_ego if exec_ego is None else exec_ego)],
               [float(v) for v in (cmd_follower if exec_follower is None else exec_follower)],
               float(lateral), [float(v) for v in ego], [float(v) for v in follower],
               [float(v) for v in payload], [float(v) for v in errors], int(nearest),
               float(progress), [math.nan] * 17 if obs is None else [float(v) for v in obs],
               [float(v) for v in leg], bool(dropped), None)
        self._push(("s", row), sample=True)

    def event(self, kind: str, **data) -> None:
        """Record an event at the current recording time."""
        self._push(("e", (self.samples, self.last_t, str(kind), data)), sample=False)

    # ------------------------------------------------------------ episode listener API
    def on_step(self, episode, step) -> None:
        if not self._active:
            return
        w = episode.world
        s = w.state()
        cmd = step.command.tolist()
        pre = self._pre
        e, f = s.ego.tolist(), s.follower.tolist()
        if pre is None:
            pre = ((e[0], e[1], e[5]), (f[0], f[1], f[5]))
        bvx, bw, _ = follower_command(episode.controller.follower_conversion, pre[0], pre[1],
                                      cmd[2:5])
        self._pre = ((e[0], e[1], e[5]), (f[0], f[1], f[5]))
        r = step.result
        info = step.info
        t = s.time + self._offset
        fw = w.firmware
        row = (self.samples, t, s.time, time.time(), cmd, [cmd[0], cmd[1]], [bvx, bw],
               list(info.ego_twist), list(info.follower_twist), info.dropped_lateral, e, f,
               s.payload.tolist(),
               [float(r.paper_cte[0]), float(r.paper_he[0]), float(r.geo_cte[0]),
                float(r.geo_he[0])], int(r.nearest[0]), float(r.progress[0]),
               r.obs[0].tolist(), [fw[0].leg_target, fw[1].leg_target], s.dropped,
               s.qpos.tolist())
        self._push(("s", row), sample=True)
        self._watch(w, s)

    def on_event(self, episode, kind: str, data: dict) -> None:
        if not self._active:
            return
        w = episode.world
        if kind == "reset":
            s = w.state()
            self._offset = self.last_t - float(s.time)
            self._pre = ((s.ego[0], s.ego[1], s.ego[5]), (s.follower[0], s.follower[1],
                                                          s.follower[5]))
            self._dropped = False
            data = {**data, "config": _config_dict(w.config)}
        elif kind == "dropped" and self._dropped:
            return  # already recorded by the watch below
        elif kind == "mode" and "controller" not in data:
            data = {**data, "controller": episode.controller.name}
        self.event(kind, **data)
        if kind == "dropped":
            self._dropped = True
        self._watch(w, None)

    # ------------------------------------------------------------------------- close
    def close(self) -> dict:
        """Stop recording: write what is queued and the footer, fsync, release the file.
        Raises :class:`RecorderError` if writing failed at any point."""
        with self._lock:
            if not self._active and self._stopping:
                return self._summary()
            self._active = False
        self.detach()
        if not self._begun and self.error is None:
            self.begin(controller="", extra={"note": "closed before anything was recorded"})
        with self._lock:
            self._pending.append(("f", None))
            self._stopping = True
        self._wake.set()
        self._thread.join()
        try:
            os.close(self._fd)
        except OSError:
            pass
        if self.error is not None:
            raise RecorderError(f"{self.file}: recording failed ({self.error}); "
                                f"{self.written_samples} samples were saved") from None
        return self._summary()

    def _summary(self) -> dict:
        return {"file": str(self.file), "samples": self.written_samples,
                "events": self.events, "dropped_samples": self.dropped_samples,
                "duration_s": round(self.last_t, 3)}

    # ---------------------------------------------------------------------- internals
    def _push(self, item, sample: bool) -> None:
        with self._lock:
            if not self._active and item[0] != "h":
                return
            if self.error is not None:
                if sample:
                    self.dropped_samples += 1
                return
            if sample:
                if self._pending_samples >= self.max_pending:
                    self.dropped_samples += 1
                    self._unreported_gap += 1
                    self.samples += 1
                    self.last_t = item[1][1]
                    return
                self._pending_samples += 1
                self.samples += 1
                self.last_t = item[1][1]
                n = self._pending_samples
            else:
                if item[0] == "e":
                    if self._pending_events >= MAX_PENDING_EVENTS:
                        return
                    self._pending_events += 1
                    self.events += 1
                n = 0
            self._pending.append(item)
        if n == WAKE_SAMPLES:
            self._wake.set()

    def _watch(self, world, state) -> None:
        """Derived events: config changes, bump changes, the payload dropping."""
        cfg = world.config
        if cfg is not self._config:
            old = _config_dict(self._config)
            new = _config_dict(cfg)
            changed = {k: v for k, v in new.items() if old.get(k) != v}
            self._config = cfg
            if changed:
                self.event("config", changed=changed, source="recorder")
        if world.bumps != self._bumps_seen:
            self._bumps_seen = dict(world.bumps)
            self.event("bumps", bumps=_bumps(world), source="recorder")
        fw = world.firmware
        legs = (fw[0].leg_target, fw[1].leg_target)
        if legs != self._legs:
            self._legs = legs
            self.event("leg_target", ego=legs[0], follower=legs[1], source="recorder")
        if state is not None and state.dropped and not self._dropped:
            self._dropped = True
            self.event("dropped", payload_z=float(state.payload[2]), source="recorder")

    def _line(self, item) -> str:
        kind, v = item
        if kind == "s":
            (i, t, st, w, a, ce, cf, xe, xf, lat, e, f, p, err, n, pr, o, leg, d, q) = v
            qpos = "" if q is None else f',"{QPOS_KEY}":{_vec(q, QPOS_DIGITS)}'
            return (f'{{"k":"s","i":{i},"t":{_num(t)},"st":{_num(st)},"w":{_num(w, 3)},'
                    f'"a":{_vec(a)},"ce":{_vec(ce)},"cf":{_vec(cf)},"xe":{_vec(xe)},'
                    f'"xf":{_vec(xf)},"lat":{_num(lat)},"e":{_vec(e)},"f":{_vec(f)},'
                    f'"p":{_vec(p)},"err":{_vec(err)},"n":{int(n)},"pr":{_num(pr)},'
                    f'"o":{_vec(o)},"leg":{_vec(leg)},"d":{1 if d else 0}{qpos}}}')
        if kind == "e":
            i, t, ev_kind, data = v
            return dumps({"k": "e", "i": i, "t": round(t, 6), "kind": ev_kind, "data": data})
        if kind == "h":
            return dumps(v)
        return dumps({"k": "end", "samples": self.written_samples, "events": self.events,
                      "dropped_samples": self.dropped_samples, "t": round(self.last_t, 6),
                      "wall": round(time.time(), 3)})

    def _drain(self) -> list:
        with self._lock:
            items = list(self._pending)
            self._pending.clear()
            self._pending_samples = 0
            self._pending_events = 0
            gap = self._unreported_gap
            self._unreported_gap = 0
        if gap:
            # Written where the queue overflowed: after the samples that made it.
            gap_event = ("e", (self.samples, self.last_t, "recording_gap",
                               {"dropped_samples": gap}))
            at = next((k for k, it in enumerate(items) if it[0] == "f"), len(items))
            items.insert(at, gap_event)
        return items

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]

    def _run(self) -> None:
        last_sync = time.monotonic()
        dirty = False
        while True:
            self._wake.wait(self.flush_interval)
            self._wake.clear()
            stopping = self._stopping
            items = self._drain()
            if items and self.error is None:
                out = []
                samples = 0
                for item in items:
                    if item[0] == "s":
                        samples += 1
                    elif item[0] == "f":
                        self.written_samples += samples
                        samples = 0
                    out.append(self._line(item))
                try:
                    self._write(("\n".join(out) + "\n").encode())
                    self.written_samples += samples
                    dirty = True
                except (OSError, ValueError) as exc:
                    self.error = exc
            now = time.monotonic()
            if dirty and self.error is None and (stopping or now - last_sync >= FSYNC_INTERVAL):
                try:
                    os.fsync(self._fd)
                except OSError as exc:
                    self.error = exc
                last_sync = now
                dirty = False
            if stopping and not self._pending:
                return
