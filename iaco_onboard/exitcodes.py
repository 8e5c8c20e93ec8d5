"""``iaco-onboard``'s exit codes (a module of its own: the supervisor needs them before it
has imported the planner)."""

from __future__ import annotations

import enum


class ExitCode(enum.IntEnum):
    REACHED = 0        # the goal reached
    ABORTED = 1        # see the summary line
    BAD_INPUT = 2      # map, scenario, config, goal, link string or options
    NO_PATH = 3        # no path to the goal
    LINK = 4           # the link cannot be opened, no vehicle, vehicle lost
    INTERRUPTED = 130  # SIGINT / SIGTERM (a stop setpoint is sent first)
