"""Safety layer stop rules and action arbitration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iaco_onboard.config import ConfigError, from_dict
from iaco_onboard.safety import Action, ActionRequest, SafetyMonitor, SafetyParams, arbitrate

M = SafetyMonitor()  # Dr = 1: corridor 0.5 + 0.2 = 0.7 m, stop distance at 1 m/s = 0.7 + 0.15 + 0.5 = 1.35 m


def test_unmapped_return_ahead_stops_a_moving_rover():
    r = M.check(0.0, 0.0, 0.0, 1.0, 0.0, np.array([[1.2, 0.2]]), np.array([False]))
    assert r.action is Action.STOP and r.rule == "ahead"
    assert r.distance_m == pytest.approx(math.hypot(1.2, 0.2))
    assert M.stop_distance_m(1.0) == pytest.approx(1.35) and M.corridor_half_width_m == pytest.approx(0.7)
    assert r.as_request().source == "safety"


def test_same_return_is_ignored_when_behind_beside_or_far():
    # behind, beside (a return 0.8 m to the side: the body's corridor is 0.7 m), far
    for pt in ([-1.2, 0.2], [0.3, 1.3], [1.0, 0.8], [1.5, 0.0]):
        r = M.check(0.0, 0.0, 0.0, 1.0, 0.0, np.array([pt]), np.array([False]))
        assert r.action is Action.CONTINUE, pt


def test_stop_distance_grows_with_speed():
    pt, unmapped = np.array([[1.2, 0.0]]), np.array([False])
    assert M.check(0.0, 0.0, 0.0, 0.2, 0.0, pt, unmapped).action is Action.CONTINUE
    assert M.check(0.0, 0.0, 0.0, 1.0, 0.0, pt, unmapped).action is Action.STOP


def test_walls_the_path_passes_near_do_not_stop_it():
    r = M.check(0.0, 0.0, 0.0, 1.0, 0.0, np.array([[0.9, 0.0]]), np.array([True]))
    assert r.action is Action.CONTINUE


def test_an_unmapped_return_inside_the_rover_radius_stops_it():
    r = M.check(0.0, 0.0, 0.0, 0.0, 0.5, np.array([[0.0, -0.5]]), np.array([False]))
    assert r.action is Action.STOP and r.rule == "contact"


def test_a_wall_grazing_the_body_is_not_contact_but_one_inside_it_is():
    # 1 m rover in a one-cell corridor: the walls are at its 0.5 m radius, noise puts returns at 0.48 m
    graze = M.check(0.0, 0.0, 0.0, 0.5, 0.0, np.array([[0.0, -0.48], [0.0, 0.49]]), np.array([True, True]))
    assert graze.action is Action.CONTINUE
    deep = M.check(0.0, 0.0, 0.0, 0.5, 0.0, np.array([[0.0, -0.30]]), np.array([True]))
    assert deep.action is Action.STOP and deep.rule == "contact"


def test_turn_in_place_and_reversing():
    pt = np.array([[0.8, 0.0]])
    assert M.check(0.0, 0.0, 0.0, 0.0, 1.0, pt, np.array([False])).action is Action.CONTINUE
    assert M.check(0.0, 0.0, math.pi, -0.5, 0.0, pt, np.array([False])).action is Action.STOP  # backing into it


def test_rotated_pose_and_bad_input():
    # facing +y: a return at +y is ahead
    assert M.check(5.0, 5.0, math.pi / 2, 1.0, 0.0, np.array([[5.0, 6.2]]), None).action is Action.STOP
    assert M.check(math.nan, 0.0, 0.0, 1.0, 0.0, np.zeros((0, 2)), None).action is Action.STOP
    assert M.check(0.0, 0.0, 0.0, 1.0, 0.0, np.zeros((0, 2)), None).action is Action.CONTINUE
    with pytest.raises(ValueError):
        M.check(0.0, 0.0, 0.0, 1.0, 0.0, np.zeros((2, 2)), np.array([True]))


def test_arbitration_most_restrictive_wins_and_says_why():
    reqs = [ActionRequest(Action.WAIT, "executive", "side collision", 1.0),
            ActionRequest(Action.STOP, "safety", "return ahead", 0.0),
            ActionRequest(Action.DETOUR, "executive", "frontal", 2.0)]
    win = arbitrate(reqs)
    assert (win.action, win.source, win.reason) == (Action.STOP, "safety", "return ahead")
    tie = arbitrate([ActionRequest(Action.WAIT, "a", "late", 5.0), ActionRequest(Action.WAIT, "b", "early", 1.0)])
    assert tie.source == "b"
    assert arbitrate([]).action is Action.CONTINUE
    assert [a.severity for a in (Action.CONTINUE, Action.WAIT, Action.DETOUR, Action.RETREAT, Action.STOP)] == \
        [0, 1, 2, 3, 4]


def test_params_from_config():
    assert from_dict(SafetyParams, {"margin_m": 0.3}).margin_m == 0.3
    with pytest.raises(ConfigError):
        from_dict(SafetyParams, {"decel_m_s2": 0.0})


def test_backing_away_from_a_contact_is_allowed_but_not_into_one():
    touching = np.array([[0.5, 0.0]])                  # an obstacle touching the front of the body
    assert M.check(0.0, 0.0, 0.0, 0.0, 0.0, touching, np.array([False])).rule == "contact"
    assert M.check(0.0, 0.0, 0.0, 0.3, 0.0, touching, np.array([False])).action is Action.STOP
    assert M.check(0.0, 0.0, 0.0, -0.3, 0.0, touching, np.array([False])).action is Action.CONTINUE  # away
    behind = np.array([[0.5, 0.0], [-0.8, 0.0]])          # ...unless something is behind
    assert M.check(0.0, 0.0, 0.0, -0.5, 0.0, behind, np.array([False, False])).action is Action.STOP


def test_far_returns_take_the_short_path_with_the_same_verdicts():
    """Returns beyond both rules' reach: CONTINUE with the reason the full rules give."""
    mon = SafetyMonitor()
    far = np.array([[5.0, 0.0], [0.0, -6.0]])
    moving = mon.check(0.0, 0.0, 0.0, 0.5, 0.0, far)
    assert (moving.action, moving.reason) == (Action.CONTINUE, "clear")
    standing = mon.check(0.0, 0.0, 0.0, 0.0, 0.0, far)
    assert (standing.action, standing.reason) == (Action.CONTINUE, "not translating")
    # one return just inside the stop distance ahead still stops
    near = np.array([[mon.stop_distance_m(0.5) - 0.01, 0.0], [0.0, -6.0]])
    assert mon.check(0.0, 0.0, 0.0, 0.5, 0.0, near).action is Action.STOP
