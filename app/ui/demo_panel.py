"""A client's demo controls, its kiosk view, and its name: the end of the Run tab.

- *Demo: loop the path* and *Cycle through paths/* (the driver's: they go through
  :meth:`~app.ui.actions.Actions.set_demo`, which checks the control lock) run
  :class:`~app.ui.demo.DemoLoop`; in the demo the keys do not drive unless the driver
  chose Manual on purpose (:meth:`DemoPanel.keys_blocked`).
- *Kiosk view* is this screen's own (anyone's, a viewer's too): the control panel is
  minimised and the metrics hidden (as far as viser lets a server fold its panels), a
  floating caption shows a title, what is shown and the live errors, and the camera
  chases the pair with the whole payload in view (:mod:`app.ui.camera`). ``--demo``
  starts every screen in it; the minimised panel's rail brings the controls back.
- *Your name*: the random two-word name this client got, which its user may change
  (checked by :func:`app.ui.names.check_name`; shown escaped).
"""

from __future__ import annotations

import time
from typing import Any

from app.ui import payload_form
from app.ui.camera import CameraMan
from app.ui.demo import caption
from app.ui.names import BadName, ClientNames
from app.ui.realtime import rtf_text
from app.ui.text import md

TITLE = "## Two Diablo robots carrying a payload"
KEYS_NOTE_GAP = 3.0  # s between two "keys are off in the demo" notes


def _write(panel, key: str, widget, content: str) -> None:
    """Write a Markdown widget of ``panel`` only when its text changed."""
    if panel._written.get(key) != content:
        panel._written[key] = content
        widget.content = content


def _fmt(v: float, digits: int = 3) -> str:
    return f"{v:.{digits}f}" if v == v else "–"  # NaN before the first step


def live_errors(snap, rtf: str) -> str:
    """The kiosk's live line: errors now and so far, completion, real-time factor."""
    m = snap.metrics
    text = (f"CTE **{_fmt(snap.geo_cte)} m** (RMSE {_fmt(m['geo_cte_rmse'])}) · "
            f"HE **{_fmt(snap.geo_he)} rad** (RMSE {_fmt(m['geo_he_rmse'])}) · "
            f"**{100 * snap.completion:.0f}%** of the path")
    return text + (f" · {md(rtf)}" if rtf else "")


def demo_line(state, now: float) -> str:
    """What the demo is doing, for the panel and the kiosk ("" when it is off)."""
    if not state.on:
        return f"Demo off ({md(state.note)})." if state.note else ""
    ended = {"end": "reached the end", "drop": "payload dropped", "lost": "lost the path",
             "error": "stopped by an error"}.get(state.last_end, "")
    if state.phase == "restarting" and state.restart_at is not None:
        return f"Demo: {ended}, restarting in {max(state.restart_at - now, 0.0):.0f} s"
    if state.phase == "waiting":
        return "Demo: waiting for the policy to load"
    if state.phase == "paused":
        return "Demo: paused (press Play to go on)"
    done = f"{state.laps} lap{'s' if state.laps != 1 else ''} done"
    return (f"Demo: {done}" + (f", {state.restarts} restarted" if state.restarts else "")
            + (f" ({md(state.note)})" if state.note else ""))


class DemoPanel:
    """Built into a :class:`~app.ui.panels.ClientPanel`'s Run tab (``panel``)."""

    def __init__(self, gui, panel: Any):
        self.panel = panel
        self.app = panel.app
        self.camera = CameraMan(panel.client.camera)
        self._keys_note = 0.0
        gui.add_markdown("**Demo**")
        self.demo_cb = panel._ctl(gui.add_checkbox(
            "Demo: loop the path", False,
            hint="Loop the path with the controller, restarting by itself after the end "
                 "or a drop; keys drive only in Manual"))
        self.demo_cb.on_update(panel._guard(self._on_demo, ("demo_on",)))
        self.cycle_cb = panel._ctl(gui.add_checkbox(
            "Cycle through paths/", False, hint="Each lap on the next file of paths/"))
        self.cycle_cb.on_update(panel._guard(self._on_demo, ("demo_cycle",)))
        self.kiosk_cb = gui.add_checkbox("Kiosk view (this screen)", False,
                                         hint="Big-screen view: panels folded, a caption, "
                                              "the camera chasing the pair")
        self.kiosk_cb.on_update(lambda e: self.set_kiosk(bool(self.kiosk_cb.value)))
        self.demo_md = gui.add_markdown("")
        self.name_txt = gui.add_text("Your name", self._names().name(panel.cid))
        self.name_btn = gui.add_button("Set name")
        self.name_btn.on_click(lambda e: self.rename(self.name_txt.value))
        self.overlay = gui.add_panel(visible=False)
        with self.overlay.add_tab("Demo"):
            gui.add_markdown(TITLE)
            self.caption_md = gui.add_markdown("")
            self.live_md = gui.add_markdown("")
        self.overlay.float(x=16, y=16, width=560)
        self.kiosk = False

    def _names(self) -> ClientNames:
        return self.app.names

    # ------------------------------------------------------------------ callbacks
    def _on_demo(self, cid: int, event) -> None:
        self.panel.actions.set_demo(cid, on=bool(self.demo_cb.value),
                                    cycle=bool(self.cycle_cb.value))

    def keys_blocked(self, cid: int, mode: str) -> bool:
        """In the demo a key press does not take over (unless Manual was chosen on
        purpose): tell the driver once in a while, and say True."""
        demo = getattr(self.app, "demo", None)
        if demo is None or demo.keys_allowed(mode):
            return False
        now = time.monotonic()
        if now - self._keys_note > KEYS_NOTE_GAP:
            self._keys_note = now
            self.panel.notify("Demo mode", "the keys do not drive in the demo: choose "
                              "Manual to drive", color="yellow")
        return True

    def rename(self, text: object) -> None:
        try:
            name = self._names().rename(self.panel.cid, text)
        except BadName as exc:
            self.panel.notify("Name not changed", str(exc))
            self.name_txt.value = self._names().name(self.panel.cid)
            return
        self.name_txt.value = name
        self.panel.notify("Name set", f"others now see you as {name}", color="green")

    def set_kiosk(self, on: bool) -> None:
        """This screen's kiosk view on or off."""
        if on == self.kiosk:
            return
        self.kiosk = on
        gui = self.panel.client.gui
        self.overlay.visible = on
        self.panel.metrics_panel.visible = not on
        if on:
            gui.main_panel.minimize()
        else:
            gui.main_panel.expand()
        self.follow_changed()
        if self.kiosk_cb.value != on:
            self.kiosk_cb.value = on

    def follow_changed(self) -> None:
        """The camera's mode from the kiosk and follow checkboxes."""
        self.camera.set_mode("kiosk" if self.kiosk else
                             "follow" if self.panel.follow.value else "still")

    # ------------------------------------------------------------------ sync
    def sync_camera(self, snap) -> None:
        self.camera.sync(snap)

    def sync(self, snap) -> None:
        """The texts and checkboxes (every text period of the panel)."""
        p, demo = self.panel, getattr(self.app, "demo", None)
        state = demo.state if demo is not None else None
        if state is not None:
            p._set("demo_on", self.demo_cb, state.on)
            p._set("demo_cycle", self.cycle_cb, state.cycle)
        runner = p.actions.runner
        now = runner.clock()
        line = demo_line(state, now) if state is not None else ""
        _write(p, "demo_md", self.demo_md, line)
        if not self.kiosk:
            return
        payload = payload_form.label(snap.payload_size, snap.payload_mass)
        _write(p, "kiosk_caption", self.caption_md,
                    md(caption(snap, payload, state), 400) + (f"  \n{line}" if line else ""))
        _write(p, "kiosk_live", self.live_md,
                    live_errors(snap, rtf_text(runner.realtime_factor(), snap.speed)))


__all__ = ["DemoPanel", "demo_line", "live_errors", "TITLE"]
