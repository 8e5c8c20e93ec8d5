"""The policy's one rule and its WAIT hold (iaco_onboard/collision/policy.py), on hand-made evidence."""

from __future__ import annotations

import pytest

from iaco_onboard.collision.decision import Decision
from iaco_onboard.collision.policy import BACK_OUT_OF_BAND, DRIVE_OUT_OF_BAND, NO_WAIT_IN_BAND, Evidence, choose, hold
from iaco_onboard.safety import Action

C, W, D, R, S = Action.CONTINUE, Action.WAIT, Action.DETOUR, Action.RETREAT, Action.STOP


def verdict(action, tid, t_rc_s=1.0, test="", wait_s=0.0) -> Decision:
    return Decision(action, 2, f"{action.value} for track {tid}", 0.0, tid, t_rc_s=t_rc_s, test=test, wait_s=wait_s)


def joint(action, in_band, tid=9) -> Decision:
    return Decision(action, 2, f"joint {action.value}", 0.0, tid, l_rc_m=0.0 if in_band else 1.5,
                    t_rc_s=0.0 if in_band else 1.5, test="joint")


def test_no_verdict_no_choice():
    assert choose(Evidence(())) is None


def test_the_cheapest_candidate_all_evidence_admits_is_the_costliest_named():
    for actions in [(C, W), (W, D, C), (S, C, D), (C, C)]:
        vs = tuple(verdict(a, i) for i, a in enumerate(actions))
        assert choose(Evidence(vs)).action is max(actions, key=lambda a: a.severity)


def test_among_verdicts_naming_it_the_earliest_conflict_carries_the_decision():
    vs = (verdict(W, 1, t_rc_s=3.0), verdict(W, 2, t_rc_s=1.0), verdict(C, 3, t_rc_s=0.1))
    d = choose(Evidence(vs))
    assert (d.action, d.track_id) == (W, 2)
    assert {o[0] for o in d.others} == {1, 3}


def test_a_verdict_reads_over_the_joint_rollout_naming_the_same_and_the_joint_only_when_costlier():
    d = choose(Evidence((verdict(W, 1, t_rc_s=5.0),), joint(W, in_band=False)))
    assert (d.track_id, d.test) == (1, "")                # the paper's quantities win the tie
    d = choose(Evidence((verdict(C, 1),), joint(W, in_band=False)))
    assert (d.action, d.test) == (W, "joint")


def test_inside_a_band_the_joint_rollout_leaves_a_verdicts_wait_yields():
    wait = verdict(W, 1)
    d = choose(Evidence((wait, verdict(C, 2)), joint(C, in_band=True)))
    assert (d.action, d.test) == (C, "joint")            # its numbers explain why no wait
    assert (d.rule, d.overruled) == (NO_WAIT_IN_BAND, wait.reason) and wait.reason in d.text
    assert {o[3] for o in d.others} == {wait.reason, "continue for track 2"}   # not the joint's own
    d = choose(Evidence((verdict(C, 1), verdict(C, 2)), joint(C, in_band=True)))
    assert (d.action, d.track_id, d.test, d.rule) == (C, 1, "", "")  # nothing yielded: the paper's quantities
    d = choose(Evidence((verdict(W, 1),), joint(R, in_band=True)))
    assert (d.action, d.rule) == (R, "")                 # backing out is no cheaper than the wait
    # a costlier verdict still wins
    assert choose(Evidence((verdict(W, 1), verdict(D, 2)), joint(C, in_band=True))).action is D
    # outside the band, or a joint rollout that stands, the WAIT stays
    assert choose(Evidence((verdict(W, 1),), joint(C, in_band=False))).action is W
    assert choose(Evidence((verdict(W, 1),), joint(W, in_band=True))).action is W


def test_a_clearance_stop_for_a_closing_track_yields_to_the_way_out():
    stop = verdict(S, 4, t_rc_s=0.0, test="clearance")
    back = Decision(R, 2, "back out", 0.0, 4, test="retreat", retreat_xy=((0.0, 0.0), (-1.0, 0.0)))
    d = choose(Evidence((stop,), joint(R, True), way_back=back, closing_ids={4}, hazard_ids={4}))
    assert (d.action, d.rule, d.overruled) == (R, BACK_OUT_OF_BAND, stop.reason)
    d = choose(Evidence((stop,), joint(C, True), closing_ids={4}, hazard_ids={4}))
    assert (d.action, d.rule) == (C, DRIVE_OUT_OF_BAND)
    # not closing, not a hazard of the joint rollout, outside the band, or not a clearance stop: it stands
    assert choose(Evidence((stop,), joint(C, True), way_back=back, hazard_ids={4})).action is S
    assert choose(Evidence((stop,), joint(C, True), closing_ids={4})).action is S
    assert choose(Evidence((stop,), joint(C, False), closing_ids={4}, hazard_ids={4})).action is S
    other = verdict(S, 4, t_rc_s=0.0, test="stationary")
    assert choose(Evidence((other,), joint(C, True), way_back=back, closing_ids={4}, hazard_ids={4})).action is S


def test_a_wait_is_held_until_its_end_unless_a_stop_or_retreat_comes():
    w, held = hold(None, verdict(W, 1, wait_s=2.0), now_s=10.0)
    assert held is w and w.until_s == pytest.approx(12.0)
    d, held2 = hold(held, verdict(C, 1), now_s=11.0)
    assert d.action is W and d.wait_s == pytest.approx(1.0) and d.stamp_s == 11.0 and held2 is held
    d, held3 = hold(held, verdict(R, 1), now_s=11.0)
    assert d.action is R and held3 is None
    d, held4 = hold(held, verdict(C, 1), now_s=12.0)           # its end: chosen again
    assert d.action is C and held4 is None
    d, held5 = hold(held, verdict(W, 2, wait_s=1.0), now_s=12.5)
    assert d.track_id == 2 and held5.until_s == pytest.approx(13.5)
