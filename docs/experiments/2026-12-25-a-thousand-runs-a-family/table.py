"""Print the issue-25 table for campaign rows: goal rate, runs with contact, runs with a contact that
began with the rover moving (the issue's target), each with a Clopper-Pearson 95 % interval.

    PYTHONPATH=. python3 docs/experiments/2026-12-25-a-thousand-runs-a-family/table.py DIR/results.jsonl rows/FAMILY.jsonl.gz ...
"""
import gzip
import json
import sys

from sim.campaign.report import family_stats
from sim.campaign.stats import clopper_pearson


def pct(k, n):
    lo, hi = clopper_pearson(k, n)
    return f"{k}/{n} = {100 * k / n:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def main(paths):
    rows = [json.loads(line) for p in paths for line in (gzip.open(p, "rt") if p.endswith(".gz") else open(p))
            if line.strip()]
    print("| family | n | seeds | goal among feasible | runs with contact | runs with a moving contact "
          "(episodes, rover closing) | median time ratio |")
    print("|---|---|---|---|---|---|---|")
    for s in family_stats(rows):
        rs = [r for r in rows if r["family"] == s.family]
        seeds = sorted(r["seed"] for r in rs)
        moving_runs = sum(1 for r in rs if r["contacts_moving"])
        print(f"| {s.family} | {s.n} | {seeds[0]}–{seeds[-1]} | {pct(s.reached, s.feasible)} | "
              f"{pct(s.runs_with_contact, s.n)} | {pct(moving_runs, s.n)} ({s.contacts_moving}, "
              f"{s.contacts_closing}) | {s.ratio_median:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
