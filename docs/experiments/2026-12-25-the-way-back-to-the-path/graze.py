"""Re-run the seven wall grazes of 2026-12-25 (or FAMILY:SEED ...) and print each static contact
with the decisions, evasions and safety events of the 5 s before it and the rover's pose and
sent command over the last 3 s.

    .venv/bin/python docs/experiments/2026-12-25-the-way-back-to-the-path/graze.py [crowd:23462 ...]
"""
import sys, json, tempfile
from pathlib import Path
sys.path.insert(0, '.')
from sim.campaign.families import make_case
from sim.campaign.sil import run_sil
import iaco_onboard.runtime as R

CASES = [("crowd", 23462), ("loop", 23685), ("loop", 23821), ("vehicle", 23486), ("crossing", 27783),
         ("paper", 58605), ("sensor", 23381)]
if len(sys.argv) > 1:
    CASES = [(a.split(":")[0], int(a.split(":")[1])) for a in sys.argv[1:]]
trace = []
orig = R.Runtime._control
def ctl(self, now):
    orig(self, now)
    p = self.pose
    if p is not None:
        trace.append((self.t_s, p.x_m, p.y_m, p.yaw_rad, self._last_cmd, self.state.value))
R.Runtime._control = ctl
for fam, seed in CASES:
    trace.clear()
    case = make_case(fam, seed, Path(tempfile.mkdtemp()))
    res = run_sil(case.path, None)
    statics = [c for c in res.report.get("collisions", []) if c["kind"] == "static"]
    print(f"== {fam} {seed}: {res.summary}; time {res.report.get('time_to_goal_s')}")
    for c in statics:
        t = c["t_start_s"]
        print("  CONTACT", c["object"], "t", t, "pos", c["position_xy_m"], "pt", c["contact_point_xy_m"], "depth", c["max_penetration_m"], "v", c["rover_speed_m_s"])
        for e in res.events:
            if t - 5 <= e.get("t_s", 0) <= t + 0.5 and e.get("kind") in ("decision", "evasion", "event", "safety"):
                print("   ", round(e["t_s"], 2), e.get("kind"), (e.get("reason") or e.get("text") or e.get("message") or "")[:200])
        for tr in trace:
            if t - 3 <= tr[0] <= t + 0.3 and int(round(tr[0] * 10)) % 3 == 0:
                print("     pose", round(tr[0], 2), [round(v, 2) for v in tr[1:4]], [round(v, 2) for v in tr[4]], tr[5])
    sys.stdout.flush()
