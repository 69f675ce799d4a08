"""The plots in a client's left panel: what people expect to watch beside the errors.

Three tabs: *Tracking* (the metrics table, cross-track and heading errors), *Twists* (each
robot's commanded and executed forward speed and yaw rate) and *Pair* (the robot distance,
and where the payload sits on the bars, which shows it slipping). Each plot is a
:class:`Plot` spec over the columns of :data:`app.ui.history.COLUMNS`; the rows come from the
runner's recent history, or from the recording while this client replays one
(:mod:`app.ui.replay_view`), so the plots pause with the run and follow a replay's time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import viser

from app.task import DISTANCE_LIMITS
from app.ui.history import COL

PLOT_SECONDS = 30.0
PLOT_POINTS = 300
BLUE, ORANGE, GREEN, PURPLE = "#2a6fdb", "#e8743b", "#2e9e57", "#8a4fd0"
LIGHT_BLUE, LIGHT_ORANGE = "#93b4ee", "#f2b48f"  # commanded: lighter and dashed
DASH = (6.0, 4.0)


@dataclass(frozen=True)
class Line:
    label: str
    column: str
    color: str
    dashed: bool = False
    absolute: bool = False  # plot |value| (the signed geometric CTE next to the paper's)
    scale: float = 1.0  # shown as value * scale (centimetres of slip)


@dataclass(frozen=True)
class Plot:
    key: str
    tab: str
    title: str
    lines: tuple[Line, ...]


PLOTS = (
    Plot("cte", "Tracking", "Cross-track error (m)", (
        Line("paper", "paper_cte", BLUE), Line("geometric", "geo_cte", ORANGE, absolute=True))),
    Plot("he", "Tracking", "Heading error (rad)", (
        Line("paper", "paper_he", BLUE), Line("geometric", "geo_he", ORANGE))),
    Plot("v", "Twists", "Forward speed (m/s)", (
        Line("ego cmd", "cmd_ego_v", LIGHT_BLUE, dashed=True), Line("ego", "exec_ego_v", BLUE),
        Line("follower cmd", "cmd_follower_v", LIGHT_ORANGE, dashed=True),
        Line("follower", "exec_follower_v", ORANGE))),
    Plot("w", "Twists", "Yaw rate (rad/s)", (
        Line("ego cmd", "cmd_ego_w", LIGHT_BLUE, dashed=True), Line("ego", "exec_ego_w", BLUE),
        Line("follower cmd", "cmd_follower_w", LIGHT_ORANGE, dashed=True),
        Line("follower", "exec_follower_w", ORANGE))),
    Plot("distance", "Pair", f"Robot distance (m; the run ends outside "
                             f"{DISTANCE_LIMITS[0]:g}-{DISTANCE_LIMITS[1]:g})", (
        Line("distance", "distance", GREEN),)),
    Plot("slip", "Pair", "Payload on the bars (cm from the middle)", (
        Line("along", "slip_along", PURPLE, scale=100.0),
        Line("across", "slip_across", GREEN, scale=100.0))),
)
TABS = {"Tracking": viser.Icon.CHART_LINE, "Twists": viser.Icon.STEERING_WHEEL,
        "Pair": viser.Icon.ARROWS_HORIZONTAL}
HINTS = {"Twists": "Dashed: what the controller commanded; solid: what the firmware executed "
                   "after its acceleration ramp (the two differ while it ramps).",
         "Pair": "The payload's centre relative to the middle of the two robots (along: "
                 "towards the ego); it moves when the payload slips on the bars."}


def _empty(plot: Plot) -> tuple[np.ndarray, ...]:
    # (viser 1.1.1 never draws a uPlot that started empty: start with two points.)
    return (np.array([0.0, 1.0]), *(np.zeros(2) for _ in plot.lines))


def _series(plot: Plot) -> tuple:
    out = [viser.uplot.Series(label="t (s)")]
    for line in plot.lines:
        kw = {"dash": DASH} if line.dashed else {}
        out.append(viser.uplot.Series(label=line.label, stroke=line.color, width=2, **kw))
    return tuple(out)


def build(self, gui) -> None:
    """The left panel of ``self`` (a ClientPanel): its tabs, the metrics table (the
    ``metrics_md`` widget) and the plots (``self.plots`` by key; ``cte_plot``,
    ``he_plot``)."""
    panel = gui.add_panel()
    scales = {"x": {"time": False}}
    self.plots = {}
    for tab, icon in TABS.items():
        with panel.add_tab(tab, icon):
            if tab == "Tracking":
                self.metrics_md = gui.add_markdown("")
            for plot in (p for p in PLOTS if p.tab == tab):
                self.plots[plot.key] = gui.add_uplot(_empty(plot), _series(plot),
                                                     title=plot.title, aspect=2.0,
                                                     scales=scales)
            if tab in HINTS:
                gui.add_markdown(HINTS[tab])
    self.cte_plot, self.he_plot = self.plots["cte"], self.plots["he"]
    panel.dock_left()
    panel.set_width(360)
    self.metrics_panel = panel


def update(self, rows: np.ndarray) -> None:
    """Every plot of ``self`` (a ClientPanel) from ``rows`` (columns as in
    :data:`~app.ui.history.COLUMNS`): the last 30 s, at most 300 points; nothing is sent
    when the rows did not change (a paused run)."""
    key = (len(rows), float(rows[-1, 0]) if len(rows) else None)
    if self._written.get("plots") == key:
        return
    self._written["plots"] = key
    if len(rows) < 2:
        for plot in PLOTS:
            self.plots[plot.key].data = _empty(plot)
        return
    h = rows[rows[:, 0] >= rows[-1, 0] - PLOT_SECONDS]
    if len(h) > PLOT_POINTS:
        h = h[np.linspace(0, len(h) - 1, PLOT_POINTS).round().astype(int)]
    t = h[:, 0]
    for plot in PLOTS:
        self.plots[plot.key].data = (t, *(_values(h, line) for line in plot.lines))


def _values(rows: np.ndarray, line: Line) -> np.ndarray:
    v = rows[:, COL[line.column]] * line.scale
    return np.abs(v) if line.absolute else v


__all__ = ["PLOTS", "Plot", "Line", "build", "update", "PLOT_SECONDS", "PLOT_POINTS"]
