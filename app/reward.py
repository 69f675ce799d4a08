"""The rewards (``--reward paper`` or ``precise``) and the failure limits they penalise.

:class:`app.task.PathTask` computes every term from the errors and poses it measures, for
training, evaluation and the app alike; training logs each term (``reward_terms``).
"""

from __future__ import annotations

import numpy as np

from app.arrays import namespace
from app.sim.world import ACTION_LIMITS, SimConfig

DISTANCE_LIMITS = (0.5, 1.75)
FORMATION_DISTANCE = SimConfig.spacing  # m: the robots' distance at a reset (0.55)
FORMATION_SCALE = 0.03  # m: the reward's formation term halves 2 cm off it
# m: --closing-scale, the formation term's scale below FORMATION_DISTANCE (default the same);
# policies that failed with the term failed at the 0.5 m limit (0.495-0.499), never at 1.75.
CLOSING_SCALE_RANGE = (0.005, 0.1)
# rad: the balance term (reward_terms) is 0.37 at 0.1 rad of imbalance. Why the term: the
# payload turns on the robots' backs only by slipping, and in a steady turn it keeps the
# yaw the entry left it. Paper-layout policies turned the ego in first and the payload
# stayed with the follower (yaw_e - yaw_p = 0.46, yaw_p - yaw_f = 0.20 rad in a 0.8 m
# turn, against 0.33 each on the path): 0.13 rad behind the path for the whole turn, with
# proportional or integrated yaw rates alike (--yaw-rate delta). The heading term pays for
# that only over the turn; the imbalance shows on the step that causes it.
BALANCE_SCALE = 0.1
# rad: the heading term (reward_terms, --heading-weight) is 0.37 at 0.05 rad, the bar's HE.
# The precise tracking term's own heading factor is half as steep (half of it decays over
# 0.3 rad), and paper-layout policies held 0.08-0.09 rad through steady turns under it.
HEADING_SCALE = 0.05
# m/s: the precise reward pays for speed along the path up to this (--speed-cap). The
# default is the ego's speed limit; trained policies then carry the payload at 0.45-0.5 m/s.
# A paper-layout run capped at 0.35 tracked worse, not better (policies/TRAINING_LOG.md).
SPEED_CAP = float(ACTION_LIMITS[0])
SPEED_CAP_RANGE = (0.1, SPEED_CAP)
FAILURE_PENALTY = 10.0  # the precise reward's cost of a failed step (drop, off path, distance)
FAILURE_PENALTY_RANGE = (0.0, 100.0)
REWARDS = ("paper", "precise")
# The precise reward's settings: (name, range, default, unit); the paper's takes the defaults.
PRECISE_SETTINGS = (
    *((name, (0.0, 1.0), 0.0, "") for name in ("distance_weight", "balance_weight",
                                                "heading_weight")),
    ("speed_cap", SPEED_CAP_RANGE, SPEED_CAP, " m/s"),
    ("failure_penalty", FAILURE_PENALTY_RANGE, FAILURE_PENALTY, ""),
    ("closing_scale", CLOSING_SCALE_RANGE, FORMATION_SCALE, " m"),
)
PRECISE_NAMES = tuple(name for name, *_ in PRECISE_SETTINGS)  # reward_terms' keywords


def precise_settings(source) -> dict[str, float]:
    """The precise reward's settings read off ``source`` (a TaskConfig, EnvConfig or the
    train CLI's arguments: each has them under the same names), for reward_terms or
    TaskConfig."""
    return {name: getattr(source, name) for name in PRECISE_NAMES}


def reward_terms(kind: str, *, e_c, e_h, geo_cte, geo_he, v_forward, v_along, action,
                 prev_action, d_r, dropped, off_path, imbalance=0.0,
                 distance_weight: float = 0.0, balance_weight: float = 0.0,
                 heading_weight: float = 0.0, speed_cap: float = SPEED_CAP,
                 failure_penalty: float = FAILURE_PENALTY,
                 closing_scale: float = FORMATION_SCALE) -> dict[str, np.ndarray]:
    """Every term of the chosen reward, and ``total`` (what PPO gets).

    ``paper``: the paper's code exactly: 4 exp(-7 e_c) exp(-3 |e_h| / pi) v_payload
    exp(-0.05 |a - a_prev|) - 4 [bad distance] - 10 [dropped] - 10 [off path], clipped at
    zero; v_payload is the payload's forward speed in its own frame. The clip makes the
    penalties inert whenever the positive part is small, and exp(-7 e_c) is still 81% of
    its maximum at 3 cm: it rewards speed, not precision.

    ``precise``: reward per metre carried along the path, steep at the centimetre scale
    and still shaped far from it: 4 v_along (0.2 + 0.8 T_c T_h) exp(-0.05 |a - a_prev|) with
    T_c = 0.5 exp(-|e_c| / 0.02) + 0.3 exp(-|e_c| / 0.1) + 0.2 exp(-|e_c| / 0.3) and
    T_h = 0.5 exp(-|e_h| / 0.05) + 0.5 exp(-|e_h| / 0.3), on the geometric errors (the true
    distance to the polyline, so 0.1 m-spaced paths are not penalised for the paper metric's
    floor), minus ``failure_penalty`` (FAILURE_PENALTY) on any failure, not clipped. (A
    single exp(-|e_c| / 0.02) left no signal beyond 10 cm, and PPO did not learn to come
    back to the path.)

    Each weight w (precise only) scales the positive part by 1 - w + w T for its term T,
    logged for both rewards: ``distance_weight``, ``formation`` T_d (formation_term; the
    robots start 0.55 m apart and fail at 0.5; without it, policies closed from 0.55 to
    0.50 m over 11 s while tracking to a centimetre); ``balance_weight``, ``balance``
    T_b = exp(-|imbalance| / BALANCE_SCALE), imbalance = (yaw_e - yaw_p) - (yaw_p - yaw_f)
    (inputs 8 and 9; why: BALANCE_SCALE); ``heading_weight``, ``heading`` T_e =
    exp(-|geo_he| / HEADING_SCALE). ``speed_cap`` (precise only; SPEED_CAP) clips v_along:
    no pay for going faster than it.
    """
    xp = namespace(d_r, action)
    smooth = xp.exp(-0.05 * xp.linalg.norm(action - prev_action, axis=1))
    bad_distance = xp.asarray((d_r <= DISTANCE_LIMITS[0]) | (d_r >= DISTANCE_LIMITS[1]), float)
    dropped, off_path = xp.asarray(dropped, float), xp.asarray(off_path, float)
    formation = formation_term(d_r, closing_scale)
    balance = xp.exp(-xp.abs(xp.asarray(imbalance)) / BALANCE_SCALE) * xp.ones_like(formation)
    heading = xp.exp(-xp.abs(geo_he) / HEADING_SCALE)
    if kind == "paper":
        track = xp.exp(-7.0 * xp.abs(e_c)) * xp.exp(-3.0 * xp.abs(e_h) / np.pi)
        positive = 4.0 * track * v_forward * smooth
        penalty = 4.0 * bad_distance + 10.0 * dropped + 10.0 * off_path
        before_clip = positive - penalty
        total = xp.maximum(before_clip, 0.0)
    else:
        ec, eh = xp.abs(geo_cte), xp.abs(geo_he)
        track = ((0.5 * xp.exp(-ec / 0.02) + 0.3 * xp.exp(-ec / 0.1) + 0.2 * xp.exp(-ec / 0.3))
                 * (0.5 * xp.exp(-eh / 0.05) + 0.5 * xp.exp(-eh / 0.3)))
        positive = (4.0 * xp.clip(v_along, -speed_cap, speed_cap) * (0.2 + 0.8 * track) * smooth
                    * _shares((distance_weight, formation), (balance_weight, balance),
                              (heading_weight, heading)))
        failed = xp.maximum(xp.maximum(bad_distance, dropped), off_path)
        penalty = failure_penalty * failed
        total = before_clip = positive - penalty
    return {"track": track, "speed": v_forward if kind == "paper" else v_along,
            "smooth": smooth, "formation": formation, "balance": balance, "heading": heading,
            "positive": positive,
            "penalty_bad_distance": bad_distance, "penalty_dropped": dropped,
            "penalty_off_path": off_path, "before_clip": before_clip, "total": total}


def formation_term(d_r, closing_scale: float = FORMATION_SCALE):
    """T_d = exp(-|d_r - FORMATION_DISTANCE| / scale): FORMATION_SCALE when the robots are
    farther apart than they start, ``closing_scale`` (--closing-scale) when closer."""
    gap = d_r - FORMATION_DISTANCE
    xp = namespace(gap)
    return xp.exp(-xp.where(gap < 0, -gap / closing_scale, gap / FORMATION_SCALE))


def _shares(*weighted):
    """The product of 1 - w + w T over (weight w, term T) pairs."""
    out = 1.0
    for w, term in weighted:
        out = out * (1.0 - w + w * term)
    return out
