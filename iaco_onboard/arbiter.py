"""Joint motion arbiter: which executable behaviour keeps the rover clear of every track.

Experimental: used by the executive only with ``ExecutiveParams.joint_arbiter = True``.

Pure core (numpy + stdlib).  The paper's tests (Eqs 2–5, Case 3 (a)–(c)) judge one
obstacle at one instant.  With several tracks, a rover already standing inside a route's
band, or a safety layer that stops forward motion whenever an obstacle is ahead within its
stop distance, that is not enough: the HIL campaign's contacts were a rover stopped (by the
safety layer, or by a wait) where an obstacle then ran into it.  So, whenever the remaining
path meets a track's band, the behaviours the runtime can actually execute are rolled out
on the vehicle clock against every track's predicted motion (the executive's
:class:`~iaco_onboard.executive.ObstacleMotion`) and the best one is chosen:

* ``go``: drive on along the path now, from the current speed;
* ``wait`` τ: brake now, stand for τ s, then drive on (τ every ``arbiter_wait_step_s``);
* ``retreat`` d, τ: brake, back ``d`` m along the trail already driven at the retreat
  speed, stand τ s, then drive forward over the trail and on along the path.

**The lane.**  One polyline, the trail (oldest point first) then the rover then the
path, with σ its arc length; the rover stands at ``σ0`` (the trail's length).  A rollout is
σ(t) on a time grid of ``arbiter_step_s`` up to ``arbiter_horizon_s``.

**Driving model** (the follower's, :mod:`iaco_onboard.follower`): speed
``min(V_R, sqrt(v0² + 2 a u), sqrt(2 a_f d))`` with ``u`` the distance since the start or
the last sharp vertex, ``d`` the distance to the next sharp vertex or the end, at least
``min_speed_m_s``; a vertex turning by θ > ``corner_angle_rad`` costs a turn in place of
``max(0, θ - turn_in_place_rad) / corner_yaw_rate_rad_s + corner_pause_s``.  Braking: the
reaction time at the current speed, then ``stop_decel_m_s2``.  Every forward drive is
rolled out twice, *early* (nominal) and *late* (``late_time_factor`` slower, starting
``late_lag_s`` later): the follower, the vehicle and the link are not modelled exactly,
and passing in front of an obstacle fails when late, behind it when early.

**Clear.**  Up to the moment the rover has driven past ``s_exit`` (the end of the joint
band stretch ahead plus ``arbiter_exit_margin_m``; the whole horizon for a rollout that
never gets there), every sample keeps each track's centre farther than its clearance
``(Dr + Do) / 2`` plus ``passage_margin_m`` (while driving plus ``entry_hysteresis_m``
when the rover is outside every band now, so that a prediction shifting by a few cm once inside does not
turn into a back-out), and, while the rover drives its nominal rollout, no track lies in the safety layer's
stop zone (:class:`~iaco_onboard.safety.SafetyMonitor`: ahead in the direction of travel,
within ``Dr/2 + margin`` laterally and the stop distance ``Dr/2 + margin + v t_r + v² / 2 b``
— for the obstacle's centre, not its surface, both widened by Do/2): a plan the safety
layer would veto is no plan.

**Choice.**  Among clear rollouts the one that gets past ``s_exit`` first; ties (and
rollouts that never get there) prefer go, then wait, then retreat, then the shorter τ and
d.  Retreats are rolled out only when neither going nor waiting is clear.  No clear
rollout: the least bad, the one whose margin, discounted by how soon it is reached
(``min_t margin(t) + 0.25 m/s * t``), is largest — a contact later leaves time to re-plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - typing only
    from .executive import ExecutiveParams, Hazard, Polyline

GO, WAIT, RETREAT = "go", "wait", "retreat"
#: the least bad rollout maximises min over t of (margin(t) + this * t): later is better (m/s)
LEAST_BAD_DISCOUNT_M_S = 0.25
#: with nothing clear, the last scan's kind is kept unless another beats it by this (m)
LEAST_BAD_HYSTERESIS_M = 0.15
KIND_ORDER = {GO: 0, WAIT: 1, RETREAT: 2}


@dataclass(frozen=True)
class MotionChoice:
    """The arbiter's verdict.  ``margin_m``: the chosen rollout's worst clearance margin
    (m; centre distance minus that track's clearance, negative = contact) and the track
    setting it (``track_id``); ``wait_s``: τ (s) for wait / retreat; ``retreat_m``: d
    (m); ``arrival_s``: when the rover gets past the band stretch (inf: not within the
    horizon); ``stand_margin_m``: the worst margin of braking now and standing for the
    whole horizon, ``stand_contact_s`` when that standing first meets a track (s; inf: never);
    ``go_margin_m``: the worst margin of going on now; ``zone_blocked``: going on now
    would put a track in the safety layer's stop zone; ``rollouts``: how many were tried."""

    kind: str
    clear: bool
    margin_m: float
    track_id: int | None
    wait_s: float
    retreat_m: float
    arrival_s: float
    stand_margin_m: float
    stand_contact_s: float
    go_margin_m: float
    zone_blocked: bool
    rollouts: int
    retreat_xy: tuple[tuple[float, float], ...] = ()


class Lane:
    """The trail (reversed) + the rover + the path as one polyline; ``s0`` is the rover."""

    def __init__(self, path_poly: "Polyline", trail: "Polyline | None", corner_angle_rad: float):
        from .executive import Polyline
        if trail is not None and trail.total > 1e-9:
            pts = np.vstack([trail.p[::-1], path_poly.p[1:]])
            self.s0 = float(trail.total)
        else:
            pts = path_poly.p
            self.s0 = 0.0
        keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-9]) if len(pts) > 1 else [True]
        self.poly = Polyline(pts[np.asarray(keep, dtype=bool)])
        self.s0 = min(self.s0, self.poly.total)
        # sharp vertices: (arc length, turn angle)
        self.corners: list[tuple[float, float]] = []
        p = self.poly
        for i in range(1, len(p.p) - 1):
            a, b = p.seg[i - 1], p.seg[i]
            la, lb = p.seg_len[i - 1], p.seg_len[i]
            turn = math.acos(max(-1.0, min(1.0, float(np.dot(a, b) / (la * lb)))))
            if turn > corner_angle_rad:
                self.corners.append((float(p.cum[i]), turn))


def follower_drive(lane: Lane, s_from: float, s_to: float, v0: float, v_cap: float, p: "ExecutiveParams",
           accel: float) -> tuple[np.ndarray, np.ndarray]:
    """Knots (t, σ) of driving the lane from ``s_from`` to ``s_to`` (either way) starting at
    speed ``v0`` and stopping at ``s_to`` (see the module docstring's driving model)."""
    length = abs(s_to - s_from)
    if length < 1e-6:
        return np.array([0.0]), np.array([s_from])
    sign = 1.0 if s_to > s_from else -1.0
    n = max(2, int(math.ceil(length / 0.02)) + 1)
    u = np.linspace(0.0, length, n)
    marks = sorted((abs(c - s_from), turn) for c, turn in lane.corners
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


def stop_zone_hits(rel: np.ndarray, direction: np.ndarray, speed_m_s: np.ndarray, obstacle_diameter_m: float,
                   p: "ExecutiveParams") -> np.ndarray:
    """Where an obstacle centre at ``rel`` (m, obstacle minus rover, (..., 2)) lies in the
    safety layer's stop zone of a rover moving along the unit vector ``direction`` (its
    direction of travel) at ``speed_m_s``: ahead, within ``Dr/2 + stop_zone_margin_m`` of
    the travel line and ``Dr/2 + margin + v t_r + v² / 2 b`` of the rover — both widened by
    Do/2, since the safety layer sees the obstacle's surface (:mod:`iaco_onboard.safety`)."""
    v = np.abs(speed_m_s)
    half_body = 0.5 * p.rover_diameter_m + p.stop_zone_margin_m
    half_obs = 0.5 * obstacle_diameter_m
    along = np.sum(rel * direction, axis=-1)
    lat = np.abs(rel[..., 0] * direction[..., 1] - rel[..., 1] * direction[..., 0])
    dist = np.hypot(rel[..., 0], rel[..., 1])
    reach = half_body + v * p.stop_zone_reaction_s + v * v / (2.0 * p.stop_zone_decel_m_s2) + half_obs
    return (v >= 0.02) & (along > 0.0) & (lat <= half_body + half_obs) & (dist <= reach)


def _brake(ts: np.ndarray, s0: float, v0: float, p: "ExecutiveParams", braking: bool = False
           ) -> tuple[np.ndarray, float, float]:
    """σ(t) braking from ``v0`` (forward) after the reaction time (none when ``braking``
    already); (σ array, stop σ, stop t)."""
    v0 = max(0.0, v0)
    r, b = (0.0 if braking else p.reaction_time_s), p.stop_decel_m_s2
    t_stop = r + v0 / b
    tb = np.clip(ts - r, 0.0, v0 / b)
    s = s0 + v0 * np.minimum(ts, r) + v0 * tb - 0.5 * b * tb * tb
    return s, s0 + v0 * r + v0 * v0 / (2 * b), t_stop


def _interp_shifted(ts: np.ndarray, start_s: np.ndarray, knots: tuple[np.ndarray, np.ndarray],
                    factor: float = 1.0) -> np.ndarray:
    """σ of a drive (``knots``) begun at times ``start_s`` (one per row), time-stretched."""
    tk, sk = knots
    rel = (ts[None, :] - start_s[:, None]) / factor
    return np.interp(rel.ravel(), tk, sk).reshape(rel.shape)


def _speeds(sig: np.ndarray, dt: float) -> np.ndarray:
    v = np.zeros_like(sig)
    v[:, :-1] = np.diff(sig, axis=1) / dt
    v[:, -1] = v[:, -2] if sig.shape[1] > 1 else 0.0
    return v


class _Scorer:
    """Margins of rollouts (rows of σ(t)) against every hazard."""

    def __init__(self, lane: Lane, hazards: Sequence["Hazard"], ts: np.ndarray, p: "ExecutiveParams",
                 s_exit: float, threshold_m: float, drive_extra_m: float):
        self.lane, self.hazards, self.ts, self.p = lane, hazards, ts, p
        self.s_exit, self.threshold, self.drive_extra = s_exit, threshold_m, drive_extra_m
        self.obs = [h.motion.positions(ts) for h in hazards]
        self.do = [max(2.0 * h.clearance_m - p.rover_diameter_m, 0.0) for h in hazards]

    def score(self, sig: np.ndarray, drive_from_s: np.ndarray, zone_on: np.ndarray) -> tuple[np.ndarray, ...]:
        """Per row of σ(t): (worst margin, its track index, zone violated, arrival time,
        clear, discounted margin).  From ``drive_from_s`` on the rover drives: its margin
        must beat the threshold by ``drive_extra_m`` more, and (rows with ``zone_on``) no
        track may be in the stop zone (braking to a stop is what the safety layer would
        do anyway)."""
        p, ts = self.p, self.ts
        n_c, n_t = sig.shape
        past = sig >= self.s_exit - 1e-9
        arrived = past.any(axis=1)
        k_arr = np.where(arrived, past.argmax(axis=1), n_t - 1)
        arrival = np.where(arrived, ts[k_arr], math.inf)
        window = np.arange(n_t)[None, :] <= k_arr[:, None]
        flat = sig.ravel()
        rov = self.lane.poly.point_at(flat).reshape(n_c, n_t, 2)
        v = _speeds(sig, p.arbiter_step_s)
        driving = ts[None, :] >= drive_from_s[:, None] - 1e-9
        moving = (np.abs(v) >= 0.02) & driving & zone_on[:, None]
        slack = np.full(n_c, math.inf)
        tan = None
        if p.stop_zone:
            tan = self.lane.poly.directions_at(flat).reshape(n_c, n_t, 2) * np.sign(v)[:, :, None]
        worst = np.full(n_c, math.inf)
        soon = np.full(n_c, math.inf)
        hit_t = np.full(n_c, math.inf)
        who = np.full(n_c, -1)
        zone = np.zeros(n_c, dtype=bool)
        for i, (h, obs) in enumerate(zip(self.hazards, self.obs)):
            if h.motion.kind == "sweep":
                # the nearest point of the segment the obstacle may be on by then
                a = np.asarray(h.motion.a, dtype=float)
                d = np.subtract(h.motion.b, h.motion.a) / max(h.motion.length_m, 1e-9)
                reach = np.minimum(h.motion.speed_m_s * ts, h.motion.length_m)[None, :]
                proj = np.clip((rov - a) @ d, -reach, reach)
                rel = (a[None, None, :] + proj[..., None] * d[None, None, :]) - rov
            else:
                rel = obs[None, :, :] - rov
            dist = np.hypot(rel[..., 0], rel[..., 1])
            mt = np.where(window, dist - h.clearance_m, math.inf)
            m = mt.min(axis=1)
            slack = np.minimum(slack, (mt - self.drive_extra * driving).min(axis=1))
            soon = np.minimum(soon, (mt + LEAST_BAD_DISCOUNT_M_S * ts[None, :]).min(axis=1))
            below = mt < 0.0
            hit_t = np.minimum(hit_t, np.where(below.any(axis=1), ts[below.argmax(axis=1)], math.inf))
            better = m < worst
            worst = np.where(better, m, worst)
            who = np.where(better, i, who)
            if tan is not None:
                hit = moving & window & stop_zone_hits(rel, tan, v, self.do[i], p)
                zone |= hit.any(axis=1)
        clear = (slack >= self.threshold) & ~zone
        return worst, who, zone, arrival, clear, soon, hit_t


def choose(lane: Lane, hazards: Sequence["Hazard"], s_in: float, s_out: float, v_now: float,
           p: "ExecutiveParams", braking: bool = False, prefer: str | None = None) -> MotionChoice:
    """The arbiter's choice (module docstring).  ``s_in``, ``s_out``: the joint band stretch
    (m from the rover along the path; ``s_in`` 0 when inside a band); ``v_now``: the rover's
    forward speed (m/s, >= 0); ``braking``: a stop is under way (no reaction time);
    ``prefer``: the kind chosen on the last scan when nothing was clear — kept unless another
    is ``LEAST_BAD_HYSTERESIS_M`` better (flipping between going on and standing each scan is
    the worst of both)."""
    dt = p.arbiter_step_s
    ts = np.arange(0.0, p.arbiter_horizon_s + dt, dt)
    v_r = p.rover_speed_m_s
    s0, end = lane.s0, lane.poly.total
    s_exit = min(end, s0 + s_out + p.arbiter_exit_margin_m)
    hyst = p.entry_hysteresis_m if s_in > 0.0 else 0.0
    sc = _Scorer(lane, hazards, ts, p, s_exit, p.passage_margin_m, hyst)
    accel = p.start_accel_m_s2
    late_f, late_lag = p.late_time_factor, p.late_lag_s
    v_now = min(max(v_now, 0.0), v_r)

    rows: list[tuple[str, float, float]] = []          # (kind, τ, d) per candidate
    sigs: list[np.ndarray] = []
    drive_from: list[tuple[float, float]] = []

    def add(kind: str, tau: float, d: float, early: np.ndarray, late: np.ndarray, t_early: float = 0.0,
            t_late: float = 0.0) -> None:
        rows.append((kind, tau, d))
        sigs.append(np.stack([early, late]))
        drive_from.append((t_early, t_late))

    # go now (the late variant: reaction lag at the current speed, then slower)
    go = follower_drive(lane, s0, end, v_now, v_r, p, accel)
    early = np.interp(ts, *go)
    late = np.where(ts < late_lag, s0 + v_now * ts,
                    np.interp((ts - late_lag) / late_f, *go) + v_now * late_lag)
    add(GO, 0.0, 0.0, early, np.minimum(late, end))
    # wait τ: brake, stand, go from standstill
    brake, s_stop, t_stop = _brake(ts, s0, v_now, p, braking)
    s_stop = min(s_stop, end)
    brake = np.minimum(brake, end)
    go0 = follower_drive(lane, s_stop, end, 0.0, v_r, p, accel)
    taus = np.arange(max(p.arbiter_wait_step_s, math.ceil(t_stop / p.arbiter_wait_step_s) * p.arbiter_wait_step_s),
                     p.arbiter_horizon_s + 1e-9, p.arbiter_wait_step_s)
    if len(taus):
        e = _interp_shifted(ts, taus, go0)
        lt = _interp_shifted(ts, taus + late_lag, go0, late_f)
        before = ts[None, :] < taus[:, None]
        e = np.where(before, brake[None, :], e)
        lt = np.where(ts[None, :] < (taus + late_lag)[:, None], brake[None, :], lt)
        for i, tau in enumerate(taus):
            add(WAIT, float(tau), 0.0, e[i], lt[i], float(tau), float(tau + late_lag))

    def evaluate(first: int):
        arr = np.stack(sigs[first:])                     # (n, 2, n_t)
        n = arr.shape[0]
        # the stop zone on the nominal (early) rollout only: it is a stop, not a contact
        starts = np.asarray(drive_from[first:], dtype=float)
        zone_on = np.zeros_like(starts, dtype=bool)
        zone_on[:, 0] = True
        worst, who, zone, arrival, clear, soon, hit_t = sc.score(arr.reshape(2 * n, -1), starts.ravel(), zone_on.ravel())
        worst2 = worst.reshape(n, 2).min(axis=1)
        wi = np.where(worst.reshape(n, 2)[:, 0] <= worst.reshape(n, 2)[:, 1], who.reshape(n, 2)[:, 0],
                      who.reshape(n, 2)[:, 1])
        return (worst2, wi, zone.reshape(n, 2).any(axis=1), arrival.reshape(n, 2).max(axis=1),
                clear.reshape(n, 2).all(axis=1), soon.reshape(n, 2).min(axis=1), hit_t.reshape(n, 2).min(axis=1))

    res = [evaluate(0)]
    go_margin, go_zone = float(res[0][0][0]), bool(res[0][2][0])
    # τ = the horizon: braking now and standing throughout
    stand_margin = float(res[0][0][-1]) if len(taus) else -math.inf
    stand_hit = float(res[0][6][-1]) if len(taus) else 0.0
    if not res[0][4].any() and p.retreat_speed_m_s > 0 and s0 > 0.05:
        # backing out along the trail: brake, reverse to s0 - d, stand τ, forward again
        first = len(sigs)
        d_max = min(s0, p.arbiter_retreat_max_m)
        ds = np.arange(p.arbiter_retreat_step_m, d_max + 1e-9, p.arbiter_retreat_step_m)
        if len(ds) == 0 or d_max - ds[-1] > 0.05:
            ds = np.append(ds, d_max)
        taus_r = np.arange(0.0, p.arbiter_horizon_s + 1e-9, p.arbiter_retreat_wait_step_s)
        for d in ds:
            s_back = max(0.0, s0 - d)
            back = follower_drive(lane, s_stop, s_back, 0.0, p.retreat_speed_m_s, p, accel)
            t_back = float(back[0][-1])
            fwd = follower_drive(lane, s_back, end, 0.0, v_r, p, accel)
            b_e = np.where(ts < t_stop, brake, np.interp(ts - t_stop, *back))
            b_l = np.where(ts < t_stop + late_lag, brake, np.interp((ts - t_stop - late_lag) / late_f, *back))
            starts = t_stop + t_back + taus_r
            e = np.where(ts[None, :] < starts[:, None], b_e[None, :], _interp_shifted(ts, starts, fwd))
            starts_l = t_stop + late_lag + late_f * t_back + taus_r
            lt = np.where(ts[None, :] < starts_l[:, None], b_l[None, :], _interp_shifted(ts, starts_l, fwd, late_f))
            for i, tau in enumerate(taus_r):
                add(RETREAT, float(tau), float(d), e[i], lt[i], t_stop, t_stop + late_lag)
        if len(sigs) > first:
            res.append(evaluate(first))
    worst = np.concatenate([r[0] for r in res])
    who = np.concatenate([r[1] for r in res])
    arrival = np.concatenate([r[3] for r in res])
    clear = np.concatenate([r[4] for r in res])
    zone = np.concatenate([r[2] for r in res])
    soon = np.concatenate([r[5] for r in res])
    if clear.any():
        idx = np.nonzero(clear)[0]
        key = [(arrival[i], KIND_ORDER[rows[i][0]], rows[i][1], rows[i][2]) for i in idx]
        k = int(idx[min(range(len(idx)), key=lambda j: key[j])])
    else:
        # least bad: the largest margin discounted by how soon it comes (a contact later
        # leaves time to re-plan); driving on must beat the others by 5 cm
        bonus = np.array([(-0.05 if r[0] == GO else 0.0) + (LEAST_BAD_HYSTERESIS_M if r[0] == prefer else 0.0)
                          for r in rows])
        k = int(np.argmax(soon + bonus))
    kind, tau, d = rows[k]
    tid = hazards[int(who[k])].track_id if who[k] >= 0 else None
    retreat_xy: tuple[tuple[float, float], ...] = ()
    if kind == RETREAT:
        retreat_xy = _trail_waypoints(lane, s0, max(0.0, s0 - d))
    return MotionChoice(kind, bool(clear[k]), float(worst[k]), tid, tau, d, float(arrival[k]), stand_margin,
                        stand_hit, go_margin, go_zone, len(rows), retreat_xy)


def _trail_waypoints(lane: Lane, s_from: float, s_to: float) -> tuple[tuple[float, float], ...]:
    """Lane vertices from the rover back to ``s_to`` (rover first), ends included."""
    poly = lane.poly
    inner = [tuple(map(float, poly.p[i])) for i in range(len(poly.p) - 1, -1, -1)
             if s_to + 1e-6 < poly.cum[i] < s_from - 1e-6]
    a = tuple(map(float, poly.point_at(s_from)[0]))
    b = tuple(map(float, poly.point_at(s_to)[0]))
    return (a, *inner, b)
