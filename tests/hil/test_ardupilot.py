"""HIL against the sim's ArduPilot profile as stock ArduPilot Rover behaves (issue 22).

One test per point of the issue, each on the real programs over MAVLink UDP with a
recording relay between them (the relay also plays MAVProxy for a GCS: what a GCS sends is
injected toward the autopilot, what the autopilot sends is read off the tap):

1. the autopilot grants 40 Hz, not 50 (SCHED_LOOP_RATE 50): the planner steps down and
   drives without pose-stale pulses;
2. proximity: the autopilot refuses a rate for OBSTACLE_DISTANCE (it only takes it in), the
   planner forwards the scans it uses to it; with ``--scan-source distance-sensor`` it drives
   on the autopilot's 8 DISTANCE_SENSOR sectors;
3. a global mission uploaded by a GCS-style pymavlink client is driven end to end; a local
   one is refused by the autopilot, an off-map item by the planner; a map origin that
   disagrees with the vehicle's is bad input (exit 2);
4. the supervisor (see ``test_faults.py``) stops the rover long before ArduPilot's 3 s.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from iaco_onboard.geo import LocalTangentPlane
from iaco_onboard.scenario import load_mission
from sim.hil import _bin, free_port

sys.path.insert(0, str(Path(__file__).resolve().parent))
from relay import TO_PLANNER, TO_SIM, UdpRelay  # noqa: E402
from test_faults import (ENV, STATIC_G1, Procs, Tap, _why, assert_reached, engaged, positions,  # noqa: E402,F401
                         procs, setpoints, wait_exit, wait_for)

pytestmark = [pytest.mark.hil, pytest.mark.needs_shared_maps]

#: ArduPilot SITL's default location, the origin the sim's autopilot reports (sim.autopilot.ardupilot).
SITL_ORIGIN = (-35.363261, 149.165230)
GCS = (255, 190)


def _gcs_send(relay: UdpRelay, packer, *msgs) -> None:
    for m in msgs:
        relay.inject(TO_SIM, m.pack(packer))


def _telemetry(events: list[dict]) -> dict:
    return {e["stream"]: (e["asked_hz"], e["granted_hz"]) for e in events if e.get("kind") == "link" and "stream" in e}


def _start(procs: Procs, relay_kw: dict | None = None, planner_extra=(), sim_extra=(), scenario: Path = STATIC_G1):
    port = free_port()
    relay = UdpRelay(port, record=True, **(relay_kw or {}))
    relay.__enter__()
    planner = procs.planner(f"udp:127.0.0.1:{port}", scenario=scenario, extra=list(planner_extra))
    time.sleep(0.2)
    sim = procs.sim(f"udpout:127.0.0.1:{relay.port}", scenario=scenario, extra=list(sim_extra))
    return relay, planner, sim


def _drive_to_goal(procs: Procs, **start_kw):
    """Start both ends through a recording relay, let them run to the end and check the
    goal was reached; the taps of both directions for the test to read."""
    relay, planner, sim = _start(procs, **start_kw)
    try:
        to_sim, to_planner = Tap(relay, TO_SIM), Tap(relay, TO_PLANNER)
        wait_exit(planner, 120.0, sim)
        wait_exit(sim, 30.0, planner)
    finally:
        relay.__exit__(None, None, None)
    assert_reached(planner, sim.read_report(), sim)
    return to_sim, to_planner, planner, sim


# ----------------------------------------------------------------------------- 1. rates
def test_autopilot_grants_40_hz_the_planner_steps_down_and_drives_without_pose_pulses(procs):
    to_sim, to_planner, planner, sim = _drive_to_goal(procs)
    # the autopilot said what ArduPilot says: 50 Hz DENIED with its STATUSTEXT, 40 Hz ACCEPTED
    acks = [m for _, m in to_planner.of("COMMAND_ACK", (1, 1)) if m.command == mav2.MAV_CMD_SET_MESSAGE_INTERVAL]
    asks = [m for _, m in to_sim.of("COMMAND_LONG", (1, 195)) if m.command == mav2.MAV_CMD_SET_MESSAGE_INTERVAL]
    pos_asks = [m.param2 for m in asks if int(m.param1) == 32]
    assert pos_asks[:2] == [20000, 25000], pos_asks
    assert any(a.result == mav2.MAV_RESULT_DENIED for a in acks), [a.result for a in acks]
    texts = [m.text for _, m in to_planner.of("STATUSTEXT", (1, 1))]
    assert any(t.startswith("Requested rate for message ID 32 too fast") for t in texts), texts
    events = planner.read_events()
    tele = _telemetry(events)
    assert tele["LOCAL_POSITION_NED"] == (50.0, 40.0) and tele["ATTITUDE"] == (50.0, 40.0), tele
    summary = [e for e in events if e.get("kind") == "summary"][-1]
    assert summary["telemetry"]["LOCAL_POSITION_NED"]["granted_hz"] == 40.0, summary
    # the poses come at what was granted, and the rover never pulsed on "pose stale" once driving
    pos = [t for t, _ in to_planner.of("LOCAL_POSITION_NED", (1, 1))]
    stamps = sorted(m.time_boot_ms for _, m in to_planner.of("LOCAL_POSITION_NED", (1, 1)))
    half = stamps[len(stamps) // 2:]
    mean_gap_ms = (half[-1] - half[0]) / (len(half) - 1)       # 30/20 ms steps of the 10 ms physics: 25 on average
    assert len(pos) > 200 and 24.0 <= mean_gap_ms <= 27.0, mean_gap_ms   # 40 Hz
    engaged_t = next(e["t_s"] for e in events if e.get("mode") == "GUIDED" and e.get("armed"))
    stale = [e for e in events if e.get("reason", "").startswith("holding: pose stale") and e["t_s"] > engaged_t + 1]
    # at the 1 Hz default it held once a second (~30 times here); a loaded machine's stall is rarer
    assert len(stale) <= 4, [(e["t_s"], e["reason"]) for e in stale]


# ----------------------------------------------------------------------------- 2. proximity
def test_obstacle_distance_goes_to_the_autopilot_which_refuses_to_stream_it(procs):
    relay, planner, sim = _start(procs)
    g = mav2.MAVLink(None, *GCS)
    try:
        to_sim, to_planner = Tap(relay, TO_SIM), Tap(relay, TO_PLANNER)
        wait_for(engaged(planner), 60.0, "the vehicle to be engaged", planner, sim)
        _gcs_send(relay, g, g.heartbeat_encode(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 4),
                  g.command_long_encode(1, 1, mav2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 330, 100000, 0, 0, 0, 0, 0))
        wait_exit(planner, 120.0, sim)
        wait_exit(sim, 30.0, planner)
    finally:
        relay.__exit__(None, None, None)
    assert_reached(planner, sim.read_report(), sim)
    acks = [m for _, m in to_planner.of("COMMAND_ACK", (1, 1)) if m.command == 511 and m.target_system == 255]
    assert acks and acks[0].result == mav2.MAV_RESULT_DENIED, acks
    assert "No ap_message for mavlink id (330)" in [m.text for _, m in to_planner.of("STATUSTEXT", (1, 1))]
    # the lidar is a component of its own; the autopilot itself sends no OBSTACLE_DISTANCE
    assert len(to_planner.of("OBSTACLE_DISTANCE", (1, 158))) > 100
    assert to_planner.of("OBSTACLE_DISTANCE", (1, 1)) == []
    # each scan the planner used went on to the autopilot: BODY_FRD, laser
    fwd = [m for _, m in to_sim.of("OBSTACLE_DISTANCE", (1, 195))]
    summary = [e for e in planner.read_events() if e.get("kind") == "summary"][-1]
    assert summary["scans_forwarded"] == summary["scans_used"] > 100, summary
    assert len(fwd) >= 0.9 * summary["scans_forwarded"], (len(fwd), summary["scans_forwarded"])
    assert all(m.frame == mav2.MAV_FRAME_BODY_FRD and m.sensor_type == mav2.MAV_DISTANCE_SENSOR_LASER for m in fwd)


def _open_scenario(tmp_path: Path) -> Path:
    """static_g1's world on an open 12 x 12 map with one wall block (the coarse sectors of a
    one-cell corridor would put a wall ahead everywhere)."""
    rows = ["0" * 12 for _ in range(12)]
    rows[5] = "000011100000"
    (tmp_path / "open12.txt").write_text("# open\n" + "\n".join(rows) + "\n")
    world = STATIC_G1.read_text().split("[world]", 1)[1]
    text = ('[mission]\nname = "open12"\nmap = "open12.txt"\nresolution_m = 1.0\nrover_diameter_m = 0.8\n'
            'goal_cell = 144\n\n[world]' + world)
    path = tmp_path / "open12.toml"
    path.write_text(text)
    return path


def test_scan_source_distance_sensor_drives_on_the_autopilots_eight_sectors(procs, tmp_path):
    scenario = _open_scenario(tmp_path)
    to_sim, to_planner, planner, sim = _drive_to_goal(procs, planner_extra=["--scan-source", "distance-sensor"],
                                                      scenario=scenario)
    ds = [m for _, m in to_planner.of("DISTANCE_SENSOR", (1, 1))]
    assert {m.orientation for m in ds} == set(range(8)) and {m.id for m in ds} == set(range(10, 18))
    events = planner.read_events()
    assert _telemetry(events)["DISTANCE_SENSOR"] == (10.0, 10.0), _telemetry(events)
    summary = [e for e in events if e.get("kind") == "summary"][-1]
    assert summary["scans_used"] > 50 and summary["scans_forwarded"] == 0, summary   # nothing to forward
    assert to_sim.of("OBSTACLE_DISTANCE", (1, 195)) == []


# ----------------------------------------------------------------------------- 3. global missions
def _mission(g, items: list[tuple[int, float, float]]) -> list:
    """MISSION_ITEM_INT NAV_WAYPOINTs (frame, lat/x, lon/y) after MISSION_COUNT."""
    out = []
    for seq, (frame, a, b) in enumerate(items):
        if frame in (mav2.MAV_FRAME_GLOBAL, mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            x, y = int(round(a * 1e7)), int(round(b * 1e7))
        else:
            x, y = int(round(a * 1e4)), int(round(b * 1e4))
        out.append(g.mission_item_int_encode(1, 1, seq, frame, mav2.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                             x, y, 0.0, 0))
    return out


def _upload(relay: UdpRelay, tap: Tap, g, items, timeout_s: float = 10.0) -> int:
    """The GCS side of the mission upload protocol through the relay; returns the MISSION_ACK type."""
    seen = len(tap.of("MISSION_ACK", (1, 1)))
    msgs = _mission(g, items)
    _gcs_send(relay, g, g.mission_count_encode(1, 1, len(items), 0))
    sent = set()
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for _, m in tap.of("MISSION_REQUEST_INT", (1, 1)):
            if (m.target_system, m.target_component) == GCS and m.seq not in sent and m.seq < len(msgs):
                sent.add(m.seq)
                _gcs_send(relay, g, msgs[m.seq])
        acks = [m for _, m in tap.of("MISSION_ACK", (1, 1))[seen:] if (m.target_system, m.target_component) == GCS]
        if acks:
            return acks[0].type
        time.sleep(0.02)
    raise AssertionError("no MISSION_ACK from the autopilot")


def test_global_mission_from_a_gcs_is_driven_end_to_end(procs):
    """No goal on the command line: the map carries the site's origin (--map-origin); a GCS
    uploads a mission to the autopilot.  Local items are refused by the autopilot, an item
    off the map by the planner (the rover stays put), the global mission is driven."""
    m = load_mission(STATIC_G1)
    plane = LocalTangentPlane(*SITL_ORIGIN)
    home = plane.to_geo(*m.grid.cell_center_xy(m.grid.xy_to_cell(0.5, 0.5)))
    goal = plane.to_geo(*m.goal_xy_m)
    off_map = plane.to_geo(-5.0, 40.0)
    origin = f"{SITL_ORIGIN[0]},{SITL_ORIGIN[1]}"
    port = free_port()
    relay = UdpRelay(port, record=True)
    g = mav2.MAVLink(None, *GCS)
    with relay:
        events = procs.out / "planner.events.jsonl"
        cmd = _bin("iaco-onboard") + ["--link", f"udp:127.0.0.1:{port}", "--map", str(m.map_path),
                                      "--rover-diameter-m", str(m.spec.rover_diameter_m), f"--map-origin={origin}",
                                      "--engage", "--no-rerun", "--events", str(events)]
        log = procs.out / "planner.log"
        from test_faults import Proc
        planner = Proc(subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=ENV), log,
                       events=events)
        procs.all.append(planner)
        time.sleep(0.2)
        sim = procs.sim(f"udpout:127.0.0.1:{relay.port}", extra=["--speed", "5"])
        to_sim, to_planner = Tap(relay, TO_SIM), Tap(relay, TO_PLANNER)
        wait_for(lambda: any("agrees with the map origin" in e.get("reason", "") for e in planner.read_events()),
                 60.0, "the origin check", planner, sim)
        _gcs_send(relay, g, g.heartbeat_encode(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 4))
        # a local mission: ArduPilot stores none
        assert _upload(relay, to_planner, g, [(mav2.MAV_FRAME_GLOBAL, *home),
                                              (mav2.MAV_FRAME_LOCAL_NED, 5.0, 5.0)]) == mav2.MAV_MISSION_UNSUPPORTED_FRAME
        # a global one off the map: stored by the autopilot, rejected by the planner with a reason
        assert _upload(relay, to_planner, g, [(mav2.MAV_FRAME_GLOBAL, *home),
                                              (mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, *off_map)]) == 0
        wait_for(lambda: any(e.get("accepted") is False for e in planner.read_events()), 20.0,
                 "the off-map goal rejected", planner, sim)
        time.sleep(1.0)
        moving = [(t, s.vx) for t, s in setpoints(to_sim) if s.vx != 0.0 or s.yaw_rate != 0.0]
        assert moving == [], f"the rover was driven with no valid goal: {moving[:5]}"
        # the global mission that holds: driven to its last waypoint
        assert _upload(relay, to_planner, g, [(mav2.MAV_FRAME_GLOBAL, *home),
                                              (mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, *goal)]) == 0
        wait_exit(planner, 120.0, sim)
        wait_exit(sim, 30.0, planner)
    report = sim.read_report()
    assert_reached(planner, report, sim)
    texts = "".join(x.text for _, x in to_sim.of("STATUSTEXT", (1, 195)))   # 50-char chunks
    assert re.search(r"goal \d+ rejected: goal \([^)]*\) outside the map", texts), texts
    ap_texts = [x.text for _, x in to_planner.of("STATUSTEXT", (1, 1))]
    assert any(t.startswith("Mission item 1: frame 1 unsupported") for t in ap_texts), ap_texts
    ev = planner.read_events()
    goals = [e for e in ev if "from mission accepted" in e.get("reason", "")]
    assert len(goals) == 1, [e.get("reason") for e in ev]
    gx, gy = (float(v) for v in re.search(r"goal \(([-\d.]+), ([-\d.]+)\)", goals[0]["reason"]).groups())
    assert math.dist((gx, gy), m.goal_xy_m) < 0.05, (gx, gy, m.goal_xy_m)   # 1e-7 deg is ~1 cm
    assert [e["t_s"] for e in ev if e.get("accepted") is False][0] < goals[0]["t_s"]


def test_a_map_origin_that_disagrees_with_the_vehicles_is_bad_input(procs):
    m = load_mission(STATIC_G1)
    plane = LocalTangentPlane(*SITL_ORIGIN)
    lat, lon = plane.to_geo(8.0, 0.0)              # 8 m east of the vehicle's origin
    relay, planner, sim = _start(procs, planner_extra=[f"--map-origin={lat},{lon}"])   # "=": a negative latitude is no option
    try:
        rc = wait_exit(planner, 60.0, sim)
    finally:
        relay.__exit__(None, None, None)
    assert rc == 2, planner.tail()
    lines = [ln for ln in planner.log.read_text().splitlines() if ln.startswith("iaco-onboard: ")]
    assert len(lines) == 1 and "map origin" in lines[0] and "disagrees" in lines[0] and "8.0 m" in lines[0], lines
    to_sim = Tap(relay, TO_SIM)
    moving = [s for _, s in setpoints(to_sim) if s.vx != 0.0 or s.yaw_rate != 0.0]
    arms = [c for _, c in to_sim.of("COMMAND_LONG", (1, 195)) if c.command == mav2.MAV_CMD_COMPONENT_ARM_DISARM]
    assert moving == [] and arms == [], "something started before the origin was checked"
    assert m is not None
