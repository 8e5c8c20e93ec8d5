"""CAN codec: typed messages <-> CAN frames, all layouts from ``iaco_can.dbc`` (cantools).

No bytes are packed by hand: every frame is encoded and decoded by cantools from the DBC;
the E2E CRC byte is written and checked by ``cantools.autosar.end_to_end``.

Frame table (11-bit ids, classic CAN, DLC 8, all signals big-endian/Motorola)::

  id     name                  dir   period   content (resolution)
  0x111  AGX_MOTION_COMMAND    P->V  20 ms    linear int16 0.001 m/s, angular int16 0.001 rad/s
                                              (+ lateral, steering = 0); 0.15 m/s -> 00 96
  0x421  AGX_CTRL_MODE_CONFIG  P->V  event    control_mode u8: 0x01 CAN command mode, 0x00 standby
  0x211  AGX_SYSTEM_STATE      V->P  200 ms   vehicle_state u8 (0 normal, 1 e-stop, 2 exception),
                                              control_mode u8 (0 standby, 1 CAN, 2 UART, 3 RC),
                                              battery u16 0.1 V, error_code u16, count u8 (rolling)
  0x221  AGX_MOTION_STATE      V->P  20 ms    linear/angular/lateral int16 0.001 (m/s, rad/s)
  0x311  AGX_ODOMETRY          V->P  20 ms    left/right wheel int32 1 mm (decoded, not surfaced)
  0x501  IACO_POSE             V->P  20 ms    3 parts: stamp_lo u40 us | x int24 1 mm, yaw int16
                                              1e-4 rad | y int24 1 mm, stamp_hi u16
  0x502  IACO_SCAN             V->P  100 ms   parts: 0 stamp_lo | 1 n u8, angle_start int16 1e-4 rad,
                                              increment u16 1e-5 rad | 2 min u11 1 cm, max u13 1 cm,
                                              stamp_hi | 3.. three u13 ranges 1 cm (8190 inf, 8191 nan)
  0x503  IACO_COMMAND_ACK      V->P  event    kind, accepted, reason code
  0x504  IACO_GOAL_REQUEST     V->P  event    request_id u8, x/y int20 1 mm (+-524 m)
  0x505  IACO_VEHICLE_TEXT     V->P  event    parts: stamp_lo | severity, n_bytes, stamp_hi | 5 B text
  0x509  IACO_HEARTBEAT        P->V  1000 ms  state u4, stamp_us u48
  0x50A  IACO_COMMAND          P->V  event    kind, mode, message code, rate u16 0.01 Hz
  0x50B  IACO_GOAL_RESPONSE    P->V  event    request_id u8, accepted, reason code
  0x50C  IACO_PLANNER_TEXT     P->V  event    as 0x505
  0x50D  IACO_SETPOINT_STAMP   P->V  20 ms    stamp_us u48 of the 0x111 sent right after it

(P = planner/companion, V = vehicle.)  AgileX uses groups 0x1xx-0x4xx; project frames sit in
0x500-0x50F, below CANopen's 0x580+ SDO range.  Every project frame is protected in the AUTOSAR
E2E profile-2 style: byte 0 CRC-8/AUTOSAR (0x2F) over bytes 1..7 plus a DataID, byte 1 low nibble
a 4-bit rolling counter; ``DataIDList[c] = ((frame_id & 0xF) << 4) | c``, so a frame re-sent
under another project id fails its CRC.  Multi-frame records (pose, scan, text) carry a 4-bit
record ``seq`` (byte 1 high nibble) and a part index (byte 2, the DBC multiplexer); a record is
surfaced only when all its parts arrived in order with the same seq.

Receive checks, in order: unknown id / wrong DLC / extended or remote frame -> bad; undecodable
-> bad; CRC -> rejected; counter repeated or stale (delta 0 or > ``MAX_COUNTER_DELTA``) -> rejected,
gap -> dropped; value outside the DBC signal range or an invalid message -> bad.  0x211 has
AgileX's own 8-bit counter (no CRC) and gets the same repeat/stale check.

Mapping decisions (AgileX has fewer concepts than the planner):

* SET_MODE GUIDED -> 0x421 CAN command mode; any other mode -> 0x421 standby.  The vehicle side
  decodes 0x421 as SET_MODE GUIDED / STANDBY.  A real base does not ack 0x421: watch 0x211.
* ARM / DISARM / SET_MESSAGE_RATE / READ_MISSION travel in IACO_COMMAND.  AgileX has no arming:
  a real base ignores the frame; ``VehicleState.armed`` means "vehicle_state normal" (not
  e-stopped, no exception), and the sim answers ARM/DISARM itself with an IACO_COMMAND_ACK.
* 0x211 -> VehicleState: mode GUIDED when control_mode = CAN, else STANDBY; armed when
  vehicle_state = normal; failsafe when error_code has 0x0200 (command link lost) or
  vehicle_state = exception.  Encoding: armed False -> e-stop.  No stamp on the wire: the
  receiver uses the last vehicle stamp it saw (pose/scan/text).
* 0x221 carries body speeds; Velocity is map-frame, so both sides rotate with the yaw of the
  last pose sent / received (0 before any pose).  Lateral speed travels in 0x221's lateral field.
* Text reasons (CommandAck, GoalResponse) travel as reason codes, not free text.
* 0x111 has no stamp: the planner sends IACO_SETPOINT_STAMP immediately before it; the vehicle
  side stamps a 0x111 with it only when it was the frame just before, else with its own clock.
  A real base ignores 0x50D.  (On a real bus one node's frames leave in queue order.)
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import cantools
from cantools.autosar.end_to_end import apply_profile2_crc, check_profile2_crc

from .messages import (CommandAck, CommandKind, CompanionHeartbeat, CompanionState, GoalRequest,
                       GoalResponse, GoalSource, Message, ObstacleScan, Pose, Severity, StatusText,
                       Velocity, VehicleCommand, VehicleMode, VehicleState, VelocitySetpoint,
                       wrap_angle_rad)

DBC_PATH = Path(__file__).with_name("iaco_can.dbc")

# AgileX protocol v2
ID_MOTION_COMMAND = 0x111
ID_CTRL_MODE = 0x421
ID_SYSTEM_STATE = 0x211
ID_MOTION_STATE = 0x221
ID_ODOMETRY = 0x311
# project frames
ID_POSE = 0x501
ID_SCAN = 0x502
ID_ACK = 0x503
ID_GOAL_REQUEST = 0x504
ID_VEHICLE_TEXT = 0x505
ID_HEARTBEAT = 0x509
ID_COMMAND = 0x50A
ID_GOAL_RESPONSE = 0x50B
ID_PLANNER_TEXT = 0x50C
ID_SETPOINT_STAMP = 0x50D

AGX_CONTROL_STANDBY, AGX_CONTROL_CAN = 0x00, 0x01
AGX_STATE_NORMAL, AGX_STATE_ESTOP, AGX_STATE_EXCEPTION = 0x00, 0x01, 0x02
AGX_ERROR_HL_COMM = 0x0200          # high-level (CAN command) communication lost

COMPANION_IDS = frozenset({ID_MOTION_COMMAND, ID_CTRL_MODE, ID_HEARTBEAT, ID_COMMAND,
                           ID_GOAL_RESPONSE, ID_PLANNER_TEXT, ID_SETPOINT_STAMP})
VEHICLE_IDS = frozenset({ID_SYSTEM_STATE, ID_MOTION_STATE, ID_ODOMETRY, ID_POSE, ID_SCAN, ID_ACK,
                         ID_GOAL_REQUEST, ID_VEHICLE_TEXT})
E2E_IDS = frozenset({ID_POSE, ID_SCAN, ID_ACK, ID_GOAL_REQUEST, ID_VEHICLE_TEXT, ID_HEARTBEAT,
                     ID_COMMAND, ID_GOAL_RESPONSE, ID_PLANNER_TEXT, ID_SETPOINT_STAMP})

#: E2E counter: accept a step of 1..MAX_COUNTER_DELTA (gaps counted as dropped frames).
MAX_COUNTER_DELTA = 8
#: A frame id silent this long resynchronises its counter on the next frame.
COUNTER_RESYNC_S = 1.0

RANGE_INF_RAW, RANGE_NAN_RAW, RANGE_MAX_RAW = 8190, 8191, 8189   # 13-bit sectors, 1 cm
STAMP_BITS = {ID_POSE: 56, ID_SCAN: 56, ID_VEHICLE_TEXT: 56, ID_PLANNER_TEXT: 56, ID_HEARTBEAT: 48,
              ID_SETPOINT_STAMP: 48}
TEXT_MAX_BYTES = 255

KIND_CODES = {CommandKind.ARM: 0, CommandKind.DISARM: 1, CommandKind.SET_MODE: 2,
              CommandKind.SET_MESSAGE_RATE: 3, CommandKind.READ_MISSION: 4}
MODE_CODES = {VehicleMode.MANUAL: 0, VehicleMode.HOLD: 1, VehicleMode.AUTO: 2, VehicleMode.GUIDED: 3,
              VehicleMode.STANDBY: 4, VehicleMode.UNKNOWN: 5}
STATE_CODES = {CompanionState.IDLE: 0, CompanionState.PLANNING: 1, CompanionState.DRIVING: 2,
               CompanionState.WAITING: 3, CompanionState.HOLDING: 4, CompanionState.FAULT: 5}
MESSAGE_CODES = {"": 0, "VehicleState": 1, "Pose": 2, "Velocity": 3, "ObstacleScan": 4}
REASON_CODES = {"": 0, "unsupported": 1, "denied": 2, "invalid": 3, "failed": 4, "in_progress": 5}


def _inverse(d: dict) -> dict:
    return {v: k for k, v in d.items()}


CODE_KINDS, CODE_MODES, CODE_STATES = _inverse(KIND_CODES), _inverse(MODE_CODES), _inverse(STATE_CODES)
CODE_MESSAGES, CODE_REASONS = _inverse(MESSAGE_CODES), _inverse(REASON_CODES)


@functools.lru_cache(maxsize=1)
def load_dbc() -> cantools.database.can.Database:
    """The project's DBC (parsed once per process)."""
    return cantools.database.load_file(str(DBC_PATH), strict=True)


def frame_period_us(frame_id: int) -> int | None:
    """The documented cycle time of a frame (DBC GenMsgCycleTime), in microseconds."""
    ct = load_dbc().get_message_by_frame_id(frame_id).cycle_time
    return None if ct is None else int(ct) * 1000


def e2e_data_id(frame_id: int, counter: int) -> int:
    """Profile-2 DataIDList entry for ``counter`` on ``frame_id``."""
    return ((frame_id & 0xF) << 4) | (counter & 0xF)


class Frame(NamedTuple):
    """One classic CAN frame, 11-bit id."""

    arbitration_id: int
    data: bytes


class EncodeRefused(ValueError):
    """The message cannot be expressed on the CAN wire (out of the frame's range)."""


def _reason_code(reason: str) -> int:
    key = (reason or "").strip().lower().replace(" ", "_")
    return REASON_CODES.get(key, 0 if not key else REASON_CODES["denied"])


def _angle(a: float) -> float:
    """Keep an angle as given when it fits the frame's +-(pi + 1e-3) range, else wrap it."""
    return a if abs(a) <= math.pi + 1e-3 else wrap_angle_rad(a)


def _split_stamp(frame_id: int, stamp_us: int) -> tuple[int, int]:
    if stamp_us >= 1 << STAMP_BITS[frame_id]:
        raise EncodeRefused(f"stamp_us {stamp_us} exceeds {STAMP_BITS[frame_id]} bits")
    return stamp_us & ((1 << 40) - 1), stamp_us >> 40


# ====================================================================== encoding
class Encoder:
    """Messages -> frames for one role.  Holds the per-id E2E counters and record seqs and,
    on the vehicle side, the yaw of the last pose sent (to put map velocities in the body frame).
    Not thread-safe: one sender."""

    def __init__(self, role: str):
        self.role = role
        self.db = load_dbc()
        self._counter: dict[int, int] = {}
        self._seq: dict[int, int] = {}
        self._agx_count = 0
        self.last_yaw_rad = 0.0
        self.battery_voltage_v = 0.0    # 0x211 battery field (the sim has no battery model)

    # ---------------------------------------------------------------- helpers
    def _plain(self, frame_id: int, values: dict) -> Frame:
        data = self.db.get_message_by_frame_id(frame_id).encode(values, strict=True)
        return Frame(frame_id, bytes(data))

    def _e2e(self, frame_id: int, values: dict) -> Frame:
        c = self._counter.get(frame_id, -1)
        c = (c + 1) & 0xF
        self._counter[frame_id] = c
        data = self.db.get_message_by_frame_id(frame_id).encode({**values, "crc": 0, "counter": c},
                                                               strict=True)
        return Frame(frame_id, bytes(apply_profile2_crc(bytes(data), e2e_data_id(frame_id, c))))

    def _record(self, frame_id: int, parts: list[dict]) -> list[Frame]:
        seq = (self._seq.get(frame_id, -1) + 1) & 0xF
        self._seq[frame_id] = seq
        return [self._e2e(frame_id, {**p, "seq": seq, "part": i}) for i, p in enumerate(parts)]

    # ---------------------------------------------------------------- dispatch
    def encode(self, msg: Message) -> list[Frame]:
        """Frames for ``msg``; raises :class:`EncodeRefused` when it does not fit the wire."""
        try:
            return self._encode(msg)
        except EncodeRefused:
            raise
        except (cantools.database.EncodeError, ValueError, KeyError, OverflowError, TypeError) as exc:
            raise EncodeRefused(f"{type(msg).__name__}: {exc}") from None

    def _encode(self, msg: Message) -> list[Frame]:
        if isinstance(msg, VelocitySetpoint):
            lim = 32.767  # int16 at 0.001
            _split_stamp(ID_SETPOINT_STAMP, msg.stamp_us)
            stamp = self._e2e(ID_SETPOINT_STAMP, {"reserved_sps": 0, "stamp_us": msg.stamp_us})
            return [stamp, self._plain(ID_MOTION_COMMAND, {
                "linear_velocity": min(max(msg.speed_m_s, -lim - 0.001), lim),
                "angular_velocity": min(max(msg.yaw_rate_rad_s, -lim - 0.001), lim),
                "lateral_velocity": 0.0, "steering_angle": 0.0})]
        if isinstance(msg, VehicleCommand):
            if msg.kind is CommandKind.SET_MODE:
                mode = AGX_CONTROL_CAN if msg.mode is VehicleMode.GUIDED else AGX_CONTROL_STANDBY
                return [self._plain(ID_CTRL_MODE, {"control_mode": mode, "reserved_421": 0})]
            return [self._e2e(ID_COMMAND, {
                "kind": KIND_CODES[msg.kind], "mode": MODE_CODES[msg.mode or VehicleMode.UNKNOWN],
                "message": MESSAGE_CODES.get(msg.message or "", 0) if msg.message is not None else 0,
                "rate": self._rate(msg.rate_hz), "reserved_cmd": 0})]
        if isinstance(msg, CompanionHeartbeat):
            _split_stamp(ID_HEARTBEAT, msg.stamp_us)
            return [self._e2e(ID_HEARTBEAT, {"state": STATE_CODES[msg.state], "stamp_us": msg.stamp_us})]
        if isinstance(msg, GoalResponse):
            self._u8(msg.request_id, "request_id")
            return [self._e2e(ID_GOAL_RESPONSE, {
                "request_id": msg.request_id, "accepted": int(bool(msg.accepted)),
                "reason": _reason_code(msg.reason), "reserved_gresp": 0})]
        if isinstance(msg, StatusText):
            return self._text(ID_PLANNER_TEXT if self.role == "companion" else ID_VEHICLE_TEXT, msg)
        if isinstance(msg, VehicleState):
            self._agx_count = (self._agx_count + 1) & 0xFF
            err = AGX_ERROR_HL_COMM if msg.failsafe else 0
            return [self._plain(ID_SYSTEM_STATE, {
                "vehicle_state": AGX_STATE_NORMAL if msg.armed else AGX_STATE_ESTOP,
                "control_mode": AGX_CONTROL_CAN if msg.mode is VehicleMode.GUIDED else AGX_CONTROL_STANDBY,
                "battery_voltage": self.battery_voltage_v, "error_code": err,
                "reserved_211": 0, "count": self._agx_count})]
        if isinstance(msg, Pose):
            lo, hi = _split_stamp(ID_POSE, msg.stamp_us)
            yaw = _angle(msg.yaw_rad)
            self._mm24(msg.x_m, "x_m")
            self._mm24(msg.y_m, "y_m")
            frames = self._record(ID_POSE, [{"stamp_lo": lo}, {"x": msg.x_m, "yaw": yaw},
                                            {"y": msg.y_m, "stamp_hi": hi}])
            self.last_yaw_rad = yaw
            return frames
        if isinstance(msg, Velocity):
            c, s = math.cos(self.last_yaw_rad), math.sin(self.last_yaw_rad)
            fwd = msg.vx_m_s * c + msg.vy_m_s * s
            lat = -msg.vx_m_s * s + msg.vy_m_s * c
            for n, v in (("speed", fwd), ("lateral", lat), ("yaw_rate", msg.yaw_rate_rad_s)):
                if abs(v) > 32.767:
                    raise EncodeRefused(f"{n} {v} outside int16 at 0.001")
            return [self._plain(ID_MOTION_STATE, {"linear_velocity": fwd, "angular_velocity": msg.yaw_rate_rad_s,
                                                  "lateral_velocity": lat, "steering_angle": 0.0})]
        if isinstance(msg, ObstacleScan):
            return self._scan(msg)
        if isinstance(msg, CommandAck):
            return [self._e2e(ID_ACK, {"kind": KIND_CODES[msg.kind], "accepted": int(bool(msg.accepted)),
                                       "reason": _reason_code(msg.reason), "reserved_ack": 0})]
        if isinstance(msg, GoalRequest):
            self._u8(msg.request_id, "request_id")
            for n, v in (("x_m", msg.x_m), ("y_m", msg.y_m)):
                if abs(v) > 524.287:
                    raise EncodeRefused(f"{n} {v} outside +-524.287 m")
            return [self._e2e(ID_GOAL_REQUEST, {"request_id": msg.request_id, "x": msg.x_m, "y": msg.y_m})]
        raise EncodeRefused(f"no CAN frame for {type(msg).__name__}")

    @staticmethod
    def _rate(rate_hz: float) -> float:
        if rate_hz > 655.35:
            raise EncodeRefused(f"rate_hz {rate_hz} > 655.35")
        return rate_hz

    @staticmethod
    def _u8(v: int, name: str) -> None:
        if not isinstance(v, int) or not 0 <= v <= 255:
            raise EncodeRefused(f"{name} {v!r} must be 0..255 on CAN")

    @staticmethod
    def _mm24(v: float, name: str) -> None:
        if abs(v) > 8388.607:
            raise EncodeRefused(f"{name} {v} outside +-8388.607 m")

    def _text(self, frame_id: int, msg: StatusText) -> list[Frame]:
        raw = msg.text.encode("utf-8")
        if len(raw) > TEXT_MAX_BYTES:  # cut on a character boundary
            raw = raw[:TEXT_MAX_BYTES].decode("utf-8", "ignore").encode("utf-8")
        lo, hi = _split_stamp(frame_id, msg.stamp_us)
        parts: list[dict] = [{"stamp_lo": lo},
                             {"severity": int(msg.severity), "n_bytes": len(raw), "stamp_hi": hi,
                              "reserved_text": 0}]
        for i in range(0, len(raw), 5):
            chunk = raw[i:i + 5].ljust(5, b"\0")
            parts.append({f"b{k}": chunk[k] for k in range(5)})
        return self._record(frame_id, parts)

    def _scan(self, msg: ObstacleScan) -> list[Frame]:
        n = len(msg.ranges_m)
        if n > 255:
            raise EncodeRefused(f"{n} sectors > 255")
        if msg.increment_rad > 0.65535:
            raise EncodeRefused(f"increment_rad {msg.increment_rad} > 0.65535")
        if msg.max_range_m > 81.91 or msg.min_range_m > 20.47:
            raise EncodeRefused("range limits outside min <= 20.47 m, max <= 81.91 m")
        lo, hi = _split_stamp(ID_SCAN, msg.stamp_us)
        raws = []
        for r in msg.ranges_m:
            if math.isnan(r):
                raws.append(RANGE_NAN_RAW)
            elif math.isinf(r):
                raws.append(RANGE_INF_RAW)
            else:
                raws.append(min(int(round(r * 100.0)), RANGE_MAX_RAW))
        raws += [RANGE_NAN_RAW] * (-n % 3)
        parts: list[dict] = [
            {"stamp_lo": lo},
            {"sector_count": n, "angle_start": _angle(msg.angle_start_rad),
             "increment": msg.increment_rad},
            {"min_range": msg.min_range_m, "max_range": msg.max_range_m, "stamp_hi": hi}]
        for i in range(0, len(raws), 3):
            parts.append({"range_a": raws[i], "range_b": raws[i + 1], "range_c": raws[i + 2],
                          "reserved_ranges": 0})
        return self._record(ID_SCAN, parts)


# ====================================================================== decoding
@dataclass
class Decoded:
    """What one received frame amounted to.  ``outcome``: ``ok`` (msg set), ``partial`` (a valid
    part of a record or a valid frame not surfaced), ``ignored`` (valid but gated), ``bad``,
    ``rejected``.  ``dropped``: frames/records lost, seen from counter gaps or broken records."""

    outcome: str
    msg: Message | None = None
    reason: str = ""
    dropped: int = 0


class CounterCheck:
    """Rolling-counter check per frame id (AUTOSAR E2E P2 MaxDeltaCounter style)."""

    def __init__(self, modulus: int = 16, max_delta: int = MAX_COUNTER_DELTA,
                 resync_s: float = COUNTER_RESYNC_S):
        self.modulus, self.max_delta, self.resync_s = modulus, max_delta, resync_s
        self._last: dict[int, tuple[int, float]] = {}

    def check(self, frame_id: int, counter: int, now_s: float) -> tuple[str, int]:
        """``("ok", lost_frames)``, ``("repeated", 0)`` or ``("stale", 0)``."""
        last = self._last.get(frame_id)
        if last is None or now_s - last[1] > self.resync_s:
            self._last[frame_id] = (counter, now_s)
            return "ok", 0
        delta = (counter - last[0]) % self.modulus
        if delta == 0:
            return "repeated", 0
        if delta > self.max_delta:
            return "stale", 0
        self._last[frame_id] = (counter, now_s)
        return "ok", delta - 1


@dataclass
class _Assembly:
    seq: int
    next_part: int = 0
    total: int | None = None
    fields: dict = field(default_factory=dict)
    broken: bool = False


class AgxControlGate:
    """What an AgileX base does with 0x421: it starts in standby and acts on 0x111 only after
    ``control_mode = 0x01`` (CAN command mode); ``0x00`` returns it to standby."""

    def __init__(self) -> None:
        self.can_mode = False

    def on_ctrl_mode(self, control_mode: int) -> None:
        self.can_mode = control_mode == AGX_CONTROL_CAN

    def accepts_motion(self) -> bool:
        return self.can_mode


class Decoder:
    """Frames -> messages for one role (decodes what the *peer* sends).  Not thread-safe:
    one receiver.  ``vehicle_clock_us`` supplies stamps for frames that carry none
    (0x111, 0x211, 0x221): on the vehicle side the link sets it from what the sim sends; on
    the companion side it follows the stamps received."""

    def __init__(self, role: str, gate_motion: bool = False, resync_s: float = COUNTER_RESYNC_S):
        self.role = role
        self.db = load_dbc()
        self.accepts = VEHICLE_IDS if role == "companion" else COMPANION_IDS
        self.counters = CounterCheck(16, MAX_COUNTER_DELTA, resync_s)
        self.agx_counters = CounterCheck(256, 127, resync_s)
        self.gate = AgxControlGate()
        self.gate_motion = gate_motion
        self.vehicle_clock_us = 0
        self.last_yaw_rad = 0.0
        self.partial_records_dropped = 0
        self._asm: dict[int, _Assembly] = {}
        self._setpoint_stamp: int | None = None   # from the frame just before, if it was 0x50D

    def decode(self, frame_id: int, data: bytes, now_s: float, *, is_extended: bool = False,
               is_remote: bool = False, is_error: bool = False) -> Decoded:
        """Never raises: every failure is an outcome."""
        try:
            return self._decode(frame_id, bytes(data), now_s, is_extended, is_remote, is_error)
        except Exception as exc:  # noqa: BLE001 - a decoder must never take the link down
            return Decoded("bad", reason=f"0x{frame_id:x}: {type(exc).__name__}: {exc}")

    def _decode(self, fid, data, now_s, is_extended, is_remote, is_error) -> Decoded:
        if is_error or is_remote:
            return Decoded("bad", reason=f"0x{fid:x}: error/remote frame")
        if is_extended:
            return Decoded("bad", reason=f"0x{fid:x}: extended id")
        if fid not in self.accepts:
            return Decoded("bad", reason=f"unknown id 0x{fid:x} for the {self.role} side")
        dbm = self.db.get_message_by_frame_id(fid)
        if len(data) != dbm.length:
            return Decoded("bad", reason=f"0x{fid:x}: DLC {len(data)} != {dbm.length}")
        try:
            v = dbm.decode(data, decode_choices=False, scaling=True)
        except Exception as exc:  # noqa: BLE001 - cantools raises several types
            return Decoded("bad", reason=f"0x{fid:x}: undecodable: {exc}")
        dropped = 0
        if fid in E2E_IDS:
            c = int(v["counter"])
            if not check_profile2_crc(data, e2e_data_id(fid, c)):
                return Decoded("rejected", reason=f"0x{fid:x}: bad CRC")
            status, dropped = self.counters.check(fid, c, now_s)
            if status != "ok":
                return Decoded("rejected", reason=f"0x{fid:x}: {status} counter {c}")
        elif fid == ID_SYSTEM_STATE:
            status, dropped = self.agx_counters.check(fid, int(v["count"]), now_s)
            if status != "ok":
                return Decoded("rejected", reason=f"0x211: {status} count {int(v['count'])}")
        for s in dbm.signals:
            if s.name in v:
                x, tol = v[s.name], abs(s.scale) / 2 + 1e-9   # allow the quantisation step
                if not math.isfinite(x) or (s.minimum is not None and x < s.minimum - tol) \
                        or (s.maximum is not None and x > s.maximum + tol):
                    return Decoded("bad", reason=f"0x{fid:x}: {s.name}={x} out of range", dropped=dropped)
        sp_stamp, self._setpoint_stamp = self._setpoint_stamp, None
        if fid == ID_MOTION_COMMAND:
            self._setpoint_stamp = sp_stamp
        try:
            out = self._build(fid, v)
            if fid == ID_SETPOINT_STAMP:
                self._setpoint_stamp = int(v["stamp_us"])
        except (ValueError, KeyError, TypeError) as exc:
            return Decoded("bad", reason=f"0x{fid:x}: invalid value: {exc}", dropped=dropped)
        out.dropped += dropped
        return out

    # ------------------------------------------------------------ records
    def _assemble(self, fid: int, v: dict) -> tuple[dict | None, int]:
        """Feed one part; returns (complete fields or None, records dropped)."""
        part, seq = int(v["part"]), int(v["seq"])
        a = self._asm.get(fid)
        lost = 0
        if part == 0:
            if a is not None and not a.broken:
                lost = 1
            a = self._asm[fid] = _Assembly(seq)
        elif a is None or a.seq != seq or a.next_part != part or a.broken:
            if a is not None and a.broken and a.seq == seq:
                return None, 0         # rest of a record already counted as lost
            if a is None or not a.broken:
                lost = 1
            self._asm[fid] = _Assembly(seq, broken=True)
            self.partial_records_dropped += lost
            return None, lost
        first_data = {ID_SCAN: 3, ID_VEHICLE_TEXT: 2, ID_PLANNER_TEXT: 2}.get(fid)
        if first_data is not None and part >= first_data:
            a.fields.update({f"{k}@{part - first_data}": x for k, x in v.items()})
        else:
            a.fields.update(v)
        a.next_part += 1
        if part == 1:
            if fid == ID_POSE:
                a.total = 3
            elif fid == ID_SCAN:
                a.total = 3 + -(-int(v["sector_count"]) // 3)
            else:
                a.total = 2 + -(-int(v["n_bytes"]) // 5)
        self.partial_records_dropped += lost
        if a.total is not None and a.next_part >= a.total:
            del self._asm[fid]
            return a.fields, lost
        return None, lost

    def _stamp(self, f: dict) -> int:
        stamp = int(f["stamp_lo"]) | (int(f["stamp_hi"]) << 40)
        if self.role == "companion":   # the vehicle side's clock is set by its own sender
            self.vehicle_clock_us = max(self.vehicle_clock_us, stamp)
        return stamp

    # ------------------------------------------------------------ per frame
    def _build(self, fid: int, v: dict) -> Decoded:
        if fid in (ID_POSE, ID_SCAN, ID_VEHICLE_TEXT, ID_PLANNER_TEXT):
            f, lost = self._assemble(fid, v)
            if f is None:
                return Decoded("partial", dropped=lost, reason="partial record dropped" if lost else "")
            return Decoded("ok", self._record_msg(fid, f), dropped=lost)
        if fid == ID_MOTION_COMMAND:
            if self.gate_motion and not self.gate.accepts_motion():
                return Decoded("ignored", reason="0x111 ignored: base not in CAN command mode")
            stamp = self.vehicle_clock_us if self._setpoint_stamp is None else self._setpoint_stamp
            self._setpoint_stamp = None
            return Decoded("ok", VelocitySetpoint(stamp, float(v["linear_velocity"]),
                                                  float(v["angular_velocity"])))
        if fid == ID_SETPOINT_STAMP:
            return Decoded("partial")
        if fid == ID_CTRL_MODE:
            mode = int(v["control_mode"])
            self.gate.on_ctrl_mode(mode)
            return Decoded("ok", VehicleCommand(CommandKind.SET_MODE,
                                                mode=VehicleMode.GUIDED if mode == AGX_CONTROL_CAN else VehicleMode.STANDBY))
        if fid == ID_HEARTBEAT:
            return Decoded("ok", CompanionHeartbeat(int(v["stamp_us"]), CODE_STATES[int(v["state"])]))
        if fid == ID_COMMAND:
            kind = CODE_KINDS[int(v["kind"])]
            mode = CODE_MODES[int(v["mode"])]
            msgname = CODE_MESSAGES[int(v["message"])]
            return Decoded("ok", VehicleCommand(kind, mode=None if kind is not CommandKind.SET_MODE else mode,
                                                message=msgname or None, rate_hz=float(v["rate"])))
        if fid == ID_GOAL_RESPONSE:
            return Decoded("ok", GoalResponse(int(v["request_id"]), bool(v["accepted"]),
                                              CODE_REASONS[int(v["reason"])]))
        if fid == ID_SYSTEM_STATE:
            vs, err = int(v["vehicle_state"]), int(v["error_code"])
            return Decoded("ok", VehicleState(
                mode=VehicleMode.GUIDED if int(v["control_mode"]) == AGX_CONTROL_CAN else VehicleMode.STANDBY,
                armed=vs == AGX_STATE_NORMAL, stamp_us=self.vehicle_clock_us,
                failsafe=bool(err & AGX_ERROR_HL_COMM) or vs == AGX_STATE_EXCEPTION))
        if fid == ID_MOTION_STATE:
            fwd, lat = float(v["linear_velocity"]), float(v["lateral_velocity"])
            c, s = math.cos(self.last_yaw_rad), math.sin(self.last_yaw_rad)
            return Decoded("ok", Velocity(self.vehicle_clock_us, fwd * c - lat * s, fwd * s + lat * c,
                                          float(v["angular_velocity"])))
        if fid == ID_ODOMETRY:
            return Decoded("partial")   # valid, no message type for wheel odometry
        if fid == ID_ACK:
            return Decoded("ok", CommandAck(CODE_KINDS[int(v["kind"])], bool(v["accepted"]),
                                            CODE_REASONS[int(v["reason"])]))
        if fid == ID_GOAL_REQUEST:
            return Decoded("ok", GoalRequest(int(v["request_id"]), float(v["x"]), float(v["y"]), GoalSource.CAN))
        return Decoded("bad", reason=f"0x{fid:x}: no decoder")

    def _record_msg(self, fid: int, f: dict) -> Message:
        stamp = self._stamp(f)
        if fid == ID_POSE:
            pose = Pose(stamp, float(f["x"]), float(f["y"]), float(f["yaw"]))
            self.last_yaw_rad = pose.yaw_rad
            return pose
        if fid == ID_SCAN:
            n = int(f["sector_count"])
            ranges = []
            for i in range(n):
                raw = int(f[("range_a", "range_b", "range_c")[i % 3] + f"@{i // 3}"])
                ranges.append(math.nan if raw == RANGE_NAN_RAW else math.inf if raw == RANGE_INF_RAW else raw / 100.0)
            inc = float(f["increment"])
            if n * inc > 2 * math.pi:    # 1e-5 rad quantisation of 2pi/n
                inc = 2 * math.pi / n
            return ObstacleScan(stamp, float(f["angle_start"]), inc, tuple(ranges),
                                float(f["min_range"]), float(f["max_range"]))
        raw = bytes(int(f[f"b{k}@{i}"]) for i in range(-(-int(f["n_bytes"]) // 5)) for k in range(5))
        text = raw[:int(f["n_bytes"])].decode("utf-8", "replace")
        return StatusText(stamp, Severity(int(f["severity"])), text)


__all__ = ["DBC_PATH", "load_dbc", "frame_period_us", "e2e_data_id", "Frame", "EncodeRefused",
           "Encoder", "Decoder", "Decoded", "CounterCheck", "AgxControlGate"]
