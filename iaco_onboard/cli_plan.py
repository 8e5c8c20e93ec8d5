"""``iaco-plan``: plan one start->goal path on a map file and report it.

    iaco-plan MAP [--start R,C] [--goal R,C] [--planner iaco|aco|astar]
              [--rule cornercut|nosqueeze|strict|4conn] [--seed N] [--config FILE]
              [--smooth] [--json] [--plot OUT.png]

MAP is a literature 0/1 text map (its header may supply start/goal), a Moving AI ``.map``
or a ROS map_server ``.yaml``.  ``--config`` is a TOML file with optional ``[iaco]`` and
``[aco]`` tables (see ``configs/planner.toml``); unknown tables or keys are rejected.

Exit codes: 0 a path (status ok, or timeout with a best-so-far path); 2 bad input (one line
on stderr); 3 no path.  Lengths are in cells; ``time_s`` is wall time in seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Sequence

from .config import ConfigError, from_dict, read_toml
from .grid import MoveRule, OccupancyGrid, validate_path
from .maps import MapFormatError, load_literature, load_map
from .planners.base import PlanResult, PlanStatus

EXIT_OK, EXIT_BAD_INPUT, EXIT_NO_PATH = 0, 2, 3


class BadInput(Exception):
    """Anything the user must fix; main() prints it as one line and exits 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse's default is usage + line)
        raise BadInput(message)


def _cell(text: str) -> tuple[int, int]:
    try:
        r, c = (int(v) for v in text.replace(" ", "").split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected R,C (two integers), got {text!r}") from None
    return (r, c)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="iaco-plan", description="Plan a grid path with IACO (Li & Wang 2020), classic ACO or A*.")
    p.add_argument("map", type=Path, help="map file: literature .txt, Moving AI .map, or ROS .yaml")
    p.add_argument("--start", type=_cell, help="start cell R,C (row 0 = top); default: the map header's")
    p.add_argument("--goal", type=_cell, help="goal cell R,C; default: the map header's")
    p.add_argument("--planner", choices=("iaco", "aco", "astar"), default="iaco")
    p.add_argument("--rule", choices=[m.value for m in MoveRule], default="cornercut",
                   help="diagonal-move rule (cornercut reproduces the paper)")
    p.add_argument("--seed", type=int, help="seed for the colony's numpy Generator (default: config seed, else 0)")
    p.add_argument("--config", type=Path, help="TOML file with [iaco] / [aco] tables")
    p.add_argument("--smooth", action="store_true", help="add line-of-sight shortened waypoints (beyond the paper)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--plot", type=Path, metavar="OUT.png", help="write map+path and convergence plot")
    return p


def load_params(planner: str, config: Path | None):
    """The planner's params dataclass from ``config`` (or defaults)."""
    from .planners import aco, iaco
    cls = {"iaco": iaco.IacoParams, "aco": aco.AcoParams}.get(planner)
    if cls is None:
        return None
    if config is None:
        return cls()
    data = read_toml(config)
    extra = sorted(set(data) - {"iaco", "aco"})
    if extra:
        raise ConfigError(f"{config}: unknown table(s) {', '.join(extra)} (expected [iaco], [aco])")
    return from_dict(cls, data.get(planner, {}), f"{config}: [{planner}]")


def load_grid(path: Path) -> tuple[OccupancyGrid, tuple | None, tuple | None]:
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml", ".map"):
        return load_map(path), None, None
    lit = load_literature(path)
    return lit.grid, lit.start, lit.goal


def run_planner(planner: str, grid: OccupancyGrid, start, goal, rule: str, params, seed: int | None,
                smooth: bool) -> PlanResult:
    from .planners import aco, astar, iaco
    if planner == "astar":
        result = astar.plan(grid, start, goal, rule)
        if smooth:
            from .planners.smoothing import attach_waypoints
            result = attach_waypoints(grid, result)
        return result
    if seed is not None:
        params = dataclasses.replace(params, seed=seed)
    elif params.seed is None:
        params = dataclasses.replace(params, seed=0)  # reproducible by default
    if smooth:
        params = dataclasses.replace(params, smooth=True)
    mod = iaco if planner == "iaco" else aco
    return mod.plan(grid, start, goal, rule, params)


def result_dict(result: PlanResult, grid: OccupancyGrid, args, start, goal, seed) -> dict:
    def num(v: float):
        return None if not math.isfinite(v) else round(v, 6)
    out = {
        "status": result.status.value,
        "message": result.message,
        "planner": result.planner or args.planner,
        "rule": args.rule,
        "map": str(args.map),
        "start": list(start),
        "goal": list(goal),
        "seed": seed,
        "length": num(result.length),
        "path_rc": [list(c) for c in result.path],
        "path_cells": result.path_cells(grid),
        "first_best_iteration": result.first_best_iteration,
        "iterations": result.iterations,
        "time_s": round(result.time_s, 6),
        "history": [h.as_dict() for h in result.history],
    }
    if "waypoints" in result.extras:
        out["waypoints_rc"] = [list(c) for c in result.extras["waypoints"]]
        out["waypoints_cells"] = [grid.cell_number(c) for c in result.extras["waypoints"]]
        out["waypoints_length"] = num(result.extras["waypoints_length"])
    return out


def format_text(d: dict) -> str:
    lines = [f"status: {d['status']}" + (f" ({d['message']})" if d["message"] else ""),
             f"planner: {d['planner']}  rule: {d['rule']}  seed: {d['seed']}",
             f"length: {d['length']} cells"]
    if d["path_rc"]:
        lines.append("path (cell numbers, Eq 1): " + " ".join(str(n) for n in d["path_cells"]))
        lines.append("path (row, col): " + " ".join(f"({r},{c})" for r, c in d["path_rc"]))
    if "waypoints_rc" in d:
        lines.append(f"waypoints ({d['waypoints_length']} cells): " + " ".join(f"({r},{c})" for r, c in d["waypoints_rc"]))
    lines.append(f"first best iteration: {d['first_best_iteration']} of {d['iterations']}")
    lines.append(f"time: {d['time_s'] * 1000:.1f} ms")
    return "\n".join(lines)


def plot(result: PlanResult, grid: OccupancyGrid, start, goal, out: Path, title: str) -> None:
    """Map + path (like the paper's Fig 10) and the convergence curve (like Fig 11)."""
    import matplotlib  # lazy: the pure core never imports it
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    has_hist = bool(result.history)
    fig, axes = plt.subplots(1, 2 if has_hist else 1, figsize=(11 if has_hist else 5.5, 5))
    ax = axes[0] if has_hist else axes
    ax.imshow(grid.occupied, cmap="gray_r", interpolation="nearest", vmin=0, vmax=1.6)
    ax.set_xticks([x - 0.5 for x in range(grid.cols + 1)], minor=True)
    ax.set_yticks([y - 0.5 for y in range(grid.rows + 1)], minor=True)
    if max(grid.shape) <= 60:
        ax.grid(which="minor", color="0.8", linewidth=0.4)
    ax.tick_params(which="minor", length=0)
    if result.path:
        rr = [p[0] for p in result.path]
        cc = [p[1] for p in result.path]
        ax.plot(cc, rr, "-", color="tab:red", linewidth=2, label=f"path {result.length:.4f}")
    if "waypoints" in result.extras:
        w = result.extras["waypoints"]
        ax.plot([p[1] for p in w], [p[0] for p in w], "--o", color="tab:blue", markersize=3,
                label=f"smoothed {result.extras['waypoints_length']:.4f}")
    ax.plot(start[1], start[0], "s", color="tab:green", markersize=8, label="start")
    ax.plot(goal[1], goal[0], "*", color="tab:orange", markersize=12, label="goal")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=7)
    if has_hist:
        ax2 = axes[1]
        its = [h.iteration for h in result.history]
        ax2.plot(its, [h.best_so_far for h in result.history], label="best so far")
        ax2.plot(its, [h.iteration_best for h in result.history], ".", markersize=3, label="iteration best")
        ax2.plot(its, [h.iteration_mean for h in result.history], linewidth=0.8, label="iteration mean")
        ax2.set_xlabel("iteration")
        ax2.set_ylabel("path length (cells)")
        ax2.set_title("convergence")
        ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        grid, h_start, h_goal = load_grid(args.map)
        start = args.start or h_start
        goal = args.goal or h_goal
        if start is None or goal is None:
            raise BadInput(f"{args.map}: no start/goal in the map header; pass --start R,C and --goal R,C")
        params = load_params(args.planner, args.config)
        seed = None if args.planner == "astar" else (args.seed if args.seed is not None else (params.seed if params.seed is not None else 0))
        result = run_planner(args.planner, grid, start, goal, args.rule, params, seed, args.smooth)
    except BadInput as exc:
        print(f"iaco-plan: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (MapFormatError, ConfigError) as exc:
        print(f"iaco-plan: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if result.status in (PlanStatus.START_OCCUPIED, PlanStatus.GOAL_OCCUPIED, PlanStatus.OUT_OF_BOUNDS):
        print(f"iaco-plan: error: {result.status.value}: {result.message}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if result.path:
        err = validate_path(grid, result.path, args.rule)
        if err:  # a planner bug, never expected: say so loudly
            raise RuntimeError(f"planner returned an invalid path: {err}")
    d = result_dict(result, grid, args, start, goal, seed)
    print(json.dumps(d) if args.json else format_text(d))
    if args.plot:
        plot(result, grid, start, goal, args.plot, f"{grid.name or args.map} — {d['planner']} ({args.rule})")
    if not result.path:
        return EXIT_NO_PATH
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
