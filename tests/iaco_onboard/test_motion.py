"""ObstacleMotion (iaco_onboard/motion.py): the one obstacle motion model, its straight-on
reach and a point's place round a circuit."""

from __future__ import annotations

import numpy as np
import pytest

from iaco_onboard.motion import ObstacleMotion, circuit_position_m, route_explains_cycle

SQUARE = ((0.0, 0.0), (4.0, 0.0), (4.0, 2.0), (0.0, 2.0), (0.0, 0.0))


def test_a_straight_mover_stops_where_its_reach_ends():
    m = ObstacleMotion("linear", (1.0, 1.0), (2.0, 1.0), 0.0, True, 0.5, reach_m=1.5)
    assert np.allclose(m.positions([0.0, 2.0, 3.0, 10.0]), [(1.0, 1.0), (2.0, 1.0), (2.5, 1.0), (2.5, 1.0)])
    assert np.allclose(m.velocities([2.0, 3.0]), [(0.5, 0.0), (0.0, 0.0)])
    assert m.time_to_u(1.0) == pytest.approx(2.0) and m.time_to_u(2.0) == float("inf")
    free = ObstacleMotion("linear", (1.0, 1.0), (2.0, 1.0), 0.0, True, 0.5)
    assert np.allclose(free.positions([10.0]), [(6.0, 1.0)])


def test_a_point_is_placed_on_the_leg_it_is_driving():
    assert circuit_position_m(SQUARE, (4.0, 1.5), (0.0, 1.0)) == pytest.approx(5.5)
    assert circuit_position_m(SQUARE, (2.5, 2.1), (-1.0, 0.0)) == pytest.approx(7.5)
    # a path that comes back on itself: out along x, back the same way
    shuttle = ((0.0, 0.0), (3.0, 0.0), (0.0, 0.0))
    assert circuit_position_m(shuttle, (1.0, 0.0), (1.0, 0.0)) == pytest.approx(1.0)
    assert circuit_position_m(shuttle, (1.0, 0.0), (-1.0, 0.0)) == pytest.approx(5.0)
    assert circuit_position_m(shuttle, (1.0, 0.0), (0.0, 0.0)) == pytest.approx(1.0)
    m = ObstacleMotion("circuit", SQUARE[0], SQUARE[0], 5.5, True, 1.0, SQUARE)
    assert np.allclose(m.positions([0.0, 1.0]), [(4.0, 1.5), (3.5, 2.0)])


def test_a_straight_route_explains_only_a_cycle_along_it():
    assert route_explains_cycle(((0.0, 0.0), (3.0, 0.2), (0.0, 0.0)), ((0.0, 0.0), (3.0, 0.0)))
    assert not route_explains_cycle(SQUARE, ((0.0, 0.0), (4.0, 0.0)))
    assert not route_explains_cycle(SQUARE, None)
