"""Typed messages: everything that crosses the link, with units in the field names.

Frames (fixed once for the project; see README "Frames"):

* **Map frame** (what the planner and the sim world use): x right/east, y up/north, z up,
  yaw counter-clockwise from +x, in radians, wrapped to (-pi, pi].  Metric map coordinates
  are those of :class:`iaco_onboard.grid.OccupancyGrid` (origin at the map's lower-left).
* **Body frame**: x forward, y left, yaw rate positive counter-clockwise (seen from above).
* MAVLink uses NED / FRD; :mod:`firmware_iface.mavlink.mapping` converts, nowhere else:
  ``x_map = y_ned (east)``, ``y_map = x_ned (north)``, ``yaw_map = pi/2 - yaw_ned``,
  ``yaw_rate_body_flu = -yaw_rate_frd``, scan angle CCW = -(angle CW from forward).

Stamps: ``stamp_us`` is the **vehicle's** clock (microseconds since vehicle boot), so the
planner can time its decisions by it and the sim may run faster than real time.

Every message validates itself on construction (``ValueError`` naming field and value);
decoders turn that into a counted bad frame, never into a crash or a setpoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import ClassVar, Union


def _finite(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")


def _stamp(value: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise ValueError(f"stamp_us must be a non-negative integer, got {value!r}")


def wrap_angle_rad(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    a = math.remainder(a, 2.0 * math.pi)
    return math.pi if a <= -math.pi else a


class Severity(int, Enum):
    """MAVLink MAV_SEVERITY values (0 = emergency ... 7 = debug)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class VehicleMode(str, Enum):
    """Vehicle control modes both backends can express (ArduPilot Rover names).

    The MAVLink backend maps them to Rover custom modes (MANUAL 0, HOLD 4, AUTO 10,
    GUIDED 15); the AgileX CAN base knows only STANDBY (remote control) and GUIDED (CAN
    command mode)."""

    MANUAL = "MANUAL"
    HOLD = "HOLD"
    AUTO = "AUTO"
    GUIDED = "GUIDED"
    STANDBY = "STANDBY"
    UNKNOWN = "UNKNOWN"


# ----------------------------------------------------------------- companion -> vehicle
@dataclass(frozen=True)
class VelocitySetpoint:
    """Body-frame motion command for a differential-drive rover."""

    stamp_us: int
    speed_m_s: float
    yaw_rate_rad_s: float

    def __post_init__(self) -> None:
        _stamp(self.stamp_us)
        _finite("speed_m_s", self.speed_m_s)
        _finite("yaw_rate_rad_s", self.yaw_rate_rad_s)


class CompanionState(str, Enum):
    IDLE = "idle"            # no goal
    PLANNING = "planning"
    DRIVING = "driving"
    WAITING = "waiting"      # Case 2 wait, or waiting for operator / link
    HOLDING = "holding"      # safety stop
    FAULT = "fault"


@dataclass(frozen=True)
class CompanionHeartbeat:
    """The planner's 1 Hz heartbeat."""

    stamp_us: int
    state: CompanionState

    def __post_init__(self) -> None:
        _stamp(self.stamp_us)
        object.__setattr__(self, "state", CompanionState(self.state))


class CommandKind(str, Enum):
    ARM = "arm"
    DISARM = "disarm"
    SET_MODE = "set_mode"                # ``mode`` names the VehicleMode
    SET_MESSAGE_RATE = "set_message_rate"  # ``message`` a telemetry name, ``rate_hz``
    READ_MISSION = "read_mission"        # MAVLink: fetch the autopilot's mission


@dataclass(frozen=True)
class VehicleCommand:
    """A command to the vehicle, answered by a :class:`CommandAck`."""

    kind: CommandKind
    mode: VehicleMode | None = None
    message: str | None = None
    rate_hz: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", CommandKind(self.kind))
        if self.mode is not None:
            object.__setattr__(self, "mode", VehicleMode(self.mode))
        if self.kind is CommandKind.SET_MODE and self.mode is None:
            raise ValueError("set_mode needs a mode")
        _finite("rate_hz", self.rate_hz)
        if self.rate_hz < 0:
            raise ValueError(f"rate_hz must be >= 0, got {self.rate_hz}")


@dataclass(frozen=True)
class GoalResponse:
    """The planner's answer to a :class:`GoalRequest` (COMMAND_ACK on MAVLink)."""

    request_id: int
    accepted: bool
    reason: str = ""


# ------------------------------------------------------------------ both directions
@dataclass(frozen=True)
class StatusText:
    """Human-readable event (MAVLink STATUSTEXT); the planner's decisions travel as these."""

    stamp_us: int
    severity: Severity
    text: str

    MAX_CHARS: ClassVar[int] = 200

    def __post_init__(self) -> None:
        _stamp(self.stamp_us)
        object.__setattr__(self, "severity", Severity(int(self.severity)))
        if not isinstance(self.text, str):
            raise ValueError(f"text must be a string, got {type(self.text).__name__}")
        if len(self.text) > self.MAX_CHARS:
            object.__setattr__(self, "text", self.text[: self.MAX_CHARS])


# ----------------------------------------------------------------- vehicle -> companion
@dataclass(frozen=True)
class VehicleState:
    """Vehicle heartbeat: mode and arming.  ``accepts_setpoints`` is True only when the
    vehicle would act on velocity setpoints (armed and GUIDED / CAN mode enabled)."""

    mode: VehicleMode
    armed: bool
    stamp_us: int = 0
    failsafe: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", VehicleMode(self.mode))
        _stamp(self.stamp_us)

    @property
    def accepts_setpoints(self) -> bool:
        return self.armed and self.mode is VehicleMode.GUIDED


@dataclass(frozen=True)
class Pose:
    """Vehicle pose in the map frame."""

    stamp_us: int
    x_m: float
    y_m: float
    yaw_rad: float

    def __post_init__(self) -> None:
        _stamp(self.stamp_us)
        for n in ("x_m", "y_m", "yaw_rad"):
            _finite(n, getattr(self, n))


@dataclass(frozen=True)
class Velocity:
    """Vehicle velocity: ``vx_m_s``/``vy_m_s`` in the map frame, yaw rate CCW."""

    stamp_us: int
    vx_m_s: float
    vy_m_s: float
    yaw_rate_rad_s: float

    def __post_init__(self) -> None:
        _stamp(self.stamp_us)
        for n in ("vx_m_s", "vy_m_s", "yaw_rate_rad_s"):
            _finite(n, getattr(self, n))


@dataclass(frozen=True)
class ObstacleScan:
    """A 360° sector scan (MAVLink OBSTACLE_DISTANCE semantics, in SI units).

    Sector i points at body angle ``angle_start_rad + i * increment_rad`` (CCW from
    forward) and holds the minimum range seen in it: ``inf`` = nothing within
    ``max_range_m``; ``nan`` = no valid reading for the sector.

    ``coarse``: the sectors are wide (an autopilot's 8 DISTANCE_SENSOR proximity sectors of
    45 deg): a return may lie at *any* bearing of its sector, so a consumer must take it at
    every bearing of the sector (the sector's nearest edge included), never at its centre only.
    """

    stamp_us: int
    angle_start_rad: float
    increment_rad: float
    ranges_m: tuple[float, ...]
    min_range_m: float
    max_range_m: float
    coarse: bool = False

    def __post_init__(self) -> None:
        _stamp(self.stamp_us)
        for n in ("angle_start_rad", "increment_rad", "min_range_m", "max_range_m"):
            _finite(n, getattr(self, n))
        if not 0 < self.increment_rad <= 2 * math.pi:
            raise ValueError(f"increment_rad must be in (0, 2pi], got {self.increment_rad}")
        if not 0 <= self.min_range_m < self.max_range_m:
            raise ValueError(f"need 0 <= min_range_m < max_range_m, got {self.min_range_m}, {self.max_range_m}")
        ranges = tuple(float(r) for r in self.ranges_m)
        if not ranges:
            raise ValueError("ranges_m is empty")
        if len(ranges) * self.increment_rad > 2 * math.pi + 1e-9:
            raise ValueError(f"{len(ranges)} sectors of {self.increment_rad} rad exceed a full turn")
        for i, r in enumerate(ranges):
            if r < 0 or (math.isinf(r) and r < 0):
                raise ValueError(f"ranges_m[{i}] negative: {r}")
        object.__setattr__(self, "ranges_m", ranges)

    def sector_angles_rad(self) -> list[float]:
        return [self.angle_start_rad + i * self.increment_rad for i in range(len(self.ranges_m))]


class GoalSource(str, Enum):
    MISSION = "mission"            # read back from the autopilot's mission
    REPOSITION = "reposition"      # COMMAND_INT MAV_CMD_DO_REPOSITION to the companion
    POSITION_TARGET = "position_target"  # SET_POSITION_TARGET_LOCAL_NED with a position mask
    CAN = "can"


@dataclass(frozen=True)
class GoalRequest:
    """A goal from a ground station, in the map frame; answer with :class:`GoalResponse`
    quoting ``request_id`` (the backend maps it back to the wire's ack)."""

    request_id: int
    x_m: float
    y_m: float
    source: GoalSource

    def __post_init__(self) -> None:
        _finite("x_m", self.x_m)
        _finite("y_m", self.y_m)
        object.__setattr__(self, "source", GoalSource(self.source))


@dataclass(frozen=True)
class GeoOrigin:
    """Where the vehicle's local frame is on the Earth (MAVLink GPS_GLOBAL_ORIGIN, or
    HOME_POSITION with home's local position).  Degrees WGS-84; ``local_x_m``/``local_y_m``
    are the point's position in the map frame as the vehicle reports it (0, 0 for the
    origin itself)."""

    stamp_us: int
    lat_deg: float
    lon_deg: float
    kind: str = "origin"            # "origin" (GPS_GLOBAL_ORIGIN) or "home" (HOME_POSITION)
    local_x_m: float = 0.0
    local_y_m: float = 0.0

    def __post_init__(self) -> None:
        _stamp(self.stamp_us)
        for n in ("lat_deg", "lon_deg", "local_x_m", "local_y_m"):
            _finite(n, getattr(self, n))
        if not (-90.0 <= self.lat_deg <= 90.0 and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"lat/lon out of range: {self.lat_deg}, {self.lon_deg}")
        if self.kind not in ("origin", "home"):
            raise ValueError(f"kind must be 'origin' or 'home', got {self.kind!r}")


@dataclass(frozen=True)
class TelemetryRate:
    """The outcome of the companion's rate negotiation for one telemetry stream: what it
    asked for first, what the vehicle granted (0 = nothing granted: the vehicle's default
    rate, or none), and the vehicle's answer to the last request."""

    message: str
    requested_hz: float
    granted_hz: float
    result: str = ""

    def __post_init__(self) -> None:
        _finite("requested_hz", self.requested_hz)
        _finite("granted_hz", self.granted_hz)


@dataclass(frozen=True)
class CommandAck:
    """The vehicle's answer to a :class:`VehicleCommand`."""

    kind: CommandKind
    accepted: bool
    reason: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", CommandKind(self.kind))


Message = Union[VelocitySetpoint, CompanionHeartbeat, VehicleCommand, GoalResponse, StatusText,
                VehicleState, Pose, Velocity, ObstacleScan, GoalRequest, CommandAck, GeoOrigin, TelemetryRate]

#: What each side may send (the other side receives exactly these).
COMPANION_SENDS = (VelocitySetpoint, CompanionHeartbeat, VehicleCommand, GoalResponse, StatusText)
VEHICLE_SENDS = (VehicleState, Pose, Velocity, ObstacleScan, GoalRequest, CommandAck, StatusText, GeoOrigin,
                 TelemetryRate)

__all__ = [
    "wrap_angle_rad", "Severity", "VehicleMode", "VelocitySetpoint", "CompanionState",
    "CompanionHeartbeat", "CommandKind", "VehicleCommand", "GoalResponse", "StatusText",
    "VehicleState", "Pose", "Velocity", "ObstacleScan", "GoalSource", "GoalRequest",
    "CommandAck", "GeoOrigin", "TelemetryRate", "Message", "COMPANION_SENDS", "VEHICLE_SENDS",
]
