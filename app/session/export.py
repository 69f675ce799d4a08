"""Export a session: ``python -m app export SESSION --to mcap|bag|csv [--out PATH]``.

- ``mcap``: ROS 2 messages (CDR) through ``mcap-ros2-support``; every topic of
  :mod:`app.session.topics`, including DDT's ``motion_msgs/msg/MotionCtrl`` commands.
- ``bag``: a ROS 1 bag (v2.0) with the same topics and messages, written with the pure-Python
  ``rosbags`` library; ROS's own ``rosbag`` reads it.
- ``csv``: the paper's logger layout, one row per 50 Hz sample, with a metadata JSON beside
  it (``RUN.csv`` + ``RUN.meta.json``); ``--split`` writes the paper's folder of headerless
  files instead (``ego_pose.csv``, ``follower_pose.csv``, ``box_pose.csv``, ``states.csv``,
  ``actions.csv``, ``errors.csv``, plus ``time.csv``, ``commands.csv``, ``metadata.json``).

Exports never touch the session file: they read it, write a temporary file beside the
output and rename it into place, so a failed export leaves neither a partial output nor a
damaged recording. A session that is still being recorded is refused.
"""

from __future__ import annotations

import csv
import io
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from app.cli import Parser
from app.limits import SESSION_MAX_BYTES
from app.safefiles import FileRefused, check_input, check_output
from app.session import topics as T
from app.session.format import (
    Session,
    SessionError,
    dumps,
    ensure_not_recording,
    load_session,
    session_stem,
)
from app.session.messages import ros1_msgdefs, ros2_msgdef, session_messages
from app.task import ACTION_NAMES, OBS_NAMES

FORMATS = ("mcap", "bag", "csv")
EXTENSIONS = {"mcap": ".mcap", "bag": ".bag", "csv": ".csv"}


class ExportError(OSError):
    """The export cannot be written (one line naming the output and the problem)."""


def default_output(session_file: str | os.PathLike, fmt: str, split: bool = False) -> Path:
    stem = session_stem(session_file)
    if fmt == "csv" and split:
        return stem.with_name(stem.name + "_csv")
    return stem.with_name(stem.name + EXTENSIONS[fmt])


def _check_output(out: Path, session_file: Path, force: bool = True,
                  folder: bool = False) -> None:
    """Refuse an output that is not (or will not be) a regular file (a folder for
    ``folder``), is the session itself, or exists without ``force``."""
    parent = out.parent
    if not parent.exists():
        raise ExportError(f"cannot write {out}: folder {parent} does not exist")
    if not parent.is_dir():
        raise ExportError(f"cannot write {out}: {parent} is not a folder")
    try:
        same = out.exists() and os.path.samefile(out, session_file)
    except OSError:
        same = False
    if same or out.resolve() == session_file.resolve():
        raise ExportError(f"cannot write {out}: it is the session file itself")
    if folder:
        if out.exists() and not (out.is_dir() and not out.is_symlink()):
            raise ExportError(f"cannot write {out}: exists and is not a folder")
        if out.exists() and not force:
            raise ExportError(f"cannot write {out}: exists already (--force writes into it)")
        return
    try:
        check_output(out, inputs=[session_file], force=force, what="")
    except FileRefused as exc:
        raise ExportError(f"cannot write {exc}") from None


class _Atomic:
    """A temporary file beside ``out``, renamed onto it on success, removed on failure."""

    def __init__(self, out: Path):
        self.out = out
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
        except OSError as exc:
            raise ExportError(f"cannot write {out}: folder {out.parent} is not writable "
                              f"({exc.strerror or exc})") from None
        os.close(fd)
        self.tmp = Path(tmp)

    def __enter__(self) -> Path:
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            try:
                if os.path.lexists(self.out) and not self.out.is_file():
                    raise OSError(f"{self.out} is not a regular file any more")
                os.chmod(self.tmp, 0o644)
                os.replace(self.tmp, self.out)
                return
            except OSError as err:
                self.tmp.unlink(missing_ok=True)
                raise ExportError(f"cannot write {self.out}: {err.strerror or err}") from None
        self.tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, ExportError):
            raise ExportError(f"cannot write {self.out}: {exc.strerror or exc}") from None


# --------------------------------------------------------------------------------- MCAP
def write_mcap(session: Session, out: Path) -> dict[str, int]:
    from mcap_ros2.writer import Writer

    counts: dict[str, int] = {}
    with open(out, "wb") as fh:
        writer = Writer(fh)
        schemas = {}
        for ros2_type in sorted({v[0] for v in T.TOPICS.values()}):
            schemas[ros2_type] = writer.register_msgdef(ros2_type, ros2_msgdef(ros2_type))
        writer.add_metadata("diablo_pair_session", {
            "source": str(session.file.name), "samples": str(len(session)),
            "complete": str(session.complete).lower(),
            "header": dumps({k: v for k, v in session.header.items() if k != "path"})})
        for topic, t_ns, msg in session_messages(session):
            seq = counts.get(topic, 0)
            writer.write_message(topic, schemas[T.TOPICS[topic][0]], msg, log_time=t_ns,
                                 publish_time=t_ns, sequence=seq)
            counts[topic] = seq + 1
        writer.finish()
    return counts


# ---------------------------------------------------------------------------- ROS 1 bag
def _ros1_typestore():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    types = {}
    for name, text in ros1_msgdefs().items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


def _to_obj(ts, typename: str, value):
    """A nested dict -> the typestore's message object (missing fields get zero values)."""
    from rosbags.typesys.base import Nodetype

    cls = ts.types[typename]
    _, fields = ts.fielddefs[typename]
    kwargs = {}
    for name, (kind, detail) in fields:
        v = value.get(name) if isinstance(value, dict) else None
        kwargs[name] = _field(ts, kind, detail, v, Nodetype)
    return cls(**kwargs)


_NUMPY = {"float32": np.float32, "float64": np.float64, "uint8": np.uint8, "int8": np.int8,
          "uint16": np.uint16, "int16": np.int16, "uint32": np.uint32, "int32": np.int32,
          "uint64": np.uint64, "int64": np.int64}


def _field(ts, kind, detail, v, Nodetype):
    if kind == Nodetype.BASE:
        typ = detail[0]
        if typ == "string":
            return "" if v is None else str(v)
        if typ == "bool":
            return bool(v)
        if typ.startswith("float"):
            return float(v or 0.0)
        return int(v or 0)
    if kind == Nodetype.NAME:
        return _to_obj(ts, detail, v or {})
    (sub_kind, sub_detail), _ = detail
    items = list(v or [])
    if sub_kind == Nodetype.BASE and sub_detail[0] in _NUMPY:
        return np.asarray(items, dtype=_NUMPY[sub_detail[0]])
    return [_field(ts, sub_kind, sub_detail, x, Nodetype) for x in items]


def _ros1_name(ros2_type: str) -> str:
    return ros2_type  # rosbags names ROS 1 types pkg/msg/Type too


def write_bag(session: Session, out: Path) -> dict[str, int]:
    try:
        from rosbags.rosbag1 import Writer
    except ImportError:
        raise ExportError("bag export needs the `rosbags` package: pip install rosbags") from None
    ts = _ros1_typestore()
    counts: dict[str, int] = {}
    out.unlink(missing_ok=True)  # rosbags refuses to overwrite; the file is our temp file
    with Writer(out) as writer:
        conns = {}
        for topic, (ros2_type, _, _) in T.TOPICS.items():
            conns[topic] = writer.add_connection(topic, _ros1_name(ros2_type), typestore=ts,
                                                 latching=1 if topic == T.PATH else None)
        for topic, t_ns, msg in session_messages(session):
            typ = T.TOPICS[topic][0]
            data = ts.serialize_ros1(_to_obj(ts, typ, msg), typ)
            writer.write(conns[topic], t_ns, data)
            counts[topic] = counts.get(topic, 0) + 1
    return counts


# ---------------------------------------------------------------------------------- CSV
CSV_GROUPS = {
    "ego_pose": ["x", "y", "z", "yaw"],
    "follower_pose": ["x", "y", "z", "yaw"],
    "box_pose": ["x", "y", "z", "yaw"],
    "states": list(OBS_NAMES),
    "actions": list(ACTION_NAMES),
    "errors": ["cte", "he"],
}
CSV_EXTRA = ["errors_geo_cte", "errors_geo_he", "cmd_ego_v", "cmd_ego_w", "cmd_follower_v",
             "cmd_follower_w", "ego_roll", "ego_pitch", "follower_roll", "follower_pitch",
             "box_roll", "box_pitch", "leg_ego", "leg_follower", "nearest_index", "progress",
             "dropped"]
COLUMN_DOC = {
    "t": "recording time, s (0.02 s per row)",
    "sim_t": "simulator time, s (restarts at 0 on a reset)",
    "ego_pose_*": "ego base position x, y, z (m) and yaw (rad), world frame",
    "follower_pose_*": "follower base position and yaw",
    "box_pose_*": "payload position and yaw",
    "states_*": "the policy's 17-vector observation after the step (order of app/task.py)",
    "actions_*": "the raw action: ego body twist v_e (m/s), w_e (rad/s); follower twist "
                 "relative to the ego v_fx, v_fy (m/s), w_f (rad/s)",
    "errors_cte": "cross-track error, paper metric (m, distance to the nearest waypoint)",
    "errors_he": "heading error, paper metric (rad, wrapped)",
    "errors_geo_cte": "signed distance to the path polyline (m, + left)",
    "errors_geo_he": "heading error against the polyline tangent (rad)",
    "cmd_ego_v, cmd_ego_w": "ego body twist as commanded (/cmd_vel)",
    "cmd_follower_v, cmd_follower_w": "follower body twist as commanded (/cmd_vel_follower)",
    "*_roll, *_pitch": "roll and pitch (rad)",
    "leg_ego, leg_follower": "leg height targets (m, hip to wheel)",
    "nearest_index": "nearest waypoint index (paper metric)",
    "progress": "arc length of the payload's projection on the path (m)",
    "dropped": "1 once the payload has fallen",
}


def csv_columns() -> list[str]:
    cols = ["t", "sim_t"]
    for group, names in CSV_GROUPS.items():
        cols += [f"{group}_{n}" for n in names]
    return cols + CSV_EXTRA


def csv_table(s: Session) -> np.ndarray:
    def pose4(p):
        return p[:, [0, 1, 2, 5]]

    return np.column_stack([
        s.t, s.sim_t, pose4(s.ego), pose4(s.follower), pose4(s.payload), s.obs, s.action,
        s.errors[:, :2], s.errors[:, 2:4], s.cmd_ego, s.cmd_follower, s.ego[:, 3:5],
        s.follower[:, 3:5], s.payload[:, 3:5], s.leg, s.nearest, s.progress,
        s.dropped.astype(float)]).reshape(len(s), len(csv_columns()))


def metadata(s: Session, files: dict[str, str]) -> dict:
    return {
        "format": "diablo-pair-csv", "version": 1, "session": str(s.file.name),
        "rate_hz": s.rate_hz, "samples": len(s), "duration_s": s.duration,
        "complete": s.complete, "warnings": s.warnings, "files": files,
        "columns": COLUMN_DOC, "column_order": csv_columns(),
        "t0_unix": s.t0_unix, "controller": s.header.get("controller"),
        "config": s.header.get("config"), "task": s.header.get("task"),
        "bumps": s.header.get("bumps"), "path": s.header.get("path"),
        "events": [{"t": e.t, "index": e.index, "kind": e.kind, "data": e.data}
                   for e in s.events],
    }


def _fmt(v: float) -> str:
    return "" if not np.isfinite(v) else repr(round(float(v), 6))


def write_csv(s: Session, out: Path) -> None:
    table = csv_table(s)
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(csv_columns())
        for row in table:
            w.writerow([_fmt(v) for v in row])


def write_csv_split(s: Session, folder: Path) -> list[str]:
    """The paper's logger folder: headerless CSVs (np.savetxt style) + metadata.json."""
    try:
        folder.mkdir(exist_ok=True)
    except OSError as exc:
        raise ExportError(f"cannot write {folder}: {exc.strerror or exc}") from None
    pose4 = lambda p: p[:, [0, 1, 2, 5]]  # noqa: E731
    tables = {
        "ego_pose.csv": pose4(s.ego), "follower_pose.csv": pose4(s.follower),
        "box_pose.csv": pose4(s.payload), "states.csv": s.obs, "actions.csv": s.action,
        "errors.csv": s.errors[:, :2], "time.csv": s.t[:, None],
        "commands.csv": np.column_stack([s.cmd_ego, s.cmd_follower]),
    }
    docs = {
        "ego_pose.csv": "x, y, z, yaw", "follower_pose.csv": "x, y, z, yaw",
        "box_pose.csv": "x, y, z, yaw", "states.csv": ", ".join(OBS_NAMES),
        "actions.csv": ", ".join(ACTION_NAMES), "errors.csv": "cte, he (paper metric)",
        "time.csv": "t (s)", "commands.csv": "ego v, ego w, follower v, follower w",
    }
    for name, table in tables.items():
        buf = io.StringIO()
        np.savetxt(buf, table.reshape(len(s), -1), delimiter=",")
        with _Atomic(folder / name) as tmp:
            tmp.write_text(buf.getvalue())
    with _Atomic(folder / "metadata.json") as tmp:
        tmp.write_text(json.dumps(metadata(s, docs), indent=1, default=str))
    return sorted([*tables, "metadata.json"])


# ------------------------------------------------------------------------------- driver
def export_session(session_file: str | os.PathLike, fmt: str,
                   out: str | os.PathLike | None = None, *, split: bool = False,
                   force: bool = True) -> dict:
    """Export one session; returns {"out": path, "messages"/"rows": ..., "warnings": [...]}.

    Outputs are regular files only (never a device, a FIFO or the session); an existing
    one is replaced only with ``force`` (the API's default; the CLI asks for ``--force``).
    Raises :class:`SessionError` (bad or busy session) or :class:`ExportError` (output)."""
    if fmt not in FORMATS:
        raise ValueError(f"--to: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    src = Path(session_file)
    dest = Path(out) if out is not None else default_output(src, fmt, split)
    try:
        check_input(src, SESSION_MAX_BYTES)  # before anything opens it (a FIFO would hang)
    except FileRefused as exc:
        raise SessionError(str(exc).replace("file not found", "no such session file")
                           ) from None
    split_csv = fmt == "csv" and split
    _check_output(dest, src, force, folder=split_csv)
    meta = dest.with_name(dest.stem + ".meta.json")
    if fmt == "csv" and not split:
        _check_output(meta, src, force)
    ensure_not_recording(src)
    session = load_session(src)
    if split_csv:
        files = write_csv_split(session, dest)
        return {"out": str(dest), "files": files, "rows": len(session),
                "warnings": session.warnings}
    result: dict = {"out": str(dest), "warnings": session.warnings}
    with _Atomic(dest) as tmp:
        if fmt == "mcap":
            result["messages"] = write_mcap(session, tmp)
        elif fmt == "bag":
            result["messages"] = write_bag(session, tmp)
        else:
            write_csv(session, tmp)
            result["rows"] = len(session)
    if fmt == "csv":
        with _Atomic(meta) as tmp:
            tmp.write_text(json.dumps(metadata(session, {dest.name: "one row per sample"}),
                                      indent=1, default=str))
        result["metadata"] = str(meta)
    return result


def export_bytes(session_file: str | os.PathLike, fmt: str) -> tuple[bytes, str]:
    """The export as bytes and a file name, for the browser's download button."""
    src = Path(session_file)
    with tempfile.TemporaryDirectory(prefix="diablo-export-") as tmpdir:
        out = Path(tmpdir) / default_output(src, fmt).name
        export_session(src, fmt, out)
        return out.read_bytes(), out.name



def main(argv: list[str]) -> int:
    p = Parser(
        prog="python -m app export",
        description="Export a recorded session (.session.jsonl) for a robot stack: MCAP with "
                    "ROS 2 messages, a ROS 1 bag, or CSV in the paper's logger layout. "
                    "Topics and columns: docs/sessions_and_ros.md.")
    p.add_argument("session", metavar="SESSION", help="the recording (.session.jsonl)")
    p.add_argument("--to", required=True, choices=FORMATS, help="output format")
    p.add_argument("--out", metavar="PATH",
                   help="output file (default: next to SESSION with the new extension, e.g. "
                        "run.session.jsonl -> run.mcap)")
    p.add_argument("--split", action="store_true",
                   help="csv only: write the paper's folder of headerless files "
                        "(ego_pose.csv ... errors.csv, metadata.json) instead of one CSV")
    p.add_argument("--force", action="store_true", help="replace an existing output")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    args = p.parse_args(argv)
    if args.split and args.to != "csv":
        raise ValueError("--split is for --to csv only")
    try:
        result = export_session(args.session, args.to, args.out, split=args.split,
                                force=args.force)
    except SessionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for w in result.get("warnings", []):
        print(f"warning: {w}", file=sys.stderr)
    if args.json:
        print(json.dumps(result))
    else:
        msgs = result.get("messages")
        what = (f"{sum(msgs.values())} messages on {len(msgs)} topics" if msgs
                else f"{result.get('rows', 0)} rows")
        print(f"wrote {result['out']} ({what})")
    return 0
