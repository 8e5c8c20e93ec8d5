"""One scan as every test of the executive sees it (a small frozen context).

Map frame (m), vehicle clock (s).  ``poly`` is the polyline ``[rover, path[0], path[1],
...]`` (arc length from the rover), ``path_cells`` its R_s (:func:`.geometry.path_cells`),
``pts`` the remaining waypoints alone (``poly`` without the rover), ``grid`` the planning
grid (the static map inflated by Dr/2), ``v_r`` V_R (m/s), ``gate_stop_xy`` the unmapped
return the safety gate holds the rover for ahead (None: it does not).  :meth:`Scene.drive` is the
follower's drive along ``poly`` (:func:`.rover.drive_path`), computed once per start speed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..grid import Cell, OccupancyGrid
from .geometry import XY, Polyline
from .params import CollisionModel
from .rover import Drive, drive_path


def cell_label(grid: OccupancyGrid, cell: Cell) -> str:
    """A cell as the reasons name it: its paper number, or (row, col) off the grid."""
    return f"cell {grid.cell_number(cell)}" if grid.in_bounds(cell) else f"cell {cell}"


@dataclass(frozen=True)
class Scene:
    now_s: float
    rover: XY
    poly: Polyline
    path_cells: list
    pts: np.ndarray
    grid: OccupancyGrid
    v_r: float
    params: CollisionModel
    gate_stop_xy: XY | None = None
    _drives: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def at(self) -> str:
        """The rover's cell, as the reasons name it."""
        return cell_label(self.grid, self.grid.xy_to_cell(*self.rover))

    def drive(self, v0_m_s: float) -> Drive:
        """:func:`drive_path` along ``poly`` from ``v0_m_s`` up to V_R, once per start speed."""
        key = float(v0_m_s)
        hit = self._drives.get(key)
        if hit is None:
            hit = self._drives[key] = drive_path(self.poly, v0_m_s, self.v_r, self.params)
        return hit
