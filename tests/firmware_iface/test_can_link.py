"""CAN backend: AgileX encoding, E2E protection, record assembly, transports, fuzzing."""

from __future__ import annotations

import http.client
import math
import os
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import can
import cantools
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_iface import (CommandAck, CommandKind, CompanionHeartbeat, CompanionState, GoalRequest,
                            GoalResponse, GoalSource, LinkError, ObstacleScan, Pose, Role, Severity,
                            StatusText, VehicleCommand, VehicleLimits, VehicleMode, VehicleState, Velocity,
                            VelocitySetpoint, open_link)
from firmware_iface import can_codec as cc
from firmware_iface.can_hub import CanHub, check_loopback
from firmware_iface.can_link import CanLink

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).parent))
from pairs_can import PAIRS, SOCKETCAN_SKIP, VCAN  # noqa: E402


def _frames(msg, role="companion"):
    return cc.Encoder(role).encode(msg)


def _motion(sp):
    """The 0x111 frame of a setpoint (0x50D, its stamp, goes first)."""
    stamp, f = _frames(sp)
    assert stamp.arbitration_id == cc.ID_SETPOINT_STAMP
    return f


def _feed(dec, frames, now=0.0):
    return [dec.decode(f.arbitration_id, f.data, now) for f in frames]


def _scan(stamp=1000, n=72, r=2.0):
    return ObstacleScan(stamp, -math.pi, 2 * math.pi / n, tuple([r] * n), 0.1, 40.0)


# ------------------------------------------------------------------ AgileX encoding
def test_motion_command_matches_agilex_manual_example():
    f = _motion(VelocitySetpoint(0, 0.15, 0.0))
    assert f.arbitration_id == 0x111
    assert f.data == bytes.fromhex("0096000000000000")  # manual: 0.15 m/s -> 00 96


@pytest.mark.parametrize("speed, yaw, hexdata", [
    (-0.15, 0.0, "ff6a000000000000"),
    (0.0, 0.5, "000001f400000000"),
    (0.0, -0.5, "0000fe0c00000000"),
    (1.0, -1.0, "03e8fc1800000000"),
])
def test_motion_command_signed_big_endian(speed, yaw, hexdata):
    f = _motion(VelocitySetpoint(0, speed, yaw))
    assert f.data.hex() == hexdata


def test_motion_command_clamped_to_int16_after_limits():
    f = _motion(VelocitySetpoint(0, 100.0, -100.0))
    assert f.data[:4] == bytes.fromhex("7fff8000")
    url = f"can:virtual:{uuid.uuid4().hex}"
    with open_link(url, "companion", limits=VehicleLimits(1.0, 0.0, 1.5)) as c, open_link(url, "vehicle") as v:
        c.send(VelocitySetpoint(0, 5.0, 3.0))
        sp = v.recv(1.0)
        assert (sp.speed_m_s, sp.yaw_rate_rad_s) == (1.0, 1.5)
        assert c.health().tx_clamped == 1


def test_set_mode_maps_to_0x421_and_gates_motion():
    (g,) = _frames(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.GUIDED))
    (h,) = _frames(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.HOLD))
    assert (g.arbitration_id, g.data) == (0x421, bytes.fromhex("0100000000000000"))
    assert (h.arbitration_id, h.data) == (0x421, bytes(8))
    dec = cc.Decoder("vehicle", gate_motion=True)
    mv = _motion(VelocitySetpoint(0, 0.3, 0.0))
    assert dec.decode(0x111, mv.data, 0).outcome == "ignored"           # standby: base ignores motion
    assert dec.decode(0x421, g.data, 0).msg == VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.GUIDED)
    assert dec.decode(0x111, mv.data, 0).msg.speed_m_s == pytest.approx(0.3)
    assert dec.decode(0x421, h.data, 0).msg.mode is VehicleMode.STANDBY
    assert dec.decode(0x111, mv.data, 0).outcome == "ignored"


def test_setpoint_stamp_frame_precedes_motion_command():
    enc, dec = cc.Encoder("companion"), cc.Decoder("vehicle")
    dec.vehicle_clock_us = 42
    stamp_f, motion_f = enc.encode(VelocitySetpoint(123_456_789, 0.2, 0.0))
    assert dec.decode(stamp_f.arbitration_id, stamp_f.data, 0).outcome == "partial"
    assert dec.decode(0x111, motion_f.data, 0).msg.stamp_us == 123_456_789
    # a bare 0x111 (e.g. from other AgileX tooling) gets the vehicle clock, never a stale stamp
    assert dec.decode(0x111, motion_f.data, 0).msg.stamp_us == 42


def test_system_state_mapping():
    enc, dec = cc.Encoder("vehicle"), cc.Decoder("companion")
    for state in (VehicleState(VehicleMode.GUIDED, True), VehicleState(VehicleMode.STANDBY, False),
                  VehicleState(VehicleMode.GUIDED, True, failsafe=True)):
        (f,) = enc.encode(state)
        assert f.arbitration_id == 0x211
        assert dec.decode(0x211, f.data, 0).msg == state
    (f,) = enc.encode(VehicleState(VehicleMode.HOLD, True))
    assert dec.decode(0x211, f.data, 0).msg.mode is VehicleMode.STANDBY   # AgileX knows only standby/CAN
    # AgileX's own rolling counter: a repeated 0x211 is rejected
    assert dec.decode(0x211, f.data, 0).outcome == "rejected"


def test_velocity_body_frame_uses_last_pose_yaw():
    enc, dec = cc.Encoder("vehicle"), cc.Decoder("companion")
    _feed(dec, enc.encode(Pose(10, 0.0, 0.0, math.pi / 2)))
    (f,) = enc.encode(Velocity(10, 0.0, 0.5, 0.1))        # moving north while facing north
    body = cantools.database.load_file(str(cc.DBC_PATH)).decode_message(0x221, f.data)
    assert body["linear_velocity"] == pytest.approx(0.5) and body["lateral_velocity"] == pytest.approx(0.0)
    v = dec.decode(0x221, f.data, 0).msg
    assert (v.vx_m_s, v.vy_m_s, v.yaw_rate_rad_s) == pytest.approx((0.0, 0.5, 0.1), abs=1e-3)


# ------------------------------------------------------------------ DBC
def test_dbc_loads_and_every_frame_round_trips():
    db = cc.load_dbc()
    ids = {m.frame_id for m in db.messages}
    assert ids == set(cc.COMPANION_IDS | cc.VEHICLE_IDS)
    assert all(not m.is_extended_frame and m.length == 8 for m in db.messages)
    for m in db.messages:
        muxes = sorted({i for s in m.signals for i in (s.multiplexer_ids or [])}) or [None]
        for mux in muxes:
            values = {}
            for s in m.signals:
                if s.multiplexer_ids and mux not in s.multiplexer_ids:
                    continue
                values[s.name] = mux if s.is_multiplexer else (s.minimum if s.minimum is not None else 1 * s.scale)
            data = m.encode(values, strict=True)
            back = m.decode(data, decode_choices=False)
            for k, x in values.items():
                assert back[k] == pytest.approx(x, abs=abs(m.get_signal_by_name(k).scale)), (m.name, mux, k)
            assert cc.Decoder("vehicle" if m.frame_id in cc.COMPANION_IDS else "companion").decode(
                m.frame_id, data, 0.0).outcome != "bad" or m.frame_id in cc.E2E_IDS, m.name


def test_every_message_type_round_trips_through_the_codec():
    comp_msgs = [VelocitySetpoint(77, 0.5, -0.25), CompanionHeartbeat(2 ** 47, CompanionState.WAITING),
                 VehicleCommand(CommandKind.ARM), VehicleCommand(CommandKind.DISARM),
                 VehicleCommand(CommandKind.SET_MESSAGE_RATE, message="Pose", rate_hz=25.0),
                 GoalResponse(200, False, "invalid"), StatusText(5, Severity.WARNING, "ünïcode " * 30)]
    veh_msgs = [Pose(2 ** 55, -100.25, 8000.5, -3.0), _scan(123, 72), _scan(124, 12, math.inf),
                CommandAck(CommandKind.DISARM, False, "denied"), GoalRequest(9, -500.0, 500.0, GoalSource.CAN),
                StatusText(7, Severity.INFO, "")]
    for role, peer, msgs in (("companion", "vehicle", comp_msgs), ("vehicle", "companion", veh_msgs)):
        enc, dec = cc.Encoder(role), cc.Decoder(peer)
        for m in msgs:
            out = [d.msg for d in _feed(dec, enc.encode(m)) if d.msg is not None]
            assert len(out) == 1, m
            got = out[0]
            if isinstance(m, StatusText):
                assert got.text == m.text[:len(got.text)] and len(got.text.encode()) <= 255
            elif isinstance(m, ObstacleScan):
                assert got.stamp_us == m.stamp_us and len(got.ranges_m) == len(m.ranges_m)
                assert got.ranges_m == pytest.approx(m.ranges_m)
                assert got.increment_rad == pytest.approx(m.increment_rad, abs=1e-5)
            elif isinstance(m, Pose):
                assert (got.stamp_us, got.x_m, got.y_m) == (m.stamp_us, m.x_m, m.y_m)
                assert got.yaw_rad == pytest.approx(m.yaw_rad, abs=1e-4)
            else:
                assert got == m


# ------------------------------------------------------------------ E2E
def _hb_frames(n, start_stamp=0):
    enc = cc.Encoder("companion")
    return [enc.encode(CompanionHeartbeat(start_stamp + i, CompanionState.IDLE))[0] for i in range(n)]


def test_e2e_corrupt_crc_rejected():
    (f,) = _hb_frames(1)
    bad = bytes([f.data[0] ^ 0x01]) + f.data[1:]
    assert cc.Decoder("vehicle").decode(f.arbitration_id, bad, 0).outcome == "rejected"
    flipped = f.data[:5] + bytes([f.data[5] ^ 0x80]) + f.data[6:]      # payload bit flip
    assert cc.Decoder("vehicle").decode(f.arbitration_id, flipped, 0).outcome == "rejected"


def test_e2e_frame_replayed_under_another_id_fails_crc():
    enc = cc.Encoder("companion")
    (f,) = enc.encode(GoalResponse(1, True))
    # same layout class, other id: DataID differs, so the CRC does not match
    assert cc.Decoder("vehicle").decode(cc.ID_HEARTBEAT, f.data, 0).outcome in ("rejected", "bad")


def test_e2e_repeated_and_stale_counters_rejected_gap_counted():
    fr = _hb_frames(6)
    dec = cc.Decoder("vehicle")
    assert dec.decode(fr[0].arbitration_id, fr[0].data, 0).outcome == "ok"
    assert dec.decode(fr[0].arbitration_id, fr[0].data, 0).outcome == "rejected"      # repeat
    d = dec.decode(fr[3].arbitration_id, fr[3].data, 0)                                  # skipped 1, 2
    assert d.outcome == "ok" and d.dropped == 2
    assert dec.decode(fr[2].arbitration_id, fr[2].data, 0).outcome == "rejected"      # stale


def test_e2e_counter_wrap_accepted():
    dec = cc.Decoder("vehicle")
    outs = [dec.decode(f.arbitration_id, f.data, 0) for f in _hb_frames(40)]
    assert all(d.outcome == "ok" and d.dropped == 0 for d in outs)
    assert [d.msg.stamp_us for d in outs] == list(range(40))


def test_e2e_resync_after_silence():
    fr = _hb_frames(10)
    dec = cc.Decoder("vehicle", resync_s=0.5)
    dec.decode(fr[9].arbitration_id, fr[9].data, 0.0)
    assert dec.decode(fr[5].arbitration_id, fr[5].data, 0.1).outcome == "rejected"    # stale
    assert dec.decode(fr[5].arbitration_id, fr[5].data, 2.0).outcome == "ok"          # peer restarted


# ------------------------------------------------------------------ records
def test_scan_assembled_only_when_complete_partial_dropped():
    enc, dec = cc.Encoder("vehicle"), cc.Decoder("companion")
    frames = enc.encode(_scan(1))
    assert len(frames) == 27 and {f.arbitration_id for f in frames} == {0x502}
    outs = _feed(dec, frames[:10] + frames[11:])          # part 10 lost
    assert all(d.msg is None for d in outs)
    assert dec.partial_records_dropped == 1
    assert sum(d.dropped for d in outs) == 2              # 1 frame gap + 1 broken record
    good = _feed(dec, enc.encode(_scan(2)))
    assert [d.msg.stamp_us for d in good if d.msg] == [2]
    # a new record starting before the previous one finished drops the old one
    f3, f4 = enc.encode(_scan(3)), enc.encode(_scan(4))
    outs = _feed(dec, f3[:5] + f4)
    assert [d.msg.stamp_us for d in outs if d.msg] == [4] and dec.partial_records_dropped == 2


def test_pose_parts_must_share_seq():
    enc, dec = cc.Encoder("vehicle"), cc.Decoder("companion")
    a, b = enc.encode(Pose(1, 1, 1, 0)), enc.encode(Pose(2, 2, 2, 0))
    outs = _feed(dec, [a[0], a[1], b[2]])                 # mixed records: counter gap + wrong seq
    assert all(d.msg is None for d in outs)


# ------------------------------------------------------------------ link level
def _virtual_pair(**opts):
    return PAIRS["can-virtual"](None, **opts)


def test_link_counts_bad_input_and_never_makes_a_setpoint():
    with _virtual_pair() as (comp, veh):
        raw = can.Bus(interface="virtual", channel=comp.url.split(":", 2)[2], ignore_config=True)
        try:
            for m in [can.Message(arbitration_id=0x7FF, data=b"\x01" * 8, is_extended_id=False),   # unknown
                      can.Message(arbitration_id=0x111, data=b"\x00\x96", is_extended_id=False),    # DLC 2
                      can.Message(arbitration_id=0x111, data=bytes(8), is_extended_id=True),        # 29-bit
                      can.Message(arbitration_id=0x509, data=bytes(8), is_extended_id=False)]:      # bad CRC
                raw.send(m)
            got = [veh.recv(0.2) for _ in range(4)]
        finally:
            raw.shutdown()
        assert got == [None] * 4
        h = veh.health()
        assert (h.bad_frames, h.rejected) == (3, 1)


def test_link_refuses_what_the_wire_cannot_carry():
    with _virtual_pair() as (comp, veh):
        assert veh.send(Pose(0, 10_000.0, 0.0, 0.0)) is False
        assert veh.send(GoalRequest(1000, 0.0, 0.0, GoalSource.CAN)) is False
        assert comp.send(Pose(0, 0, 0, 0)) is False                     # wrong role
        assert veh.health().tx_refused == 2 and comp.health().tx_refused == 1


def test_vehicle_feedback_scheduler_runs_on_vehicle_clock():
    with _virtual_pair() as (comp, veh):
        for i in range(20):                       # 5 ms of vehicle time apart, sent at once
            assert veh.send(Pose(i * 5_000, float(i), 0.0, 0.0))
        got = []
        while (m := comp.recv(0.2)) is not None:
            got.append(m.stamp_us)
        # 50 Hz slots on the vehicle clock; a frame may lead its slot by a quarter period
        assert got == [0, 15_000, 35_000, 55_000, 75_000, 95_000]
        veh.send(VehicleState(VehicleMode.STANDBY, True, 100_000))
        veh.send(VehicleState(VehicleMode.STANDBY, True, 110_000))  # same content inside 200 ms: held
        veh.send(VehicleState(VehicleMode.GUIDED, True, 120_000))   # changed: sent at once
        assert [comp.recv(0.2).mode for _ in range(2)] == [VehicleMode.STANDBY, VehicleMode.GUIDED]
        assert comp.recv(0.1) is None


def test_feedback_schedule_can_be_turned_off_in_the_url():
    name = uuid.uuid4().hex
    with open_link(f"can:virtual:{name}", "companion") as c, \
            open_link(f"can:virtual:{name}?schedule=off", "vehicle") as v:
        for i in range(5):
            v.send(Pose(i, 0.0, 0.0, 0.0))
        assert [c.recv(0.5).stamp_us for _ in range(5)] == list(range(5))


def test_bad_link_strings():
    for url in ("can:", "can:virtual:", "can:bogus:x", "can:remote:10.1.2.3:5000", "can:remote:example.com:1",
                "can:remote:127.0.0.1:notaport", "can:udp:10.1.2.3:5000", "can:udp:0.0.0.0:5000",
                "can:udp:127.0.0.1:65535", "can:udp:127.0.0.1:x"):
        with pytest.raises(LinkError):
            open_link(url, "companion")


def test_udp_pair_ends_bind_their_own_ports_and_a_taken_port_is_a_link_error():
    """can:udp:H:P — the companion end binds P and sends to P + 1, the vehicle end the reverse
    (one frame per datagram, a node does not hear itself); a second companion on the same pair
    cannot bind: a LinkError naming the link, not a traceback."""
    import socket

    from firmware_iface.can_udp import FRAME, free_pair_port
    port = free_pair_port()
    url = f"can:udp:127.0.0.1:{port}"
    comp = open_link(url, "companion")
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as spy:
            spy.bind(("127.0.0.1", port + 1))            # stands where the vehicle end would
            spy.settimeout(2.0)
            comp.send(VelocitySetpoint(7, 0.5, 0.1))
            frames = {}
            spy.settimeout(0.3)
            try:
                while True:
                    raw = spy.recv(256)
                    _, fid, flags, dlc = FRAME.unpack_from(raw)
                    assert flags == 0 and dlc == len(raw) - FRAME.size <= 8, raw
                    frames[fid] = dlc
            except socket.timeout:
                pass
        assert frames.get(0x111) == 8, frames                  # the AgileX motion command, one datagram
        assert comp.recv(0.2) is None                          # its own frame is not echoed back
        with pytest.raises(LinkError, match=url):
            open_link(url, "companion")
    finally:
        comp.close()


# ------------------------------------------------------------------ hub / remote
def test_hub_refuses_non_loopback_hosts():
    for host in ("0.0.0.0", "10.0.0.1", "192.168.1.5", "::", "example.com", "2001:db8::1"):
        with pytest.raises(ValueError):
            CanHub(host, 0)
    assert check_loopback("127.0.0.2") == "127.0.0.2" and check_loopback("[::1]") == "::1"


def test_hub_does_not_serve_files():
    with CanHub() as hub:
        conn = http.client.HTTPConnection("127.0.0.1", hub.port, timeout=5)
        conn.request("GET", "/../../../../../../etc/passwd")
        assert conn.getresponse().status == 404


def test_remote_pair_round_trip_and_lost_hub_is_reported():
    hub = CanHub().start()
    try:
        comp, veh = open_link(hub.url, "companion", peer_timeout_s=0.5), open_link(hub.url, "vehicle")
        time.sleep(0.05)
        comp.send(VelocitySetpoint(0, 0.2, 0.0))
        assert veh.recv(2.0).speed_m_s == pytest.approx(0.2)
        veh.send(Pose(1, 1.0, 2.0, 0.0))
        assert comp.recv(2.0).x_m == 1.0
    finally:
        hub.close()
    t = time.monotonic()
    assert comp.recv(0.3) is None                      # hub gone: silence, not a hang or a crash
    assert time.monotonic() - t < 1.5
    time.sleep(0.5)
    assert comp.health().peer_alive is False
    comp.send(VelocitySetpoint(0, 0.0, 0.0))          # must not raise
    comp.close()
    veh.close()


CHILD = textwrap.dedent("""
    import sys
    from firmware_iface import open_link, Pose, VelocitySetpoint
    link = open_link(sys.argv[1], "vehicle")
    print("ready", flush=True)
    n = 0
    while n < int(sys.argv[2]):
        m = link.recv(5.0)
        if m is None:
            sys.exit(3)
        if isinstance(m, VelocitySetpoint):
            n += 1
            link.send(Pose(n * 20_000, m.speed_m_s, m.yaw_rate_rad_s, 0.0))
    link.close()
""")


def test_cross_process_round_trip_over_remote():
    with CanHub() as hub:
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        child = subprocess.Popen([sys.executable, "-c", CHILD, hub.url, "20"], stdout=subprocess.PIPE,
                                 text=True, env=env, cwd=REPO)
        try:
            assert child.stdout.readline().strip() == "ready"
            with open_link(hub.url, "companion") as comp:
                time.sleep(0.05)
                for i in range(20):
                    comp.send(VelocitySetpoint(i, 0.01 * i, -0.01 * i))
                    p = comp.recv(3.0)
                    assert isinstance(p, Pose) and p.x_m == pytest.approx(0.01 * i) \
                        and p.y_m == pytest.approx(-0.01 * i)
            assert child.wait(10) == 0
        finally:
            if child.poll() is None:
                child.kill()


def test_hub_cli_entry_point_runs_and_stops():
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.Popen([sys.executable, "-m", "firmware_iface.can_hub", "--port", "0"], stdout=subprocess.PIPE,
                         text=True, env=env, cwd=REPO)
    try:
        line = p.stdout.readline()
        assert line.startswith("can_hub listening: can:remote:127.0.0.1:")
        url = line.split(": ", 1)[1].strip()
        with open_link(url, "companion") as c, open_link(url, "vehicle") as v:
            time.sleep(0.05)
            c.send(CompanionHeartbeat(1, CompanionState.IDLE))
            assert v.recv(2.0) == CompanionHeartbeat(1, CompanionState.IDLE)
    finally:
        p.terminate()
        assert p.wait(10) == 0
    bad = subprocess.run([sys.executable, "-m", "firmware_iface.can_hub", "--host", "0.0.0.0", "--port", "0"],
                         capture_output=True, text=True, env=env, cwd=REPO, timeout=30)
    assert bad.returncode == 2 and "loopback" in bad.stderr


@pytest.mark.skipif(not VCAN.exists(), reason=SOCKETCAN_SKIP)
def test_socketcan_vcan0_round_trip(tmp_path):
    with PAIRS["can-socketcan"](tmp_path) as (comp, veh):
        comp.send(VelocitySetpoint(0, 0.15, 0.0))
        assert veh.recv(1.0).speed_m_s == pytest.approx(0.15)


# ------------------------------------------------------------------ fuzz
_ALL_IDS = sorted(cc.COMPANION_IDS | cc.VEHICLE_IDS)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fid=st.one_of(st.integers(0, 0x7FF), st.sampled_from(_ALL_IDS)), data=st.binary(max_size=8),
       ext=st.booleans(), role=st.sampled_from(["companion", "vehicle"]))
def test_fuzz_random_frames_never_raise(fid, data, ext, role):
    d = cc.Decoder(role).decode(fid, data, 0.0, is_extended=ext)
    assert d.outcome in ("ok", "partial", "ignored", "bad", "rejected")
    if isinstance(d.msg, VelocitySetpoint):   # only a well-formed 0x111 can be a setpoint
        assert fid == 0x111 and len(data) == 8 and not ext and role == "vehicle"
        assert math.isfinite(d.msg.speed_m_s) and abs(d.msg.speed_m_s) <= 32.768


_VALID = [f for m in (CompanionHeartbeat(5, CompanionState.DRIVING), VehicleCommand(CommandKind.ARM),
                      GoalResponse(3, True), StatusText(1, Severity.INFO, "go")) for f in _frames(m)]


@settings(max_examples=400, deadline=None)
@given(idx=st.integers(0, len(_VALID) - 1), pos=st.integers(0, 7), xor=st.integers(1, 255),
       cut=st.integers(0, 8))
def test_fuzz_mutated_valid_frames_are_rejected(idx, pos, xor, cut):
    f = _VALID[idx]
    dec = cc.Decoder("vehicle")
    mutated = bytearray(f.data)
    mutated[pos] ^= xor
    d = dec.decode(f.arbitration_id, bytes(mutated), 0.0)
    assert d.outcome in ("rejected", "bad") and d.msg is None   # single-byte errors: CRC-8 catches all
    t = dec.decode(f.arbitration_id, f.data[:cut], 0.0)
    assert t.msg is None or cut == 8
    # a project frame never turns into a setpoint, whatever id it is replayed under
    d2 = dec.decode(0x111, bytes(mutated[:7]), 0.0)
    assert d2.msg is None


@settings(max_examples=60, deadline=None)
@given(frames=st.lists(st.tuples(st.sampled_from(_ALL_IDS + [0x7FF, 0x000]), st.binary(max_size=8)), max_size=30))
def test_fuzz_link_survives_garbage_stream(frames):
    name = f"fz-{uuid.uuid4().hex}"
    with CanLink(f"can:virtual:{name}", Role.COMPANION) as comp:
        raw = can.Bus(interface="virtual", channel=name, ignore_config=True)
        try:
            for fid, data in frames:
                raw.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            for _ in frames:
                comp.recv(0.01)
        finally:
            raw.shutdown()
        h = comp.health()
        assert h.open and h.rx_by_type.get("VelocitySetpoint", 0) == 0


def test_recv_without_waiting_returns_a_multi_frame_message_already_queued():
    """A pose is three frames: ``recv(0.0)`` reads on past its first parts and returns the
    pose that is waiting (it used to return None after one part frame, so a planner draining
    its queue with recv(0.0) stopped there)."""
    from firmware_iface import Pose, open_link
    name = f"can:virtual:q-{uuid.uuid4().hex[:8]}"
    companion, vehicle = open_link(name, "companion"), open_link(name, "vehicle")
    try:
        vehicle.send(Pose(20_000, 1.0, 2.0, 0.5))
        vehicle.send(Pose(40_000, 1.1, 2.0, 0.5))
        time.sleep(0.1)
        first, second = companion.recv(0.0), companion.recv(0.0)
        assert isinstance(first, Pose) and first.stamp_us == 20_000
        assert isinstance(second, Pose) and second.stamp_us == 40_000
        assert companion.recv(0.0) is None
    finally:
        companion.close()
        vehicle.close()
