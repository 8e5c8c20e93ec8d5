"""SIL: the sim and the planner runtime in one process, on one simulated clock.

One run = one scenario file.  :class:`sim.loop.Simulation` plays the vehicle on one end of
an in-process wire (:mod:`.memwire`), :class:`iaco_onboard.runtime.Runtime` is the
companion on the other, and the runtime's clock *is* sim time (``clock = lambda: t_s``):
nothing in the loop reads the wall clock to decide anything.  Per physics step::

    sim.step()                  # setpoints in, physics, telemetry out (Pose/Velocity at 50 Hz)
    runtime.process(batch)      # everything that arrived during the step, oldest first
    runtime.tick(t_s)           # timers, engage, goal checks, setpoints

The planner therefore answers within the step it is asked (zero latency in sim time), and
its planning budgets never run out on a clock that stands still while it plans: plans are
bounded by iterations and so seed-deterministic.  Same scenario + seed -> the same sim
report and event log, bit for bit; :func:`digest` hashes both.

Wall-clock fields excluded from the digest (:data:`WALL_FIELDS_REPORT`,
:data:`WALL_FIELDS_EVENTS`): the report's ``wall_time_s``, ``real_time_factor``,
``lockstep_wait_wall_s``, ``scenario_file`` (where the file lies) and ``link``; the event
log's ``time_s`` and ``detour_time_s`` (how long a plan took) and ``cpu_s`` (the summary's
process CPU time).

The run ends when the sim is done (stopped at the goal for ``goal_hold_s``), when the
runtime returns an outcome (it aborted, or reached and held), or at ``max_sim_s``.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from firmware_iface.link import VehicleLimits
from iaco_onboard.rerun_log import json_default
from iaco_onboard.runtime import ExitCode, OnboardConfig, Outcome, Runtime

from ..loop import Simulation
from ..scenario import Scenario, load_scenario
from .memwire import wire_pair

#: Telemetry rates the MAVLink companion asks the vehicle for (firmware_iface.mavlink.companion).
TELEMETRY_RATES_HZ = {"Pose": 50.0, "Velocity": 50.0}
#: Report / event fields that hold wall-clock figures (or host paths): not part of the digest.
WALL_FIELDS_REPORT = ("wall_time_s", "real_time_factor", "lockstep_wait_wall_s", "scenario_file", "link")
WALL_FIELDS_EVENTS = ("time_s", "cpu_s", "detour_time_s")
#: A run stops after this much sim time whatever happens (s).
MAX_SIM_S = 150.0
#: Rover speed (m/s) above which a contact counts as *moving* (the issue's measure), and the
#: closing speed above which it counts as one the rover drove into.
MOVING_CONTACT_SPEED_M_S = 0.05


@dataclass
class SilResult:
    """One SIL run: the sim's ground-truth report, the planner's event records, the outcome."""

    report: dict
    events: list[dict]
    exit_code: int
    summary: str
    wall_s: float
    digest: str = ""
    steps: int = 0
    extra: dict = field(default_factory=dict)


def _strip(d: dict, keys) -> dict:
    return {k: v for k, v in d.items() if k not in keys}


def digest(report: dict, events: list[dict]) -> str:
    """SHA-256 (hex, 16 chars) of the report and the event log without their wall-clock fields."""
    body = {"report": _strip(report, WALL_FIELDS_REPORT),
            "events": [_strip(e, WALL_FIELDS_EVENTS) for e in events]}
    text = json.dumps(body, sort_keys=True, default=json_default, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def load_planner_config(path: "str | Path | None", rover_diameter_m: float) -> OnboardConfig:
    """As ``iaco-onboard`` loads it: the file (default configs/onboard.toml), Dr propagated."""
    from iaco_onboard.cli import load_config

    return load_config(Path(path) if path else None).with_rover(rover_diameter_m)


class _SimClock:
    """The runtime's clock: the sim's time plus an offset used only after the sim ended."""

    def __init__(self, sim: Simulation):
        self.sim = sim
        self.after_s = 0.0

    def __call__(self) -> float:
        return self.sim.t_s + self.after_s


def run_sil(scenario: "Scenario | str | Path", config: "OnboardConfig | str | Path | None" = None, *,
            seed: int | None = None, max_sim_s: float = MAX_SIM_S, rerun_dir: "Path | None" = None) -> SilResult:
    """Run one scenario closed-loop in this process; ``rerun_dir`` records planner.rrd and
    sim.rrd there (through the project's recorder classes)."""
    t0 = time.perf_counter()
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    cfg = config if isinstance(config, OnboardConfig) else load_planner_config(config, sc.rover_diameter_m)
    limits = VehicleLimits(cfg.vehicle.max_speed_m_s, cfg.vehicle.max_reverse_speed_m_s, cfg.vehicle.max_yaw_rate_rad_s)
    vlink, clink = wire_pair(TELEMETRY_RATES_HZ, limits)
    sim_rec = planner_rec = None
    if rerun_dir is not None:
        from iaco_onboard.rerun_log import RerunRecorder

        from ..rerun_log import Recorder

        rerun_dir = Path(rerun_dir)
        rerun_dir.mkdir(parents=True, exist_ok=True)
        sim_rec = Recorder(str(rerun_dir / "sim.rrd"))
        planner_rec = RerunRecorder(rerun_dir / "planner.rrd")
    sim = Simulation(sc, vlink, seed=seed, profile="ardupilot", duration_s=max_sim_s, recorder=sim_rec)
    clock = _SimClock(sim)
    rt = Runtime(clink, cfg, sc.grid, sc.goal_xy_m, engage=True, recorder=planner_rec, clock=clock)
    box: dict = {}
    try:
        rt.start()
        box["out"] = rt.tick(clock())

        def after_step() -> bool:
            batch = clink.drain()
            if batch:
                rt.process(batch)
            box["out"] = rt.tick(clock())
            return box["out"] is not None

        end_reason = "planner_exit" if box["out"] is not None else sim.drive(after_step)
        if end_reason == "stopped":
            end_reason = "planner_exit"
        outcome = box["out"]
        if outcome is None:
            # the vehicle is gone (the sim ended): the runtime notices as it would over a link
            clock.after_s = 0.2
            outcome = rt.tick(clock())
            if outcome is None:
                outcome = Outcome(ExitCode.ABORTED, f"aborted: sim ended ({end_reason}) at t={sim.t_s:.2f} s")
        outcome = rt.finish(outcome)
        sim.poll(0.0)   # the runtime's stop setpoint
        rep = sim.report(end_reason)
    finally:
        if planner_rec is not None:
            planner_rec.close()
        sim.close()
    events = list(rt.events.records)
    res = SilResult(rep, events, int(outcome.code), outcome.summary, time.perf_counter() - t0, steps=sim.steps)
    res.digest = digest(rep, events)
    return res


def contacts_moving(report: dict, speed_m_s: float = MOVING_CONTACT_SPEED_M_S) -> int:
    """Contact episodes that began with the rover moving faster than ``speed_m_s`` (the sim
    records ``rover_speed_m_s`` at each episode's first step)."""
    return sum(1 for c in report.get("collisions", []) if abs(c.get("rover_speed_m_s", math.inf)) > speed_m_s)


def contacts_closing(report: dict, speed_m_s: float = MOVING_CONTACT_SPEED_M_S) -> int:
    """Contact episodes that began with the rover moving *into* what it touched faster than
    ``speed_m_s`` (``rover_closing_m_s``, its velocity toward the contact point).  A subset of
    :func:`contacts_moving`: a rover backing away from an obstacle that catches it up, or
    crossing in front of one that hits its side, is moving but not closing.  An episode
    recorded without the field counts as closing when it counts as moving."""
    return sum(1 for c in report.get("collisions", [])
               if c.get("rover_closing_m_s", abs(c.get("rover_speed_m_s", math.inf))) > speed_m_s)


def min_clearance_m(report: dict) -> float | None:
    """The smallest clearance to any moving obstacle over the run (m; None without obstacles)."""
    vals = [v.get("clearance_m") for v in (report.get("min_clearance_m") or {}).values()
            if isinstance(v, dict) and v.get("clearance_m") is not None]
    return min(vals) if vals else None
