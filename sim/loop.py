"""The simulation loop: one sim clock, wall pacing and the lockstep guard.

Clock: sim time ``t_s`` advances by exactly ``physics_dt_s`` per :meth:`Simulation.step`;
it drives the rover, obstacle motion and every telemetry ``stamp_us`` (= round(t_s * 1e6),
the vehicle clock; the first message is stamped after the first step, so never 0).
``speed`` scales wall pacing only (1 = real time, ``inf`` = as fast as it goes); the
physics step never changes.

Lockstep (for ``speed = inf`` and high factors): the planner echoes, in
``VelocitySetpoint.stamp_us``, the vehicle stamp of the pose it computed from.  Sim time
may lead the newest setpoint stamp by at most ``max_setpoint_lead_s``; beyond that the sim
waits for the planner.  If no setpoint arrives for ``lockstep_grace_wall_s`` of *wall*
time, sim time proceeds alone, paced at real time (so a dead planner still leads to the
failsafe in sim time), until the planner's echo catches up again.  Real time, not ``speed``:
a planner that missed an echo (the lossy link dropped the poses it would have answered)
must not find the vehicle seconds further on, sent there by stale setpoints.
A setpoint stamped ahead of the sim clock is no echo (it answers a pose of a previous run
of the sim) and does not count.  Unstamped links (newest setpoint has ``stamp_us == 0``)
and the time before the first echo arrives: no lockstep is possible, so the sim paces by
wall time at ``min(speed, UNSTAMPED_MAX_FACTOR)`` (10x).

Per step: drain the link -> vehicle model -> rover kinematics -> obstacles -> contacts and
ground truth -> telemetry (Pose + Velocity every step, the backend rate-limits them by
stamp; ObstacleScan at ``lidar.rate_hz``; VehicleState at ``vehicle_state_rate_hz`` and at
once on a change; the vehicle's StatusText / CommandAck as they come).

In-process driving (the campaign's SIL loop, :mod:`sim.campaign.sil`): :meth:`Simulation.drive`
steps without any wall pacing or lockstep and calls the driver after every step; the driver
delivers the telemetry to its planner and answers within the step, so sim time is the one
clock of both.

Perturbations (scenario keys, 0 by default = none): ``rover.pose_noise_std_m`` /
``pose_noise_yaw_std_rad`` add white noise to each *reported* Pose (ground truth, contacts
and the lidar's origin stay true), drawn from a Generator of its own (seeded from the run's
seed) so the lidar noise stream is the same with or without it.

Each contact episode in the report carries ``rover_speed_m_s``, the rover's speed at its
first step (moving vs standing), and ``rover_closing_m_s``, the part of its velocity that
pointed at the contact point then (a contact the rover drove into vs one it was backing away
from, or crossing in front of, when the obstacle caught it).

Obstacle clock: with ``obstacles_clock = "first_setpoint"`` (default) moving obstacles
stand at their t = 0 position until the vehicle accepts its first setpoint and then move
on (t_obstacle = t - t_first_setpoint), so a scenario's timing does not depend on how long
the planner process takes to start; ``"boot"`` uses sim time directly.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from firmware_iface.link import Link, LinkError, backend_for
from firmware_iface.messages import Pose, Velocity, VelocitySetpoint

from .lidar import Lidar
from .obstacles import motion_for
from .report import GroundTruth
from .rover import RoverKinematics
from .scenario import Scenario
from .vehicle import VehicleModel
from .world import World

log = logging.getLogger(__name__)

UNSTAMPED_MAX_FACTOR = 10.0
MAX_MSGS_PER_STEP = 500
LOCKSTEP_POLL_S = 0.002


def profile_for(url: str) -> str:
    try:
        return "agilex" if backend_for(url) == "can" else "ardupilot"
    except LinkError:
        return "ardupilot"


class Simulation:
    """The whole vehicle side for one scenario over one link."""

    def __init__(self, scenario: Scenario, link: Link, *, speed: float = math.inf, seed: int | None = None,
                 profile: str | None = None, gui: bool = False, duration_s: float | None = None,
                 exit_on_goal: bool = True, recorder=None):
        w = scenario.world
        self.scenario = scenario
        self.link = link
        self.speed = float(speed)
        self.seed = w.seed if seed is None else int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.dt = w.physics_dt_s
        self.duration_s = duration_s
        self.exit_on_goal = exit_on_goal
        if profile is None or profile == "auto":
            profile = w.profile if w.profile != "auto" else profile_for(link.url)
        self.vehicle = VehicleModel(profile, w.setpoint_timeout_s)
        self.world = World(scenario, gui=gui)
        sx, sy = scenario.start_xy_m
        self.rover = RoverKinematics.from_spec(sx, sy, w.start_yaw_rad, w.rover)
        self.world.place_rover(sx, sy, self.rover.state.yaw_rad)
        self.tracks = [motion_for(t.spec, t.route_xy_m) for t in scenario.tracks]
        rs = w.rover
        self._pose_noise = (rs.pose_noise_std_m, rs.pose_noise_yaw_std_rad) \
            if (rs.pose_noise_std_m > 0 or rs.pose_noise_yaw_std_rad > 0) else None
        self._pose_rng = np.random.default_rng([self.seed, 1]) if self._pose_noise else None
        self.lidar = Lidar(w.lidar, self.world, self.rng) if w.lidar.enabled else None
        self.truth = GroundTruth([t.spec.name for t in scenario.tracks], [t.spec.diameter_m for t in scenario.tracks],
                                 scenario.rover_diameter_m, scenario.goal_xy_m, w.goal_tolerance_m)
        self.recorder = recorder
        self.t_s = 0.0
        self.steps = 0
        self._scan_period = 1.0 / w.lidar.rate_hz
        self._state_period = 1.0 / w.vehicle_state_rate_hz
        self._next_scan_s = 0.0
        self._next_state_s = 0.0
        self.newest_sp_stamp_us: int | None = None
        self.last_sp_wall: float = -math.inf
        self.lockstep_wait_wall_s = 0.0    # wall time spent waiting for the planner
        self.lockstep_grace_runs = 0       # times sim time went on alone after the grace expired
        self._on_grace = False             # the last step went on alone: pace it at real time
        self.send_errors = 0
        self.last_scan = None
        self.trail: list[tuple[float, float, float]] = []
        self.wall_start = time.monotonic()
        self.wall_time_s = 0.0
        self._place_obstacles()
        if recorder is not None:
            recorder.log_world(self)

    # ------------------------------------------------------------------ inputs
    def _handle(self, msg) -> None:
        if isinstance(msg, VelocitySetpoint) and msg.stamp_us <= round(self.t_s * 1e6):
            # only an echo of a stamp this vehicle sent paces it: a stamp ahead of its clock
            # echoes a pose of an earlier life of the vehicle (the sim restarted under a
            # running planner) and would let sim time race ahead unwatched
            before = self.newest_sp_stamp_us
            self.newest_sp_stamp_us = msg.stamp_us if self.newest_sp_stamp_us is None or msg.stamp_us == 0 \
                else max(self.newest_sp_stamp_us, msg.stamp_us)
            # the grace clock restarts only when the planner catches up: setpoints that keep
            # echoing an old stamp (a planner holding because telemetry is still at its
            # 1 Hz default) must not stall sim time, or telemetry scheduled on sim time
            # would never come and both sides would wait for each other
            if before is None or self.newest_sp_stamp_us != before:
                self.last_sp_wall = time.monotonic()
        self.vehicle.handle(msg, self.t_s, self.rover.state.speed_m_s)

    def poll(self, timeout_s: float = 0.0) -> int:
        """Handle every message waiting on the link (the first within ``timeout_s``)."""
        n = 0
        while n < MAX_MSGS_PER_STEP:
            try:
                msg = self.link.recv(timeout_s if n == 0 else 0.0)
            except LinkError:
                return n
            if msg is None:
                break
            self._handle(msg)
            n += 1
        return n

    def _send(self, msg) -> None:
        try:
            self.link.send(msg)
        except (LinkError, OSError) as exc:
            self.send_errors += 1
            if self.send_errors == 1:
                log.warning("send failed: %s", exc)

    # ------------------------------------------------------------------ stepping
    def obstacle_time_s(self, t_s: float | None = None) -> float:
        t = self.t_s if t_s is None else t_s
        if self.scenario.world.obstacles_clock == "boot":
            return t
        first = self.vehicle.first_setpoint_s
        return 0.0 if first is None else max(0.0, t - first)

    def _place_obstacles(self) -> None:
        tau = self.obstacle_time_s()
        for i, tr in enumerate(self.tracks):
            self.world.place_obstacle(i, *tr.position(tau))

    @property
    def stamp_us(self) -> int:
        return int(round(self.t_s * 1e6))

    def step(self) -> None:
        """One physics step: inputs, vehicle, rover, obstacles, truth, telemetry."""
        self.poll(0.0)
        st = self.rover.state
        v_cmd, w_cmd = self.vehicle.command(self.t_s, st.speed_m_s)
        self.rover.step(self.dt, v_cmd, w_cmd)
        self.steps += 1
        self.t_s = self.steps * self.dt
        st = self.rover.state
        self.world.place_rover(st.x_m, st.y_m, st.yaw_rad)
        self._place_obstacles()
        contacts = self.world.contacts()
        self.truth.update(self.t_s, (st.x_m, st.y_m), st.yaw_rad, st.speed_m_s, contacts,
                          self.world.obstacle_center_distances_m(), self.world.static_clearance_m())
        stamp = self.stamp_us
        if self._pose_noise is None:
            self._send(Pose(stamp, st.x_m, st.y_m, st.yaw_rad))
        else:
            sd, sy = self._pose_noise
            nx, ny, nyaw = self._pose_rng.normal(0.0, 1.0, 3)
            self._send(Pose(stamp, st.x_m + sd * nx, st.y_m + sd * ny,
                            math.remainder(st.yaw_rad + sy * nyaw, 2 * math.pi)))
        c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        self._send(Velocity(stamp, st.speed_m_s * c, st.speed_m_s * s, st.yaw_rate_rad_s))
        if self.lidar is not None and self.t_s + 1e-9 >= self._next_scan_s:
            self._next_scan_s += self._scan_period
            self.last_scan = self.lidar.scan(stamp, st.x_m, st.y_m, st.yaw_rad)
            self._send(self.last_scan)
        if self.vehicle.state_changed or self.t_s + 1e-9 >= self._next_state_s:
            if self.t_s + 1e-9 >= self._next_state_s:
                self._next_state_s += self._state_period
            self.vehicle.state_changed = False
            self._send(self.vehicle.vehicle_state(stamp))
        outbox = self.vehicle.outbox
        if outbox:
            self.vehicle.outbox = []
            for m in outbox:
                self._send(m)
        if self.recorder is not None:
            self.recorder.log_step(self, contacts, outbox)

    def done(self) -> str | None:
        """Why the run should end now, or None."""
        if self.duration_s is not None and self.t_s + 1e-9 >= self.duration_s:
            return "duration"
        since = self.truth.stopped_at_goal_since_s
        if self.exit_on_goal and since is not None and self.t_s - since >= self.scenario.world.goal_hold_s:
            return "goal"
        return None

    # ------------------------------------------------------------------ pacing
    def _stamped(self) -> bool:
        return bool(self.newest_sp_stamp_us)

    def pace_factor(self) -> float:
        if not self._stamped():
            return min(self.speed, UNSTAMPED_MAX_FACTOR)
        return min(self.speed, 1.0) if self._on_grace else self.speed

    def may_step(self) -> bool:
        """Lockstep guard: False while sim time would lead the planner too far."""
        self._on_grace = False
        if not self._stamped():
            return True
        lead = (self.t_s + self.dt) - self.newest_sp_stamp_us * 1e-6
        if lead <= self.scenario.world.max_setpoint_lead_s + 1e-9:
            return True
        if time.monotonic() - self.last_sp_wall > self.scenario.world.lockstep_grace_wall_s:
            self.lockstep_grace_runs += 1
            self._on_grace = True
            return True
        return False

    def run(self, should_stop=lambda: False) -> str:
        """Step until done (or ``should_stop()``); returns the reason."""
        wall_due = time.monotonic()
        self.wall_start = time.monotonic()
        reason = None
        try:
            while True:
                reason = self.done()
                if reason or should_stop():
                    reason = reason or "stopped"
                    break
                if not self.may_step():
                    waited = time.monotonic()
                    while not self.may_step() and not should_stop():
                        self.poll(LOCKSTEP_POLL_S)
                    self.lockstep_wait_wall_s += time.monotonic() - waited
                if should_stop():
                    reason = "stopped"
                    break
                self.step()
                f = self.pace_factor()
                if math.isfinite(f):
                    wall_due += self.dt / f
                    now = time.monotonic()
                    if wall_due > now:
                        # sleep, but keep serving the link
                        self.poll(wall_due - now)
                        rest = wall_due - time.monotonic()
                        if rest > 0:
                            time.sleep(rest)
                    elif now - wall_due > 0.25:
                        wall_due = now  # fell behind: don't burst to catch up
                else:
                    wall_due = time.monotonic()
        finally:
            self.wall_time_s = time.monotonic() - self.wall_start
        return reason

    def drive(self, after_step, should_stop=lambda: False) -> str:
        """Step as fast as it goes, no pacing and no lockstep, calling ``after_step()``
        after every step (an in-process driver delivering telemetry and answering within
        the step); stops when :meth:`done` says so, or when ``after_step()`` or
        ``should_stop()`` returns true ("stopped").  Returns the reason."""
        self.wall_start = time.monotonic()
        try:
            while True:
                reason = self.done()
                if reason:
                    return reason
                if should_stop():
                    return "stopped"
                self.step()
                if after_step():
                    return "stopped"
        finally:
            self.wall_time_s = time.monotonic() - self.wall_start

    # ------------------------------------------------------------------ report
    def report(self, end_reason: str | None = None) -> dict:
        c = self.vehicle.counters
        wall = self.wall_time_s or (time.monotonic() - self.wall_start)
        return self.truth.to_dict(
            scenario=self.scenario.name, scenario_file=str(self.scenario.path), seed=self.seed,
            profile=self.vehicle.profile, link=self.link.url, end_reason=end_reason,
            distance_m=self.rover.state.distance_m,
            failsafe_events=[e.as_dict() for e in self.vehicle.failsafe_events],
            sim_time_s=self.t_s, wall_time_s=wall,
            real_time_factor=(self.t_s / wall) if wall > 0 else None,
            first_setpoint_s=self.vehicle.first_setpoint_s,
            setpoints_received=c.setpoints_received, setpoints_accepted=c.setpoints_accepted,
            obstacle_distance_received=c.obstacle_distance_received,
            setpoints_rejected=c.setpoints_rejected, setpoint_reject_reasons=dict(c.reject_reasons),
            commands_received=c.commands, final_mode=self.vehicle.mode.value, final_armed=self.vehicle.armed,
            final_pose={"x_m": round(self.rover.state.x_m, 4), "y_m": round(self.rover.state.y_m, 4),
                        "yaw_rad": round(self.rover.state.yaw_rad, 4)},
            goal_xy_m=list(self.scenario.goal_xy_m), start_xy_m=list(self.scenario.start_xy_m),
            steps=self.steps, physics_dt_s=self.dt, send_errors=self.send_errors,
            lockstep_wait_wall_s=round(self.lockstep_wait_wall_s, 3), lockstep_grace_runs=self.lockstep_grace_runs,
            recording_dropped_calls=self.recorder.dropped_calls if self.recorder is not None else 0,
        )

    def close(self) -> None:
        if self.recorder is not None:
            try:
                self.recorder.close(self)
            finally:
                self.recorder = None
        self.world.close()
