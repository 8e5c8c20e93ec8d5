"""Backing out of a band along the trail already driven (RETREAT; beyond the paper).

A rover inside a route's band (:mod:`.geometry`) that can neither go on clear of every
track nor stand clear (:mod:`.joint`) backs out along its trail (rover first, then older
positions, m) to the first trail point ``retreat_margin_m`` outside every band, driven as
the follower drives (:func:`retreat_drive`: the rover model of :mod:`.rover`, at up to
``retreat_speed_m_s`` after a lag for braking), then standing at its end for
``RETREAT_HOLD_S``; the retreat is scored as the joint passage is (worst margin, m).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .geometry import XY, Polyline, band_mask
from .hazard import Hazard, worst_margin
from .params import SIM_STEP_S, CollisionModel
from .rover import Drive, follower_drive, sharp_vertices

#: A retreat's end must stay clear this long (s) after the rover gets there.
RETREAT_HOLD_S = 1.0


def retreat_drive(trail: Polyline, s_back_m: float, params: CollisionModel, lag_s: float) -> Drive:
    """Knots (t s from now, arc length m along ``trail``) of backing out to ``s_back_m``:
    standing for ``lag_s`` (braking, setting off backwards), then as the follower drives a
    path (:func:`.rover.follower_drive`, the one model of the rover's drive) from standstill
    at up to ``retreat_speed_m_s``, turning in place at the trail's sharp vertices, stopping
    at the end."""
    p = params
    corners = sharp_vertices(trail, p.corner_angle_rad)
    t, s = follower_drive(corners, 0.0, s_back_m, 0.0, p.retreat_speed_m_s, p, p.start_accel_m_s2)
    return np.concatenate([[0.0], t + lag_s]), np.concatenate([[0.0], s])


def plan_retreat(trail: Polyline | None, hazards: Sequence[Hazard], params: CollisionModel,
                 lag_s: float) -> tuple[tuple[XY, ...], float, int | None] | None:
    """Backing out along the trail already driven (``trail``: rover first, then older
    positions): to the first trail point ``retreat_margin_m`` outside every band, at
    up to ``retreat_speed_m_s`` after ``lag_s`` (:func:`retreat_drive`), then standing there
    ``RETREAT_HOLD_S``.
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
    tk, sk = retreat_drive(trail, s_back, p, lag_s)
    ts = np.arange(0.0, float(tk[-1]) + RETREAT_HOLD_S + SIM_STEP_S, SIM_STEP_S)
    arc = np.interp(ts, tk, sk)
    rov = trail.point_at(arc)
    worst, who = worst_margin(rov, ts, hazards)
    return tuple(wps), worst, who
