"""Print one campaign run's outcome and its events between two times (vehicle s):

    .venv/bin/python docs/experiments/2026-12-25-evasions-the-gate-would-stop/events.py paper 58588 6 8
"""
import sys, tempfile
from pathlib import Path
sys.path.insert(0, '.')
from sim.campaign.families import make_case
from sim.campaign.sil import run_sil
fam, seed, t0, t1 = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
case = make_case(fam, seed, Path(tempfile.mkdtemp()))
res = run_sil(case.path, None)
print(res.summary, res.digest)
for k in ('contact_episodes', 'contacts'):
    if k in res.report: print(k, str(res.report[k])[:1500])
for e in res.events:
    if t0 <= e.get('t_s', 0) <= t1:
        print(round(e['t_s'], 2), e['kind'], e.get('reason', '')[:500], e.get('rule', ''))
