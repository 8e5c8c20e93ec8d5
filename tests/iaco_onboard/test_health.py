"""Sensor and pose health (iaco_onboard/health.py), and the gate as the runtime uses it."""

from __future__ import annotations

import math
import time
import uuid

import numpy as np
import pytest

from firmware_iface import ObstacleScan, Pose, VehicleMode, VehicleState, VelocitySetpoint, open_link
from iaco_onboard.evasion import EvasionResult
from iaco_onboard.health import PoseHealth, ScanHealth, scan_fault, scan_layout
from iaco_onboard.runtime import OnboardConfig, Runtime, State
from iaco_onboard.safety import Action, ActionRequest, arbitrate

LAYOUT = scan_layout(0.0, 2 * math.pi / 72, 72)


# ----------------------------------------------------------------------------- plausibility
def test_a_scan_with_some_returns_is_plausible_and_one_with_none_is_not():
    assert scan_fault([math.inf] * 71 + [2.0], 0.1, LAYOUT, LAYOUT) == ""
    assert scan_fault([math.inf] * 72, 0.1, LAYOUT, None) == ""          # an open field
    assert "without a reading" in scan_fault([math.nan] * 72, 0.1, LAYOUT, None)
    assert "without a reading" in scan_fault([-1.0] * 72, 0.1, LAYOUT, None)


def test_every_sector_at_the_minimum_range_is_a_blocked_lidar_but_one_close_return_is_not():
    assert "minimum range" in scan_fault([0.1] * 72, 0.1, LAYOUT, None)
    assert "minimum range" in scan_fault([0.05] * 72, 0.1, LAYOUT, None)
    assert scan_fault([0.1] * 71 + [3.0], 0.1, LAYOUT, None) == ""
    assert "minimum range" in scan_fault([0.05] * 36 + [math.nan] * 36, 0.1, LAYOUT, None)   # partial view


def test_a_layout_that_changes_mid_run_is_a_fault():
    assert "layout changed" in scan_fault([2.0] * 36, 0.1, scan_layout(0.0, 2 * math.pi / 36, 36), LAYOUT)
    assert "layout changed" in scan_fault([2.0] * 72, 0.1, scan_layout(0.5, 2 * math.pi / 72, 72), LAYOUT)
    assert scan_fault([2.0] * 72, 0.1, scan_layout(2 * math.pi, 2 * math.pi / 72, 72), LAYOUT) == ""


# ----------------------------------------------------------------------------- freshness
def test_scan_health_holds_before_the_first_scan_and_when_the_newest_is_too_old():
    h = ScanHealth(timeout_s=0.5)
    assert h.hold_reason(1.0, 0.0) == "no obstacle scan yet"
    h.used(1.0, LAYOUT)
    assert h.hold_reason(1.0, 0.0).startswith("obstacle scans not yet steady (1 of 3")
    h.used(0.9, LAYOUT)                                        # an older one: not a run
    h.used(1.0, LAYOUT)                                        # a duplicate: not a run either
    assert h.run == 1
    h.used(1.1, LAYOUT)
    h.used(1.2, LAYOUT)
    assert h.hold_reason(1.2, 0.0) == "" and h.hold_reason(1.6, 0.0) == ""
    assert h.hold_reason(1.8, 0.0) == "no obstacle scan for 0.60 s"
    # a silent link freezes the vehicle clock: the local clock carries the age on
    assert h.hold_reason(1.4, 0.4) == "no obstacle scan for 0.60 s"


def test_implausible_scans_are_counted_and_never_refresh_the_age():
    h = ScanHealth(timeout_s=0.5)
    for t in (0.8, 0.9, 1.0):
        h.used(t, LAYOUT)
    for _ in range(5):
        assert h.check([math.nan] * 72, 0.1, LAYOUT)
    assert h.faults == 5 and h.last_used_stamp_s == 1.0
    assert "without a reading" in h.hold_reason(2.0, 0.0)
    assert h.check([3.0] * 72, 0.1, LAYOUT) == ""
    h.used(2.0, LAYOUT)
    assert h.fault_reason == "" and "not yet steady" in h.hold_reason(2.1, 0.0)   # a run starts again
    h.used(2.1, LAYOUT)
    h.used(2.2, LAYOUT)
    assert h.hold_reason(2.2, 0.0) == ""


def test_one_scan_from_a_dying_lidar_is_no_resumption():
    h = ScanHealth(timeout_s=0.5)
    for t in (1.0, 1.1, 1.2):
        h.used(t, LAYOUT)
    assert h.hold_reason(1.2, 0.0) == ""
    h.used(2.5, LAYOUT)                                        # after a 1.3 s gap
    assert h.run == 1 and "not yet steady" in h.hold_reason(2.5, 0.0)
    # a scan between implausible ones does not make a run
    h.check([math.nan] * 72, 0.1, LAYOUT)
    h.used(2.6, LAYOUT)
    assert h.run == 1


def test_a_pose_further_than_the_vehicle_can_drive_is_a_jump():
    p = PoseHealth(max_speed_m_s=1.0, jump_margin_m=0.3)
    assert p.update(0.0, 0.0, 0.0) == ""
    assert p.update(0.02, 0.02, 0.0) == ""                  # 1 m/s
    assert p.update(1.02, 1.0, 0.0) == ""                   # a second of silence, 1 m on
    why = p.update(1.04, 3.5, 0.0)
    assert why.startswith("pose jumped 2.50 m in 0.02 s") and p.jumps == 1
    assert p.update(1.06, 3.52, 0.0) == ""                  # consistent from the new pose on


# ----------------------------------------------------------------------------- arbitration
def test_most_restrictive_wins_and_carries_its_source():
    cmd = ActionRequest(Action.CONTINUE, "evasion", "command")
    stop = ActionRequest(Action.STOP, "scan", "no obstacle scan for 0.62 s", 0.0)
    assert arbitrate([cmd, stop]) is stop
    assert arbitrate([cmd]) is cmd
    near = ActionRequest(Action.STOP, "safety", "return 0.4 m ahead", 0.0)
    assert arbitrate([cmd, ActionRequest(Action.WAIT, "executive", "w", 2.0), near]) is near


# ----------------------------------------------------------------------------- the gate in the runtime
class _Bench:
    """A runtime on an in-process CAN bus, fed by hand (no threads)."""

    def __init__(self, tmp_path, vehicle: dict | None = None, **safety):
        from dataclasses import replace
        from iaco_onboard.grid import OccupancyGrid
        name = f"can:virtual:gate-{uuid.uuid4().hex[:8]}"
        self.link, self.vehicle = open_link(name, "companion"), open_link(name, "vehicle")
        cfg = OnboardConfig().with_rover(0.8)
        cfg = replace(cfg, safety=replace(cfg.safety, **safety), vehicle=replace(cfg.vehicle, **(vehicle or {})))
        grid = OccupancyGrid(np.zeros((10, 10), dtype=bool), 1.0)
        self.clock_s = 100.0
        self.rt = Runtime(self.link, cfg, grid, (8.5, 1.5), events_path=tmp_path / "events.jsonl",
                          clock=lambda: self.clock_s)
        self.rt.start()
        self.stamp_us = 1_000_000

    def step(self, ranges=None, dt_s: float = 0.1, x_m: float = 1.5, yaw_rad: float = 0.0, extra=()):
        self.clock_s += dt_s
        self.stamp_us += int(dt_s * 1e6)
        batch = [VehicleState(VehicleMode.GUIDED, True, self.stamp_us)]
        if ranges is not None:   # the scan first: it waits for the pose of its stamp, then both are used
            batch.append(ObstacleScan(self.stamp_us, 0.0, 2 * math.pi / len(ranges), tuple(ranges), 0.1, 8.0))
        batch.append(Pose(self.stamp_us, x_m, 1.5, yaw_rad))
        batch.extend(extra)
        self.rt.process(batch)
        self.rt.tick(self.clock_s)
        return self.last_setpoint()

    def last_setpoint(self):
        got = None
        while (m := self.vehicle.recv(0.0)) is not None:
            if isinstance(m, VelocitySetpoint):
                got = m
        return got

    def close(self):
        self.vehicle.close()
        self.link.close()


def _reasons(rt) -> list[str]:
    return [e["reason"] for e in rt.events.records]


def test_the_runtime_holds_without_scans_and_drives_once_fresh_scans_keep_coming(tmp_path):
    b = _Bench(tmp_path)
    try:
        for _ in range(10):
            sp = b.step()
        assert sp is not None and (sp.speed_m_s, sp.yaw_rate_rad_s) == (0.0, 0.0)
        assert "holding: no obstacle scan yet" in _reasons(b.rt) and b.rt.hold.cause == "scan"
        open_field = [math.inf] * 72
        moving = []
        for _ in range(10):
            sp = b.step(open_field)
            moving.append(sp.speed_m_s > 0)
        assert moving[0] is False and moving[-1] is True      # resumed only after the confirmation
        assert any(r.startswith("resumed after: no obstacle scan yet") for r in _reasons(b.rt))
        for _ in range(8):                                       # the lidar dies
            sp = b.step(None)
        assert sp.speed_m_s == 0.0 and b.rt.hold.cause == "scan"
        assert any(r.startswith("holding: no obstacle scan for") for r in _reasons(b.rt))
    finally:
        b.close()


def test_implausible_scans_hold_the_rover_like_missing_ones(tmp_path):
    b = _Bench(tmp_path)
    try:
        for _ in range(8):
            b.step([math.inf] * 72)
        assert b.step([math.inf] * 72).speed_m_s > 0
        for _ in range(8):
            sp = b.step([0.05] * 72)                     # blocked: every sector under min range
        assert sp.speed_m_s == 0.0 and b.rt.scan_health.faults == 8
        assert sum(r.startswith("scan rejected") for r in _reasons(b.rt)) == 1   # one event per fault run
    finally:
        b.close()


def test_a_pose_jump_holds_and_replans_from_the_new_pose(tmp_path):
    b = _Bench(tmp_path)
    try:
        for _ in range(8):
            b.step([math.inf] * 72)
        assert b.step([math.inf] * 72).speed_m_s > 0
        sp = b.step([math.inf] * 72, x_m=4.5)            # 3 m in 0.1 s
        assert sp.speed_m_s == 0.0 and b.rt.mission.active_path is None
        for _ in range(9):                                # 9 consistent poses: not yet
            sp = b.step([math.inf] * 72, x_m=4.5)
            assert sp.speed_m_s == 0.0 and b.rt.mission.active_path is None
        for _ in range(12):
            sp = b.step([math.inf] * 72, x_m=4.5)
        assert sum(r.startswith("poses consistent again: replanning from (4.50, 1.50)") for r in _reasons(b.rt)) == 1
        assert b.rt.mission.active_path is not None and tuple(b.rt.mission.active_path[0]) != (1.5, 1.5)
        assert sp.speed_m_s > 0
    finally:
        b.close()


def test_an_evasion_never_sends_what_the_safety_monitor_would_stop(tmp_path):
    b = _Bench(tmp_path)
    try:
        for _ in range(8):
            b.step([math.inf] * 72)
        # an unmapped return 0.6 m dead ahead: inside the stop distance of any forward motion
        ranges = [math.inf] * 72
        ranges[0] = 0.6
        forward = EvasionResult(True, 0.8, 0.0, -1.0, 0.5, 1, 0.5, "crafted: drive forward", started=True)
        b.rt.evasion.check = lambda *a, **k: forward
        sp = b.step(ranges)
        assert sp is not None and sp.speed_m_s == 0.0
        assert b.rt.evasions_overruled >= 1
        assert sum(r.startswith("evasion overruled (safety)") for r in _reasons(b.rt)) == 1   # once an episode
        # a manoeuvre away from it is not stopped
        backward = EvasionResult(True, -0.4, 0.0, -1.0, 0.5, 1, 0.5, "crafted: back away")
        b.rt.evasion.check = lambda *a, **k: backward
        assert b.step(ranges).speed_m_s == pytest.approx(-0.4)
    finally:
        b.close()


def test_without_a_lidar_by_configuration_the_rover_drives_slowly_on_the_same_arcs_and_says_so(tmp_path):
    b = _Bench(tmp_path, scans="none", blind_max_speed_m_s=0.3)
    try:
        assert any("NO OBSTACLE SENSOR" in r for r in _reasons(b.rt))
        sps = [b.step(yaw_rad=0.3) for _ in range(15)]          # heading off the path: it steers back
        assert max(sp.speed_m_s for sp in sps) == pytest.approx(0.3) and b.rt.hold.cause == ""
        turning = [sp for sp in sps if sp.speed_m_s > 0 and sp.yaw_rate_rad_s != 0]
        assert turning
        cmd = b.rt.follower.command(1.5, 1.5, 0.3, b.rt.mission.active_path, b.rt.mission.progress_m)
        assert turning[-1].yaw_rate_rad_s / turning[-1].speed_m_s == pytest.approx(
            cmd.yaw_rate_rad_s / cmd.speed_m_s, rel=0.01)        # the same curvature, slower
    finally:
        b.close()


def test_the_gate_never_sends_a_car_a_turn_in_place(tmp_path):
    b = _Bench(tmp_path, vehicle={"steering": "ackermann", "min_turn_radius_m": 0.5})
    try:
        for _ in range(8):
            b.step([math.inf] * 72)
        ranges = [math.inf] * 72
        ranges[0] = 0.9                                   # unmapped, ahead: the stop zone's "ahead" rule
        for _ in range(5):
            sp = b.step(ranges, yaw_rad=0.4)
            assert sp.speed_m_s == 0.0 and sp.yaw_rate_rad_s == 0.0, sp
        assert b.rt.safety_stop_reason
    finally:
        b.close()


def test_after_a_pose_jump_late_poses_and_scans_from_before_it_are_void(tmp_path):
    b = _Bench(tmp_path)
    try:
        for _ in range(8):
            b.step([math.inf] * 72)
        before_us = b.stamp_us
        b.step([math.inf] * 72, x_m=4.5)                  # the jump
        late = Pose(before_us + 50_000, 1.6, 1.5, 0.0)    # stamped between the last good pose and the jump
        late_scan = ObstacleScan(before_us + 60_000, 0.0, 2 * math.pi / 72, (2.0,) * 72, 0.1, 8.0)
        b.step([math.inf] * 72, x_m=4.5, extra=[late, late_scan])
        assert all(p.stamp_us >= b.rt.sync.void_before_us for p in b.rt.sync.poses)
        assert b.rt.tracker.last_scan is None or b.rt._last_scan_stamp_us > late_scan.stamp_us
    finally:
        b.close()


def test_an_unknown_scan_mode_is_rejected_at_load(tmp_path):
    from iaco_onboard.config import ConfigError
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[safety]\nscans = "maybe"\n')
    with pytest.raises(ConfigError, match="scans"):
        OnboardConfig.load(cfg)


def test_a_hold_starts_at_once_and_ends_only_after_a_steady_spell():
    """HoldLatch on the vehicle clock: a cause holds at once (one episode per cause), a
    change of cause is a new episode, and the hold ends only once no cause came for
    ``resume_confirm_s``; a cause within that spell starts it again; a clock that went
    back starts the spell from there."""
    from iaco_onboard.health import HoldLatch
    latch = HoldLatch(0.3)
    assert latch.update("", "", 0.0).holding is False
    on = latch.update("scan", "no obstacle scan yet", 1.0)
    assert on.holding and on.started and (latch.cause, latch.reason) == ("scan", "no obstacle scan yet")
    assert latch.update("scan", "no obstacle scan for 0.6 s", 1.1) == type(on)(True)   # same episode
    assert latch.update("pose", "pose stale", 1.2).started and dict(latch.counts) == {"scan": 1, "pose": 1}
    assert latch.update("", "", 1.3).holding and latch.update("", "", 1.5).holding    # 0.2 s steady
    assert latch.update("pose", "pose stale", 1.55).holding and not latch.update("pose", "", 1.56).started
    assert latch.update("", "", 1.6).holding and latch.update("", "", 1.85).holding    # the spell starts again
    off = latch.update("", "", 1.91)
    assert not off.holding and off.ended == ("pose", "pose stale") and latch.cause == ""
    latch.update("link", "vehicle heartbeat lost", 5.0)
    assert latch.update("", "", 5.1).holding and latch.update("", "", 0.2).holding     # a restarted clock
    assert not latch.update("", "", 0.5).holding
