"""Path and route geometry of the paper's Section 3.2.2: R_s, DO_s, intersections, bands.

Map frame (m); ``s`` is arc length along the rover's path (from the rover), ``u`` along an
obstacle's route (from its end A).

* **R_s** (:func:`path_cells`) — the cells along the remaining path polyline
  ``[rover, path[0], path[1], ...]``: :func:`grid.supercover_cells` between the cells
  holding consecutive vertices; each cell gets ``s``, the arc length of its centre
  projected on its segment.
* **DO_s** (:func:`route_cells`) — the supercover cells of the predicted route segment
  (:mod:`.prediction`), each with ``u``.
* **Intersection points** (:func:`find_intersections`) — the shared cells ``R_s ∩ DO_s``
  sorted by ``s`` and split into maximal runs wherever consecutive shared cells are more
  than ``GROUP_GAP_M`` apart along the path.  A run is a **stretch** (the route runs along
  the path: the paper's C1..C2) when it is at least ``ALONG_MIN_M`` long along the path
  and the path and route directions over it differ by at most ``ALONG_MAX_ANGLE_DEG``;
  otherwise it is one **crossing** point C: the exact intersection of the path and route
  segments when they meet inside the run, else the shared cell centre closest to both.
* **Band** (:func:`in_band`, the one test) — where the rover centre is closer than
  ``clearance + wait_margin_m`` (:meth:`ExecutiveParams.band_m`) to a route segment: where
  it must not stand while the obstacle can come.  :func:`band_interval` is one route's
  band along the path around a point, :func:`joint_stretch` the union of every hazard's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from ..grid import Cell, OccupancyGrid, point_segment_distance, supercover_cells

if TYPE_CHECKING:  # pragma: no cover - typing only
    from .hazard import Hazard

XY = tuple[float, float]

#: Shared cells farther apart than this (m along the path) start a new intersection point.
GROUP_GAP_M = 1.5
#: A run of shared cells this long (m along the path) ...
ALONG_MIN_M = 1.0
#: ... with the path and route directions within this angle (deg) is a Case 3 stretch.
ALONG_MAX_ANGLE_DEG = 30.0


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


class PathCellCache:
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
    route_leg: tuple[XY, XY] | None = None     # the route segment it lies on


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


def find_intersections(grid: OccupancyGrid, poly: Polyline, a: XY, b: XY,
                       rs: list | None = None, u_offset_m: float = 0.0) -> list[Intersection]:
    """Group R_s ∩ DO_s into intersection points / stretches (module docstring) of the
    route segment a→b; ``u_offset_m`` is added to every ``u`` (a leg of a longer route)."""
    rs = path_cells(grid, poly) if rs is None else rs
    do = route_cells(grid, a, b)
    shared = [(c, s) for c, s, _ in rs if c in do]
    if not shared:
        return []
    groups: list[list[tuple[Cell, float]]] = [[shared[0]]]
    for item in shared[1:]:
        if item[1] - groups[-1][-1][1] > GROUP_GAP_M:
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
        if s1 - s0 > 1e-9:
            chord = poly.point_at(s1)[0] - poly.point_at(s0)[0]
            pdir = chord / max(float(np.hypot(*chord)), 1e-12)
        else:
            pdir = poly.tangent_at(s0)[0]
        cosang = abs(float(np.dot(pdir, route_dir))) if ab_len > 0 else 0.0
        angle = math.degrees(math.acos(min(1.0, cosang))) if ab_len > 0 else 90.0
        if s1 - s0 >= ALONG_MIN_M and angle <= ALONG_MAX_ANGLE_DEG:
            c1, c2 = poly.point_at(s0)[0], poly.point_at(s1)[0]
            out.append(Intersection("along", cells, s0, s1, u_offset_m + do[cells[0]], u_offset_m + do[cells[-1]],
                                    ((float(c1[0]), float(c1[1])), (float(c2[0]), float(c2[1]))), angle, (a, b)))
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
        out.append(Intersection("crossing", cells, s_c, s_c, u_offset_m + u_c, u_offset_m + u_c,
                                ((float(cxy[0]), float(cxy[1])),), angle, (a, b)))
    return out


def in_band(pts: np.ndarray, a: XY, b: XY, band_m: float) -> np.ndarray:
    """(n,) True where a point of ``pts`` ((n, 2), m) is closer than ``band_m`` to the
    route segment a–b: inside that route's band."""
    return point_segment_distance(pts, a, b) < band_m


def band_interval(poly: Polyline, a: XY, b: XY, band_m: float, s_c: float, step_m: float = 0.05) -> tuple[float, float]:
    """The path interval ``[s_in, s_out]`` (m from the rover) around ``s_c`` where the
    rover centre is closer than ``band_m`` to the route segment a–b: where the rover
    may not stop while the obstacle can come.  ``s_in`` is 0 when the rover is in it."""
    s_hi = min(poly.total, s_c + 4.0 * band_m + 2.0)
    ss = np.arange(0.0, s_hi + step_m, step_m)
    inside = in_band(poly.point_at(ss), a, b, band_m)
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


def band_mask(pts: np.ndarray, hazards: Sequence["Hazard"], extra_m: float = 0.0) -> np.ndarray:
    """(n,) True where a point is inside some hazard's band (+ ``extra_m``)."""
    inside = np.zeros(len(pts), dtype=bool)
    for h in hazards:
        for a, b in h.motion.swept_segments():
            inside |= in_band(pts, a, b, h.band_m + extra_m)
    return inside


def joint_stretch(poly: Polyline, hazards: Sequence["Hazard"], step_m: float = 0.05,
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
