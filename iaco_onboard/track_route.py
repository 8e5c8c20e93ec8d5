"""Learning a track's route from its centres (pure core: numpy + stdlib): the last step of
the tracker's pipeline (:mod:`iaco_onboard.tracker`), and the free-space rays on the static
map that push a guessed route end on and say how far a route-less track can go.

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
   **Lost routes** (``lost_route_s``, 20 s; 0 turns them off; the tracker keeps them): the
   route of any confirmed track that is dropped stays, as a
   :class:`~iaco_onboard.tracker.LostRoute`, its guessed ends pushed on through free space
   by ``lost_route_extend_m``, until a confirmed track is seen on it, all of it is seen
   empty in one scan, or ``lost_route_s`` passes; the executive keeps the rover out of its
   band (:func:`iaco_onboard.collision.prediction.lost_route_hypotheses`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

import numpy as np

from .grid import OccupancyGrid

if TYPE_CHECKING:
    from .tracker import TrackerParams, _TrackState

#: A free-space ray (:meth:`RouteLearner.ray_free`) may clip an occupied cell this deep
#: (fraction of a cell) and go on: the corner where two blocks meet on a diagonal.
RAY_CLIP_CELLS = 0.15


class RouteLearner:
    """Routes (step 7) and free-space rays for the tracks of one ``grid`` (the un-inflated
    static map), by the tracker's ``params``."""

    def __init__(self, grid: OccupancyGrid, params: "TrackerParams"):
        self.grid = grid
        self.params = params

    def learn(self, tr: "_TrackState", speed: float, routes_known: Callable[[], list]) -> None:
        """The track's free travel, axis, turning points and route from its whole centre
        history (module docstring); ``routes_known()``: the routes learned with both ends
        seen that another track may run on (remembered ones, live tracks')."""
        p = self.params
        centres = np.asarray(tr.centres, dtype=float)      # (t, x, y) rows, once per call
        c = centres[:, 1:]
        tr.free_stop = self.free_travel(tr)
        if len(c) < 3:
            return
        mean = c.mean(axis=0)
        rel = c - mean
        spread = float(np.ptp(rel @ principal_axis(rel))) if len(c) >= 3 else 0.0
        if spread >= p.min_axis_spread_m:
            axis = principal_axis(rel)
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
                v += sg * min(self.ray_free(mean + v * axis, sg * axis), reach)
            tq.append(v)
        tr.turning = [tuple(map(float, mean + v * axis)) for v in tq][-4:]
        tr.route_seen = None
        if len(tq) < 2:
            known = self._known_route(tr, axis, q, mean, routes_known())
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
                extra = min(self.ray_free(mean + qa * axis, toward_a), p.single_turn_extend_m)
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

    def _known_route(self, tr: "_TrackState", axis: np.ndarray, q: np.ndarray, mean: np.ndarray, cands: list):
        """A route learned with both ends seen — by a lost track (remembered ``route_memory_s``)
        or another live track — that this track (fewer than two turns of its own) runs on:
        its centre within ``max_axis_scatter_m`` of the segment (1 m slack past the ends) and
        its motion parallel to it.  Returns (route pushed out to cover the centres seen,
        heading_to_a) or None."""
        p = self.params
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

    def ray_free(self, start: np.ndarray, direction: np.ndarray, limit_m: float = 30.0) -> float:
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

    def free_travel(self, tr: "_TrackState") -> float:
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


def principal_axis(rel: np.ndarray) -> np.ndarray:
    """Unit principal direction of centred points (n, 2)."""
    cov = rel.T @ rel
    w, v = np.linalg.eigh(cov)
    ax = v[:, int(np.argmax(w))]
    return ax / max(float(np.hypot(*ax)), 1e-12)
