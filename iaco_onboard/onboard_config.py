"""The planner's configuration: ``configs/onboard.toml`` as typed, validated tables.

Every key has a default, a unit in its name and one line of meaning (:func:`~iaco_onboard.config.knob`);
unknown keys and bad values are rejected at load with one line naming the key
(:func:`~iaco_onboard.config.from_dict`).  ``iaco-onboard --print-config`` prints them all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from .collision import ExecutiveParams
from .config import from_dict, knob, read_toml, require, table
from .evasion import EvasionParams
from .follower import FollowerParams
from .grid import MoveRule
from .planners import iaco
from .safety import SafetyParams
from .tracker import TRACKER_KEYS, TrackerParams
from .vehicle import VehicleParams

#: Scan sources (``[link].scan_source``, ``--scan-source``).
SCAN_SOURCES = ("link", "distance-sensor")


@dataclass(frozen=True)
class LinkParams:
    """Link health rules (wall-clock seconds) and streaming rates."""

    pose_timeout_s: float = knob(0.5, "wall clock: hold when no pose came for this long (longer at a low granted rate)")
    vehicle_timeout_s: float = knob(3.0, "wall clock: hold when no vehicle heartbeat came for this long")
    setpoint_rate_hz: float = knob(20.0, "setpoints stream at least this often (zeros when not driving; >= 10)")
    wait_vehicle_s: float = knob(30.0, "exit when no vehicle appears within this")
    abort_after_lost_s: float = knob(0.0, "exit when the vehicle has been silent this long (0 = never)")
    pose_rate_hz: float = knob(50.0, "pose rate asked of the vehicle (LOCAL_POSITION_NED + ATTITUDE)")
    distance_sensor_rate_hz: float = knob(10.0, 'DISTANCE_SENSOR rate asked with scan_source = "distance-sensor"')
    scan_source: str = knob("link", '"link" (OBSTACLE_DISTANCE) | "distance-sensor" | a serial lidar (ld06:/dev/ttyUSB0)')
    loop_timeout_s: float = knob(0.3, "wall clock: the supervisor stops the rover when the loop is silent this long")

    def validate(self) -> None:
        require(self.pose_timeout_s > 0, "pose_timeout_s must be > 0")
        require(self.vehicle_timeout_s > 0, "vehicle_timeout_s must be > 0")
        require(self.setpoint_rate_hz >= 10, "setpoint_rate_hz must be >= 10 (vehicles fail safe below that)")
        require(self.wait_vehicle_s > 0, "wait_vehicle_s must be > 0")
        require(self.abort_after_lost_s >= 0, "abort_after_lost_s must be >= 0")
        require(self.pose_rate_hz > 0, "pose_rate_hz must be > 0")
        require(self.distance_sensor_rate_hz > 0, "distance_sensor_rate_hz must be > 0")
        require(self.scan_source in SCAN_SOURCES or is_lidar_spec(self.scan_source),
                f"scan_source must be one of {SCAN_SOURCES} or a serial lidar (rplidar:/dev/ttyUSB0[,baud], "
                f"ld06:/dev/ttyUSB0, ld19:…), got {self.scan_source!r}")
        require(self.loop_timeout_s > 0, "loop_timeout_s must be > 0")

    def telemetry_rates_hz(self) -> dict:
        """The rates to ask a MAVLink vehicle for (stream name -> Hz)."""
        rates = {"LOCAL_POSITION_NED": self.pose_rate_hz, "ATTITUDE": self.pose_rate_hz, "SYS_STATUS": 1.0}
        if self.scan_source == "distance-sensor":
            rates["DISTANCE_SENSOR"] = self.distance_sensor_rate_hz
        return rates


def is_lidar_spec(text: str) -> bool:
    """Whether ``text`` names a serial lidar on the companion (``rplidar:…``, ``ld06:…``)."""
    from .perception.lidar import parse_scan_source
    try:
        parse_scan_source(text)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class LidarParams:
    """A serial lidar on the companion (``[link] scan_source = "ld06:/dev/ttyUSB0"``): how it
    sits on the body (x forward, y left, m; its zero direction CCW from forward, rad) and the
    ranges it is trusted in (m)."""

    mount_x_m: float = knob(0.0, "the lidar's position forward of the rover centre")
    mount_y_m: float = knob(0.0, "the lidar's position left of the rover centre")
    mount_yaw_rad: float = knob(0.0, "the lidar's zero direction, CCW from the rover's forward")
    min_range_m: float = knob(0.15, "returns nearer than this are not trusted")
    max_range_m: float = knob(12.0, "returns farther than this are not trusted")

    def validate(self) -> None:
        require(0 <= self.min_range_m < self.max_range_m, "need 0 <= min_range_m < max_range_m")
        require(all(math.isfinite(v) for v in (self.mount_x_m, self.mount_y_m, self.mount_yaw_rad)),
                "the lidar's mount must be finite")


#: The ``[planning.iaco]`` keys: the paper's Step 1 parameters and the engine; the rest of
#: :class:`~iaco_onboard.planners.iaco.IacoParams` stays at its defaults onboard.
ONBOARD_IACO_KEYS = ("ants", "iterations", "alpha", "beta", "q", "c", "rho_min", "engine")


@dataclass(frozen=True)
class PlanningParams:
    """Global and detour planning (``[planning]``, ``[planning.iaco]``)."""

    rule: str = knob("strict", "move rule on the inflated map: cornercut | nosqueeze | strict | 4conn")
    smooth: bool = knob(True, "line-of-sight shortening of the IACO path")
    seed: int = knob(1, "seed of the planner's random generator (runs repeat exactly)")
    global_time_budget_s: float = knob(2.0, "wall-time budget of a global plan")
    detour_time_budget_s: float = knob(0.05, "wall-time budget of a detour plan")
    detour_ants: int = knob(20, "ants of a detour plan")
    detour_iterations: int = knob(30, "iterations of a detour plan")
    goal_tolerance_m: float = knob(0.3, "the goal is reached within this")
    smoothing_margin_m: float = knob(0.1, "shortened segments keep Dr/2 + this off obstacles")
    detour_subdivision: int = knob(2, "detours plan in cells this many times smaller than the map's (1..4)")
    stuck_replan_s: float = knob(30.0, "no progress this long (vehicle s): replan round the tracks' routes "
                                       "and resting places (0 = never)")
    iaco: iaco.IacoParams = table(iaco.IacoParams, ONBOARD_IACO_KEYS)

    def validate(self) -> None:
        MoveRule.parse(self.rule)
        require(self.global_time_budget_s > 0, "global_time_budget_s must be > 0")
        require(self.detour_time_budget_s > 0, "detour_time_budget_s must be > 0")
        require(self.detour_ants >= 1 and self.detour_iterations >= 1, "detour_ants and detour_iterations must be >= 1")
        require(self.goal_tolerance_m > 0, "goal_tolerance_m must be > 0")
        require(self.smoothing_margin_m >= 0, "smoothing_margin_m must be >= 0")
        require(self.detour_subdivision in (1, 2, 3, 4), "detour_subdivision must be 1, 2, 3 or 4")
        require(self.stuck_replan_s >= 0, "stuck_replan_s must be >= 0")


@dataclass(frozen=True)
class OnboardConfig:
    """Everything ``configs/onboard.toml`` may say (tables of the same names)."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    link: LinkParams = field(default_factory=LinkParams)
    planning: PlanningParams = field(default_factory=PlanningParams)
    follower: FollowerParams = field(default_factory=FollowerParams)
    tracker: TrackerParams = table(TrackerParams, TRACKER_KEYS)
    executive: ExecutiveParams = field(default_factory=ExecutiveParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    evasion: EvasionParams = field(default_factory=EvasionParams)
    lidar: LidarParams = field(default_factory=LidarParams)

    @classmethod
    def load(cls, path: "str | Path") -> "OnboardConfig":
        return from_dict(cls, read_toml(path), str(path))

    def with_rover(self, rover_diameter_m: float) -> "OnboardConfig":
        """This config for a rover of diameter Dr (e.g. a scenario's).  Every layer reads
        the one vehicle model by reference: nothing else changes."""
        return replace(self, vehicle=replace(self.vehicle, rover_diameter_m=rover_diameter_m))
