"""The mission part of a scenario file: what the planner may know before it starts.

A scenario TOML has two top-level tables:

* ``[mission]`` — map file (path relative to the scenario file), resolution, rover
  diameter Dr and goal.  Read by both the sim and ``iaco-onboard --scenario``.
* ``[world]`` — the sim's ground truth (rover spawn pose, limits, lidar, moving
  obstacles).  Parsed and validated only by :mod:`sim.scenario`; the planner never reads
  it, so it must discover moving obstacles through its sensor.

Goal: exactly one of ``goal_xy_m = [x, y]`` (map frame) or ``goal_cell = N`` (paper cell
number, Eq 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .config import ConfigError, from_dict, read_toml, require
from .grid import OccupancyGrid
from .maps import MapFormatError, load_map

KNOWN_TABLES = ("mission", "world")


@dataclass(frozen=True)
class MissionSpec:
    map: str
    resolution_m: float = 1.0
    rover_diameter_m: float = 1.0
    goal_xy_m: tuple[float, float] | None = None
    goal_cell: int | None = None
    name: str = ""

    def validate(self) -> None:
        require(self.resolution_m > 0, f"resolution_m must be > 0, got {self.resolution_m}")
        require(self.rover_diameter_m > 0, f"rover_diameter_m must be > 0, got {self.rover_diameter_m}")
        require((self.goal_xy_m is None) != (self.goal_cell is None),
                "give exactly one of goal_xy_m or goal_cell")


@dataclass(frozen=True)
class Mission:
    """A loaded mission: the spec, the map path resolved, the (un-inflated) grid and the
    goal in the map frame (m)."""

    spec: MissionSpec
    map_path: Path
    grid: OccupancyGrid
    goal_xy_m: tuple[float, float]
    source: Path


def read_scenario_tables(path: "str | Path") -> dict:
    """The raw TOML of a scenario, with the top-level tables checked."""
    data = read_toml(path)
    unknown = sorted(set(data) - set(KNOWN_TABLES))
    if unknown:
        raise ConfigError(f"{path}: unknown top-level key(s) {', '.join(unknown)} (expected [mission] and [world])")
    if "mission" not in data:
        raise ConfigError(f"{path}: missing [mission] table")
    return data


def load_mission(path: "str | Path") -> Mission:
    """Load and check the mission part of a scenario file (map readable, goal on a free
    cell inside the map)."""
    path = Path(path)
    data = read_scenario_tables(path)
    spec = from_dict(MissionSpec, data["mission"], f"{path}: [mission]")
    map_path = (path.parent / spec.map).resolve() if not Path(spec.map).is_absolute() else Path(spec.map)
    try:
        grid = load_map(map_path, spec.resolution_m)
    except MapFormatError as exc:
        raise ConfigError(f"{path}: [mission].map: {exc}") from None
    if spec.goal_cell is not None:
        try:
            goal = grid.number_center_xy(spec.goal_cell)
        except ValueError as exc:
            raise ConfigError(f"{path}: [mission].goal_cell: {exc}") from None
    else:
        goal = spec.goal_xy_m
        if not grid.in_bounds(grid.xy_to_cell(*goal)):
            raise ConfigError(f"{path}: [mission].goal_xy_m {goal} is outside the map "
                              f"(0..{grid.size_m[0]} x 0..{grid.size_m[1]} m from origin {grid.origin_xy_m})")
    if not grid.is_free(grid.xy_to_cell(*goal)):
        raise ConfigError(f"{path}: [mission] goal {goal} lies in an obstacle cell {grid.xy_to_cell(*goal)}")
    return Mission(spec, map_path, grid, (float(goal[0]), float(goal[1])), path)
