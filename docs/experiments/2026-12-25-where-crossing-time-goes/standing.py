"""standing.py FAMILY FIRST N OUT.json: per SIL run, the time the rover stood (measured speed
< 0.05 m/s, before the goal), split by what held it: the executive's decision (action, case, test,
hypothesis kind) or the safety gate.  A diagnostic: it wraps private methods, so it is not a bench script."""
import sys, tempfile, json, collections, re
from dataclasses import replace
from pathlib import Path
import iaco_onboard.runtime as rt
import iaco_onboard.collision.executive as ex
from sim.campaign.families import make_case
from sim.campaign.sil import run_sil
orig_eval = ex.evaluate_hypothesis
def tagged(sc, hyp, detour, siblings=()):
    d = orig_eval(sc, hyp, detour, siblings)
    return replace(d, reason=d.reason + f" <{hyp.kind}>")
ex.evaluate_hypothesis = tagged
cls = [c for c in vars(rt).values() if isinstance(c, type) and hasattr(c, "_apply_decision")][0]
orig = cls._apply_decision
acc = collections.Counter(); last = [None]
def patched(self, d, ahead):
    t = self.t_s
    if last[0] is not None and self.state is not rt.State.REACHED:
        dt = t - last[0]
        v = abs(self.measured_motion()[0])
        if v < 0.05:
            if self.safety_stop_reason:
                key = "gate: " + ("contact" if "radius" in self.safety_stop_reason else "ahead")
            elif d.action.value in ("wait", "stop") or (self.decision is not None and self.decision.holds_rover(t)):
                dd = self.decision if self.decision is not None else d
                kinds = re.findall(r"<(\w+)>", dd.reason)
                key = f"{dd.action.value} {dd.case} {dd.test} {kinds[0] if kinds else '-'}"
            else:
                key = "other (" + self.state.value + ")"
            acc[key] += dt
    last[0] = t
    return orig(self, d, ahead)
cls._apply_decision = patched
fam, first, n, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
rows = []
for s in range(first, first + n):
    acc.clear(); last[0] = None
    case = make_case(fam, s, Path(tempfile.mkdtemp()))
    res = run_sil(case.path, None)
    rows.append({"seed": s, "reached": res.report.get("reached_goal"), "t": res.report.get("time_to_goal_s"),
                 "stand": {k: round(v, 2) for k, v in acc.items()}})
    print(s, rows[-1]["t"], dict(acc.most_common(3)), flush=True)
json.dump(rows, open(out, "w"), indent=0)
