"""The session file: JSON lines, append-only, crash-safe (``.session.jsonl``).

Line 1 is the header, then one line per 50 Hz sample and one per event, in the order they
happened, and a footer line when the recording was closed cleanly::

    {"k":"header","format":"diablo-pair-session","version":2,"rate_hz":50, "t0_unix":...,
     "config":{SimConfig}, "model":{"nq":29,"sha256":...,"build":{...}},
     "path":{"points":[[x,y],...],"source":...}, "controller":..., "bumps":[...],
     "leg":[ego,follower], ...}
    {"k":"s","i":0,"t":0.02,"st":0.02,"w":1700000000.1,"a":[5],"ce":[v,w],"cf":[v,w],
     "xe":[v,w],"xf":[v,w],"lat":0.0,"e":[x,y,z,roll,pitch,yaw],"f":[6],"p":[6],
     "err":[paper_cte,paper_he,geo_cte,geo_he],"n":12,"pr":0.31,"o":[17],"leg":[2],"d":0,
     "q":[nq]}
    {"k":"e","i":57,"t":1.14,"kind":"mode","data":{"controller":"policy"}}
    {"k":"end","samples":3000,"events":4,"dropped_samples":0,"t":60.0,"wall":...}

``t`` is the recording's clock: it starts at 0 when recording starts, advances 0.02 s per
sample and carries on across resets (``st`` is the simulator's own clock). A crash leaves at
most a truncated last line; :func:`load_session` loads everything before it and warns.
Anything else that does not parse is an error naming the file and the line.

Version 2 added ``q``, MuJoCo's ``qpos`` of the scene model, and the header's ``model`` (its
``nq``, a hash of what places the drawn geoms and the build config), so a replay draws
exactly what was simulated. Version 1 files (no ``q``) still load; ``Session.qpos`` is then
None and the replay rebuilds qpos from the poses. Samples fed by value (the ROS bridge) have
no ``q`` either.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.limits import SESSION_MAX_BYTES

FORMAT = "diablo-pair-session"
VERSION = 2
SESSION_SUFFIX = ".session.jsonl"

# Sample keys -> (length, description). Length 0: a scalar.
SAMPLE_FIELDS: dict[str, tuple[int, str]] = {
    "i": (0, "sample index, from 0"),
    "t": (0, "recording time, s (starts at 0, +0.02 per sample, continues across resets)"),
    "st": (0, "simulator (or control loop) time, s"),
    "w": (0, "wall clock, UNIX s"),
    "a": (5, "raw action: v_e, w_e (ego body twist), v_fx, v_fy, w_f (follower relative to "
             "ego, ego frame)"),
    "ce": (2, "ego body twist as commanded (v m/s, w rad/s): what /cmd_vel carries"),
    "cf": (2, "follower body twist as commanded (its own frame): what /cmd_vel_follower "
              "carries"),
    "xe": (2, "ego twist the firmware executed after its acceleration ramp"),
    "xf": (2, "follower twist the firmware executed after its acceleration ramp"),
    "lat": (0, "follower lateral velocity the action asked for, which a differential drive "
               "cannot execute (m/s)"),
    "e": (6, "ego base pose x, y, z, roll, pitch, yaw (world, m and rad)"),
    "f": (6, "follower base pose x, y, z, roll, pitch, yaw"),
    "p": (6, "payload pose x, y, z, roll, pitch, yaw"),
    "err": (4, "paper_cte (m), paper_he (rad), geo_cte (signed m), geo_he (rad)"),
    "n": (0, "nearest waypoint index (paper metric)"),
    "pr": (0, "progress: arc length of the payload's projection on the path (m)"),
    "o": (17, "the policy's observation after this step (noiseless; see app/task.py)"),
    "leg": (2, "leg height targets ego, follower (m, hip to wheel)"),
    "d": (0, "1 if the payload is dropped"),
}
REQUIRED = ("t", "a", "ce", "cf", "e", "f", "p", "err")
QPOS_KEY = "q"  # MuJoCo's qpos, header["model"]["nq"] numbers (version 2)
QPOS_DESCRIPTION = "MuJoCo qpos of the scene model (header model.nq numbers; version 2)"
_VECTORS = {k: n for k, (n, _) in SAMPLE_FIELDS.items() if n}


class SessionError(ValueError):
    """A missing, corrupt or unusable session file: one line naming the file (and line)."""


class SessionBusy(SessionError):
    """The session is still being recorded."""


@dataclass
class Event:
    t: float
    index: int  # number of samples recorded before the event
    kind: str
    data: dict


@dataclass
class Session:
    """A loaded recording: per-sample arrays (N rows) and the events."""

    file: Path
    header: dict
    t: np.ndarray
    sim_t: np.ndarray
    wall: np.ndarray
    action: np.ndarray  # (N, 5)
    cmd_ego: np.ndarray  # (N, 2) v, w
    cmd_follower: np.ndarray
    exec_ego: np.ndarray
    exec_follower: np.ndarray
    lateral: np.ndarray
    ego: np.ndarray  # (N, 6) x, y, z, roll, pitch, yaw
    follower: np.ndarray
    payload: np.ndarray
    errors: np.ndarray  # (N, 4) paper_cte, paper_he, geo_cte, geo_he
    nearest: np.ndarray
    progress: np.ndarray
    obs: np.ndarray  # (N, 17)
    leg: np.ndarray  # (N, 2)
    dropped: np.ndarray  # (N,) bool
    qpos: np.ndarray | None = None  # (N, nq); None without recorded qpos (version 1)
    events: list[Event] = field(default_factory=list)
    footer: dict | None = None
    warnings: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def complete(self) -> bool:
        """True when the recording was closed cleanly (it has its footer line)."""
        return self.footer is not None

    @property
    def rate_hz(self) -> float:
        return float(self.header.get("rate_hz", 50.0))

    @property
    def t0_unix(self) -> float:
        """Wall-clock time of t = 0 (message stamps in exports are t0_unix + t)."""
        return float(self.header.get("t0_unix", 0.0))

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    def paths(self) -> list[tuple[float, int, np.ndarray, str]]:
        """Every path in effect during the recording: (t, sample index, points, source)."""
        p = self.header.get("path") or {}
        out = []
        if p.get("points"):
            out.append((0.0, 0, np.asarray(p["points"], float), str(p.get("source", ""))))
        for ev in self.events:
            if ev.kind == "path" and ev.data.get("points"):
                out.append((ev.t, ev.index, np.asarray(ev.data["points"], float),
                            str(ev.data.get("source", ""))))
        return out


def session_stem(file: str | os.PathLike) -> Path:
    """``dir/run.session.jsonl`` -> ``dir/run`` (the base for export file names)."""
    p = Path(file)
    name = p.name
    for suffix in (SESSION_SUFFIX, ".jsonl", ".json"):
        if name.endswith(suffix) and len(name) > len(suffix):
            return p.with_name(name[: -len(suffix)])
    return p.with_name(p.stem) if p.suffix else p


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if hasattr(value, "__dataclass_fields__"):
        from dataclasses import asdict

        return asdict(value)
    if isinstance(value, (set, tuple)):
        return list(value)
    return str(value)


def dumps(obj) -> str:
    """One compact JSON line (numpy values and dataclasses converted; NaN as null)."""
    return json.dumps(_finite(obj), separators=(",", ":"), default=_json_default,
                      allow_nan=False)


def _finite(obj):
    """NaN/inf -> None, recursively (strict JSON readers reject NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _short(text: str, n: int = 60) -> str:
    text = text.strip()
    return text if len(text) <= n else text[: n - 3] + "..."


def _vector(value, n: int, key: str, where: str) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise SessionError(f"{where}: field {key!r} must be a list of {n} numbers")
    try:
        return [math.nan if v is None else float(v) for v in value]
    except (TypeError, ValueError):
        raise SessionError(f"{where}: field {key!r} must be a list of {n} numbers") from None


def _scalar(value, key: str, where: str) -> float:
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SessionError(f"{where}: field {key!r} must be a number")
    return float(value)


def _read(path: Path, limit: int) -> tuple[list[bytes], bool]:
    """The file's lines (a regular file of at most ``limit`` bytes) and whether it ends
    with a newline."""
    from app.safefiles import FileRefused, read_limited

    if not path.exists() and not path.is_symlink():
        raise SessionError(f"{path}: no such session file")
    if path.is_dir():
        raise SessionError(f"{path}: is a folder, not a session file")
    try:
        raw = read_limited(path, limit)
    except FileRefused as exc:
        raise SessionError(str(exc)) from None
    if not raw.strip(b"\x00 \t\r\n"):
        raise SessionError(f"{path}: empty file, not a session recording")
    lines = raw.split(b"\n")
    ends_with_newline = raw.endswith(b"\n")
    if ends_with_newline:
        lines.pop()  # the empty piece after the final newline
    return lines, ends_with_newline


def _parse(data: bytes):
    """A line's JSON value, or the exception that says why it is not JSON."""
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        return ValueError("not UTF-8 text")
    except json.JSONDecodeError as exc:
        return exc


def _header(path: Path, lines: list[bytes], ends_with_newline: bool) -> dict:
    header = _parse(lines[0])
    if isinstance(header, Exception) or not isinstance(header, dict):
        if len(lines) == 1 and not ends_with_newline and lines[0].lstrip().startswith(b"{"):
            raise SessionError(f"{path} line 1: truncated header (the recording stopped "
                               f"before it started)")
        raise SessionError(f"{path} line 1: not a diablo-pair session (expected a JSON header "
                           f"line, found {_short(repr(lines[0][:60])[2:-1])!r})")
    if header.get("format") != FORMAT or header.get("k") != "header":
        raise SessionError(f"{path} line 1: not a diablo-pair session (format is "
                           f"{header.get('format')!r}, expected {FORMAT!r})")
    version = header.get("version")
    if not isinstance(version, int) or version < 1:
        raise SessionError(f"{path} line 1: bad format version {version!r}")
    if version > VERSION:
        raise SessionError(f"{path}: session format version {version} is newer than this app "
                           f"reads (version {VERSION}); update the app")
    return header


def _nq(header: dict) -> int:
    """Length of the samples' qpos (0: the file has none, as in version 1)."""
    nq = (header.get("model") or {}).get("nq", 0)
    return nq if isinstance(nq, int) and nq > 0 else 0


class _Columns:
    """Samples and events as they are read, line by line."""

    def __init__(self, nq: int):
        self.nq = nq
        self.cols: dict[str, list] = {k: [] for k in SAMPLE_FIELDS}
        self.qpos: list[list[float]] = []
        self.events: list[Event] = []

    def sample(self, obj: dict, where: str) -> None:
        for key in REQUIRED:
            if key not in obj:
                raise SessionError(f"{where}: sample without field {key!r}")
        for key, (n, _) in SAMPLE_FIELDS.items():
            v = obj.get(key)
            if n:
                self.cols[key].append(_vector(v, n, key, where) if v is not None
                                      else [math.nan] * n)
            else:
                self.cols[key].append(_scalar(v, key, where))
        if self.nq:
            v = obj.get(QPOS_KEY)
            self.qpos.append(_vector(v, self.nq, QPOS_KEY, where) if v is not None
                             else [math.nan] * self.nq)

    def event(self, obj: dict, where: str) -> None:
        ev_kind = obj.get("kind")
        if not isinstance(ev_kind, str):
            raise SessionError(f"{where}: event without a kind")
        ev_data = obj.get("data") or {}
        if not isinstance(ev_data, dict):
            raise SessionError(f"{where}: event data must be an object")
        self.events.append(Event(_scalar(obj.get("t", 0.0), "t", where),
                                 int(_scalar(obj.get("i", len(self.cols["t"])), "i", where)),
                                 ev_kind, ev_data))

    def arr(self, key: str) -> np.ndarray:
        n = SAMPLE_FIELDS[key][0]
        count = len(self.cols["t"])
        a = np.asarray(self.cols[key], dtype=float)
        return a.reshape(count, n) if n else a.reshape(count)


def _body(path: Path, lines: list[bytes], ends_with_newline: bool, cols: _Columns,
          warnings: list[str]) -> dict | None:
    """Read the lines after the header into ``cols``; returns the footer (None if absent)."""
    footer = None
    unknown: set[str] = set()
    last = len(lines)
    for lineno in range(2, last + 1):
        data = lines[lineno - 1]
        where = f"{path} line {lineno}"
        if not data.strip():
            continue
        obj = _parse(data)
        if isinstance(obj, Exception) or not isinstance(obj, dict):
            if lineno == last and (not ends_with_newline or not data.strip(b"\x00")
                                   or data.startswith(b"{")):
                warnings.append(f"{where}: incomplete last line ignored (the recording was "
                                f"interrupted)")
                break
            why = obj.msg if isinstance(obj, json.JSONDecodeError) else (
                str(obj) if isinstance(obj, Exception) else "not a JSON object")
            raise SessionError(f"{where}: corrupt line ({why})")
        if footer is not None:
            raise SessionError(f"{where}: data after the end-of-recording line")
        kind = obj.get("k")
        if kind == "s":
            cols.sample(obj, where)
        elif kind == "e":
            cols.event(obj, where)
        elif kind == "end":
            footer = obj
        elif kind == "header":
            raise SessionError(f"{where}: a second header (two recordings in one file?)")
        else:
            unknown.add(str(kind))
    if unknown:
        warnings.append(f"{path}: ignored lines of unknown kind {sorted(unknown)}")
    return footer


def load_session(file: str | os.PathLike, limit: int = SESSION_MAX_BYTES) -> Session:
    """Load a session file (a regular file of at most ``limit`` bytes). A truncated last
    line (a crash) is skipped with a warning in ``session.warnings``; any other damage
    raises :class:`SessionError`."""
    path = Path(file)
    lines, ends_with_newline = _read(path, limit)
    header = _header(path, lines, ends_with_newline)
    cols = _Columns(_nq(header))
    warnings: list[str] = []
    footer = _body(path, lines, ends_with_newline, cols, warnings)
    if footer is None and not warnings:
        warnings.append(f"{path}: no end-of-recording line (the recording is still running "
                        f"or was interrupted); loaded what was written")
    count = len(cols.cols["t"])
    idx = cols.arr("i")
    if np.isnan(idx).any():
        idx = np.arange(count, dtype=float)
    nearest = cols.arr("n")
    arr = cols.arr
    return Session(
        file=path, header=header, t=arr("t"), sim_t=arr("st"), wall=arr("w"),
        action=arr("a"), cmd_ego=arr("ce"), cmd_follower=arr("cf"), exec_ego=arr("xe"),
        exec_follower=arr("xf"), lateral=arr("lat"), ego=arr("e"), follower=arr("f"),
        payload=arr("p"), errors=arr("err"),
        nearest=np.where(np.isnan(nearest), -1, nearest).astype(np.int64),
        progress=arr("pr"), obs=arr("o"), leg=arr("leg"), dropped=arr("d") > 0.5,
        qpos=(np.asarray(cols.qpos, dtype=float).reshape(count, cols.nq) if cols.nq
              else None),
        events=cols.events, footer=footer, warnings=warnings)


# ------------------------------------------------------------------------- recording lock
try:
    import fcntl as _fcntl
except ImportError:  # pragma: no cover - not Linux/macOS
    _fcntl = None


def lock_for_recording(fd: int, path: Path) -> None:
    """Take the recorder's exclusive lock on an open session file (released by the kernel
    when the process dies, so a crash never leaves a stale lock)."""
    if _fcntl is None:
        return
    try:
        _fcntl.flock(fd, _fcntl.LOCK_EX | _fcntl.LOCK_NB)
    except BlockingIOError:
        raise SessionBusy(f"{path}: already being recorded by another recorder") from None


def is_being_recorded(file: str | os.PathLike) -> bool:
    """True while a :class:`~app.session.recorder.Recorder` (in any process) writes ``file``."""
    if _fcntl is None:
        return False
    try:
        fd = os.open(file, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO must not hang this
    except OSError:
        return False
    try:
        _fcntl.flock(fd, _fcntl.LOCK_SH | _fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # closing drops our shared lock too
    return False


def ensure_not_recording(file: str | os.PathLike) -> None:
    if is_being_recorded(file):
        raise SessionBusy(f"{file}: still being recorded; stop the recording first, then "
                          f"export (the recording is untouched)")
