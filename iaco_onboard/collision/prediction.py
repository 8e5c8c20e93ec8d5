"""Prediction: where each obstacle will be (Hypotheses 2–4 of Li & Wang 2020, Section 3.2.1).

Map frame (m), vehicle clock (s).  **DO_s** is the obstacle's predicted route: the learned
reciprocating route ``(A, B)`` when known (Hypothesis 4: uniform reciprocating motion at
V_DO, its cruise speed), else the straight segment from the obstacle to where its velocity
takes it in ``unknown_route_horizon_s``; a slow track (below ``MIN_OBSTACLE_SPEED_M_S``) is
stationary.  Each is an :class:`~iaco_onboard.motion.ObstacleMotion`, the one motion model
the tracker also coasts its tracks by (:mod:`iaco_onboard.motion`, with Eq 4's folding of
the travelled length onto the route, :func:`~iaco_onboard.motion.fold_route_position`).

**Motion hypotheses** (beyond the paper; :func:`track_hypotheses`): where a track's
prediction rests on a guess, every hypothesis is tested and the most restrictive decision
kept (and every hypothesis is a hazard of the joint tests): a route end that is a guess
(``Track.route_seen``: the far end after one reversal, or a reversal made out of sight),
while the track is coasting unseen, also as turning at the farthest centres actually seen;
a route-less track that slowed to a stop after cruising, within ``TURNAROUND_S``, as
setting off again either way at its cruise speed (a reversal, not a parked obstacle);
optionally (``reverse_hypothesis_m``) a route-less track near the rover as turning back
now; a route-less track heading into the static map, once followed for
``WALL_TURN_MIN_SEEN_S``, as also turning back where the map stops it.  The evasion layer
adds one more (:func:`run_on_hypothesis`): unless both ends of its route were seen, a track
may run on at its measured velocity past all of these.  The tracker's lost
routes (a dropped track's route, its obstacle somewhere on it) become hypotheses too
(:func:`lost_route_hypotheses`).  A track seen to come back where it was, heading the same
way, on a path its straight route does not explain (a route with corners, a loop: the
tracker's ``Track.cycle``), has one hypothesis: round that path again
(:func:`cycle_hypothesis`, a ``"circuit"`` motion).

Every hypothesis is a :class:`Hypothesis`: which obstacle, which kind of guess, where it is,
how long its evidence has been followed and its :class:`ObstacleMotion`.  The per-track
tests (:mod:`.cases`) and the joint tests (:mod:`.hazard`) read hypotheses and nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..motion import ObstacleMotion, cycle_motion, straight_motion
from ..tracker import Track
from .geometry import XY
from .params import MIN_OBSTACLE_SPEED_M_S, ExecutiveParams

#: A track farther than this (m) from its learned route: the route is ignored.
ROUTE_STALE_M = 1.0
#: The wall-turn hypothesis only for a track followed this long (vehicle s): a fresh track's heading is a guess.
WALL_TURN_MIN_SEEN_S = 1.0
#: No lost-route stand-in this close (m) to the rover: the lidar would see the obstacle there.
LOST_ROUTE_SEEN_WITHIN_M = 1.5
#: A route-less track that slowed to a stop after cruising is turning, not stationary, this long (s; 0: never).
TURNAROUND_S = 3.0


#: motion_from_track's answers for the tracks of the latest scans: the executive, the
#: evasion layer (every pose) and the stuck replan ask again and again about the same
#: (immutable) Track objects.  Keyed by identity; holds its objects, so ids are not reused.
_MOTIONS: dict[tuple[int, int], tuple[Track, object, "ObstacleMotion"]] = {}
_MOTIONS_MAX = 512


def motion_from_track(track: Track, params: ExecutiveParams) -> ObstacleMotion:
    """The executive's motion model of a track (see the module docstring for DO_s)."""
    key = (id(track), id(params))
    hit = _MOTIONS.get(key)
    if hit is not None and hit[0] is track and hit[1] is params:
        return hit[2]
    motion = _motion_from_track(track, params)
    if len(_MOTIONS) >= _MOTIONS_MAX:
        _MOTIONS.clear()
    _MOTIONS[key] = (track, params, motion)
    return motion


def _motion_from_track(track: Track, params: ExecutiveParams) -> ObstacleMotion:
    return _motion((float(track.x_m), float(track.y_m)), np.array([track.vx_m_s, track.vy_m_s], dtype=float),
                   float(track.speed_m_s), float(track.cruise_speed_m_s), track.route, params)


def _motion(pos: XY, v: np.ndarray, speed: float, cruise: float, route, params: ExecutiveParams) -> ObstacleMotion:
    """DO_s of an obstacle at ``pos`` moving at ``v`` (|v| = ``speed``, steady speed
    ``cruise``) with a reciprocating ``route`` (A, B) or None (module docstring)."""
    if route is not None:
        a, b = (tuple(map(float, route[0])), tuple(map(float, route[1])))
        ab = np.subtract(b, a)
        length = float(np.hypot(*ab))
        if length > 1e-6:
            rel = np.subtract(pos, a)
            u0 = float(np.dot(rel, ab) / length)
            perp = abs(float(ab[0] * rel[1] - ab[1] * rel[0])) / length
            vdo = max(speed, cruise)
            if perp <= ROUTE_STALE_M and vdo >= MIN_OBSTACLE_SPEED_M_S:
                # at a reversal the speed dips: by the tracker's convention it heads to A then
                forward = bool(np.dot(v, ab) > 0) if speed >= MIN_OBSTACLE_SPEED_M_S else False
                return ObstacleMotion("reciprocating", a, b, min(max(u0, 0.0), length), forward, vdo)
    if speed >= MIN_OBSTACLE_SPEED_M_S:
        # its steady (cruise) speed, not the momentary fit, along the current heading
        vdo = max(speed, cruise)
        u, reach = v / speed, _reach_m(vdo, params)
        end = (pos[0] + u[0] * reach, pos[1] + u[1] * reach)
        return ObstacleMotion("linear", pos, end, 0.0, True, vdo)
    return ObstacleMotion("stationary", pos, pos, 0.0, True, 0.0)


def linear_reach_m(track: Track, params: ExecutiveParams) -> float:
    """How far (m) the straight-line prediction of a route-less track runs: its cruise
    speed (not the momentary fit) for ``unknown_route_horizon_s``."""
    return _reach_m(max(float(track.speed_m_s), float(track.cruise_speed_m_s)), params)


def _reach_m(vdo_m_s: float, params: ExecutiveParams) -> float:
    return vdo_m_s * params.unknown_route_horizon_s


#: The kinds of :class:`Hypothesis` (module docstring, "Motion hypotheses").
HYPOTHESIS_KINDS = ("observed", "seen_route", "turnaround", "turned_back", "wall_turn", "lost_route", "cycle",
                    "run_on")


@dataclass(frozen=True)
class Hypothesis:
    """One way one obstacle may move: ``kind`` (:data:`HYPOTHESIS_KINDS`; ``"observed"``
    is the tracker's own prediction), the obstacle's track id, where it is now (map m),
    its velocity under this hypothesis (m/s), its measured diameter (m), how long the
    evidence has been followed (s; inf for a lost route, which was followed until it was
    dropped), the number of turning points seen, whether the motion rests on a route
    (learned or guessed: a detour for a sibling hypothesis keeps off it) and the motion."""

    track_id: int
    kind: str
    xy: XY
    velocity_m_s: XY
    diameter_m: float
    followed_s: float
    turning_points: int
    on_route: bool
    motion: ObstacleMotion

    @property
    def route(self) -> tuple[tuple[XY, XY], ...] | None:
        """The segments of the route the obstacle comes back on under this hypothesis (a
        reciprocating segment (A, B), or a circuit's legs); None when it is predicted off
        any route (straight on, or standing: a stale route is not one)."""
        return self.motion.swept_segments() if self.motion.kind in ("reciprocating", "circuit") else None


#: ``_hypothesis(route=...)`` default: the track's own route.
_OWN_ROUTE = object()


def _hypothesis(track: Track, kind: str, params: ExecutiveParams, *, v=None, speed: float | None = None,
                route=_OWN_ROUTE) -> Hypothesis:
    """``track`` under one hypothesis: its velocity ``v`` and ``speed`` (default its own)
    and its ``route`` (default its own; None: route-less)."""
    route = track.route if route is _OWN_ROUTE else route
    if v is None and speed is None and route is track.route:
        motion = motion_from_track(track, params)
        v = (float(track.vx_m_s), float(track.vy_m_s))
    else:
        v = (float(track.vx_m_s), float(track.vy_m_s)) if v is None else (float(v[0]), float(v[1]))
        speed = float(track.speed_m_s) if speed is None else float(speed)
        motion = _motion((float(track.x_m), float(track.y_m)), np.array(v, dtype=float), speed,
                         float(track.cruise_speed_m_s), route, params)
    return _of_track(track, kind, v, motion, len(track.turning_points), route is not None)


def _of_track(track: Track, kind: str, v: XY, motion: ObstacleMotion, turning_points: int,
              on_route: bool) -> Hypothesis:
    """The :class:`Hypothesis` of ``track`` moving as ``motion`` (velocity ``v`` m/s)."""
    return Hypothesis(track.id, kind, (float(track.x_m), float(track.y_m)), v, float(track.diameter_m),
                      track.last_seen_s - track.first_seen_s, turning_points, on_route, motion)


def track_hypotheses(track: Track, params: ExecutiveParams, rover: XY | None = None) -> list[Hypothesis]:
    """The motion hypotheses of one track (module docstring, "Motion hypotheses"): the
    executive evaluates each and keeps the most restrictive decision.  Those of
    :func:`_guessed_motion_hypotheses`, and a route-less moving track whose line runs into
    the static map within its prediction horizon (``Track.free_travel_m``) also as
    reciprocating (Hypothesis 4) with its turn there, at the wall: it cannot run on through
    it (an obstacle that just crossed the path and turns back, unseen, at a wall corner
    meets a rover following behind it).  A track with a cycle its route does not explain
    has that one hypothesis (:func:`cycle_hypothesis`): a whole period was seen."""
    cyc = cycle_hypothesis(track)
    if cyc is not None:
        return [cyc]
    hyps = _guessed_motion_hypotheses(track, params, rover)
    turned = wall_turn_hypothesis(track, params)
    if turned is not None:
        hyps.append(turned)
    return hyps


def cycle_hypothesis(track: Track) -> Hypothesis | None:
    """``track`` going round its :attr:`~iaco_onboard.tracker.Track.cycle` again (a
    ``"circuit"`` motion at the cycle's length over its period), from where it is now;
    None without a cycle, when the track is not moving, or when its learned straight route
    already explains the cycle (:func:`~iaco_onboard.motion.cycle_motion`: Hypothesis 4
    as the paper has it)."""
    if float(track.speed_m_s) < MIN_OBSTACLE_SPEED_M_S:
        return None
    around = cycle_motion(track.cycle, track.cycle_period_s, track.route)
    if around is None:
        return None
    # where it is now round it (the cycle is as of its last sighting; a coasting track has gone on round)
    motion = replace(around, u0_m=around.arc_position_m((track.x_m, track.y_m), (track.vx_m_s, track.vy_m_s)))
    # a cycle is a route seen end to end
    return _of_track(track, "cycle", (float(track.vx_m_s), float(track.vy_m_s)), motion,
                     max(2, len(track.turning_points)), True)


def measured_motion(track: Track) -> ObstacleMotion:
    """``track`` straight on at its measured velocity from where it was measured, with no
    end (standing when it has no velocity): the tracker's momentary fit, not DO_s."""
    return straight_motion((track.x_m, track.y_m), (track.vx_m_s, track.vy_m_s))


def run_on_hypothesis(track: Track) -> Hypothesis | None:
    """``track`` running on at its measured velocity, past where its other hypotheses stop
    or turn it (:func:`measured_motion`), unless both ends of its route are turns seen: with
    no route, or an end that is a guess, nothing seen says where it turns.  The evasion
    layer's at short range (:mod:`iaco_onboard.evasion`); None when both ends were seen."""
    if track.route is not None and track.route_seen is None:
        return None
    return _of_track(track, "run_on", (float(track.vx_m_s), float(track.vy_m_s)), measured_motion(track),
                     len(track.turning_points), False)


def wall_turn_hypothesis(track: Track, params: ExecutiveParams) -> Hypothesis | None:
    """``track`` on a reciprocating route that turns where the static map stops it
    (``free_travel_m`` ahead) and runs back as far as its linear prediction would have run
    on; None when it has a route, is not moving, has been followed for less than
    ``WALL_TURN_MIN_SEEN_S`` or the map lets it run on past the prediction horizon (a
    track first seen a scan or two ago has a heading fitted to a few returns)."""
    speed = float(track.speed_m_s)
    if (track.route is not None or speed < MIN_OBSTACLE_SPEED_M_S or not math.isfinite(track.free_travel_m)
            or track.last_seen_s - track.first_seen_s < WALL_TURN_MIN_SEEN_S):
        return None
    reach_m = linear_reach_m(track, params)
    if track.free_travel_m >= reach_m:
        return None
    ux, uy = track.vx_m_s / speed, track.vy_m_s / speed
    ahead, back = float(track.free_travel_m), max(reach_m - float(track.free_travel_m), 0.5)
    wall = (track.x_m + ux * ahead, track.y_m + uy * ahead)
    far = (track.x_m - ux * back, track.y_m - uy * back)
    # B is the turn it is heading to (the tracker's convention: from B it runs to A)
    return _hypothesis(track, "wall_turn", params, route=(far, wall))


def _guessed_motion_hypotheses(track: Track, params: ExecutiveParams, rover: XY | None = None) -> list[Hypothesis]:
    """The hypotheses for a prediction resting on a guess:

    * A route-less track that slowed below ``MIN_OBSTACLE_SPEED_M_S`` after cruising, within
      ``TURNAROUND_S`` of last moving: it is reversing (Hypothesis 4), so two hypotheses
      setting off at its cruise speed one way and the other — not a stationary obstacle.
    * A route-less moving track within ``reverse_hypothesis_m`` of ``rover`` (off by
      default): as observed, and turned back now.
    * A track whose route has a guessed end (``Track.route_seen``) while it is coasting
      (unseen): as observed, and on the route as seen, turning at the
      farthest centres observed.  The two bound where it can be (a track coasting towards
      a guessed end past the real one is otherwise predicted away from the rover).
    * Otherwise the track as observed."""
    speed, cruise = float(track.speed_m_s), float(track.cruise_speed_m_s)
    if (track.route is None and TURNAROUND_S > 0 and speed < MIN_OBSTACLE_SPEED_M_S
            and cruise >= MIN_OBSTACLE_SPEED_M_S and speed > 1e-3
            and track.last_seen_s - track.last_moving_s <= TURNAROUND_S):
        # it has been moving and has slowed to (nearly) nothing: a reversal (Hypothesis 4), not a
        # new static obstacle — it sets off again at its cruise speed, one way or the other
        ux, uy = track.vx_m_s / speed, track.vy_m_s / speed
        return [_hypothesis(track, "turnaround", params, v=(k * cruise * ux, k * cruise * uy), speed=cruise)
                for k in (1.0, -1.0)]
    if (track.route is None and params.reverse_hypothesis_m > 0 and rover is not None
            and math.dist(rover, (track.x_m, track.y_m)) <= params.reverse_hypothesis_m
            and track.speed_m_s >= MIN_OBSTACLE_SPEED_M_S):
        # no reversal seen yet (Hypothesis 4: it reciprocates): near the rover it may turn back now
        return [_hypothesis(track, "observed", params),
                _hypothesis(track, "turned_back", params, v=(-track.vx_m_s, -track.vy_m_s))]
    if track.route is None or track.route_seen is None or not track.coasting:
        return [_hypothesis(track, "observed", params)]
    a, b = (tuple(map(float, e)) for e in track.route_seen)
    if math.dist(a, b) < 0.5:
        return [_hypothesis(track, "observed", params)]
    return [_hypothesis(track, "observed", params), _hypothesis(track, "seen_route", params, route=(a, b))]


def scan_hypotheses(tracks, lost_routes, rover: XY, params: ExecutiveParams
                    ) -> tuple[list[tuple[Track, list[Hypothesis]]], list[Hypothesis]]:
    """One scan's hypotheses, the one prediction that the executive judges and the stuck
    replan keeps off: every confirmed track (unconfirmed ones are ignored) with its
    :func:`track_hypotheses`, in the tracker's order, and the hypotheses of ``lost_routes``
    (:func:`lost_route_hypotheses`).  ``rover``: the rover's position (map m)."""
    per_track = [(t, track_hypotheses(t, params, rover)) for t in tracks if t.confirmed]
    return per_track, lost_route_hypotheses(lost_routes, rover, params)


def route_segments(hypotheses) -> list[tuple[XY, XY, float]]:
    """The routes the obstacles of ``hypotheses`` come back on, once each: (A, B, the
    obstacle's measured diameter m) of every segment of every hypothesis with a
    :attr:`Hypothesis.route` (learned, guessed, lost or a circuit)."""
    out = []
    for h in hypotheses:
        for a, b in h.route or ():
            seg = ((float(a[0]), float(a[1])), (float(b[0]), float(b[1])), float(h.diameter_m))
            if seg not in out:
                out.append(seg)
    return out


def resting_places(hypotheses) -> list[tuple[XY, XY, float]]:
    """Where the obstacles of ``hypotheses`` stand, once each, in the form of
    :func:`route_segments`: (P, P, the obstacle's measured diameter m) of every hypothesis
    whose motion is standing (a route-less track at rest)."""
    out = []
    for h in hypotheses:
        if h.motion.kind == "stationary":
            rest = ((float(h.xy[0]), float(h.xy[1])), (float(h.xy[0]), float(h.xy[1])), float(h.diameter_m))
            if rest not in out:
                out.append(rest)
    return out


def lost_route_hypotheses(lost_routes, rover: XY | None, params: ExecutiveParams,
                          spacing_m: float = 1.0) -> list[Hypothesis]:
    """Hypotheses for the obstacles of the tracker's lost routes (:class:`~iaco_onboard.tracker.LostRoute`:
    the route of a dropped track, its obstacle somewhere on it, phase unknown): on each
    route, one every ``spacing_m`` from end to end, each heading either way at the route's
    speed, both ends as turning points — none within ``LOST_ROUTE_SEEN_WITHIN_M`` of
    ``rover`` (the lidar sees that close: it would be a track).  The executive tests each on
    its own, so the rover keeps out of the route's band until the route is forgotten."""
    out = []
    for lr in lost_routes:
        a, b = np.asarray(lr.a, dtype=float), np.asarray(lr.b, dtype=float)
        length = float(np.hypot(*(b - a)))
        if length < 1e-6 or lr.speed_m_s < MIN_OBSTACLE_SPEED_M_S:
            continue
        u = (b - a) / length
        n = max(1, int(math.ceil(length / spacing_m)))
        for f in np.linspace(0.0, length, n + 1):
            x, y = (float(v) for v in a + f * u)
            if rover is not None and math.dist(rover, (x, y)) < LOST_ROUTE_SEEN_WITHIN_M:
                continue
            for k in (1.0, -1.0):
                v = (k * lr.speed_m_s * float(u[0]), k * lr.speed_m_s * float(u[1]))
                speed = float(lr.speed_m_s)
                motion = _motion((x, y), np.array(v, dtype=float), speed, speed, (lr.a, lr.b), params)
                out.append(Hypothesis(lr.id, "lost_route", (x, y), v, float(lr.diameter_m), math.inf, 2, True,
                                      motion))
    return out
