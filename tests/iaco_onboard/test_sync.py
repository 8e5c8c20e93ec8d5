"""Scans placed where the rover was at their stamps (iaco_onboard.sync)."""

from __future__ import annotations

import math

import pytest

from firmware_iface import ObstacleScan, Pose
from iaco_onboard.sync import SCAN_PENDING_MAX, SCAN_POSE_WAIT_US, PoseScanSync


def scan(us: int) -> ObstacleScan:
    return ObstacleScan(us, 0.0, math.radians(5), (5.0,) * 72, 0.1, 12.0)


def test_a_scan_between_two_poses_is_placed_by_interpolation_and_waits_for_the_later_one():
    s = PoseScanSync(max_gap_us=60_000)
    s.add_pose(Pose(1_000_000, 0.0, 0.0, 0.0))
    assert s.add_scan(scan(1_010_000), -1)
    assert list(s.ready(1_000_000)) == []           # the pose after it has not come yet
    s.add_pose(Pose(1_020_000, 1.0, 2.0, 0.2))
    ((sc, at),) = list(s.ready(1_020_000))
    assert sc.stamp_us == 1_010_000 and at == pytest.approx((0.5, 1.0, 0.1))
    assert s.pending == [] and s.dropped == 0


def test_late_poses_fill_in_and_a_scan_whose_poses_never_come_is_dropped():
    s = PoseScanSync(max_gap_us=60_000)
    s.add_pose(Pose(1_000_000, 0.0, 0.0, 0.0))
    s.add_pose(Pose(1_200_000, 2.0, 0.0, 0.0))
    s.add_late_pose(Pose(1_100_000, 1.0, 0.0, 0.0))
    assert [p.stamp_us for p in s.poses] == [1_000_000, 1_100_000, 1_200_000]
    s.add_late_pose(Pose(1_100_000, 9.0, 9.0, 0.0))  # a duplicate is not kept
    assert len(s.poses) == 3
    assert s.add_scan(scan(1_150_000), -1)           # poses 100 ms apart: too far to place it
    assert list(s.ready(1_200_000)) == [] and s.pending
    assert list(s.ready(1_150_000 + SCAN_POSE_WAIT_US)) == [] and not s.pending and s.dropped == 1


def test_old_duplicate_and_surplus_scans_are_dropped_and_counted():
    s = PoseScanSync()
    assert not s.add_scan(scan(5), 5)                # no newer than the last one used
    assert s.add_scan(scan(10), 5) and not s.add_scan(scan(10), 5)
    for k in range(SCAN_PENDING_MAX):
        s.add_scan(scan(20 + k), 5)
    assert len(s.pending) == SCAN_PENDING_MAX and s.pending[0].stamp_us == 20
    assert s.dropped == 3


def test_poses_before_a_jump_are_void():
    s = PoseScanSync()
    s.add_pose(Pose(2_000_000, 0.0, 0.0, 0.0))
    s.void_before_us = 1_900_000
    s.add_late_pose(Pose(1_800_000, 5.0, 5.0, 0.0))
    assert [p.stamp_us for p in s.poses] == [2_000_000]
    s.clear()
    assert not s.poses and not s.pending
