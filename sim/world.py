"""The pybullet world built from a scenario (DIRECT mode unless ``gui``).

Bodies (all kinematic: mass 0, placed with ``resetBasePositionAndOrientation``; the sim
never calls ``stepSimulation`` — see :mod:`sim.rover` for why):

* static obstacles: boxes 1 m high, one per maximal rectangle of occupied cells (runs of
  cells in a row, merged with identical runs in the rows below), to cut the body count;
* the rover: a cylinder of diameter Dr and ``rover.height_m``;
* moving obstacles: cylinders of diameter Do and ``height_m``;
* no ground plane: nothing rests on anything and the horizontal lidar would never hit it.

Contacts (ground truth the planner can't see): every step, candidate bodies are picked by
exact 2-D distance (circle vs box / circle vs circle, numpy) and confirmed with
``getClosestPoints(rover, body, 0)``; a contact is a point with ``contactDistance < 0``,
its penetration ``-contactDistance`` (m), counted when above ``CONTACT_EPS_M`` (0.1 mm) so a
body of Dr = one cell grazing a wall it exactly touches is not a collision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as p

from .scenario import Scenario

BOX_HEIGHT_M = 1.0
CANDIDATE_MARGIN_M = 0.02
CONTACT_EPS_M = 1e-4  # touching within 0.1 mm is not a contact (Dr = 1 cell grazes walls)


def merge_rectangles(occupied: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Cover the occupied cells with disjoint rectangles (r0, c0, r1, c1), inclusive:
    runs in a row, extended downwards while the next row has the identical run."""
    occ = np.asarray(occupied, dtype=bool)
    rows, cols = occ.shape
    open_rects: dict[tuple[int, int], int] = {}  # (c0, c1) -> r0
    out = []
    for r in range(rows + 1):
        runs = set()
        if r < rows:
            c = 0
            while c < cols:
                if occ[r, c]:
                    c0 = c
                    while c + 1 < cols and occ[r, c + 1]:
                        c += 1
                    runs.add((c0, c))
                c += 1
        for key in list(open_rects):
            if key not in runs:
                out.append((open_rects.pop(key), key[0], r - 1, key[1]))
        for key in runs:
            open_rects.setdefault(key, r)
    return sorted(out)


@dataclass(frozen=True)
class Contact:
    """One rover contact at one step."""

    body: str
    kind: str               # "static" or "moving"
    penetration_m: float
    point_xy_m: tuple[float, float]


class World:
    """pybullet bodies + fast 2-D geometry for one scenario."""

    def __init__(self, scenario: Scenario, gui: bool = False):
        self.scenario = scenario
        self.gui = gui
        self.cid = p.connect(p.GUI if gui else p.DIRECT)
        if self.cid < 0:
            raise RuntimeError("pybullet connect failed")
        grid = scenario.grid
        res = grid.resolution_m
        ox, oy = grid.origin_xy_m
        self.rover_radius_m = scenario.rover_diameter_m / 2.0
        self.rover_height_m = scenario.world.rover.height_m
        # static boxes
        rects = merge_rectangles(grid.occupied)
        self.box_names: dict[int, str] = {}
        box_c, box_h = [], []
        for (r0, c0, r1, c1) in rects:
            cx = ox + (c0 + c1 + 1) / 2.0 * res
            cy = oy + (grid.rows - (r0 + r1 + 1) / 2.0) * res
            hx, hy = (c1 - c0 + 1) * res / 2.0, (r1 - r0 + 1) * res / 2.0
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[hx, hy, BOX_HEIGHT_M / 2],
                                           physicsClientId=self.cid)
            vis = -1
            if gui:
                vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[hx, hy, BOX_HEIGHT_M / 2],
                                          rgbaColor=[0.4, 0.4, 0.4, 1], physicsClientId=self.cid)
            bid = p.createMultiBody(0, shape, vis, [cx, cy, BOX_HEIGHT_M / 2], physicsClientId=self.cid)
            self.box_names[bid] = f"static:cells {grid.cell_number((r0, c0))}-{grid.cell_number((r1, c1))}"
            box_c.append((cx, cy))
            box_h.append((hx, hy))
        self.box_ids = np.array(list(self.box_names), dtype=np.int64)
        self.box_center = np.asarray(box_c, dtype=float).reshape(-1, 2)
        self.box_half = np.asarray(box_h, dtype=float).reshape(-1, 2)
        self.rects = rects
        # rover
        self.rover_id = self._cylinder(self.rover_radius_m, self.rover_height_m, [0.1, 0.3, 0.9, 1], gui)
        # moving obstacles
        self.obstacle_ids: list[int] = []
        self.obstacle_names: list[str] = []
        self.obstacle_radius = np.array([t.spec.diameter_m / 2 for t in scenario.tracks], dtype=float)
        self.obstacle_height = [t.spec.height_m for t in scenario.tracks]
        for t in scenario.tracks:
            self.obstacle_ids.append(self._cylinder(t.spec.diameter_m / 2, t.spec.height_m, [0.9, 0.2, 0.1, 1], gui))
            self.obstacle_names.append(t.spec.name)
        self.obstacle_xy = np.zeros((len(self.obstacle_ids), 2))
        self.rover_xy = np.array(scenario.start_xy_m, dtype=float)
        self._rover_pose: tuple[float, float, float] | None = None   # placed here, not yet in pybullet
        self._obstacles_dirty = False
        self._box_d: np.ndarray | None = None
        self._box_out: np.ndarray | None = None
        self._centre_d: tuple | None = None

    def _cylinder(self, radius: float, height: float, rgba, gui: bool) -> int:
        shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=height, physicsClientId=self.cid)
        vis = -1
        if gui:
            vis = p.createVisualShape(p.GEOM_CYLINDER, radius=radius, length=height, rgbaColor=rgba,
                                      physicsClientId=self.cid)
        return p.createMultiBody(0, shape, vis, [0, 0, height / 2], physicsClientId=self.cid)

    # ------------------------------------------------------------------ placement
    # Placements are kept here and pushed to pybullet only before a query that reads them
    # (``sync``: the lidar's ray test, the contact test): most steps need neither.
    def place_rover(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        self.rover_xy[:] = (x_m, y_m)
        self._rover_pose = (x_m, y_m, yaw_rad)
        self._box_d = None
        self._box_out = None
        if self.gui:
            self.sync()

    def place_obstacle(self, i: int, x_m: float, y_m: float) -> None:
        self.obstacle_xy[i] = (x_m, y_m)
        self._obstacles_dirty = True
        self._centre_d = None
        if self.gui:
            self.sync()

    def sync(self) -> None:
        """Push the placements made since the last sync to pybullet."""
        if self._rover_pose is not None:
            x_m, y_m, yaw_rad = self._rover_pose
            q = p.getQuaternionFromEuler([0, 0, yaw_rad])
            p.resetBasePositionAndOrientation(self.rover_id, [x_m, y_m, self.rover_height_m / 2], q,
                                              physicsClientId=self.cid)
            self._rover_pose = None
        if self._obstacles_dirty:
            for i, (x_m, y_m) in enumerate(self.obstacle_xy.tolist()):
                p.resetBasePositionAndOrientation(self.obstacle_ids[i], [x_m, y_m, self.obstacle_height[i] / 2],
                                                  [0, 0, 0, 1], physicsClientId=self.cid)
            self._obstacles_dirty = False

    # ------------------------------------------------------------------ geometry
    def _box_offsets(self) -> np.ndarray:
        """Per static box: |rover centre - box centre| - half extents (m), per axis."""
        if self._box_d is None:
            self._box_d = np.abs(self.box_center - self.rover_xy) - self.box_half
        return self._box_d

    def _box_outside_m(self) -> np.ndarray:
        """Per static box: distance (m) from the rover centre to the box (0 inside)."""
        if self._box_out is None:
            self._box_out = np.hypot(*np.maximum(self._box_offsets(), 0.0).T)
        return self._box_out

    def static_clearance_m(self) -> float:
        """Distance (m) from the rover's edge to the nearest static box (negative = overlap)."""
        if not len(self.box_center):
            return math.inf
        d = self._box_offsets()
        out = self._box_outside_m()
        inside = np.minimum(np.max(d, axis=1), 0.0)
        return float(np.min(out + inside)) - self.rover_radius_m

    def obstacle_center_distances_m(self) -> np.ndarray:
        """Centre distance (m) from the rover to each moving obstacle."""
        if not len(self.obstacle_xy):
            return np.zeros(0)
        if self._centre_d is None or self._centre_d[0] != tuple(self.rover_xy):
            self._centre_d = (tuple(self.rover_xy), np.hypot(*(self.obstacle_xy - self.rover_xy).T))
        return self._centre_d[1]

    def contacts(self) -> list[Contact]:
        """Contacts of the rover with any obstacle at the current placement."""
        out: list[Contact] = []
        cands: list[tuple[int, str, str]] = []
        if len(self.box_center):
            dist = self._box_outside_m()
            for k in np.nonzero(dist < self.rover_radius_m + CANDIDATE_MARGIN_M)[0]:
                bid = int(self.box_ids[k])
                cands.append((bid, self.box_names[bid], "static"))
        if len(self.obstacle_xy):
            cd = self.obstacle_center_distances_m()
            for i in np.nonzero(cd < self.rover_radius_m + self.obstacle_radius + CANDIDATE_MARGIN_M)[0]:
                cands.append((self.obstacle_ids[i], self.obstacle_names[i], "moving"))
        if cands:
            self.sync()
        for bid, name, kind in cands:
            pts = p.getClosestPoints(self.rover_id, bid, 0.0, physicsClientId=self.cid)
            if not pts:
                continue
            best = min(pts, key=lambda q: q[8])
            if best[8] < -CONTACT_EPS_M:
                out.append(Contact(name, kind, float(-best[8]), (float(best[5][0]), float(best[5][1]))))
        return out

    def close(self) -> None:
        if self.cid >= 0:
            try:
                p.disconnect(physicsClientId=self.cid)
            except p.error:  # already gone
                pass
            self.cid = -1
