"""The in-process SIL loop: deterministic digests, one simulated clock, perturbations."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from sim.campaign.families import make_case
from sim.campaign.sil import WALL_FIELDS_EVENTS, WALL_FIELDS_REPORT, digest, run_sil
from sim.campaign.memwire import wire_pair
from sim.loop import Simulation
from sim.rover import RoverKinematics
from sim.scenario import load_scenario


def test_same_scenario_same_digest(tmp_path):
    case = make_case("paper", 1004, tmp_path)
    a = run_sil(case.path)
    b = run_sil(case.path)
    assert a.digest == b.digest
    assert a.report == {**b.report, **{k: a.report[k] for k in WALL_FIELDS_REPORT if k in a.report}}
    assert a.report["reached_goal"] and a.exit_code == 0 and a.report["end_reason"] == "goal"
    assert a.report["setpoints_accepted"] > 100
    assert a.events[-1]["kind"] == "summary"


def test_digest_sees_behaviour_not_wall_time(tmp_path):
    case = make_case("paper", 1004, tmp_path)
    r = run_sil(case.path, max_sim_s=3.0)
    rep = dict(r.report, wall_time_s=123.0, real_time_factor=9.9)
    ev = [dict(e, time_s=7.0) if e["kind"] == "plan" else e for e in r.events]
    assert digest(rep, ev) == r.digest
    moved = dict(r.report, final_pose={**r.report["final_pose"], "x_m": r.report["final_pose"]["x_m"] + 1e-4})
    assert digest(moved, r.events) != r.digest
    assert "time_s" in WALL_FIELDS_EVENTS and "cpu_s" in WALL_FIELDS_EVENTS


def test_a_run_with_a_detour_has_one_digest():
    """A Case 3 detour's planning time (wall clock) is in its event, not in the digest."""
    scen = Path(__file__).resolve().parents[3] / "configs" / "scenarios" / "paper_frontal.toml"
    a, b = run_sil(scen), run_sil(scen)
    detours = [e for e in a.events if e.get("kind") == "decision" and e.get("action") == "detour"]
    assert detours and all("detour_time_s" in e for e in detours)
    assert a.digest == b.digest
    assert "detour_time_s" in WALL_FIELDS_EVENTS


def test_another_seed_another_digest(tmp_path):
    a = run_sil(make_case("paper", 1004, tmp_path).path, max_sim_s=5.0)
    b = run_sil(make_case("paper", 1005, tmp_path).path, max_sim_s=5.0)
    assert a.digest != b.digest


def test_sim_time_is_the_runtime_clock(tmp_path):
    r = run_sil(make_case("paper", 1004, tmp_path).path, max_sim_s=4.0)
    assert r.report["end_reason"] == "duration" and r.report["sim_time_s"] == pytest.approx(4.0)
    # every event is stamped within the run's sim time
    assert all(0.0 <= e["t_s"] <= 4.0 + 1e-9 for e in r.events)
    assert r.wall_s > 0


def _lidar_world(tmp_path, lidar: str = ""):
    from tests.sim.simhelpers import open_map, write_scenario

    rows = open_map(12)
    rows[3] = "000011110000"
    return load_scenario(write_scenario(tmp_path, rows, f"start_cell = 80\nseed = 3\n{lidar}"))


def _scan(sc):
    vlink, _ = wire_pair()
    sim = Simulation(sc, vlink)
    try:
        return sim.lidar.cast(sim.rover.state.x_m, sim.rover.state.y_m, 0.0)
    finally:
        sim.close()


def test_lidar_perturbations_default_off_and_bite(tmp_path):
    base = _scan(_lidar_world(tmp_path))
    zero = _scan(_lidar_world(tmp_path, "[world.lidar]\ndropout_fraction = 0.0\nfalse_return_rate = 0.0\n"))
    assert np.array_equal(base, zero)
    drop = _scan(_lidar_world(tmp_path, "[world.lidar]\ndropout_fraction = 0.5\n"))
    assert np.isfinite(drop).sum() < 0.75 * np.isfinite(base).sum()
    ghost = _scan(_lidar_world(tmp_path, "[world.lidar]\nfalse_return_rate = 0.2\nrange_max_m = 3.0\n"))
    base3 = _scan(_lidar_world(tmp_path, "[world.lidar]\nrange_max_m = 3.0\n"))
    assert np.isfinite(ghost).sum() > np.isfinite(base3).sum() + 20


def test_actuator_lag_delays_the_command():
    kw = dict(max_speed_m_s=1.0, max_reverse_speed_m_s=0.5, max_accel_m_s2=100.0, max_yaw_rate_rad_s=1.5,
              max_yaw_accel_rad_s2=6.0)
    now, lagged = RoverKinematics(0, 0, 0, **kw), RoverKinematics(0, 0, 0, actuator_lag_s=0.1, **kw)
    for _ in range(10):
        now.step(0.01, 1.0, 0.0)
        lagged.step(0.01, 1.0, 0.0)
    assert now.state.speed_m_s == pytest.approx(1.0) and lagged.state.speed_m_s == 0.0
    lagged.step(0.01, 0.0, 0.0)
    assert lagged.state.speed_m_s == pytest.approx(1.0)       # the command of 10 steps ago


def test_pose_noise_reports_noisy_poses_keeps_truth(tmp_path):
    from firmware_iface.messages import Pose
    from tests.sim.simhelpers import open_map, write_scenario

    sc = load_scenario(write_scenario(tmp_path, open_map(10), "start_cell = 45\nseed = 2\n"
                                      "[world.rover]\npose_noise_std_m = 0.05\n", name="noisy"))
    vlink, clink = wire_pair()
    sim = Simulation(sc, vlink)
    try:
        for _ in range(20):
            sim.step()
        poses = [m for m in clink.drain() if isinstance(m, Pose)]
        xs = np.array([p.x_m for p in poses])
        assert sim.rover.state.x_m == pytest.approx(sc.start_xy_m[0])      # truth did not move
        assert 0.01 < xs.std() < 0.15
    finally:
        sim.close()


def test_vehicle_family_runs(tmp_path):
    r = run_sil(make_case("vehicle", 1004, tmp_path).path, max_sim_s=5.0)
    assert r.report["sim_time_s"] == pytest.approx(5.0)
    assert r.digest == run_sil(make_case("vehicle", 1004, tmp_path / "b").path, max_sim_s=5.0).digest
