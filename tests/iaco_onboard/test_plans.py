"""The mission's plans (iaco_onboard.plans): goal checks, the global plan, the detour planner."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest

from iaco_onboard.grid import MoveRule, OccupancyGrid, inflate
from iaco_onboard.mission import PathShaper
from iaco_onboard.onboard_config import OnboardConfig
from iaco_onboard.planners import iaco
from iaco_onboard.planners.base import PlanStatus
from iaco_onboard.plans import DETOUR_CLEARANCE_MARGIN_M, MissionPlanner

DETOUR_MAP = """
..........
..........
.########.
..........
####.#####
..........
"""


def planner_on(rows: str, seed: int = 1, rover_diameter_m: float = 0.8, **planning) -> MissionPlanner:
    cfg = OnboardConfig().with_rover(rover_diameter_m)
    plan = replace(cfg.planning, iaco=replace(cfg.planning.iaco, iterations=30), **planning)
    static = OccupancyGrid(np.array([[ch == "#" for ch in r] for r in rows.strip().splitlines()]), 1.0)
    grid = inflate(static, 0.5 * rover_diameter_m)
    rule = MoveRule.parse(plan.rule)
    shaper = PathShaper(static, grid, rule, plan, cfg.vehicle)
    return MissionPlanner(shaper, np.random.default_rng(seed), time.monotonic)


def test_the_detour_planner_asks_the_exact_planner_first_and_never_returns_an_unfinished_path(monkeypatch):
    """Detours: A* settles whether a path exists (IACO would burn its whole budget finding
    none, for every sub-goal and hypothesis of a scan); a path IACO leaves unfinished when its
    budget runs out (status timeout) is replaced by A*'s, so a detour that exists is taken."""
    plans = planner_on(DETOUR_MAP)
    static = plans.shaper.static_grid
    calls = []
    real = iaco.plan
    monkeypatch.setattr(iaco, "plan", lambda *a, **k: calls.append(a[1:3]) or real(*a, **k))
    closed = static.with_occupied(static.occupied | (np.arange(10) == 4)[None, :] & (np.arange(6) == 4)[:, None])
    none = plans.plan_detour(closed, (0, 0), (5, 9))
    assert not none.ok and calls == []                       # no path: IACO never ran
    plans.shaper.planning = replace(plans.shaper.planning, detour_time_budget_s=1e-6)
    r = plans.plan_detour(static, (0, 0), (5, 9))
    assert len(calls) == 1
    assert r.ok and r.path[0] == (0, 0) and r.path[-1] == (5, 9), (r.status, r.message)
    assert real(static, (0, 0), (5, 9), plans.shaper.rule, replace(plans.shaper.planning.iaco, time_budget_s=1e-6),
                rng=np.random.default_rng(1)).status is PlanStatus.TIMEOUT   # what it replaced


def test_goals_off_the_map_in_an_obstacle_or_too_tight_for_the_body_are_refused_with_a_reason():
    plans = planner_on(DETOUR_MAP, rover_diameter_m=1.2)
    assert plans.check_goal((0.5, 5.5)) == (True, "")
    assert plans.check_goal((12.0, 0.5)) == (False, "goal (12.00, 0.50) outside the map")
    ok, why = plans.check_goal((2.5, 3.5))
    assert not ok and why.startswith("goal (2.50, 3.50) in an obstacle (cell ")
    ok, why = plans.check_goal((0.5, 3.5))                  # free, but 0.5 m from a wall cell
    assert not ok and why == "goal (0.50, 3.50) too close to an obstacle for a 1.2 m rover"
    assert planner_on(DETOUR_MAP).check_goal((0.5, 3.5)) == (True, "")     # room for a 0.8 m rover


def test_the_global_plan_keeps_off_walls_where_that_costs_little_and_is_seed_deterministic():
    """An open room with a pillar: the roomy map (Dr/2 + DETOUR_CLEARANCE_MARGIN_M) costs
    almost nothing extra, so the plan runs on it; two planners with one seed plan the same
    path, and one with no way to the goal says so on no map."""
    room = "\n".join(["............"] * 4 + [".....##....."] * 2 + ["............"] * 4)
    a, b = planner_on(room, seed=5), planner_on(room, seed=5)
    pa, pb = a.plan_global((0.5, 0.5), (11.5, 9.5)), b.plan_global((0.5, 0.5), (11.5, 9.5))
    assert pa.map_label == "roomy" and pa.result.ok and pa.fell_back is None
    assert pa.result.path == pb.result.path and pa.start == pa.result.path[0] and pa.goal == pa.result.path[-1]
    assert a.roomy_m == pytest.approx(0.4 + DETOUR_CLEARANCE_MARGIN_M)
    assert not a.roomy_grid.occupied[tuple(pa.result.path[1])]
    walled = planner_on("....#....\n....#....\n....#....")
    none = walled.plan_global((0.5, 0.5), (8.5, 0.5))
    assert not none.result.ok and none.map_label == ""


STUCK_MAP = """
..........
..........
..........
..........
###.####..
..........
..........
..........
..........
"""


def test_the_stuck_replan_keeps_off_the_routes_the_hypotheses_rest_on_or_says_there_is_no_way():
    """A wall with two gaps, a track's learned route running along under the left one: the
    replan from above the wall to below goes through the right-hand gap, off the route's
    band, and names the track; a track standing in the left gap is kept off the same way;
    with no hypothesis on a route or standing there is nothing to replan round (None); with
    both gaps cut, no way round: no path, the rover waits on."""
    from iaco_onboard.collision.params import CollisionModel
    from iaco_onboard.collision.prediction import track_hypotheses
    from iaco_onboard.grid import point_segment_distance
    from iaco_onboard.plans import STUCK_ROUTE_MARGIN_M, replan_when_stuck
    from iaco_onboard.tracker import Track
    plans = planner_on(STUCK_MAP)
    shaper = plans.shaper
    params = CollisionModel.of(vehicle=shaper.vehicle)             # Dr 0.8 m
    route = ((1.0, 3.5), (6.0, 3.5))
    hyps = track_hypotheses(Track(7, 2.0, 3.5, 1.0, 0.0, 0.6, 1.0, 0.0, 10, route, True), params)
    r = replan_when_stuck(shaper, plans.roomy_grid, (3.5, 6.5), (3.5, 1.5), hyps, params, 30.2)
    assert r.track_ids == [7] and r.text.startswith("no progress for 30 s: replanned round the routes of tracks 7 (")
    assert tuple(r.path_xy[0]) == (3.5, 6.5) and tuple(r.path_xy[-1]) == (3.5, 1.5)
    assert max(x for x, _ in r.path_xy) >= 7.5                                   # the right-hand gap
    assert point_segment_distance(r.path_xy[1:-1], *route).min() >= 0.5 * (0.8 + 0.6) + STUCK_ROUTE_MARGIN_M - 1e-9
    parked = track_hypotheses(Track(3, 3.5, 4.5, 0.0, 0.0, 0.6, 0.0, 0.0, 10, None, True), params)
    assert [h.motion.kind for h in parked] == ["stationary"]
    r = replan_when_stuck(shaper, plans.roomy_grid, (3.5, 6.5), (3.5, 1.5), parked, params, 30.0)
    assert r.track_ids == [3] and r.text.startswith("no progress for 30 s: replanned round the routes and resting "
                                                    "places of tracks 3 (")
    assert max(x for x, _ in r.path_xy) >= 7.5                                   # the right-hand gap
    assert np.hypot(*(r.path_xy[1:-1] - np.array([3.5, 4.5])).T).min() >= 0.5 * (0.8 + 0.6) + STUCK_ROUTE_MARGIN_M
    assert replan_when_stuck(shaper, plans.roomy_grid, (3.5, 6.5), (3.5, 1.5), [], params, 30.0) is None
    across = track_hypotheses(Track(8, 5.0, 3.5, 1.0, 0.0, 0.6, 1.0, 0.0, 10, ((0.5, 3.5), (9.5, 3.5)), True), params)
    r = replan_when_stuck(shaper, plans.roomy_grid, (3.5, 6.5), (3.5, 1.5), across, params, 30.0)
    assert r.path_xy is None and r.track_ids == [8]
    assert r.text.startswith("no progress for 30 s; no way round the routes of tracks 8 (") and r.text.endswith("): waiting on")
