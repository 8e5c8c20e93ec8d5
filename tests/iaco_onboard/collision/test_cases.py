"""The paper's Cases 1-3 (iaco_onboard/collision/cases.py, Section 3.2.2), paper numbers.

The paper's 20x20 grid, 1 m cells: cell 212 = (row 10, col 11), 233 = (11, 12); DO_S1
reciprocates on P1 = 229..237 (row 11, cols 8..16, L_DO = 8 m); DO_S2 on
P2 = 170, 191, 212, 233 (the diagonal the rover drives).  Dr = Do = 1, V_R = V_DO = 1.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from iaco_onboard.collision.executive import CollisionExecutive
from iaco_onboard.collision.geometry import Polyline
from iaco_onboard.collision.params import SIM_STEP_S, ExecutiveParams
from iaco_onboard.collision.prediction import ObstacleMotion
from iaco_onboard.grid import OccupancyGrid, supercover_cells
from iaco_onboard.safety import Action
from iaco_onboard.tracker import Track

from paper_grid import G, SQ2, c, planner, track, P1, DIAG, do_s1, path_from


def test_case1_no_intersection_continues():
    ex = CollisionExecutive(detour_planner=planner)
    far = track(1, c(45), (1.0, 0.0), (c(42), c(49)))  # row 2, far from the diagonal
    d = ex.step(0.0, *c(212), path_from(212), G, [far])
    assert (d.action, d.case) == (Action.CONTINUE, 1)


def test_case2_paper_robot_waits_at_212_while_do_s1_passes_233():
    ex = CollisionExecutive(detour_planner=planner)
    # DO_S1 reaches 233 (u = 4) exactly when the rover would: T_RC = sqrt(2)
    d = ex.step(10.0, *c(212), path_from(212), G, [do_s1(4.0 - SQ2, True)])
    assert (d.action, d.case, d.track_id) == (Action.WAIT, 2, 1)
    assert d.conflict_cells == (233,)
    assert d.wait_s == pytest.approx(1.0)                      # Eq 5: max(1/1, 1/1)
    assert d.until_s == pytest.approx(11.0)
    assert d.t_rc_s == pytest.approx(SQ2) and d.l_rc_m == pytest.approx(SQ2)
    assert d.c_doc_m == pytest.approx(0.0, abs=1e-9)
    assert "233" in d.reason and "212" in d.reason and "wait 1.0 s" in d.reason
    assert d.as_dict()["action"] == "wait"


def test_case2_no_collision_when_timing_is_clear():
    ex = CollisionExecutive(detour_planner=planner)
    # at 229 heading to 237: only 1.41 m along when the rover is at 233
    d = ex.step(0.0, *c(212), path_from(212), G, [do_s1(0.0, True)])
    assert (d.action, d.case) == (Action.CONTINUE, 2)
    assert d.c_doc_m == pytest.approx(4.0 - SQ2)
    # it passed 233 going towards 237 long ago
    d = ex.step(0.0, *c(212), path_from(212), G, [do_s1(7.0, True)])
    assert d.action is Action.CONTINUE


def test_case2_window_test_is_more_conservative_than_the_instant():
    # the obstacle reaches 233 1.5 s after the rover: instant C_DOC = 1.5 > 1, but within
    # the rover's passage window it comes to 0.5 m of C
    tr = do_s1(4.0 - SQ2 - 1.5, True)
    ours = CollisionExecutive(detour_planner=planner)
    d = ours.step(0.0, *c(212), path_from(212), G, [tr])
    # 212 is inside the route's clearance + wait_margin band, where the passage test decides
    assert d.action is Action.WAIT and d.test == "passage" and d.c_doc_m == pytest.approx(1.5)   # the instant C_DOC
    d = ours.step(0.0, *c(191), path_from(191), G, [do_s1(4.0 - 2 * SQ2 - 1.5, True)])  # same timing from 191
    assert d.action is Action.WAIT and d.test in ("window", "passage")


def test_case2_wait_is_decided_before_the_clearance_band():
    """The rover drives the diagonal at V_R; the WAIT must come while it can still stop
    wait_margin_m outside the route's clearance band (not at a fixed T_RC)."""
    p = ExecutiveParams(wait_margin_m=0.2, stop_decel_m_s2=1.5, reaction_time_s=0.15)
    band = 1.0 + p.wait_margin_m
    s_entry = 2 * SQ2 - band * SQ2            # from 191: band entry along the diagonal
    d_act = p.stop_distance_m(1.0) + 1.0 * SIM_STEP_S
    for s in np.arange(0.0, s_entry - d_act - 0.05, 0.1):   # far from the band: continue
        rover = np.asarray(c(191)) + s / SQ2 * np.array([1.0, -1.0])
        ex = CollisionExecutive(p, planner)
        t_rc = 2 * SQ2 - s
        d = ex.step(0.0, *rover, path_from(191), G, [do_s1(4.0 - t_rc, True)])
        assert d.action is Action.CONTINUE, (s, d.reason)
    s = s_entry - d_act + 0.08                             # within stopping distance of the band (0.05 m sampling)
    rover = np.asarray(c(191)) + s / SQ2 * np.array([1.0, -1.0])
    d = CollisionExecutive(p, planner).step(0.0, *rover, path_from(191), G, [do_s1(4.0 - (2 * SQ2 - s), True)])
    assert d.action is Action.WAIT and d.case == 2 and d.wait_s == pytest.approx(1.0)
    assert s + p.stop_distance_m(1.0) - 1.0 * SIM_STEP_S <= s_entry   # it stops outside the band


def test_case2_inside_the_band_the_rover_clears_it_instead_of_stopping():
    ex = CollisionExecutive(detour_planner=planner)
    # rover on the route line at 233 heading on; DO_S1 at 229 heading to it: 4 m away
    d = ex.step(0.0, *c(233), path_from(233), G, [do_s1(0.0, True)])
    assert d.action is Action.CONTINUE and "never stop in the band" in d.reason
    # about to be hit anyway (1.5 m away, no trail to back along): it never stands in the
    # band; going on nearly clears it, so that is the least bad way out
    d = ex.step(0.0, *c(233), path_from(233), G, [do_s1(2.5, True)])
    assert d.action is Action.CONTINUE and "least bad" in d.reason


def test_case2_far_conflict_is_reported_but_not_acted_on():
    ex = CollisionExecutive(detour_planner=planner)
    # rover at 149: C is 4 * sqrt 2 = 5.66 m away, beyond side_act_within_s = 2 s
    # timed to be at 233 when the rover would be: 1.66 m from 229 heading back to it first
    d = ex.step(0.0, *c(149), path_from(149), G, [do_s1(4 * SQ2 - 4.0, False)])
    assert d.action is Action.CONTINUE and d.case == 2
    assert "predicted" in d.reason and d.t_rc_s == pytest.approx(4 * SQ2)


def test_closed_loop_paper_7_2_rover_waits_then_passes_without_contact():
    """Rover drives the diagonal at 1 m/s; DO_S1 reciprocates on P1 timed to meet it at
    233.  With the executive the rover waits (first at or before 212) and never comes
    within the clearance; without it, it would."""
    dt, clr = 0.05, 1.0
    start = c(128)
    poly = Polyline(np.array([start] + [c(n) for n in DIAG[1:]]))
    s_212 = poly.project(c(212))[0]
    s_233 = poly.project(c(233))[0]
    u_start = (4.0 - s_233) % 16.0  # unfolded phase so that it is at 233 when the rover would be

    def obstacle(t):
        m = ObstacleMotion("reciprocating", P1[0], P1[1], *((u_start, True) if u_start <= 8 else (16 - u_start, False)), 1.0)
        return m.positions(t)[0], m.velocities(t)[0]

    def run(use_executive: bool):
        ex = CollisionExecutive(detour_planner=planner)
        s, t, waits, dmin = 0.0, 0.0, [], math.inf
        while s < poly.total - 1e-6 and t < 40:
            pos = poly.point_at(s)[0]
            o, v = obstacle(t)
            dmin = min(dmin, float(np.hypot(*(pos - o))))
            moving = True
            if use_executive:
                ahead = [xy for xy, cum in zip(poly.p[1:], poly.cum[1:]) if cum > s + 1e-9]
                d = ex.step(t, pos[0], pos[1], ahead, G, [track(1, o, v, P1)])
                if d.action is not Action.CONTINUE:
                    moving = False
                    waits.append((s, d))
            if moving:
                s += 1.0 * dt
            t += dt
        return waits, dmin

    waits, dmin = run(True)
    assert waits, "the rover never waited"
    assert waits[0][0] <= s_212 + 1e-6 and waits[0][1].conflict_cells == (233,)
    assert waits[0][1].wait_s == pytest.approx(1.0)
    assert dmin > clr
    _, dmin_blind = run(False)
    assert dmin_blind < clr


def test_case3_frontal_collision_detours_and_rejoins():
    ex = CollisionExecutive(detour_planner=planner)
    path = path_from(128)
    do_s2 = track(2, c(233), (-1 / SQ2, 1 / SQ2), (c(170), c(233)))  # at 233 coming against the rover
    d = ex.step(0.0, *c(128), path, G, [do_s2])
    assert (d.action, d.case, d.track_id, d.test) == (Action.DETOUR, 3, 2, "(c)")
    assert d.conflict_cells == (170, 233)
    assert d.detour_xy[0] == pytest.approx(c(128))
    # the detour's cells (segments included) avoid the conflict cells by at least the 1 m
    # clearance (a cell centre exactly at it may be passed: the joint passage test times that)
    conflict = {G.xy_to_cell(*c(n)) for n in (170, 191, 212, 233)}
    cells = set()
    for a, b in zip(d.detour_xy, d.detour_xy[1:]):
        cells.update(supercover_cells(G.xy_to_cell(*a), G.xy_to_cell(*b)))
    assert not cells & conflict
    assert all(min(math.dist(G.cell_center_xy(x), G.cell_center_xy(y)) for y in conflict) >= 1.0 - 1e-9
               for x in cells if x != G.xy_to_cell(*c(128)))
    # it rejoins the global path past C2 and the rest of the path follows on
    assert d.subgoal_xy in [tuple(p) for p in path]
    k = [tuple(p) for p in path].index(d.subgoal_xy)
    assert d.rejoin_index == k + 1
    assert poly_s(path, d.subgoal_xy) > poly_s(path, c(233))


def poly_s(path, xy):
    return Polyline(np.array([c(128)] + list(path))).project(xy)[0]


def test_case3_no_detour_possible_falls_back_to_wait():
    # a corridor one cell wide along the diagonal is impossible; use walls around the path
    occ = np.ones((20, 20), dtype=bool)
    for n in DIAG:
        r, cc = G.cell_from_number(n)
        occ[r, cc] = False
        occ[r, cc + 1] = False  # a staircase corridor so strict diagonal moves are legal
    g = OccupancyGrid(occ)
    ex = CollisionExecutive(detour_planner=planner)
    d = ex.step(0.0, *c(128), path_from(128), g, [track(2, c(233), (-1 / SQ2, 1 / SQ2), (c(170), c(233)))])
    assert (d.action, d.case) == (Action.WAIT, 3)
    assert "no detour" in d.reason


def test_case3_a_rover_passes_before_the_obstacle_arrives():
    # rover from 170 runs the diagonal to 233 then turns east; the route continues the
    # diagonal far to the SE and the obstacle is at its far end coming back slowly
    path = [c(191), c(212), c(233), c(234), c(235), c(236), c(237), c(238)]
    far = G.number_center_xy(19 * 20 + 20)  # (19, 19)
    tr = track(3, far, (-0.3 / SQ2, 0.3 / SQ2), (c(149), far))
    d = CollisionExecutive(detour_planner=planner).step(0.0, *c(170), path, G, [tr])
    assert (d.action, d.case, d.test) == (Action.CONTINUE, 3, "(a)")


def test_same_direction_obstacle_ahead_makes_the_rover_wait():
    # the obstacle is ahead on the diagonal moving the same way, slower: we would catch it
    tr = track(4, c(191), (0.2 / SQ2, -0.2 / SQ2), None)
    d = CollisionExecutive(detour_planner=planner).step(0.0, *c(170), path_from(170), G, [tr])
    assert (d.action, d.test) == (Action.WAIT, "same-direction")


def test_a_track_ahead_on_an_unlearned_route_is_not_followed_onto_it():
    # the path comes down the diagonal onto row 10 at 209 and runs east along it; the obstacle
    # is 2 m further on, moving east a little slower: no meeting on the stretch, Case 3 (b) —
    # but no turn of it has been seen, so it may turn back on a rover following it (seed 1140)
    path = [c(188), c(209)] + [c(n) for n in range(210, 219)]
    rover = tuple((np.asarray(c(167)) + c(188)) / 2)        # 1.41 m off row 10: 0.42 m from its band
    ahead = track(7, c(211), (0.9, 0.0), None)
    d = CollisionExecutive(detour_planner=planner).step(0.0, *rover, path, G, [ahead])
    assert (d.action, d.case, d.test) == (Action.WAIT, 3, "follow") and "not seen end to end" in d.reason
    far = CollisionExecutive(detour_planner=planner).step(0.0, *c(146), [c(167)] + path, G, [ahead])
    assert (far.action, far.test) == (Action.CONTINUE, "follow")      # far from the band yet: re-checked
    old = replace(ahead, first_seen_s=-ExecutiveParams().detour_learn_s - 1.0)
    d = CollisionExecutive(detour_planner=planner).step(0.0, *rover, path, G, [old])
    assert (d.action, d.test) == (Action.CONTINUE, "(b)")            # watched long enough: the paper's (b)
    on_row = CollisionExecutive(detour_planner=planner).step(0.0, *c(209), path[2:], G, [ahead])
    assert on_row.test != "follow"                                    # on its line already: keep following


def test_stop_when_already_inside_the_clearance_ahead():
    tr = track(5, (c(212)[0] + 0.6, c(212)[1] - 0.6), (0.0, 1.0), None)
    d = CollisionExecutive(detour_planner=planner).step(0.0, *c(212), path_from(212), G, [tr])
    assert d.action is Action.STOP


def test_stationary_obstacle_on_the_path_is_detoured():
    tr = track(6, c(254), (0.0, 0.0), None)
    d = CollisionExecutive(detour_planner=planner).step(0.0, *c(191), path_from(191), G, [tr])
    assert d.action is Action.DETOUR
    assert all(math.dist(p, c(254)) > 1.0 for p in d.detour_xy)


def test_a_parked_obstacle_beside_the_path_blocks_it_while_the_safety_gate_holds_the_rover_for_it():
    # Dr = Do = 1: clearance 1.0 m.  Parked 1.1 m off the path it leaves the clearance, but
    # its body is in the gate's stop corridor (0.5 + margin_m 0.2 = 0.7 m): the gate holds a
    # rover driving past, for as long as it stays.  Held for a return on its body: a detour.
    rover = np.asarray(c(233))
    east = np.asarray(c(234)) - rover
    north = np.array([-east[1], east[0]])
    path = [c(k) for k in range(234, 240)]
    centre = np.asarray(c(236)) + 1.1 * north
    parked = track(6, tuple(centre), (0.0, 0.0), None)
    on_body = tuple(centre - 0.45 * north)
    for gate, action in ((None, Action.CONTINUE), (on_body, Action.DETOUR),
                         (tuple(centre - 1.5 * north), Action.CONTINUE)):   # a return not on it
        d = CollisionExecutive(detour_planner=planner).step(0.0, *rover, path, G, [parked], gate_stop_xy=gate)
        assert (d.action, d.test) == (action, "stationary"), (gate, d.reason)
    held = CollisionExecutive(detour_planner=planner).step(0.0, *rover, path, G, [parked], gate_stop_xy=on_body)
    assert "holds the rover at the safety gate" in held.reason
    assert all(math.dist(p, centre) > 1.0 for p in held.detour_xy)


def test_unconfirmed_tracks_are_ignored():
    tr = track(1, (P1[0][0] + 4.0 - SQ2, P1[0][1]), (1.0, 0.0), P1, confirmed=False)
    d = CollisionExecutive(detour_planner=planner).step(0.0, *c(212), path_from(212), G, [tr])
    assert (d.action, d.case) == (Action.CONTINUE, 0)


def test_frontal_detour_waits_until_the_track_is_seen_to_turn():
    """A head-on track never seen to turn has only a straight-on guess for a route: the
    rover waits (the meeting is still > side_act_within_s away); once it has been seen to
    turn at one end (Hypothesis 4's route, the other end guessed) it detours."""
    ex = CollisionExecutive(detour_planner=planner)
    path = path_from(128)
    straight = track(2, c(233), (-1 / SQ2, 1 / SQ2), None)
    d = ex.step(0.0, *c(128), path, G, [straight])
    assert (d.action, d.case, d.test) == (Action.WAIT, 3, "(c)") and "not been seen to turn" in d.reason
    ex.reset()
    half = track(2, c(233), (-1 / SQ2, 1 / SQ2), (c(170), c(233)))
    half = Track(**{**half.__dict__, "turning_points": (c(233),)})
    d = ex.step(0.0, *c(128), path, G, [half])
    assert d.action is Action.DETOUR
    # a detour keeps every cell centre at least the clearance off the route
    band = 1.0
    a, b = np.asarray(c(170)), np.asarray(c(233))
    for q in d.detour_xy[1:]:
        t = np.clip(np.dot(np.asarray(q) - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        assert math.dist(q, a + t * (b - a)) >= band - 1e-9
