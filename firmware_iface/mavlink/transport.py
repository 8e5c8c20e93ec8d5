"""MAVLink byte pipes: the link string's transport under the codec.

``udp:HOST:PORT`` / ``udpin:`` bind and answer every peer heard (as pymavlink's mavutil does),
``udpout:`` sends to one address, ``tcp:`` connects and reconnects every ``TcpClient.RETRY_S``
while the server is away, ``tcpin:`` listens for one peer at a time, ``DEVICE,BAUD`` is a serial
port through mavutil (imported only then).  Sockets are non-blocking; the link's I/O thread
selects on :meth:`Transport.fds` and calls :meth:`Transport.read`, :meth:`Transport.tick`.
"""

from __future__ import annotations

import errno
import logging
import socket
import time

from ..link import LinkError

log = logging.getLogger(__name__)

#: Receive buffer asked for each socket (bytes); the kernel may cap it at net.core.rmem_max.
RCVBUF_BYTES = 4 * 1024 * 1024


def bigger_rcvbuf(sock: socket.socket) -> int:
    for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if opt is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, RCVBUF_BYTES)
            break
        except OSError:
            continue
    got = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    if got < RCVBUF_BYTES:
        log.info("SO_RCVBUF is %d bytes (asked %d; raise net.core.rmem_max)", got, RCVBUF_BYTES)
    return got


def host_port(rest: str, url: str) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise LinkError(f"{url}: expected HOST:PORT")
    try:
        p = int(port)
    except ValueError:
        raise LinkError(f"{url}: bad port {port!r}") from None
    if not 0 <= p <= 65535:
        raise LinkError(f"{url}: bad port {p}")
    return host, p


class Transport:
    """Byte pipe under the codec.  ``read`` returns a list of (bytes, is_datagram)."""

    datagram = False

    def fds(self) -> list:
        raise NotImplementedError

    def read(self) -> list[tuple[bytes, bool]]:
        raise NotImplementedError

    def write(self, buf: bytes) -> bool:
        raise NotImplementedError

    def tick(self) -> None:
        """Periodic housekeeping (reconnects)."""

    def close(self) -> None:
        raise NotImplementedError


class UdpServer(Transport):
    """``udp:``/``udpin:`` — bound; replies go to every peer heard (like mavutil)."""

    datagram = True
    CLIENT_TIMEOUT_S = 10.0

    def __init__(self, host: str, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.rcvbuf = bigger_rcvbuf(self.sock)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.clients: dict = {}

    def fds(self):
        return [self.sock]

    def read(self):
        out = []
        for _ in range(512):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                    continue
                raise
            self.clients[addr] = time.monotonic()
            out.append((data, True))
        return out

    def write(self, buf):
        if not self.clients:
            return False
        now = time.monotonic()
        if len(self.clients) > 1:  # forget silent peers, keep at least the newest
            newest = max(self.clients, key=self.clients.get)
            self.clients = {a: t for a, t in self.clients.items()
                            if a == newest or now - t < self.CLIENT_TIMEOUT_S}
        sent = False
        for addr in list(self.clients):
            try:
                self.sock.sendto(buf, addr)
                sent = True
            except OSError:
                pass
        return sent

    def close(self):
        self.sock.close()


class UdpClient(Transport):
    """``udpout:`` — sends to one address, receives whatever comes back."""

    datagram = True

    def __init__(self, host: str, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.rcvbuf = bigger_rcvbuf(self.sock)
        self.sock.setblocking(False)
        try:
            self.dest = (socket.gethostbyname(host), port)
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"cannot resolve {host!r}: {exc}") from None

    def fds(self):
        return [self.sock]

    def read(self):
        out = []
        for _ in range(512):
            try:
                data, _addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET, errno.EINVAL):
                    break
                raise
            out.append((data, True))
        return out

    def write(self, buf):
        try:
            self.sock.sendto(buf, self.dest)
            return True
        except OSError:
            return False

    def close(self):
        self.sock.close()


class TcpBase(Transport):
    conn: "socket.socket | None" = None

    def _setup(self, s: socket.socket) -> None:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        bigger_rcvbuf(s)
        s.setblocking(False)

    def _drop(self) -> None:
        if self.conn is not None:
            try:
                self.conn.close()
            except OSError:
                pass
        self.conn = None
        self.reset_parser = True

    def read_conn(self):
        out = []
        if self.conn is None:
            return out
        for _ in range(64):
            try:
                data = self.conn.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop()
                break
            if not data:  # EOF: the peer closed
                self._drop()
                break
            out.append((data, False))
        return out

    def write(self, buf):
        if self.conn is None:
            return False
        try:
            self.conn.sendall(buf)  # non-blocking socket: may raise if the buffer is full
            return True
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            self._drop()
            return False


class TcpClient(TcpBase):
    """``tcp:`` — connects, reconnects every ``RETRY_S`` while the server is away."""

    RETRY_S = 0.2

    def __init__(self, host: str, port: int):
        self.addr = (host, port)
        self.reset_parser = False
        self.next_try = 0.0
        self._connect()

    def _connect(self):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.settimeout(1.0)
        try:
            s.connect(self.addr)
        except OSError:
            s.close()
            self.next_try = time.monotonic() + self.RETRY_S
            return
        self._setup(s)
        self.conn = s
        self.reset_parser = True

    def tick(self):
        if self.conn is None and time.monotonic() >= self.next_try:
            self._connect()

    def fds(self):
        return [self.conn] if self.conn is not None else []

    def read(self):
        return self.read_conn()

    def close(self):
        self._drop()


class TcpServer(TcpBase):
    """``tcpin:`` — listens; one peer at a time (a new connection replaces the old)."""

    def __init__(self, host: str, port: int):
        self.listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listen.bind((host, port))
        self.listen.listen(2)
        self.listen.setblocking(False)
        self.reset_parser = False

    def fds(self):
        return [self.listen] + ([self.conn] if self.conn is not None else [])

    def read(self):
        try:
            s, _ = self.listen.accept()
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            pass
        else:
            self._drop()
            self._setup(s)
            self.conn = s
        return self.read_conn()

    def close(self):
        self._drop()
        self.listen.close()


class Serial(Transport):
    """Serial ``DEVICE,BAUD`` through mavutil (imported only here)."""

    def __init__(self, device: str, baud: int):
        from pymavlink import mavutil  # noqa: PLC0415 (optional, heavy)
        try:
            self.port = mavutil.mavlink_connection(device, baud=baud)
        except Exception as exc:  # pyserial raises its own types
            raise LinkError(f"cannot open serial {device}: {exc}") from None

    def fds(self):
        return [self.port.fd] if self.port.fd is not None else []

    def read(self):
        data = self.port.recv(4096)
        return [(bytes(data), False)] if data else []

    def write(self, buf):
        try:
            self.port.write(buf)
            return True
        except Exception:
            return False

    def close(self):
        self.port.close()


def open_transport(url: str) -> Transport:
    try:
        if url.startswith("udpin:"):
            return UdpServer(*host_port(url[6:], url))
        if url.startswith("udpout:"):
            return UdpClient(*host_port(url[7:], url))
        if url.startswith("udp:"):
            return UdpServer(*host_port(url[4:], url))
        if url.startswith("tcpin:"):
            return TcpServer(*host_port(url[6:], url))
        if url.startswith("tcp:"):
            return TcpClient(*host_port(url[4:], url))
    except OSError as exc:
        raise LinkError(f"{url}: {exc}") from None
    if "," in url and ":" not in url.split(",")[0][1:]:
        device, _, baud = url.rpartition(",")
        try:
            return Serial(device, int(baud))
        except ValueError:
            raise LinkError(f"{url}: bad baud rate {baud!r}") from None
    raise LinkError(f"{url}: not a MAVLink link string (udp:, udpin:, udpout:, tcp:, tcpin:, DEVICE,BAUD)")
