"""Hazards: the moving motion hypotheses as the joint tests see them, and margins to them.

One :class:`Hazard` per motion hypothesis (:class:`.prediction.Hypothesis`) of every
confirmed track or lost route, followed for at least ``MIN_TRACK_AGE_S``, that is not stationary: its
predicted motion, the paper's clearance ``(Dr + Do) / 2``, its band half-width
(:meth:`ExecutiveParams.band_m`) and its Eq 5 wait T_RW.  A *margin* is a predicted
distance (m) minus that track's clearance: negative is a collision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .cases import eq5_wait_s
from .geometry import XY
from .params import MIN_TRACK_AGE_S, CollisionModel
from .prediction import Hypothesis, ObstacleMotion


@dataclass(frozen=True)
class Hazard:
    """One confirmed moving track as the joint tests see it: its motion, its clearance
    ``(Dr + Do) / 2`` and its band half-width ``clearance + wait_margin_m``."""

    track_id: int
    motion: ObstacleMotion
    clearance_m: float
    band_m: float
    t_rw_s: float


def hazards(hypotheses: Sequence[Hypothesis], p: CollisionModel) -> list[Hazard]:
    """One hazard per moving motion hypothesis followed long enough to predict."""
    out = []
    for h in hypotheses:
        if h.followed_s < MIN_TRACK_AGE_S:
            continue
        m = h.motion
        if m.kind == "stationary":
            continue
        do = p.obstacle_diameter_m(h.diameter_m)
        clr = p.clearance_m(do)
        t_rw = eq5_wait_s(p.rover_diameter_m, p.rover_speed_m_s, do, m.speed_m_s)
        out.append(Hazard(h.track_id, m, clr, p.band_m(clr), t_rw))
    return out


def worst_margin(rover_xy: np.ndarray, ts: np.ndarray, hazards: Sequence[Hazard]) -> tuple[float, int | None]:
    """Worst predicted margin (m: distance minus that track's clearance, negative = a
    collision) between the rover at ``rover_xy`` ((n, 2) at times ``ts``, or (1, 2) standing)
    and every hazard at those times, and the id of the track that sets it (inf, None: none)."""
    worst, who = math.inf, None
    for h in hazards:
        m = float(np.min(np.hypot(*(rover_xy - h.motion.positions(ts)).T))) - h.clearance_m
        if m < worst:
            worst, who = m, h.track_id
    return worst, who


def standing_margin(rover: XY, hazards: Sequence[Hazard], horizon_s: float, step_s: float) -> tuple[float, int | None]:
    """Worst predicted margin (as :func:`.joint.joint_passage`) of a rover standing still."""
    ts = np.arange(0.0, horizon_s + step_s, step_s)
    return worst_margin(np.asarray(rover, dtype=float)[None, :], ts, hazards)
