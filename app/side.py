"""Which side of the path the payload is on, carried in the one output the paper's node ignores.

The paper's 17 inputs do not say which side of the path the payload is on (e_c is unsigned),
and the node keeps no state but its previous action. But it drives the follower with
``v_fx + v_fy`` only, and feeds the clipped ``v_fx`` and ``v_fy`` back as inputs 5 and 6: so
``v_fx - v_fy`` is a number the node carries from one step to the next without acting on it.
A ``--follower-action speed_side`` policy writes its signed estimate of the cross-track
error there (``SCALE`` times it) and reads it back the next step, all inside its exported
network: the node runs unchanged.

The estimate, :func:`side_estimate`, from the 17 inputs alone:

* predict: last step's estimate plus the sideways motion the last command caused
  (:func:`sideways_speed`, two models, the policy's card names its ``side_motion``):
  ``heading``, the payload moving at ``SPEED_GAIN`` x the commanded ego speed along its own
  heading (``-e_h`` from the path): ``x - SPEED_GAIN v_e sin(e_h) dt``; ``midpoint``, the
  payload's centre moving as the midpoint of the two robots, each along its own heading
  (inputs 9 and 10 give them relative to the payload) at the commanded ego speed;
  ``blend``, ``midpoint`` while the robots' yaws are close and ``heading`` in a tight turn
  (|yaw_e - yaw_f|, input 14, from 0.45 to 0.6 rad: a turn of about 1.25 to 0.9 m radius),
  linear in between;
* measure: e_c is an upper bound of the true offset (the distance to the nearest waypoint,
  never less than the distance to the path), so a prediction larger than e_c is cut to it;
* the side is the prediction's: it changes when the predicted offset crosses zero, or when
  e_c exceeds the predicted offset by more than ``FLIP`` (then the estimate is e_c on the
  other side).

A wrong side shows itself in closed loop: steering towards the path from the wrong side
moves the payload away, so the prediction shrinks while e_c grows, and their gap grows by
about twice the sideways distance travelled until it passes ``FLIP``. Nothing else moves
the estimate towards e_c: a pull of its size towards e_c each step (tried: 2% and 0.5%)
holds the gap at a level that falls with the speed of the drift, so a policy drifting away
slowly from a wrong guess never flipped it (measured with the reactive controller steering
on the estimate at a fifth of its gain: started 0.1 m right of a straight path and guessed
left, it ended 0.28 m off after 10 s with a 2% pull, 0.036 m and closing without). At 6 cm
``FLIP`` is above the most by which e_c exceeds the offset between the waypoints of a path
of 0.1 m spacing (half the spacing). Measured with that controller at its own gain: the
same CTE as when it is told the true side on two validation routes (dense 0.0483 against
0.0482, 0.1 m spacing 0.0910 against 0.0907), the side right 95-100% of the time wherever
the payload is over 1 cm off, and back on a straight path from 0.1 m to either side. The
first step of an episode (the node's previous action is all zeros, so nothing is
remembered) guesses the side the payload heads away from (the sign of -e_h): a guess, but
one that mirrors with the world, so a mirror-symmetric actor stays exactly symmetric over a
whole episode.

Known limit (measured with the two policies trained with it, policies/TRAINING_LOG.md): on a path
of 0.1 m spacing e_c does not fall below the distance to the nearest waypoint along the
path (up to 5 cm) when the payload crosses the path, so the cut to e_c does not take the
estimate to zero and a crossing can be missed; the side is then wrong until the ``FLIP``
gap opens (24% of the time the payload was over 1 cm off, on one traced 0.1 m route).
And on an arc of such a path e_h carries the sawtooth's mean of half a segment's angle
(0.05/r) towards the inside, so both motion models predict the payload moving outwards
(``heading`` by about 0.006 m/s on the test route's arcs of 2-5 m radius, 0.025 m/s at
0.8 m): a payload that goes inwards is taken for outside, the policy steers it further in,
e_c and the estimate grow together and ``FLIP``'s gap never opens (traced in
policies/TRAINING_LOG.md: wrong 77% of the time the payload was over 1 cm off on that
route). Allowing for it needs the spacing, which the 17 inputs do not give.

Why ``midpoint``: in a turn the pair crabs (the follower runs inside the ego's circle), so the
payload's yaw is not the direction it moves in, and ``heading`` drifts by up to 4 cm/s there:
replaying the first shipped ``speed_side`` policy's episodes (S1 at mid height, the dense
0.8 m U-turn and two validation routes), the error of the predicted sideways speed has an RMS
of 0.005-0.008 m/s with ``midpoint`` and 0.012-0.031 with ``heading`` (mean over the U-turn
-0.0007 against -0.019 m/s); with S2 at full height 0.018-0.029 against 0.025-0.046.
A policy trained with it (one seed, policies/TRAINING_LOG.md) went wide on the 0.1 m-spaced
U-turn far less (CTE max 0.086-0.106 m on validation against 0.15-0.22 with ``heading``),
but held the payload more yawed in turns; ``heading`` stays the default.

Why ``blend``: replayed open loop (each model's estimate run with its own memory on the
inputs of recorded episodes), ``midpoint`` cuts the share of time the side is wrong on
0.1 m-spaced gentle arcs (0.58-0.77 with ``heading`` to 0.08-0.16), but raises it in dense
0.8 m U-turns with S2 (0.22-0.30 in three of the four, against 0.00-0.11); ``blend`` keeps
midpoint's share on the arcs (0.07-0.16) and has 0.00-0.02 in those U-turns
(policies/TRAINING_LOG.md).
Known limit of both (two seeds of blend, one of midpoint, measured): a motion model that is
right keeps a wrong first guess. Started d off the path, the wrong guess is 2d from the
truth; the estimate then moves with the payload and keeps that error, which ``FLIP`` (6 cm)
does not catch when d is under 3 cm (from larger starts, the estimate running ahead in the
return leaves 1-4 cm), so the policy settles its estimate on the path and the payload up to
5.7 cm off it for good. ``heading`` under-predicts the sideways motion of a
return (the pair crabs), the estimate stays cut to e_c, and the side flips: the
``heading`` policy shipped until 2026-12-25 is back from 3-15 cm starts on either side
within 4.6 s.
``start="probation"`` (:func:`side_state`) catches the wrong guess: the two blend policies
trained with it are back from 29-32 of those 32 starts by 5 s (the blend ones: 16-23), but
track worse on paths of 0.1 m spacing and in the U-turns, where probation never runs (as
two of four blend seeds trained without it do, policies/TRAINING_LOG.md), so ``guess``
stays the default. Exported with probation (``python -m app.rl.policy_export
--side-start``), the four blend policies trained with ``guess`` are back from 27-32 of the
32 (with ``guess``: 16-26), the same network and the same results on every route that
starts on the path. The shipped paper policy (the blend recipe on a four-times training
set, seed 4) is exported so too: back from 31 of the 32 by 4.8 s, one ended (robot distance).

Every function works on numpy arrays and on torch tensors (the exported network), so
training, evaluation and the ONNX compute the same numbers.
"""

from __future__ import annotations

import numpy as np

from app.sim.world import CONTROL_DT

SCALE = 0.5  # v_fx - v_fy = SCALE * estimate; |estimate| <= e_c < 0.5 m (the episode limit)
SPEED_GAIN = 0.8  # payload sideways speed / (v_e sin(-e_h)): slopes 0.73-0.87 fitted on runs
FLIP = 0.06  # m: e_c this much over the predicted offset means the side was wrong
SIDE_MOTIONS = ("heading", "midpoint", "blend")  # the prediction's model of the payload's motion
# rad: ``blend`` moves from midpoint to heading as |yaw_e - yaw_f| (input 14) crosses this
# range; the pair in a 0.8 m turn holds about 0.69 rad, on an arc of 2 m radius 0.28.
BLEND_RANGE = (0.45, 0.6)
# How the first step's guess of the side is held (:func:`side_state`): ``guess``, like any
# later estimate; ``probation``, carried in a band of its own (|memory| >= ``BAND``) and
# flipped once e_c exceeds twice the estimate by ``PROBATION_FLIP``, until e_c is under
# ``CONFIRM``.
SIDE_STARTS = ("guess", "probation")
BAND = 0.5  # m, above any estimate (|estimate| <= e_c < 0.5 m, the episode limit)
PROBATION_FLIP = 0.01  # m: on probation e_c over twice the estimate plus this flips the side
CONFIRM = 0.007  # m: e_c under this ends the probation (a wrong side is then < 1.4 cm off)
# The paper node's inputs this reads (app.task.OBS_NAMES).
_E_H, _E_C, _V_E, _V_FX, _V_FY, _YAW_EP, _YAW_PF, _YAW_EF = 1, 2, 3, 5, 6, 8, 9, 14


def _xp(a):
    if isinstance(a, np.ndarray):
        return np
    import torch

    return torch


def remembered(obs):
    """Last step's memory, read back from the node's previous (v_fx, v_fy): the estimate,
    or with ``--side-start probation`` a guess on probation, ``BAND`` further from zero."""
    return (obs[..., _V_FX] - obs[..., _V_FY]) / SCALE


def sideways_speed(obs, motion: str = "heading"):
    """The payload's predicted speed to the left of the path (m/s) under the last command."""
    xp = _xp(obs)
    e_h, v_e = obs[..., _E_H], obs[..., _V_E]
    if motion not in SIDE_MOTIONS:
        raise ValueError(f"side motion {motion!r}: one of {', '.join(SIDE_MOTIONS)}")
    heading = -SPEED_GAIN * v_e * xp.sin(e_h)
    if motion == "heading":
        return heading
    # yaw_e - desired = (yaw_e - yaw_p) - e_h; yaw_f - desired = -(yaw_p - yaw_f) - e_h
    ego, follower = obs[..., _YAW_EP] - e_h, -obs[..., _YAW_PF] - e_h
    midpoint = 0.5 * v_e * (xp.sin(ego) + xp.sin(follower))
    if motion == "midpoint":
        return midpoint
    low, high = BLEND_RANGE
    tight = xp.clip((xp.abs(obs[..., _YAW_EF]) - low) / (high - low), 0.0, 1.0)
    return midpoint + tight * (heading - midpoint)


def side_estimate(obs, motion: str = "heading", start: str = "guess"):
    """The signed cross-track estimate (m, + left of the path) from the node's 17 inputs."""
    return side_state(obs, motion, start)[0]


def side_state(obs, motion: str = "heading", start: str = "guess"):
    """(estimate, memory): the signed cross-track estimate and what to carry in
    v_fx - v_fy (``SCALE`` times it) for the next step.

    With ``start="guess"`` the memory is the estimate. With ``"probation"`` the first
    step's guess, and the estimates that follow it, are carried ``BAND`` further from zero
    (the side is the sign) until e_c is under ``CONFIRM``. Meanwhile the side also flips
    when e_c exceeds twice the estimate by ``PROBATION_FLIP``.

    Why: with a motion model that is right, a wrong guess from d off the path stays 2d from
    the truth. The policy then settles the estimate on the path and the payload 2d off it:
    a gap under ``FLIP`` when d < 3 cm (policies/TRAINING_LOG.md). A wrong side has
    e_c = d + D while the estimate is d - D after moving D towards the path, so on
    probation it flips once D > (d + 1 cm) / 3, before the estimate reaches zero. A right
    side has e_c at the estimate, less the model's error. The test is on the ratio, not on
    a fixed gap, because the model's error grows with the distance returned: replayed
    policies that reverse hard (commanded v_e from +0.5 to -0.2 m/s in three steps) ran
    their estimate 1.4 cm ahead of a payload still 5 cm off. A fixed 1.5 cm gap flipped
    them there; a pull of the estimate towards e_c stopped that but held a slow
    controller's wrong side (the reactive one went 13 cm the wrong way from 2 cm right).
    A guess is confirmed only where a wrong side is under 1.4 cm off.
    """
    if start not in SIDE_STARTS:
        raise ValueError(f"side start {start!r}: one of {', '.join(SIDE_STARTS)}")
    xp = _xp(obs)
    z, e_h = obs[..., _E_C], obs[..., _E_H]
    raw = remembered(obs)
    band_from = BAND if start == "probation" else float("inf")  # guess: no band
    on_probation = xp.abs(raw) >= band_from
    prev = xp.where(on_probation, raw - xp.where(raw >= 0, BAND, -BAND), raw)
    moved = prev + CONTROL_DT * sideways_speed(obs, motion)
    size = xp.abs(moved)
    left = moved >= 0
    flip = (z - size > FLIP) | (on_probation & (z > 2 * size + PROBATION_FLIP))
    size = xp.where((size > z) | flip, z, size)
    estimate = xp.where(left != flip, size, -size)
    first = raw == 0  # the node's previous action is all zeros: no side known yet
    estimate = xp.where(first, xp.where(e_h < 0, -z, z), estimate)  # odd: keeps the mirror
    if start == "guess":
        return estimate, estimate
    held = xp.clip(estimate, -0.999 * BAND, 0.999 * BAND)  # stays out of the band
    band = xp.where(estimate >= 0, BAND, -BAND)
    return estimate, xp.where((on_probation | first) & (z >= CONFIRM), held + band, held)


def split(half, estimate, limit: float):
    """(v_fx, v_fy) with ``v_fx + v_fy = 2 half`` and ``v_fx - v_fy = SCALE estimate``, both
    inside +/-``limit`` (the node's clip, which must not touch the difference): ``half`` is
    clamped to what the difference leaves."""
    xp = _xp(half)
    diff = 0.5 * SCALE * estimate
    room = limit - xp.abs(diff)
    half = xp.maximum(xp.minimum(half, room), -room)
    return half + diff, half - diff
