"""The GUI of one browser client (per-client viser GUI, so each can show its own lock state).

Every callback goes through :class:`~app.ui.actions.Actions`, which checks on the server
that the client holds the control lock: a client without it sees its controls disabled,
and anything it sends anyway is refused and its widget put back. The sliders, checkboxes
and button groups are declared in :mod:`app.ui.controls` (label, range from the one table
of user limits, action, shown value) and made, checked and synced from those specs
(:mod:`app.ui.panel_widgets`); dropdown values are checked against the panel's own choices
(the browser can send any value), and every piece of text that did not come from this code
is escaped before it reaches Markdown (:func:`app.ui.text.md`). :meth:`ClientPanel.sync`
(the UI thread) writes a value only when the simulation's value changed.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import viser

from app.limits import LIMITS, PUSH_MAX_FORCE, choose
from app.ui import payload_form, plots, readouts, replay_view
from app.ui.access import DRIVER
from app.ui.actions import Actions, UserError, bump_id_from_label, bumps_for_dropdown
from app.ui.camera import top_view
from app.ui.controls import MODE_HINTS, SLIDERS
from app.ui.demo_panel import DemoPanel
from app.ui.drawing import SPACINGS
from app.ui.panel_keys import TELEOP_LINK, build_keys
from app.ui.panel_widgets import PanelWidgets
from app.ui.runner import EXTERNAL_REASON, MODE_LABELS, MODES, Snapshot
from app.ui.text import md, plain

PLOT_PERIOD = 0.2  # s between plot updates
TEXT_PERIOD = 0.2  # s between text updates
FOLLOWER_LABELS = {"formation": "keep formation", "relative": "own relative twist"}
HANDLE_RANGE = 0.4  # m of drag for a full stick


class ClientPanel(PanelWidgets):
    """The controls and read-outs of one client."""

    def __init__(self, client: viser.ClientHandle, actions: Actions, app: Any = None,
                 role: str = DRIVER):
        self.client = client
        self.cid = client.client_id
        self.actions = actions
        self.app = app
        self.role = role  # "driver" (may take control) or "viewer" (watch only)
        self._inherited = ""
        self._written: dict[str, Any] = {}
        self._controls: list[Any] = []  # disabled unless this client has control
        self._last_notify = 0.0
        self._text_t = 0.0
        self._plot_t = 0.0
        self._follow = False
        self._owner_state: bool | None = None
        self._policy_error: object = object()
        self._closed = False
        self._sync_lock = threading.RLock()
        gui = client.gui
        gui.configure_theme(control_width="large", dark_mode=False, show_share_button=False)
        gui.set_panel_label("Diablo pair")
        self._build(gui)
        self._build_metrics(gui)
        build_keys(self, gui)
        if getattr(app, "kiosk_default", False):  # --demo: every screen starts as a kiosk
            self.demo.set_kiosk(True)

    # ------------------------------------------------------------------ hand-over
    def inherit(self, text: str) -> None:
        """This client just got control: say what state it takes over."""
        self._inherited = text
        self._written.pop("lock_md", None)
        self.notify("You have control", f"You took over: {text}", color="green")

    # ------------------------------------------------------------------ build
    def _build(self, gui) -> None:
        a = self.actions
        self.lock_md = gui.add_markdown("")
        self.replay_md = gui.add_markdown("", visible=False)  # "Replay of ..." for everyone
        self.take_btn = gui.add_button("Take control", color="orange", icon=viser.Icon.HAND_STOP)
        self.take_btn.on_click(self._guard(lambda cid, e: self._take(cid)))
        self.status_md = gui.add_markdown("")
        self.stop_btn = self._ctl(gui.add_button("STOP", color="red",
                                                 icon=viser.Icon.PLAYER_STOP,
                                                 hint="Zero every command (Space)"))
        self.stop_btn.on_click(self._guard(lambda cid, e: a.stop(cid)))
        tabs = gui.add_tab_group()
        for title, icon, build in (("Run", viser.Icon.PLAYER_PLAY, self._build_run),
                                   ("Drive", viser.Icon.STEERING_WHEEL, self._build_drive),
                                   ("Path", viser.Icon.ROUTE, self._build_path),
                                   ("Disturb", viser.Icon.BOLT, self._build_disturb)):
            with tabs.add_tab(title, icon):
                build(gui)
        if self.app is not None and getattr(self.app, "sessions_dir", None) is not None:
            with tabs.add_tab("Sessions", viser.Icon.PLAYER_TRACK_NEXT):
                self._build_sessions(gui)

    def _build_run(self, gui) -> None:
        self._choice(gui, "run_group")
        self._slider(gui, "speed")
        gui.add_markdown("**Controller**")
        self.mode_btns: dict[str, viser.GuiButtonHandle] = {}
        for mode in MODES:
            external = mode == "external"
            hint = (f"External controller over ROS: {EXTERNAL_REASON}" if external
                    else MODE_HINTS[mode])
            label = MODE_LABELS[mode] + (f" ({EXTERNAL_REASON})" if external else "")
            b = gui.add_button(label, hint=hint, disabled=external)
            b.on_click(self._guard(lambda cid, e, m=mode: self.actions.set_mode(cid, m)))
            self.mode_btns[mode] = b
            if mode not in ("external", "policy"):  # those two: see sync()
                self._controls.append(b)
        self.policy_md = gui.add_markdown("")
        self.follow = gui.add_checkbox("Camera follows the payload", False)
        self.follow.on_update(self._on_follow)
        self.top_view = gui.add_button("Top view", icon=viser.Icon.CAMERA)
        self.top_view.on_click(lambda e: self.view_top())
        self.demo = DemoPanel(gui, self)  # demo toggles, kiosk view, the client's name

    def _build_drive(self, gui) -> None:
        gui.add_markdown(TELEOP_LINK)
        gui.add_markdown(
            "In **Manual** mode: hold **W A S D** / arrow keys (**Q E**: forward-left/right, "
            "**Space**: STOP; keys rely on auto-repeat here), or drag the orange ball above "
            "the ego robot; release to stop. Each pad press drives for 0.5 s and switches "
            "to Manual; keys never switch modes.")
        self._choice(gui, "pad")
        self._slider(gui, "max_v")
        self._slider(gui, "max_w")
        self._choice(gui, "scale")
        self.follower_mode = self._ctl(gui.add_dropdown(
            "Follower", tuple(FOLLOWER_LABELS.values()),
            initial_value=FOLLOWER_LABELS["formation"]))
        self.follower_mode.on_update(self._guard(self._on_follower_mode, ("follower_mode",)))
        self.rel = [self._slider(gui, name) for name in ("rel0", "rel1", "rel2")]
        self.cmd_md = gui.add_markdown("")

    def _build_path(self, gui) -> None:
        a = self.actions
        self.path_md = gui.add_markdown("")
        self.path_dd = self._ctl(gui.add_dropdown("Path file", a.list_paths() or ["(none)"]))
        self.load_btn = self._ctl(gui.add_button("Load path"))
        self.load_btn.on_click(self._guard(lambda cid, e: a.load_path(cid, self.path_dd.value)))
        self.upload = self._ctl(gui.add_upload_button("Upload CSV (x,y)", mime_type=".csv"))
        self.upload.on_upload(self._guard(self._on_upload))
        self.place_btn = self._ctl(gui.add_button("Place robots at path start"))
        self.place_btn.on_click(self._guard(lambda cid, e: a.place_at_start(cid)))
        gui.add_markdown("**Draw** (click the ground to add corners)")
        self.draw_btn = self._ctl(gui.add_button("Draw", icon=viser.Icon.PENCIL))
        self.draw_btn.on_click(self._guard(lambda cid, e: self._draw_start(cid)))
        self._choice(gui, "draw_group")
        self.spacing = self._ctl(gui.add_dropdown("Waypoints", tuple(SPACINGS)))
        self.draw_md = gui.add_markdown("")
        self.save_name = self._ctl(gui.add_text("Save as", "my_path"))
        self.save_btn = self._ctl(gui.add_button("Save current path to paths/"))
        self.save_btn.on_click(self._guard(self._on_save))

    def _build_disturb(self, gui) -> None:
        self._slider(gui, "bump_h")
        self._choice(gui, "bump_group")
        self.bump_dd = self._ctl(gui.add_dropdown("Bumps", ("(none)",)))
        self._choice(gui, "bump_rm")
        self._slider(gui, "ground_mu")
        self._slider(gui, "payload_mu")
        self.payload_dd = self._ctl(gui.add_dropdown("Payload", payload_form.CHOICES))
        self.payload_dd.on_update(self._guard(self._on_payload_choice))
        dims = [LIMITS[k] for k in ("payload_length", "payload_width", "payload_height")]
        self.payload_size = self._ctl(gui.add_vector3(
            "Size (m)", tuple(d.default for d in dims), min=tuple(d.lo for d in dims),
            max=tuple(d.hi for d in dims), step=0.01))
        m = LIMITS["payload_mass"]
        self.payload_mass = self._ctl(gui.add_number("Mass (kg)", m.default, min=m.lo,
                                                     max=m.hi, step=m.step))
        self.payload_btn = self._ctl(gui.add_button("Apply payload"))
        self.payload_btn.on_click(self._guard(self._on_payload, ("payload",)))
        self._choice(gui, "leg_both")
        self._slider(gui, "leg_ego")
        self._slider(gui, "leg_fol")
        self._toggle(gui, "noise")
        gui.add_markdown("Grab the payload or a robot with the mouse (drag, or Ctrl-drag as in "
                         "MuJoCo's viewer) to pull it with a spring while the run goes; the "
                         f"force shows in the scene, capped at {PUSH_MAX_FORCE:g} N. Release "
                         "to let go.")

    def _build_sessions(self, gui) -> None:
        replay_view.build_sessions(self, gui)

    def _build_metrics(self, gui) -> None:
        plots.build(self, gui)

    # ------------------------------------------------------------------ callbacks
    def _take(self, cid: int) -> None:
        self.actions.take_control(cid)

    def _drive(self, cid: int, forward: float, turn: float, hold: bool = False) -> None:
        snap = self.actions.runner.snapshot
        if self.demo.keys_blocked(cid, snap.mode):  # a stray key must not end a demo
            return
        if snap.mode != "manual":
            self.actions.set_mode(cid, "manual")
        if not snap.running and not snap.dropped:
            self.actions.play(cid)
        self.actions.drive(cid, forward, turn, hold)

    def _on_follower_mode(self, cid: int, event) -> None:
        label = choose(event.target.value, FOLLOWER_LABELS.values(), "follower")
        mode = {v: k for k, v in FOLLOWER_LABELS.items()}[label]
        self.actions.set_follower(cid, mode=mode)

    def _on_relative(self, cid: int, event) -> None:
        SLIDERS["rel0"].send(self, cid, None)

    def _on_upload(self, cid: int, event) -> None:
        f = event.target.value
        if not hasattr(f, "content"):
            raise UserError("upload: not a file")
        path = self.actions.upload_path(cid, getattr(f, "name", ""), f.content)
        notes = self.actions.path_notes
        self.notify("Path loaded", f"{path.source}: {len(path)} waypoints, "
                    f"{path.length:.2f} m" + (f" ({'; '.join(notes)})" if notes else ""),
                    color="green")

    def _draw_start(self, cid: int) -> None:
        self.actions.draw_start(cid)
        if self.app is not None:
            self.app.enable_clicks(self.cid, True)
        self.view_top()

    def _draw_finish(self, cid: int) -> None:
        a = self.actions
        path = a.draw_finish(cid, self.spacing.value)
        notes = a.drawer.notes
        self.notify("Path ready" if not notes else "Path ready (turns kept)",
                    f"{len(path)} waypoints, {path.length:.2f} m: press Play"
                    + (f". {'; '.join(notes)}" if notes else ""),
                    color="green" if not notes else "yellow")

    def _on_save(self, cid: int, event) -> None:
        target = self.actions.save_path(cid, self.save_name.value)
        self.notify("Saved", str(target), color="green")

    def _arm_bump(self, cid: int) -> None:
        self.actions.arm_bump_click(cid)
        if self.app is not None:
            self.app.enable_clicks(self.cid, True)
        self.notify("Click the ground", "the bump goes where you click", color="blue")

    def _remove_selected_bump(self, cid: int) -> None:
        label = choose(self.bump_dd.value, bumps_for_dropdown(
            self.actions.runner.snapshot.bumps), "bump")
        self.actions.remove_bump(cid, bump_id_from_label(label))

    def _on_payload(self, cid: int, event) -> None:
        note = self.actions.set_payload(cid, self.payload_dd.value, self.payload_size.value,
                                        self.payload_mass.value)
        if note:
            self.notify("Payload", note, color="yellow")

    def _on_payload_choice(self, cid: int, event) -> None:
        """Picking S1 or S2 fills the form with its size and mass (Apply applies)."""
        values = payload_form.preset(choose(event.target.value, payload_form.CHOICES,
                                            "payload"),
                                     self.payload_size.value, self.payload_mass.value)
        if values is not None:
            self.payload_size.value, self.payload_mass.value = values

    def _on_follow(self, event) -> None:
        self._follow = bool(self.follow.value)
        self.demo.follow_changed()

    def on_click(self, event) -> None:
        """A scene click from this client: a drawing corner or a bump."""
        a = self.actions

        def handle(cid: int, ev) -> None:
            if a.place_bump_armed == cid:
                a.bump_click(cid, ev.ray_origin, ev.ray_direction)
            elif a.drawer.active and a.drawer.owner == cid:
                a.draw_click(cid, ev.ray_origin, ev.ray_direction)

        self._guard(handle)(event)
        if self.app is not None and a.place_bump_armed != self.cid and not (
                a.drawer.active and a.drawer.owner == self.cid):
            self.app.enable_clicks(self.cid, False)

    # ------------------------------------------------------------------ camera
    def view_top(self) -> None:
        """Look straight down at the path."""
        self.demo.camera.place(*top_view(self.actions.runner.snapshot.path.points))

    # ------------------------------------------------------------------ sync
    def set_owner(self, is_owner: bool, owner: int | None) -> None:
        if self._owner_state != is_owner:
            for h in self._controls:
                if isinstance(h, viser.GuiButtonGroupHandle):
                    h.visible = is_owner  # viser cannot disable a button group
                else:
                    h.disabled = not is_owner
            self.take_btn.visible = not is_owner and self.role == DRIVER
            self._owner_state = is_owner
            if not is_owner:
                self._inherited = ""
        me = f" You are **{md(self.app.names.name(self.cid))}**."
        if is_owner:
            text = "**You have control.**" + me + (
                f"  \nYou took over: {md(self._inherited, 300)}" if self._inherited else "")
        elif self.role != DRIVER:
            text = "**Watching** (a view-only link: you cannot take control)." + me
        elif owner is not None:
            text = (f"**Watching.** **{md(self.app.names.name(owner))}** has control: press "
                    f"*Take control* to drive." + me)
        else:
            text = "**Watching.** Nobody has control: press *Take control* to drive." + me
        if self._written.get("lock_md") != text:
            self._written["lock_md"] = text
            self.lock_md.content = text

    def sync(self, snap: Snapshot, force: bool = False, history: np.ndarray | None = None
             ) -> None:
        if self._closed:
            return
        with self._sync_lock:
            self._sync(snap, force, history)

    def _sync(self, snap: Snapshot, force: bool, history: np.ndarray | None) -> None:
        now = time.monotonic()
        shown, history = replay_view.shown(self, snap, history)  # a replay's, if replaying
        self.demo.sync_camera(shown)
        lock = self.actions.lock
        self.set_owner(lock.is_owner(self.cid), lock.owner)
        if history is not None and (force or now - self._plot_t >= PLOT_PERIOD):
            self._plot_t = now
            self._plots(history)
        if not force and now - self._text_t < TEXT_PERIOD:
            return
        self._text_t = now
        replay_view.sync_panel(self)
        self._sync_declared(snap)
        self._set("follower_mode", self.follower_mode, FOLLOWER_LABELS[snap.follower_mode])
        for s in self.rel:
            s.visible = snap.follower_mode == "relative"
        payload_key = (snap.payload_name, snap.payload_size, snap.payload_mass)
        if self._written.get("payload") != payload_key:
            self._written["payload"] = payload_key
            self.payload_dd.value = payload_form.kind(snap.payload_size, snap.payload_mass)
            self.payload_size.value = tuple(round(v, 3) for v in snap.payload_size)
            self.payload_mass.value = round(snap.payload_mass, 3)
        if self._written.get("paths_version") != self.actions.paths_version:
            self._written["paths_version"] = self.actions.paths_version
            self.path_dd.options = self.actions.list_paths() or ["(none)"]
        bumps = tuple(bumps_for_dropdown(snap.bumps)) or ("(none)",)
        if self._written.get("bumps") != bumps:
            self._written["bumps"] = bumps
            self.bump_dd.options = bumps
        for mode, b in self.mode_btns.items():
            color = "green" if mode == snap.mode else None
            if self._written.get(f"mode_{mode}") != color:
                self._written[f"mode_{mode}"] = color
                b.color = color
        if self._policy_error != snap.policy_error:
            self._policy_error = snap.policy_error
            self.policy_md.content = (
                f"Policy unavailable: {md(snap.policy_error)}" if snap.policy_error
                else f"Policy: {md(snap.policy_source)}")
        policy_off = snap.policy_error is not None or not self._owner_state
        if self._written.get("policy_off") != policy_off:
            self._written["policy_off"] = policy_off
            self.mode_btns["policy"].disabled = policy_off
            self.mode_btns["policy"].hint = (f"Unavailable: {plain(snap.policy_error)}"
                                             if snap.policy_error else "The trained PPO policy")
        self._text(shown)
        self.demo.sync(shown)

    def _text(self, snap: Snapshot) -> None:
        readouts.text(self, snap)

    def _plots(self, h: np.ndarray) -> None:
        plots.update(self, h)

    def mark_gone(self) -> None:
        """The client left: no more GUI updates (its hand-over may still run)."""
        with self._sync_lock:  # no sync is half-way through once this returns
            self._closed = True

    def close(self) -> None:
        self.mark_gone()
        replay = getattr(self, "replay", None)
        if replay is not None:  # a replay belongs to its client: it ends when it goes
            replay.close(widgets=False)
