"""Tracker accuracy against the sim's ground truth, offline, on recorded HIL runs.

Each run directory (``iaco-hil --out-dir``) holds the
planner's ``planner.rrd`` (every scan as the tracker received it), the sim's ``sim.rrd``
(every obstacle's true position) and ``report.json`` (which scenario it was).  The scans are
fed to a fresh :class:`~iaco_onboard.tracker.ObstacleTracker` (as ``iaco-replay`` does, so a
parameter can be tried with ``--set``) and every confirmed, seen track is compared with the
nearest true obstacle at the scan's stamp:

* position error (m) and its radial part (toward the rover: negative), by track age;
* velocity error (m/s, vector) and the speed ratio tracked / true, by track age;
* the executive's prediction (:func:`~iaco_onboard.collision.prediction.motion_from_track`: along the
  learned route, or straight on) 2 s and 4 s ahead against where the obstacle really was:
  mean error, and the share more than 1 m off — what the collision tests live on.

    for s in 1003 1047 1190; do
      .venv/bin/iaco-campaign scenario --family paper --seed $s --out /tmp/sc
      .venv/bin/iaco-hil --scenario /tmp/sc/paper/campaign_$s.toml --out-dir /tmp/runs/run_$s
    done
    .venv/bin/python bench/bench_tracker.py /tmp/runs/run_*
    .venv/bin/python bench/bench_tracker.py /tmp/runs/run_* --set min_diameter_m=0.7

The rover's path is the recorded one: a tracker change is judged on the same scans, not on
the decisions it would have led to (the HIL campaign judges those).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from iaco_onboard.cli import load_config  # noqa: E402
from iaco_onboard.collision import motion_from_track  # noqa: E402
from iaco_onboard.replay import apply_sets, read_raw_scans, replay_tracker  # noqa: E402
from iaco_onboard.rerun_log import read_rrd  # noqa: E402
from iaco_onboard.scenario import load_mission  # noqa: E402

AGE_BINS_S = ((0, 0.5), (0.5, 1), (1, 1.5), (1.5, 2), (2, 3), (3, 5), (5, np.inf))
HORIZONS_S = (2.0, 4.0)
MATCH_M = 1.5          # a track farther than this from every true obstacle is a phantom: not scored


def true_paths(sim_rrd: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """(times s, positions (n, 2) m) of every obstacle the sim logged."""
    out = []
    for entity, rows in read_rrd(sim_rrd).items():
        if entity.startswith("/world/obstacles/") and entity.count("/") == 3:
            rows = [r for r in rows if "vehicle_time" in r and "Points2D:positions" in r]
            t = np.array([r["vehicle_time"] / 1e9 for r in rows])
            xy = np.array([np.ravel(r["Points2D:positions"])[:2] for r in rows])
            order = np.argsort(t)
            out.append((t[order], xy[order]))
    return out


def _at(path: tuple[np.ndarray, np.ndarray], t: float) -> tuple[np.ndarray, np.ndarray, bool]:
    """Position, velocity (finite difference) and whether ``t`` lies within the log."""
    tt, xy = path
    k = int(min(max(np.searchsorted(tt, t), 1), len(tt) - 1))
    v = (xy[k] - xy[k - 1]) / max(tt[k] - tt[k - 1], 1e-6)
    return xy[k], v, bool(tt[0] <= t <= tt[-1] + 0.05)


def score_run(run: Path, config, tracker_params) -> tuple[list[tuple], dict[float, list[tuple]]]:
    """Per-track-state rows (age s, position error m, radial error m, speed ratio, velocity
    error m/s) and per-horizon prediction rows (age s, error m, has route)."""
    report = json.loads((run / "report.json").read_text())
    grid = load_mission(Path(report["scenario_file"])).grid
    truth = true_paths(run / "sim.rrd")
    scans = read_raw_scans(run / "planner.rrd")
    rows, pred = [], {h: [] for h in HORIZONS_S}
    for scan, step in zip(scans, replay_tracker(scans, grid, tracker_params)):
        rover = np.array([scan.x_m, scan.y_m])
        for tr in step.tracks:
            if tr.coasting or not tr.confirmed:
                continue
            q = np.array([tr.x_m, tr.y_m])
            near = min(truth, key=lambda p: float(np.hypot(*(_at(p, step.stamp_s)[0] - q))))
            p, v, _ = _at(near, step.stamp_s)
            err = float(np.hypot(*(p - q)))
            true_speed = float(np.hypot(*v))
            if err > MATCH_M or true_speed < 0.2:
                continue
            u = (p - rover) / max(float(np.hypot(*(p - rover))), 1e-6)
            age = step.stamp_s - tr.first_seen_s
            verr = float(np.hypot(tr.vx_m_s - v[0], tr.vy_m_s - v[1]))
            rows.append((age, err, float(np.dot(q - p, u)), tr.speed_m_s / true_speed, verr))
            motion = motion_from_track(tr, config.executive)
            for h in HORIZONS_S:
                later, _, inside = _at(near, step.stamp_s + h)
                if inside:
                    pred[h].append((age, float(np.hypot(*(motion.positions(np.array([h]))[0] - later))),
                                    tr.route is not None))
    return rows, pred


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+", help="run directories with planner.rrd, sim.rrd, report.json")
    ap.add_argument("--config", type=Path, default=None, help="planner config TOML (default configs/onboard.toml)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a tracker parameter")
    args = ap.parse_args()
    config = load_config(args.config)
    tracker_params = apply_sets(config.tracker, [s if s.startswith("tracker.") else "tracker." + s for s in args.set])
    rows, pred = [], {h: [] for h in HORIZONS_S}
    used = 0
    for run in args.runs:
        if not all((run / f).is_file() for f in ("planner.rrd", "sim.rrd", "report.json")):
            print(f"skipped {run}: needs planner.rrd, sim.rrd and report.json (record with --rerun)", file=sys.stderr)
            continue
        r, p = score_run(run, config, tracker_params)
        rows += r
        for h in HORIZONS_S:
            pred[h] += p[h]
        used += 1
    if not rows:
        print("no scored track states", file=sys.stderr)
        return 1
    a = np.array(rows)
    print(f"## tracker vs ground truth: {used} runs, {len(a)} confirmed seen track states"
          f"{' (' + ', '.join(args.set) + ')' if args.set else ''}")
    print("age (s)     n   pos err med/p90 (m)  radial med (m)  speed ratio med/p10  vel err med/p90 (m/s)")
    for lo, hi in AGE_BINS_S:
        m = (a[:, 0] >= lo) & (a[:, 0] < hi)
        if m.any():
            b = a[m]
            print(f"{lo:>3}-{hi:<4} {m.sum():6d}   {np.median(b[:, 1]):.2f} / {np.percentile(b[:, 1], 90):.2f}"
                  f"          {np.median(b[:, 2]):+.2f}          {np.median(b[:, 3]):.2f} / {np.percentile(b[:, 3], 10):.2f}"
                  f"          {np.median(b[:, 4]):.2f} / {np.percentile(b[:, 4], 90):.2f}")
    print(f"all        {len(a):6d}   position error mean {a[:, 1].mean():.3f} m, velocity error mean {a[:, 4].mean():.3f} m/s")
    for h in HORIZONS_S:
        b = np.array(pred[h], dtype=float).reshape(-1, 3)
        if len(b):
            routed = b[b[:, 2] > 0]
            print(f"prediction +{h:.0f} s: n {len(b)}, error mean {b[:, 1].mean():.2f} m, median {np.median(b[:, 1]):.2f} m, "
                  f"> 1 m off {100 * np.mean(b[:, 1] > 1.0):.1f}%; on a learned route (n {len(routed)}): mean "
                  f"{routed[:, 1].mean() if len(routed) else float('nan'):.2f} m, > 1 m off "
                  f"{100 * np.mean(routed[:, 1] > 1.0) if len(routed) else float('nan'):.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
