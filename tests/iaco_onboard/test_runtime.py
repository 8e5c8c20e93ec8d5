"""The onboard runtime against a scripted vehicle over real link backends (no mocks).

The vehicle here is a few lines of kinematics behind a real ``firmware_iface`` link in the
vehicle role (MAVLink over UDP loopback, CAN on python-can's virtual bus); the runtime runs
in a thread exactly as ``iaco-onboard`` runs it.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from dataclasses import replace

import numpy as np
import pytest

from firmware_iface import (CommandAck, CommandKind, GoalRequest, GoalResponse, GoalSource, ObstacleScan, Pose, StatusText,
                            VehicleCommand, VehicleMode, VehicleState, VelocitySetpoint, open_link)
from iaco_onboard.grid import OccupancyGrid
from iaco_onboard.plans import STUCK_ROUTE_MARGIN_M
from iaco_onboard.runtime import REACHED_HOLD_S, ExitCode, OnboardConfig, Runtime
from sim.autopilot import open_vehicle_link

MAP = """
..........
..........
..........
....##....
....##....
..........
..........
..........
"""


def grid() -> OccupancyGrid:
    rows = [line for line in MAP.strip().splitlines()]
    return OccupancyGrid(np.array([[ch == "#" for ch in r] for r in rows]), 1.0)


def free_udp_port() -> int:
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def urls(kind: str) -> tuple[str, str]:
    if kind == "mavlink-udp":
        port = free_udp_port()
        return f"udp:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"
    name = f"can:virtual:rt-{uuid.uuid4().hex[:8]}"
    return name, name


class ScriptedVehicle(threading.Thread):
    """A unicycle rover behind a vehicle-role link: accepts setpoints only when armed and
    GUIDED, stops by itself 0.5 s after the last one, answers ARM/SET_MODE."""

    def __init__(self, url: str, start=(1.5, 1.5, 0.0), mode=VehicleMode.GUIDED, armed=True):
        super().__init__(daemon=True)
        self.link = open_vehicle_link(url)
        self.x, self.y, self.yaw = start
        self.mode, self.armed = mode, armed
        self.heartbeat_on = True
        self.pose_on = True
        self.scan_on = True                 # a 10 Hz lidar seeing nothing in range (an open field)
        self.scan_ranges = (math.inf,) * 72
        self.setpoints: list[tuple[float, VelocitySetpoint]] = []
        self.commands: list[VehicleCommand] = []
        self.goal_responses: list[GoalResponse] = []
        self.texts: list[str] = []
        self.stop_flag = threading.Event()
        self.t0 = time.monotonic()
        self._sp = (0.0, 0.0, -math.inf)

    def stamp_us(self) -> int:
        return int((time.monotonic() - self.t0) * 1e6) + 1

    def run(self) -> None:
        last_hb = last_scan = -math.inf
        last = time.monotonic()
        while not self.stop_flag.is_set():
            while (msg := self.link.recv(timeout_s=0.0)) is not None:
                now = time.monotonic()
                if isinstance(msg, VelocitySetpoint):
                    self.setpoints.append((now, msg))
                    if self.armed and self.mode is VehicleMode.GUIDED:
                        self._sp = (msg.speed_m_s, msg.yaw_rate_rad_s, now)
                elif isinstance(msg, VehicleCommand):
                    self.commands.append(msg)
                    if msg.kind is CommandKind.ARM:
                        self.armed = True
                    elif msg.kind is CommandKind.SET_MODE:
                        self.mode = msg.mode
                    if msg.kind in (CommandKind.ARM, CommandKind.SET_MODE):
                        self.link.send(CommandAck(msg.kind, True))
                elif isinstance(msg, GoalResponse):
                    self.goal_responses.append(msg)
                elif isinstance(msg, StatusText):
                    self.texts.append(msg.text)
            now = time.monotonic()
            dt, last = now - last, now
            v, w, t_sp = self._sp
            if now - t_sp > 0.5 or not (self.armed and self.mode is VehicleMode.GUIDED):
                v = w = 0.0
            self.x += v * math.cos(self.yaw) * dt
            self.y += v * math.sin(self.yaw) * dt
            self.yaw += w * dt
            if self.pose_on:
                stamp = self.stamp_us()
                self.link.send(Pose(stamp, self.x, self.y, self.yaw))
                if self.scan_on and now - last_scan >= 0.1:
                    last_scan = now
                    self.link.send(ObstacleScan(stamp, 0.0, 2 * math.pi / len(self.scan_ranges),
                                                self.scan_ranges, 0.1, 8.0))
            if self.heartbeat_on and now - last_hb > 0.2:
                last_hb = now
                self.link.send(VehicleState(self.mode, self.armed, self.stamp_us()))
            time.sleep(0.01)

    def moving_setpoints_between(self, t0: float, t1: float) -> list[VelocitySetpoint]:
        return [sp for t, sp in self.setpoints if t0 <= t <= t1 and (sp.speed_m_s != 0 or sp.yaw_rate_rad_s != 0)]

    def rate_hz(self, t0: float, t1: float) -> float:
        return sum(1 for t, _ in self.setpoints if t0 <= t <= t1) / (t1 - t0)

    def close(self) -> None:
        self.stop_flag.set()
        self.join(timeout=2)
        self.link.close()


def config(**link) -> OnboardConfig:
    cfg = OnboardConfig().with_rover(0.8)
    # MAVLink heartbeats come at 1 Hz: a vehicle timeout under 1 s would hold between every two
    lk = replace(cfg.link, **({"pose_timeout_s": 0.3, "vehicle_timeout_s": 1.5, "wait_vehicle_s": 10.0} | link))
    plan = replace(cfg.planning, iaco=replace(cfg.planning.iaco, iterations=30))
    return replace(cfg, link=lk, planning=plan)


class Harness:
    def __init__(self, kind: str, tmp_path, goal=(8.5, 6.5), engage=False, **vehicle_kw):
        c_url, v_url = urls(kind)
        self.companion = open_link(c_url, "companion")
        self.vehicle = ScriptedVehicle(v_url, **vehicle_kw)
        self.events = tmp_path / "events.jsonl"
        self.runtime = Runtime(self.companion, config(), grid(), goal, engage=engage, events_path=self.events)
        self.outcome = None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        self.outcome = self.runtime.run()

    def __enter__(self):
        self.vehicle.start()
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.runtime.stop("test over")
        self.thread.join(timeout=5)
        self.vehicle.close()
        self.companion.close()

    def wait(self, cond, timeout_s: float, what: str):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if cond():
                return
            time.sleep(0.02)
        raise AssertionError(f"timed out waiting for {what}; events: {self.event_reasons()[-8:]}")

    def event_reasons(self) -> list[str]:
        return [r["reason"] for r in self.runtime.events.records]


KINDS = ["mavlink-udp", "can-virtual"]
#: Grace for messages already queued or on the wire when the test sees an event (s): the
#: test watches from another thread, and a loaded machine delays both.
IN_FLIGHT_S = 0.25


@pytest.mark.parametrize("kind", KINDS)
def test_drives_to_the_goal_and_exits_reached(kind, tmp_path):
    with Harness(kind, tmp_path) as h:
        h.thread.join(timeout=30)
        assert h.outcome is not None, f"runtime did not finish: {h.event_reasons()[-5:]}"
        assert h.outcome.code is ExitCode.REACHED, h.outcome.summary
        assert math.hypot(h.vehicle.x - 8.5, h.vehicle.y - 6.5) <= 0.35
        assert h.vehicle.setpoints[-1][1].speed_m_s == 0.0  # ends with a stop


@pytest.mark.parametrize("kind", KINDS)
def test_at_the_goal_zero_is_held_for_its_vehicle_time_or_until_the_vehicle_goes_quiet(kind, tmp_path):
    """After the goal the planner commands zero for REACHED_HOLD_S of vehicle time (this
    vehicle's clock is real time) and exits; if the vehicle stops sending poses first (a
    sim that ended), it exits REACHED_QUIET_S after the last one instead of waiting."""
    for quiet in (False, True):
        (tmp_path / str(quiet)).mkdir()
        with Harness(kind, tmp_path / str(quiet), goal=(3.5, 1.5)) as h:
            h.wait(lambda: any(r.startswith("goal reached") for r in h.event_reasons()), 30, "the goal")
            reached = time.monotonic()
            if quiet:
                h.vehicle.pose_on = False
            h.thread.join(timeout=REACHED_HOLD_S + 5)
            took = time.monotonic() - reached
            assert h.outcome is not None and h.outcome.code is ExitCode.REACHED, h.outcome
            assert not h.vehicle.moving_setpoints_between(reached + IN_FLIGHT_S, math.inf)
            if quiet:
                assert took < REACHED_HOLD_S / 2, f"waited {took:.2f} s for a vehicle that went quiet"
            else:
                assert REACHED_HOLD_S - 0.1 <= took <= REACHED_HOLD_S + 1.0, took


@pytest.mark.parametrize("kind", KINDS)
def test_heartbeat_loss_holds_with_zero_setpoints_and_resumes(kind, tmp_path):
    with Harness(kind, tmp_path, goal=(8.5, 0.5)) as h:
        h.wait(lambda: h.vehicle.moving_setpoints_between(0, math.inf), 10, "the rover to drive")
        seen = len(h.event_reasons())
        h.vehicle.heartbeat_on = False
        h.wait(lambda: any("heartbeat lost" in r for r in h.event_reasons()[seen:]), 5, "a heartbeat-lost hold")
        t0 = time.monotonic() + IN_FLIGHT_S  # setpoints sent before the hold may still be on the wire
        time.sleep(0.6 + IN_FLIGHT_S)
        t1 = time.monotonic()
        assert h.vehicle.moving_setpoints_between(t0, t1) == [], "motion sent while the vehicle's state is unknown"
        assert h.vehicle.rate_hz(t0, t1) >= 10, "zero setpoints must keep streaming"
        h.vehicle.heartbeat_on = True
        h.wait(lambda: any(r.startswith("resumed after: vehicle heartbeat lost") for r in h.event_reasons()[seen:]), 5,
               "resume")
        h.wait(lambda: h.vehicle.moving_setpoints_between(time.monotonic() - 0.3, math.inf), 5, "motion again")


@pytest.mark.parametrize("kind", KINDS)
def test_stale_pose_holds_and_resumes(kind, tmp_path):
    with Harness(kind, tmp_path, goal=(8.5, 0.5)) as h:
        h.wait(lambda: h.vehicle.moving_setpoints_between(0, math.inf), 10, "the rover to drive")
        seen = len(h.event_reasons())
        h.vehicle.pose_on = False
        h.wait(lambda: any("pose stale" in r for r in h.event_reasons()[seen:]), 5, "a stale-pose hold")
        t0 = time.monotonic() + IN_FLIGHT_S
        time.sleep(0.5 + IN_FLIGHT_S)
        assert h.vehicle.moving_setpoints_between(t0, time.monotonic()) == []
        h.vehicle.pose_on = True
        h.wait(lambda: h.vehicle.moving_setpoints_between(time.monotonic() - 0.3, math.inf), 5, "motion again")


@pytest.mark.parametrize("kind", KINDS)
def test_waits_for_the_operator_without_engage_and_never_commands_modes(kind, tmp_path):
    with Harness(kind, tmp_path, mode=VehicleMode.HOLD, armed=False) as h:
        time.sleep(1.5)
        assert h.vehicle.setpoints, "setpoints must stream even while waiting"
        assert h.vehicle.moving_setpoints_between(0, math.inf) == []
        assert not [c for c in h.vehicle.commands if c.kind in (CommandKind.ARM, CommandKind.SET_MODE)]
        h.vehicle.mode, h.vehicle.armed = VehicleMode.GUIDED, True  # the operator switches
        h.thread.join(timeout=30)
        assert h.outcome is not None and h.outcome.code is ExitCode.REACHED, h.event_reasons()[-5:]


def test_engage_switches_to_guided_and_arms(tmp_path):
    with Harness("mavlink-udp", tmp_path, engage=True, mode=VehicleMode.HOLD, armed=False) as h:
        h.wait(lambda: h.vehicle.mode is VehicleMode.GUIDED and h.vehicle.armed, 10, "GUIDED + armed")
        kinds = {c.kind for c in h.vehicle.commands}
        assert {CommandKind.SET_MODE, CommandKind.ARM} <= kinds


@pytest.mark.parametrize("kind", KINDS)
def test_goal_from_a_ground_station_is_checked_answered_and_driven_to(kind, tmp_path):
    with Harness(kind, tmp_path, goal=None) as h:
        time.sleep(0.5)
        assert h.vehicle.moving_setpoints_between(0, math.inf) == [], "no goal: no motion"
        h.vehicle.link.send(GoalRequest(7, 4.5, 4.5, GoalSource.REPOSITION))  # inside the ## block
        h.wait(lambda: any(r.request_id == 7 for r in h.vehicle.goal_responses), 5, "an answer to goal 7")
        bad = [r for r in h.vehicle.goal_responses if r.request_id == 7][0]
        assert not bad.accepted, bad
        # the wire's ack carries a code only; the reason follows as a status text
        h.wait(lambda: any("rejected" in t and "obstacle" in t for t in h.vehicle.texts), 5, "the reason as text")
        assert h.runtime.goal_xy is None, "a rejected goal must leave the state as it was"
        h.vehicle.link.send(GoalRequest(8, 8.5, 6.5, GoalSource.REPOSITION))
        h.wait(lambda: any(r.request_id == 8 for r in h.vehicle.goal_responses), 5, "an answer to goal 8")
        assert [r for r in h.vehicle.goal_responses if r.request_id == 8][0].accepted
        h.thread.join(timeout=30)
        assert h.outcome is not None and h.outcome.code is ExitCode.REACHED, h.event_reasons()[-5:]


JOIN_MAP = """
..........
..........
......#...
..........
..........
..........
"""


def test_a_detour_rejoining_the_path_keeps_the_paths_body_clearance(tmp_path):
    """A detour's sub-goal is a path cell near the path's line, not on it: the straight join to
    the next path waypoint is a new segment.  Here it would pass 0.375 m under the wall cell
    (x 6..7, y 3..4) — less than the 0.4 m radius of a 0.8 m rover (campaign seed 1026 grazed a
    wall so).  The runtime inserts waypoints that keep the global path's clearance
    (Dr/2 + smoothing_margin_m); a join that is clear already gets none."""
    from iaco_onboard.grid import segment_clearance_m
    rows = JOIN_MAP.strip().splitlines()
    static = OccupancyGrid(np.array([[ch == "#" for ch in r] for r in rows]), 1.0)
    link = open_link(f"can:virtual:join-{uuid.uuid4().hex[:8]}", "companion")
    try:
        rt = Runtime(link, config(), static, (0.5, 0.5), events_path=tmp_path / "events.jsonl")
        a, b = (6.5, 2.5), (2.5, 3.5)
        assert segment_clearance_m(static, a, b) < 0.4
        inserted = rt.shaper.junction(a, b)
        assert len(inserted) >= 1
        pts = np.vstack([[a], inserted, [b]])
        need = 0.4 + rt.cfg.planning.smoothing_margin_m
        assert min(segment_clearance_m(static, p, q) for p, q in zip(pts[:-1], pts[1:])) >= need - 1e-9
        assert len(rt.shaper.junction(a, (2.5, 2.5))) == 0          # clear already: the straight join stays
    finally:
        link.close()


LEAD_IN_MAP = """
.....
.....
...#.
.....
"""


def test_a_replan_from_off_its_cell_centre_keeps_the_lead_in_off_the_walls(tmp_path):
    """A path planned from where the rover stands (a stuck replan, a restarted planner) starts
    at the rover, not at its cell centre: the straight lead-in to the next cell centre is a
    segment the planner never checked.  Here the rover stands 0.33 m right of its centre
    (2.5, 1.5) and the next waypoint is the centre below-left; the direct lead-in passes
    0.33 m from the wall cell's corner (3, 1) — less than the 0.4 m radius (campaign seed 1047
    grazed a wall so, 4 of 4 runs).  The cell centre is kept as a waypoint; from the centre
    itself, or where the direct lead-in is clear, it is not."""
    from iaco_onboard.grid import segment_clearance_m
    from iaco_onboard.planners import astar
    rows = LEAD_IN_MAP.strip().splitlines()
    static = OccupancyGrid(np.array([[ch == "#" for ch in r] for r in rows]), 1.0)
    link = open_link(f"can:virtual:lead-{uuid.uuid4().hex[:8]}", "companion")
    try:
        rt = Runtime(link, config(), static, (2.5, 0.5), events_path=tmp_path / "events.jsonl")
        plan = astar.plan(rt.grid, (1, 2), (3, 2), "strict")            # (2.5, 2.5) down to (2.5, 0.5)
        assert plan.ok and plan.path[1] == (2, 2)
        rt.pose = Pose(1, 2.83, 2.5, -math.pi / 2)
        assert segment_clearance_m(static, (2.83, 2.5), (2.5, 1.5)) < 0.4
        pts = rt.shaper.waypoints(plan, (rt.pose.x_m, rt.pose.y_m), (2.5, 0.5), smooth=False)
        assert tuple(pts[0]) == (2.83, 2.5) and tuple(pts[1]) == (2.5, 2.5), pts
        assert min(segment_clearance_m(static, p, q) for p, q in zip(pts[:-1], pts[1:])) >= 0.4
        rt.pose = Pose(1, 2.5, 2.5, -math.pi / 2)                        # at the centre: no extra point
        assert len(rt.shaper.waypoints(plan, (rt.pose.x_m, rt.pose.y_m), (2.5, 0.5), smooth=False)) == len(plan.path)
        rt.pose = Pose(1, 2.3, 2.5, -math.pi / 2)                        # off it, away from the wall
        pts = rt.shaper.waypoints(plan, (rt.pose.x_m, rt.pose.y_m), (2.5, 0.5), smooth=False)
        assert tuple(pts[0]) == (2.3, 2.5) and (2.5, 2.5) not in map(tuple, pts), pts   # (its one corner rounded)
    finally:
        link.close()


def test_a_scan_is_projected_from_the_pose_at_its_stamp_or_not_at_all(tmp_path):
    """Poses stream at 50 Hz, scans at 10 Hz, and a lossy link drops, delays and reorders
    both.  A scan is seen from where the rover was at the scan's stamp: the pose of that
    instant, else interpolated between the poses around it (yaw across ±pi the short way).
    A scan waits for those poses — late ones included — until a pose SCAN_POSE_WAIT_US newer
    has arrived; then it is dropped rather than projected from a pose 100 ms away (a turning
    rover's walls would become phantom obstacles)."""
    from firmware_iface import ObstacleScan
    from iaco_onboard.sync import SCAN_POSE_WAIT_US
    link = open_link(f"can:virtual:scanpose-{uuid.uuid4().hex[:8]}", "companion")
    try:
        rt = Runtime(link, config(), grid(), (8.5, 6.5), events_path=tmp_path / "events.jsonl")

        def scan(stamp_us):
            return ObstacleScan(stamp_us, 0.0, 2 * math.pi / 8, (math.inf,) * 8, 0.1, 10.0)

        def used():
            return rt._last_scan_stamp_us, rt.dropped_scans

        for stamp, x, yaw in ((1_000_000, 1.0, 3.10), (1_020_000, 1.2, -3.10)):
            rt.handle(Pose(stamp, x, 1.5, yaw))
        x, y, yaw = rt.sync.pose_at(1_015_000)
        assert x == pytest.approx(1.15) and y == pytest.approx(1.5)
        assert abs(yaw) > 3.1 and yaw == pytest.approx(math.remainder(3.10 + 0.75 * (2 * math.pi - 6.2), math.tau))
        assert rt.sync.pose_at(1_020_500) == (1.2, 1.5, -3.10)       # within SCAN_POSE_EXACT_US
        assert rt.sync.pose_at(1_030_000) is None                    # no pose that new yet

        rt.handle(scan(1_010_000))
        assert used() == (1_010_000, 0)
        rt.handle(scan(1_030_000))                                # waits for the next pose...
        assert used() == (1_010_000, 0)
        rt.handle(Pose(1_040_000, 1.4, 1.5, -3.10))               # ...and is used with it
        assert used() == (1_030_000, 0)
        rt.handle(scan(1_030_000))                                # a duplicate
        assert used() == (1_030_000, 1)

        rt.handle(Pose(1_120_000, 1.6, 1.5, 0.0))                 # the poses between are late
        rt.handle(scan(1_070_000))                                # 80 ms between its poses: waits
        assert used() == (1_030_000, 1)
        rt.handle(Pose(1_060_000, 1.5, 1.5, 0.0))                 # a late pose: not where we are...
        assert rt.pose.stamp_us == 1_120_000 and rt.out_of_order_poses == 1
        assert used() == (1_070_000, 1)                           # ...but where we were
        rt.handle(scan(1_100_000))
        assert used() == (1_100_000, 1)
        assert rt.tracker.last_scan is not None
        assert rt.sync.pose_at(1_100_000)[0] == pytest.approx(1.5 + 0.1 * 40 / 60)
        assert [p.stamp_us for p in rt.sync.poses] == sorted(p.stamp_us for p in rt.sync.poses)

        rt.handle(scan(1_130_000))
        rt.handle(Pose(1_130_000 + SCAN_POSE_WAIT_US - 10_000, 1.7, 1.5, 0.0))
        assert used() == (1_100_000, 1)                           # still hoping for a pose between
        rt.handle(Pose(1_130_000 + SCAN_POSE_WAIT_US, 1.7, 1.5, 0.0))
        assert used() == (1_100_000, 2)                           # they were lost: dropped
    finally:
        link.close()


def test_driving_forward_over_a_backed_out_stretch_gives_the_trail_its_own_points_back(tmp_path):
    """Backing along the trail and driving forward over it again each leave a few cm of
    tracking error; re-recording the positions driven made the trail, and the rover with it,
    creep sideways on every back-out / wait cycle (campaign seed 1100: 24 wall grazes in 680 s
    of back-out / wait cycles).  The stretch driven again gets its own trail points back; once
    past it (or on another path) the positions driven are recorded again."""
    from iaco_onboard.collision import Decision
    from iaco_onboard.safety import Action
    link = open_link(f"can:virtual:trail-{uuid.uuid4().hex[:8]}", "companion")
    try:
        rt = Runtime(link, config(), grid(), (8.5, 6.5), events_path=tmp_path / "events.jsonl")
        rt.handle(Pose(1_000_000, 1.0, 1.5, 0.0))
        rt.mission.trail.points = [(0.5 + 0.1 * i, 1.5) for i in range(11)]   # driven east to x = 1.5
        rt.pose = Pose(1_010_000, 1.5, 1.5, 0.0)
        rt.mission.active_path = np.array([[1.5, 1.5], [6.5, 1.5]])
        rt.mission.progress_m = 0.0
        rt.state = rt.state.__class__.DRIVING
        back = tuple((1.5 - 0.1 * i, 1.5) for i in range(6))           # back out 0.5 m to x = 1.0
        d = Decision(Action.RETREAT, 2, "test back-out", 1.01, retreat_xy=back)
        rt._apply_decision(d, rt.mission.active_path)
        assert rt.state.value == "retreating" and rt.mission.trail.points[-1] == pytest.approx((1.0, 1.5))
        rt._end_retreat("backed out")
        assert rt.mission.active_path[0] == pytest.approx((1.0, 1.5))         # the resume path: the stretch again
        # forward again 4 cm to the side of the stretch (tracking error), then on beyond it
        for k, x in enumerate(np.arange(1.0, 2.05, 0.05)):
            rt.mission.progress_m = x - 1.0
            rt.mission.trail.extend(float(x), 1.54, rt.mission.progress_m, rt.mission.active_path)
        again = [q for q in rt.mission.trail.points if 1.0 < q[0] <= 1.5 + 1e-9]
        assert again and all(q[1] == pytest.approx(1.5) for q in again), again
        beyond = [q for q in rt.mission.trail.points if q[0] > 1.55]
        assert beyond and all(q[1] == pytest.approx(1.54) for q in beyond), beyond
    finally:
        link.close()


def test_a_detour_that_would_leave_the_path_ahead_in_loops_is_refused_and_the_rover_stops(tmp_path):
    """Detours that rejoin each other's loops only make the path ahead longer (campaign
    paper 46592: two tracks, a detour for each on alternate scans, the path ahead grew to
    2 km and the run never ended).  A detour whose path ahead is longer than any loop-free
    path on the map is refused: the path stays and the rover stops; a short one is taken."""
    from iaco_onboard.collision import Decision
    from iaco_onboard.safety import Action
    link = open_link(f"can:virtual:loops-{uuid.uuid4().hex[:8]}", "companion")
    try:
        rt = Runtime(link, config(), grid(), (8.5, 6.5), events_path=tmp_path / "events.jsonl")
        rt.handle(Pose(1_000_000, 1.5, 1.5, 0.0))
        rt.pose = Pose(1_010_000, 1.5, 1.5, 0.0)
        path = np.array([[1.5, 1.5], [6.5, 1.5], [8.5, 6.5]])
        rt.mission.active_path, rt.mission.progress_m = path, 0.0
        bound = rt.shaper.loop_free_length_m
        laps = int(bound // 10.0) + 2                            # laps of a 3 x 3 m square: longer than the bound
        loops = tuple(q for _ in range(laps) for q in ((2.5, 2.5), (2.5, 5.5), (5.5, 5.5), (5.5, 2.5)))
        d = Decision(Action.DETOUR, 3, "test detour", 1.01, detour_xy=loops, rejoin_index=1)
        rt._apply_decision(d, path[1:])
        assert rt.mission.active_path is path and rt.decision.action is Action.STOP
        assert "refused" in rt.decision.reason and rt.decision.detour_xy == ()
        ok = Decision(Action.DETOUR, 3, "test detour", 1.02, detour_xy=((2.5, 2.5), (5.5, 2.5)), rejoin_index=1)
        rt._apply_decision(ok, path[1:])
        assert rt.mission.active_path is not path and rt.decision is ok
        assert float(np.sum(np.hypot(*np.diff(rt.mission.active_path, axis=0).T))) < bound
    finally:
        link.close()


STUCK_MAP = """
..........
..........
..........
..........
###.####..
..........
..........
..........
..........
"""


def test_no_progress_for_stuck_replan_s_replans_round_the_tracks_routes(tmp_path):
    """The livelock breaker on its own: a rover held before a gap that a track's route runs
    across (waits and back-outs leave the path left to drive as it was) is replanned round
    the route's band once stuck_replan_s of vehicle time have passed without progress, not
    earlier, and not for an unconfirmed track; a lost route's band is kept off as a track's."""
    from iaco_onboard.runtime import State
    from iaco_onboard.tracker import Track

    rows = STUCK_MAP.strip().splitlines()
    g = OccupancyGrid(np.array([[ch == "#" for ch in r] for r in rows]), 1.0)
    url = f"can:virtual:stuck-{uuid.uuid4().hex[:8]}"
    link = open_link(url, "companion")
    try:
        rt = Runtime(link, config(), g, (3.5, 1.5), events_path=tmp_path / "events.jsonl")
        stuck_s = rt.cfg.planning.stuck_replan_s
        direct = np.array([[3.5, 6.5], [3.5, 4.5], [3.5, 1.5]])       # through the left gap
        route = ((1.0, 3.5), (6.0, 3.5))                                # runs along under it

        def track(confirmed):
            return Track(7, 2.0, 3.5, 1.0, 0.0, 0.6, 1.0, 0.0, 10, route, confirmed)

        def hold(seconds, tracks, t0=0.0):
            for k in range(int(round(seconds / 0.1)) + 1):
                rt.t_s = t0 + 0.1 * k
                rt._check_stuck(tracks)

        rt.pose = Pose(1, 3.5, 6.5, -math.pi / 2)
        rt.goal_xy, rt.mission.active_path, rt.mission.progress_m, rt.state = (3.5, 1.5), direct, 0.0, State.WAITING
        hold(stuck_s, [track(False)])
        assert rt.mission.active_path is direct                                  # unconfirmed: no replan
        rt.mission.stuck.reset()
        hold(stuck_s - 1.0, [track(True)], t0=100.0)
        assert rt.mission.active_path is direct                                  # not stuck long enough yet
        hold(1.5, [track(True)], t0=100.0 + stuck_s - 1.0)
        new = rt.mission.active_path
        assert new is not direct and rt.state is State.DRIVING
        assert tuple(new[0]) == (3.5, 6.5) and tuple(new[-1]) == (3.5, 1.5)
        from iaco_onboard.grid import point_segment_distance
        ex = rt.executive.params
        margin = STUCK_ROUTE_MARGIN_M
        # off the executive's band (Do floored at min_obstacle_diameter_m, + wait_margin_m): a
        # path inside it would meet the same wait again
        wide = 0.5 * (0.8 + max(0.6, ex.min_obstacle_diameter_m)) + ex.wait_margin_m + margin
        assert point_segment_distance(new[1:-1], *route).min() >= wide - 1e-9, new
        assert max(x for x, _ in new) >= 7.5                             # through the right-hand gap
        plans = [r for r in rt.events.records if r.get("kind") == "plan"]
        assert plans and "replanned round the routes of tracks 7" in plans[-1]["reason"]
        # a goal 1 m off the route lies in that band: the replan falls back to (Dr + Do)/2
        rt.goal_xy, rt.mission.active_path, rt.state = (3.5, 2.5), direct, State.WAITING
        rt.mission.stuck.reset()
        hold(stuck_s + 0.5, [track(True)], t0=300.0)
        assert rt.mission.active_path is not direct and tuple(rt.mission.active_path[-1]) == (3.5, 2.5)
        tight = 0.5 * (0.8 + 0.6) + margin
        assert point_segment_distance(rt.mission.active_path[1:-1], *route).min() >= tight - 1e-9
        # the route of a dropped track (a lost route: its obstacle somewhere on it) is kept off too
        from iaco_onboard.tracker import LostRoute
        rt.goal_xy, rt.mission.active_path, rt.state = (3.5, 1.5), direct, State.WAITING
        rt.mission.stuck.reset()
        hold(stuck_s + 0.5, [], t0=500.0)
        assert rt.mission.active_path is direct                                  # nothing known: no replan
        rt.mission.stuck.reset()
        for k in range(int(round((stuck_s + 0.5) / 0.1)) + 1):
            rt.t_s = 600.0 + 0.1 * k
            rt._check_stuck([], [LostRoute(9, *route, 1.0, 0.6, 590.0)])
        lost = rt.mission.active_path
        assert lost is not direct and point_segment_distance(lost[1:-1], *route).min() >= wide - 1e-9, lost
        plans = [r for r in rt.events.records if r.get("kind") == "plan"]
        assert "replanned round the routes of tracks 9" in plans[-1]["reason"]
    finally:
        link.close()


def test_a_join_from_a_sub_goal_off_its_cell_centre_keeps_the_body_clearance(tmp_path):
    """A detour planned on half cells ends at a sub-goal off its map cell's centre; when the
    waypoint it rejoins lies in the next cell there is no cell between them, and the straight
    join passed 0.39 m from the wall cell's corner (9, 2) — less than Dr/2 + 0.1 = 0.5 m for a
    0.8 m rover (campaign seed 1161 grazed it).  The join goes through the cell centres."""
    from iaco_onboard.grid import segment_clearance_m
    occ = np.zeros((3, 12), dtype=bool)
    occ[0, 8] = True                                    # the box x 8..9, y 2..3
    static = OccupancyGrid(occ, 1.0)
    link = open_link(f"can:virtual:join2-{uuid.uuid4().hex[:8]}", "companion")
    try:
        rt = Runtime(link, config(), static, (0.5, 0.5), events_path=tmp_path / "events.jsonl")
        a, b = (9.75, 1.75), (8.5, 1.5)
        need = 0.4 + rt.cfg.planning.smoothing_margin_m
        assert segment_clearance_m(static, a, b) < need
        inserted = rt.shaper.junction(a, b)
        assert len(inserted) >= 1
        pts = np.vstack([[a], inserted, [b]])
        assert min(segment_clearance_m(static, p, q) for p, q in zip(pts[:-1], pts[1:])) >= need - 1e-9
    finally:
        link.close()


def test_queued_poses_are_recorded_but_only_the_newest_is_answered(tmp_path):
    """A planner that fell behind a fast sim finds several poses queued: each is recorded (a
    scan is placed by the pose of its instant) but the setpoint is computed once, from the
    newest, and echoes its stamp (it used to answer every stale pose in turn)."""
    comp_url, veh_url = urls("can")
    companion = open_link(comp_url, "companion")
    vehicle = open_link(veh_url, "vehicle")
    try:
        rt = Runtime(companion, config(), grid(), (8.5, 6.5), events_path=tmp_path / "events.jsonl")
        stamps = [20_000 * k for k in range(1, 6)]
        for st in stamps:                       # queued before the planner runs
            vehicle.send(Pose(st, 1.5 + st * 1e-7, 1.5, 0.0))
        time.sleep(0.2)
        th = threading.Thread(target=rt.run, daemon=True)
        th.start()
        answered = set()
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            m = vehicle.recv(0.05)
            if isinstance(m, VelocitySetpoint) and m.stamp_us:
                answered.add(m.stamp_us)
        rt.stop("test over")
        th.join(timeout=5)
        assert [p.stamp_us for p in rt.sync.poses][-5:] == stamps     # every pose recorded
        assert answered == {stamps[-1]}, sorted(answered)
    finally:
        companion.close()
        vehicle.close()


@pytest.mark.parametrize("new_clock_s", [4.0, 5.5])
@pytest.mark.parametrize("silence_s", [0.02, 1.0])
def test_a_vehicle_back_from_silence_with_its_clock_behind_has_restarted_wherever_its_clock_starts(
        tmp_path, silence_s, new_clock_s):
    """The old vehicle's clock stood at 6 s; the new one is first heard 4 or 5.5 s into its
    life (past the 3 s boot window, and 2 or 0.5 s behind: less than the 5 s jump, or than
    the 1 s of a far-behind pose).  Straight after the old poses that is a burst of late
    datagrams, not a restart; after a silence longer than pose_timeout_s it is a restart (a
    fast sim used to get that far before the planner saw it), and the tracks the evasion
    layer judges by go with the old clock."""
    comp_url, veh_url = urls("can")
    companion = open_link(comp_url, "companion")
    vehicle = open_link(veh_url, "vehicle")
    try:
        rt = Runtime(companion, config(), grid(), (8.5, 6.5), events_path=tmp_path / "events.jsonl")
        now = 100.0
        for k in range(1, 301):                                  # the old vehicle, 0.02 .. 6.0 s
            now += 0.02
            rt._on_pose(Pose(20_000 * k, 1.5, 1.5, 0.0), now, control=False)
        from iaco_onboard.tracker import Track
        old_track = Track(1, 3.0, 1.5, 0.0, 0.0, 0.9, 0.0, 5.9, 30, None, True)   # seen at 5.9 s, old clock
        rt._tracks, rt.evasion.active = [old_track], True
        now += silence_s
        first_us = round(new_clock_s * 1e6)
        for k in range(3):                                       # the new one
            rt._on_pose(Pose(first_us + 20_000 * k, 2.5, 1.5, 0.0), now + 0.02 * k, control=False)
        restarted = any("vehicle clock went back" in r["reason"] for r in rt.events.records)
        assert restarted == (silence_s > config().link.pose_timeout_s), [r["reason"] for r in rt.events.records]
        assert rt.pose.stamp_us == (first_us + 40_000 if restarted else 6_000_000)
        # the old clock's tracks would look seconds ahead of the new one: forgotten, not evaded
        assert (rt._tracks, rt.evasion.active) == (([], False) if restarted else ([old_track], True))
    finally:
        companion.close()
        vehicle.close()


@pytest.mark.parametrize("kind", ["backlog", "restart"])
def test_a_backlog_handed_over_at_once_after_a_silence_is_no_restart(tmp_path, kind):
    """The old vehicle's clock stood at 6 s, then 1 s of silence (a stalled link or relay).
    A backlog of three poses just behind it (5.90 .. 5.94 s: reordered or duplicated on the
    way) arriving in one instant, then the newer 6.02 s, is the same vehicle: its tracks
    stay and the pose is 6.02 s.  The same three poses 0.02 s apart (a vehicle streaming
    at 50 Hz) are a restart."""
    comp_url, veh_url = urls("can")
    companion = open_link(comp_url, "companion")
    vehicle = open_link(veh_url, "vehicle")
    try:
        rt = Runtime(companion, config(), grid(), (8.5, 6.5), events_path=tmp_path / "events.jsonl")
        now = 100.0
        for k in range(1, 301):                                  # 0.02 .. 6.0 s
            now += 0.02
            rt._on_pose(Pose(20_000 * k, 1.5, 1.5, 0.0), now, control=False)
        from iaco_onboard.tracker import Track
        track = Track(1, 3.0, 1.5, 0.0, 0.0, 0.9, 0.0, 5.9, 30, None, True)
        rt._tracks = [track]
        now += 1.0
        spacing_s = 0.0 if kind == "backlog" else 0.02
        for k, stamp_us in enumerate((5_900_000, 5_920_000, 5_940_000)):
            rt._on_pose(Pose(stamp_us, 1.5, 1.5, 0.0), now + spacing_s * k, control=False)
        restarted = any("vehicle clock went back" in r["reason"] for r in rt.events.records)
        assert restarted == (kind == "restart"), [r["reason"] for r in rt.events.records]
        if kind == "backlog":
            rt._on_pose(Pose(6_020_000, 1.5, 1.5, 0.0), now + 0.001, control=False)
            assert rt.pose.stamp_us == 6_020_000 and rt._tracks == [track]
        else:
            assert rt.pose.stamp_us == 5_940_000 and rt._tracks == []
    finally:
        companion.close()
        vehicle.close()


def test_a_track_about_to_run_into_the_standing_rover_is_evaded_and_the_events_say_so(tmp_path):
    """The evasion layer sits between the safety layer and the link: the rover stands (a
    zero command), an obstacle seen by real scans through the tracker comes straight at
    it at 0.8 m/s; the setpoint that reaches the vehicle is the evasion's, an "evasion"
    event names the track, and once the obstacle has turned away the zero command goes
    through again with an "evasion ended" event."""
    from firmware_iface import ObstacleScan
    from iaco_onboard.runtime import State
    from test_tracker import raycast
    name = f"can:virtual:evade-{uuid.uuid4().hex[:8]}"
    link, vehicle = open_link(name, "companion"), open_link(name, "vehicle")
    try:
        rt = Runtime(link, config(), grid(), None, events_path=tmp_path / "events.jsonl")
        rover = (2.0, 1.5, 0.0)
        n = 72

        def obstacle_y(t):   # down at 0.8 m/s from y = 6.5, back up from t = 4.2 s
            return 6.5 - 0.8 * min(t, 4.2) + 0.8 * max(0.0, t - 4.2)

        def setpoint_sent():
            got = None
            while (m := vehicle.recv(0.05)) is not None:
                if isinstance(m, VelocitySetpoint):
                    got = m
            return got

        started = ended = None
        for k in range(70):
            t = 0.1 * k
            stamp = int(1_000_000 + t * 1e6)
            rt.handle(Pose(stamp, *rover))
            a, r = raycast(grid(), rover, [(2.0, obstacle_y(t), 0.45)], n_sectors=n)
            rt.handle(ObstacleScan(stamp, 0.0, 2 * math.pi / n, tuple(float(v) for v in r), 0.1, 10.0))
            rt._drive(time.monotonic(), rt.pose, 0.0, 0.0, State.WAITING, "executive")
            sp = setpoint_sent()
            kinds = [e for e in rt.events.records if e["kind"] == "evasion"]
            if started is None and kinds:
                started = (t, kinds[0], sp)
            if started is not None and any(e["reason"].startswith("evasion ended") for e in kinds):
                ended = (t, sp)
                break
        assert started is not None, "no evasion"
        t0, event, sp = started
        gap = obstacle_y(t0) - rover[1]
        # before contact, within the 2 s horizon (+0.1 s: the track's cruise speed, not the fit that dips)
        assert 0.9 < gap < 0.9 + 0.8 * (2.0 + 0.1)
        assert event["track_id"] is not None and f"track {event['track_id']}" in event["reason"]
        assert sp is not None and (sp.speed_m_s, sp.yaw_rate_rad_s) == (event["speed_m_s"], event["yaw_rate_rad_s"])
        assert (sp.speed_m_s, sp.yaw_rate_rad_s) != (0.0, 0.0)
        assert ended is not None and ended[0] > 4.2, "the evasion never ended after the obstacle turned away"
        assert ended[1] is not None and (ended[1].speed_m_s, ended[1].yaw_rate_rad_s) == (0.0, 0.0)
        assert rt.evasions >= 1
    finally:
        vehicle.close()
        link.close()


def test_the_return_the_safety_gate_stops_the_rover_for_is_what_the_executive_is_told(tmp_path):
    """A body 1 m ahead: a command to drive on is stopped by the gate ("ahead"), and the
    return it stopped for is kept (``Runtime.gate_stop_xy``, passed to the executive's
    next step: a parked obstacle it lies on blocks the path); standing still clears it."""
    from iaco_onboard.runtime import State
    from test_tracker import raycast
    name = f"can:virtual:gate-{uuid.uuid4().hex[:8]}"
    link = open_link(name, "companion")
    try:
        rt = Runtime(link, config(), grid(), None, events_path=tmp_path / "events.jsonl")
        rover, n = (2.0, 1.5, math.pi / 2), 72
        body = (2.0, 2.5, 0.45)
        stamp = 1_000_000
        rt.handle(Pose(stamp, *rover))
        a, r = raycast(grid(), rover, [body], n_sectors=n)
        rt.handle(ObstacleScan(stamp, 0.0, 2 * math.pi / n, tuple(float(v) for v in r), 0.1, 10.0))
        assert rt.gate_stop_xy is None
        rt._drive(time.monotonic(), rt.pose, 1.0, 0.0, State.DRIVING, "follower")
        assert rt.state is State.HOLDING and rt.gate_stop_xy is not None
        assert math.dist(rt.gate_stop_xy, body[:2]) == pytest.approx(body[2], abs=0.1)
        rt._drive(time.monotonic(), rt.pose, 0.0, 0.0, State.WAITING, "executive")
        assert rt.gate_stop_xy is None
    finally:
        link.close()


def test_evasion_rollouts_start_from_the_measured_yaw_rate_not_the_last_command(tmp_path):
    """The evasion layer's rollouts start from the rover's motion as the vehicle reports it
    (Velocity: forward speed and yaw rate).  Starting them from the last setpoint instead
    made an evasion's own turn command look like the rover's state a pose later: the
    nominal rollout curved clear, the evasion ended, and the next pose started it again."""
    from firmware_iface import Velocity
    name = f"can:virtual:yawrate-{uuid.uuid4().hex[:8]}"
    link, vehicle = open_link(name, "companion"), open_link(name, "vehicle")
    try:
        rt = Runtime(link, config(), grid(), None, events_path=tmp_path / "events.jsonl")
        seen = []
        rt.evasion.check = lambda pose, v, w, *rest, **kw: seen.append((v, w)) or rt.evasion.__class__.check(
            rt.evasion, pose, v, w, *rest, **kw)
        rt.handle(Pose(1_000_000, 2.0, 1.5, 0.0))
        rt.handle(ObstacleScan(1_000_000, 0.0, 2 * math.pi / 72, (10.0,) * 72, 0.1, 10.0))
        rt._last_cmd = (0.5, 1.5)                      # an evasion's turn was the last setpoint
        rt.handle(Velocity(1_000_000, 0.4, 0.0, 0.2))  # the rover has only begun to turn
        rt._evade(rt.pose, 0.5, 0.0, rt.tracker.last_scan)
        assert seen[-1] == pytest.approx((0.4, 0.2))
    finally:
        vehicle.close()
        link.close()


def test_measured_motion_ages_out_and_is_void_after_a_vehicle_restart(tmp_path):
    """The measured speed and yaw rate hold only within the pose timeout of the newest pose,
    and what was measured on a clock the vehicle left behind (a restart) is void; stragglers
    stamped by the old clock, and reordered Velocity messages, are not taken."""
    from firmware_iface import Velocity
    link = open_link(f"can:virtual:motion-{uuid.uuid4().hex[:8]}", "companion")
    try:
        rt = Runtime(link, config(), grid(), None, events_path=tmp_path / "events.jsonl")
        assert rt.measured_motion() == (None, None)
        rt.handle(Pose(50_000_000, 2.0, 1.5, 0.0))
        rt.handle(Velocity(50_000_000, 0.4, 0.0, 0.2))
        assert rt.measured_motion() == pytest.approx((0.4, 0.2))
        rt.handle(Velocity(49_990_000, 0.9, 0.0, 0.9))          # reordered: older than the one used
        assert rt.measured_motion() == pytest.approx((0.4, 0.2))
        late = 50_000_000 + int(2e6 * rt.pose_timeout_s)
        rt.handle(Pose(late, 2.0, 1.5, 0.0))                    # poses go on, no Velocity with them
        assert rt.measured_motion() == (None, None)
        rt.handle(Velocity(late, 0.3, 0.0, -0.1))
        assert rt.measured_motion() == pytest.approx((0.3, -0.1))
        rt._void_world()                                        # what a restart or a pose jump does
        assert rt.measured_motion() == (None, None)
        rt.pose = Pose(1_000_000, 2.0, 1.5, 0.0)                # the new clock (the restart detector is tested apart)
        rt.handle(Velocity(late + 20_000, 0.8, 0.0, 0.5))       # a straggler of the old clock
        assert rt.measured_motion() == (None, None)
    finally:
        link.close()


def test_after_an_evasion_the_way_back_onto_the_path_keeps_off_the_walls(tmp_path):
    """An evasion leaves the rover off its path; pure pursuit would cut straight back to it
    (campaign seed 1190 grazed a wall corner so).  The rejoin goes from where the rover is
    to the point of the path it had reached through a junction that keeps the path's body
    clearance; within REJOIN_OFF_PATH_M of it the path is left alone.  A back-out under way
    is cancelled (the executive re-decides from where the evasion left the rover), and the
    trail starts again there (backing along an evasion's arc cut into a wall: seed 1190)."""
    from iaco_onboard.grid import segment_clearance_m
    from iaco_onboard.runtime import REJOIN_OFF_PATH_M
    link = open_link(f"can:virtual:rejoin-{uuid.uuid4().hex[:8]}", "companion")
    try:
        rt = Runtime(link, config(), grid(), None, events_path=tmp_path / "events.jsonl")
        path = np.array([[1.5, 2.5], [8.5, 2.5]])
        rt.mission.active_path, rt.mission.progress_m = path.copy(), 5.0          # reached (6.5, 2.5)
        rt.mission.trail.points = [(1.5, 2.5), (3.0, 4.0), (3.5, 5.0)]    # ... and an evasion's arc
        pose = Pose(1_000_000, 3.6, 5.4, 0.0)                     # up and left of the 2 x 2 block
        assert segment_clearance_m(rt.static_grid, (3.6, 5.4), (6.5, 2.5)) == 0.0   # straight: through it
        rt._rejoin(pose)
        new = rt.mission.active_path
        assert tuple(new[0]) == (3.6, 5.4) and tuple(new[-1]) == (8.5, 2.5) and rt.mission.progress_m == 0.0
        assert rt.mission.trail.points == [(3.6, 5.4)]                    # a back-out never drives the arc
        assert len(new) > 3
        for a, b in zip(new[:-1], new[1:]):
            assert segment_clearance_m(rt.static_grid, a, b) >= rt.shaper.body_clearance_m - 1e-9, (a, b)
        rt.mission.active_path, rt.mission.progress_m = path.copy(), 5.0
        rt._rejoin(Pose(1_100_000, 6.5, 2.5 + 0.5 * REJOIN_OFF_PATH_M, 0.0))
        assert np.array_equal(rt.mission.active_path, path) and rt.mission.progress_m == 5.0
        # a back-out under way was decided from where the rover was before: cancelled
        from iaco_onboard.runtime import State
        rt.mission.retreat_path, rt.mission.resume_path, rt.state = np.array([[6.5, 2.5], [4.5, 2.5]]), path.copy(), State.RETREATING
        rt._rejoin(Pose(1_200_000, 6.5, 2.5, 0.0))
        assert rt.mission.retreat_path is None and rt.state is State.DRIVING
        assert rt.events.records[-1]["reason"].startswith("back-out cancelled by the evasion")
    finally:
        link.close()


CROSSING_MAP = """
#.....#....#........
....##..............
......#.............
....#...............
#..#................
#....####...........
.....#..#####.......
.....#..##..#....#..
......##.##.###.....
.........##.#..#....
.............##.....
....##..........#...
.............##.....
.......#......#.#...
..........#.......#.
.......#............
........#.......#...
#.................#.
..#.....#....#......
#....#..#.....##....
"""


def test_a_detour_never_leads_to_the_rovers_own_blocked_half_cell_beside_a_wall(tmp_path):
    """A crosser parked 1.1 m off the path holds the rover at the safety gate, the rover
    standing 0.65 m from a wall's corner (x 13..15, y 9..10) in a half cell the roomy detour
    grid blocks (its centre, (15.25, 8.75), lies 0.35 m from the corner).  The detour
    planner starts from that cell, so it is opened for the search, and was then taken as
    the sub-goal as well: "detour of 1 waypoints" to (15.25, 8.75), inside the 0.4 m radius
    of the rover, which grazed the wall driving to it (the campaign's `crossing` family).
    Every detour waypoint keeps the rover's body off the static map."""
    from iaco_onboard.grid import points_clearance_m
    from iaco_onboard.tracker import Track
    rows = CROSSING_MAP.strip().splitlines()
    static = OccupancyGrid(np.array([[ch == "#" for ch in r] for r in rows]), 1.0)
    link = open_link(f"can:virtual:sub-{uuid.uuid4().hex[:8]}", "companion")
    try:
        rt = Runtime(link, config(), static, (18.5, 16.5), events_path=tmp_path / "events.jsonl")
        path = [(14.5, 8.5), (13.5, 8.5), (12.5, 8.5), (11.5, 8.5), (10.5, 8.5), (9.5, 8.5), (8.5, 8.5),
                (7.207, 8.793), (6.5, 9.5), (5.5, 10.5), (4.5, 11.5), (4.5, 15.5), (17.5, 15.5), (18.5, 16.5)]
        trail = [(15.497, 8.545), (15.489, 8.677), (15.478, 8.881), (15.467, 9.09), (15.469, 9.306),
                 (15.509, 9.407), (15.515, 9.203), (15.499, 8.988), (15.482, 8.88)]
        parked = Track(3, 15.392, 7.492, -0.126, -0.002, 0.8, 0.126, 63.3, 534, None, True, 10.0, 0.495, (),
                       False, None, 58.7, 0.0, (), 0.0)
        d = rt.executive.step(63.3, 15.495, 8.581, path, rt.grid, [parked], trail_xy=trail,
                              measured_speed_m_s=0.0, gate_stop_xy=(15.466, 7.886))
        assert rt.executive.detour_plans >= 1, d.reason        # the detour planner was asked
        radius = 0.5 * rt.cfg.vehicle.rover_diameter_m
        for wp in d.detour_xy:
            assert points_clearance_m(static, np.asarray([wp]), 1.0)[0] >= radius, (wp, d.reason)
    finally:
        link.close()
