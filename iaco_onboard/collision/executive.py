"""The collision executive: gathers one scan's evidence and applies the policy to it.

Called on every scan with the rover's remaining path, the tracker's tracks and its lost
routes, it returns one :class:`.decision.Decision` (CONTINUE, WAIT, DETOUR, RETREAT or
STOP) with the paper's quantities (Li & Wang 2020, Section 3.2.2).  Map frame (m), vehicle
clock (s): time comes in as ``now_s``.

* The scan's motion hypotheses (:func:`.prediction.scan_hypotheses`) each get the paper's
  cases (:mod:`.cases`).  A track's hypotheses give one verdict, its worst
  (:func:`.decision.worst_hypothesis`); each hypothesis of a lost route (an obstacle at an
  unknown phase of it) gives its own.
* The joint rollout (:mod:`.joint`) judges the rover's passage of every band at once, and
  inside a band the way out.
* The policy (:mod:`.policy`) picks the action by its one rule, and holds a WAIT until its
  end.  Decisions act only when the conflict is near (a WAIT when
  ``T_RC <= side_act_within_s`` or within stopping distance of the band, a DETOUR when the
  meeting is within ``detour_act_within_s``); farther conflicts are CONTINUE with the
  prediction in the reason, re-checked every scan.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable, Sequence

import numpy as np

from ..grid import Cell, OccupancyGrid
from ..planners.base import PlanResult
from ..safety import Action
from ..tracker import Track
from .cases import evaluate_hypothesis
from .decision import Decision, worst_hypothesis
from .detour import Detours
from .geometry import PathCellCache, Polyline
from .hazard import hazards
from .joint import joint_decision
from ..follower import FollowerParams
from ..vehicle import VehicleParams
from .params import CollisionModel, ExecutiveParams
from .policy import Evidence, choose, hold
from .prediction import scan_hypotheses
from .scene import Scene

#: ``planner(grid, start_cell, goal_cell) -> PlanResult``; e.g.
#: ``lambda g, s, e: astar.plan(g, s, e, "strict")`` or a functools.partial of iaco.plan.
DetourPlanner = Callable[[OccupancyGrid, Cell, Cell], PlanResult]


class _OnDetours:
    """An attribute of the executive that lives on its :class:`.detour.Detours`."""

    def __init__(self, name: str):
        self.name = name

    def __get__(self, obj, owner=None):
        return self if obj is None else getattr(obj.detours, self.name)

    def __set__(self, obj, value) -> None:
        setattr(obj.detours, self.name, value)


class CollisionExecutive:
    """The evidence of each scan (the per-track cases and the joint rollout) and the policy's WAIT hold.

    ``detour_planner(grid, start_cell, goal_cell) -> PlanResult`` plans Case 3 detours;
    None disables detours (frontal conflicts then WAIT).  ``vehicle`` and ``follower`` are
    the one vehicle model and the follower's tuning, read by reference (:class:`.params.
    CollisionModel`; defaults: the paper's rover).  The detours' surroundings (optional, see
    :mod:`.detour`): ``detour_base_grid`` (the static map inflated by Dr/2 + a margin),
    ``detour_fine_grid`` (that map on finer cells), ``static_grid`` (the static map) and
    ``detour_body_clearance_m`` (m kept off the static map by a shortened detour; 0: none);
    ``detour_clock`` (the shell's wall clock, s: a detour's planning time is reported on
    it; None: not measured); ``detour_plans`` counts the detours planned."""

    detour_planner = _OnDetours("planner")
    detour_base_grid = _OnDetours("base_grid")
    detour_fine_grid = _OnDetours("fine_grid")
    static_grid = _OnDetours("static_grid")
    detour_body_clearance_m = _OnDetours("body_clearance_m")
    detour_clock = _OnDetours("clock")
    detour_plans = _OnDetours("plans")

    def __init__(self, params: ExecutiveParams | None = None, detour_planner: DetourPlanner | None = None,
                 vehicle: VehicleParams | None = None, follower: FollowerParams | None = None):
        self.params = CollisionModel.of(params, vehicle, follower)
        self.params.validate()
        self.detours = Detours(detour_planner)
        self._hold: Decision | None = None
        self._path_cells = PathCellCache()

    def reset(self) -> None:
        self._hold = None

    @property
    def holding(self) -> Decision | None:
        return self._hold

    def step(self, now_s: float, rover_x_m: float, rover_y_m: float, path_xy, grid: OccupancyGrid,
             tracks: Sequence[Track], rover_speed_m_s: float | None = None, trail_xy=None,
             measured_speed_m_s: float | None = None, lost_routes: Sequence = (),
             gate_stop_xy: tuple[float, float] | None = None) -> Decision:
        """Decide for this scan.  ``path_xy``: (n, 2) remaining waypoints ahead of the rover
        (map frame, m), ``grid``: the planning grid (static map inflated by the rover
        radius), ``tracks``: the tracker's output (unconfirmed ones are ignored),
        ``rover_speed_m_s``: V_R, the speed the rover will drive at (default the params'
        cruise speed V_R; never the measured speed, which is 0 while waiting),
        ``lost_routes``: the tracker's :class:`~iaco_onboard.tracker.LostRoute` list,
        ``trail_xy``: (m, 2) the path already driven, the rover's position first and then
        older ones (None: no retreat possible), ``measured_speed_m_s``: the rover's
        current forward speed (None: unknown; the joint tests then assume the worst of
        cruising and setting off from standstill), ``gate_stop_xy``: the unmapped return
        (map m) the safety gate holds the rover for ahead, None when it does not (a parked
        obstacle it lies on blocks the path).  A decision about a track the tracker
        has dropped (its lost route decided) says so in its reason."""
        d = self._decide(now_s, rover_x_m, rover_y_m, path_xy, grid, tracks, rover_speed_m_s, trail_xy,
                         measured_speed_m_s, lost_routes, gate_stop_xy)
        gone = {lr.id: lr for lr in lost_routes}
        if d.track_id in gone and all(t.id != d.track_id for t in tracks):
            lr = gone[d.track_id]
            d = replace(d, reason=f"{d.reason} [track {lr.id} was dropped at t={lr.lost_s:.1f} s; "
                        "its route is kept as a hazard]")
        return d

    def _decide(self, now_s, rover_x_m, rover_y_m, path_xy, grid, tracks, rover_speed_m_s, trail_xy,
                measured_speed_m_s, lost_routes, gate_stop_xy) -> Decision:
        p = self.params
        v_r = p.rover_speed_m_s if rover_speed_m_s is None else float(rover_speed_m_s)
        if not (v_r > 0 and math.isfinite(v_r)):
            raise ValueError(f"rover speed must be > 0, got {rover_speed_m_s}")
        rover = (float(rover_x_m), float(rover_y_m))
        pts = np.asarray(path_xy, dtype=float).reshape(-1, 2)
        poly = Polyline(np.vstack([np.asarray(rover)[None, :], pts]))
        per_track, lost = scan_hypotheses(tracks, lost_routes, rover, p)
        confirmed = [t for t, _ in per_track]
        gate = None if gate_stop_xy is None else (float(gate_stop_xy[0]), float(gate_stop_xy[1]))
        sc = Scene(now_s, rover, poly, self._path_cells.cells(grid, poly), pts, grid, v_r, p, gate)
        verdicts, every = [], []
        for _, hyps in per_track:
            every += hyps
            # a detour planned for one hypothesis keeps off the routes of the others too
            siblings = tuple(seg for h in hyps if h.on_route for seg in h.motion.swept_segments()) \
                if len(hyps) > 1 else ()
            verdicts.append(worst_hypothesis([evaluate_hypothesis(sc, h, self.detours.plan, siblings) for h in hyps]))
        for h in lost:
            verdicts.append(evaluate_hypothesis(sc, h, self.detours.plan))
        every += lost
        joint = way_back = None
        hazard_ids: frozenset[int] = frozenset()
        if confirmed or lost:
            trail = None
            if trail_xy is not None:
                tp = np.asarray(trail_xy, dtype=float).reshape(-1, 2)
                if len(tp) >= 2:
                    trail = Polyline(np.vstack([np.asarray(rover)[None, :], tp]))
            hz = hazards(every, p)
            hazard_ids = frozenset(h.track_id for h in hz)
            joint, way_back = joint_decision(sc, hz, trail, measured_speed_m_s)
        best = choose(Evidence(tuple(verdicts), joint, way_back, _closing_ids(rover, confirmed, lost), hazard_ids))
        if best is None:
            best = Decision(Action.CONTINUE, 0, "no confirmed track", now_s)
        best, self._hold = hold(self._hold, best, now_s)
        return best


def _closing_ids(rover, confirmed: Sequence[Track], lost) -> frozenset[int]:
    """The tracks whose velocity points toward the rover (a lost route's by its first hypothesis)."""
    motion: dict[int, tuple[float, float, float, float]] = {}
    for t in confirmed:
        motion.setdefault(t.id, (t.x_m, t.y_m, t.vx_m_s, t.vy_m_s))
    for h in lost:
        motion.setdefault(h.track_id, (*h.xy, *h.velocity_m_s))
    return frozenset(i for i, (x, y, vx, vy) in motion.items() if (rover[0] - x) * vx + (rover[1] - y) * vy > 0)
