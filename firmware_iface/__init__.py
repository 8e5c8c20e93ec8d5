"""What crosses the wire between the onboard planner and the vehicle.

Both processes import this package and nothing else of each other: typed messages
(:mod:`.messages`), the link contract and backend table (:mod:`.link`), and the backends
(:mod:`.mavlink`, the companion's end; :mod:`.can_link`, both ends), which are imported only
when a link string asks for them.
"""

from .link import (BACKENDS, RESTART_BEHIND_US, Link, LinkError, LinkHealth, Role, VehicleLimits, backend_for,
                   RestartDetector, behind_for_restart, clock_went_back, open_link)
from .messages import *  # noqa: F401,F403  (the message vocabulary is the package's API)
from .messages import __all__ as _msg_all  # type: ignore[attr-defined]

__all__ = ["BACKENDS", "Link", "LinkError", "LinkHealth", "Role", "VehicleLimits", "backend_for", "open_link", *_msg_all]
