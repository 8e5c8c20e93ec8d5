"""Geometry (iaco_onboard/collision/geometry.py): R_s, the paper's intersection points and stretches.

The paper's 20x20 grid, 1 m cells: cell 212 = (row 10, col 11), 233 = (11, 12); DO_S1
reciprocates on P1 = 229..237 (row 11, cols 8..16, L_DO = 8 m); DO_S2 on
P2 = 170, 191, 212, 233 (the diagonal the rover drives).  Dr = Do = 1, V_R = V_DO = 1.
"""

from __future__ import annotations

import numpy as np
import pytest

from iaco_onboard.collision.geometry import Polyline, find_intersections, path_cells

from paper_grid import G, SQ2, c, P1, path_from


def test_intersection_definitions():
    poly = Polyline(np.array([c(212)] + path_from(212)))
    side = find_intersections(G, poly, *P1)
    assert [i.kind for i in side] == ["crossing"]
    assert G.cell_number(G.xy_to_cell(*side[0].c_xy[0])) == 233
    assert side[0].s_start_m == pytest.approx(SQ2)
    poly = Polyline(np.array([c(128)] + path_from(128)))
    front = find_intersections(G, poly, c(170), c(233))
    assert [i.kind for i in front] == ["along"]
    ends = [G.cell_number(G.xy_to_cell(*p)) for p in front[0].c_xy]
    assert ends == [170, 233]


def test_path_cells_are_the_supercover_in_path_order():
    poly = Polyline(np.array([c(212), c(233)]))
    cells = [G.cell_number(x) for x, _, _ in path_cells(G, poly)]
    assert cells[0] == 212 and cells[-1] == 233 and set(cells) == {212, 213, 232, 233}
    core = [G.cell_number(x) for x, _, k in path_cells(G, poly) if k]
    assert core == [212, 233]
