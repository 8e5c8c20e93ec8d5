"""``iaco-campaign``: seeded scenario campaigns that can decide.

    iaco-campaign run --family paper,crossing --n 500 [--first-seed 1000] [--mode sil|hil]
                      [--backend local|ray] [--jobs 2] [--ray-address ADDR] [--config FILE] --out DIR
    iaco-campaign ab --config-a A.toml --config-b B.toml --family paper --n 2000 [--first-seed S] --out DIR
    iaco-campaign scenario --family F --seed S --out DIR      # write one scenario's TOML (to replay it)
    iaco-campaign report DIR                                  # report.md again, e.g. of a campaign stopped half-way

``run`` writes ``DIR/results.jsonl`` (one JSON object per run), ``DIR/report.md`` and PNG
plots; failing runs (feasible and not reached, or any contact) are run again with rerun
recordings under ``DIR/failing/FAMILY_SEED/`` (planner.rrd, sim.rrd, and the scenario TOML
to replay with ``iaco-hil --scenario``).  ``ab`` runs both planner configs on the same
seeds and reports the paired difference with an exact McNemar test.  ``report`` writes
``DIR/report.md`` again from ``DIR/results.jsonl``, or from ``DIR/results.partial.jsonl``
when the campaign was stopped before it ended (the rows it finished; SIL rows are
deterministic, so a later campaign on the other seeds completes it).

Exit codes: 0 done; 2 bad input (one line naming what and where).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

from .families import FAMILIES, make_case
from .runner import BACKENDS, MODES, Progress, Task, failed, run_task, run_tasks
from .sil import MAX_SIM_S


class BadInput(ValueError):
    pass


def _families(text: str) -> list[str]:
    fams = [f.strip() for f in text.split(",") if f.strip()]
    if fams == ["all"]:
        return list(FAMILIES)
    bad = [f for f in fams if f not in FAMILIES]
    if bad or not fams:
        raise BadInput(f"--family: unknown family {', '.join(bad) or '(none)'}; expected some of {', '.join(FAMILIES)} or all")
    return fams


def _config(path: Path | None, flag: str) -> tuple[str | None, str]:
    if path is None:
        return None, "configs/onboard.toml"
    if not path.is_file():
        raise BadInput(f"{flag} {path}: file not found")
    from iaco_onboard.config import ConfigError
    from iaco_onboard.onboard_config import OnboardConfig

    try:
        OnboardConfig.load(path)
    except ConfigError as exc:
        raise BadInput(f"{flag}: {exc}") from None
    return path.read_text(), str(path)


def _common(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--family", required=True, help=f"comma-separated: {','.join(FAMILIES)} (or all)")
    ap.add_argument("--n", type=int, required=True, help="seeds per family")
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--mode", choices=MODES, default="sil")
    ap.add_argument("--backend", choices=BACKENDS, default="local")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (local) / CPUs of the local Ray cluster")
    ap.add_argument("--ray-address", default=None, help="join this Ray cluster (e.g. 10.0.0.5:6379 or auto) "
                    "instead of starting a local one")
    ap.add_argument("--max-sim-s", type=float, default=MAX_SIM_S, help="sim-time limit per run (s)")
    ap.add_argument("--record-failures", type=int, default=20,
                    help="re-run at most this many failing runs with .rrd recordings (0 = none)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--no-progress", action="store_true")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="iaco-campaign", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    sub = ap.add_subparsers(dest="cmd", required=True)
    run = sub.add_parser("run", help="run families of seeded scenarios, write results.jsonl and report.md")
    _common(run)
    run.add_argument("--config", type=Path, default=None, help="planner config TOML (default configs/onboard.toml)")
    ab = sub.add_parser("ab", help="two planner configs on the same seeds, exact McNemar test")
    _common(ab)
    ab.add_argument("--config-a", type=Path, required=True)
    ab.add_argument("--config-b", type=Path, required=True)
    rep = sub.add_parser("report", help="write report.md again from a campaign directory's rows")
    rep.add_argument("dir", type=Path, help="a campaign's --out directory")
    sc = sub.add_parser("scenario", help="write the scenario TOML of one family and seed")
    sc.add_argument("--family", required=True, choices=FAMILIES)
    sc.add_argument("--seed", type=int, required=True)
    sc.add_argument("--out", type=Path, required=True)
    return ap


def _check(args) -> None:
    if args.n <= 0:
        raise BadInput(f"--n must be > 0, got {args.n}")
    if args.jobs <= 0:
        raise BadInput(f"--jobs must be > 0, got {args.jobs}")
    if not args.max_sim_s > 0:
        raise BadInput(f"--max-sim-s must be > 0, got {args.max_sim_s}")
    if args.ray_address and args.backend != "ray":
        raise BadInput("--ray-address needs --backend ray")


def _tasks(args, fams, config_text, config_name, arm="") -> list[Task]:
    # seed-major: a campaign stopped half-way has covered every family alike
    return [Task(f, s, args.mode, config_text, config_name, arm, args.max_sim_s)
            for s in range(args.first_seed, args.first_seed + args.n) for f in fams]


def _execute(args, tasks: list[Task], label: str) -> tuple[list[dict], float]:
    """Run the tasks; each row is also appended to DIR/results.partial.jsonl as it arrives
    (so a campaign stopped half-way keeps what it ran), removed once results.jsonl is written."""
    bar = Progress(len(tasks), label, force=False) if not args.no_progress else (lambda r: None)
    partial = open(args.out / "results.partial.jsonl", "w", buffering=1)

    def on_row(row: dict) -> None:
        partial.write(json.dumps(row) + "\n")
        bar(row)

    t0 = time.monotonic()
    try:
        rows = run_tasks(tasks, args.backend, args.jobs, args.ray_address, on_row=on_row)
    finally:
        partial.close()
    return rows, time.monotonic() - t0


def _write_rows(path: Path, rows: list[dict]) -> None:
    with open(path, "w") as fh:
        for r in rows:
            fh.write(json.dumps(r, sort_keys=False) + "\n")
    (path.parent / "results.partial.jsonl").unlink(missing_ok=True)


def _record_failures(args, tasks: list[Task], rows: list[dict], limit: int) -> list[str]:
    """Re-run failing runs with recordings (in this process) under DIR/failing/."""
    out = []
    for t, r in zip(tasks, rows):
        if len(out) >= limit:
            break
        if not failed(r):
            continue
        d = args.out / "failing" / f"{t.family}_{t.seed}{('_' + t.arm) if t.arm else ''}"
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
        case = make_case(t.family, t.seed, d)
        if t.config_text is not None:
            (d / "planner.toml").write_text(t.config_text)
        rec = run_task(t, rerun_dir=str(d))
        same = rec["digest"] == r["digest"] if t.mode == "sil" else None
        (d / "run.json").write_text(json.dumps({"row": r, "recorded_row": rec, "same_digest": same,
                                                "scenario": str(case.path)}, indent=1) + "\n")
        out.append(f"{d} (scenario {case.path.relative_to(args.out)}"
                   + ("" if same is None else f", same digest: {same}") + ")")
    return out


def cmd_run(args) -> int:
    fams = _families(args.family)
    text, name = _config(args.config, "--config")
    args.out.mkdir(parents=True, exist_ok=True)
    tasks = _tasks(args, fams, text, name)
    rows, wall = _execute(args, tasks, "run")
    _write_rows(args.out / "results.jsonl", rows)
    recs = _record_failures(args, tasks, rows, args.record_failures) if args.record_failures else []
    from .report import run_report

    note = f"mode {args.mode}, backend {args.backend}, {args.jobs} jobs, config {name}, seeds {args.first_seed}.." \
           f"{args.first_seed + args.n - 1}"
    text = run_report(rows, f"iaco-campaign run: {', '.join(fams)}", wall, note, recs, args.out)
    print(text.split("## Failing runs")[0].rstrip())
    print(f"\nwrote {args.out / 'results.jsonl'}, {args.out / 'report.md'}")
    return 0


def cmd_ab(args) -> int:
    fams = _families(args.family)
    ta, na = _config(args.config_a, "--config-a")
    tb, nb = _config(args.config_b, "--config-b")
    args.out.mkdir(parents=True, exist_ok=True)
    # interleaved seed by seed: an A/B stopped half-way still has both arms of the seeds it ran
    tasks = [t for pair in zip(_tasks(args, fams, ta, na, "A"), _tasks(args, fams, tb, nb, "B")) for t in pair]
    rows, wall = _execute(args, tasks, "ab")
    _write_rows(args.out / "results.jsonl", rows)
    rows_a = [r for r in rows if r["arm"] == "A"]
    rows_b = [r for r in rows if r["arm"] == "B"]
    recs = _record_failures(args, tasks, rows, args.record_failures) if args.record_failures else []
    from .report import ab_report

    text = ab_report(rows_a, rows_b, f"iaco-campaign ab: {', '.join(fams)}", na, nb, wall, args.out)
    if recs:
        with open(args.out / "report.md", "a") as fh:
            fh.write("## Recordings of failing runs\n\n" + "\n".join(f"- {p}" for p in recs) + "\n")
    print(text.split("## Arm A")[0].rstrip())
    print(f"\nwrote {args.out / 'results.jsonl'}, {args.out / 'report.md'}")
    return 0


def cmd_scenario(args) -> int:
    case = make_case(args.family, args.seed, args.out)
    print(f"{case.path} (feasible: {case.feasible}{'' if case.feasible else ' - ' + case.why}; "
          f"optimum {case.optimum_m:.2f} m, {case.n_obstacles} obstacles)")
    return 0


def cmd_report(args) -> int:
    d = args.dir
    done, partial = d / "results.jsonl", d / "results.partial.jsonl"
    src = done if done.exists() else partial
    if not src.exists():
        raise BadInput(f"{d}: no results.jsonl or results.partial.jsonl (not a campaign directory?)")
    rows = []
    lines = src.read_text().splitlines()
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            if src is partial and i == len(lines):
                break                       # the line being written when the campaign stopped
            raise BadInput(f"{src}:{i}: not a JSON row") from None
    if not rows:
        raise BadInput(f"{src}: no rows")
    from .report import ab_report, run_report

    fams = sorted({r["family"] for r in rows})
    seeds = sorted({r["seed"] for r in rows})
    wall = sum(r.get("wall_s", 0.0) for r in rows)
    stopped = " (stopped before it ended: the rows it finished)" if src is partial else ""
    if any(r.get("arm") for r in rows):
        a = [r for r in rows if r.get("arm") == "A"]
        b = [r for r in rows if r.get("arm") == "B"]
        text = ab_report(a, b, f"iaco-campaign ab: {', '.join(fams)}{stopped}", a[0].get("config", "A") if a else "A",
                         b[0].get("config", "B") if b else "B", wall, d, wall_is_sum=True)
        print(text.split("## Arm A")[0].rstrip())
    else:
        note = (f"mode {rows[0].get('mode')}, wall = the sum of the runs' own wall times, seeds {seeds[0]}..{seeds[-1]} "
                f"({len(seeds)} seeds), from {src.name}")
        text = run_report(rows, f"iaco-campaign run: {', '.join(fams)}{stopped}", wall, note, [], d)
        print(text.split("## Failing runs")[0].rstrip())
    print(f"\nwrote {d / 'report.md'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = args.dir if args.cmd == "report" else args.out
    os.environ.setdefault("XDG_CONFIG_HOME", str(Path(out).resolve() / ".xdg-config"))
    os.environ.setdefault("XDG_DATA_HOME", str(Path(out).resolve() / ".xdg-data"))
    try:
        if args.cmd == "scenario":
            return cmd_scenario(args)
        if args.cmd == "report":
            return cmd_report(args)
        _check(args)
        return cmd_run(args) if args.cmd == "run" else cmd_ab(args)
    except BadInput as exc:
        print(f"iaco-campaign: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        if "ray" in str(exc):
            print(f"iaco-campaign: {exc}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
