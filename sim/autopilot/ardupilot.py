"""ArduPilot Rover's MAVLink face, emulated: the vehicle end of a MAVLink link for the sim.

The sim's vehicle model (:mod:`sim.vehicle`, profile ``ardupilot``) decides modes, arming and
the setpoint timeout over typed messages; this link is what ArduPilot's GCS_MAVLINK and
friends do on the wire around it.  The message mapping is the companion's
(:mod:`firmware_iface.mavlink.mapping`); everything here is autopilot behaviour, each
from its source:

* Identity: sysid 1, component 1, HEARTBEAT of a MAV_TYPE_GROUND_ROVER with
  MAV_AUTOPILOT_ARDUPILOTMEGA, custom modes as Rover's ``mode.h``.  Home is the first pose
  (where it booted); the EKF origin is ``origin_lat_lon_deg`` (default: SITL's, CMAC).
* Telemetry streams on the vehicle clock (each message's ``stamp_us``): HEARTBEAT,
  SYS_STATUS, ATTITUDE, LOCAL_POSITION_NED, MISSION_CURRENT, GPS_GLOBAL_ORIGIN,
  DISTANCE_SENSOR, HOME_POSITION at 1 Hz until asked otherwise (``telemetry_rates_hz``: the
  initial rates).  SET_MESSAGE_INTERVAL as GCS_Common.cpp handles it
  (:meth:`ArduPilotLink._set_interval`): ids with no ap_message (OBSTACLE_DISTANCE among
  them) and intervals faster than ``sched_loop_rate_hz`` allows are DENIED with ArduPilot's
  STATUSTEXT.
* Setpoints: SET_POSITION_TARGET_LOCAL_NED without the accel-ignore bits is dropped
  (Rover ignores it); velocity control only, BODY_NED / BODY_OFFSET_NED / LOCAL_NED.
* Proximity: each scan the sim's lidar makes goes out twice, as the companion-side lidar
  would publish it (OBSTACLE_DISTANCE from component ``lidar_compid``, at the lidar's rate)
  and as the autopilot's proximity library reports it (8 DISTANCE_SENSOR,
  GCS_MAVLINK::send_proximity).  OBSTACLE_DISTANCE from any component of its system is
  proximity input (AP_Proximity_MAV.cpp, PRX1_TYPE = 2): counted in
  :attr:`ArduPilotLink.obstacle_distance_in` and handed to the vehicle model.
* Missions: the mission protocol as server (upload, download, clear); a location item in a
  frame AP_Mission cannot store fails the upload (MAV_MISSION_UNSUPPORTED_FRAME) and the old
  mission stays.  MISSION_CURRENT counts items without home, as ArduPilot does.
* Goals the sim sends (GoalRequest) go to the companion as COMMAND_INT DO_REPOSITION.
"""

from __future__ import annotations

import collections
import math
import os
import time

from pymavlink.dialects.v20 import ardupilotmega as mav2

from firmware_iface.link import Link, LinkError, Role, VehicleLimits
from firmware_iface.messages import (CommandAck, CommandKind, CompanionHeartbeat, GoalRequest, GoalResponse, Message,
                                     ObstacleScan, Pose, Severity, StatusText, VehicleCommand, VehicleState, Velocity,
                                     VelocitySetpoint)
from firmware_iface.mavlink import mapping
from firmware_iface.mavlink.link import PROTOCOL_RETRY_S, PROTOCOL_TRIES, MavlinkLink
from firmware_iface.mavlink.mapping import (PROXIMITY_SECTORS, PROXIMITY_SENSOR_ID_START, ROVER_MODE_NAMES,
                                            STREAM_IDS, STREAM_NAMES, TM_ACCEL, TM_VX, TM_X, TM_Y, UINT16_MAX,
                                            BadFrame, MissionItem)
from firmware_iface.mavlink.signing import SafeMAVLink

#: SCHED_LOOP_RATE default of Rover (Hz).  GCS_Common.cpp set_ap_message_interval() denies
#: an interval when ``interval_ms * 800 < loop_period_us`` (no faster than 80 % of the loop).
SCHED_LOOP_RATE_HZ = 50
#: The message ids ArduPilot can schedule here (its ap_message map); any other id (330
#: OBSTACLE_DISTANCE among them) is DENIED with STATUSTEXT "No ap_message for mavlink id (N)".
AP_MESSAGE_IDS = (0, 1, 30, 32, 42, 49, 132, 242)
#: The sim's companion-side lidar: a component of its own (MAV_COMP_ID_PERIPHERAL) that
#: publishes OBSTACLE_DISTANCE at the lidar's rate, independent of the autopilot's streams.
LIDAR_COMPID = 158
#: ArduPilot SITL's default location (Tools/autotest/locations.txt "CMAC"): the EKF origin
#: the emulated vehicle reports when none is given.
SITL_DEFAULT_ORIGIN_DEG = (-35.363261, 149.165230)
#: AP_Mission::mavlink_int_to_mission_cmd(): a location-carrying item in any other frame is
#: MAV_MISSION_UNSUPPORTED_FRAME (GLOBAL, GLOBAL_RELATIVE_ALT, their _INT forms, TERRAIN_ALT(_INT)).
AP_MISSION_FRAMES = (0, 3, 5, 6, 10, 11)
#: ArduPilot streams 1 Hz until asked for more.
DEFAULT_VEHICLE_RATE_HZ = 1.0
#: Sanity bounds on incoming setpoints (beyond these a frame is garbage, not a command).
MAX_ABS_SPEED_M_S = 50.0
MAX_ABS_YAW_RATE_RAD_S = 20.0


def _has_location(command: int) -> bool:
    """Mission commands whose x/y are a location (NAV_* commands, ids below 100, and
    DO_SET_HOME / DO_REPOSITION-like ones are what AP_Mission stores as a Location)."""
    return command < 100 or command in (mav2.MAV_CMD_DO_SET_HOME, mav2.MAV_CMD_DO_REPOSITION)


class ArduPilotLink(MavlinkLink):
    """The vehicle end of a MAVLink link, as ArduPilot Rover answers (see the module docstring).

    Options besides :class:`~firmware_iface.mavlink.link.MavlinkLink`'s: ``telemetry_rates_hz``
    (initial stream rates, default DEFAULT_VEHICLE_RATE_HZ each), ``origin_lat_lon_deg`` (the
    EKF origin it reports, default ArduPilot SITL's), ``lidar_compid`` (the component
    publishing the sim's lidar as OBSTACLE_DISTANCE; None = none), ``sched_loop_rate_hz``
    (the loop rate bounding granted telemetry rates).  ``compid`` defaults to 1.
    """

    def __init__(self, url: str, role: Role = Role.VEHICLE, limits: VehicleLimits | None = None,
                 peer_timeout_s: float = Link.DEFAULT_PEER_TIMEOUT_S,
                 signing_key: "bytes | str | os.PathLike | None" = None,
                 sysid: int = 1, compid: int | None = None,
                 target_sysid: int = 1, target_compid: int = 1,
                 telemetry_rates_hz: dict | None = None,
                 origin_lat_lon_deg: tuple[float, float] | None = None,
                 lidar_compid: int | None = LIDAR_COMPID,
                 sched_loop_rate_hz: float = SCHED_LOOP_RATE_HZ):
        if Role(role) is not Role.VEHICLE:
            raise LinkError(f"{url}: the ArduPilot emulator is the vehicle side; the companion side is "
                            f"open_link(url, 'companion')")
        if not (isinstance(sched_loop_rate_hz, (int, float)) and sched_loop_rate_hz > 0):
            raise LinkError(f"sched_loop_rate_hz must be > 0, got {sched_loop_rate_hz!r}")
        rates = dict(telemetry_rates_hz or {})
        for name in rates:
            if name not in STREAM_IDS:
                raise LinkError(f"unknown telemetry stream {name!r}; known: {sorted(STREAM_IDS)}")
        super().__init__(url, role, limits=limits, peer_timeout_s=peer_timeout_s, signing_key=signing_key,
                         sysid=sysid, compid=1 if compid is None else compid,
                         target_sysid=target_sysid, target_compid=target_compid,
                         origin_lat_lon_deg=SITL_DEFAULT_ORIGIN_DEG if origin_lat_lon_deg is None
                         else origin_lat_lon_deg)
        self.loop_period_us = int(round(1e6 / sched_loop_rate_hz))
        self._receives = self._receives + (ObstacleScan,)   # the companion's scans: proximity input
        self.lidar_compid = None if lidar_compid is None else int(lidar_compid)
        self._tx_lidar = SafeMAVLink(None, self.sysid, self.lidar_compid) if self.lidar_compid else None
        self.obstacle_distance_in = 0                       # OBSTACLE_DISTANCE received
        self._last_vel: Velocity | None = None
        self._streams: dict[int, list] = {}    # msgid -> [interval_us, next_due_us]
        for name, mid in STREAM_IDS.items():
            if mid in AP_MESSAGE_IDS:
                hz = rates.get(name, DEFAULT_VEHICLE_RATE_HZ)
                self._streams[mid] = [self._interval_us(hz), None]
        self._home_xy: tuple[float, float] | None = None   # map x/y of home (the first pose)
        self._cmd_from: dict[str, collections.deque] = collections.defaultdict(collections.deque)
        self._mission: list[MissionItem] = []
        self._upload: dict | None = None
        self._sent_goals: collections.deque = collections.deque()  # vehicle-sent goal ids
        self._last_state: VehicleState | None = None
        self._start_io(extra_senders=(self._tx_lidar,) if self._tx_lidar is not None else ())

    # ------------------------------------------------------------------ public extras
    def mission(self) -> tuple[MissionItem, ...]:
        """The stored mission (what a GCS uploaded), item 0 = home."""
        with self._state_lock:
            return tuple(self._mission)

    def stream_rates_hz(self) -> dict:
        """Current stream rates (Hz, 0 = off), as SET_MESSAGE_INTERVAL left them."""
        with self._state_lock:
            return {STREAM_NAMES[m]: (0.0 if iv is None else 1e6 / iv) for m, (iv, _) in self._streams.items()}

    # ------------------------------------------------------------------ MavlinkLink hooks
    def _is_peer(self, src: tuple) -> bool:
        return True   # any sender keeps the link alive (GCS, companions)

    def _tick_role(self, now: float) -> None:
        self._tick_upload(now)

    # ------------------------------------------------------------------ send: telemetry on the vehicle clock
    def _due(self, msgid: int, stamp_us: int) -> bool:
        """Scheduler on the vehicle clock: is stream ``msgid`` due at ``stamp_us``?"""
        s = self._streams[msgid]
        iv, nxt = s
        if iv is None:
            return False
        if nxt is not None and stamp_us + iv < nxt - iv:
            nxt = None  # the vehicle clock went back (sim restart): start over
        if nxt is not None and stamp_us < nxt - min(iv // 50, 500):  # jitter allowance: 2 %, <= 0.5 ms
            return False
        s[1] = stamp_us + iv if nxt is None or stamp_us >= nxt + iv else nxt + iv
        return True

    def _send_internal(self, msg: Message) -> None:
        with self._state_lock:
            stamp = getattr(msg, "stamp_us", 0) or self._vclock_us
            if stamp > self._vclock_us:
                self._vclock_us = stamp
            if isinstance(msg, Velocity):
                self._last_vel = msg
            elif isinstance(msg, Pose):
                self._last_pose = msg
                if self._home_xy is None:
                    self._home_xy = (msg.x_m, msg.y_m)   # ArduPilot: home is where it booted / armed
                send_att, send_pos = self._due(30, stamp), self._due(32, stamp)
            elif isinstance(msg, ObstacleScan):
                send_prox = self._due(132, stamp)
            elif isinstance(msg, VehicleState):
                changed = self._last_state is None or (self._last_state.mode, self._last_state.armed,
                                                       self._last_state.failsafe) != (msg.mode, msg.armed, msg.failsafe)
                self._last_state = msg
                send_hb = self._due(0, stamp) or changed
                if changed and self._streams[0][0] is not None:
                    self._streams[0][1] = stamp + self._streams[0][0]
            vel = self._last_vel
        if isinstance(msg, Pose):
            out = []
            if send_att:
                out.append(mapping.attitude_message(msg, vel))
            if send_pos:
                out.append(mapping.local_position_message(msg, vel))
            if out:
                self._write(*out)
        elif isinstance(msg, ObstacleScan):
            if self._tx_lidar is not None:     # the companion-side lidar: its own component, its own rate
                self._write(mapping.obstacle_distance_message(msg), codec=self._tx_lidar)
            if send_prox:                      # the autopilot's proximity library, out as 8 sectors
                self._write(*self._encode_proximity(msg))
        elif isinstance(msg, VehicleState):
            if send_hb:
                self._write(mapping.vehicle_heartbeat_message(msg))
        elif isinstance(msg, StatusText):
            self._text(msg.severity, msg.text)
        elif isinstance(msg, CommandAck):
            self._send_command_ack(msg)
        elif isinstance(msg, GoalRequest):
            self._send_goal_request(msg)
        self._clock_streams(stamp)

    def _clock_streams(self, stamp: int) -> None:
        """Streams with no message of their own: SYS_STATUS, MISSION_CURRENT, GPS_GLOBAL_ORIGIN
        and HOME_POSITION."""
        with self._state_lock:
            sys_due, mc_due = self._due(1, stamp), self._due(42, stamp)
            origin_due, home_due = self._due(49, stamp), self._due(242, stamp) and self._home_xy is not None
            home = self._home_xy
        if sys_due:
            self._write(mav2.MAVLink_sys_status_message(0, 0, 0, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0))
        if mc_due:
            self._send_mission_current()
        if origin_due and self.origin is not None:
            lat, lon = self.origin
            self._write(mav2.MAVLink_gps_global_origin_message(int(round(lat * 1e7)), int(round(lon * 1e7)), 0,
                                                               stamp & 0xFFFFFFFFFFFFFFFF))
        if home_due and self._plane is not None:
            lat, lon = self._plane.to_geo(*home)
            self._write(mav2.MAVLink_home_position_message(
                int(round(lat * 1e7)), int(round(lon * 1e7)), 0, float(home[1]), float(home[0]), 0.0,
                [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, stamp & 0xFFFFFFFFFFFFFFFF))

    def _encode_proximity(self, s: ObstacleScan) -> list:
        """A scan as the autopilot's proximity library reports it (GCS_MAVLINK::send_proximity):
        8 DISTANCE_SENSOR, orientation i = sector i (i * 45 deg clockwise from forward,
        covering +-22.5 deg), the nearest return in it; nothing seen = max_distance + 1 cm."""
        max_cm = min(int(round(s.max_range_m * 100)), UINT16_MAX - 2)
        min_cm = min(int(round(s.min_range_m * 100)), max_cm - 1)
        nearest = [math.inf] * PROXIMITY_SECTORS
        for a, r in zip(s.sector_angles_rad(), s.ranges_m):
            if math.isnan(r):
                continue
            i = int(round(-math.degrees(a) / 45.0)) % PROXIMITY_SECTORS
            nearest[i] = min(nearest[i], r)
        ms = (s.stamp_us // 1000) & 0xFFFFFFFF
        out = []
        for i, r in enumerate(nearest):
            cm = max_cm + 1 if (math.isinf(r) or r * 100 > max_cm) else int(round(r * 100))
            out.append(mav2.MAVLink_distance_sensor_message(
                ms, max(0, min_cm), max_cm, cm, mav2.MAV_DISTANCE_SENSOR_LASER, PROXIMITY_SENSOR_ID_START + i, i, 0))
        return out

    def _send_command_ack(self, a: CommandAck) -> None:
        if a.kind is CommandKind.SET_MESSAGE_RATE:
            return  # the backend already acknowledged SET_MESSAGE_INTERVAL itself
        if a.kind is CommandKind.READ_MISSION:
            return  # no wire equivalent on the vehicle side
        with self._state_lock:
            pend = self._cmd_from[a.kind.value]
            sysid, compid, number = pend.popleft() if pend else (0, 0, {
                CommandKind.ARM: 400, CommandKind.DISARM: 400, CommandKind.SET_MODE: 176}[a.kind])
        self._ack(number, mav2.MAV_RESULT_ACCEPTED if a.accepted else mav2.MAV_RESULT_DENIED, sysid, compid)
        if a.reason and not a.accepted:
            self._text(Severity.WARNING, f"{a.kind.value} denied: {a.reason}")

    def _send_goal_request(self, g: GoalRequest) -> None:
        with self._state_lock:
            self._sent_goals.append(g.request_id)
        self._write(mapping.reposition_message(g.x_m, g.y_m, self.sysid, mav2.MAV_COMP_ID_PATHPLANNER))

    def _send_mission_current(self) -> None:
        with self._state_lock:
            n = len(self._mission)
        total = UINT16_MAX if n == 0 else n - 1  # home (item 0) excluded, as ArduPilot does
        state = mav2.MISSION_STATE_NO_MISSION if n == 0 else mav2.MISSION_STATE_NOT_STARTED
        self._write(mav2.MAVLink_mission_current_message(min(1, n), total, state, 0))

    # ------------------------------------------------------------------ receive
    def _for_vehicle(self, m) -> bool:
        return m.target_system == self.sysid and m.target_component in (0, self.compid)

    def _on_HEARTBEAT(self, m, src) -> None:
        if m.type != mav2.MAV_TYPE_ONBOARD_CONTROLLER or src[0] != self.sysid:
            return  # a GCS or another system: heard, not surfaced
        state = mapping.companion_state_of(m)
        with self._state_lock:
            stamp = self._vclock_us
        self._emit(CompanionHeartbeat(stamp, state))

    def _on_SET_POSITION_TARGET_LOCAL_NED(self, m, src) -> None:
        if not self._for_vehicle(m):
            return
        mask = m.type_mask
        if mask & TM_ACCEL != TM_ACCEL:
            # ArduPilot Rover ignores setpoints that do not mark accelerations as ignored
            self._count_bad(f"SET_POSITION_TARGET_LOCAL_NED type_mask 0x{mask:04X} lacks the accel-ignore bits")
            self._text(Severity.WARNING, f"setpoint dropped: type_mask 0x{mask:04X} lacks accel-ignore bits")
            return
        if mask & TM_VX or not (mask & TM_X and mask & TM_Y):
            self._count_bad(f"SET_POSITION_TARGET_LOCAL_NED type_mask 0x{mask:04X}: only velocity control supported")
            self._text(Severity.WARNING, f"setpoint dropped: type_mask 0x{mask:04X} unsupported")
            return
        with self._state_lock:
            p = self._last_pose
        try:
            speed, rate = mapping.speed_and_yaw_rate_of(m, p)
        except BadFrame as exc:
            self._count_bad(str(exc))
            return
        if not (math.isfinite(speed) and math.isfinite(rate)) or abs(speed) > MAX_ABS_SPEED_M_S \
                or abs(rate) > MAX_ABS_YAW_RATE_RAD_S:
            self._count_bad(f"setpoint out of range: speed {speed!r} m/s, yaw rate {rate!r} rad/s")
            return
        self._emit(VelocitySetpoint(int(m.time_boot_ms) * 1000, speed, rate))

    def _on_COMMAND_LONG(self, m, src) -> None:
        if not self._for_vehicle(m):
            return
        c = m.command
        if c == mav2.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 not in (0.0, 1.0):
                self._ack(c, mav2.MAV_RESULT_DENIED, *src)
                self._count_bad(f"ARM_DISARM param1 {m.param1!r}")
                return
            kind = CommandKind.ARM if m.param1 == 1.0 else CommandKind.DISARM
            cmd = VehicleCommand(kind)
        elif c == mav2.MAV_CMD_DO_SET_MODE:
            mode = ROVER_MODE_NAMES.get(int(m.param2)) if (
                math.isfinite(m.param1) and math.isfinite(m.param2)
                and int(m.param1) & mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) else None
            if mode is None:
                self._ack(c, mav2.MAV_RESULT_DENIED, *src)
                self._count_bad(f"DO_SET_MODE {m.param1!r}/{m.param2!r}: not a known Rover custom mode")
                return
            kind, cmd = CommandKind.SET_MODE, VehicleCommand(CommandKind.SET_MODE, mode=mode)
        elif c == mav2.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._set_interval(m, src)
            return
        else:
            self._ack(c, mav2.MAV_RESULT_UNSUPPORTED, *src)
            return
        with self._state_lock:
            self._cmd_from[kind.value].append((src[0], src[1], c))
        self._emit(cmd)

    def _set_interval(self, m, src) -> None:
        """As ArduPilot (GCS_Common.cpp handle_command_set_message_interval ->
        set_mavlink_message_id_interval -> set_ap_message_interval): an id with no ap_message
        is DENIED with STATUSTEXT "No ap_message for mavlink id (N)"; an interval shorter than
        the loop allows (``interval_ms * 800 < loop period us``) is DENIED with "Requested
        rate for message ID N too fast. Increase SCHED_LOOP_RATE"; -1 = off, 0 = default."""
        mid, iv = m.param1, m.param2
        if not (math.isfinite(mid) and math.isfinite(iv)):
            self._ack(m.command, mav2.MAV_RESULT_DENIED, *src)
            return
        mid = int(mid)
        if mid not in self._streams:
            self._ack(m.command, mav2.MAV_RESULT_DENIED, *src)   # the text is queued, the ack goes first
            self._text(Severity.INFO, f"No ap_message for mavlink id ({mid})")
            return
        if iv == -1:
            interval = None
        elif iv == 0:
            interval = self._interval_us(DEFAULT_VEHICLE_RATE_HZ)
        elif iv > 0:
            interval_ms = int(iv) // 1000
            if interval_ms * 800 < self.loop_period_us:
                self._ack(m.command, mav2.MAV_RESULT_DENIED, *src)
                self._text(Severity.WARNING, f"Requested rate for message ID {mid} too fast. Increase SCHED_LOOP_RATE")
                return
            interval = interval_ms * 1000
        else:
            self._ack(m.command, mav2.MAV_RESULT_DENIED, *src)
            return
        with self._state_lock:
            self._streams[mid] = [interval, None]
        self._ack(m.command, mav2.MAV_RESULT_ACCEPTED, *src)
        self._emit(VehicleCommand(CommandKind.SET_MESSAGE_RATE, message=STREAM_NAMES[mid],
                                  rate_hz=0.0 if interval is None else 1e6 / interval))

    def _on_COMMAND_ACK(self, m, src) -> None:
        if m.command != mav2.MAV_CMD_DO_REPOSITION or m.target_system not in (0, self.sysid):
            return
        with self._state_lock:
            gid = self._sent_goals.popleft() if self._sent_goals else None
        if gid is not None:
            self._emit(GoalResponse(gid, m.result == mav2.MAV_RESULT_ACCEPTED,
                                    "" if m.result == 0 else f"result {m.result}"))

    def _on_OBSTACLE_DISTANCE(self, m, src) -> None:
        """AP_Proximity_MAV: OBSTACLE_DISTANCE from any component of our system is proximity
        input (PRX1_TYPE = 2); counted and handed to the vehicle model."""
        if src[0] != self.sysid:
            return
        try:
            scan = mapping.scan_of_obstacle_distance(m)
        except BadFrame as exc:
            self._count_bad(str(exc))
            return
        with self._state_lock:
            self.obstacle_distance_in += 1
        self._emit(scan)

    # ------------------------------------------------------------------ mission store (the vehicle is the server)
    def _on_MISSION_COUNT(self, m, src) -> None:
        if not self._for_vehicle(m) or m.mission_type != 0:
            return
        if m.count == 0:
            with self._state_lock:
                self._mission, self._upload = [], None
            self._write(mav2.MAVLink_mission_ack_message(src[0], src[1], mav2.MAV_MISSION_ACCEPTED, 0))
            self._send_mission_current()
            return
        with self._state_lock:
            self._upload = {"src": src, "count": m.count, "items": [], "t": time.monotonic(), "tries": 1}
        self._write(mav2.MAVLink_mission_request_int_message(src[0], src[1], 0, 0))

    def _on_MISSION_ITEM_INT(self, m, src) -> None:
        if not self._for_vehicle(m) or m.mission_type != 0:
            return
        with self._state_lock:
            up = self._upload
            if up is None or up["src"] != src:
                return
            bad_frame = m.seq == len(up["items"]) and _has_location(m.command) and m.frame not in AP_MISSION_FRAMES
            if bad_frame:
                self._upload = None
            if bad_frame:
                nxt, done = None, False
            elif m.seq != len(up["items"]):
                nxt, done = len(up["items"]), False
            else:
                up["items"].append(mapping.mission_item_of(m))
                up["t"], up["tries"] = time.monotonic(), 1
                nxt = len(up["items"])
                done = nxt >= up["count"]
                if done:
                    self._mission, self._upload = list(up["items"]), None
        if bad_frame:   # AP_Mission::mavlink_int_to_mission_cmd(): the upload fails, the old mission stays
            self._write(mav2.MAVLink_mission_ack_message(src[0], src[1], mav2.MAV_MISSION_UNSUPPORTED_FRAME, 0))
            self._text(Severity.WARNING, f"Mission item {m.seq}: frame {m.frame} unsupported")
        elif done:
            self._write(mav2.MAVLink_mission_ack_message(src[0], src[1], mav2.MAV_MISSION_ACCEPTED, 0))
            self._send_mission_current()  # announce the change at once
        else:
            self._write(mav2.MAVLink_mission_request_int_message(src[0], src[1], nxt, 0))

    def _tick_upload(self, now: float) -> None:
        with self._state_lock:
            up = self._upload
            if up is None or now - up["t"] < PROTOCOL_RETRY_S:
                return
            if up["tries"] >= PROTOCOL_TRIES:
                self._upload = None
                src, nxt = up["src"], None
            else:
                up["tries"] += 1
                up["t"] = now
                src, nxt = up["src"], len(up["items"])
        if nxt is None:
            self._note_error("mission upload timed out")
            self._write(mav2.MAVLink_mission_ack_message(src[0], src[1], mav2.MAV_MISSION_OPERATION_CANCELLED, 0))
        else:
            self._write(mav2.MAVLink_mission_request_int_message(src[0], src[1], nxt, 0))

    def _on_MISSION_REQUEST_LIST(self, m, src) -> None:
        if self._for_vehicle(m) and m.mission_type == 0:
            with self._state_lock:
                n = len(self._mission)
            self._write(mav2.MAVLink_mission_count_message(src[0], src[1], n, 0))

    def _on_MISSION_REQUEST_INT(self, m, src) -> None:
        if not self._for_vehicle(m) or m.mission_type != 0:
            return
        with self._state_lock:
            it = self._mission[m.seq] if m.seq < len(self._mission) else None
        if it is None:
            self._write(mav2.MAVLink_mission_ack_message(src[0], src[1], mav2.MAV_MISSION_INVALID_SEQUENCE, 0))
            return
        self._write(mapping.mission_item_message(it, src[0], src[1]))

    _on_MISSION_REQUEST = _on_MISSION_REQUEST_INT

    def _on_MISSION_CLEAR_ALL(self, m, src) -> None:
        if self._for_vehicle(m) and m.mission_type == 0:
            with self._state_lock:
                self._mission, self._upload = [], None
            self._write(mav2.MAVLink_mission_ack_message(src[0], src[1], mav2.MAV_MISSION_ACCEPTED, 0))
            self._send_mission_current()
