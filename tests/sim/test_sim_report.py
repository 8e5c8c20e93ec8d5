"""The ground truth's contact episodes: who was moving into whom as each began."""

from __future__ import annotations

import math

import pytest

from sim.campaign.sil import contacts_closing, contacts_moving
from sim.report import GroundTruth, closing_speed_m_s
from sim.world import Contact


def test_closing_speed_is_the_velocity_toward_the_contact_point():
    east = 0.0
    assert closing_speed_m_s((0.0, 0.0), east, 1.0, (0.4, 0.0)) == pytest.approx(1.0)      # driving into it
    assert closing_speed_m_s((0.0, 0.0), east, -0.5, (0.4, 0.0)) == pytest.approx(-0.5)    # backing off it
    assert closing_speed_m_s((0.0, 0.0), east, 1.0, (0.0, 0.4)) == pytest.approx(0.0, abs=1e-12)  # hit on the side
    assert closing_speed_m_s((0.0, 0.0), east, -0.5, (-0.4, 0.0)) == pytest.approx(0.5)    # reversing into it
    assert closing_speed_m_s((1.0, 1.0), math.pi / 2, 0.8, (1.0, 1.4)) == pytest.approx(0.8)
    assert closing_speed_m_s((1.0, 1.0), 0.3, 0.8, (1.0, 1.0)) == 0.0                     # degenerate point


def test_an_episode_keeps_the_speeds_of_its_first_step():
    gt = GroundTruth(["DO_1"], [1.0], 1.0, (10.0, 10.0), 0.3)
    hit = Contact("DO_1", "moving", 0.02, (0.5, 0.0))          # on the rover's front (rover at the origin, facing +x)
    # the rover backs away from an obstacle that catches it up, then stands as it is pushed
    gt.update(1.00, (0.0, 0.0), 0.0, -0.5, [hit], [1.0], 5.0)
    gt.update(1.01, (0.0, 0.0), 0.0, 0.0, [hit], [1.0], 5.0)
    # a second episode later: the rover drives into it
    gt.update(2.00, (0.0, 0.0), 0.0, 0.7, [], [2.0], 5.0)
    gt.update(2.01, (0.0, 0.0), 0.0, 0.7, [hit], [1.0], 5.0)
    rep = gt.to_dict()
    first, second = rep["collisions"]
    assert (first["rover_speed_m_s"], first["rover_closing_m_s"], first["steps"]) == (-0.5, -0.5, 2)
    assert (second["rover_speed_m_s"], second["rover_closing_m_s"]) == (0.7, 0.7)
    # both began with the rover moving; only the second is one it drove into
    assert contacts_moving(rep) == 2 and contacts_closing(rep) == 1


def test_episodes_without_the_closing_field_count_as_closing_when_moving():
    """A report written before the field existed cannot show the rover was not closing."""
    assert contacts_closing({"collisions": [{"rover_speed_m_s": 0.4}, {"rover_speed_m_s": -0.3}]}) == 2
    assert contacts_closing({"collisions": [{"rover_speed_m_s": 0.0}]}) == 0
    assert contacts_closing({"collisions": []}) == 0
