"""Echo vehicle for cross-process tests and the benchmark (run with the venv python).

    peer.py VEHICLE_URL [--mode echo|stream] [--timeout S] [--pose-hz HZ] [--scan-hz HZ]

Opens ``sim.autopilot.open_vehicle_link(VEHICLE_URL)`` and prints ``READY``.

* echo (default): each VelocitySetpoint is answered with a Pose whose ``stamp_us`` echoes
  the setpoint's (x_m = speed, y_m = yaw rate), VehicleState at 5 Hz, scans at --scan-hz.
* stream: Pose + Velocity at --pose-hz and scans at --scan-hz on its own clock (µs since
  start), setpoints only counted — the sustained-load benchmark.

VehicleCommands are acknowledged (accepted).  Exits on a StatusText ``__peer_exit__`` or
after --timeout seconds, printing one JSON line of statistics (counts, CPU seconds).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from firmware_iface import (CommandAck, CommandKind, ObstacleScan, Pose, StatusText, Velocity,  # noqa: E402
                            VehicleCommand, VehicleMode, VehicleState, VelocitySetpoint)
from sim.autopilot import open_vehicle_link  # noqa: E402

EXIT_SENTINEL = "__peer_exit__"


def scan(stamp_us: int) -> ObstacleScan:
    return ObstacleScan(stamp_us, -math.pi, math.radians(5), tuple(2.0 + 0.01 * i for i in range(72)), 0.1, 12.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("url")
    ap.add_argument("--mode", choices=("echo", "stream"), default="echo")
    ap.add_argument("--timeout", type=float, default=10.0, help="exit after this many seconds")
    ap.add_argument("--pose-hz", type=float, default=50.0)
    ap.add_argument("--scan-hz", type=float, default=0.0)
    ap.add_argument("--state-hz", type=float, default=5.0)
    ap.add_argument("--peer-timeout", type=float, default=0.5)
    a = ap.parse_args(argv)

    # a 400 Hz scheduler loop grants the 50 Hz this echo runs at (Rover's 50 Hz grants 25)
    opts = {} if a.url.startswith("can:") else {"sched_loop_rate_hz": 400}
    link = open_vehicle_link(a.url, peer_timeout_s=a.peer_timeout, **opts)
    print("READY", flush=True)
    t0 = time.monotonic()
    cpu0 = time.process_time()
    end = t0 + a.timeout
    nxt = {"state": t0, "scan": t0, "pose": t0}
    setpoints = sent = 0
    last_stamp = 1

    def now_us() -> int:
        return int((time.monotonic() - t0) * 1e6) + 1

    try:
        while time.monotonic() < end:
            now = time.monotonic()
            if a.state_hz > 0 and now >= nxt["state"]:
                nxt["state"] = now + 1.0 / a.state_hz
                link.send(VehicleState(VehicleMode.GUIDED, True, stamp_us=now_us()))
                sent += 1
            if a.scan_hz > 0 and now >= nxt["scan"]:
                nxt["scan"] = now + 1.0 / a.scan_hz
                link.send(scan(now_us() if a.mode == "stream" else last_stamp))
                sent += 1
            if a.mode == "stream" and a.pose_hz > 0 and now >= nxt["pose"]:
                nxt["pose"] += 1.0 / a.pose_hz
                st = now_us()
                link.send(Velocity(st, 0.5, 0.0, 0.1))
                link.send(Pose(st, 1.0, 2.0, 0.3))
                sent += 2
            wait = max(0.0, min(nxt.values()) - time.monotonic()) if a.mode == "stream" else 0.02
            m = link.recv(min(wait, 0.02))
            if m is None:
                continue
            if isinstance(m, VelocitySetpoint):
                setpoints += 1
                if a.mode == "echo":
                    last_stamp = max(last_stamp, m.stamp_us)
                    link.send(Pose(m.stamp_us, m.speed_m_s, m.yaw_rate_rad_s, 0.0))
                    sent += 1
            elif isinstance(m, VehicleCommand) and m.kind is not CommandKind.SET_MESSAGE_RATE:
                link.send(CommandAck(m.kind, True))
                sent += 1
            elif isinstance(m, StatusText) and m.text == EXIT_SENTINEL:
                break
    finally:
        h = link.health()
        link.close()
        ru = resource.getrusage(resource.RUSAGE_SELF)
        print(json.dumps({"setpoints": setpoints, "sent": sent, "rx_total": h.rx_total, "tx_total": h.tx_total,
                          "bad_frames": h.bad_frames, "dropped": h.dropped, "cpu_s": time.process_time() - cpu0,
                          "ru_cpu_s": ru.ru_utime + ru.ru_stime, "wall_s": time.monotonic() - t0,
                          "pid": os.getpid()}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
