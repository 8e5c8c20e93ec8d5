"""The rover as the planner models it: one ``[vehicle]`` table, one object.

Every layer that needs the rover's size or limits (follower, executive, safety, evasion)
reads this one object by reference; no layer keeps its own copy of Dr, Do or a speed
limit.  Units: metres, seconds, radians.
"""

from __future__ import annotations

from dataclasses import dataclass

from .config import require

#: How the rover steers: "skid" turns in place, "ackermann" is car-like.
STEERING_MODELS = ("skid", "ackermann")


@dataclass(frozen=True)
class VehicleParams:
    """The rover as the planner models it (Dr, limits)."""

    rover_diameter_m: float = 1.0
    max_speed_m_s: float = 1.0
    max_yaw_rate_rad_s: float = 1.5
    max_accel_m_s2: float = 0.5
    obstacle_diameter_m: float = 1.0   # Do assumed when a track's estimate is smaller
    max_reverse_speed_m_s: float = 0.5  # backing out of a band (RETREAT); 0 = never reverse
    steering: str = "skid"               # "skid": turns in place; "ackermann": car-like, never turns in place
    min_turn_radius_m: float = 0.5       # ackermann: the tightest turn of the rover's centre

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
