import math

import numpy as np
import pytest

from iaco_onboard.grid import (DIRECTIONS, MoveRule, OccupancyGrid, inflate, line_of_sight, move_mask,
                               step_allowed, validate_path)


def ascii_grid(text: str) -> OccupancyGrid:
    rows = [ln.strip() for ln in text.strip().splitlines()]
    return OccupancyGrid(np.array([[ch == "#" for ch in r] for r in rows]))


def test_cell_numbers_eq1_square_hand_worked():
    g = OccupancyGrid(np.zeros((20, 20), bool))
    # L = 1 is the top-left; Eq 1: x = mod(1,20)-0.5 = 0.5, y = 20+0.5-ceil(1/20) = 19.5
    assert g.cell_number((0, 0)) == 1
    assert g.cell_center_xy((0, 0)) == (0.5, 19.5)
    # L = 400 bottom-right: mod(400,20)=0 -> x=-0.5 -> N-0.5 = 19.5; y = 20.5-20 = 0.5
    assert g.cell_number((19, 19)) == 400
    assert g.number_center_xy(400) == (19.5, 0.5)
    # L = 21 is row 1, col 0: x = 0.5, y = 20.5 - 2 = 18.5
    assert g.cell_from_number(21) == (1, 0)
    assert g.number_center_xy(21) == (0.5, 18.5)
    for L in (1, 20, 21, 37, 381, 400):
        x = L % 20 - 0.5
        x = 20 - 0.5 if x == -0.5 else x
        y = 20 + 0.5 - math.ceil(L / 20)
        assert g.number_center_xy(L) == (x, y)


def test_cell_numbers_non_square():
    g = OccupancyGrid(np.zeros((3, 5), bool))  # 3 rows, 5 cols
    assert g.cell_number((0, 4)) == 5
    assert g.cell_number((1, 0)) == 6
    assert g.cell_number((2, 4)) == 15
    # centre of cell 7 = (row 1, col 1): x = 1.5, y = rows - 1 - 0.5 = 1.5
    assert g.number_center_xy(7) == (1.5, 1.5)
    assert g.number_center_xy(15) == (4.5, 0.5)
    with pytest.raises(ValueError):
        g.cell_from_number(16)
    with pytest.raises(ValueError):
        g.cell_number((3, 0))


def test_xy_cell_round_trip_with_resolution_and_origin():
    g = OccupancyGrid(np.zeros((4, 7), bool), resolution_m=0.25, origin_xy_m=(-1.0, 2.0))
    for r in range(4):
        for c in range(7):
            x, y = g.cell_center_xy((r, c))
            assert g.xy_to_cell(x, y) == (r, c)
    assert g.cell_center_xy((3, 0)) == (-1.0 + 0.125, 2.0 + 0.125)
    assert np.allclose(g.cells_center_xy(np.array([[3, 0], [0, 6]])), [[-0.875, 2.125], [0.625, 2.875]])


SQUEEZE = """
.#.
#..
...
"""


@pytest.mark.parametrize("rule,expected", [
    ("cornercut", True), ("nosqueeze", False), ("strict", False), ("4conn", False)])
def test_diagonal_between_two_obstacles(rule, expected):
    g = ascii_grid(SQUEEZE)
    assert step_allowed(g, (0, 0), (1, 1), rule) is expected
    assert bool(move_mask(g.occupied, rule)[0, 0, DIRECTIONS.index((1, 1))]) is expected


ONE_SIDE = """
.#.
...
...
"""


@pytest.mark.parametrize("rule,expected", [
    ("cornercut", True), ("nosqueeze", True), ("strict", False), ("4conn", False)])
def test_diagonal_past_one_obstacle(rule, expected):
    g = ascii_grid(ONE_SIDE)
    assert step_allowed(g, (0, 0), (1, 1), rule) is expected
    assert bool(move_mask(g.occupied, rule)[0, 0, 3]) is expected


@pytest.mark.parametrize("rule", [m.value for m in MoveRule])
def test_orthogonal_and_bounds(rule):
    g = ascii_grid(ONE_SIDE)
    mask = move_mask(g.occupied, rule)
    assert mask.shape == (3, 3, 8)
    assert not mask[0, 0, 0]            # north of the top row: out of bounds
    assert not mask[0, 0, 2]            # east into an obstacle
    assert mask[0, 0, 4]                # south, free
    assert not mask[0, 1].any()         # from an obstacle nothing is legal
    assert validate_path(g, [(0, 0), (1, 0), (1, 1), (1, 2), (0, 2)], rule) is None
    assert validate_path(g, [(0, 0), (0, 1)], rule) is not None
    assert validate_path(g, [(0, 0), (2, 0)], rule) is not None


def test_inflate():
    occ = np.zeros((7, 7), bool)
    occ[3, 3] = True
    g = OccupancyGrid(occ)
    assert (inflate(g, 0.5).occupied == occ).all()      # half a cell: unchanged
    one = inflate(g, 1.0).occupied                       # orthogonal neighbours (gap 0.5 < 1)
    assert one[2, 3] and one[3, 2] and one[4, 3] and one[3, 4]
    assert one[2, 2]                                     # diagonal gap 0.707 < 1
    assert not one[1, 3]                                 # gap 1.5
    assert one.sum() == 9
    with pytest.raises(ValueError):
        inflate(g, -1.0)


def test_subdivided_keeps_geometry_and_opens_gaps_map_cells_seal():
    g = OccupancyGrid(np.array([[True, False, False], [False, False, False]]), 2.0, (10.0, -4.0))
    f = g.subdivided(2)
    assert f.shape == (4, 6) and f.resolution_m == 1.0 and f.origin_xy_m == g.origin_xy_m
    assert f.size_m == g.size_m
    assert f.occupied[:2, :2].all() and f.occupied.sum() == 4
    for cell in [(0, 0), (1, 2), (3, 5)]:     # every fine cell lies inside the map cell it came from
        assert g.xy_to_cell(*f.cell_center_xy(cell)) == (cell[0] // 2, cell[1] // 2)
    assert g.subdivided(1) is g
    for bad in (0, 1.5, -2):
        with pytest.raises(ValueError, match="subdivision"):
            g.subdivided(bad)
    # a wall row and, 1 m below it, a keep-out: inflated by 0.6 m the map's cell centres
    # next to the wall are blocked, but half cells 0.75 m off the wall are free
    wall = OccupancyGrid(np.array([[True] * 4, [False] * 4, [False] * 4]))
    assert inflate(wall, 0.6).occupied[1].all()
    assert not inflate(wall.subdivided(2), 0.6).occupied[3].any()


def test_line_of_sight():
    g = ascii_grid("""
....
.#..
....
""")
    assert line_of_sight(g, (0, 0), (0, 3))
    assert not line_of_sight(g, (0, 0), (2, 2))          # through the obstacle's centre
    assert not line_of_sight(g, (0, 0), (1, 1))
    assert not line_of_sight(g, (0, 2), (2, 0))          # grazes the obstacle at a corner
    assert line_of_sight(g, (2, 0), (2, 3))
    assert not line_of_sight(g, (0, 0), (0, 4))          # out of bounds end


# ---------------------------------------------------------------- body clearance
def _ascii(rows: str):
    from iaco_onboard.grid import OccupancyGrid
    lines = [ln.strip() for ln in rows.strip().splitlines()]
    return OccupancyGrid(np.array([[ch == "#" for ch in ln] for ln in lines]), 1.0)


def test_segment_clearance_is_exact_for_walls_corners_and_crossings():
    from iaco_onboard.grid import segment_clearance_m
    g = _ascii("""
        ...
        .#.
        ...
    """)  # the obstacle square spans x 1..2, y 1..2
    assert segment_clearance_m(g, (0.5, 2.5), (2.5, 2.5)) == pytest.approx(0.5)   # along the top row
    assert segment_clearance_m(g, (0.5, 0.5), (0.5, 2.5)) == pytest.approx(0.5)   # down the left column
    assert segment_clearance_m(g, (0.5, 2.5), (2.5, 0.5)) == 0.0                  # through the obstacle
    assert segment_clearance_m(g, (0.5, 1.5), (1.5, 2.5)) == 0.0                  # touches its corner (1, 2)
    # the line x + y = 4.4 passes the corner (2, 2) at |2 + 2 - 4.4| / sqrt(2)
    assert segment_clearance_m(g, (1.9, 2.5), (2.5, 1.9)) == pytest.approx(0.4 / math.sqrt(2), abs=1e-12)
    assert segment_clearance_m(g, (0.5, 2.5), (0.5, 2.5)) == pytest.approx(math.hypot(0.5, 0.5))  # a point


def test_shorten_with_clearance_keeps_a_round_body_off_corners():
    from iaco_onboard.grid import line_of_sight, segment_clearance_m, shorten_with_clearance
    g = _ascii("""
        ....
        ....
        ..#.
        ....
    """)
    path = [(0, 2), (1, 2), (1, 3), (2, 3), (3, 3)]
    wide = shorten_with_clearance(g, path, 0.5)
    xy = g.cells_center_xy(np.array(wide))
    for a, b, ca, cb in zip(xy, xy[1:], wide, wide[1:]):
        if max(abs(ca[0] - cb[0]), abs(ca[1] - cb[1])) > 1:  # a shortcut, not a raw step
            assert segment_clearance_m(g, a, b) >= 0.5
    assert wide[0] == (0, 2) and wide[-1] == (3, 3)
    # (0,2) -> (2,3) is a clear line of sight for a point but passes 0.22 m from the
    # obstacle's corner: a 0.5 m body must not take that shortcut, a point robot does
    assert line_of_sight(g, (0, 2), (2, 3))
    assert segment_clearance_m(g, *g.cells_center_xy(np.array([(0, 2), (2, 3)]))) < 0.5
    assert ((0, 2), (2, 3)) not in set(zip(wide, wide[1:]))
    thin = shorten_with_clearance(g, path, 0.2)
    assert ((0, 2), (2, 3)) in set(zip(thin, thin[1:]))


def test_pull_taut_keeps_ends_drops_duplicates_and_only_takes_clear_shortcuts():
    from iaco_onboard.grid import pull_taut
    xy = np.array([[0, 0], [0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [2, 2]], dtype=float)
    everything = pull_taut(xy, lambda a, b: True)
    assert everything.tolist() == [[0, 0], [2, 2]]
    nothing = pull_taut(xy, lambda a, b: False)
    assert nothing.tolist() == [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2]]
    # shortcuts only along an axis: the corner at (2, 0) stays
    axis = pull_taut(xy, lambda a, b: a[0] == b[0] or a[1] == b[1])
    assert axis.tolist() == [[0, 0], [2, 0], [2, 2]]


def test_points_clearance_agrees_with_the_segment_clearance_of_each_point():
    """The vectorised point form (the evasion layer's rollouts) and the segment form (paths)
    measure the same distance to the occupied squares; outside the map it is 0."""
    from iaco_onboard.grid import points_clearance_m, segment_clearance_m
    occ = np.zeros((6, 6), dtype=bool)
    occ[2, 2] = occ[2, 3] = occ[4, 0] = True
    g = OccupancyGrid(occ)
    pts = np.random.default_rng(7).uniform(0.0, 6.0, (200, 2))
    got = points_clearance_m(g, pts, 1.5)
    want = [segment_clearance_m(g, q, q, search_m=1.5) for q in pts]
    assert got == pytest.approx(want, abs=1e-9)
    assert points_clearance_m(g, np.array([[-0.1, 3.0], [3.0, 6.2]]), 1.5).tolist() == [0.0, 0.0]
