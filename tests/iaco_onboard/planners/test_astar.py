import random

import pytest

from iaco_onboard.grid import MoveRule, validate_path
from iaco_onboard.maps import load_literature, load_movingai, load_movingai_scen
from iaco_onboard.planners import astar
from iaco_onboard.planners.base import PlanStatus


RULE_COLUMNS = {"cornercut": "octile_cornercut", "nosqueeze": "octile_nosqueeze",
                "strict": "octile_strict", "4conn": "4conn"}


def test_astar_equals_index_optima_all_rules(maps_dir, literature_index):
    rows = literature_index
    assert len(rows) > 50
    checked = 0
    for row in rows:
        grid = load_literature(maps_dir / "literature" / row["file"]).grid
        for rule, col in RULE_COLUMNS.items():
            res = astar.plan(grid, row["start"], row["goal"], rule)
            if row[col] == "-":
                assert not res.ok, (row["file"], rule)
                continue
            assert res.ok, (row["file"], rule, res.message)
            assert res.length == pytest.approx(float(row[col]), abs=1e-3), (row["file"], rule)
            assert validate_path(grid, res.path, rule) is None
            checked += 1
    assert checked > 200


@pytest.mark.parametrize("name,sample", [("arena", None), ("lak303d", 30), ("brc505d", 30), ("hrt201d", 30)])
def test_astar_equals_scen_optima(maps_dir, name, sample):
    grid = load_movingai(maps_dir / "movingai" / f"{name}.map")
    queries = load_movingai_scen(maps_dir / "movingai" / f"{name}.map.scen")
    if sample:
        queries = random.Random(0).sample(queries, sample)
    for q in queries:
        res = astar.plan(grid, q.start, q.goal, MoveRule.STRICT)
        assert res.ok and res.length == pytest.approx(q.optimal_length, abs=1e-4), q


def test_astar_statuses():
    import numpy as np
    from iaco_onboard.grid import OccupancyGrid
    occ = np.zeros((3, 3), bool)
    occ[:, 1] = True
    g = OccupancyGrid(occ)
    assert astar.plan(g, (0, 0), (0, 2)).status is PlanStatus.NO_PATH
    assert astar.plan(g, (0, 1), (0, 2)).status is PlanStatus.START_OCCUPIED
    assert astar.plan(g, (0, 0), (1, 1)).status is PlanStatus.GOAL_OCCUPIED
    assert astar.plan(g, (0, 0), (5, 0)).status is PlanStatus.OUT_OF_BOUNDS
