"""Backing out of a band along the trail already driven (RETREAT; beyond the paper).

A rover inside a route's band (:mod:`.geometry`) that can neither go on clear of every
track nor stand clear (:mod:`.joint`) backs out along its trail (rover first, then older
positions, m) to the first trail point ``retreat_margin_m`` outside every band, driven as
the follower drives (:func:`retreat_drive`: the rover model of :mod:`.rover`, at up to
``retreat_speed_m_s`` after a lag for braking), then standing at its end for
``RETREAT_HOLD_S``; the retreat is scored as the joint passage is (worst margin, m).

When the trail never leaves the bands (none kept yet, restarted after an evasion, or
shorter than the way out), :func:`plan_way_out` finds the ways out on the planning grid:
the shortest grid paths (strict moves, free cells of the static map inflated by Dr/2) to
each nearest cell ``retreat_margin_m`` outside every band, up to ``WAY_OUT_SEARCH_M`` away.
Each is driven backwards on the same model, with the turn in place that puts the rover's
back toward it first, and the one with the best margin is the RETREAT.
"""

from __future__ import annotations

import math
import heapq
from typing import Sequence

import numpy as np

from ..grid import MoveRule, OccupancyGrid, step_allowed
from .geometry import XY, Polyline, band_mask
from .hazard import Hazard, worst_margin
from .params import SIM_STEP_S, CollisionModel
from .rover import Drive, follower_drive, sharp_vertices

#: A retreat's end must stay clear this long (s) after the rover gets there.
RETREAT_HOLD_S = 1.0
#: Ways out off the trail are looked for within this grid-path length (m) of the rover.
WAY_OUT_SEARCH_M = 6.0
#: ...and at most this many of them, nearest first, are rolled out.
WAY_OUT_CANDIDATES = 8
#: (m) the stand-in for the rover's heading in a way out's rollout.
FRONT_M = 1e-3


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


def _score(path: Polyline, s_back_m: float, hazards: Sequence[Hazard], params: CollisionModel,
           lag_s: float) -> tuple[float, int | None]:
    """Worst margin (:func:`.hazard.worst_margin`) of backing along ``path`` to ``s_back_m``
    (:func:`retreat_drive`) and standing there ``RETREAT_HOLD_S``."""
    tk, sk = retreat_drive(path, s_back_m, params, lag_s)
    ts = np.arange(0.0, float(tk[-1]) + RETREAT_HOLD_S + SIM_STEP_S, SIM_STEP_S)
    arc = np.interp(ts, tk, sk)
    return worst_margin(path.point_at(arc), ts, hazards)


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
    worst, who = _score(trail, s_back, hazards, p, lag_s)
    return tuple(wps), worst, who


def plan_way_out(grid: OccupancyGrid, rover: XY, yaw_rad: float | None, hazards: Sequence[Hazard],
                 params: CollisionModel, lag_s: float) -> tuple[tuple[XY, ...], float, int | None] | None:
    """The best way out of the bands off the trail (module docstring): (waypoints
    rover-first, worst margin, its track), or None when no cell outside them is within
    ``WAY_OUT_SEARCH_M`` or the rover does not back out.  ``yaw_rad``: the rover's heading
    (None: taken as already facing away from each way out)."""
    p = params
    if p.retreat_speed_m_s <= 0 or not hazards:
        return None
    start = grid.xy_to_cell(*rover)
    if not grid.in_bounds(start):
        return None
    dist = {start: 0.0}
    parent: dict = {start: None}
    heap, ends, done = [(0.0, start)], [], set()
    while heap and len(ends) < WAY_OUT_CANDIDATES:
        d0, cell = heapq.heappop(heap)
        if cell in done:
            continue
        done.add(cell)
        if cell != start and not band_mask(np.asarray([grid.cell_center_xy(cell)]), hazards, p.retreat_margin_m)[0]:
            ends.append(cell)          # the first cell outside the bands on this way: an end
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                nxt = (cell[0] + dr, cell[1] + dc)
                if nxt in done or not grid.in_bounds(nxt):
                    continue
                # strict moves; out of a blocked start cell (the rover beside a wall) orthogonally
                if not (step_allowed(grid, cell, nxt, MoveRule.STRICT)
                        or (cell == start and grid.is_free(nxt) and not (dr and dc))):
                    continue
                d = d0 + grid.resolution_m * math.hypot(dr, dc)
                if d <= WAY_OUT_SEARCH_M and d < dist.get(nxt, math.inf):
                    dist[nxt], parent[nxt] = d, cell
                    heapq.heappush(heap, (d, nxt))
    best = None
    for end in ends:
        cells = [end]
        while parent[cells[-1]] is not None and parent[cells[-1]] != start:
            cells.append(parent[cells[-1]])
        wps = (tuple(map(float, rover)),) + tuple(tuple(map(float, grid.cell_center_xy(c))) for c in reversed(cells))
        pts = np.asarray(wps)
        if yaw_rad is not None and math.isfinite(yaw_rad):
            # a point just ahead of the rover first: the drive then turns in place to put
            # the rover's back toward the way out
            front = pts[0] + FRONT_M * np.array([math.cos(yaw_rad), math.sin(yaw_rad)])
            pts = np.vstack([front[None, :], pts])
        path = Polyline(pts)
        worst, who = _score(path, path.total, hazards, p, lag_s)
        if best is None or worst > best[1] + 1e-9:
            best = (wps, worst, who)
    return best
