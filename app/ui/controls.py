"""The client panel's controls, declared: one spec per control.

A :class:`Slider` names its label, its range, step, default and unit (a key of the one
table of user limits, :mod:`app.limits`), the action a change sends and the shared value
it shows; a :class:`Toggle` is the same for a checkbox; a :class:`Choice` (a button group)
maps each of its buttons to an action. :class:`~app.ui.panels.ClientPanel` builds the
widgets from these, checks every value a browser sends against them (a number for a slider,
one of the buttons for a group), and writes the shared values back in its sync.

Actions take ``(panel, client id[, value])``; ``panel.actions`` is the server-side
:class:`~app.ui.actions.Actions`, which checks the control lock and clamps again.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.limits import LIMITS

Send = Callable[[Any, int, Any], Any]  # (panel, client id, value)
Shown = Callable[[Any, Any], Any]  # (panel, snapshot) -> the value the widget shows
Press = Callable[[Any, int], Any]  # (panel, client id)


@dataclass(frozen=True)
class Slider:
    name: str  # the panel attribute and the sync key
    label: str
    limit: str  # key of app.limits.LIMITS: range, step, default, unit, display scale
    send: Send
    shown: Shown
    marks: tuple | None = None
    reverts: tuple[str, ...] = ()  # more widgets to put back on a refusal

    def value(self, raw) -> float:
        """What a browser sent, as a finite number (LimitError naming the setting if not);
        the action clamps it to the range."""
        return LIMITS[self.limit].number(raw)


@dataclass(frozen=True)
class Toggle:
    name: str
    label: str
    send: Send
    shown: Shown


@dataclass(frozen=True)
class Choice:
    name: str  # the panel attribute (the first row's group)
    label: str
    buttons: dict[str, Press]
    handler: str  # the panel attribute of the generated callback
    rows: tuple[tuple[str, ...], ...] = ()  # several groups (rows) of one choice


def _relative(p, cid: int, _value) -> None:
    p.actions.set_follower(cid, relative=[s.value for s in p.rel])


REL = ("rel0", "rel1", "rel2")

SLIDERS: dict[str, Slider] = {s.name: s for s in (
    Slider("speed", "Speed (x real time)", "speed", lambda p, c, v: p.actions.set_speed(c, v),
           lambda p, s: float(s.speed), marks=((0.25, "¼"), (1.0, "1"), (2.0, "2"), (4.0, "4"))),
    Slider("max_v", "Max speed (m/s)", "max_v",
           lambda p, c, v: p.actions.set_teleop_limits(c, max_v=v),
           lambda p, s: round(float(s.teleop_max[0]), 3)),
    Slider("max_w", "Max turn (rad/s)", "max_w",
           lambda p, c, v: p.actions.set_teleop_limits(c, max_w=v),
           lambda p, s: round(float(s.teleop_max[1]), 3)),
    *(Slider(name, label, key, _relative,
             lambda p, s, i=i: round(float(s.relative_twist[i]), 3), reverts=REL)
      for i, (name, label, key) in enumerate(zip(
          REL, ("Follower v_fx (m/s)", "Follower v_fy (m/s)", "Follower w_f (rad/s)"),
          ("v_fx", "v_fy", "w_f"), strict=True))),
    Slider("bump_h", "Bump height (cm)", "bump_height",
           lambda p, c, v: p.actions.set_bump_height(c, v),
           lambda p, s: round(100 * p.actions.bump_height, 2)),
    Slider("ground_mu", "Ground friction", "ground_friction",
           lambda p, c, v: p.actions.set_ground_friction(c, v),
           lambda p, s: round(float(s.ground_friction), 3)),
    Slider("payload_mu", "Payload friction", "payload_friction",
           lambda p, c, v: p.actions.set_payload_friction(c, v),
           lambda p, s: round(float(s.payload_friction), 3)),
    Slider("leg_ego", "Ego leg (m)", "leg_height",
           lambda p, c, v: p.actions.set_leg_height(c, v, "ego"),
           lambda p, s: round(float(s.leg_targets[0]), 3)),
    Slider("leg_fol", "Follower leg (m)", "leg_height",
           lambda p, c, v: p.actions.set_leg_height(c, v, "follower"),
           lambda p, s: round(float(s.leg_targets[1]), 3)),
)}

TOGGLES: dict[str, Toggle] = {t.name: t for t in (
    Toggle("noise", "Observation + action noise (σ 0.05)",
           lambda p, c, v: p.actions.set_noise(c, bool(v)), lambda p, s: bool(s.noise)),
)}

PAD = {"↖": (1.0, 0.6), "▲": (1.0, 0.0), "↗": (1.0, -0.6),
       "◀": (0.0, 1.0), "▼": (-1.0, 0.0), "▶": (0.0, -1.0)}
SCALES = {"25%": 0.25, "50%": 0.5, "100%": 1.0}


def _pad(button: str) -> Press:
    f, t = PAD[button]
    return lambda p, c: p._drive(c, f, t)


def _scale(k: float) -> Press:
    return lambda p, c: p.actions.set_teleop_limits(c, 0.5 * k, 1.0 * k)


CHOICES: dict[str, Choice] = {c.name: c for c in (
    Choice("run_group", "Run", {
        "Play": lambda p, c: p.actions.play(c), "Pause": lambda p, c: p.actions.pause(c),
        "Step": lambda p, c: p.actions.step(c), "Reset": lambda p, c: p.actions.reset(c)},
        "_on_run"),
    Choice("pad", "Pad", {b: _pad(b) for b in PAD}, "_on_pad",
           rows=(("↖", "▲", "↗"), ("◀", "▼", "▶"))),
    Choice("scale", "Speed steps", {k: _scale(v) for k, v in SCALES.items()}, "_on_scale"),
    Choice("draw_group", "Drawing", {
        "Finish": lambda p, c: p._draw_finish(c), "Undo": lambda p, c: p.actions.draw_undo(c),
        "Clear": lambda p, c: p.actions.draw_clear(c),
        "Cancel": lambda p, c: p.actions.draw_cancel(c)}, "_on_draw"),
    Choice("bump_group", "Add bump", {
        "On path ahead": lambda p, c: p.actions.bump_ahead(c),
        "At next click": lambda p, c: p._arm_bump(c)}, "_on_bump"),
    Choice("bump_rm", "Remove", {
        "Remove": lambda p, c: p._remove_selected_bump(c),
        "Clear all": lambda p, c: p.actions.clear_bumps(c)}, "_on_bump_remove"),
    Choice("leg_both", "Leg height, both", {
        "max 0.27": lambda p, c: p.actions.set_leg_height(c, "max", "both"),
        "mid 0.14": lambda p, c: p.actions.set_leg_height(c, "mid", "both")}, "_on_leg_both"),
)}

# Keyboard: hold to drive (auto-repeat refreshes the 0.5 s timeout).
KEYS: dict[str, tuple[float, float, str]] = {
    "W": (1.0, 0.0, "forward"), "arrowup": (1.0, 0.0, "forward"),
    "S": (-1.0, 0.0, "backward"), "arrowdown": (-1.0, 0.0, "backward"),
    "A": (0.0, 1.0, "turn left"), "arrowleft": (0.0, 1.0, "turn left"),
    "D": (0.0, -1.0, "turn right"), "arrowright": (0.0, -1.0, "turn right"),
    "Q": (1.0, 0.6, "forward left"), "E": (1.0, -0.6, "forward right"),
}
MODE_HINTS = {"policy": "The trained PPO policy",
              "baseline": "Pure pursuit for each robot + spacing control",
              "manual": "Drive the ego with the keyboard, the pad or the handle",
              "idle": "Zero commands"}
