"""Helpers for the sim tests: tiny scenario files and a scripted in-process driver."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from firmware_iface.messages import CommandKind, Pose, VehicleCommand, VehicleMode, VelocitySetpoint
from sim.loop import Simulation
from sim.memlink import memlink_pair
from sim.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "configs" / "scenarios"


def write_scenario(tmp_path: Path, map_rows: list[str], world: str, mission_extra: str = "",
                   goal_cell: int | None = None, name: str = "t") -> Path:
    """A scenario file with its own 0/1 map; ``world`` is the body of the [world] table
    (sub-tables allowed)."""
    (tmp_path / f"{name}_map.txt").write_text("# test map\n" + "\n".join(map_rows) + "\n")
    rows, cols = len(map_rows), len(map_rows[0])
    goal = goal_cell if goal_cell is not None else rows * cols
    text = (f'[mission]\nmap = "{name}_map.txt"\nresolution_m = 1.0\nrover_diameter_m = 1.0\n'
            f'goal_cell = {goal}\n{mission_extra}\n[world]\n{world}\n')
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def open_map(n: int = 20) -> list[str]:
    return ["0" * n for _ in range(n)]


class Driver:
    """Scripted companion over the in-process link: ``controller(t_s, pose) -> (v, w) | None``
    is called after every physics step with the newest Pose; None sends nothing."""

    def __init__(self, scenario, seed=None, rates=None, profile=None, **kw):
        self.vlink, self.clink = memlink_pair(rates)
        self.sim = Simulation(scenario, self.vlink, seed=seed, profile=profile, **kw)
        self.pose: Pose | None = None
        self.received: list = []

    def command(self, kind, mode=None):
        self.clink.send(VehicleCommand(kind, mode=mode))

    def arm_guided(self):
        self.command(CommandKind.ARM)
        self.command(CommandKind.SET_MODE, VehicleMode.GUIDED)

    def drain(self):
        while (m := self.clink.recv(0)) is not None:
            self.received.append(m)
            if isinstance(m, Pose):
                self.pose = m

    def run(self, duration_s: float, controller=None):
        end = self.sim.t_s + duration_s - 1e-9
        while self.sim.t_s < end:
            self.sim.step()
            self.drain()
            if controller is not None and self.pose is not None:
                cmd = controller(self.sim.t_s, self.pose)
                if cmd is not None:
                    self.clink.send(VelocitySetpoint(self.pose.stamp_us, float(cmd[0]), float(cmd[1])))
        return self

    def of_type(self, cls):
        return [m for m in self.received if isinstance(m, cls)]

    def close(self):
        self.sim.close()


def go_to(goal):
    """A blind proportional controller towards a map point (no obstacle avoidance)."""
    gx, gy = goal

    def ctl(_t, pose):
        dx, dy = gx - pose.x_m, gy - pose.y_m
        d = math.hypot(dx, dy)
        err = math.remainder(math.atan2(dy, dx) - pose.yaw_rad, 2 * math.pi)
        return (min(1.0, d) if abs(err) < 0.5 else 0.0, 2.0 * err)
    return ctl


