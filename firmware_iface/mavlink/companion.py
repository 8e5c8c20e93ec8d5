"""The companion end of a MAVLink link: what ``open_link("udp:…", "companion")`` returns.

Profile (ArduPilot Rover conventions; the message mapping is :mod:`.mapping`):

* Companion = onboard component of the vehicle's system (``sysid`` 1, component 195
  MAV_COMP_ID_PATHPLANNER); its peer is the autopilot (``target_sysid`` 1, component 1).
* Sends VelocitySetpoint (SET_POSITION_TARGET_LOCAL_NED), CompanionHeartbeat, StatusText,
  VehicleCommand (COMMAND_LONG 400 arm/disarm, 176 DO_SET_MODE, 511 SET_MESSAGE_INTERVAL;
  READ_MISSION runs the mission download protocol instead), GoalResponse, and forwards its
  ObstacleScans to the autopilot as OBSTACLE_DISTANCE (PRX1_TYPE = 2 takes them in).
* Receives VehicleState (the autopilot's HEARTBEAT), Pose + Velocity: one of each per
  LOCAL_POSITION_NED, with the heading of the ATTITUDE nearest in ``time_boot_ms``, advanced by
  its yaw rate to the position's instant (none within ``ATTITUDE_MAX_SKEW_US``: no pose — a
  lost or reordered ATTITUDE must not turn the rover); ObstacleScan (``scan_source``);
  GeoOrigin (GPS_GLOBAL_ORIGIN, HOME_POSITION, when they change); StatusText; CommandAck;
  TelemetryRate (how each requested stream was negotiated).
* Goals: the autopilot's mission (final local-frame NAV_WAYPOINT, see
  :meth:`MavlinkCompanion._mission_goal`), SET_POSITION_TARGET_LOCAL_NED with a position-only
  mask, or COMMAND_INT MAV_CMD_DO_REPOSITION addressed to the companion component.
* Telemetry rates: asked one stream at a time when the autopilot is first heard (or back, or
  restarted: its clock went back); a DENIED rate is asked one rung of RATE_LADDER_HZ lower; a
  watchdog asks again for streams arriving at less than half the rate asked.
"""

from __future__ import annotations

import collections
import math
import os
import time

from pymavlink.dialects.v20 import ardupilotmega as mav2

from ..link import Link, LinkError, RestartDetector, Role, VehicleLimits
from ..messages import (CommandAck, CommandKind, CompanionHeartbeat, GeoOrigin, GoalRequest, GoalResponse, GoalSource,
                        Message, ObstacleScan, Severity, StatusText, TelemetryRate, VehicleCommand, VelocitySetpoint)
from . import mapping
from .link import PROTOCOL_RETRY_S, PROTOCOL_TRIES, MavlinkLink
from .mapping import (GLOBAL_FRAMES, PROXIMITY_SECTORS, ROVER_MODES, STREAM_IDS, STREAM_NAMES, TM_VX, TM_VY, TM_VZ,
                      TM_X, TM_Y, UINT16_MAX, BadFrame, MissionItem)

#: What the companion asks for by default.  OBSTACLE_DISTANCE is not among them: ArduPilot
#: only *receives* it (a rate request for 330 is DENIED, "No ap_message for mavlink id
#: (330)"); a companion-side lidar publishes it at its own rate.
DEFAULT_COMPANION_RATES_HZ = {"LOCAL_POSITION_NED": 50.0, "ATTITUDE": 50.0, "SYS_STATUS": 1.0}
#: Asked too when ``scan_source`` is "distance-sensor" (Hz).
DISTANCE_SENSOR_RATE_HZ = 10.0
#: A DENIED rate request is asked again one rung lower (Hz); below the last rung the
#: vehicle's default rate is what there is (granted 0).  40 Hz is the fastest stock Rover
#: (SCHED_LOOP_RATE 50) grants: 25 ms * 800 is not below its 20 ms loop period.
RATE_LADDER_HZ = (50.0, 40.0, 25.0, 10.0, 5.0, 2.0, 1.0)
SCAN_SOURCES = ("link", "distance-sensor")
#: A position takes its heading from an ATTITUDE at most this far from it in time (us).
ATTITUDE_MAX_SKEW_US = 100_000
#: Telemetry rate requests go one at a time (a COMMAND_ACK names no stream), each retried
#: after RATE_RETRY_S (s) up to RATE_TRIES times.
RATE_RETRY_S = 0.5
RATE_TRIES = 3
#: Every RATE_CHECK_S (s) the companion compares each stream it asked for (at >= 2 Hz) with
#: what arrived and asks again for any arriving at less than half the rate: a request or its
#: ack lost on the way, or a vehicle that restarted unnoticed, must not leave it at 1 Hz.
RATE_CHECK_S = 2.0
RATE_REASKS = 3        # ...at most this many times in a row (a vehicle may lack the stream)
#: Heartbeats that are not an autopilot's: no autopilot, or a GCS / companion / payload.
AUTOPILOT_NONE = (mav2.MAV_AUTOPILOT_INVALID,)
NON_VEHICLE_TYPES = (mav2.MAV_TYPE_GCS, mav2.MAV_TYPE_ONBOARD_CONTROLLER, mav2.MAV_TYPE_GIMBAL,
                     mav2.MAV_TYPE_CAMERA, mav2.MAV_TYPE_ADSB)


class MavlinkCompanion(MavlinkLink):
    """MAVLink 2 link of the companion (see the module docstring for the profile).

    Options besides :class:`~.link.MavlinkLink`'s: ``telemetry_rates_hz`` (rates requested
    from the vehicle; default DEFAULT_COMPANION_RATES_HZ), ``origin_lat_lon_deg`` (geodetic
    origin of the map for global-frame goals, None = reject them), ``scan_source``
    (``"link"`` = the OBSTACLE_DISTANCE of any component of the vehicle's system,
    ``"distance-sensor"`` = the autopilot's 8 DISTANCE_SENSOR proximity sectors as one
    coarse scan).  ``compid`` defaults to 195 (MAV_COMP_ID_PATHPLANNER).
    """

    def __init__(self, url: str, role: Role = Role.COMPANION, limits: VehicleLimits | None = None,
                 peer_timeout_s: float = Link.DEFAULT_PEER_TIMEOUT_S,
                 signing_key: "bytes | str | os.PathLike | None" = None,
                 sysid: int = 1, compid: int | None = None,
                 target_sysid: int = 1, target_compid: int = 1,
                 telemetry_rates_hz: dict | None = None,
                 origin_lat_lon_deg: tuple[float, float] | None = None,
                 scan_source: str = "link"):
        if Role(role) is not Role.COMPANION:
            raise LinkError(f"{url}: the MAVLink backend is the companion side only; the vehicle side is "
                            f"an autopilot (the sim's ArduPilot emulator: sim.autopilot.open_vehicle_link)")
        if scan_source not in SCAN_SOURCES:
            raise LinkError(f"scan_source must be one of {SCAN_SOURCES}, got {scan_source!r}")
        if telemetry_rates_hz is None:
            rates = dict(DEFAULT_COMPANION_RATES_HZ)
            if scan_source == "distance-sensor":
                rates["DISTANCE_SENSOR"] = DISTANCE_SENSOR_RATE_HZ
        else:
            rates = dict(telemetry_rates_hz)
        for name in rates:
            if name not in STREAM_IDS:
                raise LinkError(f"unknown telemetry stream {name!r}; known: {sorted(STREAM_IDS)}")
        super().__init__(url, role, limits=limits, peer_timeout_s=peer_timeout_s, signing_key=signing_key,
                         sysid=sysid, compid=mav2.MAV_COMP_ID_PATHPLANNER if compid is None else compid,
                         target_sysid=target_sysid, target_compid=target_compid,
                         origin_lat_lon_deg=origin_lat_lon_deg)
        self.scan_source = scan_source
        self._sends = self._sends + (ObstacleScan,)   # forwarded to the autopilot
        # the vehicle clock and the heading of its poses
        self._vclock_wall = -math.inf          # monotonic s of the last stamped message not behind it
        self._restart = RestartDetector()       # distinct stamps of a run of messages > 1 s behind it
        self._atts: collections.deque = collections.deque(maxlen=16)  # (stamp_us, yaw_ned, yawspeed_frd)
        # telemetry rates
        self._rate_wanted = rates
        self._rate_asked = dict(self._rate_wanted)          # the first ask of each stream (Hz)
        self._rate_granted: dict[str, float] = {}           # stream -> Hz granted (0 = none)
        self._rate_pending: collections.deque = collections.deque()  # (msgid, interval_us, user)
        self._rate_next_try = math.inf
        self._rate_tries = 0
        self._rate_check_at = math.inf
        self._rate_reasks: dict[str, int] = {}  # stream name -> re-asks in a row, see RATE_CHECK_S
        self._stream_seen: collections.Counter = collections.Counter()  # msgid -> count since last check
        self._vehicle_hb_at = -math.inf
        # scans, geo, commands, missions, goals
        self._prox: dict[int, dict] = {}                    # time_boot_ms -> {orientation: (cm, min, max)}
        self._geo_seen: dict[str, tuple] = {}               # "origin"/"home" -> last values emitted
        self._acks_seen: collections.deque = collections.deque(maxlen=8)   # (seq, command, result) of recent acks
        self._user_cmds: dict[int, collections.deque] = collections.defaultdict(collections.deque)
        self._dl: dict | None = None           # mission download state
        self._mission_total: int | None = None
        self._mission_count: int | None = None   # item count of the last download
        self._goal_id = 0
        self._goal_reply: dict[int, tuple] = {}  # request_id -> (source, sysid, compid, command)
        self._start_io()

    # ------------------------------------------------------------------ public extras
    def granted_rates_hz(self) -> dict:
        """Stream -> Hz the vehicle granted (0 = refused), as negotiated so far."""
        with self._state_lock:
            return dict(self._rate_granted)

    # ------------------------------------------------------------------ MavlinkLink hooks
    def _is_peer(self, src: tuple) -> bool:
        return src == (self.target_sysid, self.target_compid)

    def _peer_message(self, m) -> None:
        self._stream_seen[m.get_msgId()] += 1

    def _tick_role(self, now: float) -> None:
        self._tick_rates(now)
        self._tick_download(now)

    # ------------------------------------------------------------------ send
    def _send_internal(self, msg: Message) -> None:
        ts, tc = self.target_sysid, self.target_compid
        if isinstance(msg, VelocitySetpoint):
            self._write(mapping.setpoint_message(msg, ts, tc))
        elif isinstance(msg, CompanionHeartbeat):
            self._write(mapping.companion_heartbeat_message(msg))
        elif isinstance(msg, StatusText):
            self._text(msg.severity, msg.text)
        elif isinstance(msg, VehicleCommand):
            self._send_command(msg)
        elif isinstance(msg, GoalResponse):
            self._send_goal_response(msg)
        elif isinstance(msg, ObstacleScan):   # forwarded to the autopilot (PRX1_TYPE = 2 takes it in)
            self._write(mapping.obstacle_distance_message(msg))

    def _send_command(self, cmd: VehicleCommand) -> None:
        ts, tc = self.target_sysid, self.target_compid
        k = cmd.kind
        if k is CommandKind.READ_MISSION:
            self._start_download("read_mission", user=True)
            return
        if k in (CommandKind.ARM, CommandKind.DISARM):
            number, p = mav2.MAV_CMD_COMPONENT_ARM_DISARM, [1.0 if k is CommandKind.ARM else 0.0]
        elif k is CommandKind.SET_MODE:
            if cmd.mode not in ROVER_MODES:
                return self._refuse(f"mode {cmd.mode.value} has no ArduPilot Rover custom mode")
            number = mav2.MAV_CMD_DO_SET_MODE
            p = [float(mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(ROVER_MODES[cmd.mode])]
        else:  # SET_MESSAGE_RATE
            if cmd.message not in STREAM_IDS:
                return self._refuse(f"unknown telemetry stream {cmd.message!r}")
            iv = self._interval_us(cmd.rate_hz)
            with self._state_lock:
                if iv is None:
                    self._rate_wanted.pop(cmd.message, None)
                    self._rate_asked.pop(cmd.message, None)
                else:
                    self._rate_wanted[cmd.message] = cmd.rate_hz   # the watchdog keeps this one
                    self._rate_asked[cmd.message] = cmd.rate_hz
                self._rate_pending.append((STREAM_IDS[cmd.message], -1 if iv is None else iv, True))
                first = len(self._rate_pending) == 1
            if first:
                self._send_rate_head(time.monotonic())
            return
        with self._state_lock:
            self._user_cmds[number].append(k)
        p = p + [0.0] * (7 - len(p))
        self._write(mav2.MAVLink_command_long_message(ts, tc, number, 0, *p))

    def _send_goal_response(self, r: GoalResponse) -> None:
        with self._state_lock:
            dest = self._goal_reply.pop(r.request_id, None)
        if dest is None:
            self._note_error(f"GoalResponse for unknown request_id {r.request_id}")
            return
        source, sysid, compid, command = dest
        if command is not None:
            self._ack(command, mav2.MAV_RESULT_ACCEPTED if r.accepted else mav2.MAV_RESULT_DENIED, sysid, compid)
        if not r.accepted or source is not GoalSource.REPOSITION:
            verdict = "accepted" if r.accepted else "rejected"
            self._text(Severity.INFO if r.accepted else Severity.WARNING,
                       f"goal {r.request_id} {verdict}" + (f": {r.reason}" if r.reason else ""))

    # ------------------------------------------------------------------ telemetry rates
    def _request_rate(self, msgid: int, interval_us: int) -> None:
        self._write(mav2.MAVLink_command_long_message(
            self.target_sysid, self.target_compid, mav2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            float(msgid), float(interval_us), 0, 0, 0, 0, 0))

    def _request_all_rates(self) -> None:
        with self._state_lock:
            self._rate_wanted = dict(self._rate_asked)   # a (re)started vehicle: negotiate afresh
            self._rate_granted.clear()
            user = [x for x in self._rate_pending if x[2]]
            self._rate_pending = collections.deque(
                [(STREAM_IDS[n], self._interval_us(hz) or -1, False) for n, hz in self._rate_wanted.items()] + user)
            self._rate_tries = 0
        self._send_rate_head(time.monotonic())

    def _send_rate_head(self, now: float) -> None:
        """(Re)send the oldest rate request; the next goes once it is acknowledged."""
        with self._state_lock:
            if not self._rate_pending:
                self._rate_next_try = math.inf
                return
            mid, iv, _ = self._rate_pending[0]
            self._rate_tries += 1
            self._rate_next_try = now + RATE_RETRY_S
        self._request_rate(mid, iv)

    def _negotiated(self, item: tuple, ok: bool, result: int, reason: str) -> "TelemetryRate | None":
        """One of our own rate requests was answered (under ``_state_lock``): DENIED asks
        again one rung of RATE_LADDER_HZ lower (queued first); ACCEPTED, or nothing left to
        ask, settles the stream: the TelemetryRate to report, or None while still asking."""
        mid, iv, _ = item
        name = STREAM_NAMES.get(mid)
        if name is None or name not in self._rate_asked or iv is None or iv <= 0:
            return None
        hz = 1e6 / iv
        asked = self._rate_asked[name]
        if ok:
            self._rate_wanted[name] = hz
            self._rate_granted[name] = hz
            return TelemetryRate(name, asked, hz, "ACCEPTED")
        lower = [r for r in RATE_LADDER_HZ if r < hz - 1e-9]
        if result == mav2.MAV_RESULT_DENIED and lower:
            self._rate_wanted[name] = lower[0]
            self._rate_pending.appendleft((mid, self._interval_us(lower[0]), False))
            return None
        self._rate_wanted.pop(name, None)       # the watchdog must not ask for it forever
        self._rate_granted[name] = 0.0
        return TelemetryRate(name, asked, 0.0, reason or f"result {result}")

    def _tick_rates(self, now: float) -> None:
        failed = note = None
        with self._state_lock:
            if self._rate_pending and now >= self._rate_next_try:
                if self._rate_tries >= RATE_TRIES:
                    failed = self._rate_pending.popleft()
                    self._rate_tries = 0
                resend = True
            else:
                resend = False
                if not self._rate_pending and now >= self._rate_check_at:
                    self._rate_check_at = now + RATE_CHECK_S
                    if now - self._vehicle_hb_at <= self.peer_timeout_s:
                        seen = {n: self._stream_seen[STREAM_IDS[n]] for n in self._rate_wanted}
                        self._stream_seen.clear()
                        slow = []
                        for n, hz in self._rate_wanted.items():
                            if hz < 2.0 or seen[n] >= 0.5 * hz * RATE_CHECK_S:
                                self._rate_reasks.pop(n, None)
                            elif self._rate_reasks.get(n, 0) < RATE_REASKS:   # a stream it lacks: not forever
                                self._rate_reasks[n] = self._rate_reasks.get(n, 0) + 1
                                slow.append((STREAM_IDS[n], self._interval_us(hz), n, seen[n] / RATE_CHECK_S))
                        if slow:
                            self._rate_pending.extend((mid, iv, False) for mid, iv, _, _ in slow)
                            self._rate_tries = 0
                            resend = True
                            note = "telemetry below the requested rate, asking again: " + ", ".join(
                                f"{n} {hz:.1f} Hz" for _, _, n, hz in slow)
        if note:
            self._note_error(note)
        if failed is not None:
            if failed[2]:
                self._emit(CommandAck(CommandKind.SET_MESSAGE_RATE, False, "no answer"))
            else:
                name = STREAM_NAMES.get(failed[0], failed[0])
                self._note_error(f"vehicle did not acknowledge the rate of {name}")
                if name in self._rate_asked and name not in self._rate_granted:
                    self._emit(TelemetryRate(name, self._rate_asked[name], 0.0, "no answer"))
        if resend:
            self._send_rate_head(now)

    # ------------------------------------------------------------------ receive: vehicle state, pose, scans
    def _on_HEARTBEAT(self, m, src) -> None:
        if src != (self.target_sysid, self.target_compid) or m.autopilot in AUTOPILOT_NONE \
                or m.type in NON_VEHICLE_TYPES:
            return  # GCS, other companions, other systems
        now = time.monotonic()
        with self._state_lock:
            first = now - self._vehicle_hb_at > self.peer_timeout_s  # first, or back after silence
            self._vehicle_hb_at = now
            stamp = self._vclock_us
        if first and self._rate_wanted:
            self._request_all_rates()
        self._emit(mapping.vehicle_state_of(m, stamp))

    def _vehicle_time(self, time_boot_ms: int) -> int:
        """Track the vehicle clock and whether it went back (:func:`~firmware_iface.link.clock_went_back`).
        Any message not far behind breaks a run; messages of one instant (ATTITUDE and
        LOCAL_POSITION_NED share ``time_boot_ms``) count once.  A run that comes after a
        peer timeout with nothing newer is a restart wherever the new clock starts."""
        stamp = int(time_boot_ms) * 1000
        now = time.monotonic()
        restarted = False
        with self._state_lock:
            silent = now - self._vclock_wall > self.peer_timeout_s
            if self._restart.behind(stamp, self._vclock_us, silent):
                if self._restart.offer(stamp, self._vclock_us, silent, now):
                    restarted = True
                    self._vclock_us = stamp
                    self._vclock_wall = now
                    self._atts.clear()
            else:
                self._restart.clear()
                self._vclock_wall = now
                if stamp > self._vclock_us:
                    self._vclock_us = stamp
        if restarted and self._rate_wanted:
            self._note_error("vehicle clock went back: vehicle restarted, re-requesting telemetry")
            self._request_all_rates()
        return stamp

    def _on_ATTITUDE(self, m, src) -> None:
        if src != (self.target_sysid, self.target_compid):
            return
        if not (math.isfinite(m.yaw) and math.isfinite(m.yawspeed)) or abs(m.yawspeed) > 100:
            self._count_bad(f"ATTITUDE with invalid yaw {m.yaw!r} / yawspeed {m.yawspeed!r}")
            return
        stamp = self._vehicle_time(m.time_boot_ms)
        with self._state_lock:
            self._atts.append((stamp, m.yaw, m.yawspeed))

    def _on_LOCAL_POSITION_NED(self, m, src) -> None:
        if src != (self.target_sysid, self.target_compid):
            return
        stamp = self._vehicle_time(m.time_boot_ms)
        with self._state_lock:
            att = min(self._atts, key=lambda a: abs(a[0] - stamp), default=None)
        if att is None or abs(att[0] - stamp) > ATTITUDE_MAX_SKEW_US:
            return  # no heading of that instant: a pose without yaw is no pose
        pose, vel = mapping.pose_and_velocity(m, stamp, att)
        with self._state_lock:
            self._last_pose = pose
        self._emit(pose)
        self._emit(vel)

    def _on_OBSTACLE_DISTANCE(self, m, src) -> None:
        if src[0] != self.target_sysid or self.scan_source != "link":
            return
        try:
            scan = mapping.scan_of_obstacle_distance(m)
        except BadFrame as exc:
            self._count_bad(str(exc))
            return
        self._clock(scan.stamp_us)
        self._emit(scan)

    def _on_DISTANCE_SENSOR(self, m, src) -> None:
        """The autopilot's proximity sectors (orientation 0-7 = 0, 45, ... 315 deg clockwise):
        once all 8 of one instant are in, one coarse 8-sector scan (CCW from forward)."""
        if src != (self.target_sysid, self.target_compid) or self.scan_source != "distance-sensor":
            return
        if not 0 <= m.orientation < PROXIMITY_SECTORS or m.max_distance <= m.min_distance:
            return  # a downward rangefinder or another sensor, not a proximity sector
        with self._state_lock:
            group = self._prox.setdefault(m.time_boot_ms, {})
            group[m.orientation] = (m.current_distance, m.min_distance, m.max_distance)
            if len(group) < PROXIMITY_SECTORS:
                for old in [t for t in self._prox if t < m.time_boot_ms - 1000]:
                    del self._prox[old]
                return
            del self._prox[m.time_boot_ms]
        stamp = int(m.time_boot_ms) * 1000
        self._clock(stamp)
        self._emit(mapping.scan_of_proximity(group, stamp))

    def _on_GPS_GLOBAL_ORIGIN(self, m, src) -> None:
        if src == (self.target_sysid, self.target_compid):
            self._geo_emit("origin", m.latitude / 1e7, m.longitude / 1e7, 0.0, 0.0)

    def _on_HOME_POSITION(self, m, src) -> None:
        if src == (self.target_sysid, self.target_compid):
            self._geo_emit("home", m.latitude / 1e7, m.longitude / 1e7, float(m.y), float(m.x))

    def _geo_emit(self, kind: str, lat: float, lon: float, x_m: float, y_m: float) -> None:
        vals = (lat, lon, round(x_m, 3), round(y_m, 3))
        with self._state_lock:
            if self._geo_seen.get(kind) == vals:
                return                                # report changes only
            self._geo_seen[kind] = vals
            stamp = self._vclock_us
        self._emit(GeoOrigin(stamp, lat, lon, kind, x_m, y_m))

    def _on_COMMAND_ACK(self, m, src) -> None:
        if src != (self.target_sysid, self.target_compid) or m.target_system not in (0, self.sysid) \
                or m.target_component not in (0, self.compid):
            return
        if m.result == mav2.MAV_RESULT_IN_PROGRESS:
            return
        key = (m.get_seq(), m.command, m.result)
        with self._state_lock:
            if key in self._acks_seen:   # a duplicated datagram: the same ack once (an ack names no stream)
                return
            self._acks_seen.append(key)
        ok = m.result == mav2.MAV_RESULT_ACCEPTED
        reason = "" if ok else mav2.enums["MAV_RESULT"][m.result].name if m.result in mav2.enums["MAV_RESULT"] \
            else f"result {m.result}"
        if m.command == mav2.MAV_CMD_SET_MESSAGE_INTERVAL:
            now = time.monotonic()
            with self._state_lock:
                item = self._rate_pending.popleft() if self._rate_pending else None
                self._rate_tries = 0
                grant = self._negotiated(item, ok, m.result, reason) if item is not None and not item[2] else None
                if not self._rate_pending:      # measure the rates from here
                    self._stream_seen.clear()
                    self._rate_check_at = now + RATE_CHECK_S
            self._send_rate_head(now)
            if item is not None and item[2]:
                self._emit(CommandAck(CommandKind.SET_MESSAGE_RATE, ok, reason))
            elif grant is not None:
                self._emit(grant)
                if not ok:
                    self._note_error(f"vehicle refused {grant.message} at any rate down to "
                                     f"{RATE_LADDER_HZ[-1]:g} Hz: {reason}")
            return
        with self._state_lock:
            pend = self._user_cmds.get(m.command)
            kind = pend.popleft() if pend else None
        if kind is not None:
            self._emit(CommandAck(kind, ok, reason))

    # ------------------------------------------------------------------ mission download (companion is the client)
    def _start_download(self, why: str, user: bool = False) -> None:
        with self._state_lock:
            if self._dl is not None and not user:
                return
            self._dl = {"why": why, "user": user or bool(self._dl and self._dl["user"]),
                        "count": None, "items": [], "t": time.monotonic(), "tries": 1}
        self._write(mav2.MAVLink_mission_request_list_message(self.target_sysid, self.target_compid, 0))

    def _on_MISSION_CURRENT(self, m, src) -> None:
        if src != (self.target_sysid, self.target_compid):
            return
        with self._state_lock:
            prev, self._mission_total = self._mission_total, m.total
        if m.total != prev and m.total not in (0, UINT16_MAX):
            self._start_download(f"mission total {prev} → {m.total}")

    def _on_MISSION_ACK(self, m, src) -> None:
        # the vehicle accepted someone else's upload: the mission changed
        if src == (self.target_sysid, self.target_compid) and m.type == mav2.MAV_MISSION_ACCEPTED \
                and m.mission_type == 0 and (m.target_system, m.target_component) != (self.sysid, self.compid):
            self._start_download("mission uploaded by another system")

    def _on_MISSION_COUNT(self, m, src) -> None:
        if src != (self.target_sysid, self.target_compid) or m.mission_type != 0:
            return
        mine = (m.target_system, m.target_component) == (self.sysid, self.compid)
        with self._state_lock:
            dl, known = self._dl, self._mission_count
        if not mine:  # the vehicle answering someone else: a download only if the count changed
            if dl is None and m.count != known:
                self._start_download(f"MISSION_COUNT {known} → {m.count}")
            return
        if dl is None:
            return
        with self._state_lock:
            if dl["count"] is not None:
                return
            dl["count"], dl["t"], dl["tries"] = m.count, time.monotonic(), 1
        if m.count == 0:
            self._finish_download()
        else:
            self._write(mav2.MAVLink_mission_request_int_message(self.target_sysid, self.target_compid, 0, 0))

    def _on_MISSION_ITEM_INT(self, m, src) -> None:
        if src != (self.target_sysid, self.target_compid) or m.mission_type != 0 \
                or (m.target_system, m.target_component) != (self.sysid, self.compid):
            return
        with self._state_lock:
            dl = self._dl
            if dl is None or dl["count"] is None or m.seq != len(dl["items"]):
                return
            dl["items"].append(mapping.mission_item_of(m))
            dl["t"], dl["tries"] = time.monotonic(), 1
            done = len(dl["items"]) >= dl["count"]
            nxt = len(dl["items"])
        if done:
            self._write(mav2.MAVLink_mission_ack_message(self.target_sysid, self.target_compid,
                                                         mav2.MAV_MISSION_ACCEPTED, 0))
            self._finish_download()
        else:
            self._write(mav2.MAVLink_mission_request_int_message(self.target_sysid, self.target_compid, nxt, 0))

    def _tick_download(self, now: float) -> None:
        with self._state_lock:
            dl = self._dl
            if dl is None or now - dl["t"] < PROTOCOL_RETRY_S:
                return
            if dl["tries"] >= PROTOCOL_TRIES:
                self._dl = None
                fail = dl
            else:
                fail = None
                dl["tries"] += 1
                dl["t"] = now
                nxt = None if dl["count"] is None else len(dl["items"])
        if fail is not None:
            self._note_error("mission download timed out")
            if fail["user"]:
                self._emit(CommandAck(CommandKind.READ_MISSION, False, "mission download timed out"))
        elif nxt is None:
            self._write(mav2.MAVLink_mission_request_list_message(self.target_sysid, self.target_compid, 0))
        else:
            self._write(mav2.MAVLink_mission_request_int_message(self.target_sysid, self.target_compid, nxt, 0))

    def _finish_download(self) -> None:
        with self._state_lock:
            dl, self._dl = self._dl, None
            if dl is not None:
                self._mission_count = len(dl["items"])
        if dl is None:
            return
        goal, why = self._mission_goal(dl["items"])
        if goal is not None:
            gid = self._new_goal(GoalSource.MISSION, None)
            self._emit(GoalRequest(gid, goal[0], goal[1], GoalSource.MISSION))
        else:
            self._note_error(f"mission has no usable goal: {why}")
        if dl["user"]:
            self._emit(CommandAck(CommandKind.READ_MISSION, goal is not None, "" if goal else why))

    def _mission_goal(self, items: list[MissionItem]) -> tuple:
        """The goal of a mission = its **final NAV_WAYPOINT in a local frame**.

        Item 0 is home (ArduPilot convention) and never a goal.  LOCAL_NED x/y are north/east
        metres * 1e4, LOCAL_ENU east/north * 1e4.  Global-frame waypoints are converted only
        when ``origin_lat_lon_deg`` is given; otherwise they are skipped, with the reason in
        ``last_error``.  Returns ((x_m, y_m) | None, reason)."""
        skipped = []
        for it in reversed(items[1:]):
            if it.command != mav2.MAV_CMD_NAV_WAYPOINT:
                continue
            try:
                return self._target_to_map(it.frame, it.x / 1e4, it.y / 1e4, it.x, it.y, relative_ok=False), ""
            except ValueError as exc:
                skipped.append(f"item {it.seq}: {exc}")
        if skipped:
            why = "; ".join(skipped)
            self._note_error(f"mission waypoints skipped: {why}")
            return None, why
        return None, "no NAV_WAYPOINT after the home item"

    # ------------------------------------------------------------------ goals addressed to the companion
    def _target_to_map(self, frame: int, a_m: float, b_m: float, lat_e7=None, lon_e7=None,
                       relative_ok: bool = True) -> tuple[float, float]:
        """A goal position on the wire → map (x, y) in metres (:func:`.mapping.goal_to_map`, from
        the last pose and the map origin); ValueError with the reason."""
        with self._state_lock:
            p = self._last_pose
        return mapping.goal_to_map(frame, a_m, b_m, lat_e7, lon_e7, relative_ok, last_pose=p, plane=self._plane)

    def _new_goal(self, source: GoalSource, reply: "tuple | None") -> int:
        with self._state_lock:
            self._goal_id += 1
            gid = self._goal_id
            self._goal_reply[gid] = (source, *(reply or (0, 0, None)))
            if len(self._goal_reply) > 256:
                self._goal_reply.pop(next(iter(self._goal_reply)))
        return gid

    def _for_me(self, m) -> bool:
        return m.target_system == self.sysid and m.target_component == self.compid

    def _on_COMMAND_INT(self, m, src) -> None:
        if not self._for_me(m):
            return
        if m.command != mav2.MAV_CMD_DO_REPOSITION:
            self._ack(m.command, mav2.MAV_RESULT_UNSUPPORTED, *src)
            return
        try:
            if m.frame in GLOBAL_FRAMES:
                x, y = self._target_to_map(m.frame, 0.0, 0.0, m.x, m.y)
            else:
                x, y = self._target_to_map(m.frame, m.x / 1e4, m.y / 1e4)
        except ValueError as exc:
            result = mav2.MAV_RESULT_UNSUPPORTED if "not supported" in str(exc) or "origin" in str(exc) \
                else mav2.MAV_RESULT_DENIED
            self._count_bad(f"DO_REPOSITION rejected: {exc}")
            self._ack(m.command, result, *src)
            self._text(Severity.WARNING, f"goto rejected: {exc}")
            return
        gid = self._new_goal(GoalSource.REPOSITION, (src[0], src[1], mav2.MAV_CMD_DO_REPOSITION))
        self._emit(GoalRequest(gid, x, y, GoalSource.REPOSITION))

    def _on_COMMAND_LONG(self, m, src) -> None:
        if self._for_me(m):
            self._ack(m.command, mav2.MAV_RESULT_UNSUPPORTED, *src)

    def _on_SET_POSITION_TARGET_LOCAL_NED(self, m, src) -> None:
        if not self._for_me(m):
            return
        mask = m.type_mask
        if mask & (TM_X | TM_Y) or (mask & (TM_VX | TM_VY | TM_VZ)) != (TM_VX | TM_VY | TM_VZ):
            self._count_bad(f"position target with type_mask 0x{mask:04X} is not a position-only goal")
            self._text(Severity.WARNING, f"goto rejected: type_mask 0x{mask:04X} is not position-only")
            return
        try:
            x, y = self._target_to_map(m.coordinate_frame, m.x, m.y)
        except ValueError as exc:
            self._count_bad(f"position target rejected: {exc}")
            self._text(Severity.WARNING, f"goto rejected: {exc}")
            return
        gid = self._new_goal(GoalSource.POSITION_TARGET, (src[0], src[1], None))
        self._emit(GoalRequest(gid, x, y, GoalSource.POSITION_TARGET))
