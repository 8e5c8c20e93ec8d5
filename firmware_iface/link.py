"""One small link contract, several backends chosen by a link string.

After python-can's ``BusABC``: the base class owns ``recv``'s timeout loop, the health
counters and the outgoing clamp; a backend implements two small methods,
``_send_internal(msg)`` and ``_recv_internal(timeout_s)``.  Backends are found by
:func:`open_link` in a name → (module, class) table and imported lazily, so a missing
optional driver (pymavlink, python-can) never breaks ``import firmware_iface``.

Link strings::

    udp:127.0.0.1:14550  udpin:HOST:PORT  udpout:HOST:PORT  tcp:HOST:PORT  tcpin:HOST:PORT
    /dev/ttyUSB0,57600  (serial, as pymavlink's mavlink_connection takes them)  → MAVLink
    can:virtual:NAME  can:socketcan:vcan0  can:remote:HOST:PORT  can:udp:HOST:PORT  → CAN
"""

from __future__ import annotations

import collections
import importlib
import logging
import math
import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from enum import Enum

from .messages import COMPANION_SENDS, VEHICLE_SENDS, Message, VelocitySetpoint

log = logging.getLogger(__name__)


#: A vehicle restart shows as its clock going back: messages stamped more than
#: RESTART_BEHIND_US behind the newest stamp seen, RESTART_CONFIRM of them in a row with
#: increasing stamps, the first within RESTART_BOOT_WINDOW_US of boot or more than
#: RESTART_MIN_JUMP_US behind (one datagram delayed on the way is not a restart; a sim running
#: faster than real time makes 50 ms of delay seconds of vehicle time).  After a silence (no
#: message that is not behind for the link's peer timeout, wall time) a run of stamps behind
#: by any amount confirms it: a vehicle that went quiet and comes back with its clock behind
#: has rebooted, and its first stamps may be well past the boot window and close to the old
#: clock (a slow boot; a sim paced faster than real time until the planner is back in
#: lockstep with it).  All us.
RESTART_BEHIND_US = 1_000_000
RESTART_CONFIRM = 3
RESTART_BOOT_WINDOW_US = 3_000_000
RESTART_MIN_JUMP_US = 5_000_000


def behind_for_restart(stamp_us: int, newest_us: int, after_silence: bool) -> bool:
    """Whether a message stamped ``stamp_us`` joins a run of stamps that may confirm a
    restart (:func:`clock_went_back`): more than RESTART_BEHIND_US behind the newest stamp,
    or, after a silence, behind it by any amount."""
    return stamp_us + RESTART_BEHIND_US < newest_us or (after_silence and stamp_us < newest_us)


def clock_went_back(behind_stamps_us: "list[int]", newest_us: int, after_silence: bool = False) -> bool:
    """Whether a run of increasing stamps behind the newest stamp ``newest_us`` confirms a
    vehicle restart (see RESTART_CONFIRM).  The caller keeps the run: what breaks it differs
    between a link's message streams and poses, and so does what counts as behind (more than
    RESTART_BEHIND_US; after a silence, anything).  ``after_silence``: nothing newer than the
    run came for a peer timeout before it, so the boot-window / jump test is not needed."""
    return len(behind_stamps_us) >= RESTART_CONFIRM and (
        after_silence or behind_stamps_us[0] < RESTART_BOOT_WINDOW_US
        or newest_us - behind_stamps_us[0] > RESTART_MIN_JUMP_US)


class RestartDetector:
    """The one detector of a vehicle restart from its stamps, for the links and the planner:
    a run of increasing stamps behind the newest one (:func:`behind_for_restart`) that
    :func:`clock_went_back` confirms.  The caller says which stamps are behind and what
    breaks a run (a stamp that is not behind); the detector keeps the run.

    ``repeats_break``: a stamp equal to the run's last one starts the run again (poses: a
    repeat is a replayed datagram) instead of counting once (a link's messages of one
    instant, ATTITUDE and LOCAL_POSITION_NED).  ``span_after_silence_s``: after a silence
    the run must also have kept coming this long (wall s) — a stalled link, or a stalled
    planner, hands over its backlog at once."""

    def __init__(self, repeats_break: bool = False, span_after_silence_s: float = 0.0):
        self.repeats_break = repeats_break
        self.span_after_silence_s = float(span_after_silence_s)
        self.run: list[int] = []
        self._since_s = 0.0

    def clear(self) -> None:
        self.run.clear()

    @staticmethod
    def behind(stamp_us: int, newest_us: int, after_silence: bool) -> bool:
        return behind_for_restart(stamp_us, newest_us, after_silence)

    def offer(self, stamp_us: int, newest_us: int, after_silence: bool, now_s: float) -> bool:
        """A stamp that is behind the newest: True when the run now confirms a restart (the
        run is then cleared)."""
        run = self.run
        if run and (stamp_us <= run[-1] if self.repeats_break else stamp_us < run[-1]):
            run.clear()
        if not run:
            self._since_s = now_s
        if not run or stamp_us > run[-1]:
            run.append(stamp_us)
        restarted = clock_went_back(run, newest_us, after_silence) and (
            not after_silence or now_s - self._since_s >= self.span_after_silence_s)
        if restarted:
            run.clear()
        return restarted


class Role(str, Enum):
    """Which end of the link this process is."""

    COMPANION = "companion"  # the onboard planner
    VEHICLE = "vehicle"      # the autopilot / rover base (the sim plays it)


class LinkError(RuntimeError):
    """The link cannot be opened or used (bad link string, missing driver, closed)."""


@dataclass(frozen=True)
class VehicleLimits:
    """Outgoing setpoints are clamped to these before encoding."""

    max_speed_m_s: float = 1.0
    max_reverse_speed_m_s: float = 0.0
    max_yaw_rate_rad_s: float = 1.5

    def clamp(self, sp: VelocitySetpoint) -> VelocitySetpoint:
        speed = min(max(sp.speed_m_s, -self.max_reverse_speed_m_s), self.max_speed_m_s)
        yaw = min(max(sp.yaw_rate_rad_s, -self.max_yaw_rate_rad_s), self.max_yaw_rate_rad_s)
        if speed == sp.speed_m_s and yaw == sp.yaw_rate_rad_s:
            return sp
        return replace(sp, speed_m_s=speed, yaw_rate_rad_s=yaw)


@dataclass(frozen=True)
class LinkHealth:
    """A snapshot of link health, readable at any time from any thread.

    Times are the local monotonic clock (a lost link is a wall-time event, unlike the
    vehicle-clock stamps inside messages)."""

    url: str
    role: Role
    open: bool
    peer_alive: bool
    since_heard_s: float            # inf when never heard
    rx_total: int
    tx_total: int
    rx_by_type: dict
    tx_by_type: dict
    rx_rate_hz: dict                # per message type over the last ``rate_window_s``
    bad_frames: int                 # undecodable / invalid values / unknown ids
    rejected: int                   # signing failures, stale or repeated counters, CRC
    dropped: int                    # gaps in sequence numbers seen on the wire
    tx_clamped: int                 # outgoing setpoints clamped to the vehicle limits
    tx_refused: int                 # outgoing messages refused (invalid for this role / wire)
    last_error: str = ""
    tx_unsent: int = 0              # accepted by send() but not deliverable (no peer connected yet)


class Link(ABC):
    """Base class of every backend.  Thread-safe for one sender and one receiver."""

    #: How many seconds without a valid frame from the peer make it "lost".
    DEFAULT_PEER_TIMEOUT_S = 2.0
    RATE_WINDOW_S = 2.0

    def __init__(self, url: str, role: Role, limits: VehicleLimits | None = None,
                 peer_timeout_s: float = DEFAULT_PEER_TIMEOUT_S):
        self.url = url
        self.role = Role(role)
        self.limits = limits
        self.peer_timeout_s = float(peer_timeout_s)
        self._sends = COMPANION_SENDS if self.role is Role.COMPANION else VEHICLE_SENDS
        self._receives = VEHICLE_SENDS if self.role is Role.COMPANION else COMPANION_SENDS
        self._lock = threading.Lock()
        self._open = True
        self._last_heard = -math.inf
        self._rx_total = self._tx_total = 0
        self._rx_by_type: collections.Counter = collections.Counter()
        self._tx_by_type: collections.Counter = collections.Counter()
        self._rx_times: dict[str, collections.deque] = {}
        self._bad = self._rejected = self._dropped = self._clamped = self._refused = 0
        self._unsent = 0
        self._last_error = ""

    # ------------------------------------------------------------------ public API
    def send(self, msg: Message) -> bool:
        """Encode and send one message; returns False (and counts it) when the message
        is not one this role sends.  Setpoints are clamped to ``limits`` first."""
        if not self._open:
            raise LinkError(f"{self.url}: link is closed")
        if not isinstance(msg, self._sends):
            with self._lock:
                self._refused += 1
                self._last_error = f"{type(msg).__name__} is not sent by the {self.role.value} side"
            log.warning("%s: refused to send %s", self.url, self._last_error)
            return False
        if isinstance(msg, VelocitySetpoint) and self.limits is not None:
            clamped = self.limits.clamp(msg)
            if clamped is not msg:
                with self._lock:
                    self._clamped += 1
                msg = clamped
        if self._send_internal(msg) is False:  # backend could not put it on the wire
            with self._lock:
                self._refused += 1
            return False
        with self._lock:
            self._tx_total += 1
            self._tx_by_type[type(msg).__name__] += 1
        return True

    def recv(self, timeout_s: float | None = 0.0) -> Message | None:
        """Next decoded message, or None when none arrived within ``timeout_s``
        (None = block until one arrives).  Invalid frames are counted and skipped."""
        if not self._open:
            raise LinkError(f"{self.url}: link is closed")
        deadline = None if timeout_s is None else time.monotonic() + max(0.0, timeout_s)
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            msg = self._recv_internal(remaining)
            if msg is not None:
                if isinstance(msg, self._receives):
                    self._note_rx(msg)
                    return msg
                self._count_bad(f"unexpected {type(msg).__name__} for the {self.role.value} side")
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def health(self) -> LinkHealth:
        now = time.monotonic()
        with self._lock:
            since = now - self._last_heard
            rates = {}
            for name, times in self._rx_times.items():
                while times and now - times[0] > self.RATE_WINDOW_S:
                    times.popleft()
                rates[name] = len(times) / self.RATE_WINDOW_S
            return LinkHealth(
                url=self.url, role=self.role, open=self._open,
                peer_alive=self._open and since <= self.peer_timeout_s,
                since_heard_s=since, rx_total=self._rx_total, tx_total=self._tx_total,
                rx_by_type=dict(self._rx_by_type), tx_by_type=dict(self._tx_by_type),
                rx_rate_hz=rates, bad_frames=self._bad, rejected=self._rejected,
                dropped=self._dropped, tx_clamped=self._clamped, tx_refused=self._refused,
                last_error=self._last_error, tx_unsent=self._unsent)

    def close(self) -> None:
        if self._open:
            self._open = False
            self._close_internal()

    def __enter__(self) -> "Link":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ for backends
    @abstractmethod
    def _send_internal(self, msg: Message) -> bool | None:
        """Encode and write ``msg`` (already validated and clamped).  Return False when it
        cannot be sent (e.g. does not fit the wire); the base counts it as refused."""

    @abstractmethod
    def _recv_internal(self, timeout_s: float | None) -> Message | None:
        """Return one decoded message, or None after at most ``timeout_s``.  May return
        None early (e.g. after consuming a frame that decoded to nothing)."""

    def _close_internal(self) -> None:
        """Release the transport."""

    def _heard(self) -> None:
        """A valid frame from the peer arrived (any type, also ones not surfaced)."""
        with self._lock:
            self._last_heard = time.monotonic()

    def _note_rx(self, msg: Message) -> None:
        name = type(msg).__name__
        now = time.monotonic()
        with self._lock:
            self._last_heard = now
            self._rx_total += 1
            self._rx_by_type[name] += 1
            self._rx_times.setdefault(name, collections.deque(maxlen=4096)).append(now)

    def _count_bad(self, reason: str) -> None:
        with self._lock:
            self._bad += 1
            self._last_error = reason
        log.debug("%s: bad frame: %s", self.url, reason)

    def _count_rejected(self, reason: str) -> None:
        with self._lock:
            self._rejected += 1
            self._last_error = reason
        log.debug("%s: rejected frame: %s", self.url, reason)

    def _count_unsent(self, reason: str) -> None:
        """A frame could not be written (e.g. ``udpin`` before it heard a peer); never raises."""
        with self._lock:
            self._unsent += 1
            self._last_error = reason
        log.debug("%s: not sent: %s", self.url, reason)

    def _count_dropped(self, n: int) -> None:
        if n > 0:
            with self._lock:
                self._dropped += n


#: Backend name → (module, class), imported on first use.  The MAVLink backend is the
#: companion's end only: the vehicle end of MAVLink is an autopilot (the sim emulates ArduPilot
#: in sim.autopilot); the CAN backend has both ends.
BACKENDS: dict[str, tuple[str, str]] = {
    "mavlink": ("firmware_iface.mavlink.companion", "MavlinkCompanion"),
    "can": ("firmware_iface.can_link", "CanLink"),
}


def backend_for(url: str) -> str:
    """Which backend a link string selects (``can:…`` → can, everything else → mavlink)."""
    if not isinstance(url, str) or not url.strip():
        raise LinkError(f"empty link string {url!r}")
    return "can" if url.startswith("can:") else "mavlink"


def open_link(url: str, role: "Role | str", **options) -> Link:
    """Open a link by string; ``options`` go to the backend (limits, peer_timeout_s, …)."""
    name = backend_for(url)
    module_name, class_name = BACKENDS[name]
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise LinkError(f"{url}: the {name} backend needs a driver that is not installed ({exc.name}); "
                        f"install the 'link' extra") from None
    cls = getattr(module, class_name)
    return cls(url, Role(role), **options)
