"""Moving-obstacle tracking from sector scans (pure core: numpy + stdlib).

Pipeline per scan (:meth:`ObstacleTracker.update`):

1. **Points.**  Each valid return (finite, ``>= min_range_m``; ``inf`` = nothing, ``nan`` =
   invalid) becomes a map-frame point ``rover + r * (cos(yaw + a), sin(yaw + a))``.
2. **Static test.**  A return is *static* (explained by the map) when it lies within
   ``static_tolerance_m + static_tolerance_per_m * range`` of the square of an occupied cell
   of the **un-inflated** map, or outside the map.  The range term absorbs the bearing
   error of a sector scan (a sector's minimum is reported at its centre angle: up to
   ``r * tan(increment / 2)`` sideways: 0.044 m per metre for 5-degree sectors).  Default
   0.15 m + 0.05 m per metre: a wall return sits on a cell edge (distance 0) plus that
   bearing error and the range noise.  (It was 0.5 m + 0.03 m/m: but every point of a 1 m
   corridor lies within 0.5 m of its walls, so an obstacle travelling along a corridor, or
   beside a wall, was explained away as wall until it left it — and seen first, as a new
   track, next to the rover.  Campaign runs with a contact: 12 → 5 of 200.)
3. **Clusters.**  Non-static returns in angular order form one cluster while consecutive
   points are within ``cluster_gap_m + cluster_gap_beams * r * increment`` (adaptive
   breakpoint: neighbouring sectors of one surface at range r lie ``r * increment``
   apart, 0.9 m at 10 m for 5-degree sectors); a static return breaks a cluster
   (occlusion boundary); invalid returns do not.  A full-turn scan wraps around.
4. **Observation.**  Diameter ``D = chord(first, last) + r_near * increment`` (the chord
   of the visible arc underestimates by about one beam), clamped to
   ``[min_diameter_m, max_diameter_m]``; clusters with a chord over ``reject_chord_m`` are
   unmapped structure, not an obstacle, and are not tracked.  Centre: at ``r_near + D / 2``
   along the cluster's bearing (the nearest return is the surface point facing the rover;
   the centre is half a diameter behind it).  The bearing is refined below the sector
   width: each sector reports the *minimum* range over its span, and for a circle of
   radius D/2 at distance ``r_near + D/2`` that minimum is a known function of the angle
   between the span's nearest edge and the centre bearing; the bearing (searched within
   the cluster's span, one sector either side) that best explains the reported ranges
   wins.  Without it a 5-degree sector scan quantises a 10 m bearing to ~0.9 m.
   **Occlusion:** an end of a cluster is *cut* when the next beam that way is a static
   return no more than ``occlusion_margin_m`` beyond it (nearer: a wall in front; about as
   far: the body's own returns explained away as the wall it passes) and the map is free
   behind that return at the cluster's range (a body could hide there).  With one end cut
   the visible arc is a sliver that shrinks toward the wall as the obstacle drives behind it,
   its centre standing still at the occlusion edge; the other end is the body's real edge,
   so the centre is placed from it: ``asin(R / rc)`` round from the edge beam toward the cut
   side, at ``rc`` = the edge return's range + R/2, with ``R`` = half of
   ``max(D_chord, occluded_diameter_m)`` (the chord estimate: the circle fit of a partial arc
   is no size estimate).  Without it the centre stands at the occlusion edge, is "seen
   absent" and dropped while the obstacle drives on along a hidden route.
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
7. **Route (reciprocating motion, paper Hypothesis 4).**  Every observed centre of the
   last ``route_history_s`` is kept.  The motion axis is the principal direction of those
   centres once they spread over ``min_axis_spread_m`` (before that: the velocity); the
   centres are projected on it, smoothed over ``route_smooth_n`` scans, and a *turning
   point* is a running extreme the projection then falls back from by ``reverse_min_m``
   (hysteresis), re-derived from the whole history on every update (so a late, better
   axis re-labels the past).  The route is a segment on the axis line, ``(A, B)`` with
   ``B`` the newest turning point (between reversals the obstacle moves from B to A):
   with two or more turning points ``A`` is the previous one; with **one** it is, by
   ``single_turn_end``: ``"seen"`` the farthest centre seen on the other side (the
   nearest end the reciprocating hypothesis allows: predicted returns are never later
   than real ones, but the rover may wait for a whole extra period), or ``"map"``
   (default) that centre pushed on along the axis to where the *static* map's free
   space ends (ray-cast on the un-inflated grid, backed off half a cell), but by at most
   ``single_turn_extend_m`` (2 m) — the paper's obstacle runs between walls, but a wall
   far down a long free line (the rover's own diagonal in paper_combined) made false
   Case 3 stretches; the route is corrected at its next reversal.  A reversal next to a gap
   of more than ``unseen_turn_gap_s`` in the sightings (it vanished and came back from where
   it vanished: it turned out of sight, somewhere beyond) is pushed on the same way, by at
   most half the gap at its cruise speed (out and back) — else a
   wall hiding part of a route makes that vanishing point a false end.
   ``Track.route_seen`` keeps the ends as seen whenever one was pushed.  Either
   end is pushed out to the current centre when the obstacle goes beyond it.  With no turning
   point ``route`` is None (the executive predicts along the velocity).  **Route memory:**
   the route of a confirmed track dropped with two or more turning points is remembered
   for ``route_memory_s``; a track with fewer than two turns of its own whose centre lies
   on such a route (or on a live track's two-turn route: within ``max_axis_scatter_m``
   (0.5 m at least) of the segment, up to 1 m past its ends, axis parallel within ~18°)
   takes that route (pushed out to cover its centres) and both its ends as turning points.
   **Lost routes** (``lost_route_s``, 20 s; 0 turns them off): the route of any confirmed track
   that is dropped stays, as a :class:`LostRoute`, its guessed ends pushed on through free
   space by ``lost_route_extend_m``, until a confirmed track is seen on it, all of it is seen
   empty in one scan, or ``lost_route_s`` passes; the executive keeps the rover out of its
   band (:func:`iaco_onboard.collision.prediction.lost_route_hypotheses`).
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

XY = tuple[float, float]

#: A free-space ray (:meth:`ObstacleTracker._ray_free`) may clip an occupied cell this deep
#: (fraction of a cell) and go on: the corner where two blocks meet on a diagonal.
RAY_CLIP_CELLS = 0.15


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


@dataclass(frozen=True)
class Observation:
    """One cluster turned into an obstacle estimate (map frame, m).

    ``occluded``: how many of the cluster's two angular ends are cut off by a static return
    on the next beam, at most ``occlusion_margin_m`` beyond the end, with free map space
    behind it (part of the body may be hidden there).  With one end cut the centre is placed
    from the other, visible edge (see :meth:`ObstacleTracker._observations`); with both it is
    the visible arc's, as usual."""

    x_m: float
    y_m: float
    diameter_m: float
    n_points: int
    chord_m: float
    occluded: int = 0


@dataclass(frozen=True)
class ScanPoints:
    """The last scan in the map frame: valid points, their ranges and the static test."""

    points_xy: np.ndarray     # (n, 2)
    ranges_m: np.ndarray      # (n,)
    angles_rad: np.ndarray    # (n,) world bearing
    static: np.ndarray        # (n,) bool


def scan_to_points(rover_x_m: float, rover_y_m: float, rover_yaw_rad: float, angles_rad, ranges_m,
                   min_range_m: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Valid returns as map-frame points.  Returns (points (n,2), ranges, world angles,
    index of each point in the input arrays)."""
    a = np.asarray(angles_rad, dtype=float).reshape(-1)
    r = np.asarray(ranges_m, dtype=float).reshape(-1)
    if a.shape != r.shape:
        raise ValueError(f"{a.size} angles for {r.size} ranges")
    valid = np.isfinite(r) & np.isfinite(a) & (r >= min_range_m)
    idx = np.nonzero(valid)[0]
    world = rover_yaw_rad + a[idx]
    pts = np.stack([rover_x_m + r[idx] * np.cos(world), rover_y_m + r[idx] * np.sin(world)], axis=1)
    return pts, r[idx], world, idx


class StaticMapTest:
    """Which map-frame points the un-inflated static map explains (see module docstring)."""

    def __init__(self, grid: OccupancyGrid, tolerance_m: float, tolerance_per_m: float = 0.0,
                 max_range_m: float = 30.0):
        self.grid = grid
        self.tolerance_m = float(tolerance_m)
        self.tolerance_per_m = float(tolerance_per_m)
        reach = self.tolerance_m + self.tolerance_per_m * max_range_m
        self._k = int(math.ceil(reach / grid.resolution_m)) + 1

    def explains(self, points_xy: np.ndarray, ranges_m: np.ndarray | None = None) -> np.ndarray:
        """(n,) bool: True when a point is within tolerance of an occupied cell square or
        outside the map."""
        g = self.grid
        pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        n = len(pts)
        if n == 0:
            return np.zeros(0, dtype=bool)
        rng = np.zeros(n) if ranges_m is None else np.asarray(ranges_m, dtype=float).reshape(-1)
        tol = self.tolerance_m + self.tolerance_per_m * rng
        res = g.resolution_m
        ox, oy = g.origin_xy_m
        col = np.floor((pts[:, 0] - ox) / res).astype(np.int64)
        row = (g.rows - 1 - np.floor((pts[:, 1] - oy) / res)).astype(np.int64)
        out = (row < 0) | (row >= g.rows) | (col < 0) | (col >= g.cols)
        k = min(self._k, max(1, int(math.ceil(float(tol.max()) / res)) + 1))
        offs = np.arange(-k, k + 1)
        dr, dc = np.meshgrid(offs, offs, indexing="ij")
        dr, dc = dr.reshape(-1), dc.reshape(-1)
        rr = row[:, None] + dr[None, :]
        cc = col[:, None] + dc[None, :]
        inb = (rr >= 0) & (rr < g.rows) & (cc >= 0) & (cc < g.cols)
        occ = np.ones_like(inb)  # outside the map counts as occupied
        occ[inb] = g.occupied[rr[inb], cc[inb]]
        cx = ox + (cc + 0.5) * res
        cy = oy + (g.rows - rr - 0.5) * res
        gx = np.maximum(np.abs(pts[:, 0:1] - cx) - 0.5 * res, 0.0)
        gy = np.maximum(np.abs(pts[:, 1:2] - cy) - 0.5 * res, 0.0)
        near = occ & (np.hypot(gx, gy) <= tol[:, None])
        return out | np.any(near, axis=1)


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
            self._increment_memo = (key, _angular_increment(angles))
        increment = self._increment_memo[1]
        obs = self._observations(np.array([rover_x_m, rover_y_m]), pts, rng, world, static, increment)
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
                a = a - u * min(self._ray_free(a, -u), p.lost_route_extend_m)
            if float(np.hypot(*(sb - b))) > 1e-6:      # B was a guess
                b = b + u * min(self._ray_free(b, u), p.lost_route_extend_m)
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
                    _disc_seen_empty(pt, 0.5 * lr.diameter_m, rover, yaw, ang, rng, p) for pt in pts):
                continue
            keep.append(lr)
        self._lost = keep

    # ------------------------------------------------------------ clustering
    def _observations(self, rover: np.ndarray, pts, rng, world, static, increment: float) -> list[Observation]:
        p = self.params
        n = len(pts)
        if n == 0:
            return []
        order = np.argsort(np.mod(world, 2 * math.pi), kind="stable")
        pos = np.empty(n, dtype=np.int64)
        pos[order] = np.arange(n)

        def near(i: int, j: int) -> bool:
            gap = p.cluster_gap_m + p.cluster_gap_beams * min(rng[i], rng[j]) * increment
            return math.dist(pts[i], pts[j]) <= gap
        clusters: list[list[int]] = []
        cur: list[int] = []
        for i in order:
            if static[i]:
                if cur:
                    clusters.append(cur)
                cur = []
                continue
            if cur and not near(cur[-1], int(i)):
                clusters.append(cur)
                cur = []
            cur.append(int(i))
        if cur:
            clusters.append(cur)
        # full-turn wrap: merge the last cluster into the first when they touch
        if len(clusters) >= 2 and not static[order[0]] and not static[order[-1]]:
            first, last = clusters[0], clusters[-1]
            if first[0] == order[0] and last[-1] == order[-1] and near(last[-1], first[0]):
                clusters[0] = last + first
                clusters.pop()
        out = []
        for cl in clusters:
            if len(cl) < p.min_cluster_points:
                continue
            cp = pts[cl]
            chord = float(math.dist(cp[0], cp[-1]))
            if len(cl) > 2:  # the chord of the whole visible arc: farthest pair of ends
                chord = max(chord, float(np.max(np.hypot(*(cp - cp[0]).T))), float(np.max(np.hypot(*(cp - cp[-1]).T))))
            if chord > p.reject_chord_m:
                continue
            r_near = float(np.min(rng[cl]))
            d = min(max(chord + 0.5 * r_near * increment, p.min_diameter_m), p.max_diameter_m)
            wa = world[cl]
            bearing = math.atan2(float(np.mean(np.sin(wa))), float(np.mean(np.cos(wa))))
            cut_first, cut_last = (self._hidden_beyond(rover, cl[0], -1, pos, order, rng, world, static, increment),
                                   self._hidden_beyond(rover, cl[-1], +1, pos, order, rng, world, static, increment))
            if cut_first == cut_last and increment > 0 and len(cl) >= 2:
                # the radius is only observable with 3+ sectors; with 2 keep the chord estimate
                radii = self._radii if len(cl) >= 3 else np.array([0.5 * d])
                bearing, radius = _fit_circle(wa, rng[cl], increment, r_near, radii, bearing)
                d = 2.0 * radius
            if cut_first != cut_last:
                # one end hidden behind a nearer wall: the visible arc shrinks toward the wall as the
                # body moves behind it, so its centre lags (it stood still at the occlusion edge while
                # the obstacle drives on out of sight); the other end is the
                # body's real edge, so place the centre from there
                # (the circle fit of a partial arc is no size estimate: it can give twice the
                # body's size and a centre half a metre off; the visible chord is a lower bound)
                d = max(d, p.occluded_diameter_m)
                edge_i = cl[-1] if cut_first else cl[0]
                edge = world[edge_i]
                toward_cut = -1.0 if cut_first else 1.0
                # the edge sector's minimum lies between the tangent point (about the centre's
                # range) and about a radius nearer, and the nearest point may be hidden: take
                # the centre half a radius beyond the edge return
                reach = float(rng[edge_i]) + 0.25 * d
                bearing = float(edge + toward_cut * math.asin(min(1.0, 0.5 * d / reach)))
            else:
                reach = r_near + 0.5 * d
            out.append(Observation(float(rover[0] + reach * math.cos(bearing)),
                                   float(rover[1] + reach * math.sin(bearing)), d, len(cl), chord,
                                   int(cut_first) + int(cut_last)))
        return out

    def _hidden_beyond(self, rover: np.ndarray, end: int, side: int, pos: np.ndarray, order: np.ndarray,
                       rng: np.ndarray, world: np.ndarray, static: np.ndarray, increment: float) -> bool:
        """Whether a cluster's end point ``end`` (index into the scan's points) is cut off on
        ``side`` (-1: toward smaller angles, +1: larger): the next return that way is on the
        adjacent beam, static, at most ``occlusion_margin_m`` beyond the end (nearer: a wall in
        front; about as far: the body's own returns taken for the wall it passes), and the map
        is free behind it at the end's range (a body could be there, unseen)."""
        p = self.params
        if p.occluded_diameter_m <= 0 or increment <= 0 or len(order) < 2:
            return False
        nb = int(order[(int(pos[end]) + side) % len(order)])
        if nb == end or not static[nb]:
            return False
        gap = abs((world[nb] - world[end] + math.pi) % (2 * math.pi) - math.pi)
        if gap > 1.5 * increment or rng[nb] > rng[end] + p.occlusion_margin_m:
            return False
        behind = (float(rover[0] + rng[end] * math.cos(world[nb])), float(rover[1] + rng[end] * math.sin(world[nb])))
        return self.grid.is_free(self.grid.xy_to_cell(*behind))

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
            clear = _disc_seen_empty(np.array([px, py]), 0.5 * tr.diameter(p.min_diameter_m), rover, yaw, ang, rng, p)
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
        self._route(tr, (o.x_m, o.y_m), speed, len(h))
        found = find_cycle(np.asarray(tr.centres, dtype=float)) if tr.hits >= p.confirm_hits else None
        tr.cycle, tr.cycle_period_s = found if found is not None else ((), 0.0)

    def _route(self, tr: _TrackState, pos: XY, speed: float, n_hist: int) -> None:
        """Axis, turning points and route from the whole centre history (module docstring)."""
        p = self.params
        centres = np.asarray(tr.centres, dtype=float)      # (t, x, y) rows, once per call
        c = centres[:, 1:]
        tr.free_stop = self._free_travel(tr)
        if len(c) < 3:
            return
        mean = c.mean(axis=0)
        rel = c - mean
        spread = float(np.ptp(rel @ _principal(rel))) if len(c) >= 3 else 0.0
        if spread >= p.min_axis_spread_m:
            axis = _principal(rel)
            minor = float(np.std(rel @ np.array([-axis[1], axis[0]])))
            tr.axis = axis if minor <= p.max_axis_scatter_m else None
            if tr.axis is None:
                # not a straight mover: no reciprocating route on its principal axis (Hypothesis 4)
                tr.route = tr.route_seen = None
                tr.turning = []
                return
        elif speed >= p.min_speed_m_s:
            axis = np.array([tr.vx, tr.vy]) / speed
        else:
            return
        q = rel @ axis
        n = min(p.route_smooth_n, len(q))
        qs = np.convolve(q, np.ones(n) / n, mode="valid") if n > 1 else q
        off = (n - 1) // 2  # qs[i] is centred on q[i + off]
        turns: list[tuple[int, int]] = []      # (index in qs, +1 for a maximum / -1 for a minimum)
        sign, ext_i = 0, 0
        qv, rev = qs.tolist(), p.reverse_min_m   # plain floats: the same values, no numpy scalars per step
        q0 = qv[0] if qv else 0.0
        for i, v in enumerate(qv):
            if sign == 0:
                if abs(v - q0) >= rev:
                    sign, ext_i = (1 if v > q0 else -1), i
                continue
            if (v - qv[ext_i]) * sign > 0:
                ext_i = i
            elif (qv[ext_i] - v) * sign >= rev:
                turns.append((ext_i, sign))
                sign, ext_i = -sign, i
        # a turning point is the raw extreme around the smoothed one
        half = max(n, 2)
        times = centres[:, 0]
        tq, tq_seen = [], []
        for i, sg in turns:
            lo, hi = max(0, i + off - half), min(len(q), i + off + half + 1)
            seg = q[lo:hi]
            v = float(seg.max() if sg > 0 else seg.min())
            tq_seen.append(v)
            # a gap in the sightings around the extreme (a partly hidden body's centre is biased:
            # the extreme need not be the last sighting before the gap)
            gap = float(np.max(np.diff(times[lo:hi]))) if hi - lo >= 2 else 0.0
            if p.unseen_turn_gap_s > 0 and gap > p.unseen_turn_gap_s:
                # it turned while out of sight: somewhere beyond the last centre seen, at most as far
                # as its cruise speed takes it out and back in the gap (a flickering phantom or a
                # lossy link makes short gaps; they must not stretch a route by metres)
                reach = min(p.single_turn_extend_m, 0.5 * tr.cruise * gap)
                v += sg * min(self._ray_free(mean + v * axis, sg * axis), reach)
            tq.append(v)
        tr.turning = [tuple(map(float, mean + v * axis)) for v in tq][-4:]
        tr.route_seen = None
        if len(tq) < 2:
            known = self._known_route(tr, axis, q, mean)
            if known is not None:
                tr.route, tr.heading_to_a = known
                tr.turning = list(known[0])   # both ends known (seen by the track that learned them)
                return
        if not tq:
            tr.route = None
            return
        qb, b_is_max = tq[-1], turns[-1][1] > 0
        qb_seen = tq_seen[-1]
        if len(tq) >= 2:
            qa, qa_seen = tq[-2], tq_seen[-2]
        else:  # one reversal: the farthest centre seen on the other side of B
            qa = qa_seen = float(q.min()) if b_is_max else float(q.max())
            if p.single_turn_end == "map":
                toward_a = -axis if b_is_max else axis
                extra = min(self._ray_free(mean + qa * axis, toward_a), p.single_turn_extend_m)
                qa = qa - extra if b_is_max else qa + extra
        def beyond(qa_: float, qb_: float) -> tuple[float, float]:
            """Ends pushed out to the centres seen beyond them: the route is longer than seen so far."""
            if b_is_max:
                return min(qa_, float(q.min())), max(qb_, float(q[-1]))
            return max(qa_, float(q.max())), min(qb_, float(q[-1]))
        qa, qb = beyond(qa, qb)
        qa_seen, qb_seen = beyond(qa_seen, qb_seen)
        a_xy, b_xy = mean + qa * axis, mean + qb * axis
        tr.route = ((float(a_xy[0]), float(a_xy[1])), (float(b_xy[0]), float(b_xy[1])))
        if abs(qa - qa_seen) > 1e-6 or abs(qb - qb_seen) > 1e-6:
            sa, sb = mean + qa_seen * axis, mean + qb_seen * axis
            tr.route_seen = ((float(sa[0]), float(sa[1])), (float(sb[0]), float(sb[1])))
        # heading: by the smoothed trend since the last turn
        recent = qs[-min(len(qs), 3):]
        trend = float(recent[-1] - recent[0]) if len(recent) >= 2 else 0.0
        if abs(trend) > 1e-6:
            tr.heading_to_a = (trend * (qa - qb)) > 0
        else:
            tr.heading_to_a = True

    def _known_route(self, tr: _TrackState, axis: np.ndarray, q: np.ndarray, mean: np.ndarray):
        """A route learned with both ends seen — by a lost track (remembered ``route_memory_s``)
        or another live track — that this track (fewer than two turns of its own) runs on:
        its centre within ``max_axis_scatter_m`` of the segment (1 m slack past the ends) and
        its motion parallel to it.  Returns (route pushed out to cover the centres seen,
        heading_to_a) or None."""
        p = self.params
        cands = [r for _, r in self._memory]
        cands += [o.route for o in self._tracks if o is not tr and o.route is not None and len(o.turning) >= 2]
        here = np.array([tr.x, tr.y])
        best = None
        for a, b in cands:
            A, B = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            ab = B - A
            ln = float(np.hypot(*ab))
            if ln < 1e-6:
                continue
            u = ab / ln
            if abs(float(np.dot(u, axis))) < 0.95:
                continue
            rel = here - A
            along = float(np.dot(rel, u))
            perp = abs(float(u[0] * rel[1] - u[1] * rel[0]))
            if perp > max(p.max_axis_scatter_m, 0.5) or not (-1.0 <= along <= ln + 1.0):
                continue
            if best is None or perp < best[0]:
                best = (perp, A, u, ln)
        if best is None:
            return None
        _, A, u, ln = best
        proj = (mean[None, :] + np.outer(q, axis) - A[None, :]) @ u   # centres along the known route
        lo, hi = min(0.0, float(proj.min())), max(ln, float(proj.max()))
        a_xy, b_xy = A + lo * u, A + hi * u
        v_along = tr.vx * u[0] + tr.vy * u[1]
        heading_to_a = bool(v_along < 0) if abs(v_along) >= p.min_speed_m_s else True
        return ((float(a_xy[0]), float(a_xy[1])), (float(b_xy[0]), float(b_xy[1]))), heading_to_a

    def _ray_free(self, start: np.ndarray, direction: np.ndarray, limit_m: float = 30.0) -> float:
        """Distance (m) a centre can move from ``start`` along ``direction`` while its cell
        stays free and on the map, less half a cell (it is a body, not a point); 0 when
        the start itself is blocked.  Clipping an occupied cell by at most
        RAY_CLIP_CELLS of a cell (a corner, on a diagonal) does not stop it: a diagonal
        route through the corner where two blocks meet stopped the ray at once (a false
        route end); what stops it is reported from where it entered."""
        g = self.grid
        res = g.resolution_m
        step = 0.1 * res
        clip = RAY_CLIP_CELLS * res
        # the samples d = 0, step, 2 step, ... by repeated addition (as a walk would add them)
        ds, d = [], 0.0
        while d < limit_m:
            ds.append(d)
            d += step
        d_end = d
        if not ds:
            return max(0.0, d_end - 0.5 * res)
        dd = np.asarray(ds) + step
        xs, ys = start[0] + direction[0] * dd, start[1] + direction[1] * dd
        ox, oy = g.origin_xy_m
        cols = np.floor((xs - ox) / res).astype(np.int64)
        rows = (g.rows - 1 - np.floor((ys - oy) / res)).astype(np.int64)
        inb = (rows >= 0) & (rows < g.rows) & (cols >= 0) & (cols < g.cols)
        n_in = len(ds) if bool(inb.all()) else int(np.argmin(inb))   # the first sample off the map ends the walk
        occ = g.occupied[rows[:n_in], cols[:n_in]]
        entered, prev = None, -2  # where the ray entered the occupied cells it is clipping
        for k in np.flatnonzero(occ).tolist():
            if k != prev + 1:
                entered = ds[k]
            prev = k
            x, y = float(xs[k]), float(ys[k])
            fx, fy = x / res - math.floor(x / res), y / res - math.floor(y / res)
            if min(fx, 1.0 - fx, fy, 1.0 - fy) * res > clip:
                return max(0.0, entered - 0.5 * res)
        if n_in < len(ds):
            d = ds[n_in]
        else:
            d = entered if (entered is not None and prev == len(ds) - 1) else d_end
        return max(0.0, d - 0.5 * res)

    def _free_travel(self, tr: _TrackState) -> float:
        """How far (m) the track's centre can go along its velocity before the static map
        (the un-inflated grid, a radius of half a cell) stops it."""
        v = math.hypot(tr.vx, tr.vy)
        if v <= 1e-9:
            return 0.0
        g = self.grid
        res = g.resolution_m
        step = 0.25 * res
        ux, uy = tr.vx / v, tr.vy / v
        limit = 30.0
        ds, d = [], 0.0                  # the samples by repeated addition, as a walk adds them
        while d < limit:
            ds.append(d)
            d += step
        if not ds:
            return limit
        dd = np.asarray(ds) + 0.5 * res
        xs, ys = tr.x + ux * dd, tr.y + uy * dd
        ox, oy = g.origin_xy_m
        cols = np.floor((xs - ox) / res).astype(np.int64)
        rows = (g.rows - 1 - np.floor((ys - oy) / res)).astype(np.int64)
        stop = ~((rows >= 0) & (rows < g.rows) & (cols >= 0) & (cols < g.cols))
        inside = ~stop
        stop[inside] = g.occupied[rows[inside], cols[inside]]
        first = int(np.argmax(stop)) if bool(stop.any()) else -1
        return ds[first] if first >= 0 else limit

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


def _disc_seen_empty(centre: np.ndarray, radius: float, rover: np.ndarray, yaw: float, ang: np.ndarray,
                     rng: np.ndarray, p: TrackerParams) -> "bool | None":
    """Whether the disc lies in plain view and empty in this scan: every beam within its
    angular half-width (at least the nearest beam) valid and reaching ``absent_margin_m``
    past its far side.  None when it cannot tell: the disc holds the rover, or lies beyond
    ``absent_view_m``."""
    d = math.hypot(float(centre[0] - rover[0]), float(centre[1] - rover[1]))
    if d <= radius or d + radius + p.absent_margin_m > p.absent_view_m:
        return None
    bearing = math.atan2(float(centre[1] - rover[1]), float(centre[0] - rover[0])) - yaw
    diff = np.abs((ang - bearing + math.pi) % (2 * math.pi) - math.pi)
    beams = diff <= math.asin(min(1.0, radius / d))
    beams[int(np.argmin(diff))] = True
    r = rng[beams]
    return bool(np.all(~np.isnan(r)) and np.all(r > d + radius + p.absent_margin_m))


def _principal(rel: np.ndarray) -> np.ndarray:
    """Unit principal direction of centred points (n, 2)."""
    cov = rel.T @ rel
    w, v = np.linalg.eigh(cov)
    ax = v[:, int(np.argmax(w))]
    return ax / max(float(np.hypot(*ax)), 1e-12)


def _fit_circle(world: np.ndarray, ranges: np.ndarray, increment: float, r_near: float,
                radii: np.ndarray, guess: float) -> tuple[float, float]:
    """(centre bearing rad, radius m) of the circle, nearest point ``r_near`` away, whose
    sector-minimum ranges best match ``ranges`` (least squares over a candidate grid)."""
    rel = np.arctan2(np.sin(world - guess), np.cos(world - guess))  # sector centres around the guess
    cand = np.linspace(float(rel.min()) - 0.5 * increment, float(rel.max()) + 0.5 * increment, 41)
    R = radii[:, None, None]
    dist = r_near + R
    # angular offset of each sector span from each candidate bearing: 0 when it contains it
    phi = np.maximum(np.abs(rel[None, None, :] - cand[None, :, None]) - 0.5 * increment, 0.0)
    sin_phi = dist * np.sin(phi)
    visible = (sin_phi <= R) & (phi < 0.5 * math.pi)
    pred = dist * np.cos(phi) - np.sqrt(np.maximum(R * R - sin_phi ** 2, 0.0))
    err = np.where(visible, (pred - ranges[None, None, :]) ** 2, 1.0 + 4.0 * R * R)
    cost = err.sum(axis=2)                        # (radii, bearings)
    i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
    ties = cost[i] <= cost[i, j] + 1e-12
    return float(guess + np.mean(cand[ties])), float(radii[i])


def _angular_increment(angles: np.ndarray) -> float:
    """Typical spacing (rad) of the scan's sector angles (0 for a single beam)."""
    a = angles[np.isfinite(angles)]
    if a.size < 2:
        return 0.0
    d = np.diff(np.sort(np.mod(a, 2 * math.pi)))
    d = d[d > 1e-9]
    return float(np.median(d)) if d.size else 0.0
