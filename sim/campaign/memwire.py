"""A lean in-process wire for the SIL loop (a real :class:`firmware_iface.link.Link` pair).

Like :mod:`sim.memlink` but on ``collections.deque`` (one thread drives both ends, so no
locking queue is needed) and with the companion's :class:`VehicleLimits` clamp, as
``iaco-onboard`` opens its link.  The vehicle end rate-limits telemetry by the vehicle
clock (the ``stamp_us`` inside the messages) the way the ArduPilot emulator's stream rates
do: ``telemetry_rate_hz`` maps a message class name to the highest rate that gets through.
"""

from __future__ import annotations

import collections

from firmware_iface.link import Link, Role, VehicleLimits

from ..memlink import StampRateLimit


class WireEnd(Link):
    def __init__(self, url: str, role: Role, tx: collections.deque, rx: collections.deque,
                 telemetry_rate_hz: dict | None = None, limits: VehicleLimits | None = None):
        super().__init__(url, role, limits=limits)
        self._tx, self._rx = tx, rx
        self.rate_limit = StampRateLimit(telemetry_rate_hz)

    def _send_internal(self, msg) -> None:
        if self.rate_limit.allows(msg):
            self._tx.append(msg)

    def _recv_internal(self, timeout_s):
        # single-threaded: nothing can arrive while we wait, so never block
        return self._rx.popleft() if self._rx else None

    def drain(self) -> list:
        """Every message waiting (oldest first), through the base class's checks."""
        out = []
        while self._rx:
            m = self.recv(0.0)
            if m is None:
                break
            out.append(m)
        return out


def wire_pair(telemetry_rate_hz: dict | None = None,
              limits: VehicleLimits | None = None) -> tuple[WireEnd, WireEnd]:
    """(vehicle end, companion end) of one in-process wire."""
    a, b = collections.deque(), collections.deque()
    vehicle = WireEnd("mem:vehicle", Role.VEHICLE, tx=a, rx=b, telemetry_rate_hz=telemetry_rate_hz)
    companion = WireEnd("mem:companion", Role.COMPANION, tx=b, rx=a, limits=limits)
    return vehicle, companion
