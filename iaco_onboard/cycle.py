"""Repeated paths: an obstacle seen to come back where it was, heading the same way (pure core).

Beyond the paper.  Its Hypothesis 4 has obstacles reciprocate on a straight route; an
obstacle that patrols a route with corners, or circles a block, is not described by one
segment.  What is described by what was seen is a **cycle**: the obstacle is now where it
was ``period_s`` ago, moving the same way, so it will go round the path it took since then
again (:func:`find_cycle`).  The path is the observed centres from that earlier pass to
now, simplified (Douglas–Peucker, :func:`simplify`) to a closed polyline that starts and
ends at the obstacle's position now.  A reciprocating route is a cycle too (out and back
on the same line); so is a loop.

Map frame (m), the sightings' own clock (s).  No state: the tracker calls it with the
centres it keeps.
"""

from __future__ import annotations

import math

import numpy as np

XY = tuple[float, float]

#: Back where it was: within this distance (m) of an earlier centre...
CYCLE_MATCH_M = 0.5
#: ...heading within this angle (deg) of the way it went then.
CYCLE_MATCH_ANGLE_DEG = 45.0
#: The path in between went at least this far (m) from the point it came back to.
CYCLE_MIN_EXCURSION_M = 1.5
#: Headings are taken over this long (s) of sightings either side.
HEADING_SPAN_S = 0.5
#: Centres are averaged over this many sightings before anything is compared.
SMOOTH_N = 5
#: Douglas–Peucker tolerance (m): a corner closer than this to the chord is noise.
SIMPLIFY_TOL_M = 0.3


def simplify(points: np.ndarray, tol_m: float) -> np.ndarray:
    """Douglas–Peucker: the vertices of ``points`` ((n, 2)) that keep every point within
    ``tol_m`` of the simplified polyline; the first and last always stay."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) <= 2:
        return pts.copy()
    keep = np.zeros(len(pts), dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(pts) - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        a, b = pts[i], pts[j]
        ab = b - a
        n = float(np.hypot(*ab))
        rel = pts[i + 1:j] - a
        if n > 1e-9:
            d = np.abs(ab[0] * rel[:, 1] - ab[1] * rel[:, 0]) / n
        else:
            d = np.hypot(rel[:, 0], rel[:, 1])
        k = int(np.argmax(d))
        if d[k] > tol_m:
            m = i + 1 + k
            keep[m] = True
            stack += [(i, m), (m, j)]
    return pts[keep]


def _headings(t: np.ndarray, xy: np.ndarray, span_s: float) -> np.ndarray:
    """(n, 2) displacement over ``[t - span, t + span]`` (clipped to the data) per sample."""
    lo = np.searchsorted(t, t - span_s, side="left")
    hi = np.searchsorted(t, t + span_s, side="right") - 1
    return xy[hi] - xy[lo]


def _last_pass(centres: np.ndarray, min_period_s: float):
    """(smoothed centres (m, 2), their times, index of the last earlier pass) when the
    newest centre is back within ``CYCLE_MATCH_M`` of an earlier one at least
    ``min_period_s`` back, heading the same way within ``CYCLE_MATCH_ANGLE_DEG``, and the
    path since went ``CYCLE_MIN_EXCURSION_M`` away; else None."""
    c = np.asarray(centres, dtype=float).reshape(-1, 3)
    if len(c) < 3 * SMOOTH_N:
        return None
    kernel = np.ones(SMOOTH_N) / SMOOTH_N
    xy = np.column_stack([np.convolve(c[:, 1], kernel, mode="valid"), np.convolve(c[:, 2], kernel, mode="valid")])
    t = np.convolve(c[:, 0], kernel, mode="valid")
    head = _headings(t, xy, HEADING_SPAN_S)
    h_now = head[-1]
    h_norm = float(np.hypot(*h_now))
    if h_norm < 1e-6:
        return None
    d = np.hypot(*(xy - xy[-1]).T)
    cos = (head @ h_now) / np.maximum(np.hypot(*head.T) * h_norm, 1e-12)
    heading_ok = cos >= math.cos(math.radians(CYCLE_MATCH_ANGLE_DEG))
    idx = np.nonzero((d <= CYCLE_MATCH_M) & heading_ok & (t <= t[-1] - min_period_s))[0]
    if len(idx) == 0:
        return None
    # the most recent pass: its run of matching samples, the one nearest the position now
    run = [int(idx[-1])]
    for k in idx[-2::-1]:
        if run[-1] - int(k) > 1:
            break
        run.append(int(k))
    j = min(run, key=lambda k: d[k])
    if float(np.max(d[j:])) < CYCLE_MIN_EXCURSION_M:
        return None
    return xy, t, j


def find_cycle(centres: np.ndarray, min_period_s: float = 2.0) -> tuple[tuple[XY, ...], float] | None:
    """The last cycle in ``centres`` ((n, 3) rows of t s, x m, y m, oldest first): the
    vertices of the closed polyline the obstacle went round since it was last where it
    is now heading the same way (module docstring), from the newest centre round and
    back to it, and the time (s) that took; None when it has not come back.  A pass
    counts when its centre was within ``CYCLE_MATCH_M``, its heading within
    ``CYCLE_MATCH_ANGLE_DEG``, it lies at least ``min_period_s`` back and the path in
    between went ``CYCLE_MIN_EXCURSION_M`` away."""
    found = _last_pass(centres, min_period_s)
    if found is None:
        return None
    xy, t, j = found
    verts = simplify(xy[j:], SIMPLIFY_TOL_M)
    verts[0] = verts[-1] = xy[-1]
    return tuple((float(x), float(y)) for x, y in verts), float(t[-1] - t[j])
