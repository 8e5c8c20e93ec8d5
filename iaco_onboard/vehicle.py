"""The rover as the planner models it: one ``[vehicle]`` table, one object.

Every layer that needs the rover's size or limits (follower, executive, safety, evasion)
reads this one object by reference; no layer keeps its own copy of Dr, Do or a speed
limit.  Units: metres, seconds, radians.
"""

from __future__ import annotations

from dataclasses import dataclass

from .config import knob, require

#: How the rover steers: "skid" turns in place, "ackermann" is car-like.
STEERING_MODELS = ("skid", "ackermann")


@dataclass(frozen=True)
class VehicleParams:
    """The rover as the planner models it (Dr, limits)."""

    rover_diameter_m: float = knob(1.0, "Dr; a scenario's [mission] rover_diameter_m overrides it")
    max_speed_m_s: float = knob(1.0, "V_R: top forward speed")
    max_yaw_rate_rad_s: float = knob(1.5, "top yaw rate")
    max_accel_m_s2: float = knob(0.5, "the follower's acceleration and braking towards corners and the goal")
    obstacle_diameter_m: float = knob(1.0, "Do assumed for a track whose estimate is smaller")
    max_reverse_speed_m_s: float = knob(0.5, "top reverse speed (backing out of a route's band); 0 = never reverse")
    steering: str = knob("skid", '"skid": turns in place; "ackermann": car-like, never turns in place')
    min_turn_radius_m: float = knob(0.5, "ackermann: the tightest turn of the rover's centre")

    def validate(self) -> None:
        require(self.rover_diameter_m > 0, "rover_diameter_m must be > 0")
        require(self.max_speed_m_s > 0, "max_speed_m_s must be > 0")
        require(self.max_yaw_rate_rad_s > 0, "max_yaw_rate_rad_s must be > 0")
        require(self.max_accel_m_s2 > 0, "max_accel_m_s2 must be > 0")
        require(self.obstacle_diameter_m > 0, "obstacle_diameter_m must be > 0")
        require(self.max_reverse_speed_m_s >= 0, "max_reverse_speed_m_s must be >= 0")
        require(self.steering in STEERING_MODELS, f"steering must be one of {', '.join(STEERING_MODELS)}, "
                f"got {self.steering!r}")
        require(self.min_turn_radius_m > 0, "min_turn_radius_m must be > 0")
        require(self.steering != "ackermann" or self.max_reverse_speed_m_s > 0,
                "an ackermann rover needs max_reverse_speed_m_s > 0 (it backs round where a turn is too tight)")
