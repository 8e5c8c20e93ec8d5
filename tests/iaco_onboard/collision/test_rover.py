"""The rover's drive model (iaco_onboard/collision/rover.py): the follower's speeds and turns.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from iaco_onboard.collision.geometry import Polyline
from iaco_onboard.collision.params import CollisionModel
from iaco_onboard.collision.rover import CORNER_PAUSE_S, drive_path, follower_drive, sharp_vertices

from paper_grid import SQ2, c


def test_sharp_vertices_are_found_past_zero_length_segments():
    p = CollisionModel.of()
    path = Polyline(np.array([c(170), c(191), c(191), c(212), c(233), c(253)]))   # SE, then S at 233
    corners = sharp_vertices(path, p.corner_angle_rad)
    assert [round(s, 6) for s, _ in corners] == [round(3 * SQ2, 6)]
    assert corners[0][1] == pytest.approx(math.pi / 4)


def test_drive_from_standstill_matches_the_acceleration_and_cruise_by_hand():
    p = CollisionModel.of()
    t, s = follower_drive([], 0.0, 20.0, 0.0, 1.0, p, accel=1.0)
    # 0.5 m to reach 1 m/s (1 s), cruise, 1 m of braking into the end at 0.5 m/s^2 (2 s)
    at_10 = float(np.interp(10.0, s, t))
    assert at_10 == pytest.approx(1.0 + 9.5, abs=0.1)             # (the follower's 0.1 m/s floor helps a little)
    assert t[-1] == pytest.approx(1.0 + 18.5 + 2.0, abs=0.3)
    assert np.all(np.diff(t) >= 0) and s[-1] == pytest.approx(20.0)
    # backwards along the same path: the arc length decreases, same duration
    tb, sb = follower_drive([], 20.0, 0.0, 0.0, 1.0, p, accel=1.0)
    assert sb[-1] == pytest.approx(0.0) and tb[-1] == pytest.approx(t[-1], abs=1e-6)


def test_a_sharp_vertex_costs_a_turn_in_place():
    p = CollisionModel.of()
    straight = Polyline(np.array([[0.0, 0.0], [4.0, 0.0]]))
    bent = Polyline(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]))
    t_straight = drive_path(straight, 0.0, 1.0, p)[0][-1]
    t_bent = drive_path(bent, 0.0, 1.0, p)[0][-1]
    dwell = (math.pi / 2 - p.turn_in_place_rad) / p.corner_yaw_rate_rad_s + CORNER_PAUSE_S
    assert t_bent - t_straight > dwell          # the turn plus braking into / out of the vertex
