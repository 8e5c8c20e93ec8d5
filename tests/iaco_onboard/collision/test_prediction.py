"""Prediction (iaco_onboard/collision/prediction.py): Eq 4 folding (in iaco_onboard/motion.py), hypotheses, lost routes.

The paper's 20x20 grid, 1 m cells: cell 212 = (row 10, col 11), 233 = (11, 12); DO_S1
reciprocates on P1 = 229..237 (row 11, cols 8..16, L_DO = 8 m); DO_S2 on
P2 = 170, 191, 212, 233 (the diagonal the rover drives).  Dr = Do = 1, V_R = V_DO = 1.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from iaco_onboard.collision import prediction
from iaco_onboard.collision.executive import CollisionExecutive
from iaco_onboard.collision.params import ExecutiveParams
from iaco_onboard.collision.prediction import motion_from_track
from iaco_onboard.motion import ObstacleMotion, fold_route_position
from iaco_onboard.safety import Action
from iaco_onboard.tracker import Track

from paper_grid import P1, G, c, planner, track, path_from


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


def test_a_track_coasting_towards_a_guessed_route_end_may_also_turn_where_it_was_last_seen():
    """Row 11 (cells 227..237): the track turned at 237 and heads back; its other end A (227)
    is the tracker's guess (free space pushed on past the farthest centre seen, 231).  It is
    coasting (unseen) at col 9.5.  Turning at 227 it is far from 233 when the rover crosses
    there; turning where it was last seen (231) it meets the rover at 233.  With
    the track coasting the executive takes the worse of the two; a track in view keeps the
    single prediction."""
    from iaco_onboard.collision.prediction import track_hypotheses
    route = (c(227), c(237))
    base = track(1, (c(231)[0] - 0.5, c(231)[1]), (-1.0, 0.0), route)
    guessed = Track(**{**base.__dict__, "turning_points": (c(237),), "route_seen": (c(231), c(237)), "coasting": True})
    in_view = Track(**{**guessed.__dict__, "coasting": False})
    on = ExecutiveParams()
    hyps = track_hypotheses(guessed, on)
    assert [h.kind for h in hyps] == ["observed", "seen_route"]
    assert (hyps[1].motion.a, hyps[1].motion.b) == (c(231), c(237))
    assert [h.kind for h in track_hypotheses(in_view, on)] == ["observed"]

    def decide(params, tr):
        return CollisionExecutive(params, planner).step(0.0, *c(191), path_from(191), G, [tr])

    single = decide(on, in_view)
    assert single.action is Action.CONTINUE and single.c_doc_m > 2.0       # far down the row at T_RC
    both = decide(on, guessed)
    assert both.track_id == 1 and both.c_doc_m < 1.0                       # back at 233 with the rover
    assert "side collision" in both.reason and "no side collision" not in both.reason


def test_a_near_track_on_no_learned_route_may_turn_back_now_with_reverse_hypothesis_m():
    """A track on row 11 at col 14 heading +x, no reversal seen yet (linear): the rover's
    diagonal crosses row 11 at 233 (col 12), behind it.  Straight on, it never comes back;
    turned back now (Hypothesis 4: it reciprocates) it is at 233 with the rover.  Within
    ``reverse_hypothesis_m`` of the rover both count; farther away, or off (default), one."""
    from iaco_onboard.collision.prediction import track_hypotheses
    tr = track(1, c(235), (1.0, 0.0))
    near = ExecutiveParams(reverse_hypothesis_m=5.0)
    hyps = track_hypotheses(tr, near, c(191))
    assert [h.kind for h in hyps] == ["observed", "turned_back"] and hyps[1].velocity_m_s == (-1.0, 0.0)
    assert hyps[1].motion.b[0] < hyps[1].motion.a[0]                  # running back -x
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

    from iaco_onboard.onboard_config import OnboardConfig
    shipped = OnboardConfig.load(Path(__file__).parents[3] / "configs" / "onboard.toml").executive
    column = [c(n) for n in (233, 253, 273, 293)]
    tr = track(1, (c(233)[0] + 1.0, c(233)[1]), (1.0, 0.0))

    def decide(params):
        return CollisionExecutive(params, planner).step(0.0, *c(213), column, G, [tr])

    assert decide(ExecutiveParams()).action is Action.CONTINUE
    held = decide(shipped)
    assert held.action is Action.WAIT and held.track_id == 1 and "233" in held.reason, held.reason


def test_a_route_less_track_heading_into_a_wall_also_turns_back_there(monkeypatch):
    """The track of the test above, 0.5 m short of a wall (``free_travel_m``, the tracker's):
    it cannot run on, so it also reciprocates (Hypothesis 4) with its turn at the wall,
    back at 233 as the rover crosses there.  Open space ahead (more than its 5 s
    prediction) or a track followed for less than ``WALL_TURN_MIN_SEEN_S`` leaves the
    straight prediction alone."""
    from iaco_onboard.collision.prediction import track_hypotheses
    tr = replace(track(1, c(235), (1.0, 0.0)), free_travel_m=0.5)
    (straight, turned) = track_hypotheses(tr, ExecutiveParams())
    assert straight.kind == "observed" and straight.motion == motion_from_track(tr, ExecutiveParams())
    assert turned.kind == "wall_turn" and turned.on_route and turned.motion.kind == "reciprocating"
    assert np.allclose((turned.motion.a, turned.motion.b), ((14.5 - 4.5, 8.5), (15.0, 8.5)))   # 5 m: 0.5 on, 4.5 back
    open_space = replace(tr, free_travel_m=5.5)
    assert [h.kind for h in track_hypotheses(open_space, ExecutiveParams())] == ["observed"]
    assert track_hypotheses(replace(tr, vx_m_s=0.0, speed_m_s=0.0, cruise_speed_m_s=0.0), ExecutiveParams())[1:] == []
    fresh = replace(tr, first_seen_s=-0.5)                  # followed 0.5 s: its heading is a guess
    assert [h.kind for h in track_hypotheses(fresh, ExecutiveParams())] == ["observed"]
    with monkeypatch.context() as m:
        m.setattr(prediction, "WALL_TURN_MIN_SEEN_S", 0.5)
        assert len(track_hypotheses(fresh, ExecutiveParams())) == 2

    def decide(params, tr=tr):
        return CollisionExecutive(params, planner).step(0.0, *c(191), path_from(191), G, [tr])

    assert decide(ExecutiveParams(), open_space).case == 1           # no intersection ahead of it
    on = decide(ExecutiveParams())
    assert on.track_id == 1 and on.case == 2 and on.c_doc_m < 0.9    # back at 233 with the rover
    assert "233" in on.reason


def test_a_coasting_track_on_no_learned_route_keeps_its_straight_prediction():
    """Last seen at 234 (x = 13.5) heading +x at 1 m/s, unseen for 6 s since: predicted
    at x = 19.5, moving away from 233, where the rover (at 212) crosses row 11 in 1.4 s.
    Straight on, or turned back now (at 19.5), it misses the rover: one prediction, no
    intersection ahead of it."""
    from iaco_onboard.collision.prediction import track_hypotheses
    base = track(1, (19.5, c(234)[1]), (1.0, 0.0))
    coasting = Track(**{**base.__dict__, "coasting": True})
    p = ExecutiveParams()
    assert [h.kind for h in track_hypotheses(coasting, p, c(212))] == ["observed"]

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
    from iaco_onboard.collision.prediction import lost_route_hypotheses
    from iaco_onboard.tracker import LostRoute
    lr = LostRoute(7, c(229), c(237), 1.0, 1.0, -3.0)
    p = ExecutiveParams()
    far = lost_route_hypotheses([lr], None, p)
    assert len(far) == 2 * 9 and {h.track_id for h in far} == {7} and {h.kind for h in far} == {"lost_route"}
    assert sorted({h.xy[0] for h in far}) == pytest.approx([8.5 + k for k in range(9)])
    assert all((h.motion.kind, h.motion.a, h.motion.b) == ("reciprocating", c(229), c(237)) for h in far)
    assert all(h.on_route and h.turning_points == 2 and h.followed_s == math.inf for h in far)
    assert {h.velocity_m_s for h in far} == {(1.0, 0.0), (-1.0, 0.0)}
    assert {h.motion.forward for h in far[:2]} == {True, False}
    near = lost_route_hypotheses([lr], c(212), p)
    assert all(math.dist(c(212), h.xy) >= 1.5 for h in near) and len(near) == 2 * 6
    assert lost_route_hypotheses([replace(lr, speed_m_s=0.05)], None, p) == []        # no motion to fear
    at = (c(191)[0] + 0.35, c(191)[1] - 0.35)             # 0.5 m on from 191 towards 212
    d = CollisionExecutive(p, planner).step(0.0, *at, path_from(191), G, [], lost_routes=[lr])
    assert d.action is Action.WAIT and d.track_id == 7 and "at cell 233" in d.reason and "before the route" in d.reason
    assert d.reason.endswith("[track 7 was dropped at t=-3.0 s; its route is kept as a hazard]")
    assert CollisionExecutive(p, planner).step(0.0, *at, path_from(191), G, []).action is Action.CONTINUE


def test_a_track_that_slowed_to_a_stop_after_cruising_is_turning_not_parked(monkeypatch):
    """No route learned yet; it cruised at 1 m/s and is at 0.05 m/s now, 0.5 s after it last
    moved: a reversal (Hypothesis 4), predicted setting off again either way at its cruise
    speed — not a stationary obstacle to detour around.  Slow for longer than
    ``TURNAROUND_S``, it is stationary."""
    from iaco_onboard.collision.prediction import motion_from_track, track_hypotheses
    base = track(1, c(234), (0.05, 0.0))
    turning = Track(**{**base.__dict__, "cruise_speed_m_s": 1.0, "last_seen_s": 0.0, "last_moving_s": -0.5})
    parked = Track(**{**turning.__dict__, "last_moving_s": -10.0})
    p = ExecutiveParams()
    hyps = track_hypotheses(turning, p)
    assert [(h.kind, h.velocity_m_s, h.motion.speed_m_s) for h in hyps] == [("turnaround", (1.0, 0.0), 1.0),
                                                                            ("turnaround", (-1.0, 0.0), 1.0)]
    assert {h.motion.kind for h in hyps} == {"linear"}
    assert hyps[0].motion.b[0] > hyps[0].motion.a[0] > hyps[1].motion.b[0]     # setting off either way
    (only,) = track_hypotheses(parked, p)
    assert only.kind == "observed" and only.motion.kind == "stationary" == motion_from_track(parked, p).kind
    with monkeypatch.context() as m:
        m.setattr(prediction, "TURNAROUND_S", 0.0)                       # (0: never)
        assert [h.kind for h in track_hypotheses(turning, p)] == ["observed"]
    # on the rover's diagonal at 234, next to 233: parked, the rover detours around it;
    # turning, it is a moving conflict on row 11 and nothing to detour around
    d_parked = CollisionExecutive(p, planner).step(0.0, *c(191), path_from(191), G, [parked])
    assert d_parked.action is Action.DETOUR and d_parked.test == "stationary"
    d_turning = CollisionExecutive(p, planner).step(0.0, *c(191), path_from(191), G, [turning])
    assert d_turning.test != "stationary" and d_turning.case in (2, 3)


def test_one_scans_hypotheses_and_the_routes_they_rest_on():
    """``scan_hypotheses``: the confirmed tracks' hypotheses (an unconfirmed one is ignored)
    and the lost routes'; ``route_segments``: each route an obstacle reciprocates on, once —
    a learned route, a lost route (many stand-ins, one segment), not a route-less track's
    line and not a route the track has left (stale: it is predicted straight on)."""
    from iaco_onboard.collision.prediction import ROUTE_STALE_M, route_segments, scan_hypotheses
    from iaco_onboard.tracker import LostRoute
    p = ExecutiveParams()
    on = track(1, c(233), (1.0, 0.0), route=P1)
    off = track(2, (c(233)[0], c(233)[1] - ROUTE_STALE_M - 0.5), (1.0, 0.0), route=P1)
    free = track(3, c(128), (0.0, 1.0))
    hidden = track(4, c(296), (1.0, 0.0), route=P1, confirmed=False)
    lr = LostRoute(5, c(128), c(317), 1.0, 0.8, -3.0)
    per_track, lost = scan_hypotheses([on, off, free, hidden], [lr], c(212), p)
    assert [t.id for t, _ in per_track] == [1, 2, 3] and {h.track_id for h in lost} == {5} and len(lost) > 2
    hyps = [h for _, hs in per_track for h in hs] + lost
    assert [h.route is not None for _, hs in per_track for h in hs] == [True, False, False]
    assert route_segments(hyps) == [(c(229), c(237), 1.0), (c(128), c(317), 0.8)]


def test_a_track_seen_going_round_is_predicted_round_its_cycle():
    """A cycle (iaco_onboard.cycle) that its straight route does not explain is the one
    hypothesis: a circuit at the cycle's length over its period, its legs the route."""
    import math

    from iaco_onboard.collision.prediction import track_hypotheses
    from iaco_onboard.collision.params import ExecutiveParams
    from iaco_onboard.tracker import Track

    square = ((0.0, 0.0), (4.0, 0.0), (4.0, 2.0), (0.0, 2.0), (0.0, 0.0))
    tr = Track(1, 0.0, 0.0, 0.5, 0.0, 0.7, 0.5, 30.0, 300, ((1.0, 1.0), (3.0, 1.0)), True, first_seen_s=0.0,
               cruise_speed_m_s=0.5, turning_points=((1.0, 1.0), (3.0, 1.0)), cycle=square, cycle_period_s=24.0)
    (h,) = track_hypotheses(tr, ExecutiveParams())
    assert h.kind == "cycle" and h.motion.kind == "circuit"
    assert h.motion.speed_m_s == 0.5 and h.motion.length_m == 12.0
    np.testing.assert_allclose(h.motion.positions([2.0, 12.0, 24.0]), [[1.0, 0.0], [4.0, 2.0], [0.0, 0.0]], atol=1e-9)
    assert h.route == tuple(zip(square[:-1], square[1:]))
    assert math.isclose(h.motion.time_to_u(6.0), 12.0)
    # a cycle on its own straight route is that route (Hypothesis 4)
    back_and_forth = ((1.0, 1.0), (3.0, 1.2), (1.0, 1.0))
    on_route = Track(1, 1.0, 1.0, 0.5, 0.0, 0.7, 0.5, 30.0, 300, ((1.0, 1.0), (3.0, 1.0)), True,
                     cruise_speed_m_s=0.5, turning_points=((1.0, 1.0), (3.0, 1.0)), cycle=back_and_forth,
                     cycle_period_s=8.0)
    assert [h.kind for h in track_hypotheses(on_route, ExecutiveParams())] == ["observed"]



def test_a_track_may_run_on_at_its_measured_velocity_unless_both_route_ends_were_seen():
    """The run-on hypothesis (the evasion layer's): straight on at the momentary fit, no
    end, from where the track was measured; none when both ends of its route are turns
    seen; standing when the track has no velocity."""
    from iaco_onboard.collision.prediction import measured_motion, run_on_hypothesis
    route_less = track(1, (3.0, 4.0), (0.6, -0.8), None)
    h = run_on_hypothesis(route_less)
    assert h.kind == "run_on" and h.route is None and not h.on_route
    assert h.motion.positions([0.0, 10.0, 1000.0]) == pytest.approx(np.array([[3.0, 4.0], [9.0, -4.0], [603.0, -796.0]]))
    assert h.motion.velocities(50.0)[0] == pytest.approx([0.6, -0.8])
    seen = Track(**{**track(2, c(231), (1.0, 0.0), (c(227), c(237))).__dict__, "route_seen": None})
    guessed = Track(**{**seen.__dict__, "route_seen": (c(229), c(237))})
    assert run_on_hypothesis(seen) is None
    assert run_on_hypothesis(guessed).motion.positions(3.0)[0] == pytest.approx([c(231)[0] + 3.0, c(231)[1]])
    still = track(3, (1.0, 2.0), (0.0, 0.0), None)
    assert measured_motion(still).positions([0.0, 5.0]) == pytest.approx(np.array([[1.0, 2.0], [1.0, 2.0]]))
