"""Improved Ant Colony Optimization of Li & Wang 2020 (MBE 17(6)), pure core: numpy + stdlib.

Every mechanism of Sections 3.1 and 4 is a switch of :class:`IacoParams`, for ablation; the
colony itself is the shared engine in :mod:`.colony` (compiled with numba when installed,
plain numpy otherwise: ``engine``).  Lengths are in cells.

How the paper's terse parts are read here
-----------------------------------------
* **Eq 6, adaptive volatility.**  ``rho(1) = rho_max`` (the paper: "set to a maximum value
  in the initial time"; we take ``rho_max = 0.9`` = c x 1, one step of Eq 6 below the
  degenerate rho = 1 that would erase all pheromone), then ``rho(t) = max(c rho(t-1),
  rho_min)`` with c = 0.9, rho_min = 0.1: rho reaches its floor at iteration 22.
* **Eq 7, state transition with fitness factor.**  At node i an ant draws its next node j
  by roulette over the q candidate moves ("connecting lines", the ``ij`` sub-intervals:
  the legal, not-yet-visited neighbours of i) with weight
  ``tau_ij^alpha * eta_ij^beta * f_ij``.  eta_ij = 1 / d(j, E), d the Euclidean distance
  in cells between cell centres.  ``f_ij = 1 / (d_ij + d(j, E))`` is the fitness of the
  sub-interval solution "step to j, then straight to the end point" (d_ij = 1 or sqrt 2):
  the shorter the best solution that this sub-interval still allows, the fitter.  The two
  normalisations of Eq 7 (over the tabu-filtered neighbours and over the q sub-intervals)
  are common to all candidates of one ant at one node, so the roulette over the product
  is exactly the roulette over the raw weights.  The factor's effect: it separates
  diagonal from orthogonal steps, which eta alone (a function of j only) does not.
* **Eqs 8-10, rank-weighted update over sorted ants.**  Arrived ants are sorted,
  ``L1 <= L2 <= ...``; with ``phi_w = (L_av - L_phi) / (L_av - L_1)`` clipped at 0 (1 for
  the iteration best, falling linearly to 0 at the mean length; we read the paper's "L_k,
  the k-th ant" as the best ant of the cycle, the only reading that keeps phi_w in [0, 1]),
  ant phi deposits ``(1 + phi_w) * Q / L_phi`` on every move it made (``rank_bonus``, the
  default: Eq 9 sums over all m ants, the better-than-average ones weigh up to twice).
  ``rank_bonus = False`` is the stricter reading ``phi_w * Q / L_phi`` (only ants better
  than the mean deposit); measured on the 20x20 maps it over-concentrates the colony
  (30-60 % of seeds at the optimum instead of 85-100 %).  When ``L_av == L_1`` (every
  arrived ant equally long) all phi_w are 1.
* **Elite selection.**  Beyond the ranked deposits, the best-so-far path (an ant's or a
  crossover child's) receives ``elite_weight * Q / L_best`` every iteration (elitist AS;
  ``elite_weight = 0.25``: heavier elitism converges into the wrong corridor more often,
  see docs/design/planner-speed.md).
* **Deadlocked ants (Section 3.1).**  An ant with no legal, unvisited neighbour (U-trap) is
  discarded and counted (``IterationRecord.ants_discarded``).  With the flag off it
  restarts from S with an empty tabu list (the colony pays the time instead).
* **Node crossover (Section 4.4).**  The best-so-far path is crossed with each of the
  ``crossover_paths`` (10) best distinct paths of the iteration ("some of the better paths"): between consecutive shared
  nodes the shorter sub-path is kept; loops are cut.  A shorter child becomes best-so-far.
  For speed (numpy engine), a pair is not crossed in Python when the result is known in advance: (a) a
  vectorised pre-filter finds, for all candidate paths at once, whether any segment between
  consecutive shared nodes is shorter on the other path (if none is, the child is the best
  path itself); (b) a path already crossed with the *same* best-so-far path in an earlier
  iteration is not crossed again (same inputs, same child).  Neither changes any result:
  the outcome is the same as crossing every pair (checked by the tests).
* **Crossover timing.**  Step 8 performs the crossover every iteration, Section 4.4 "when
  the colony stagnates"; ``crossover_every_iteration`` (default True) picks Step 8.
* **Initial pheromone** ``tau0`` is not given by the paper.  We use 1e4 (deposits are
  ~Q/L = 0.03): with rho starting at 0.9 the initial level is gone within ~15 iterations
  anyway, and a high start delays the lock-in on the first corridor found (tau0 = 1 put
  0-30 % of seeds at the optimum; 1e3 vs 1e4: docs/design/planner-speed.md).
* **Walk shortcut** (``prune_paths``, beyond the paper, on by default).  Before an arrived
  ant is ranked, its walk is shortened: from each node it jumps to the latest later node of
  the walk that is one legal move away (a sub-walk of two or more steps replaced by one
  step; never longer, loops included).  It is the node crossover of a path with itself at
  distance one, and it ranks ants by the corridor they found rather than by their detours
  inside it, which is what the Euclidean eta gets wrong around U-traps.  Ants deposit on
  the shortened walk.

Termination: ``iterations`` caps the loop; ``plan(..., termination=...)`` takes any
:class:`.base.StopCondition` composed with ``|`` (OMPL-style: ``TimeBudget(s)`` -> TIMEOUT
with the best-so-far path, ``IterationBudget(n)``, ``NoImprovement(k)`` -> stops once k
iterations in a row did not shorten the best path, a cancel callback), checked before every
iteration; ``time_budget_s`` / ``stop_after_stagnant`` are the same conditions as params.

Beyond the paper (off by default): ``smooth`` (line-of-sight shortening, see
:mod:`.smoothing`; the waypoints go to ``PlanResult.extras``), ``time_budget_s`` (status
TIMEOUT with the best-so-far path), ``stop_after_stagnant``, and ``heuristic``:
``"euclidean"`` (default, the paper's eta = 1 / Euclidean distance to E) or ``"geodesic"``:
one Dijkstra from E under the move rule gives the exact path distance d(.) and
``eta_ij = 1 / (1 + d_ij + d(j) - d(i))`` (1 on every step of some shortest path, down to
~0.26 for a step straight back; cells cut off from E get eta = 0).  On large maps 1 / d(j)
barely separates neighbours ((d / (d + 1))**beta ~ 1 at d ~ 100), the ants random-walk into
their own tabu list and are discarded as deadlocked; the geodesic eta keeps them on course.
It makes the colony lean on an exact distance field (it costs one Dijkstra per solve and
makes IACO much closer to an exact planner), so ``iaco-plan`` and the onboard planner keep the
paper's Euclidean eta by default (only ``iaco-plan``'s ``[iaco]`` table can switch it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import knob, require
from ..grid import Cell, MoveRule, OccupancyGrid
from . import accel, colony
from .base import PlanResult, StopCondition


@dataclass(frozen=True)
class IacoParams:
    """IACO parameters; the defaults are the paper's Step 1 (M, alpha, beta, Q, N_max, c)."""

    ants: int = knob(50, "M: ants per iteration")
    iterations: int = knob(100, "N_max: iterations at most")
    alpha: float = knob(1.0, "pheromone exponent (Eq 7)")
    beta: float = knob(5.0, "heuristic exponent (Eq 7)")
    q: float = knob(1.0, "Q: pheromone deposit constant (Eq 9)")
    tau0: float = 10000.0
    c: float = knob(0.9, "volatility decay factor (Eq 6)")
    rho_max: float = 0.9
    rho_min: float = knob(0.1, "volatility floor (Eq 6)")
    rho_fixed: float = 0.5          # used only when adaptive_rho is off
    elite_weight: float = 0.25
    rank_bonus: bool = True
    crossover_paths: int = 10
    crossover_every_iteration: bool = True
    prune_paths: bool = True
    # mechanism switches (ablation)
    adaptive_rho: bool = True
    fitness_factor: bool = True
    rank_weighting: bool = True
    elite: bool = True
    discard_deadlocked: bool = True
    crossover: bool = True
    # beyond the paper, off by default
    smooth: bool = False
    time_budget_s: float = 0.0      # 0 = no budget
    stop_after_stagnant: int = 0    # 0 = off
    heuristic: str = "euclidean"    # "geodesic": exact distance-to-goal eta (beyond the paper)
    engine: str = knob("auto", '"auto" (compiled when numba is installed) | "compiled" | "numpy"')
    seed: int | None = None

    def validate(self) -> None:
        require(self.ants >= 1, f"ants must be >= 1, got {self.ants}")
        require(self.iterations >= 1, f"iterations must be >= 1, got {self.iterations}")
        require(self.alpha >= 0 and self.beta >= 0, "alpha and beta must be >= 0")
        require(self.q > 0 and self.tau0 > 0, "q and tau0 must be > 0")
        require(0 < self.c < 1, f"c must be in (0, 1), got {self.c}")
        require(0 < self.rho_min <= self.rho_max < 1, "need 0 < rho_min <= rho_max < 1")
        require(0 < self.rho_fixed < 1, "rho_fixed must be in (0, 1)")
        require(self.elite_weight >= 0, "elite_weight must be >= 0")
        require(self.crossover_paths >= 1, "crossover_paths must be >= 1")
        require(self.time_budget_s >= 0, "time_budget_s must be >= 0")
        require(self.stop_after_stagnant >= 0, "stop_after_stagnant must be >= 0")
        require(self.heuristic in colony.HEURISTICS,
                f"heuristic must be one of {', '.join(colony.HEURISTICS)}, got {self.heuristic!r}")
        require(self.engine in accel.ENGINES, f"engine must be one of {', '.join(accel.ENGINES)}, got {self.engine!r}")

    def settings(self) -> colony.ColonySettings:
        return colony.ColonySettings(
            ants=self.ants, iterations=self.iterations, alpha=self.alpha, beta=self.beta, q=self.q,
            tau0=self.tau0, adaptive_rho=self.adaptive_rho, rho_max=self.rho_max, rho_min=self.rho_min,
            c=self.c, rho=self.rho_fixed, fitness_factor=self.fitness_factor,
            rank_weighting=self.rank_weighting, rank_bonus=self.rank_bonus, elite=self.elite, elite_weight=self.elite_weight,
            discard_deadlocked=self.discard_deadlocked, crossover=self.crossover,
            crossover_paths=self.crossover_paths, prune_paths=self.prune_paths, crossover_every_iteration=self.crossover_every_iteration, stop_after_stagnant=self.stop_after_stagnant,
            heuristic=self.heuristic, engine=self.engine, name="iaco")


#: The mechanism switches, for ablation loops.
MECHANISMS = ("adaptive_rho", "fitness_factor", "rank_weighting", "elite", "discard_deadlocked", "crossover")


def plan(grid: OccupancyGrid, start: Cell, goal: Cell, rule: "MoveRule | str" = MoveRule.CORNERCUT,
         params: IacoParams = IacoParams(), rng: "np.random.Generator | int | None" = None,
         termination: StopCondition | None = None) -> PlanResult:
    """IACO start->goal path under ``rule``.  ``rng``: a Generator, a seed, or None (then
    ``params.seed``); the same seed gives the same result per engine.  ``termination``: a
    :class:`.base.StopCondition` (e.g. ``TimeBudget(0.05) | NoImprovement(20)``), checked
    before each iteration, with ``params.time_budget_s`` / ``stop_after_stagnant`` added."""
    return colony.plan_with_params(grid, start, goal, rule, params, rng, termination)
