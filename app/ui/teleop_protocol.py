"""The teleop page's websocket messages: what a page may send, checked, and what it is told.

A page sends small JSON objects (text frames). Each is checked against this module's own
schema before anything acts on it: the ``type`` must be one of :data:`FIELDS`, no field
may be missing or unknown, numbers must be finite (JSON's ``NaN``/``Infinity`` literals and
overflowing values are refused) and are clamped to the user limits (:mod:`app.limits`),
names must be one of the server's own choices. Anything else is a :class:`ProtocolError`
with a one-line reason; nothing happens then.

=============  ==================================  =======================================
type           fields                              what it does (for the client in control)
=============  ==================================  =======================================
``drive``      ``forward``, ``turn`` in [-1, 1]    stick position, refreshed at 20 Hz while
                                                   held; lasts the 0.5 s teleop timeout
``release``    -                                   the stick is let go: stop driving now
``stop``       -                                   the big STOP (every command to zero)
``take``       -                                   take control (driver links only)
``mode``       ``mode``: ``"manual"``              switch to Manual on purpose
``follower``   ``mode``: one of FOLLOWER_MODES     how the follower is driven
=============  ==================================  =======================================

The server answers with ``state`` messages (:func:`state_message`, several a second) and
``error`` messages (one line). Text reaches the page only through ``textContent``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

from app.limits import LIMITS, LimitError, choose
from app.ui.runner import MODE_LABELS, Snapshot
from app.ui.teleop import FOLLOWER_MODES
from app.ui.text import plain

MAX_MESSAGE_CHARS = 512  # a page's messages are tiny; anything longer is refused unread
FIELDS: dict[str, frozenset[str]] = {
    "drive": frozenset({"forward", "turn"}),
    "release": frozenset(),
    "stop": frozenset(),
    "take": frozenset(),
    "mode": frozenset({"mode"}),
    "follower": frozenset({"mode"}),
}
PAGE_MODES = ("manual",)  # the only mode the page switches to (driving happens there)


class ProtocolError(ValueError):
    """A message the server does not act on (one line, for the page)."""


@dataclass(frozen=True)
class Command:
    kind: str
    forward: float = 0.0
    turn: float = 0.0
    mode: str | None = None

    @property
    def moving(self) -> bool:
        return self.kind == "drive" and (self.forward != 0.0 or self.turn != 0.0)


def _stick(obj: dict, key: str) -> float:
    value = obj[key]
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise ProtocolError(f"drive: {key} must be a number")
    try:
        v = float(value)
    except OverflowError:  # an integer too large for a float
        v = math.inf
    if not math.isfinite(v):
        raise ProtocolError(f"drive: {key} is not a finite number")
    return LIMITS["stick"].clamp(v)


def _choice(obj: dict, options, what: str) -> str:
    try:
        return choose(obj["mode"], options, what)
    except LimitError as exc:
        raise ProtocolError(str(exc)) from None


def parse(raw: object) -> Command:
    """The :class:`Command` in one websocket frame, or :class:`ProtocolError`."""
    if not isinstance(raw, str):
        raise ProtocolError("send JSON text, not binary frames")
    if len(raw) > MAX_MESSAGE_CHARS:
        raise ProtocolError(f"message too long ({len(raw)} characters, at most "
                            f"{MAX_MESSAGE_CHARS})")
    try:
        obj = json.loads(raw)
    except (ValueError, RecursionError):
        raise ProtocolError("not JSON") from None
    if not isinstance(obj, dict):
        raise ProtocolError("expected a JSON object")
    kind = obj.get("type")
    if not isinstance(kind, str) or kind not in FIELDS:
        raise ProtocolError(f"unknown message type {plain(kind, 40)!r}; expected one of "
                            f"{', '.join(FIELDS)}")
    fields = set(obj) - {"type"}
    if fields != FIELDS[kind]:
        unknown, missing = sorted(fields - FIELDS[kind]), sorted(FIELDS[kind] - fields)
        why = "; ".join(filter(None, (
            f"unknown field {plain(', '.join(unknown), 60)}" if unknown else "",
            f"missing {', '.join(missing)}" if missing else "")))
        raise ProtocolError(f"{kind}: {why}")
    if kind == "drive":
        return Command(kind, forward=_stick(obj, "forward"), turn=_stick(obj, "turn"))
    if kind == "mode":
        return Command(kind, mode=_choice(obj, PAGE_MODES, "mode"))
    if kind == "follower":
        return Command(kind, mode=_choice(obj, FOLLOWER_MODES, "follower"))
    return Command(kind)


def _shown(value) -> float:
    v = float(value)
    return round(v, 3) if math.isfinite(v) else 0.0


def state_message(snap: Snapshot, *, you: str, role: str, in_control: bool,
                  owner: str | None, may_take: bool) -> str:
    """What the page shows: who drives, the mode, the limits, the command, the time."""
    return json.dumps({
        "type": "state", "you": you, "role": role, "control": in_control, "owner": owner,
        "may_take": may_take, "mode": snap.mode, "mode_label": MODE_LABELS.get(snap.mode,
                                                                           snap.mode),
        "running": snap.running, "dropped": bool(snap.dropped),
        "pause_reason": plain(snap.pause_reason, 120),
        "follower_mode": snap.follower_mode, "follower_modes": list(FOLLOWER_MODES),
        "max_v": _shown(snap.teleop_max[0]), "max_w": _shown(snap.teleop_max[1]),
        "stick": [_shown(v) for v in snap.teleop_stick],
        "twist": [_shown(v) for v in snap.ego_twist],
        "time": round(_shown(snap.time), 2),
    })


def error_message(text: str) -> str:
    return json.dumps({"type": "error", "text": plain(text, 200)})


__all__ = ["Command", "FIELDS", "MAX_MESSAGE_CHARS", "PAGE_MODES", "ProtocolError",
           "error_message", "parse", "state_message"]
