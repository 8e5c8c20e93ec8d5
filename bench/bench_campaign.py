"""Campaign benchmark (issue 6): N seeded random scenarios through the full HIL loop.

Each scenario: a random 20×20 map (1 m cells, ~12% random blocks plus 1–2 U-shaped traps),
a random start and goal at least 10 m apart joined by a static path, and 1–3 moving
obstacles reciprocating on random straight routes at random speeds.  A scenario is
*feasible* when the static map connects start and goal (for the rover inflated by its
radius), no route passes within the clearance of the start or the goal, and no route
blocks the only way through (checked: the map with every route's cells blocked still
connects start and goal, or the obstacles are slow enough to be waited out — we keep it
simple and require the former, so every feasible scenario can be solved by waiting).

Every run is two OS processes (``iaco-sim`` at ``--speed max`` and ``iaco-onboard``) over
MAVLink/UDP loopback, ``--jobs`` runs at a time.  Prints goal-reached rate (among
feasible), contact rate, time to goal relative to the obstacle-free optimum
(optimum length / V_R), decisions by case and action, and wall time per run.

    .venv/bin/python bench/bench_campaign.py --n 200 --jobs 2
    .venv/bin/python bench/bench_campaign.py --seeds 1109 1158 --repeat 4 --rerun   # hard cases, replayable

Runs are not deterministic (two processes, OS scheduling), so a seed with a contact is worth
repeating; ``--rerun`` keeps each run's planner.rrd for ``iaco-replay``.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from iaco_onboard.grid import OccupancyGrid, inflate  # noqa: E402
from iaco_onboard.planners import astar  # noqa: E402
from sim.hil import run_hil  # noqa: E402

SIZE = 20
DR_M = 0.8
V_R = 1.0


@dataclass
class Case:
    seed: int
    path: Path
    feasible: bool
    why: str
    optimum_m: float
    n_obstacles: int


def _u_trap(occ: np.ndarray, rng: np.random.Generator) -> None:
    """A 3-wide U (open on one side) of obstacle cells."""
    r, c = int(rng.integers(2, SIZE - 5)), int(rng.integers(2, SIZE - 5))
    h, w = int(rng.integers(3, 5)), int(rng.integers(3, 5))
    side = int(rng.integers(4))
    occ[r:r + h, c] = True
    occ[r:r + h, c + w - 1] = True
    if side in (0, 1):
        occ[r + (h - 1 if side else 0), c:c + w] = True
    else:
        occ[r:r + h, c] = occ[r:r + h, c]  # open bottom/top variants keep the two arms
        occ[r, c:c + w] = True


def make_case(seed: int, out_dir: Path) -> Case:
    rng = np.random.default_rng(seed)
    occ = rng.random((SIZE, SIZE)) < 0.12
    for _ in range(int(rng.integers(1, 3))):
        _u_trap(occ, rng)
    grid = OccupancyGrid(occ, 1.0)
    planning = inflate(grid, DR_M / 2)
    free = np.argwhere(~planning.occupied)
    start = goal = None
    for _ in range(200):
        a, b = free[rng.integers(len(free))], free[rng.integers(len(free))]
        if np.hypot(*(a - b)) >= 10:
            start, goal = tuple(map(int, a)), tuple(map(int, b))
            break
    feasible, why = True, ""
    if start is None:
        start, goal = tuple(map(int, free[0])), tuple(map(int, free[-1]))
        feasible, why = False, "no start/goal pair 10 m apart"
    plan = astar.plan(planning, start, goal, "strict")
    optimum_m = plan.length if plan.ok else float("inf")
    if not plan.ok:
        feasible, why = False, "start and goal not connected"
    # moving obstacles on straight free routes
    obstacles = []
    n_obs = int(rng.integers(1, 4))
    blocked = planning.occupied.copy()
    dirs = [(0, 1), (1, 0), (1, 1), (1, -1)]
    for _ in range(60):
        if len(obstacles) >= n_obs:
            break
        r, c = map(int, free[rng.integers(len(free))])
        dr, dc = dirs[int(rng.integers(len(dirs)))]
        length = int(rng.integers(4, 9))
        cells = [(r + k * dr, c + k * dc) for k in range(length)]
        if not all(0 <= rr < SIZE and 0 <= cc < SIZE and not planning.occupied[rr, cc] for rr, cc in cells):
            continue
        if any(max(abs(rr - start[0]), abs(cc - start[1])) <= 1 or max(abs(rr - goal[0]), abs(cc - goal[1])) <= 1
               for rr, cc in cells):
            continue
        obstacles.append({"cells": [rr * SIZE + cc + 1 for rr, cc in cells],
                          "speed": round(float(rng.uniform(0.3, 1.0)), 2),
                          "offset": round(float(rng.uniform(0, 2 * (length - 1))), 2),
                          "diameter": round(float(rng.uniform(0.6, 1.0)), 2)})
        for rr, cc in cells:
            blocked[rr, cc] = True
    if feasible and not astar.plan(planning.with_occupied(blocked), start, goal, "strict").ok:
        feasible, why = False, "moving-obstacle routes cut every static path (waiting alone cannot solve it)"
    map_path = out_dir / f"map_{seed}.txt"
    map_path.write_text("\n".join(" ".join("1" if v else "0" for v in row) for row in occ) + "\n")
    lines = ["[mission]", f'name = "campaign_{seed}"', f'map = "{map_path.name}"', "resolution_m = 1.0",
             f"rover_diameter_m = {DR_M}", f"goal_cell = {goal[0] * SIZE + goal[1] + 1}", "",
             "[world]", f"seed = {seed}", f"start_cell = {start[0] * SIZE + start[1] + 1}",
             f"start_yaw_rad = {float(rng.uniform(-np.pi, np.pi)):.3f}", ""]
    for i, ob in enumerate(obstacles):
        lines += ["[[world.obstacles]]", f'name = "DO_{i + 1}"', f"diameter_m = {ob['diameter']}",
                  f"speed_m_s = {ob['speed']}", f"route_cells = {ob['cells']}", f"start_offset_m = {ob['offset']}", ""]
    path = out_dir / f"campaign_{seed}.toml"
    path.write_text("\n".join(lines))
    return Case(seed, path, feasible, why, optimum_m, len(obstacles))


def run_case(case: Case, out_dir: Path, repeat: int = 0, rerun: bool = False, config: Path | None = None) -> dict:
    t0 = time.monotonic()
    name = f"run_{case.seed}" + (f"_{repeat}" if repeat else "")
    run = run_hil(case.path, "udp", out_dir / name, timeout_s=150.0, rerun=rerun,
                  planner_args=["--config", str(config)] if config else None)
    rep = run.report()
    decisions = [e for e in run.events() if e.get("kind") == "decision"]
    return {"seed": case.seed, "repeat": repeat, "feasible": case.feasible, "why": case.why, "reached": bool(rep.get("reached_goal")),
            "contacts": len(rep.get("collisions", [])), "time_to_goal_s": rep.get("time_to_goal_s"),
            "optimum_s": case.optimum_m / V_R, "planner_rc": run.planner_rc, "wall_s": time.monotonic() - t0,
            "decisions": collections.Counter((d.get("case"), d.get("action")) for d in decisions),
            "stuck_replans": sum(1 for e in run.events() if e.get("kind") == "plan" and "stuck_s" in e),
            "evasions": sum(1 for e in run.events() if e.get("kind") == "evasion" and e.get("active")),
            "out": str(run.out_dir)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--seeds", type=int, nargs="+", default=None,
                    help="run these seeds instead of --first-seed..+n (e.g. the ones with contacts last time)")
    ap.add_argument("--repeat", type=int, default=1, help="run every scenario this many times (the loop is not "
                    "deterministic: process timing varies), as run_SEED_K")
    ap.add_argument("--rerun", action="store_true", help="record planner.rrd / sim.rrd per run (for iaco-replay)")
    ap.add_argument("--config", type=Path, default=None, help="planner config TOML (default configs/onboard.toml): "
                    "an A/B of a parameter without touching the default")
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="campaign-"))
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("XDG_CONFIG_HOME", str(out / "xdg-config"))
    os.environ.setdefault("XDG_DATA_HOME", str(out / "xdg-data"))
    seeds = args.seeds or list(range(args.first_seed, args.first_seed + args.n))
    cases = [make_case(s, out) for s in seeds]
    jobs = [(c, k if args.repeat > 1 else 0) for c in cases for k in range(1, args.repeat + 1)]
    t0 = time.monotonic()
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        results = list(pool.map(lambda j: run_case(j[0], out, j[1], args.rerun, args.config), jobs))
    wall = time.monotonic() - t0
    feas = [r for r in results if r["feasible"]]
    reached = [r for r in feas if r["reached"]]
    contacts = [r for r in results if r["contacts"]]
    ratios = [r["time_to_goal_s"] / r["optimum_s"] for r in reached if r["time_to_goal_s"] and r["optimum_s"] > 0]
    by = collections.Counter()
    for r in results:
        by.update(r["decisions"])
    span = (f"seeds {seeds[0]}..{seeds[-1]}" if args.seeds is None else f"seeds {' '.join(map(str, seeds))}")
    print(f"## campaign: {len(results)} runs of {len(cases)} scenarios ({span}"
          f"{f', each {args.repeat} times' if args.repeat > 1 else ''}), {args.jobs} in parallel, {wall:.0f} s wall; "
          f"out: {out}")
    print(f"feasible: {len(feas)} ({len(results) - len(feas)} infeasible: "
          f"{dict(collections.Counter(r['why'] for r in results if not r['feasible']))})")
    print(f"goal reached among feasible: {len(reached)}/{len(feas)} = {100 * len(reached) / max(1, len(feas)):.1f}% "
          f"(target >= 98%)")
    print(f"runs with any contact: {len(contacts)}/{len(results)} = {100 * len(contacts) / len(results):.1f}% "
          f"(target 0); contacts total {sum(r['contacts'] for r in results)}")
    if ratios:
        print(f"time to goal / obstacle-free optimum (Dr-inflated A* length / V_R): mean {statistics.mean(ratios):.2f}, "
              f"median {statistics.median(ratios):.2f}, max {max(ratios):.2f}")
    walls = [r["wall_s"] for r in results]
    print(f"wall time per run: median {statistics.median(walls):.1f} s, max {max(walls):.1f} s")
    print("decisions by (case, action): " + ", ".join(f"{k}: {v}" for k, v in sorted(by.items(), key=str)))
    stuck = [r for r in results if r.get("stuck_replans")]
    print(f"runs that replanned when stuck (no progress for stuck_replan_s): {len(stuck)}, "
          f"{sum(r['stuck_replans'] for r in stuck)} replans; with a contact: {len([r for r in stuck if r['contacts']])}")
    evaded = [r for r in results if r.get("evasions")]
    print(f"runs with an evasion (the last-line layer took over): {len(evaded)}, {sum(r['evasions'] for r in evaded)} "
          f"evasions; with a contact: {len([r for r in evaded if r['contacts']])}")
    failed = [r for r in feas if not r["reached"] or r["contacts"]]
    for r in failed[:40]:
        print(f"  seed {r['seed']}{'' if not r['repeat'] else ' #' + str(r['repeat'])}: reached={r['reached']} contacts={r['contacts']} planner_rc={r['planner_rc']} {r['out']}")
    for r in results:
        r["decisions"] = {f"case {k[0]} {k[1]}": v for k, v in r["decisions"].items()}
    (out / "results.json").write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
