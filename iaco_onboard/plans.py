"""The mission's plans, pure core: goal checks, the global plan (Li & Wang 2020, Section 6,
Step 2) and the collision executive's detour planner.

Map frame (m); cells of the planning grid (the static map inflated by Dr/2).  Time budgets
are wall time on the clock passed in: an in-process loop on a simulated clock, which stands
still while a planner runs, gets the iteration budget only, and with it a seed-deterministic
plan.  One seeded generator serves every IACO run (global and detours), in the order asked.

* :meth:`MissionPlanner.check_goal`: on the map, free, and room for the rover's body.
* :meth:`MissionPlanner.plan_global`: IACO on the *roomy* map (Dr/2 +
  ``DETOUR_CLEARANCE_MARGIN_M``) first, so the rover keeps off walls where the map allows,
  unless its path is more than ``ROOMY_MAX_EXTRA`` longer than on the planning grid; A*
  settles reachability first, and when IACO's ants find nothing within the budget on a
  reachable map the A* path is used (:attr:`GlobalPlan.fell_back` says so).
* :meth:`MissionPlanner.plan_detour`: a detour's sub-goal path; A* settles whether one
  exists (IACO would spend its whole budget finding none, for every sub-goal and hypothesis
  tried in one scan), and a path IACO leaves unfinished is replaced by A*'s.
* :func:`plan_round_hypotheses`: the livelock breaker's plan, A* with the bands of the
  routes the motion hypotheses rest on blocked (:func:`route_bands`, :func:`plan_round_routes`);
  :func:`replan_when_stuck`: that plan as the path to follow, or why there is none.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from .grid import Cell, MoveRule, OccupancyGrid, inflate, point_segment_distance
from .collision.params import CollisionModel
from .collision.prediction import resting_places, route_segments
from .mission import PathShaper
from .planners import astar, iaco
from .planners.base import PlanResult, Termination

#: Detours (and the global plan) first try the map inflated by Dr/2 + this (m): the roomy map.
DETOUR_CLEARANCE_MARGIN_M = 0.1
#: ...the global plan keeps the roomy map's path only when it is at most this much (fraction) longer.
ROOMY_MAX_EXTRA = 0.03
#: A stuck replan keeps the centre the executive's band + this (m) off each known route (or,
#: when that finds no way, (Dr + Do)/2 + this).
STUCK_ROUTE_MARGIN_M = 0.2


@dataclass(frozen=True)
class GlobalPlan:
    """A global plan: the planner's ``result``, the map it ran on (``"roomy"``,
    ``"inflated"``, or ``""``: A* from the nearest free cell, no exact path on either), its
    start and goal cells, and IACO's message when it found nothing within its budget and
    the A* path stands in (else None)."""

    result: PlanResult
    map_label: str
    start: Cell
    goal: Cell
    fell_back: str | None = None


class MissionPlanner:
    """The mission's planners for the rover ``shaper`` shapes paths for: its static map,
    planning grid, move rule, ``[planning]`` table and vehicle model, held by reference.
    ``rng`` is the one generator of every IACO run, ``clock() -> s`` the wall clock the time
    budgets run on."""

    def __init__(self, shaper: PathShaper, rng: np.random.Generator, clock: Callable[[], float]):
        self.shaper = shaper
        self.rng = rng
        self.clock = clock
        #: Dr/2 + DETOUR_CLEARANCE_MARGIN_M (m), and the static map inflated by it
        self.roomy_m = 0.5 * shaper.vehicle.rover_diameter_m + DETOUR_CLEARANCE_MARGIN_M
        self.roomy_grid = inflate(shaper.static_grid, self.roomy_m)

    def budget(self, budget_s: float) -> Termination:
        """A wall-time budget on :attr:`clock` (module docstring)."""
        return Termination(budget_s=budget_s, clock=self.clock)

    def check_goal(self, xy: tuple[float, float]) -> tuple[bool, str]:
        """(True, "") for a goal the rover can stand at, else (False, one line naming why)."""
        static, grid = self.shaper.static_grid, self.shaper.grid
        cell = grid.xy_to_cell(*xy)
        at = f"({xy[0]:.2f}, {xy[1]:.2f})"
        if not static.in_bounds(cell):
            return False, f"goal {at} outside the map"
        if static.occupied[cell]:
            return False, f"goal {at} in an obstacle (cell {grid.cell_number(cell)})"
        if grid.occupied[cell]:
            return False, f"goal {at} too close to an obstacle for a {self.shaper.vehicle.rover_diameter_m} m rover"
        return True, ""

    def plan_global(self, rover_xy: tuple[float, float], goal_xy: tuple[float, float]) -> GlobalPlan:
        """The global plan from ``rover_xy`` to ``goal_xy`` (module docstring)."""
        p, grid, rule = self.shaper.planning, self.shaper.grid, self.shaper.rule
        goal = grid.xy_to_cell(*goal_xy)
        here = grid.xy_to_cell(*rover_xy)
        options = []
        for label, g in (("roomy", self.roomy_grid), ("inflated", grid)):
            start = self.shaper.nearest_free(here, g)
            if g.is_free(start) and g.is_free(goal):
                exact = astar.plan(g, start, goal, rule)
                if exact.ok:
                    options.append((label, g, start, exact))
        if len(options) == 2 and options[0][3].length > (1 + ROOMY_MAX_EXTRA) * options[1][3].length:
            options = options[1:]  # keeping off walls would cost too much length: take the tight map
        if not options:
            start = self.shaper.nearest_free(here, grid)
            return GlobalPlan(astar.plan(grid, start, goal, rule), "", start, goal)
        label, g, start, exact = options[0]
        result = iaco.plan(g, start, goal, rule, replace(p.iaco, smooth=False), rng=self.rng,
                           termination=self.budget(p.global_time_budget_s))
        if not result.path:
            return GlobalPlan(exact, label, start, goal, fell_back=result.message)
        return GlobalPlan(result, label, start, goal)

    def plan_detour(self, grid: OccupancyGrid, start: Cell, goal: Cell) -> PlanResult:
        """A detour's path on ``grid`` from ``start`` to the sub-goal ``goal`` (module
        docstring); the executive's :data:`~iaco_onboard.collision.executive.DetourPlanner`."""
        p, rule = self.shaper.planning, self.shaper.rule
        exact = astar.plan(grid, start, goal, rule)
        if not exact.ok:
            return exact
        params = replace(p.iaco, ants=p.detour_ants, iterations=p.detour_iterations, smooth=False)
        result = iaco.plan(grid, start, goal, rule, params, rng=self.rng,
                           termination=self.budget(p.detour_time_budget_s))
        return result if result.ok and result.path else exact   # IACO out of budget: the exact path


def route_bands(grid: OccupancyGrid, routes, reaches) -> list[np.ndarray]:
    """Per function of ``reaches``: the cells of ``grid`` whose centre is within
    ``reach(diameter_m)`` + ``STUCK_ROUTE_MARGIN_M`` of any of ``routes`` ((A, B, obstacle
    diameter m) each)."""
    centres = grid.all_cells_center_xy()
    bands = [np.zeros(grid.shape, dtype=bool) for _ in reaches]
    for a, b, diameter_m in routes:
        d = point_segment_distance(centres, a, b).reshape(grid.shape)
        for band, reach_m in zip(bands, reaches):
            band |= d < reach_m(diameter_m) + STUCK_ROUTE_MARGIN_M
    return bands


def plan_round_routes(grid: OccupancyGrid, roomy_grid: OccupancyGrid | None, rule: MoveRule, here, goal,
                      bands) -> tuple[PlanResult | None, str]:
    """A* from cell ``here`` to ``goal`` with the first of ``bands`` (blocked-cell masks,
    widest first) that leaves a way blocked, on the roomy grid first, then the planning
    grid; the rover's own cell and neighbours stay as the map has them (it waits at a
    band's edge).  Returns (the plan, or None / a failed one; why not)."""
    result, why = None, "the rover is off the planning grid"
    for band in bands:
        if band[goal]:
            why = "the goal is on one"
            continue
        if not grid.is_free(here):
            break
        for base in (roomy_grid, grid):
            if base is None or base.shape != grid.shape:
                continue
            blocked = base.occupied | band
            r0, c0 = here
            near = (slice(max(r0 - 1, 0), r0 + 2), slice(max(c0 - 1, 0), c0 + 2))
            blocked[near] = base.occupied[near]
            blocked[here] = False
            result = astar.plan(OccupancyGrid(blocked, base.resolution_m, base.origin_xy_m), here, goal, rule)
            if result.ok:
                break
        why = result.status.value if result is not None else why
        if result is not None and result.ok:
            break
    return result, why


def plan_round_hypotheses(grid: OccupancyGrid, roomy_grid: OccupancyGrid | None, rule: MoveRule, here, goal,
                          hypotheses, params: CollisionModel) -> tuple[PlanResult | None, str, list[int], bool] | None:
    """The livelock breaker's plan from cell ``here`` to ``goal``: round the band of every
    route the ``hypotheses`` rest on (learned, guessed, lost or a circuit:
    :func:`~iaco_onboard.collision.prediction.route_segments`) and of every place an
    obstacle stands (:func:`~iaco_onboard.collision.prediction.resting_places`: a band
    round a point), first the executive's own band (its clearance with its Do floor, plus
    ``wait_margin_m``: a path one cell off a route's end is still in it), else the tighter
    (Dr + Do)/2 with the obstacle's own Do, each + ``STUCK_ROUTE_MARGIN_M``
    (:func:`plan_round_routes`).  Returns (the plan, or None / a failed one; why not; the
    ids of the obstacles kept off; whether a standing one is among them), or None when no
    hypothesis rests on a route or stands."""
    routes = route_segments(hypotheses)
    rests = resting_places(hypotheses)
    if not routes and not rests:
        return None
    bands = route_bands(grid, routes + rests, (lambda do: params.band_m(params.clearance_m(params.obstacle_diameter_m(do))),
                                               params.clearance_m))
    ids = sorted({h.track_id for h in hypotheses if h.route is not None or h.motion.kind == "stationary"})
    result, why = plan_round_routes(grid, roomy_grid, rule, here, goal, bands)
    return result, why, ids, bool(rests)


@dataclass(frozen=True)
class StuckReplan:
    """The livelock breaker's answer: ``path_xy``, the path to follow from the rover (map m;
    None: no way round the routes, wait on), ``track_ids``, the obstacles whose routes it
    keeps off, and ``text``, the sentence that says so."""

    path_xy: np.ndarray | None
    track_ids: list[int]
    text: str


def replan_when_stuck(shaper: PathShaper, roomy_grid: OccupancyGrid | None, rover_xy: tuple[float, float],
                      goal_xy: tuple[float, float], hypotheses, params: CollisionModel,
                      stalled_s: float) -> StuckReplan | None:
    """The livelock breaker, after ``stalled_s`` (vehicle s) without progress.  Waits and
    back-outs leave the path left to drive as long as it was; seen on ``paper_combined``: a
    rover waiting for minutes at a gap between two reciprocating obstacles whose joint
    passage never opened, while a way round both routes was free.  So: A* from the rover's
    cell on ``shaper``'s planning grid to the goal's, round the band of every route the
    ``hypotheses`` rest on and of every place an obstacle stands (a crosser parked beside a
    path with no local detour round it; :func:`plan_round_hypotheses`), as waypoints without
    shortcuts (a shortcut could cut a band).  None when no hypothesis rests on a route or
    stands."""
    grid = shaper.grid
    plan = plan_round_hypotheses(grid, roomy_grid, shaper.rule, grid.xy_to_cell(*rover_xy),
                                 grid.xy_to_cell(*goal_xy), hypotheses, params)
    if plan is None:
        return None
    result, why, ids, standing = plan
    names = ", ".join(map(str, ids))
    what = "routes and resting places" if standing else "routes"
    if result is None or not result.ok:
        return StuckReplan(None, ids, f"no progress for {stalled_s:.0f} s; no way round the {what} of "
                           f"tracks {names} ({why}): waiting on")
    path = shaper.waypoints(result, rover_xy, goal_xy, smooth=False)
    return StuckReplan(path, ids, f"no progress for {stalled_s:.0f} s: replanned round the {what} of "
                       f"tracks {names} ({len(result.path)} cells, {result.length:.1f} cells long)")
