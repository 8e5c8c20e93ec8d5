"""``iaco-sim``: the simulated vehicle as its own process.

    iaco-sim --scenario FILE --link LINK [--speed FACTOR|max] [--seed N] [--duration-s S]
             [--report OUT.json] [--rerun OUT.rrd] [--gui] [--profile auto|ardupilot|agilex]
             [--no-exit-on-goal] [--signing-key FILE] [--log-level LEVEL]

Exit codes: 0 after a normal end (goal reached and stopped ``goal_hold_s``, ``--duration-s``
of sim time, Ctrl-C / SIGTERM); 2 for a bad scenario or argument (one line naming file and
key); 3 when the link cannot be opened.  The report is written on every exit path after the
sim has started, signals included.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys

from iaco_onboard.config import ConfigError

log = logging.getLogger("sim")


def _speed(text: str) -> float:
    if text.strip().lower() == "max":
        return math.inf
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speed must be a positive number or 'max', got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"--speed must be a positive number or 'max', got {text!r}")
    return v


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="iaco-sim", description="pybullet HIL vehicle simulation")
    ap.add_argument("--scenario", required=True, help="scenario TOML ([mission] + [world])")
    ap.add_argument("--link", required=True, help="link string, e.g. udpout:127.0.0.1:14550 or can:virtual:hil")
    ap.add_argument("--speed", type=_speed, default=1.0, help="wall pacing factor (1 = real time) or 'max'")
    ap.add_argument("--seed", type=int, default=None, help="overrides [world].seed")
    ap.add_argument("--duration-s", type=_positive, default=None, help="stop after this much sim time")
    ap.add_argument("--report", default=None, help="write the ground-truth report JSON here")
    ap.add_argument("--rerun", default=None, help="write a rerun .rrd of the true world here")
    ap.add_argument("--rerun-recording-id", default=None, help="the run's rerun recording id (iaco-hil gives the planner the same)")
    ap.add_argument("--steering", choices=("skid", "ackermann"), default=None,
                    help="overrides [world.rover].steering: a unicycle or a bicycle-model (car-steered) rover")
    ap.add_argument("--gui", action="store_true", help="pybullet GUI (needs a display)")
    ap.add_argument("--profile", choices=("auto", "ardupilot", "agilex"), default=None,
                    help="vehicle behaviour (default: [world].profile, auto = by link)")
    ap.add_argument("--no-exit-on-goal", action="store_true", help="keep running after the goal")
    ap.add_argument("--signing-key", default=None,
                    help="MAVLink 2 signing key file (32 bytes or 64 hex chars), as iaco-onboard --signing-key")
    ap.add_argument("--go-on-stdin", action="store_true",
                    help="set up (imports, world, link) and then wait for a line on stdin before the first step: "
                         "iaco-hil starts the sim while the planner starts and lets it go once the planner's link is open")
    ap.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s iaco-sim %(levelname)s %(message)s")
    from .scenario import load_scenario
    try:
        scenario = load_scenario(args.scenario)
    except ConfigError as exc:
        print(f"iaco-sim: {exc}", file=sys.stderr)
        return 2
    if args.steering is not None:
        from dataclasses import replace
        w = scenario.world
        scenario = replace(scenario, world=replace(w, rover=replace(w.rover, steering=args.steering)))

    from firmware_iface.link import LinkError

    from .autopilot import open_vehicle_link
    options = {}
    if args.signing_key is not None:
        from pathlib import Path
        if not Path(args.signing_key).is_file():
            print(f"iaco-sim: --signing-key {args.signing_key}: file not found", file=sys.stderr)
            return 2
        if args.link.startswith("can:"):
            print("iaco-sim: --signing-key applies to MAVLink links only, not CAN", file=sys.stderr)
            return 2
        options["signing_key"] = args.signing_key
    try:
        link = open_vehicle_link(args.link, **options)
    except (LinkError, OSError, ValueError) as exc:
        print(f"iaco-sim: cannot open link {args.link!r}: {exc}", file=sys.stderr)
        return 3

    recorder = None
    if args.rerun:
        from .rerun_log import Recorder
        recorder = Recorder(args.rerun, recording_id=args.rerun_recording_id)

    from .loop import Simulation
    from .report import write_report
    stop = {"flag": False, "signal": None}

    def on_signal(signum, _frame):
        stop["flag"] = True
        stop["signal"] = signal.Signals(signum).name

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    sim = None
    reason = "error"
    try:
        sim = Simulation(scenario, link, speed=args.speed, seed=args.seed, profile=args.profile, gui=args.gui,
                         duration_s=args.duration_s, exit_on_goal=not args.no_exit_on_goal, recorder=recorder)
        log.info("scenario %s, link %s, profile %s, speed %s", scenario.name, args.link, sim.vehicle.profile,
                 "max" if math.isinf(args.speed) else args.speed)
        if args.go_on_stdin:
            sys.stdin.readline()   # a line or EOF: go (nothing has been sent yet)
        reason = sim.run(lambda: stop["flag"])
        if reason == "stopped" and stop["signal"]:
            reason = stop["signal"]
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if sim is not None:
            rep = sim.report(reason)
            rep["link_health"] = _link_health(link)
            if args.report:
                write_report(args.report, rep)
            log.info("end (%s): reached_goal=%s collisions=%d sim %.2f s wall %.2f s (%.1fx)", reason,
                     rep["reached_goal"], len(rep["collisions"]), rep["sim_time_s"], rep["wall_time_s"] or 0,
                     rep["real_time_factor"] or 0)
            sim.close()
        try:
            link.close()
        except Exception:  # noqa: BLE001 - closing a broken link must not mask the exit
            pass
    return 0


def _link_health(link) -> dict:
    """The sim link's health counters for the report (frames it refused: bad, unsigned, …)."""
    try:
        h = link.health()
    except Exception:  # noqa: BLE001 - the report must still be written
        return {}
    return {"bad_frames": h.bad_frames, "rejected": h.rejected, "dropped": h.dropped,
            "rx_total": h.rx_total, "tx_total": h.tx_total, "tx_unsent": h.tx_unsent,
            "last_error": h.last_error}


if __name__ == "__main__":
    sys.exit(main())
