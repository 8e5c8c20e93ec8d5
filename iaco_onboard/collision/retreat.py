"""Backing out of a band along the trail already driven (RETREAT; beyond the paper).

A rover inside a route's band (:mod:`.geometry`) that can neither go on clear of every
track nor stand clear (:mod:`.joint`) backs out along its trail (rover first, then older
positions, m) to the first trail point ``retreat_margin_m`` outside every band, at
``retreat_speed_m_s`` after a lag (braking, setting off backwards), standing at the
follower's sharp vertices to turn (:func:`corner_dwells`), then standing at its end for
``RETREAT_HOLD_S``; the retreat is scored as the joint passage is (worst margin, m).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .geometry import XY, Polyline, band_mask
from .hazard import Hazard, worst_margin
from .params import SIM_STEP_S, CollisionModel

#: Backing out along the trail, each sharp vertex costs this (s) on top of the turn.
CORNER_SLOWDOWN_S = 0.5
#: A retreat's end must stay clear this long (s) after the rover gets there.
RETREAT_HOLD_S = 1.0


def corner_dwells(poly: Polyline, params: CollisionModel) -> list[tuple[float, float]]:
    """(arc length, seconds lost) of the path's sharp vertices: the follower drives to a
    vertex turning by more than ``corner_angle_rad``, turns and sets off again."""
    out = []
    for i in range(1, len(poly.p) - 1):
        a, b = poly.seg[i - 1], poly.seg[i]
        la, lb = poly.seg_len[i - 1], poly.seg_len[i]
        if la <= 1e-9 or lb <= 1e-9:
            continue
        turn = math.acos(max(-1.0, min(1.0, float(np.dot(a, b) / (la * lb)))))
        if turn > params.corner_angle_rad:
            out.append((float(poly.cum[i]), turn / params.corner_yaw_rate_rad_s + CORNER_SLOWDOWN_S))
    return out


def rover_arc_at(ts, v_r: float, lag_s: float, dwells: Sequence[tuple[float, float]] = ()) -> np.ndarray:
    """Arc length (m) the rover has driven at times ``ts`` (s from now): V_R after losing
    ``lag_s``, standing ``dwell`` seconds at each (arc length, dwell) corner."""
    ts = np.atleast_1d(np.asarray(ts, dtype=float))
    knots_t, knots_s = [0.0, lag_s], [0.0, 0.0]
    for s_c, dw in sorted(dwells):
        if s_c <= 0:
            continue
        t_c = knots_t[-1] + (s_c - knots_s[-1]) / v_r
        knots_t += [t_c, t_c + dw]
        knots_s += [s_c, s_c]
    t_end = float(np.max(ts)) if len(ts) else 0.0
    if t_end > knots_t[-1]:
        knots_t.append(t_end)
        knots_s.append(knots_s[-1] + (t_end - knots_t[-2]) * v_r)
    return np.interp(ts, knots_t, knots_s)


def plan_retreat(trail: Polyline | None, hazards: Sequence[Hazard], params: CollisionModel,
                 lag_s: float) -> tuple[tuple[XY, ...], float, int | None] | None:
    """Backing out along the trail already driven (``trail``: rover first, then older
    positions): to the first trail point ``retreat_margin_m`` outside every band, at
    ``retreat_speed_m_s`` after ``lag_s``, then standing there ``RETREAT_HOLD_S``.
    Returns (waypoints rover-first, worst margin as :func:`.hazard.worst_margin`, its track) or
    None when the trail never leaves the bands."""
    p = params
    if trail is None or p.retreat_speed_m_s <= 0 or trail.total <= 0 or not hazards:
        return None
    step = 0.05
    ss = np.arange(0.0, trail.total + step, step)
    ss = np.minimum(ss, trail.total)
    out = ~band_mask(trail.point_at(ss), hazards, p.retreat_margin_m)
    idx = np.nonzero(out)[0]
    if len(idx) == 0:
        return None
    s_back = float(ss[int(idx[0])])
    k = int(np.searchsorted(trail.cum, s_back, side="left"))
    end = trail.point_at(s_back)[0]
    wps = [tuple(map(float, q)) for q in trail.p[:k]] + [(float(end[0]), float(end[1]))]
    if len(wps) < 2:
        wps = [tuple(map(float, trail.p[0])), (float(end[0]), float(end[1]))]
    v = p.retreat_speed_m_s
    # the follower stops and turns at the trail's sharp vertices (a turn in place left one)
    dwells = [(sc, dw) for sc, dw in corner_dwells(trail, p) if 0 < sc < s_back]
    t_end = lag_s + s_back / v + sum(dw for _, dw in dwells)
    ts = np.arange(0.0, t_end + RETREAT_HOLD_S + SIM_STEP_S, SIM_STEP_S)
    arc = np.clip(rover_arc_at(ts, v, lag_s, dwells), 0.0, s_back)
    rov = trail.point_at(arc)
    worst, who = worst_margin(rov, ts, hazards)
    return tuple(wps), worst, who
