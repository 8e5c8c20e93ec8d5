"""CAN link pairs for the contract suite: ``PAIRS[name](tmp_path)`` is a context manager
yielding ``(companion_link, vehicle_link)``.

* ``can-virtual``   python-can virtual bus, unique channel per call, one process.
* ``can-remote``    a :class:`firmware_iface.can_hub.CanHub` on a free 127.0.0.1 port, both
                    links as websocket clients of it (the cross-process transport, here in-process).
* ``can-udp``       ``can:udp:127.0.0.1:PORT``, the two-node loopback UDP bus (free port pair).
* ``can-socketcan`` ``can:socketcan:vcan0``; skipped where ``/sys/class/net/vcan0`` is absent.

``URL_PAIRS``: name -> ``urls()`` returning ``(companion_url, vehicle_url, options)`` for the
contract's cross-process test: ``can-remote`` starts a fresh hub in this process (kept until
exit) and both URLs point at it; ``can-socketcan`` only where vcan0 exists.

Cross-process: run a hub (``python -m firmware_iface.can_hub --port N`` or ``remote_hub()``
below), then give the other process the hub's link string, e.g.
``python tests/firmware_iface/peer.py can:remote:127.0.0.1:N`` for the vehicle side.
``remote_hub()`` yields such a string with the hub running in this process.
"""

from __future__ import annotations

import atexit
import contextlib
import time
import uuid
from pathlib import Path
from typing import Callable, ContextManager, Iterator

import pytest

from firmware_iface import Link, Role, open_link
from firmware_iface.can_hub import CanHub
from firmware_iface.can_udp import free_pair_port

VCAN = Path("/sys/class/net/vcan0")
TEST_PEER_TIMEOUT_S = 0.5
SOCKETCAN_SKIP = "no vcan0 on this machine (sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0)"


def _pair(url: str, **options) -> tuple[Link, Link]:
    options.setdefault("peer_timeout_s", TEST_PEER_TIMEOUT_S)
    comp = open_link(url, Role.COMPANION, **options)
    try:
        veh = open_link(url, Role.VEHICLE, **options)
    except Exception:
        comp.close()
        raise
    return comp, veh


@contextlib.contextmanager
def _closing(comp: Link, veh: Link) -> Iterator[tuple[Link, Link]]:
    try:
        yield comp, veh
    finally:
        comp.close()
        veh.close()


@contextlib.contextmanager
def can_virtual(tmp_path: Path | None = None, **options) -> Iterator[tuple[Link, Link]]:
    with _closing(*_pair(f"can:virtual:iaco-test-{uuid.uuid4().hex[:12]}", **options)) as pair:
        yield pair


@contextlib.contextmanager
def remote_hub() -> Iterator[str]:
    """A running loopback hub; yields its ``can:remote:127.0.0.1:PORT`` link string."""
    with CanHub("127.0.0.1", 0) as hub:
        yield hub.url


@contextlib.contextmanager
def can_remote(tmp_path: Path | None = None, **options) -> Iterator[tuple[Link, Link]]:
    with remote_hub() as url:
        comp, veh = _pair(url, **options)
        time.sleep(0.05)   # both server-side buses exist before traffic starts
        with _closing(comp, veh) as pair:
            yield pair


@contextlib.contextmanager
def can_udp(tmp_path: Path | None = None, **options) -> Iterator[tuple[Link, Link]]:
    with _closing(*_pair(f"can:udp:127.0.0.1:{free_pair_port()}", **options)) as pair:
        yield pair


def can_udp_urls() -> tuple[str, str, dict]:
    url = f"can:udp:127.0.0.1:{free_pair_port()}"
    return url, url, {}


@contextlib.contextmanager
def can_socketcan(tmp_path: Path | None = None, **options) -> Iterator[tuple[Link, Link]]:
    if not VCAN.exists():
        pytest.skip(SOCKETCAN_SKIP)
    with _closing(*_pair("can:socketcan:vcan0", **options)) as pair:
        yield pair


_hubs: list[CanHub] = []


def _close_hubs() -> None:
    for hub in _hubs:
        hub.close()


atexit.register(_close_hubs)


def can_remote_urls() -> tuple[str, str, dict]:
    """A new loopback hub, served until this process exits; both ends connect to it."""
    hub = CanHub("127.0.0.1", 0).start()
    _hubs.append(hub)
    return hub.url, hub.url, {}


def can_socketcan_urls() -> tuple[str, str, dict]:
    if not VCAN.exists():
        pytest.skip(SOCKETCAN_SKIP)
    return "can:socketcan:vcan0", "can:socketcan:vcan0", {}


URL_PAIRS = {"can-remote": can_remote_urls, "can-udp": can_udp_urls, "can-socketcan": can_socketcan_urls}

PAIRS: dict[str, Callable[..., ContextManager[tuple[Link, Link]]]] = {
    "can-virtual": can_virtual,
    "can-remote": can_remote,
    "can-udp": can_udp,
    "can-socketcan": can_socketcan,
}
