"""The payload form of the Disturb tab: which payload the values are, and what Apply does.

S1's mass is randomised in the paper's range (1.5-2.15 kg), so a payload is *S1* when it
has S1's size and a mass in that range, *S2* when it has S2's size and mass, else *custom*
(:func:`kind`): the form shows the default S1 as S1 with its real mass, not as "custom".
Choosing S1 or S2 fills the form with that payload's values (:func:`preset`); *Apply*
applies the values in the form (:func:`resolve`): edited ones win, and the note says that
they made the payload a custom one.
"""

from __future__ import annotations

from app.episode import S1_MASS_RANGE
from app.model.scene import PAYLOADS

CHOICES = ("S1", "S2", "custom")
_TOL = 1e-3  # the form rounds to millimetres and grams


def kind(size, mass: float) -> str:
    """S1, S2 or custom, from the values."""
    for name, spec in PAYLOADS.items():
        if all(abs(float(a) - b) < _TOL for a, b in zip(size, spec.size, strict=True)):
            lo, hi = S1_MASS_RANGE if name == "S1" else (spec.mass, spec.mass)
            if lo - _TOL <= float(mass) <= hi + _TOL:
                return name
    return "custom"


def exact(size, mass: float) -> str | None:
    """S1 or S2 when the values are exactly that preset's (so it keeps its name)."""
    k = kind(size, mass)
    return k if k != "custom" and abs(float(mass) - PAYLOADS[k].mass) < _TOL else None


def label(size, mass: float) -> str:
    """"S1, 1.72 kg" (randomised mass said so), "S2, 2.00 kg" or "custom 1.20 x 0.10 x
    0.05 m, 3.00 kg": the payload in words, for the caption."""
    k = kind(size, mass)
    if k == "custom":
        return f"custom {' x '.join(f'{v:.2f}' for v in size)} m, {mass:.2f} kg"
    return f"{k}, {mass:.2f} kg"


def preset(choice: str, size, mass: float) -> tuple[tuple[float, ...], float] | None:
    """The values the form shows when ``choice`` is picked (None: keep the current ones,
    for "custom"); S1 keeps the current mass when it is an S1 mass."""
    spec = PAYLOADS.get(choice)
    if spec is None:
        return None
    if choice == "S1" and kind(size, mass) == "S1":
        return tuple(spec.size), float(mass)
    return tuple(spec.size), float(spec.mass)


def resolve(choice: str, size, mass: float) -> str:
    """A note for the user when the form's values are not the payload chosen ("" when
    they are): Apply always applies the values."""
    k = kind(size, mass)
    if choice == k or (choice == "custom" and k != "custom"):
        return "" if choice == k else f"these are {k}'s size and mass: shown as {k}"
    return f"size or mass differ from {choice}'s: applied as a custom payload"


__all__ = ["CHOICES", "exact", "kind", "label", "preset", "resolve"]
