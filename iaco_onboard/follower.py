"""Pure-pursuit path follower for a skid-steered or an Ackermann rover (pure core: numpy + stdlib).

:meth:`PathFollower.command` maps the rover pose and a map-frame polyline to a (forward
speed m/s, yaw rate rad/s CCW) setpoint.  It is stateless apart from ``progress_m``, the
arc length (m) along the path already covered, which the caller passes back each cycle
(start at 0; restart at 0 when the path changes).

* **Progress** is the projection of the rover on the path, searched in
  ``[progress - 0.5, progress + PROGRESS_WINDOW_M]`` and never decreasing, so a zig-zag
  path whose legs pass close to each other is not short-cut.
* **Corners.**  Vertices turning by more than ``corner_angle_rad`` are driven *to*: the
  lookahead point is not allowed past them and the speed ramps down for them as for the
  goal; once within ``CORNER_TOLERANCE_M`` the corner is released (progress jumps to it).
  Gentler vertices are cut smoothly by pure pursuit (the runtime's paths come with their
  corners already rounded where the clearance allows, :meth:`~iaco_onboard.mission.PathShaper.drivable`,
  so corners driven *to* are the ones next to walls).  The defaults make every raw-cell
  step (45 or 90 degrees) a corner with a 5 cm release and turn in place beyond 0.6 rad:
  a Dr = 1 m rover in 1 m cells has no margin along walls, and cutting a 45-degree
  vertex with a 0.6 m lookahead strays ~0.12 m (a kinematic model with the sim's limits
  tracks a raw-cell zig-zag within ~3 cm with these values, ~50% slower at corners).
* **Pure pursuit.**  Lookahead point at ``progress + lookahead_m`` (clamped as above);
  heading error ``alpha`` to it; curvature ``2 sin(alpha) / L_d``; yaw rate ``v * kappa``.
  When ``|alpha| > turn_in_place_rad`` the rover turns in place (speed 0, yaw rate
  ``YAW_GAIN_PER_S * alpha``).
* **The arc keeps the body off the walls** (skid steering, given the static map's
  clearance).  The pursuit arc to the lookahead point bulges off the straight line to it by
  up to ``L_d/2 tan(|alpha|/2)``: leaving a turn in place at ``turn_in_place_rad`` that is
  ~0.1 m, enough to graze a wall corner the line passes with a few centimetres to spare.
  When the arc (sampled at ``ARC_SAMPLES`` points) would bring the rover's centre within
  ``Dr/2 + ARC_SLACK_M`` of the static map and more than ``ARC_SLACK_M`` nearer it than the
  straight line does, the rover turns in place further instead (mode ``"turn-clear"``),
  until the arc is as clear as that.  The same holds for the rover facing backwards
  (``reverse``).
* **Speed.**  ``min(max_speed, sqrt(2 max_accel d_stop), max_yaw_rate / |kappa|)``, at
  least ``min_speed_m_s`` while moving, with ``d_stop`` the path distance to the next
  corner or the goal; always within ``[0, max_speed]`` and ``|yaw rate| <= max_yaw_rate``.
* **Goal.**  ``reached`` when within ``goal_tolerance_m`` of the last point with no corner
  left: the command is then zero.  Non-finite input → a zero command (mode ``"invalid"``),
  never NaN.
* **Ackermann** (the vehicle's ``steering="ackermann"``): never a turn in place.  The curvature is
  clipped to ``1 / min_turn_radius_m`` and the speed kept at least ``min_speed_m_s``
  while turning, so the yaw rate is always ``v * kappa`` with ``|kappa| <= 1 / R``.  When
  the lookahead point is behind the rover (``|alpha| > pi / 2``: a corner tighter than
  the radius allows, or a rover facing away from its path) it backs up on the opposite
  full lock, which turns its heading towards the point, until ``|alpha| <=
  BACK_UNTIL_RAD`` and a forward arc within the radius reaches the point, then drives
  forward on the pursuit arc: a reverse / three-point manoeuvre.  Backing out of a band
  (``reverse=True``) keeps the curvature bound too: a slower reverse speed, the same arc.  Paths for such a rover are first given curvature-bounded fillets
  (:func:`iaco_onboard.grid.fillet_corners`).
* **Reverse** (``reverse=True``, for backing out of a route's band along the trail already
  driven): the same pursuit for a rover facing ``yaw + pi``, the speed negated and
  limited to the vehicle's ``max_reverse_speed_m_s`` (the yaw rate is unchanged: a rover reversing at
  -v with yaw rate w moves as one facing backwards at +v with w).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from .config import knob, require
from .vehicle import VehicleParams


#: A turn in place commands this yaw rate per radian of heading error (1/s), within the limit.
YAW_GAIN_PER_S = 2.5
#: A corner is released (progress jumps to it) once the rover is this close to it (m).
CORNER_TOLERANCE_M = 0.05
#: Progress is searched this far (m) beyond the last progress along the path.
PROGRESS_WINDOW_M = 2.0
#: The pursuit arc may come this much (m) nearer the static map than the straight line to its
#: point, and must keep the body this far off it.
ARC_SLACK_M = 0.02
#: Points (besides the rover's) at which the arc and the line are compared.
ARC_SAMPLES = 8


@dataclass(frozen=True)
class FollowerParams:
    """Follower tuning (``[follower]``); defaults suit a 1 m rover at 1 m/s on 1 m grid paths,
    10 Hz.  The speed, yaw-rate and acceleration limits are the vehicle model's
    (:class:`~iaco_onboard.vehicle.VehicleParams`, given to :class:`PathFollower`)."""

    lookahead_m: float = knob(0.4, "pure-pursuit lookahead along the path")
    min_speed_m_s: float = knob(0.1, "the slowest forward speed while driving (corners, goal)")
    turn_in_place_rad: float = knob(0.6, "a heading error beyond this turns a skid-steered rover in place")
    corner_angle_rad: float = knob(0.5, "path vertices turning more than this are driven to, not cut")
    goal_tolerance_m: float = knob(0.15, "the follower stops within this of the path's end")

    def validate(self) -> None:
        require(self.lookahead_m > 0, f"lookahead_m must be > 0, got {self.lookahead_m}")
        require(self.min_speed_m_s >= 0, f"min_speed_m_s must be >= 0, got {self.min_speed_m_s}")
        require(0 < self.turn_in_place_rad <= math.pi, "turn_in_place_rad must be in (0, pi]")
        require(self.goal_tolerance_m > 0, "goal_tolerance_m must be > 0")
        require(0 < self.corner_angle_rad <= math.pi, "corner_angle_rad must be in (0, pi]")


@dataclass(frozen=True)
class FollowerCommand:
    """A setpoint plus the follower's bookkeeping (``progress_m`` goes back in next cycle)."""

    speed_m_s: float
    yaw_rate_rad_s: float
    progress_m: float
    reached: bool
    mode: str = "track"                      # track, turn, reached, stop, invalid
    target_xy: tuple[float, float] | None = None

    def as_dict(self) -> dict:
        return {"speed_m_s": round(self.speed_m_s, 4), "yaw_rate_rad_s": round(self.yaw_rate_rad_s, 4),
                "progress_m": round(self.progress_m, 4), "reached": self.reached, "mode": self.mode,
                "target_xy": None if self.target_xy is None else [round(v, 3) for v in self.target_xy]}


def stop_command(progress_m: float = 0.0, mode: str = "stop") -> FollowerCommand:
    """Zero speed and yaw rate (while waiting, stopped, or on bad input)."""
    p = progress_m if math.isfinite(progress_m) else 0.0
    return FollowerCommand(0.0, 0.0, p, False, mode)


#: Ackermann: a manoeuvre backing towards the lookahead point ends once it is this close
#: to dead ahead (rad); it starts when the point is behind (beyond pi / 2).
BACK_UNTIL_RAD = math.pi / 3
#: ...and once the point is reachable on a forward arc within the radius, or this close to dead ahead.
BACK_DONE_RAD = 0.15
#: Ackermann: the manoeuvre backs up at most this fast (m/s).
BACK_SPEED_M_S = 0.3


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class PathFollower:
    """See the module docstring."""

    def __init__(self, params: FollowerParams | None = None, vehicle: VehicleParams | None = None,
                 static_clearance=None):
        """``vehicle``: the rover model (limits, steering, Dr), held by reference.
        ``static_clearance(points (k, 2) m) -> (k,) m``: distance of map points to the static
        map (None: the pursuit arc is not checked against it)."""
        self.static_clearance = static_clearance
        self.params = params or FollowerParams()
        self.vehicle = vehicle or VehicleParams()
        self.params.validate()
        self.vehicle.validate()
        require(self.params.min_speed_m_s <= self.vehicle.max_speed_m_s,
                "follower: min_speed_m_s must be <= the vehicle's max_speed_m_s")
        self.ackermann = self.vehicle.steering == "ackermann"
        self.max_curvature_per_m = 1.0 / self.vehicle.min_turn_radius_m if self.ackermann else math.inf
        self.backing = False                 # Ackermann: a backing-up manoeuvre is under way
        self._geometry_cache: tuple | None = None

    stop = staticmethod(stop_command)

    def command(self, x_m: float, y_m: float, yaw_rad: float, path, progress_m: float = 0.0,
                reverse: bool = False) -> FollowerCommand:
        """One setpoint for pose (x, y, yaw) on ``path`` ((n, 2) map-frame waypoints, m);
        ``reverse``: drive it backwards (see the module docstring)."""
        if reverse:
            if not math.isfinite(yaw_rad):
                return stop_command(progress_m, "invalid")
            cmd = self.command(x_m, y_m, _wrap(yaw_rad + math.pi), path, progress_m)
            if cmd.speed_m_s < 0:   # an Ackermann manoeuvre of the rover facing backwards: forward here
                return FollowerCommand(-cmd.speed_m_s, cmd.yaw_rate_rad_s, cmd.progress_m, False,
                                       "manoeuvre-reverse", cmd.target_xy)
            v = min(cmd.speed_m_s, self.vehicle.max_reverse_speed_m_s)
            mode = cmd.mode if cmd.mode in ("reached", "invalid", "stop") else cmd.mode + "-reverse"
            w = cmd.yaw_rate_rad_s
            if self.ackermann:   # slower, on the same arc: the curvature stays within the radius
                w = w * v / cmd.speed_m_s if cmd.speed_m_s > 0 else 0.0
            return FollowerCommand(-v if v > 0 else 0.0, w, cmd.progress_m, cmd.reached, mode, cmd.target_xy)
        p = self.params
        if not all(math.isfinite(v) for v in (x_m, y_m, yaw_rad, progress_m)):
            return stop_command(progress_m, "invalid")
        geometry = self._geometry(np.asarray(path, dtype=float).reshape(-1, 2))
        if geometry is None:
            return stop_command(progress_m, "invalid")
        px, py, sx, sy, ln, cum, corners = geometry
        rx, ry = float(x_m), float(y_m)
        gx, gy = px[-1], py[-1]
        if len(px) == 1:
            return self._toward(rx, ry, yaw_rad, gx, gy, math.hypot(gx - rx, gy - ry), progress_m, True)
        point = self._point_at
        total = cum[-1]
        progress = min(max(progress_m, 0.0), total)
        # progress: projection in a window, monotone
        lo, hi = progress - 0.5, progress + PROGRESS_WINDOW_M
        nxt = next((c for c in corners if c > progress + 1e-9), None)
        if nxt is not None:
            hi = min(hi, nxt)  # never project past an unreleased corner
        best_d, best_s = math.inf, progress
        for i in range(max(bisect.bisect_left(cum, lo) - 1, 0), len(ln)):   # segments overlapping [lo, hi]
            if cum[i] > hi:
                break
            t = ((rx - px[i]) * sx[i] + (ry - py[i]) * sy[i]) / (ln[i] ** 2)
            s = min(max(cum[i] + min(max(t, 0.0), 1.0) * ln[i], lo), hi)
            qx, qy = point(geometry, s)
            d = math.hypot(rx - qx, ry - qy)
            if d < best_d:
                best_d, best_s = d, s
        progress = max(progress, best_s)
        # release the next corner once close to it
        while nxt is not None:
            cx, cy = point(geometry, nxt)
            if math.hypot(rx - cx, ry - cy) <= CORNER_TOLERANCE_M:
                progress = max(progress, nxt)
                nxt = next((c for c in corners if c > progress + 1e-9), None)
            else:
                break
        stop_s = nxt if nxt is not None else total
        d_goal = math.hypot(gx - rx, gy - ry)
        if nxt is None and d_goal <= p.goal_tolerance_m:
            return FollowerCommand(0.0, 0.0, total, True, "reached", (gx, gy))
        tx, ty = point(geometry, min(progress + p.lookahead_m, stop_s))
        ex, ey = point(geometry, stop_s)
        d_stop = max(stop_s - progress, math.hypot(ex - rx, ey - ry))
        return self._toward(rx, ry, yaw_rad, tx, ty, d_stop, progress, False)

    # ---------------------------------------------------------------- helpers
    def _geometry(self, pts: np.ndarray) -> tuple | None:
        """The path without repeated points (every segment has a direction) as plain float
        lists (a pose's few dozen scalar operations are several times faster on floats than
        on numpy scalars): x, y of the points, segment x, y, their lengths (m), cumulative
        arc length (m) and the arc lengths of corners sharper than ``corner_angle_rad``.
        None when the path is empty or not finite.  The same path comes at every pose
        (50 Hz): the last one is kept."""
        key = pts.tobytes()
        if self._geometry_cache is not None and self._geometry_cache[0] == key:
            return self._geometry_cache[1]
        self.backing = False                 # a new path: a manoeuvre for the old one is over
        if len(pts) == 0 or not np.all(np.isfinite(pts)):
            out = None
        else:
            keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-9])
            pts = pts[keep]
            seg = np.diff(pts, axis=0)
            ln = np.hypot(seg[:, 0], seg[:, 1])
            cum = np.concatenate([[0.0], np.cumsum(ln)])
            corners = []
            for i in range(1, len(pts) - 1):
                a, b = seg[i - 1] / ln[i - 1], seg[i] / ln[i]
                turn = math.acos(max(-1.0, min(1.0, float(np.dot(a, b)))))
                if turn > self.params.corner_angle_rad:
                    corners.append(float(cum[i]))
            out = (pts[:, 0].tolist(), pts[:, 1].tolist(), seg[:, 0].tolist(), seg[:, 1].tolist(),
                   ln.tolist(), cum.tolist(), corners)
        self._geometry_cache = (key, out)
        return out

    @staticmethod
    def _point_at(geometry: tuple, s: float) -> tuple[float, float]:
        """The point at arc length ``s`` (m) of a path of two or more points."""
        px, py, sx, sy, ln, cum, _ = geometry
        i = min(max(bisect.bisect_right(cum, s) - 1, 0), len(ln) - 1)
        f = min(max(s - cum[i], 0.0), ln[i]) / ln[i]
        return px[i] + f * sx[i], py[i] + f * sy[i]

    def _toward(self, rx, ry, yaw, tx, ty, d_stop, progress_out, single) -> FollowerCommand:
        p, veh = self.params, self.vehicle
        dx, dy = tx - rx, ty - ry
        ld = math.hypot(dx, dy)
        tgt = (float(tx), float(ty))
        if single and ld <= p.goal_tolerance_m:
            return FollowerCommand(0.0, 0.0, progress_out, True, "reached", tgt)
        if ld < 1e-9:  # on the target point: nothing to steer at
            return FollowerCommand(0.0, 0.0, progress_out, False, "track", tgt)
        alpha = _wrap(math.atan2(dy, dx) - yaw)
        wmax = veh.max_yaw_rate_rad_s
        if self.ackermann:
            return self._toward_ackermann(alpha, ld, ld if single else d_stop, progress_out, tgt)
        turn = "turn" if abs(alpha) > p.turn_in_place_rad else \
            "turn-clear" if self.static_clearance is not None and self._arc_nearer_walls(rx, ry, yaw, alpha, ld) else ""
        if turn:
            w = max(-wmax, min(wmax, YAW_GAIN_PER_S * alpha))
            return FollowerCommand(0.0, w, progress_out, False, turn, tgt)
        kappa = 2.0 * math.sin(alpha) / ld
        if single:
            d_stop = ld
        v = min(veh.max_speed_m_s, math.sqrt(2.0 * veh.max_accel_m_s2 * max(d_stop, 0.0)))
        if abs(kappa) > 1e-9:
            v = min(v, wmax / abs(kappa))
        v = max(v, p.min_speed_m_s)
        v = min(v, veh.max_speed_m_s)
        w = max(-wmax, min(wmax, v * kappa))
        return FollowerCommand(float(v), float(w), progress_out, False, "track", tgt)

    def _arc_nearer_walls(self, rx: float, ry: float, yaw: float, alpha: float, ld: float) -> bool:
        """Whether the pursuit arc to the point at ``ld`` m and ``alpha`` rad off the heading
        brings the rover's centre within ``Dr/2 + ARC_SLACK_M`` of the static map and more
        than ``ARC_SLACK_M`` nearer it than the straight line to the point (module docstring)."""
        # every arc point lies within the sagitta of the line: a flat arc cannot be nearer
        if 0.5 * ld * math.tan(0.5 * abs(alpha)) <= ARC_SLACK_M:
            return False
        kappa = 2.0 * math.sin(alpha) / ld
        f = np.arange(1, ARC_SAMPLES + 1) / ARC_SAMPLES
        phi = 2.0 * alpha * f                         # heading change along the arc (it ends at 2 alpha)
        ax, ay = np.sin(phi) / kappa, (1.0 - np.cos(phi)) / kappa
        c, s = math.cos(yaw), math.sin(yaw)
        arc = np.column_stack([rx + c * ax - s * ay, ry + s * ax + c * ay])
        tx, ty = rx + ld * math.cos(yaw + alpha), ry + ld * math.sin(yaw + alpha)
        line = np.column_stack([rx + f * (tx - rx), ry + f * (ty - ry)])
        clr = np.asarray(self.static_clearance(np.vstack([arc, line])), dtype=float)
        arc_m, line_m = float(clr[:ARC_SAMPLES].min()), float(clr[ARC_SAMPLES:].min())
        return arc_m < min(0.5 * self.vehicle.rover_diameter_m + ARC_SLACK_M, line_m - ARC_SLACK_M)

    def _toward_ackermann(self, alpha: float, ld: float, d_stop: float, progress_out: float,
                          tgt: tuple[float, float]) -> FollowerCommand:
        """Pure pursuit within the turning radius, or the backing-up manoeuvre (module docstring)."""
        p, veh = self.params, self.vehicle
        kmax = self.max_curvature_per_m
        back_speed = min(BACK_SPEED_M_S, veh.max_reverse_speed_m_s)
        reachable = 2.0 * abs(math.sin(alpha)) / ld <= kmax     # the forward arc within the radius gets there
        if self.backing and abs(alpha) <= BACK_UNTIL_RAD and (reachable or abs(alpha) <= BACK_DONE_RAD):
            self.backing = False
        elif not self.backing and abs(alpha) > 0.5 * math.pi and back_speed > 0:
            self.backing = True
        if self.backing:
            v = -back_speed
            kappa = -math.copysign(kmax, alpha)          # opposite lock: the heading swings towards the point
            w = max(-veh.max_yaw_rate_rad_s, min(veh.max_yaw_rate_rad_s, v * kappa))
            return FollowerCommand(float(v), float(w), progress_out, False, "manoeuvre", tgt)
        kappa = max(-kmax, min(kmax, 2.0 * math.sin(alpha) / ld))
        v = min(veh.max_speed_m_s, math.sqrt(2.0 * veh.max_accel_m_s2 * max(d_stop, 0.0)))
        if abs(kappa) > 1e-9:
            v = min(v, veh.max_yaw_rate_rad_s / abs(kappa))
        v = min(max(v, p.min_speed_m_s, 1e-3), veh.max_speed_m_s)
        w = max(-veh.max_yaw_rate_rad_s, min(veh.max_yaw_rate_rad_s, v * kappa))
        return FollowerCommand(float(v), float(w), progress_out, False, "track", tgt)
