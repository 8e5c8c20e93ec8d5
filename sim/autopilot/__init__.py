"""The autopilot the sim plays on the vehicle end of a link.

:func:`open_vehicle_link` opens a link string as the vehicle: MAVLink link strings get the
ArduPilot Rover emulator (:mod:`.ardupilot`, imported only then: it needs pymavlink); CAN
link strings get the CAN backend's vehicle side (``firmware_iface.open_link(url, "vehicle")``),
which is the rover base's wire protocol itself.
"""

from __future__ import annotations

from firmware_iface.link import Link, LinkError, Role, backend_for, open_link


def open_vehicle_link(url: str, **options) -> Link:
    """Open ``url`` as the vehicle; ``options`` go to the backend (``peer_timeout_s``,
    ``signing_key``, ``sched_loop_rate_hz``, …).  LinkError when it cannot be opened."""
    if backend_for(url) != "mavlink":
        return open_link(url, Role.VEHICLE, **options)
    try:
        from .ardupilot import ArduPilotLink  # noqa: PLC0415 (pymavlink only for MAVLink links)
    except ImportError as exc:
        raise LinkError(f"{url}: the MAVLink vehicle needs a driver that is not installed ({exc.name}); "
                        f"install the 'link' extra") from None
    return ArduPilotLink(url, Role.VEHICLE, **options)
