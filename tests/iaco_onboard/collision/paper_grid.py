"""Shared fixtures of the collision tests: the paper's grid, tracks and paths.

The paper's 20x20 grid, 1 m cells: cell 212 = (row 10, col 11), 233 = (11, 12); DO_S1
reciprocates on P1 = 229..237 (row 11, cols 8..16, L_DO = 8 m); DO_S2 on
P2 = 170, 191, 212, 233 (the diagonal the rover drives).  Dr = Do = 1, V_R = V_DO = 1.
"""

from __future__ import annotations

import math

import numpy as np

from iaco_onboard.grid import OccupancyGrid
from iaco_onboard.planners import astar
from iaco_onboard.tracker import Track

G = OccupancyGrid(np.zeros((20, 20), dtype=bool))
SQ2 = math.sqrt(2.0)


def c(n: int) -> tuple[float, float]:
    return G.number_center_xy(n)


def planner(grid, start, goal):
    return astar.plan(grid, start, goal, "strict")


def track(tid, xy, v, route=None, confirmed=True, diameter=1.0) -> Track:
    speed = math.hypot(*v)
    # seen for 5 s; a hand-built route stands for one learned end to end (both turns seen)
    return Track(tid, xy[0], xy[1], v[0], v[1], diameter, speed, 0.0, 10, route, confirmed, -5.0, speed,
                 tuple(route) if route is not None else ())


P1 = (c(229), c(237))
DIAG = [128, 149, 170, 191, 212, 233, 254, 275, 296, 317]  # (6,7) .. (15,16), heading SE


def do_s1(u: float, forward: bool, tid: int = 1) -> Track:
    """DO_S1 at u metres from 229 along P1, heading to 237 when forward."""
    return track(tid, (P1[0][0] + u, P1[0][1]), (1.0 if forward else -1.0, 0.0), P1)


def path_from(number: int) -> list:
    return [c(n) for n in DIAG[DIAG.index(number) + 1:]]


TRAIL_233 = [c(212), c(191), c(170)]   # the diagonal already driven to 233, newest first
