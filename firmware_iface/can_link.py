"""CAN backend of the link contract (python-can transport, cantools codec).

Link strings::

    can:virtual:NAME           python-can virtual bus, in-process (tests, one process)
    can:socketcan:vcan0        Linux SocketCAN (real CAN or vcan)
    can:remote:HOST:PORT       python-can-remote client of a :mod:`firmware_iface.can_hub`
                               (loopback only: HOST in 127.0.0.0/8, ::1 or localhost)
    can:udp:HOST:PORT          a two-node bus over loopback UDP (:mod:`firmware_iface.can_udp`):
                               the companion binds PORT, the vehicle PORT + 1; no hub process

An optional ``?schedule=off`` suffix turns the vehicle-side feedback scheduler off (see below).
The buses are always opened with ``ignore_config=True`` (no ``~/.canrc`` leaks in) and frames
are sent with 11-bit ids.

Frames, ids, resolutions, E2E protection and how planner concepts map onto the AgileX UGV
protocol v2 are documented in :mod:`firmware_iface.can_codec` and ``iaco_can.dbc``.

Vehicle role (the sim plays an AgileX base): periodic feedback (VehicleState -> 0x211 every
200 ms, Velocity -> 0x221 and Pose -> 0x501 every 20 ms, ObstacleScan -> 0x502 every 100 ms,
the DBC cycle times) is transmitted at most once per period of the **vehicle clock** -- the
largest ``stamp_us`` the sim has sent -- so a sim running faster than real time yields the same
frame pattern.  Transmit slots are one period apart; a frame may go up to a quarter period before
its slot (stamp jitter) without moving the grid.  A message before its slot is held (the newest
wins) and sent by the first ``send`` at which its slot is due; a VehicleState whose content
changed goes out at once.
A Velocity newer than the last pose sent waits for the Pose of its instant (0x221 carries body
speeds; the map-frame conversion needs that pose's yaw), or at most one 0x221 period.
``gate_motion=True`` makes the vehicle side drop 0x111 until 0x421 has enabled CAN mode, as a
real base does (default off: the sim decides what to do with setpoints).

Health: bad = unknown ids, wrong DLC, undecodable or out-of-range values; rejected = bad CRC,
repeated or stale counters; dropped = counter gaps plus incomplete multi-frame records.
"""

from __future__ import annotations

import logging
import math
import socket
import time

import can

from .can_codec import (COMPANION_IDS, VEHICLE_IDS, ID_MOTION_STATE, ID_POSE, ID_SCAN, ID_SYSTEM_STATE, Decoder, Encoder,
                        EncodeRefused, frame_period_us)
from .can_hub import check_loopback
from .can_udp import UdpPairBus, pair_ports
from .link import Link, LinkError, Role, VehicleLimits
from .messages import Message, ObstacleScan, Pose, Velocity, VehicleState

log = logging.getLogger(__name__)

_SCHEDULED = {VehicleState: ID_SYSTEM_STATE, Velocity: ID_MOTION_STATE, Pose: ID_POSE, ObstacleScan: ID_SCAN}


def parse_can_url(url: str) -> tuple[str, dict, dict]:
    """``can:KIND:REST[?opt=v]`` -> (interface, can.Bus kwargs, link options)."""
    body, _, query = url.partition("?")
    opts = {}
    for kv in filter(None, query.split("&")):
        k, _, v = kv.partition("=")
        opts[k] = v
    parts = body.split(":", 2)
    if len(parts) != 3 or parts[0] != "can" or not parts[2]:
        raise LinkError(f"bad CAN link string {url!r}: want can:virtual:NAME, can:socketcan:IFACE, "
                        f"can:remote:HOST:PORT or can:udp:HOST:PORT")
    kind, rest = parts[1], parts[2]
    if kind == "virtual":
        return "virtual", {"channel": rest, "receive_own_messages": False}, opts
    if kind == "socketcan":
        return "socketcan", {"channel": rest}, opts
    if kind == "remote":
        host, port_n = _loopback_host_port(url, rest)
        netloc = f"[{host}]" if ":" in host else host
        return "remote", {"channel": f"ws://{netloc}:{port_n}/"}, opts
    if kind == "udp":
        host, port_n = _loopback_host_port(url, rest, pair=True)
        return "udp", {"channel": f"{host}:{port_n}"}, opts
    raise LinkError(f"{url}: unknown CAN interface {kind!r} (virtual, socketcan, remote, udp)")


def _loopback_host_port(url: str, rest: str, pair: bool = False) -> tuple[str, int]:
    """``HOST:PORT`` of a cross-process CAN link string, HOST on loopback (``pair``: PORT and
    PORT + 1 must both be ports); LinkError naming the link otherwise."""
    host, _, port = rest.rpartition(":")
    try:
        host = check_loopback(host)
        port_n = int(port)
        if pair:
            pair_ports(port_n, "companion")
    except ValueError as exc:
        raise LinkError(f"{url}: {exc}") from None
    return host, port_n


class CanLink(Link):
    """Both roles of the CAN link.  See the module docstring for URLs and semantics."""

    def __init__(self, url: str, role: Role, limits: VehicleLimits | None = None,
                 peer_timeout_s: float = Link.DEFAULT_PEER_TIMEOUT_S, *,
                 gate_motion: bool = False, feedback_schedule: bool | None = None,
                 bus: can.BusABC | None = None):
        super().__init__(url, role, limits, peer_timeout_s)
        interface, kwargs, opts = parse_can_url(url)
        if feedback_schedule is None:
            feedback_schedule = opts.get("schedule", "on").lower() not in ("off", "0", "false", "no")
        side = self.role.value
        self._enc = Encoder(side)
        self._dec = Decoder(side, gate_motion=gate_motion, resync_s=max(self.peer_timeout_s, 0.5))
        self._schedule = feedback_schedule and self.role is Role.VEHICLE
        self._periods = {t: frame_period_us(fid) for t, fid in _SCHEDULED.items()}
        self._next_slot_us: dict[type, int] = {}
        self._last_state: VehicleState | None = None
        self._pending: dict[type, Message] = {}
        self._clock_us = 0
        self._last_pose_stamp = -1                  # stamp of the last Pose put on the wire
        self._held_velocity: Velocity | None = None
        self._transport_error = ""
        try:
            if bus is not None:
                self._bus = bus
            elif interface == "udp":
                self._bus = UdpPairBus(kwargs["channel"], self.role.value)
            else:
                self._bus = can.Bus(interface=interface, ignore_config=True, **kwargs)
        except Exception as exc:  # noqa: BLE001 - any driver failure is a LinkError
            self._open = False
            raise LinkError(f"{url}: cannot open CAN bus: {type(exc).__name__}: {exc}") from None
        if interface == "remote":   # the client does not disable Nagle; the hub does
            try:
                self._bus.socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except (AttributeError, OSError):
                pass

    # ---------------------------------------------------------------- extra health
    @property
    def partial_records_dropped(self) -> int:
        """Multi-frame records (pose, scan, text) discarded because a part was missing."""
        return self._dec.partial_records_dropped

    @property
    def vehicle_clock_us(self) -> int:
        """Vehicle side: the largest stamp the sim sent; companion side: the largest received."""
        return self._clock_us if self.role is Role.VEHICLE else self._dec.vehicle_clock_us

    def write_raw(self, data: bytes) -> None:
        """Test hook: put ``data`` on the bus as malformed frames the peer must count as bad
        (7-byte chunks on the ids the peer listens to -- wrong DLC -- and on unused id 0x7FF)."""
        ids = sorted(COMPANION_IDS if self.role is Role.COMPANION else VEHICLE_IDS) + [0x7FF]
        for i in range(0, len(data), 7):
            fid = ids[(i // 7) % len(ids)]
            chunk = bytes(data[i:i + 7])
            self._bus.send(can.Message(arbitration_id=fid, data=chunk, dlc=len(chunk), is_extended_id=False))

    # ---------------------------------------------------------------- send
    def _send_internal(self, msg: Message) -> bool:
        stamp = getattr(msg, "stamp_us", 0) or 0
        if self.role is Role.VEHICLE:
            self._clock_us = max(self._clock_us, stamp)
            self._dec.vehicle_clock_us = self._clock_us
        if isinstance(msg, Velocity) and self.role is Role.VEHICLE and msg.stamp_us > self._last_pose_stamp:
            self._held_velocity, ok = msg, True      # wait for the pose of that instant (its yaw)
        else:
            ok = self._send_now(msg, stamp)
        held = self._held_velocity
        if held is not None and (self._last_pose_stamp >= held.stamp_us or
                                 self._clock_us >= held.stamp_us + self._periods[Velocity]):
            self._held_velocity = None
            self._send_now(held, held.stamp_us)
        if self._schedule and self._pending:
            self._flush_due()
        return ok

    def _send_now(self, msg: Message, stamp: int) -> bool:
        if self._schedule and type(msg) in _SCHEDULED:
            return self._schedule_send(msg, stamp or self._clock_us)
        return self._transmit(msg)

    def _due(self, kind: type, now_us: int) -> bool:
        """Slots one period apart; a frame may go up to a quarter period early (stamp jitter),
        the next slot still follows the previous one, so the average rate never exceeds it."""
        slot = self._next_slot_us.get(kind)
        return slot is None or now_us >= slot - self._periods[kind] // 4 or \
            now_us < slot - 2 * self._periods[kind]          # clock went backwards: resync

    def _schedule_send(self, msg: Message, now_us: int) -> bool:
        kind = type(msg)
        changed = kind is VehicleState and self._last_state is not None and \
            (msg.mode, msg.armed, msg.failsafe) != (self._last_state.mode, self._last_state.armed,
                                                    self._last_state.failsafe)
        if changed or self._due(kind, now_us):
            self._pending.pop(kind, None)
            return self._transmit(msg, now_us)
        self._pending[kind] = msg       # newest wins; sent once its period elapses
        return True

    def _flush_due(self) -> None:
        for kind, msg in list(self._pending.items()):
            if self._due(kind, self._clock_us):
                del self._pending[kind]
                self._transmit(msg, self._clock_us)

    def _transmit(self, msg: Message, now_us: int | None = None) -> bool:
        try:
            frames = self._enc.encode(msg)
        except EncodeRefused as exc:
            self._note_error(f"cannot encode: {exc}")
            log.warning("%s: %s", self.url, exc)
            return False
        try:
            for f in frames:
                self._bus.send(can.Message(arbitration_id=f.arbitration_id, data=f.data, dlc=len(f.data),
                                           is_extended_id=False))
        except Exception as exc:  # noqa: BLE001 - a dead peer/hub must not crash the caller
            self._note_error(f"transport send failed: {type(exc).__name__}: {exc}")
            log.warning("%s: %s", self.url, self._last_error)
            return False
        if isinstance(msg, Pose):
            self._last_pose_stamp = max(self._last_pose_stamp, msg.stamp_us)
        if now_us is not None:
            kind, period = type(msg), self._periods.get(type(msg), 0)
            slot = self._next_slot_us.get(kind)
            # stay on the slot grid unless we fell more than a period behind it
            self._next_slot_us[kind] = now_us + period if slot is None or abs(now_us - slot) > period \
                else slot + period
            if isinstance(msg, VehicleState):
                self._last_state = msg
        return True

    def _note_error(self, reason: str) -> None:
        with self._lock:
            self._last_error = reason

    # ---------------------------------------------------------------- receive
    #: frames read at most per recv: a frame that completes no message (one part of a pose,
    #: a bad frame) is followed by the next one already queued, so that ``recv(0.0)`` returns
    #: a message that is waiting instead of None (a planner draining its queue stopped at
    #: the first part frame)
    MAX_FRAMES_PER_RECV = 64

    def _recv_internal(self, timeout_s: float | None) -> Message | None:
        wait = timeout_s
        for _ in range(self.MAX_FRAMES_PER_RECV):
            msg, got_frame = self._recv_frame(wait)
            if msg is not None or not got_frame:
                return msg
            wait = 0.0
        return None

    def _recv_frame(self, timeout_s: float | None) -> tuple[Message | None, bool]:
        """One frame from the bus: (its message if it completed one, whether a frame came)."""
        t0 = time.monotonic()
        try:
            frame = self._bus.recv(timeout_s)
        except Exception as exc:  # noqa: BLE001 - hub gone, socket closed, RemoteError ...
            self._note_error(f"transport recv failed: {type(exc).__name__}: {exc}")
            # report silence, never spin: wait out the caller's timeout
            wait = 0.05 if timeout_s is None else max(0.0, timeout_s - (time.monotonic() - t0))
            time.sleep(min(wait, 0.25))
            return None, False
        if frame is None:
            return None, False
        data = bytes(frame.data or b"")
        if frame.dlc != len(data):
            self._count_bad(f"0x{frame.arbitration_id:x}: dlc {frame.dlc} but {len(data)} data bytes")
            return None, True
        d = self._dec.decode(frame.arbitration_id, data, time.monotonic(), is_extended=frame.is_extended_id,
                             is_remote=frame.is_remote_frame, is_error=frame.is_error_frame)
        if d.dropped:
            self._count_dropped(d.dropped)
        if d.outcome == "bad":
            self._count_bad(d.reason)
            return None, True
        if d.outcome == "rejected":
            self._count_rejected(d.reason)
            return None, True
        self._heard()
        return d.msg, True

    def _close_internal(self) -> None:
        try:
            self._bus.shutdown()
        except Exception as exc:  # noqa: BLE001 - e.g. the hub is already gone
            log.debug("%s: shutdown: %s", self.url, exc)
            sock = getattr(self._bus, "socket", None)
            if sock is not None:
                try:
                    sock.close()
                except OSError:
                    pass
            self._bus._is_shutdown = True   # noqa: SLF001 - else BusABC.__del__ retries and raises


__all__ = ["CanLink", "parse_can_url"]
