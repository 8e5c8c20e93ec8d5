"""Ground truth and the ``--report`` JSON.

What the sim knows and the planner cannot see, accumulated every physics step:

* ``collisions``: contact *episodes* — a contact with one object that persists over
  consecutive steps is one entry ``{object, kind, t_start_s, t_end_s, position_xy_m (rover
  centre at the first step), contact_point_xy_m, max_penetration_m, steps, rover_speed_m_s,
  rover_closing_m_s}``; every step's contact is counted.  The last two are taken at the
  first step: the rover's signed speed (negative: reversing), and the part of its velocity
  that points at the contact point (m/s; positive: the rover was moving into what it
  touched, negative: away from it, e.g. backing off an obstacle that caught it up).
* ``min_clearance_m``: per moving obstacle, the minimum over the run of centre distance
  minus (Dr + Do)/2 (negative = overlap), the raw centre distance and when; plus
  ``min_static_clearance_m`` (rover edge to nearest box).
* ``distance_m`` (odometer), ``time_to_goal_s`` (from the first accepted setpoint to the
  first step with the rover centre within ``goal_tolerance_m`` of the goal; null if never),
  ``failsafe_events``, setpoint counters, ``sim_time_s``, ``wall_time_s``,
  ``real_time_factor``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path


def _num(x: float | None, nd: int = 6):
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), nd)


def closing_speed_m_s(rover_xy, rover_yaw_rad: float, speed_m_s: float, point_xy) -> float:
    """The rover's velocity (``speed_m_s`` along its heading; negative: reversing) projected on
    the direction from its centre to ``point_xy`` (m/s; 0 when the point is the centre)."""
    dx, dy = float(point_xy[0]) - float(rover_xy[0]), float(point_xy[1]) - float(rover_xy[1])
    d = math.hypot(dx, dy)
    if d < 1e-9:
        return 0.0
    return float(speed_m_s) * (math.cos(rover_yaw_rad) * dx + math.sin(rover_yaw_rad) * dy) / d


class GroundTruth:
    def __init__(self, obstacle_names: list[str], obstacle_diameters_m: list[float], rover_diameter_m: float,
                 goal_xy_m: tuple[float, float], goal_tolerance_m: float):
        self.names = list(obstacle_names)
        self.touch_m = [(rover_diameter_m + d) / 2.0 for d in obstacle_diameters_m]
        self.goal = goal_xy_m
        self.tol = goal_tolerance_m
        self.collisions: list[dict] = []
        self.contact_steps = 0
        self._open: dict[str, dict] = {}
        self.min_clear = {n: {"clearance_m": math.inf, "center_distance_m": math.inf, "t_s": None}
                          for n in self.names}
        self.min_static_clearance_m = math.inf
        self.goal_reached_at_s: float | None = None
        self.stopped_at_goal_since_s: float | None = None

    def update(self, t_s: float, rover_xy, rover_yaw_rad: float, speed_m_s: float, contacts, center_distances,
               static_clearance_m) -> None:
        # contacts -> episodes
        seen = set()
        for c in contacts:
            self.contact_steps += 1
            seen.add(c.body)
            ep = self._open.get(c.body)
            if ep is None:
                ep = {"object": c.body, "kind": c.kind, "t_start_s": t_s, "t_end_s": t_s,
                      "position_xy_m": [round(float(rover_xy[0]), 4), round(float(rover_xy[1]), 4)],
                      "contact_point_xy_m": [round(c.point_xy_m[0], 4), round(c.point_xy_m[1], 4)],
                      "max_penetration_m": c.penetration_m, "steps": 0,
                      "rover_speed_m_s": round(float(speed_m_s), 4),   # as the contact began
                      "rover_closing_m_s": round(closing_speed_m_s(rover_xy, rover_yaw_rad, speed_m_s,
                                                                   c.point_xy_m), 4)}
                self._open[c.body] = ep
                self.collisions.append(ep)
            ep["t_end_s"] = t_s
            ep["steps"] += 1
            ep["max_penetration_m"] = max(ep["max_penetration_m"], c.penetration_m)
        for k in [k for k in self._open if k not in seen]:
            del self._open[k]
        for i, n in enumerate(self.names):
            d = float(center_distances[i])
            m = self.min_clear[n]
            if d - self.touch_m[i] < m["clearance_m"]:
                m.update(clearance_m=d - self.touch_m[i], center_distance_m=d, t_s=t_s)
        self.min_static_clearance_m = min(self.min_static_clearance_m, static_clearance_m)
        at_goal = math.hypot(rover_xy[0] - self.goal[0], rover_xy[1] - self.goal[1]) <= self.tol
        if at_goal and self.goal_reached_at_s is None:
            self.goal_reached_at_s = t_s
        if at_goal and abs(speed_m_s) < 0.05:
            if self.stopped_at_goal_since_s is None:
                self.stopped_at_goal_since_s = t_s
        else:
            self.stopped_at_goal_since_s = None

    def to_dict(self, **extra) -> dict:
        """The report body; ``extra`` (sim time, counters, …) is merged in."""
        first = extra.get("first_setpoint_s")
        ttg = None
        if self.goal_reached_at_s is not None:
            ttg = self.goal_reached_at_s - (first or 0.0)
        cols = []
        for ep in self.collisions:
            e = dict(ep)
            e["t_start_s"] = _num(e["t_start_s"])
            e["t_end_s"] = _num(e["t_end_s"])
            e["max_penetration_m"] = _num(e["max_penetration_m"])
            cols.append(e)
        out = {
            "reached_goal": self.goal_reached_at_s is not None,
            "collisions": cols,
            "contact_steps": self.contact_steps,
            "min_clearance_m": {n: {"clearance_m": _num(m["clearance_m"]),
                                    "center_distance_m": _num(m["center_distance_m"]),
                                    "touch_distance_m": self.touch_m[i], "t_s": _num(m["t_s"])}
                                for i, (n, m) in enumerate(self.min_clear.items())},
            "min_static_clearance_m": _num(self.min_static_clearance_m),
            "time_to_goal_s": _num(ttg),
            "goal_reached_at_sim_s": _num(self.goal_reached_at_s),
        }
        for k, v in extra.items():
            out[k] = _num(v) if isinstance(v, float) else v
        return out


def write_report(path: "str | Path", report: dict) -> None:
    """Write atomically (tmp + rename) so a reader never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=2, sort_keys=False) + "\n")
    os.replace(tmp, path)
