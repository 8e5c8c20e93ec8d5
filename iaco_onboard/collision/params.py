"""The collision executive's parameters (``[executive]``); units in the names (m, s, rad).

Defaults suit the paper's setting (Li & Wang 2020, Section 3.2.1): Dr = Do = 1 m,
V_R = V_DO = 1 m/s, 1 m cells.  The rover's own quantities are not keys of this table:
:class:`CollisionModel` reads them by reference from the one vehicle model
(:class:`iaco_onboard.vehicle.VehicleParams`: Dr, the floor of Do, V_R, the reverse speed,
the ramp, the yaw rate) and the follower's tuning (:class:`iaco_onboard.follower.FollowerParams`:
its least speed, the turn-in-place and corner angles).  The
clearance ``(Dr + Do) / 2`` and the band ``clearance + wait_margin_m`` are formed here only
(:meth:`CollisionModel.clearance_m`, :meth:`ExecutiveParams.band_m`).  The layer's fixed
quantities are not keys: module constants, here (those several modules use) and in the
module that uses each.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..config import knob, require
from ..follower import FollowerParams
from ..vehicle import VehicleParams


#: Time step (s) of every sampled test: the Case 2 window and passage, Case 3, the joint test, the retreat.
SIM_STEP_S = 0.05
#: A track slower than this (m/s) is stationary (and a lost route this slow is no hazard).
MIN_OBSTACLE_SPEED_M_S = 0.15
#: A track followed for less than this (s) counts only for the clearance STOP.
MIN_TRACK_AGE_S = 0.3


@dataclass(frozen=True)
class ExecutiveParams:
    """The ``[executive]`` keys (the rover's own size and limits are not among them: see
    :class:`CollisionModel`; the layer's fixed quantities are module constants, e.g.
    :data:`SIM_STEP_S`); defaults suit the paper's Dr = Do = 1 m, V_R = V_DO = 1 m/s, 1 m cells."""

    side_act_within_s: float = knob(2.0, "Case 2: WAIT once T_RC (the rover's time to the crossing) is this "
                                         "short, or the band is within stopping distance")
    detour_act_within_s: float = knob(8.0, "Case 3 or a stationary track: DETOUR once the meeting is this close "
                                           "(>= side_act_within_s)")
    wait_margin_m: float = knob(0.2, "a route's band, where a WAIT never stops the rover: the clearance "
                                     "(Dr + Do) / 2 + this")
    passage_margin_m: float = knob(0.1, "a passage is clear when every track stays this far beyond its clearance")
    stop_decel_m_s2: float = knob(1.0, "braking assumed when deciding where a WAIT stops the rover")
    reaction_time_s: float = knob(0.25, "scan period + link latency before the rover starts braking")
    start_accel_m_s2: float = knob(1.0, "acceleration assumed when the rover sets off or speeds up to V_R")
    reverse_hypothesis_m: float = knob(0.0, "a moving track on no learned route this close to the rover may also "
                                            "turn back now (0: never)")
    retreat_margin_m: float = knob(0.5, "a retreat along the trail ends this far outside every band")
    unknown_route_horizon_s: float = knob(5.0, "a track on no learned route is predicted straight on for this long")
    detour_learn_s: float = knob(10.0, "a track younger than this is not detoured round head-on before it is "
                                       "seen to turn, nor followed before both its route ends are seen")

    def validate(self) -> None:
        require(self.detour_act_within_s >= self.side_act_within_s, "detour_act_within_s must be >= side_act_within_s")
        require(self.wait_margin_m >= 0, "wait_margin_m must be >= 0")
        require(self.passage_margin_m >= 0, "passage_margin_m must be >= 0")
        require(self.stop_decel_m_s2 > 0, "stop_decel_m_s2 must be > 0")
        require(self.reaction_time_s >= 0, "reaction_time_s must be >= 0")
        require(self.start_accel_m_s2 > 0, "start_accel_m_s2 must be > 0")
        require(self.reverse_hypothesis_m >= 0, "reverse_hypothesis_m must be >= 0")
        require(self.retreat_margin_m >= 0, "retreat_margin_m must be >= 0")
        require(self.unknown_route_horizon_s > 0, "unknown_route_horizon_s must be > 0")
        require(self.detour_learn_s >= 0, "detour_learn_s must be >= 0")

    def band_m(self, clearance_m: float) -> float:
        """Half-width (m) of a route's band: where the rover must not stand while the
        obstacle can come (``clearance + wait_margin_m``)."""
        return clearance_m + self.wait_margin_m

    def stop_distance_m(self, speed_m_s: float) -> float:
        """Path length the rover covers from a WAIT decision to standstill."""
        v = abs(speed_m_s)
        return v * self.reaction_time_s + v * v / (2.0 * self.stop_decel_m_s2)


@dataclass(frozen=True)
class CollisionModel:
    """What the collision layer reads: its own ``[executive]`` keys (``executive``) and, by
    reference, the one vehicle model (``vehicle``: Dr, Do's floor, speed and yaw-rate
    limits) and the follower's tuning (``follower``: the rover drives as the follower
    drives it).  Nothing is copied: the rover's quantities below are read from those objects
    each time.  Any other attribute is the ``[executive]`` key of that name."""

    executive: ExecutiveParams
    vehicle: VehicleParams
    follower: FollowerParams

    @classmethod
    def of(cls, executive: ExecutiveParams | None = None, vehicle: VehicleParams | None = None,
           follower: FollowerParams | None = None) -> "CollisionModel":
        """The model of those objects (by reference), each defaulting to its table's defaults."""
        return cls(executive or ExecutiveParams(), vehicle or VehicleParams(), follower or FollowerParams())

    def __getattr__(self, name: str):
        executive = self.__dict__.get("executive")
        if executive is None or name.startswith("__") or name in type(self).__dict__:
            # (a property of the model that raised AttributeError itself lands here too)
            raise AttributeError(f"CollisionModel.{name} failed or does not exist")
        return getattr(executive, name)

    @property
    def rover_diameter_m(self) -> float:
        """Dr (m)."""
        return self.vehicle.rover_diameter_m

    @property
    def min_obstacle_diameter_m(self) -> float:
        """The floor of Do (m): a track's estimate is taken at least this large."""
        return self.vehicle.obstacle_diameter_m

    @property
    def rover_speed_m_s(self) -> float:
        """V_R (m/s): the cruise speed the follower drives at (the vehicle's limit)."""
        return self.vehicle.max_speed_m_s

    @property
    def retreat_speed_m_s(self) -> float:
        """Backing out of a band (m/s; 0: never retreat)."""
        return self.vehicle.max_reverse_speed_m_s

    @property
    def follower_decel_m_s2(self) -> float:
        """The follower's ramp into sharp vertices and the goal (m/s², the vehicle's limit)."""
        return self.vehicle.max_accel_m_s2

    @property
    def min_speed_m_s(self) -> float:
        """The follower's least speed while moving (m/s)."""
        return min(self.follower.min_speed_m_s, self.rover_speed_m_s)

    @property
    def turn_in_place_rad(self) -> float:
        """The follower turns in place beyond this heading error (rad)."""
        return self.follower.turn_in_place_rad

    @property
    def corner_angle_rad(self) -> float:
        """Path vertices turning by more than this are driven to and turned at (rad)."""
        return self.follower.corner_angle_rad

    @property
    def corner_yaw_rate_rad_s(self) -> float:
        """The rover turns at sharp vertices at this rate (rad/s, the vehicle's limit)."""
        return self.vehicle.max_yaw_rate_rad_s

    def obstacle_diameter_m(self, track_diameter_m: float) -> float:
        """Do: the track's estimate, at least ``min_obstacle_diameter_m``."""
        return max(float(track_diameter_m), self.min_obstacle_diameter_m)

    def clearance_m(self, do_m: float) -> float:
        """The paper's collision distance ``(Dr + Do) / 2`` (m)."""
        return 0.5 * (self.rover_diameter_m + do_m)

    def validate(self) -> None:
        self.executive.validate()
        self.vehicle.validate()
        self.follower.validate()
        require(self.min_speed_m_s > 0, "the follower's min_speed_m_s must be > 0 (the executive times passages on it)")
        require(self.side_act_within_s * self.rover_speed_m_s >= self.clearance_m(self.min_obstacle_diameter_m),
                "[executive] side_act_within_s * V_R must cover the clearance (Dr + Do) / 2, "
                "or the rover would enter the conflict before deciding to wait")
