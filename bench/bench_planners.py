"""Benchmark: the paper's Table 1 analogue, IACO ablations, classic ACO, and scale runs.

    .venv/bin/python bench/bench_planners.py [--seeds 30] [--quick] [--shared DIR]

(1) Table 1 analogue on the three 20x20 maps (corner-cut, and strict for yiqun2): per
planner, over seeds 0..S-1: best length vs the A* optimum, share of seeds reaching it,
median / p90 of the first iteration reaching the final best, median wall time of one
100-iteration solve, and A*'s time.  Ablation rows switch one IACO mechanism off.
(2) Scale: seeded random 50x50 and 100x100 maps (20 % obstacles) and Moving AI arena
queries (strict rule, as the .scen optima): mean length ratio to the optimum.  The
``iaco-geo`` row is IACO with ``heuristic="geodesic"`` (beyond the paper: eta from the exact
distance-to-goal field instead of the Euclidean distance).
Lengths in cells, times in milliseconds.  Not a test: numbers, not assertions.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from iaco_onboard.grid import OccupancyGrid  # noqa: E402
from iaco_onboard.maps import load_literature, load_movingai, load_movingai_scen  # noqa: E402
from iaco_onboard.planners import aco, astar, iaco  # noqa: E402

CASES = [
    ("winsleo_traditional_map1", (0, 0), (19, 19), "cornercut"),
    ("winsleo_improved_map2", (0, 0), (19, 19), "cornercut"),
    ("classic_textbook_yiqun2", (19, 0), (0, 19), "cornercut"),
    ("classic_textbook_yiqun2", (19, 0), (0, 19), "strict"),
]


def p90(xs):
    return float(np.percentile(xs, 90)) if xs else float("nan")


def variants():
    rows = [("iaco", iaco.plan, iaco.IacoParams()), ("aco", aco.plan, aco.AcoParams())]
    for flag in iaco.MECHANISMS:
        rows.append((f"iaco -{flag}", iaco.plan, dataclasses.replace(iaco.IacoParams(), **{flag: False})))
    return rows


def table1(shared: Path, seeds: int, quick: bool) -> None:
    print(f"## (1) Table 1 analogue: {seeds} seeds per row; times are medians per 100-iteration solve")
    hdr = f"{'map':28s} {'rule':9s} {'planner':24s} {'A*opt':>8s} {'best':>8s} {'hit%':>5s} {'fb_med':>6s} {'fb_p90':>6s} {'ms_med':>7s}"
    print(hdr)
    print("-" * len(hdr))
    rows = variants()[:2] if quick else variants()
    for name, s, g, rule in CASES:
        grid = load_literature(shared / "maps" / "literature" / f"{name}.txt").grid
        ref = astar.plan(grid, s, g, rule)
        ts = []
        for _ in range(20):
            t = time.perf_counter()
            astar.plan(grid, s, g, rule)
            ts.append(time.perf_counter() - t)
        print(f"{name:28s} {rule:9s} {'astar':24s} {ref.length:8.4f} {ref.length:8.4f} {100:5.0f} {'-':>6s} {'-':>6s} {statistics.median(ts) * 1e3:7.2f}")
        for label, fn, params in rows:
            lens, fbs, times, hits = [], [], [], 0
            for seed in range(seeds):
                r = fn(grid, s, g, rule, params, rng=seed)
                lens.append(r.length)
                times.append(r.time_s)
                fbs.append(r.first_best_iteration)
                hits += abs(r.length - ref.length) < 1e-6
            print(f"{'':28s} {'':9s} {label:24s} {ref.length:8.4f} {min(lens):8.4f} {100 * hits / seeds:5.0f} "
                  f"{statistics.median(fbs):6.1f} {p90(fbs):6.1f} {statistics.median(times) * 1e3:7.1f}")
        sys.stdout.flush()


def random_map(size: int, seed: int, density: float = 0.2) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    occ = rng.random((size, size)) < density
    occ[:2, :2] = occ[-2:, -2:] = False
    return OccupancyGrid(occ, name=f"random{size}-{seed}")


def scale(shared: Path, seeds: int, n_queries: int) -> None:
    print(f"\n## (2) Scale: {seeds} seeds per map/query, cornercut on random maps, strict on arena")
    hdr = f"{'case':28s} {'planner':8s} {'n':>4s} {'found%':>6s} {'ratio_mean':>10s} {'ratio_max':>9s} {'ms_med':>8s} {'astar_ms':>8s}"
    print(hdr)
    print("-" * len(hdr))
    cases = []
    for size in (50, 100):
        for mseed in range(2):
            grid = random_map(size, mseed)
            cases.append((f"random {size}x{size} #{mseed}", grid, [((0, 0), (size - 1, size - 1))], "cornercut"))
    arena = load_movingai(shared / "maps" / "movingai" / "arena.map")
    qs = load_movingai_scen(shared / "maps" / "movingai" / "arena.map.scen")
    qs = [q for q in qs if q.optimal_length >= 10][-n_queries:]  # the longest buckets
    cases.append((f"arena ({len(qs)} longest queries)", arena, [(q.start, q.goal) for q in qs], "strict"))
    for label, grid, queries, rule in cases:
        for pname, fn, params in (("iaco", iaco.plan, iaco.IacoParams()),
                                  ("iaco-geo", iaco.plan, iaco.IacoParams(heuristic="geodesic")),
                                  ("aco", aco.plan, aco.AcoParams())):
            ratios, times, at, found, n = [], [], [], 0, 0
            for s, g in queries:
                ref = astar.plan(grid, s, g, rule)
                if not ref.ok:
                    continue
                at.append(ref.time_s)
                for seed in range(seeds):
                    r = fn(grid, s, g, rule, params, rng=seed)
                    n += 1
                    times.append(r.time_s)
                    if r.path:
                        found += 1
                        ratios.append(r.length / ref.length)
            rm = f"{np.mean(ratios):10.4f}" if ratios else f"{'-':>10s}"
            rx = f"{np.max(ratios):9.4f}" if ratios else f"{'-':>9s}"
            print(f"{label:28s} {pname:8s} {n:4d} {100 * found / max(n, 1):6.0f} {rm} {rx} "
                  f"{statistics.median(times) * 1e3:8.1f} {statistics.median(at) * 1e3:8.2f}")
            sys.stdout.flush()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30, help="seeds per Table-1 row")
    ap.add_argument("--scale-seeds", type=int, default=3, help="seeds per scale case")
    ap.add_argument("--queries", type=int, default=10, help="arena queries in the scale part")
    ap.add_argument("--quick", action="store_true", help="5 seeds, no ablations, 2 arena queries")
    ap.add_argument("--no-scale", action="store_true")
    ap.add_argument("--no-table1", action="store_true", help="only the scale part")
    ap.add_argument("--shared", type=Path, default=Path(os.environ.get("IACO_SHARED_DIR", REPO.parent / "shared")))
    a = ap.parse_args()
    seeds = 5 if a.quick else a.seeds
    if not a.no_table1:
        table1(a.shared, seeds, a.quick)
    if not a.no_scale:
        scale(a.shared, 1 if a.quick else a.scale_seeds, 2 if a.quick else a.queries)


if __name__ == "__main__":
    main()
