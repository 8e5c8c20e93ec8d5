"""Pure kinematics: reciprocating obstacles (Eqs 2-4) and the rover unicycle with limits."""

from __future__ import annotations

import math

import pytest

from iaco_onboard.grid import OccupancyGrid
from sim.obstacles import Reciprocator, eq4_arc_position
from sim.rover import RoverKinematics

import numpy as np

GRID = OccupancyGrid(np.zeros((20, 20), bool))
P1 = [GRID.number_center_xy(n) for n in range(229, 238)]      # row 11, x = 8.5 .. 16.5, y = 8.5
P2 = [GRID.number_center_xy(n) for n in (170, 191, 212, 233)]  # diagonal (9.5, 11.5) -> (12.5, 8.5)


def test_paper_cells_are_where_eq1_says():
    assert P1[0] == (8.5, 8.5) and P1[-1] == (16.5, 8.5)
    assert P2[0] == (9.5, 11.5) and P2[-1] == (12.5, 8.5)


def test_eq4_by_hand():
    # L_DO = 8 (P1).  L_DOC = 5 -> n = 0 (even): 5 from the start.
    assert eq4_arc_position(5.0, 8.0) == pytest.approx(5.0)
    # L_DOC = 11 -> n = 1 (odd): L_DO - (11 - 8) = 5 (on the way back)
    assert eq4_arc_position(11.0, 8.0) == pytest.approx(5.0)
    # L_DOC = 19 -> n = 2 (even): 19 - 16 = 3
    assert eq4_arc_position(19.0, 8.0) == pytest.approx(3.0)
    # L_DOC = 30 -> n = 3 (odd): 8 - (30 - 24) = 2
    assert eq4_arc_position(30.0, 8.0) == pytest.approx(2.0)


def test_side_case_position_at_T_RC():
    """Paper 7.2 Case 2 numbers: the rover from cell 2 reaches C = 233 after
    L_RC = 11*sqrt2 m at V_R = 1 (Eq 2: T_RC = 15.556 s); DO_S1 from 229 at V_DO = 1 has
    travelled L_DOC = 15.556 m (Eq 3); n = 1 (odd) so it is L_DO - (L_DOC - L_DO) =
    8 - 7.556 = 0.444 m from 229 (Eq 4): at x = 8.944, y = 8.5, on the way back; its
    centre distance to C (12.5, 8.5) is 3.556 m > (Dr + Do)/2 = 1: no side collision."""
    t_rc = 11 * math.sqrt(2) / 1.0
    ob = Reciprocator(P1, speed_m_s=1.0)
    x, y = ob.position(t_rc)
    assert x == pytest.approx(8.5 + 8 - (t_rc - 8), abs=1e-9) and y == pytest.approx(8.5)
    assert x == pytest.approx(8.944, abs=1e-3)
    assert ob.direction(t_rc) == -1
    assert ob.velocity(t_rc) == pytest.approx((-1.0, 0.0))
    assert math.hypot(12.5 - x, 8.5 - y) == pytest.approx(3.556, abs=1e-3)


def test_start_offset_shifts_phase():
    ob = Reciprocator(P1, 1.0, start_offset_m=12.2)   # the paper_side scenario
    # at t = 0: L_DOC = 12.2, n = 1 -> 8 - 4.2 = 3.8 from 229 (x = 12.3), moving back
    assert ob.position(0.0) == pytest.approx((12.3, 8.5))
    # at t = 15.556: L_DOC = 27.756, n = 3 -> 8 - 3.756 = 4.244 (x = 12.744), near C = 233
    assert ob.position(11 * math.sqrt(2))[0] == pytest.approx(8.5 + 8 - (12.2 + 11 * math.sqrt(2) - 24), abs=1e-9)


def test_frontal_route_diagonal_polyline():
    ob = Reciprocator(P2, 1.0)
    L = 3 * math.sqrt(2)
    assert ob.length_m == pytest.approx(L)
    # one cell diagonal (sqrt2 m) in: at 191's centre
    assert ob.position(math.sqrt(2)) == pytest.approx((10.5, 10.5))
    # end reached at t = L, then back: at t = L + sqrt2 it is at 212
    assert ob.position(L) == pytest.approx((12.5, 8.5))
    assert ob.position(L + math.sqrt(2)) == pytest.approx((11.5, 9.5))
    vx, vy = ob.velocity(L + 0.5)
    assert (vx, vy) == pytest.approx((-math.sqrt(0.5), math.sqrt(0.5)))
    # periodic with period 2 L
    for t in (0.3, 2.0, 5.5):
        assert ob.position(t) == pytest.approx(ob.position(t + 2 * L))


def rover(**kw):
    lim = dict(max_speed_m_s=1.0, max_reverse_speed_m_s=0.5, max_accel_m_s2=2.0,
               max_yaw_rate_rad_s=1.5, max_yaw_accel_rad_s2=6.0)
    lim.update(kw)
    return RoverKinematics(0.0, 0.0, 0.0, **lim)


def test_straight_odometry_with_accel_ramp():
    r = rover()
    for _ in range(500):  # 5 s at dt 0.01, command 1 m/s
        r.step(0.01, 1.0, 0.0)
    # ramp 0 -> 1 m/s over 50 steps covers 0.01 * 0.02 * (1 + ... + 50) = 0.255 m, then 4.5 m
    assert r.state.x_m == pytest.approx(4.755, abs=1e-9)
    assert r.state.y_m == pytest.approx(0.0, abs=1e-12)
    assert r.state.distance_m == pytest.approx(4.755, abs=1e-9)


def test_turning_circle_radius():
    r = rover(max_accel_m_s2=1e6, max_yaw_accel_rad_s2=1e6)
    v, w = 0.5, 0.5  # radius 1 m, half a turn in pi s
    n = int(round(math.pi / w / 0.001))
    for _ in range(n):
        r.step(0.001, v, w)
    assert r.state.x_m == pytest.approx(0.0, abs=1e-3)
    assert r.state.y_m == pytest.approx(2.0, abs=1e-3)
    assert abs(r.state.yaw_rad) == pytest.approx(math.pi, abs=1e-3)


def test_acceleration_and_rate_limits():
    r = rover()
    r.step(0.1, 5.0, 5.0)
    assert r.state.speed_m_s == pytest.approx(0.2)        # 2 m/s^2 * 0.1 s
    assert r.state.yaw_rate_rad_s == pytest.approx(0.6)   # 6 rad/s^2 * 0.1 s
    for _ in range(100):
        r.step(0.01, 5.0, 5.0)
    assert r.state.speed_m_s == pytest.approx(1.0)        # clamped to max
    assert r.state.yaw_rate_rad_s == pytest.approx(1.5)
    for _ in range(200):
        r.step(0.01, -5.0, -5.0)
    assert r.state.speed_m_s == pytest.approx(-0.5)       # reverse limit
    assert r.state.yaw_rate_rad_s == pytest.approx(-1.5)
    # deceleration is limited too: from -0.5 to 0 takes 0.25 s
    r.step(0.1, 0.0, 0.0)
    assert r.state.speed_m_s == pytest.approx(-0.3)
