"""Observation layouts: which numbers a policy reads, and how its command is converted.

``paper`` is the paper's real-robot node: its 17 inputs (``StepResult.obs``) and its formula
for the follower's forward speed, so a policy trained on it drops into that node unchanged.
``preview`` is our own: the same 17 plus the signed cross-track error and four points of the
path ahead (``StepResult.extra``), with the follower converted through the SE(2) adjoint.
The critic of either gets ``critic`` inputs: the preview inputs, noiseless, and the
geometric errors (asymmetric actor-critic: training only, never exported).

Each layout carries a fixed input normalisation, ``(x - offset) / scale``, chosen from the
physics (the formation's geometry, the limits, the centimetre scale of the errors) and
exported inside the policy. A running normaliser (rsl-rl's) was the cause of the collapse of
PPO fine-tuning here: as tracking improved, the error inputs' running std shrank, the
normalised inputs grew, the policy's effective gains rose and it destabilised (policy card).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.arrays import namespace
from app.task import EXTRA_NAMES, OBS_NAMES, PREVIEW_AHEAD

SPACING = 0.55  # m, the formation's ego-follower distance


def _paper_norm() -> tuple[list[float], list[float]]:
    h = SPACING / 2
    offset = [SPACING, 0, 0, 0, 0, 0, 0, 0, 0, 0, -h, 0, -h, 0, 0, -SPACING, 0]
    scale = [0.1, 0.1, 0.05, 0.25, 0.5, 0.2, 0.2, 0.5, 0.1, 0.1, 0.05, 0.05, 0.05, 0.05,
             0.1, 0.05, 0.05]
    return offset, scale


def _extra_norm() -> tuple[list[float], list[float]]:
    offset, scale = [0.0], [0.05]
    for d in PREVIEW_AHEAD:
        offset += [d, 0.0]
        scale += [0.25 * d, 0.25 * d]
    return offset, scale


@dataclass(frozen=True)
class ObsLayout:
    name: str
    inputs: tuple[str, ...]
    follower_conversion: str  # geometry.follower_command
    offset: tuple[float, ...]
    scale: tuple[float, ...]

    @property
    def dim(self) -> int:
        return len(self.inputs)

    def assemble(self, obs: np.ndarray, extra: np.ndarray, geo=None) -> np.ndarray:
        """The layout's input vector(s) from ``obs`` (..., 17), ``extra`` (..., 9) and, for
        the critic, the geometric errors ``geo`` (..., 2)."""
        xp = namespace(obs)
        if self.name == "paper":
            return xp.asarray(obs)
        parts = [obs, extra] if self.name == "preview" else [obs, extra, geo]
        return xp.concatenate(parts, axis=-1)

    def card(self) -> dict:
        return {"name": self.name, "inputs": list(self.inputs),
                "follower_conversion": self.follower_conversion,
                "normalisation": {"offset": list(self.offset), "scale": list(self.scale),
                                  "formula": "(x - offset) / scale, inside the exported model"}}


_po, _ps = _paper_norm()
_eo, _es = _extra_norm()
LAYOUTS = {
    "paper": ObsLayout("paper", OBS_NAMES, "paper_node", tuple(_po), tuple(_ps)),
    "preview": ObsLayout("preview", OBS_NAMES + EXTRA_NAMES, "adjoint", tuple(_po + _eo),
                         tuple(_ps + _es)),
}
CRITIC = ObsLayout("critic", OBS_NAMES + EXTRA_NAMES + ("geo_cte", "geo_he"), "adjoint",
                   tuple(_po + _eo + [0.0, 0.0]), tuple(_ps + _es + [0.05, 0.1]))


# Inputs whose sign flips under the left-right mirror of the whole world (y -> -y, yaw ->
# -yaw): lateral coordinates, angles, yaw rates, the signed error. The rest are unchanged.
MIRROR_ODD = frozenset({
    "heading_error", "prev_w_e", "prev_v_fy", "prev_w_f", "ego_heading_rel_payload",
    "payload_heading_rel_follower", "payload_y_in_ego", "follower_y_in_payload",
    "ego_follower_heading", "follower_y_in_ego", "signed_cross_track_error", "side_estimate",
    *(n for n in EXTRA_NAMES if n.startswith("path_y_"))})


def mirror(layout_name: str, follower_action: str = "relative") -> dict[str, list[float]]:
    """What a mirror-symmetric actor needs: the sign of each input and each output under the
    left-right mirror, and which inputs it reads (``keep``, 1 or 0).

    The SE(2) adjoint's follower twist (v_fx, v_fy, w_f, in the ego frame) mirrors as
    (+, -, -). The paper node's pair does not mirror at all (it drives the follower with
    v_fx + v_fy, an asymmetric formula), so the paper layout is symmetric only with
    ``follower_action="speed"``: outputs (v_e, w_e, v_f, unused, w_f), and the actor does not
    read inputs 5-6 (the node's previous v_fx, v_fy)."""
    lay = layout(layout_name)
    names = actor_inputs(layout_name, follower_action)
    sign = [-1.0 if n in MIRROR_ODD else 1.0 for n in names]
    keep = [1.0] * len(names)
    if lay.follower_conversion == "adjoint":
        act = [1.0, -1.0, 1.0, -1.0, -1.0]
    elif follower_action in ("speed", "speed_side"):
        act = [1.0, -1.0, 1.0, 1.0, -1.0]
        for name in ("prev_v_fx", "prev_v_fy"):  # speed_side: read as the estimate instead
            keep[names.index(name)] = 0.0
    else:
        raise ValueError(f"a mirror-symmetric actor on the {layout_name!r} layout needs "
                         "--follower-action speed (the node's v_fx, v_fy do not mirror)")
    return {"obs_sign": sign, "obs_keep": keep, "act_sign": act}


SIDE_INPUT = "side_estimate"  # app/side.py: what a speed_side actor reads after the 17


def actor_inputs(layout_name: str, follower_action: str = "relative") -> tuple[str, ...]:
    """The network's inputs: the layout's, and a ``speed_side`` policy's side estimate,
    which its exported model computes from the 17 itself (app/side.py)."""
    extra = (SIDE_INPUT,) if follower_action == "speed_side" else ()
    return layout(layout_name).inputs + extra


def actor_dim(layout_name: str, follower_action: str = "relative") -> int:
    return len(actor_inputs(layout_name, follower_action))


def actor_normalisation(layout_name: str, follower_action: str = "relative"
                        ) -> tuple[list[float], list[float]]:
    """(offset, scale) of the network's inputs; the side estimate is scaled as e_c."""
    lay = layout(layout_name)
    extra = actor_dim(layout_name, follower_action) - lay.dim  # the side estimate, if any
    return list(lay.offset) + [0.0] * extra, list(lay.scale) + [0.05] * extra


def layout(name: str) -> ObsLayout:
    try:
        return LAYOUTS[name]
    except KeyError:
        raise ValueError(f"layout: expected one of {', '.join(LAYOUTS)}, got {name!r}") from None


def layout_for_inputs(n: int) -> ObsLayout | None:
    """The layout whose input count is ``n`` (for policy files without a card)."""
    return next((lay for lay in LAYOUTS.values() if lay.dim == n), None)
