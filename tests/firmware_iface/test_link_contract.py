"""The link contract, run against every registered pair (python-can back2back style).

Vehicle-side telemetry in these tests advances its stamp by >= 1 s per message, so a
backend that rate-limits on the vehicle clock (MAVLink: 1 Hz by default) passes it all.
"""

from __future__ import annotations

import json
import math
import time

import pytest

from firmware_iface import (CommandAck, CommandKind, CompanionHeartbeat, CompanionState, GoalRequest,
                            GoalResponse, GoalSource, LinkError, ObstacleScan, Pose, Severity, StatusText,
                            VehicleCommand, VehicleLimits, VehicleMode, VehicleState, Velocity,
                            VelocitySetpoint)
from pairs import PAIRS, URL_PAIRS, recv_type, spawn_peer

TOL = 1e-3  # m/s, rad/s, m: every backend carries at least 1 mm(/s) resolution


@pytest.fixture(params=sorted(PAIRS))
def pair_name(request):
    return request.param


@pytest.fixture
def pair(pair_name, tmp_path):
    with PAIRS[pair_name](tmp_path) as (companion, vehicle):
        yield companion, vehicle


def _stamp_ok(pair_name, sent_us, got_us):
    res = getattr(PAIRS[pair_name], "stamp_resolution_us", 1000)
    return res is None or abs(sent_us - got_us) < res


class TestLinkContract:
    def test_setpoint_round_trip(self, pair, pair_name):
        companion, vehicle = pair
        for i, (speed, yaw) in enumerate([(0.0, 0.0), (0.5, 0.25), (0.15, -1.2), (0.999, 1.0)]):
            stamp = 1_000_000 * (i + 1) + 12_345
            assert companion.send(VelocitySetpoint(stamp, speed, yaw))
            got = recv_type(vehicle, VelocitySetpoint)
            assert got is not None, f"setpoint {i} lost"
            assert got.speed_m_s == pytest.approx(speed, abs=TOL)
            assert got.yaw_rate_rad_s == pytest.approx(yaw, abs=TOL)
            assert _stamp_ok(pair_name, stamp, got.stamp_us), (stamp, got.stamp_us)

    def test_setpoints_clamped_to_limits(self, pair):
        companion, vehicle = pair
        companion.limits = VehicleLimits(max_speed_m_s=0.8, max_reverse_speed_m_s=0.1, max_yaw_rate_rad_s=0.5)
        companion.send(VelocitySetpoint(1_000_000, 5.0, -3.0))
        got = recv_type(vehicle, VelocitySetpoint)
        assert got.speed_m_s == pytest.approx(0.8, abs=TOL) and got.yaw_rate_rad_s == pytest.approx(-0.5, abs=TOL)
        companion.send(VelocitySetpoint(2_000_000, -2.0, 0.1))
        got = recv_type(vehicle, VelocitySetpoint)
        assert got.speed_m_s == pytest.approx(-0.1, abs=TOL)
        assert companion.health().tx_clamped == 2

    def test_companion_messages_reach_vehicle(self, pair):
        companion, vehicle = pair
        companion.send(CompanionHeartbeat(5_000_000, CompanionState.DRIVING))
        hb = recv_type(vehicle, CompanionHeartbeat)
        assert hb is not None and hb.state is CompanionState.DRIVING
        companion.send(StatusText(5_000_000, Severity.WARNING, "case 2: waiting for obstacle"))
        st = recv_type(vehicle, StatusText)
        assert st is not None and st.text == "case 2: waiting for obstacle" and st.severity is Severity.WARNING
        companion.send(VehicleCommand(CommandKind.ARM))
        assert recv_type(vehicle, VehicleCommand, where=lambda c: c.kind is CommandKind.ARM) is not None
        companion.send(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.GUIDED))
        cmd = recv_type(vehicle, VehicleCommand, where=lambda c: c.kind is CommandKind.SET_MODE)
        assert cmd is not None and cmd.mode is VehicleMode.GUIDED

    def test_vehicle_messages_reach_companion(self, pair):
        companion, vehicle = pair
        vehicle.send(VehicleState(VehicleMode.GUIDED, True, stamp_us=3_000_000))
        vs = recv_type(companion, VehicleState, where=lambda s: s.mode is VehicleMode.GUIDED)
        assert vs is not None and vs.armed and vs.accepts_setpoints
        vehicle.send(Velocity(4_000_000, 0.4, -0.2, 0.3))
        vehicle.send(Pose(4_000_000, 12.5, -3.25, 2.0))
        pose = recv_type(companion, Pose)
        vel = recv_type(companion, Velocity)
        assert pose is not None and vel is not None
        assert (pose.x_m, pose.y_m) == pytest.approx((12.5, -3.25), abs=TOL)
        assert math.remainder(pose.yaw_rad - 2.0, 2 * math.pi) == pytest.approx(0.0, abs=TOL)
        assert (vel.vx_m_s, vel.vy_m_s, vel.yaw_rate_rad_s) == pytest.approx((0.4, -0.2, 0.3), abs=TOL)
        ranges = tuple([math.inf] * 10 + [1.5 + 0.01 * i for i in range(60)] + [math.nan, 0.5])
        vehicle.send(ObstacleScan(5_000_000, -math.pi, math.radians(5), ranges, 0.1, 10.0))
        scan = recv_type(companion, ObstacleScan)
        assert scan is not None and len(scan.ranges_m) == 72
        assert scan.increment_rad == pytest.approx(math.radians(5), abs=1e-6)
        assert math.remainder(scan.angle_start_rad + math.pi, 2 * math.pi) == pytest.approx(0.0, abs=1e-4)
        for want, got in zip(ranges, scan.ranges_m):
            if math.isnan(want):
                assert math.isnan(got)
            elif math.isinf(want):
                assert math.isinf(got)
            else:
                assert got == pytest.approx(want, abs=0.01)
        vehicle.send(StatusText(6_000_000, Severity.NOTICE, "x" * 120))  # longer than one MAVLink chunk
        st = recv_type(companion, StatusText)
        assert st is not None and st.text == "x" * 120

    def test_command_ack_returns(self, pair):
        companion, vehicle = pair
        companion.send(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.GUIDED))
        assert recv_type(vehicle, VehicleCommand, where=lambda c: c.kind is CommandKind.SET_MODE)
        vehicle.send(CommandAck(CommandKind.SET_MODE, False, "not armable"))
        ack = recv_type(companion, CommandAck)
        assert ack is not None and ack.kind is CommandKind.SET_MODE and not ack.accepted

    def test_goal_request_and_response(self, pair):
        companion, vehicle = pair
        vehicle.send(GoalRequest(7, 4.5, -2.0, GoalSource.REPOSITION))
        goal = recv_type(companion, GoalRequest)
        assert goal is not None and (goal.x_m, goal.y_m) == pytest.approx((4.5, -2.0), abs=TOL)
        companion.send(GoalResponse(goal.request_id, True))
        resp = recv_type(vehicle, GoalResponse)
        assert resp is not None and resp.accepted and resp.request_id == 7

    def test_recv_timeout_never_hangs(self, pair):
        companion, vehicle = pair
        for link in (companion, vehicle):
            while link.recv(0.05) is not None:  # whatever periodic chatter there is
                pass
            t0 = time.monotonic()
            link.recv(0.0)
            assert time.monotonic() - t0 < 0.05
        t0 = time.monotonic()
        assert recv_type(vehicle, Pose, timeout_s=0.3) is None  # a vehicle never receives a Pose
        assert 0.25 <= time.monotonic() - t0 < 0.8

    def test_health_counts_and_peer_loss(self, pair):
        companion, vehicle = pair
        h0c, h0v = companion.health(), vehicle.health()
        for i in range(5):
            companion.send(VelocitySetpoint(1_000_000 * (i + 1), 0.1, 0.0))
        for _ in range(5):
            assert recv_type(vehicle, VelocitySetpoint) is not None
        h1c, h1v = companion.health(), vehicle.health()
        assert h1c.tx_total - h0c.tx_total == 5 and h1c.tx_by_type.get("VelocitySetpoint", 0) >= 5
        assert h1v.rx_by_type.get("VelocitySetpoint", 0) - h0v.rx_by_type.get("VelocitySetpoint", 0) == 5
        assert h1v.peer_alive and h1v.since_heard_s < 1.0
        vehicle.send(VehicleState(VehicleMode.HOLD, False, stamp_us=9_000_000))
        assert recv_type(companion, VehicleState) is not None and companion.health().peer_alive
        vehicle.close()
        time.sleep(companion.peer_timeout_s + 0.4)
        h = companion.health()
        assert not h.peer_alive and h.since_heard_s > companion.peer_timeout_s
        assert companion.recv(0.1) is None or True  # still usable, no hang

    def test_wrong_role_refused(self, pair):
        companion, vehicle = pair
        assert companion.send(Pose(1, 0.0, 0.0, 0.0)) is False
        assert vehicle.send(VelocitySetpoint(1, 0.5, 0.0)) is False
        assert companion.health().tx_refused == 1 and vehicle.health().tx_refused == 1
        assert recv_type(vehicle, VelocitySetpoint, 0.3) is None
        assert recv_type(companion, VelocitySetpoint, 0.1) is None

    def test_garbage_counted_not_fatal(self, pair):
        companion, vehicle = pair
        if not hasattr(vehicle, "write_raw"):
            pytest.skip("pair has no raw writer")
        bad0 = companion.health().bad_frames
        vehicle.write_raw(b"\x00\xff garbage \x01\x02\x03" * 8)
        vehicle.write_raw(bytes(range(256)))
        time.sleep(0.2)
        assert companion.recv(0.05) is None or True
        assert companion.health().bad_frames > bad0
        vehicle.send(VehicleState(VehicleMode.GUIDED, True, stamp_us=2_000_000))  # still working
        assert recv_type(companion, VehicleState, where=lambda s: s.mode is VehicleMode.GUIDED) is not None

    def test_closed_link_raises(self, pair):
        companion, vehicle = pair
        companion.close()
        companion.close()  # idempotent
        with pytest.raises(LinkError):
            companion.send(VelocitySetpoint(1, 0.0, 0.0))
        with pytest.raises(LinkError):
            companion.recv(0.1)
        assert not companion.health().open

    @pytest.mark.slow
    def test_cross_process_round_trip(self, pair_name):
        if pair_name not in URL_PAIRS:
            pytest.skip(f"{pair_name} has no cross-process form")
        c_url, v_url, opts = URL_PAIRS[pair_name]()
        from firmware_iface import open_link
        with open_link(c_url, "companion", peer_timeout_s=0.5, **opts) as companion, \
                spawn_peer(v_url, "--timeout", "8") as proc:
            assert recv_type(companion, VehicleState, 5.0) is not None, "peer never spoke"
            got = []
            for i in range(20):
                stamp = 2_000_000 + 20_000 * i  # 50 Hz on the vehicle clock
                companion.send(VelocitySetpoint(stamp, 0.01 * i, -0.02 * i))
                p = recv_type(companion, Pose, 1.0, where=lambda p, s=stamp: abs(p.stamp_us - s) < 1000)
                if p is not None:
                    got.append((i, p))
            assert len(got) >= 15, f"only {len(got)} of 20 echoes"  # the first may precede the rate set-up
            for i, p in got:
                assert p.x_m == pytest.approx(0.01 * i, abs=TOL) and p.y_m == pytest.approx(-0.02 * i, abs=TOL)
            companion.send(StatusText(0, Severity.DEBUG, "__peer_exit__"))
            proc.wait(timeout=5)
            stats = json.loads(proc.stdout.read().strip().splitlines()[-1])
            assert stats["setpoints"] >= 15 and stats["bad_frames"] == 0
