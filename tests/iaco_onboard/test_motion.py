"""ObstacleMotion (iaco_onboard/motion.py): the one obstacle motion model, its straight-on
reach and a point's place round a circuit."""

from __future__ import annotations

import numpy as np
import pytest

from iaco_onboard.motion import ObstacleMotion, cycle_motion, route_explains_cycle

SQUARE = ((0.0, 0.0), (4.0, 0.0), (4.0, 2.0), (0.0, 2.0), (0.0, 0.0))


def test_a_straight_mover_stops_where_its_reach_ends():
    m = ObstacleMotion("linear", (1.0, 1.0), (2.0, 1.0), 0.0, True, 0.5, reach_m=1.5)
    assert np.allclose(m.positions([0.0, 2.0, 3.0, 10.0]), [(1.0, 1.0), (2.0, 1.0), (2.5, 1.0), (2.5, 1.0)])
    assert np.allclose(m.velocities([2.0, 3.0]), [(0.5, 0.0), (0.0, 0.0)])
    assert m.time_to_u(1.0) == pytest.approx(2.0) and m.time_to_u(2.0) == float("inf")
    free = ObstacleMotion("linear", (1.0, 1.0), (2.0, 1.0), 0.0, True, 0.5)
    assert np.allclose(free.positions([10.0]), [(6.0, 1.0)])


def _round(vertices):
    return ObstacleMotion("circuit", vertices[0], vertices[0], 0.0, True, 1.0, vertices)


def test_a_point_is_placed_on_the_leg_it_is_driving():
    assert _round(SQUARE).arc_position_m((4.0, 1.5), (0.0, 1.0)) == pytest.approx(5.5)
    assert _round(SQUARE).arc_position_m((2.5, 2.1), (-1.0, 0.0)) == pytest.approx(7.5)
    # a path that comes back on itself: out along x, back the same way
    shuttle = ((0.0, 0.0), (3.0, 0.0), (0.0, 0.0))
    assert _round(shuttle).arc_position_m((1.0, 0.0), (1.0, 0.0)) == pytest.approx(1.0)
    assert _round(shuttle).arc_position_m((1.0, 0.0), (-1.0, 0.0)) == pytest.approx(5.0)
    assert _round(shuttle).arc_position_m((1.0, 0.0), (0.0, 0.0)) == pytest.approx(1.0)
    m = ObstacleMotion("circuit", SQUARE[0], SQUARE[0], 5.5, True, 1.0, SQUARE)
    assert np.allclose(m.positions([0.0, 1.0]), [(4.0, 1.5), (3.5, 2.0)])


def test_a_straight_route_explains_only_a_cycle_along_it():
    assert route_explains_cycle(((0.0, 0.0), (3.0, 0.2), (0.0, 0.0)), ((0.0, 0.0), (3.0, 0.0)))
    assert not route_explains_cycle(SQUARE, ((0.0, 0.0), (4.0, 0.0)))
    assert not route_explains_cycle(SQUARE, None)


def test_a_cycle_is_driven_round_at_its_length_over_its_period_unless_a_route_explains_it():
    m = cycle_motion(SQUARE, 6.0, None)
    assert m.kind == "circuit" and m.speed_m_s == pytest.approx(2.0) and m.u0_m == 0.0
    assert np.allclose(m.positions([0.0, 2.5]), [(0.0, 0.0), (4.0, 1.0)])
    assert cycle_motion(SQUARE, 6.0, ((0.0, 0.0), (4.0, 0.0))) is not None
    assert cycle_motion(((0.0, 0.0), (3.0, 0.2), (0.0, 0.0)), 6.0, ((0.0, 0.0), (3.0, 0.0))) is None
    assert cycle_motion(SQUARE, 0.0, None) is None and cycle_motion(SQUARE[:2], 6.0, None) is None


def test_a_straight_motion_runs_at_its_velocity_up_to_its_reach_and_none_stands():
    from iaco_onboard.motion import straight_motion
    m = straight_motion((1.0, 2.0), (0.6, 0.8), reach_m=3.0)
    assert m.kind == "linear" and m.speed_m_s == pytest.approx(1.0)
    assert m.positions([0.0, 2.0, 10.0]) == pytest.approx(np.array([[1.0, 2.0], [2.2, 3.6], [2.8, 4.4]]))
    assert m.velocities([1.0, 4.0]) == pytest.approx(np.array([[0.6, 0.8], [0.0, 0.0]]))
    endless = straight_motion((1.0, 2.0), (0.6, 0.8))
    assert endless.positions(10.0)[0] == pytest.approx([7.0, 10.0])
    still = straight_motion((1.0, 2.0), (0.0, 0.0))
    assert still.kind == "stationary" and still.positions(5.0)[0] == pytest.approx([1.0, 2.0])
