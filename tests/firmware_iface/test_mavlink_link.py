"""MAVLink specifics, against a raw pymavlink peer on loopback (acting as ArduPilot or a GCS)."""

from __future__ import annotations

import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")  # before mavutil is imported: raw peers speak MAVLink 2

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav2

from firmware_iface import (CommandKind, CompanionHeartbeat, CompanionState, GoalRequest, GoalResponse,
                            GoalSource, ObstacleScan, Pose, StatusText, VehicleCommand, VehicleMode,
                            VehicleState, Velocity, VelocitySetpoint, open_link)
from firmware_iface.mavlink.mapping import TYPE_MASK_VEL_YAW_RATE
from firmware_iface.mavlink.signing import SafeMAVLink
from pairs import drain, free_port, recv_type
from sim.autopilot import open_vehicle_link

POS_ONLY_MASK = 0x0DF8  # x, y, z used; velocities, accelerations, yaw, yaw rate ignored


def raw(url, sysid, compid, key=None, timestamp=None):
    """A plain mavutil connection speaking MAVLink 2 (optionally signed)."""
    c = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid)
    c.mav = mav2.MAVLink(c, srcSystem=sysid, srcComponent=compid)
    c.mav.robust_parsing = True
    c.first_byte = False
    if key is not None:
        c.mav.signing.secret_key = key
        c.mav.signing.sign_outgoing = True
        c.mav.signing.timestamp = timestamp if timestamp is not None else int((time.time() - 1420070400) * 1e5)
    return c


def raw_recv(c, mtype, timeout=2.0, where=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = c.recv_match(type=mtype, blocking=True, timeout=0.05)
        if m is not None and (where is None or where(m)):
            return m
    return None


def raw_all(c, mtype, quiet=0.3):
    out = []
    while (m := c.recv_match(type=mtype, blocking=True, timeout=quiet)) is not None:
        out.append(m)
    return out


def rover_heartbeat(c, mode=15, armed=True):
    c.mav.heartbeat_send(mav2.MAV_TYPE_GROUND_ROVER, mav2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                         mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (128 if armed else 0), mode, 4)


@pytest.fixture
def companion_and_ardupilot():
    port = free_port()
    link = open_link(f"udp:127.0.0.1:{port}", "companion", peer_timeout_s=0.5)
    ap = raw(f"udpout:127.0.0.1:{port}", 1, 1)
    yield link, ap
    link.close()
    ap.close()


@pytest.fixture
def vehicle_and_peer():
    port = free_port()
    link = open_vehicle_link(f"udpin:127.0.0.1:{port}", peer_timeout_s=0.5)
    peer = raw(f"udpout:127.0.0.1:{port}", 1, 195)
    yield link, peer
    link.close()
    peer.close()


def test_setpoint_wire_format_and_rate_requests(companion_and_ardupilot):
    link, ap = companion_and_ardupilot
    rover_heartbeat(ap)
    st_ = recv_type(link, VehicleState)
    assert st_.mode is VehicleMode.GUIDED and st_.armed
    reqs = {}
    for _ in range(3):
        m = raw_recv(ap, "COMMAND_LONG", where=lambda m: m.command == mav2.MAV_CMD_SET_MESSAGE_INTERVAL)
        assert m is not None and (m.target_system, m.target_component) == (1, 1)
        reqs[int(m.param1)] = m.param2
        ap.mav.command_ack_send(m.command, 0, 0, 0, 1, 195)
    assert reqs == {32: 20000, 30: 20000, 1: 1000000}   # no 330: ArduPilot only takes OBSTACLE_DISTANCE in
    link.send(VelocitySetpoint(5_000_000, 0.7, 0.4))
    sp = raw_recv(ap, "SET_POSITION_TARGET_LOCAL_NED")
    assert sp.type_mask == TYPE_MASK_VEL_YAW_RATE == 0x05E7
    assert sp.coordinate_frame == mav2.MAV_FRAME_BODY_NED
    assert (sp.target_system, sp.target_component, sp.get_srcComponent()) == (1, 1, 195)
    assert sp.vx == pytest.approx(0.7) and sp.yaw_rate == pytest.approx(-0.4)  # FLU → FRD
    assert sp.time_boot_ms == 5000
    link.send(CompanionHeartbeat(0, CompanionState.DRIVING))
    hb = raw_recv(ap, "HEARTBEAT")
    assert (hb.type, hb.autopilot) == (mav2.MAV_TYPE_ONBOARD_CONTROLLER, mav2.MAV_AUTOPILOT_INVALID)
    # a vehicle restart (clock goes back) triggers new rate requests; one late datagram does not
    ap.mav.attitude_send(100_000, 0, 0, 0, 0, 0, 0)
    ap.mav.attitude_send(500, 0, 0, 0, 0, 0, 0)
    ap.mav.attitude_send(100_020, 0, 0, 0, 0, 0, 0)
    assert raw_recv(ap, "COMMAND_LONG", timeout=0.3, where=lambda m: m.command == 511) is None
    for ms in (500, 520, 540):
        ap.mav.attitude_send(ms, 0, 0, 0, 0, 0, 0)
    assert raw_recv(ap, "COMMAND_LONG", where=lambda m: m.command == 511) is not None


def test_a_vehicle_heard_after_a_silence_with_its_clock_behind_has_restarted(companion_and_ardupilot):
    """2 s behind and 4 s into its life (past the boot window, short of the jump): right after
    the newest stamps that is late datagrams; after a peer timeout of silence, stamps behind
    by any amount (here 0.4 s) are a restart (the telemetry rates are asked for again)."""
    link, ap = companion_and_ardupilot
    rover_heartbeat(ap)
    assert recv_type(link, VehicleState)
    for _ in range(3):
        m = raw_recv(ap, "COMMAND_LONG", where=lambda m: m.command == 511)
        assert m is not None
        ap.mav.command_ack_send(511, 0, 0, 0, 1, 195)
    for ms in range(5900, 6001, 20):
        ap.mav.attitude_send(ms, 0, 0, 0, 0, 0, 0)
    for ms in (4000, 4020, 4040):
        ap.mav.attitude_send(ms, 0, 0, 0, 0, 0, 0)
    assert raw_recv(ap, "COMMAND_LONG", timeout=0.3, where=lambda m: m.command == 511) is None
    ap.mav.attitude_send(6020, 0, 0, 0, 0, 0, 0)          # the old clock again: the run is broken
    time.sleep(0.8)                                       # > peer_timeout_s = 0.5
    for ms in (5600, 5620, 5640):                         # 0.4 s behind: after a silence, enough
        ap.mav.attitude_send(ms, 0, 0, 0, 0, 0, 0)
    assert raw_recv(ap, "COMMAND_LONG", where=lambda m: m.command == 511) is not None


def test_rate_requests_go_one_at_a_time_and_slow_streams_are_asked_again(companion_and_ardupilot):
    """A COMMAND_ACK names no stream, so one SET_MESSAGE_INTERVAL is outstanding at a time
    (an ack lost on a lossy link cannot be taken for another stream's); and a stream that
    arrives at less than half the asked rate (its request or ack lost, the vehicle restarted
    unnoticed) is asked for again after RATE_CHECK_S — only that one."""
    from firmware_iface.mavlink.companion import RATE_CHECK_S
    from firmware_iface.mavlink.mapping import STREAM_IDS
    link, ap = companion_and_ardupilot
    rover_heartbeat(ap)
    assert recv_type(link, VehicleState)
    first = raw_recv(ap, "COMMAND_LONG", where=lambda m: m.command == 511)
    assert first is not None
    assert raw_recv(ap, "COMMAND_LONG", timeout=0.3, where=lambda m: m.command == 511) is None, \
        "a second rate request before the first was acknowledged"
    asked = [int(first.param1)]
    ap.mav.command_ack_send(511, 0, 0, 0, 1, 195)
    for _ in range(2):
        rover_heartbeat(ap)         # no silence > peer_timeout_s (a vehicle back after one is asked afresh)
        m = raw_recv(ap, "COMMAND_LONG", where=lambda m: m.command == 511)
        asked.append(int(m.param1))
        ap.mav.command_ack_send(511, 0, 0, 0, 1, 195)
    rover_heartbeat(ap)
    assert sorted(asked) == sorted([32, 30, 1])
    # the vehicle now streams positions and scans as asked, but ATTITUDE at 1 Hz
    t0 = time.monotonic()
    again = []
    k = 0
    while time.monotonic() - t0 < RATE_CHECK_S + 1.5 and not again:
        k += 1
        ms = 1000 + 20 * k          # sent at about twice the asked rates: a loaded machine is slower
        ap.mav.local_position_ned_send(ms, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0)
        ap.mav.local_position_ned_send(ms + 10, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0)
        if k % 2 == 0:
            ap.mav.obstacle_distance_send(ms * 1000, 0, [500] * 72, 5, 10, 1000, 5.0, 0.0, mav2.MAV_FRAME_BODY_FRD)
        if k % 5 == 0:
            rover_heartbeat(ap)
        if k % 50 == 0:
            ap.mav.attitude_send(ms, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0)
        again = [int(m.param1) for m in iter(lambda: ap.recv_match(type="COMMAND_LONG", blocking=False), None)
                 if m.command == 511]
        time.sleep(0.02)
    assert again == [STREAM_IDS["ATTITUDE"]], f"re-requested {again} after {time.monotonic() - t0:.1f} s"
    assert "ATTITUDE" in link.health().last_error


def test_a_stream_the_vehicle_lacks_is_asked_for_again_only_a_few_times(companion_and_ardupilot):
    """A vehicle without, say, a proximity sensor never sends OBSTACLE_DISTANCE: the rate
    watchdog asks RATE_REASKS times in a row, then leaves it (and the log) alone."""
    from firmware_iface.mavlink.companion import RATE_CHECK_S, RATE_REASKS
    link, _ = companion_and_ardupilot
    with link._state_lock:
        link._rate_wanted["OBSTACLE_DISTANCE"] = 10.0   # asked for explicitly (not by default)
    asked = []
    now = time.monotonic()
    for k in range(RATE_REASKS + 3):
        with link._state_lock:
            link._rate_pending.clear()               # every request acknowledged
            link._vehicle_hb_at = now                # the vehicle is there
            link._rate_check_at = now
            link._stream_seen.update({32: 100, 30: 100, 330: 0})   # positions, headings: no scans
        link._tick_rates(now)
        with link._state_lock:
            asked.append(sorted(mid for mid, _, _ in link._rate_pending))
        now += RATE_CHECK_S
    assert asked == [[330]] * RATE_REASKS + [[]] * 3, asked


def test_gcs_heartbeat_is_not_a_vehicle(companion_and_ardupilot):
    link, ap = companion_and_ardupilot
    gcs = raw(ap.address if False else f"udpout:{link.url[4:]}", 255, 190)
    gcs.mav.heartbeat_send(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert recv_type(link, VehicleState, 0.3) is None
    gcs.close()


def test_ned_map_transform(companion_and_ardupilot):
    link, ap = companion_and_ardupilot
    rover_heartbeat(ap)
    assert recv_type(link, VehicleState)
    ap.mav.attitude_send(7000, 0.0, 0.0, 0.3, 0.0, 0.0, 0.2)
    ap.mav.local_position_ned_send(7000, 10.0, -4.0, 0.0, 1.0, 2.0, 0.0)
    pose, vel = recv_type(link, Pose), recv_type(link, Velocity)
    assert (pose.x_m, pose.y_m) == pytest.approx((-4.0, 10.0))  # x_map = east, y_map = north
    assert pose.yaw_rad == pytest.approx(math.pi / 2 - 0.3, abs=1e-6)
    assert pose.stamp_us == 7_000_000
    assert (vel.vx_m_s, vel.vy_m_s, vel.yaw_rate_rad_s) == pytest.approx((2.0, 1.0, -0.2), abs=1e-6)
    dist = [mav2.UINT16_MAX if False else 65535] * 72
    dist[0], dist[18], dist[1] = 100, 200, 1001  # forward 1 m, right (90° CW) 2 m, 5° CW: nothing
    ap.mav.obstacle_distance_send(7_000_000, 0, dist, 5, 10, 1000, 5.0, 0.0, mav2.MAV_FRAME_BODY_FRD)
    scan = recv_type(link, ObstacleScan)
    by_angle = {round(math.degrees(math.remainder(a, 2 * math.pi))): r
                for a, r in zip(scan.sector_angles_rad(), scan.ranges_m)}
    assert by_angle[0] == 1.0 and by_angle[-90] == 2.0 and math.isinf(by_angle[-5]) and math.isnan(by_angle[45])


def test_pose_heading_is_the_attitude_of_its_instant(companion_and_ardupilot):
    """LOCAL_POSITION_NED and ATTITUDE are separate datagrams: either can be lost, late or
    reordered.  A position takes the heading of the ATTITUDE nearest in time_boot_ms, advanced
    by its yaw rate over the difference — not simply the latest one to arrive — and no pose is
    made when no ATTITUDE is within ATTITUDE_MAX_SKEW_US of it."""
    from firmware_iface.mavlink.companion import ATTITUDE_MAX_SKEW_US
    link, ap = companion_and_ardupilot
    rover_heartbeat(ap)
    assert recv_type(link, VehicleState)
    ap.mav.attitude_send(7000, 0.0, 0.0, 0.3, 0.0, 0.0, 0.5)
    ap.mav.attitude_send(7100, 0.0, 0.0, 0.8, 0.0, 0.0, 0.5)      # arrives first, is newer
    ap.mav.local_position_ned_send(7020, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0)
    pose = recv_type(link, Pose)
    assert pose.stamp_us == 7_020_000
    assert pose.yaw_rad == pytest.approx(math.pi / 2 - (0.3 + 0.5 * 0.020), abs=1e-6)
    late_ms = 7100 + ATTITUDE_MAX_SKEW_US // 1000 + 50
    ap.mav.local_position_ned_send(late_ms, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0)   # its ATTITUDE was lost
    ap.mav.attitude_send(late_ms + 200, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    ap.mav.local_position_ned_send(late_ms + 200, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0)
    pose = recv_type(link, Pose)
    assert pose.stamp_us == (late_ms + 200) * 1000, "a pose was made without a heading of its instant"
    assert pose.yaw_rad == pytest.approx(math.pi / 2 - 1.0, abs=1e-6)


def test_vehicle_encodes_ned(vehicle_and_peer):
    link, peer = vehicle_and_peer
    peer.mav.heartbeat_send(mav2.MAV_TYPE_ONBOARD_CONTROLLER, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 4)
    assert recv_type(link, CompanionHeartbeat)
    link.send(Velocity(2_000_000, 0.5, -1.5, 0.25))
    link.send(Pose(2_000_000, 3.0, 7.0, 2.5))
    att, lpn = raw_recv(peer, "ATTITUDE"), raw_recv(peer, "LOCAL_POSITION_NED")
    assert (lpn.x, lpn.y, lpn.vx, lpn.vy) == pytest.approx((7.0, 3.0, -1.5, 0.5))
    assert att.yaw == pytest.approx(math.remainder(math.pi / 2 - 2.5, 2 * math.pi), abs=1e-6)
    assert att.yawspeed == pytest.approx(-0.25)
    link.send(VehicleState(VehicleMode.GUIDED, True, 2_000_000))
    hb = raw_recv(peer, "HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.custom_mode) == (mav2.MAV_TYPE_GROUND_ROVER, 3, 15) and hb.base_mode & 128


def test_a_pose_goes_out_in_one_datagram_with_the_attitude_of_its_instant():
    """ATTITUDE and LOCAL_POSITION_NED of one pose share a datagram (half the datagrams at
    50 Hz, and a lossy link loses or keeps the pair together); a plain MAVLink parser
    reads both frames out of it."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(2.0)
        link = open_vehicle_link(f"udpout:127.0.0.1:{sock.getsockname()[1]}")
        try:
            link.send(Velocity(3_000_000, 0.0, 0.0, 0.0))
            link.send(Pose(3_000_000, 1.0, 2.0, 0.5))
            datagrams = []
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                data = sock.recv(4096)
                parser = mav2.MAVLink(None)
                types = [m.get_type() for m in parser.parse_buffer(data) or []]
                datagrams.append(types)
                if "LOCAL_POSITION_NED" in types:
                    break
        finally:
            link.close()
    assert sorted(datagrams[-1]) == ["ATTITUDE", "LOCAL_POSITION_NED"], datagrams


def test_vehicle_scheduler_on_vehicle_clock(vehicle_and_peer):
    link, peer = vehicle_and_peer
    peer.mav.heartbeat_send(mav2.MAV_TYPE_ONBOARD_CONTROLLER, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 4)
    assert recv_type(link, CompanionHeartbeat)
    for i in range(300):  # 3 s of vehicle time in a few ms of wall time
        link.send(Pose(i * 10_000, 0.0, 0.0, 0.0))
    assert len(raw_all(peer, "LOCAL_POSITION_NED")) == 3  # default 1 Hz: t = 0, 1, 2 s
    peer.mav.command_long_send(1, 1, mav2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 32, 100_000, 0, 0, 0, 0, 0)
    ack = raw_recv(peer, "COMMAND_ACK")
    assert ack.command == 511 and ack.result == mav2.MAV_RESULT_ACCEPTED
    cmd = recv_type(link, VehicleCommand)
    assert cmd.kind is CommandKind.SET_MESSAGE_RATE and cmd.message == "LOCAL_POSITION_NED" and cmd.rate_hz == 10
    for i in range(300, 500):  # 2 s more at 10 Hz
        link.send(Pose(i * 10_000, 0.0, 0.0, 0.0))
    assert len(raw_all(peer, "LOCAL_POSITION_NED")) == 20
    assert link.stream_rates_hz()["LOCAL_POSITION_NED"] == 10


def test_setpoint_without_accel_ignore_bits_dropped(vehicle_and_peer):
    link, peer = vehicle_and_peer
    peer.mav.set_position_target_local_ned_send(1000, 1, 1, mav2.MAV_FRAME_BODY_NED, 0x0407,
                                                0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0.1)
    assert recv_type(link, VelocitySetpoint, 0.3) is None
    assert link.health().bad_frames == 1
    txt = raw_recv(peer, "STATUSTEXT")
    assert txt is not None and "accel" in txt.text
    peer.mav.set_position_target_local_ned_send(2000, 1, 1, mav2.MAV_FRAME_BODY_NED, 0x05E7,
                                                0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0.1)
    sp = recv_type(link, VelocitySetpoint)
    assert sp.speed_m_s == pytest.approx(1.0) and sp.yaw_rate_rad_s == pytest.approx(-0.1)
    # LOCAL_NED velocity → body, with the heading of the last pose sent (facing east)
    link.send(Pose(3_000_000, 0.0, 0.0, 0.0))
    peer.mav.set_position_target_local_ned_send(3000, 1, 1, mav2.MAV_FRAME_LOCAL_NED, 0x05E7,
                                                0, 0, 0, 0.0, 0.8, 0, 0, 0, 0, 0, 0)
    assert recv_type(link, VelocitySetpoint).speed_m_s == pytest.approx(0.8, abs=1e-6)


def test_seq_gaps_counted(vehicle_and_peer):
    link, peer = vehicle_and_peer
    for seq in (0, 1, 5, 6):
        peer.mav.seq = seq
        peer.mav.heartbeat_send(mav2.MAV_TYPE_ONBOARD_CONTROLLER, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 4)
    drain(link, 0.2)
    assert link.health().dropped == 3


def _upload(gcs, items, result=mav2.MAV_MISSION_ACCEPTED):
    gcs.mav.mission_count_send(1, 1, len(items), 0)
    for _ in items:
        req = raw_recv(gcs, "MISSION_REQUEST_INT", timeout=0.5)
        if req is None:
            break
        frame, x, y = items[req.seq]
        gcs.mav.mission_item_int_send(1, 1, req.seq, frame, mav2.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                      0, 0, 0, 0, x, y, 0.0, 0)
    ack = raw_recv(gcs, "MISSION_ACK")
    assert ack is not None and ack.type == result, ack


ORIGIN = (47.397742, 8.545594)


def test_ardupilot_refuses_local_mission_items_and_keeps_the_old_mission():
    """AP_Mission stores locations in global frames only: a LOCAL_NED waypoint fails the
    upload with MAV_MISSION_UNSUPPORTED_FRAME and the stored mission stays as it was."""
    port = free_port()
    vehicle = open_vehicle_link(f"udpin:127.0.0.1:{port}", peer_timeout_s=0.5)
    gcs = raw(f"udpout:127.0.0.1:{port}", 255, 190)
    try:
        gcs.mav.heartbeat_send(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        home = (mav2.MAV_FRAME_GLOBAL, 473_977_420, 85_455_940)
        _upload(gcs, [home, (mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 473_978_000, 85_456_000)])
        assert len(vehicle.mission()) == 2
        _upload(gcs, [home, (mav2.MAV_FRAME_LOCAL_NED, 100_000, 50_000)], result=mav2.MAV_MISSION_UNSUPPORTED_FRAME)
        assert len(vehicle.mission()) == 2 and vehicle.mission()[1].frame == mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    finally:
        gcs.close()
        vehicle.close()


def test_mission_upload_read_back_as_goal():
    from iaco_onboard.geo import LocalTangentPlane
    port = free_port()
    vehicle = open_vehicle_link(f"udpin:127.0.0.1:{port}", peer_timeout_s=0.5)
    companion = open_link(f"udpout:127.0.0.1:{port}", "companion", peer_timeout_s=0.5, origin_lat_lon_deg=ORIGIN)
    plane = LocalTangentPlane(*ORIGIN)
    gcs = raw(f"udpout:127.0.0.1:{port}", 255, 190)
    try:
        companion.send(CompanionHeartbeat(0, CompanionState.IDLE))
        assert recv_type(vehicle, CompanionHeartbeat)
        vehicle.send(VehicleState(VehicleMode.HOLD, False, 1))
        assert recv_type(companion, VehicleState)
        gcs.mav.heartbeat_send(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        home = (mav2.MAV_FRAME_GLOBAL, 473_977_420, 85_455_940)
        wp = [plane.to_geo(10.0, 5.0), plane.to_geo(-3.0, 20.0)]
        _upload(gcs, [home] + [(mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, round(la * 1e7), round(lo * 1e7))
                               for la, lo in wp])
        assert len(vehicle.mission()) == 3
        goal = recv_type(companion, GoalRequest, 3.0)
        assert goal is not None and goal.source is GoalSource.MISSION
        assert (goal.x_m, goal.y_m) == pytest.approx((-3.0, 20.0), abs=0.02)   # 1e-7 deg ~ 1 cm
        companion.send(GoalResponse(goal.request_id, True))
        # the verdict goes out as STATUSTEXT (an autopilot would route it on to the GCS)
        assert recv_type(vehicle, StatusText, where=lambda t: "accepted" in t.text) is not None
        # a mission whose only waypoint is global cannot become a goal without an origin
        companion.close()
        companion = open_link(f"udpout:127.0.0.1:{port}", "companion", peer_timeout_s=0.5)
        companion.send(CompanionHeartbeat(0, CompanionState.IDLE))
        time.sleep(0.2)                                             # the vehicle has heard the new peer
        vehicle.send(VehicleState(VehicleMode.MANUAL, False, 2))   # a change: sent at once
        assert recv_type(companion, VehicleState)
        _upload(gcs, [home, (mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 473_977_000, 85_455_000)])
        time.sleep(0.5)
        companion.send(VehicleCommand(CommandKind.READ_MISSION))
        ack = recv_type(companion, __import__("firmware_iface").CommandAck, 3.0,
                        where=lambda a: a.kind is CommandKind.READ_MISSION)
        assert ack is not None and not ack.accepted and "origin" in ack.reason
        assert "origin" in companion.health().last_error
        assert recv_type(companion, GoalRequest, 0.2) is None
    finally:
        gcs.close()
        companion.close()
        vehicle.close()


def test_reposition_goal_accepted_and_denied(companion_and_ardupilot):
    link, _ap = companion_and_ardupilot
    gcs = raw(f"udpout:{link.url[4:]}", 255, 190)
    try:
        gcs.mav.command_int_send(1, 195, mav2.MAV_FRAME_LOCAL_NED, mav2.MAV_CMD_DO_REPOSITION, 0, 0,
                                 -1, 0, 0, math.nan, 75_000, -20_000, 0.0)
        goal = recv_type(link, GoalRequest)
        assert goal.source is GoalSource.REPOSITION and (goal.x_m, goal.y_m) == pytest.approx((-2.0, 7.5))
        link.send(GoalResponse(goal.request_id, True))
        ack = raw_recv(gcs, "COMMAND_ACK")
        assert (ack.command, ack.result, ack.target_system, ack.target_component) == (192, 0, 255, 190)
        link.send(GoalResponse(goal.request_id + 0, False)) if False else None
        # global frame, no origin → UNSUPPORTED straight from the backend
        gcs.mav.command_int_send(1, 195, mav2.MAV_FRAME_GLOBAL_INT, mav2.MAV_CMD_DO_REPOSITION, 0, 0,
                                 -1, 0, 0, math.nan, 473_977_420, 85_455_940, 10.0)
        ack = raw_recv(gcs, "COMMAND_ACK")
        assert ack.result == mav2.MAV_RESULT_UNSUPPORTED
        bad = link.health().bad_frames
        # NaN position target → rejected, counted, no goal
        gcs.mav.set_position_target_local_ned_send(0, 1, 195, mav2.MAV_FRAME_LOCAL_NED, POS_ONLY_MASK,
                                                   math.nan, 1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        assert recv_type(link, GoalRequest, 0.3) is None and link.health().bad_frames == bad + 1
        gcs.mav.set_position_target_local_ned_send(0, 1, 195, mav2.MAV_FRAME_LOCAL_NED, POS_ONLY_MASK,
                                                   4.0, 1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        g = recv_type(link, GoalRequest)
        assert g.source is GoalSource.POSITION_TARGET and (g.x_m, g.y_m) == pytest.approx((1.0, 4.0))
        link.send(GoalResponse(g.request_id, False, "goal in an obstacle"))
        assert raw_recv(gcs, "STATUSTEXT", where=lambda t: "obstacle" in t.text) is not None
    finally:
        gcs.close()


# ----------------------------------------------------------------------------- signing
KEY = bytes(range(32))


def test_signing_rejects_unsigned_and_survives_forged_future_timestamp(tmp_path):
    keyfile = tmp_path / "mav.key"
    keyfile.write_text(KEY.hex())
    port = free_port()
    vehicle = open_vehicle_link(f"udpin:127.0.0.1:{port}", signing_key=str(keyfile))
    genuine = raw(f"udpout:127.0.0.1:{port}", 1, 195, key=KEY)
    spoof = raw(f"udpout:127.0.0.1:{port}", 1, 195)
    forger = raw(f"udpout:127.0.0.1:{port}", 1, 195, key=b"\x13" * 32, timestamp=2 ** 47)
    try:
        def sp(c, ms):
            c.mav.set_position_target_local_ned_send(ms, 1, 1, 8, 0x05E7, 0, 0, 0, 0.3, 0, 0, 0, 0, 0, 0, 0)
        sp(genuine, 1000)
        assert recv_type(vehicle, VelocitySetpoint).stamp_us == 1_000_000
        sp(spoof, 2000)  # unsigned spoof
        assert recv_type(vehicle, VelocitySetpoint, 0.3) is None
        assert vehicle.health().rejected == 1
        sp(forger, 3000)  # wrongly signed, timestamp far in the future, same stream id
        assert recv_type(vehicle, VelocitySetpoint, 0.3) is None
        assert vehicle.health().rejected == 2
        sp(genuine, 4000)  # the genuine stream is not locked out
        assert recv_type(vehicle, VelocitySetpoint).stamp_us == 4_000_000
    finally:
        for c in (genuine, spoof, forger):
            c.close()
        vehicle.close()


def test_signed_pair_round_trip():
    port = free_port()
    with open_link(f"udp:127.0.0.1:{port}", "companion", signing_key=KEY) as c, \
            open_vehicle_link(f"udpout:127.0.0.1:{port}", signing_key=KEY) as v:
        v.send(VehicleState(VehicleMode.GUIDED, True, 1))
        assert recv_type(c, VehicleState)
        c.send(VelocitySetpoint(1_000_000, 0.4, 0.1))
        assert recv_type(v, VelocitySetpoint).speed_m_s == pytest.approx(0.4)
        assert c.health().rejected == 0 and v.health().rejected == 0


def test_stock_pymavlink_lockout_is_guarded():
    """Documents why SafeMAVLink exists: stock 2.4.50 is locked out, ours is not."""
    def frames(key, ts):
        m = mav2.MAVLink(None, 1, 195)
        m.signing.secret_key, m.signing.sign_outgoing, m.signing.timestamp = key, True, ts
        return m.heartbeat_encode(18, 8, 0, 0, 4).pack(m)
    now = int((time.time() - 1420070400) * 1e5)
    good1, forged, good2 = frames(KEY, now), frames(b"\x13" * 32, 2 ** 47), frames(KEY, now + 10)

    def run(cls):
        rx = cls(None, 0, 0)
        rx.robust_parsing = True
        rx.signing.secret_key, rx.signing.timestamp = KEY, now
        return [rx.parse_char(f).get_type() for f in (good1, forged, good2)]
    assert run(SafeMAVLink) == ["HEARTBEAT", "BAD_DATA", "HEARTBEAT"]
    stock = run(mav2.MAVLink)
    if stock[2] == "HEARTBEAT":
        pytest.skip("this pymavlink no longer has the lock-out bug")
    assert stock == ["HEARTBEAT", "BAD_DATA", "BAD_DATA"]


# ----------------------------------------------------------------------------- fuzz
@pytest.fixture(scope="module")
def fuzz_vehicle():
    link = open_vehicle_link(f"udpin:127.0.0.1:{free_port()}")
    link.send(Pose(1, 0.0, 0.0, 0.0))  # so LOCAL_NED setpoints can be decoded too
    yield link
    link.close()


def _valid_setpoint_frame(seq=0, **kw):
    m = mav2.MAVLink(None, 1, 195)
    m.seq = seq
    f = dict(time_boot_ms=1000, target_system=1, target_component=1, coordinate_frame=8, type_mask=0x05E7,
             x=0.0, y=0.0, z=0.0, vx=0.5, vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw=0.0, yaw_rate=0.1)
    f.update(kw)
    return mav2.MAVLink_set_position_target_local_ned_message(**f).pack(m)


def _feed(link, data):
    link._handle_bytes(bytes(data), datagram=True)
    out = []
    while (m := link.recv(0)) is not None:
        out.append(m)
    return out


FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@FUZZ
@given(st.binary(max_size=600))
def test_fuzz_random_bytes(fuzz_vehicle, data):
    assert not any(isinstance(m, VelocitySetpoint) for m in _feed(fuzz_vehicle, data))


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 200), st.integers(1, 255)), min_size=1, max_size=4),
       st.binary(max_size=20))
def test_fuzz_mutated_setpoint_frames(fuzz_vehicle, flips, tail):
    original = _valid_setpoint_frame()
    frame = bytearray(original)
    for idx, x in flips:
        frame[idx % len(frame)] ^= x
    assume(bytes(frame) != original)
    out = _feed(fuzz_vehicle, bytes(frame) + tail)
    assert not any(isinstance(m, VelocitySetpoint) for m in out)


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=32)


@FUZZ
@given(vx=finite_or_not, vy=finite_or_not, yaw_rate=finite_or_not, mask=st.integers(0, 0xFFFF),
       frame=st.sampled_from([1, 7, 8, 9, 12, 0, 255]))
def test_fuzz_valid_crc_setpoints_are_sane(fuzz_vehicle, vx, vy, yaw_rate, mask, frame):
    out = _feed(fuzz_vehicle, _valid_setpoint_frame(vx=vx, vy=vy, yaw_rate=yaw_rate, type_mask=mask,
                                                    coordinate_frame=frame))
    for m in out:
        if isinstance(m, VelocitySetpoint):
            assert mask & 0x1C0 == 0x1C0
            assert math.isfinite(m.speed_m_s) and abs(m.speed_m_s) <= 50
            assert math.isfinite(m.yaw_rate_rad_s) and abs(m.yaw_rate_rad_s) <= 20


@FUZZ
@given(msgid=st.sampled_from(sorted(mav2.mavlink_map)), payload=st.binary(max_size=255), signed=st.booleans())
def test_fuzz_any_message_with_valid_crc(fuzz_vehicle, msgid, payload, signed):
    """Well-formed frames of every known id with random payloads: never raises."""
    import struct
    cls = mav2.mavlink_map[msgid]
    hdr = struct.pack("<BBBBBBBHB", 253, len(payload), 1 if signed else 0, 0, 0, 1, 195, msgid & 0xFFFF, msgid >> 16)
    crc = mav2.x25crc(hdr[1:] + payload)
    crc.accumulate(struct.pack("B", cls.crc_extra))
    frame = hdr + payload + struct.pack("<H", crc.crc) + (bytes(13) if signed else b"")
    for m in _feed(fuzz_vehicle, frame):
        assert not isinstance(m, Pose)  # a vehicle never surfaces vehicle-side types
    assert StatusText  # keep import used


# ----------------------------------------------------------------------------- ArduPilot as it is (issue 22)
def test_denied_rates_step_down_and_the_grant_is_reported(companion_and_ardupilot):
    """DENIED at 50 Hz -> asked again at 40, then 25 Hz (RATE_LADDER_HZ); what was asked and granted
    comes out as a TelemetryRate; a stream refused on every rung is granted 0."""
    from firmware_iface import TelemetryRate
    link, ap = companion_and_ardupilot
    rover_heartbeat(ap)
    asked = []
    for _ in range(14):
        m = raw_recv(ap, "COMMAND_LONG", timeout=1.0, where=lambda m: m.command == 511)
        if m is None:
            break
        mid, iv = int(m.param1), int(m.param2)
        asked.append((mid, iv))
        ok = mid == 1 or (mid == 32 and iv >= 40000) or (mid == 30 and iv >= 100000)
        ap.mav.command_ack_send(511, 0 if ok else mav2.MAV_RESULT_DENIED, 0, 0, 1, 195)
    assert asked == [(32, 20000), (32, 25000), (32, 40000), (30, 20000), (30, 25000), (30, 40000), (30, 100000),
                     (1, 1000000)], asked
    got = {}
    end = time.monotonic() + 2.0
    while time.monotonic() < end and len(got) < 3:
        r = recv_type(link, TelemetryRate, 0.5)
        if r is not None:
            got[r.message] = (r.requested_hz, r.granted_hz, r.result)
    assert got == {"LOCAL_POSITION_NED": (50.0, 25.0, "ACCEPTED"), "ATTITUDE": (50.0, 10.0, "ACCEPTED"),
                   "SYS_STATUS": (1.0, 1.0, "ACCEPTED")}, got
    assert link.granted_rates_hz() == {"LOCAL_POSITION_NED": 25.0, "ATTITUDE": 10.0, "SYS_STATUS": 1.0}


def test_autopilot_proximity_out_as_eight_distance_sensors_and_a_coarse_scan_in():
    """Vehicle role: the sim's lidar goes out from its own component as OBSTACLE_DISTANCE and
    from the autopilot as 8 DISTANCE_SENSOR sectors (GCS_MAVLINK::send_proximity); a companion
    with scan_source "distance-sensor" makes one coarse 8-sector scan of them and ignores the
    lidar component; the companion's forwarded OBSTACLE_DISTANCE reaches the vehicle model."""
    import math as _m
    port = free_port()
    vehicle = open_vehicle_link(f"udpin:127.0.0.1:{port}", peer_timeout_s=0.5,
                                telemetry_rates_hz={"DISTANCE_SENSOR": 10.0})
    companion = open_link(f"udpout:127.0.0.1:{port}", "companion", peer_timeout_s=0.5, scan_source="distance-sensor",
                          telemetry_rates_hz={})
    try:
        companion.send(CompanionHeartbeat(0, CompanionState.IDLE))
        assert recv_type(vehicle, CompanionHeartbeat)
        # nearest return 1.2 m at 40 deg left (CCW): clockwise -40 deg = sector 7 (315 deg cw), CCW sector j = 1
        ranges = [5.0] * 72
        ranges[(40 + 180) // 5] = 1.2                   # start -180 deg, 5 deg sectors
        vehicle.send(ObstacleScan(2_000_000, -_m.pi, _m.radians(5), tuple(ranges), 0.1, 8.0))
        scan = recv_type(companion, ObstacleScan, 2.0)
        assert scan is not None and scan.coarse and len(scan.ranges_m) == 8
        assert scan.increment_rad == pytest.approx(_m.pi / 4) and scan.angle_start_rad == 0.0
        assert scan.ranges_m[1] == pytest.approx(1.2) and all(r == pytest.approx(5.0) for i, r in
                                                               enumerate(scan.ranges_m) if i != 1)
        assert recv_type(companion, ObstacleScan, 0.3) is None          # the lidar component's: not this source
        fwd = open_link(f"udpout:127.0.0.1:{port}", "companion", peer_timeout_s=0.5, compid=196, telemetry_rates_hz={})
        try:
            fwd.send(CompanionHeartbeat(0, CompanionState.IDLE))
            fwd.send(ObstacleScan(2_100_000, -_m.pi, _m.radians(5), tuple(ranges), 0.1, 8.0))
            got = recv_type(vehicle, ObstacleScan, 2.0)
            assert got is not None and got.ranges_m[(40 + 180) // 5] == pytest.approx(1.2)
            assert vehicle.obstacle_distance_in == 1
        finally:
            fwd.close()
    finally:
        companion.close()
        vehicle.close()
