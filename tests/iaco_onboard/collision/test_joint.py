"""The joint passage test and the retreat (iaco_onboard/collision/joint.py, retreat.py).

The paper's 20x20 grid, 1 m cells: cell 212 = (row 10, col 11), 233 = (11, 12); DO_S1
reciprocates on P1 = 229..237 (row 11, cols 8..16, L_DO = 8 m); DO_S2 on
P2 = 170, 191, 212, 233 (the diagonal the rover drives).  Dr = Do = 1, V_R = V_DO = 1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from iaco_onboard.collision.executive import CollisionExecutive
from iaco_onboard.collision.geometry import Polyline, joint_stretch
from iaco_onboard.collision.hazard import hazards
from iaco_onboard.collision.prediction import track_hypotheses
from iaco_onboard.collision.joint import joint_passage
from iaco_onboard.collision import joint
from iaco_onboard.collision.params import SIM_STEP_S, CollisionModel, ExecutiveParams
from iaco_onboard.collision.retreat import retreat_drive
from iaco_onboard.collision.rover import CORNER_PAUSE_S
from iaco_onboard.collision.rover import drive_path
from iaco_onboard.safety import Action
from iaco_onboard.tracker import LostRoute

from paper_grid import G, SQ2, c, track, do_s1, path_from, TRAIL_233


def test_inside_the_band_the_rover_backs_out_when_going_on_does_not_clear_it():
    # rover at 233 heading SE; a track comes head-on from 296 and turns at 233 (route 233..317)
    tr = track(2, c(296), (-1 / SQ2, 1 / SQ2), (c(233), c(317)))
    ex = CollisionExecutive()                    # no detour planner: the frontal test alone says WAIT
    d = ex.step(0.0, *c(233), path_from(233), G, [tr], trail_xy=TRAIL_233, measured_speed_m_s=0.0)
    assert d.action is Action.RETREAT and d.test == "retreat" and d.c_doc_m > 0
    assert d.retreat_xy[0] == pytest.approx(c(233))
    back = np.asarray(d.retreat_xy[-1])
    assert math.dist(back, c(233)) == pytest.approx(1.2 + ExecutiveParams().retreat_margin_m, abs=0.06)  # band + retreat margin
    assert d.as_dict()["retreat_xy"]
    # no trail: no way out that is clear; standing beats driving head-on into it
    ex.reset()
    d = ex.step(0.0, *c(233), path_from(233), G, [tr], measured_speed_m_s=0.0)
    assert d.action is Action.WAIT and any("standing is the least bad" in o[3] for o in d.others)


def test_the_joint_reason_names_each_track_once_and_alike_evaluations_are_listed_once():
    # a lost route is a dozen hypotheses of one track (one per metre, either way): the
    # reason lists the tracks whose bands the rover is in, not the hypotheses
    tr = track(2, c(296), (-1 / SQ2, 1 / SQ2), (c(233), c(317)))
    lost = LostRoute(7, c(229), c(237), 1.0, 1.0, 0.0)
    d = CollisionExecutive().step(0.0, *c(233), path_from(233), G, [tr], trail_xy=TRAIL_233,
                                  measured_speed_m_s=0.0, lost_routes=[lost])
    assert d.test == "retreat" and d.reason.startswith("inside the bands of tracks 2, 7: ")
    # ...and the other evaluations are listed once each
    assert sum(o[0] == 7 for o in d.others) >= 2 and len(set(d.others)) == len(d.others)


def test_a_rover_standing_at_a_band_edge_sets_off_only_with_the_entry_margin():
    # rover 1.15 m from a crossing route (its band: 1.2 m), the track 0.5 m up it heading away:
    # going on clears it with 0.25 m, standing stays 0.15 m clear.  Moving, it goes on; standing
    # (it stopped at the band's edge), setting off is entering: it waits for the entry margin
    rover = np.asarray(c(233))
    east = np.asarray(c(234)) - rover
    side = np.array([-east[1], east[0]])
    line = rover + 1.15 * east
    tr = track(3, tuple(line + 0.5 * side), tuple(side), (tuple(line - 3.0 * side), tuple(line + 3.0 * side)))
    path = [c(k) for k in range(234, 239)]
    moving = CollisionExecutive().step(0.0, *rover, path, G, [tr], measured_speed_m_s=1.0)
    assert moving.action is Action.CONTINUE
    standing = CollisionExecutive().step(0.0, *rover, path, G, [tr], measured_speed_m_s=0.0)
    assert (standing.action, standing.test) == (Action.WAIT, "stand") and "margin 0.25 m" in standing.reason


def test_joint_passage_considers_both_tracks_together():
    # the combined scenario's geometry: the rover comes down from 213 to 233 and on along the
    # diagonal; DO_S1 crosses at 233, DO_S2 turns at 233.  Each alone lets it pass, together not.
    path = [c(233), c(254), c(275), c(296)]
    rover = c(213)
    s1 = do_s1(4.0 - 3.6, True, tid=1)          # reaches 233 well after the rover has left DO_S2's band
    s2 = track(2, c(170), (1 / SQ2, -1 / SQ2), (c(170), c(233)))
    p = CollisionModel.of()
    poly = Polyline(np.array([rover] + path))
    hz = hazards([h for t in (s1, s2) for h in track_hypotheses(t, p)], p)
    s_in, s_out = joint_stretch(poly, hz)
    assert s_in == 0.0 and s_out > 1.0 + 1.2     # one stretch through both bands
    drive = drive_path(poly, 0.0, 1.0, p)
    alone = [joint_passage(poly, [h], s_in, s_out, drive, SIM_STEP_S)[0] for h in hz]
    both, who = joint_passage(poly, hz, s_in, s_out, drive, SIM_STEP_S)
    assert both == pytest.approx(min(alone)) and who == hz[int(np.argmin(alone))].track_id
    # before the bands (rover at 194, north-east): a joint collision means WAIT outside
    rover = c(194)
    poly = Polyline(np.array([rover, c(213)] + path))
    s_in, s_out = joint_stretch(poly, hz)
    assert s_in > 0.3


def test_a_retreat_is_driven_as_the_follower_drives_a_path():
    """Backing out along a trail with a sharp vertex (south 2 m, then east 2 m): standing
    through the braking lag, then from standstill at most the retreat speed, ramping into
    the vertex, standing there for the turn in place, and stopping at the end."""
    poly = Polyline(np.array([c(212), c(252), c(254)]))   # south 2 m, then east 2 m: a right angle
    p = CollisionModel.of()
    v = p.retreat_speed_m_s
    t, s = retreat_drive(poly, 4.0, p, 0.4)
    assert s[0] == 0.0 and np.interp(0.39, t, s) == 0.0 and s[-1] == pytest.approx(4.0)
    speeds = np.diff(s) / np.maximum(np.diff(t), 1e-12)
    assert speeds.max() <= v + 1e-6
    standing = [(float(s[i]), float(t[i + 1] - t[i])) for i in range(len(s) - 1) if s[i + 1] == s[i]]
    turn = max(0.0, math.pi / 2 - p.turn_in_place_rad) / p.corner_yaw_rate_rad_s + CORNER_PAUSE_S
    assert [(at, dt) for at, dt in standing if at > 0] == [(pytest.approx(2.0, abs=0.02), pytest.approx(turn))]
    # slower than a constant retreat speed by the ramps and the turn, no more than a ramp each way per leg
    ramps = 2 * 2 * v / (2 * min(p.start_accel_m_s2, p.follower_decel_m_s2))
    assert 0.4 + 4.0 / v + turn < t[-1] <= 0.4 + 4.0 / v + turn + ramps + 0.3


def test_just_inside_a_band_a_rover_that_stays_clear_standing_waits_instead_of_backing_out(monkeypatch):
    """Stopped 1.15 m from DO_S1's route (inside its 1.2 m band, outside the 1.0 m
    clearance), with DO_S1 2 m from the crossing: going on would meet it, but standing
    stays clear, so the rover waits there - no back-out / come-back cycle at the band edge."""
    x233, y_row = c(233)
    rover = (x233, y_row + 1.15)
    path = [c(233), c(253)]                      # south across row 11
    trail = [(x233, y_row + 1.5), (x233, y_row + 2.5)]
    ex = CollisionExecutive()
    d = ex.step(0.0, *rover, path, G, [do_s1(2.0, True)], trail_xy=trail, measured_speed_m_s=0.0)
    assert d.action is Action.WAIT
    assert any("standing stays clear" in o[3] for o in d.others + ((d.track_id, "", 0, d.reason),))
    # without the stand option the joint test backs the rover out of the band
    monkeypatch.setattr(joint, "STAND_HORIZON_S", 0.0)
    ex = CollisionExecutive()
    d = ex.step(0.0, *rover, path, G, [do_s1(2.0, True)], trail_xy=trail, measured_speed_m_s=0.0)
    assert d.action is Action.RETREAT


def test_inside_a_band_a_passage_that_keeps_the_clearance_goes_on():
    # rover inside the band of a track that moves slowly away south; going on passes its
    # centre 1.15 m off, clear of the 1.0 m clearance: the rover goes on
    x, y = c(212)
    rover = (x + 1.3, y)
    path = [(x + 6.0, y)]
    tr = track(4, (x + 1.5, y - 1.15), (0.0, -0.2), ((x + 1.5, y - 1.15), (x + 1.5, y - 6.0)))
    d = CollisionExecutive().step(0.0, *rover, path, G, [tr], measured_speed_m_s=1.0)
    assert d.action is Action.CONTINUE and "going on clears" in " ".join(o[3] for o in d.others)
