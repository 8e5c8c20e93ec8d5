"""``iaco-onboard``: the onboard planner process.

    iaco-onboard --link udp:127.0.0.1:14550 --scenario configs/scenarios/paper_side.toml --engage

Waits for the vehicle's heartbeat, takes the current pose as the start, plans with IACO on
the static map, drives to the goal with the collision executive watching the scans, stops
there and exits.  With no goal given it waits for one from a ground station.

The loop runs as a child process under a small supervisor (:mod:`iaco_onboard.supervisor`)
that owns the link and stops the rover (zero setpoints, HOLD) when the loop dies or falls
silent for ``[link].loop_timeout_s``; ``--no-supervisor`` runs the loop in this process.

Exit codes: 0 reached the goal; 1 aborted (see the summary line); 2 bad input (map,
scenario, config, goal, link string or link options such as a bad signing key); 3 no path
to the goal; 4 link failure (the link cannot be opened, no vehicle, vehicle lost); 130
interrupted (SIGINT/SIGTERM: a stop setpoint is sent first).
"""

from __future__ import annotations

import argparse
import importlib.util
import logging
import signal
import sys
import time
from pathlib import Path

from .config import ConfigError, config_keys, toml_value
from .exitcodes import ExitCode

# The planner's modules are imported where they are needed, not here: the supervisor (this
# module's first user at every launch) starts its loop child before it loads them.

REPO = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = REPO / "configs" / "onboard.toml"


def _pair(text: str, label: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"{label} must be X,Y in metres, got {text!r}") from None
    return (x, y)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="iaco-onboard", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--link", required=True, help="link string: udp:HOST:PORT, tcp:…, can:virtual:NAME, can:remote:HOST:PORT, …")
    ap.add_argument("--config", type=Path, default=None, help=f"planner config TOML (default {DEFAULT_CONFIG.relative_to(REPO)})")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--scenario", type=Path, help="take map, resolution, rover size and goal from a scenario's [mission]")
    src.add_argument("--map", type=Path, help="a map file (literature 0/1 text, Moving AI .map, ROS .yaml)")
    ap.add_argument("--resolution-m", type=float, default=None, help="cell size for --map text formats (default 1.0)")
    ap.add_argument("--rover-diameter-m", type=float, default=None, help="Dr (default from scenario or config)")
    goal = ap.add_mutually_exclusive_group()
    goal.add_argument("--goal", help="goal X,Y in the map frame (m)")
    goal.add_argument("--goal-cell", type=int, help="goal as a paper cell number (Eq 1)")
    ap.add_argument("--engage", action="store_true", help="switch the vehicle to GUIDED and arm it (sims, tests)")
    ap.add_argument("--steering", choices=("skid", "ackermann"), default=None,
                    help="overrides [vehicle].steering: skid turns in place, ackermann never does")
    ap.add_argument("--rerun", type=Path, default=None, help="write the run's .rrd here (default logs/<timestamp>.rrd)")
    ap.add_argument("--no-rerun", action="store_true", help="do not record a .rrd")
    ap.add_argument("--rerun-url", default=None, help="also stream to a live viewer (rerun+http://127.0.0.1:9876/proxy)")
    ap.add_argument("--rerun-recording-id", default=None, help="the run's rerun recording id (iaco-hil gives the sim the same)")
    ap.add_argument("--events", type=Path, default=None, help="append every decision/event as a JSON line here")
    ap.add_argument("--signing-key", type=Path, default=None, help="MAVLink 2 signing key file (32 bytes or 64 hex chars)")
    ap.add_argument("--stay", action="store_true", help="do not exit at the goal; wait for the next one")
    ap.add_argument("--scan-source", default=None, metavar="SOURCE",
                    help="obstacle scans from the link's OBSTACLE_DISTANCE (link), the autopilot's DISTANCE_SENSOR "
                         "proximity sectors (distance-sensor), or a lidar on this computer: rplidar:/dev/ttyUSB0[,baud], "
                         "ld06:/dev/ttyUSB0[,baud], ld19:…; default [link].scan_source")
    ap.add_argument("--map-origin", default=None,
                    help="LAT,LON[,0] in degrees of map point (0, 0) (default: the map YAML's origin_lat_lon_deg); "
                         "global goals need it, and the vehicle's GPS global origin must agree with it")
    ap.add_argument("--no-supervisor", action="store_true", help="run the loop in this process (no watchdog)")
    ap.add_argument("--loop-fd", type=int, default=None, help=argparse.SUPPRESS)   # the supervisor's child
    ap.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    ap.add_argument("--print-config", action="store_true",
                    help="print every config key (table.key), its value (the default, or --config's), unit and "
                         "meaning, and exit")
    return ap


def print_config(path: Path | None, out=None) -> int:
    """``--print-config``: one line per accepted key, ``table.key = value  [unit]  meaning``,
    the values those of ``path`` when given (else the defaults)."""
    from .onboard_config import OnboardConfig

    out = out or sys.stdout
    try:
        keys = config_keys(OnboardConfig.load(path) if path is not None else OnboardConfig)
    except ConfigError as exc:
        print(f"iaco-onboard: {exc}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    width = max(len(f"{k.name} = {toml_value(k.value)}") for k in keys)
    unit_w = max(len(k.unit) for k in keys) + 2
    print(f"# {'key = ' + ('value' if path else 'default'):<{width - 2}}  {'[unit]':<{unit_w}}  meaning", file=out)
    for k in keys:
        print(f"{k.name + ' = ' + toml_value(k.value):<{width}}  {'[' + k.unit + ']':<{unit_w}}  "
              f"{k.meaning or '(no meaning given)'}", file=out)
    return 0


def main(argv: list[str] | None = None) -> int:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--print-config", action="store_true")
    pre.add_argument("--config", type=Path, default=None)
    early, _ = pre.parse_known_args(argv)
    if early.print_config:       # needs no link, map or scenario
        return print_config(early.config)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level), format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)
    if args.loop_fd is None and not args.no_supervisor:
        from .supervisor import run_supervised

        return run_supervised(args, sys.argv[1:] if argv is None else list(argv))
    _warm_planner()
    if args.loop_fd is not None:
        from .supervisor import wait_for_go

        if not wait_for_go(args.loop_fd):       # the supervisor stopped before the start (it said why)
            return int(ExitCode.ABORTED)
    from .maps import MapFormatError

    try:
        runtime = _setup(args)
    except (ConfigError, MapFormatError, ValueError) as exc:
        print(f"iaco-onboard: {exc}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    except _LinkFailure as exc:
        print(f"iaco-onboard: {exc}", file=sys.stderr)
        return int(ExitCode.LINK)

    def on_signal(signum, _frame):
        runtime.stop(f"interrupted by {signal.Signals(signum).name}")

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        outcome = runtime.run()
        if hasattr(runtime.link, "bye"):          # under the supervisor: a clean end, not a death
            runtime.link.bye(int(outcome.code))
    finally:
        runtime.link.close()
        runtime.recorder.close()
    print(outcome.summary)
    if outcome.code is ExitCode.BAD_INPUT:
        print(f"iaco-onboard: {outcome.summary}", file=sys.stderr)
    return int(outcome.code)


def _warm_planner() -> None:
    """Load the compiled planner's kernels (numba, from its disk cache) in the background
    while the loop sets up and waits for the vehicle, instead of inside the first plan
    (the first plan then finds them ready, or finishes loading them itself)."""
    import threading

    from .planners import accel

    def start(fn):
        thread = threading.Thread(target=fn, name="planner-warm", daemon=True)
        thread.start()

        def wait() -> None:
            if threading.current_thread() is not thread:
                thread.join()
        return wait

    accel.load_in_background(start)


def load_config(path: Path | None) -> OnboardConfig:
    """The planner config at ``path``, else ``configs/onboard.toml`` when the checkout has it,
    else the built-in defaults (raises ConfigError on a bad file)."""
    from .onboard_config import OnboardConfig

    if path is not None or DEFAULT_CONFIG.exists():
        return OnboardConfig.load(path or DEFAULT_CONFIG)
    return OnboardConfig()


LINK_OPEN = "link open:"   # logged once the link is listening and the planner set up (iaco-hil then lets the sim go)


class _LinkFailure(RuntimeError):
    pass


def _prepare(args) -> dict:
    """Everything checked before anything starts (ConfigError / MapFormatError / ValueError
    on bad input): config, map, rover, goal, link options, geodetic origin, scan source."""
    from dataclasses import replace

    from firmware_iface import VehicleLimits, backend_for

    from .maps import load_map
    from .onboard_config import SCAN_SOURCES

    config = load_config(args.config)
    goal_xy = None
    if args.scenario is not None:
        from .scenario import load_mission

        mission = load_mission(args.scenario)
        grid = mission.grid
        dr = mission.spec.rover_diameter_m
        goal_xy = mission.goal_xy_m
    else:
        grid = load_map(args.map, args.resolution_m)
        dr = config.vehicle.rover_diameter_m
    if args.rover_diameter_m is not None:
        if not args.rover_diameter_m > 0:
            raise ConfigError(f"--rover-diameter-m must be > 0, got {args.rover_diameter_m}")
        dr = args.rover_diameter_m
    if args.goal is not None:
        goal_xy = _pair(args.goal, "--goal")
    elif args.goal_cell is not None:
        try:
            goal_xy = grid.number_center_xy(args.goal_cell)
        except ValueError as exc:
            raise ConfigError(f"--goal-cell: {exc}") from None
    config = config.with_rover(dr)
    if args.steering is not None:
        from dataclasses import replace
        config = replace(config, vehicle=replace(config.vehicle, steering=args.steering))
    if goal_xy is not None:
        from .grid import inflate

        cell = grid.xy_to_cell(*goal_xy)
        if not grid.in_bounds(cell):
            raise ConfigError(f"goal {goal_xy} is outside the map ({grid.size_m[0]:.1f} x {grid.size_m[1]:.1f} m)")
        if grid.occupied[cell]:
            raise ConfigError(f"goal {goal_xy} lies in an obstacle (cell {grid.cell_number(cell)})")
        if inflate(grid, dr / 2).occupied[cell]:
            raise ConfigError(f"goal {goal_xy} is too close to an obstacle for a {dr} m rover (cell {grid.cell_number(cell)})")
    options = {"limits": VehicleLimits(config.vehicle.max_speed_m_s, config.vehicle.max_reverse_speed_m_s,
                                       config.vehicle.max_yaw_rate_rad_s)}
    if args.signing_key is not None:
        if not args.signing_key.is_file():
            raise ConfigError(f"--signing-key {args.signing_key}: file not found")
        options["signing_key"] = args.signing_key
    if not args.no_rerun and importlib.util.find_spec("rerun") is None:
        raise ConfigError("--rerun needs rerun-sdk (install the 'log' extra) or pass --no-rerun")
    if args.scan_source is not None:
        if args.scan_source not in SCAN_SOURCES:
            from .perception.lidar import parse_scan_source
            parse_scan_source(args.scan_source)          # a bad spec: one line naming it (exit 2)
        config = replace(config, link=replace(config.link, scan_source=args.scan_source))
    lidar = config.link.scan_source not in SCAN_SOURCES
    if lidar:
        _open_lidar(config, lambda _s: None).close()     # missing, busy, silent, another protocol: exit 2 now
    try:
        mavlink = backend_for(args.link) == "mavlink"
    except Exception as exc:
        raise ConfigError(f"--link {args.link!r}: {exc}") from None
    map_origin = _map_origin(args)
    if mavlink:
        options.update(telemetry_rates_hz=config.link.telemetry_rates_hz(),
                       scan_source="link" if lidar else config.link.scan_source, origin_lat_lon_deg=map_origin)
    elif config.link.scan_source == "distance-sensor":
        raise ConfigError(f"--scan-source {config.link.scan_source} needs a MAVLink autopilot, not {args.link!r}")
    return {"config": config, "grid": grid, "goal_xy": goal_xy, "options": options,
            "map_origin": map_origin if mavlink else None, "lidar": lidar,
            "forward_scans": mavlink and (config.link.scan_source == "link" or lidar)}


def _open_lidar(config, to_vehicle_us):
    """The companion's serial lidar of ``[link] scan_source``, opened (its protocol checked);
    a device that is missing, busy or speaks another protocol raises ConfigError (exit 2)."""
    from .perception.lidar import LidarMount, LidarScanSource, ScanSourceError

    lp = config.lidar
    mount = LidarMount(lp.mount_x_m, lp.mount_y_m, lp.mount_yaw_rad, lp.min_range_m, lp.max_range_m)
    try:
        return LidarScanSource(config.link.scan_source, to_vehicle_us, mount,
                               stale_after_s=config.safety.scan_timeout_s).open()
    except ScanSourceError as exc:
        raise ConfigError(str(exc)) from None


def _map_origin(args) -> "tuple[float, float] | None":
    from .geo import parse_origin
    from .maps import map_geo_origin

    if args.map_origin is not None:
        return parse_origin(args.map_origin, "--map-origin")
    if args.map is not None:
        return map_geo_origin(args.map)
    return None


def open_companion_link(args, prep: dict):
    """The real link (bad options: ConfigError; cannot open: _LinkFailure)."""
    from firmware_iface import LinkError, open_link

    try:
        return open_link(args.link, "companion", **prep["options"])
    except LinkError as exc:  # the link string or its options are wrong: bad input
        raise ConfigError(f"--link {args.link!r}: {exc}") from None
    except OSError as exc:    # a well-formed link that cannot be opened (port taken, no device)
        raise _LinkFailure(f"cannot open link {args.link!r}: {exc}") from None


def _setup(args) -> Runtime:
    from .runtime import Runtime

    prep = _prepare(args)
    config, grid, goal_xy = prep["config"], prep["grid"], prep["goal_xy"]
    stopper = []
    if args.loop_fd is not None:     # the supervisor's child: the supervisor owns the transport
        import socket

        from .supervisor import RelayLink, die_with_parent

        die_with_parent()
        link = RelayLink(socket.socket(fileno=args.loop_fd), args.link,
                         on_gone=lambda: stopper and stopper[0].stop("the supervisor is gone"))
    else:
        link = open_companion_link(args, prep)
    if args.no_rerun:
        recorder = None
    else:
        from .rerun_log import RerunRecorder

        path = args.rerun or (REPO / "logs" / f"{time.strftime('%Y%m%d-%H%M%S')}.rrd")
        try:
            recorder = RerunRecorder(path, args.rerun_url, recording_id=args.rerun_recording_id)   # rerun runs in a writer process
        except Exception:
            link.close()
            raise
        logging.getLogger("iaco_onboard").info("recording the run to %s", path)
    try:
        runtime = Runtime(link, config, grid, goal_xy, engage=args.engage, recorder=recorder,
                          events_path=args.events, exit_on_goal=not args.stay,
                          map_origin=prep["map_origin"], forward_scans=prep["forward_scans"])
        stopper.append(runtime)
        if prep["lidar"]:
            runtime.lidar = _open_lidar(config, runtime.vehicle_us_at)
    except Exception:
        link.close()
        if recorder is not None:
            recorder.close()
        raise
    logging.getLogger("iaco_onboard").info("%s %s", LINK_OPEN, args.link)
    return runtime


if __name__ == "__main__":
    sys.exit(main())
