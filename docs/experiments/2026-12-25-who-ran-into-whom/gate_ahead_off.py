"""Diagnostic only ("what if the rover had gone on"): SIL runs with the safety gate's stop
distance forced below zero, so its moving-obstacle ("ahead") rule never fires; the contact
rule stays.  Never a configuration: the gate is not to be switched off.

    PYTHONPATH=. .venv/bin/python docs/experiments/2026-12-25-who-ran-into-whom/gate_ahead_off.py crossing:24141
"""
import sys, tempfile
import iaco_onboard.safety as sf
orig = sf.SafetyMonitor.stop_distance_m
sf.SafetyMonitor.stop_distance_m = lambda self, v: -1.0
from pathlib import Path
from sim.campaign.families import make_case
from sim.campaign.sil import run_sil, contacts_moving
for arg in sys.argv[1:]:
    fam, seed = arg.split(":")
    case = make_case(fam, int(seed), Path(tempfile.mkdtemp()))
    r = run_sil(case.path, None).report
    cs = r.get("collisions", [])
    print(f"{arg:14s} reached={r.get('reached_goal')} t={r.get('time_to_goal_s')} contacts={len(cs)} moving={contacts_moving(r)} "
          + " ".join(f"[{c['object']} {c['kind']} t={c['t_start_s']} v={c['rover_speed_m_s']} d={c['max_penetration_m']:.2f}]" for c in cs), flush=True)
