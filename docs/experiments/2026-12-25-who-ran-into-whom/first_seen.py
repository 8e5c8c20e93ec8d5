"""Per moving contact (SIL re-run): the track nearest the obstacle as it began, how long before
it that track was first in the runtime's track list, how far from the rover it was then, and
the rover's speed then.  A diagnostic (it wraps a private Runtime method), not a bench script.

    PYTHONPATH=. .venv/bin/python docs/experiments/2026-12-25-who-ran-into-whom/first_seen.py crossing 24141 24317
"""
import sys, tempfile, math
from pathlib import Path
import iaco_onboard.runtime as rt
from sim.campaign.families import make_case
from sim.campaign.sil import run_sil
cls = [c for c in vars(rt).values() if isinstance(c, type) and hasattr(c, "_apply_decision")][0]
orig = cls._apply_decision
seen = {}; hist = []
def patched(self, d, ahead):
    for tr in self._tracks:
        if tr.id not in seen:
            seen[tr.id] = (self.t_s, math.hypot(tr.x_m - self.pose.x_m, tr.y_m - self.pose.y_m), self.measured_motion()[0])
    hist.append((self.t_s, [(tr.id, tr.x_m, tr.y_m) for tr in self._tracks], d.text[:90]))
    return orig(self, d, ahead)
cls._apply_decision = patched
fam = sys.argv[1]
for s in map(int, sys.argv[2:]):
    seen.clear(); hist.clear()
    case = make_case(fam, s, Path(tempfile.mkdtemp()))
    res = run_sil(case.path, None)
    for c in res.report.get("collisions", []):
        if c["kind"] != "moving": continue
        t0 = c["t_start_s"]; ox, oy = c["position_xy_m"]
        before = [h for h in hist if h[0] <= t0]
        line = f"{fam} {s} {c['object']} t={t0} v={c['rover_speed_m_s']} d={c['max_penetration_m']:.2f}"
        if before and before[-1][1]:
            tid, x, y = min(before[-1][1], key=lambda e: math.hypot(e[1]-ox, e[2]-oy))
            fs = seen[tid]
            line += f" | T{tid} first seen {t0-fs[0]:.2f}s before at {fs[1]:.2f}m (rover {fs[2]:.2f} m/s) | last decision: {before[-1][2]}"
        else:
            line += " | no track at contact"
        print(line, flush=True)
