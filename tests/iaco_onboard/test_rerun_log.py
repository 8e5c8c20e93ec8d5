"""The planner's rerun recorder: what lands in the .rrd (written to tmp, read back)."""

from __future__ import annotations

import pytest

pytest.importorskip("rerun")

from iaco_onboard.rerun_log import RerunRecorder, read_decisions, read_rrd  # noqa: E402


def test_poses_are_decimated_to_10_hz_and_the_trail_ends_complete(tmp_path):
    path = tmp_path / "planner.rrd"
    rec = RerunRecorder(path)
    for i in range(251):                       # 5 s of 50 Hz telemetry along x
        rec.log_pose(i * 0.02, i * 0.004, 0.0, 0.0)
        rec.log_setpoint(i * 0.02, 0.2, 0.0)
    rec.log_decision(5.0, {"kind": "decision", "reason": "continue"})
    rec.close()
    rows = read_rrd(path)
    poses = rows["/rover/pose"]
    assert 50 <= len(poses) <= 52, len(poses)            # 10 Hz, not 50
    assert len(rows["/rover/setpoint/speed_m_s"]) == 251  # setpoints stay at full rate
    trails = rows["/rover/trail"]
    assert 5 <= len(trails) <= 8, len(trails)            # about once a second, plus the final one
    last = trails[-1]["LineStrips2D:strips"][0]
    assert len(last) == len(poses) and last[-1][0] == pytest.approx(250 * 0.004, abs=0.01)
    assert read_decisions(path) == [{"kind": "decision", "reason": "continue"}]
