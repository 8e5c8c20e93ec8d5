"""Moving obstacles: the paper's reciprocating motion and the campaign families' timetables (pure; numpy only).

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

import bisect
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
    return _point_at_arc(np.asarray(route_xy_m, dtype=float).tolist(), np.asarray(cum_m, dtype=float).tolist(), s_m)


def _point_at_arc(route: list, cum: list, s_m: float) -> tuple[float, float]:
    """:func:`point_at_arc` on plain lists (the per-step path: no numpy scalars)."""
    s = min(max(s_m, 0.0), cum[-1])
    i = bisect.bisect_right(cum, s) - 1
    i = min(max(i, 0), len(cum) - 2)
    seg = cum[i + 1] - cum[i]
    f = 0.0 if seg <= 0 else (s - cum[i]) / seg
    (ax, ay), (bx, by) = route[i], route[i + 1]
    return (ax + f * (bx - ax), ay + f * (by - ay))


class Reciprocator:
    """One obstacle's kinematics: ``position(t_s)`` -> (x_m, y_m), ``velocity(t_s)``."""

    def __init__(self, route_xy_m, speed_m_s: float, start_offset_m: float = 0.0):
        self.route = np.asarray(route_xy_m, dtype=float).reshape(-1, 2)
        self.cum = route_lengths(self.route)
        self.length_m = float(self.cum[-1])
        self.speed_m_s = float(speed_m_s)
        self.start_offset_m = float(start_offset_m)
        self._route_list, self._cum_list = self.route.tolist(), self.cum.tolist()

    def arc(self, t_s: float) -> float:
        """Arc length from the route start (m) at obstacle time ``t_s`` (Eqs 3-4)."""
        return eq4_arc_position(self.start_offset_m + self.speed_m_s * max(t_s, 0.0), self.length_m)

    def position(self, t_s: float) -> tuple[float, float]:
        return _point_at_arc(self._route_list, self._cum_list, self.arc(t_s))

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


# --------------------------------------------------------------------------- timetables
# The campaign families' motion models (issue 24) beside the paper's Reciprocator.  Each is a
# Timetable: legs (t0_s, t1_s, from_xy, to_xy) of straight motion at constant speed or of
# standing still (from == to), over one period (cyclic) or once.  Position is a pure function
# of obstacle time: the obstacles are blind to the rover, a scenario file fixes the motion.


class Timetable:
    """Piecewise-linear motion through ``legs``; ``cyclic`` repeats them with their total
    duration as the period, otherwise the obstacle stands at the last point afterwards.
    ``phase_s`` shifts where in the legs t = 0 falls; before ``delay_s`` (obstacle time) it
    stands at the first point (a one-shot crossing waits for its moment)."""

    def __init__(self, legs: list[tuple[float, float, tuple[float, float], tuple[float, float]]],
                 cyclic: bool, phase_s: float = 0.0, delay_s: float = 0.0):
        if not legs:
            raise ValueError("a timetable needs at least one leg")
        self.t0 = np.array([l[0] for l in legs], dtype=float)
        self.t1 = np.array([l[1] for l in legs], dtype=float)
        self.a = np.array([l[2] for l in legs], dtype=float).reshape(-1, 2)
        self.b = np.array([l[3] for l in legs], dtype=float).reshape(-1, 2)
        self.period_s = float(self.t1[-1])
        self.cyclic = bool(cyclic) and self.period_s > 0
        self.phase_s = float(phase_s)
        self.delay_s = float(delay_s)
        self._t0, self._t1 = self.t0.tolist(), self.t1.tolist()
        self._a, self._b = self.a.tolist(), self.b.tolist()

    def _local(self, t_s: float) -> float | None:
        """Time into the legs, or None before the start (delay) / after the end (one-shot)."""
        tau = max(t_s, 0.0) - self.delay_s
        if tau < 0:
            return None
        tau += self.phase_s
        if self.cyclic:
            return math.fmod(tau, self.period_s)
        return tau if tau < self.period_s else math.inf

    def _leg(self, tau: float) -> int:
        i = bisect.bisect_right(self._t0, tau) - 1
        return min(max(i, 0), len(self._t0) - 1)

    def position(self, t_s: float) -> tuple[float, float]:
        tau = self._local(t_s)
        if tau is None:
            return tuple(self._a[0])
        if tau == math.inf:
            return tuple(self._b[-1])
        i = self._leg(tau)
        t0 = self._t0[i]
        d = self._t1[i] - t0
        f = 0.0 if d <= 0 else min(max((tau - t0) / d, 0.0), 1.0)
        (ax, ay), (bx, by) = self._a[i], self._b[i]
        return (ax + f * (bx - ax), ay + f * (by - ay))

    def velocity(self, t_s: float) -> tuple[float, float]:
        tau = self._local(t_s)
        if tau is None or tau == math.inf:
            return (0.0, 0.0)
        i = self._leg(tau)
        d = self.t1[i] - self.t0[i]
        if d <= 0:
            return (0.0, 0.0)
        v = (self.b[i] - self.a[i]) / d
        return (float(v[0]), float(v[1]))

    def moving(self, t_s: float) -> bool:
        vx, vy = self.velocity(t_s)
        return vx != 0.0 or vy != 0.0


def _legs_through(points, speed_m_s: float, pauses_s=None, t_s: float = 0.0):
    """Legs visiting ``points`` in order at ``speed_m_s``; ``pauses_s[i]`` (s) spent standing
    at point i on arrival (point 0: before leaving)."""
    legs = []
    pts = [tuple(map(float, p)) for p in points]
    pauses = list(pauses_s or [])
    for i, p in enumerate(pts):
        if i > 0:
            q = pts[i - 1]
            dt = math.hypot(p[0] - q[0], p[1] - q[1]) / speed_m_s
            if dt > 0:
                legs.append((t_s, t_s + dt, q, p))
                t_s += dt
        w = pauses[i] if i < len(pauses) else 0.0
        if w > 0:
            legs.append((t_s, t_s + w, p, p))
            t_s += w
    return legs, t_s


def loop_motion(route_xy_m, speed_m_s: float, start_offset_m: float = 0.0) -> Timetable:
    """A closed circuit, one way round: the route, then back to its first point, for ever;
    ``start_offset_m`` = arc length along the circuit at t = 0."""
    pts = [tuple(map(float, p)) for p in np.asarray(route_xy_m, dtype=float).reshape(-1, 2)]
    legs, _ = _legs_through(pts + [pts[0]], speed_m_s)
    return Timetable(legs, cyclic=True, phase_s=start_offset_m / speed_m_s)


def walker_motion(route_xy_m, speed_m_s: float, pauses_s, start_offset_m: float = 0.0) -> Timetable:
    """Random waypoints with pauses, as written down: waypoint to waypoint at ``speed_m_s``,
    standing ``pauses_s[i]`` at waypoint i, from the last back to the first, for ever."""
    pts = [tuple(map(float, p)) for p in np.asarray(route_xy_m, dtype=float).reshape(-1, 2)]
    legs, _ = _legs_through(pts + [pts[0]], speed_m_s, list(pauses_s) + [0.0])
    return Timetable(legs, cyclic=True, phase_s=start_offset_m / speed_m_s)


def stop_and_go_motion(route_xy_m, speed_m_s: float, stops, start_offset_m: float = 0.0) -> Timetable:
    """The paper's reciprocation with pauses: ``stops`` = [(s_m, pause_s), ...] where s_m is
    the arc length along one out-and-back cycle (0 .. 2 L: ends and mid-route alike) at which
    it stands for pause_s; ``start_offset_m`` is its arc along that cycle at t = 0."""
    route = np.asarray(route_xy_m, dtype=float).reshape(-1, 2)
    cum = route_lengths(route)
    length = float(cum[-1])
    out_back = np.vstack([route, route[-2::-1]])
    cyc = np.concatenate([cum, 2 * length - cum[-2::-1]])
    marks = sorted((float(s) % (2 * length), float(w)) for s, w in stops)
    # points: every route vertex and every stop, in cycle-arc order
    pts, pauses = [], []
    j = 0
    for k in range(len(out_back)):
        while j < len(marks) and marks[j][0] < cyc[k] - 1e-9:
            pts.append(point_at_arc(out_back, cyc, marks[j][0]))
            pauses.append(marks[j][1])
            j += 1
        pts.append(tuple(map(float, out_back[k])))
        w = 0.0
        while j < len(marks) and abs(marks[j][0] - cyc[k]) <= 1e-9:
            w += marks[j][1]
            j += 1
        pauses.append(w)
    # the last point is the first again: its pause belongs to the first
    pauses[0] += pauses[-1]
    pauses[-1] = 0.0
    legs, _ = _legs_through(pts, speed_m_s, pauses)
    # phase: the time at which the cycle arc equals start_offset_m
    s0 = float(start_offset_m) % (2 * length)
    phase = 0.0
    for t0, t1, a, b in legs:
        seg = math.hypot(b[0] - a[0], b[1] - a[1])
        if seg == 0:
            continue
        if s0 <= seg + 1e-12:
            phase = t0 + s0 / speed_m_s
            break
        s0 -= seg
    return Timetable(legs, cyclic=True, phase_s=phase)


def crossing_motion(route_xy_m, speed_m_s: float, depart_s: float) -> Timetable:
    """A one-shot crossing: stands at the route's first point until obstacle time
    ``depart_s``, follows the route once, then stands at its last point."""
    legs, _ = _legs_through(np.asarray(route_xy_m, dtype=float).reshape(-1, 2), speed_m_s)
    return Timetable(legs, cyclic=False, delay_s=depart_s)


MOTIONS = ("reciprocate", "loop", "walker", "stop_and_go", "crossing")


def motion_for(spec, route_xy_m):
    """The kinematics of one ``[[world.obstacles]]`` entry (``spec.motion``)."""
    m = getattr(spec, "motion", "reciprocate")
    if m == "reciprocate" or spec.speed_m_s == 0:
        return Reciprocator(route_xy_m, spec.speed_m_s, spec.start_offset_m)
    if m == "loop":
        return loop_motion(route_xy_m, spec.speed_m_s, spec.start_offset_m)
    if m == "walker":
        return walker_motion(route_xy_m, spec.speed_m_s, spec.pauses_s, spec.start_offset_m)
    if m == "stop_and_go":
        return stop_and_go_motion(route_xy_m, spec.speed_m_s, spec.stops, spec.start_offset_m)
    if m == "crossing":
        return crossing_motion(route_xy_m, spec.speed_m_s, spec.depart_s)
    raise ValueError(f"unknown obstacle motion {m!r}; expected one of {MOTIONS}")
