import dataclasses

import numpy as np
import pytest

from iaco_onboard.grid import OccupancyGrid, validate_path
from iaco_onboard.maps import load_literature
from iaco_onboard.planners import aco
from iaco_onboard.planners.base import PlanStatus, Termination

QUICK = aco.AcoParams(ants=20, iterations=8)


def test_valid_paths_on_every_literature_map(maps_dir, literature_index):
    misses = []
    for row in literature_index:
        grid = load_literature(maps_dir / "literature" / row["file"]).grid
        res = aco.plan(grid, row["start"], row["goal"], "strict", QUICK, rng=2)
        if res.status is PlanStatus.NO_PATH and grid.occupied.size <= 100 * 100:
            # hard maps: the paper's full colony (M = 50) for longer
            res = aco.plan(grid, row["start"], row["goal"], "strict", dataclasses.replace(QUICK, ants=50, iterations=40), rng=2)
        if res.status is PlanStatus.NO_PATH and row["octile_strict"] != "-":
            # classic AS's tabu ants can miss the goal on mazes: a finding, not a crash
            assert "no ant reached" in res.message
            misses.append(row["file"])
            continue
        if row["octile_strict"] == "-":
            assert not res.path, row["file"]
            continue
        assert res.status is PlanStatus.OK, (row["file"], res.message)
        assert validate_path(grid, res.path, "strict") is None
        assert res.path[0] == row["start"] and res.path[-1] == row["goal"]
    assert len(misses) <= 10, misses  # 7 of 87 at the time of writing (big or maze-like maps)
    assert not {"winsleo_traditional_map1.txt", "winsleo_improved_map2.txt", "classic_textbook_yiqun2.txt"} & set(misses)


def test_fixed_rho_and_shape():
    g = OccupancyGrid(np.zeros((5, 7), bool))
    res = aco.plan(g, (0, 0), (4, 6), params=QUICK, rng=0)
    assert {h.rho for h in res.history} == {0.5}
    assert res.extras["pheromone"].shape == (5, 7, 8)
    assert res.length == pytest.approx(2 + 4 * 2 ** 0.5)


def test_determinism_and_statuses():
    occ = np.zeros((6, 6), bool)
    occ[2:4, 2:4] = True
    g = OccupancyGrid(occ)
    a = aco.plan(g, (0, 0), (5, 5), params=QUICK, rng=9)
    b = aco.plan(g, (0, 0), (5, 5), params=dataclasses.replace(QUICK, seed=9))
    assert a.path == b.path and a.history == b.history
    assert aco.plan(g, (2, 2), (5, 5), params=QUICK).status is PlanStatus.START_OCCUPIED
    assert aco.plan(g, (0, 0), (3, 3), params=QUICK).status is PlanStatus.GOAL_OCCUPIED
    assert aco.plan(g, (0, 0), (6, 0), params=QUICK).status is PlanStatus.OUT_OF_BOUNDS
    wall = np.zeros((3, 3), bool)
    wall[:, 1] = True
    assert aco.plan(OccupancyGrid(wall), (0, 0), (0, 2), params=QUICK).status is PlanStatus.NO_PATH
    t = aco.plan(g, (0, 0), (5, 5), params=QUICK, termination=Termination(budget_s=0.0))
    assert t.status is PlanStatus.TIMEOUT


def test_rejects_bad_params():
    with pytest.raises(ValueError):
        aco.plan(OccupancyGrid(np.zeros((2, 2), bool)), (0, 0), (1, 1), params=aco.AcoParams(rho=1.5))
