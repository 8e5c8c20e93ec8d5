"""Sensor and pose health: when the planner must not trust what it sees (pure core).

A rover that cannot see must not move (Nav2's collision monitor stops on a source older
than its ``source_timeout``; PX4's collision prevention treats a range stream older than
500 ms as no data).  Two monitors, both fed by the runtime and both clock-free (every
time comes in as an argument):

* :class:`ScanHealth` — the obstacle scans the planner *used*.  Before the first one, and
  whenever the newest is older than ``timeout_s``, it names a hold.  Age is judged on the
  vehicle clock (the newest pose's stamp minus the scan's); while the pose stream is
  silent too, the vehicle clock is carried on by the local clock since the last pose, so a
  silent link cannot freeze a scan's age.  A scan that arrives but is implausible
  (:func:`scan_fault`) is counted and treated as missing: it never refreshes the age.
  Motion also needs ``MIN_FRESH_SCANS`` used in a row (no gap over the timeout, no fault
  between): one scan from a dying lidar is not a resumption.
* :class:`PoseHealth` — a pose further from the previous one than the vehicle could have
  driven in between (``max_speed_m_s * dt + jump_margin_m``) is a jump: a reset of the
  vehicle's position estimate or a glitch.
* :class:`MotionHealth` — a vehicle that did not move when told to.
* :class:`HoldLatch` — what the runtime makes of all of them: the hold on motion, which
  starts at once and ends only once nothing has forbidden motion for a while.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Sequence

#: A scan's sector layout: (sector count, first sector angle rad, increment rad).
Layout = tuple[int, float, float]

LAYOUT_TOLERANCE_RAD = 1e-3
MIN_FRESH_SCANS = 3


def scan_layout(angle_start_rad: float, increment_rad: float, n_sectors: int) -> Layout:
    return (int(n_sectors), float(angle_start_rad), float(increment_rad))


def scan_fault(ranges_m: Sequence[float], min_range_m: float, layout: Layout,
               expected_layout: Layout | None) -> str:
    """Why a scan cannot be trusted, or ``""`` when it is plausible.

    Implausible: every sector without a valid reading (NaN or negative), every sector at
    or under ``min_range_m`` (a blocked or covered lidar), or a sector layout that differs
    from ``expected_layout`` (the layout of the first scan used this run)."""
    if expected_layout is not None and (
            layout[0] != expected_layout[0]
            or abs(math.remainder(layout[1] - expected_layout[1], math.tau)) > LAYOUT_TOLERANCE_RAD
            or abs(layout[2] - expected_layout[2]) > LAYOUT_TOLERANCE_RAD):
        return (f"sector layout changed mid-run ({expected_layout[0]} sectors from "
                f"{math.degrees(expected_layout[1]):.1f} deg every {math.degrees(expected_layout[2]):.1f} deg, "
                f"now {layout[0]} from {math.degrees(layout[1]):.1f} every {math.degrees(layout[2]):.1f})")
    valid = [r for r in ranges_m if not math.isnan(r) and r >= 0]
    if not valid:
        return "every sector without a reading (NaN or negative)"
    if all(r <= min_range_m for r in valid):
        return f"every sector with a reading at or under the {min_range_m:.2f} m minimum range (lidar blocked?)"
    return ""


@dataclass
class ScanHealth:
    """Freshness of the scans used; see the module docstring.  Times in s."""

    timeout_s: float
    last_used_stamp_s: float | None = None
    faults: int = 0                      # implausible scans seen (counted, treated as missing)
    fault_reason: str = ""               # the newest fault, "" once a plausible scan was used
    layout: Layout | None = None         # the layout of the first scan used
    run: int = 0                         # plausible scans used in a row, none late, no fault between

    def check(self, ranges_m: Sequence[float], min_range_m: float, layout: Layout) -> str:
        """Judge one scan before it is used: ``""`` to use it, else why not (counted)."""
        why = scan_fault(ranges_m, min_range_m, layout, self.layout)
        if why:
            self.faults += 1
            self.fault_reason = why
            self.run = 0
        return why

    def used(self, stamp_s: float, layout: Layout) -> None:
        """A plausible scan stamped ``stamp_s`` (vehicle clock) was used."""
        if self.layout is None:
            self.layout = layout
        last = self.last_used_stamp_s
        self.run = self.run + 1 if last is not None and 0 < stamp_s - last <= self.timeout_s else 1
        if last is None or stamp_s > last:
            self.last_used_stamp_s = stamp_s
        self.fault_reason = ""

    def reset(self) -> None:
        """The vehicle clock restarted (or the pose jumped): what was used is void."""
        self.last_used_stamp_s = None
        self.run = 0

    def age_s(self, vehicle_now_s: float, pose_silence_s: float) -> float:
        """Age of the newest used scan: vehicle clock, carried on by ``pose_silence_s`` of
        local time while no pose arrives (inf before the first scan)."""
        if self.last_used_stamp_s is None:
            return math.inf
        return vehicle_now_s + max(0.0, pose_silence_s) - self.last_used_stamp_s

    def hold_reason(self, vehicle_now_s: float, pose_silence_s: float) -> str:
        """``""`` when a fresh scan was used within ``timeout_s``, else the hold's reason."""
        age = self.age_s(vehicle_now_s, pose_silence_s)
        why = f" (last scan {self.fault_reason})" if self.fault_reason else ""
        if math.isinf(age):
            return f"no obstacle scan yet{why}"
        if age > self.timeout_s:
            return f"no obstacle scan for {age:.2f} s{why}"
        if self.run < MIN_FRESH_SCANS:
            return f"obstacle scans not yet steady ({self.run} of {MIN_FRESH_SCANS} in a row)"
        return ""


@dataclass
class PoseHealth:
    """Pose jumps; see the module docstring."""

    max_speed_m_s: float
    jump_margin_m: float
    jumps: int = 0
    _last: tuple[float, float, float] | None = None   # (stamp s, x m, y m)

    def update(self, stamp_s: float, x_m: float, y_m: float) -> str:
        """Take the next pose (newer than the last): ``""``, or why it is a jump."""
        last, self._last = self._last, (stamp_s, x_m, y_m)
        if last is None:
            return ""
        dt = max(0.0, stamp_s - last[0])
        moved = math.hypot(x_m - last[1], y_m - last[2])
        reach = self.max_speed_m_s * dt + self.jump_margin_m
        if moved <= reach:
            return ""
        self.jumps += 1
        return (f"pose jumped {moved:.2f} m in {dt:.2f} s (the vehicle can move {reach:.2f} m): "
                f"position reset or glitch")

    def reset(self) -> None:
        self._last = None


@dataclass
class MotionHealth:
    """A vehicle that does not move when told to (wrong mode, not armed, a car-steered
    rover asked to turn in place): commanded at least ``min_speed_m_s`` or
    ``min_yaw_rate_rad_s`` without a break for ``window_s`` (vehicle clock), while the
    pose moved less than ``min_moved_m`` and turned less than ``min_turned_rad``."""

    window_s: float = 3.0
    min_speed_m_s: float = 0.3
    min_yaw_rate_rad_s: float = 0.3
    min_moved_m: float = 0.1
    min_turned_rad: float = 0.1
    stalls: int = 0
    _since: tuple[float, float, float, float] | None = None   # (t s, x, y, yaw) when commanding began
    _peak_speed_m_s: float = 0.0
    _peak_yaw_rate_rad_s: float = 0.0

    def update(self, t_s: float, cmd_speed_m_s: float, cmd_yaw_rate_rad_s: float,
               x_m: float, y_m: float, yaw_rad: float) -> str:
        """Take one pose with the command in force: ``""``, or why the vehicle is stalled."""
        commanded = abs(cmd_speed_m_s) >= self.min_speed_m_s or abs(cmd_yaw_rate_rad_s) >= self.min_yaw_rate_rad_s
        if not commanded:
            self._since = None
            return ""
        if self._since is None:
            self._since = (t_s, x_m, y_m, yaw_rad)
            self._peak_speed_m_s = self._peak_yaw_rate_rad_s = 0.0
        self._peak_speed_m_s = max(self._peak_speed_m_s, abs(cmd_speed_m_s))
        self._peak_yaw_rate_rad_s = max(self._peak_yaw_rate_rad_s, abs(cmd_yaw_rate_rad_s))
        t0, x0, y0, yaw0 = self._since
        moved = math.hypot(x_m - x0, y_m - y0)
        turned = abs(math.remainder(yaw_rad - yaw0, math.tau))
        if moved >= self.min_moved_m or turned >= self.min_turned_rad:
            self._since = (t_s, x_m, y_m, yaw_rad)
            self._peak_speed_m_s = self._peak_yaw_rate_rad_s = 0.0
            return ""
        if t_s - t0 < self.window_s:
            return ""
        self.stalls += 1
        self._since = None
        what = (f"{self._peak_speed_m_s:.1f} m/s" if self._peak_speed_m_s >= self.min_speed_m_s
                else f"a turn at {self._peak_yaw_rate_rad_s:.1f} rad/s")
        return (f"commanded {what} for {t_s - t0:.1f} s, vehicle moved {moved:.2f} m and turned "
                f"{math.degrees(turned):.0f} deg: check mode, arming, steering type")

    def reset(self) -> None:
        self._since = None


@dataclass(frozen=True)
class HoldChange:
    """One :meth:`HoldLatch.update`: whether motion is forbidden; ``started``: a hold began
    now (or its cause changed); ``ended``: the (cause, reason) of the hold that ended now."""

    holding: bool
    started: bool = False
    ended: tuple[str, str] | None = None


class HoldLatch:
    """The hold on motion, with hysteresis on the vehicle clock (s).  A hold starts at once
    with the first cause (``"link"``, ``"pose"``, ``"vehicle"``, ``"scan"``) and ends only
    once no cause has been given for ``resume_confirm_s``: the poses must keep coming for it
    (one late datagram from a silent vehicle, or one scan from a dying lidar, is not a
    resumption), and a sim running faster than real time is not held longer.  ``cause``
    and ``reason`` while a hold is on (else ""); ``counts``: hold episodes by cause."""

    def __init__(self, resume_confirm_s: float) -> None:
        self.resume_confirm_s = resume_confirm_s
        self.cause = ""
        self.reason = ""
        self.counts: collections.Counter = collections.Counter()
        self._healthy_since_s: float | None = None

    def update(self, cause: str, reason: str, t_s: float) -> HoldChange:
        """What forbids motion at vehicle time ``t_s`` (``cause`` "" for nothing)."""
        if cause:
            self._healthy_since_s = None
            if cause == self.cause:
                return HoldChange(True)
            self.counts[cause] += 1
            self.cause, self.reason = cause, reason
            return HoldChange(True, started=True)
        if not self.cause:
            return HoldChange(False)
        if self._healthy_since_s is None or t_s < self._healthy_since_s:   # (a restarted clock)
            self._healthy_since_s = t_s
        if t_s - self._healthy_since_s < self.resume_confirm_s:
            return HoldChange(True)
        ended = (self.cause, self.reason)
        self.cause = self.reason = ""
        self._healthy_since_s = None
        return HoldChange(False, ended=ended)
