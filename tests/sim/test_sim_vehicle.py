"""Vehicle behaviour (profiles, failsafe) and the closed loop over the in-process link."""

from __future__ import annotations

import math
import time

import pytest

from firmware_iface.messages import (CommandAck, CommandKind, Severity, StatusText, VehicleCommand, VehicleMode,
                                     VehicleState, VelocitySetpoint)
from sim.vehicle import VehicleModel
from simhelpers import open_map, write_scenario

WORLD = "start_cell = 211\nstart_yaw_rad = 0.0\nseed = 3\n[world.lidar]\nnoise_std_m = 0.0\n"


def sp(t_s, v=1.0, w=0.0):
    return VelocitySetpoint(int(round(t_s * 1e6)), v, w)


def test_ardupilot_needs_arm_and_guided():
    vm = VehicleModel("ardupilot", 0.5)
    assert vm.mode is VehicleMode.HOLD and not vm.armed
    vm.handle(sp(1.0), 1.0)
    assert vm.command(1.0) == (0.0, 0.0) and vm.counters.setpoints_rejected == 1
    vm.handle(VehicleCommand(CommandKind.ARM), 1.0)
    vm.handle(sp(1.1), 1.1)
    assert vm.command(1.1) == (0.0, 0.0)  # armed but HOLD
    vm.handle(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.GUIDED), 1.2)
    vm.handle(sp(1.3, 0.7, 0.1), 1.3)
    assert vm.command(1.3) == (0.7, 0.1)
    acks = [m for m in vm.outbox if isinstance(m, CommandAck)]
    assert [a.accepted for a in acks] == [True, True]
    vm.handle(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.AUTO), 1.4)
    vm.handle(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.STANDBY), 1.4)
    bad = [m for m in vm.outbox if isinstance(m, CommandAck)][-2:]
    assert not bad[0].accepted and "mission" in bad[0].reason
    assert not bad[1].accepted and vm.mode is VehicleMode.GUIDED
    assert any(isinstance(m, StatusText) and "ignored" in m.text for m in vm.outbox)


def test_agilex_rejects_stale_and_future_setpoints():
    vm = VehicleModel("agilex", 0.5)
    vm.handle(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.GUIDED), 0.0)
    vm.handle(sp(1.0), 2.0)            # computed from a pose 1 s old
    vm.handle(sp(9.0), 2.0)            # from another clock
    assert vm.counters.setpoints_accepted == 0 and vm.counters.setpoints_rejected == 2
    assert set(vm.counters.reject_reasons) == {"stale stamp (1.00 s old)", "stamp 7.00 s in the future"}
    vm.handle(VelocitySetpoint(0, 0.4, 0.0), 2.0)  # unstamped link: accepted
    assert vm.command(2.0) == (0.4, 0.0)


def test_ardupilot_reads_no_setpoint_stamp():
    """Stock Rover never reads time_boot_ms of SET_POSITION_TARGET_LOCAL_NED
    (Rover/GCS_MAVLink_Rover.cpp): a stale or future stamp acts like a fresh one."""
    vm = VehicleModel("ardupilot", 0.5)
    vm.handle(VehicleCommand(CommandKind.ARM), 0.0)
    vm.handle(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.GUIDED), 0.0)
    vm.handle(sp(1.0, 0.3), 2.0)
    assert vm.command(2.0) == (0.3, 0.0)
    vm.handle(sp(9.0, 0.6), 2.1)
    assert vm.command(2.1) == (0.6, 0.0)
    assert vm.counters.setpoints_accepted == 2 and vm.counters.setpoints_rejected == 0


def test_agilex_standby_until_guided():
    vm = VehicleModel("agilex", 0.5)
    assert vm.mode is VehicleMode.STANDBY and not vm.vehicle_state(0).accepts_setpoints
    vm.handle(sp(0.1), 0.1)
    assert vm.command(0.1) == (0.0, 0.0)
    vm.handle(VehicleCommand(CommandKind.ARM), 0.2)
    assert vm.outbox[-1].accepted and "no-op" in vm.outbox[-1].reason and not vm.armed
    vm.handle(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.GUIDED), 0.2)
    assert vm.armed and vm.vehicle_state(0).accepts_setpoints
    vm.handle(sp(0.3, 0.5), 0.3)
    assert vm.command(0.3) == (0.5, 0.0)
    vm.handle(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.HOLD), 0.4)
    assert not vm.outbox[-1].accepted


@pytest.mark.parametrize("profile,timeout_s", [("ardupilot", 3.0), ("agilex", 0.5)])
def test_failsafe_pure(profile, timeout_s):
    """ArduPilot's GUIDED timeout is its fixed 3 s (Rover/mode_guided.cpp) whatever the
    scenario says; the AgileX base keeps the scenario's 500 ms."""
    vm = VehicleModel(profile, 0.5)
    assert vm.timeout_s == timeout_s
    vm.handle(VehicleCommand(CommandKind.ARM), 0.0)
    vm.handle(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.GUIDED), 0.0)
    assert vm.command(5.0) == (0.0, 0.0) and not vm.failsafe  # nothing to time out yet
    vm.handle(sp(5.0), 5.0)
    assert vm.command(5.0 + timeout_s) == (1.0, 0.0) and not vm.failsafe
    assert vm.command(5.01 + timeout_s) == (0.0, 0.0) and vm.failsafe
    assert len(vm.failsafe_events) == 1 and vm.failsafe_events[0].end_s is None
    if profile == "ardupilot":
        assert vm.outbox[-1].text == "target not received last 3secs, stopping"
    t = 6.0 + timeout_s
    vm.handle(sp(t), t)
    assert not vm.failsafe and vm.failsafe_events[0].end_s == t and vm.command(t) == (1.0, 0.0)


def test_ardupilot_counts_obstacle_distance_from_the_companion():
    from firmware_iface import ObstacleScan
    vm = VehicleModel("ardupilot")
    for i in range(3):
        vm.handle(ObstacleScan(1000 * (i + 1), 0.0, math.radians(5), (2.0,) * 72, 0.1, 10.0), 0.1 * i)
    assert vm.counters.obstacle_distance_received == 3 and vm.counters.setpoints_received == 0


def test_drive_straight_and_turn_in_sim(tmp_path, driver_factory):
    d = driver_factory(write_scenario(tmp_path, open_map(20), WORLD))
    x0, y0 = d.sim.rover.state.x_m, d.sim.rover.state.y_m
    d.arm_guided()
    d.run(5.0, lambda t, p: (1.0, 0.0))
    st = d.sim.rover.state
    # 1 step of command latency (setpoint handled at the next step) + the 0.5 s ramp
    assert st.x_m - x0 == pytest.approx(4.745, abs=0.02)
    assert st.y_m == pytest.approx(y0, abs=1e-9)
    assert d.pose.x_m == pytest.approx(st.x_m)
    # turn: 0.5 m/s at 0.5 rad/s for a while -> yaw rate settles, circle of radius 1 m
    d.run(3.0, lambda t, p: (0.5, 0.5))
    assert d.sim.rover.state.yaw_rate_rad_s == pytest.approx(0.5)
    assert d.sim.rover.state.speed_m_s == pytest.approx(0.5)
    yaw0 = d.sim.rover.state.yaw_rad
    d.run(2.0, lambda t, p: (0.5, 0.5))
    assert math.remainder(d.sim.rover.state.yaw_rad - yaw0, 2 * math.pi) == pytest.approx(1.0, abs=1e-6)
    assert d.sim.truth.collisions == []


def test_failsafe_stop_and_resume_in_sim(tmp_path, driver_factory):
    d = driver_factory(write_scenario(tmp_path, open_map(20), WORLD))
    d.arm_guided()
    d.run(2.0, lambda t, p: (1.0, 0.0))
    t_last = d.sim.t_s
    timeout_s = d.sim.vehicle.timeout_s                 # ArduPilot's fixed 3 s here
    assert d.sim.vehicle.profile == "ardupilot" and timeout_s == 3.0
    assert d.sim.rover.state.speed_m_s == pytest.approx(1.0)
    d.run(timeout_s - 0.05)                             # silence shorter than the timeout
    assert d.sim.rover.state.speed_m_s == pytest.approx(1.0) and not d.sim.vehicle.failsafe
    d.run(0.1)
    assert d.sim.vehicle.failsafe
    ev = d.sim.vehicle.failsafe_events[0]
    assert ev.start_s - t_last == pytest.approx(timeout_s, abs=0.02)
    d.run(0.55)                                         # 1 m/s at 2 m/s^2: stopped within 0.5 s
    assert d.sim.rover.state.speed_m_s == 0.0
    texts = [m for m in d.of_type(StatusText) if m.severity is Severity.WARNING and "target not received" in m.text]
    assert len(texts) == 1
    assert any(s.failsafe for s in d.of_type(VehicleState))
    x_stop = d.sim.rover.state.x_m
    d.run(1.0, lambda t, p: (1.0, 0.0))                 # fresh setpoints: resume
    assert not d.sim.vehicle.failsafe and d.sim.vehicle.failsafe_events[0].end_s is not None
    assert d.sim.rover.state.x_m > x_stop + 0.5
    rep = d.sim.report("test")
    assert len(rep["failsafe_events"]) == 1 and rep["failsafe_events"][0]["reason"] == "setpoint_timeout"


def test_lockstep_guard(tmp_path, driver_factory):
    path = write_scenario(tmp_path, open_map(20), "start_cell = 211\nstart_yaw_rad = 0.0\nlockstep_grace_wall_s = 1.0\n")
    d = driver_factory(path, speed=math.inf)
    d.arm_guided()
    d.run(0.05, lambda t, p: (0.0, 0.0))
    d.sim.poll()
    assert d.sim.may_step()
    d.run(0.2)                        # sim runs on, no new setpoints (their stamps fall behind)
    assert not d.sim.may_step()       # leads the newest setpoint stamp by > 0.1 s
    assert d.sim.lockstep_grace_runs == 0
    # a setpoint stamped ahead of the sim clock answers an earlier run of the sim: no echo
    received = d.sim.vehicle.counters.setpoints_received
    d.clink.send(VelocitySetpoint(round((d.sim.t_s + 5.0) * 1e6), 0.0, 0.0))
    deadline = time.monotonic() + 0.5
    while d.sim.vehicle.counters.setpoints_received == received and time.monotonic() < deadline:
        d.sim.poll(0.01)
    assert d.sim.vehicle.counters.setpoints_received == received + 1
    assert not d.sim.may_step()
    time.sleep(1.05)
    assert d.sim.may_step()           # planner silent for the grace time: proceed alone
    assert d.sim.lockstep_grace_runs == 1 and d.sim.report("test")["lockstep_grace_runs"] == 1
    assert d.sim.pace_factor() == 1.0  # ... at real time, not as fast as it goes
    d.clink.send(VelocitySetpoint(d.sim.stamp_us, 0.0, 0.0))   # the planner's echo catches up
    d.sim.poll(0.1)
    assert d.sim.may_step() and d.sim.pace_factor() == math.inf
    # unstamped links pace at <= 10x
    d.clink.send(VelocitySetpoint(0, 0.0, 0.0))
    d.sim.poll()
    assert d.sim.may_step() and d.sim.pace_factor() == 10.0


def test_determinism_same_seed(tmp_path, driver_factory):
    rows = open_map(20)
    rows[8] = "1" * 20          # a wall 1.5 m to the left of the start
    path = write_scenario(tmp_path, rows, "start_cell = 205\nstart_yaw_rad = 0.0\nseed = 5\n"
                          "[world.lidar]\nnoise_std_m = 0.05\n")

    def run(seed):
        d = driver_factory(path, seed=seed)
        d.arm_guided()

        def steer(t, p):
            s = d.sim.last_scan
            if s is None:
                return (0.8, 0.0)
            r = [min(x, 8.0) for x in s.ranges_m]
            return (0.8, 0.5 * (r[18] - 1.5))   # hold 1.5 m off the wall (noise matters)
        d.run(6.0, steer)
        traj = [(round(m.x_m, 12), round(m.y_m, 12), round(m.yaw_rad, 12)) for m in d.of_type(type(d.pose))]
        return traj
    a, b, c = run(11), run(11), run(12)
    assert a == b
    assert len(a) == 600
    assert a != c
