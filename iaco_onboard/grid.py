"""Occupancy grid, coordinate conversions and move rules (pure core: numpy + stdlib).

Conventions, fixed once for the whole project:

* ``(row, col)``: row 0 is the top row of the map as drawn (first line of a text map,
  first image row of a PGM), col 0 the left column.
* Metric map frame ``(x_m, y_m)``: x to the right, y **up**; ``origin_xy_m`` is the
  lower-left corner of cell ``(rows - 1, 0)``, as ROS map_server defines ``origin``.
  Cell ``(r, c)`` has its centre at
  ``x = origin_x + (c + 0.5) * res``, ``y = origin_y + (rows - r - 0.5) * res``.
* Paper cell numbers (Li & Wang 2020, Eq 1): ``L = r * cols + c + 1``, numbered
  1..rows*cols left→right, top→bottom.  For a square N×N grid with unit resolution and
  zero origin the centre is Eq 1's ``x = mod(L, N) - 0.5`` (``N - 0.5`` when that is
  ``-0.5``), ``y = N + 0.5 - ceil(L / N)``; the same formulas generalise to non-square
  grids with N replaced by ``cols`` for x and ``rows`` for y.
* Move directions are indexed 0..7 clockwise from north (up): N, NE, E, SE, S, SW, W, NW.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable, Iterable, Sequence

import numpy as np

SQRT2 = math.sqrt(2.0)

#: (d_row, d_col) per direction index, clockwise from north (row decreases going up).
DIRECTIONS: tuple[tuple[int, int], ...] = (
    (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1),
)
DIR_DROW = np.array([d[0] for d in DIRECTIONS], dtype=np.int64)
DIR_DCOL = np.array([d[1] for d in DIRECTIONS], dtype=np.int64)
#: Step length per direction in cells (1 or √2).
DIR_COST = np.array([SQRT2 if (dr and dc) else 1.0 for dr, dc in DIRECTIONS])
#: Index of the opposite direction.
DIR_OPPOSITE = np.array([(k + 4) % 8 for k in range(8)], dtype=np.int64)


class MoveRule(str, Enum):
    """Which diagonal steps are legal (orthogonal steps need only a free target).

    * ``cornercut``: any free target (MATLAB G2D.m convention; the paper's 28.6274 and
      30.9706 are optima under this rule).
    * ``nosqueeze``: diagonal unless both orthogonal neighbours are obstacles.
    * ``strict``: diagonal only when both orthogonal neighbours are free (Moving AI rule;
      the only one a real robot body survives, and the onboard default).
    * ``4conn``: no diagonals.
    """

    CORNERCUT = "cornercut"
    NOSQUEEZE = "nosqueeze"
    STRICT = "strict"
    FOUR = "4conn"

    @classmethod
    def parse(cls, value: "str | MoveRule") -> "MoveRule":
        if isinstance(value, MoveRule):
            return value
        try:
            return cls(str(value))
        except ValueError:
            names = ", ".join(m.value for m in cls)
            raise ValueError(f"unknown move rule {value!r}; expected one of {names}") from None


Cell = tuple[int, int]


@dataclass(frozen=True)
class OccupancyGrid:
    """A 2-D occupancy grid: ``occupied[r, c]`` is True for an obstacle cell.

    ``resolution_m`` is the cell edge length in metres; ``origin_xy_m`` the lower-left
    corner of the map in the map frame (see module docstring).
    """

    occupied: np.ndarray
    resolution_m: float = 1.0
    origin_xy_m: tuple[float, float] = (0.0, 0.0)
    name: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupied)
        if occ.ndim != 2 or occ.shape[0] < 1 or occ.shape[1] < 1:
            raise ValueError(f"occupancy must be a non-empty 2-D array, got shape {occ.shape}")
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ValueError(f"resolution_m must be a positive finite number, got {self.resolution_m}")
        ox, oy = self.origin_xy_m
        if not (math.isfinite(ox) and math.isfinite(oy)):
            raise ValueError(f"origin_xy_m must be finite, got {self.origin_xy_m}")
        occ = np.ascontiguousarray(occ, dtype=bool)
        occ.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        object.__setattr__(self, "origin_xy_m", (float(ox), float(oy)))
        object.__setattr__(self, "resolution_m", float(self.resolution_m))

    # ------------------------------------------------------------------ shape
    @property
    def rows(self) -> int:
        return int(self.occupied.shape[0])

    @property
    def cols(self) -> int:
        return int(self.occupied.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the map in metres."""
        return (self.cols * self.resolution_m, self.rows * self.resolution_m)

    def in_bounds(self, cell: Cell) -> bool:
        r, c = cell
        return 0 <= r < self.rows and 0 <= c < self.cols

    def is_free(self, cell: Cell) -> bool:
        """True when the cell is inside the map and not an obstacle."""
        return self.in_bounds(cell) and not bool(self.occupied[cell[0], cell[1]])

    def with_occupied(self, occupied: np.ndarray) -> "OccupancyGrid":
        """Same geometry, other occupancy (e.g. inflated)."""
        return OccupancyGrid(occupied, self.resolution_m, self.origin_xy_m, self.name)

    def subdivided(self, factor: int) -> "OccupancyGrid":
        """The same map in cells ``factor`` times smaller (each cell split into factor x
        factor cells of its occupancy; origin and extent unchanged).  Inflating the result
        keeps gaps a whole cell would seal: a planner on cell centres then sees corridors
        between a wall and a keep-out band that are narrower than one map cell."""
        k = int(factor)
        if k < 1 or k != factor:
            raise ValueError(f"subdivision factor must be a whole number >= 1, got {factor}")
        if k == 1:
            return self
        occ = np.repeat(np.repeat(self.occupied, k, axis=0), k, axis=1)
        return OccupancyGrid(occ, self.resolution_m / k, self.origin_xy_m, self.name)

    # ------------------------------------------------------------ conversions
    def cell_number(self, cell: Cell) -> int:
        """Paper cell number (Eq 1 numbering: 1-based, row-major from the top-left)."""
        self._check(cell)
        return cell[0] * self.cols + cell[1] + 1

    def cell_from_number(self, number: int) -> Cell:
        n = int(number)
        if not 1 <= n <= self.rows * self.cols:
            raise ValueError(f"cell number {number} outside 1..{self.rows * self.cols}")
        return ((n - 1) // self.cols, (n - 1) % self.cols)

    def cell_center_xy(self, cell: Cell) -> tuple[float, float]:
        """Metric centre (x_m, y_m) of a cell (need not be in bounds)."""
        r, c = cell
        ox, oy = self.origin_xy_m
        res = self.resolution_m
        return (ox + (c + 0.5) * res, oy + (self.rows - r - 0.5) * res)

    def cells_center_xy(self, cells: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`cell_center_xy` for an (n, 2) array of (row, col)."""
        cells = np.asarray(cells, dtype=float).reshape(-1, 2)
        ox, oy = self.origin_xy_m
        res = self.resolution_m
        x = ox + (cells[:, 1] + 0.5) * res
        y = oy + (self.rows - cells[:, 0] - 0.5) * res
        return np.stack([x, y], axis=1)

    def all_cells_center_xy(self) -> np.ndarray:
        """(rows * cols, 2) metric centres of every cell, row-major (reshape a per-cell
        result to ``shape``)."""
        r, c = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        return self.cells_center_xy(np.column_stack([r.reshape(-1), c.reshape(-1)]))

    def xy_to_cell(self, x_m: float, y_m: float) -> Cell:
        """The cell containing a metric point (may be out of bounds: check with in_bounds)."""
        ox, oy = self.origin_xy_m
        res = self.resolution_m
        c = math.floor((x_m - ox) / res)
        r = self.rows - 1 - math.floor((y_m - oy) / res)
        return (int(r), int(c))

    def number_center_xy(self, number: int) -> tuple[float, float]:
        return self.cell_center_xy(self.cell_from_number(number))

    def _check(self, cell: Cell) -> None:
        if not self.in_bounds(cell):
            raise ValueError(f"cell {tuple(cell)} outside the {self.rows}x{self.cols} grid")


# ------------------------------------------------------------------ move rules
def move_mask(occupied: np.ndarray, rule: "MoveRule | str") -> np.ndarray:
    """Legal moves as a (rows, cols, 8) bool array: ``mask[r, c, k]`` when a step from
    free cell (r, c) in direction k stays in bounds and obeys ``rule``.

    Computed once per grid and rule so that planners never re-test neighbours.
    """
    rule = MoveRule.parse(rule)
    occ = np.asarray(occupied, dtype=bool)
    rows, cols = occ.shape
    # Pad with obstacles so out-of-bounds behaves as blocked.
    padded = np.ones((rows + 2, cols + 2), dtype=bool)
    padded[1:-1, 1:-1] = occ
    free = ~padded

    def shifted(dr: int, dc: int) -> np.ndarray:
        return free[1 + dr: 1 + dr + rows, 1 + dc: 1 + dc + cols]

    here = ~occ
    mask = np.zeros((rows, cols, 8), dtype=bool)
    for k, (dr, dc) in enumerate(DIRECTIONS):
        ok = here & shifted(dr, dc)
        if dr and dc:
            if rule is MoveRule.FOUR:
                ok = np.zeros_like(ok)
            elif rule is MoveRule.STRICT:
                ok &= shifted(dr, 0) & shifted(0, dc)
            elif rule is MoveRule.NOSQUEEZE:
                ok &= shifted(dr, 0) | shifted(0, dc)
        mask[:, :, k] = ok
    return mask


def step_allowed(grid: OccupancyGrid, a: Cell, b: Cell, rule: "MoveRule | str") -> bool:
    """True when b is one legal step from a under ``rule``."""
    rule = MoveRule.parse(rule)
    dr, dc = b[0] - a[0], b[1] - a[1]
    if (dr, dc) == (0, 0) or abs(dr) > 1 or abs(dc) > 1:
        return False
    if not (grid.is_free(a) and grid.is_free(b)):
        return False
    if dr and dc:
        if rule is MoveRule.FOUR:
            return False
        side1 = grid.is_free((a[0] + dr, a[1]))
        side2 = grid.is_free((a[0], a[1] + dc))
        if rule is MoveRule.STRICT:
            return side1 and side2
        if rule is MoveRule.NOSQUEEZE:
            return side1 or side2
    return True


def polyline_length(points) -> float:
    """Length of a polyline (k, 2), in the points' own unit (0 for fewer than two points)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return 0.0
    return float(np.sum(np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1]))))


def path_length_cells(path: Sequence[Cell]) -> float:
    """Length of a cell path in cells (Euclidean between consecutive centres)."""
    return polyline_length(path)


def validate_path(grid: OccupancyGrid, path: Sequence[Cell], rule: "MoveRule | str") -> str | None:
    """Return None when ``path`` is a connected, obstacle-free chain of legal steps,
    else a sentence saying where it breaks."""
    if not path:
        return "empty path"
    for i, cell in enumerate(path):
        if not grid.is_free(tuple(cell)):
            return f"cell {i} {tuple(cell)} is occupied or out of bounds"
    for i in range(len(path) - 1):
        if not step_allowed(grid, tuple(path[i]), tuple(path[i + 1]), rule):
            return f"step {i} {tuple(path[i])}->{tuple(path[i + 1])} is not a legal {MoveRule.parse(rule).value} move"
    return None


# ------------------------------------------------------------------ inflation
def inflate(grid: OccupancyGrid, radius_m: float) -> OccupancyGrid:
    """Puff obstacles by the robot radius (paper Section 2) so the robot is a point.

    A free cell becomes occupied when its centre lies strictly closer than ``radius_m``
    to any part of an occupied cell's square.  With a radius of half a cell (the paper's
    Dr = 1 cell) nothing changes: the paper's grid is already puffed at that size.
    """
    if not (math.isfinite(radius_m) and radius_m >= 0):
        raise ValueError(f"inflation radius_m must be finite and >= 0, got {radius_m}")
    r_cells = radius_m / grid.resolution_m
    reach = int(math.ceil(r_cells + 0.5))
    occ = grid.occupied
    out = occ.copy()
    rows, cols = occ.shape
    for dr in range(-reach, reach + 1):
        for dc in range(-reach, reach + 1):
            if dr == 0 and dc == 0:
                continue
            gap = math.hypot(max(0.0, abs(dr) - 0.5), max(0.0, abs(dc) - 0.5))
            if gap >= r_cells:
                continue
            # out[r, c] |= occ[r + dr, c + dc] for in-bounds sources
            r0, r1 = max(0, -dr), min(rows, rows - dr)
            c0, c1 = max(0, -dc), min(cols, cols - dc)
            if r0 >= r1 or c0 >= c1:
                continue
            out[r0:r1, c0:c1] |= occ[r0 + dr: r1 + dr, c0 + dc: c1 + dc]
    return grid.with_occupied(out)


# --------------------------------------------------------------- line of sight
def supercover_cells(a: Cell, b: Cell) -> list[Cell]:
    """Every cell the segment between the centres of a and b touches (including cells
    it only grazes at a corner), in order from a to b."""
    r0, c0 = a
    r1, c1 = b
    dr, dc = r1 - r0, c1 - c0
    nr, nc = abs(dr), abs(dc)
    sr = 1 if dr > 0 else -1
    sc = 1 if dc > 0 else -1
    r, c = r0, c0
    out = [(r, c)]
    ir = ic = 0
    while ir < nr or ic < nc:
        # compare (0.5 + ir) / nr with (0.5 + ic) / nc without division
        lhs = (1 + 2 * ir) * nc
        rhs = (1 + 2 * ic) * nr
        if lhs == rhs:  # passes exactly through a corner: touch both side cells
            out.append((r + sr, c))
            out.append((r, c + sc))
            r += sr
            c += sc
            ir += 1
            ic += 1
        elif lhs < rhs:
            r += sr
            ir += 1
        else:
            c += sc
            ic += 1
        out.append((r, c))
    return out


def line_of_sight(grid: OccupancyGrid, a: Cell, b: Cell) -> bool:
    """True when the straight segment between the centres of a and b crosses only free
    cells (corner contacts count as crossings: conservative, as a rover body needs)."""
    for cell in supercover_cells(a, b):
        if not grid.is_free(cell):
            return False
    return True


def cells_to_array(cells: Iterable[Cell]) -> np.ndarray:
    return np.asarray(list(cells), dtype=np.int64).reshape(-1, 2)


# ------------------------------------------------------------ body clearance
def point_segment_distance(pts: np.ndarray, a: Sequence[float], b: Sequence[float]) -> np.ndarray:
    """Distance (m) from each of the (n, 2) points to the segment a-b (map frame, m)."""
    A, B = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ab = B - A
    ln2 = float(np.dot(ab, ab))
    if ln2 <= 1e-18:
        return np.hypot(*(pts - A[None, :]).T)
    t = np.clip(((pts - A[None, :]) @ ab) / ln2, 0.0, 1.0)
    return np.hypot(*(pts - (A[None, :] + t[:, None] * ab[None, :])).T)


def points_clearance_m(grid: OccupancyGrid, pts: np.ndarray, search_m: float) -> np.ndarray:
    """Distance (m) of each point (…, 2) to the nearest occupied cell's square within
    ``search_m`` (``search_m`` when none that close; 0 outside the map)."""
    flat = np.asarray(pts, dtype=float).reshape(-1, 2)
    out = np.full(len(flat), float(search_m))
    if len(flat) == 0:
        return out.reshape(np.shape(pts)[:-1])
    res = grid.resolution_m
    ox, oy = grid.origin_xy_m
    w, h = grid.size_m
    inside = (flat[:, 0] >= ox) & (flat[:, 0] <= ox + w) & (flat[:, 1] >= oy) & (flat[:, 1] <= oy + h)
    c0 = max(0, int(math.floor((flat[:, 0].min() - search_m - ox) / res)))
    c1 = min(grid.cols - 1, int(math.floor((flat[:, 0].max() + search_m - ox) / res)))
    r0 = max(0, grid.rows - 1 - int(math.floor((flat[:, 1].max() + search_m - oy) / res)))
    r1 = min(grid.rows - 1, grid.rows - 1 - int(math.floor((flat[:, 1].min() - search_m - oy) / res)))
    if c0 <= c1 and r0 <= r1:
        rr, cc = np.nonzero(grid.occupied[r0:r1 + 1, c0:c1 + 1])
        if len(rr):
            x0 = ox + (cc + c0) * res
            y0 = oy + (grid.rows - 1 - (rr + r0)) * res
            ddx = np.maximum(np.maximum(x0[None, :] - flat[:, :1], 0.0), flat[:, :1] - (x0[None, :] + res))
            ddy = np.maximum(np.maximum(y0[None, :] - flat[:, 1:], 0.0), flat[:, 1:] - (y0[None, :] + res))
            out = np.minimum(out, np.hypot(ddx, ddy).min(axis=1))
    out = np.where(inside, out, 0.0)
    return out.reshape(np.shape(pts)[:-1])


def segment_clearance_m(grid: OccupancyGrid, a_xy: Sequence[float], b_xy: Sequence[float],
                        search_m: float = 2.0) -> float:
    """Smallest distance (m) from the segment a→b (map frame) to any occupied cell's square,
    looking at most ``search_m`` around the segment (returns ``search_m`` when nothing is
    that close, 0 when the segment enters an obstacle cell).

    Exact: two disjoint convex sets are closest at a vertex of one of them, so the distance
    is the least of the endpoint-to-box and box-corner-to-segment distances, after a slab
    test for crossings.  A point robot's line of sight (:func:`line_of_sight`) is not
    enough for a round body: a segment through free cells may graze an obstacle's corner.
    """
    ax, ay = float(a_xy[0]), float(a_xy[1])
    bx, by = float(b_xy[0]), float(b_xy[1])
    res = grid.resolution_m
    ox, oy = grid.origin_xy_m
    # candidate cells in the segment's bounding box grown by search_m
    c0 = max(0, int(math.floor((min(ax, bx) - search_m - ox) / res)))
    c1 = min(grid.cols - 1, int(math.floor((max(ax, bx) + search_m - ox) / res)))
    rlo = grid.rows - 1 - int(math.floor((max(ay, by) + search_m - oy) / res))
    rhi = grid.rows - 1 - int(math.floor((min(ay, by) - search_m - oy) / res))
    r0, r1 = max(0, rlo), min(grid.rows - 1, rhi)
    if c0 > c1 or r0 > r1:
        return search_m
    sub = grid.occupied[r0:r1 + 1, c0:c1 + 1]
    rr, cc = np.nonzero(sub)
    if len(rr) == 0:
        return search_m
    rr = rr + r0
    cc = cc + c0
    x0 = ox + cc * res
    x1 = x0 + res
    y0 = oy + (grid.rows - 1 - rr) * res
    y1 = y0 + res
    dx, dy = bx - ax, by - ay
    # slab test: does the segment enter a box?
    def slab(a0, d, lo_edge, hi_edge):
        if d != 0:
            t0, t1 = (lo_edge - a0) / d, (hi_edge - a0) / d
            return np.minimum(t0, t1), np.maximum(t0, t1)
        inside = (a0 >= lo_edge) & (a0 <= hi_edge)
        return np.where(inside, -np.inf, np.inf), np.where(inside, np.inf, -np.inf)

    lx, hx = slab(ax, dx, x0, x1)
    ly, hy = slab(ay, dy, y0, y1)
    tmin = np.maximum(np.maximum(lx, ly), 0.0)
    tmax = np.minimum(np.minimum(hx, hy), 1.0)
    if np.any(tmin <= tmax):
        return 0.0

    def point_box(px, py):
        ddx = np.maximum(np.maximum(x0 - px, 0.0), px - x1)
        ddy = np.maximum(np.maximum(y0 - py, 0.0), py - y1)
        return np.hypot(ddx, ddy)

    best = np.minimum(point_box(ax, ay), point_box(bx, by))
    seg2 = dx * dx + dy * dy
    for cx, cy in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
        if seg2 > 0:
            t = np.clip(((cx - ax) * dx + (cy - ay) * dy) / seg2, 0.0, 1.0)
        else:
            t = np.zeros_like(cx)
        best = np.minimum(best, np.hypot(ax + t * dx - cx, ay + t * dy - cy))
    return float(min(search_m, best.min()))


def taut_indices(n: int, clear: Callable[[int, int], bool]) -> list[int]:
    """Greedy string-pulling over points 0..n-1: from each kept point ``i`` the farthest later
    point ``j`` with ``clear(i, j)`` is kept next.  Consecutive points are always kept (so the
    result is never worse than the input); the first and last stay."""
    if n <= 2:
        return list(range(n))
    out = [0]
    i = 0
    while i < n - 1:
        j = n - 1
        while j > i + 1 and not clear(i, j):
            j -= 1
        out.append(j)
        i = j
    return out


def pull_taut(xy: np.ndarray, clear: Callable[[np.ndarray, np.ndarray], bool]) -> np.ndarray:
    """:func:`taut_indices` on a polyline ``xy`` (n, 2) (m), ``clear(a, b)`` judging the
    straight segment a-b; consecutive duplicates are dropped first."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) > 1:
        keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-9])
        keep[-1] = True
        xy = xy[keep]
        if len(xy) > 1 and math.dist(xy[-1], xy[-2]) <= 1e-9:
            xy = np.delete(xy, -2, axis=0)
    return xy[taut_indices(len(xy), lambda i, j: clear(xy[i], xy[j]))]


def shorten_with_clearance(grid: OccupancyGrid, path: Sequence[Cell], clearance_m: float) -> list[Cell]:
    """Greedy string-pulling of a cell path where every new segment keeps a round body of
    radius ``clearance_m`` off every obstacle of ``grid`` (see :func:`segment_clearance_m`).
    Consecutive raw cells are always kept, so the result is never worse than the input."""
    pts = [(int(r), int(c)) for r, c in path]
    if len(pts) <= 2:
        return pts
    xy = grid.cells_center_xy(np.asarray(pts))
    search = clearance_m + grid.resolution_m
    return [pts[k] for k in taut_indices(
        len(pts), lambda i, j: segment_clearance_m(grid, xy[i], xy[j], search_m=search) >= clearance_m)]


#: Fillet arcs are drawn with a vertex every this many radians (the follower cuts such
#: gentle vertices smoothly; each is checked for clearance as a chord).
FILLET_STEP_RAD = math.radians(10.0)


def fillet_corners(xy: np.ndarray, radius_m: float, clear: Callable[[np.ndarray, np.ndarray], bool],
                   radii_factors: Sequence[float] = (1.5, 1.2, 1.0)) -> np.ndarray:
    """Curvature-bounded smoothing of a polyline for a rover that cannot turn in place:
    each interior vertex becomes a circular arc tangent to both segments (a fillet) of
    radius ``radius_m`` times the first of ``radii_factors`` whose arc fits (its tangent
    points within half of each segment; the whole of a segment at the path's ends) and
    whose chords, and the straight pieces joining them, are all ``clear(a, b)``.  Arc
    radius never drops below ``radius_m``, so the path's curvature is at most 1 / radius_m
    wherever a fillet was placed; a vertex no fillet fits is kept as it is (the follower
    drives such a corner with a reverse manoeuvre).  A vertex that turns by at most
    ``FILLET_STEP_RAD`` (one step of an arc) is kept too: filleting a filleted path again
    changes nothing, where it had doubled its arcs' points each time (a run with many detours
    re-fillets the path ahead on every one).  The first and last points are kept."""
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(pts) < 3 or not radius_m > 0:
        return pts.copy()
    out = [pts[0]]
    seg_len = np.hypot(*np.diff(pts, axis=0).T)
    for i in range(1, len(pts) - 1):
        a, b, c = out[-1], pts[i], pts[i + 1]
        u, w = b - a, c - b
        lu, lw = float(np.hypot(*u)), float(np.hypot(*w))
        if lu < 1e-9 or lw < 1e-9:
            continue
        u, w = u / lu, w / lw
        turn = math.acos(max(-1.0, min(1.0, float(np.dot(u, w)))))
        if turn <= FILLET_STEP_RAD + 1e-9:
            out.append(b)      # a step of an arc already (a path filleted again must not grow)
            continue
        room_in = lu if i == 1 else min(lu, 0.5 * float(seg_len[i - 1]))
        room_out = lw if i == len(pts) - 2 else 0.5 * lw
        arc = None
        for f in radii_factors:
            r = radius_m * max(1.0, f)
            t = r * math.tan(0.5 * turn)
            if t > min(room_in, room_out) + 1e-9 or turn > math.pi - 1e-3:
                continue
            p_in, p_out = b - t * u, b + t * w
            side = math.copysign(1.0, u[0] * w[1] - u[1] * w[0])     # +1: a left turn
            centre = p_in + side * r * np.array([-u[1], u[0]])
            a0 = math.atan2(p_in[1] - centre[1], p_in[0] - centre[0])
            n = max(1, math.ceil(turn / FILLET_STEP_RAD))
            cand = [centre + r * np.array([math.cos(a0 + side * turn * k / n), math.sin(a0 + side * turn * k / n)])
                    for k in range(n + 1)]
            cand[0], cand[-1] = p_in, p_out
            chain = [a] + cand + [c]
            if all(clear(chain[k], chain[k + 1]) for k in range(len(chain) - 1)):
                arc = cand
                break
        if arc is None:
            out.append(b)
        else:
            out.extend(arc)
    out.append(pts[-1])
    res = np.asarray(out, dtype=float)
    keep = np.concatenate([[True], np.hypot(*np.diff(res, axis=0).T) > 1e-9])
    return res[keep]
