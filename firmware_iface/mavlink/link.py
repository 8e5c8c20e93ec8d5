"""The MAVLink 2 link both ends share: codecs, the I/O thread, framing, STATUSTEXT.

:class:`MavlinkLink` is the common base of the two roles; it is not opened by itself.  The
companion role (what ``open_link("udp:…", "companion")`` returns) is
:class:`firmware_iface.mavlink.companion.MavlinkCompanion`; the vehicle role is an autopilot
(ArduPilot Rover), emulated for the sim outside this package.

What the base does for both: packs with our sysid/compid (and signature,
:mod:`.signing`) and writes through the link string's transport (:mod:`.transport`); runs
one I/O thread that reads, parses (resynchronising one byte after a false start), counts
sequence gaps, and hands each message to the role's handler ``_on_<MESSAGE_NAME>(m, src)``;
splits and reassembles long STATUSTEXTs; keeps the vehicle clock (``time_boot_ms``) seen so
far.  A role implements ``_send_internal``, its handlers, ``_is_peer`` and ``_tick_role``,
and calls :meth:`MavlinkLink._start_io` at the end of its ``__init__``.

MAVLink 2 is selected by importing the v2.0 dialect module directly
(``pymavlink.dialects.v20.ardupilotmega``) — no process-wide ``MAVLINK20`` variable and no
mavutil global dialect; the sockets are our own (mavutil is used only for serial ports).
"""

from __future__ import annotations

import logging
import os
import queue
import select
import socket
import struct
import threading
import time

from pymavlink.dialects.v20 import ardupilotmega as mav2

from ..link import Link, LinkError, Role, VehicleLimits
from ..messages import Message, Severity, StatusText
from .mapping import STATUSTEXT_CHUNK
from .signing import SafeMAVLink, enable_signing, load_signing_key
from .transport import open_transport

log = logging.getLogger(__name__)

#: Mission transfers (download by the companion, upload to the vehicle): a step unanswered
#: for PROTOCOL_RETRY_S (s) is asked again, up to PROTOCOL_TRIES times.
PROTOCOL_RETRY_S = 0.5
PROTOCOL_TRIES = 5
#: A partly received long STATUSTEXT is forgotten after this long without its next chunk (s).
STATUSTEXT_FORGET_S = 2.0


class MavlinkLink(Link):
    """MAVLink 2 link, the part both roles share (see the module docstring).

    Options common to both roles: ``limits`` (outgoing clamp), ``peer_timeout_s``,
    ``signing_key`` (bytes or a key file: 32 raw bytes or 64 hex chars), ``sysid``, ``compid``
    (the role's default), ``target_sysid``/``target_compid`` (1/1: the autopilot), and
    ``origin_lat_lon_deg``: the geodetic origin of the map (None = none).
    """

    def __init__(self, url: str, role: Role, limits: VehicleLimits | None = None,
                 peer_timeout_s: float = Link.DEFAULT_PEER_TIMEOUT_S,
                 signing_key: "bytes | str | os.PathLike | None" = None,
                 sysid: int = 1, compid: int = 1, target_sysid: int = 1, target_compid: int = 1,
                 origin_lat_lon_deg: tuple[float, float] | None = None):
        super().__init__(url, role, limits=limits, peer_timeout_s=peer_timeout_s)
        self.sysid, self.compid = int(sysid), int(compid)
        self.target_sysid, self.target_compid = int(target_sysid), int(target_compid)
        self.origin = tuple(origin_lat_lon_deg) if origin_lat_lon_deg is not None else None
        self._plane = None
        if self.origin is not None:
            from iaco_onboard.geo import LocalTangentPlane  # noqa: PLC0415 (pure; only with an origin)
            try:
                self._plane = LocalTangentPlane(float(self.origin[0]), float(self.origin[1]))
            except (ValueError, TypeError, IndexError) as exc:
                raise LinkError(f"origin_lat_lon_deg: {exc}") from None
        self._signing_key = load_signing_key(signing_key) if signing_key is not None else None
        self.signed = self._signing_key is not None

        # codecs: one for receiving (I/O thread only), one for sending (under _tx_lock)
        self._rx = SafeMAVLink(None, 0, 0)
        self._rx.robust_parsing = True
        self._tx = SafeMAVLink(None, self.sysid, self.compid)
        self._tx_lock = threading.Lock()
        self._q: queue.Queue = queue.Queue()
        self._last_seq: dict = {}
        self._partial_at = 0.0

        # shared protocol state (I/O thread + sender thread → _state_lock)
        self._state_lock = threading.RLock()
        self._vclock_us = 0                    # best known vehicle clock
        self._last_pose = None                 # the last Pose sent (vehicle) or received (companion)
        self._text_id = 0
        self._texts: dict = {}                 # (sys, comp, id) -> (next_seq, bytes, t)

    def _start_io(self, extra_senders: tuple = ()) -> None:
        """Sign (when a key was given), open the transport and start the I/O thread; the last
        step of a role's ``__init__`` (handlers may run from here on).  ``extra_senders``:
        packers of other components of ours (signed too)."""
        if self._signing_key is not None:
            enable_signing(self._signing_key, receivers=[self._rx], senders=[self._tx, *extra_senders])
        self._transport = open_transport(self.url)
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._stop = False
        self._thread = threading.Thread(target=self._io_loop, name=f"mavlink-io {self.url}", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ public extras
    def write_raw(self, data: bytes) -> bool:
        """Write raw bytes to the wire (tests and fuzzing only)."""
        with self._tx_lock:
            return self._transport.write(bytes(data))

    # ------------------------------------------------------------------ for the roles
    def _is_peer(self, src: tuple) -> bool:
        """Whether a message from ``src`` = (sysid, compid) is from the peer (keeps it alive)."""
        raise NotImplementedError

    def _peer_message(self, m) -> None:
        """A message from the peer arrived (before its handler runs)."""

    def _tick_role(self, now: float) -> None:
        """Periodic work of the role on the I/O thread (retries, watchdogs); ``now`` monotonic s."""

    # ------------------------------------------------------------------ Link hooks
    def _recv_internal(self, timeout_s):
        try:
            if timeout_s is None:
                while True:
                    try:
                        return self._q.get(timeout=0.2)
                    except queue.Empty:
                        if not self._open:
                            return None
            return self._q.get(timeout=timeout_s) if timeout_s > 0 else self._q.get_nowait()
        except queue.Empty:
            return None

    def _close_internal(self):
        self._stop = True
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)
        with self._tx_lock:
            try:
                self._transport.close()
            except OSError:
                pass
        self._wake_r.close()
        self._wake_w.close()

    # ------------------------------------------------------------------ wire helpers
    def _write(self, *msgs, codec=None) -> bool:
        """Pack with our sysid/compid (and signature) and write; count if not deliverable.
        Several messages go out in one write (over UDP: one datagram, which MAVLink
        receivers parse frame by frame): the vehicle side sends a pose's ATTITUDE and
        LOCAL_POSITION_NED together, half the datagrams of the 50 Hz telemetry.  ``codec``:
        another component's packer (the sim's lidar)."""
        with self._tx_lock:
            tx = codec or self._tx
            bufs = []
            for m in msgs:
                try:
                    bufs.append(m.pack(tx))
                except (struct.error, TypeError, ValueError) as exc:
                    self._count_bad(f"cannot encode {m.get_type()}: {exc}")
                    continue
                tx.seq = (tx.seq + 1) % 256
            if not bufs:
                return False
            ok = self._transport.write(bufs[0] if len(bufs) == 1 else b"".join(bufs))
        if not ok:
            self._count_unsent(f"{', '.join(m.get_type() for m in msgs)} not sent: no peer connected yet")
        return ok

    def _ack(self, command: int, result: int, sysid: int, compid: int) -> None:
        self._write(mav2.MAVLink_command_ack_message(command, result, 0, 0, sysid, compid))

    def _text(self, severity: int, text: str) -> None:
        raw = text.encode("utf-8")[: StatusText.MAX_CHARS * 4]
        if len(raw) <= STATUSTEXT_CHUNK:
            self._write(mav2.MAVLink_statustext_message(int(severity), raw, 0, 0))
            return
        with self._state_lock:
            self._text_id = self._text_id % 0xFFFF + 1
            tid = self._text_id
        chunks = [raw[i:i + STATUSTEXT_CHUNK] for i in range(0, len(raw), STATUSTEXT_CHUNK)]
        if len(chunks[-1]) == STATUSTEXT_CHUNK:
            chunks.append(b"")  # the terminating (shorter) chunk
        for i, c in enumerate(chunks):
            self._write(mav2.MAVLink_statustext_message(int(severity), c, tid, i))

    @staticmethod
    def _interval_us(hz: float) -> "int | None":
        return None if hz <= 0 else max(1, int(round(1e6 / hz)))

    def _clock(self, stamp_us: int) -> None:
        with self._state_lock:
            if stamp_us > self._vclock_us:
                self._vclock_us = stamp_us

    def _emit(self, msg: Message) -> None:
        self._q.put(msg)

    def _refuse(self, reason: str) -> None:
        with self._lock:
            self._refused += 1
            self._last_error = reason
        log.warning("%s: refused to send: %s", self.url, reason)

    def _note_error(self, reason: str) -> None:
        with self._lock:
            self._last_error = reason
        log.info("%s: %s", self.url, reason)

    # ------------------------------------------------------------------ I/O thread
    def _io_loop(self) -> None:
        t = self._transport
        while not self._stop:
            try:
                fds = t.fds() + [self._wake_r]
                try:
                    ready, _, _ = select.select(fds, [], [], 0.05)
                except (OSError, ValueError):
                    ready = []
                    time.sleep(0.01)
                if self._stop:
                    break
                if self._wake_r in ready:
                    try:
                        self._wake_r.recv(64)
                    except OSError:
                        pass
                if any(f is not self._wake_r for f in ready):
                    for data, dgram in t.read():
                        self._handle_bytes(data, dgram)
                if getattr(t, "reset_parser", False):
                    t.reset_parser = False
                    self._reset_parser()
                t.tick()
                if not t.datagram:
                    self._unstall()
                self._tick()
            except Exception as exc:  # never let the I/O thread die
                if self._stop:
                    break
                log.exception("%s: I/O thread error", self.url)
                self._note_error(f"I/O error: {exc!r}")
                time.sleep(0.05)

    def _reset_parser(self) -> int:
        """Drop what the parser holds; returns how many bytes that was."""
        r = self._rx
        leftover = r.buf_len()
        r.buf = bytearray()
        r.buf_index = 0
        r.expected_length = mav2.HEADER_LEN_V1 + 2
        return leftover

    def _handle_bytes(self, data: bytes, datagram: bool = True) -> None:
        """Feed raw bytes (one datagram, or a piece of a stream) to the decoder."""
        self._partial_at = time.monotonic()
        for m in self._parse(data):
            try:
                self._on_mav(m)
            except ValueError as exc:  # a message failed its own validation
                self._count_bad(f"{m.get_type()}: {exc}")
            except Exception as exc:
                log.exception("%s: handler error on %s", self.url, m.get_type())
                self._count_bad(f"{m.get_type()}: handler error {exc!r}")
        if datagram and self._reset_parser():
            self._count_bad("truncated frame at the end of a datagram")

    def _parse(self, data: bytes) -> list:
        """Parse, resynchronising one byte after a false start (pymavlink would skip the
        whole bogus frame, and with it any real frames inside it)."""
        r, out = self._rx, []
        try:
            m = r.parse_char(data)
            while m is not None:
                out.append(m)
                if m.get_type() == "BAD_DATA" and len(m._msgbuf) > 1:
                    reason = str(getattr(m, "reason", ""))
                    if "prefix" not in reason and "signature" not in reason.lower():
                        r.buf = bytearray(m._msgbuf[1:]) + r.buf[r.buf_index:]
                        r.buf_index = 0
                        r.expected_length = mav2.HEADER_LEN_V1 + 2
                m = r.parse_char(b"")
        except Exception as exc:  # robust_parsing makes this rare; never fatal
            self._count_bad(f"parser error: {exc!r}")
            self._reset_parser()
        return out

    def _unstall(self) -> None:
        """A stream stopped inside a 'frame' (garbage that looked like a header): drop
        one byte and reparse what is buffered."""
        r = self._rx
        if r.buf_len() == 0 or time.monotonic() - self._partial_at < 0.1:
            return
        rest = r.buf[r.buf_index + 1:]
        self._reset_parser()
        self._count_bad("stalled partial frame")
        self._handle_bytes(bytes(rest), datagram=False)

    def _on_mav(self, m) -> None:
        mtype = m.get_type()
        if mtype == "BAD_DATA":
            reason = str(getattr(m, "reason", ""))
            if "signature" in reason.lower():
                self._count_rejected(f"signing: {reason}")
            else:
                self._count_bad(f"bad data: {reason}")
            return
        if mtype.startswith("UNKNOWN"):
            self._count_bad(f"unknown message id ({mtype})")
            return
        src = (m.get_srcSystem(), m.get_srcComponent())
        if src == (self.sysid, self.compid):
            return  # our own echo
        seq = m.get_seq()
        last = self._last_seq.get(src)
        self._last_seq[src] = seq
        if last is not None:
            gap = (seq - last - 1) % 256
            if 0 < gap < 128:
                self._count_dropped(gap)
        handler = getattr(self, "_on_" + mtype, None)
        if self._is_peer(src):
            self._heard()
            self._peer_message(m)
        if handler is not None:
            handler(m, src)

    def _tick(self) -> None:
        now = time.monotonic()
        self._tick_role(now)
        with self._state_lock:
            for k in [k for k, v in self._texts.items() if now - v[2] > STATUSTEXT_FORGET_S]:
                del self._texts[k]

    # ------------------------------------------------------------------ STATUSTEXT, both ways
    def _decode_statustext(self, m, src) -> None:
        mlen = m._header.mlen
        payload = bytes(m._msgbuf[10:10 + mlen]) + bytes(54)
        raw = payload[1:51].split(b"\0", 1)[0]
        tid, chunk = struct.unpack("<HB", payload[51:54])
        sev = m.severity if 0 <= m.severity <= 7 else int(Severity.INFO)
        with self._state_lock:
            stamp = self._vclock_us
            if tid == 0:
                text = raw
            else:
                key = (src[0], src[1], tid)
                nxt, acc, _ = self._texts.get(key, (0, b"", 0.0))
                if chunk != nxt:
                    self._texts.pop(key, None)
                    if chunk != 0:
                        self._count_bad(f"STATUSTEXT id {tid}: chunk {chunk} out of order")
                        return
                    acc = b""
                acc += raw
                if len(raw) == STATUSTEXT_CHUNK and len(acc) < StatusText.MAX_CHARS * 4:
                    self._texts[key] = (chunk + 1, acc, time.monotonic())
                    return
                self._texts.pop(key, None)
                text = acc
        self._emit(StatusText(stamp, Severity(sev), text.decode("utf-8", errors="replace")))

    def _on_STATUSTEXT(self, m, src) -> None:
        self._decode_statustext(m, src)
