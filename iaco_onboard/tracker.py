"""Moving-obstacle tracking from sector scans (pure core: numpy + stdlib).

Pipeline per scan (:meth:`ObstacleTracker.update`):

Steps 1–4 (points, the static test, clusters, observations) are :mod:`iaco_onboard.scan_obstacles`;
step 7 (routes) is :mod:`iaco_onboard.track_route`; this module associates, corrects,
coasts and drops tracks (steps 5 and 6):

5. **Association.**  Tracks are predicted to the scan time (:meth:`_TrackState.predict`,
   by the one obstacle motion model, :class:`iaco_onboard.motion.ObstacleMotion`, that the
   collision layer's hypotheses use too: round the track's cycle when one was seen that its
   route does not explain; else along the learned route, folding at its ends, when there is
   one; else at constant velocity, stopped where the static map's free space along the
   motion ends); greedy
   nearest pairs within ``min(gate_m + 0.5 * max_speed_m_s * dt, gate_max_m)``; unmatched
   observations start tentative tracks; a track is *confirmed* after ``confirm_hits``
   hits.  A tentative track expires when unseen for ``expiry_s``; a confirmed one
   *coasts* (reported at its predicted position, flagged ``coasting``) for up to
   ``coast_s`` — ``route_coast_s`` once it has a route or a cycle — so an obstacle hidden behind a
   wall keeps its id, history and phase on its route; a coasting track whose predicted disc
   lies in plain view and empty for ``absent_scans`` scans running is dropped (negative
   evidence, :meth:`ObstacleTracker._absence`).  **Merges:**
   an observation at least ``merge_factor`` times wider than the tracks whose predictions
   it covers, when it covers two or more confirmed ones, is two obstacles passing each
   other in one cluster: its centre belongs to neither, so those tracks coast on their
   predictions and no new track starts from it (before, the blob dragged one track off
   and spawned new ids that re-learned their routes).
6. **Velocity.**  Least-squares line fit of the observed centres over the last
   ``velocity_window_s``; the position is the fit at the newest stamp (smoothed).  Once
   the centres lie on a line (scatter across it <= ``max_axis_scatter_m``) the velocity is
   projected on that line (bearing noise is not motion).  A confirmed track re-acquired
   after coasting keeps its predicted velocity until its fresh centres span
   ``min_fit_span_s`` (two noisy centres make no velocity).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .config import knob, require
from .cycle import find_cycle
from .grid import OccupancyGrid, point_segment_distance
from .motion import ObstacleMotion, cycle_motion, straight_motion
from .scan_obstacles import (Observation, ScanPoints, StaticMapTest, angular_increment, disc_seen_empty,
                             observations, scan_to_points)
from .track_route import RouteLearner

XY = tuple[float, float]


#: The ``[tracker]`` keys a config may set; the other fields of :class:`TrackerParams` are the
#: tracker's internal tuning (tests and ``iaco-replay --set`` vary them), not config keys.
TRACKER_KEYS = ("static_tolerance_m", "min_diameter_m", "max_diameter_m", "max_speed_m_s", "confirm_hits", "coast_s")


@dataclass(frozen=True)
class TrackerParams:
    """Tracker tuning; defaults suit Do = 1 m obstacles at <= 2 m/s, 1 m cells, 10 Hz scans."""

    static_tolerance_m: float = knob(0.15, "a return this close to a mapped cell (plus a share of its range) is the map's")
    static_tolerance_per_m: float = 0.05
    min_range_m: float = 0.05
    cluster_gap_m: float = 0.4
    cluster_gap_beams: float = 1.5
    min_cluster_points: int = 1
    min_diameter_m: float = knob(0.2, "the smallest obstacle diameter a cluster is fitted with")
    max_diameter_m: float = knob(2.0, "the largest obstacle diameter a cluster is fitted with")
    reject_chord_m: float = 3.0
    gate_m: float = 1.0
    max_speed_m_s: float = knob(2.0, "the fastest obstacle the association follows")
    velocity_window_s: float = 1.0
    min_speed_m_s: float = 0.15
    reverse_min_m: float = 0.3
    confirm_hits: int = knob(3, "sightings before a track is confirmed (acted on)")
    expiry_s: float = 1.0               # a tentative track unseen this long is dropped
    coast_s: float = knob(5.0, "a confirmed track without a route is predicted this long unseen")
    gate_max_m: float = 4.0             # the association gate never grows beyond this
    cruise_speed_quantile: float = 0.75  # the route speed: this quantile of full-window speed fits
    route_history_s: float = 60.0       # centres kept for the axis and turning points
    route_smooth_n: int = 5             # scans averaged before the turning-point test
    min_axis_spread_m: float = 1.0      # centres spread over this: principal axis, else velocity
    min_fit_span_s: float = 0.3         # a re-acquired track keeps its predicted velocity until this much history
    max_axis_scatter_m: float = 0.35    # centres this close (std) to their principal line: a straight mover
    single_turn_end: str = "map"        # after one reversal, A = "seen" (farthest centre) or "map" (free extent)
    single_turn_extend_m: float = 2.0   # ..."map" pushes the seen end on by at most this (not to a far wall)
    route_memory_s: float = 120.0       # a lost track's two-turn route is remembered this long for a new track on it
    merge_factor: float = 1.5           # an observation this much wider than two tracks' predictions covering it: merged
    route_coast_s: float = 30.0         # a confirmed track with a route coasts along it this long unseen...
    absent_scans: int = 3               # ...until its prediction lies in plain view, empty, this many scans running
    absent_margin_m: float = 0.3        # "empty": every beam at its bearing reaches this far past its far side
    absent_view_m: float = 6.0          # beyond this range an empty beam is no evidence (keep below the lidar's range)
    unseen_turn_gap_s: float = 0.4      # a reversal next to a gap this long in the sightings was not seen: its
                                        # end is pushed on through free space like single_turn_end "map" (0: off)
    occlusion_margin_m: float = 0.2     # a static return on the next beam at most this far beyond a cluster's end
                                        # (nearer, or about as far), with free map behind it, cuts that end off...
    occluded_diameter_m: float = 1.0    # ...and a cluster cut on one end has its centre placed from its visible edge
                                        # at this diameter (at least); 0 turns the occlusion handling off
    lost_route_s: float = 20.0          # a dropped track's route stays a hazard (LostRoute) this long at most,
                                        # until a track is seen on it or all of it is seen empty (0: off)
    lost_route_extend_m: float = 2.0    # ...its guessed ends pushed on through free space this much further

    def validate(self) -> None:
        require(self.static_tolerance_m >= 0, f"static_tolerance_m must be >= 0, got {self.static_tolerance_m}")
        require(self.static_tolerance_per_m >= 0, "static_tolerance_per_m must be >= 0")
        require(self.min_range_m >= 0, f"min_range_m must be >= 0, got {self.min_range_m}")
        require(self.cluster_gap_m > 0, f"cluster_gap_m must be > 0, got {self.cluster_gap_m}")
        require(self.cluster_gap_beams >= 0, "cluster_gap_beams must be >= 0")
        require(self.min_cluster_points >= 1, "min_cluster_points must be >= 1")
        require(0 < self.min_diameter_m <= self.max_diameter_m,
                f"need 0 < min_diameter_m <= max_diameter_m, got {self.min_diameter_m}, {self.max_diameter_m}")
        require(self.reject_chord_m > 0, "reject_chord_m must be > 0")
        require(self.gate_m > 0, f"gate_m must be > 0, got {self.gate_m}")
        require(self.max_speed_m_s > 0, "max_speed_m_s must be > 0")
        require(self.velocity_window_s > 0, "velocity_window_s must be > 0")
        require(self.min_speed_m_s >= 0, "min_speed_m_s must be >= 0")
        require(self.reverse_min_m > 0, "reverse_min_m must be > 0")
        require(self.confirm_hits >= 1, "confirm_hits must be >= 1")
        require(self.expiry_s > 0, f"expiry_s must be > 0, got {self.expiry_s}")
        require(self.coast_s >= self.expiry_s, "coast_s must be >= expiry_s")
        require(self.gate_max_m >= self.gate_m, "gate_max_m must be >= gate_m")
        require(self.route_history_s > 0, "route_history_s must be > 0")
        require(self.route_smooth_n >= 1, "route_smooth_n must be >= 1")
        require(self.min_axis_spread_m > 0, "min_axis_spread_m must be > 0")
        require(self.min_fit_span_s >= 0, "min_fit_span_s must be >= 0")
        require(self.max_axis_scatter_m > 0, "max_axis_scatter_m must be > 0")
        require(self.single_turn_end in ("seen", "map"), "single_turn_end must be 'seen' or 'map'")
        require(self.single_turn_extend_m >= 0, "single_turn_extend_m must be >= 0")
        require(self.merge_factor >= 1, "merge_factor must be >= 1")
        require(self.route_memory_s >= 0, "route_memory_s must be >= 0")
        require(0 < self.cruise_speed_quantile <= 1, "cruise_speed_quantile must be in (0, 1]")
        require(self.route_coast_s >= self.coast_s, "route_coast_s must be >= coast_s")
        require(self.absent_scans >= 1, "absent_scans must be >= 1")
        require(self.absent_margin_m >= 0, "absent_margin_m must be >= 0")
        require(self.absent_view_m > 0, "absent_view_m must be > 0")
        require(self.unseen_turn_gap_s >= 0, "unseen_turn_gap_s must be >= 0")
        require(self.occlusion_margin_m >= 0, "occlusion_margin_m must be >= 0")
        require(self.lost_route_s >= 0, "lost_route_s must be >= 0")
        require(self.lost_route_extend_m >= 0, "lost_route_extend_m must be >= 0")
        require(self.occluded_diameter_m == 0 or self.min_diameter_m <= self.occluded_diameter_m <= self.max_diameter_m,
                "occluded_diameter_m must be 0 (off) or within [min_diameter_m, max_diameter_m]")


@dataclass(frozen=True)
class Track:
    """A snapshot of one tracked obstacle, map frame (m, m/s), vehicle clock (s).

    ``route`` is ``(A, B)``: ``B`` the newest turning point, ``A`` the previous one (or,
    after a single reversal, the farthest centre seen the other way); None before any
    reversal.  ``cruise_speed_m_s`` is a high quantile of the moving speed (the speed does
    not dip at reversals like ``speed_m_s``).  ``coasting``: not seen in the latest scan;
    position and velocity are the prediction for the latest scan's stamp.
    ``route_seen``: when an end of ``route`` is a guess — ``A`` after a single reversal with
    ``single_turn_end = "map"``, or a reversal that happened out of sight (next to a gap of
    ``unseen_turn_gap_s`` in the sightings) — the route with such ends at the farthest centre
    actually seen: the obstacle may turn anywhere from there on.  None when both ends are
    reversals seen (or a remembered route).  ``last_moving_s``: the latest stamp at which it
    was seen at ``min_speed_m_s`` or more (-inf: never).  ``free_travel_m``: how far (m) the
    centre can still go along the velocity before the *static* map stops it (the un-inflated
    grid, the body's leading point half a cell ahead; inf when not computed): a route-less
    obstacle cannot run on past that, it turns or stops there.  ``cycle``: the closed path
    (vertices, first = last = its last centre) it went round since it was last where it is
    now, heading the same way, taking ``cycle_period_s`` (:func:`iaco_onboard.cycle.find_cycle`;
    () when it has not come back); as of its last sighting."""

    id: int
    x_m: float
    y_m: float
    vx_m_s: float
    vy_m_s: float
    diameter_m: float
    speed_m_s: float
    last_seen_s: float
    hits: int
    route: tuple[XY, XY] | None
    confirmed: bool
    first_seen_s: float = 0.0
    cruise_speed_m_s: float = 0.0
    turning_points: tuple[XY, ...] = ()
    coasting: bool = False
    route_seen: tuple[XY, XY] | None = None
    last_moving_s: float = -math.inf
    free_travel_m: float = math.inf
    cycle: tuple[XY, ...] = ()
    cycle_period_s: float = 0.0

    def as_dict(self) -> dict:
        r = lambda v: round(float(v), 3)  # noqa: E731
        return {"id": self.id, "x_m": r(self.x_m), "y_m": r(self.y_m), "vx_m_s": r(self.vx_m_s),
                "vy_m_s": r(self.vy_m_s), "diameter_m": r(self.diameter_m), "speed_m_s": r(self.speed_m_s),
                "last_seen_s": r(self.last_seen_s), "hits": self.hits, "confirmed": self.confirmed,
                "route": None if self.route is None else [[r(v) for v in p] for p in self.route]}


@dataclass(frozen=True)
class LostRoute:
    """The route of a confirmed track that was dropped (seen absent, or coasted out): its
    obstacle still runs on it somewhere, phase unknown.  Ends that were guesses are pushed
    on through free space by ``lost_route_extend_m`` (a guessed end is as likely short as
    long: one short end makes the prediction run ahead, be seen absent and the track drop
    while the obstacle comes back late).  Kept until a confirmed track is seen
    on it, every point of it is seen empty in one scan, or ``lost_route_s`` passes; the
    executive treats it as an obstacle anywhere on it, either way
    (:func:`iaco_onboard.collision.prediction.lost_route_hypotheses`).  Map frame (m), vehicle clock (s)."""

    id: int
    a: XY
    b: XY
    speed_m_s: float
    diameter_m: float
    lost_s: float


@dataclass
class _TrackState:
    id: int
    first_seen_s: float
    last_seen_s: float
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    hits: int = 1
    history: deque = field(default_factory=deque)   # (t, x, y, d)
    cruise: float = 0.0
    speeds: deque = field(default_factory=deque)      # full-window speed fits (the cruise estimate)
    centres: deque = field(default_factory=deque)   # (t, x, y) of every observation (route history)
    route: tuple[XY, XY] | None = None
    axis: np.ndarray | None = None                    # motion line direction once the centres lie on one
    heading_to_a: bool = True
    route_seen: tuple[XY, XY] | None = None           # Track.route_seen
    last_moving_s: float = -math.inf                  # Track.last_moving_s
    turning: list = field(default_factory=list)
    free_stop: float = math.inf                       # constant-velocity travel the map allows
    absent: int = 0                                   # scans running its prediction was in view and empty
    cycle: tuple = ()                                 # Track.cycle
    cycle_period_s: float = 0.0                       # Track.cycle_period_s
    _diameter_memo: tuple | None = None

    def diameter(self, default_m: float) -> float:
        """Median observed diameter (m), ``default_m`` before any observation."""
        h = self.history
        if not h:
            return default_m
        key = (len(h), h[0][0], h[-1][0])           # the window only grows at the end, shrinks at the start
        if self._diameter_memo is None or self._diameter_memo[0] != key:
            self._diameter_memo = (key, float(np.median([e[3] for e in h])))
        return self._diameter_memo[1]

    def motion(self) -> ObstacleMotion:
        """Its predicted motion from its last sighting (:class:`~iaco_onboard.motion.ObstacleMotion`):
        round its cycle when it has one its route does not explain (from the cycle's first
        vertex, its newest centre, at the cycle's mean speed), else along the route (folded)
        when known, else straight on at its velocity until the static map's free space ends."""
        around = cycle_motion(self.cycle, self.cycle_period_s, self.route)
        if around is not None:
            return around
        speed = max(math.hypot(self.vx, self.vy), self.cruise)
        here = (self.x, self.y)
        if self.route is not None and speed > 0:
            a, b = np.asarray(self.route[0], dtype=float), np.asarray(self.route[1], dtype=float)
            ab = b - a
            length = float(np.hypot(*ab))
            if length > 1e-6:
                u0 = min(max(float(np.dot(np.array(here) - a, ab / length)), 0.0), length)
                return ObstacleMotion("reciprocating", tuple(self.route[0]), tuple(self.route[1]), u0,
                                      not self.heading_to_a, speed)
        return straight_motion(here, (self.vx, self.vy), reach_m=self.free_stop)

    @property
    def on_cycle(self) -> bool:
        """Predicted round its cycle (:meth:`motion`): one seen that its route does not explain."""
        return cycle_motion(self.cycle, self.cycle_period_s, self.route) is not None

    def predict(self, t: float) -> tuple[float, float, float, float]:
        """(x, y, vx, vy) at ``t`` by :meth:`motion`."""
        dt = max(0.0, t - self.last_seen_s)
        if dt == 0.0:
            return self.x, self.y, self.vx, self.vy
        m = self.motion()
        (x, y), (vx, vy) = m.positions(dt)[0], m.velocities(dt)[0]
        return float(x), float(y), float(vx), float(vy)


class ObstacleTracker:
    """Scan-to-track pipeline; ``static_grid`` is the **un-inflated** map."""

    def __init__(self, static_grid: OccupancyGrid, params: TrackerParams | None = None):
        self.params = params or TrackerParams()
        self.params.validate()
        self.grid = static_grid
        self.static_test = StaticMapTest(static_grid, self.params.static_tolerance_m,
                                         self.params.static_tolerance_per_m)
        self.routes = RouteLearner(static_grid, self.params)
        self._tracks: list[_TrackState] = []
        self._memory: list[tuple[float, tuple[XY, XY]]] = []   # (forget at, route) of lost tracks
        self._lost: list[LostRoute] = []                        # routes kept as hazards (lost_route_s)
        self._next_id = 1
        self._radii = np.linspace(0.5 * self.params.min_diameter_m, 0.5 * self.params.max_diameter_m, 10)
        self.last_scan: ScanPoints | None = None
        self.last_observations: list[Observation] = []
        self.last_dropped: list[tuple[int, str]] = []   # (id, why) of the tracks the latest scan dropped
        self._now = -math.inf
        self._increment_memo: tuple[bytes, float] | None = None   # (scan angles, their spacing)

    # ------------------------------------------------------------------ public
    def reset(self) -> None:
        self._tracks.clear()
        self._memory = []
        self._lost = []
        self.last_scan = None
        self.last_observations = []
        self.last_dropped = []
        self._now = -math.inf

    @property
    def tracks(self) -> list[Track]:
        return [self._snapshot(t) for t in self._tracks]

    @property
    def lost_routes(self) -> list[LostRoute]:
        """The routes of dropped tracks still kept as hazards (``lost_route_s``)."""
        return list(self._lost)

    def update(self, stamp_s: float, rover_x_m: float, rover_y_m: float, rover_yaw_rad: float,
               angles_rad, ranges_m) -> list[Track]:
        """Ingest one scan (body angles CCW from forward, ranges in m; inf = nothing, nan =
        invalid) taken at ``stamp_s`` from the given pose; return all live tracks."""
        p = self.params
        if not all(math.isfinite(v) for v in (stamp_s, rover_x_m, rover_y_m, rover_yaw_rad)):
            raise ValueError("update() needs a finite stamp and pose")
        pts, rng, world, _ = scan_to_points(rover_x_m, rover_y_m, rover_yaw_rad, angles_rad, ranges_m, p.min_range_m)
        static = self.static_test.explains(pts, rng)
        self.last_scan = ScanPoints(pts, rng, world, static)
        angles = np.asarray(angles_rad, dtype=float).reshape(-1)
        key = angles.tobytes()                  # a scan layout rarely changes: its spacing once
        if self._increment_memo is None or self._increment_memo[0] != key:
            self._increment_memo = (key, angular_increment(angles))
        increment = self._increment_memo[1]
        obs = observations(self.grid, p, self._radii, np.array([rover_x_m, rover_y_m]), pts, rng, world, static,
                           increment)
        self.last_observations = obs
        self._associate(stamp_s, obs)
        self._now = max(self._now, stamp_s)
        self._absence(stamp_s, np.array([rover_x_m, rover_y_m]), rover_yaw_rad, angles_rad, ranges_m)
        keep = []
        self.last_dropped = []
        for t in self._tracks:
            if t.hits < p.confirm_hits:
                limit, kind = p.expiry_s, "tentative, expired"
            else:
                limit, kind = ((p.route_coast_s, "route coasting") if t.route is not None or t.on_cycle
                               else (p.coast_s, "coasting"))
            if stamp_s - t.last_seen_s <= limit and t.absent < p.absent_scans:
                keep.append(t)
                continue
            unseen = stamp_s - t.last_seen_s
            why = (f"unseen {unseen:.1f} s ({kind} limit {limit:.1f} s)" if unseen > limit
                   else f"predicted disc in plain view and empty for {t.absent} scans")
            if t.hits >= p.confirm_hits and t.route is not None and len(t.turning) >= 2:
                self._memory.append((stamp_s + p.route_memory_s, t.route))
            if p.lost_route_s > 0 and t.hits >= p.confirm_hits and t.route is not None:
                self._lost = [r for r in self._lost if r.id != t.id] + [self._lost_route(t, stamp_s)]
                why += f"; its route stays a hazard for up to {p.lost_route_s:.0f} s"
            self.last_dropped.append((t.id, why))
        self._tracks = keep
        self._memory = [m for m in self._memory if m[0] >= stamp_s][-8:]
        if self._lost:
            self._forget_lost_routes(stamp_s, np.array([rover_x_m, rover_y_m]), rover_yaw_rad, angles_rad, ranges_m)
        return self.tracks

    def _lost_route(self, tr: "_TrackState", t: float) -> LostRoute:
        """The dropped track's route, its guessed ends pushed on (see :class:`LostRoute`)."""
        p = self.params
        a, b = (np.asarray(e, dtype=float) for e in tr.route)
        length = float(np.hypot(*(b - a)))
        if length > 1e-6 and tr.route_seen is not None:
            u = (b - a) / length
            sa, sb = (np.asarray(e, dtype=float) for e in tr.route_seen)
            if float(np.hypot(*(sa - a))) > 1e-6:      # A was a guess
                a = a - u * min(self.routes.ray_free(a, -u), p.lost_route_extend_m)
            if float(np.hypot(*(sb - b))) > 1e-6:      # B was a guess
                b = b + u * min(self.routes.ray_free(b, u), p.lost_route_extend_m)
        speed = max(tr.cruise, math.hypot(tr.vx, tr.vy))
        return LostRoute(tr.id, (float(a[0]), float(a[1])), (float(b[0]), float(b[1])), float(speed),
                         tr.diameter(p.min_diameter_m), float(t))

    def _forget_lost_routes(self, t: float, rover: np.ndarray, yaw: float, angles_rad, ranges_m) -> None:
        """Drop the lost routes that are too old, that a confirmed track is seen on again (it
        learns the route afresh), or that lie in plain view and empty end to end."""
        p = self.params
        ang = np.asarray(angles_rad, dtype=float).reshape(-1)
        rng = np.asarray(ranges_m, dtype=float).reshape(-1)
        live = [(tr.x, tr.y) for tr in self._tracks if tr.hits >= p.confirm_hits and tr.last_seen_s >= t]
        keep = []
        for lr in self._lost:
            if t - lr.lost_s > p.lost_route_s:
                continue
            a, b = np.asarray(lr.a), np.asarray(lr.b)
            if live and float(np.min(point_segment_distance(np.asarray(live), a, b))) <= max(p.max_axis_scatter_m, 0.5):
                continue
            n = max(2, int(math.ceil(float(np.hypot(*(b - a))) / 0.5)) + 1)
            pts = a[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None, :]
            if ang.size and ang.size == rng.size and all(
                    disc_seen_empty(pt, 0.5 * lr.diameter_m, rover, yaw, ang, rng, p) for pt in pts):
                continue
            keep.append(lr)
        self._lost = keep

    # ------------------------------------------------------------ clustering
    # ----------------------------------------------------------- association
    def _absence(self, t: float, rover: np.ndarray, yaw: float, angles_rad, ranges_m) -> None:
        """Negative evidence for coasting tracks: a confirmed track not seen in this scan whose
        predicted disc lies in plain view — every beam within its angular half-width (at least
        the nearest beam) valid and reaching ``absent_margin_m`` past the disc's far side
        (inf: nothing within range) — is not where predicted; after ``absent_scans`` such
        scans running it is dropped.  This is what lets a track with a route coast for
        ``route_coast_s`` behind walls (an obstacle on a learned reciprocating route keeps
        its id, route and phase while hidden) without a wrong prediction haunting open ground."""
        p = self.params
        ang = np.asarray(angles_rad, dtype=float).reshape(-1)
        rng = np.asarray(ranges_m, dtype=float).reshape(-1)
        if ang.size == 0 or ang.size != rng.size:
            return
        for tr in self._tracks:
            if tr.last_seen_s >= t:
                tr.absent = 0
                continue
            if tr.hits < p.confirm_hits:
                continue
            px, py, _, _ = tr.predict(t)
            clear = disc_seen_empty(np.array([px, py]), 0.5 * tr.diameter(p.min_diameter_m), rover, yaw, ang, rng, p)
            if clear is None:
                continue   # on top of the rover, or too far to tell: no evidence either way
            tr.absent = tr.absent + 1 if clear else 0

    def _associate(self, t: float, obs: list[Observation]) -> None:
        p = self.params
        pairs = []
        for ti, tr in enumerate(self._tracks):
            dt = max(0.0, t - tr.last_seen_s)
            gate = min(p.gate_m + 0.5 * p.max_speed_m_s * dt, p.gate_max_m)
            px, py, _, _ = tr.predict(t)
            for oi, o in enumerate(obs):
                dist = math.hypot(o.x_m - px, o.y_m - py)
                if dist <= gate:
                    pairs.append((dist, ti, oi))
        pairs.sort()
        used_t, used_o = set(), set()
        # two confirmed tracks whose predictions both fall inside one wide observation: the
        # obstacles merged into one cluster (they pass each other); its centre belongs to
        # neither, so both coast on their predictions and no new track starts from it
        for oi, o in enumerate(obs):
            inside = []
            for ti, tr in enumerate(self._tracks):
                if tr.hits < p.confirm_hits or ti in used_t:
                    continue
                px, py, _, _ = tr.predict(t)
                d_tr = tr.diameter(p.min_diameter_m)
                if math.hypot(o.x_m - px, o.y_m - py) <= 0.5 * o.diameter_m + 0.5 * d_tr:
                    inside.append((ti, d_tr))
            if len(inside) >= 2 and o.diameter_m >= p.merge_factor * max(d for _, d in inside) - 1e-9:
                used_o.add(oi)
                used_t.update(ti for ti, _ in inside)
        for _, ti, oi in pairs:
            if ti in used_t or oi in used_o:
                continue
            used_t.add(ti)
            used_o.add(oi)
            self._correct(self._tracks[ti], t, obs[oi])
        for oi, o in enumerate(obs):
            if oi not in used_o:
                tr = _TrackState(self._next_id, t, t, o.x_m, o.y_m)
                tr.history.append((t, o.x_m, o.y_m, o.diameter_m))
                tr.centres.append((t, o.x_m, o.y_m))
                self._next_id += 1
                self._tracks.append(tr)

    def _correct(self, tr: _TrackState, t: float, o: Observation) -> None:
        p = self.params
        if t <= tr.last_seen_s:  # duplicate / out-of-order stamp: ignore
            return
        tr.history.append((t, o.x_m, o.y_m, o.diameter_m))
        while tr.history and tr.history[0][0] < t - p.velocity_window_s - 1e-9:
            tr.history.popleft()
        tr.centres.append((t, o.x_m, o.y_m))
        while tr.centres and tr.centres[0][0] < t - p.route_history_s - 1e-9:
            tr.centres.popleft()
        h = np.asarray(tr.history, dtype=float)
        ts = h[:, 0] - t
        if tr.hits >= p.confirm_hits and ts[-1] - ts[0] < p.min_fit_span_s:
            # re-acquired after coasting: too few fresh centres for a fit; keep the predicted velocity
            _, _, vx, vy = tr.predict(t)
            tr.x, tr.y, tr.vx, tr.vy = o.x_m, o.y_m, vx, vy
        elif len(h) >= 2 and ts[-1] - ts[0] > 1e-3:
            tm = ts.mean()
            den = float(np.sum((ts - tm) ** 2))
            vx = float(np.sum((ts - tm) * (h[:, 1] - h[:, 1].mean())) / den)
            vy = float(np.sum((ts - tm) * (h[:, 2] - h[:, 2].mean())) / den)
            if len(h) >= 3:  # fitted line at the newest stamp (ts = 0)
                tr.x = float(h[:, 1].mean() - vx * tm)
                tr.y = float(h[:, 2].mean() - vy * tm)
            else:
                tr.x, tr.y = o.x_m, o.y_m
            if tr.axis is not None:  # a straight mover: noise off the motion line is not velocity
                along = vx * tr.axis[0] + vy * tr.axis[1]
                vx, vy = along * float(tr.axis[0]), along * float(tr.axis[1])
            tr.vx, tr.vy = vx, vy
        else:
            tr.x, tr.y = o.x_m, o.y_m
        tr.last_seen_s = t
        tr.hits += 1
        speed = math.hypot(tr.vx, tr.vy)
        if speed >= p.min_speed_m_s:
            tr.last_moving_s = t
        if speed >= p.min_speed_m_s and len(h) >= 3 and ts[-1] - ts[0] >= 0.8 * p.velocity_window_s:
            # a full window of steady observation: a cruise sample (reversals and re-acquisitions dip)
            tr.speeds.append(speed)
            while len(tr.speeds) > 200:
                tr.speeds.popleft()
            tr.cruise = float(np.percentile(np.asarray(tr.speeds), 100 * p.cruise_speed_quantile))
        self.routes.learn(tr, speed, lambda: self._routes_known(tr))
        found = find_cycle(np.asarray(tr.centres, dtype=float)) if tr.hits >= p.confirm_hits else None
        tr.cycle, tr.cycle_period_s = found if found is not None else ((), 0.0)

    def _routes_known(self, tr: _TrackState) -> list[tuple[XY, XY]]:
        """The routes learned with both ends seen that ``tr`` may run on: those remembered
        of lost tracks, and other live tracks' with two turns or more."""
        return [r for _, r in self._memory] + [o.route for o in self._tracks
                                               if o is not tr and o.route is not None and len(o.turning) >= 2]

    def _snapshot(self, tr: _TrackState) -> Track:
        p = self.params
        d = tr.diameter(p.min_diameter_m)
        coasting = self._now > tr.last_seen_s
        x, y, vx, vy = tr.predict(self._now) if coasting else (tr.x, tr.y, tr.vx, tr.vy)
        # the free travel left from the (predicted) position; it was measured from the last sighting
        free = max(0.0, tr.free_stop - math.hypot(x - tr.x, y - tr.y)) if tr.route is None else math.inf
        return Track(tr.id, x, y, vx, vy, d, math.hypot(vx, vy), tr.last_seen_s, tr.hits,
                     tr.route, tr.hits >= p.confirm_hits, tr.first_seen_s, tr.cruise,
                     tuple((float(a), float(b)) for a, b in tr.turning), coasting, tr.route_seen,
                     tr.last_moving_s, free, tr.cycle, tr.cycle_period_s)


