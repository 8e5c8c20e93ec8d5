"""From one scan to obstacle observations (pure core: numpy + stdlib): the first four
steps of the tracker's pipeline (:mod:`iaco_onboard.tracker` does the rest).

1. **Points.**  Each valid return (finite, ``>= min_range_m``; ``inf`` = nothing, ``nan`` =
   invalid) becomes a map-frame point ``rover + r * (cos(yaw + a), sin(yaw + a))``.
2. **Static test.**  A return is *static* (explained by the map) when it lies within
   ``static_tolerance_m + static_tolerance_per_m * range`` of the square of an occupied cell
   of the **un-inflated** map, or outside the map.  The range term absorbs the bearing
   error of a sector scan (a sector's minimum is reported at its centre angle: up to
   ``r * tan(increment / 2)`` sideways: 0.044 m per metre for 5-degree sectors).  Default
   0.15 m + 0.05 m per metre: a wall return sits on a cell edge (distance 0) plus that
   bearing error and the range noise.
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

``disc_seen_empty`` is the scan's negative evidence: whether a disc lies in plain view
and empty (the tracker drops a coasting track predicted there, and forgets a lost route).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .grid import OccupancyGrid

if TYPE_CHECKING:
    from .tracker import TrackerParams


@dataclass(frozen=True)
class Observation:
    """One cluster turned into an obstacle estimate (map frame, m).

    ``occluded``: how many of the cluster's two angular ends are cut off by a static return
    on the next beam, at most ``occlusion_margin_m`` beyond the end, with free map space
    behind it (part of the body may be hidden there).  With one end cut the centre is placed
    from the other, visible edge (see :func:`observations`); with both it is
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


def observations(grid: OccupancyGrid, p: "TrackerParams", fit_radii: np.ndarray, rover: np.ndarray, pts, rng, world,
                 static, increment: float) -> list[Observation]:
    """The obstacle observations of one scan's points (steps 3 and 4 of the module
    docstring): ``pts`` (n, 2) map-frame points at ``rng`` (m) on world bearings ``world``
    (rad), ``static`` the map test's answer for each, ``increment`` the scan's spacing
    (rad), ``fit_radii`` (m) the radii the circle fit tries, ``rover`` the scan's origin."""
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
        cut_first, cut_last = (_hidden_beyond(grid, p, rover, cl[0], -1, pos, order, rng, world, static, increment),
                               _hidden_beyond(grid, p, rover, cl[-1], +1, pos, order, rng, world, static, increment))
        if cut_first == cut_last and increment > 0 and len(cl) >= 2:
            # the radius is only observable with 3+ sectors; with 2 keep the chord estimate
            radii = fit_radii if len(cl) >= 3 else np.array([0.5 * d])
            bearing, radius = fit_circle(wa, rng[cl], increment, r_near, radii, bearing)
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


def _hidden_beyond(grid: OccupancyGrid, p: "TrackerParams", rover: np.ndarray, end: int, side: int, pos: np.ndarray,
                   order: np.ndarray, rng: np.ndarray, world: np.ndarray, static: np.ndarray, increment: float) -> bool:
    """Whether a cluster's end point ``end`` (index into the scan's points) is cut off on
    ``side`` (-1: toward smaller angles, +1: larger): the next return that way is on the
    adjacent beam, static, at most ``occlusion_margin_m`` beyond the end (nearer: a wall in
    front; about as far: the body's own returns taken for the wall it passes), and the map
    is free behind it at the end's range (a body could be there, unseen)."""
    if p.occluded_diameter_m <= 0 or increment <= 0 or len(order) < 2:
        return False
    nb = int(order[(int(pos[end]) + side) % len(order)])
    if nb == end or not static[nb]:
        return False
    gap = abs((world[nb] - world[end] + math.pi) % (2 * math.pi) - math.pi)
    if gap > 1.5 * increment or rng[nb] > rng[end] + p.occlusion_margin_m:
        return False
    behind = (float(rover[0] + rng[end] * math.cos(world[nb])), float(rover[1] + rng[end] * math.sin(world[nb])))
    return grid.is_free(grid.xy_to_cell(*behind))


def disc_seen_empty(centre: np.ndarray, radius: float, rover: np.ndarray, yaw: float, ang: np.ndarray,
                    rng: np.ndarray, p: "TrackerParams") -> "bool | None":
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


def fit_circle(world: np.ndarray, ranges: np.ndarray, increment: float, r_near: float,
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


def angular_increment(angles: np.ndarray) -> float:
    """Typical spacing (rad) of the scan's sector angles (0 for a single beam)."""
    a = angles[np.isfinite(angles)]
    if a.size < 2:
        return 0.0
    d = np.diff(np.sort(np.mod(a, 2 * math.pi)))
    d = d[d > 1e-9]
    return float(np.median(d)) if d.size else 0.0
