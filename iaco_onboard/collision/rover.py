"""The rover's own motion as the planner predicts it, in its two forms: along a path, as the
follower drives it (the executive's tests), and under a held (speed, yaw rate) command (the
evasion layer's manoeuvres, :func:`command_rollout`).

Along a path.
Li & Wang's Hypothesis 2 has the rover in uniform motion at V_R; the follower
(:mod:`iaco_onboard.follower`) does not drive like that, and a passage judged on a uniform
motion can be judged clear when it is not.  Every passage test (the per-track Case 2
passage, the joint test) samples the rover on :func:`drive_path`: from its speed now up to
V_R at ``start_accel_m_s2``, ramping down into each sharp vertex (turning by more than
``corner_angle_rad``) at ``follower_decel_m_s2``, turning there in place, speeding up
again, stopping at the path's end.  A retreat along the trail is driven on the same model
(:func:`.retreat.retreat_drive`: from standstill at up to the retreat speed).  The paper's
own tests (Eqs 2–4, Case 3 (a)–(c)) keep its uniform motion.  Times s from now, arc lengths
m from the rover.

Under a held command: a unicycle whose speed and yaw rate slew toward the command at
``SLEW_ACCEL_M_S2`` / ``SLEW_YAW_ACCEL_RAD_S2``, from the rover's measured speed and yaw
rate; the command is held for a time, then zeroed.  Map frame, m, rad, s.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .geometry import Polyline
from .params import CollisionModel
from .prediction import ObstacleMotion

#: Each sharp vertex costs this (s) on top of the follower's turn in place.
CORNER_PAUSE_S = 0.2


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
                   p: CollisionModel, accel: float) -> tuple[np.ndarray, np.ndarray]:
    """Knots (t s, arc length m) of driving a path from ``s_from`` to ``s_to`` (either way)
    as the follower does (:mod:`iaco_onboard.follower`), starting at speed ``v0`` and
    stopping at ``s_to``: speed ``min(v_cap, sqrt(v0² + 2 accel u), sqrt(2 a_f d))`` with
    ``u`` the distance since the start or the last sharp vertex, ``d`` the distance to the
    next sharp vertex or the end, ``a_f = follower_decel_m_s2``, at least ``min_speed_m_s``;
    each sharp vertex of ``corners`` (:func:`sharp_vertices`) turning by θ costs a turn in
    place of ``max(0, θ - turn_in_place_rad) / corner_yaw_rate_rad_s + CORNER_PAUSE_S``."""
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
        dwell = max(0.0, turn - p.turn_in_place_rad) / p.corner_yaw_rate_rad_s + CORNER_PAUSE_S
        t = np.where(u >= m - 1e-9, t + dwell, t)
        j = int(np.searchsorted(u, m - 1e-9))            # stand at the vertex during the turn
        if 0 < j < len(u):
            t = np.insert(t, j, t[j] - dwell)
            u = np.insert(u, j, u[j])
    return t, s_from + sign * u


def drive_path(poly: Polyline, v0_m_s: float, v_r: float, params: CollisionModel) -> Drive:
    """Knots (t s from now, arc length m) of the rover driving ``poly`` from its first point
    as the follower does (:func:`follower_drive`): from ``v0_m_s`` up to ``v_r`` at
    ``start_accel_m_s2``, ramping down into every sharp vertex, turning there, and stopping
    at the path's end."""
    corners = sharp_vertices(poly, params.corner_angle_rad)
    return follower_drive(corners, 0.0, poly.total, min(max(v0_m_s, 0.0), v_r), v_r, params,
                          params.start_accel_m_s2)


def passage_samples(drive: Drive, s_in: float, s_out: float, step_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(times, arc lengths) of the rover's ``drive`` while its centre is in
    ``[s_in, s_out]``, sampled every ``step_s`` from now (empty when it never is)."""
    tk, sk = drive
    j = int(np.searchsorted(sk, s_out - 1e-9, side="left"))
    t_hi = float(tk[min(j, len(tk) - 1)]) + step_s
    ts = np.arange(0.0, t_hi + step_s, step_s)
    arc = np.interp(ts, tk, sk)
    keep = (arc >= s_in - 1e-9) & (arc <= s_out + 1e-9)
    return ts[keep], arc[keep]


def passage_min_distance(poly: Polyline, motion: ObstacleMotion, s_in: float, s_out: float,
                         drive: Drive, step_s: float) -> float:
    """Closest predicted approach (m) of the obstacle to the rover while the rover's
    centre is in ``[s_in, s_out]``, the rover driving the path as ``drive`` (from
    :func:`drive_path`: as the follower drives it, from its speed now)."""
    ts, arc = passage_samples(drive, s_in, s_out, step_s)
    if len(ts) == 0:
        return math.inf
    return float(np.min(np.hypot(*(poly.point_at(arc) - motion.positions(ts)).T)))


# --- under a held command (the evasion layer's manoeuvres) --------------------------------

#: The speed and yaw-rate change rates of a held command's rollout (m/s², rad/s²; the sim's
#: rover does 2 m/s² and 6 rad/s²).
SLEW_ACCEL_M_S2 = 1.5
SLEW_YAW_ACCEL_RAD_S2 = 4.0
#: Up to this many commands, :func:`command_rollout` runs on plain floats.
SCALAR_ROLLOUT_MAX = 4


def command_rollout(x_m: float, y_m: float, yaw_rad: float, speed_m_s: float, yaw_rate_rad_s: float,
                    cmd_speed: np.ndarray, cmd_yaw: np.ndarray, hold_s: np.ndarray, ts: np.ndarray,
                    accel_m_s2: float, yaw_accel_rad_s2: float) -> np.ndarray:
    """Rover centre positions (n_cmd, n_t, 2) for commands held ``hold_s`` s then zeroed,
    the speed and yaw rate slewing toward the command at the given rates (unicycle, Euler
    steps of ``ts``'s spacing; ``ts[0]`` is now).  Up to ``SCALAR_ROLLOUT_MAX`` commands
    run on plain floats, with the same numbers."""
    n = len(cmd_speed)
    dt = float(ts[1] - ts[0]) if len(ts) > 1 else 0.0
    if n <= SCALAR_ROLLOUT_MAX:
        return _rollout_scalar(float(x_m), float(y_m), float(yaw_rad), float(speed_m_s), float(yaw_rate_rad_s),
                               np.asarray(cmd_speed, dtype=float).tolist(), np.asarray(cmd_yaw, dtype=float).tolist(),
                               np.asarray(hold_s, dtype=float).tolist(), np.asarray(ts, dtype=float).tolist(), dt,
                               accel_m_s2 * dt, yaw_accel_rad_s2 * dt)
    out = np.empty((n, len(ts), 2))
    x = np.full(n, float(x_m))
    y = np.full(n, float(y_m))
    th = np.full(n, float(yaw_rad))
    v = np.full(n, float(speed_m_s))
    w = np.full(n, float(yaw_rate_rad_s))
    dv, dw = accel_m_s2 * dt, yaw_accel_rad_s2 * dt
    on = np.asarray(ts)[:, None] < np.asarray(hold_s)[None, :]          # (n_t, n): command still held
    v_ts = np.where(on, np.asarray(cmd_speed)[None, :], 0.0)
    w_ts = np.where(on, np.asarray(cmd_yaw)[None, :], 0.0)
    for k in range(len(ts)):
        out[:, k, 0], out[:, k, 1] = x, y
        x, y, th, v, w = _step(x, y, th, v, w, v_ts[k], w_ts[k], dt, dv, dw, _ARRAY_OPS)
    return out


#: (minimum, maximum, cos, sin) for :func:`_step` on arrays and on plain floats; the same
#: IEEE operations either way (min(max(.)) is np.clip without its per-call overhead).
_ARRAY_OPS = (np.minimum, np.maximum, np.cos, np.sin)
_FLOAT_OPS = (min, max, math.cos, math.sin)


def _step(x, y, th, v, w, v_cmd, w_cmd, dt: float, dv: float, dw: float, ops):
    """One Euler step of the rollouts' unicycle: speed and yaw rate slew toward the
    command by at most ``dv`` / ``dw``, the pose moves on the midpoint speeds."""
    mn, mx, cos, sin = ops
    v_new = v + mn(mx(v_cmd - v, -dv), dv)
    w_new = w + mn(mx(w_cmd - w, -dw), dw)
    vm, wm = 0.5 * (v + v_new), 0.5 * (w + w_new)
    th_mid = th + 0.5 * wm * dt
    return x + vm * cos(th_mid) * dt, y + vm * sin(th_mid) * dt, th + wm * dt, v_new, w_new


def _rollout_scalar(x0: float, y0: float, th0: float, v0: float, w0: float, cmd_speed: list, cmd_yaw: list,
                    hold_s: list, ts: list, dt: float, dv: float, dw: float) -> np.ndarray:
    """:func:`command_rollout` on plain floats (the same :func:`_step`, so the same numbers):
    for a few commands numpy's per-call overhead is most of the cost."""
    out = np.empty((len(cmd_speed), len(ts), 2))
    for j, (cv, cw, hold) in enumerate(zip(cmd_speed, cmd_yaw, hold_s)):
        x, y, th, v, w = x0, y0, th0, v0, w0
        row = []
        for t in ts:
            row.append((x, y))
            on = t < hold
            x, y, th, v, w = _step(x, y, th, v, w, cv if on else 0.0, cw if on else 0.0, dt, dv, dw, _FLOAT_OPS)
        out[j] = row
    return out
