"""The collision executive (iaco_onboard/collision/executive.py): the WAIT hold, arbitration, named rules.

The paper's 20x20 grid, 1 m cells: cell 212 = (row 10, col 11), 233 = (11, 12); DO_S1
reciprocates on P1 = 229..237 (row 11, cols 8..16, L_DO = 8 m); DO_S2 on
P2 = 170, 191, 212, 233 (the diagonal the rover drives).  Dr = Do = 1, V_R = V_DO = 1.
"""

from __future__ import annotations

import numpy as np
import pytest

from iaco_onboard.collision.decision import Decision, most_restrictive
from iaco_onboard.collision.executive import CollisionExecutive
from iaco_onboard.collision.params import ExecutiveParams
from iaco_onboard.collision.policy import BACK_OUT_OF_BAND, DRIVE_OUT_OF_BAND
from iaco_onboard.follower import FollowerParams
from iaco_onboard.safety import Action
from iaco_onboard.vehicle import VehicleParams

from paper_grid import G, SQ2, c, planner, track, do_s1, path_from, TRAIL_233


def test_wait_is_held_until_until_s_then_rechecked():
    ex = CollisionExecutive(detour_planner=planner)
    d = ex.step(0.0, *c(212), path_from(212), G, [do_s1(4.0 - SQ2, True)])
    assert d.action is Action.WAIT and d.until_s == pytest.approx(1.0)
    # mid-wait: held even though we pass a track that would be clear
    d = ex.step(0.5, *c(212), path_from(212), G, [do_s1(7.9, False)])
    assert d.action is Action.WAIT and d.wait_s == pytest.approx(0.5)
    # at the end: re-checked with where the obstacle is now (passed 233, 1 m beyond)
    d = ex.step(1.0, *c(212), path_from(212), G, [do_s1(4.0 - SQ2 + 1.0, True)])
    assert d.action is Action.WAIT  # 0.59 + 1.41 ... still within the window
    d = ex.step(2.0, *c(212), path_from(212), G, [do_s1(4.0 - SQ2 + 2.0, True)])
    d = ex.step(3.0, *c(212), path_from(212), G, [do_s1(4.0 - SQ2 + 3.0, True)])
    assert d.action is Action.CONTINUE


def test_a_clearance_stop_becomes_a_retreat_when_the_track_closes_in():
    tr = track(2, (c(233)[0] + 0.6, c(233)[1] - 0.6), (-1 / SQ2, 1 / SQ2), (c(233), c(317)))
    d = CollisionExecutive().step(0.0, *c(233), path_from(233), G, [tr], trail_xy=TRAIL_233, measured_speed_m_s=0.0)
    assert (d.action, d.rule) == (Action.RETREAT, BACK_OUT_OF_BAND)
    assert "inside the" in d.overruled and "clearance" in d.overruled and d.overruled != d.reason
    assert d.rule in d.text and d.overruled in d.text
    away = track(2, (c(233)[0] + 0.6, c(233)[1] - 0.6), (1 / SQ2, -1 / SQ2), (c(233), c(317)))
    d = CollisionExecutive().step(0.0, *c(233), path_from(233), G, [away], trail_xy=TRAIL_233, measured_speed_m_s=0.0)
    assert d.action is Action.STOP


def test_a_clearance_stop_becomes_going_on_when_that_beats_standing():
    # rover inside a crossing track's band heading east; the track is 0.96 m off, just ahead,
    # and closing in from the side: stopping lets it run into the rover, going on gets out of
    # its way (seed 1029); with no trail to back along, the joint test's verdict stands
    rover = np.asarray(c(233))
    east = np.asarray(c(234)) - rover
    side = np.array([-east[1], east[0]])
    path = [c(k) for k in range(234, 239)]
    closing = track(2, tuple(rover + 0.1 * east - 0.95 * side), tuple(0.3 * side), None)
    d = CollisionExecutive().step(0.0, *rover, path, G, [closing], measured_speed_m_s=1.0)
    assert (d.action, d.test, d.rule) == (Action.CONTINUE, "joint", DRIVE_OUT_OF_BAND)
    assert "clearance" in d.overruled and d.overruled != d.reason
    leaving = track(2, tuple(rover + 0.1 * east - 0.95 * side), tuple(-0.3 * side), None)
    d = CollisionExecutive().step(0.0, *rover, path, G, [leaving], measured_speed_m_s=1.0)
    assert d.action is Action.STOP


def test_most_restrictive_decision_wins_ties_to_earliest():
    ex = CollisionExecutive(detour_planner=planner)
    side = do_s1(4.0 - SQ2, True, tid=1)                                   # WAIT
    front = track(2, c(275), (-1 / SQ2, 1 / SQ2), (c(233), c(275)))        # frontal on 233..275
    d = ex.step(0.0, *c(212), path_from(212), G, [side, front])
    assert (d.action, d.track_id) == (Action.DETOUR, 2)
    assert {o[0] for o in d.others} == {1}          # track 1's WAIT and the joint passage test
    mk = lambda a, t: Decision(a, 2, "x", 0.0, t_rc_s=t)  # noqa: E731
    assert most_restrictive([mk(Action.WAIT, 3.0), mk(Action.WAIT, 1.0), mk(Action.CONTINUE, 0.1)]).t_rc_s == 1.0
    assert most_restrictive([mk(Action.WAIT, 0.1), mk(Action.STOP, 9.0)]).action is Action.STOP


def test_params_validate():
    with pytest.raises(ValueError):
        CollisionExecutive(ExecutiveParams(side_act_within_s=0.5))  # would enter the conflict before deciding
    with pytest.raises(ValueError, match="side_act_within_s"):
        CollisionExecutive(vehicle=VehicleParams(rover_diameter_m=3.5))   # V_R 1 m/s for 2 s < (3.5 + 1) / 2
    CollisionExecutive(ExecutiveParams(), vehicle=VehicleParams(), follower=FollowerParams()).params.validate()


def test_the_rover_is_read_from_the_vehicle_model_and_the_follower_by_reference():
    vehicle = VehicleParams(rover_diameter_m=0.8, max_speed_m_s=0.9, obstacle_diameter_m=0.6, max_yaw_rate_rad_s=1.2,
                            max_reverse_speed_m_s=0.4, max_accel_m_s2=0.7)
    follower = FollowerParams(corner_angle_rad=0.7, min_speed_m_s=0.2)
    ex = CollisionExecutive(vehicle=vehicle, follower=follower)
    assert ex.params.vehicle is vehicle and ex.params.follower is follower
    p = ex.params
    assert (p.rover_diameter_m, p.min_obstacle_diameter_m, p.rover_speed_m_s) == (0.8, 0.6, 0.9)   # V_R: the vehicle's
    assert (p.retreat_speed_m_s, p.corner_angle_rad, p.corner_yaw_rate_rad_s) == (0.4, 0.7, 1.2)
    assert (p.follower_decel_m_s2, p.min_speed_m_s) == (0.7, 0.2)
    assert p.clearance_m(p.obstacle_diameter_m(0.2)) == pytest.approx(0.7)
    assert p.wait_margin_m == ExecutiveParams().wait_margin_m                                     # the [executive] keys
    assert not {"rover_diameter_m", "rover_speed_m_s", "min_obstacle_diameter_m"} & set(ExecutiveParams.__dataclass_fields__)


def test_a_refused_detour_becomes_a_stop_that_says_why():
    d = Decision(Action.DETOUR, 3, "frontal collision with track 2: detour via 210", 4.0, track_id=2,
                 detour_xy=((1.5, 2.5), (2.5, 2.5)), rejoin_index=3, conflict_cells=(233, 234))
    r = d.refused("refused: too long")
    assert r.action is Action.STOP and r.detour_xy == () and r.rejoin_index is None
    assert r.reason == "frontal collision with track 2: detour via 210; refused: too long: stop"
    assert (r.case, r.track_id, r.conflict_cells, r.stamp_s) == (3, 2, (233, 234), 4.0)
    assert d.action is Action.DETOUR                       # the decision refused is unchanged


def test_a_wait_holds_the_rover_until_its_end_and_a_stop_while_it_is_renewed():
    from iaco_onboard.collision.decision import STOP_HOLD_S
    wait = Decision(Action.WAIT, 2, "wait", 10.0, wait_s=1.5, until_s=11.5)
    assert wait.holds_rover(11.49) and not wait.holds_rover(11.5)
    assert Decision(Action.WAIT, 2, "wait", 10.0).holds_rover(99.0)          # no end: until re-decided
    stop = Decision(Action.STOP, 0, "stop", 10.0)
    assert stop.holds_rover(10.0 + STOP_HOLD_S) and not stop.holds_rover(10.0 + STOP_HOLD_S + 0.01)
    for action in (Action.CONTINUE, Action.DETOUR, Action.RETREAT):
        assert not Decision(action, 1, "go", 10.0, until_s=20.0).holds_rover(10.5)
