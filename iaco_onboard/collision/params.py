"""The collision executive's parameters (``[executive]``); units in the names (m, s, rad).

Defaults suit the paper's setting (Li & Wang 2020, Section 3.2.1): Dr = Do = 1 m,
V_R = V_DO = 1 m/s, 1 m cells.  The rover's own quantities are not keys of this table:
:class:`CollisionModel` reads them by reference from the one vehicle model
(:class:`iaco_onboard.vehicle.VehicleParams`: Dr, the floor of Do) and the follower's
limits (:class:`iaco_onboard.follower.FollowerParams`: V_R, its ramps and turns).  The
clearance ``(Dr + Do) / 2`` and the band ``clearance + wait_margin_m`` are formed here only
(:meth:`CollisionModel.clearance_m`, :meth:`ExecutiveParams.band_m`).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..config import require
from ..follower import FollowerParams
from ..vehicle import VehicleParams


@dataclass(frozen=True)
class ExecutiveParams:
    """The ``[executive]`` keys (the rover's own size and limits are not among them: see
    :class:`CollisionModel`); defaults suit the paper's Dr = Do = 1 m, V_R = V_DO = 1 m/s, 1 m cells."""

    group_gap_m: float = 1.5               # shared cells farther apart along the path: new point
    along_min_m: float = 1.0               # a run this long (and parallel) is a Case 3 stretch
    along_max_angle_deg: float = 30.0
    side_act_within_s: float = 2.0         # WAIT only when the rover is this close (time) to C
    detour_act_within_s: float = 8.0       # DETOUR only when the meeting is this close
    min_obstacle_speed_m_s: float = 0.15   # slower tracks are stationary
    unknown_route_horizon_s: float = 5.0   # straight-line prediction length before a route is learned
    route_stale_m: float = 1.0             # track farther than this from its route: route ignored
    reverse_hypothesis_m: float = 0.0      # a track on no learned route this close to the rover may also turn back now
    wall_turn_min_seen_s: float = 1.0      # ...once followed this long (vehicle s): a fresh track's heading is a guess
    hidden_turn_seen_within_m: float = 1.5  # lost-route stand-ins not this close to the rover: the lidar would see it there
    turnaround_s: float = 3.0              # a route-less track that slowed to a stop after cruising is turning, not
                                           # stationary, for this long (0: off)
    sim_step_s: float = 0.05               # sampling of the window / frontal tests
    detour_margin_m: float = 0.0           # extra inflation of the blocked conflict area
    min_track_age_s: float = 0.3           # younger tracks only count for the clearance STOP
    min_stationary_age_s: float = 1.0      # a slow track is "stationary" only once seen this long
    wait_margin_m: float = 0.2             # a wait happens this far outside the route's clearance band
    passage_margin_m: float = 0.1          # the passage test wants the rover this far beyond the clearance
    stop_decel_m_s2: float = 1.0           # braking assumed when deciding where a WAIT stops the rover
    reaction_time_s: float = 0.25          # scan period + link latency before the rover starts braking
    start_accel_m_s2: float = 1.0          # acceleration assumed when the rover sets off after a wait
    detour_obstacle_block_m: float = 1.5   # the detour blocks the route this far around the obstacle
    corner_slowdown_s: float = 0.5         # backing out along the trail (corner_dwells), each sharp vertex costs this too
    retreat_margin_m: float = 0.5          # a retreat ends this far outside every band
    entry_hysteresis_m: float = 0.2        # entering the bands needs this much more than passage_margin_m
    stand_horizon_s: float = 4.0           # inside a band, standing is an option when clear this long
    detour_learn_s: float = 10.0           # a frontal detour waits for both route ends while the track is younger
    unlearned_route_behind_m: float = 10.0  # ...its route is taken to reach this far behind it
    detour_far_end_extend_m: float = 1.5   # ...and off the route's far end extended by this much
    retreat_hold_s: float = 1.0            # the retreat's end must stay clear this long after it
    least_bad_move_penalty_m: float = 0.2  # no clear way out: going on / backing out must beat standing by this
    corner_pause_s: float = 0.2            # extra time at each sharp vertex

    def validate(self) -> None:
        require(self.group_gap_m > 0, "group_gap_m must be > 0")
        require(self.along_min_m > 0, "along_min_m must be > 0")
        require(0 <= self.along_max_angle_deg < 90, "along_max_angle_deg must be in [0, 90)")
        require(self.detour_act_within_s >= self.side_act_within_s, "detour_act_within_s must be >= side_act_within_s")
        require(self.min_obstacle_speed_m_s >= 0, "min_obstacle_speed_m_s must be >= 0")
        require(self.unknown_route_horizon_s > 0, "unknown_route_horizon_s must be > 0")
        require(self.route_stale_m > 0, "route_stale_m must be > 0")
        require(self.reverse_hypothesis_m >= 0, "reverse_hypothesis_m must be >= 0")
        require(self.wall_turn_min_seen_s >= 0, "wall_turn_min_seen_s must be >= 0")
        require(self.hidden_turn_seen_within_m >= 0, "hidden_turn_seen_within_m must be >= 0")
        require(self.turnaround_s >= 0, "turnaround_s must be >= 0")
        require(self.least_bad_move_penalty_m >= 0, "least_bad_move_penalty_m must be >= 0")
        require(0 < self.sim_step_s <= 0.5, "sim_step_s must be in (0, 0.5]")
        require(self.detour_margin_m >= 0, "detour_margin_m must be >= 0")
        require(self.min_track_age_s >= 0, "min_track_age_s must be >= 0")
        require(self.min_stationary_age_s >= 0, "min_stationary_age_s must be >= 0")
        require(self.wait_margin_m >= 0, "wait_margin_m must be >= 0")
        require(self.passage_margin_m >= 0, "passage_margin_m must be >= 0")
        require(self.stop_decel_m_s2 > 0, "stop_decel_m_s2 must be > 0")
        require(self.reaction_time_s >= 0, "reaction_time_s must be >= 0")
        require(self.start_accel_m_s2 > 0, "start_accel_m_s2 must be > 0")
        require(self.detour_obstacle_block_m >= 0, "detour_obstacle_block_m must be >= 0")
        require(self.corner_slowdown_s >= 0, "corner_slowdown_s must be >= 0")
        require(self.retreat_margin_m >= 0, "retreat_margin_m must be >= 0")
        require(self.retreat_hold_s >= 0, "retreat_hold_s must be >= 0")
        require(self.corner_pause_s >= 0, "corner_pause_s must be >= 0")
        require(self.stand_horizon_s >= 0, "stand_horizon_s must be >= 0")
        require(self.entry_hysteresis_m >= 0, "entry_hysteresis_m must be >= 0")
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
    limits) and the follower's limits (``follower``: the rover drives as the follower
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
