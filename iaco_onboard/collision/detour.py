"""Detours (Li & Wang 2020, Section 3.2.2, Case 3: "the robot path is used to plan the local
sub-goal mode"): a local path round the conflict area, rejoining the global path past it.

The injected planner (``planner(grid, start_cell, goal_cell) -> PlanResult``) plans on a
grid with the conflict area blocked: every cell whose centre is closer than ``reach`` to
the obstacle's swept route segment — its end farther from the rover (the less certain
one) pushed on by ``DETOUR_FAR_END_EXTEND_M``, and the routes of the track's other motion
hypotheses — or to the obstacle itself; when that seals the map only the obstacle, the
C1..C2 cells and the route within ``DETOUR_OBSTACLE_BLOCK_M`` of the obstacle.  ``reach``
is first the clearance ``(Dr + Do) / 2``, then the route's band (clearance +
``wait_margin_m``): a detour at the clearance is taken only when the rover, driven along
it as the follower drives (:mod:`.rover`), keeps off the predicted obstacle what the joint
passage test wants for entering a band (one beside the route would be held at the band's
edge while the obstacle goes to and fro).  The sub-goal is the first free core path cell
past C2 (or 2 / 4 m further on) that lies as far off the whole route as ``reach``; the
rover's own cell is opened for the search when the grid blocks it, but is no sub-goal then.  It returns
the detour waypoints (m, map frame), the index of the remaining path where it rejoins, the
sub-goal and the planning time (s on the injected ``clock``, the shell's wall clock:
reported, never decided on; None without a clock).

Grids: the roomy ``base_grid`` (the static map inflated by Dr/2 + a margin) is the base,
never the tight planning grid when it is given (a zero-margin corridor grazes walls);
``fine_grid`` (that roomy map on finer cells, same origin and extent) replaces it when
given, and a detour on it is shortened from the rover's own position with exact distances
— ``body_clearance_m`` off ``static_grid``, the blocking reach off the route — not
cell by cell.  The planner runs once per blocked grid, start and sub-goal: a WAIT hold
re-plans every scan, and a hit returns what the planner returned for the same question.
"""

from __future__ import annotations

import collections
import math
from typing import Callable, Sequence

import numpy as np

from ..grid import Cell, OccupancyGrid, point_segment_distance, pull_taut, segment_clearance_m, \
    shorten_with_clearance, supercover_cells
from ..planners.base import PlanResult
from ..planners.smoothing import shorten
from .cases import Obstacle
from .geometry import XY, Polyline, path_cells
from .joint import ENTRY_HYSTERESIS_M
from .params import SIM_STEP_S
from .rover import drive_path, passage_min_distance
from .scene import Scene

#: When blocking the whole route seals the map, the route is blocked this far (m) either side of the obstacle.
DETOUR_OBSTACLE_BLOCK_M = 1.5
#: The route's end farther from the rover (the less certain one) is blocked this far (m) beyond it.
DETOUR_FAR_END_EXTEND_M = 1.5


def _same_extent(a: OccupancyGrid, b: OccupancyGrid) -> bool:
    """Same origin and the same map, in cells a whole number of times finer or coarser
    (compared by cell counts: ``n * (res / 3)`` need not equal ``n * res / 3`` in floats)."""
    if not (math.isclose(a.origin_xy_m[0], b.origin_xy_m[0], abs_tol=1e-9)
            and math.isclose(a.origin_xy_m[1], b.origin_xy_m[1], abs_tol=1e-9)):
        return False
    fine, coarse = (a, b) if a.resolution_m <= b.resolution_m else (b, a)
    k = round(coarse.resolution_m / fine.resolution_m)
    return (k >= 1 and math.isclose(k * fine.resolution_m, coarse.resolution_m, rel_tol=1e-9)
            and fine.shape == (k * coarse.rows, k * coarse.cols))


def _far_end_extended(a: XY, b: XY, rover: XY, extend_m: float) -> tuple[XY, XY]:
    """Route segment a-b with its end farther from ``rover`` pushed on by ``extend_m``."""
    ea, eb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    seg_len = float(np.hypot(*(eb - ea)))
    if seg_len > 1e-6 and extend_m > 0:
        u_ab = (eb - ea) / seg_len
        if math.dist(rover, tuple(eb)) >= math.dist(rover, tuple(ea)):
            eb = eb + extend_m * u_ab
        else:
            ea = ea - extend_m * u_ab
    return (float(ea[0]), float(ea[1])), (float(eb[0]), float(eb[1]))


def _shorten_clear_of(xy: np.ndarray, static: OccupancyGrid, body_m: float, keepout: Sequence[tuple[XY, XY]],
                      reach_m: float, step_m: float = 0.05) -> np.ndarray:
    """:func:`pull_taut` for a detour's waypoints ``xy`` (m, the rover first): a shortcut is
    taken when it keeps ``body_m`` off the static map's cells (exact,
    :func:`segment_clearance_m`) and every point of it (sampled every ``step_m``) keeps
    ``reach_m`` off each keep-out segment (the obstacle, its route: points are segments of
    length 0)."""

    def clear(a_xy: np.ndarray, b_xy: np.ndarray) -> bool:
        if segment_clearance_m(static, a_xy, b_xy, search_m=body_m + static.resolution_m) < body_m:
            return False
        n = max(2, int(math.ceil(math.dist(a_xy, b_xy) / step_m)) + 1)
        samples = a_xy[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (b_xy - a_xy)[None, :]
        return float(_keepout_distance(samples, keepout).min()) >= reach_m

    return pull_taut(xy, clear)


def _keepout_distance(pts: np.ndarray, keepout: Sequence[tuple[XY, XY]]) -> np.ndarray:
    """Distance (m) from each of the (n, 2) points to the nearest keep-out segment."""
    return np.min([point_segment_distance(pts, k0, k1) for k0, k1 in keepout], axis=0)


class Detours:
    """The detour planner (``planner``; None: no detours, frontal conflicts WAIT), its
    grids (module docstring; None: not given), the clearance (m) a shortened detour keeps
    off the static map (``body_clearance_m``; 0: none), the ``clock`` (s) its planning time
    is measured on (None: not measured) and its cache; ``plans`` counts the detours planned
    (adopted or not)."""

    CACHE_SIZE = 32

    def __init__(self, planner=None):
        self.planner = planner
        self.base_grid: OccupancyGrid | None = None
        self.fine_grid: OccupancyGrid | None = None
        self.static_grid: OccupancyGrid | None = None
        self.body_clearance_m = 0.0
        self.clock: Callable[[], float] | None = None
        self.plans = 0
        self._cache: collections.OrderedDict = collections.OrderedDict()

    def _cached(self, g: OccupancyGrid, start: Cell, goal: Cell) -> PlanResult:
        key = (self.planner, g.shape, g.resolution_m, g.origin_xy_m, np.packbits(g.occupied).tobytes(), start, goal)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        result = self.planner(g, start, goal)
        self._cache[key] = result
        if len(self._cache) > self.CACHE_SIZE:
            self._cache.popitem(last=False)
        return result

    def plan(self, sc: Scene, ob: Obstacle, s_end: float, block_cells=()) -> tuple[tuple | None, str]:
        """The conflict area blocked for the detour, inflated by the clearance and then by
        the band (module docstring): first the obstacle's whole swept route and its cell;
        when that seals the map (a corridor), only the stretch C1..C2 (``block_cells``), the
        obstacle's cell and its route within ``DETOUR_OBSTACLE_BLOCK_M`` of it.  Up to three
        sub-goals each: the first free path cell past C2 as far off the whole route as the
        attempt keeps (clearance or band), then 2 m and 4 m further on."""
        p, rover, poly, rs, pts, grid = sc.params, sc.rover, sc.poly, sc.path_cells, sc.pts, sc.grid
        motion, clr = ob.motion, ob.clearance_m
        if self.planner is None:
            return None, "no detour planner configured"
        self.plans += 1
        t0 = self.clock() if self.clock is not None else None
        start = grid.xy_to_cell(*rover)
        if not grid.is_free(start):
            return None, f"the rover's cell {start} is not free in the static grid"
        here = np.asarray(motion.positions(0.0)[0])
        legs = motion.swept_segments()
        swept = list(dict.fromkeys(c for a, b in legs for c in supercover_cells(grid.xy_to_cell(*a),
                                                                               grid.xy_to_cell(*b))))
        full = [grid.xy_to_cell(*here)] + swept
        near = [grid.xy_to_cell(*here)] + list(block_cells) + \
            [c for c in swept if math.dist(grid.cell_center_xy(c), here) <= DETOUR_OBSTACLE_BLOCK_M]
        msgs = []
        # the roomy base (static map inflated by Dr/2 + margin: no zero-margin corridors), on
        # finer cells when there is one (a gap narrower than a map cell between a wall and the
        # band is open there), else the planning grid itself
        roomy = self.base_grid
        if self.fine_grid is not None and _same_extent(self.fine_grid, grid):
            roomy = self.fine_grid
        bases = [b for b in (roomy, grid) if b is not None and _same_extent(b, grid)]
        bases = bases[:1]  # never the tight grid after a roomy one: a zero-margin corridor grazes walls
        # each keep-out (full, then near) first at the clearance, then at the route's band: a
        # detour at the clearance may run beside the route, where the passage test holds the
        # rover at the band's edge while the obstacle goes to and fro; it is taken only when
        # the rover, driven along it (:mod:`.rover`), keeps what the joint test wants to enter
        reaches = (clr - 1e-9, p.band_m(clr) - 1e-9)
        attempts = [(reach, base, cells) for cells in ((full, near) if block_cells else (full,))
                    for reach in reaches for base in bases]
        # the route's end farther from the rover is the less certain one (seen at long range,
        # or the sensor's range limit taken for a turn): blocked a little beyond it
        # (a circuit has no far end: it is seen come back round)
        route = legs if motion.kind == "circuit" else [_far_end_extended(*legs[0], rover, DETOUR_FAR_END_EXTEND_M)]
        siblings = [_far_end_extended(sa, sb, rover, DETOUR_FAR_END_EXTEND_M) for sa, sb in ob.siblings
                    if (sa, sb) not in legs]
        # what the rover's centre keeps ``reach`` off, as segments (a point is one of length 0):
        # the whole route (full: its far end extended, the other hypotheses' routes too) and
        # the obstacle; or (near) the obstacle, the conflict stretch's cells and the route
        # within DETOUR_OBSTACLE_BLOCK_M of it
        hx = (float(here[0]), float(here[1]))
        keep_full = list(route) + [(hx, hx)] + siblings
        keep_near = [(hx, hx)] + [(q, q) for q in (tuple(map(float, grid.cell_center_xy(c))) for c in block_cells)]
        u_here = motion.u0_m if motion.kind == "circuit" else \
            float(np.dot(here - np.asarray(motion.a), np.asarray(motion._dir())))
        near_route = motion.route_points(u_here - DETOUR_OBSTACLE_BLOCK_M, u_here + DETOUR_OBSTACLE_BLOCK_M)
        keep_near += list(zip(near_route[:-1], near_route[1:]))
        geometry: dict[int, tuple] = {}
        for reach, base, cells in attempts:
            if id(base) not in geometry:
                # cell centres (map frame) of this base, their distances to the whole route
                # and the obstacle, and the path's cells on it
                centres = base.all_cells_center_xy()
                base_rs = rs if base.resolution_m == grid.resolution_m else path_cells(base, poly)
                geometry[id(base)] = (centres, _keepout_distance(centres, keep_full), base_rs)
            centres, to_route, base_rs = geometry[id(base)]
            start = base.xy_to_cell(*rover)
            # a sub-goal never lies within reach of the whole route, even when only the obstacle's stretch
            # is blocked (near): rejoining the path inside it — e.g. at the route's end cell —
            # leaves the rover riding the band out with the obstacle coming back to that end
            on_band = (to_route < reach).reshape(base.shape)
            # the rover centre must stay clear of the obstacle's body: blocked where a cell
            # centre is closer than ``reach`` to the swept route segment
            # (full) or to the obstacle / the conflict stretch / the route near it (near)
            keepout = keep_full if cells is full else keep_near
            dist = to_route if cells is full else _keepout_distance(centres, keep_near)
            area = (dist < reach).reshape(base.shape)
            blocked = base.occupied | area
            # the planner starts from the rover's cell even when it is blocked (the rover may sit
            # in the inflated margin), but a blocked cell is never a sub-goal: its centre may
            # lie nearer a wall than the body clearance
            combined = blocked.copy()
            combined[start] = False
            candidates = []
            for cell, s, core in base_rs:
                if core and s > s_end and base.in_bounds(cell) and not blocked[cell] and not on_band[cell]:
                    if not candidates or s - candidates[-1][1] >= 2.0:
                        candidates.append((cell, s))
                if len(candidates) >= 3:
                    break
            if not candidates:
                msgs.append("no free path cell past the conflict area for a sub-goal")
                continue
            g = base.with_occupied(combined)
            for cand in candidates:
                r = self._cached(g, start, cand[0])
                if not (r.ok and r.path):
                    msgs.append(f"the planner found none: {r.message or r.status.value}")
                    continue
                detour_xy = self._taut(r, g, cand, rover, grid, keepout, reach)
                if reach < reaches[-1]:
                    held = self._held(sc, ob, detour_xy)
                    if held is not None:
                        msgs.append(f"the detour keeping the clearance passes {held:.2f} m from the obstacle")
                        break
                s_sub = poly.project(g.cell_center_xy(cand[0]))[0]
                # path_xy[i] sits at arc length cum[i + 1] of the polyline [rover] + path_xy
                rejoin = int(np.searchsorted(poly.cum[1:], s_sub + 1e-6, side="left"))
                rejoin = min(rejoin, len(pts))
                return (detour_xy, rejoin, detour_xy[-1], None if t0 is None else self.clock() - t0), ""
        return None, msgs[0] + (f" ({len(msgs)} attempts)" if len(msgs) > 1 else "")

    def _taut(self, res: PlanResult, g2: OccupancyGrid, sub: tuple, rover: XY, grid: OccupancyGrid,
              kept_out: Sequence[tuple[XY, XY]], reach: float) -> tuple:
        """The planned cells ``res.path`` on ``g2`` as shortened waypoints (m), the rover first
        left out."""
        if self.body_clearance_m > 0 and g2.resolution_m < grid.resolution_m and \
                self.static_grid is not None:
            # on fine cells the blocked neighbours of every cell lie a quarter cell away: a
            # shortcut is judged by its true distances to the static map and the blocked area
            # from the rover itself, not its cell's centre: a fine cell's centre may lie nearer
            # a wall than the rover (driving to it can graze the wall)
            xy = g2.cells_center_xy(np.asarray(res.path))
            xy[0] = rover
            taut = _shorten_clear_of(xy, self.static_grid, self.body_clearance_m, kept_out, reach)[1:]
            if not len(taut):   # the sub-goal is the rover's own cell
                taut = g2.cells_center_xy(np.asarray([sub[0]]))
        elif self.body_clearance_m > 0:  # a round body, not a point, must fit the shortcut
            taut = g2.cells_center_xy(np.asarray(shorten_with_clearance(g2, list(res.path), self.body_clearance_m)))
        else:
            taut = g2.cells_center_xy(np.asarray(shorten(g2, list(res.path))))
        return tuple(tuple(map(float, q)) for q in taut)

    @staticmethod
    def _held(sc: Scene, ob: Obstacle, detour_xy: tuple) -> float | None:
        """The closest approach (m) of ``ob``'s motion to the rover driven along the detour
        as the follower drives it (on at V_R, or from standstill), when it is within what
        the joint passage test wants for entering a band (clearance + ``passage_margin_m``
        + :data:`.joint.ENTRY_HYSTERESIS_M`: it would hold the rover); else None."""
        poly = Polyline(np.vstack([np.asarray(sc.rover, dtype=float)[None, :], np.asarray(detour_xy, dtype=float)]))
        worst = min(passage_min_distance(poly, ob.motion, 0.0, poly.total,
                                         drive_path(poly, v0, sc.v_r, sc.params), SIM_STEP_S)
                    for v0 in (sc.v_r, 0.0))
        return worst if worst <= ob.clearance_m + sc.params.passage_margin_m + ENTRY_HYSTERESIS_M else None
