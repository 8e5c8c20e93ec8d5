"""Mission geometry and memory, pure core: the path ahead, the trail driven, and paths shaped
for this rover.

Map frame (m); no clock.  The runtime (:mod:`iaco_onboard.runtime`) holds one
:class:`Trail` and one :class:`PathShaper` and decides *when* to use them; what they
compute is here:

* :func:`remaining_path`: the waypoints ahead of an arc length on a polyline.
* :class:`Trail`: the last ``TRAIL_M`` metres driven, a point every ``TRAIL_STEP_M``, for
  the executive's retreat (Li & Wang's paper has none: a back-out along the way the rover
  came).  Backing out along it (:meth:`Trail.back_along`) removes what is backed along,
  and driving forward over that stretch again gives the trail the stretch's own points
  back, not the positions driven.
* :class:`PathShaper`: waypoints from a cell path (shortened where the round body keeps
  its clearance off the static map), joins between a detour's sub-goal and the path that
  keep that clearance, and corners filleted where that clearance allows (a car's to its
  turning radius, a skid rover's to the arc it drives at V_R within its yaw-rate limit).
* :func:`resume_path`: after a back-out, the way forward again.
* The livelock breaker's clock: :class:`ProgressWatch` (no progress for a while); its plan
  round the known routes is :func:`iaco_onboard.plans.replan_when_stuck`.
* :class:`MissionPath`: the mission's path state: the path followed and the progress on
  it, a back-out under way and the way forward after it, the trail and the progress watch;
  what a decision, an evasion or a replan does to them, and which path ahead it refuses
  (:meth:`MissionPath.loop_refusal`: one that could only run in loops).  The runtime says
  what happened (events, recording) and when.
"""

from __future__ import annotations

import math

import numpy as np

from .grid import (MoveRule, OccupancyGrid, fillet_corners, polyline_length, pull_taut,
                   segment_clearance_m, shorten_with_clearance)
from .planners import astar
from .planners.base import PlanResult
from .vehicle import VehicleParams

TRAIL_M = 6.0          # the trail kept for retreats (m)
TRAIL_STEP_M = 0.1


def remaining_path(path_xy: np.ndarray, progress_m: float) -> np.ndarray:
    """The waypoints ahead of arc length ``progress_m`` on a polyline (first row is the
    point at ``progress_m`` itself)."""
    pts = np.asarray(path_xy, dtype=float).reshape(-1, 2)
    if len(pts) < 2:
        return pts.copy()
    seg = np.hypot(*np.diff(pts, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = min(max(progress_m, 0.0), cum[-1])
    i = int(np.searchsorted(cum, s, side="right")) - 1
    i = min(i, len(seg) - 1)
    frac = 0.0 if seg[i] == 0 else (s - cum[i]) / seg[i]
    here = pts[i] + frac * (pts[i + 1] - pts[i])
    return np.vstack([here[None, :], pts[i + 1:]])


def resume_path(back_xy: np.ndarray, ahead_xy: np.ndarray) -> np.ndarray:
    """What to follow once a back-out along ``back_xy`` (rover first) is done: the stretch
    backed along, forwards, then ``ahead_xy`` (the remaining path, its first row the point
    the rover was at) from its second row on."""
    back = np.asarray(back_xy, dtype=float)
    here = np.asarray(ahead_xy, dtype=float).reshape(-1, 2)
    return np.vstack([back[::-1], here[1:]]) if len(here) > 1 else back[::-1].copy()


class Trail:
    """The positions driven, oldest first (``points``; map m)."""

    def __init__(self) -> None:
        self.points: list[tuple[float, float]] = []
        # (the path it replays on, [(arc length on it (m), trail point)]): see extend()
        self._replay: tuple[np.ndarray, list] | None = None

    def restart(self, xy: tuple[float, float] | None = None) -> None:
        """Forget the trail; start it again at ``xy`` (None: empty)."""
        self.points = [] if xy is None else [(float(xy[0]), float(xy[1]))]
        self._replay = None

    def newest_first(self) -> list[tuple[float, float]] | None:
        """The trail from the newest point back (None when empty), as the executive takes it."""
        return self.points[::-1] if self.points else None

    def extend(self, x_m: float, y_m: float, progress_m: float, active_path: np.ndarray | None) -> None:
        """Add the rover's position every ``TRAIL_STEP_M``.  Driving forward again over a
        stretch it backed out along (``progress_m`` on ``active_path``, the path
        :meth:`back_along` was given), the trail gets that stretch's own points back, not
        the positions driven: backing along a trail and following it forward each leave a
        few cm of tracking error, and re-recording them made the trail (and the rover with
        it) creep sideways on every back-out / wait cycle."""
        replay = self._replay
        if replay is not None and active_path is not replay[0]:
            replay = self._replay = None       # replanned, detoured: the stretch is gone
        if replay is not None:
            points = replay[1]
            while points and progress_m + 1e-9 >= points[0][0]:
                self.points.append(points.pop(0)[1])
            if points:
                return
            self._replay = None
        if not self.points or math.hypot(x_m - self.points[-1][0], y_m - self.points[-1][1]) >= TRAIL_STEP_M:
            self.points.append((x_m, y_m))
        if len(self.points) > int(TRAIL_M / TRAIL_STEP_M) + 1:
            del self.points[:len(self.points) - int(TRAIL_M / TRAIL_STEP_M) - 1]

    def back_along(self, back_xy: np.ndarray, rover_xy: tuple[float, float], resume: np.ndarray) -> None:
        """A back-out along ``back_xy`` (rover first) from ``rover_xy`` begins: the trail
        loses what is backed along and ends where the back-out does; driving ``resume``
        (:func:`resume_path`) forward afterwards replays the stretch's points."""
        back = np.asarray(back_xy, dtype=float)
        length = polyline_length(back)
        kept, acc = [], 0.0
        prev = rover_xy
        for q in self.points[::-1]:
            acc += math.hypot(q[0] - prev[0], q[1] - prev[1])
            prev = q
            if acc > length + 1e-6:
                kept.append(q)
        self.points = kept[::-1] + [tuple(map(float, back[-1]))]
        fwd = back[::-1]
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(fwd, axis=0).T))])
        self._replay = (resume, [(float(a), (float(q[0]), float(q[1]))) for a, q in zip(arc[1:], fwd[1:])])


class PathShaper:
    """Paths as this rover drives them, on the static map and the planning grid (the static
    map inflated by Dr/2).  ``planning`` (``smooth``, ``smoothing_margin_m``) and
    ``vehicle`` are held by reference."""

    def __init__(self, static_grid: OccupancyGrid, grid: OccupancyGrid, rule: MoveRule, planning,
                 vehicle: VehicleParams):
        self.static_grid = static_grid
        self.grid = grid
        self.rule = rule
        self.planning = planning
        self.vehicle = vehicle

    @property
    def ackermann(self) -> bool:
        return self.vehicle.steering == "ackermann"

    @property
    def body_clearance_m(self) -> float:
        """How far (m) a shortened path segment keeps the rover's centre off the static map:
        Dr/2 + ``smoothing_margin_m``."""
        return 0.5 * self.vehicle.rover_diameter_m + self.planning.smoothing_margin_m

    @property
    def loop_free_length_m(self) -> float:
        """The longest path (m) that visits no cell of the planning grid twice: a step of at
        most a diagonal per free cell.  A path ahead longer than this runs in loops."""
        res = self.grid.resolution_m
        return float(np.count_nonzero(~self.grid.occupied)) * res * math.sqrt(2.0) + 2.0 * res

    def nearest_free(self, cell, grid: OccupancyGrid | None = None):
        """The rover may sit in the inflated margin (e.g. after a detour); plan from the
        nearest free cell (within 2 cells)."""
        grid = self.grid if grid is None else grid
        if grid.is_free(cell):
            return cell
        best = None
        for r in range(cell[0] - 2, cell[0] + 3):
            for c in range(cell[1] - 2, cell[1] + 3):
                if grid.is_free((r, c)):
                    d = (r - cell[0]) ** 2 + (c - cell[1]) ** 2
                    if best is None or d < best[0]:
                        best = (d, (r, c))
        return best[1] if best else cell

    def junction(self, a_xy, b_xy) -> np.ndarray:
        """Waypoints (k, 2) to insert between a detour's sub-goal ``a_xy`` and the path
        waypoint ``b_xy`` where it rejoins, so that the join keeps the body clearance off
        the static map: none when the straight join does.  The sub-goal is a path *cell*
        near the path's line, not on it, so the straight join is a new segment nobody
        checked (such a join can graze a wall)."""
        clearance = self.body_clearance_m
        if segment_clearance_m(self.static_grid, a_xy, b_xy, search_m=clearance + 0.5) >= clearance:
            return np.zeros((0, 2))
        # a sub-goal on half cells may lie in a map cell the planning grid blocks: from the
        # nearest free one
        ca, cb = (self.nearest_free(self.grid.xy_to_cell(*q)) for q in (a_xy, b_xy))
        if not (self.grid.is_free(ca) and self.grid.is_free(cb)):
            return np.zeros((0, 2))
        result = astar.plan(self.grid, ca, cb, self.rule)
        if not result.ok:
            return np.zeros((0, 2))
        # through the cell centres, the two ends' own included: a sub-goal off its cell's
        # centre (a detour on half cells) next to the waypoint's cell has no cell between
        # them, and a straight join between them can graze a wall's corner
        pts = np.vstack([[a_xy], self.grid.cells_center_xy(np.asarray(result.path)), [b_xy]])
        search = clearance + 0.5
        taut = pull_taut(pts, lambda p, q: segment_clearance_m(self.static_grid, p, q, search_m=search) >= clearance)
        return taut[1:-1].reshape(-1, 2)

    def waypoints(self, result: PlanResult, rover_xy, goal: tuple[float, float],
                  smooth: bool | None = None) -> np.ndarray:
        """Map-frame waypoints from a cell path: shortened (``smooth``, default the
        planning params') where a round body keeps ``body_clearance_m`` off the *static*
        map (a point robot's line of sight is not enough), raw cell steps elsewhere; first
        ``rover_xy``, last the goal.  The rover's cell centre stays in when the rover is
        off it and the straight lead-in to the next waypoint would come closer to the
        static map than the lead-in through the centre (a replan from where the rover
        stopped beside its cell centre can cut a wall's corner)."""
        cells = list(result.path)
        if (self.planning.smooth if smooth is None else smooth) and len(cells) > 2:
            cells = shorten_with_clearance(self.static_grid, cells, self.body_clearance_m)
        xy = self.grid.cells_center_xy(np.asarray(cells))
        rover = np.asarray(rover_xy, dtype=float)
        if len(xy) < 2:
            return np.array([rover, goal], dtype=float)
        ahead = np.vstack([xy[1:-1], [goal]])
        search = self.body_clearance_m + self.grid.resolution_m
        direct = segment_clearance_m(self.static_grid, rover, ahead[0], search_m=search)
        if direct < self.body_clearance_m and math.dist(rover, xy[0]) > 1e-6:
            via = min(segment_clearance_m(self.static_grid, rover, xy[0], search_m=search),
                      segment_clearance_m(self.static_grid, xy[0], ahead[0], search_m=search))
            if via > direct:
                return self.drivable(np.vstack([[rover], [xy[0]], ahead]))
        return self.drivable(np.vstack([[rover], ahead]))

    def drivable(self, path_xy: np.ndarray) -> np.ndarray:
        """The path as this rover drives it: each corner filleted where the body clearance
        off the static map allows (:func:`fillet_corners`), to at least ``min_turn_radius_m``
        for an Ackermann rover and to :attr:`cruise_turn_radius_m` for a skid-steered one
        (which drives that arc at V_R instead of stopping to turn in place; the A/B that
        adopted it: docs/experiments/2026-12-21-round-corners.md).  A corner no fillet fits
        stays: a car backs round it, a skid rover stops and turns in place."""
        radius_m = self.vehicle.min_turn_radius_m if self.ackermann else self.cruise_turn_radius_m
        search = self.body_clearance_m + self.grid.resolution_m
        return fillet_corners(path_xy, radius_m, lambda a, b: segment_clearance_m(
            self.static_grid, a, b, search_m=search) >= self.body_clearance_m - 1e-9)

    @property
    def cruise_turn_radius_m(self) -> float:
        """The tightest arc (m) a skid-steered rover drives at its top speed within its
        yaw-rate limit: V_R / max yaw rate."""
        return self.vehicle.max_speed_m_s / self.vehicle.max_yaw_rate_rad_s


#: Progress for the stuck replan: the path left to drive got this much (m) shorter.
STUCK_PROGRESS_M = 0.5

class ProgressWatch:
    """The livelock timer: how long (vehicle s) the path left to drive has not got
    ``STUCK_PROGRESS_M`` shorter.  Waits, back-outs and evasions leave it as long as it
    was (a retreat's resume path is the trail back plus the path from where it began; an
    evasion's, the way back onto the path).  A new plan starts it again."""

    def __init__(self) -> None:
        self._best: tuple[float, float] | None = None   # (path left m, vehicle s): the last progress

    def reset(self) -> None:
        """A new path: progress is measured on it from now on."""
        self._best = None

    def stalled_s(self, left_m: float, now_s: float, period_s: float) -> float | None:
        """With ``left_m`` to drive at ``now_s``: the time without progress once it reaches
        ``period_s`` (and the timer restarts, so the next answer comes a period later),
        else None."""
        if self._best is None or left_m < self._best[0] - STUCK_PROGRESS_M:
            self._best = (left_m, now_s)
            return None
        since_s = self._best[1]
        if now_s - since_s < period_s:
            return None
        self._best = (left_m, now_s)
        return now_s - since_s


class MissionPath:
    """The path state of one mission (map m): the global plan, the path being followed
    (``active_path``, arc length ``progress_m`` driven along it), a back-out under way
    (``retreat_path``, rover first, ``retreat_progress_m`` along it) and the path to follow
    once it is done (``resume_path``), the :class:`Trail` and the :class:`ProgressWatch`.
    Pure: the runtime calls it from its message handlers."""

    def __init__(self, shaper: PathShaper) -> None:
        self.shaper = shaper
        self.global_path: np.ndarray | None = None
        self.active_path: np.ndarray | None = None
        self.progress_m = 0.0
        self.retreat_path: np.ndarray | None = None
        self.retreat_progress_m = 0.0
        self.resume_path: np.ndarray | None = None
        self.trail = Trail()
        self.stuck = ProgressWatch()

    @property
    def retreating(self) -> bool:
        """Whether a back-out is under way."""
        return self.retreat_path is not None

    def ahead(self) -> np.ndarray:
        """The active path from where the rover has got to (first row: that point)."""
        return remaining_path(self.active_path, self.progress_m)

    def left_m(self) -> float:
        """The length (m) of the active path still to drive."""
        return polyline_length(self.active_path) - self.progress_m

    def start(self, global_path: np.ndarray) -> None:
        """A new global plan: followed from its start."""
        self.global_path = global_path
        self.follow(global_path)

    def follow(self, path_xy: np.ndarray, new_plan: bool = True) -> None:
        """Follow ``path_xy`` from its start; progress is measured on it from now on.  A new
        plan restarts the progress watch; the same way to the goal (``new_plan`` False: a
        back-out's way forward, an evasion's way back onto the path) leaves it running."""
        self.active_path = path_xy
        self.progress_m = 0.0
        if new_plan:
            self.stuck.reset()

    def begin_retreat(self, back_xy, rover_xy: tuple[float, float]) -> None:
        """A back-out along ``back_xy`` (rover first) from ``rover_xy``: the trail gives up
        what is backed along; afterwards the rover follows the stretch forward again and
        then the path from where it was (:func:`resume_path`)."""
        back = np.asarray(back_xy, dtype=float)
        self.retreat_path = back
        self.retreat_progress_m = 0.0
        self.resume_path = resume_path(back, self.ahead())
        self.trail.back_along(back, rover_xy, self.resume_path)

    def end_retreat(self, resume: bool) -> bool:
        """The back-out is over: backed out (``resume``: follow the way forward from there)
        or cancelled.  Returns whether the resume path is now followed."""
        resumed = resume and self.retreating and self.resume_path is not None
        if resumed:
            self.follow(self.resume_path, new_plan=False)
        self.retreat_path = self.resume_path = None
        return resumed

    def detour_path(self, detour_xy, rejoin_index: int | None, ahead: np.ndarray,
                    rover_xy: tuple[float, float]) -> np.ndarray:
        """The path with a detour spliced in: from ``rover_xy`` through ``detour_xy`` (its
        last point the sub-goal), joined (:meth:`PathShaper.junction`) to the waypoints
        ``ahead`` from ``rejoin_index`` on (None: none of them), as this rover drives it."""
        rejoin = rejoin_index if rejoin_index is not None else len(ahead)
        tail = ahead[rejoin:]
        if len(tail):
            tail = np.vstack([self.shaper.junction(detour_xy[-1], tail[0]), tail])
        return self.shaper.drivable(np.vstack([np.asarray([rover_xy], dtype=float),
                                               np.asarray(detour_xy, dtype=float), tail]))

    def loop_refusal(self, path_xy: np.ndarray) -> str | None:
        """Why ``path_xy`` may not become the path ahead: it is longer than any loop-free
        path on the planning grid (:attr:`PathShaper.loop_free_length_m`), as detours that
        keep rejoining each other's loops make it.  None: it may."""
        length_m, bound_m = polyline_length(path_xy), self.shaper.loop_free_length_m
        if length_m <= bound_m:
            return None
        return (f"refused: the path ahead would be {length_m:.0f} m, longer than any "
                f"loop-free path on this map ({bound_m:.0f} m)")

    def rejoin(self, rover_xy: tuple[float, float], off_path_m: float) -> np.ndarray | None:
        """After an evasion at ``rover_xy``: the trail starts again there (backing along an
        evasion's tight arcs, pure pursuit cuts inside them); when the rover is more than
        ``off_path_m`` from the point of the path it had got to, the way back onto it that
        keeps the body clearance off the static map is followed and returned.  The progress
        watch runs on: it is the same way to the goal (restarted, a rover evading more often
        than ``stuck_replan_s`` would never get the livelock breaker's replan)."""
        self.trail.restart(rover_xy)
        if self.active_path is None:
            return None
        here = self.ahead()
        at = np.asarray(rover_xy, dtype=float)
        if float(np.hypot(*(here[0] - at))) < off_path_m:
            return None
        new = self.shaper.drivable(np.vstack([at[None, :], self.shaper.junction(at, here[0]), here]))
        self.follow(new, new_plan=False)
        return new

    def void(self) -> None:
        """Forget what rests on poses that no longer hold: the trail, a back-out, the paths."""
        self.trail.restart()
        self.end_retreat(False)
        self.global_path = self.active_path = None
