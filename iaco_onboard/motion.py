"""Obstacle motion: the one model of where a moving obstacle will be (map frame m, s from now).

The tracker predicts its tracks by it (association, a coasting track's position:
:meth:`iaco_onboard.tracker.ObstacleTracker.update`), and every hypothesis of the collision
layer is one (:mod:`iaco_onboard.collision.prediction`).  :class:`ObstacleMotion` is
reciprocating on a segment (Hypothesis 4 of Li & Wang 2020, Section 3.2.1, with Eq 4's
folding, :func:`fold_route_position`), straight on (up to ``reach_m``: where the static map
stops it), standing, or round a closed polyline (a cycle seen, :mod:`iaco_onboard.cycle`).
Pure: numpy + stdlib.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .grid import point_segment_distance

XY = tuple[float, float]

#: A cycle whose every vertex lies this close (m) to a track's straight route is that route.
CYCLE_ON_ROUTE_M = 0.5


def fold_route_position(l_doc_m: float, l_do_m: float) -> tuple[float, bool]:
    """Eq 4: where an obstacle is after travelling ``l_doc_m`` from the start A of a
    one-way route of length ``l_do_m`` (reciprocating).  Returns (distance from A, True
    when moving forward A→B).  E.g. L_DO = 8, L_DOC = 19 → (3.0, True)."""
    if l_do_m <= 0:
        return 0.0, True
    n = math.floor(l_doc_m / l_do_m)
    rem = l_doc_m - n * l_do_m
    if n % 2 == 0:
        return rem, True
    return l_do_m - rem, False


@dataclass(frozen=True)
class ObstacleMotion:
    """Predicted obstacle motion, map frame.  ``kind``: ``"reciprocating"`` on segment
    a→b (position ``u0_m`` from a, heading to b when ``forward``), ``"linear"`` from a
    along a→b at ``speed_m_s`` (not folded) for at most ``reach_m`` (then standing: where
    the static map stops it), ``"stationary"`` at a, or ``"circuit"``: round
    the closed polyline ``vertices`` (first = last = a = b), ``u0_m`` round from a now,
    again and again at ``speed_m_s`` (:mod:`iaco_onboard.cycle`).  Route positions ``u``
    are arc lengths from a along the route (:meth:`legs`)."""

    kind: str
    a: XY
    b: XY
    u0_m: float
    forward: bool
    speed_m_s: float
    vertices: tuple[XY, ...] = ()
    reach_m: float = math.inf

    @property
    def length_m(self) -> float:
        """The route's length (m): a→b, or once round a circuit."""
        if self.kind == "circuit":
            return float(self._circuit()[2][-1])
        return math.dist(self.a, self.b)

    def legs(self) -> tuple[tuple[XY, XY, float], ...]:
        """The straight pieces the obstacle moves on: (start, end, u of the start m)."""
        if self.kind != "circuit":
            return ((self.a, self.b, 0.0),)
        v, _, cum = self._circuit()
        return tuple((tuple(map(float, v[i])), tuple(map(float, v[i + 1])), float(cum[i]))
                     for i in range(len(v) - 1) if cum[i + 1] > cum[i])

    def _circuit(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(vertices (n, 2), unit leg directions (n-1, 2), arc length at each vertex); cached."""
        hit = self.__dict__.get("_legs")
        if hit is None:
            v = np.asarray(self.vertices, dtype=float).reshape(-1, 2)
            seg = np.diff(v, axis=0)
            ln = np.hypot(seg[:, 0], seg[:, 1])
            unit = seg / np.maximum(ln, 1e-12)[:, None]
            hit = (v, unit, np.concatenate([[0.0], np.cumsum(ln)]))
            self.__dict__["_legs"] = hit       # a cache, not a field
        return hit

    def _on_circuit(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(positions, unit headings) at times ``t`` (s from now) round a circuit."""
        return self._circuit_at(np.mod(self.u0_m + self.speed_m_s * t, self.length_m))

    def _circuit_at(self, u_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(points, unit leg directions) of a circuit at arc lengths ``u_m`` (0 <= u < length) from a."""
        v, unit, cum = self._circuit()
        i = np.clip(np.searchsorted(cum, u_m, side="right") - 1, 0, len(unit) - 1)
        return v[i] + (u_m - cum[i])[:, None] * unit[i], unit[i]

    def _dir(self) -> np.ndarray:
        """Unit direction a→b (zeros when a = b); computed once (read-only)."""
        d = self.__dict__.get("_unit")
        if d is None:
            d = np.subtract(self.b, self.a)
            n = float(np.hypot(*d))
            d = d / n if n > 0 else np.zeros(2)
            d.flags.writeable = False
            self.__dict__["_unit"] = d       # a cache, not a field: equality and hashing ignore it
        return d

    def _fold(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        length = self.length_m
        w0 = self.u0_m if self.forward else 2 * length - self.u0_m
        m = np.mod(w0 + self.speed_m_s * t, 2 * length)
        u = np.where(m <= length, m, 2 * length - m)
        sign = np.where(m < length, 1.0, -1.0)
        return u, sign

    def positions(self, t) -> np.ndarray:
        """(n, 2) positions at times ``t`` (s from now)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        a, d = np.asarray(self.a, dtype=float), self._dir()
        if self.kind == "stationary" or self.speed_m_s <= 0:
            return np.repeat(a[None, :], len(t), axis=0)
        if self.kind == "circuit":
            return self._on_circuit(t)[0] if self.length_m > 0 else np.repeat(a[None, :], len(t), axis=0)
        if self.kind == "linear" or self.length_m <= 0:
            return a[None, :] + np.minimum(self.speed_m_s * t, self.reach_m)[:, None] * d[None, :]
        u, _ = self._fold(t)
        return a[None, :] + u[:, None] * d[None, :]

    def velocities(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        d = self._dir()
        if self.kind == "stationary" or self.speed_m_s <= 0:
            return np.zeros((len(t), 2))
        if self.kind == "circuit":
            return self.speed_m_s * self._on_circuit(t)[1] if self.length_m > 0 else np.zeros((len(t), 2))
        if self.kind == "linear" or self.length_m <= 0:
            on = (self.speed_m_s * t < self.reach_m)[:, None]
            return np.where(on, (self.speed_m_s * d)[None, :], 0.0)
        _, sign = self._fold(t)
        return (sign * self.speed_m_s)[:, None] * d[None, :]

    def time_to_u(self, u_m: float) -> float:
        """Earliest time (s) the obstacle is at route position ``u_m`` (inf: never)."""
        if self.kind == "stationary" or self.speed_m_s <= 0:
            return 0.0 if abs(u_m - self.u0_m) < 1e-9 else math.inf
        if self.kind == "circuit":
            return ((u_m - self.u0_m) % self.length_m) / self.speed_m_s if self.length_m > 0 and u_m >= 0 else math.inf
        if self.kind == "linear" or self.length_m <= 0:
            return u_m / self.speed_m_s if 0 <= u_m <= self.reach_m else math.inf
        length = self.length_m
        w0 = self.u0_m if self.forward else 2 * length - self.u0_m
        return min(((target - w0) % (2 * length)) / self.speed_m_s for target in (u_m, 2 * length - u_m))

    def swept_segments(self) -> tuple[tuple[XY, XY], ...]:
        """The segments the obstacle sweeps (its route's legs; a→b for the other kinds)."""
        return tuple((a, b) for a, b, _ in self.legs())

    def route_points(self, u_lo_m: float, u_hi_m: float) -> list[XY]:
        """The route from ``u_lo_m`` to ``u_hi_m`` (m, clipped to a→b; on a circuit taken
        round it, negative meaning before a) as a polyline: its ends and the vertices between."""
        if self.kind != "circuit":
            lo, hi = max(0.0, u_lo_m), min(self.length_m, u_hi_m)
            d = self._dir()
            return [tuple(map(float, np.asarray(self.a) + u * d)) for u in (lo, hi)] if hi > lo else []
        v, _, cum = self._circuit()
        total = float(cum[-1])
        if total <= 0 or u_hi_m <= u_lo_m:
            return []
        hi = min(u_hi_m, u_lo_m + total)
        inner = [k * total + float(c) for k in (-1, 0, 1) for c in cum[1:-1] if u_lo_m < k * total + float(c) < hi]
        us = np.array([u_lo_m] + sorted(inner) + [hi])
        return [(float(x), float(y)) for x, y in self._circuit_at(np.mod(us, total))[0]]

    def arc_position_m(self, xy, heading) -> float:
        """Where (arc length m from a) the point ``xy`` lies round a circuit: its projection
        on the nearest leg among those running along ``heading`` (a velocity; any leg when it
        is zero or none does), so that a path that comes back on itself places it on the leg
        the obstacle is driving."""
        v, _, cum = self._circuit()
        seg = np.diff(v, axis=0)
        ln = np.hypot(seg[:, 0], seg[:, 1])
        ok = ln > 1e-9
        if not bool(ok.any()):
            return 0.0
        p = np.asarray(xy, dtype=float)
        f = np.clip(np.einsum("ij,ij->i", p[None, :] - v[:-1], seg) / np.where(ok, ln ** 2, 1.0), 0.0, 1.0)
        dist = np.hypot(*(v[:-1] + f[:, None] * seg - p[None, :]).T)
        along = np.einsum("ij,j->i", seg, np.asarray(heading, dtype=float)) > 0
        pick = ok & along if bool((ok & along).any()) else ok
        i = int(np.argmin(np.where(pick, dist, np.inf)))
        return float(cum[i] + f[i] * ln[i])


def straight_motion(xy: XY, velocity: XY, reach_m: float = math.inf) -> ObstacleMotion:
    """An obstacle at ``xy`` going straight on at ``velocity`` (m/s) for at most ``reach_m``
    (then standing): a ``"linear"`` motion, or ``"stationary"`` at ``xy`` with no velocity."""
    x, y = float(xy[0]), float(xy[1])
    vx, vy = float(velocity[0]), float(velocity[1])
    speed = math.hypot(vx, vy)
    if speed <= 0.0:
        return ObstacleMotion("stationary", (x, y), (x, y), 0.0, True, 0.0)
    return ObstacleMotion("linear", (x, y), (x + vx / speed, y + vy / speed), 0.0, True, speed, reach_m=reach_m)


def route_explains_cycle(vertices, route) -> bool:
    """Whether the reciprocating ``route`` (A, B) or None already explains the closed path
    ``vertices``: every vertex within ``CYCLE_ON_ROUTE_M`` of it (Hypothesis 4 as the paper
    has it; a straight shuttle seen to come back is no new route)."""
    if route is None or len(vertices) == 0:
        return False
    a, b = (np.asarray(e, dtype=float) for e in route)
    return float(np.max(point_segment_distance(np.asarray(vertices, dtype=float), a, b))) <= CYCLE_ON_ROUTE_M


def cycle_motion(vertices, period_s: float, route) -> ObstacleMotion | None:
    """An obstacle going round the closed path ``vertices`` (first = last = where it was
    last seen) again, once every ``period_s``: a ``"circuit"`` from its first vertex at the
    path's length over the period.  None without such a path (fewer than three vertices, no
    length, no period) or when the reciprocating ``route`` already explains it
    (:func:`route_explains_cycle`)."""
    if len(vertices) < 3 or period_s <= 0 or route_explains_cycle(vertices, route):
        return None
    length = float(np.sum(np.hypot(*np.diff(np.asarray(vertices, dtype=float), axis=0).T)))
    if length <= 0:
        return None
    return ObstacleMotion("circuit", vertices[0], vertices[0], 0.0, True, length / period_s, tuple(vertices))
