"""A* with the octile heuristic: the exact reference every test and benchmark compares to."""

from __future__ import annotations

import heapq
import math
import time

import numpy as np

from ..grid import DIR_COST, DIR_DCOL, DIR_DROW, SQRT2, Cell, MoveRule, OccupancyGrid, move_mask
from .base import PlanResult, PlanStatus, as_cell, check_endpoints, result_from_path


def octile(a: Cell, b: Cell) -> float:
    dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
    return max(dr, dc) + (SQRT2 - 1.0) * min(dr, dc)


def plan(grid: OccupancyGrid, start: Cell, goal: Cell, rule: "MoveRule | str" = MoveRule.STRICT,
         mask: np.ndarray | None = None) -> PlanResult:
    """Shortest start→goal path under ``rule`` (lengths in cells).  ``mask`` may pass a
    precomputed :func:`move_mask` to skip recomputing it."""
    t0 = time.perf_counter()
    start, goal = as_cell(start, "start"), as_cell(goal, "goal")
    rule = MoveRule.parse(rule)
    bad = check_endpoints(grid, start, goal, "astar")
    if bad:
        return bad
    if mask is None:
        mask = move_mask(grid.occupied, rule)
    heuristic = octile if rule is not MoveRule.FOUR else (lambda a, b: abs(a[0] - b[0]) + abs(a[1] - b[1]))
    rows, cols = grid.shape
    g = np.full(rows * cols, np.inf)
    parent = np.full(rows * cols, -1, dtype=np.int64)
    closed = np.zeros(rows * cols, dtype=bool)
    s = start[0] * cols + start[1]
    gi = goal[0] * cols + goal[1]
    g[s] = 0.0
    heap = [(heuristic(start, goal), 0.0, s)]
    counter = 0
    while heap:
        _, gc, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        if u == gi:
            break
        ur, uc = divmod(u, cols)
        m = mask[ur, uc]
        for k in range(8):
            if not m[k]:
                continue
            vr, vc = ur + DIR_DROW[k], uc + DIR_DCOL[k]
            v = vr * cols + vc
            if closed[v]:
                continue
            ng = gc + DIR_COST[k]
            if ng < g[v] - 1e-12:
                g[v] = ng
                parent[v] = u
                counter += 1
                heapq.heappush(heap, (ng + heuristic((int(vr), int(vc)), goal), ng, int(v)))
    if not closed[gi]:
        return PlanResult(PlanStatus.NO_PATH, message=f"goal {goal} unreachable from start {start} under rule {rule.value}",
                          time_s=time.perf_counter() - t0, planner="astar")
    path = []
    u = gi
    while u != -1:
        path.append(divmod(int(u), cols))
        u = parent[u]
    path.reverse()
    return result_from_path(path, "astar", t0)


def distance_field(grid: OccupancyGrid, goal: Cell, rule: "MoveRule | str" = MoveRule.STRICT,
                   mask: np.ndarray | None = None) -> np.ndarray:
    """Exact path distance (cells) from every cell to ``goal`` (Dijkstra); ``inf`` where
    unreachable.  Moves are symmetric under every rule, so distance-to equals distance-from."""
    rule = MoveRule.parse(rule)
    if mask is None:
        mask = move_mask(grid.occupied, rule)
    rows, cols = grid.shape
    dist = np.full(rows * cols, np.inf)
    if not grid.is_free(goal):
        return dist.reshape(rows, cols)
    gi = goal[0] * cols + goal[1]
    dist[gi] = 0.0
    heap = [(0.0, gi)]
    done = np.zeros(rows * cols, dtype=bool)
    while heap:
        d, u = heapq.heappop(heap)
        if done[u]:
            continue
        done[u] = True
        ur, uc = divmod(u, cols)
        m = mask[ur, uc]
        for k in range(8):
            if m[k]:
                v = (ur + DIR_DROW[k]) * cols + uc + DIR_DCOL[k]
                nd = d + DIR_COST[k]
                if nd < dist[v]:
                    dist[v] = nd
                    heapq.heappush(heap, (nd, int(v)))
    return dist.reshape(rows, cols)
