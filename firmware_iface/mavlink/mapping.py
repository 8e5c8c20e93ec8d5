"""Typed messages (:mod:`firmware_iface.messages`) ↔ MAVLink 2 messages, both directions.

The frame transform is defined once in :mod:`firmware_iface.messages` (map x east, y north,
yaw counter-clockwise from east) and applied only here, against MAVLink's NED / FRD:

* VelocitySetpoint ↔ SET_POSITION_TARGET_LOCAL_NED, MAV_FRAME_BODY_NED, type_mask 0x05E7
  (vx/vy + yaw rate; position, vz, accelerations and yaw ignored; read back also in
  BODY_OFFSET_NED and LOCAL_NED).  Yaw rate on the wire is NED/FRD (clockwise positive):
  ``yaw_rate_wire = -yaw_rate_rad_s``.
* Pose + Velocity ↔ LOCAL_POSITION_NED (position, NED velocity: ``x_m = y_ned``,
  ``y_m = x_ned``) + ATTITUDE (``yaw_ned = pi/2 - yaw_rad``, yaw rate negated).
  ``stamp_us = time_boot_ms * 1000`` (1 ms resolution).
* ObstacleScan ↔ OBSTACLE_DISTANCE (72 sectors, cm, MAV_FRAME_BODY_FRD, clockwise angles;
  UINT16_MAX = unknown ↔ nan, ``max_distance + 1`` = nothing seen ↔ inf).  The autopilot's
  8 DISTANCE_SENSOR proximity sectors → one coarse 8-sector ObstacleScan.
* VehicleState ↔ HEARTBEAT (Rover custom modes MANUAL 0, HOLD 4, AUTO 10, GUIDED 15,
  STANDBY ↔ INITIALISING 16); CompanionHeartbeat ↔ HEARTBEAT of an ONBOARD_CONTROLLER whose
  ``custom_mode`` carries the CompanionState index.
* Goals on the wire (mission items, position targets, DO_REPOSITION) → map x/y in metres:
  LOCAL_NED, LOCAL_ENU, LOCAL_OFFSET_NED (from the last pose) and the global frames through
  a local tangent plane (:mod:`iaco_onboard.geo`).

Functions here are pure: no link state, no I/O.  A frame that decodes but does not map
raises :class:`BadFrame` with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav2

from ..messages import (CompanionHeartbeat, CompanionState, ObstacleScan, Pose, Velocity, VehicleMode, VehicleState,
                        VelocitySetpoint, wrap_angle_rad)

#: SET_POSITION_TARGET type_mask bits (POSITION_TARGET_TYPEMASK).
TM_X, TM_Y, TM_Z = 0x001, 0x002, 0x004
TM_VX, TM_VY, TM_VZ = 0x008, 0x010, 0x020
TM_ACCEL = 0x040 | 0x080 | 0x100
TM_YAW, TM_YAW_RATE = 0x400, 0x800
#: vx + vy + yaw rate (everything else ignored) — what ArduPilot Rover expects.
TYPE_MASK_VEL_YAW_RATE = 0x05E7

#: ArduPilot Rover custom modes (Rover/mode.h enum Number).
ROVER_MODES = {VehicleMode.MANUAL: 0, VehicleMode.HOLD: 4, VehicleMode.AUTO: 10,
               VehicleMode.GUIDED: 15, VehicleMode.STANDBY: 16}
ROVER_MODE_NAMES = {v: k for k, v in ROVER_MODES.items()}
UNKNOWN_CUSTOM_MODE = 0xFFFF

#: Telemetry names usable in SET_MESSAGE_RATE and ``telemetry_rates_hz`` → MAVLink message id.
STREAM_IDS = {"HEARTBEAT": 0, "SYS_STATUS": 1, "ATTITUDE": 30, "LOCAL_POSITION_NED": 32,
              "MISSION_CURRENT": 42, "GPS_GLOBAL_ORIGIN": 49, "DISTANCE_SENSOR": 132,
              "HOME_POSITION": 242, "OBSTACLE_DISTANCE": 330}
STREAM_NAMES = {v: k for k, v in STREAM_IDS.items()}

UINT16_MAX = 0xFFFF
OBSTACLE_SECTORS = 72
#: Bytes of text in one STATUSTEXT; longer texts go in chunks sharing an id.
STATUSTEXT_CHUNK = 50
#: GCS_MAVLINK::send_proximity(): one DISTANCE_SENSOR per proximity sector (8 x 45 deg,
#: orientation = sector, ids from PROXIMITY_SENSOR_ID_START).
PROXIMITY_SECTORS = 8
PROXIMITY_SENSOR_ID_START = 10
#: GLOBAL, GLOBAL_RELATIVE_ALT(_INT), GLOBAL_INT, TERRAIN(_INT).
GLOBAL_FRAMES = (0, 3, 5, 6, 10, 11)


class BadFrame(ValueError):
    """A frame decoded but does not map to a typed message; the text says why."""


@dataclass(frozen=True)
class MissionItem:
    """One stored mission item (MISSION_ITEM_INT fields; x/y as on the wire)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


def mission_item_of(m) -> MissionItem:
    """A MISSION_ITEM_INT as a :class:`MissionItem`."""
    return MissionItem(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1,
                       m.param2, m.param3, m.param4, m.x, m.y, m.z)


def mission_item_message(it: MissionItem, target_sysid: int, target_compid: int):
    """A stored item back on the wire, as MISSION_ITEM_INT (mission type 0)."""
    return mav2.MAVLink_mission_item_int_message(
        target_sysid, target_compid, it.seq, it.frame, it.command, it.current, it.autocontinue,
        it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0)


def time_boot_ms(stamp_us: int) -> int:
    """A message stamp (us) as MAVLink's ``time_boot_ms`` (uint32)."""
    return (stamp_us // 1000) & 0xFFFFFFFF


# ----------------------------------------------------------------------------- setpoints
def setpoint_message(sp: VelocitySetpoint, target_sysid: int, target_compid: int):
    """VelocitySetpoint → SET_POSITION_TARGET_LOCAL_NED in BODY_NED (speed forward, yaw rate FRD)."""
    return mav2.MAVLink_set_position_target_local_ned_message(
        time_boot_ms(sp.stamp_us), target_sysid, target_compid, mav2.MAV_FRAME_BODY_NED,
        TYPE_MASK_VEL_YAW_RATE, 0.0, 0.0, 0.0, float(sp.speed_m_s), 0.0, 0.0,
        0.0, 0.0, 0.0, 0.0, -float(sp.yaw_rate_rad_s))


def speed_and_yaw_rate_of(m, last_pose: "Pose | None") -> tuple[float, float]:
    """A velocity SET_POSITION_TARGET_LOCAL_NED → (speed along the heading m/s, yaw rate CCW
    rad/s); fields its type_mask ignores count 0.  BODY_NED / BODY_OFFSET_NED: vx is the
    speed; LOCAL_NED: (vx, vy) north/east projected on the heading of ``last_pose``.
    BadFrame for another frame, or LOCAL_NED without a pose.  Values are not range-checked."""
    mask = m.type_mask
    vx, vy = float(m.vx), (0.0 if mask & TM_VY else float(m.vy))
    rate = 0.0 if mask & TM_YAW_RATE else -float(m.yaw_rate)
    if m.coordinate_frame in (mav2.MAV_FRAME_BODY_NED, mav2.MAV_FRAME_BODY_OFFSET_NED):
        speed = vx
    elif m.coordinate_frame == mav2.MAV_FRAME_LOCAL_NED:
        if last_pose is None:
            raise BadFrame("LOCAL_NED velocity setpoint before any pose was sent")
        yaw_ned = math.pi / 2 - last_pose.yaw_rad
        speed = vx * math.cos(yaw_ned) + vy * math.sin(yaw_ned)  # along the heading
    else:
        raise BadFrame(f"setpoint frame {m.coordinate_frame} unsupported")
    return speed, rate


# ----------------------------------------------------------------------------- heartbeats
def companion_heartbeat_message(hb: CompanionHeartbeat):
    """CompanionHeartbeat → HEARTBEAT of an ONBOARD_CONTROLLER (custom_mode = state index)."""
    status = {CompanionState.IDLE: mav2.MAV_STATE_STANDBY,
              CompanionState.FAULT: mav2.MAV_STATE_CRITICAL}.get(hb.state, mav2.MAV_STATE_ACTIVE)
    return mav2.MAVLink_heartbeat_message(
        mav2.MAV_TYPE_ONBOARD_CONTROLLER, mav2.MAV_AUTOPILOT_INVALID, 0,
        list(CompanionState).index(hb.state), status, 3)


def companion_state_of(m) -> CompanionState:
    """The CompanionState an ONBOARD_CONTROLLER's HEARTBEAT reports (another companion's
    unknown custom_mode: FAULT if its status is critical or worse, else IDLE)."""
    states = list(CompanionState)
    if 0 <= m.custom_mode < len(states):
        return states[m.custom_mode]
    return CompanionState.FAULT if m.system_status >= mav2.MAV_STATE_CRITICAL else CompanionState.IDLE


def vehicle_heartbeat_message(s: VehicleState):
    """VehicleState → the HEARTBEAT of an ArduPilot ground rover (base mode flags, custom mode,
    status CRITICAL in failsafe, ACTIVE armed, STANDBY otherwise)."""
    base = mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if s.armed:
        base |= mav2.MAV_MODE_FLAG_SAFETY_ARMED
    if s.mode in (VehicleMode.GUIDED, VehicleMode.AUTO):
        base |= mav2.MAV_MODE_FLAG_GUIDED_ENABLED
    if s.mode is VehicleMode.AUTO:
        base |= mav2.MAV_MODE_FLAG_AUTO_ENABLED
    if s.mode is VehicleMode.MANUAL:
        base |= mav2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    status = (mav2.MAV_STATE_CRITICAL if s.failsafe else
              mav2.MAV_STATE_ACTIVE if s.armed else mav2.MAV_STATE_STANDBY)
    return mav2.MAVLink_heartbeat_message(mav2.MAV_TYPE_GROUND_ROVER, mav2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                          base, ROVER_MODES.get(s.mode, UNKNOWN_CUSTOM_MODE), status, 3)


def vehicle_state_of(m, stamp_us: int) -> VehicleState:
    """An autopilot's HEARTBEAT → VehicleState (an unknown custom mode is UNKNOWN; status
    CRITICAL or EMERGENCY is failsafe)."""
    return VehicleState(mode=ROVER_MODE_NAMES.get(m.custom_mode, VehicleMode.UNKNOWN),
                        armed=bool(m.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED),
                        stamp_us=stamp_us,
                        failsafe=m.system_status in (mav2.MAV_STATE_CRITICAL, mav2.MAV_STATE_EMERGENCY))


# ----------------------------------------------------------------------------- pose
def attitude_message(p: Pose, vel: "Velocity | None"):
    """Pose (+ the last Velocity's yaw rate, 0 without one) → ATTITUDE (yaw NED, yawspeed FRD)."""
    yaw_ned = wrap_angle_rad(math.pi / 2 - p.yaw_rad)
    yawspeed = -(vel.yaw_rate_rad_s if vel else 0.0)
    return mav2.MAVLink_attitude_message(time_boot_ms(p.stamp_us), 0.0, 0.0, yaw_ned, 0.0, 0.0, yawspeed)


def local_position_message(p: Pose, vel: "Velocity | None"):
    """Pose (+ the last Velocity, 0 without one) → LOCAL_POSITION_NED (north, east, down)."""
    vn, ve = (vel.vy_m_s, vel.vx_m_s) if vel else (0.0, 0.0)
    return mav2.MAVLink_local_position_ned_message(time_boot_ms(p.stamp_us), p.y_m, p.x_m, 0.0, vn, ve, 0.0)


def pose_and_velocity(m, stamp_us: int, att: tuple) -> tuple[Pose, Velocity]:
    """LOCAL_POSITION_NED ``m`` stamped ``stamp_us`` and an ATTITUDE ``att`` = (stamp_us,
    yaw_ned, yawspeed_frd) near it → Pose and Velocity; the heading is advanced by the yaw
    rate from the attitude's instant to the position's."""
    att_us, yaw_ned, yawspeed = att
    yaw_ned += yawspeed * (stamp_us - att_us) / 1e6
    pose = Pose(stamp_us, x_m=m.y, y_m=m.x, yaw_rad=wrap_angle_rad(math.pi / 2 - yaw_ned))
    vel = Velocity(stamp_us, vx_m_s=m.vy, vy_m_s=m.vx, yaw_rate_rad_s=-yawspeed)
    return pose, vel


# ----------------------------------------------------------------------------- scans
def obstacle_distance_message(s: ObstacleScan):
    """CCW sectors from ``angle_start_rad`` → OBSTACLE_DISTANCE: CW sectors from ``angle_offset`` (deg)."""
    n = min(len(s.ranges_m), OBSTACLE_SECTORS)
    inc_deg = math.degrees(s.increment_rad)
    max_cm = min(int(round(s.max_range_m * 100)), UINT16_MAX - 2)
    min_cm = min(int(round(s.min_range_m * 100)), max_cm - 1)
    dist = [UINT16_MAX] * OBSTACLE_SECTORS
    for j in range(n):
        r = s.ranges_m[n - 1 - j]  # reversed: CW order
        if math.isnan(r):
            dist[j] = UINT16_MAX
        elif math.isinf(r) or r * 100 > max_cm:
            dist[j] = max_cm + 1
        else:
            dist[j] = int(round(r * 100))
    offset_deg = -math.degrees(s.angle_start_rad + (n - 1) * s.increment_rad)
    offset_deg = (offset_deg + 180.0) % 360.0 - 180.0
    return mav2.MAVLink_obstacle_distance_message(
        s.stamp_us & 0xFFFFFFFFFFFFFFFF, mav2.MAV_DISTANCE_SENSOR_LASER, dist,
        max(1, min(255, int(round(inc_deg)))), max(0, min_cm), max_cm, float(inc_deg),
        float(offset_deg), mav2.MAV_FRAME_BODY_FRD)


def scan_of_obstacle_distance(m) -> ObstacleScan:
    """OBSTACLE_DISTANCE (BODY_FRD, clockwise, cm) → ObstacleScan; BadFrame if it cannot be one."""
    if m.frame != mav2.MAV_FRAME_BODY_FRD:
        raise BadFrame(f"OBSTACLE_DISTANCE frame {m.frame} unsupported (need BODY_FRD)")
    inc_deg = m.increment_f if m.increment_f > 0 else float(m.increment)
    if not (math.isfinite(inc_deg) and 0 < inc_deg <= 360) or not math.isfinite(m.angle_offset):
        raise BadFrame(f"OBSTACLE_DISTANCE bad increment {inc_deg!r} / offset {m.angle_offset!r}")
    n = min(OBSTACLE_SECTORS, max(1, int(360.0 / inc_deg + 1e-6)))
    ranges = []
    for d in reversed(m.distances[:n]):  # CW → CCW
        if d == UINT16_MAX:
            ranges.append(math.nan)
        elif d > m.max_distance:
            ranges.append(math.inf)
        else:
            ranges.append(d / 100.0)
    inc = math.radians(inc_deg)
    start = wrap_angle_rad(-math.radians(m.angle_offset) - (n - 1) * inc)
    return ObstacleScan(int(m.time_usec), start, inc, tuple(ranges),
                        m.min_distance / 100.0, m.max_distance / 100.0)


def scan_of_proximity(group: dict, stamp_us: int) -> ObstacleScan:
    """The 8 proximity DISTANCE_SENSOR of one instant, ``group`` = orientation (0-7: 0, 45, ...
    315 deg clockwise) → (current, min, max distance cm), as one coarse 8-sector scan
    (CCW from forward; a distance beyond max = nothing seen = inf)."""
    min_cm = min(v[1] for v in group.values())
    max_cm = max(v[2] for v in group.values())
    ranges = []
    for j in range(PROXIMITY_SECTORS):            # CCW sector j at +45 j deg = orientation (8 - j) % 8
        d, _, mx = group[(PROXIMITY_SECTORS - j) % PROXIMITY_SECTORS]
        ranges.append(math.inf if d > mx else d / 100.0)
    return ObstacleScan(stamp_us, 0.0, 2 * math.pi / PROXIMITY_SECTORS, tuple(ranges),
                        min_cm / 100.0, max_cm / 100.0, coarse=True)


# ----------------------------------------------------------------------------- goals
def goal_to_map(frame: int, a_m: float, b_m: float, lat_e7=None, lon_e7=None, relative_ok: bool = True,
                last_pose: "Pose | None" = None, plane=None) -> tuple[float, float]:
    """A goal position on the wire → map (x, y) in metres; ValueError with the reason.

    ``a_m``/``b_m``: the frame's first/second axis in metres (LOCAL_NED north/east,
    LOCAL_ENU east/north, LOCAL_OFFSET_NED north/east from ``last_pose``, allowed only when
    ``relative_ok``); a global frame uses ``lat_e7``/``lon_e7`` (degrees * 1e7) and needs the
    ``plane`` (an :class:`iaco_onboard.geo.LocalTangentPlane`) of the map's origin."""
    if frame == mav2.MAV_FRAME_LOCAL_NED:
        x, y = b_m, a_m
    elif frame == mav2.MAV_FRAME_LOCAL_ENU:
        x, y = a_m, b_m
    elif frame == mav2.MAV_FRAME_LOCAL_OFFSET_NED and relative_ok:
        if last_pose is None:
            raise ValueError("LOCAL_OFFSET_NED goal but no vehicle pose yet")
        x, y = last_pose.x_m + b_m, last_pose.y_m + a_m
    elif frame in GLOBAL_FRAMES and lat_e7 is not None:
        if plane is None:
            raise ValueError(f"global frame {frame} and no geodetic map origin configured (--map-origin)")
        x, y = plane.to_map(lat_e7 / 1e7, lon_e7 / 1e7)   # iaco_onboard.geo: ENU tangent plane
    else:
        raise ValueError(f"frame {frame} not supported for goals")
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError("goal position is not finite")
    return x, y


def reposition_message(x_m: float, y_m: float, target_sysid: int, target_compid: int):
    """A goal at map (x, y) → COMMAND_INT MAV_CMD_DO_REPOSITION in LOCAL_NED (metres * 1e4)."""
    return mav2.MAVLink_command_int_message(
        target_sysid, target_compid, mav2.MAV_FRAME_LOCAL_NED, mav2.MAV_CMD_DO_REPOSITION, 0, 0,
        -1.0, 0.0, 0.0, math.nan, int(round(y_m * 1e4)), int(round(x_m * 1e4)), 0.0)
