"""Sim real-time factor, headless, lidar on (360 rays at 10 Hz), 50 Hz telemetry.

Runs each paper scenario and a generated 100x100 random map through the whole vehicle
side (:class:`sim.loop.Simulation`: vehicle model, rover, obstacles, contacts, lidar,
telemetry) over the in-process link (:mod:`sim.memlink`, rate-limiting Pose/Velocity to
50 Hz by stamp as the real backends do), with a trivial go-to-goal companion called
inline after each step, so the figure is the sim's, not the network's.  Prints sim time,
wall time and the real-time factor (target >= 20x).

    .venv/bin/python bench/bench_sim.py [--sim-s 30]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from firmware_iface.messages import CommandKind, Pose, VehicleCommand, VehicleMode, VelocitySetpoint  # noqa: E402
from sim.loop import Simulation  # noqa: E402
from sim.memlink import memlink_pair  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402


def make_100(tmp: Path) -> Path:
    rng = np.random.default_rng(100)
    occ = rng.random((100, 100)) < 0.2
    occ[0:3, 0:3] = False
    occ[96:, 96:] = False
    (tmp / "rand100.txt").write_text("# random 100x100, 20% obstacles (bench)\n"
                                     + "\n".join("".join("1" if v else "0" for v in row) for row in occ) + "\n")
    (tmp / "rand100.toml").write_text(
        '[mission]\nmap = "rand100.txt"\nresolution_m = 1.0\nrover_diameter_m = 1.0\ngoal_cell = 10000\n'
        '[world]\nseed = 1\nstart_cell = 1\nstart_yaw_rad = -0.785398\n'
        '[[world.obstacles]]\nname = "A"\nroute_xy_m = [[1.5, 90.5], [60.5, 90.5]]\n'
        '[[world.obstacles]]\nname = "B"\nroute_xy_m = [[10.5, 10.5], [90.5, 90.5]]\n')
    return tmp / "rand100.toml"


def bench(path: Path, sim_s: float) -> dict:
    sc = load_scenario(path)
    vlink, clink = memlink_pair({"Pose": 50.0, "Velocity": 50.0})
    sim = Simulation(sc, vlink, duration_s=sim_s, exit_on_goal=False)
    clink.send(VehicleCommand(CommandKind.ARM))
    clink.send(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.GUIDED))
    gx, gy = sc.goal_xy_m
    pose = None
    rx = 0
    t0 = time.perf_counter()
    while not sim.done():
        sim.step()
        while (m := clink.recv(0)) is not None:
            rx += 1
            if isinstance(m, Pose):
                pose = m
                dx, dy = gx - m.x_m, gy - m.y_m
                err = math.remainder(math.atan2(dy, dx) - m.yaw_rad, 2 * math.pi)
                v = min(1.0, math.hypot(dx, dy)) if abs(err) < 0.5 else 0.0
                clink.send(VelocitySetpoint(pose.stamp_us, v, 2.0 * err))
    wall = time.perf_counter() - t0
    n_bodies = len(sim.world.box_ids) + 1 + len(sim.world.obstacle_ids)
    sim.close()
    return {"scenario": sc.name, "bodies": n_bodies, "sim_s": sim.t_s, "wall_s": wall, "rtf": sim.t_s / wall,
            "msgs": rx, "steps": sim.steps}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=30.0, help="sim seconds per scenario")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        paths = [REPO / "configs" / "scenarios" / f"{n}.toml" for n in ("paper_side", "paper_frontal", "paper_combined")]
        paths.append(make_100(Path(tmp)))
        print(f"{'scenario':16s} {'bodies':>6s} {'sim s':>7s} {'wall s':>7s} {'RTF':>7s} {'msgs':>7s}  "
              "(dt 0.01 s, lidar 360 rays @ 10 Hz, Pose/Velocity @ 50 Hz)")
        worst = math.inf
        for p in paths:
            r = bench(p, args.sim_s)
            worst = min(worst, r["rtf"])
            print(f"{r['scenario']:16s} {r['bodies']:6d} {r['sim_s']:7.1f} {r['wall_s']:7.2f} {r['rtf']:6.1f}x "
                  f"{r['msgs']:7d}")
    print(f"worst real-time factor {worst:.1f}x (target >= 20x): {'OK' if worst >= 20 else 'BELOW TARGET'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
