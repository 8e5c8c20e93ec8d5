"""Line-of-sight shortening of a cell path (beyond the paper; pure core).

A smoothed path is a list of *waypoint* cells, not unit steps: consecutive waypoints are
joined by straight segments that :func:`grid.line_of_sight` certifies (every cell the
segment touches, corner contacts included, is free).  A planner result keeps both: the raw
cell path in ``PlanResult.path`` (what ``validate_path`` checks) and the waypoints in
``PlanResult.extras["waypoints"]`` with their metric-free length (cells) in
``extras["waypoints_length"]`` (checked by :func:`validate_waypoints`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

from ..grid import Cell, OccupancyGrid, line_of_sight, taut_indices
from .base import PlanResult


def shorten(grid: OccupancyGrid, path: Sequence[Cell]) -> list[Cell]:
    """Greedy string-pulling: from each anchor jump to the farthest later path cell in
    line of sight.  Consecutive raw cells are kept even when LOS rejects them (a corner-cut
    diagonal step), so the result is never worse than the input."""
    pts = [tuple(map(int, p)) for p in path]
    return [pts[k] for k in taut_indices(len(pts), lambda i, j: line_of_sight(grid, pts[i], pts[j]))]


def waypoints_length(waypoints: Sequence[Cell]) -> float:
    """Sum of straight segment lengths between waypoint centres, in cells."""
    return sum(math.dist(a, b) for a, b in zip(waypoints, waypoints[1:]))


def validate_waypoints(grid: OccupancyGrid, waypoints: Sequence[Cell], raw_path: Sequence[Cell]) -> str | None:
    """None when the waypoints start/end like the raw path and every segment is either in
    line of sight or one step of the raw path; else where it breaks."""
    if not waypoints:
        return "no waypoints"
    if tuple(waypoints[0]) != tuple(raw_path[0]) or tuple(waypoints[-1]) != tuple(raw_path[-1]):
        return "waypoints do not start/end where the raw path does"
    raw_steps = {(tuple(a), tuple(b)) for a, b in zip(raw_path, raw_path[1:])}
    for i, (a, b) in enumerate(zip(waypoints, waypoints[1:])):
        a, b = tuple(a), tuple(b)
        if (a, b) not in raw_steps and not line_of_sight(grid, a, b):
            return f"segment {i} {a}->{b} is blocked"
    return None


def attach_waypoints(grid: OccupancyGrid, result: PlanResult) -> PlanResult:
    """Return ``result`` with ``extras['waypoints']`` / ``['waypoints_length']`` added."""
    if not result.path:
        return result
    wps = shorten(grid, result.path)
    extras = dict(result.extras)
    extras["waypoints"] = tuple(wps)
    extras["waypoints_length"] = waypoints_length(wps)
    return dataclasses.replace(result, extras=extras)
