"""The link's telemetry rates, and the timeouts that follow from them (pure core: stdlib).

The companion asks the vehicle for its streams at chosen rates; stock ArduPilot may grant
less, refuse, or not answer (then its SRn_ default rates apply: 1 Hz).  A stream granted
at f Hz goes stale after ``RATE_TIMEOUT_PERIODS / f`` s, never sooner than the configured
timeout.  :class:`LinkRates` keeps what was asked and granted per stream and derives, from
the slower of the pose streams (``LOCAL_POSITION_NED``, ``ATTITUDE``), the pose timeout,
how far apart two poses a scan is placed between may be, and how long a vehicle at the
goal may stay silent before it is taken to have gone; from ``DISTANCE_SENSOR`` (when the
autopilot's sectors are the scans), the scan timeout.  No clock: the runtime feeds it the
answers and reads the timeouts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .sync import SCAN_POSE_MAX_GAP_US

#: A stream granted at f Hz goes stale after RATE_TIMEOUT_PERIODS / f s (never below the
#: configured timeout); a stream granted nothing comes at the vehicle's default rate,
#: VEHICLE_DEFAULT_RATE_HZ (ArduPilot's SRn_ rates: 1 Hz).
RATE_TIMEOUT_PERIODS = 3.0
VEHICLE_DEFAULT_RATE_HZ = 1.0
#: Scans are placed between poses at most RATE_TIMEOUT_PERIODS granted periods apart (never
#: closer than SCAN_POSE_MAX_GAP_US), and never between poses further apart than this (us).
SCAN_POSE_MAX_INTERP_US = 150_000
#: At the goal, a vehicle silent for this many granted pose periods (never less than
#: REACHED_QUIET_S) went away: 0.1 s at 50 Hz, 0.125 s at the 40 Hz stock Rover grants.
REACHED_QUIET_PERIODS = 5.0
REACHED_QUIET_S = 0.1
#: The streams that carry the pose.
POSE_STREAMS = ("LOCAL_POSITION_NED", "ATTITUDE")
NO_ANSWER = "no answer"


@dataclass
class LinkRates:
    """Per stream ``{"asked_hz", "granted_hz", "result"}`` (``streams``) and the timeouts
    derived from them: ``pose_timeout_s`` (wall s), ``scan_pose_max_gap_us``,
    ``reached_quiet_s`` (wall s) and ``scan_timeout_s`` (vehicle s; followed only when
    ``scans_from_distance_sensor``).  The ``*_floor_s`` are the configured timeouts."""

    pose_timeout_floor_s: float
    scan_timeout_floor_s: float
    scans_from_distance_sensor: bool = False
    streams: dict[str, dict] = field(default_factory=dict, init=False)
    pose_timeout_s: float = field(init=False)
    scan_pose_max_gap_us: int = field(default=SCAN_POSE_MAX_GAP_US, init=False)
    reached_quiet_s: float = field(default=REACHED_QUIET_S, init=False)
    scan_timeout_s: float = field(init=False)

    def __post_init__(self) -> None:
        # nothing granted yet: the configured timeouts
        self.pose_timeout_s = self.pose_timeout_floor_s
        self.scan_timeout_s = self.scan_timeout_floor_s

    def answer(self, message: str, requested_hz: float, granted_hz: float, result: str) -> str | None:
        """The vehicle's answer to a rate request (``result`` :data:`NO_ANSWER`: none yet,
        the link asks again; what was derived stays).  Returns what the answer changed, as
        text ("" for nothing), or None for no answer."""
        if result == NO_ANSWER:
            self.streams.setdefault(message, {"asked_hz": requested_hz, "granted_hz": 0.0, "result": result})
            return None
        self.streams[message] = {"asked_hz": requested_hz, "granted_hz": granted_hz, "result": result}
        if message in POSE_STREAMS:
            slowest = min((t["granted_hz"] or VEHICLE_DEFAULT_RATE_HZ) for n, t in self.streams.items()
                          if n in POSE_STREAMS and t["result"] != NO_ANSWER)
            self.pose_timeout_s = max(self.pose_timeout_floor_s, RATE_TIMEOUT_PERIODS / slowest)
            # one lost pose must not lose the scans placed by it: three periods apart, at most SCAN_POSE_MAX_INTERP_US
            self.scan_pose_max_gap_us = int(min(SCAN_POSE_MAX_INTERP_US,
                                                max(SCAN_POSE_MAX_GAP_US, RATE_TIMEOUT_PERIODS * 1e6 / slowest)))
            self.reached_quiet_s = max(REACHED_QUIET_S, REACHED_QUIET_PERIODS / slowest)
            return (f"; pose timeout {self.pose_timeout_s:.2f} s, scans placed between poses <= "
                    f"{self.scan_pose_max_gap_us / 1e3:.0f} ms apart")
        if message == "DISTANCE_SENSOR" and self.scans_from_distance_sensor:
            hz = granted_hz if granted_hz > 0 else VEHICLE_DEFAULT_RATE_HZ
            self.scan_timeout_s = max(self.scan_timeout_floor_s, RATE_TIMEOUT_PERIODS / hz)
            return f"; scan timeout {self.scan_timeout_s:.2f} s"
        return ""
