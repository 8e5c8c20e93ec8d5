"""Scans placed where the rover was when they were taken (pure: no I/O, no clock).

A scan is stamped on the vehicle clock; so are the poses.  A scan seen from the latest pose
instead of the pose at its own stamp turns walls into phantom obstacles (a turning rover is
tens of centimetres and degrees away 100 ms later), so :class:`PoseScanSync` keeps the
recent poses in stamp order (late ones included) and holds each scan until the poses around
its stamp have arrived:

* from a pose stamped within ``SCAN_POSE_EXACT_US`` of the scan, else interpolated between
  the poses before and after it when they are at most ``max_gap_us`` apart;
* a scan waits (oldest first: the tracker takes scans in time order) until a pose
  ``max(SCAN_POSE_WAIT_US, max_gap_us)`` newer than it has arrived, and is dropped then;
* at most ``SCAN_PENDING_MAX`` scans wait (more means the pose stream stopped): the oldest
  is dropped.  A scan no newer than the last one used, or a duplicate, is dropped.

All stamps in microseconds of the vehicle clock.
"""

from __future__ import annotations

import collections
import math
from typing import TYPE_CHECKING, Iterator

if TYPE_CHECKING:                     # the messages are only read (stamp_us, x_m, y_m, yaw_rad)
    from firmware_iface import ObstacleScan, Pose

SCAN_POSE_EXACT_US = 2_000
SCAN_POSE_MAX_GAP_US = 60_000
SCAN_POSE_WAIT_US = 100_000
#: Poses kept for projecting scans (at 50 Hz about 5 s: a sim running many times faster than
#: real time turns a link's 50 ms of wall-clock delay into seconds of vehicle time).
POSE_HISTORY = 256
#: Scans waiting for their poses.
SCAN_PENDING_MAX = 4

XYYaw = tuple[float, float, float]


class PoseScanSync:
    """Recent poses (stamp order) and the scans waiting for them; see the module docstring."""

    def __init__(self, max_gap_us: int = SCAN_POSE_MAX_GAP_US, history: int = POSE_HISTORY):
        self.poses: collections.deque[Pose] = collections.deque(maxlen=history)
        self.pending: list[ObstacleScan] = []
        self.max_gap_us = int(max_gap_us)     # follows the granted pose rate (the runtime sets it)
        self.dropped = 0                      # scans dropped: duplicate, too old, or their poses never came
        self.void_before_us = -1              # poses stamped before this are void (a pose jump)

    def clear(self) -> None:
        """Forget every pose and waiting scan (a vehicle restart, a pose jump)."""
        self.poses.clear()
        self.pending.clear()

    def add_pose(self, msg: Pose) -> None:
        """The newest pose (newer than every pose kept)."""
        self.poses.append(msg)

    def add_late_pose(self, msg: Pose) -> None:
        """A pose older than the newest: not where the rover is, but where it was, kept in
        stamp order (on a lossy 50 Hz link most poses arrive out of order) — unless it is
        from before a pose jump, a duplicate, or older than everything kept."""
        if msg.stamp_us < self.void_before_us:
            return
        hist = self.poses
        i = len(hist)
        while i > 0 and hist[i - 1].stamp_us > msg.stamp_us:
            i -= 1
        if i > 0 and hist[i - 1].stamp_us == msg.stamp_us or (i == 0 and len(hist) == hist.maxlen):
            return
        if len(hist) == hist.maxlen:
            hist.popleft()
            i -= 1
        hist.insert(i, msg)

    def pose_at(self, stamp_us: int) -> XYYaw | None:
        """Where the rover was at ``stamp_us``: ``(x_m, y_m, yaw_rad)``, or None when the
        poses around that instant are missing (not arrived yet, or lost) or too far apart."""
        before = after = None
        for p in reversed(self.poses):
            if p.stamp_us >= stamp_us:
                after = p
            else:
                before = p
                break
        near = min((p for p in (before, after) if p is not None),
                   key=lambda p: abs(p.stamp_us - stamp_us), default=None)
        if near is not None and abs(near.stamp_us - stamp_us) <= SCAN_POSE_EXACT_US:
            return near.x_m, near.y_m, near.yaw_rad
        if before is None or after is None or after.stamp_us - before.stamp_us > self.max_gap_us:
            return None
        f = (stamp_us - before.stamp_us) / (after.stamp_us - before.stamp_us)
        dyaw = math.remainder(after.yaw_rad - before.yaw_rad, math.tau)
        return (before.x_m + f * (after.x_m - before.x_m), before.y_m + f * (after.y_m - before.y_m),
                math.remainder(before.yaw_rad + f * dyaw, math.tau))

    def add_scan(self, msg: ObstacleScan, last_used_stamp_us: int) -> bool:
        """Queue a scan; False (and counted as dropped) when it is no newer than the last
        scan used or already waiting."""
        pending = self.pending
        if msg.stamp_us <= last_used_stamp_us or any(p.stamp_us == msg.stamp_us for p in pending):
            self.dropped += 1
            return False
        pending.append(msg)
        pending.sort(key=lambda p: p.stamp_us)
        if len(pending) > SCAN_PENDING_MAX:
            del pending[0]
            self.dropped += 1
        return True

    def ready(self, newest_pose_stamp_us: int) -> Iterator[tuple[ObstacleScan, XYYaw]]:
        """The waiting scans that can be placed now, oldest first, each with its pose; a
        scan whose poses can no longer come (the newest pose is past its wait) is dropped.
        The oldest scan still waiting holds back the newer ones.  Consume it lazily: each
        scan is taken off the queue as it is yielded."""
        pending = self.pending
        while pending:
            at = self.pose_at(pending[0].stamp_us)
            if at is None:
                if newest_pose_stamp_us < pending[0].stamp_us + max(SCAN_POSE_WAIT_US, self.max_gap_us):
                    return
                del pending[0]
                self.dropped += 1
                continue
            yield pending.pop(0), at
