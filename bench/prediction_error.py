"""How well the one prediction foresees where the obstacles go, in SIL against the sim's truth.

Each (family, seed) is run in SIL.  At every scan, every confirmed track seen in that scan
is given its motion hypotheses (:func:`iaco_onboard.collision.prediction.track_hypotheses`,
as the executive and the evasion layer get them) and matched to the nearest true obstacle
(within ``MATCH_M``; farther: a phantom, not scored).  For each horizon (2 s, 4 s) it
prints, over all those track-scans:

* the error (m) of the hypothesis nearest to where the obstacle really was (the collision
  tests keep the most restrictive hypothesis, so what counts is whether one foresaw it):
  mean, and the share more than 1 m off;
* the same for the track-scans predicted round a cycle seen (``cycle`` hypotheses,
  :mod:`iaco_onboard.cycle`), and the share of track-scans that were.

    .venv/bin/python bench/prediction_error.py --family loop --n 20 --first-seed 22100
    .venv/bin/python bench/prediction_error.py --family patrol --n 20 --first-seed 21600 --json

The rover drives as that code drives it: two versions are compared on the same seeds, but
not on the same scans.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import sim.loop as sim_loop  # noqa: E402
from iaco_onboard import tracker as tracker_mod  # noqa: E402
from iaco_onboard.collision.prediction import track_hypotheses  # noqa: E402
from sim.campaign.families import make_case  # noqa: E402
from sim.campaign.sil import load_planner_config, run_sil  # noqa: E402

HORIZONS_S = (2.0, 4.0)
MATCH_M = 1.0


def measure(family: str, seed: int, work: Path) -> list[tuple[bool, list[float]]]:
    """(predicted round a cycle, [nearest-hypothesis error m per horizon]) per scored track-scan."""
    seen: list[tuple[float, tuple[float, float], list]] = []
    sims: list = []
    update, init = tracker_mod.ObstacleTracker.update, sim_loop.Simulation.__init__
    params: dict = {}

    def recording_update(self, *a, **k):
        out = update(self, *a, **k)
        for tr in out:
            if tr.confirmed and not tr.coasting:
                seen.append((self._now, (tr.x_m, tr.y_m), track_hypotheses(tr, params["executive"])))
        return out

    def recording_init(self, *a, **k):
        init(self, *a, **k)
        sims.append(self)

    case = make_case(family, seed, work)
    if not case.feasible:
        return []
    params["executive"] = load_planner_config(None, 0.8).executive
    tracker_mod.ObstacleTracker.update, sim_loop.Simulation.__init__ = recording_update, recording_init
    try:
        run_sil(case.path, None)
    finally:
        tracker_mod.ObstacleTracker.update, sim_loop.Simulation.__init__ = update, init
    truth = sims[-1].tracks
    out = []
    for t, xy, hyps in seen:
        now = [np.asarray(tt.position(t)) for tt in truth]
        if not now:
            continue
        k = int(np.argmin([math.dist(xy, q) for q in now]))
        if math.dist(xy, now[k]) > MATCH_M or not hyps:
            continue
        errs = [min(float(np.hypot(*(h.motion.positions(hz)[0] - np.asarray(truth[k].position(t + hz)))))
                    for h in hyps) for hz in HORIZONS_S]
        out.append((any(h.kind == "cycle" for h in hyps), errs))
    return out


def summary(rows: list[tuple[bool, list[float]]]) -> dict:
    res: dict = {"track_scans": len(rows), "cycle_share": float(np.mean([c for c, _ in rows])) if rows else 0.0}
    for i, hz in enumerate(HORIZONS_S):
        for name, sel in (("all", rows), ("cycle", [r for r in rows if r[0]])):
            e = np.array([r[1][i] for r in sel])
            res[f"{name}_{hz:.0f}s_mean_m"] = float(e.mean()) if len(e) else None
            res[f"{name}_{hz:.0f}s_over_1m"] = float(np.mean(e > 1.0)) if len(e) else None
    return res


def describe(family: str, first_seed: int, n: int, s: dict) -> list[str]:
    """The summary as printed lines."""
    fmt = lambda v, pct=False: "-" if v is None else (f"{100 * v:.1f} %" if pct else f"{v:.2f} m")  # noqa: E731
    lines = [f"{family} seeds {first_seed}..{first_seed + n - 1}: {s['track_scans']} track-scans scored, "
             f"{100 * s['cycle_share']:.1f} % predicted round a cycle"]
    for hz in HORIZONS_S:
        k = f"{hz:.0f}s"
        lines.append(f"  +{hz:.0f} s: nearest hypothesis off by {fmt(s[f'all_{k}_mean_m'])} on average, "
                     f"{fmt(s[f'all_{k}_over_1m'], True)} more than 1 m; round a cycle: "
                     f"{fmt(s[f'cycle_{k}_mean_m'])}, {fmt(s[f'cycle_{k}_over_1m'], True)} more than 1 m")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", required=True)
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--first-seed", type=int, required=True)
    ap.add_argument("--json", action="store_true", help="print the summary as JSON (last line)")
    a = ap.parse_args(argv)
    rows: list = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(a.first_seed, a.first_seed + a.n):
            rows += measure(a.family, seed, Path(tmp) / str(seed))
    s = summary(rows)
    print("\n".join(describe(a.family, a.first_seed, a.n, s) + ([json.dumps(s)] if a.json else [])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
