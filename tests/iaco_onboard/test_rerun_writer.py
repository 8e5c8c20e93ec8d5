"""The rerun writer process: the recording processes never import rerun, calls never wait
for the writer (what it has not read is kept and sent at close), and a failed writer is
reported at close."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rerun")

import numpy as np  # noqa: E402

from iaco_onboard.rerun_log import RerunRecorder, read_decisions, read_rrd  # noqa: E402
from iaco_onboard.rerun_writer import WRITER, RerunStream  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def _python(code: str) -> dict:
    """Run ``code`` in a fresh interpreter (this one has imported rerun); its last line of
    output is JSON."""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1])


def test_the_planner_opens_its_link_and_records_without_importing_rerun(tmp_path):
    """iaco-hil lets the sim go once the planner logs "link open": rerun's ~0.45 s import
    must not come before it, nor anywhere in the planner process; the .rrd is still whole."""
    rrd = tmp_path / "planner.rrd"
    out = _python(
        "import json, sys\n"
        "from iaco_onboard.cli import build_parser, _setup\n"
        "from sim.hil import free_port\n"
        f"args = build_parser().parse_args(['--link', f'udp:127.0.0.1:{{free_port()}}', '--scenario',\n"
        f"    'configs/scenarios/paper_frontal.toml', '--rerun', {str(rrd)!r}])\n"
        "rt = _setup(args)\n"
        "at_open = 'rerun' in sys.modules\n"
        "rt.recorder.log_map(rt.static_grid, rt.grid)\n"
        "rt.recorder.log_decision(1.0, {'kind': 'decision', 'reason': 'continue'})\n"
        "rt.link.close(); rt.recorder.close()\n"
        "print(json.dumps({'at_open': at_open, 'after': 'rerun' in sys.modules}))\n")
    assert out == {"at_open": False, "after": False}
    assert read_rrd(rrd).get("/map/static")
    assert read_decisions(rrd) == [{"kind": "decision", "reason": "continue"}]


def test_the_sim_recorder_does_not_import_rerun(tmp_path):
    rrd = tmp_path / "sim.rrd"
    out = _python(
        "import json, sys\n"
        "from types import SimpleNamespace\n"
        "from sim.rerun_log import Recorder\n"
        f"rec = Recorder({str(rrd)!r})\n"
        "rec._log_trail(0.5)\n"
        "rec._trail = [(0.0, 0.0), (1.0, 2.0)]\n"
        "rec.close(SimpleNamespace(t_s=1.0))\n"
        "print(json.dumps('rerun' in sys.modules))\n")
    assert out is False
    trail = read_rrd(rrd)["/world/rover/trail"]
    assert trail[-1]["LineStrips2D:strips"][0] == [[0.0, 0.0], [1.0, 2.0]]


def test_calls_do_not_wait_for_a_writer_that_is_not_reading(tmp_path):
    """A writer that starts reading only once a gate file exists (as one still importing
    rerun): more than the pipe holds is logged, every call returns, the rest is kept here;
    after close the .rrd has every row, in order."""
    gate = tmp_path / "gate"
    late = [sys.executable, "-c",             # (it gives up waiting after 20 s: a blocking call fails, not hangs)
            "import os, runpy, time\n"
            "t0 = time.monotonic()\n"
            f"while not os.path.exists({str(gate)!r}) and time.monotonic() - t0 < 20:\n"
            "    time.sleep(0.01)\n"
            f"runpy.run_module({WRITER[-1]!r}, run_name='__main__')\n"]
    rrd = tmp_path / "planner.rrd"
    rec = RerunRecorder(rrd, stream=RerunStream("test", rrd, writer=late))
    n_scans, n_rays = 200, 1000             # ~3 MB of scans: more than the 1 MB pipe
    angles = np.linspace(-3.0, 3.0, n_rays)
    for k in range(n_scans):
        rec.log_scan(0.1 * k, 0.0, 0.0, 0.0, angles, np.full(n_rays, 1.0 + k), np.zeros((0, 2)), np.zeros((0, 2)))
        rec.flush_due()
    assert rec.stream.pending_bytes > 0      # kept here: the calls did not wait for the writer
    gate.touch()
    rec.close()
    assert rec.stream.pending_bytes == 0
    from iaco_onboard.replay import read_raw_scans

    assert [s.ranges_m[0] for s in read_raw_scans(rrd)] == [1.0 + k for k in range(n_scans)]


def test_a_writer_that_fails_is_reported_at_close(tmp_path):
    rrd = tmp_path / "x.rrd"
    stream = RerunStream("test", rrd, writer=[sys.executable, "-c", "import sys; sys.exit(3)"])
    for _ in range(100):                    # the pipe breaks on the way: the calls must not raise
        stream.call(print, "x" * 100_000)
    with pytest.raises(RuntimeError, match="exited with 3"):
        stream.close()
