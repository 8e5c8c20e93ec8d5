"""The safety layer under everything, and action arbitration (pure core: numpy + stdlib).

Whatever the collision executive decided, :class:`SafetyMonitor` stops the rover when a
return comes too close in the direction of travel (after Nav2's collision monitor "stop
zone").  Two rules, both on map-frame scan points:

* **Moving-obstacle rule.**  A return *not explained by the static map* (the tracker's
  static test) that lies ahead of the rover in the direction of the commanded motion, in a
  corridor of half-width ``Dr / 2 + margin_m`` (the body's swept corridor plus a margin)
  and closer than the stop distance ``Dr / 2 + margin_m + v * reaction_time_s + v^2 /
  (2 decel_m_s2)`` → STOP.  Returns lie on the obstacle's surface, so the rover's own
  radius is the right reach: the centre-to-centre clearance ``(Dr + Do) / 2`` of the
  paper (Section 3.2) would count the obstacle's radius twice and stop the rover for
  traffic crossing well clear of it — in the HIL campaign that froze rovers in front of
  obstacles that then ran into them.  Static returns are ignored here on
  purpose: the global path is planned on the map inflated by the rover radius and
  legitimately runs within a clearance of walls.
* **Contact rule.**  An unmapped return (any direction) inside the rover's own radius plus
  ``contact_margin_m`` → STOP: something is touching the body.  A *mapped* return counts
  only when it is ``STATIC_CONTACT_SLACK_M`` inside the radius: a Dr = 1 cell rover's edge
  legitimately touches the walls of a one-cell corridor, and range noise puts those
  returns just under the radius; deeper than the slack means the map or the pose is
  wrong.  (This can hold the rover until an operator intervenes; that is intended.)
  Beyond Nav2: a commanded translation that moves the body *away* from every unmapped
  contact return (each at least ``AWAY_COS`` behind the direction of travel, e.g. backing
  out of a route while an obstacle closes in from the front) is allowed, so a rover that
  is being run into can still retreat; the moving-obstacle rule still guards the way it
  goes (ahead, or behind when reversing).

A turn in place (|speed| below ``MOVING_SPEED_M_S``) moves no point of a round rover
forward, so only the contact rule applies then.

:func:`arbitrate` picks among :class:`ActionRequest` values: most restrictive wins
(STOP > RETREAT > DETOUR > WAIT > CONTINUE), ties go to the earliest predicted conflict, and the
winner carries what triggered it (``source`` and ``reason``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Iterable

import numpy as np

from .config import knob, require
from .vehicle import VehicleParams


class Action(str, Enum):
    """What the rover should do next, ordered by :attr:`severity` (higher wins)."""

    CONTINUE = "continue"
    WAIT = "wait"
    DETOUR = "detour"
    RETREAT = "retreat"
    STOP = "stop"

    @property
    def severity(self) -> int:
        return _SEVERITY[self]


_SEVERITY = {Action.CONTINUE: 0, Action.WAIT: 1, Action.DETOUR: 2, Action.RETREAT: 3, Action.STOP: 4}


@dataclass(frozen=True)
class ActionRequest:
    """One layer's wish: ``action`` plus who asked (``source``) and why (``reason``).

    ``conflict_time_s`` is the predicted time (s from now) of the conflict that caused it,
    used to break ties between equally restrictive requests (``inf`` when unknown).
    ``payload`` carries the source's own record (e.g. an executive Decision)."""

    action: Action
    source: str
    reason: str
    conflict_time_s: float = math.inf
    payload: object = field(default=None, compare=False)

    def as_dict(self) -> dict:
        t = self.conflict_time_s
        return {"action": self.action.value, "source": self.source, "reason": self.reason,
                "conflict_time_s": round(t, 4) if math.isfinite(t) else None}


def arbitrate(requests: Iterable[ActionRequest]) -> ActionRequest:
    """The most restrictive request; ties to the earliest conflict, then to the first given.
    With no request at all: CONTINUE from source ``"none"``."""
    best: ActionRequest | None = None
    for req in requests:
        if best is None:
            best = req
            continue
        if req.action.severity > best.action.severity or (
                req.action.severity == best.action.severity and req.conflict_time_s < best.conflict_time_s):
            best = req
    return best if best is not None else ActionRequest(Action.CONTINUE, "none", "no request")


SCAN_MODES = ("required", "none")
#: A *mapped* return counts as contact only this far (m) inside the rover's radius (range noise
#: on the walls of a one-cell corridor puts returns just under it).
STATIC_CONTACT_SLACK_M = 0.15
#: |speed| (m/s) below this counts as not translating (a turn in place): the contact rule only.
MOVING_SPEED_M_S = 0.02
#: A contact return at least this far behind the motion (cosine of the angle) is moved away from.
AWAY_COS = 0.3


@dataclass(frozen=True)
class SafetyParams:
    """Stop-zone geometry and sensor rules (``[safety]``); defaults suit Dr = Do = 1 m, 1 m/s,
    10 Hz scans.  The rover's size (Dr) is the vehicle model's
    (:class:`~iaco_onboard.vehicle.VehicleParams`)."""

    margin_m: float = knob(0.2, "stop corridor half-width beyond the rover radius")
    contact_margin_m: float = knob(0.05, "an unmapped return this far outside the rover radius is a contact")
    reaction_time_s: float = knob(0.15, "scan-to-setpoint latency the stop distance allows for")
    decel_m_s2: float = knob(1.0, "braking the stop distance assumes")
    scans: str = knob("required", '"required": no fresh plausible scan, no motion; "none": no lidar at all')
    scan_timeout_s: float = knob(0.5, "hold when the newest used scan is older than this (vehicle clock)")
    blind_max_speed_m_s: float = knob(0.3, 'speed cap with scans = "none" (static map only)')
    pose_jump_margin_m: float = knob(0.3, "a pose further than max_speed_m_s * dt + this from the last is a jump: hold")

    def validate(self) -> None:
        require(self.margin_m >= 0, f"margin_m must be >= 0, got {self.margin_m}")
        require(self.contact_margin_m >= 0, f"contact_margin_m must be >= 0, got {self.contact_margin_m}")
        require(self.reaction_time_s >= 0, f"reaction_time_s must be >= 0, got {self.reaction_time_s}")
        require(self.decel_m_s2 > 0, f"decel_m_s2 must be > 0, got {self.decel_m_s2}")
        require(self.scans in SCAN_MODES, f"scans must be one of {', '.join(SCAN_MODES)}, got {self.scans!r}")
        require(self.scan_timeout_s > 0, f"scan_timeout_s must be > 0, got {self.scan_timeout_s}")
        require(self.blind_max_speed_m_s > 0, f"blind_max_speed_m_s must be > 0, got {self.blind_max_speed_m_s}")
        require(self.pose_jump_margin_m > 0, f"pose_jump_margin_m must be > 0, got {self.pose_jump_margin_m}")

    @property
    def needs_scans(self) -> bool:
        return self.scans == "required"


@dataclass(frozen=True)
class SafetyResult:
    """STOP or CONTINUE, the triggering point (map frame) and its distance from the rover."""

    action: Action
    reason: str
    rule: str = ""                       # "contact", "ahead" or "" when clear
    point_xy: tuple[float, float] | None = None
    distance_m: float = math.inf
    stop_distance_m: float = 0.0

    def as_request(self) -> ActionRequest:
        t = 0.0 if self.action is Action.STOP else math.inf
        return ActionRequest(self.action, "safety", self.reason, t, payload=self)

    def as_dict(self) -> dict:
        return {"action": self.action.value, "reason": self.reason, "rule": self.rule,
                "point_xy": None if self.point_xy is None else [round(v, 3) for v in self.point_xy],
                "distance_m": round(self.distance_m, 3) if math.isfinite(self.distance_m) else None,
                "stop_distance_m": round(self.stop_distance_m, 3)}


class SafetyMonitor:
    """Stateless stop-zone check; see the module docstring for the two rules."""

    def __init__(self, params: SafetyParams | None = None, vehicle: VehicleParams | None = None):
        """``vehicle``: the rover model (Dr), held by reference."""
        self.params = params or SafetyParams()
        self.vehicle = vehicle or VehicleParams()
        self.params.validate()
        self.vehicle.validate()
        require(STATIC_CONTACT_SLACK_M < 0.5 * self.vehicle.rover_diameter_m,
                f"safety: the rover radius must exceed STATIC_CONTACT_SLACK_M ({STATIC_CONTACT_SLACK_M} m)")

    @property
    def corridor_half_width_m(self) -> float:
        """Half-width (m) of the stop corridor ahead: the rover radius plus the margin."""
        return 0.5 * self.vehicle.rover_diameter_m + self.params.margin_m

    def stop_distance_m(self, speed_m_s: float) -> float:
        """Distance ahead (m, from the rover centre) inside which a moving return stops us."""
        p = self.params
        v = abs(speed_m_s) if math.isfinite(speed_m_s) else 0.0
        return self.corridor_half_width_m + v * p.reaction_time_s + v * v / (2.0 * p.decel_m_s2)

    def check(self, rover_x_m: float, rover_y_m: float, rover_yaw_rad: float,
              speed_m_s: float, yaw_rate_rad_s: float,
              points_xy: np.ndarray, static_mask: np.ndarray | None = None) -> SafetyResult:
        """Check a commanded (speed, yaw rate) against scan returns.

        ``points_xy``: (n, 2) valid returns in the map frame (m); ``static_mask``: (n,)
        True where the static map explains the return (None: treat all as unexplained).
        A non-finite pose or command is itself a reason to stop."""
        p = self.params
        if not all(math.isfinite(v) for v in (rover_x_m, rover_y_m, rover_yaw_rad, speed_m_s, yaw_rate_rad_s)):
            return SafetyResult(Action.STOP, "non-finite pose or command: stop", "invalid")
        pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        ok = np.isfinite(pts).all(axis=1)
        static = np.zeros(len(pts), dtype=bool) if static_mask is None else np.asarray(static_mask, dtype=bool).reshape(-1)
        if static.shape[0] != pts.shape[0]:
            raise ValueError(f"static_mask has {static.shape[0]} entries for {pts.shape[0]} points")
        if not ok.all():
            pts, static = pts[ok], static[ok]
        stop_d = self.stop_distance_m(speed_m_s)
        if len(pts) == 0:
            return SafetyResult(Action.CONTINUE, "no returns", stop_distance_m=stop_d)
        d = pts - np.array([rover_x_m, rover_y_m])
        dist = np.hypot(d[:, 0], d[:, 1])
        # contact rule: an unmapped return inside the body radius (+ margin); a mapped one
        # only when clearly inside it, because a Dr = 1 cell rover legitimately grazes walls
        # (its edge touches them in one-cell corridors) and range noise puts returns at r - noise
        r_body = 0.5 * self.vehicle.rover_diameter_m
        if float(dist.min()) > max(r_body + p.contact_margin_m, stop_d):
            # nothing near enough for either rule (the common case): the answers below, directly
            if abs(speed_m_s) < MOVING_SPEED_M_S:
                return SafetyResult(Action.CONTINUE, "not translating", stop_distance_m=stop_d)
            return SafetyResult(Action.CONTINUE, "clear", stop_distance_m=stop_d)
        contact = np.where(static, dist <= r_body - STATIC_CONTACT_SLACK_M, dist <= r_body + p.contact_margin_m)
        c, s = math.cos(rover_yaw_rad), math.sin(rover_yaw_rad)
        if np.any(contact) and abs(speed_m_s) >= MOVING_SPEED_M_S:
            # moving away from every unmapped contact (e.g. backing out): allowed
            sign = 1.0 if speed_m_s > 0 else -1.0
            along_dir = sign * (c * d[:, 0] + s * d[:, 1]) / np.maximum(dist, 1e-9)
            away = (~static) & (along_dir <= -AWAY_COS)
            contact = contact & ~away
        if np.any(contact):
            i = int(np.argmin(np.where(contact, dist, np.inf)))
            return SafetyResult(Action.STOP, f"return {dist[i]:.2f} m from the rover centre, inside its "
                                f"{r_body:.2f} m radius: stop", "contact",
                                (float(pts[i, 0]), float(pts[i, 1])), float(dist[i]), stop_d)
        if abs(speed_m_s) < MOVING_SPEED_M_S:
            return SafetyResult(Action.CONTINUE, "not translating", stop_distance_m=stop_d)
        # body frame: along = forward component in the direction of travel, lat = sideways
        sign = 1.0 if speed_m_s > 0 else -1.0
        along = sign * (c * d[:, 0] + s * d[:, 1])
        lat = -s * d[:, 0] + c * d[:, 1]
        ahead = (~static) & (along > 0) & (np.abs(lat) <= self.corridor_half_width_m) & (dist <= stop_d)
        if np.any(ahead):
            i = int(np.argmin(np.where(ahead, dist, np.inf)))
            way = "ahead" if sign > 0 else "behind (reversing)"
            return SafetyResult(Action.STOP, f"unmapped return {dist[i]:.2f} m {way}, inside the "
                                f"{stop_d:.2f} m stop distance: stop", "ahead",
                                (float(pts[i, 0]), float(pts[i, 1])), float(dist[i]), stop_d)
        return SafetyResult(Action.CONTINUE, "clear", stop_distance_m=stop_d)
