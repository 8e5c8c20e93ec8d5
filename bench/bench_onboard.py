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
3. Memory: peak resident set (VmHWM) of the largest ``iaco-onboard`` process (supervisor or
   its loop child) in a HIL run of ``paper_frontal`` with rerun logging on.
4. Start-up: ``iaco-onboard`` (rerun on) from its launch to the first velocity setpoint of
   its plan, this process playing the vehicle over MAVLink/UDP (heartbeat, pose at 50 Hz, a
   clear scan at 10 Hz, commands acknowledged) from the scenario's start cell: with numba's on-disk cache warm
   (``startup_s``) and cold (an empty ``NUMBA_CACHE_DIR``: the kernels compile during the
   first plan, ``startup_cold_s``), each the median of ``--startup-runs`` launches.

    .venv/bin/python bench/bench_onboard.py [--seeds 5] [--scenario paper_frontal] [--json]

With ``--json`` the last line is one JSON object: ``cycle_p50_ms``, ``cycle_p99_ms``
(scan used -> setpoint, no replanning), ``detour_p99_ms`` (Case 3 detour planning),
``startup_s``, ``startup_cold_s``, ``startup_numpy_s`` (the planner forced onto the numpy
engine), ``rss_mb`` (peak), ``cycle_stages`` (p50/p99 ms of each stage of the scan work:
checks, tracker, logging, executive, stuck), plus counts and the load average.
"""

from __future__ import annotations

import argparse
import json
import math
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

    def measured(call, kind):
        def run(msg, *args, **kw):
            # a scan is used when a pose at or after its stamp has arrived (the runtime places
            # it by the pose at its stamp): in the handling of the scan (its pose came first)
            # or of that pose (a batch's poses go to _on_pose directly), and the setpoint
            # for the newest pose goes out then.  A cycle: such a call, from its start to its
            # setpoint (or its end when none was due).  A detour planned counts as replanning
            # even when the executive then waits instead.
            n_used, n_plans, n_sent = len(rt.cycle_times_s), rt.executive.detour_plans, len(sent_at)
            t0 = time.perf_counter()
            call(msg, *args, **kw)
            dt = time.perf_counter() - t0
            if len(rt.cycle_times_s) > n_used:
                latency = (sent_at[n_sent] - t0) if len(sent_at) > n_sent else dt
                (replan_cycles if rt.executive.detour_plans > n_plans else cycles).append(latency)
            else:
                times[kind or type(msg).__name__].append(dt)
        return run

    rt.handle = measured(rt.handle, None)
    rt._on_pose = measured(rt._on_pose, "Pose")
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
            "pose": times.get("Pose", []), "by_type": times,
            "stages": {k: list(v) for k, v in rt.stage_times_s.items()}}


def detour_times(seeds: int, out_dir: Path) -> tuple[list[float], int]:
    values, runs_with = [], 0
    for seed in range(1, seeds + 1):
        run = run_hil(SCEN / "paper_frontal.toml", "udp", out_dir / f"frontal-{seed}", seed=seed, rerun=False)
        got = [e["detour_time_s"] for e in run.events()
               if e.get("kind") == "decision" and e.get("action") == "detour" and e.get("detour_time_s") is not None]
        runs_with += bool(got)
        values += got
    return values, runs_with


def _process_tree(pid: int) -> list[int]:
    """``pid`` and its descendants (Linux /proc)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                todo += [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                pass
    return out


def peak_rss_mb(scenario_name: str, out_dir: Path) -> tuple[float, str]:
    """Peak resident set (VmHWM) of the largest process of ``iaco-onboard`` (the supervisor
    or its loop child), MB."""
    port = free_port()
    scen = SCEN / f"{scenario_name}.toml"
    planner = subprocess.Popen(_bin("iaco-onboard") + ["--link", f"udp:127.0.0.1:{port}", "--scenario", str(scen),
                                                       "--engage", "--rerun", str(out_dir / "mem.rrd")],
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    time.sleep(0.3)
    sim = subprocess.Popen(_bin("iaco-sim") + ["--scenario", str(scen), "--link", f"udpout:127.0.0.1:{port}",
                                               "--speed", "max"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    peaks: dict[int, float] = {}       # pid -> VmHWM: iaco-onboard is a supervisor and its loop child
    deadline = time.monotonic() + 120
    while planner.poll() is None and time.monotonic() < deadline:
        for pid in _process_tree(planner.pid):
            try:
                for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                    if line.startswith("VmHWM:"):
                        peaks[pid] = max(peaks.get(pid, 0.0), int(line.split()[1]) / 1024.0)
            except OSError:
                pass
        time.sleep(0.05)
    peak = max(peaks.values(), default=0.0)
    _stop(planner, 5)
    _stop(sim, 5)
    summary = (planner.stdout.read() or "").strip().splitlines()
    return peak, summary[-1] if summary else ""


def startup_s(scenario_name: str, out_dir: Path, cache_dir: Path | None, timeout_s: float = 120.0,
              engine: str | None = None) -> float:
    """Seconds from launching ``iaco-onboard`` to the first moving velocity setpoint it sends;
    this process plays the vehicle.  ``cache_dir``: NUMBA_CACHE_DIR for the planner (None:
    numba's default, next to the sources).  ``engine``: the planner's ``[planning.iaco] engine``
    (None: the shipped config's)."""
    import tomllib

    from firmware_iface import (CommandAck, ObstacleScan, Pose, Velocity, VehicleCommand, VehicleMode,
                                VehicleState, VelocitySetpoint)
    from sim.autopilot import open_vehicle_link

    scen = SCEN / f"{scenario_name}.toml"
    mission = load_mission(scen)
    world = tomllib.loads(scen.read_text(encoding="utf-8")).get("world", {})
    x, y = mission.grid.number_center_xy(int(world["start_cell"]))
    yaw = float(world.get("start_yaw_rad", 0.0))
    port = free_port()
    link = open_vehicle_link(f"udpout:127.0.0.1:{port}")
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(cache_dir)
    extra = []
    if engine is not None:
        text = (REPO / "configs" / "onboard.toml").read_text(encoding="utf-8")
        cfg = out_dir / f"onboard-{engine}.toml"
        cfg.write_text(text.replace("[planning.iaco]", f'[planning.iaco]\nengine = "{engine}"', 1), encoding="utf-8")
        extra = ["--config", str(cfg)]
    t0 = time.monotonic()
    planner = subprocess.Popen(_bin("iaco-onboard") + ["--link", f"udp:127.0.0.1:{port}", "--scenario", str(scen),
                                                       "--engage", "--rerun", str(out_dir / "startup.rrd"), *extra],
                               stdout=subprocess.DEVNULL, stderr=open(out_dir / "startup.log", "w"), env=env)
    first = math.nan
    nxt_state = nxt_pose = nxt_scan = t0
    try:
        while time.monotonic() - t0 < timeout_s and planner.poll() is None:
            now = time.monotonic()
            us = int((now - t0) * 1e6) + 1
            if now >= nxt_state:
                nxt_state = now + 0.2
                link.send(VehicleState(VehicleMode.GUIDED, True, stamp_us=us))
            if now >= nxt_scan:         # a clear 360-degree scan at 10 Hz: nothing in range
                nxt_scan = now + 0.1
                link.send(ObstacleScan(us, -math.pi, math.radians(5), (12.0,) * 72, 0.1, 12.0))
            if now >= nxt_pose:
                nxt_pose = now + 0.02
                link.send(Velocity(us, 0.0, 0.0, 0.0))
                link.send(Pose(us, x, y, yaw))
            msg = link.recv(0.005)
            if isinstance(msg, VehicleCommand):
                link.send(CommandAck(msg.kind, True))
            elif isinstance(msg, VelocitySetpoint) and abs(msg.speed_m_s) + abs(msg.yaw_rate_rad_s) > 1e-6:
                first = time.monotonic() - t0
                break
    finally:
        _stop(planner, 5)
        link.close()
    return first


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_frontal")
    ap.add_argument("--seeds", type=int, default=5, help="paper_frontal HIL runs for the detour times")
    ap.add_argument("--startup-runs", type=int, default=3, help="iaco-onboard launches per start-up figure")
    ap.add_argument("--parts", default="cycle,detour,memory,startup", help="which parts to run (comma-separated)")
    ap.add_argument("--json", action="store_true", help="end with one JSON line of the figures")
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    load0 = os.getloadavg()
    out = Path(tempfile.mkdtemp(prefix="bench-onboard-"))
    os.environ.setdefault("XDG_CONFIG_HOME", str(out / "xdg-config"))
    os.environ.setdefault("XDG_DATA_HOME", str(out / "xdg-data"))
    nan = float("nan")
    cycle, vals, peak, warm, cold, plain = [], [], nan, [nan], [nan], [nan]
    stages: dict = {}

    if "cycle" in parts:
        r = control_cycle(args.scenario, out)
        print(f"## control cycle, {args.scenario}, planner in this process, sim as its own process over UDP, "
              f"rerun on: {r['outcome']} "
              f"(sim: reached={r['reached']}, contacts={r['collisions']})")
        print(f"{'what':48s} {'n':>6s} {'median ms':>10s} {'p99 ms':>8s} {'max ms':>8s}")
        for label, v in (("scan used -> its setpoint sent (no replanning)", r["cycle"]),
                         ("  scan work, every scan (tracker+executive+log)", r["scan"]),
                         ("  pose alone (follower+safety+send)", r["pose"]),
                         ("scan used with a detour planned -> setpoint", r["scan_replan"])):
            print(f"{label:48s} {len(v):6d} {pct(v, 50):10.3f} {pct(v, 99):8.3f} "
                  f"{(max(v) * 1e3 if v else nan):8.3f}")
        print("  stages of the scan work (each scan):")
        for k, v in r["stages"].items():
            print(f"    {k:44s} {len(v):6d} {pct(v, 50):10.3f} {pct(v, 99):8.3f} {(max(v) * 1e3 if v else nan):8.3f}")
        stages = {k: {"p50_ms": round(pct(v, 50), 3), "p99_ms": round(pct(v, 99), 3)} for k, v in r["stages"].items()}
        cycle = r["cycle"]
        p99 = pct(cycle, 99)
        print(f"target p99 cycle <= 5 ms without replanning: {'met' if p99 <= 5 else 'MISSED'} ({p99:.2f} ms)")

    if "detour" in parts:
        vals, with_detour = detour_times(args.seeds, out)
        print(f"\n## local detour (Case 3) planning time, paper_frontal HIL over UDP, {args.seeds} seeds "
              f"({with_detour} runs planned a detour, {len(vals)} detours)")
        if vals:
            print(f"median {statistics.median(vals) * 1e3:.1f} ms, p90 {pct(vals, 90):.1f} ms, "
                  f"p99 {pct(vals, 99):.1f} ms, max {max(vals) * 1e3:.1f} ms")
            print(f"target p99 <= 50 ms: {'met' if pct(vals, 99) <= 50 else 'MISSED'} (p99 {pct(vals, 99):.1f} ms)")

    if "memory" in parts:
        peak, summary = peak_rss_mb(args.scenario, out)
        print(f"\n## memory: iaco-onboard peak RSS (VmHWM) with rerun on, {args.scenario}: {peak:.1f} MB ({summary})")
        print(f"target < 300 MB: {'met' if peak < 300 else 'MISSED'}")

    if "startup" in parts:
        warm = [startup_s(args.scenario, out, None) for _ in range(args.startup_runs)]
        # an empty NUMBA_CACHE_DIR per launch: numba compiles the kernels during the first plan
        cold = [startup_s(args.scenario, out, out / f"numba-cold-{k}") for k in range(args.startup_runs)]
        plain = [startup_s(args.scenario, out, None, engine="numpy") for _ in range(args.startup_runs)]
        print(f"\n## start-up: iaco-onboard launch -> first moving setpoint, {args.scenario}, rerun on")
        for label, v in (("numba cache warm", warm), ("numba cache cold", cold), ("numpy engine", plain)):
            print(f"{label:17s} {', '.join(f'{x:.2f}' for x in v)} s (median {statistics.median(v):.2f} s)")
        print(f"target <= 1.5 s (warm): {'met' if statistics.median(warm) <= 1.5 else 'MISSED'}")

    if args.json:
        def rnd(v, nd=3):
            return None if v is None or not math.isfinite(v) else round(float(v), nd)
        figures = {
            "cycle_p50_ms": rnd(pct(cycle, 50)), "cycle_p99_ms": rnd(pct(cycle, 99)), "cycles": len(cycle),
            "cycle_stages": stages,
            "detour_p99_ms": rnd(pct(vals, 99)), "detour_max_ms": rnd(max(vals) * 1e3 if vals else nan),
            "detours": len(vals),
            "startup_s": rnd(statistics.median(warm)), "startup_cold_s": rnd(statistics.median(cold)),
            "startup_numpy_s": rnd(statistics.median(plain)),
            "startup_runs_s": [rnd(v) for v in warm], "startup_cold_runs_s": [rnd(v) for v in cold],
            "startup_numpy_runs_s": [rnd(v) for v in plain],
            "rss_mb": rnd(peak, 1), "scenario": args.scenario, "parts": sorted(parts),
            "loadavg_start": [round(v, 2) for v in load0], "loadavg_end": [round(v, 2) for v in os.getloadavg()],
        }
        print(json.dumps(figures, sort_keys=True, allow_nan=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
