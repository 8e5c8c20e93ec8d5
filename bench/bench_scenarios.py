"""Repeat the shipped scenarios through the full HIL loop and tabulate the outcomes.

For each scenario × link × seed: goal reached, contacts (static / moving, from the sim's
ground truth), time to goal, least centre clearance beyond (Dr + Do)/2 per moving obstacle,
the decisions taken, and wall time.  Use it to see how reliable a scenario is, not just
whether one run passed.  The wall time is the whole run as ``iaco-hil`` does it (both
processes started, loop, reports written): issue 6's "full paper-scenario HIL run under
5 s" figure, printed per scenario and link at the end (``--rerun`` records both .rrd logs,
as ``./iaco run`` does).

    .venv/bin/python bench/bench_scenarios.py --scenarios paper_side paper_frontal paper_combined --seeds 4
    .venv/bin/python bench/bench_scenarios.py --steering skid ackermann --links can --seeds 3
    .venv/bin/python bench/bench_scenarios.py --links sil --seeds 1

``--links sil`` runs sim and planner in one process on one clock (:func:`sim.campaign.sil.run_sil`):
the same scenario and seed give the same figures on any machine, where a HIL run's depend on
how loaded the machine is.

``--steering`` adds the rover's steering model as an axis (the sim's rover and the planner's
vehicle model alike); the table then also counts the holds a run had.
"""

from __future__ import annotations

import argparse
import collections
import os
import statistics
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from sim.hil import run_hil  # noqa: E402


class _SilRun:
    """One in-process run with the accessors of a HIL run."""

    def __init__(self, scenario: Path, seed: int, max_sim_s: float):
        from sim.campaign.sil import run_sil
        self._res = run_sil(scenario, seed=seed, max_sim_s=max_sim_s)
        self.wall_s = self._res.wall_s

    def report(self) -> dict:
        return self._res.report

    def events(self) -> list[dict]:
        return self._res.events


SCEN = REPO / "configs" / "scenarios"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["paper_side", "paper_frontal", "paper_combined"])
    ap.add_argument("--links", nargs="+", default=["udp", "can"], choices=("udp", "can", "sil"))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--timeout-s", type=float, default=150.0)
    ap.add_argument("--rerun", action="store_true", help="record planner.rrd and sim.rrd (as ./iaco run does)")
    ap.add_argument("--steering", nargs="+", default=[None], choices=("skid", "ackermann"),
                    help="steering models to run (default: each side's config)")
    args = ap.parse_args()
    if "sil" in args.links and args.steering != [None]:
        ap.error("--links sil runs each side's configured steering; --steering needs a HIL link")
    out = Path(tempfile.mkdtemp(prefix="bench-scen-"))
    os.environ.setdefault("XDG_CONFIG_HOME", str(out / "xdg-config"))
    os.environ.setdefault("XDG_DATA_HOME", str(out / "xdg-data"))
    print(f"{'scenario':16s} {'link':4s} {'steer':9s} {'seed':>4s} {'reached':>7s} {'static':>6s} {'moving':>6s} "
          f"{'t_goal s':>8s} {'min clr m':>9s} {'wall s':>6s}  decisions taken, holds")
    totals = collections.defaultdict(lambda: [0, 0, 0])
    walls = collections.defaultdict(list)
    runs = [(scen, link, steer, seed) for scen in args.scenarios for link in args.links
            for steer in args.steering for seed in range(1, args.seeds + 1)]
    for scen, link, steer, seed in runs:
        if link == "sil":
            run = _SilRun(SCEN / f"{scen}.toml", seed, args.timeout_s)
        else:
            run = run_hil(SCEN / f"{scen}.toml", link, out / f"{scen}-{link}-{steer}-{seed}", seed=seed,
                          timeout_s=args.timeout_s, rerun=args.rerun, steering=steer)
        rep = run.report()
        cols = rep.get("collisions", [])
        static = sum(1 for c in cols if c.get("kind") == "static")
        moving = len(cols) - static
        clr = [v.get("clearance_m") for v in rep.get("min_clearance_m", {}).values() if isinstance(v, dict)]
        taken = collections.Counter(f"c{e.get('case')} {e.get('action')}" for e in run.events()
                                    if e.get("kind") == "decision" and e.get("action") != "continue")
        taken.update(f"hold:{e['hold_cause']}" for e in run.events()
                     if e.get("hold_cause") and str(e.get("reason", "")).startswith("holding:"))
        taken.update(f"manoeuvre:{e['manoeuvre']}" for e in run.events() if e.get("manoeuvre"))
        t = rep.get("time_to_goal_s")
        print(f"{scen:16s} {link:4s} {str(steer or '-'):9s} {seed:4d} {str(bool(rep.get('reached_goal'))):>7s} "
              f"{static:6d} {moving:6d} "
              f"{(f'{t:.1f}' if t else '-'):>8s} {(f'{min(clr):.2f}' if clr else '-'):>9s} {run.wall_s:6.1f}  "
              + ", ".join(f"{k} x{v}" for k, v in sorted(taken.items())), flush=True)
        walls[(scen, link, steer)].append(run.wall_s)
        tot = totals[(scen, steer)]
        tot[0] += 1
        tot[1] += bool(rep.get("reached_goal"))
        tot[2] += bool(cols)
    print()
    for (scen, steer), (n, reached, contact) in totals.items():
        print(f"{scen} ({steer or 'configured'} steering): reached {reached}/{n}, runs with any contact {contact}/{n}")
    print(f"\nwall time per run ({'with' if args.rerun else 'without'} .rrd logs; target < 5 s):")
    for (scen, link, steer), w in walls.items():
        print(f"  {scen:16s} {link:4s} {str(steer or '-'):9s} median {statistics.median(w):5.1f} s  min {min(w):5.1f} s  max {max(w):5.1f} s  "
              f"(n={len(w)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
