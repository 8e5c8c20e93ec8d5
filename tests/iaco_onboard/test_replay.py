"""iaco-replay: a recorded run's scans, fed to the tracker again, give the run's tracks."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rerun")

from iaco_onboard.grid import OccupancyGrid  # noqa: E402
from iaco_onboard.replay import compare, logged_tracks, main, read_raw_scans, replay_tracker  # noqa: E402
from iaco_onboard.rerun_log import RerunRecorder  # noqa: E402
from iaco_onboard.tracker import ObstacleTracker, TrackerParams  # noqa: E402

N = 12  # an open 12 x 12 m map, 1 m cells
SECTORS = 72


def circle_scan(x, y, yaw, cx, cy, radius):
    """72 five-degree sectors (min range per sector) against one circle; inf elsewhere."""
    inc = 2 * math.pi / SECTORS
    angles = np.arange(SECTORS) * inc
    sub = (angles[:, None] + (np.arange(5) + 0.5) / 5 * inc - 0.5 * inc).reshape(-1) + yaw
    d = np.stack([np.cos(sub), np.sin(sub)], axis=1)
    oc = np.array([x - cx, y - cy])
    b = d @ oc
    disc = b * b - (oc @ oc - radius * radius)
    t = np.where(disc >= 0, -b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
    t = np.where(t > 0, t, np.inf)
    return angles, t.reshape(SECTORS, 5).min(axis=1)


def record(path, grid, params=None, t_end=6.0):
    """A rover standing at (2, 2) watching an obstacle cross at 0.8 m/s until it vanishes at
    t = 4 s; scans and tracks logged as the runtime logs them."""
    rec = RerunRecorder(path)
    tracker = ObstacleTracker(grid, params)
    for k in range(int(t_end / 0.1) + 1):
        t = k * 0.1
        cx = 2.0 + 0.8 * t
        angles, ranges = (circle_scan(2.0, 2.0, 0.3, cx, 6.0, 0.5) if t < 4.0
                          else (np.arange(SECTORS) * 2 * math.pi / SECTORS, np.full(SECTORS, np.inf)))
        tracks = tracker.update(t, 2.0, 2.0, 0.3, angles, ranges)
        scan = tracker.last_scan
        rec.log_scan(t, 2.0, 2.0, 0.3, angles, ranges, scan.points_xy, scan.points_xy[~scan.static])
        rec.log_tracks(t, tracks, tracker.last_dropped)
        rec.flush_due()
    rec.close()


@pytest.fixture()
def run_log(tmp_path):
    grid = OccupancyGrid(np.zeros((N, N), dtype=bool))
    path = tmp_path / "planner.rrd"
    record(path, grid)
    return path, grid


def test_the_replay_reproduces_the_logged_tracks_and_notices_when_it_does_not(run_log):
    path, grid = run_log
    scans = read_raw_scans(path)
    assert len(scans) == 61 and scans[0].stamp_s == 0.0 and scans[-1].stamp_s == pytest.approx(6.0)
    n, worst, missing = compare(replay_tracker(scans, grid), logged_tracks(path))
    assert n >= 30 and worst < 1e-3 and missing == 0
    # other parameters, other tracks: the comparison must see it
    n2, worst2, missing2 = compare(replay_tracker(scans, grid, TrackerParams(velocity_window_s=0.3, coast_s=1.0)),
                                   logged_tracks(path))
    assert missing2 > 0 or worst2 > 1e-3


def test_cli_prints_the_tracks_life_and_checks_the_replay(run_log, tmp_path, capsys):
    path, _ = run_log
    map_file = tmp_path / "open.txt"
    map_file.write_text("\n".join(" ".join("0" for _ in range(N)) for _ in range(N)) + "\n")
    assert main([str(path), "--map", str(map_file), "--check", "--from", "1.0", "--to", "1.05"]) == 0
    out = capsys.readouterr().out
    assert "track 1 new" in out and "track 1 confirmed" in out
    assert "track 1 dropped: predicted disc in plain view and empty for 3 scans" in out
    assert "reproduced" in out and "NOT" not in out
    lines = [ln for ln in out.splitlines() if ln.strip().startswith("1.00 ")]
    assert len(lines) == 1 and "T1 (" in lines[0]                 # one per-scan line in the window
    # a parameter the tracker does not have is a one-line error, exit 2
    assert main([str(path), "--map", str(map_file), "--set", "tracker.no_such=1"]) == 2
    assert "tracker.no_such" in capsys.readouterr().err


def test_a_log_without_raw_scans_is_a_clear_error(tmp_path):
    path = tmp_path / "empty.rrd"
    rec = RerunRecorder(path)
    rec.log_decision(0.0, {"kind": "event", "reason": "nothing"})
    rec.close()
    with pytest.raises(ValueError, match="no scan/raw"):
        read_raw_scans(path)
