"""Last-line evasion: when the command about to be sent would let a tracked obstacle run
into the rover within a couple of seconds, send the short manoeuvre that keeps it clearest
(pure core: numpy + stdlib).

Why a layer of its own.  The collision executive (Sections 3–5 of the paper, and the joint
tests on top) chooses among motions *along the path*: go on, wait, back out along the
trail, detour.  Its choices rest on predicted routes, and the HIL campaign's remaining
contacts were all the same picture: a prediction turned out wrong at short range (a route
end guessed too far or too short, an obstacle turning back where no turn was seen) and the
rover then stood — waiting, or held by the safety layer's stop zone — where the obstacle ran
into it.  At that range the obstacle is in plain view and its velocity is measured, so a
short, local, path-free search is both possible and trustworthy (in the spirit of the
dynamic window approach, Fox, Burgard & Thrun 1997: rollouts of constant velocity commands
within the vehicle's acceleration limits).

The check, on every setpoint:

* **Obstacles.**  Each confirmed track seen within ``MAX_TRACK_AGE_S`` is predicted by its
  motion hypotheses, the executive's own
  (:func:`~iaco_onboard.collision.prediction.track_hypotheses`: a learned reciprocating route
  folds at its ends; a route-less track runs straight on at its cruise speed, and a track
  that slowed after cruising, or heads into a wall, also turns back), and, unless both
  ends of its route are turns seen, straight on at its measured velocity (a guessed end
  may be too short: :func:`~iaco_onboard.collision.prediction.run_on_hypothesis`).  All
  start at the track's scan stamp.  Its clearance is the paper's
  ``(Dr + Do) / 2`` with ``Do`` at least the vehicle config's obstacle diameter.  The
  tracker's lost routes are not evaded: their obstacle is out of view, and the executive
  keeps the rover out of their bands.
* **Rollouts.**  The rover is a unicycle: from its measured speed and yaw rate (the
  vehicle's Velocity), speed and yaw rate move toward the command at
  ``SLEW_ACCEL_M_S2`` / ``SLEW_YAW_ACCEL_RAD_S2`` (the rover model's held-command form,
  :func:`~iaco_onboard.collision.rover.command_rollout`).  The *nominal* rollout holds the
  command about to be sent; the *candidates* hold one of 5 × 5 (speed, yaw rate) pairs —
  full and half reverse, stand, half and full speed; full and half yaw rate either way,
  straight — for ``HOLD_SHORT_S``, ``HOLD_LONG_S`` or ``horizon_s``, then brake; every
  rollout runs ``TAIL_S`` past the horizon (a manoeuvre that only outruns an obstacle along
  its way for a while is not an escape).
* **Score.**  For a rollout, ``min over t of (margin(t) + DISCOUNT_M_S * t)`` plus half
  its mean margin capped at 0.3 m, with ``margin(t)`` the smallest distance of the rover's
  centre to a predicted obstacle centre minus that obstacle's clearance (negative: contact),
  over ``horizon_s + TAIL_S``, against the likely predictions and each moving track
  *sweeping* its line (anywhere within ``speed * t`` of where it is, either way: it may turn
  back at any moment, so running along its line is no escape).  The discount makes an
  imminent contact weigh more than a far one (a far prediction is less sure, and there is
  time to re-decide); the mean separates manoeuvres whose worst moment is one none of them
  can change.
* **Feasible.**  A candidate must keep the body off the static map (its centre at least
  ``Dr/2 + STATIC_MARGIN_M`` from every occupied cell, or no closer than it is now when it is
  already nearer), off scan returns that no track explains (the same rule), inside the
  map, and it must pass the safety layer (:class:`~iaco_onboard.safety.SafetyMonitor`)
  checked against those unexplained returns (the tracks' own returns are the rollout's
  business).
* **Trigger and release.**  Evasion starts when the nominal rollout *and* braking now both
  come within ``trigger_margin_m`` of a clearance within ``horizon_s`` (undiscounted
  margins; while the rover can still stop clear, stopping is the executive's call — its
  WAIT before a band) and the best candidate's score beats the nominal's by ``IMPROVE_M``;
  it holds while both stay below ``release_margin_m`` (hysteresis, so that the rover does
  not chatter).  While evading, the previous candidate keeps half of ``IMPROVE_M`` of
  preference.

The result says what it did and why (track, predicted margin of going on with the nominal
command, the chosen command and its margin) so that a replay shows it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .collision import (MIN_OBSTACLE_SPEED_M_S, ExecutiveParams, measured_motion, run_on_hypothesis,
                        track_hypotheses)
from .collision.params import CollisionModel
from .collision.rover import SLEW_ACCEL_M_S2, SLEW_YAW_ACCEL_RAD_S2, command_rollout
from .config import knob, require
from .grid import OccupancyGrid, points_clearance_m
from .safety import Action, SafetyMonitor
from .tracker import Track
from .vehicle import VehicleParams

#: candidate speeds as fractions of (max reverse, 0, max forward) and yaw rates of the maximum
SPEED_FRACTIONS = (-1.0, -0.5, 0.0, 0.5, 1.0)
YAW_FRACTIONS = (-1.0, -0.5, 0.0, 0.5, 1.0)
#: a scan return within this of a track's disc (m) is that track's own return
TRACK_POINT_SLACK_M = 0.3
#: a sweeping track is assumed at most this far (m) from where it is now, either way
SWEEP_MAX_M = 3.0
#: a rollout's score adds this times its mean margin, capped at MEAN_CAP_M (m), to its worst
MEAN_WEIGHT = 0.5
MEAN_CAP_M = 0.3


#: Rollout time step (s), and how long past the horizon every rollout runs (braking, standing).
STEP_S = 0.1
TAIL_S = 1.0
#: Candidates hold their command this long (s), then brake; a third set holds the whole horizon.
HOLD_SHORT_S = 0.5
HOLD_LONG_S = 1.0
#: A margin later by t s counts this much (m/s) more: an imminent contact weighs more.
DISCOUNT_M_S = 0.15
#: A candidate must beat the nominal command (or the last choice) by this (m).
IMPROVE_M = 0.05
#: The rover's centre is kept Dr/2 + this (m) off walls and unexplained returns.
STATIC_MARGIN_M = 0.02
#: Tracks unseen for longer than this (s) are not evaded.
MAX_TRACK_AGE_S = 0.5


@dataclass(frozen=True)
class EvasionParams:
    """The evasion layer's settings (``[evasion]``); the rover's size and limits are the
    vehicle model's (:class:`~iaco_onboard.vehicle.VehicleParams`, given to :class:`Evasion`)."""

    enabled: bool = knob(True, "last-line evasion of a tracked obstacle about to run into the rover")
    horizon_s: float = knob(2.0, "how far ahead a contact triggers evasion, and how long a manoeuvre may hold")
    trigger_margin_m: float = knob(0.0, "evasion starts when the command and braking both come this close to a clearance")
    release_margin_m: float = knob(0.1, "... and ends once the command keeps this margin")

    def validate(self) -> None:
        require(self.horizon_s >= HOLD_LONG_S, f"evasion: horizon_s must be >= {HOLD_LONG_S}, got {self.horizon_s}")
        require(self.release_margin_m >= self.trigger_margin_m >= 0,
                "evasion: need release_margin_m >= trigger_margin_m >= 0")


@dataclass(frozen=True)
class EvasionResult:
    """One check.  ``active``: send ``speed_m_s`` / ``yaw_rate_rad_s`` instead of the
    nominal command.  ``nominal_score_m`` / ``score_m``: the discounted margins (m) of the
    nominal command and of the chosen one; ``track_id`` the track that sets the nominal's
    worst margin (None: no track near), ``contact_in_s`` when the nominal rollout first
    comes inside a clearance (inf: not within the rollout).  ``started``: this check began
    an evasion (``ended``: ended one)."""

    active: bool
    speed_m_s: float
    yaw_rate_rad_s: float
    nominal_score_m: float
    score_m: float
    track_id: int | None
    contact_in_s: float
    reason: str
    started: bool = False
    ended: bool = False

    def as_dict(self) -> dict:
        f = lambda v: round(float(v), 3) if math.isfinite(v) else None  # noqa: E731
        return {"active": self.active, "speed_m_s": f(self.speed_m_s), "yaw_rate_rad_s": f(self.yaw_rate_rad_s),
                "nominal_score_m": f(self.nominal_score_m), "score_m": f(self.score_m), "track_id": self.track_id,
                "contact_in_s": f(self.contact_in_s)}


class Evasion:
    """The evasion layer (module docstring); keeps whether it is evading between checks."""

    def __init__(self, params: EvasionParams, vehicle: VehicleParams, executive_params: "ExecutiveParams | CollisionModel",
                 safety: SafetyMonitor):
        """``vehicle``: the rover model (Dr, Do, limits), held by reference; a car-steered
        rover's candidates never turn in place and never tighter than its minimum radius."""
        params.validate()
        vehicle.validate()
        self.params = params
        self.vehicle = vehicle
        self.executive_params = executive_params
        self.safety = safety
        self.active = False
        self._last_choice: tuple[float, float, float] | None = None
        p, v = params, vehicle
        self.ts = np.arange(0.0, p.horizon_s + TAIL_S + 0.5 * STEP_S, STEP_S)
        speeds = [f * (v.max_reverse_speed_m_s if f < 0 else v.max_speed_m_s) for f in SPEED_FRACTIONS]
        combos = sorted({(s, f * v.max_yaw_rate_rad_s, hold) for s in speeds for f in YAW_FRACTIONS
                         for hold in (HOLD_SHORT_S, HOLD_LONG_S, p.horizon_s)
                         if not (s == 0.0 and hold != p.horizon_s)})
        max_curvature_per_m = 1.0 / v.min_turn_radius_m if v.steering == "ackermann" else math.inf
        if math.isfinite(max_curvature_per_m):
            combos = sorted({(s, math.copysign(min(abs(w), abs(s) * max_curvature_per_m), w), hold)
                             for s, w, hold in combos if s != 0.0})
        self.candidates = np.array(combos, dtype=float)

    def reset(self) -> None:
        self.active = False
        self._last_choice = None

    def _obstacles(self, tracks: Sequence[Track], tracks_stamp_s: float, now_s: float, rover_xy=None):
        """Predictions over ``self.ts`` from now: likely centres (n_hyp, n_t, 2), one per
        motion hypothesis of each track, with their clearances and track ids, and per moving
        track its sweep (position now, unit heading, speed)."""
        lag = max(0.0, now_s - tracks_stamp_s)
        pos, clr, ids, sweeps = [], [], [], []
        t = self.ts + lag
        for tr, c in self._live(tracks, now_s):
            run_on = run_on_hypothesis(tr)
            for h in ([run_on] if run_on is not None else []) + track_hypotheses(tr, self.executive_params, rover_xy):
                pos.append(h.motion.positions(t))
                clr.append(c)
                ids.append(tr.id)
            measured = measured_motion(tr)
            if measured.speed_m_s >= MIN_OBSTACLE_SPEED_M_S:
                vdo = max(measured.speed_m_s, float(tr.cruise_speed_m_s))
                sweeps.append((tuple(measured.positions(lag)[0]), tuple(measured.velocities(0.0)[0] / measured.speed_m_s),
                               vdo, c, tr.id))
        obs = np.stack(pos) if pos else np.zeros((0, len(self.ts), 2))
        return obs, np.asarray(clr, dtype=float), ids, sweeps

    def _live(self, tracks: Sequence[Track], now_s: float):
        """(track, clearance m) of each confirmed track seen within ``MAX_TRACK_AGE_S``."""
        for tr in tracks:
            if tr.confirmed and now_s - tr.last_seen_s <= MAX_TRACK_AGE_S:
                yield tr, 0.5 * (self.vehicle.rover_diameter_m
                                 + max(float(tr.diameter_m), self.vehicle.obstacle_diameter_m))

    def _measured_centres(self, tracks: Sequence[Track], tracks_stamp_s: float, now_s: float):
        """Where each live track is now by its measured velocity (n, 2), and its clearance (n,)."""
        lag = max(0.0, now_s - tracks_stamp_s)
        live = list(self._live(tracks, now_s))
        xy = np.array([measured_motion(tr).positions(lag)[0] for tr, _ in live], dtype=float)
        return xy.reshape(-1, 2), np.array([c for _, c in live], dtype=float)

    def _margins(self, paths: np.ndarray, obs: np.ndarray, clr: np.ndarray) -> np.ndarray:
        """(n_paths, n_t) smallest centre distance minus clearance over the likely predictions."""
        if len(clr) == 0:
            return np.full(paths.shape[:2], math.inf)
        rel = paths[:, None, :, :] - obs[None, :, :, :]
        return (np.hypot(rel[..., 0], rel[..., 1]) - clr[None, :, None]).min(axis=1)

    def _robust_margins(self, paths: np.ndarray, obs: np.ndarray, clr: np.ndarray, sweeps) -> np.ndarray:
        """As :meth:`_margins`, and also against each moving track *sweeping* its line: at
        time t anywhere within ``speed * t`` of where it is now, either way (it may turn
        back at any moment; running along its line is no escape)."""
        m = self._margins(paths, obs, clr)
        ts = self.ts
        for a, d, speed, c, _ in sweeps:
            a, d = np.asarray(a, dtype=float), np.asarray(d, dtype=float)
            reach = np.minimum(speed * ts, SWEEP_MAX_M)[None, :]
            rel = paths - a[None, None, :]
            u = np.clip(rel @ d, -reach, reach)
            near = a[None, None, :] + u[..., None] * d[None, None, :]
            m = np.minimum(m, np.hypot(*(paths - near).transpose(2, 0, 1)) - c)
        return m

    def _score(self, margins: np.ndarray) -> np.ndarray:
        """Per rollout (rows of ``margins``, m): the worst discounted margin, plus
        ``MEAN_WEIGHT`` times the mean margin capped at ``MEAN_CAP_M``.  The worst alone
        ties every candidate whenever the closest moment is one no manoeuvre can change
        (the next few tenths of a second); the mean then prefers the one that is out of
        the way soonest (e.g. backing off the obstacle's line rather than straight on
        along it)."""
        worst = (margins + DISCOUNT_M_S * self.ts[None, :]).min(axis=1)
        return worst + MEAN_WEIGHT * np.minimum(margins, MEAN_CAP_M).mean(axis=1)

    def check(self, pose_xy_yaw: tuple[float, float, float], speed_m_s: float, yaw_rate_rad_s: float,
              cmd_speed_m_s: float, cmd_yaw_rate_rad_s: float, now_s: float,
              tracks: Sequence[Track], tracks_stamp_s: float, grid: OccupancyGrid,
              points_xy: np.ndarray | None = None, static_mask: np.ndarray | None = None) -> EvasionResult:
        """Judge the command about to be sent (``cmd_*``) from the rover's pose and measured
        motion at vehicle time ``now_s``; ``tracks`` as of ``tracks_stamp_s``; the scan's
        map-frame returns and their static test for the unexplained-return rules."""
        p = self.params
        was = self.active

        def passive(reason: str, nominal=math.inf, tid=None, contact=math.inf) -> EvasionResult:
            self.active = False
            self._last_choice = None
            return EvasionResult(False, cmd_speed_m_s, cmd_yaw_rate_rad_s, nominal, nominal, tid, contact,
                                 reason, ended=was)

        if not p.enabled:
            return passive("evasion off")
        x, y, yaw = pose_xy_yaw
        vals = (x, y, yaw, speed_m_s, yaw_rate_rad_s, cmd_speed_m_s, cmd_yaw_rate_rad_s)
        if not all(math.isfinite(v) for v in vals):
            return passive("non-finite pose or command")
        obs, clr, ids, sweeps = self._obstacles(tracks, tracks_stamp_s, now_s, (x, y))
        if len(ids) == 0:
            return passive("no track to evade")
        ts = self.ts
        within = ts <= p.horizon_s + 1e-9
        if not was:
            # the rollouts are the costly part (every setpoint): skip them when no predicted
            # centre can come within the trigger margin even if the rover drove straight at it
            # as fast as it can (its speed never exceeds the larger of now and the command)
            reach = max(abs(speed_m_s), abs(cmd_speed_m_s)) * ts[within]
            dist = np.hypot(obs[:, within, 0] - x, obs[:, within, 1] - y) - clr[:, None]
            if float(np.min(dist - reach[None, :])) >= p.trigger_margin_m:
                return passive("no track within reach", math.inf, None)
        # the command held, and braking now (what a WAIT or a STOP of the executive would do)
        both = command_rollout(x, y, yaw, speed_m_s, yaw_rate_rad_s, np.array([cmd_speed_m_s, 0.0]),
                               np.array([cmd_yaw_rate_rad_s, 0.0]), np.array([math.inf, math.inf]), ts,
                               SLEW_ACCEL_M_S2, SLEW_YAW_ACCEL_RAD_S2)
        nominal_path = both[:1]
        lm = self._margins(both, obs, clr)
        nm = lm[0]
        k_worst = int(np.argmin(np.where(within, nm, np.inf)))
        nominal_worst = float(nm[k_worst])
        brake_worst = float(np.min(lm[1][within]))
        rel = nominal_path[0, k_worst] - obs[:, k_worst]
        tid = ids[int(np.argmin(np.hypot(rel[:, 0], rel[:, 1]) - clr))]
        inside = np.nonzero(nm < 0.0)[0]
        contact_in = float(ts[inside[0]]) if len(inside) else math.inf
        threshold = p.release_margin_m if was else p.trigger_margin_m
        if nominal_worst >= threshold:
            return passive(f"current command clear (margin {nominal_worst:.2f} m within {p.horizon_s:.1f} s)",
                           math.inf, tid, contact_in)
        if brake_worst >= threshold:
            # the executive can still stop clear of it (and does, with a WAIT before the band)
            return passive(f"braking now stays clear (margin {brake_worst:.2f} m within {p.horizon_s:.1f} s)",
                           math.inf, tid, contact_in)
        nominal_score = float(self._score(self._robust_margins(nominal_path, obs, clr, sweeps))[0])
        cand = self.candidates
        paths = command_rollout(x, y, yaw, speed_m_s, yaw_rate_rad_s, cand[:, 0], cand[:, 1], cand[:, 2], ts,
                                SLEW_ACCEL_M_S2, SLEW_YAW_ACCEL_RAD_S2)
        score = self._score(self._robust_margins(paths, obs, clr, sweeps))
        ok = self._feasible(paths, cand, x, y, yaw, self._measured_centres(tracks, tracks_stamp_s, now_s), grid,
                            points_xy, static_mask)
        if not ok.any():
            return passive(f"no feasible evasion (current command: margin {nominal_worst:.2f} m)",
                           nominal_score, tid, contact_in)
        bonus = np.zeros(len(cand))
        if self._last_choice is not None:
            bonus[np.all(np.isclose(cand, np.array(self._last_choice)[None, :]), axis=1)] = 0.5 * IMPROVE_M
        k = int(np.argmax(np.where(ok, score + bonus, -np.inf)))
        if score[k] < nominal_score + (0.0 if was else IMPROVE_M):
            return passive(f"no evasion beats the current command (score {nominal_score:.2f} m, "
                           f"best {score[k]:.2f} m)", nominal_score, tid, contact_in)
        self.active = True
        s, w, hold = (float(v) for v in cand[k])
        self._last_choice = (s, w, hold)
        when = f"in {contact_in:.1f} s" if math.isfinite(contact_in) else "soon"
        reason = (f"track {tid} would come inside its clearance {when} on the current command "
                  f"(margin {nominal_worst:.2f} m, score {nominal_score:.2f} m): evade at {s:+.2f} m/s, "
                  f"{w:+.2f} rad/s (score {score[k]:.2f} m)")
        return EvasionResult(True, s, w, nominal_score, float(score[k]), tid, contact_in, reason, started=not was)

    def _feasible(self, paths, cand, x, y, yaw, measured, grid, points_xy, static_mask) -> np.ndarray:
        centres, centre_clr = measured
        radius = 0.5 * self.vehicle.rover_diameter_m
        need = radius + STATIC_MARGIN_M
        search = need + 0.5
        wall = points_clearance_m(grid, paths, search)            # (n, n_t)
        wall_now = float(points_clearance_m(grid, np.array([[x, y]]), search)[0])
        ok = np.all(wall >= min(need, wall_now) - 1e-6, axis=1)
        unexplained = np.zeros((0, 2))
        if points_xy is not None and len(points_xy):
            pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
            st = np.zeros(len(pts), bool) if static_mask is None else np.asarray(static_mask, bool).reshape(-1)
            pts = pts[~st]
            if len(pts) and len(centre_clr):
                # a track's own returns lie round where it was measured (a route hypothesis
                # starts from its projection onto the route)
                d = np.hypot(*(pts[:, None, :] - centres[None, :, :]).transpose(2, 0, 1))
                near_track = (d <= (centre_clr - radius)[None, :] + TRACK_POINT_SLACK_M).any(axis=1)
                pts = pts[~near_track]
            unexplained = pts
        if len(unexplained):
            rel = paths[:, :, None, :] - unexplained[None, None, :, :]
            dist = np.hypot(rel[..., 0], rel[..., 1]).min(axis=2)
            now_d = float(np.hypot(*(unexplained - np.array([x, y])).T).min())
            ok &= np.all(dist >= min(need, now_d) - 1e-6, axis=1)
        for i in np.nonzero(ok)[0]:
            res = self.safety.check(x, y, yaw, float(cand[i, 0]), float(cand[i, 1]), unexplained,
                                    np.zeros(len(unexplained), bool))
            if res.action is Action.STOP:
                ok[i] = False
        return ok
