"""HIL faults: ``iaco-sim`` and ``iaco-onboard`` as two OS processes, with the link or a
process broken on purpose.

Each test drives the real programs (the same commands :func:`sim.hil.run_hil` uses) and
ends on the sim's ground truth: no contact, and the mission's state accounted for (the
planner's exit code and summary, the sim's report).  Where the processes must be
killed, paused or restarted mid-run the test starts them itself; where the wire has to be
watched or impaired, :mod:`relay` sits between them on 127.0.0.1.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from iaco_onboard.scenario import load_mission
from sim.hil import REPO, _bin, _stop, free_port

sys.path.insert(0, str(Path(__file__).resolve().parent))
from relay import TO_PLANNER, TO_SIM, UdpRelay  # noqa: E402

pytestmark = [pytest.mark.hil, pytest.mark.needs_shared_maps]  # STATIC_G1 reads ../shared

SCENARIOS = REPO / "configs" / "scenarios"
STATIC_G1 = SCENARIOS / "static_g1.toml"
PAPER_DIAG20 = REPO / "configs" / "maps" / "paper_diag20.txt"
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}

SETPOINT_TIMEOUT_S = 3.0      # ArduPilot Rover's fixed GUIDED timeout (Rover/mode_guided.cpp), the sim's ardupilot profile
MAX_SETPOINT_LEAD_S = 0.1     # [world].max_setpoint_lead_s
ROVER_ACCEL_M_S2 = 2.0        # [world.rover].max_accel_m_s2
POSE_TIMEOUT_S = 0.5          # configs/onboard.toml [link].pose_timeout_s
VEHICLE_TIMEOUT_S = 3.0       # configs/onboard.toml [link].vehicle_timeout_s
SIGNING_EPOCH_UNIX_S = 1420070400
SPIN_MASK = 0x05E7            # what the planner sends: vx + yaw rate


# ----------------------------------------------------------------------------- processes
@dataclass
class Proc:
    popen: subprocess.Popen
    log: Path
    events: Path | None = None
    report: Path | None = None

    def read_events(self) -> list[dict]:
        out = []
        try:
            for line in self.events.read_text().splitlines():
                if line.strip():
                    out.append(json.loads(line))
        except (OSError, ValueError, AttributeError):
            pass
        return out

    def read_report(self) -> dict:
        try:
            return json.loads(self.report.read_text())
        except (OSError, ValueError, AttributeError):
            return {}

    def tail(self, n: int = 25) -> str:
        try:
            return "\n".join(self.log.read_text().splitlines()[-n:])
        except OSError:
            return "(no log)"


class Procs:
    """Starts the two programs into one directory and stops whatever is left at teardown."""

    def __init__(self, out: Path):
        self.out = out
        self.all: list[Proc] = []

    def planner(self, link: str, tag: str = "planner", scenario: Path = STATIC_G1, extra: list[str] = ()) -> Proc:
        events = self.out / f"{tag}.events.jsonl"
        log = self.out / f"{tag}.log"
        cmd = _bin("iaco-onboard") + ["--link", link, "--scenario", str(scenario), "--engage", "--no-rerun",
                                      "--events", str(events), *extra]
        p = Proc(subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=ENV), log, events=events)
        self.all.append(p)
        return p

    def sim(self, link: str, tag: str = "sim", scenario: Path = STATIC_G1, extra: list[str] = ()) -> Proc:
        report = self.out / f"{tag}.report.json"
        log = self.out / f"{tag}.log"
        cmd = _bin("iaco-sim") + ["--scenario", str(scenario), "--link", link, "--speed", "max",
                                  "--report", str(report), *extra]
        p = Proc(subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=ENV), log, report=report)
        self.all.append(p)
        return p

    def close(self) -> None:
        for p in reversed(self.all):
            if p.popen.poll() is None:
                try:
                    p.popen.send_signal(signal.SIGCONT)  # a paused sim cannot handle SIGTERM
                except OSError:
                    pass
            _stop(p.popen, 3.0)


@pytest.fixture
def procs(tmp_path):
    ps = Procs(tmp_path)
    yield ps
    ps.close()


def _why(*ps: Proc) -> str:
    return "".join(f"\n--- {p.log.name} ---\n{p.tail()}" for p in ps)


def wait_for(pred, timeout_s: float, what: str, *watch: Proc, poll_s: float = 0.02):
    """Poll ``pred()`` until it returns something truthy (returned) or fail after
    ``timeout_s`` of wall time (or when a watched process dies first)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        for p in watch:
            if p.popen.poll() is not None:
                v = pred()
                if v:
                    return v
                pytest.fail(f"{p.log.name} exited ({p.popen.returncode}) while waiting for {what}{_why(*watch)}")
        time.sleep(poll_s)
    pytest.fail(f"timed out after {timeout_s} s waiting for {what}{_why(*watch)}")


def wait_exit(p: Proc, timeout_s: float, *others: Proc) -> int:
    try:
        return p.popen.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{p.log.name} still running after {timeout_s} s{_why(p, *others)}")


def terminate(p: Proc, timeout_s: float = 10.0) -> int:
    """SIGTERM (the sim then writes its report) and wait."""
    if p.popen.poll() is None:
        p.popen.send_signal(signal.SIGTERM)
    return wait_exit(p, timeout_s)


def engaged(p: Proc):
    """The planner's 'vehicle GUIDED, armed' event (the rover is about to drive)."""
    def pred():
        return next((e for e in p.read_events() if e.get("mode") == "GUIDED" and e.get("armed")), None)
    return pred


def reasons(events: list[dict], kind: str | None = None) -> list[str]:
    return [e.get("reason", "") for e in events if kind is None or e.get("kind") == kind]


def assert_reached(planner: Proc, report: dict, *others: Proc) -> None:
    """The end state of every mission here: the planner exited 0 with its summary, the
    sim's ground truth says goal reached and no contact."""
    why = _why(planner, *others)
    assert report, f"no sim report{why}"
    assert planner.popen.returncode == 0, f"planner exit {planner.popen.returncode}{why}"
    summary = [e for e in planner.read_events() if e.get("kind") == "summary"]
    assert summary and summary[-1]["exit_code"] == 0, f"no clean summary: {summary}{why}"
    assert report["reached_goal"], f"goal not reached ({report.get('end_reason')}){why}"
    assert report["collisions"] == [], f"contacts: {report['collisions']}{why}"


# ----------------------------------------------------------------------------- wire decoding
class Tap:
    """Incremental decoder of what a relay recorded in one direction."""

    def __init__(self, relay: UdpRelay, direction: str):
        self.relay, self.direction = relay, direction
        self.parser = mav2.MAVLink(None, 0, 0)
        self.parser.robust_parsing = True
        self.i = 0
        self.msgs: list[tuple[float, object]] = []

    def update(self) -> list[tuple[float, object]]:
        log = self.relay.log
        n = len(log)
        new = []
        for t, d, data in log[self.i:n]:
            if d != self.direction:
                continue
            try:
                ms = self.parser.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - injected garbage is recorded too
                ms = []
            new.extend((t, m) for m in ms if m.get_type() != "BAD_DATA")
        self.i = n
        self.msgs.extend(new)
        return new

    def of(self, mtype: str, src: tuple[int, int] | None = None) -> list[tuple[float, object]]:
        self.update()
        return [(t, m) for t, m in self.msgs if m.get_type() == mtype
                and (src is None or (m.get_srcSystem(), m.get_srcComponent()) == src)]


def setpoints(tap: Tap) -> list[tuple[float, object]]:
    """Velocity setpoints the planner (1, 195) sent, with the wall time the relay saw them."""
    return [(t, m) for t, m in tap.of("SET_POSITION_TARGET_LOCAL_NED", (1, 195)) if m.type_mask == SPIN_MASK]


def positions(tap: Tap) -> list[tuple[float, float, float, float]]:
    """(sim time s, x_m, y_m, speed m/s) from the sim's LOCAL_POSITION_NED (NED: x north = map y)."""
    return [(m.time_boot_ms / 1e3, m.y, m.x, math.hypot(m.vx, m.vy)) for _, m in tap.of("LOCAL_POSITION_NED", (1, 1))]


def assert_no_motion_between(tap: Tap, t0: float, t1: float, what: str) -> int:
    sps = [(t, m) for t, m in setpoints(tap) if t0 <= t <= t1]
    moving = [(round(t - t0, 3), m.vx, m.yaw_rate) for t, m in sps if m.vx != 0.0 or m.yaw_rate != 0.0]
    assert not moving, f"motion setpoints while {what}: {moving[:10]}"
    return len(sps)


# ----------------------------------------------------------------------------- 1. lossy link
def test_lossy_link_drops_duplicates_reorders_and_delays_yet_reaches_goal(procs):
    """20 % loss each way, 5 % duplicates, uniform 0-50 ms delay (so reordering), seeded.

    The rover must get there without seeing obstacles that are not there: each pose carries
    the heading of its own instant and each scan is projected from the pose at its stamp
    (a heading or pose 50 ms off on a turning rover puts wall returns in free space, and the
    planner waited for such phantom tracks — once for 288 s of vehicle time).  This map has
    no moving obstacle, so every decision about a track is a phantom's."""
    planner_port = free_port()
    with UdpRelay(planner_port, drop=0.2, dup=0.05, max_delay_s=0.05, seed=20250606) as relay:
        planner = procs.planner(f"udp:127.0.0.1:{planner_port}")
        time.sleep(0.2)
        sim = procs.sim(f"udpout:127.0.0.1:{relay.port}")
        wait_exit(planner, 90.0, sim)
        terminate(sim)
        stats = dict(relay.stats)
    report = sim.read_report()
    assert_reached(planner, report, sim)
    for direction, st in stats.items():  # the impairment really happened, both ways
        assert st.received > 500, (direction, st)
        assert 0.15 < st.dropped / st.received < 0.25, (direction, st)
        assert st.duplicated > 0 and st.reordered > 0, (direction, st)
    # no lost state: a reordered or duplicated pose is not a vehicle restart
    events = planner.read_events()
    restarts = [e["t_s"] for e in events if "clock went back" in e.get("reason", "")]
    assert restarts == [], f"late or duplicated poses were taken for a vehicle restart at vehicle t = {restarts} s"
    phantoms = [e["reason"] for e in events if e.get("kind") == "decision" and "track" in e.get("reason", "")]
    assert phantoms == [], f"decisions about obstacles that are not there: {phantoms[:5]}"
    summary = [e for e in events if e.get("kind") == "summary"][-1]
    # (at the 40 Hz stock Rover grants about 0.2-0.3 of the used count are dropped; docs/design/ardupilot.md)
    assert summary["scans_used"] > 150 and summary["scans_dropped"] < summary["scans_used"], summary


# ----------------------------------------------------------------------------- 2. planner killed
def test_planner_killed_vehicle_fails_safe_then_restarted_planner_replans_and_finishes(procs):
    planner_port = free_port()
    mission = load_mission(STATIC_G1)
    with UdpRelay(planner_port, record=True) as relay:
        to_sim, to_planner = Tap(relay, TO_SIM), Tap(relay, TO_PLANNER)
        p1 = procs.planner(f"udp:127.0.0.1:{planner_port}", tag="planner1")
        time.sleep(0.2)
        sim = procs.sim(f"udpout:127.0.0.1:{relay.port}", extra=["--no-exit-on-goal"])
        wait_for(engaged(p1), 30.0, "the vehicle to be engaged", p1, sim)
        # drive until the rover is well under way (and far from the goal), then kill the
        # planner while its newest setpoint commands > 0.5 m/s (body vx): the vehicle holds
        # that setpoint until its timeout, so the failsafe must stop a moving rover (at
        # --speed max a fixed wall delay here is seconds of vehicle time: maybe at a corner)
        wait_for(lambda: any(s > 0.5 for *_, s in positions(to_planner)), 20.0, "the rover to move", p1, sim)
        wait_for(lambda: (sps := setpoints(to_sim)) and sps[-1][1].vx > 0.5, 20.0, "a fast setpoint", p1, sim)
        t_kill = time.monotonic()
        p1.popen.kill()  # SIGKILL of the supervisor (it owns the link): no stop setpoint, nothing
        p1.popen.wait(timeout=5.0)
        last_sp_ms = max(m.time_boot_ms for t, m in setpoints(to_sim) if t <= t_kill)

        # the vehicle is on its own: it must fail safe and stand still
        def stopped():
            hb = [m for t, m in to_planner.of("HEARTBEAT", (1, 1)) if t > t_kill]
            pos = [p for p in positions(to_planner) if p[0] * 1e3 > last_sp_ms + (SETPOINT_TIMEOUT_S + 1.0) * 1e3]
            return any(m.system_status == mav2.MAV_STATE_CRITICAL for m in hb) and len(pos) > 20
        wait_for(stopped, 30.0, "the vehicle's failsafe", sim)
        # the loop child went with its supervisor (it lost the link's other end)
        wait_for(lambda: not [ln for ln in os.popen("ps -eo args").read().splitlines()
                              if f"udp:127.0.0.1:{planner_port}" in ln and "--loop-fd" in ln], 10.0,
                 "the orphaned loop to exit", sim)
        # the dead planner's last setpoints may have reached the relay thread after the kill
        last_sp_ms = max(m.time_boot_ms for t, m in setpoints(to_sim))
        p2 = procs.planner(f"udp:127.0.0.1:{planner_port}", tag="planner2")
        wait_exit(p2, 90.0, sim)
        terminate(sim)
    report = sim.read_report()
    assert_reached(p2, report, sim)
    # (a failsafe at standstill may come and go while the vehicle is being engaged, before
    # the 50 Hz telemetry starts: setpoints echo 1 Hz pose stamps; harmless, not this test)
    early = [e for e in report["failsafe_events"] if e["start_s"] < last_sp_ms / 1e3]
    assert all(e["speed_at_start_m_s"] < 0.05 and e["end_s"] is not None for e in early), early
    after = [e for e in report["failsafe_events"] if e["start_s"] >= last_sp_ms / 1e3]
    # the same harmless standstill blips may come while planner2 engages the vehicle (seen on a
    # loaded, slow machine): every failsafe after the kill but the first is at standstill and clears
    # (and once planner2 is done, the sim, still GUIDED at the goal, times out at a standstill)
    last_sp2_s = max(m.time_boot_ms for t, m in setpoints(to_sim)) / 1e3
    assert after and all(e["speed_at_start_m_s"] < 0.05 and (e["end_s"] is not None or e["start_s"] >= last_sp2_s)
                         for e in after[1:]), after
    fs = after[0]
    # it fired on its own, one setpoint timeout after the last setpoint the dead planner sent
    # (that setpoint arrived at most max_setpoint_lead_s after its stamp, by the lockstep)
    lag = fs["start_s"] - last_sp_ms / 1e3
    assert SETPOINT_TIMEOUT_S - 0.02 <= lag <= SETPOINT_TIMEOUT_S + MAX_SETPOINT_LEAD_S + 0.05, (lag, fs)
    assert fs["speed_at_start_m_s"] > 0.3, f"the rover was not moving when the failsafe fired: {fs}"
    assert fs["end_s"] is not None and fs["end_s"] > fs["start_s"], f"failsafe never cleared by planner2: {fs}"
    # ... and the rover came to a stand within its braking time and stayed there until planner2
    brake_s = fs["speed_at_start_m_s"] / ROVER_ACCEL_M_S2
    during = [p for p in positions(to_planner) if fs["start_s"] <= p[0] <= fs["end_s"]]
    still = [p for p in during if p[0] >= fs["start_s"] + brake_s + 0.05]
    assert len(still) > 20, f"too few pose samples while failed safe: {len(still)}"
    assert max(s for *_, s in still) < 1e-3, [p for p in still if p[3] >= 1e-3][:5]
    xy = np.array([(x, y) for _, x, y, _ in still])
    assert np.ptp(xy, axis=0).max() < 1e-3, "the rover crept while failed safe"
    coast = math.dist(during[0][1:3], xy[0])
    assert coast <= fs["speed_at_start_m_s"] ** 2 / (2 * ROVER_ACCEL_M_S2) + 0.05, coast
    # planner2 planned from where the rover stood, not from the scenario's start
    plans = [e for e in p2.read_events() if e.get("kind") == "plan"]
    assert len(plans) == 1, plans
    here = list(mission.grid.xy_to_cell(*xy[-1]))
    assert plans[0]["start_cell"] == here, (plans[0], xy[-1])
    assert here != list(mission.grid.xy_to_cell(*report["start_xy_m"])), "killed before the rover left its start"


# ----------------------------------------------------------------------------- 3. vehicle silent / restarted
def test_vehicle_silent_planner_holds_without_motion_and_resumes(procs):
    planner_port = free_port()
    with UdpRelay(planner_port, record=True) as relay:
        to_sim, to_planner = Tap(relay, TO_SIM), Tap(relay, TO_PLANNER)
        planner = procs.planner(f"udp:127.0.0.1:{planner_port}")
        time.sleep(0.2)
        sim = procs.sim(f"udpout:127.0.0.1:{relay.port}")
        wait_for(engaged(planner), 30.0, "the vehicle to be engaged", planner, sim)
        wait_for(lambda: any(s > 0.5 for *_, s in positions(to_planner)), 20.0, "the rover to move", planner, sim)
        sim.popen.send_signal(signal.SIGSTOP)
        t_stop = time.monotonic()
        stop_vehicle_s = positions(to_planner)[-1][0]   # the vehicle's clock when it went silent
        time.sleep(VEHICLE_TIMEOUT_S + 0.7)  # past both the pose and the heartbeat timeouts
        t_cont = time.monotonic()
        sim.popen.send_signal(signal.SIGCONT)
        wait_exit(planner, 90.0, sim)
        wait_exit(sim, 30.0, planner)
        n = assert_no_motion_between(to_sim, t_stop + POSE_TIMEOUT_S + 0.1, t_cont, "the vehicle was silent")
    assert n >= 10 * (t_cont - t_stop - POSE_TIMEOUT_S - 0.1), f"the planner stopped streaming zeros ({n})"
    assert_reached(planner, sim.read_report(), sim)
    events = planner.read_events()
    texts = reasons(events, "event")
    assert any(r.startswith("holding: pose stale") for r in texts), texts
    assert any(r.startswith("holding: vehicle heartbeat lost") for r in texts), texts
    assert any(r.startswith("resumed after:") for r in texts), texts
    # motion only after the vehicle was heard again
    first_back = min(t for t, _ in to_planner.of("LOCAL_POSITION_NED", (1, 1)) if t > t_cont)
    assert_no_motion_between(to_sim, t_stop + POSE_TIMEOUT_S + 0.1, first_back, "waiting for the vehicle")
    # a hold is one episode: announcing it once per reason is enough
    # the holds of this silence (a startup "pose stale" hold, README known limits, is not one)
    holds = [e["reason"] for e in events
             if e.get("reason", "").startswith("holding:") and e.get("t_s", -1.0) >= stop_vehicle_s - 0.2]
    radio = [m.text for t, m in to_sim.of("STATUSTEXT", (1, 195)) if t_stop <= t <= t_cont and m.text.startswith("holding:")]
    # once per cause: the scans' age (10 Hz lidar) may reach its timeout before the pose's does
    # (and "pose stale" again when the heartbeat comes back before the poses)
    causes = [h.split("(")[0].strip() for h in holds]
    assert len(holds) <= 4 and all(causes.count(c) <= 2 for c in causes), \
        f"{len(holds)} 'holding:' events for one silence: {holds[:5]}"
    assert len(radio) <= 4, f"{len(radio)} hold STATUSTEXTs sent for one silence"


def test_vehicle_restarted_planner_detects_it_replans_from_the_new_pose_and_finishes(procs):
    """Expected (runtime.py): a vehicle clock that goes back > 1 s = a restart: tracks and
    executive reset, the goal re-planned from the pose the new vehicle reports, the vehicle
    re-engaged (the new one boots in HOLD, disarmed), and the mission finished."""
    planner_port = free_port()
    with UdpRelay(planner_port, record=True) as relay:
        to_sim, to_planner = Tap(relay, TO_SIM), Tap(relay, TO_PLANNER)
        planner = procs.planner(f"udp:127.0.0.1:{planner_port}")
        time.sleep(0.2)
        sim1 = procs.sim(f"udpout:127.0.0.1:{relay.port}", tag="sim1")
        wait_for(engaged(planner), 30.0, "the vehicle to be engaged", planner, sim1)
        wait_for(lambda: any(s > 0.5 for *_, s in positions(to_planner)), 20.0, "the rover to move", planner, sim1)
        # well under way (a startup "pose stale" hold may stop it for seconds after its first move)
        # and far enough into vehicle time that the new vehicle's clock goes back > 1 s
        def under_way() -> bool:
            p = positions(to_planner)
            return bool(p) and p[-1][0] > 3.0 and math.dist(p[0][1:3], p[-1][1:3]) > 1.5
        wait_for(under_way, 30.0, "1.5 m driven and 3 s of vehicle time", planner, sim1)
        terminate(sim1)
        t_dead = time.monotonic()
        time.sleep(1.0)
        n_before = len(to_planner.of("LOCAL_POSITION_NED", (1, 1)))
        sim2 = procs.sim(f"udpout:127.0.0.1:{relay.port}", tag="sim2")
        wait_exit(planner, 90.0, sim2)
        terminate(sim2)
    r1, r2 = sim1.read_report(), sim2.read_report()
    assert r1 and r1["collisions"] == [] and not r1["reached_goal"], r1.get("end_reason")
    assert r1["distance_m"] > 1.0, "sim1 stopped before the rover drove"
    assert_reached(planner, r2, sim2)
    events = planner.read_events()
    texts = reasons(events)
    assert any("vehicle clock went back" in r for r in texts), texts
    plans = [e for e in events if e.get("kind") == "plan"]
    assert len(plans) == 2, [p["reason"] for p in plans]
    mission = load_mission(STATIC_G1)
    assert plans[1]["start_cell"] == list(mission.grid.xy_to_cell(*r2["start_xy_m"])), plans[1]
    assert sum(1 for e in events if e.get("mode") == "GUIDED" and e.get("armed")) == 2, "not re-engaged"
    first_new = to_planner.of("LOCAL_POSITION_NED", (1, 1))[n_before][0]
    assert_no_motion_between(to_sim, t_dead + POSE_TIMEOUT_S + 0.1, first_new, "no vehicle was there")


# ----------------------------------------------------------------------------- 4. corrupt / spoofed
KEY = bytes(range(7, 39))


def _packer(sysid: int, compid: int, key: bytes | None = None, link_id: int = 7):
    m = mav2.MAVLink(None, sysid, compid)
    if key is not None:
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.link_id = link_id
        m.signing.timestamp = int((time.time() - SIGNING_EPOCH_UNIX_S) * 1e5)
    return m


class Injector(threading.Thread):
    """Puts hostile datagrams on the wire from the relay's sockets (so they come from the
    addresses each side takes for its peer) until stopped."""

    def __init__(self, relay: UdpRelay, tap: Tap, signing: bool, goal_xy: tuple[float, float],
                 stop_within_m: float = 3.0, seed: int = 4):
        super().__init__(daemon=True)
        self.relay, self.tap, self.signing = relay, tap, signing
        self.goal_xy, self.stop_within_m = goal_xy, stop_within_m
        self.rng = np.random.default_rng(seed)
        self.halt = threading.Event()
        self.finished = False   # stopped by itself near the goal (so the sim polled every frame sent)
        self.counts: dict[str, int] = {}
        self.as_planner = _packer(1, 195)                 # unsigned, as the companion
        self.as_vehicle = _packer(1, 1)                   # unsigned, as the autopilot
        self.signed_planner = _packer(1, 195, KEY) if signing else None   # right key, own stream
        self.wrong_key = _packer(1, 195, bytes(32)) if signing else None

    def _count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def _send(self, direction: str, kind: str, data: bytes) -> None:
        self.relay.inject(direction, data)
        self._count(f"{direction}:{kind}")

    def _near_goal(self) -> bool:
        for _, m in reversed(self.tap.msgs[-20:]):
            if m.get_type() == "LOCAL_POSITION_NED":
                return math.dist((m.y, m.x), self.goal_xy) < self.stop_within_m
        return False

    def _now_ms(self) -> int:
        """The vehicle clock as last seen on the wire (injected frames look current)."""
        for _, m in reversed(self.tap.msgs[-20:]):
            if m.get_type() == "LOCAL_POSITION_NED":
                return int(m.time_boot_ms)
        return 0

    def _garbage(self) -> bytes:
        data = bytearray(self.rng.integers(0, 256, int(self.rng.integers(1, 300)), np.uint8).tobytes())
        data[0] = 0xFD if self.rng.random() < 0.5 else data[0]  # half of it starts like a MAVLink 2 frame
        return bytes(data)

    def _sp(self, packer, ms: int, vx: float, rate: float) -> bytes:
        return packer.set_position_target_local_ned_encode(ms, 1, 1, mav2.MAV_FRAME_BODY_NED, SPIN_MASK, 0, 0, 0,
                                                           vx, 0, 0, 0, 0, 0, 0, rate).pack(packer)

    def run(self) -> None:
        i = 0
        while not self.halt.is_set():
            self.tap.update()
            if self._near_goal():
                self.finished = True
                return
            ms = self._now_ms()
            spin = self._sp(self.as_planner, ms, 1.0, 1.5)   # what a spoof would want: full speed, spinning
            # every round, one of each toward the sim ...
            self._send(TO_SIM, "garbage", self._garbage())
            self._send(TO_SIM, "truncated", spin[: int(self.rng.integers(1, len(spin) - 1))])
            broken = bytearray(spin)
            broken[-1] ^= 0x5A                                  # CRC (unsigned frame: the last two bytes)
            self._send(TO_SIM, "bad_crc", bytes(broken))
            vx, rate = [(math.nan, 0.0), (1e6, 0.0), (0.5, math.inf), (-80.0, 0.0), (0.5, 50.0)][i % 5]
            # out-of-range / NaN values, signed with the right key when signing is on
            self._send(TO_SIM, "out_of_range_sp", self._sp(self.signed_planner or self.as_planner, ms, vx, rate))
            if self.signing:
                self._send(TO_SIM, "unsigned_spoof_sp", spin)   # the spoof: valid-looking, unsigned
                self._send(TO_SIM, "wrong_key_sp", self._sp(self.wrong_key, ms, 1.0, -1.5))
            # ... and toward the planner (as the autopilot, 1/1)
            v = self.as_vehicle
            self._send(TO_PLANNER, "garbage", self._garbage())
            f = v.local_position_ned_encode(ms, 3.0, 3.0, 0, 0, 0, 0).pack(v)
            self._send(TO_PLANNER, "truncated", f[: int(self.rng.integers(1, len(f) - 1))])
            self._send(TO_PLANNER, "nan_attitude", v.attitude_encode(ms, 0, 0, math.nan, 0, 0, math.inf).pack(v))
            self._send(TO_PLANNER, "nan_position",
                       v.local_position_ned_encode(ms, math.nan, math.inf, 0, math.nan, 0, 0).pack(v))
            # an obstacle scan in a frame nobody may use, with an infinite increment
            self._send(TO_PLANNER, "bad_scan", v.obstacle_distance_encode(
                ms * 1000, 0, [100] * 72, 5, 10, 800, math.inf, 0.0, mav2.MAV_FRAME_LOCAL_NED).pack(v))
            if self.signing and i % 10 == 0:  # unsigned spoofs of the vehicle: a reboot, a disarm
                self._send(TO_PLANNER, "unsigned_spoof_pose", v.local_position_ned_encode(
                    1000, 0.5, 0.5, 0, 0, 0, 0).pack(v))
                self._send(TO_PLANNER, "unsigned_spoof_heartbeat", v.heartbeat_encode(
                    mav2.MAV_TYPE_GROUND_ROVER, mav2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, mav2.MAV_STATE_STANDBY).pack(v))
            i += 1
            time.sleep(0.005)


@pytest.mark.parametrize("signing", [False, True], ids=["unsigned", "signed"])
def test_corrupt_out_of_range_and_spoofed_messages_are_refused(procs, tmp_path, signing):
    planner_port = free_port()
    extra = []
    if signing:
        keyfile = tmp_path / "mavlink.key"
        keyfile.write_text(KEY.hex())
        extra = ["--signing-key", str(keyfile)]
    with UdpRelay(planner_port, record=True) as relay:
        to_planner = Tap(relay, TO_PLANNER)
        planner = procs.planner(f"udp:127.0.0.1:{planner_port}", extra=extra)
        time.sleep(0.2)
        sim = procs.sim(f"udpout:127.0.0.1:{relay.port}", extra=extra)
        wait_for(engaged(planner), 30.0, "the vehicle to be engaged", planner, sim)
        inj = Injector(relay, to_planner, signing, load_mission(STATIC_G1).goal_xy_m)
        inj.start()
        try:
            wait_exit(planner, 90.0, sim)
        finally:
            inj.halt.set()
            inj.join(timeout=2.0)
        wait_exit(sim, 30.0)
    report = sim.read_report()
    assert_reached(planner, report, sim)
    assert inj.finished, "the injector was still running at the end: the counts below would race the sim's exit"
    c = {k: v for k, v in inj.counts.items() if k.startswith(TO_SIM)}
    c = {k.split(":", 1)[1]: v for k, v in c.items()}
    assert c.get("out_of_range_sp", 0) >= 50, inj.counts
    health = report["link_health"]
    # every hostile frame sent toward the sim is accounted for as refused; none became a setpoint
    if not signing:
        assert health["bad_frames"] >= c["truncated"] + c["bad_crc"] + c["out_of_range_sp"], (health, inj.counts)
    else:
        assert c["unsigned_spoof_sp"] >= 50, inj.counts
        # unsigned, wrongly signed and unsigned-with-broken-CRC frames fail the signature check
        assert health["rejected"] >= c["unsigned_spoof_sp"] + c["wrong_key_sp"], (health, inj.counts)
        # the out-of-range ones signed with the right key pass it and are caught by the range check
        assert health["bad_frames"] >= c["truncated"] + c["out_of_range_sp"], (health, inj.counts)
        events = planner.read_events()
        texts = reasons(events)
        assert not any("clock went back" in r for r in texts), "an unsigned spoofed pose was believed"
        disarmed = [e for e in events if e.get("kind") == "event" and e.get("armed") is False]
        # the spoof says HOLD, disarmed; engaging may show GUIDED before armed (SET_MODE and ARM
        # relayed by the supervisor can land in two sim steps)
        spoofed = [e for e in disarmed[1:] if e.get("mode") != "GUIDED"]
        assert disarmed and spoofed == [], \
            f"an unsigned spoofed heartbeat was believed: {disarmed}"
    # the vehicle surfaced no more setpoints than the planner itself sent (the relay saw them all;
    # injected frames bypass its log): hundreds of hostile ones were injected, none got through
    sent = len(setpoints(Tap(relay, TO_SIM)))
    assert report["setpoints_received"] <= sent, (report["setpoints_received"], sent, inj.counts)


# ----------------------------------------------------------------------------- 5. bad inputs
def _run(cmd: list[str], timeout_s: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=ENV, cwd=str(REPO))


def _one_line_error(res: subprocess.CompletedProcess, prog: str, *words: str) -> None:
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got:\n{res.stderr}"
    assert lines[0].startswith(f"{prog}: "), lines[0]
    for w in words:
        assert w.lower() in lines[0].lower(), (w, lines[0])


def _scenario_text(base: Path, **world) -> str:
    """A scenario's TOML with the map path made absolute and [world] keys replaced."""
    text = base.read_text()
    mission = load_mission(base)
    out = []
    for line in text.splitlines():
        key = line.split("=")[0].strip()
        if key == "map":
            line = f'map = "{mission.map_path}"'
        elif key in world:
            line = f"{key} = {world[key]}"
        out.append(line)
    return "\n".join(out) + "\n"


@pytest.fixture
def bad_files(tmp_path):
    d = tmp_path / "bad"
    d.mkdir()
    (d / "garbage.txt").write_text("0 0 1\n0 2 0\n")
    (d / "ragged.txt").write_text("0 0 0\n0 0\n")
    (d / "binary.txt").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00")
    (d / "a_directory.txt").mkdir()
    (d / "broken.toml").write_text("[mission\nmap = \n")
    (d / "no_mission.toml").write_text("[world]\nseed = 1\n")
    (d / "map_missing.toml").write_text(_scenario_text(STATIC_G1).replace(
        str(load_mission(STATIC_G1).map_path), str(d / "nope.txt")))
    obstacle = int(np.flatnonzero(load_mission(STATIC_G1).grid.occupied.ravel())[0]) + 1
    (d / "goal_in_obstacle.toml").write_text(_scenario_text(STATIC_G1, goal_cell=obstacle))
    (d / "goal_off_map.toml").write_text(_scenario_text(STATIC_G1, goal_cell=401))
    (d / "start_in_obstacle.toml").write_text(_scenario_text(STATIC_G1, start_cell=obstacle))
    (d / "start_off_map.toml").write_text(_scenario_text(STATIC_G1, start_cell=0))
    (d / "key_short.key").write_text("abcd")
    return d


PLANNER_BAD = [
    # (id, args, exit code, words the one-line error must contain)
    ("map-missing", ["--map", "{d}/nope.txt"], 2, ["nope.txt", "not found"]),
    ("map-directory", ["--map", "{d}/a_directory.txt"], 2, ["a_directory.txt", "directory"]),
    ("map-binary", ["--map", "{d}/binary.txt"], 2, ["binary.txt", "UTF-8"]),
    ("map-bad-cell", ["--map", "{d}/garbage.txt"], 2, ["garbage.txt:2", "'2'"]),
    ("map-ragged", ["--map", "{d}/ragged.txt"], 2, ["ragged.txt:2", "cells"]),
    ("scenario-missing", ["--scenario", "{d}/nope.toml"], 2, ["nope.toml", "not found"]),
    ("scenario-broken-toml", ["--scenario", "{d}/broken.toml"], 2, ["broken.toml", "invalid TOML"]),
    ("scenario-no-mission", ["--scenario", "{d}/no_mission.toml"], 2, ["no_mission.toml", "[mission]"]),
    ("scenario-map-missing", ["--scenario", "{d}/map_missing.toml"], 2, ["map_missing.toml", "nope.txt", "not found"]),
    ("goal-in-obstacle", ["--scenario", "{d}/goal_in_obstacle.toml"], 2, ["goal_in_obstacle.toml", "obstacle"]),
    ("goal-off-map", ["--scenario", "{d}/goal_off_map.toml"], 2, ["goal_off_map.toml", "goal_cell"]),
    ("goal-xy-off-map", ["--map", str(PAPER_DIAG20), "--goal", "25,-3"], 2, ["goal", "outside the map"]),
    ("goal-xy-in-obstacle", ["--map", str(PAPER_DIAG20), "--goal", "8.5,17.5"], 2, ["goal", "obstacle"]),
    ("goal-not-a-pair", ["--map", str(PAPER_DIAG20), "--goal", "north"], 2, ["--goal", "X,Y"]),
    ("goal-cell-out-of-range", ["--map", str(PAPER_DIAG20), "--goal-cell", "401"], 2, ["--goal-cell", "401"]),
    ("signing-key-missing", ["--map", str(PAPER_DIAG20), "--signing-key", "{d}/none.key"], 2, ["none.key", "not found"]),
    ("signing-key-short", ["--map", str(PAPER_DIAG20), "--signing-key", "{d}/key_short.key"], 2, ["32 bytes"]),
    ("link-string-bogus", ["--map", str(PAPER_DIAG20), "--link", "bogus:1"], 2, ["bogus:1"]),
    ("link-port-bogus", ["--map", str(PAPER_DIAG20), "--link", "udp:127.0.0.1:notaport"], 2, ["notaport"]),
]


@pytest.mark.parametrize("args,code,words", [pytest.param(*c[1:], id=c[0]) for c in PLANNER_BAD])
def test_planner_bad_input_one_line_error_and_exit_code(bad_files, args, code, words):
    args = [a.replace("{d}", str(bad_files)) for a in args]
    link = ["--link", f"udp:127.0.0.1:{free_port()}"] if "--link" not in args else []
    res = _run(_bin("iaco-onboard") + link + args + ["--no-rerun"])
    assert res.returncode == code, f"exit {res.returncode}, expected {code}; stderr:\n{res.stderr}"
    _one_line_error(res, "iaco-onboard", *words)


SIM_BAD = [
    ("scenario-missing", ["--scenario", "{d}/nope.toml"], 2, ["nope.toml", "not found"]),
    ("scenario-directory", ["--scenario", "{d}/a_directory.txt"], 2, ["a_directory.txt", "directory"]),
    ("scenario-broken-toml", ["--scenario", "{d}/broken.toml"], 2, ["broken.toml", "invalid TOML"]),
    ("scenario-map-missing", ["--scenario", "{d}/map_missing.toml"], 2, ["nope.txt", "not found"]),
    ("start-in-obstacle", ["--scenario", "{d}/start_in_obstacle.toml"], 2, ["start_in_obstacle.toml", "start", "obstacle"]),
    ("start-off-map", ["--scenario", "{d}/start_off_map.toml"], 2, ["start_off_map.toml", "start_cell"]),
    ("goal-in-obstacle", ["--scenario", "{d}/goal_in_obstacle.toml"], 2, ["goal_in_obstacle.toml", "obstacle"]),
    ("signing-key-missing", ["--scenario", str(STATIC_G1), "--signing-key", "{d}/none.key"], 2, ["none.key", "not found"]),
    ("link-unresolvable", ["--scenario", str(STATIC_G1), "--link", "udpout:no-such-host.invalid:5"], 3, ["no-such-host.invalid"]),
]


@pytest.mark.parametrize("args,code,words", [c[1:] for c in SIM_BAD], ids=[c[0] for c in SIM_BAD])
def test_sim_bad_input_one_line_error_and_exit_code(bad_files, args, code, words):
    args = [a.replace("{d}", str(bad_files)) for a in args]
    link = ["--link", f"udpout:127.0.0.1:{free_port()}"] if "--link" not in args else []
    res = _run(_bin("iaco-sim") + link + args)
    assert res.returncode == code, f"exit {res.returncode}, expected {code}; stderr:\n{res.stderr}"
    _one_line_error(res, "iaco-sim", *words)


def test_unreachable_goal_exits_3_naming_it_and_the_rover_never_moves(procs, tmp_path):
    grid = np.zeros((10, 10), dtype=int)
    grid[7:10, 7:10] = 1
    grid[8, 8] = 0                      # the goal cell, walled in on all eight sides
    (tmp_path / "walled.txt").write_text("\n".join(" ".join(map(str, r)) for r in grid) + "\n")
    text = _scenario_text(STATIC_G1, goal_cell=8 * 10 + 8 + 1, start_cell=1).replace(
        str(load_mission(STATIC_G1).map_path), str(tmp_path / "walled.txt"))
    scenario = tmp_path / "walled.toml"
    scenario.write_text(text)
    port = free_port()
    planner = procs.planner(f"udp:127.0.0.1:{port}", scenario=scenario)
    time.sleep(0.2)
    sim = procs.sim(f"udpout:127.0.0.1:{port}", scenario=scenario)
    rc = wait_exit(planner, 60.0, sim)
    terminate(sim)
    out = planner.log.read_text().strip().splitlines()
    assert rc == 3, f"exit {rc}{_why(planner)}"
    assert "no path to goal (8.5, 1.5)" in out[-1] and "unreachable" in out[-1], out[-1]
    summary = [e for e in planner.read_events() if e.get("kind") == "summary"]
    assert summary and summary[-1]["exit_code"] == 3 and "no path" in summary[-1]["text"], summary
    report = sim.read_report()
    assert report["collisions"] == [] and report["distance_m"] < 0.01, report
    assert report["final_armed"] is False, "the planner armed a vehicle it had no path for"


def test_invalid_goal_from_the_ground_station_is_rejected_while_the_rover_keeps_its_goal(procs):
    """A GCS on loopback sends MAV_CMD_DO_REPOSITION (COMMAND_INT) to the companion
    (component 195) at the planner's UDP listen port, which answers every peer it hears."""
    mission = load_mission(STATIC_G1)
    grid = mission.grid
    obstacle = tuple(int(v) for v in np.argwhere(grid.occupied)[0])
    bad_goals = {"obstacle": grid.cell_center_xy(obstacle), "off-map": (-3.0, 25.0)}
    port = free_port()
    planner = procs.planner(f"udp:127.0.0.1:{port}")
    time.sleep(0.2)
    # 10x, not max: at max a fast moment finished the 34 s mission before the goals went out
    sim = procs.sim(f"udpout:127.0.0.1:{port}", extra=["--speed", "10"])
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.05)
    g = mav2.MAVLink(None, 255, 190)
    parser = mav2.MAVLink(None, 0, 0)
    parser.robust_parsing = True
    acks, texts = [], []

    def listen(until: float) -> None:
        while time.monotonic() < until:
            try:
                data = gcs.recv(65535)
            except socket.timeout:
                continue
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_ACK" and m.command == mav2.MAV_CMD_DO_REPOSITION:
                    acks.append(m)
                elif m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
    try:
        wait_for(engaged(planner), 30.0, "the vehicle to be engaged", planner, sim)
        time.sleep(0.3)
        for name, (x, y) in bad_goals.items():
            gcs.sendto(g.heartbeat_encode(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 4).pack(g), ("127.0.0.1", port))
            # LOCAL_NED: x = north = map y, y = east = map x, both in 1e-4 m
            gcs.sendto(g.command_int_encode(1, mav2.MAV_COMP_ID_PATHPLANNER, mav2.MAV_FRAME_LOCAL_NED,
                                            mav2.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, math.nan,
                                            int(round(y * 1e4)), int(round(x * 1e4)), 0).pack(g), ("127.0.0.1", port))
            listen(time.monotonic() + 0.15)
        still_driving = planner.popen.poll() is None
        listen(time.monotonic() + 0.5)
        wait_exit(planner, 90.0, sim)
        wait_exit(sim, 30.0)
    finally:
        gcs.close()
    report = sim.read_report()
    assert still_driving, "the mission ended before the goals were sent: nothing was tested"
    assert_reached(planner, report, sim)
    assert len(acks) == 2 and all(a.result == mav2.MAV_RESULT_DENIED for a in acks), acks
    assert all(a.target_system == 255 and a.target_component == 190 for a in acks), acks
    assert sum("rejected" in t for t in texts) >= 2, texts
    events = planner.read_events()
    rejected = [e for e in events if e.get("accepted") is False]
    assert len(rejected) == 2, reasons(events)
    assert "obstacle" in rejected[0]["reason"] and "outside the map" in rejected[1]["reason"], rejected
    reached_t = next(e["t_s"] for e in events if e.get("reason", "").startswith("goal reached"))
    assert all(e["t_s"] < reached_t - 1.0 for e in rejected), "the goals came too late to test anything while driving"
    assert sum(1 for e in events if e.get("kind") == "plan") == 1, "an invalid goal caused a replan"
    fx, fy = report["final_pose"]["x_m"], report["final_pose"]["y_m"]
    assert math.dist((fx, fy), mission.goal_xy_m) <= 0.3, (report["final_pose"], mission.goal_xy_m)


# ----------------------------------------------------------------------------- 6. the supervisor
@pytest.mark.parametrize("profile", ["ardupilot", "agilex"])
@pytest.mark.parametrize("fault", ["kill", "stop"])
def test_supervisor_stops_the_rover_when_the_loop_dies_or_is_stopped(tmp_path, profile, fault):
    """kill -9 / SIGSTOP of the planner *loop* (the supervisor's child) while the rover
    drives: the supervisor streams zero setpoints and commands HOLD (STANDBY on the AgileX
    base) within its 0.3 s bound, long before ArduPilot's 3 s GUIDED timeout; measured on the
    sim's ground truth (bench/bench_supervisor.py prints the same figures)."""
    sys.path.insert(0, str(REPO / "bench"))
    from bench_supervisor import measure

    r = measure(profile, fault, tmp_path / f"{profile}-{fault}")
    print(f"\n{profile} {fault}: v0 {r['v0_m_s']} m/s, detect {r['detect_s']} s, stop {r['stop_s']} s, "
          f"{r['stop_m']} m (truth)")
    assert r["v0_m_s"] is not None and r["v0_m_s"] > 0.3, f"the rover was not driving: {r}"
    brake_s = r["v0_m_s"] / ROVER_ACCEL_M_S2
    bound_s = 0.3 if fault == "stop" else 0.1            # a dead loop is seen at once, a mute one after the bound
    assert r["detect_s"] <= bound_s + 0.15, r
    assert r["stop_s"] <= bound_s + brake_s + 0.3, r     # far below ArduPilot's 3 s
    assert r["stop_m"] <= r["v0_m_s"] * (bound_s + 0.3) + r["v0_m_s"] ** 2 / (2 * ROVER_ACCEL_M_S2) + 0.05, r
    assert abs(r["stop_m"] - r["stop_m_telemetry"]) < 0.05, r
    assert r["hold"] and r["hold_seen"], r
    assert r["vehicle_timeouts"] == 0 and r["collisions"] == 0, r
    assert "supervisor" not in r["first_text"] and ("died" in r["first_text"] or "stopped" in r["first_text"]), r
    if fault == "kill":
        assert r["final_mode"] == ("HOLD" if profile == "ardupilot" else "STANDBY") and r["planner_rc"] == 1, r
