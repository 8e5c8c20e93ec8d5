"""Case 3 detours (iaco_onboard/collision/detour.py) on the paper map: blocking, sub-goals, grids, cache.

The paper's 20x20 grid, 1 m cells: cell 212 = (row 10, col 11), 233 = (11, 12); DO_S1
reciprocates on P1 = 229..237 (row 11, cols 8..16, L_DO = 8 m); DO_S2 on
P2 = 170, 191, 212, 233 (the diagonal the rover drives).  Dr = Do = 1, V_R = V_DO = 1.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from iaco_onboard.collision.executive import CollisionExecutive
from iaco_onboard.collision.detour import DETOUR_FAR_END_EXTEND_M
from iaco_onboard.grid import OccupancyGrid
from iaco_onboard.safety import Action
from iaco_onboard.tracker import Track

from paper_grid import SQ2, planner


def test_a_frontal_detour_on_the_paper_map_rejoins_beyond_the_routes_band():
    """paper_frontal: DO_S2 learned on 170..212 (one cell short of its real end, 233) and coming
    at the rover at 86.  On the roomy detour base the whole blocked route seals the map, so the
    detour falls back to blocking only the obstacle's stretch — and then used to rejoin at 233,
    the route's (extended) end, where the rover waited and backed off in the band for minutes.
    Its sub-goal must lie off the band."""
    from pathlib import Path
    from iaco_onboard.grid import inflate
    from iaco_onboard.maps import load_map
    m = load_map(Path(__file__).resolve().parents[3] / "configs" / "maps" / "paper_diag20.txt")
    static = m.grid if hasattr(m, "grid") else m
    grid = inflate(static, 0.5)
    ex = CollisionExecutive(detour_planner=planner)
    ex.detour_body_clearance_m = 0.5
    ex.detour_base_grid = inflate(static, 0.7)
    n = lambda k: grid.number_center_xy(k)  # noqa: E731
    path = [n(k) for k in (107, 128, 149, 170, 191, 212, 233, 254, 275, 296, 317, 338, 359, 380)]
    a, b = n(170), n(212)
    do_s2 = Track(1, *n(191), -1 / SQ2, 1 / SQ2, 1.0, 1.0, 0.0, 10, (b, a), True, -8.0, 1.0, (a, b))
    d = ex.step(0.0, *n(86), path, grid, [do_s2])
    assert (d.action, d.case) == (Action.DETOUR, 3), d.reason
    end = np.asarray(d.detour_xy[-1])
    far_end = np.asarray(b) + DETOUR_FAR_END_EXTEND_M * (np.asarray(b) - a) / math.dist(a, b)
    assert math.dist(end, far_end) >= 1.0 - 1e-9 and grid.cell_number(grid.xy_to_cell(*end)) != 233, d.detour_xy


def _paper_frontal_detour_setup():
    """paper_diag20 with DO_S2 at 191 coming at a rover standing at 86, its route learned
    0.15 m past both cell centres (170, 233) as the tracker learns it (the centres it turned
    at lie a little beyond them), and an executive built as the runtime builds it."""
    from pathlib import Path
    from iaco_onboard.grid import inflate
    from iaco_onboard.maps import load_map
    m = load_map(Path(__file__).resolve().parents[3] / "configs" / "maps" / "paper_diag20.txt")
    static = m.grid if hasattr(m, "grid") else m
    grid = inflate(static, 0.5)
    n = grid.number_center_xy
    path = [n(k) for k in (107, 128, 149, 170, 191, 212, 233, 254, 275, 296, 317, 338, 359, 380)]
    a0, b0 = np.asarray(n(170)), np.asarray(n(233))
    u = (b0 - a0) / np.linalg.norm(b0 - a0)
    a, b = tuple(a0 - 0.15 * u), tuple(b0 + 0.15 * u)

    def executive(fine: bool) -> CollisionExecutive:
        ex = CollisionExecutive(detour_planner=planner)
        ex.detour_body_clearance_m = 0.6
        ex.detour_base_grid = inflate(static, 0.6)
        if fine:
            ex.detour_fine_grid = inflate(static.subdivided(2), 0.6)
            ex.static_grid = static
        return ex

    return static, grid, n, path, a, b, executive


def _polyline_length(pts) -> float:
    return float(np.sum(np.hypot(*np.diff(np.asarray(pts, dtype=float), axis=0).T)))


def test_a_frontal_detour_on_finer_cells_takes_the_gap_map_cells_seal():
    """paper_frontal: between the wall block above row 6 and the route's start near 170 the
    rover's centre has a 0.8 m wide corridor (0.6 m off the wall, 1 m off the route), but no
    map-cell centre lies in it: on map cells the detour goes 25 m round the block (and its
    fallback, which blocks only the obstacle's stretch, came 0.9 m from the route), or, as
    that long way meets the obstacle coming back on the rover model, none is taken.  On half
    cells it takes the gap, about 14.5 m, keeping (Dr + Do)/2 off the route and Dr/2 + 0.1 m
    off the walls on every segment after shortening."""
    from iaco_onboard.grid import point_segment_distance
    from iaco_onboard.grid import segment_clearance_m
    static, grid, n, path, a, b, executive = _paper_frontal_detour_setup()
    do_s2 = Track(1, *n(191), -1 / SQ2, 1 / SQ2, 1.0, 1.0, 0.0, 10, (b, a), True, -8.0, 1.0, (a, b))
    coarse = executive(False).step(0.0, *n(86), path, grid, [do_s2])
    fine = executive(True).step(0.0, *n(86), path, grid, [do_s2])
    assert coarse.action in (Action.DETOUR, Action.WAIT) and fine.action is Action.DETOUR, (coarse.reason, fine.reason)
    if coarse.action is Action.DETOUR:
        assert _polyline_length([n(86)] + list(coarse.detour_xy)) > 20.0
    fine_pts = [n(86)] + list(fine.detour_xy)
    assert _polyline_length(fine_pts) < 16.0, fine.detour_xy
    assert len(fine.detour_xy) <= 8                     # shortened, not a staircase of half cells
    assert float(point_segment_distance(np.asarray(fine_pts), a, b).min()) >= 1.0
    for p, q in zip(fine.detour_xy[:-1], fine.detour_xy[1:]):
        assert segment_clearance_m(static, p, q) >= 0.6 - 1e-9, (p, q)


def test_a_detour_for_one_hypothesis_keeps_off_the_routes_of_the_others():
    """A coasting DO_S2 has two hypotheses: its learned route 170..233 and the stretch seen
    this time, 170..191 (it may turn where it was last seen).  A detour planned for the short
    one used to rejoin the path 0.2 m from the real route (HIL paper_frontal, a sub-goal at
    the route's end: the rover met the obstacle there and backed out 5 m); it must keep off
    every hypothesis' route."""
    from iaco_onboard.grid import point_segment_distance
    static, grid, n, path, a, b, executive = _paper_frontal_detour_setup()

    tr = Track(1, *n(191), -1 / SQ2, 1 / SQ2, 1.0, 1.0, 0.0, 10, (b, a), True, -8.0, 1.0, (a, b),
               route_seen=(a, n(191)), coasting=True)
    d = executive(True).step(0.0, *n(86), path, grid, [tr])
    assert d.action is Action.DETOUR, d.reason
    assert float(point_segment_distance(np.asarray([n(86)] + list(d.detour_xy)), a, b).min()) >= 1.0
    old = executive(True)
    plan = old.detours.plan
    old.detours.plan = lambda sc, ob, s_end, block_cells=(): plan(sc, replace(ob, siblings=()), s_end, block_cells)
    old = old.step(0.0, *n(86), path, grid, [tr])
    assert old.action is Action.DETOUR
    assert float(point_segment_distance(np.asarray(old.detour_xy[-1:]), a, b).min()) < 1.0   # the bug, shown


def test_a_detour_is_planned_once_for_the_same_blocked_grid():
    """While a WAIT hold stands, every scan re-plans the detour it will not take; with the
    same blocked grid, start and sub-goal the planner is not run again."""
    static, grid, n, path, a, b, executive = _paper_frontal_detour_setup()
    calls = []
    ex = executive(True)
    ex.detour_planner = lambda g, s, t: calls.append((s, t)) or planner(g, s, t)
    do_s2 = Track(1, *n(191), -1 / SQ2, 1 / SQ2, 1.0, 1.0, 0.0, 10, (b, a), True, -8.0, 1.0, (a, b))
    first = ex.step(0.0, *n(86), path, grid, [do_s2])
    k = len(calls)
    assert k >= 1 and first.action is Action.DETOUR
    again = ex.step(0.1, *n(86), path, grid, [do_s2])
    assert len(calls) == k and again.detour_xy == first.detour_xy
    b2 = (b[0] - 0.2, b[1] + 0.2)                                  # the route learned shorter: another grid
    shorter = Track(1, *n(191), -1 / SQ2, 1 / SQ2, 1.0, 1.0, 0.0, 10, (b2, a), True, -8.0, 1.0, (a, b2))
    assert ex.step(0.2, *n(86), path, grid, [shorter]).action is Action.DETOUR
    assert len(calls) > k


def test_a_fine_detour_grid_is_matched_by_cell_counts_not_float_sizes():
    """12 cells of 0.1 m in thirds: 36 x (0.1 / 3) m is not 12 x 0.1 m in floats, and the fine
    grid used to be ignored for it; another origin is another map."""
    from iaco_onboard.collision.detour import _same_extent
    g = OccupancyGrid(np.zeros((5, 12), dtype=bool), 0.1, (0.3, -0.2))
    assert g.subdivided(3).size_m != g.size_m
    assert _same_extent(g.subdivided(3), g) and _same_extent(g, g.subdivided(3)) and _same_extent(g, g)
    assert not _same_extent(OccupancyGrid(np.zeros((5, 12), dtype=bool), 0.1, (0.4, -0.2)).subdivided(3), g)
    assert not _same_extent(OccupancyGrid(np.zeros((5, 13), dtype=bool), 0.1, (0.3, -0.2)).subdivided(3), g)


def test_a_detour_beside_the_route_that_the_passage_test_would_hold_is_planned_off_the_band(monkeypatch):
    """Open map, the path along row 10, a head-on track reciprocating on row 10 (cols 6..13).
    A detour keeping only the clearance (1 m) off the route runs beside it on row 9, where the
    obstacle going to and fro passes the rover 1 m off: the joint passage test would hold it
    at the band's edge, as in a campaign run that waited there for 100 s.  Driven on the rover
    model it is rejected, and the detour keeps the band (clearance + wait_margin_m) off the
    route; with that check switched off it comes within the band."""
    from iaco_onboard.collision.detour import Detours
    from iaco_onboard.collision.params import ExecutiveParams
    from iaco_onboard.grid import point_segment_distance
    from paper_grid import G, track
    row = lambda k: G.cell_center_xy((10, k))  # noqa: E731
    path = [row(k) for k in range(4, 19)]
    a, b = row(6), row(13)
    band = ExecutiveParams().band_m(1.0)

    def closest(d) -> float:   # of the waypoints (a coarse detour's shortcuts check the static map only)
        return float(point_segment_distance(np.asarray(d.detour_xy), a, b).min())

    obstacle = track(1, row(12), (-1.0, 0.0), (b, a))
    d = CollisionExecutive(detour_planner=planner).step(0.0, *row(3), path, G, [obstacle])
    assert d.action is Action.DETOUR, d.reason
    assert closest(d) >= band - 1e-6, d.detour_xy
    monkeypatch.setattr(Detours, "_held", staticmethod(lambda sc, ob, xy: None))
    loose = CollisionExecutive(detour_planner=planner).step(0.0, *row(3), path, G, [obstacle])
    assert loose.action is Action.DETOUR and 1.0 - 1e-6 <= closest(loose) < band, loose.detour_xy
