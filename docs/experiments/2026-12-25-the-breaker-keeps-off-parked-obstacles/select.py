"""select.py A.jsonl: seeds whose run may have called the livelock breaker (stall >= 25 s possible)."""
import json, sys
out = []
for l in open(sys.argv[1]):
    r = json.loads(l)
    t, opt = r.get("time_to_goal_s"), r.get("optimum_s") or 0.0
    if not r["reached"] or t is None or t - 0.8 * opt >= 25.0:
        out.append(r["seed"])
print(" ".join(map(str, out)))
