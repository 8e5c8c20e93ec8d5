"""Per family of campaign rows: n, goal rate (95 % CI), contact runs (95 % CI), runs with a
moving contact (95 % CI), time ratio median / p90, as a markdown table.

    .venv/bin/python docs/experiments/2026-12-24-slowing-short-of-a-guessed-end/table.py A/results.jsonl ...
"""
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from sim.campaign.families import FAMILIES  # noqa: E402
from sim.campaign.report import family_stats  # noqa: E402
from sim.campaign.stats import clopper_pearson  # noqa: E402

rows = [json.loads(line) for p in sys.argv[1:] for line in open(p) if line.strip()]
print("| family | seeds | n | goal rate among feasible (95 % CI) | runs with contact (95 % CI) | "
      "runs with a moving contact (95 % CI) | time ratio median / p90 |")
print("|---|---|---|---|---|---|---|")
for s in sorted(family_stats(rows), key=lambda s: FAMILIES.index(s.family)):
    fam = [r for r in rows if r["family"] == s.family]
    seeds = sorted(r["seed"] for r in fam)
    moving = sum(1 for r in fam if r["contacts_moving"] > 0)
    lo, hi = clopper_pearson(moving, len(fam))
    print(f"| {s.family} | {seeds[0]}–{seeds[-1]} | {s.n} | {s.reached}/{s.feasible} = {100 * s.goal_rate:.1f} % "
          f"[{100 * s.goal_ci[0]:.1f}, {100 * s.goal_ci[1]:.1f}] | {s.runs_with_contact}/{s.n} = "
          f"{100 * s.contact_rate:.1f} % [{100 * s.contact_ci[0]:.1f}, {100 * s.contact_ci[1]:.1f}] | "
          f"{moving}/{len(fam)} [{100 * lo:.1f}, {100 * hi:.1f}] % | {s.ratio_median:.2f} / {s.ratio_p90:.2f} |")
