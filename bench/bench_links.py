"""Link benchmark: round-trip latency and sustained-load CPU, vehicle side in another process.

    .venv/bin/python bench/bench_links.py [--pair NAME ...] [--urls COMPANION_URL VEHICLE_URL ...]
                                          [--rtt N] [--seconds S]

Defaults: the ``mavlink-udp`` and ``mavlink-tcp`` pairs of tests/firmware_iface/pairs.py (any
registered pair name works, CAN ones included once they have a URL form).

* Round trip: setpoint → peer.py (echo vehicle) → Pose whose stamp echoes the setpoint;
  median / p99 over N, wall time measured here (ms).
* Sustained: 50 Hz setpoints from here, 50 Hz Pose+Velocity and 10 Hz scans from the peer
  for S seconds; CPU (user+sys) of both processes as % of one core and per 1000 messages.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "firmware_iface")]

from firmware_iface import (ObstacleScan, Pose, Severity, StatusText, VehicleState, Velocity,  # noqa: E402
                            VelocitySetpoint, open_link)
from pairs import URL_PAIRS, recv_type, spawn_peer  # noqa: E402


def _cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _finish(link, proc) -> dict:
    link.send(StatusText(0, Severity.DEBUG, "__peer_exit__"))
    proc.wait(timeout=15)
    return json.loads(proc.stdout.read().strip().splitlines()[-1])


def round_trip(c_url: str, v_url: str, n: int) -> dict:
    with open_link(c_url, "companion") as link, spawn_peer(v_url, "--timeout", "60", "--state-hz", "2") as proc:
        if recv_type(link, VehicleState, 5.0) is None:
            raise RuntimeError("peer never spoke")
        stamp, rtts, lost = 1_000_000, [], 0
        warm = time.monotonic() + 5.0
        while time.monotonic() < warm:  # until the telemetry rates are in place
            stamp += 20_000
            link.send(VelocitySetpoint(stamp, 0.1, 0.0))
            if recv_type(link, Pose, 0.1, where=lambda p, s=stamp: p.stamp_us == s):
                break
        for _ in range(n):
            stamp += 20_000  # 50 Hz on the vehicle clock, as fast as the echo comes back
            t0 = time.perf_counter()
            link.send(VelocitySetpoint(stamp, 0.2, 0.1))
            p = recv_type(link, Pose, 0.5, where=lambda p, s=stamp: p.stamp_us == s)
            if p is None:
                lost += 1
            else:
                rtts.append((time.perf_counter() - t0) * 1e3)
        _finish(link, proc)
    rtts.sort()
    return {"n": len(rtts), "lost": lost, "median_ms": statistics.median(rtts),
            "p99_ms": rtts[min(len(rtts) - 1, int(0.99 * len(rtts)))], "max_ms": rtts[-1]}


def sustained(c_url: str, v_url: str, seconds: float) -> dict:
    with open_link(c_url, "companion") as link, \
            spawn_peer(v_url, "--mode", "stream", "--pose-hz", "50", "--scan-hz", "10", "--state-hz", "1",
                       "--timeout", str(seconds + 20)) as proc:
        if recv_type(link, VehicleState, 5.0) is None:
            raise RuntimeError("peer never spoke")
        time.sleep(1.0)  # rate requests land
        while link.recv(0.0) is not None:
            pass
        counts = {"Pose": 0, "Velocity": 0, "ObstacleScan": 0, "other": 0}
        cpu0, t0 = _cpu_s(), time.monotonic()
        nxt, sent, k = t0, 0, 0
        while (now := time.monotonic()) < t0 + seconds:
            if now >= nxt:
                k += 1
                link.send(VelocitySetpoint(k * 20_000, 0.3, 0.05))
                sent += 1
                nxt += 0.02
            m = link.recv(max(0.0, nxt - time.monotonic()))
            if m is not None:
                key = type(m).__name__
                counts[key if key in counts else "other"] += 1
        wall, cpu = time.monotonic() - t0, _cpu_s() - cpu0
        h = link.health()
        peer = _finish(link, proc)
    total_rx = sum(counts.values())
    msgs = sent + total_rx
    return {"seconds": wall, "setpoints_sent": sent, "peer_setpoints_rx": peer["setpoints"],
            "rx": counts, "rx_hz": {k: v / wall for k, v in counts.items()},
            "companion_cpu_pct": 100 * cpu / wall, "peer_cpu_pct": 100 * peer["cpu_s"] / peer["wall_s"],
            "cpu_ms_per_1000_msgs": 1e3 * (cpu + peer["cpu_s"] * wall / peer["wall_s"]) / msgs * 1000,
            "dropped": h.dropped, "bad_frames": h.bad_frames + peer["bad_frames"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pair", action="append", default=[], help=f"registered pair: {sorted(URL_PAIRS)}")
    ap.add_argument("--urls", nargs=2, action="append", default=[], metavar=("COMPANION", "VEHICLE"))
    ap.add_argument("--rtt", type=int, default=1000, help="round trips to time")
    ap.add_argument("--seconds", type=float, default=10.0, help="sustained-load duration")
    a = ap.parse_args(argv)
    jobs = [(name, URL_PAIRS[name]) for name in a.pair] + [(f"{c} ↔ {v}", (lambda c=c, v=v: (c, v, {})))
                                                           for c, v in a.urls]
    if not jobs:
        jobs = [(n, URL_PAIRS[n]) for n in ("mavlink-udp", "mavlink-tcp")]
    for name, urls in jobs:
        c, v, _ = urls()
        rt = round_trip(c, v, a.rtt)
        print(f"{name}: round trip over {rt['n']} (lost {rt['lost']}): median {rt['median_ms']:.3f} ms, "
              f"p99 {rt['p99_ms']:.3f} ms, max {rt['max_ms']:.3f} ms", flush=True)
        c, v, _ = urls()
        s = sustained(c, v, a.seconds)
        hz = ", ".join(f"{k} {v:.1f} Hz" for k, v in s["rx_hz"].items())
        print(f"{name}: sustained {s['seconds']:.1f} s: setpoints {s['setpoints_sent']} sent / "
              f"{s['peer_setpoints_rx']} received; companion rx {hz}; CPU companion {s['companion_cpu_pct']:.1f} % "
              f"+ vehicle {s['peer_cpu_pct']:.1f} % of one core; {s['cpu_ms_per_1000_msgs']:.1f} ms CPU per 1000 "
              f"messages; dropped {s['dropped']}, bad {s['bad_frames']}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
