"""LinkRates: the timeouts that follow the rates the vehicle granted (pure)."""

import pytest

from iaco_onboard.link_rates import (NO_ANSWER, REACHED_QUIET_S, SCAN_POSE_MAX_GAP_US, SCAN_POSE_MAX_INTERP_US,
                                     LinkRates)


def test_the_pose_timeouts_follow_the_slower_pose_stream_never_below_the_floor():
    r = LinkRates(pose_timeout_floor_s=0.5, scan_timeout_floor_s=0.5)
    assert (r.pose_timeout_s, r.scan_pose_max_gap_us, r.reached_quiet_s) == (0.5, SCAN_POSE_MAX_GAP_US, REACHED_QUIET_S)
    assert "pose timeout 0.50 s" in r.answer("LOCAL_POSITION_NED", 50.0, 40.0, "ACCEPTED")
    assert r.pose_timeout_s == 0.5 and r.scan_pose_max_gap_us == 75_000      # 3 periods at 40 Hz
    assert r.reached_quiet_s == pytest.approx(0.125)                         # 5 periods at 40 Hz
    r.answer("ATTITUDE", 50.0, 2.0, "ACCEPTED")
    assert r.pose_timeout_s == pytest.approx(1.5) and r.scan_pose_max_gap_us == SCAN_POSE_MAX_INTERP_US
    r.answer("ATTITUDE", 50.0, 0.0, "DENIED")                                # nothing granted: 1 Hz
    assert r.pose_timeout_s == pytest.approx(3.0)
    assert r.streams["ATTITUDE"] == {"asked_hz": 50.0, "granted_hz": 0.0, "result": "DENIED"}


def test_no_answer_changes_nothing_and_is_recorded_once():
    r = LinkRates(pose_timeout_floor_s=0.5, scan_timeout_floor_s=0.5)
    r.answer("LOCAL_POSITION_NED", 50.0, 10.0, "ACCEPTED")
    before = (r.pose_timeout_s, r.scan_pose_max_gap_us, r.reached_quiet_s)
    assert r.answer("ATTITUDE", 50.0, 0.0, NO_ANSWER) is None
    assert (r.pose_timeout_s, r.scan_pose_max_gap_us, r.reached_quiet_s) == before
    assert r.streams["ATTITUDE"]["result"] == NO_ANSWER


def test_the_scan_timeout_follows_distance_sensor_only_when_it_carries_the_scans():
    off = LinkRates(pose_timeout_floor_s=0.5, scan_timeout_floor_s=0.5)
    assert off.answer("DISTANCE_SENSOR", 10.0, 1.0, "ACCEPTED") == "" and off.scan_timeout_s == 0.5
    on = LinkRates(pose_timeout_floor_s=0.5, scan_timeout_floor_s=0.5, scans_from_distance_sensor=True)
    assert "scan timeout 3.00 s" in on.answer("DISTANCE_SENSOR", 10.0, 1.0, "ACCEPTED")
    assert on.pose_timeout_s == 0.5
