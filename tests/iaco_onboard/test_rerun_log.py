"""The planner's rerun recorder: what lands in the .rrd (written to tmp, read back)."""

from __future__ import annotations

import pytest

pytest.importorskip("rerun")

from types import SimpleNamespace  # noqa: E402

import numpy as np  # noqa: E402

from iaco_onboard import rerun_log  # noqa: E402
from iaco_onboard.rerun_log import SCAN_BATCH, RerunRecorder, read_decisions, read_rrd  # noqa: E402
from iaco_onboard.replay import read_raw_scans  # noqa: E402


def test_poses_are_decimated_to_10_hz_and_the_trail_ends_complete(tmp_path):
    path = tmp_path / "planner.rrd"
    rec = RerunRecorder(path)
    for i in range(251):                       # 5 s of 50 Hz telemetry along x
        rec.log_pose(i * 0.02, i * 0.004, 0.0, 0.0)
        rec.log_setpoint(i * 0.02, 0.2, 0.0)
    rec.log_decision(5.0, {"kind": "decision", "reason": "continue"})
    rec.close()
    rows = read_rrd(path)
    poses = [r for r in rows["/planner/rover/pose"] if "vehicle_time" in r]     # not the static style row
    assert 50 <= len(poses) <= 52, len(poses)            # 10 Hz, not 50
    assert len([r for r in rows["/planner/rover/setpoint/speed_m_s"] if "vehicle_time" in r]) == 251  # full rate
    assert [p for p in rows if p.startswith("/planner/rover/trail")] == ["/planner/rover/trail/0"]   # 5 s: one segment
    trails = rows["/planner/rover/trail/0"]
    assert 5 <= len(trails) <= 8, len(trails)            # about once a second, plus the final one
    last = trails[-1]["LineStrips2D:strips"][0]
    assert len(last) == len(poses) and last[-1][0] == pytest.approx(250 * 0.004, abs=0.01)
    assert read_decisions(path) == [{"kind": "decision", "reason": "continue"}]


def _trail_at(rows: dict, t_ns: int) -> list:
    """The trail a replay shows at ``t_ns``: each segment's latest strip at or before it
    (latest-at; a tie goes to the row logged last), joined where one ends and the next starts."""
    segments = sorted((int(p.rsplit("/", 1)[1]), r) for p, r in rows.items() if p.startswith("/planner/rover/trail/"))
    out: list = []
    for k, seg_rows in segments:
        seen = [(r["vehicle_time"], i, r) for i, r in enumerate(seg_rows) if r["vehicle_time"] <= t_ns]
        if seen:
            strip = max(seen, key=lambda x: x[:2])[2]["LineStrips2D:strips"][0]
            if out:
                assert strip[0] == out[-1]           # it starts where the one before ended
                strip = strip[1:]
            out += strip
    return out


def test_the_trail_is_logged_in_segments_that_show_the_whole_trail_at_any_time(tmp_path, monkeypatch):
    """A re-log sends the open segment only (at most a segment's points, not the whole run),
    yet at every re-log time the segments logged so far are the whole trail up to then."""
    monkeypatch.setattr(rerun_log, "TRAIL_SEGMENT_S", 2.0)
    path = tmp_path / "planner.rrd"
    rec = RerunRecorder(path)
    for i in range(366):                       # 7.3 s of 50 Hz telemetry along a curve
        rec.log_pose(i * 0.02, i * 0.004, (i * 0.004) ** 2, 0.0)
    rec.log_decision(7.5, {"kind": "decision", "reason": "continue"})   # the time close's re-log lands at
    rec.close()
    rows = read_rrd(path)
    poses = sorted((r["vehicle_time"], r["Points2D:positions"][0]) for r in rows["/planner/rover/pose"] if "vehicle_time" in r)
    assert len(poses) == 74
    segments = [p for p in rows if p.startswith("/planner/rover/trail/")]
    assert sorted(segments) == [f"/planner/rover/trail/{k}" for k in range(4)]   # 0-2, 2-4, 4-6, 6-7.3 s
    strips = [r["LineStrips2D:strips"][0] for p in segments for r in rows[p]]
    assert max(len(s) for s in strips) == 21       # a segment's 2 s of points (its first the joint)
    times = sorted({r["vehicle_time"] for p in segments for r in rows[p]})
    assert len(times) == 9                         # 0, 1, ..., 7 s and close's at 7.5 s
    for t in times:
        shown, driven = np.array(_trail_at(rows, t)), np.array([xy for tp, xy in poses if tp <= t])
        assert shown.shape == driven.shape and np.allclose(shown, driven), t
    assert np.allclose(_trail_at(rows, times[-1]), [xy for _, xy in poses])      # the whole run at the end


def test_batched_scans_and_tracks_come_back_whole_and_in_order(tmp_path):
    """Rows held back for send_columns: none lost at close (a part batch), scan sizes kept
    (one scan empty), the replay order is the order of use even when the vehicle clock went
    back, and a dropped track's rows precede its clear."""
    path = tmp_path / "planner.rrd"
    rec = RerunRecorder(path)
    n_scans = 2 * SCAN_BATCH + 3
    stamps = [0.1 * k for k in range(15)] + [0.05 + 0.1 * k for k in range(n_scans - 15)]   # restart at scan 15
    for k, t in enumerate(stamps):
        n = 0 if k == 4 else 5 + k % 3
        angles = np.linspace(-1.0, 1.0, 8)
        ranges = np.full(8, 1.0 + k)
        pts = np.column_stack([np.full(n, float(k)), np.arange(n, dtype=float)])
        rec.log_scan(t, 1.0, 2.0, 0.1 * k, angles, ranges, pts, pts[:1])
        route = [(0.0, 0.0), (float(k // 5), 1.0)]           # changes every 5 scans
        live = [SimpleNamespace(id=1, x_m=float(k), y_m=0.0, diameter_m=0.6, speed_m_s=0.5, route=route)]
        if k < 12:
            live.append(SimpleNamespace(id=2, x_m=0.0, y_m=float(k), diameter_m=0.6, speed_m_s=0.8, route=None))
        rec.log_tracks(t, live, [(2, "unseen too long")] if k == 12 else [])
        rec.flush_due()                                    # as the runtime does after each pose
    rec.close()
    rows = read_rrd(path)
    points = [r for r in rows["/planner/scan/points"] if "scan" in r]
    assert [len(r.get("Points2D:positions") or []) for r in sorted(points, key=lambda r: r["scan"])] == \
        [0 if k == 4 else 5 + k % 3 for k in range(n_scans)]
    scans = read_raw_scans(path)
    assert [s.ranges_m[0] for s in scans] == [1.0 + k for k in range(n_scans)]
    assert [s.stamp_s for s in scans] == pytest.approx(stamps)
    assert scans[7].yaw_rad == pytest.approx(0.7)
    assert len([r for r in rows["/planner/tracks/1"] if r.get("Points2D:positions")]) == n_scans
    routes = [r["LineStrips2D:strips"][0][1][0] for r in rows["/planner/tracks/1/route"]]
    assert sorted(routes) == [float(k) for k in range((n_scans - 1) // 5 + 1)]    # only the changes, all of them
    track2 = rows["/planner/tracks/2"]
    data = [i for i, r in enumerate(track2) if r.get("Points2D:positions")]
    clears = [i for i, r in enumerate(track2) if not r.get("Points2D:positions")]
    assert len(data) == 12 and clears and max(data) < min(clears)
    assert [r["TextLog:text"] for r in rows["/planner/tracks/log"]] == [["track 2 dropped: unseen too long"]]


def test_a_track_predicted_round_a_cycle_has_the_cycle_drawn_as_its_route(tmp_path):
    """No straight route, a cycle: the cycle is the route drawn, again only when its corners
    move (its ends follow the obstacle every scan)."""
    path = tmp_path / "planner.rrd"
    rec = RerunRecorder(path)
    for k in range(10):
        x = 0.05 * k
        corner = 4.0 if k < 6 else 5.0                     # the cycle's corners change once
        cycle = ((x, 0.0), (corner, 0.0), (corner, 2.0), (0.0, 2.0), (x, 0.0))
        live = [SimpleNamespace(id=3, x_m=x, y_m=0.0, diameter_m=0.6, speed_m_s=0.5, route=None, cycle=cycle)]
        rec.log_tracks(0.1 * k, live)
        rec.flush_due()
    rec.close()
    rows = read_rrd(path)
    strips = [r["LineStrips2D:strips"][0] for r in rows["/planner/tracks/3/route"]]
    assert len(strips) == 2
    assert sorted(float(s[1][0]) for s in strips) == [4.0, 5.0] and all(len(s) == 5 for s in strips)
