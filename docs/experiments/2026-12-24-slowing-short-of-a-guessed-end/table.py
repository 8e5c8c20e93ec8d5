"""table.py FILE.jsonl...: per family n, feasible, goal rate (CI), contact runs (CI), moving-contact runs (CI), time ratio."""
import json, sys
sys.path.insert(0, '/work/main')
from sim.campaign.report import family_stats
from sim.campaign.stats import *  # noqa
import sim.campaign.stats as st
rows = [json.loads(l) for p in sys.argv[1:] for l in open(p)]
order = ["paper", "patrol", "loop", "walker", "stop_and_go", "crossing", "fast", "crowd", "sensor", "vehicle"]
print("| family | seeds | n | goal rate among feasible (95 % CI) | runs with contact (95 % CI) | runs with a moving contact (95 % CI) | time ratio median / p90 |")
print("|---|---|---|---|---|---|---|")
for s in sorted(family_stats(rows), key=lambda s: order.index(s.family)):
    fr = [r for r in rows if r['family'] == s.family]
    seeds = sorted(r['seed'] for r in fr)
    mv = sum(1 for r in fr if r['contacts_moving'] > 0)
    lo, hi = st.clopper_pearson(mv, len(fr))
    print(f"| {s.family} | {seeds[0]}–{seeds[-1]} | {s.n} | {s.reached}/{s.feasible} = {100*s.goal_rate:.1f} % [{100*s.goal_ci[0]:.1f}, {100*s.goal_ci[1]:.1f}] | "
          f"{s.runs_with_contact}/{s.n} = {100*s.contact_rate:.1f} % [{100*s.contact_ci[0]:.1f}, {100*s.contact_ci[1]:.1f}] | "
          f"{mv}/{len(fr)} [{100*lo:.1f}, {100*hi:.1f}] % | {s.ratio_median:.2f} / {s.ratio_p90:.2f} |")
