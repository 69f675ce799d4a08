"""The read-outs of a client's panel: status line, recording, metrics table, commands and
the mouse spring, path and drawing text (the plots: :mod:`app.ui.plots`). Every text that
did not come from this code is escaped (:func:`app.ui.text.md`) before it reaches
Markdown."""

from __future__ import annotations

import math

from app.ui.realtime import rtf_text
from app.ui.runner import MODE_LABELS, Snapshot
from app.ui.text import md


def _fmt(v: float, unit: str = "", digits: int = 3) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.{digits}f}{unit}"


def _write(self, key: str, widget, content: str) -> None:
    """Write a Markdown widget of ``self`` only when its text changed."""
    if self._written.get(key) != content:
        self._written[key] = content
        widget.content = content


def _status(snap: Snapshot, rtf: str = "") -> str:
    """Mode, run state, asked speed, time, the measured real-time factor (``rtf``, bold
    when behind), the pause reason and the latest message (the runner lets it expire)."""
    if snap.mode == "replay":  # a replayed frame (app.ui.replay_view)
        return f"**Replay** · t = {snap.time:.1f} s · {md(snap.message)}"
    state = "running" if snap.running else "paused"
    reason = (f" — {md(snap.pause_reason)}" if (not snap.running and snap.pause_reason)
              else "")
    label = md(MODE_LABELS.get(snap.mode, snap.mode.title()))
    measured = (f" · **{md(rtf)}**" if "behind" in rtf else f" · {md(rtf)}") if rtf else ""
    status = (f"**{label}** · {state} {snap.speed:g}x · t = {snap.time:.1f} s{measured}"
              f"{reason}")
    if snap.message:
        status += f"  \n{md(snap.message)}"
    return status


def _metrics(snap: Snapshot) -> str:
    m = snap.metrics
    rows = [
        "| | now | RMSE | max |", "|---|---|---|---|",
        f"| CTE paper (m) | {_fmt(snap.paper_cte)} | {_fmt(m['cte_rmse'])} | "
        f"{_fmt(m['cte_max'])} |",
        f"| CTE geometric (m) | {_fmt(snap.geo_cte)} | {_fmt(m['geo_cte_rmse'])} | "
        f"{_fmt(m['geo_cte_max'])} |",
        f"| HE paper (rad) | {_fmt(snap.paper_he)} | {_fmt(m['he_rmse'])} | "
        f"{_fmt(m['he_max'])} |",
        f"| HE geometric (rad) | {_fmt(snap.geo_he)} | {_fmt(m['geo_he_rmse'])} | "
        f"{_fmt(m['geo_he_max'])} |",
    ]
    flags = [f for f, on in (("payload dropped", snap.dropped), ("off path", snap.off_path),
                             ("robot distance out of range", snap.bad_distance),
                             ("goal reached", snap.success)) if on]
    return ("\n".join(rows) +
            f"\n\nCompletion **{100 * snap.completion:.0f}%** "
            f"({snap.progress:.2f} of {snap.path.length:.2f} m) · drops **{snap.drops}**"
            + (f"  \n{', '.join(flags)}" if flags else ""))


def _command(snap: Snapshot) -> str:
    return (f"Ego (v, w): **{snap.ego_twist[0]:+.2f} m/s, {snap.ego_twist[1]:+.2f} rad/s**  \n"
            f"Follower (v, w): **{snap.follower_twist[0]:+.2f} m/s, "
            f"{snap.follower_twist[1]:+.2f} rad/s**  \n"
            f"Lateral velocity not executable: **{snap.dropped_lateral:+.3f} m/s**  \n"
            f"Action (v_e, w_e, v_fx, v_fy, w_f): "
            f"{', '.join(f'{v:+.2f}' for v in snap.command)}"
            + (f"  \nMouse spring on the {md(snap.push.body)}: **{snap.push.newtons:.0f} N**"
               if snap.push is not None else ""))


def _drawing(self) -> str:
    d = self.actions.drawer
    if not d.active:
        return "Not drawing."
    return (f"Drawing: **{len(d.points)}** corners (click the ground; Finish smooths them)"
            if d.owner == self.cid else "Another client is drawing.")


def text(self, snap: Snapshot) -> None:
    """The status, recording, metrics, command, path and drawing read-outs of ``self`` (a
    ClientPanel); each Markdown widget is written only when its text changed."""
    rtf = rtf_text(self.actions.runner.realtime_factor(), snap.speed)
    _write(self, "status", self.status_md, _status(snap, rtf))
    rec = getattr(self.app, "recorder", None)
    if rec is not None and hasattr(self, "rec_md"):
        _write(self, "rec", self.rec_md, f"Recording every run to **{md(rec.file.name)}** "
                                         f"({rec.written_samples} samples)")
    _write(self, "metrics", self.metrics_md, _metrics(snap))
    _write(self, "cmd", self.cmd_md, _command(snap))
    p = snap.path
    _write(self, "path_md", self.path_md, f"**{md(p.source)}**: {len(p)} waypoints, "
                                          f"{p.length:.2f} m, spacing {p.spacing:.3f} m")
    _write(self, "draw_md", self.draw_md, _drawing(self))
