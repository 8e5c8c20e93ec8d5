"""The paper's collision executive (Li & Wang 2020, Section 3.2), pure core: numpy + stdlib.

Called on every scan with the rover's remaining path and the confirmed tracks, it returns
one :class:`Decision`: CONTINUE, WAIT, DETOUR or STOP, with the paper's quantities.

Definitions (what the paper leaves to the reader)
-------------------------------------------------
* **R_s** — the cells along the remaining path polyline ``[rover, path[0], path[1], ...]``:
  :func:`grid.supercover_cells` between the cells holding consecutive vertices; each cell
  gets ``s``, the arc length (m, from the rover) of its centre projected on its segment.
* **DO_s** — the cells of the obstacle's predicted route: the learned reciprocating route
  ``(A, B)`` when known, else the straight segment from the obstacle to where its velocity
  takes it in ``unknown_route_horizon_s``.  Each cell gets ``u``, its arc length along the
  route from A.
* **Motion hypotheses** (beyond the paper; :func:`track_hypotheses`) — where a track's
  prediction rests on a guess, the executive tests every hypothesis and takes the most
  restrictive decision (and every hypothesis is a hazard of the joint tests): a route end
  that is a guess (``Track.route_seen``: the far end after one reversal, or a reversal made
  out of sight), while the track is coasting unseen (``early_turn_hypothesis``), also as
  turning at the farthest centres actually seen; a route-less track that slowed to a stop
  after cruising, within ``turnaround_s``, as setting off again either way at its cruise
  speed (a reversal, not a parked obstacle); optionally (``reverse_hypothesis_m``) a
  route-less track near the rover as turning back now;
  by default (``wall_turn_hypothesis``) a route-less track heading into the static map, once
  followed for ``wall_turn_min_seen_s``, as also turning back where the map stops it.
* **Intersection points** — the shared cells ``R_s ∩ DO_s`` sorted by ``s`` and split into
  maximal runs wherever consecutive shared cells are more than ``group_gap_m`` apart along
  the path.  A run is a **stretch** (the route runs along the path: the paper's C1..C2)
  when it is at least ``along_min_m`` long along the path and the path and route
  directions over it differ by at most ``along_max_angle_deg``; otherwise it is one
  **crossing** point C: the exact intersection of the path and route segments when they
  meet inside the run, else the shared cell centre closest to both.
* **Case 1** no shared cell → CONTINUE.  **Case 2** only crossings → each gets the
  side-collision test.  **Case 3** at least one stretch → frontal test (a)–(c) on it
  (crossings of the same track still get the Case 2 test; the most restrictive wins).

Case 2, side collision (Eqs 2–5): ``L_RC`` is the path length (m) from the rover to C,
``T_RC = L_RC / V_R`` (Eq 2), ``L_DOC = V_DO T_RC`` (Eq 3), the obstacle's position after
``T_RC`` on its reciprocating route by Eq 4's folding (:func:`fold_route_position`),
``C_DOC`` its distance to C; collision when ``C_DOC <= (Dr + Do) / 2``.  Beyond the paper
(``window_test``, on by default): the paper tests one instant, but the rover occupies C's
clearance disc for ``(Dr + Do) / V_R`` seconds, so we also collide when the obstacle comes
within the clearance of C at any time in ``[T_RC - w, T_RC + w]``, ``w = (Dr + Do) / (2 V_R)``
(conservative: it bounds the obstacle-to-C, not the obstacle-to-rover distance); and the
**passage test**: the **band** is the path interval ``[s_in, s_out]`` where the rover
centre is closer than ``clearance + wait_margin_m`` to the predicted route (where it must
not stand while the obstacle can come); both motions are sampled over the rover's
passage of the band, the rover driving as the follower does (:func:`drive_path`) either
on at V_R now or setting off from standstill, and it collides when they come within
``clearance + passage_margin_m``.  **Inside the band** (``s_in = 0``) only the passage test counts: if
driving on clears it, CONTINUE — stopping there is the worst option.  Entering the bands
(joint test) needs ``entry_hysteresis_m`` more margin than going on inside them, so a
prediction that shifts by a few cm once inside does not become a back-out; a rover that
is (nearly, <= 0.3 V_R) standing inside a band where standing stays clear of every track
for ``stand_horizon_s`` WAITs there (test ``"stand"``) instead of backing out; a RETREAT
ends ``retreat_margin_m`` outside every band.  On a collision the
rover WAITs ``T_RW = max(Dr / V_R, Do / V_DO)`` (Eq 5, V_DO the track's cruise speed); the
wait is a state held until ``until_s`` and re-checked when it ends (possibly another wait).
The WAIT is decided when the rover can still stop outside the band: when
``s_in <= stop_distance(V_R) + V_R sim_step_s`` (``reaction_time_s`` and
``stop_decel_m_s2``) or ``T_RC <= side_act_within_s``, not at a fixed T_RC alone.

Case 3, frontal collision (a)–(c): both predicted motions are sampled every
``sim_step_s`` while the rover is within the clearance of the stretch
(``s in [s_C1 - clr, s_C2 + clr]``).  No sample closer than the clearance → no collision,
reported as (a) when the obstacle stays clear of C2 until the rover has passed it, else
(b).  The first sample within the clearance with the two moving in opposite directions
(rover tangent · obstacle velocity < 0) is (c), a frontal collision → DETOUR: a local
sub-goal path planned by the injected planner on the grid with the conflict area blocked:
with ``detour_geometric`` (default) every cell whose centre is closer than
``(Dr + Do) / 2 + detour_margin_m`` to the obstacle's swept route segment — its end
farther from the rover (the less certain one) pushed on by ``detour_far_end_extend_m`` —
or to the obstacle itself (when that seals the map: only to the obstacle, the C1..C2
cells and the route within ``detour_obstacle_block_m`` of the obstacle); else the old
rule, the swept route cells inflated by that radius.  From the rover's cell to the first
free path cell past C2 (or 2 / 4 m further on) that lies off the whole route's band, also
when only the obstacle's stretch is blocked (a sub-goal at the route's end cell left the
rover waiting in that end's band on paper_frontal); it returns the detour waypoints and the
index of the remaining path where it rejoins.  The roomy ``detour_base_grid`` (static map
inflated by Dr/2 + a margin) is the base, never the tight planning grid when it is
given (a detour along a zero-margin corridor grazes walls).  When the runtime also gives ``detour_fine_grid`` (that roomy map on half cells,
``[planning] detour_subdivision``) detours are planned on it instead: a corridor narrower
than a map cell between a wall and the route's band is open there (paper_frontal's detour
went 25 m round a wall block on map cells, 14.5 m on half cells); its path is shortened
from the rover's own position with exact distances — Dr/2 + a margin off the static map,
the clearance off the blocked route — not cell by cell.  A detour planned for one motion
hypothesis of a track keeps off the routes of its other hypotheses too, and the planner
runs once per blocked grid, start and sub-goal (a WAIT hold re-plans every scan).  Before a route has been seen to turn at both ends (``turning_points`` < 2),
while the track is younger than ``detour_learn_s`` and the meeting more than
``side_act_within_s`` away, the (c) conflict is a WAIT instead (a detour around half a
route rejoins the path on its unseen rest).  No free sub-goal or no detour →
WAIT (the reason says why).  Beyond the paper: a conflict with the obstacle moving the
*same* way (it is ahead and we would catch it) → WAIT ``T_RW`` (follow at a distance);
and a track ahead moving the same way, (b) or caught up with, whose route has not been
seen to turn at both ends is not followed onto its line: the rover WAITs before the band
of the line it came along (test ``"follow"``) until both ends are seen or the track is
``detour_learn_s`` old, since it may turn back at any moment (``follow_unlearned_route``
restores following it).

Every passage (the per-track passage test, the joint test) is timed on the follower's own
drive (:func:`drive_path`): from the speed now up to V_R, ramping down into each sharp
vertex, turning there, speeding up again.

Beyond the paper too: an obstacle already within the clearance ahead of the rover → STOP
(re-evaluated every scan; inside a band, when it is closing in, the joint test's back-out
or going on instead); tracks seen for less than ``min_track_age_s`` only count for
that STOP (their velocity is noise), and a slow track is only *stationary* once seen for
``min_stationary_age_s``; a *stationary* track (speed below ``min_obstacle_speed_m_s``)
within the clearance of the path is a new static obstacle → DETOUR around it.
Decisions only act when the conflict is near: a WAIT when ``T_RC <= side_act_within_s``,
a DETOUR when the meeting time is ``<= detour_act_within_s``; farther conflicts are
CONTINUE with the prediction in the reason (re-checked on every scan).
With several tracks the most restrictive decision wins (STOP > DETOUR > WAIT > CONTINUE),
ties to the earliest predicted conflict.
"""

from __future__ import annotations

import collections
import math
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from .config import require
from .grid import (Cell, OccupancyGrid, inflate, point_segment_distance, pull_taut, segment_clearance_m,
                   shorten_with_clearance, supercover_cells)
from .planners.base import PlanResult
from .planners.smoothing import shorten
from .safety import Action, ActionRequest, arbitrate
from .tracker import Track

XY = tuple[float, float]
#: ``planner(grid, start_cell, goal_cell) -> PlanResult``; e.g.
#: ``lambda g, s, e: astar.plan(g, s, e, "strict")`` or a functools.partial of iaco.plan.
DetourPlanner = Callable[[OccupancyGrid, Cell, Cell], PlanResult]


@dataclass(frozen=True)
class ExecutiveParams:
    """Executive tuning; defaults suit the paper's Dr = Do = 1 m, V_R = V_DO = 1 m/s, 1 m cells."""

    rover_diameter_m: float = 1.0          # Dr
    rover_speed_m_s: float = 1.0           # V_R: the cruise speed the rover drives at
    min_obstacle_diameter_m: float = 1.0   # Do = max(track estimate, this)
    window_test: bool = True               # conservative Case 2 window (beyond the paper)
    group_gap_m: float = 1.5               # shared cells farther apart along the path: new point
    along_min_m: float = 1.0               # a run this long (and parallel) is a Case 3 stretch
    along_max_angle_deg: float = 30.0
    side_act_within_s: float = 2.0         # WAIT only when the rover is this close (time) to C
    detour_act_within_s: float = 8.0       # DETOUR only when the meeting is this close
    min_obstacle_speed_m_s: float = 0.15   # slower tracks are stationary
    unknown_route_horizon_s: float = 5.0   # straight-line prediction length before a route is learned
    route_stale_m: float = 1.0             # track farther than this from its route: route ignored
    early_turn_hypothesis: str = "coasting"  # also predict turns at the farthest centres seen (Track.route_seen):
                                           # "off" | "coasting" (while the track is unseen) | "always"
    reverse_hypothesis_m: float = 0.0      # a track on no learned route this close to the rover may also turn back now
    wall_turn_hypothesis: bool = True      # a route-less track heading into the static map also turns back there
    wall_turn_min_seen_s: float = 1.0      # ...once followed this long (vehicle s): a fresh track's heading is a guess
    hidden_turn_seen_within_m: float = 1.5  # lost-route stand-ins not this close to the rover: the lidar would see it there
    turnaround_s: float = 3.0              # a route-less track that slowed to a stop after cruising is turning, not
                                           # stationary, for this long (0: off)
    sim_step_s: float = 0.05               # sampling of the window / frontal tests
    detour_margin_m: float = 0.0           # extra inflation of the blocked conflict area
    detour_body_clearance_m: float = 0.0   # > 0: shortened detour segments keep this off obstacles
    min_track_age_s: float = 0.3           # younger tracks only count for the clearance STOP
    min_stationary_age_s: float = 1.0      # a slow track is "stationary" only once seen this long
    wait_margin_m: float = 0.2             # a wait happens this far outside the route's clearance band
    passage_margin_m: float = 0.1          # the passage test wants the rover this far beyond the clearance
    stop_decel_m_s2: float = 1.0           # braking assumed when deciding where a WAIT stops the rover
    reaction_time_s: float = 0.25          # scan period + link latency before the rover starts braking
    start_accel_m_s2: float = 1.0          # acceleration assumed when the rover sets off after a wait
    detour_obstacle_block_m: float = 1.5   # the detour blocks the route this far around the obstacle
    joint_test: bool = True                # the joint passage test over every track's band (beyond the paper;
                                           # needs window_test, off in the paper's own mode)
    corner_angle_rad: float = 0.5          # path vertices turning more than this slow the rover (follower's)
    corner_yaw_rate_rad_s: float = 1.5     # ...it turns there at this rate
    corner_slowdown_s: float = 0.5         # ...and, backing out along the trail (corner_dwells), loses this braking and speeding up
    retreat_speed_m_s: float = 0.5         # backing out of a band (0: never retreat)
    retreat_margin_m: float = 0.5          # a retreat ends this far outside every band
    entry_hysteresis_m: float = 0.2        # entering the bands needs this much more than passage_margin_m
    stand_horizon_s: float = 4.0           # inside a band, standing is an option when clear this long
    detour_learn_s: float = 10.0           # a frontal detour waits for both route ends while the track is younger
    follow_unlearned_route: bool = False   # follow a track along its route before both its ends are seen
    unlearned_route_behind_m: float = 10.0  # ...its route is taken to reach this far behind it
    detour_geometric: bool = True          # detours keep cell centres a clearance off the route (else: inflated cells)
    detour_far_end_extend_m: float = 1.5   # ...and off the route's far end extended by this much
    retreat_hold_s: float = 1.0            # the retreat's end must stay clear this long after it
    least_bad_move_penalty_m: float = 0.2  # no clear way out: going on / backing out must beat standing by this
    follower_decel_m_s2: float = 0.5       # the follower's ramp into sharp vertices and the goal
    min_speed_m_s: float = 0.1             # the follower's least speed while moving
    turn_in_place_rad: float = 0.6         # the follower turns in place beyond this heading error
    corner_pause_s: float = 0.2            # extra time at each sharp vertex

    def validate(self) -> None:
        require(self.rover_diameter_m > 0, f"rover_diameter_m must be > 0, got {self.rover_diameter_m}")
        require(self.rover_speed_m_s > 0, f"rover_speed_m_s must be > 0, got {self.rover_speed_m_s}")
        require(self.min_obstacle_diameter_m > 0, "min_obstacle_diameter_m must be > 0")
        require(self.group_gap_m > 0, "group_gap_m must be > 0")
        require(self.along_min_m > 0, "along_min_m must be > 0")
        require(0 <= self.along_max_angle_deg < 90, "along_max_angle_deg must be in [0, 90)")
        require(self.side_act_within_s * self.rover_speed_m_s >= 0.5 * (self.rover_diameter_m + self.min_obstacle_diameter_m),
                "side_act_within_s * rover_speed_m_s must cover the clearance (Dr + Do) / 2, "
                "or the rover would enter the conflict before deciding to wait")
        require(self.detour_act_within_s >= self.side_act_within_s, "detour_act_within_s must be >= side_act_within_s")
        require(self.min_obstacle_speed_m_s >= 0, "min_obstacle_speed_m_s must be >= 0")
        require(self.unknown_route_horizon_s > 0, "unknown_route_horizon_s must be > 0")
        require(self.route_stale_m > 0, "route_stale_m must be > 0")
        require(self.reverse_hypothesis_m >= 0, "reverse_hypothesis_m must be >= 0")
        require(self.wall_turn_min_seen_s >= 0, "wall_turn_min_seen_s must be >= 0")
        require(self.hidden_turn_seen_within_m >= 0, "hidden_turn_seen_within_m must be >= 0")
        require(self.turnaround_s >= 0, "turnaround_s must be >= 0")
        require(self.least_bad_move_penalty_m >= 0, "least_bad_move_penalty_m must be >= 0")
        require(self.early_turn_hypothesis in ("off", "coasting", "always"),
                f"early_turn_hypothesis must be 'off', 'coasting' or 'always', got {self.early_turn_hypothesis!r}")
        require(0 < self.sim_step_s <= 0.5, "sim_step_s must be in (0, 0.5]")
        require(self.detour_margin_m >= 0, "detour_margin_m must be >= 0")
        require(self.detour_body_clearance_m >= 0, "detour_body_clearance_m must be >= 0")
        require(self.min_track_age_s >= 0, "min_track_age_s must be >= 0")
        require(self.min_stationary_age_s >= 0, "min_stationary_age_s must be >= 0")
        require(self.wait_margin_m >= 0, "wait_margin_m must be >= 0")
        require(self.passage_margin_m >= 0, "passage_margin_m must be >= 0")
        require(self.stop_decel_m_s2 > 0, "stop_decel_m_s2 must be > 0")
        require(self.reaction_time_s >= 0, "reaction_time_s must be >= 0")
        require(self.start_accel_m_s2 > 0, "start_accel_m_s2 must be > 0")
        require(self.detour_obstacle_block_m >= 0, "detour_obstacle_block_m must be >= 0")
        require(0 < self.corner_angle_rad <= math.pi, "corner_angle_rad must be in (0, pi]")
        require(self.corner_yaw_rate_rad_s > 0, "corner_yaw_rate_rad_s must be > 0")
        require(self.corner_slowdown_s >= 0, "corner_slowdown_s must be >= 0")
        require(self.retreat_speed_m_s >= 0, "retreat_speed_m_s must be >= 0")
        require(self.retreat_margin_m >= 0, "retreat_margin_m must be >= 0")
        require(self.retreat_hold_s >= 0, "retreat_hold_s must be >= 0")
        require(self.follower_decel_m_s2 > 0, "follower_decel_m_s2 must be > 0")
        require(0 < self.min_speed_m_s <= self.rover_speed_m_s, "min_speed_m_s must be in (0, rover_speed_m_s]")
        require(self.turn_in_place_rad >= 0, "turn_in_place_rad must be >= 0")
        require(self.corner_pause_s >= 0, "corner_pause_s must be >= 0")
        require(self.stand_horizon_s >= 0, "stand_horizon_s must be >= 0")
        require(self.entry_hysteresis_m >= 0, "entry_hysteresis_m must be >= 0")
        require(self.detour_learn_s >= 0, "detour_learn_s must be >= 0")

    def stop_distance_m(self, speed_m_s: float) -> float:
        """Path length the rover covers from a WAIT decision to standstill."""
        v = abs(speed_m_s)
        return v * self.reaction_time_s + v * v / (2.0 * self.stop_decel_m_s2)


# ---------------------------------------------------------------- Eq 4 folding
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
    along a→b at ``speed_m_s`` (not folded), or ``"stationary"`` at a."""

    kind: str
    a: XY
    b: XY
    u0_m: float
    forward: bool
    speed_m_s: float

    @property
    def length_m(self) -> float:
        return math.dist(self.a, self.b)

    def _dir(self) -> np.ndarray:
        d = np.subtract(self.b, self.a)
        n = float(np.hypot(*d))
        return d / n if n > 0 else np.zeros(2)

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
        if self.kind == "linear" or self.length_m <= 0:
            return a[None, :] + (self.speed_m_s * t)[:, None] * d[None, :]
        u, _ = self._fold(t)
        return a[None, :] + u[:, None] * d[None, :]

    def velocities(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        d = self._dir()
        if self.kind == "stationary" or self.speed_m_s <= 0:
            return np.zeros((len(t), 2))
        if self.kind == "linear" or self.length_m <= 0:
            return np.repeat((self.speed_m_s * d)[None, :], len(t), axis=0)
        _, sign = self._fold(t)
        return (sign * self.speed_m_s)[:, None] * d[None, :]

    def time_to_u(self, u_m: float) -> float:
        """Earliest time (s) the obstacle is at route position ``u_m`` (inf: never)."""
        if self.kind == "stationary" or self.speed_m_s <= 0:
            return 0.0 if abs(u_m - self.u0_m) < 1e-9 else math.inf
        if self.kind == "linear" or self.length_m <= 0:
            return u_m / self.speed_m_s if u_m >= 0 else math.inf
        length = self.length_m
        w0 = self.u0_m if self.forward else 2 * length - self.u0_m
        return min(((target - w0) % (2 * length)) / self.speed_m_s for target in (u_m, 2 * length - u_m))

    def swept_segment(self) -> tuple[XY, XY]:
        return (self.a, self.b)


def motion_from_track(track: Track, params: ExecutiveParams) -> ObstacleMotion:
    """The executive's motion model of a track (see the module docstring for DO_s)."""
    pos = (float(track.x_m), float(track.y_m))
    speed = float(track.speed_m_s)
    v = np.array([track.vx_m_s, track.vy_m_s], dtype=float)
    if track.route is not None:
        a, b = (tuple(map(float, track.route[0])), tuple(map(float, track.route[1])))
        ab = np.subtract(b, a)
        length = float(np.hypot(*ab))
        if length > 1e-6:
            rel = np.subtract(pos, a)
            u0 = float(np.dot(rel, ab) / length)
            perp = abs(float(ab[0] * rel[1] - ab[1] * rel[0])) / length
            vdo = max(speed, float(track.cruise_speed_m_s))
            if perp <= params.route_stale_m and vdo >= params.min_obstacle_speed_m_s:
                # at a reversal the speed dips: by the tracker's convention it heads to A then
                forward = bool(np.dot(v, ab) > 0) if speed >= params.min_obstacle_speed_m_s else False
                return ObstacleMotion("reciprocating", a, b, min(max(u0, 0.0), length), forward, vdo)
    if speed >= params.min_obstacle_speed_m_s:
        # its steady (cruise) speed, not the momentary fit, along the current heading
        vdo = max(speed, float(track.cruise_speed_m_s))
        u, reach = v / speed, linear_reach_m(track, params)
        end = (pos[0] + u[0] * reach, pos[1] + u[1] * reach)
        return ObstacleMotion("linear", pos, end, 0.0, True, vdo)
    return ObstacleMotion("stationary", pos, pos, 0.0, True, 0.0)


def linear_reach_m(track: Track, params: ExecutiveParams) -> float:
    """How far (m) the straight-line prediction of a route-less track runs: its cruise
    speed (not the momentary fit) for ``unknown_route_horizon_s``."""
    return max(float(track.speed_m_s), float(track.cruise_speed_m_s)) * params.unknown_route_horizon_s


def track_hypotheses(track: Track, params: ExecutiveParams, rover: XY | None = None) -> list[Track]:
    """The motion hypotheses of one track (module docstring, "Motion hypotheses"): the
    executive evaluates each and keeps the most restrictive decision.  Those of
    :func:`_guessed_motion_hypotheses`, and (``wall_turn_hypothesis``) a route-less moving
    track whose line runs into the static map within its prediction horizon
    (``Track.free_travel_m``) also as reciprocating (Hypothesis 4) with its turn there, at
    the wall: it cannot run on through it (an obstacle that just crossed the path and
    turns back, unseen, at a wall corner meets a rover following behind it)."""
    hyps = _guessed_motion_hypotheses(track, params, rover)
    if params.wall_turn_hypothesis:
        turned = wall_turn_track(track, params)
        if turned is not None:
            hyps.append(turned)
    return hyps


def wall_turn_track(track: Track, params: ExecutiveParams) -> Track | None:
    """``track`` on a reciprocating route that turns where the static map stops it
    (``free_travel_m`` ahead) and runs back as far as its linear prediction would have run
    on; None when it has a route, is not moving, has been followed for less than
    ``wall_turn_min_seen_s`` or the map lets it run on past the prediction horizon.  (A
    track first seen a scan or two ago has a heading fitted to a few returns: paper_side's
    obstacle, crossing the rover's diagonal, once got a wall turn along that diagonal, a
    frontal conflict instead of the paper's Case 2 wait, in 3-4 of 20 CAN runs.)"""
    speed = float(track.speed_m_s)
    if (track.route is not None or speed < params.min_obstacle_speed_m_s or not math.isfinite(track.free_travel_m)
            or track.last_seen_s - track.first_seen_s < params.wall_turn_min_seen_s):
        return None
    reach_m = linear_reach_m(track, params)
    if track.free_travel_m >= reach_m:
        return None
    ux, uy = track.vx_m_s / speed, track.vy_m_s / speed
    ahead, back = float(track.free_travel_m), max(reach_m - float(track.free_travel_m), 0.5)
    wall = (track.x_m + ux * ahead, track.y_m + uy * ahead)
    far = (track.x_m - ux * back, track.y_m - uy * back)
    # B is the turn it is heading to (the tracker's convention: from B it runs to A)
    return replace(track, route=(far, wall), route_seen=None)


def _guessed_motion_hypotheses(track: Track, params: ExecutiveParams, rover: XY | None = None) -> list[Track]:
    """The hypotheses for a prediction resting on a guess:

    * A route-less track that slowed below ``min_obstacle_speed_m_s`` after cruising, within
      ``turnaround_s`` of last moving: it is reversing (Hypothesis 4), so two tracks setting
      off at its cruise speed one way and the other — not a stationary obstacle.
    * A route-less moving track within ``reverse_hypothesis_m`` of ``rover`` (off by
      default): itself, and turned back now.
    * A track whose route has a guessed end (``Track.route_seen``; while coasting, or always,
      by ``early_turn_hypothesis``): itself, and on the route as seen, turning at the
      farthest centres observed.  The two bound where it can be (a track coasting towards
      a guessed end past the real one is otherwise predicted away from the rover).
    * Otherwise the track alone."""
    speed, cruise = float(track.speed_m_s), float(track.cruise_speed_m_s)
    if (track.route is None and params.turnaround_s > 0 and speed < params.min_obstacle_speed_m_s
            and cruise >= params.min_obstacle_speed_m_s and speed > 1e-3
            and track.last_seen_s - track.last_moving_s <= params.turnaround_s):
        # it has been moving and has slowed to (nearly) nothing: a reversal (Hypothesis 4), not a
        # new static obstacle — it sets off again at its cruise speed, one way or the other
        ux, uy = track.vx_m_s / speed, track.vy_m_s / speed
        return [replace(track, vx_m_s=k * cruise * ux, vy_m_s=k * cruise * uy, speed_m_s=cruise) for k in (1.0, -1.0)]
    if (track.route is None and params.reverse_hypothesis_m > 0 and rover is not None
            and math.dist(rover, (track.x_m, track.y_m)) <= params.reverse_hypothesis_m
            and track.speed_m_s >= params.min_obstacle_speed_m_s):
        # no reversal seen yet (Hypothesis 4: it reciprocates): near the rover it may turn back now
        return [track, replace(track, vx_m_s=-track.vx_m_s, vy_m_s=-track.vy_m_s)]
    mode = params.early_turn_hypothesis
    if (track.route is None or track.route_seen is None or mode == "off"
            or (mode == "coasting" and not track.coasting)):
        return [track]
    a, b = (tuple(map(float, e)) for e in track.route_seen)
    if math.dist(a, b) < 0.5:
        return [track]
    return [track, replace(track, route=(a, b))]


def lost_route_tracks(lost_routes, params: ExecutiveParams, rover: XY | None, now_s: float,
                      spacing_m: float = 1.0) -> list[Track]:
    """Stand-ins for the obstacles of the tracker's lost routes (:class:`~.tracker.LostRoute`:
    the route of a dropped track, its obstacle somewhere on it, phase unknown): on each
    route, one every ``spacing_m`` from end to end, each heading either way at the route's
    speed, both ends as turning points — none within ``hidden_turn_seen_within_m`` of
    ``rover`` (the lidar sees that close: it would be a track).  The executive tests them
    like tracks, so the rover keeps out of the route's band until the route is forgotten."""
    out = []
    for lr in lost_routes:
        a, b = np.asarray(lr.a, dtype=float), np.asarray(lr.b, dtype=float)
        length = float(np.hypot(*(b - a)))
        if length < 1e-6 or lr.speed_m_s < params.min_obstacle_speed_m_s:
            continue
        u = (b - a) / length
        n = max(1, int(math.ceil(length / spacing_m)))
        for f in np.linspace(0.0, length, n + 1):
            x, y = (float(v) for v in a + f * u)
            if rover is not None and math.dist(rover, (x, y)) < params.hidden_turn_seen_within_m:
                continue
            for k in (1.0, -1.0):
                out.append(Track(lr.id, x, y, k * lr.speed_m_s * float(u[0]), k * lr.speed_m_s * float(u[1]),
                                 lr.diameter_m, lr.speed_m_s, now_s, 1000, (lr.a, lr.b), True,
                                 first_seen_s=lr.lost_s - 60.0, cruise_speed_m_s=lr.speed_m_s,
                                 turning_points=(lr.a, lr.b), coasting=True, last_moving_s=now_s))
    return out


# ------------------------------------------------------------------ geometry
class Polyline:
    """A map-frame polyline with arc-length queries (m)."""

    def __init__(self, points: np.ndarray):
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        if len(p) == 0:
            raise ValueError("empty polyline")
        self.p = p
        seg = np.diff(p, axis=0)
        self.seg = seg
        self.seg_len = np.hypot(seg[:, 0], seg[:, 1]) if len(seg) else np.zeros(0)
        self.cum = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.total = float(self.cum[-1])

    def _index(self, s: np.ndarray) -> np.ndarray:
        if len(self.seg) == 0:
            return np.zeros(len(s), dtype=np.int64)
        i = np.searchsorted(self.cum, s, side="right") - 1
        return np.clip(i, 0, len(self.seg) - 1)

    def point_at(self, s) -> np.ndarray:
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.total)
        if len(self.seg) == 0:
            return np.repeat(self.p[:1], len(s), axis=0)
        i = self._index(s)
        ln = self.seg_len[i]
        frac = np.where(ln > 0, (s - self.cum[i]) / np.where(ln > 0, ln, 1.0), 0.0)
        return self.p[i] + frac[:, None] * self.seg[i]

    def tangent_at(self, s) -> np.ndarray:
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.total)
        if len(self.seg) == 0:
            return np.zeros((len(s), 2))
        i = self._index(s)
        # skip zero-length segments by falling back to the next non-degenerate one
        out = np.zeros((len(s), 2))
        for k, ik in enumerate(i):
            j = int(ik)
            while j < len(self.seg) - 1 and self.seg_len[j] <= 0:
                j += 1
            if self.seg_len[j] > 0:
                out[k] = self.seg[j] / self.seg_len[j]
        return out

    def directions_at(self, s) -> np.ndarray:
        """(n, 2) unit direction of the segment holding each arc length (zeros on a
        zero-length segment); vectorised, unlike :meth:`tangent_at`, which skips those."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.total)
        if len(self.seg) == 0:
            return np.zeros((len(s), 2))
        i = self._index(s)
        ln = self.seg_len[i]
        return self.seg[i] / np.where(ln > 0, ln, 1.0)[:, None]

    def project(self, xy) -> tuple[float, float]:
        """(arc length of the closest point, distance to it)."""
        q = np.asarray(xy, dtype=float)
        if len(self.seg) == 0:
            return 0.0, float(np.hypot(*(q - self.p[0])))
        rel = q[None, :] - self.p[:-1]
        ln2 = np.maximum(self.seg_len ** 2, 1e-18)
        t = np.clip(np.sum(rel * self.seg, axis=1) / ln2, 0.0, 1.0)
        closest = self.p[:-1] + t[:, None] * self.seg
        d = np.hypot(*(q[None, :] - closest).T)
        k = int(np.argmin(d))
        return float(self.cum[k] + t[k] * self.seg_len[k]), float(d[k])


def path_cells(grid: OccupancyGrid, poly: Polyline) -> list[tuple[Cell, float, bool]]:
    """R_s: (cell, s, core) in path order, first occurrence kept; ``core`` when the cell
    centre is within half a cell of the path (the cells the path really runs through,
    not the corner contacts of the supercover)."""
    out: dict[Cell, tuple[float, bool]] = {}
    pts = poly.p.tolist()
    cum = poly.cum.tolist()
    for i in range(max(1, len(pts) - 1)):
        _add_segment_cells(out, grid, pts[i], pts[min(i + 1, len(pts) - 1)], cum[i])
    return sorted(((c, s, core) for c, (s, core) in out.items()), key=lambda x: x[1])


def _add_segment_cells(out: dict[Cell, tuple[float, bool]], grid: OccupancyGrid, a, b, s0_m: float) -> None:
    """Add the supercover cells of segment a-b (m) to ``out`` (cell -> (s, core)), s from
    ``s0_m`` at a; a cell already there keeps its s and becomes core if it is one here."""
    half = 0.5 * grid.resolution_m + 1e-9
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    ln = math.hypot(dx, dy)
    ux, uy = (dx / ln, dy / ln) if ln > 0 else (0.0, 0.0)
    for cell in supercover_cells(grid.xy_to_cell(ax, ay), grid.xy_to_cell(*b)):
        cx, cy = grid.cell_center_xy(cell)
        t = min(max((cx - ax) * ux + (cy - ay) * uy, 0.0), ln)
        _merge_cell(out, cell, s0_m + t, math.hypot(cx - (ax + t * ux), cy - (ay + t * uy)) <= half)


def _merge_cell(out: dict[Cell, tuple[float, bool]], cell: Cell, s_m: float, core: bool) -> None:
    """R_s bookkeeping: a cell keeps the s of its first occurrence along the path and is core
    if any occurrence is."""
    had = out.get(cell)
    if had is None:
        out[cell] = (s_m, core)
    elif core and not had[1]:
        out[cell] = (had[0], True)


class _PathCellCache:
    """:func:`path_cells` of ``[rover] + waypoints`` each scan, reusing the cells of the
    waypoints, which stay the same from scan to scan while only the rover moves."""

    def __init__(self):
        self._key: tuple | None = None
        self._rest: list[tuple[Cell, float, bool]] = []

    def cells(self, grid: OccupancyGrid, poly: Polyline) -> list[tuple[Cell, float, bool]]:
        if len(poly.p) < 3:
            return path_cells(grid, poly)
        key = (tuple(grid.origin_xy_m), grid.resolution_m, grid.rows, poly.p[1:].tobytes())   # cells need no occupancy
        if key != self._key:
            rest = poly.p[1:]
            self._rest = path_cells(grid, Polyline(rest))
            self._key = key
        out: dict[Cell, tuple[float, bool]] = {}
        a, b = poly.p[0].tolist(), poly.p[1].tolist()
        _add_segment_cells(out, grid, a, b, 0.0)
        s1 = float(poly.cum[1])
        for cell, s, core in self._rest:
            _merge_cell(out, cell, s1 + s, core)
        return sorted(((c, s, core) for c, (s, core) in out.items()), key=lambda x: x[1])


def route_cells(grid: OccupancyGrid, a: XY, b: XY) -> dict[Cell, float]:
    """DO_s: supercover cells of the route segment, each with u (m from a)."""
    ca, cb = grid.xy_to_cell(*a), grid.xy_to_cell(*b)
    ab = np.subtract(b, a)
    ln = float(np.hypot(*ab))
    u = ab / ln if ln > 0 else np.zeros(2)
    out = {}
    for cell in supercover_cells(ca, cb):
        c = np.subtract(grid.cell_center_xy(cell), a)
        out[cell] = min(max(float(np.dot(c, u)), 0.0), ln)
    return out


@dataclass(frozen=True)
class Intersection:
    """One intersection point (``kind="crossing"``, C) or stretch (``"along"``, C1..C2).

    ``cells``: shared cells in path order (row, col); ``s_*`` arc lengths along the path
    (m from the rover), ``u_*`` along the route (m from A); for a crossing
    ``s_start == s_end == s_c``."""

    kind: str
    cells: tuple[Cell, ...]
    s_start_m: float
    s_end_m: float
    u_start_m: float
    u_end_m: float
    c_xy: tuple[XY, ...]        # (C,) or (C1, C2)
    angle_deg: float


def _segment_intersection(p, q, a, b) -> tuple[float, float] | None:
    """Parameters (t on p→q, v on a→b) of the intersection of two segments, or None
    (parallel or apart); endpoints included."""
    r = q - p
    s = b - a
    den = r[0] * s[1] - r[1] * s[0]
    if abs(den) < 1e-12:
        return None
    d = a - p
    t = (d[0] * s[1] - d[1] * s[0]) / den
    v = (d[0] * r[1] - d[1] * r[0]) / den
    eps = 1e-9
    if -eps <= t <= 1 + eps and -eps <= v <= 1 + eps:
        return min(max(t, 0.0), 1.0), min(max(v, 0.0), 1.0)
    return None


def find_intersections(grid: OccupancyGrid, poly: Polyline, a: XY, b: XY, params: ExecutiveParams,
                       rs: list | None = None) -> list[Intersection]:
    """Group R_s ∩ DO_s into intersection points / stretches (module docstring)."""
    rs = path_cells(grid, poly) if rs is None else rs
    do = route_cells(grid, a, b)
    shared = [(c, s) for c, s, _ in rs if c in do]
    if not shared:
        return []
    groups: list[list[tuple[Cell, float]]] = [[shared[0]]]
    for item in shared[1:]:
        if item[1] - groups[-1][-1][1] > params.group_gap_m:
            groups.append([item])
        else:
            groups[-1].append(item)
    A = np.asarray(a, dtype=float)
    B = np.asarray(b, dtype=float)
    ab = B - A
    ab_len = float(np.hypot(*ab))
    route_dir = ab / ab_len if ab_len > 0 else np.zeros(2)
    out = []
    for g in groups:
        cells = tuple(c for c, _ in g)
        s0, s1 = g[0][1], g[-1][1]
        us = [do[c] for c in cells]
        if s1 - s0 > 1e-9:
            chord = poly.point_at(s1)[0] - poly.point_at(s0)[0]
            pdir = chord / max(float(np.hypot(*chord)), 1e-12)
        else:
            pdir = poly.tangent_at(s0)[0]
        cosang = abs(float(np.dot(pdir, route_dir))) if ab_len > 0 else 0.0
        angle = math.degrees(math.acos(min(1.0, cosang))) if ab_len > 0 else 90.0
        if s1 - s0 >= params.along_min_m and angle <= params.along_max_angle_deg:
            c1, c2 = poly.point_at(s0)[0], poly.point_at(s1)[0]
            out.append(Intersection("along", cells, s0, s1, do[cells[0]], do[cells[-1]],
                                    ((float(c1[0]), float(c1[1])), (float(c2[0]), float(c2[1]))), angle))
            continue
        # crossing: exact segment intersection inside the run (with a cell of slack), else best cell
        best = None
        lo, hi = s0 - grid.resolution_m, s1 + grid.resolution_m
        if ab_len > 0:
            for i in range(len(poly.seg)):
                if poly.cum[i + 1] < lo or poly.cum[i] > hi:
                    continue
                hit = _segment_intersection(poly.p[i], poly.p[i + 1], A, B)
                if hit is not None:
                    s_c = float(poly.cum[i] + hit[0] * poly.seg_len[i])
                    best = (s_c, hit[1] * ab_len, poly.p[i] + hit[0] * poly.seg[i])
                    break
        if best is None:
            scores = []
            for c, s in g:
                cxy = np.asarray(grid.cell_center_xy(c))
                _, dpath = poly.project(cxy)
                rel = cxy - A
                t = min(max(float(np.dot(rel, route_dir)), 0.0), ab_len)
                droute = float(np.hypot(*(cxy - (A + t * route_dir))))
                scores.append((dpath + droute, s, do[c], cxy))
            _, s_c, u_c, cxy = min(scores, key=lambda x: (x[0], x[1]))
            s_c, _ = poly.project(cxy)
            best = (s_c, u_c, cxy)
        s_c, u_c, cxy = best
        out.append(Intersection("crossing", cells, s_c, s_c, u_c, u_c, ((float(cxy[0]), float(cxy[1])),), angle))
    return out


def _same_extent(a: OccupancyGrid, b: OccupancyGrid) -> bool:
    """Same origin and the same map, in cells a whole number of times finer or coarser
    (compared by cell counts: ``n * (res / 3)`` need not equal ``n * res / 3`` in floats)."""
    if not (math.isclose(a.origin_xy_m[0], b.origin_xy_m[0], abs_tol=1e-9)
            and math.isclose(a.origin_xy_m[1], b.origin_xy_m[1], abs_tol=1e-9)):
        return False
    fine, coarse = (a, b) if a.resolution_m <= b.resolution_m else (b, a)
    k = round(coarse.resolution_m / fine.resolution_m)
    return (k >= 1 and math.isclose(k * fine.resolution_m, coarse.resolution_m, rel_tol=1e-9)
            and fine.shape == (k * coarse.rows, k * coarse.cols))


def _far_end_extended(a: XY, b: XY, rover: XY, extend_m: float) -> tuple[XY, XY]:
    """Route segment a-b with its end farther from ``rover`` pushed on by ``extend_m``."""
    ea, eb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    seg_len = float(np.hypot(*(eb - ea)))
    if seg_len > 1e-6 and extend_m > 0:
        u_ab = (eb - ea) / seg_len
        if math.dist(rover, tuple(eb)) >= math.dist(rover, tuple(ea)):
            eb = eb + extend_m * u_ab
        else:
            ea = ea - extend_m * u_ab
    return (float(ea[0]), float(ea[1])), (float(eb[0]), float(eb[1]))


def _shorten_clear_of(xy: np.ndarray, static: OccupancyGrid, body_m: float, keepout: Sequence[tuple[XY, XY]],
                      reach_m: float, step_m: float = 0.05) -> np.ndarray:
    """:func:`pull_taut` for a detour's waypoints ``xy`` (m, the rover first): a shortcut is
    taken when it keeps ``body_m`` off the static map's cells (exact,
    :func:`segment_clearance_m`) and every point of it (sampled every ``step_m``) keeps
    ``reach_m`` off each keep-out segment (the obstacle, its route: points are segments of
    length 0)."""

    def clear(a_xy: np.ndarray, b_xy: np.ndarray) -> bool:
        if segment_clearance_m(static, a_xy, b_xy, search_m=body_m + static.resolution_m) < body_m:
            return False
        n = max(2, int(math.ceil(math.dist(a_xy, b_xy) / step_m)) + 1)
        samples = a_xy[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (b_xy - a_xy)[None, :]
        return float(_keepout_distance(samples, keepout).min()) >= reach_m

    return pull_taut(xy, clear)


def _keepout_distance(pts: np.ndarray, keepout: Sequence[tuple[XY, XY]]) -> np.ndarray:
    """Distance (m) from each of the (n, 2) points to the nearest keep-out segment."""
    return np.min([point_segment_distance(pts, k0, k1) for k0, k1 in keepout], axis=0)


def band_interval(poly: "Polyline", a: XY, b: XY, band_m: float, s_c: float, step_m: float = 0.05) -> tuple[float, float]:
    """The path interval ``[s_in, s_out]`` (m from the rover) around ``s_c`` where the
    rover centre is closer than ``band_m`` to the route segment a–b: where the rover
    may not stop while the obstacle can come.  ``s_in`` is 0 when the rover is in it."""
    s_hi = min(poly.total, s_c + 4.0 * band_m + 2.0)
    ss = np.arange(0.0, s_hi + step_m, step_m)
    inside = point_segment_distance(poly.point_at(ss), a, b) < band_m
    k = int(np.clip(np.searchsorted(ss, s_c), 0, len(ss) - 1))
    if not inside[k]:  # C itself outside the band (a grazing run): take the nearest inside sample
        idx = np.nonzero(inside)[0]
        if len(idx) == 0:
            return s_c, s_c
        k = int(idx[np.argmin(np.abs(idx - k))])
    i = k
    while i > 0 and inside[i - 1]:
        i -= 1
    j = k
    while j < len(ss) - 1 and inside[j + 1]:
        j += 1
    return (0.0 if i == 0 else float(ss[i])), float(ss[j])


def passage_min_distance(poly: "Polyline", motion: "ObstacleMotion", s_in: float, s_out: float,
                         drive: "Drive", step_s: float) -> float:
    """Closest predicted approach (m) of the obstacle to the rover while the rover's
    centre is in ``[s_in, s_out]``, the rover driving the path as ``drive`` (from
    :func:`drive_path`: as the follower drives it, from its speed now)."""
    ts, arc, _ = _passage_samples(drive, s_in, s_out, step_s)
    if len(ts) == 0:
        return math.inf
    return float(np.min(np.hypot(*(poly.point_at(arc) - motion.positions(ts)).T)))


# ------------------------------------------------------ joint passage, retreat
@dataclass(frozen=True)
class Hazard:
    """One confirmed moving track as the joint tests see it: its motion, its clearance
    ``(Dr + Do) / 2`` and its band half-width ``clearance + wait_margin_m``."""

    track_id: int
    motion: ObstacleMotion
    clearance_m: float
    band_m: float
    t_rw_s: float


def corner_dwells(poly: Polyline, params: ExecutiveParams) -> list[tuple[float, float]]:
    """(arc length, seconds lost) of the path's sharp vertices: the follower drives to a
    vertex turning by more than ``corner_angle_rad``, turns and sets off again."""
    out = []
    for i in range(1, len(poly.p) - 1):
        a, b = poly.seg[i - 1], poly.seg[i]
        la, lb = poly.seg_len[i - 1], poly.seg_len[i]
        if la <= 1e-9 or lb <= 1e-9:
            continue
        turn = math.acos(max(-1.0, min(1.0, float(np.dot(a, b) / (la * lb)))))
        if turn > params.corner_angle_rad:
            out.append((float(poly.cum[i]), turn / params.corner_yaw_rate_rad_s + params.corner_slowdown_s))
    return out


def rover_arc_at(ts, v_r: float, lag_s: float, dwells: Sequence[tuple[float, float]] = ()) -> np.ndarray:
    """Arc length (m) the rover has driven at times ``ts`` (s from now): V_R after losing
    ``lag_s``, standing ``dwell`` seconds at each (arc length, dwell) corner."""
    ts = np.atleast_1d(np.asarray(ts, dtype=float))
    knots_t, knots_s = [0.0, lag_s], [0.0, 0.0]
    for s_c, dw in sorted(dwells):
        if s_c <= 0:
            continue
        t_c = knots_t[-1] + (s_c - knots_s[-1]) / v_r
        knots_t += [t_c, t_c + dw]
        knots_s += [s_c, s_c]
    t_end = float(np.max(ts)) if len(ts) else 0.0
    if t_end > knots_t[-1]:
        knots_t.append(t_end)
        knots_s.append(knots_s[-1] + (t_end - knots_t[-2]) * v_r)
    return np.interp(ts, knots_t, knots_s)


def band_mask(pts: np.ndarray, hazards: Sequence[Hazard], extra_m: float = 0.0) -> np.ndarray:
    """(n,) True where a point is inside some hazard's band (+ ``extra_m``)."""
    inside = np.zeros(len(pts), dtype=bool)
    for h in hazards:
        a, b = h.motion.swept_segment()
        inside |= point_segment_distance(pts, a, b) < h.band_m + extra_m
    return inside


def joint_stretch(poly: Polyline, hazards: Sequence[Hazard], step_m: float = 0.05,
                  horizon_m: float = 30.0) -> tuple[float, float] | None:
    """The path interval ``[s_in, s_out]`` from where the rover first enters any band to
    where it is clear of every band (the union of overlapping bands, one contiguous
    stretch); ``s_in`` is 0 when the rover is inside a band now; None: no band ahead."""
    if not hazards:
        return None
    ss = np.arange(0.0, min(poly.total, horizon_m) + step_m, step_m)
    ss = np.minimum(ss, poly.total)
    inside = band_mask(poly.point_at(ss), hazards)
    idx = np.nonzero(inside)[0]
    if len(idx) == 0:
        return None
    i = int(idx[0])
    j = i
    while j < len(ss) - 1 and inside[j + 1]:
        j += 1
    return (0.0 if i == 0 else float(ss[i])), float(ss[j])


Drive = tuple  # (t s from now, arc length m) knots of the rover's drive along a path


def sharp_vertices(poly: Polyline, corner_angle_rad: float) -> list[tuple[float, float]]:
    """(arc length m, turn angle rad) of the vertices of ``poly`` turning by more than
    ``corner_angle_rad`` (zero-length segments skipped)."""
    pts = poly.p
    keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-9]) if len(pts) > 1 else [True]
    q = Polyline(pts[np.asarray(keep, dtype=bool)])
    out = []
    for i in range(1, len(q.p) - 1):
        a, b = q.seg[i - 1], q.seg[i]
        la, lb = q.seg_len[i - 1], q.seg_len[i]
        turn = math.acos(max(-1.0, min(1.0, float(np.dot(a, b) / (la * lb)))))
        if turn > corner_angle_rad:
            out.append((float(q.cum[i]), turn))
    return out


def follower_drive(corners: Sequence[tuple[float, float]], s_from: float, s_to: float, v0: float, v_cap: float,
                   p: ExecutiveParams, accel: float) -> tuple[np.ndarray, np.ndarray]:
    """Knots (t s, arc length m) of driving a path from ``s_from`` to ``s_to`` (either way)
    as the follower does (:mod:`iaco_onboard.follower`), starting at speed ``v0`` and
    stopping at ``s_to``: speed ``min(v_cap, sqrt(v0² + 2 accel u), sqrt(2 a_f d))`` with
    ``u`` the distance since the start or the last sharp vertex, ``d`` the distance to the
    next sharp vertex or the end, ``a_f = follower_decel_m_s2``, at least ``min_speed_m_s``;
    each sharp vertex of ``corners`` (:func:`sharp_vertices`) turning by θ costs a turn in
    place of ``max(0, θ - turn_in_place_rad) / corner_yaw_rate_rad_s + corner_pause_s``."""
    length = abs(s_to - s_from)
    if length < 1e-6:
        return np.array([0.0]), np.array([s_from])
    sign = 1.0 if s_to > s_from else -1.0
    n = max(2, int(math.ceil(length / 0.02)) + 1)
    u = np.linspace(0.0, length, n)
    marks = sorted((abs(c - s_from), turn) for c, turn in corners
                   if 1e-6 < sign * (c - s_from) < length - 1e-6)
    stops = np.array([m for m, _ in marks] + [length])
    k = np.searchsorted(stops, u, side="left")           # index of the next stop (vertex or end)
    k = np.minimum(k, len(stops) - 1)
    d_next = stops[k] - u
    prev = np.concatenate([[0.0], stops[:-1]])[k]
    first_leg = k == 0
    v_acc = np.where(first_leg, np.sqrt(v0 * v0 + 2.0 * accel * u), np.sqrt(2.0 * accel * np.maximum(u - prev, 0.0)))
    v_dec = np.sqrt(2.0 * p.follower_decel_m_s2 * np.maximum(d_next, 0.0))
    v = np.clip(np.minimum(np.minimum(v_acc, v_dec), v_cap), p.min_speed_m_s, v_cap)
    v_mid = 0.5 * (v[1:] + v[:-1])
    t = np.concatenate([[0.0], np.cumsum(np.diff(u) / v_mid)])
    # turning in place at each sharp vertex
    for m, turn in marks:
        dwell = max(0.0, turn - p.turn_in_place_rad) / p.corner_yaw_rate_rad_s + p.corner_pause_s
        t = np.where(u >= m - 1e-9, t + dwell, t)
        j = int(np.searchsorted(u, m - 1e-9))            # stand at the vertex during the turn
        if 0 < j < len(u):
            t = np.insert(t, j, t[j] - dwell)
            u = np.insert(u, j, u[j])
    return t, s_from + sign * u


def drive_path(poly: Polyline, v0_m_s: float, v_r: float, params: ExecutiveParams) -> Drive:
    """Knots (t s from now, arc length m) of the rover driving ``poly`` from its first point
    as the follower does (:func:`follower_drive`): from ``v0_m_s`` up to ``v_r`` at
    ``start_accel_m_s2``, ramping down into every sharp vertex, turning there, and stopping
    at the path's end."""
    corners = sharp_vertices(poly, params.corner_angle_rad)
    return follower_drive(corners, 0.0, poly.total, min(max(v0_m_s, 0.0), v_r), v_r, params,
                          params.start_accel_m_s2)


def _passage_samples(drive: Drive, s_in: float, s_out: float,
                     step_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, arc lengths, speeds) of the rover's ``drive`` while its centre is in
    ``[s_in, s_out]``, sampled every ``step_s`` from now (empty when it never is)."""
    tk, sk = drive
    j = int(np.searchsorted(sk, s_out - 1e-9, side="left"))
    t_hi = float(tk[min(j, len(tk) - 1)]) + step_s
    ts = np.arange(0.0, t_hi + step_s, step_s)
    arc = np.interp(ts, tk, sk)
    speed = np.gradient(arc, ts) if len(ts) > 1 else np.zeros(len(ts))
    keep = (arc >= s_in - 1e-9) & (arc <= s_out + 1e-9)
    return ts[keep], arc[keep], speed[keep]


def worst_margin(rover_xy: np.ndarray, ts: np.ndarray, hazards: Sequence[Hazard]) -> tuple[float, int | None]:
    """Worst predicted margin (m: distance minus that track's clearance, negative = a
    collision) between the rover at ``rover_xy`` ((n, 2) at times ``ts``, or (1, 2) standing)
    and every hazard at those times, and the id of the track that sets it (inf, None: none)."""
    worst, who = math.inf, None
    for h in hazards:
        m = float(np.min(np.hypot(*(rover_xy - h.motion.positions(ts)).T))) - h.clearance_m
        if m < worst:
            worst, who = m, h.track_id
    return worst, who


def joint_passage(poly: Polyline, hazards: Sequence[Hazard], s_in: float, s_out: float, drive: Drive,
                  step_s: float) -> tuple[float, int | None]:
    """Worst predicted margin (m: distance minus that track's clearance, negative = a
    collision) over the rover's ``drive`` (:func:`drive_path`) from ``s_in`` to ``s_out``,
    every hazard at once, and the id of the track that sets it.  The rover is sampled from
    now (it is somewhere before the stretch) until its centre leaves ``s_out``."""
    if not hazards:
        return math.inf, None
    ts, arc, _ = _passage_samples(drive, s_in, s_out, step_s)
    if len(ts) == 0:
        return math.inf, None
    rov = poly.point_at(arc)
    return worst_margin(rov, ts, hazards)


def plan_retreat(trail: Polyline | None, hazards: Sequence[Hazard], params: ExecutiveParams,
                 lag_s: float) -> tuple[tuple[XY, ...], float, int | None] | None:
    """Backing out along the trail already driven (``trail``: rover first, then older
    positions): to the first trail point ``retreat_margin_m`` outside every band, at
    ``retreat_speed_m_s`` after ``lag_s``, then standing there ``retreat_hold_s``.
    Returns (waypoints rover-first, worst margin as :func:`joint_passage`, its track) or
    None when the trail never leaves the bands."""
    p = params
    if trail is None or p.retreat_speed_m_s <= 0 or trail.total <= 0 or not hazards:
        return None
    step = 0.05
    ss = np.arange(0.0, trail.total + step, step)
    ss = np.minimum(ss, trail.total)
    out = ~band_mask(trail.point_at(ss), hazards, p.retreat_margin_m)
    idx = np.nonzero(out)[0]
    if len(idx) == 0:
        return None
    s_back = float(ss[int(idx[0])])
    k = int(np.searchsorted(trail.cum, s_back, side="left"))
    end = trail.point_at(s_back)[0]
    wps = [tuple(map(float, q)) for q in trail.p[:k]] + [(float(end[0]), float(end[1]))]
    if len(wps) < 2:
        wps = [tuple(map(float, trail.p[0])), (float(end[0]), float(end[1]))]
    v = p.retreat_speed_m_s
    # the follower stops and turns at the trail's sharp vertices (a turn in place left one)
    dwells = [(sc, dw) for sc, dw in corner_dwells(trail, p) if 0 < sc < s_back]
    t_end = lag_s + s_back / v + sum(dw for _, dw in dwells)
    ts = np.arange(0.0, t_end + p.retreat_hold_s + p.sim_step_s, p.sim_step_s)
    arc = np.clip(rover_arc_at(ts, v, lag_s, dwells), 0.0, s_back)
    rov = trail.point_at(arc)
    worst, who = worst_margin(rov, ts, hazards)
    return tuple(wps), worst, who


def standing_margin(rover: XY, hazards: Sequence[Hazard], horizon_s: float, step_s: float) -> tuple[float, int | None]:
    """Worst predicted margin (as :func:`joint_passage`) of a rover standing still."""
    ts = np.arange(0.0, horizon_s + step_s, step_s)
    return worst_margin(np.asarray(rover, dtype=float)[None, :], ts, hazards)


# ------------------------------------------------------------------ decisions
@dataclass(frozen=True)
class Decision:
    """One executive decision (all times s, distances m, map frame, vehicle clock).

    ``conflict_cells`` are paper cell numbers: (C,) for Case 2, (C1, C2) for Case 3;
    ``intersection_cells`` every shared cell of the deciding intersection.  ``detour_xy``
    are waypoints from the rover's cell to the sub-goal; the runtime follows
    ``detour_xy + path[rejoin_index:]``."""

    action: Action
    case: int
    reason: str
    stamp_s: float
    track_id: int | None = None
    conflict_cells: tuple[int, ...] = ()
    intersection_cells: tuple[int, ...] = ()
    intersection_xy: tuple[XY, ...] = ()
    l_rc_m: float | None = None
    t_rc_s: float | None = None              # rover's time to the conflict (C or the meeting)
    t_obstacle_s: float | None = None        # obstacle's time to C / C2
    l_doc_m: float | None = None
    c_doc_m: float | None = None
    wait_s: float = 0.0
    until_s: float | None = None
    detour_xy: tuple[XY, ...] = ()
    rejoin_index: int | None = None
    subgoal_xy: XY | None = None
    detour_time_s: float | None = None
    retreat_xy: tuple[XY, ...] = ()          # RETREAT: the trail to back along, rover first
    test: str = ""                           # "instant", "window", "(a)", "(b)", "(c)", "same-direction", ...
    others: tuple[tuple, ...] = field(default=(), compare=False)  # (track_id, action, case, reason) of the rest
    rule: str = ""                           # the named rule by which this less restrictive action won
    overruled: str = ""                      # ...and the reason of the decision it overruled

    @property
    def text(self) -> str:
        """The decision as a person reads it: its reason, and the rule that let it win."""
        if not self.rule:
            return self.reason
        return f"{self.reason} [{self.rule}, over: {self.overruled}]"

    @property
    def conflict_time_s(self) -> float:
        return self.t_rc_s if self.t_rc_s is not None else math.inf

    def as_dict(self) -> dict:
        def r(v):
            if v is None:
                return None
            return round(float(v), 4) if math.isfinite(v) else None
        return {
            "stamp_s": r(self.stamp_s), "action": self.action.value, "case": self.case,
            "track_id": self.track_id, "reason": self.reason, "test": self.test,
            "conflict_cells": list(self.conflict_cells), "intersection_cells": list(self.intersection_cells),
            "intersection_xy": [[r(v) for v in p] for p in self.intersection_xy],
            "l_rc_m": r(self.l_rc_m), "t_rc_s": r(self.t_rc_s), "t_obstacle_s": r(self.t_obstacle_s),
            "l_doc_m": r(self.l_doc_m), "c_doc_m": r(self.c_doc_m), "wait_s": r(self.wait_s),
            "until_s": r(self.until_s), "detour_xy": [[r(v) for v in p] for p in self.detour_xy],
            "rejoin_index": self.rejoin_index,
            "subgoal_xy": None if self.subgoal_xy is None else [r(v) for v in self.subgoal_xy],
            "detour_time_s": r(self.detour_time_s),
            "retreat_xy": [[r(v) for v in p] for p in self.retreat_xy],
            "others": [{"track_id": o[0], "action": o[1], "case": o[2], "reason": o[3]} for o in self.others],
            "rule": self.rule, "overruled": self.overruled,
        }


def eq5_wait_s(rover_diameter_m: float, v_r: float, do_m: float, obstacle_speed_m_s: float) -> float:
    """Eq 5: the rover waits ``T_RW = max(Dr / V_R, Do / V_DO)`` s (a standing obstacle:
    Dr / V_R)."""
    return max(rover_diameter_m / v_r, do_m / obstacle_speed_m_s if obstacle_speed_m_s > 0 else 0.0)


def _worst_hypothesis(decisions: Sequence[Decision]) -> Decision:
    """One track's decision over its motion hypotheses: the most restrictive, and among
    equals the one predicting it closest (a CONTINUE that foresees a conflict over one
    that sees none)."""
    return min(decisions, key=lambda d: (-d.action.severity, d.conflict_time_s,
                                         d.c_doc_m if d.c_doc_m is not None else math.inf))


#: The named rules by which the executive lets a less restrictive action win over a
#: clearance STOP (each has its own test; :func:`overrule` records which one applied).
BACK_OUT_OF_BAND = "back_out_of_band"    # a track closing in on a rover standing in its band: back out
DRIVE_OUT_OF_BAND = "drive_out_of_band"  # ...or drive on, when the joint test says that beats standing


def overrule(winner: Decision, over: Decision, rule: str) -> Decision:
    """``winner`` in place of ``over`` by the named ``rule``; both reasons are kept as they are."""
    return replace(winner, rule=rule, overruled=over.reason)


def most_restrictive(decisions: Sequence[Decision]) -> Decision:
    """STOP > RETREAT > DETOUR > WAIT > CONTINUE; ties to the earliest predicted conflict,
    then to the first given: :func:`iaco_onboard.safety.arbitrate` over the decisions."""
    if not decisions:
        raise ValueError("no decisions")
    return arbitrate(ActionRequest(d.action, "executive", d.reason, d.conflict_time_s, payload=d)
                     for d in decisions).payload


class CollisionExecutive:
    """Stateful wrapper (the WAIT hold) around the per-track tests.

    ``detour_planner(grid, start_cell, goal_cell) -> PlanResult`` plans Case 3 detours;
    None disables detours (frontal conflicts then WAIT)."""

    def __init__(self, params: ExecutiveParams | None = None, detour_planner: DetourPlanner | None = None):
        self.params = params or ExecutiveParams()
        self.params.validate()
        self.detour_planner = detour_planner
        #: optional roomier grid tried first for detours (e.g. the static map inflated by
        #: Dr/2 + a margin, so a detour avoids corridors the body only just fits)
        self.detour_base_grid: OccupancyGrid | None = None
        #: optional: that roomy grid on finer cells (same origin and extent), used for
        #: detours in its place (see :meth:`OccupancyGrid.subdivided`)
        self.detour_fine_grid: OccupancyGrid | None = None
        #: the static map itself (not inflated): shortcuts of a detour on the fine grid keep
        #: ``detour_body_clearance_m`` off it, and the blocking reach (clearance +
        #: ``detour_margin_m``) off the obstacle and its route
        self.static_grid: OccupancyGrid | None = None
        self._hold: Decision | None = None
        self._path_cells = _PathCellCache()
        self.detour_plans = 0      # times a detour was planned (adopted or not): for benchmarks
        #: (blocked grid, start, sub-goal) -> PlanResult: while the rover waits (a WAIT hold
        #: overrules the detour each scan is re-planning) the blocked grid rarely changes,
        #: and one IACO run costs tens of ms; the key is exact (and names the planner), so a
        #: hit returns what the planner returned for the same question (a hit draws nothing
        #: from the planner's generator: runs stay deterministic, not draw-for-draw the same)
        self._detour_cache: collections.OrderedDict = collections.OrderedDict()
        #: swept route segments of the track's hypotheses being evaluated (see :meth:`step`)
        self._sibling_routes: list[tuple[XY, XY]] = []
        #: this scan's :func:`drive_path` results, by (id of the path, v0, V_R)
        self._drives: dict[tuple[int, float, float], tuple[Polyline, Drive]] = {}

    def _drive(self, poly: Polyline, v0_m_s: float, v_r: float) -> Drive:
        """:func:`drive_path`, computed once per path and start speed in a scan."""
        key = (id(poly), float(v0_m_s), float(v_r))
        hit = self._drives.get(key)
        if hit is None or hit[0] is not poly:
            hit = (poly, drive_path(poly, v0_m_s, v_r, self.params))
            self._drives[key] = hit
        return hit[1]

    def reset(self) -> None:
        self._hold = None

    @property
    def holding(self) -> Decision | None:
        return self._hold

    def step(self, now_s: float, rover_x_m: float, rover_y_m: float, path_xy, grid: OccupancyGrid,
             tracks: Sequence[Track], rover_speed_m_s: float | None = None, trail_xy=None,
             measured_speed_m_s: float | None = None) -> Decision:
        """Decide for this scan.  ``path_xy``: (n, 2) remaining waypoints ahead of the rover
        (map frame, m), ``grid``: the planning grid (static map inflated by the rover
        radius), ``tracks``: the tracker's output (unconfirmed ones are ignored),
        ``rover_speed_m_s``: V_R, the speed the rover will drive at (default the params'
        cruise speed; never the measured speed, which is 0 while waiting),
        ``trail_xy``: (m, 2) the path already driven, the rover's position first and then
        older ones (None: no retreat possible), ``measured_speed_m_s``: the rover's
        current forward speed (None: unknown; the joint tests then assume the worst of
        cruising and setting off from standstill)."""
        p = self.params
        v_r = p.rover_speed_m_s if rover_speed_m_s is None else float(rover_speed_m_s)
        if not (v_r > 0 and math.isfinite(v_r)):
            raise ValueError(f"rover speed must be > 0, got {rover_speed_m_s}")
        self._drives.clear()
        rover = (float(rover_x_m), float(rover_y_m))
        pts = np.asarray(path_xy, dtype=float).reshape(-1, 2)
        poly = Polyline(np.vstack([np.asarray(rover)[None, :], pts]))
        confirmed = [t for t in tracks if t.confirmed]
        rs = self._path_cells.cells(grid, poly)
        evals = []
        for t in confirmed:
            hyps = track_hypotheses(t, p, rover)
            # a detour planned for one hypothesis keeps off the routes of the others too (a
            # route seen short, while the track coasts, put a sub-goal 0.35 m from the real end)
            self._sibling_routes = [motion_from_track(h, p).swept_segment() for h in hyps
                                    if h.route is not None] if len(hyps) > 1 else []
            evals.append(_worst_hypothesis([self._evaluate(now_s, rover, poly, rs, pts, grid, h, v_r) for h in hyps]))
        self._sibling_routes = []
        retreat = None
        if p.joint_test and p.window_test and confirmed:
            trail = None
            if trail_xy is not None:
                tp = np.asarray(trail_xy, dtype=float).reshape(-1, 2)
                if len(tp) >= 2:
                    trail = Polyline(np.vstack([np.asarray(rover)[None, :], tp]))
            joint, retreat = self._joint(now_s, rover, poly, grid, confirmed, v_r, trail, measured_speed_m_s)
        else:
            joint = None
        if evals:
            best = most_restrictive(evals)
            if joint is not None:
                if joint.l_rc_m == 0.0 and joint.action in (Action.CONTINUE, Action.RETREAT):
                    # inside a band the joint test decides between going on and backing out:
                    # no per-track WAIT keeps the rover standing in it
                    kept = [d for d in evals if d.action is not Action.WAIT]
                    best = most_restrictive(kept + [joint]) if kept else joint
                    if best.action is Action.CONTINUE:
                        # the paper's quantities when nothing was overruled, else the joint reason
                        best = most_restrictive(kept) if len(kept) == len(evals) else joint
                elif joint.action.severity > best.action.severity:
                    # elsewhere the per-track tests (the paper's quantities) win ties
                    best = joint
                evals.append(joint)
            if best.action is Action.STOP and best.test == "clearance":
                tr = next((t for t in confirmed if t.id == best.track_id), None)
                closing = tr is not None and (rover[0] - tr.x_m) * tr.vx_m_s + (rover[1] - tr.y_m) * tr.vy_m_s > 0
                if closing and retreat is not None:
                    # it is closing in on a rover standing in a band: back out instead of stopping
                    best = overrule(retreat, best, BACK_OUT_OF_BAND)
                elif (closing and joint is not None and joint.l_rc_m == 0.0 and joint.action is Action.CONTINUE
                      and tr.id in {h.track_id for h in self._hazards(confirmed, rover)}):
                    # ...or drive on when the joint test (this track among its hazards) says that
                    # beats standing: a stop in the band lets it run into the rover
                    best = overrule(joint, best, DRIVE_OUT_OF_BAND)
            others = tuple((d.track_id, d.action.value, d.case, d.reason) for d in evals if d is not best)
            best = replace(best, others=others)
        else:
            best = Decision(Action.CONTINUE, 0, "no confirmed track", now_s)
        # the WAIT hold: only a STOP or a RETREAT overrides it; at its end the situation is re-checked
        if self._hold is not None:
            until = self._hold.until_s if self._hold.until_s is not None else now_s
            if now_s < until and best.action not in (Action.STOP, Action.RETREAT):
                return replace(self._hold, stamp_s=now_s, wait_s=until - now_s)
            self._hold = None
        if best.action is Action.WAIT:
            best = replace(best, until_s=now_s + best.wait_s)
            self._hold = best
        return best

    # ------------------------------------------------------------ joint tests
    def _hazards(self, tracks: Sequence[Track], rover: XY | None = None) -> list[Hazard]:
        """The confirmed moving tracks old enough to predict, one hazard per motion hypothesis."""
        p = self.params
        out = []
        for t in (h for tr in tracks for h in track_hypotheses(tr, p, rover)):
            if t.last_seen_s - t.first_seen_s < p.min_track_age_s:
                continue
            m = motion_from_track(t, p)
            if m.kind == "stationary":
                continue
            do = max(float(t.diameter_m), p.min_obstacle_diameter_m)
            clr = 0.5 * (p.rover_diameter_m + do)
            t_rw = eq5_wait_s(p.rover_diameter_m, p.rover_speed_m_s, do, m.speed_m_s)
            out.append(Hazard(t.id, m, clr, clr + p.wait_margin_m, t_rw))
        return out

    def _joint(self, now, rover, poly: Polyline, grid, tracks, v_r, trail: Polyline | None,
               v_meas: float | None) -> tuple[Decision | None, Decision | None]:
        """The joint passage test and the retreat decision (module docstring).  Returns
        (the joint decision or None when no band lies ahead, a RETREAT that is clear or
        at least better than standing, or None)."""
        p = self.params
        hazards = self._hazards(tracks, rover)
        stretch = joint_stretch(poly, hazards) if hazards else None
        if stretch is None:
            return None, None
        s_in, s_out = stretch
        a = p.start_accel_m_s2
        if v_meas is None or not math.isfinite(v_meas):
            lag_now, v_now = 0.0, v_r
        else:
            v_now = min(max(float(v_meas), 0.0), v_r)
            lag_now = (v_r - v_now) ** 2 / (2.0 * a * v_r)
        at = self._cell_label(grid, grid.xy_to_cell(*rover))
        by_id = {h.track_id: h for h in hazards}
        ids = ", ".join(str(h.track_id) for h in hazards)
        c_cell = grid.xy_to_cell(*poly.point_at(s_in)[0])
        common = dict(stamp_s=now, conflict_cells=(grid.cell_number(c_cell),) if grid.in_bounds(c_cell) else (),
                      l_rc_m=s_in, t_rc_s=s_in / v_r)
        if s_in > 0.0:
            # from the speed now, and from standstill (a wait may come first)
            drives = (self._drive(poly, v_now, v_r), self._drive(poly, 0.0, v_r))
            res = [joint_passage(poly, hazards, s_in, s_out, dr, p.sim_step_s) for dr in drives]
            worst, who = min(res, key=lambda r: r[0])
            # entering wants entry_hysteresis_m more margin than going on inside does: a
            # prediction that shifts by a few cm once in the band must not turn into a back-out
            if worst > p.passage_margin_m + p.entry_hysteresis_m:
                return Decision(Action.CONTINUE, 2, f"joint passage test over tracks {ids}: the {s_out - s_in:.2f} m "
                                f"through their bands is clear (margin {worst:.2f} m): continue", track_id=who,
                                test="joint", c_doc_m=worst, **common), None
            d_act = p.stop_distance_m(v_now) + v_r * p.sim_step_s
            what = (f"joint passage test over tracks {ids}: track {who} comes within {worst + by_id[who].clearance_m:.2f} m "
                    f"of the rover on the {s_out - s_in:.2f} m through the bands")
            if s_in > d_act:
                return Decision(Action.CONTINUE, 2, f"{what}: continue, re-checked every scan ({s_in:.2f} m to the "
                                "first band)", track_id=who, test="joint", c_doc_m=worst, **common), None
            t_rw = by_id[who].t_rw_s
            return Decision(Action.WAIT, 2, f"{what}: wait {t_rw:.1f} s at {at}, {s_in:.2f} m before the first band",
                            track_id=who, test="joint", c_doc_m=worst, wait_s=t_rw, **common), None
        # inside a band: on if that clears it, else back out, never stand in it
        # (an unknown speed: the worse of cruising and setting off from standstill)
        drives = ((self._drive(poly, v_now, v_r), self._drive(poly, 0.0, v_r)) if v_meas is None
                  else (self._drive(poly, v_now, v_r),))
        fwd, fwho = min((joint_passage(poly, hazards, 0.0, s_out, dr, p.sim_step_s) for dr in drives),
                        key=lambda r: r[0])
        nearly_standing = v_now <= 0.3 * v_r
        going_on = Decision(Action.CONTINUE, 2, f"inside the bands of tracks {ids}: going on clears them in "
                            f"{s_out:.2f} m (margin {fwd:.2f} m): continue (never stop in a band)", track_id=fwho,
                            test="joint", c_doc_m=fwd, **common)
        # a rover (nearly) standing in a band sets off into it as if entering it (it stopped at
        # the band's edge, a few cm in): with entry_hysteresis_m more, unless standing is no
        # better (a margin of a few tenths is within a route end's error)
        if fwd > p.passage_margin_m + (p.entry_hysteresis_m if nearly_standing else 0.0):
            return going_on, None
        lag_back = p.reaction_time_s + v_now / p.stop_decel_m_s2 + p.retreat_speed_m_s / (2.0 * a)
        horizon = max(3.0, lag_now + s_out / v_r)
        stay, swho = standing_margin(rover, hazards, horizon, p.sim_step_s)
        if p.stand_horizon_s > 0 and nearly_standing:
            # (nearly) standing where no track comes within its clearance for a while (e.g. just
            # inside a band's edge): wait there, re-checked every scan, rather than back out and
            # come forward again (the back-out / wait cycle at the band edge)
            calm, cwho = standing_margin(rover, hazards, max(horizon, p.stand_horizon_s), p.sim_step_s)
            if calm > p.passage_margin_m:
                cwho = cwho if cwho in by_id else fwho
                t_rw = by_id[cwho].t_rw_s if cwho in by_id else p.rover_diameter_m / v_r
                return Decision(Action.WAIT, 2, f"inside the bands of tracks {ids}: track {fwho} would meet the rover "
                                f"going on (margin {fwd:.2f} m) but standing stays clear for "
                                f"{max(horizon, p.stand_horizon_s):.1f} s (margin {calm:.2f} m): wait {t_rw:.1f} s "
                                f"at {at}", track_id=cwho, test="stand", c_doc_m=calm, wait_s=t_rw, **common), None
        if fwd > p.passage_margin_m:
            return going_on, None
        ret = plan_retreat(trail, hazards, p, lag_back)
        retreat = retreat_better = None
        if ret is not None:
            wps, rmargin, rwho = ret
            back = float(sum(math.dist(wps[i], wps[i + 1]) for i in range(len(wps) - 1)))
            rwho = rwho if rwho is not None else fwho
            t_rw = by_id[rwho].t_rw_s if rwho in by_id else p.rover_diameter_m / v_r
            retreat = Decision(Action.RETREAT, 2, f"inside the bands of tracks {ids}: track {fwho} would meet the rover "
                               f"going on (margin {fwd:.2f} m): back out {back:.2f} m along the trail from {at} "
                               f"(margin {rmargin:.2f} m)", track_id=rwho, test="retreat", c_doc_m=rmargin,
                               retreat_xy=wps, wait_s=t_rw, **common)
            if rmargin > p.passage_margin_m:
                return retreat, retreat
            if rmargin > stay + 0.1:
                retreat_better = retreat
        # no clear way out: the least bad of going on, backing out and standing
        # (moving must beat standing by least_bad_move_penalty_m: a near tie is no reason to drive into it)
        k = p.least_bad_move_penalty_m
        options = [(fwd - k, "forward"), (stay, "stay")] + ([(ret[1] - k, "retreat")] if ret is not None else [])
        m, how = max(options)
        if how == "retreat":
            retreat = replace(retreat, reason=retreat.reason + ", the least bad way out")
            return retreat, retreat
        if how == "forward":
            return Decision(Action.CONTINUE, 2, f"inside the bands of tracks {ids}: no clear way out, going on is the "
                            f"least bad (margin {fwd:.2f} m, standing {stay:.2f} m"
                            f"{'' if ret is None else f', backing out {ret[1]:.2f} m'}): continue", track_id=fwho,
                            test="joint", c_doc_m=fwd, **common), retreat_better
        t_rw = by_id[swho].t_rw_s if swho in by_id else p.rover_diameter_m / v_r
        return Decision(Action.WAIT, 2, f"inside the bands of tracks {ids}: no clear way out, standing is the least "
                        f"bad (margin {stay:.2f} m, going on {fwd:.2f} m"
                        f"{'' if ret is None else f', backing out {ret[1]:.2f} m'}): wait {t_rw:.1f} s at {at}",
                        track_id=swho, test="joint", c_doc_m=stay, wait_s=t_rw, **common), retreat_better

    # ---------------------------------------------------------------- per track
    def _evaluate(self, now, rover, poly, rs, pts, grid, track: Track, v_r: float) -> Decision:
        p = self.params
        do = max(float(track.diameter_m), p.min_obstacle_diameter_m)
        clr = 0.5 * (p.rover_diameter_m + do)
        rover_cell = grid.xy_to_cell(*rover)
        at = self._cell_label(grid, rover_cell)
        # already too close, ahead of us: STOP (re-evaluated every scan)
        off = np.array([track.x_m - rover[0], track.y_m - rover[1]])
        d_now = float(np.hypot(*off))
        tan0 = poly.tangent_at(0.0)[0]
        if d_now <= clr and float(np.dot(off, tan0)) > 0:
            return Decision(Action.STOP, 0, f"track {track.id} is {d_now:.2f} m ahead, inside the {clr:.2f} m "
                            f"clearance: stop at {at}", now, track.id, t_rc_s=0.0, test="clearance")
        if track.last_seen_s - track.first_seen_s < p.min_track_age_s:
            return Decision(Action.CONTINUE, 0, f"track {track.id} is too new to predict: continue, re-checked "
                            "every scan", now, track.id, test="young")
        motion = motion_from_track(track, p)
        if motion.kind == "stationary" and track.last_seen_s - track.first_seen_s < p.min_stationary_age_s:
            return Decision(Action.CONTINUE, 0, f"track {track.id} looks stationary but is too new to tell: continue, "
                            "re-checked every scan", now, track.id, test="young")
        if motion.kind == "stationary":
            return self._stationary(now, rover, poly, rs, pts, grid, track, motion, clr, v_r, at)
        inters = find_intersections(grid, poly, motion.a, motion.b, p, rs)
        if not inters:
            return Decision(Action.CONTINUE, 1, f"no intersection with track {track.id}'s {motion.kind} route: continue",
                            now, track.id, test="none")
        case = 3 if any(i.kind == "along" for i in inters) else 2
        ds = []
        for it in inters:
            if it.kind == "crossing":
                ds.append(self._side(now, poly, grid, track, motion, it, do, clr, v_r, at))
            else:
                ds.append(self._frontal(now, rover, poly, rs, pts, grid, track, motion, it, do, clr, v_r, at))
        best = most_restrictive(ds)
        return best if best.action is not Action.CONTINUE else replace(best, case=case)

    @staticmethod
    def _cell_label(grid: OccupancyGrid, cell: Cell) -> str:
        return f"cell {grid.cell_number(cell)}" if grid.in_bounds(cell) else f"cell {cell}"

    def _side(self, now, poly, grid, track, motion: ObstacleMotion, it: Intersection, do, clr, v_r, at) -> Decision:
        """Case 2: Eqs 2–4 at T_RC, the window and passage tests, Eq 5 wait before the band."""
        p = self.params
        c = np.asarray(it.c_xy[0])
        c_cell = grid.xy_to_cell(*c)
        c_num = (grid.cell_number(c_cell),) if grid.in_bounds(c_cell) else ()
        l_rc = it.s_start_m                              # path length to C
        t_rc = l_rc / v_r                                # Eq 2
        l_doc = motion.speed_m_s * t_rc                  # Eq 3
        pos = motion.positions(t_rc)[0]                  # Eq 4 folding inside positions()
        c_doc = float(np.hypot(*(pos - c)))
        t_obs = motion.time_to_u(it.u_start_m)
        hit, test = c_doc <= clr, "instant"
        if not hit and p.window_test:
            w = clr / v_r
            n = max(3, int(math.ceil(2 * w / p.sim_step_s)) + 1)
            ts = np.linspace(max(0.0, t_rc - w), t_rc + w, n)
            dmin = float(np.min(np.hypot(*(motion.positions(ts) - c[None, :]).T)))
            if dmin <= clr:
                hit, test = True, "window"
        band = clr + p.wait_margin_m
        s_in, s_out = band_interval(poly, motion.a, motion.b, band, l_rc)
        pass_hit = p.window_test and any(passage_min_distance(poly, motion, s_in, s_out, self._drive(poly, v0, v_r),
                                                              p.sim_step_s) <= clr + p.passage_margin_m
                                         for v0 in (v_r, 0.0))   # on at V_R, or from standstill
        inside = p.window_test and s_in <= 0.0
        if inside:
            # in the band a stop is the worst place to be: only the passage itself counts
            # (with the joint test on, it decides: on, or back out of the band)
            hit, test = pass_hit, "passage"
        elif not hit and p.window_test and pass_hit:
            hit, test = True, "passage"
        cells = tuple(grid.cell_number(x) for x in it.cells if grid.in_bounds(x))
        common = dict(stamp_s=now, track_id=track.id, conflict_cells=c_num, intersection_cells=cells,
                      intersection_xy=(tuple(map(float, c)),), l_rc_m=l_rc, t_rc_s=t_rc,
                      t_obstacle_s=t_obs if math.isfinite(t_obs) else None, l_doc_m=l_doc, c_doc_m=c_doc, test=test)
        cname = f"cell {c_num[0]}" if c_num else "C"
        if not hit:
            if inside:
                return Decision(Action.CONTINUE, 2, f"inside track {track.id}'s {band:.2f} m band at {cname}: "
                                "the passage clears it, continue (never stop in the band)", **common)
            return Decision(Action.CONTINUE, 2, f"no side collision with track {track.id} at {cname}: C_DOC "
                            f"{c_doc:.2f} m > {clr:.2f} m: continue", **common)
        # act while the rover can still stop outside the band (clearance + margin from the route)
        d_act = p.stop_distance_m(v_r) + v_r * p.sim_step_s
        if s_in > d_act and t_rc > p.side_act_within_s:
            return Decision(Action.CONTINUE, 2, f"side collision with track {track.id} predicted at {cname} in "
                            f"{t_rc:.1f} s ({test} test): continue, re-checked every scan "
                            f"({s_in:.2f} m to the {band:.2f} m band)", **common)
        t_rw = eq5_wait_s(p.rover_diameter_m, v_r, do, motion.speed_m_s)
        where = f"{s_in:.2f} m before the route's {band:.2f} m band" if s_in > 0 else "inside the route's band"
        return Decision(Action.WAIT, 2, f"side collision with track {track.id} at {cname} ({test} test, C_DOC "
                        f"{c_doc:.2f} m, clearance {clr:.2f} m): wait {t_rw:.1f} s at {at}, {where}",
                        wait_s=t_rw, **common)

    def _frontal(self, now, rover, poly, rs, pts, grid, track, motion: ObstacleMotion, it: Intersection,
                 do, clr, v_r, at) -> Decision:
        """Case 3: sample both motions over the rover's passage of C1..C2, tests (a)–(c)."""
        p = self.params
        s1, s2 = it.s_start_m, it.s_end_m
        t_in = max(0.0, (s1 - clr) / v_r)
        t_out = (s2 + clr) / v_r
        ts = np.arange(t_in, t_out + p.sim_step_s, p.sim_step_s)
        rov = poly.point_at(v_r * ts)
        obs = motion.positions(ts)
        d = np.hypot(*(rov - obs).T)
        c1_cell, c2_cell = grid.xy_to_cell(*it.c_xy[0]), grid.xy_to_cell(*it.c_xy[1])
        nums = tuple(grid.cell_number(x) for x in (c1_cell, c2_cell) if grid.in_bounds(x))
        cells = tuple(grid.cell_number(x) for x in it.cells if grid.in_bounds(x))
        t2 = s2 / v_r
        c2 = np.asarray(it.c_xy[1])
        t_obs_c2 = motion.time_to_u(it.u_end_m)
        common = dict(stamp_s=now, track_id=track.id, conflict_cells=nums, intersection_cells=cells,
                      intersection_xy=it.c_xy, l_rc_m=s1,
                      t_obstacle_s=t_obs_c2 if math.isfinite(t_obs_c2) else None)
        span = f"cells {nums[0]}..{nums[-1]}" if nums else "C1..C2"
        hits = np.nonzero(d <= clr)[0]
        if len(hits) == 0:
            tt = np.arange(0.0, t2 + p.sim_step_s, p.sim_step_s)
            clear_of_c2 = bool(np.all(np.hypot(*(motion.positions(tt) - c2[None, :]).T) > clr))
            test = "(a)" if clear_of_c2 else "(b)"
            why = ("the rover passes C2 before the obstacle reaches it" if clear_of_c2
                   else "the obstacle has left past C2 before the rover gets there")
            if test == "(b)":
                learn = self._follow_unlearned(poly, track, motion, do, s1, clr, v_r, span, at, common)
                if learn is not None:
                    return learn
            return Decision(Action.CONTINUE, 3, f"no frontal collision with track {track.id} on {span}: {test} {why}: continue",
                            t_rc_s=t2, c_doc_m=float(d.min()) if len(d) else None, test=test, **common)
        k = int(hits[0])
        t_meet = float(ts[k])
        s_meet = v_r * t_meet
        rel = float(np.dot(poly.tangent_at(s_meet)[0], motion.velocities(t_meet)[0]))
        common.update(t_rc_s=t_meet, c_doc_m=float(d[k]), l_doc_m=motion.speed_m_s * t_meet)
        t_rw = eq5_wait_s(p.rover_diameter_m, v_r, do, motion.speed_m_s)
        if rel >= 0:  # beyond the paper: it moves our way ahead of us — follow by waiting
            learn = self._follow_unlearned(poly, track, motion, do, s1, clr, v_r, span, at, common)
            if learn is not None:
                return learn
            if t_meet > p.side_act_within_s:
                return Decision(Action.CONTINUE, 3, f"track {track.id} ahead on {span} moving the same way, closing in "
                                f"{t_meet:.1f} s: continue, re-checked every scan", test="same-direction", **common)
            return Decision(Action.WAIT, 3, f"track {track.id} ahead on {span} moving the same way: wait "
                            f"{t_rw:.1f} s at {at} to keep the clearance", wait_s=t_rw, test="same-direction", **common)
        if t_meet > p.detour_act_within_s:
            return Decision(Action.CONTINUE, 3, f"frontal collision with track {track.id} predicted on {span} in "
                            f"{t_meet:.1f} s: continue, re-checked every scan", test="(c)", **common)
        if (len(track.turning_points) < 2 and t_meet > p.side_act_within_s
                and track.last_seen_s - track.first_seen_s < p.detour_learn_s):
            # beyond the paper: a detour around a route seen to turn at one end only would
            # rejoin the path where the unseen rest of the route may lie: wait (the rover
            # is still far from the meeting) until both ends are seen, or detour_learn_s
            return Decision(Action.WAIT, 3, f"frontal collision with track {track.id} on {span} in {t_meet:.1f} s: "
                            f"its route is not seen end to end yet: wait {t_rw:.1f} s at {at} before planning a "
                            "detour", wait_s=t_rw, test="(c)", **common)
        return self._detour_or_wait(now, rover, poly, rs, pts, grid, track, motion, s2, clr, t_rw, at,
                                    f"frontal collision with track {track.id} on {span} in {t_meet:.1f} s",
                                    3, "(c)", common, block_cells=it.cells)

    def _follow_unlearned(self, poly, track, motion, do, s1, clr, v_r, span, at, common) -> Decision | None:
        """Beyond the paper: a track ahead on the path moving the same way (Case 3 (b), or
        closing in from behind it) whose route has not been seen to turn at both ends may
        turn back at any moment, and then meets a rover following it along its route
        head-on, too close to back out of the band (an obstacle turning at a route end
        just ahead of the rover).  Unless ``follow_unlearned_route``, the
        rover does not enter the band (clearance + ``wait_margin_m``) of the line it has
        come along (behind it, up to ``unlearned_route_behind_m``) until both ends are seen or the
        track is ``detour_learn_s`` old: a WAIT once within stopping distance of the band,
        as a head-on detour waits to learn the route.  None when that does not apply
        (learned, old, or the rover in that band already)."""
        p = self.params
        if (p.follow_unlearned_route or len(track.turning_points) >= 2
                or track.last_seen_s - track.first_seen_s >= p.detour_learn_s or motion.speed_m_s <= 0):
            return None
        here = np.asarray(motion.positions(0.0)[0])
        u = np.asarray(motion.velocities(0.0)[0]) / motion.speed_m_s
        behind = here - p.unlearned_route_behind_m * u
        ss = np.arange(0.0, min(max(s1, 0.0), poly.total) + 0.05, 0.05)
        inside = point_segment_distance(poly.point_at(ss), tuple(behind), tuple(here)) < clr + p.wait_margin_m
        if not np.any(inside) or inside[0]:
            return None
        s_band = float(ss[int(np.argmax(inside))])
        t_rw = eq5_wait_s(p.rover_diameter_m, v_r, do, motion.speed_m_s)
        d_act = p.stop_distance_m(v_r) + v_r * p.sim_step_s
        if s_band > d_act:
            return Decision(Action.CONTINUE, 3, f"track {track.id} ahead on {span} moving the same way, its route not "
                            f"seen end to end: continue, re-checked every scan ({s_band:.2f} m to the band of "
                            "its line)", test="follow", **common)
        return Decision(Action.WAIT, 3, f"track {track.id} ahead on {span} moving the same way: its route is not seen "
                        f"end to end yet (it may turn back on the path): wait {t_rw:.1f} s at {at}, {s_band:.2f} m "
                        "before the band of its line", wait_s=t_rw, test="follow", **common)

    def _stationary(self, now, rover, poly, rs, pts, grid, track, motion, clr, v_r, at) -> Decision:
        """Beyond the paper: a parked obstacle near the path is a new static obstacle."""
        p = self.params
        s, dist = poly.project(motion.a)
        if dist > clr:
            return Decision(Action.CONTINUE, 1, f"stationary track {track.id} is {dist:.2f} m from the path: continue",
                            now, track.id, test="stationary")
        t = s / v_r
        cell = grid.xy_to_cell(*motion.a)
        nums = (grid.cell_number(cell),) if grid.in_bounds(cell) else ()
        common = dict(stamp_s=now, track_id=track.id, conflict_cells=nums, intersection_cells=nums,
                      intersection_xy=(motion.a,), l_rc_m=s, t_rc_s=t, c_doc_m=dist)
        if t > p.detour_act_within_s:
            return Decision(Action.CONTINUE, 0, f"stationary track {track.id} on the path in {t:.1f} s: continue, "
                            "re-checked every scan", test="stationary", **common)
        t_rw = p.rover_diameter_m / v_r
        return self._detour_or_wait(now, rover, poly, rs, pts, grid, track, motion, s, clr, t_rw, at,
                                    f"stationary track {track.id} blocks the path {dist:.2f} m from it", 0,
                                    "stationary", common)

    # ------------------------------------------------------------------ detour
    def _detour_or_wait(self, now, rover, poly, rs, pts, grid: OccupancyGrid, track, motion: ObstacleMotion,
                        s_end, clr, t_rw, at, what, case, test, common, block_cells=()) -> Decision:
        plan, why = self._plan_detour(rover, poly, rs, pts, grid, motion, s_end, clr, block_cells)
        if plan is None:
            return Decision(Action.WAIT, case, f"{what}: no detour ({why}): wait {t_rw:.1f} s at {at}",
                            wait_s=t_rw, test=test, **common)
        detour_xy, rejoin, sub, dt = plan
        return Decision(Action.DETOUR, case, f"{what}: detour of {len(detour_xy)} waypoints from {at}, rejoining the "
                        f"path at waypoint {rejoin}", detour_xy=detour_xy, rejoin_index=rejoin, subgoal_xy=sub,
                        detour_time_s=dt, test=test, **common)

    DETOUR_CACHE_SIZE = 32

    def _cached_detour(self, g: OccupancyGrid, start: Cell, goal: Cell) -> PlanResult:
        key = (self.detour_planner, g.shape, g.resolution_m, g.origin_xy_m, np.packbits(g.occupied).tobytes(),
               start, goal)
        hit = self._detour_cache.get(key)
        if hit is not None:
            self._detour_cache.move_to_end(key)
            return hit
        result = self.detour_planner(g, start, goal)
        self._detour_cache[key] = result
        if len(self._detour_cache) > self.DETOUR_CACHE_SIZE:
            self._detour_cache.popitem(last=False)
        return result

    def _plan_detour(self, rover, poly: Polyline, rs, pts, grid: OccupancyGrid, motion: ObstacleMotion, s_end, clr,
                     block_cells=()):
        """The conflict area blocked for the detour, inflated by the clearance: first the
        obstacle's whole swept route and its cell; when that seals the map (a corridor),
        only the stretch C1..C2 (``block_cells``), the obstacle's cell and its route within
        ``detour_obstacle_block_m`` of it.  Up to three sub-goals each: the first free
        path cell past C2 off the whole route's band, then 2 m and 4 m further on."""
        p = self.params
        if self.detour_planner is None:
            return None, "no detour planner configured"
        self.detour_plans += 1
        t0 = time.perf_counter()
        start = grid.xy_to_cell(*rover)
        if not grid.is_free(start):
            return None, f"the rover's cell {start} is not free in the static grid"
        here = np.asarray(motion.positions(0.0)[0])
        a, b = motion.swept_segment()
        swept = list(supercover_cells(grid.xy_to_cell(*a), grid.xy_to_cell(*b)))
        full = [grid.xy_to_cell(*here)] + swept
        near = [grid.xy_to_cell(*here)] + list(block_cells) + \
            [c for c in swept if math.dist(grid.cell_center_xy(c), here) <= p.detour_obstacle_block_m]
        res = sub = g2 = kept_out = None
        msgs = []
        # a roomy base first (static map inflated by Dr/2 + margin: no zero-margin corridors),
        # then the planning grid itself; the roomy base on finer cells when there is one
        # (``detour_fine_grid``: a gap narrower than a map cell between a wall and the band
        # is open there — paper_frontal's detour went 25 m round a block without it)
        roomy = self.detour_base_grid
        if self.detour_fine_grid is not None and p.detour_geometric and _same_extent(self.detour_fine_grid, grid):
            roomy = self.detour_fine_grid
        bases = [b for b in (roomy, grid) if b is not None and _same_extent(b, grid)]
        bases = bases[:1]  # never the tight grid after a roomy one: a zero-margin corridor grazes walls
        attempts = [(base, cells) for base in bases for cells in ((full, near) if block_cells else (full,))]
        reach = clr + p.detour_margin_m - 1e-9
        # the route's end farther from the rover is the less certain one (seen at long range,
        # or the sensor's range limit taken for a turn): blocked a little beyond it
        seg_a, seg_b = _far_end_extended(a, b, rover, p.detour_far_end_extend_m)
        siblings = [_far_end_extended(sa, sb, rover, p.detour_far_end_extend_m) for sa, sb in self._sibling_routes
                    if math.dist(sa, a) > 1e-6 or math.dist(sb, b) > 1e-6]
        # what the rover's centre keeps ``reach`` off, as segments (a point is one of length 0):
        # the whole route (full: its far end extended, the other hypotheses' routes too) and
        # the obstacle; or (near) the obstacle, the conflict stretch's cells and the route
        # within detour_obstacle_block_m of it
        hx = (float(here[0]), float(here[1]))
        keep_full = [(seg_a, seg_b), (hx, hx)] + siblings
        keep_near = [(hx, hx)] + [(q, q) for q in (tuple(map(float, grid.cell_center_xy(c))) for c in block_cells)]
        u_here = float(np.dot(here - np.asarray(a), np.asarray(motion._dir())))
        lo = max(0.0, u_here - p.detour_obstacle_block_m)
        hi = min(motion.length_m, u_here + p.detour_obstacle_block_m)
        if hi > lo:
            keep_near.append(tuple(tuple(map(float, np.asarray(a) + u * motion._dir())) for u in (lo, hi)))
        geometry: dict[int, tuple] = {}
        for base, cells in attempts:
            if id(base) not in geometry:
                # cell centres (map frame) of this base, their distances to the whole route
                # and the obstacle, and the path's cells on it
                centres = base.all_cells_center_xy()
                base_rs = rs if base.resolution_m == grid.resolution_m else path_cells(base, poly)
                geometry[id(base)] = (centres, _keepout_distance(centres, keep_full), base_rs)
            centres, to_route, base_rs = geometry[id(base)]
            start = base.xy_to_cell(*rover)
            # a sub-goal never lies on the route's band, even when only the obstacle's stretch
            # is blocked (near): rejoining the path inside it — e.g. at the route's end cell —
            # leaves the rover riding the band out with the obstacle coming back to that end
            on_band = (to_route < reach).reshape(base.shape)
            if p.detour_geometric:
                # the rover centre must stay clear of the obstacle's body: blocked where a cell
                # centre is closer than the clearance to the swept route segment
                # (full) or to the obstacle / the conflict stretch / the route near it (near)
                keepout = keep_full if cells is full else keep_near
                dist = to_route if cells is full else _keepout_distance(centres, keep_near)
                area = (dist < reach).reshape(base.shape)
            else:
                blocked = np.zeros(grid.shape, dtype=bool)
                for cell in cells:
                    if grid.in_bounds(cell):
                        blocked[cell] = True
                area = inflate(grid.with_occupied(blocked), clr + p.detour_margin_m).occupied
            combined = base.occupied | area
            combined[start] = False
            candidates = []
            for cell, s, core in base_rs:
                if core and s > s_end and base.in_bounds(cell) and not combined[cell] and not on_band[cell]:
                    if not candidates or s - candidates[-1][1] >= 2.0:
                        candidates.append((cell, s))
                if len(candidates) >= 3:
                    break
            if not candidates:
                msgs.append("no free path cell past the conflict area for a sub-goal")
                continue
            g = base.with_occupied(combined)
            for cand in candidates:
                r = self._cached_detour(g, start, cand[0])
                if r.ok and r.path:
                    res, sub, g2, kept_out = r, cand, g, keepout if p.detour_geometric else None
                    break
                msgs.append(f"the planner found none: {r.message or r.status.value}")
            if res is not None:
                break
        if res is None:
            return None, msgs[0] + (f" ({len(msgs)} attempts)" if len(msgs) > 1 else "")
        if p.detour_body_clearance_m > 0 and g2.resolution_m < grid.resolution_m and \
                self.static_grid is not None and kept_out is not None:
            # on fine cells the blocked neighbours of every cell lie a quarter cell away: a
            # shortcut is judged by its true distances to the static map and the blocked area
            # from the rover itself, not its cell's centre: a fine cell's centre may lie nearer
            # a wall than the rover (driving to it can graze the wall)
            xy = g2.cells_center_xy(np.asarray(res.path))
            xy[0] = rover
            taut = _shorten_clear_of(xy, self.static_grid, p.detour_body_clearance_m, kept_out, reach)[1:]
            if not len(taut):   # the sub-goal is the rover's own cell
                taut = g2.cells_center_xy(np.asarray([sub[0]]))
        elif p.detour_body_clearance_m > 0:  # a round body, not a point, must fit the shortcut
            taut = g2.cells_center_xy(np.asarray(shorten_with_clearance(g2, list(res.path), p.detour_body_clearance_m)))
        else:
            taut = g2.cells_center_xy(np.asarray(shorten(g2, list(res.path))))
        detour_xy = tuple(tuple(map(float, q)) for q in taut)
        s_sub = poly.project(g2.cell_center_xy(sub[0]))[0]
        # path_xy[i] sits at arc length cum[i + 1] of the polyline [rover] + path_xy
        rejoin = int(np.searchsorted(poly.cum[1:], s_sub + 1e-6, side="left"))
        rejoin = min(rejoin, len(pts))
        return (detour_xy, rejoin, detour_xy[-1], time.perf_counter() - t0), ""
