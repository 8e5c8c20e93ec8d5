"""The onboard runtime: Section 6 of the paper as a process loop (shell around the pure core).

It knows only what crosses the link (plus its static map): vehicle heartbeat, pose, scans
and goals in; setpoints, heartbeats, commands and decision events out.  One thread, one
loop; every decision is timed by the **vehicle** clock (the stamps that arrive), while link
loss and stale data are judged on the local monotonic clock (a lost link is a wall-time
event).

Loop, per message:

* ``Pose`` → follow the active path (pure pursuit) → safety layer → evasion layer (a
  tracked obstacle about to run into the rover: the manoeuvre that keeps it clearest,
  :mod:`iaco_onboard.evasion`; afterwards a checked way back onto the path) → setpoint
  stamped with the pose's vehicle time (the sim's lockstep guard keys on that echo).
* ``ObstacleScan`` → projected from the pose at its stamp (interpolated; it waits briefly
  for late poses, else is dropped: ``SCAN_POSE_*``) → tracker → collision executive (Cases
  1/2/3 and the joint passage test) → WAIT / DETOUR / RETREAT / STOP.  The path state —
  the path followed, a back-out, the **trail** (the last ``TRAIL_M`` metres driven, for the
  executive's retreat) — is the pure :class:`iaco_onboard.mission.MissionPath`; the runtime
  says when it changes, and logs it.  A RETREAT is a committed manoeuvre: the follower
  drives the trail backwards (at the vehicle's ``max_reverse_speed_m_s``, the safety
  layer watching behind), then the rover follows the trail forward again onto the
  remaining path and the executive re-decides (usually a WAIT outside the bands).
* ``Velocity`` → the measured forward speed the executive's joint tests start from, and
  the speed and yaw rate the evasion layer's rollouts start from.
* ``GoalRequest`` → validated against the map, answered, replanned from the current pose.
* Timers: companion heartbeat at ``HEARTBEAT_RATE_HZ``, setpoints at least at
  ``setpoint_rate_hz`` (zeros when not driving), hold on a stale pose or a silent vehicle,
  engage retries every ``ENGAGE_RETRY_S``.
"""

from __future__ import annotations

import collections
import enum
import logging
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from firmware_iface import (CommandAck, CommandKind, CompanionHeartbeat, CompanionState, GeoOrigin,
                            GoalRequest, GoalResponse, Link, ObstacleScan, Pose, Severity, StatusText,
                            TelemetryRate, VehicleCommand, VehicleMode, VehicleState, Velocity, VelocitySetpoint,
                            RestartDetector)

from .exitcodes import ExitCode
from .evasion import Evasion
from .collision import CollisionExecutive, Decision, scan_hypotheses
from .follower import FollowerCommand, PathFollower
from .mission import MissionPath, PathShaper
from .health import HoldLatch, MotionHealth, PoseHealth, ScanHealth, scan_layout
from .grid import MoveRule, OccupancyGrid, inflate, points_clearance_m
from .planners.base import PlanResult, PlanStatus
from .plans import MissionPlanner, replan_when_stuck
from .rerun_log import NullRecorder
from .safety import Action, ActionRequest, SafetyMonitor, SafetyResult, arbitrate
from .sync import SCAN_POSE_MAX_GAP_US, PoseScanSync
from .link_rates import LinkRates
from .tracker import ObstacleTracker
from .events import EventSink
from .onboard_config import OnboardConfig

log = logging.getLogger("iaco_onboard")

#: After an evasion the rover rejoins its path through a checked junction when it is farther
#: than this (m) from the point of the path it had reached.
REJOIN_OFF_PATH_M = 0.2
#: The vehicle's GPS global origin (and home) must agree with the map's geodetic origin
#: within this (m); else the map and the vehicle's local frame are not the same.
ORIGIN_AGREE_M = 1.0
#: A coarse scan (the autopilot's 45 deg proximity sectors) is taken on a fine grid of this
#: increment (deg) whose bearings include every sector edge: a return anywhere in a sector
#: is assumed at every bearing of it, its nearest edge included.
COARSE_FINE_DEG = 5.0
#: Stage timings kept per stage (about three hours of scans at 10 Hz).
STAGE_SAMPLES = 100_000
#: The companion's heartbeat rate (Hz; MAVLink's convention), and how often (wall s) the
#: GUIDED / arm commands of ``engage`` are retried.
HEARTBEAT_RATE_HZ = 1.0
ENGAGE_RETRY_S = 1.0


# ---------------------------------------------------------------------- outcome
@dataclass
class Outcome:
    code: ExitCode
    summary: str


# ---------------------------------------------------------------------- runtime
class State(str, enum.Enum):
    WAIT_VEHICLE = "wait_vehicle"
    WAIT_POSE = "wait_pose"
    WAIT_GOAL = "wait_goal"
    WAIT_GUIDED = "wait_guided"
    DRIVING = "driving"
    WAITING = "waiting"
    RETREATING = "retreating"
    HOLDING = "holding"
    REACHED = "reached"


RESUME_CONFIRM_S = 0.3  # a hold ends once nothing forbade motion for this long (vehicle s, poses flowing)
RESTART_STREAM_SPAN_S = 0.03  # after a silence, a restart's behind poses must keep coming this long (wall s):
                              # a link flushing its backlog delivers it at once; a vehicle at 50 Hz spans 0.04 s by its 3rd
STALL_HOLD_S = 5.0      # a vehicle that did not move when told to is held this long (vehicle s), then tried again
JUMP_CONFIRM_POSES = 10  # after a pose jump, this many consistent poses (and RESUME_CONFIRM_S) before a replan
REACHED_HOLD_S = 3.0    # at the goal, zero is commanded this long (vehicle s) before the planner exits, or
                        # until the vehicle went quiet (LinkRates.reached_quiet_s: a sim ended)


def fine_from_coarse(scan: ObstacleScan) -> ObstacleScan:
    """A coarse scan (wide sectors, :attr:`ObstacleScan.coarse`) on a fine grid of
    COARSE_FINE_DEG whose bearings include every sector edge: each fine bearing takes the
    nearest return of every coarse sector it touches, so a return anywhere in a sector is
    seen at all its bearings, its nearest edge included (conservative for the gate)."""
    n = len(scan.ranges_m)
    inc = math.radians(COARSE_FINE_DEG)
    start = scan.angle_start_rad - 0.5 * scan.increment_rad          # the first sector's edge
    k = int(round(n * scan.increment_rad / inc))
    ranges = []
    for i in range(k):
        pos = i * inc / scan.increment_rad                            # in sector widths from the first edge
        touched = {int(math.floor(pos + 1e-9)) % n}
        if abs(pos - round(pos)) < 1e-9:                              # on an edge: both sectors
            touched.add((int(round(pos)) - 1) % n)
        vals = [scan.ranges_m[j] for j in touched]
        finite = [v for v in vals if not math.isnan(v)]
        ranges.append(min(finite) if finite else math.nan)
    return ObstacleScan(scan.stamp_us, math.remainder(start, math.tau), inc, tuple(ranges),
                        scan.min_range_m, scan.max_range_m, coarse=False)


def stopped_command(zone: SafetyResult, yaw_rate: float, turns_in_place: bool = True) -> tuple[float, float]:
    """A command the stop zone stopped: no translation; a turn in place only when what
    stopped it lies ahead (turning moves no point of a round rover forward) and the rover
    can turn in place at all (a car cannot: zero)."""
    return 0.0, (yaw_rate if zone.rule == "ahead" and turns_in_place else 0.0)


class Runtime:
    """One planner process's state.  ``run()`` loops until the goal is reached, an abort
    condition, or ``stop()``."""

    def __init__(self, link: Link, config: OnboardConfig, static_grid: OccupancyGrid,
                 goal_xy_m: tuple[float, float] | None = None, engage: bool = False,
                 recorder=None, events_path: "str | Path | None" = None, exit_on_goal: bool = True,
                 clock: Callable[[], float] = time.monotonic,
                 map_origin: tuple[float, float] | None = None, forward_scans: bool = False,
                 lidar=None):
        self.link = link
        #: a serial lidar on the companion (``poll(now_s)``, ``status(now_s)``, ``close()``:
        #: :class:`iaco_onboard.perception.lidar.LidarScanSource`); its scans replace the link's
        self.lidar = lidar
        self._lidar_state = ""
        self.clock = clock                      # the local clock (s); injected by an in-process loop
        self.cfg = config
        self.static_grid = static_grid
        self.grid = inflate(static_grid, 0.5 * config.vehicle.rover_diameter_m)
        self.rule = MoveRule.parse(config.planning.rule)
        self.engage = engage
        self.exit_on_goal = exit_on_goal
        self.recorder = recorder or NullRecorder()
        self.events = EventSink(events_path, self.recorder, link)
        self.shaper = PathShaper(self.static_grid, self.grid, self.rule, config.planning, config.vehicle)
        search_m = self.shaper.body_clearance_m + static_grid.resolution_m
        self.follower = PathFollower(config.follower, config.vehicle,
                                     lambda pts: points_clearance_m(static_grid, pts, search_m))
        self.tracker = ObstacleTracker(static_grid, config.tracker)
        self.safety = SafetyMonitor(config.safety, config.vehicle)
        self.plans = MissionPlanner(self.shaper, np.random.default_rng(config.planning.seed), clock)
        self.executive = CollisionExecutive(config.executive, self.plans.plan_detour, vehicle=config.vehicle,
                                            follower=config.follower)
        self.executive.detour_body_clearance_m = self.shaper.body_clearance_m
        self.executive.detour_clock = time.perf_counter     # planning time, reported only
        # the executive's model: one prediction cache for both (iaco_onboard.collision.prediction)
        self.evasion = Evasion(config.evasion, config.vehicle, self.executive.params, self.safety)
        self.evasions = 0                       # evasion manoeuvres started
        self.executive.detour_base_grid = self.plans.roomy_grid
        if config.planning.detour_subdivision > 1:
            self.executive.detour_fine_grid = inflate(static_grid.subdivided(config.planning.detour_subdivision),
                                                      self.plans.roomy_m)
            self.executive.static_grid = static_grid
        self._stop = threading.Event()
        self._stop_reason = ""
        # link-derived state
        self.vehicle: VehicleState | None = None
        self.pose: Pose | None = None
        self.last_pose_wall = -math.inf
        self.last_vehicle_wall = -math.inf
        self.t_s = 0.0                          # latest vehicle time seen
        # mission state
        self.goal_xy: tuple[float, float] | None = None
        self.pending_goal: tuple[tuple[float, float], int | None] | None = (goal_xy_m, None) if goal_xy_m else None
        self.mission = MissionPath(self.shaper)         # the path, a back-out, the trail, the progress watch
        self.decision: Decision | None = None
        self.speed_m_s: float | None = None             # measured forward speed (read: measured_motion())
        self.yaw_rate_rad_s: float | None = None        # measured yaw rate (CCW)
        self._velocity_stamp_us = -1                    # vehicle stamp of the Velocity they came from
        self.safety_stop_reason = ""
        self.gate_stop_xy: tuple[float, float] | None = None   # the return the gate holds the rover for ahead
        self._zone_memo = None
        self.state = State.WAIT_VEHICLE
        self.hold = HoldLatch(RESUME_CONFIRM_S)  # the hold on motion: its cause and reason while on (_update_hold)
        self.scan_health = ScanHealth(config.safety.scan_timeout_s)
        self.pose_health = PoseHealth(config.vehicle.max_speed_m_s, config.safety.pose_jump_margin_m)
        self.motion_health = MotionHealth()
        self.manoeuvres = 0                     # Ackermann backing-round legs started
        self._backing = False
        self._stall: tuple[str, float] | None = None   # (reason, vehicle s it was found) while its hold lasts
        self._jump_wall: float | None = None    # local time of the last pose jump, while its hold lasts
        self.evasions_overruled = 0             # evasion episodes the gate stopped
        self._overruling = False                # the gate is stopping an evasion now
        self._jump_poses = 0                    # consistent poses since the last jump
        self._last_sp_wall = -math.inf
        self._last_hb_wall = -math.inf
        self._last_engage_wall = -math.inf
        self._reached_wall: float | None = None
        self._reached_t_s = 0.0
        self._last_decision_key: tuple | None = None
        self._started_wall = clock()
        self.cycle_times_s: list[float] = []
        #: per used scan, wall-clock seconds of each stage (the newest STAGE_SAMPLES; figures
        #: for benchmarks, never behaviour)
        self.stage_times_s: dict[str, collections.deque] = collections.defaultdict(
            lambda: collections.deque(maxlen=STAGE_SAMPLES))
        self.detour_times_s: list[float] = []
        self.summary_text = ""
        self.out_of_order_poses = 0
        self.used_scans = 0
        self._last_scan_stamp_us = -1
        self.sync = PoseScanSync(SCAN_POSE_MAX_GAP_US)   # poses kept and scans waiting for them
        # a run of poses far behind the newest: a restart? (a replayed pose breaks the run)
        self._restart = RestartDetector(repeats_break=True, span_after_silence_s=RESTART_STREAM_SPAN_S)
        self._tracks: list = []                  # the tracker's tracks as of the last scan used
        self._last_cmd = (0.0, 0.0)              # the last setpoint sent (m/s, rad/s)
        # link rates, geodetic origin, scan forwarding (see _on_rate, _on_geo, _forward_scan)
        self.rates = LinkRates(config.link.pose_timeout_s, config.safety.scan_timeout_s,
                               config.link.scan_source == "distance-sensor")   # the timeouts follow the granted rates
        self.map_origin = map_origin             # (lat, lon) of map (0, 0): the vehicle's must agree
        self.origin_ok = map_origin is None      # no motion before the vehicle's origin agreed
        self._bad_input: Outcome | None = None
        self.forward_scans = forward_scans       # scans used go on to the autopilot (OBSTACLE_DISTANCE)
        self.scans_forwarded = 0

    @property
    def pose_timeout_s(self) -> float:
        """Wall s without a pose before motion is held (the granted pose rate's)."""
        return self.rates.pose_timeout_s

    @property
    def telemetry(self) -> dict[str, dict]:
        """Per stream: {"asked_hz", "granted_hz", "result"}."""
        return self.rates.streams

    # --------------------------------------------------------------- control
    def stop(self, reason: str = "interrupted") -> None:
        self._stop_reason = reason
        self._stop.set()

    def run(self) -> Outcome:
        self.start()
        try:
            while not self._stop.is_set():
                msg = self.link.recv(timeout_s=0.005)
                if msg is not None:
                    batch = [msg]
                    for _ in range(200):
                        msg = self.link.recv(timeout_s=0.0)
                        if msg is None:
                            break
                        batch.append(msg)
                    self.process(batch)
                if self.lidar is not None:
                    self._poll_lidar(self.clock())
                outcome = self.tick(self.clock())
                if outcome is not None:
                    return self._finish(outcome)
            return self._finish(Outcome(ExitCode.INTERRUPTED, f"aborted: {self._stop_reason}"))
        except Exception:
            self._send_stop()
            raise

    def start(self) -> None:
        """What comes before the first message: the map into the recording, and a loud
        word when the rover is configured without an obstacle sensor."""
        self.recorder.log_map(self.static_grid, self.grid)
        if not self.cfg.safety.needs_scans:
            self.events.emit("event", 0.0, f"NO OBSTACLE SENSOR ([safety] scans = \"none\"): driving the static map "
                             f"only, at most {self.cfg.safety.blind_max_speed_m_s:.2f} m/s; moving obstacles are "
                             f"not seen", Severity.WARNING)

    def process(self, batch: list) -> None:
        """Handle the messages that arrived together, oldest first.  What is queued is
        drained before the timers run; a pose with a newer one behind it in the batch is
        recorded (scans are placed by it) but not answered: the setpoint is computed from
        the newest (a planner that fell behind the fast sim used to answer each stale pose
        in turn)."""
        newest = max((i for i, m in enumerate(batch) if isinstance(m, Pose)), default=-1)
        owed = False        # the pose taken last was not answered (the newest was dropped)
        for i, m in enumerate(batch):
            if isinstance(m, Pose):
                before = self.pose
                self._on_pose(m, self.clock(), control=i == newest)
                if self.pose is not before:
                    owed = i != newest
            else:
                self.handle(m)
        if owed:
            self._control(self.clock())

    def finish(self, outcome: Outcome) -> Outcome:
        """Stop the rover, emit the summary event, close the event log."""
        return self._finish(outcome)

    def _poll_lidar(self, now: float) -> None:
        """The companion's lidar: its new scans (stamped on the vehicle clock by
        :meth:`vehicle_us_at`) into the scan path, and its state changes as events (a lidar
        that stops is the safety gate's missing sensor; this only says why)."""
        for scan in self.lidar.poll(now):
            self._on_scan(scan)
        st = self.lidar.status(now)
        state = getattr(st.state, "value", str(st.state))
        if state != self._lidar_state:
            self._lidar_state = state
            bad = state in ("stopped", "failed", "STOPPED", "FAILED")
            self.events.emit("sensor", self.t_s, f"lidar {self.lidar.spec}: {state}"
                             + (f" ({st.fault})" if getattr(st, "fault", "") else ""),
                             Severity.WARNING if bad else Severity.INFO, send_text=bad, lidar_state=state)

    def vehicle_us_at(self, local_s: float) -> int | None:
        """The vehicle clock (us) at local time ``local_s``, from the newest pose and when it
        arrived; None while poses are stale (a scan then cannot be placed)."""
        if self.pose is None or local_s - self.last_pose_wall > self.cfg.link.pose_timeout_s:
            return None
        return int(self.pose.stamp_us + (local_s - self.last_pose_wall) * 1e6)

    def _finish(self, outcome: Outcome) -> Outcome:
        if self.lidar is not None:
            self.lidar.close()
        self._send_stop()
        self.summary_text = outcome.summary
        self.events.emit("summary", self.t_s, outcome.summary, send_text=True, text=outcome.summary,
                         exit_code=int(outcome.code), scans_used=self.used_scans,
                         scans_dropped=self.dropped_scans, poses_out_of_order=self.out_of_order_poses,
                         recording_dropped_calls=self.recorder.dropped_calls, evasions=self.evasions,
                         evasions_overruled=self.evasions_overruled, holds=dict(self.hold.counts),
                         manoeuvres=self.manoeuvres,
                         scan_faults=self.scan_health.faults, pose_jumps=self.pose_health.jumps,
                         telemetry=self.rates.streams, pose_timeout_s=self.pose_timeout_s,
                         scans_forwarded=self.scans_forwarded,
                         cpu_s=round(time.process_time(), 3))
        self.events.close()
        return outcome

    def _send_stop(self) -> None:
        try:
            self.link.send(VelocitySetpoint(self._stamp_us(), 0.0, 0.0))
        except Exception as exc:
            log.debug("stop setpoint not sent: %s", exc)

    def _stamp_us(self) -> int:
        return self.pose.stamp_us if self.pose is not None else 0

    # -------------------------------------------------------------- messages
    def handle(self, msg) -> None:
        now = self.clock()
        if isinstance(msg, VehicleState):
            self._on_vehicle(msg, now)
        elif isinstance(msg, Pose):
            self._on_pose(msg, now)
        elif isinstance(msg, ObstacleScan):
            if self.lidar is None:              # a companion lidar is the only scan source then
                self._on_scan(msg)
        elif isinstance(msg, GoalRequest):
            self._on_goal_request(msg)
        elif isinstance(msg, TelemetryRate):
            self._on_rate(msg)
        elif isinstance(msg, GeoOrigin):
            self._on_geo(msg)
        elif isinstance(msg, CommandAck):
            if not msg.accepted:
                self.events.emit("event", self.t_s, f"vehicle rejected {msg.kind.value}: {msg.reason}",
                                 Severity.WARNING, send_text=False)
        elif isinstance(msg, StatusText):
            log.info("vehicle: %s", msg.text)
        elif isinstance(msg, Velocity):
            self._on_velocity(msg)

    def _on_velocity(self, msg: Velocity) -> None:
        """The rover's measured motion, from a Velocity no older than the newest one used and
        within the pose timeout of the newest pose (a straggler from before a vehicle restart
        or a pose jump is neither)."""
        if self.pose is None or msg.stamp_us <= self._velocity_stamp_us \
                or abs(msg.stamp_us - self.pose.stamp_us) > self.pose_timeout_s * 1e6:
            return
        self._velocity_stamp_us = msg.stamp_us
        self.speed_m_s = msg.vx_m_s * math.cos(self.pose.yaw_rad) + msg.vy_m_s * math.sin(self.pose.yaw_rad)
        self.yaw_rate_rad_s = msg.yaw_rate_rad_s

    def measured_motion(self) -> tuple[float | None, float | None]:
        """(forward speed m/s, yaw rate rad/s) as last measured, or (None, None) when no
        Velocity came within the pose timeout of the newest pose."""
        if self.speed_m_s is None or self.t_s - self._velocity_stamp_us / 1e6 > self.pose_timeout_s:
            return None, None
        return self.speed_m_s, self.yaw_rate_rad_s

    def _on_vehicle(self, msg: VehicleState, now: float) -> None:
        was = self.vehicle
        self.vehicle = msg
        self.last_vehicle_wall = now
        if was is None or was.mode != msg.mode or was.armed != msg.armed:
            self.events.emit("event", self.t_s, f"vehicle {msg.mode.value}, {'armed' if msg.armed else 'disarmed'}",
                             send_text=False, mode=msg.mode.value, armed=msg.armed)

    def _on_pose(self, msg: Pose, now: float, control: bool = True) -> None:
        if self.pose is not None and msg.stamp_us <= self.pose.stamp_us:
            # Late, duplicated or reordered datagrams are dropped.  A restart is an unbroken
            # run of increasing poses far behind the newest one, with no newer pose in
            # between (firmware_iface.clock_went_back); one stray pose must not reset us.
            # After a silence (no newer pose for pose_timeout_s) a run of poses behind by
            # any amount is a restart: the new vehicle may be seconds into its life, its
            # clock short of the old one by less than RESTART_BEHIND_US — provided the run
            # keeps coming for RESTART_STREAM_SPAN_S: a stalled link (or a stalled planner)
            # hands over its backlog at once, reordered and duplicated datagrams included.
            silent = now - self.last_pose_wall > self.pose_timeout_s
            far_behind = self._restart.behind(msg.stamp_us, self.pose.stamp_us, after_silence=False)
            restarted = (self._restart.behind(msg.stamp_us, self.pose.stamp_us, silent)
                         and self._restart.offer(msg.stamp_us, self.pose.stamp_us, silent, now))
            if not restarted:
                self.out_of_order_poses += 1
                if not far_behind:
                    self.sync.add_late_pose(msg)
                    if self.sync.pending:
                        self._project_pending_scans()
                return
            # the vehicle's clock went back: it restarted; what we tracked is void
            self.events.emit("event", msg.stamp_us / 1e6, "vehicle clock went back (vehicle restarted): "
                             "resetting tracks and replanning from the current pose", Severity.WARNING)
            self._void_world()                  # stamped by the old clock: void on the new one
            self.pose_health.reset()
            self._last_scan_stamp_us = -1
            self.sync.void_before_us = -1
            if self.goal_xy is not None:
                self.pending_goal = (self.goal_xy, None)
        self._restart.clear()
        jump = self.pose_health.update(msg.stamp_us / 1e6, msg.x_m, msg.y_m)
        if jump:
            self._pose_jumped(jump, msg, now)
        elif self._jump_wall is not None:
            self._jump_poses += 1
        self.pose = msg
        self.sync.add_pose(msg)
        if self.state is not State.RETREATING:
            self.mission.trail.extend(msg.x_m, msg.y_m, self.mission.progress_m, self.mission.active_path)
        stall = self.motion_health.update(msg.stamp_us / 1e6, *self._last_cmd, msg.x_m, msg.y_m, msg.yaw_rad)
        if stall:
            self._stall = (stall, msg.stamp_us / 1e6)
        self.t_s = msg.stamp_us / 1e6
        self.last_pose_wall = now
        if self.sync.pending:
            self._project_pending_scans()
        if control:
            self._control(now)
        # logging after the setpoint is out, so it never delays one (a batch flush takes ms)
        self.recorder.log_pose(self.t_s, msg.x_m, msg.y_m, msg.yaw_rad)
        if control:   # not before the newest pose's setpoint is out
            self.recorder.flush_due()

    def _pose_jumped(self, why: str, msg: Pose, now: float) -> None:
        """A pose the vehicle could not have driven to: what was built on the old poses
        (tracks, scans waiting for them, the trail, a back-out, the path) is void.  The
        rover holds until poses are consistent again, then replans from where it is."""
        self.events.emit("event", msg.stamp_us / 1e6, f"{why}: holding, then replanning from the new pose",
                         Severity.WARNING)
        self._void_world()
        self.sync.void_before_us = msg.stamp_us  # late poses and scans from before the jump are void too
        self._last_scan_stamp_us = max(self._last_scan_stamp_us, msg.stamp_us - 1)
        self._jump_wall, self._jump_poses = now, 0

    def _void_world(self) -> None:
        """Forget what rests on poses that no longer hold (a vehicle restart, a pose jump):
        tracks, scans and poses kept for them, decisions, the trail, a back-out, the path and
        a stall.  The mission's goal stays."""
        self.tracker.reset()
        self.scan_health.reset()
        self._tracks = []
        self.evasion.reset()
        self.sync.clear()
        self.executive.reset()
        self.decision = None
        self._end_retreat(None)
        self.mission.void()
        self.motion_health.reset()
        self._stall = None
        self.speed_m_s = self.yaw_rate_rad_s = None      # measured on the old poses
        self._velocity_stamp_us = -1

    @property
    def dropped_scans(self) -> int:
        return self.sync.dropped

    @property
    def scan_pose_max_gap_us(self) -> int:
        """Scans are placed between poses at most this far apart (follows the granted pose rate)."""
        return self.sync.max_gap_us

    def _on_scan(self, msg: ObstacleScan) -> None:
        if msg.coarse:
            msg = fine_from_coarse(msg)
        if self.pose is None:
            self.sync.dropped += 1
            return
        if self.sync.add_scan(msg, self._last_scan_stamp_us):
            self._project_pending_scans()

    def _project_pending_scans(self) -> None:
        """Use the waiting scans that can be placed now, oldest first, each from where the
        rover was at its stamp (:class:`~iaco_onboard.sync.PoseScanSync`)."""
        for scan, at in self.sync.ready(self.pose.stamp_us):
            self._use_scan(scan, at)

    def _use_scan(self, msg: ObstacleScan, at: tuple[float, float, float]) -> None:
        t0 = time.perf_counter()
        t_s = msg.stamp_us / 1e6
        x_m, y_m, yaw_rad = at
        self._last_scan_stamp_us = msg.stamp_us
        layout = scan_layout(msg.angle_start_rad, msg.increment_rad, len(msg.ranges_m))
        was_faulty = bool(self.scan_health.fault_reason)
        why = self.scan_health.check(msg.ranges_m, max(msg.min_range_m, self.tracker.params.min_range_m), layout)
        if why:                                 # a fault, not free space: treated as missing
            if not was_faulty:
                self.events.emit("sensor", t_s, f"scan rejected: {why}", Severity.WARNING)
            return
        self.scan_health.used(t_s, layout)
        self.used_scans += 1
        self._forward_scan(msg)
        angles = np.array(msg.sector_angles_rad())
        ranges = np.array(msg.ranges_m)
        t1 = time.perf_counter()
        tracks = self.tracker.update(t_s, x_m, y_m, yaw_rad, angles, ranges)
        t2 = time.perf_counter()
        self._tracks = tracks
        scan = self.tracker.last_scan
        if self.recorder.enabled:
            self.recorder.log_scan(t_s, x_m, y_m, yaw_rad, angles, ranges, scan.points_xy,
                                   scan.points_xy[~scan.static])
            self.recorder.log_tracks(t_s, tracks, self.tracker.last_dropped)
        t3 = time.perf_counter()
        # also while the safety layer holds the rover: standing may be the danger (back out)
        if self.mission.active_path is not None and self.state in (State.DRIVING, State.WAITING, State.HOLDING):
            ahead = self.mission.ahead()[1:]
            if len(ahead):
                trail = self.mission.trail.newest_first()
                decision = self.executive.step(t_s, self.pose.x_m, self.pose.y_m, ahead, self.grid, tracks,
                                               trail_xy=trail, measured_speed_m_s=self.measured_motion()[0],
                                               lost_routes=self.tracker.lost_routes, gate_stop_xy=self.gate_stop_xy)
                self._apply_decision(decision, ahead)
        t4 = time.perf_counter()
        if self.mission.active_path is not None and self.state is not State.REACHED:
            self._check_stuck(tracks, self.tracker.lost_routes)
        t5 = time.perf_counter()
        self.cycle_times_s.append(t5 - t0)
        stages = self.stage_times_s
        stages["checks"].append(t1 - t0)
        stages["tracker"].append(t2 - t1)
        stages["logging"].append(t3 - t2)
        stages["executive"].append(t4 - t3)
        stages["stuck"].append(t5 - t4)

    def _apply_decision(self, d: Decision, ahead: np.ndarray) -> None:
        self.decision = d
        key = (d.action, d.case, d.track_id, d.conflict_cells)
        if d.action is Action.RETREAT and len(d.retreat_xy) >= 2:
            self.mission.begin_retreat(d.retreat_xy, (self.pose.x_m, self.pose.y_m))
            self.state = State.RETREATING
            self.recorder.log_plan(self.t_s, "plan/retreat", d.retreat_xy)
            self.events.emit("decision", self.t_s, d.text, Severity.WARNING, fields=d.as_dict())
            self._last_decision_key = key
            self.executive.reset()
            return
        if d.action is Action.DETOUR and d.detour_xy:
            new_path = self.mission.detour_path(d.detour_xy, d.rejoin_index, ahead, (self.pose.x_m, self.pose.y_m))
            why = self.mission.loop_refusal(new_path)
            if why:
                self.decision = d.refused(why)
                if key != self._last_decision_key:
                    self.events.emit("decision", self.t_s, self.decision.text, Severity.WARNING,
                                     fields=self.decision.as_dict())
                self._last_decision_key = key
                return
            self.mission.follow(new_path)
            self.recorder.log_plan(self.t_s, "plan/detour", d.detour_xy)
            self.recorder.log_plan(self.t_s, "plan/active", new_path)
            if d.detour_time_s is not None:
                self.detour_times_s.append(d.detour_time_s)
            self.events.emit("decision", self.t_s, d.text, fields=d.as_dict())
            self._last_decision_key = key
            self.executive.reset()
            return
        if key != self._last_decision_key and (d.action is not Action.CONTINUE or d.case != 0):
            if d.action is not Action.CONTINUE or self._last_decision_key is not None:
                self.events.emit("decision", self.t_s, d.text, fields=d.as_dict(),
                                 send_text=d.action is not Action.CONTINUE)
        self._last_decision_key = key

    def _check_stuck(self, tracks, lost_routes=()) -> None:
        """The livelock breaker: once the path left to drive has not got shorter for
        ``stuck_replan_s`` of vehicle time (:class:`.mission.ProgressWatch`), the plan round
        the routes of this scan's hypotheses (``prediction.scan_hypotheses`` of ``tracks``
        and ``lost_routes``; :func:`.plans.replan_when_stuck`) is followed from where the
        rover stands; no way round: the timer restarts and the rover waits on."""
        p = self.cfg.planning
        if not p.stuck_replan_s:
            return
        stalled_s = self.mission.stuck.stalled_s(self.mission.left_m(), self.t_s, p.stuck_replan_s)
        if stalled_s is None or self.goal_xy is None:
            return
        rover = (self.pose.x_m, self.pose.y_m)
        ex = self.executive.params
        per_track, lost = scan_hypotheses(tracks, lost_routes, rover, ex)
        replan = replan_when_stuck(self.shaper, self.plans.roomy_grid, rover, self.goal_xy,
                                   [h for _, hs in per_track for h in hs] + lost, ex, stalled_s)
        if replan is None:
            return
        if replan.path_xy is None:
            self.events.emit("event", self.t_s, replan.text)
            return
        if self.state is State.RETREATING:
            self._end_retreat(None)
        self.mission.follow(replan.path_xy)
        self.decision = None
        self.executive.reset()
        self.state = State.DRIVING
        self.recorder.log_plan(self.t_s, "plan/active", replan.path_xy)
        self.events.emit("plan", self.t_s, replan.text, Severity.WARNING, stuck_s=round(stalled_s, 1),
                         track_ids=replan.track_ids)

    def _end_retreat(self, reason: str | None) -> None:
        """Back on the path after a retreat (``reason``: logged), or cancelled (None)."""
        if not self.mission.retreating:
            return
        if self.mission.end_retreat(reason is not None):
            self.recorder.log_plan(self.t_s, "plan/active", self.mission.active_path)
            self.events.emit("event", self.t_s, reason)
        self.decision = None
        self.executive.reset()
        if self.state is State.RETREATING:
            self.state = State.DRIVING

    def _on_goal_request(self, msg: GoalRequest) -> None:
        ok, reason = self.plans.check_goal((msg.x_m, msg.y_m))
        self.link.send(GoalResponse(msg.request_id, ok, reason))
        if ok:
            self.events.emit("event", self.t_s, f"goal ({msg.x_m:.2f}, {msg.y_m:.2f}) from {msg.source.value} accepted")
            self.pending_goal = ((msg.x_m, msg.y_m), msg.request_id)
        else:
            self.events.emit("event", self.t_s, f"goal ({msg.x_m:.2f}, {msg.y_m:.2f}) from {msg.source.value} "
                             f"rejected: {reason}", Severity.WARNING, accepted=False)

    # ------------------------------------------------------- link: rates, origin, scans
    def _on_rate(self, msg: TelemetryRate) -> None:
        """The vehicle granted a telemetry rate: the pose (and, from the autopilot's
        sectors, the scan) timeout becomes a few periods of it, never below the configured one
        (:class:`~iaco_onboard.link_rates.LinkRates`)."""
        what = self.rates.answer(msg.message, msg.requested_hz, msg.granted_hz, msg.result)
        if what is None:                     # nothing known (the link asks again later): keep what was derived
            self.events.emit("link", self.t_s, f"telemetry {msg.message}: asked {msg.requested_hz:g} Hz, no answer "
                             f"yet", Severity.WARNING, send_text=False)
            return
        self.sync.max_gap_us = self.rates.scan_pose_max_gap_us
        self.scan_health.timeout_s = self.rates.scan_timeout_s
        sev = Severity.INFO if msg.granted_hz >= msg.requested_hz else Severity.WARNING
        self.events.emit("link", self.t_s, f"telemetry {msg.message}: asked {msg.requested_hz:g} Hz, granted "
                         f"{msg.granted_hz:g} Hz ({msg.result}){what}", sev, send_text=False,
                         stream=msg.message, asked_hz=msg.requested_hz, granted_hz=msg.granted_hz,
                         pose_timeout_s=self.pose_timeout_s, scan_timeout_s=self.scan_health.timeout_s)

    def _on_geo(self, msg: GeoOrigin) -> None:
        """The vehicle's GPS global origin / home against the map's geodetic origin: within
        ORIGIN_AGREE_M, motion may start; beyond it the map is not the vehicle's frame (bad input)."""
        if self.map_origin is None:
            return
        from .geo import LocalTangentPlane

        off = LocalTangentPlane(*self.map_origin).distance_m(msg.lat_deg, msg.lon_deg, msg.local_x_m, msg.local_y_m)
        what = "GPS global origin" if msg.kind == "origin" else "home position"
        if off > ORIGIN_AGREE_M:
            self._bad_input = Outcome(ExitCode.BAD_INPUT, f"map origin {self.map_origin[0]:.7f},{self.map_origin[1]:.7f} "
                                      f"disagrees with the vehicle's {what} ({msg.lat_deg:.7f},{msg.lon_deg:.7f}) by "
                                      f"{off:.1f} m (bound {ORIGIN_AGREE_M:g} m)")
            return
        if msg.kind == "origin" and not self.origin_ok:
            self.origin_ok = True
            self.events.emit("link", self.t_s, f"vehicle's {what} agrees with the map origin ({off:.2f} m)",
                             send_text=False, origin_offset_m=round(off, 3))

    def _forward_scan(self, msg: ObstacleScan) -> None:
        """A scan the planner used goes on to the autopilot as OBSTACLE_DISTANCE (its own
        avoidance, PRX1_TYPE = 2, is then a backstop)."""
        if self.forward_scans and not msg.coarse:
            self.link.send(msg)
            self.scans_forwarded += 1

    def _expect_silence(self, seconds: float) -> None:
        """Tell a supervising link the loop will be busy (planning) for up to ``seconds``."""
        expect = getattr(self.link, "expect_silence", None)
        if expect is not None:
            expect(seconds)

    def _plan_global(self, goal: tuple[float, float]) -> PlanResult:
        """The global plan from the pose (:meth:`.plans.MissionPlanner.plan_global`), said."""
        assert self.pose is not None
        plan = self.plans.plan_global((self.pose.x_m, self.pose.y_m), goal)
        result = plan.result
        if plan.fell_back is not None:
            self.events.emit("event", self.t_s, f"IACO found no path within its budget ({plan.fell_back}); "
                             f"using the exact planner's", Severity.WARNING)
        if result.status is PlanStatus.TIMEOUT and result.path:
            log.warning("global plan hit its %.1f s budget; using the best path so far",
                        self.cfg.planning.global_time_budget_s)
        self.events.emit("plan", self.t_s, f"global plan {result.status.value} ({result.planner}, "
                         f"{plan.map_label or 'no'} map): {result.length:.2f} cells ({result.iterations} iterations)",
                         send_text=True, status=result.status.value, length_cells=result.length,
                         start_cell=list(plan.start), goal_cell=list(plan.goal), time_s=result.time_s,
                         map=plan.map_label, planner=result.planner)
        return result

    def _start_goal(self, goal: tuple[float, float], request_id: int | None) -> Outcome | None:
        # the loop blocks while it plans, and a vehicle keeps its last setpoint until its own
        # timeout (ArduPilot: 3 s): stop first
        self._gate(self.clock(), 0.0, 0.0, "plan")
        self._expect_silence(self.cfg.planning.global_time_budget_s)
        result = self._plan_global(goal)
        if not result.path:
            msg = f"no path to goal {goal}: {result.message or result.status.value}"
            if request_id is None and self.goal_xy is None:
                return Outcome(ExitCode.NO_PATH, f"aborted: {msg}")
            self.events.emit("event", self.t_s, msg, Severity.WARNING)
            return None
        self.goal_xy = goal
        self.mission.start(self.shaper.waypoints(result, (self.pose.x_m, self.pose.y_m), goal))
        self.executive.reset()
        self._reached_wall = None
        self.recorder.log_plan(self.t_s, "plan/global", self.mission.global_path, result)
        self.recorder.log_plan(self.t_s, "plan/active", self.mission.global_path)
        self.state = State.DRIVING
        return None

    # ----------------------------------------------------------------- timers
    def tick(self, now: float) -> Outcome | None:
        lk = self.cfg.link
        if now - self._last_hb_wall >= 1.0 / HEARTBEAT_RATE_HZ:
            self._last_hb_wall = now
            self.link.send(CompanionHeartbeat(self._stamp_us(), self._companion_state()))
        if self.vehicle is None:
            if now - self._started_wall > lk.wait_vehicle_s:
                return Outcome(ExitCode.LINK, f"aborted: no vehicle heartbeat within {lk.wait_vehicle_s:.0f} s on {self.link.url}")
            self._stream_zero(now)
            return None
        if lk.abort_after_lost_s and now - self.last_vehicle_wall > lk.abort_after_lost_s:
            return Outcome(ExitCode.LINK, f"aborted: vehicle silent for {now - self.last_vehicle_wall:.1f} s")
        if self._bad_input is not None:
            return self._bad_input
        if not self.origin_ok:           # nothing starts before the vehicle's frame is known to be the map's
            if now - self._started_wall > lk.wait_vehicle_s:
                return Outcome(ExitCode.LINK, f"aborted: the vehicle reported no GPS global origin within "
                               f"{lk.wait_vehicle_s:.0f} s (the map has a geodetic origin to check it against)")
            self._stream_zero(now)
            return None
        if self.pose is None:
            self.state = State.WAIT_POSE
            self._stream_zero(now)
            return None
        if self._jump_wall is not None and now - self._jump_wall >= RESUME_CONFIRM_S \
                and self._jump_poses >= JUMP_CONFIRM_POSES and now - self.last_pose_wall <= self.cfg.link.pose_timeout_s:
            self._jump_wall = None
            if self.goal_xy is not None and self.pending_goal is None:
                self.events.emit("event", self.t_s, f"poses consistent again: replanning from "
                                 f"({self.pose.x_m:.2f}, {self.pose.y_m:.2f})")
                self.pending_goal = (self.goal_xy, None)
        if self.pending_goal is not None:
            goal, rid = self.pending_goal
            self.pending_goal = None
            out = self._start_goal(goal, rid)
            if out is not None:
                return out
        if self.goal_xy is None:
            self.state = State.WAIT_GOAL
        if self.engage and self.goal_xy is not None and not self.vehicle.accepts_setpoints \
                and now - self._last_engage_wall >= ENGAGE_RETRY_S:
            self._last_engage_wall = now
            if self.vehicle.mode is not VehicleMode.GUIDED:
                self.link.send(VehicleCommand(CommandKind.SET_MODE, mode=VehicleMode.GUIDED))
            if not self.vehicle.armed:
                self.link.send(VehicleCommand(CommandKind.ARM))
        if self._reached_wall is not None and self.exit_on_goal and (
                self.t_s - self._reached_t_s >= REACHED_HOLD_S
                or now - max(self._reached_wall, self.last_pose_wall) >= self.rates.reached_quiet_s):
            d = math.hypot(self.pose.x_m - self.goal_xy[0], self.pose.y_m - self.goal_xy[1])
            return Outcome(ExitCode.REACHED, f"reached goal ({self.goal_xy[0]:.2f}, {self.goal_xy[1]:.2f}) "
                           f"within {d:.2f} m at t={self.t_s:.2f} s")
        if now - self._last_sp_wall >= 1.0 / lk.setpoint_rate_hz:
            self._control(now)
        return None

    def _companion_state(self) -> CompanionState:
        return {State.DRIVING: CompanionState.DRIVING, State.WAITING: CompanionState.WAITING,
                State.HOLDING: CompanionState.HOLDING, State.REACHED: CompanionState.IDLE,
                State.WAIT_GOAL: CompanionState.IDLE}.get(self.state, CompanionState.WAITING)

    def _stream_zero(self, now: float) -> None:
        if now - self._last_sp_wall >= 1.0 / self.cfg.link.setpoint_rate_hz:
            self._gate(now, 0.0, 0.0, "idle")

    def _transmit(self, now: float, speed: float, yaw_rate: float) -> None:
        """The link itself: only :meth:`_gate` calls this."""
        self._last_sp_wall = now
        self._last_cmd = (float(speed), float(yaw_rate))
        self.link.send(VelocitySetpoint(self._stamp_us(), float(speed), float(yaw_rate)))
        if self.recorder.enabled:
            self.recorder.log_setpoint(self.t_s, speed, yaw_rate)

    # ---------------------------------------------------------------- control
    def _health_hold(self, now: float) -> tuple[str, str]:
        """(cause, reason) of what forbids motion now, or ("", "").  Causes: ``link`` (no
        vehicle heartbeat), ``pose`` (stale, or jumped and not yet consistent again),
        ``vehicle`` (it did not move when told to: :class:`MotionHealth`, held
        ``STALL_HOLD_S``, then tried again) and ``scan`` (no fresh plausible obstacle scan
        used, when scans are required)."""
        lk = self.cfg.link
        if self.vehicle is None or now - self.last_vehicle_wall > lk.vehicle_timeout_s:
            return "link", f"vehicle heartbeat lost ({now - self.last_vehicle_wall:.1f} s)"
        if now - self.last_pose_wall > self.pose_timeout_s:
            return "pose", f"pose stale ({now - self.last_pose_wall:.2f} s old)"
        if self._jump_wall is not None:
            return "pose", "pose jumped: waiting for consistent poses"
        if self._stall is not None:
            if self.t_s - self._stall[1] < STALL_HOLD_S:
                return "vehicle", self._stall[0]
            self._stall = None                  # try again: the operator may have fixed it
        if self.cfg.safety.needs_scans:
            why = self.scan_health.hold_reason(self.t_s, now - self.last_pose_wall)
            if why:
                return "scan", why
        return "", ""

    def _update_hold(self, now: float) -> bool:
        """Whether motion is forbidden now (:class:`~iaco_onboard.health.HoldLatch`: a hold
        starts at once and ends once nothing has forbidden motion for ``RESUME_CONFIRM_S``
        of vehicle time); reported once when it starts (or its cause changes) and once
        when it ends."""
        if self.vehicle is None:           # before the first heartbeat there is nothing to report
            return True
        cause, reason = self._health_hold(now)
        change = self.hold.update(cause, reason, self.t_s)
        if change.started:
            self.events.emit("event", self.t_s, f"holding: {reason}", Severity.WARNING, hold_cause=cause)
        elif change.ended is not None:
            self.events.emit("event", self.t_s, f"resumed after: {change.ended[1]}", hold_cause=change.ended[0])
        return change.holding

    def _control(self, now: float) -> None:
        """Compute one setpoint (zero unless healthy, engaged and driving) and send it
        through the gate."""
        holding = self._update_hold(now)
        path = self.mission
        if holding or path.active_path is None or self.pose is None or self.goal_xy is None:
            if holding and self.state in (State.DRIVING, State.WAITING):   # a retreat stays committed
                self.state = State.HOLDING
            self._gate(now, 0.0, 0.0, "hold" if holding else "idle")
            return
        if not self.vehicle.accepts_setpoints:
            self.state = State.WAIT_GUIDED
            self._gate(now, 0.0, 0.0, "idle")
            return
        pose = self.pose
        if self.state is State.RETREATING and path.retreat_path is not None:
            cmd = self.follower.command(pose.x_m, pose.y_m, pose.yaw_rad, path.retreat_path, path.retreat_progress_m,
                                        reverse=True)
            path.retreat_progress_m = cmd.progress_m
            end = path.retreat_path[-1]
            if cmd.reached or math.hypot(pose.x_m - end[0], pose.y_m - end[1]) <= self.cfg.follower.goal_tolerance_m:
                self._end_retreat(f"backed out to ({end[0]:.2f}, {end[1]:.2f}): re-deciding from there")
                self._gate(now, 0.0, 0.0, "retreat")
                return
            self._drive(now, pose, cmd.speed_m_s, cmd.yaw_rate_rad_s, State.RETREATING, "retreat")
            return
        d_goal = math.hypot(pose.x_m - self.goal_xy[0], pose.y_m - self.goal_xy[1])
        cmd: FollowerCommand = self.follower.command(pose.x_m, pose.y_m, pose.yaw_rad, path.active_path,
                                                     path.progress_m)
        path.progress_m = cmd.progress_m
        self._note_manoeuvre(cmd)
        if cmd.reached or d_goal <= self.cfg.planning.goal_tolerance_m:
            if self.state is not State.REACHED:
                self.state = State.REACHED
                self._reached_wall = now
                self._reached_t_s = self.t_s
                self.events.emit("event", self.t_s, f"goal reached ({d_goal:.2f} m from it)")
            self._gate(now, 0.0, 0.0, "idle")
            return
        speed, yaw_rate = cmd.speed_m_s, cmd.yaw_rate_rad_s
        waiting = self.decision is not None and self.decision.holds_rover(self.t_s)
        state = State.WAITING if waiting else State.DRIVING
        if waiting:
            speed, yaw_rate = 0.0, 0.0
        self._drive(now, pose, speed, yaw_rate, state, "executive" if waiting else "follower")

    def _note_manoeuvre(self, cmd: FollowerCommand) -> None:
        """An Ackermann rover backing round (the path's point behind it) is an event, once a leg."""
        backing = cmd.mode == "manoeuvre"
        if backing and not self._backing:
            self.manoeuvres += 1
            self.events.emit("event", self.t_s, "manoeuvre: the path is behind the car: backing round on full lock",
                             send_text=False, manoeuvre="back_round")
        self._backing = backing

    def _stop_zone(self, pose: Pose, speed: float, yaw_rate: float) -> SafetyResult | None:
        """The safety monitor's verdict on a command against every return of the last scan
        used (None before the first scan, or with no sensor)."""
        scan = self.tracker.last_scan
        if scan is None:
            return None
        memo = self._zone_memo                     # _drive and _gate often ask the same question
        if memo is not None and memo[0] is scan and memo[1] is pose and memo[2] == (speed, yaw_rate):
            return memo[3]
        zone = self.safety.check(pose.x_m, pose.y_m, pose.yaw_rad, speed, yaw_rate, scan.points_xy, scan.static)
        self._zone_memo = (scan, pose, (speed, yaw_rate), zone)
        return zone

    def _drive(self, now: float, pose: Pose, speed: float, yaw_rate: float, state: State, source: str) -> None:
        """A driving command (follower, wait, retreat): the stop zone's word on it, then the
        evasion layer's (which may put its manoeuvre in place), then the gate."""
        self.state = state
        zone = self._stop_zone(pose, speed, yaw_rate)
        if zone is not None:
            if zone.action is Action.STOP:
                if zone.reason != self.safety_stop_reason:
                    self.events.emit("safety", self.t_s, f"safety stop: {zone.reason}", Severity.WARNING,
                                     fields=zone.as_dict())
                self.safety_stop_reason = zone.reason
                self.gate_stop_xy = zone.point_xy if zone.rule == "ahead" else None
                if state is not State.RETREATING:  # a retreat stays committed, paused
                    self.state = State.HOLDING
                speed, yaw_rate = stopped_command(zone, yaw_rate, not self.follower.ackermann)
            else:
                self.safety_stop_reason = ""
                self.gate_stop_xy = None
            evaded = self._evade(pose, speed, yaw_rate, self.tracker.last_scan)
            if evaded != (speed, yaw_rate):
                speed, yaw_rate = evaded
                source = "evasion"
        self._gate(now, speed, yaw_rate, source)

    def _gate(self, now: float, speed: float, yaw_rate: float, source: str) -> None:
        """The last word before the link, for every setpoint: the command, the health hold
        and the stop zone (against every return of the scan it was decided on) as requests,
        one :func:`arbitrate`, the winner sent.  With no obstacle sensor configured the speed
        is capped instead."""
        requests = [ActionRequest(Action.CONTINUE, source, "command")]
        if self.hold.cause:
            requests.append(ActionRequest(Action.STOP, self.hold.cause, self.hold.reason, 0.0))
        zone = None
        if self.pose is not None and (speed != 0.0 or yaw_rate != 0.0):
            zone = self._stop_zone(self.pose, speed, yaw_rate)
            if zone is not None:
                requests.append(zone.as_request())
        if self.pose is None and (speed != 0.0 or yaw_rate != 0.0):
            requests.append(ActionRequest(Action.STOP, "pose", "no pose", 0.0))
        win = arbitrate(requests)
        if win.action is Action.STOP:
            if win.source == "safety":
                speed, yaw_rate = stopped_command(zone, yaw_rate, not self.follower.ackermann)
            else:
                speed, yaw_rate = 0.0, 0.0
        overruled = source == "evasion" and win.action is Action.STOP
        if overruled and not self._overruling:      # once an episode
            self.evasions_overruled += 1
            self.events.emit("safety", self.t_s, f"evasion overruled ({win.source}): {win.reason}", Severity.WARNING,
                             fields=zone.as_dict() if win.source == "safety" and zone is not None else None)
        self._overruling = overruled
        if not self.cfg.safety.needs_scans:         # no sensor: slower on the same arc
            cap = self.cfg.safety.blind_max_speed_m_s
            if abs(speed) > cap:
                yaw_rate *= cap / abs(speed)
                speed = math.copysign(cap, speed)
        self._transmit(now, speed, yaw_rate)

    def _rejoin(self, pose: Pose) -> None:
        """After an evasion, a way from where the rover is back onto the path it was
        following (the path's point it had got to), keeping the path's body clearance off
        the static map (:meth:`.mission.PathShaper.junction`): pure pursuit from off the path cuts straight
        across to it, which can graze wall corners.  A back-out
        under way is cancelled first, and the trail (what a later back-out drives along)
        starts again from here."""
        if self.mission.retreating:
            # a back-out decided before the evasion rests on where the rover was then: the
            # executive re-decides from here (the old back-out can lead into the obstacle)
            self.events.emit("event", self.t_s, "back-out cancelled by the evasion: re-deciding from here")
            self._end_retreat(None)
        new = self.mission.rejoin((pose.x_m, pose.y_m), REJOIN_OFF_PATH_M)
        if new is not None:
            self.recorder.log_plan(self.t_s, "plan/active", new)

    def _evade(self, pose: Pose, speed: float, yaw_rate: float, scan) -> tuple[float, float]:
        """The evasion layer over the command about to be sent (:mod:`iaco_onboard.evasion`):
        the command itself, or the manoeuvre that keeps the rover clear of a track about to
        run into it.  Starting and ending an evasion are events."""
        # the rollouts start from the rover's measured motion (the last command only before any is measured)
        v_meas, w_meas = self.measured_motion()
        if v_meas is None:
            v_meas, w_meas = self._last_cmd
        res = self.evasion.check((pose.x_m, pose.y_m, pose.yaw_rad), v_meas, w_meas, speed, yaw_rate,
                                 self.t_s, self._tracks, self._last_scan_stamp_us / 1e6, self.static_grid,
                                 scan.points_xy, scan.static)
        if res.started:
            self.evasions += 1
            self.events.emit("evasion", self.t_s, f"evasion: {res.reason}", Severity.WARNING, fields=res.as_dict())
        elif res.ended:
            self.events.emit("evasion", self.t_s, f"evasion ended: {res.reason}", fields=res.as_dict())
            self._rejoin(pose)
        if res.active:
            return res.speed_m_s, res.yaw_rate_rad_s
        return speed, yaw_rate
