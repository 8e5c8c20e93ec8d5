"""Moving obstacles: uniform reciprocating motion along a polyline (pure; numpy only).

Li & Wang 2020, Hypothesis 4 / Eqs 2-4: an obstacle moves at constant speed V_DO from the
first route point to the last (one-way length L_DO), turns instantly and comes back, for
ever.  Its arc length from the route start after travelling L_DOC is a triangle wave:

    n = floor(L_DOC / L_DO)
    s = L_DOC - n * L_DO            if n even   (outbound leg, Eq 4 first line)
    s = L_DO - (L_DOC - n * L_DO)   if n odd    (return leg, Eq 4 second line)

with L_DOC = start_offset_m + V_DO * t (Eq 3; ``start_offset_m`` shifts the phase: how far
along the out-and-back cycle the obstacle is at t = 0).  Position is a pure function of
time, so the sim is deterministic and tests can check it by hand.
"""

from __future__ import annotations

import math

import numpy as np


def eq4_arc_position(l_doc_m: float, l_do_m: float) -> float:
    """Eq 4 as written: arc length from the route start (m) after travelling ``l_doc_m``
    along a route of one-way length ``l_do_m``."""
    if l_do_m <= 0:
        return 0.0
    n = math.floor(l_doc_m / l_do_m)
    rem = l_doc_m - n * l_do_m
    return rem if n % 2 == 0 else l_do_m - rem


def route_lengths(route_xy_m: np.ndarray) -> np.ndarray:
    """Cumulative arc length (m) at each route point, starting at 0."""
    seg = np.hypot(*np.diff(np.asarray(route_xy_m, dtype=float), axis=0).T)
    return np.concatenate([[0.0], np.cumsum(seg)])


def point_at_arc(route_xy_m: np.ndarray, cum_m: np.ndarray, s_m: float) -> tuple[float, float]:
    """Map-frame point (m) at arc length ``s_m`` along the polyline (clamped to its ends)."""
    s = min(max(s_m, 0.0), float(cum_m[-1]))
    i = int(np.searchsorted(cum_m, s, side="right") - 1)
    i = min(max(i, 0), len(cum_m) - 2)
    seg = cum_m[i + 1] - cum_m[i]
    f = 0.0 if seg <= 0 else (s - cum_m[i]) / seg
    a, b = route_xy_m[i], route_xy_m[i + 1]
    return (float(a[0] + f * (b[0] - a[0])), float(a[1] + f * (b[1] - a[1])))


class Reciprocator:
    """One obstacle's kinematics: ``position(t_s)`` -> (x_m, y_m), ``velocity(t_s)``."""

    def __init__(self, route_xy_m, speed_m_s: float, start_offset_m: float = 0.0):
        self.route = np.asarray(route_xy_m, dtype=float).reshape(-1, 2)
        self.cum = route_lengths(self.route)
        self.length_m = float(self.cum[-1])
        self.speed_m_s = float(speed_m_s)
        self.start_offset_m = float(start_offset_m)

    def arc(self, t_s: float) -> float:
        """Arc length from the route start (m) at obstacle time ``t_s`` (Eqs 3-4)."""
        return eq4_arc_position(self.start_offset_m + self.speed_m_s * max(t_s, 0.0), self.length_m)

    def position(self, t_s: float) -> tuple[float, float]:
        return point_at_arc(self.route, self.cum, self.arc(t_s))

    def direction(self, t_s: float) -> int:
        """+1 on the outbound leg (towards the last route point), -1 on the way back."""
        if self.length_m <= 0 or self.speed_m_s == 0:
            return 0
        n = math.floor((self.start_offset_m + self.speed_m_s * max(t_s, 0.0)) / self.length_m)
        return 1 if n % 2 == 0 else -1

    def velocity(self, t_s: float) -> tuple[float, float]:
        """Map-frame velocity (m/s) along the current segment."""
        d = self.direction(t_s)
        if d == 0:
            return (0.0, 0.0)
        s = self.arc(t_s)
        i = int(np.searchsorted(self.cum, s, side="right") - 1)
        i = min(max(i, 0), len(self.cum) - 2)
        if d < 0 and i > 0 and math.isclose(s, self.cum[i]):
            i -= 1  # at a vertex on the way back: use the segment behind
        a, b = self.route[i], self.route[i + 1]
        u = (b - a) / max(np.hypot(*(b - a)), 1e-12)
        return (float(d * self.speed_m_s * u[0]), float(d * self.speed_m_s * u[1]))
