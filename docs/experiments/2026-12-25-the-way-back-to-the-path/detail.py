"""Per pose over a time window of one run: the rover's position, yaw and clearance to the
static map, the follower's mode, command and lookahead target, what was sent, and the state;
then the run's contacts and the decisions in the window.

    .venv/bin/python docs/experiments/2026-12-25-the-way-back-to-the-path/detail.py loop 23685 20.6 22.0
"""
import sys, json, tempfile, math
from pathlib import Path
sys.path.insert(0, '.')
from sim.campaign.families import make_case
from sim.campaign.sil import run_sil
import iaco_onboard.runtime as R
import iaco_onboard.follower as F
fam, seed, t0, t1 = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
rows = []
orig = F.PathFollower.command
cur = {}
def cmd(self, x, y, yaw, path, progress_m=0.0, reverse=False):
    out = orig(self, x, y, yaw, path, progress_m, reverse)
    cur['c'] = (x, y, yaw, out, path)
    return out
F.PathFollower.command = cmd
octl = R.Runtime._control
def ctl(self, now):
    cur.clear()
    octl(self, now)
    if t0 <= self.t_s <= t1 and 'c' in cur:
        x, y, yaw, out, path = cur['c']
        clr = float(R.points_clearance_m(self.static_grid, [[x, y]], 2.0)[0])
        print(f"{self.t_s:6.2f} ({x:.2f},{y:.2f}) yaw {yaw:+.2f} clr {clr:.3f} {out.mode:12s} v {out.speed_m_s:+.2f} w {out.yaw_rate_rad_s:+.2f} tgt {out.target_xy and tuple(round(v,2) for v in out.target_xy)} sent {tuple(round(v,2) for v in self._last_cmd)} {self.state.value}")
        if 'p' not in cur and abs(self.t_s*10 - round(self.t_s*10)) < 0.011 and round(self.t_s*10) % 10 == 0:
            print("   path", [tuple(round(float(v),2) for v in q) for q in path[:6]])
R.Runtime._control = ctl
case = make_case(fam, seed, Path(tempfile.mkdtemp()))
res = run_sil(case.path, None)
for c in res.report.get("collisions", []):
    print("CONTACT", c["object"], c["t_start_s"], c["position_xy_m"], c["contact_point_xy_m"], c["max_penetration_m"])
for e in res.events:
    if t0 <= e.get("t_s", 0) <= t1 and e.get("kind") in ("decision", "evasion", "event"):
        print("   EV", round(e["t_s"], 2), (e.get("reason") or e.get("text") or "")[:220])
