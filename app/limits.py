"""The one table of user limits: what a person (a browser client, a flag, an uploaded file)
may ask of the simulator.

The panels build their sliders from it, :mod:`app.ui.actions` and the physics runner clamp
client values with it, and the world checks physical validity with it, so a range is
written once. Each :class:`Limit` has a *user* range (``lo``..``hi``: what the GUI offers
and what client values are clamped to) and a wider *physical* range (what the world
accepts from any caller, the training code included).

File and path limits live here too: upload and session sizes, and the bounds that keep a
path inside the part of the world the simulator and the 3D view can handle.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass


class LimitError(ValueError):
    """A value outside what is allowed, or not a number (one line naming the setting)."""


@dataclass(frozen=True)
class Limit:
    label: str  # what the user reads ("ground friction")
    lo: float  # the user range
    hi: float
    step: float
    default: float
    unit: str = ""
    physical: tuple[float, float] | None = None  # what the world accepts (None: the user range)
    scale: float = 1.0  # shown to users as value * scale (bump heights in cm)

    def number(self, value) -> float:
        """``value`` as a finite float, or :class:`LimitError`."""
        if isinstance(value, bool):
            raise LimitError(f"{self.label}: not a number ({value!r})")
        try:
            v = float(value)
        except (TypeError, ValueError, OverflowError):
            raise LimitError(f"{self.label}: not a number ({str(value)[:40]!r})") from None
        if not math.isfinite(v):
            raise LimitError(f"{self.label}: not a finite number")
        return v

    def clamp(self, value) -> float:
        """A client value: finite, clamped to the user range."""
        return min(max(self.number(value), self.lo), self.hi)

    def clamp_shown(self, value) -> float:
        """A value in display units (``value / scale``), clamped to the user range."""
        return self.clamp(self.number(value) / self.scale)

    def check(self, value) -> float:
        """A value from any caller (the world): finite and within the physical range."""
        v = self.number(value)
        lo, hi = self.physical or (self.lo, self.hi)
        if not lo <= v <= hi:
            raise LimitError(f"{self.label}: must be in {lo:g}..{hi:g}{self.unit}, got {v:g}")
        return v

    @property
    def shown(self) -> tuple[float, float, float, float]:
        """(lo, hi, step, default) in display units, for a slider."""
        s = self.scale
        return self.lo * s, self.hi * s, self.step * s, self.default * s


LIMITS: dict[str, Limit] = {
    "speed": Limit("speed", 0.25, 4.0, 0.25, 1.0, "x"),
    "stick": Limit("stick", -1.0, 1.0, 0.01, 0.0),
    "max_v": Limit("max speed", 0.05, 0.5, 0.05, 0.3, " m/s"),
    "max_w": Limit("max turn rate", 0.1, 1.0, 0.05, 0.6, " rad/s"),
    "v_fx": Limit("v_fx", -0.5, 0.5, 0.05, 0.0, " m/s"),
    "v_fy": Limit("v_fy", -0.5, 0.5, 0.05, 0.0, " m/s"),
    "w_f": Limit("w_f", -1.0, 1.0, 0.05, 0.0, " rad/s"),
    "ground_friction": Limit("ground friction", 0.05, 2.0, 0.05, 0.8, physical=(1e-3, 3.0)),
    "payload_friction": Limit("payload friction", 0.05, 2.0, 0.05, 0.6, physical=(1e-3, 3.0)),
    "bump_height": Limit("bump height", 0.01, 0.05, 0.005, 0.03, " m", physical=(0.005, 0.06),
                         scale=100.0),
    "bump_length": Limit("bump length", 0.2, 3.0, 0.1, 1.2, " m", physical=(0.05, 5.0)),
    "bump_ahead": Limit("distance ahead", 0.3, 20.0, 0.1, 1.5, " m"),
    "payload_length": Limit("payload length", 0.1, 3.0, 0.01, 1.75, " m"),
    "payload_width": Limit("payload width", 0.02, 1.0, 0.01, 0.14, " m"),
    "payload_height": Limit("payload height", 0.01, 0.5, 0.01, 0.06, " m"),
    "payload_mass": Limit("payload mass", 0.1, 20.0, 0.05, 1.8, " kg"),
    "leg_height": Limit("leg height", 0.14, 0.27, 0.01, 0.27, " m"),
    # Where a click, a bump or a push may be: the part of the world around the origin.
    "coordinate": Limit("coordinate", -1000.0, 1000.0, 0.01, 0.0, " m"),
}

# Paths users give (files, uploads, drawings): the simulator and the 3D view work near the
# origin (float32 rendering loses centimetres beyond a few km; MuJoCo fails far beyond).
WORLD_RADIUS = 1000.0  # m: every waypoint within this distance of the origin
PATH_MIN_LENGTH = 1.0  # m: shorter "completes" at once (the goal radius is 0.3 m)
PATH_MAX_LENGTH = 2000.0  # m
PATH_MAX_GAP = 0.5  # m between consecutive waypoints (the paper's sparse paths: 0.1 m)
MIN_TURN_RADIUS = 0.8  # m, drawn paths are smoothed to it

# The mouse spring (grab a body and pull): the force it may apply, where a grab may start (a
# point on the body: the payload's far corner is within 2 m of its centre for every size the
# GUI allows) and how high its target may go. 80 N pushes a 21 kg robot at under 0.4 g and
# cannot lift one (its weight is about 205 N); the 1.5-2 kg payload can be lifted off the
# bars, which is a perturbation people try on purpose.
PUSH_MAX_FORCE = 80.0  # N
PUSH_GRAB_RADIUS = 2.0  # m from the grabbed body's origin
PUSH_MAX_HEIGHT = 3.0  # m, the highest target

# Files.
UPLOAD_MAX_BYTES = 5_000_000  # a path CSV from the browser (the path file limit)
MAX_UPLOADS_IN_FLIGHT = 2  # per client
SESSION_MAX_BYTES_UI = 200_000_000  # a session the browser replays or downloads (~2 h)
SESSION_MAX_BYTES = 2_000_000_000  # a session `export` reads
POLICY_MAX_BYTES = 200_000_000  # a TorchScript policy file
TEXT_MAX_CHARS = 200  # a line of user text shown in the GUI
NAME_MAX_CHARS = 64  # a file name shown or saved
CLIENT_NAME_MAX_CHARS = 24  # what a browser's user calls themselves ("amber otter")


def choose(value, options: Iterable[str], what: str) -> str:
    """``value`` if it is one of the server's own ``options`` (a dropdown or button group:
    the browser can send anything), else :class:`LimitError`."""
    opts = list(options)
    if isinstance(value, str) and value in opts:
        return value
    shown = str(value)[:40]
    raise LimitError(f"{what}: {shown!r} is not one of the choices")


__all__ = ["LIMITS", "Limit", "LimitError", "choose", "WORLD_RADIUS", "PATH_MIN_LENGTH",
           "PATH_MAX_LENGTH", "PATH_MAX_GAP", "MIN_TURN_RADIUS", "PUSH_MAX_FORCE",
           "PUSH_GRAB_RADIUS", "PUSH_MAX_HEIGHT", "UPLOAD_MAX_BYTES",
           "MAX_UPLOADS_IN_FLIGHT", "SESSION_MAX_BYTES_UI", "SESSION_MAX_BYTES",
           "POLICY_MAX_BYTES", "TEXT_MAX_CHARS", "NAME_MAX_CHARS",
           "CLIENT_NAME_MAX_CHARS"]
