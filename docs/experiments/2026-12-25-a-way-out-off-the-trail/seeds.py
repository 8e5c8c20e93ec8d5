"""Run campaign seeds of one family in SIL and print outcome, contacts and digest per seed:

    .venv/bin/python docs/experiments/2026-12-25-a-way-out-off-the-trail/seeds.py paper 60495 58964
"""
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, '.')
from sim.campaign.families import make_case  # noqa: E402
from sim.campaign.sil import run_sil  # noqa: E402

fam = sys.argv[1]
for seed in map(int, sys.argv[2:]):
    case = make_case(fam, seed, Path(tempfile.mkdtemp()))
    res = run_sil(case.path, None)
    cs = res.report['collisions']
    print(seed, res.summary[:70], 'contacts', len(cs),
          [(c['kind'], c['t_start_s'], c['rover_speed_m_s']) for c in cs][:4], res.digest, flush=True)
