"""A two-node CAN bus over loopback UDP: the sim's cross-process CAN without a hub.

``can:udp:127.0.0.1:PORT`` is a CAN "cable" between exactly two nodes on this machine: the
companion end binds ``PORT`` and sends to ``PORT + 1``, the vehicle end binds ``PORT + 1`` and
sends to ``PORT`` (both ends are given the same link string, as on a real bus).  Each CAN frame
is one datagram (:data:`FRAME` header + up to 8 data bytes), so a frame costs each process one
system call and nothing else — the python-can-remote hub (``can:remote:…``) relays each frame as
a websocket message through a third process, which made a CAN HIL run about twice as slow as the
MAVLink/UDP one on a 2-core machine.

As on a real bus, a frame sent while nobody listens is lost (no error), and a node does not
receive its own frames.  Loopback only (127.0.0.0/8, ::1, localhost): python-can's
``udp_multicast`` interface would do the job but sends multicast, which this project never does.

:class:`UdpPairBus` is a :class:`can.BusABC`, so the link layer above it (codec, E2E checks,
scheduling) is the one a SocketCAN bus gets.
"""

from __future__ import annotations

import select
import socket
import struct
import time

import can

from .can_hub import check_loopback

#: stamp (s, float64), arbitration id, flags (bit 0 extended, 1 remote, 2 error), DLC
FRAME = struct.Struct("<dIBB")
_EXTENDED, _REMOTE, _ERROR = 1, 2, 4


def pair_ports(port: int, role: str) -> tuple[int, int]:
    """(local, peer) UDP ports of ``role`` ("companion" or "vehicle") on the pair at ``port``."""
    if not 0 < port < 65535:
        raise ValueError(f"port must be in 1..65534 (the vehicle end uses port + 1), got {port}")
    return (port, port + 1) if role == "companion" else (port + 1, port)


def free_pair_port(host: str = "127.0.0.1") -> int:
    """A port P with P and P + 1 both free for UDP on ``host`` now (for a pair's two ends)."""
    for _ in range(100):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a:
            a.bind((host, 0))
            port = int(a.getsockname()[1])
            if port >= 65534:
                continue
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as b:
                try:
                    b.bind((host, port + 1))
                except OSError:
                    continue
        return port
    raise OSError(f"no free UDP port pair on {host}")


class UdpPairBus(can.BusABC):
    """One end of a two-node CAN bus over loopback UDP (module docstring).  ``channel`` is
    ``"HOST:PORT"``; ``role`` picks the end."""

    def __init__(self, channel: str, role: str, **kwargs):
        host, _, port = str(channel).rpartition(":")
        host = check_loopback(host)
        local, peer = pair_ports(int(port), role)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, local))
        except OSError:
            self._sock.close()
            raise
        self._peer = (host, peer)
        self.channel_info = f"UDP pair {host}:{local} -> {peer}"
        super().__init__(channel=channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        flags = (_EXTENDED if msg.is_extended_id else 0) | (_REMOTE if msg.is_remote_frame else 0) \
            | (_ERROR if msg.is_error_frame else 0)
        data = bytes(msg.data)[:8]
        try:
            self._sock.sendto(FRAME.pack(msg.timestamp or time.time(), msg.arbitration_id, flags, len(data)) + data,
                              self._peer)
        except OSError as exc:   # e.g. ECONNREFUSED reported for an earlier datagram: the peer is not up
            raise can.CanOperationError(f"UDP pair send failed: {exc}") from exc

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        ready, _, _ = select.select([self._sock], [], [], timeout)
        if not ready:
            return None, False
        try:
            raw = self._sock.recv(FRAME.size + 64)
        except (BlockingIOError, ConnectionRefusedError):
            return None, False
        if len(raw) < FRAME.size:
            return None, False
        stamp, fid, flags, dlc = FRAME.unpack_from(raw)
        data = raw[FRAME.size:FRAME.size + min(dlc, 8)]
        return can.Message(timestamp=stamp, arbitration_id=fid, is_extended_id=bool(flags & _EXTENDED),
                           is_remote_frame=bool(flags & _REMOTE), is_error_frame=bool(flags & _ERROR),
                           dlc=len(data), data=data, channel=self.channel_info), False

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()
