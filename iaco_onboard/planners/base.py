"""The planner contract: ``plan(grid, start, goal, ...) -> PlanResult`` (pure core).

Modelled on Nav2's GlobalPlanner and its typed exceptions, but returned as a status rather
than raised, so a caller (the onboard runtime) can branch on it without try/except.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable, Sequence

import numpy as np

from ..grid import Cell, MoveRule, OccupancyGrid, path_length_cells


class PlanStatus(str, Enum):
    OK = "ok"
    START_OCCUPIED = "start_occupied"
    GOAL_OCCUPIED = "goal_occupied"
    OUT_OF_BOUNDS = "out_of_bounds"
    NO_PATH = "no_path"
    TIMEOUT = "timeout"


@dataclass(frozen=True)
class IterationRecord:
    """One colony iteration: lengths in cells (``inf`` where no ant arrived)."""

    iteration: int
    best_so_far: float
    iteration_best: float
    iteration_mean: float
    ants_arrived: int
    ants_discarded: int
    rho: float

    def as_dict(self) -> dict:
        def f(v: float):
            return None if not math.isfinite(v) else round(v, 6)
        return {
            "iteration": self.iteration,
            "best_so_far": f(self.best_so_far),
            "iteration_best": f(self.iteration_best),
            "iteration_mean": f(self.iteration_mean),
            "ants_arrived": self.ants_arrived,
            "ants_discarded": self.ants_discarded,
            "rho": round(self.rho, 6),
        }


@dataclass(frozen=True)
class PlanResult:
    """What every planner returns. ``path`` is a list of (row, col) from start to goal
    (empty unless ``status`` is OK, or TIMEOUT with a best-so-far path); ``length`` in
    cells; ``first_best_iteration`` is the 1-based iteration at which the final best
    length was first reached (0 for non-iterative planners)."""

    status: PlanStatus
    path: tuple[Cell, ...] = ()
    length: float = math.inf
    message: str = ""
    iterations: int = 0
    first_best_iteration: int = 0
    history: tuple[IterationRecord, ...] = ()
    time_s: float = 0.0
    planner: str = ""
    extras: dict = field(default_factory=dict, compare=False)

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK

    def path_cells(self, grid: OccupancyGrid) -> list[int]:
        return [grid.cell_number(c) for c in self.path]


def check_endpoints(grid: OccupancyGrid, start: Cell, goal: Cell, planner: str) -> PlanResult | None:
    """The shared input checks; returns a failed result naming the cell, or None."""
    for label, cell in (("start", start), ("goal", goal)):
        if not grid.in_bounds(cell):
            return PlanResult(PlanStatus.OUT_OF_BOUNDS,
                              message=f"{label} {tuple(cell)} outside the {grid.rows}x{grid.cols} grid",
                              planner=planner)
    if grid.occupied[start]:
        return PlanResult(PlanStatus.START_OCCUPIED, message=f"start {tuple(start)} is an obstacle cell", planner=planner)
    if grid.occupied[goal]:
        return PlanResult(PlanStatus.GOAL_OCCUPIED, message=f"goal {tuple(goal)} is an obstacle cell", planner=planner)
    return None


def as_cell(value: Sequence[int], label: str) -> Cell:
    try:
        r, c = value
        if int(r) != r or int(c) != c:
            raise ValueError
        return (int(r), int(c))
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be a (row, col) pair of integers, got {value!r}") from None


@dataclass
class Termination:
    """A composable stop condition (after OMPL's PlannerTerminationCondition): a wall-time
    budget, a cancel callback, both optional.  ``clock`` is injectable for tests."""

    budget_s: float | None = None
    cancel: Callable[[], bool] | None = None
    clock: Callable[[], float] = time.perf_counter
    _t0: float = field(default=0.0, init=False)

    def start(self) -> "Termination":
        self._t0 = self.clock()
        return self

    def elapsed_s(self) -> float:
        return self.clock() - self._t0

    def should_stop(self) -> bool:
        if self.budget_s is not None and self.elapsed_s() >= self.budget_s:
            return True
        return bool(self.cancel and self.cancel())


def result_from_path(path: Sequence[Cell], planner: str, t0: float, **kw) -> PlanResult:
    path = tuple((int(r), int(c)) for r, c in path)
    return PlanResult(PlanStatus.OK, path=path, length=path_length_cells(path),
                      time_s=time.perf_counter() - t0, planner=planner, **kw)
