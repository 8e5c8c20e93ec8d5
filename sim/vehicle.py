"""Vehicle behaviour: the autopilot / rover-base side of the link (pure; typed messages).

Profiles
--------
* ``ardupilot`` (MAVLink links): starts in HOLD, disarmed.  Modes MANUAL, HOLD, GUIDED
  (Rover custom modes 0, 4, 15; the backend maps numbers).  ARM / DISARM and SET_MODE are
  answered with a :class:`CommandAck` (AUTO is refused: the sim runs no missions; STANDBY
  is not an ArduPilot mode).  Velocity setpoints act only when armed and in GUIDED;
  otherwise they are dropped with a (rate-limited) STATUSTEXT, as ArduPilot does.
  In MANUAL there is no RC, so the rover stands still.
* ``agilex`` (CAN links): starts in STANDBY (remote-control mode) and reports disarmed;
  SET_MODE GUIDED (the CAN backend's translation of frame 0x421 "enable CAN command
  mode") enables it and it reports ``armed = True``; SET_MODE STANDBY disables it.  ARM /
  DISARM are acknowledged as no-ops (the base has no arming).

ArduPilot Rover as it is (each behaviour from its source):

* GUIDED setpoint timeout fixed at **3 s** (``Rover/mode_guided.cpp``: "stop vehicle if
  target not updated within 3 seconds", STATUSTEXT "target not received last 3secs,
  stopping"; no parameter), whatever the scenario's ``setpoint_timeout_s`` says (that one
  is the AgileX base's, 500 ms by default).
* OBSTACLE_DISTANCE from a companion is proximity input (``AP_Proximity_MAV.cpp``):
  counted in :attr:`VehicleCounters.obstacle_distance_received`, not acted on (the sim's
  rover has no avoidance of its own).
* Telemetry rates, missions (global frames only), GPS global origin / home and the
  DISTANCE_SENSOR proximity sectors are the wire-side ArduPilot emulator's
  (:mod:`sim.autopilot.ardupilot`).

Valid setpoint: vehicle active (armed + GUIDED) and values finite.  The ``agilex`` profile
also checks its ``stamp_us``: either 0 (an unstamped link) or within [now - setpoint_timeout_s
(the scenario's), now + 1 s] of the vehicle clock (older = stale, computed from a pose too old
to act on; newer = a clock from another boot).  The ``ardupilot`` profile does not: stock Rover
never reads ``time_boot_ms`` of SET_POSITION_TARGET_LOCAL_NED
(``GCS_MAVLINK_Rover::handle_set_position_target_local_ned``, ``Rover/GCS_MAVLink_Rover.cpp``),
so a stale setpoint acts until the 3 s GUIDED timeout; keeping setpoints fresh is the
companion's job (its safety gate holds on a stale pose).

Failsafe: active, a setpoint was accepted since activation, and none valid for the
profile's timeout (3 s or the scenario's) of sim time -> command (0, 0) (the rover model
decelerates at its accel limit), record an event, STATUSTEXT WARNING.  Only a fresh valid
setpoint ends it (STATUSTEXT INFO).

All times are sim-clock seconds passed in by the caller; replies accumulate in
:attr:`VehicleModel.outbox` for the caller to send.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_iface.messages import (CommandAck, CommandKind, ObstacleScan, Severity, StatusText, VehicleCommand,
                                     VehicleMode, VehicleState, VelocitySetpoint)

FUTURE_TOLERANCE_S = 1.0
REJECT_TEXT_INTERVAL_S = 2.0
ARDUPILOT_MODES = (VehicleMode.MANUAL, VehicleMode.HOLD, VehicleMode.GUIDED)
#: Rover/mode_guided.cpp: a GUIDED velocity / turn-rate target older than 3000 ms stops the rover.
ARDUPILOT_GUIDED_TIMEOUT_S = 3.0


@dataclass
class FailsafeEvent:
    """One failsafe episode (sim-time seconds; ``end_s`` None while active)."""

    start_s: float
    reason: str
    speed_at_start_m_s: float
    end_s: float | None = None

    def as_dict(self) -> dict:
        return {"start_s": round(self.start_s, 6), "end_s": None if self.end_s is None else round(self.end_s, 6),
                "reason": self.reason, "speed_at_start_m_s": round(self.speed_at_start_m_s, 4)}


@dataclass
class VehicleCounters:
    setpoints_received: int = 0
    setpoints_accepted: int = 0
    setpoints_rejected: int = 0
    commands: int = 0
    reject_reasons: dict = field(default_factory=dict)
    obstacle_distance_received: int = 0   # OBSTACLE_DISTANCE from the companion (ArduPilot proximity in)


class VehicleModel:
    """Modes, arming, setpoint validity and the setpoint-timeout failsafe."""

    def __init__(self, profile: str, setpoint_timeout_s: float = 0.5):
        if profile not in ("ardupilot", "agilex"):
            raise ValueError(f"unknown vehicle profile {profile!r}")
        self.profile = profile
        # ArduPilot's timeout is fixed in its source; the AgileX base's is the scenario's
        self.timeout_s = ARDUPILOT_GUIDED_TIMEOUT_S if profile == "ardupilot" else float(setpoint_timeout_s)
        self.stale_s = float(setpoint_timeout_s)   # agilex: a setpoint stamped older than this is stale
        self.mode = VehicleMode.HOLD if profile == "ardupilot" else VehicleMode.STANDBY
        self.armed = False
        self.failsafe = False
        self.failsafe_events: list[FailsafeEvent] = []
        self.counters = VehicleCounters()
        self.message_rates_hz: dict[str, float] = {}
        self.outbox: list = []
        self.first_setpoint_s: float | None = None
        self.state_changed = True  # send a VehicleState soon
        self._cmd = (0.0, 0.0)
        self._last_valid_s = -math.inf
        self._had_setpoint = False  # since the vehicle became active
        self._last_reject_text_s = -math.inf

    # ----------------------------------------------------------------- state
    @property
    def active(self) -> bool:
        return self.armed and self.mode is VehicleMode.GUIDED

    def vehicle_state(self, stamp_us: int) -> VehicleState:
        return VehicleState(mode=self.mode, armed=self.armed, stamp_us=stamp_us, failsafe=self.failsafe)

    def _text(self, t_s: float, severity: Severity, text: str) -> None:
        self.outbox.append(StatusText(stamp_us=int(round(t_s * 1e6)), severity=severity, text=text))

    def _set_active(self, mode: VehicleMode | None = None, armed: bool | None = None) -> None:
        was = self.active
        if mode is not None:
            self.mode = mode
        if armed is not None:
            self.armed = armed
        if self.active != was:
            self._had_setpoint = False
            self._cmd = (0.0, 0.0)
        self.state_changed = True

    # ----------------------------------------------------------------- inputs
    def handle(self, msg, t_s: float, speed_m_s: float = 0.0) -> None:
        """Process one message from the companion at sim time ``t_s``."""
        if isinstance(msg, VelocitySetpoint):
            self._setpoint(msg, t_s)
        elif isinstance(msg, VehicleCommand):
            self.counters.commands += 1
            self.outbox.append(self._command(msg, t_s))
        elif isinstance(msg, ObstacleScan):
            self.counters.obstacle_distance_received += 1
        # CompanionHeartbeat, GoalResponse, StatusText: nothing to do for the vehicle

    def _reject(self, reason: str, t_s: float) -> None:
        self.counters.setpoints_rejected += 1
        self.counters.reject_reasons[reason] = self.counters.reject_reasons.get(reason, 0) + 1
        if t_s - self._last_reject_text_s >= REJECT_TEXT_INTERVAL_S:
            self._last_reject_text_s = t_s
            self._text(t_s, Severity.WARNING, f"setpoint ignored: {reason}")

    def _setpoint(self, sp: VelocitySetpoint, t_s: float) -> None:
        self.counters.setpoints_received += 1
        if not self.active:
            why = "not armed" if not self.armed else f"mode {self.mode.value}, not GUIDED"
            return self._reject(why, t_s)
        if sp.stamp_us and self.profile == "agilex":
            age = t_s - sp.stamp_us * 1e-6
            if age > self.stale_s:
                return self._reject(f"stale stamp ({age:.2f} s old)", t_s)
            if age < -FUTURE_TOLERANCE_S:
                return self._reject(f"stamp {-age:.2f} s in the future", t_s)
        self.counters.setpoints_accepted += 1
        self._cmd = (float(sp.speed_m_s), float(sp.yaw_rate_rad_s))
        self._last_valid_s = t_s
        self._had_setpoint = True
        if self.first_setpoint_s is None:
            self.first_setpoint_s = t_s
        if self.failsafe:
            self.failsafe = False
            self.failsafe_events[-1].end_s = t_s
            self.state_changed = True
            self._text(t_s, Severity.INFO, "failsafe cleared: setpoints resumed")

    def _command(self, cmd: VehicleCommand, t_s: float) -> CommandAck:
        k = cmd.kind
        if k is CommandKind.SET_MESSAGE_RATE:
            if cmd.message:
                self.message_rates_hz[cmd.message] = cmd.rate_hz
            return CommandAck(k, True)
        if k is CommandKind.READ_MISSION:
            return CommandAck(k, False, "no mission stored in the sim vehicle")
        if self.profile == "agilex":
            if k in (CommandKind.ARM, CommandKind.DISARM):
                return CommandAck(k, True, "no arming on an AgileX base (no-op)")
            if k is CommandKind.SET_MODE:
                if cmd.mode is VehicleMode.GUIDED:
                    self._set_active(VehicleMode.GUIDED, True)
                    return CommandAck(k, True)
                if cmd.mode is VehicleMode.STANDBY:
                    self._set_active(VehicleMode.STANDBY, False)
                    return CommandAck(k, True)
                return CommandAck(k, False, f"AgileX base knows only STANDBY and GUIDED, not {cmd.mode.value}")
        else:
            if k is CommandKind.ARM:
                if self.armed:
                    return CommandAck(k, True, "already armed")
                self._set_active(armed=True)
                self._text(t_s, Severity.INFO, "Arming motors")
                return CommandAck(k, True)
            if k is CommandKind.DISARM:
                self._set_active(armed=False)
                self._text(t_s, Severity.INFO, "Disarming motors")
                return CommandAck(k, True)
            if k is CommandKind.SET_MODE:
                if cmd.mode in ARDUPILOT_MODES:
                    self._set_active(mode=cmd.mode)
                    return CommandAck(k, True)
                if cmd.mode is VehicleMode.AUTO:
                    return CommandAck(k, False, "AUTO needs a mission; the sim runs none")
                return CommandAck(k, False, f"mode {cmd.mode.value} is not an ArduPilot Rover mode")
        return CommandAck(k, False, f"unsupported command {k.value}")

    # ----------------------------------------------------------------- output
    def command(self, t_s: float, speed_m_s: float = 0.0) -> tuple[float, float]:
        """The (speed m/s, yaw rate rad/s) the rover should follow at sim time ``t_s``;
        triggers the failsafe when setpoints have stopped."""
        if not self.active:
            return (0.0, 0.0)
        if self._had_setpoint and not self.failsafe and t_s - self._last_valid_s > self.timeout_s:
            self.failsafe = True
            self.state_changed = True
            self.failsafe_events.append(FailsafeEvent(t_s, "setpoint_timeout", speed_m_s))
            self._text(t_s, Severity.WARNING,
                       "target not received last 3secs, stopping" if self.profile == "ardupilot"
                       else f"failsafe: no valid setpoint for {self.timeout_s:.2f} s, stopping")
        if self.failsafe or not self._had_setpoint:
            return (0.0, 0.0)
        return self._cmd
