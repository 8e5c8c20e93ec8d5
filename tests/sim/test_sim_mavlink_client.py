"""A scripted raw pymavlink client (not the project's planner) drives ``iaco-sim`` over UDP
loopback: heartbeat seen, GUIDED set, armed, setpoints streamed, LOCAL_POSITION_NED moves,
SIGTERM ends it cleanly with the report written."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from simhelpers import REPO, SCENARIOS

mavutil = pytest.importorskip("pymavlink.mavutil")
pytest.importorskip("sim.autopilot.ardupilot")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_ack(conn, command, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if m is not None and m.command == command:
            return m
    raise AssertionError(f"no COMMAND_ACK for {command}")


@pytest.mark.needs_shared_maps
def test_scripted_pymavlink_client_drives_sim(tmp_path):
    port = free_udp_port()
    report = tmp_path / "report.json"
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp_path), XDG_DATA_HOME=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-m", "sim.cli", "--scenario", str(SCENARIOS / "static_g1.toml"),
                             "--link", f"udpout:127.0.0.1:{port}", "--speed", "max", "--duration-s", "120",
                             "--report", str(report), "--log-level", "WARNING"],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        hb = conn.wait_heartbeat(timeout=15)
        assert hb is not None, "no HEARTBEAT from the sim"
        assert hb.type == mavutil.mavlink.MAV_TYPE_GROUND_ROVER
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert conn.target_system == 1
        m = mavutil.mavlink
        conn.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15,
                                   0, 0, 0, 0, 0)
        assert wait_ack(conn, m.MAV_CMD_DO_SET_MODE).result == m.MAV_RESULT_ACCEPTED
        conn.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        assert wait_ack(conn, m.MAV_CMD_COMPONENT_ARM_DISARM).result == m.MAV_RESULT_ACCEPTED
        # stock Rover (SCHED_LOOP_RATE 50): 50 Hz is too fast (GCS_Common.cpp), 25 Hz is granted
        conn.mav.command_long_send(1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 32, 20000, 0, 0, 0, 0, 0)
        assert wait_ack(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL).result == m.MAV_RESULT_DENIED
        txt = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=2.0)
        assert txt is not None and txt.text.startswith("Requested rate for message ID 32 too fast"), txt  # 1st 50-char chunk
        conn.mav.command_long_send(1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 32, 40000, 0, 0, 0, 0, 0)
        assert wait_ack(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL).result == m.MAV_RESULT_ACCEPTED
        # OBSTACLE_DISTANCE has no ap_message: the autopilot only takes it in
        conn.mav.command_long_send(1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 330, 100000, 0, 0, 0, 0, 0)
        assert wait_ack(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL).result == m.MAV_RESULT_DENIED
        txt = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=2.0)
        assert txt is not None and txt.text == "No ap_message for mavlink id (330)", txt
        # GUIDED + armed shows in the heartbeat
        end = time.monotonic() + 5
        while time.monotonic() < end:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.custom_mode == 15 and hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED:
                break
        else:
            raise AssertionError("heartbeat never showed GUIDED + armed")
        first = last = None
        end = time.monotonic() + 20
        while time.monotonic() < end:
            pos = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
            if pos is not None:
                first = first or pos
                last = pos
                if last.y - first.y > 2.0:     # rover faces east (map +x = NED y)
                    break
            stamp_ms = last.time_boot_ms if last is not None else 0  # lockstep: echo the pose stamp
            conn.mav.set_position_target_local_ned_send(stamp_ms, 1, 1, m.MAV_FRAME_BODY_NED, 0x05E7,
                                                        0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0)
        assert first is not None and last is not None, "no LOCAL_POSITION_NED"
        assert last.y - first.y > 2.0, (first, last)
        assert abs(last.x - first.x) < 0.1          # straight east: north unchanged
        assert last.time_boot_ms > first.time_boot_ms
        assert last.vy > 0.5
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            out, err = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        conn.close()
    assert proc.returncode == 0, err
    rep = json.loads(report.read_text())
    assert rep["end_reason"] == "SIGTERM"
    assert rep["setpoints_accepted"] > 10 and rep["distance_m"] > 2.0
    assert rep["collisions"] == [] and rep["profile"] == "ardupilot"


def test_with_go_on_stdin_the_sim_sends_nothing_until_told(tmp_path):
    """``--go-on-stdin`` (what iaco-hil uses to start the sim while the planner is still
    starting): the sim sets up and opens its link, sends nothing, and steps once a line
    arrives on stdin."""
    port = free_udp_port()
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", port))
    rx.settimeout(0.2)
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp_path), XDG_DATA_HOME=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-m", "sim.cli", "--scenario", str(SCENARIOS / "paper_side.toml"),
                             "--link", f"udpout:127.0.0.1:{port}", "--speed", "max", "--duration-s", "2",
                             "--go-on-stdin"], cwd=REPO, env=env, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = []
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not any("scenario paper_side" in ln for ln in lines):
            lines.append(proc.stdout.readline())     # set up: it logs the scenario line
        assert any("scenario paper_side" in ln for ln in lines), lines
        quiet_until = time.monotonic() + 1.0
        while time.monotonic() < quiet_until:
            try:
                data = rx.recv(65535)
            except socket.timeout:
                continue
            raise AssertionError(f"the sim sent {len(data)} bytes before it was told to go")
        proc.stdin.write("go\n")
        proc.stdin.flush()
        rx.settimeout(5.0)
        assert rx.recv(65535), "nothing after go"
        assert proc.wait(timeout=30) == 0
    finally:
        rx.close()
        if proc.poll() is None:
            proc.kill()
        proc.wait()
