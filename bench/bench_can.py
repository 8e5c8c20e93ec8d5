"""CAN link benchmark: round trip and sustained load for can-virtual and can-remote.

    .venv/bin/python bench/bench_can.py [--seconds 5] [--rtt 1000]

* round trip: companion VelocitySetpoint -> vehicle recv -> vehicle Pose -> companion recv,
  median / p99 in ms (pose stamps step 20 ms of vehicle time so the feedback scheduler passes).
* sustained: 50 Hz setpoints + 50 Hz pose + 10 Hz 72-sector scans for ``--seconds`` of wall
  time; both link ends run in this process (receivers in threads), so the CPU figure covers
  companion *and* vehicle link layers together.  For can-remote the hub runs in a child
  process and is not counted.  CPU % is of one core (process CPU time / wall time).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from firmware_iface import ObstacleScan, Pose, VelocitySetpoint, open_link  # noqa: E402


def _start_hub() -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen([sys.executable, "-m", "firmware_iface.can_hub", "--port", "0"],
                         stdout=subprocess.PIPE, text=True, cwd=REPO,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    line = p.stdout.readline()
    return p, line.split(": ", 1)[1].strip()


def round_trip(url: str, n: int) -> tuple[float, float]:
    with open_link(url, "companion") as comp, open_link(url, "vehicle") as veh:
        time.sleep(0.1)
        lat = []
        for i in range(n + 20):
            t0 = time.perf_counter()
            comp.send(VelocitySetpoint(i, 0.5, 0.1))
            sp = veh.recv(2.0)
            veh.send(Pose((i + 1) * 20_000, sp.speed_m_s, 0.0, 0.0))
            p = comp.recv(2.0)
            assert isinstance(p, Pose), p
            if i >= 20:  # warm-up
                lat.append(time.perf_counter() - t0)
        lat.sort()
        return statistics.median(lat) * 1e3, lat[int(0.99 * len(lat)) - 1] * 1e3


def sustained(url: str, seconds: float) -> dict:
    with open_link(url, "companion") as comp, open_link(url, "vehicle") as veh:
        time.sleep(0.1)
        stop = threading.Event()
        counts = {"comp_rx": 0, "veh_rx": 0}

        def rx(link, key):
            while not stop.is_set():
                if link.recv(0.05) is not None:
                    counts[key] += 1

        threads = [threading.Thread(target=rx, args=(comp, "comp_rx")), threading.Thread(target=rx, args=(veh, "veh_rx"))]
        for t in threads:
            t.start()
        ranges = tuple(2.0 + 0.01 * i for i in range(72))
        sent = 0
        t_start = time.perf_counter()
        cpu0 = time.process_time()
        k = 0
        while True:
            now = time.perf_counter() - t_start
            if now >= seconds:
                break
            stamp = int(now * 1e6)
            comp.send(VelocitySetpoint(stamp, 0.5, 0.1))
            veh.send(Pose(stamp, 0.01 * k, 0.0, 0.0))
            sent += 2
            if k % 5 == 0:
                veh.send(ObstacleScan(stamp, -math.pi, 2 * math.pi / 72, ranges, 0.1, 40.0))
                sent += 1
            k += 1
            time.sleep(max(0.0, (k * 0.02) - (time.perf_counter() - t_start)))
        time.sleep(0.2)
        stop.set()
        for t in threads:
            t.join()
        wall = time.perf_counter() - t_start
        cpu = time.process_time() - cpu0
        h = comp.health()
        received = counts["comp_rx"] + counts["veh_rx"]
        return {"sent": sent, "received": received, "wall_s": wall, "cpu_pct": 100 * cpu / wall,
                "cpu_ms_per_1000": 1e3 * cpu / (sent / 1000), "dropped": h.dropped, "bad": h.bad_frames,
                "rejected": h.rejected}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rtt", type=int, default=1000)
    args = ap.parse_args()
    hub, hub_url = _start_hub()
    try:
        for name, url in (("can-virtual", f"can:virtual:bench-{uuid.uuid4().hex}"), ("can-remote", hub_url)):
            med, p99 = round_trip(url, args.rtt)
            s = sustained(url, args.seconds)
            print(f"{name:12s} rtt median {med:6.3f} ms  p99 {p99:6.3f} ms | sustained 50 Hz sp + 50 Hz pose + "
                  f"10 Hz scan: sent {s['sent']} recv {s['received']} in {s['wall_s']:.1f} s, "
                  f"CPU {s['cpu_pct']:.1f}% of one core (both ends), {s['cpu_ms_per_1000']:.1f} ms CPU / 1000 msgs, "
                  f"dropped {s['dropped']} bad {s['bad']} rejected {s['rejected']}", flush=True)
    finally:
        hub.terminate()
        hub.wait(10)


if __name__ == "__main__":
    main()
