"""How a client panel's widgets are made, guarded and kept in step with the shared state.

:class:`PanelWidgets` is the base of :class:`~app.ui.panels.ClientPanel`: it builds the
controls declared in :mod:`app.ui.controls` (a slider, checkbox or button group per spec,
its callback checking what the browser sent), guards every callback (server-side writes
ignored, non-owners refused and told, errors reported, the widget put back), and writes a
shared value to a widget only when it changed, so it never fights a user mid-drag.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from typing import Any

import viser

from app.limits import LIMITS, LimitError, choose
from app.ui.actions import UserError
from app.ui.clients import NotInControl
from app.ui.controls import CHOICES, SLIDERS, TOGGLES, Choice, Slider, Toggle
from app.ui.snapshot import Snapshot
from app.ui.text import plain

NOTIFY_GAP = 2.0  # s between two "take control" reminders


class PanelWidgets:
    """Needs ``client``, ``actions``, ``app``, ``_written``, ``_controls``,
    ``_last_notify``, ``_closed`` and a ``sync(snapshot, force)``."""

    # ------------------------------------------------------------------ helpers
    def _ctl(self, handle):
        self._controls.append(handle)
        return handle

    def notify(self, title: str, body: str, color: str = "red") -> None:
        """A notification (plain text in the browser: one line, bounded)."""
        if self._closed:
            return
        try:
            with warnings.catch_warnings():  # the client may be leaving right now
                warnings.simplefilter("ignore", UserWarning)
                self.client.add_notification(plain(title, 60), plain(body, 300), color=color,
                                             auto_close_seconds=5.0)
        except Exception:  # the client may be gone
            pass

    def _guard(self, fn: Callable[..., Any], keys: tuple[str, ...] = ()) -> Callable:
        """Wrap a callback: ignore server-side writes, refuse non-owners, report errors;
        on a refusal the widgets named in ``keys`` are put back to the shared state."""

        def wrapped(event) -> None:
            cid = getattr(event, "client_id", None)
            if cid is None:  # our own sync wrote the value
                return
            try:
                fn(cid, event)
            except NotInControl as exc:
                now = time.monotonic()
                if now - self._last_notify > NOTIFY_GAP:
                    self._last_notify = now
                    self.notify("Watching only", str(exc), color="yellow")
                self._revert(keys)
            except (UserError, LimitError, ValueError) as exc:
                self.notify("Not done", str(exc))
                self._revert(keys)
            except Exception as exc:  # never let a callback take the app down
                self.notify("Error", f"{type(exc).__name__}: {exc}")
                self._revert(keys)

        return wrapped

    def _revert(self, keys) -> None:
        for k in keys:
            self._written.pop(k, None)
        if keys and self.app is not None:
            self.sync(self.actions.runner.snapshot, force=True)

    # ------------------------------------------------------------------ declared controls
    def _slider(self, gui, name: str) -> viser.GuiSliderHandle:
        spec: Slider = SLIDERS[name]
        lo, hi, step, default = LIMITS[spec.limit].shown
        handle = self._ctl(gui.add_slider(spec.label, lo, hi, step, default, marks=spec.marks))
        handle.on_update(self._guard(
            lambda cid, e: spec.send(self, cid, spec.value(e.target.value)),
            (spec.name, *spec.reverts)))
        setattr(self, name, handle)
        return handle

    def _toggle(self, gui, name: str) -> viser.GuiCheckboxHandle:
        spec: Toggle = TOGGLES[name]
        handle = self._ctl(gui.add_checkbox(spec.label, False))
        handle.on_update(self._guard(lambda cid, e: spec.send(self, cid, e.target.value),
                                     (spec.name,)))
        setattr(self, name, handle)
        return handle

    def _choice(self, gui, name: str) -> None:
        """A button group (or several rows of one) whose buttons do what the spec says;
        the callback is also the panel attribute ``spec.handler``."""
        spec: Choice = CHOICES[name]

        def handler(cid: int, event) -> None:
            spec.buttons[choose(event.target.value, spec.buttons, spec.label.lower())](self, cid)

        setattr(self, spec.handler, handler)
        rows = spec.rows or (tuple(spec.buttons),)
        for k, row in enumerate(rows):
            group = self._ctl(gui.add_button_group(spec.label if k == 0 else " ", row))
            group.on_click(self._guard(handler))
            setattr(self, spec.name if not spec.rows else f"{spec.name}{k + 1}", group)

    def _sync_declared(self, snap: Snapshot) -> None:
        for spec in (*SLIDERS.values(), *TOGGLES.values()):
            self._set(spec.name, getattr(self, spec.name), spec.shown(self, snap))

    def _set(self, key: str, handle, value) -> None:
        if self._written.get(key, object()) == value:
            return
        self._written[key] = value
        handle.value = value
