"""Registry of link pairs for the contract suite and the benchmark.

``PAIRS``: name → ``factory(tmp_path)`` returning a context manager that yields
``(companion_link, vehicle_link)`` — two in-process links over real sockets, handshaken
(the companion has heard the vehicle, so even ``udpin`` can answer) and drained.

``URL_PAIRS``: name → ``urls()`` returning ``(companion_url, vehicle_url, options)`` for pairs
whose vehicle side can run in another OS process (:func:`spawn_peer`, tests/firmware_iface/peer.py).

A factory may carry ``stamp_resolution_us`` (default 1000; None = stamps not carried) for
the contract tests.  CAN entries come from ``pairs_can.PAIRS`` / ``pairs_can.URL_PAIRS``
when that module exists (written by the CAN backend's author).
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from firmware_iface import (CommandKind, Link, VehicleCommand, VehicleMode, VehicleState,  # noqa: E402
                            open_link)
from sim.autopilot import open_vehicle_link  # noqa: E402

PEER = Path(__file__).resolve().with_name("peer.py")
LOOPBACK = "127.0.0.1"
TEST_PEER_TIMEOUT_S = 0.5


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A currently free loopback port (UDP by default)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def recv_type(link: Link, cls, timeout_s: float = 2.0, where=None):
    """Receive until a message of type ``cls`` (and ``where(msg)``) arrives; None on timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        m = link.recv(min(left, 0.1))
        if isinstance(m, cls) and (where is None or where(m)):
            return m


def drain(link: Link, quiet_s: float = 0.05) -> list:
    out = []
    while (m := link.recv(quiet_s)) is not None:
        out.append(m)
    return out


def handshake(companion: Link, vehicle: Link, timeout_s: float = 3.0) -> None:
    """Vehicle speaks until the companion heard it; then let the start-up chatter settle."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        vehicle.send(VehicleState(VehicleMode.HOLD, False, stamp_us=1))
        if recv_type(companion, VehicleState, 0.2) is not None:
            break
    else:
        raise TimeoutError(f"no handshake between {companion.url} and {vehicle.url}")
    # MAVLink: the companion now requests telemetry rates; let them land, then drain
    recv_type(vehicle, VehicleCommand, 0.5,
              where=lambda c: c.kind is CommandKind.SET_MESSAGE_RATE and c.message == "SYS_STATUS")
    drain(vehicle)
    drain(companion)


@contextlib.contextmanager
def link_pair(companion_url: str, vehicle_url: str, **options):
    options.setdefault("peer_timeout_s", TEST_PEER_TIMEOUT_S)
    companion = open_link(companion_url, "companion", **options)
    try:
        vehicle = open_vehicle_link(vehicle_url, **options)
        try:
            handshake(companion, vehicle)
            yield companion, vehicle
        finally:
            vehicle.close()
    finally:
        companion.close()


# ----------------------------------------------------------------------------- MAVLink
def mavlink_udp_urls():
    port = free_port(socket.SOCK_DGRAM)
    return f"udp:{LOOPBACK}:{port}", f"udpout:{LOOPBACK}:{port}", {}


def mavlink_tcp_urls():
    port = free_port(socket.SOCK_STREAM)
    return f"tcpin:{LOOPBACK}:{port}", f"tcp:{LOOPBACK}:{port}", {}


def _from_urls(urls):
    def factory(tmp_path=None):
        c, v, opts = urls()
        return link_pair(c, v, **opts)
    factory.stamp_resolution_us = 1000  # time_boot_ms on the wire
    return factory


URL_PAIRS = {"mavlink-udp": mavlink_udp_urls, "mavlink-tcp": mavlink_tcp_urls}
PAIRS = {name: _from_urls(fn) for name, fn in URL_PAIRS.items()}

try:  # the CAN backend's author registers CAN pairs there
    import pairs_can  # type: ignore[import-not-found]
except ImportError:
    pairs_can = None
if pairs_can is not None:
    PAIRS.update(getattr(pairs_can, "PAIRS", {}))
    URL_PAIRS.update(getattr(pairs_can, "URL_PAIRS", {}))


# ----------------------------------------------------------------------------- other process
@contextlib.contextmanager
def spawn_peer(vehicle_url: str, *args: str, timeout_s: float = 10.0, ready_timeout_s: float = 10.0):
    """Run peer.py (the echo vehicle) as a separate OS process with the venv python.
    Yields the Popen once the peer printed READY; on exit waits for it (sentinel or timeout)."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, str(PEER), vehicle_url, "--timeout", str(timeout_s), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + ready_timeout_s
        line = ""
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line or line.strip() == "READY":
                break
        if line.strip() != "READY":
            proc.kill()
            raise RuntimeError(f"peer did not start: {line!r} {proc.stderr.read()[-2000:]}")
        yield proc
    finally:
        try:
            proc.wait(timeout=timeout_s + 5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
