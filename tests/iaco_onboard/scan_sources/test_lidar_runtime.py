"""A serial lidar on the companion feeding the runtime: its scans (stamped on the vehicle
clock from the pose stream) are the ones used, the link's are ignored, and a lidar that
stops is the safety gate's missing sensor (a pty fake LD06 the test drives)."""

import math
import time
import uuid

import numpy as np
import pytest

import lidar_wire as w

pytest.importorskip("serial")

from firmware_iface import ObstacleScan, Pose, VehicleMode, VehicleState, open_link  # noqa: E402
from iaco_onboard.grid import OccupancyGrid  # noqa: E402
from iaco_onboard.perception.lidar import LidarScanSource  # noqa: E402
from iaco_onboard.runtime import OnboardConfig, Runtime  # noqa: E402

LD06_BYTES_PER_S = 47 * 4500 / 12


def test_the_companion_lidar_is_the_scan_source_and_its_silence_holds_the_rover(tmp_path):
    dev = w.FakeDevice(w.paced(b"".join(w.ld06_packets(38 * 25)), LD06_BYTES_PER_S)).start()   # ~2.5 s
    name = f"can:virtual:lidar-{uuid.uuid4().hex[:8]}"
    link, vehicle = open_link(name, "companion"), open_link(name, "vehicle")
    rt = Runtime(link, OnboardConfig().with_rover(0.8), OccupancyGrid(np.zeros((30, 30), dtype=bool), 1.0),
                 (25.5, 15.5), events_path=tmp_path / "events.jsonl")
    rt.start()
    try:
        rt.lidar = LidarScanSource(f"ld06:{dev.path}", rt.vehicle_us_at, probe_timeout_s=2.0,
                                   stale_after_s=0.5).open()
        t0 = time.monotonic()
        stamp = lambda: int((time.monotonic() - t0) * 1e6) + 1_000_000   # noqa: E731
        nan_scan = (math.nan,) * 72                                       # the link's: would be a fault if used
        used_while_streaming = None
        while time.monotonic() - t0 < 6.0:
            now = time.monotonic()
            s = stamp()
            rt.process([VehicleState(VehicleMode.GUIDED, True, s), Pose(s, 15.5, 15.5, 0.0),
                        ObstacleScan(s, 0.0, 2 * math.pi / 72, nan_scan, 0.1, 8.0)])
            rt._poll_lidar(time.monotonic())
            rt.tick(time.monotonic())
            if used_while_streaming is None and dev.done.is_set():
                used_while_streaming = rt.used_scans
            time.sleep(0.02)
            while vehicle.recv(0.0) is not None:
                pass
        assert used_while_streaming is not None and used_while_streaming >= 8, used_while_streaming
        assert rt.scan_health.faults == 0, "a link scan was used beside the companion lidar"
        reasons = [e["reason"] for e in rt.events.records]
        assert any("resumed after" in r and "scan" in r for r in reasons), reasons
        assert rt.hold.cause == "scan", (rt.hold.cause, reasons[-5:])      # the lidar went quiet
        assert any(r.startswith(f"lidar {rt.lidar.spec}: stopped") for r in reasons), reasons
    finally:
        rt.lidar.close() if rt.lidar is not None else None
        dev.stop()
        vehicle.close()
        link.close()
