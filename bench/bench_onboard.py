"""Benchmark the onboard planner process (issue 5): control cycle, detour time, memory.

1. Control cycle: the runtime (``iaco_onboard.runtime.Runtime``) in this process on a real
   MAVLink/UDP link, ``iaco-sim`` as its own process at ``--speed max``.  A scan is used
   inside the handling of the first pose at or after its stamp (it is projected from the
   pose at its stamp), so a cycle is such a pose's ``Runtime.handle`` call timed from its
   start to its setpoint leaving (``link.send`` wrapped; rerun logging comes after that):
   tracker + executive + follower + safety + encode/send.  Cycles that planned a detour
   (the executive's ``detour_plans``, adopted or not) are reported separately; "scan work"
   is the runtime's own ``cycle_times_s``.
2. Local detour time: ``Decision.detour_time_s`` of every Case 3 detour in HIL runs of
   ``paper_frontal`` (two OS processes over MAVLink/UDP) for several seeds.
3. Memory: peak resident set (VmHWM) of the ``iaco-onboard`` process in a HIL run of
   ``paper_frontal`` with rerun logging on.

    .venv/bin/python bench/bench_onboard.py [--seeds 5] [--scenario paper_frontal]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from firmware_iface import VelocitySetpoint  # noqa: E402
from iaco_onboard.rerun_log import RerunRecorder  # noqa: E402
from iaco_onboard.runtime import OnboardConfig, Runtime  # noqa: E402
from iaco_onboard.scenario import load_mission  # noqa: E402
from sim.hil import free_port, _bin, _stop, run_hil  # noqa: E402

SCEN = REPO / "configs" / "scenarios"


def pct(values, q):
    return float(np.percentile(values, q)) * 1e3 if values else float("nan")


def control_cycle(scenario_name: str, out_dir: Path) -> dict:
    """The planner in this process on a real MAVLink/UDP link, the sim as its own process
    (so the sim's physics never shares this interpreter's GIL with what is measured)."""
    from firmware_iface import VehicleLimits, open_link

    scen = SCEN / f"{scenario_name}.toml"
    mission = load_mission(scen)
    cfg = OnboardConfig.load(REPO / "configs" / "onboard.toml").with_rover(mission.spec.rover_diameter_m)
    port = free_port()
    link = open_link(f"udp:127.0.0.1:{port}", "companion",
                     limits=VehicleLimits(cfg.vehicle.max_speed_m_s, cfg.vehicle.max_reverse_speed_m_s,
                                          cfg.vehicle.max_yaw_rate_rad_s))   # as iaco-onboard does
    report = out_dir / "cycle_report.json"
    sim = subprocess.Popen(_bin("iaco-sim") + ["--scenario", str(scen), "--link", f"udpout:127.0.0.1:{port}",
                                               "--speed", "max", "--report", str(report)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    recorder = RerunRecorder(out_dir / "bench_planner.rrd")
    rt = Runtime(link, cfg, mission.grid, mission.goal_xy_m, engage=True, recorder=recorder)
    times: dict[str, list[float]] = defaultdict(list)
    replan_cycles, cycles = [], []
    orig = rt.handle
    send = link.send
    sent_at: list[float] = []

    def send_timed(msg):          # when the setpoint left: logging after it is not latency
        send(msg)
        if isinstance(msg, VelocitySetpoint):
            sent_at.append(time.perf_counter())

    link.send = send_timed

    def timed(msg):
        # a scan is used when a pose at or after its stamp has arrived (the runtime projects it
        # from the pose at its stamp): its work runs inside that pose's handling, then the
        # setpoint for that pose goes out. So a cycle is a pose handled with a scan used in it.
        # (a detour planned counts as replanning even when the executive then waits instead)
        n_used, n_plans, n_sent = len(rt.cycle_times_s), rt.executive.detour_plans, len(sent_at)
        t0 = time.perf_counter()
        orig(msg)
        dt = time.perf_counter() - t0
        if len(rt.cycle_times_s) > n_used:
            latency = (sent_at[n_sent] - t0) if len(sent_at) > n_sent else dt
            (replan_cycles if rt.executive.detour_plans > n_plans else cycles).append(latency)
        else:
            times[type(msg).__name__].append(dt)

    rt.handle = timed
    try:
        outcome = rt.run()
    finally:
        link.close()
        recorder.close()
        _stop(sim, 10)
    import json
    rep = json.loads(report.read_text()) if report.exists() else {}
    return {"outcome": outcome.summary, "reached": rep.get("reached_goal"), "collisions": len(rep.get("collisions", [])),
            "cycle": cycles, "scan": list(rt.cycle_times_s), "scan_replan": replan_cycles,
            "pose": times.get("Pose", []), "by_type": times}


def detour_times(seeds: int, out_dir: Path) -> tuple[list[float], int]:
    values, runs_with = [], 0
    for seed in range(1, seeds + 1):
        run = run_hil(SCEN / "paper_frontal.toml", "udp", out_dir / f"frontal-{seed}", seed=seed, rerun=False)
        got = [e["detour_time_s"] for e in run.events()
               if e.get("kind") == "decision" and e.get("action") == "detour" and e.get("detour_time_s") is not None]
        runs_with += bool(got)
        values += got
    return values, runs_with


def peak_rss_mb(scenario_name: str, out_dir: Path) -> tuple[float, str]:
    port = free_port()
    scen = SCEN / f"{scenario_name}.toml"
    planner = subprocess.Popen(_bin("iaco-onboard") + ["--link", f"udp:127.0.0.1:{port}", "--scenario", str(scen),
                                                       "--engage", "--rerun", str(out_dir / "mem.rrd")],
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    time.sleep(0.3)
    sim = subprocess.Popen(_bin("iaco-sim") + ["--scenario", str(scen), "--link", f"udpout:127.0.0.1:{port}",
                                               "--speed", "max"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    peak = 0.0
    deadline = time.monotonic() + 120
    while planner.poll() is None and time.monotonic() < deadline:
        try:
            for line in Path(f"/proc/{planner.pid}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    peak = max(peak, int(line.split()[1]) / 1024.0)
        except OSError:
            break
        time.sleep(0.05)
    _stop(planner, 5)
    _stop(sim, 5)
    summary = (planner.stdout.read() or "").strip().splitlines()
    return peak, summary[-1] if summary else ""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_frontal")
    ap.add_argument("--seeds", type=int, default=5, help="paper_frontal HIL runs for the detour times")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="bench-onboard-"))
    os.environ.setdefault("XDG_CONFIG_HOME", str(out / "xdg-config"))
    os.environ.setdefault("XDG_DATA_HOME", str(out / "xdg-data"))

    r = control_cycle(args.scenario, out)
    print(f"## control cycle, {args.scenario}, planner in this process, sim as its own process over UDP, "
          f"rerun on: {r['outcome']} "
          f"(sim: reached={r['reached']}, contacts={r['collisions']})")
    print(f"{'what':48s} {'n':>6s} {'median ms':>10s} {'p99 ms':>8s} {'max ms':>8s}")
    for label, vals in (("scan used -> its setpoint sent (no replanning)", r["cycle"]),
                        ("  scan work, every scan (tracker+executive+log)", r["scan"]),
                        ("  pose alone (follower+safety+send)", r["pose"]),
                        ("scan used with a detour planned -> setpoint", r["scan_replan"])):
        print(f"{label:48s} {len(vals):6d} {pct(vals, 50):10.3f} {pct(vals, 99):8.3f} "
              f"{(max(vals) * 1e3 if vals else float('nan')):8.3f}")
    p99 = pct(r["cycle"], 99)
    print(f"target p99 cycle <= 5 ms without replanning: {'met' if p99 <= 5 else 'MISSED'} ({p99:.2f} ms)")

    vals, with_detour = detour_times(args.seeds, out)
    print(f"\n## local detour (Case 3) planning time, paper_frontal HIL over UDP, {args.seeds} seeds "
          f"({with_detour} runs planned a detour, {len(vals)} detours)")
    if vals:
        print(f"median {statistics.median(vals) * 1e3:.1f} ms, p90 {pct(vals, 90):.1f} ms, max {max(vals) * 1e3:.1f} ms")
        print(f"target <= 50 ms: {'met' if max(vals) <= 0.05 else 'MISSED'} (max {max(vals) * 1e3:.1f} ms)")

    peak, summary = peak_rss_mb(args.scenario, out)
    print(f"\n## memory: iaco-onboard peak RSS (VmHWM) with rerun on, {args.scenario}: {peak:.1f} MB ({summary})")
    print(f"target < 300 MB: {'met' if peak < 300 else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
