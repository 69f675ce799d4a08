"""The main page's keyboard: viser hotkeys that drive, in Manual mode only.

viser's hotkeys fire on key-down only (a held key repeats through the browser's
auto-repeat), so the main page cannot hold-to-drive properly; the teleop page
(:mod:`app.ui.teleop_link`, linked from the Drive tab) can. What the hotkeys must never do
is turn a policy or baseline run (a demo) into Manual because someone touched a key:
driving keys act only when the driver picked Manual on purpose; otherwise they say so
(now and then, not at every repeat). Space is the STOP in every mode.
"""

from __future__ import annotations

import time
from typing import Any

from app.ui.controls import KEYS
from app.ui.panel_widgets import NOTIFY_GAP
from app.ui.runner import MODE_LABELS

# Same origin, so the access cookie (the token) goes with it.
TELEOP_LINK = ('<a href="/teleop" target="_blank" rel="noopener"><b>Open the teleop page</b></a>'
               ": hold-to-drive with the keyboard, a gamepad or a phone's touch stick.")


def build_keys(panel: Any, gui) -> None:
    """The driving hotkeys and STOP (Space) of ``panel`` (a ClientPanel)."""
    for key, (f, t, label) in KEYS.items():
        cmd = gui.add_command(f"Drive {label}", hotkey=key,
                              description="hold to drive, in Manual mode (0.5 s timeout)")
        cmd.on_trigger(panel._guard(lambda cid, e, f=f, t=t: key_drive(panel, cid, f, t)))
    stop = gui.add_command("STOP", hotkey="space", description="zero every command")
    stop.on_trigger(panel._guard(lambda cid, e: panel.actions.stop(cid)))


def key_drive(panel: Any, cid: int, forward: float, turn: float) -> None:
    """A driving key: drive in Manual mode; in any other mode, change nothing."""
    panel.actions.lock.check(cid)
    mode = panel.actions.runner.snapshot.mode
    if mode == "manual":
        panel._drive(cid, forward, turn)
        return
    now = time.monotonic()
    if now - panel._last_notify > NOTIFY_GAP:
        panel._last_notify = now
        panel.notify("Keys drive in Manual mode",
                     f"{MODE_LABELS.get(mode, mode)} is running: press Manual (Run tab) to "
                     "drive with the keys", color="yellow")


__all__ = ["TELEOP_LINK", "build_keys", "key_drive"]
