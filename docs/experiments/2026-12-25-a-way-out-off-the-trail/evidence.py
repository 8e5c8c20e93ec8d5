"""Print the policy's evidence (joint rollout, way back, verdicts) on every scan between two
times (vehicle s) of one campaign run:

    .venv/bin/python docs/experiments/2026-12-25-a-way-out-off-the-trail/evidence.py paper 60495 17 19
"""
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, '.')
import iaco_onboard.collision.executive as ex  # noqa: E402
from sim.campaign.families import make_case  # noqa: E402
from sim.campaign.sil import run_sil  # noqa: E402

fam, seed, t0, t1 = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
choose = ex.choose


def spy(ev):
    d = choose(ev)
    t = ev.verdicts[0].stamp_s if ev.verdicts else 0.0
    if t0 <= t <= t1:
        print(f"{t:.2f} chosen {d.action.value} ({d.test}): {d.reason[:200]}")
        if ev.joint is not None:
            print(f"   joint {ev.joint.action.value} ({ev.joint.test}): {ev.joint.reason[:220]}")
        print(f"   way back: {None if ev.way_back is None else ev.way_back.reason[:160]}; closing {sorted(ev.closing_ids)}")
        for v in ev.verdicts:
            print(f"   verdict {v.action.value} ({v.test}): {v.reason[:160]}")
    return d


ex.choose = spy
res = run_sil(make_case(fam, seed, Path(tempfile.mkdtemp())).path, None)
print(res.summary)
