"""Collision executive (paper Section 3.2) on hand-built paths and routes, paper numbers.

The paper's 20x20 grid, 1 m cells: cell 212 = (row 10, col 11), 233 = (11, 12); DO_S1
reciprocates on P1 = 229..237 (row 11, cols 8..16, L_DO = 8 m); DO_S2 on
P2 = 170, 191, 212, 233 (the diagonal the rover drives).  Dr = Do = 1, V_R = V_DO = 1.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from iaco_onboard.executive import (BACK_OUT_OF_BAND, DRIVE_OUT_OF_BAND, CollisionExecutive, Decision,
                                    ExecutiveParams, ObstacleMotion, Polyline,
                                    corner_dwells, drive_path, find_intersections, fold_route_position, follower_drive,
                                    joint_passage, joint_stretch, most_restrictive, path_cells, rover_arc_at,
                                    sharp_vertices)
from iaco_onboard.grid import OccupancyGrid, supercover_cells
from iaco_onboard.planners import astar
from iaco_onboard.safety import Action
from iaco_onboard.tracker import Track

G = OccupancyGrid(np.zeros((20, 20), dtype=bool))
SQ2 = math.sqrt(2.0)


def c(n: int) -> tuple[float, float]:
    return G.number_center_xy(n)


def planner(grid, start, goal):
    return astar.plan(grid, start, goal, "strict")


def track(tid, xy, v, route=None, confirmed=True, diameter=1.0) -> Track:
    speed = math.hypot(*v)
    # seen for 5 s; a hand-built route stands for one learned end to end (both turns seen)
    return Track(tid, xy[0], xy[1], v[0], v[1], diameter, speed, 0.0, 10, route, confirmed, -5.0, speed,
                 tuple(route) if route is not None else ())


P1 = (c(229), c(237))
DIAG = [128, 149, 170, 191, 212, 233, 254, 275, 296, 317]  # (6,7) .. (15,16), heading SE


def do_s1(u: float, forward: bool, tid: int = 1) -> Track:
    """DO_S1 at u metres from 229 along P1, heading to 237 when forward."""
    return track(tid, (P1[0][0] + u, P1[0][1]), (1.0 if forward else -1.0, 0.0), P1)


def path_from(number: int) -> list:
    return [c(n) for n in DIAG[DIAG.index(number) + 1:]]


# ----------------------------------------------------------------- Eq 4
def test_eq4_folding_hand_worked():
    assert fold_route_position(19.0, 8.0) == (3.0, True)     # n = 2: 19 - 16 = 3 from the start, forward
    assert fold_route_position(11.0, 8.0) == (5.0, False)    # n = 1: 8 - (11 - 8) = 5, coming back
    assert fold_route_position(5.0, 8.0) == (5.0, True)      # L_DOC <= L_DO: directly
    m = ObstacleMotion("reciprocating", (0.0, 0.0), (8.0, 0.0), 0.0, True, 1.0)
    for l_doc in (0.0, 3.0, 8.0, 11.0, 19.0, 30.5):
        pos, fwd = fold_route_position(l_doc, 8.0)
        assert m.positions(l_doc)[0] == pytest.approx([pos, 0.0])
        if l_doc % 8:
            assert (m.velocities(l_doc)[0][0] > 0) == fwd


# ----------------------------------------------------------- intersections
def test_intersection_definitions():
    poly = Polyline(np.array([c(212)] + path_from(212)))
    side = find_intersections(G, poly, *P1, ExecutiveParams())
    assert [i.kind for i in side] == ["crossing"]
    assert G.cell_number(G.xy_to_cell(*side[0].c_xy[0])) == 233
    assert side[0].s_start_m == pytest.approx(SQ2)
    poly = Polyline(np.array([c(128)] + path_from(128)))
    front = find_intersections(G, poly, c(170), c(233), ExecutiveParams())
    assert [i.kind for i in front] == ["along"]
    ends = [G.cell_number(G.xy_to_cell(*p)) for p in front[0].c_xy]
    assert ends == [170, 233]


# ------------------------------------------------------------------ Case 1
def test_case1_no_intersection_continues():
    ex = CollisionExecutive(detour_planner=planner)
    far = track(1, c(45), (1.0, 0.0), (c(42), c(49)))  # row 2, far from the diagonal
    d = ex.step(0.0, *c(212), path_from(212), G, [far])
    assert (d.action, d.case) == (Action.CONTINUE, 1)


# ------------------------------------------------------------------ Case 2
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
    paper = CollisionExecutive(ExecutiveParams(window_test=False), planner)
    d = paper.step(0.0, *c(212), path_from(212), G, [tr])
    assert d.action is Action.CONTINUE and d.c_doc_m == pytest.approx(1.5)
    ours = CollisionExecutive(ExecutiveParams(window_test=True), planner)
    d = ours.step(0.0, *c(212), path_from(212), G, [tr])
    # 212 is inside the route's clearance + wait_margin band, where the passage test decides
    assert d.action is Action.WAIT and d.test == "passage"
    d = ours.step(0.0, *c(191), path_from(191), G, [do_s1(4.0 - 2 * SQ2 - 1.5, True)])  # same timing from 191
    assert d.action is Action.WAIT and d.test in ("window", "passage")


def test_case2_wait_is_decided_before_the_clearance_band():
    """The rover drives the diagonal at V_R; the WAIT must come while it can still stop
    wait_margin_m outside the route's clearance band (not at a fixed T_RC)."""
    p = ExecutiveParams(wait_margin_m=0.2, stop_decel_m_s2=1.5, reaction_time_s=0.15)
    band = 1.0 + p.wait_margin_m
    s_entry = 2 * SQ2 - band * SQ2            # from 191: band entry along the diagonal
    d_act = p.stop_distance_m(1.0) + 1.0 * p.sim_step_s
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
    assert s + p.stop_distance_m(1.0) - 1.0 * p.sim_step_s <= s_entry   # it stops outside the band


def test_case2_inside_the_band_the_rover_clears_it_instead_of_stopping():
    ex = CollisionExecutive(detour_planner=planner)
    # rover on the route line at 233 heading on; DO_S1 at 229 heading to it: 4 m away
    d = ex.step(0.0, *c(233), path_from(233), G, [do_s1(0.0, True)])
    assert d.action is Action.CONTINUE and "never stop in the band" in d.reason
    # about to be hit anyway (1.5 m away, no trail to back along): it never stands in the
    # band; going on nearly clears it, so that is the least bad way out
    d = ex.step(0.0, *c(233), path_from(233), G, [do_s1(2.5, True)])
    assert d.action is Action.CONTINUE and "least bad" in d.reason


TRAIL_233 = [c(212), c(191), c(170)]   # the diagonal already driven, newest first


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
    p = ExecutiveParams()
    poly = Polyline(np.array([rover] + path))
    hz = CollisionExecutive(p)._hazards([s1, s2])
    s_in, s_out = joint_stretch(poly, hz)
    assert s_in == 0.0 and s_out > 1.0 + 1.2     # one stretch through both bands
    drive = drive_path(poly, 0.0, 1.0, p)
    alone = [joint_passage(poly, [h], s_in, s_out, drive, p.sim_step_s)[0] for h in hz]
    both, who = joint_passage(poly, hz, s_in, s_out, drive, p.sim_step_s)
    assert both == pytest.approx(min(alone)) and who == hz[int(np.argmin(alone))].track_id
    # before the bands (rover at 194, north-east): a joint collision means WAIT outside
    rover = c(194)
    poly = Polyline(np.array([rover, c(213)] + path))
    s_in, s_out = joint_stretch(poly, hz)
    assert s_in > 0.3


def test_corner_dwells_slow_the_rover_schedule():
    poly = Polyline(np.array([c(213), c(233), c(254)]))   # south, then south-east: a 45-degree vertex
    p = ExecutiveParams()
    dw = corner_dwells(poly, p)
    assert len(dw) == 1 and dw[0][0] == pytest.approx(1.0)
    assert dw[0][1] == pytest.approx(math.pi / 4 / p.corner_yaw_rate_rad_s + p.corner_slowdown_s)
    s = rover_arc_at([0.5, 1.5, 1.0 + dw[0][1] + 0.5], 1.0, 0.0, dw)
    assert s == pytest.approx([0.5, 1.0, 1.5])


def test_sharp_vertices_are_found_past_zero_length_segments():
    p = ExecutiveParams()
    path = Polyline(np.array([c(170), c(191), c(191), c(212), c(233), c(253)]))   # SE, then S at 233
    corners = sharp_vertices(path, p.corner_angle_rad)
    assert [round(s, 6) for s, _ in corners] == [round(3 * SQ2, 6)]
    assert corners[0][1] == pytest.approx(math.pi / 4)


def test_drive_from_standstill_matches_the_acceleration_and_cruise_by_hand():
    p = ExecutiveParams()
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
    p = ExecutiveParams()
    straight = Polyline(np.array([[0.0, 0.0], [4.0, 0.0]]))
    bent = Polyline(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]))
    t_straight = drive_path(straight, 0.0, 1.0, p)[0][-1]
    t_bent = drive_path(bent, 0.0, 1.0, p)[0][-1]
    dwell = (math.pi / 2 - p.turn_in_place_rad) / p.corner_yaw_rate_rad_s + p.corner_pause_s
    assert t_bent - t_straight > dwell          # the turn plus braking into / out of the vertex


def test_case2_far_conflict_is_reported_but_not_acted_on():
    ex = CollisionExecutive(detour_planner=planner)
    # rover at 149: C is 4 * sqrt 2 = 5.66 m away, beyond side_act_within_s = 2 s
    # timed to be at 233 when the rover would be: 1.66 m from 229 heading back to it first
    d = ex.step(0.0, *c(149), path_from(149), G, [do_s1(4 * SQ2 - 4.0, False)])
    assert d.action is Action.CONTINUE and d.case == 2
    assert "predicted" in d.reason and d.t_rc_s == pytest.approx(4 * SQ2)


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


# ------------------------------------------------------------------ Case 3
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
    lax = CollisionExecutive(ExecutiveParams(follow_unlearned_route=True), detour_planner=planner)
    assert lax.step(0.0, *rover, path, G, [ahead]).test == "(b)"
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


def test_unconfirmed_tracks_are_ignored():
    tr = track(1, (P1[0][0] + 4.0 - SQ2, P1[0][1]), (1.0, 0.0), P1, confirmed=False)
    d = CollisionExecutive(detour_planner=planner).step(0.0, *c(212), path_from(212), G, [tr])
    assert (d.action, d.case) == (Action.CONTINUE, 0)


# ------------------------------------------------------------ arbitration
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


def test_path_cells_are_the_supercover_in_path_order():
    poly = Polyline(np.array([c(212), c(233)]))
    cells = [G.cell_number(x) for x, _, _ in path_cells(G, poly)]
    assert cells[0] == 212 and cells[-1] == 233 and set(cells) == {212, 213, 232, 233}
    core = [G.cell_number(x) for x, _, k in path_cells(G, poly) if k]
    assert core == [212, 233]


def test_params_validate():
    with pytest.raises(ValueError):
        ExecutiveParams(side_act_within_s=0.5).validate()  # would enter the conflict before deciding
    ExecutiveParams().validate()


def test_just_inside_a_band_a_rover_that_stays_clear_standing_waits_instead_of_backing_out():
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
    ex = CollisionExecutive(ExecutiveParams(stand_horizon_s=0.0))
    d = ex.step(0.0, *rover, path, G, [do_s1(2.0, True)], trail_xy=trail, measured_speed_m_s=0.0)
    assert d.action is Action.RETREAT


def test_frontal_detour_waits_until_the_route_is_seen_end_to_end():
    """A head-on track whose route has been seen to turn at one end only: a detour would
    rejoin the path where the unseen rest of the route may lie, so the rover waits (the
    meeting is still > side_act_within_s away); once both ends are seen it detours."""
    ex = CollisionExecutive(detour_planner=planner)
    path = path_from(128)
    half = track(2, c(233), (-1 / SQ2, 1 / SQ2), (c(170), c(233)))
    half = Track(**{**half.__dict__, "turning_points": (c(233),)})
    d = ex.step(0.0, *c(128), path, G, [half])
    assert (d.action, d.case, d.test) == (Action.WAIT, 3, "(c)") and "end to end" in d.reason
    ex.reset()
    d = ex.step(0.0, *c(128), path, G, [track(2, c(233), (-1 / SQ2, 1 / SQ2), (c(170), c(233)))])
    assert d.action is Action.DETOUR
    # a detour keeps every cell centre at least the clearance off the route
    band = 1.0
    a, b = np.asarray(c(170)), np.asarray(c(233))
    for q in d.detour_xy[1:]:
        t = np.clip(np.dot(np.asarray(q) - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        assert math.dist(q, a + t * (b - a)) >= band - 1e-9


def test_inside_a_band_a_passage_that_keeps_the_clearance_goes_on():
    # rover inside the band of a track that moves slowly away south; going on passes its
    # centre 1.15 m off, clear of the 1.0 m clearance: the rover goes on
    x, y = c(212)
    rover = (x + 1.3, y)
    path = [(x + 6.0, y)]
    tr = track(4, (x + 1.5, y - 1.15), (0.0, -0.2), ((x + 1.5, y - 1.15), (x + 1.5, y - 6.0)))
    d = CollisionExecutive().step(0.0, *rover, path, G, [tr], measured_speed_m_s=1.0)
    assert d.action is Action.CONTINUE and "going on clears" in " ".join(o[3] for o in d.others)


def test_a_frontal_detour_on_the_paper_map_rejoins_beyond_the_routes_band():
    """paper_frontal: DO_S2 learned on 170..212 (one cell short of its real end, 233) and coming
    at the rover at 86.  On the roomy detour base the whole blocked route seals the map, so the
    detour falls back to blocking only the obstacle's stretch — and then used to rejoin at 233,
    the route's (extended) end, where the rover waited and backed off in the band for minutes.
    Its sub-goal must lie off the band."""
    from pathlib import Path
    from iaco_onboard.grid import inflate
    from iaco_onboard.maps import load_map
    m = load_map(Path(__file__).resolve().parents[2] / "configs" / "maps" / "paper_diag20.txt")
    static = m.grid if hasattr(m, "grid") else m
    grid = inflate(static, 0.5)
    ex = CollisionExecutive(ExecutiveParams(detour_body_clearance_m=0.5), detour_planner=planner)
    ex.detour_base_grid = inflate(static, 0.7)
    n = lambda k: grid.number_center_xy(k)  # noqa: E731
    path = [n(k) for k in (107, 128, 149, 170, 191, 212, 233, 254, 275, 296, 317, 338, 359, 380)]
    a, b = n(170), n(212)
    do_s2 = Track(1, *n(191), -1 / SQ2, 1 / SQ2, 1.0, 1.0, 0.0, 10, (b, a), True, -8.0, 1.0, (a, b))
    d = ex.step(0.0, *n(86), path, grid, [do_s2])
    assert (d.action, d.case) == (Action.DETOUR, 3), d.reason
    end = np.asarray(d.detour_xy[-1])
    far_end = np.asarray(b) + ExecutiveParams().detour_far_end_extend_m * (np.asarray(b) - a) / math.dist(a, b)
    assert math.dist(end, far_end) >= 1.0 - 1e-9 and grid.cell_number(grid.xy_to_cell(*end)) != 233, d.detour_xy


def test_a_track_coasting_towards_a_guessed_route_end_may_also_turn_where_it_was_last_seen():
    """Row 11 (cells 227..237): the track turned at 237 and heads back; its other end A (227)
    is the tracker's guess (free space pushed on past the farthest centre seen, 231).  It is
    coasting (unseen) at col 9.5.  Turning at 227 it is far from 233 when the rover crosses
    there; turning where it was last seen (231) it meets the rover at 233.  With
    ``early_turn_hypothesis`` = "coasting" (default) the executive takes the worse of the two;
    "off", or a track in view, keeps the single prediction."""
    from iaco_onboard.executive import track_hypotheses
    route = (c(227), c(237))
    base = track(1, (c(231)[0] - 0.5, c(231)[1]), (-1.0, 0.0), route)
    guessed = Track(**{**base.__dict__, "turning_points": (c(237),), "route_seen": (c(231), c(237)), "coasting": True})
    in_view = Track(**{**guessed.__dict__, "coasting": False})
    on = ExecutiveParams()
    assert len(track_hypotheses(guessed, on)) == 2
    assert track_hypotheses(guessed, on)[1].route == (c(231), c(237))
    assert len(track_hypotheses(in_view, on)) == 1
    assert len(track_hypotheses(in_view, ExecutiveParams(early_turn_hypothesis="always"))) == 2
    assert len(track_hypotheses(guessed, ExecutiveParams(early_turn_hypothesis="off"))) == 1

    def decide(params, tr):
        return CollisionExecutive(params, planner).step(0.0, *c(191), path_from(191), G, [tr])

    single = decide(ExecutiveParams(early_turn_hypothesis="off"), guessed)
    assert single.action is Action.CONTINUE and single.c_doc_m > 2.0       # far down the row at T_RC
    both = decide(on, guessed)
    assert both.track_id == 1 and both.c_doc_m < 1.0                       # back at 233 with the rover
    assert "side collision" in both.reason and "no side collision" not in both.reason
    assert decide(on, in_view).c_doc_m == pytest.approx(single.c_doc_m)
    with pytest.raises(ValueError, match="early_turn_hypothesis"):
        ExecutiveParams(early_turn_hypothesis="sometimes").validate()


def test_a_near_track_on_no_learned_route_may_turn_back_now_with_reverse_hypothesis_m():
    """A track on row 11 at col 14 heading +x, no reversal seen yet (linear): the rover's
    diagonal crosses row 11 at 233 (col 12), behind it.  Straight on, it never comes back;
    turned back now (Hypothesis 4: it reciprocates) it is at 233 with the rover.  Within
    ``reverse_hypothesis_m`` of the rover both count; farther away, or off (default), one."""
    from iaco_onboard.executive import track_hypotheses
    tr = track(1, c(235), (1.0, 0.0))
    near = ExecutiveParams(reverse_hypothesis_m=5.0)
    hyps = track_hypotheses(tr, near, c(191))
    assert len(hyps) == 2 and (hyps[1].vx_m_s, hyps[1].vy_m_s) == (-1.0, 0.0)
    assert len(track_hypotheses(tr, ExecutiveParams(reverse_hypothesis_m=4.0), c(191))) == 1  # 4.47 m away
    assert len(track_hypotheses(tr, ExecutiveParams(), c(191))) == 1

    def decide(params):
        return CollisionExecutive(params, planner).step(0.0, *c(191), path_from(191), G, [tr])

    off = decide(ExecutiveParams())
    assert off.action is Action.CONTINUE and off.case == 1            # no intersection ahead of it
    on = decide(near)
    assert on.track_id == 1 and on.case == 2 and on.c_doc_m < 0.9     # back at 233 with the rover


def test_the_shipped_config_does_not_follow_a_route_less_track_across_its_line():
    """Campaign seed 1120, on the paper grid: the rover at 213 drives down column 12 and
    crosses row 11 at 233 in 1 s; an obstacle on no learned route has just crossed there
    and is 1 m past it, heading +x, 1.4 m from the rover.  Straight on it never comes back
    and the library default goes; the shipped ``configs/onboard.toml`` also has it turn
    back now (``reverse_hypothesis_m``), which brings it back to 233 with the rover."""
    from pathlib import Path

    from iaco_onboard.runtime import OnboardConfig
    shipped = OnboardConfig.load(Path(__file__).parents[2] / "configs" / "onboard.toml").executive
    column = [c(n) for n in (233, 253, 273, 293)]
    tr = track(1, (c(233)[0] + 1.0, c(233)[1]), (1.0, 0.0))

    def decide(params):
        return CollisionExecutive(params, planner).step(0.0, *c(213), column, G, [tr])

    assert decide(ExecutiveParams()).action is Action.CONTINUE
    held = decide(shipped)
    assert held.action is Action.WAIT and held.track_id == 1 and "233" in held.reason, held.reason


def test_a_route_less_track_heading_into_a_wall_also_turns_back_there():
    """The track of the test above, 0.5 m short of a wall (``free_travel_m``, the tracker's):
    it cannot run on, so it also reciprocates (Hypothesis 4) with its turn at the wall,
    back at 233 as the rover crosses there.  Open space ahead (more than its 5 s
    prediction), a track followed for less than ``wall_turn_min_seen_s``, or
    ``wall_turn_hypothesis`` off, leaves the straight prediction alone."""
    from iaco_onboard.executive import track_hypotheses
    tr = replace(track(1, c(235), (1.0, 0.0)), free_travel_m=0.5)
    (straight, turned) = track_hypotheses(tr, ExecutiveParams())
    assert straight == tr and np.allclose(turned.route, ((14.5 - 4.5, 8.5), (15.0, 8.5)))   # 5 m of travel: 0.5 on, 4.5 back
    assert track_hypotheses(replace(tr, free_travel_m=5.5), ExecutiveParams()) == [replace(tr, free_travel_m=5.5)]
    off = ExecutiveParams(wall_turn_hypothesis=False)
    assert track_hypotheses(tr, off) == [tr]
    assert track_hypotheses(replace(tr, vx_m_s=0.0, speed_m_s=0.0, cruise_speed_m_s=0.0), ExecutiveParams())[1:] == []
    fresh = replace(tr, first_seen_s=-0.5)                  # followed 0.5 s: its heading is a guess
    assert track_hypotheses(fresh, ExecutiveParams()) == [fresh]
    assert len(track_hypotheses(fresh, ExecutiveParams(wall_turn_min_seen_s=0.5))) == 2

    def decide(params):
        return CollisionExecutive(params, planner).step(0.0, *c(191), path_from(191), G, [tr])

    assert decide(off).case == 1                                     # no intersection ahead of it
    on = decide(ExecutiveParams())
    assert on.track_id == 1 and on.case == 2 and on.c_doc_m < 0.9    # back at 233 with the rover
    assert "233" in on.reason


def test_a_coasting_track_on_no_learned_route_keeps_its_straight_prediction():
    """Last seen at 234 (x = 13.5) heading +x at 1 m/s, unseen for 6 s since: predicted
    at x = 19.5, moving away from 233, where the rover (at 212) crosses row 11 in 1.4 s.
    Straight on, or turned back now (at 19.5), it misses the rover: one prediction, no
    intersection ahead of it."""
    from iaco_onboard.executive import track_hypotheses
    base = track(1, (19.5, c(234)[1]), (1.0, 0.0))
    coasting = Track(**{**base.__dict__, "coasting": True})
    p = ExecutiveParams()
    assert track_hypotheses(coasting, p, c(212)) == [coasting]

    def decide(params):
        return CollisionExecutive(params, planner).step(6.0, *c(212), path_from(212), G, [coasting])

    assert decide(p).action is Action.CONTINUE and decide(p).case == 1
    now_only = ExecutiveParams(reverse_hypothesis_m=10.0)
    assert decide(now_only).action is Action.CONTINUE        # turned back now: clear of 233


def test_a_lost_route_keeps_the_rover_out_of_its_band():
    """A lost route on row 11 (cells 229..237, x 8.5..16.5; its track dropped, phase
    unknown): stand-ins every metre along it, each heading either way, none within 1.5 m of
    the rover.  The rover past 191, about to cross row 11 at 233, waits before the band; with
    no lost route it drives on."""
    from iaco_onboard.executive import lost_route_tracks
    from iaco_onboard.tracker import LostRoute
    lr = LostRoute(7, c(229), c(237), 1.0, 1.0, -3.0)
    p = ExecutiveParams()
    far = lost_route_tracks([lr], p, None, 0.0)
    assert len(far) == 2 * 9 and {t.id for t in far} == {7}
    assert sorted({t.x_m for t in far}) == pytest.approx([8.5 + k for k in range(9)])
    assert all(t.route == (c(229), c(237)) and t.confirmed and t.coasting for t in far)
    assert {(t.vx_m_s, t.vy_m_s) for t in far} == {(1.0, 0.0), (-1.0, 0.0)}
    near = lost_route_tracks([lr], p, c(212), 0.0)
    assert all(math.dist(c(212), (t.x_m, t.y_m)) >= 1.5 for t in near) and len(near) == 2 * 6
    assert lost_route_tracks([replace(lr, speed_m_s=0.05)], p, None, 0.0) == []        # no motion to fear
    at = (c(191)[0] + 0.35, c(191)[1] - 0.35)             # 0.5 m on from 191 towards 212
    d = CollisionExecutive(p, planner).step(0.0, *at, path_from(191), G, lost_route_tracks([lr], p, at, 0.0))
    assert d.action is Action.WAIT and d.track_id == 7 and "at cell 233" in d.reason and "before the route" in d.reason
    assert CollisionExecutive(p, planner).step(0.0, *at, path_from(191), G, []).action is Action.CONTINUE


def test_a_track_that_slowed_to_a_stop_after_cruising_is_turning_not_parked():
    """No route learned yet; it cruised at 1 m/s and is at 0.05 m/s now, 0.5 s after it last
    moved: a reversal (Hypothesis 4), predicted setting off again either way at its cruise
    speed — not a stationary obstacle to detour around.  Slow for longer than
    ``turnaround_s``, it is stationary."""
    from iaco_onboard.executive import motion_from_track, track_hypotheses
    base = track(1, c(234), (0.05, 0.0))
    turning = Track(**{**base.__dict__, "cruise_speed_m_s": 1.0, "last_seen_s": 0.0, "last_moving_s": -0.5})
    parked = Track(**{**turning.__dict__, "last_moving_s": -10.0})
    p = ExecutiveParams()
    hyps = track_hypotheses(turning, p)
    assert [(h.vx_m_s, h.speed_m_s) for h in hyps] == [(1.0, 1.0), (-1.0, 1.0)]
    assert {motion_from_track(h, p).kind for h in hyps} == {"linear"}
    assert track_hypotheses(parked, p) == [parked] and motion_from_track(parked, p).kind == "stationary"
    assert track_hypotheses(turning, ExecutiveParams(turnaround_s=0.0)) == [turning]
    # on the rover's diagonal at 234, next to 233: parked, the rover detours around it;
    # turning, it is a moving conflict on row 11 and nothing to detour around
    d_parked = CollisionExecutive(p, planner).step(0.0, *c(191), path_from(191), G, [parked])
    assert d_parked.action is Action.DETOUR and d_parked.test == "stationary"
    d_turning = CollisionExecutive(p, planner).step(0.0, *c(191), path_from(191), G, [turning])
    assert d_turning.test != "stationary" and d_turning.case in (2, 3)


def _paper_frontal_detour_setup():
    """paper_diag20 with DO_S2 at 191 coming at a rover standing at 86, its route learned
    0.15 m past both cell centres (170, 233) as the tracker learns it (the centres it turned
    at lie a little beyond them), and an executive built as the runtime builds it."""
    from pathlib import Path
    from iaco_onboard.grid import inflate
    from iaco_onboard.maps import load_map
    m = load_map(Path(__file__).resolve().parents[2] / "configs" / "maps" / "paper_diag20.txt")
    static = m.grid if hasattr(m, "grid") else m
    grid = inflate(static, 0.5)
    n = grid.number_center_xy
    path = [n(k) for k in (107, 128, 149, 170, 191, 212, 233, 254, 275, 296, 317, 338, 359, 380)]
    a0, b0 = np.asarray(n(170)), np.asarray(n(233))
    u = (b0 - a0) / np.linalg.norm(b0 - a0)
    a, b = tuple(a0 - 0.15 * u), tuple(b0 + 0.15 * u)

    def executive(fine: bool, cls=CollisionExecutive) -> CollisionExecutive:
        ex = cls(ExecutiveParams(detour_body_clearance_m=0.6), detour_planner=planner)
        ex.detour_base_grid = inflate(static, 0.6)
        if fine:
            ex.detour_fine_grid = inflate(static.subdivided(2), 0.6)
            ex.static_grid = static
        return ex

    return static, grid, n, path, a, b, executive


def _polyline_length(pts) -> float:
    return float(np.sum(np.hypot(*np.diff(np.asarray(pts, dtype=float), axis=0).T)))


def test_a_frontal_detour_on_finer_cells_takes_the_gap_map_cells_seal():
    """paper_frontal: between the wall block above row 6 and the route's start near 170 the
    rover's centre has a 0.8 m wide corridor (0.6 m off the wall, 1 m off the route), but no
    map-cell centre lies in it: on map cells the detour went 25 m round the block (and its
    fallback, which blocks only the obstacle's stretch, came 0.9 m from the route).  On half
    cells it takes the gap, about 14.5 m, keeping (Dr + Do)/2 off the route and Dr/2 + 0.1 m
    off the walls on every segment after shortening."""
    from iaco_onboard.executive import point_segment_distance
    from iaco_onboard.grid import segment_clearance_m
    static, grid, n, path, a, b, executive = _paper_frontal_detour_setup()
    do_s2 = Track(1, *n(191), -1 / SQ2, 1 / SQ2, 1.0, 1.0, 0.0, 10, (b, a), True, -8.0, 1.0, (a, b))
    coarse = executive(False).step(0.0, *n(86), path, grid, [do_s2])
    fine = executive(True).step(0.0, *n(86), path, grid, [do_s2])
    assert coarse.action is Action.DETOUR and fine.action is Action.DETOUR, (coarse.reason, fine.reason)
    coarse_pts = [n(86)] + list(coarse.detour_xy)
    fine_pts = [n(86)] + list(fine.detour_xy)
    assert _polyline_length(coarse_pts) > 20.0
    assert _polyline_length(fine_pts) < 16.0, fine.detour_xy
    assert len(fine.detour_xy) <= 8                     # shortened, not a staircase of half cells
    assert float(point_segment_distance(np.asarray(fine_pts), a, b).min()) >= 1.0
    for p, q in zip(fine.detour_xy[:-1], fine.detour_xy[1:]):
        assert segment_clearance_m(static, p, q) >= 0.6 - 1e-9, (p, q)


def test_a_detour_for_one_hypothesis_keeps_off_the_routes_of_the_others():
    """A coasting DO_S2 has two hypotheses: its learned route 170..233 and the stretch seen
    this time, 170..191 (it may turn where it was last seen).  A detour planned for the short
    one used to rejoin the path 0.2 m from the real route (HIL paper_frontal, a sub-goal at
    the route's end: the rover met the obstacle there and backed out 5 m); it must keep off
    every hypothesis' route."""
    from iaco_onboard.executive import point_segment_distance
    static, grid, n, path, a, b, executive = _paper_frontal_detour_setup()

    class WithoutSiblings(CollisionExecutive):
        def _plan_detour(self, *args, **kwargs):
            self._sibling_routes = []
            return super()._plan_detour(*args, **kwargs)

    tr = Track(1, *n(191), -1 / SQ2, 1 / SQ2, 1.0, 1.0, 0.0, 10, (b, a), True, -8.0, 1.0, (a, b),
               route_seen=(a, n(191)), coasting=True)
    d = executive(True).step(0.0, *n(86), path, grid, [tr])
    assert d.action is Action.DETOUR, d.reason
    assert float(point_segment_distance(np.asarray([n(86)] + list(d.detour_xy)), a, b).min()) >= 1.0
    old = executive(True, WithoutSiblings).step(0.0, *n(86), path, grid, [tr])
    assert old.action is Action.DETOUR
    assert float(point_segment_distance(np.asarray(old.detour_xy[-1:]), a, b).min()) < 1.0   # the bug, shown


def test_a_detour_is_planned_once_for_the_same_blocked_grid():
    """While a WAIT hold stands, every scan re-plans the detour it will not take; with the
    same blocked grid, start and sub-goal the planner is not run again."""
    static, grid, n, path, a, b, executive = _paper_frontal_detour_setup()
    calls = []
    ex = executive(True)
    ex.detour_planner = lambda g, s, t: calls.append((s, t)) or planner(g, s, t)
    do_s2 = Track(1, *n(191), -1 / SQ2, 1 / SQ2, 1.0, 1.0, 0.0, 10, (b, a), True, -8.0, 1.0, (a, b))
    first = ex.step(0.0, *n(86), path, grid, [do_s2])
    k = len(calls)
    assert k >= 1 and first.action is Action.DETOUR
    again = ex.step(0.1, *n(86), path, grid, [do_s2])
    assert len(calls) == k and again.detour_xy == first.detour_xy
    b2 = (b[0] - 0.2, b[1] + 0.2)                                  # the route learned shorter: another grid
    shorter = Track(1, *n(191), -1 / SQ2, 1 / SQ2, 1.0, 1.0, 0.0, 10, (b2, a), True, -8.0, 1.0, (a, b2))
    assert ex.step(0.2, *n(86), path, grid, [shorter]).action is Action.DETOUR
    assert len(calls) > k


def test_a_fine_detour_grid_is_matched_by_cell_counts_not_float_sizes():
    """12 cells of 0.1 m in thirds: 36 x (0.1 / 3) m is not 12 x 0.1 m in floats, and the fine
    grid used to be ignored for it; another origin is another map."""
    from iaco_onboard.executive import _same_extent
    g = OccupancyGrid(np.zeros((5, 12), dtype=bool), 0.1, (0.3, -0.2))
    assert g.subdivided(3).size_m != g.size_m
    assert _same_extent(g.subdivided(3), g) and _same_extent(g, g.subdivided(3)) and _same_extent(g, g)
    assert not _same_extent(OccupancyGrid(np.zeros((5, 12), dtype=bool), 0.1, (0.4, -0.2)).subdivided(3), g)
    assert not _same_extent(OccupancyGrid(np.zeros((5, 13), dtype=bool), 0.1, (0.3, -0.2)).subdivided(3), g)
