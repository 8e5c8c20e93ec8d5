"""Campaign tasks and the backends that run them (local processes or Ray).

A :class:`Task` names a run by what makes it reproducible: family, seed, planner config
(its text travels with the task, so a worker on another machine needs no shared disk),
mode and sim-time limit.  :func:`run_task` (a worker) writes the scenario into a scratch
directory of its own, runs it (SIL in-process, or HIL through ``iaco-hil``'s ``run_hil``),
and returns one flat JSON-able row; the driver collects rows in task order.

Backends: ``local`` = a pool of ``jobs`` worker processes (``spawn``: each imports the
project once and then runs task after task); ``ray`` = the same function as a Ray task
(``ray.init()`` starts a local cluster, ``ray.init(address=...)`` joins one).  A run's
outcome does not depend on which backend or worker ran it: SIL runs are deterministic
(the digest says so).
"""

from __future__ import annotations

import collections
import hashlib
import os
import shutil
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from .families import make_case
from .sil import MAX_SIM_S, contacts_closing, contacts_moving, digest, min_clearance_m

MODES = ("sil", "hil")
BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Task:
    family: str
    seed: int
    mode: str = "sil"
    config_text: str | None = None   # the planner config TOML (None = configs/onboard.toml)
    config_name: str = ""            # for the record (the file it came from)
    arm: str = ""                    # "A" / "B" in an A/B, else ""
    max_sim_s: float = MAX_SIM_S


_SCRATCH: dict[int, Path] = {}


def _scratch() -> Path:
    """This process's scratch directory (removed when it exits)."""
    d = _SCRATCH.get(os.getpid())
    if d is None or not d.is_dir():
        import atexit
        from multiprocessing.util import Finalize

        d = Path(tempfile.mkdtemp(prefix=f"iaco-campaign-{os.getpid()}-"))
        _SCRATCH[os.getpid()] = d
        atexit.register(shutil.rmtree, d, True)               # a plain process
        Finalize(None, shutil.rmtree, args=(d, True), exitpriority=0)   # a pool worker (no atexit there)
    return d


def _config_path(task: Task, where: Path) -> Path | None:
    if task.config_text is None:
        return None
    p = where / f"planner_{hashlib.sha256(task.config_text.encode()).hexdigest()[:12]}.toml"
    if not p.exists():
        p.write_text(task.config_text)
    return p


def row_from(task: Task, case, report: dict, events: list[dict], exit_code, wall_s: float, dig: str) -> dict:
    """The results.jsonl row of one run."""
    decisions = collections.Counter(f"case {e.get('case')} {e.get('action')}" for e in events
                                    if e.get("kind") == "decision")
    cols = report.get("collisions", [])
    moving = contacts_moving(report)
    ttg = report.get("time_to_goal_s")
    reached = bool(report.get("reached_goal"))
    summary = next((e for e in reversed(events) if e.get("kind") == "summary"), {})
    return {
        "family": task.family, "seed": task.seed, "arm": task.arm, "mode": task.mode, "config": task.config_name,
        "feasible": case.feasible, "why": case.why, "n_obstacles": case.n_obstacles,
        "reached": reached, "contacts": len(cols), "contacts_moving": moving, "contacts_standing": len(cols) - moving,
        "contacts_closing": contacts_closing(report),
        "contacts_static": sum(1 for c in cols if c.get("kind") == "static"),
        "min_clearance_m": min_clearance_m(report), "time_to_goal_s": ttg, "optimum_s": case.optimum_s,
        "time_ratio": (ttg / case.optimum_s) if (reached and ttg and case.optimum_s and case.optimum_s > 0) else None,
        "sim_time_s": report.get("sim_time_s"), "exit_code": exit_code, "end_reason": report.get("end_reason"),
        "decisions": dict(decisions),
        "evasions": sum(1 for e in events if e.get("kind") == "evasion" and e.get("active")),
        "stuck_replans": sum(1 for e in events if e.get("kind") == "plan" and "stuck_s" in e),
        "safety_stops": sum(1 for e in events if e.get("kind") == "safety"),
        "evasions_overruled": summary.get("evasions_overruled", 0),
        "holds": summary.get("holds", {}),
        "wall_s": round(wall_s, 3), "digest": dig,
    }


def failed(row: dict) -> bool:
    """A feasible run that did not reach the goal, or any run with a contact."""
    return (row["feasible"] and not row["reached"]) or row["contacts"] > 0


def run_task(task: Task, rerun_dir: "str | None" = None) -> dict:
    """Run one task (in a worker); ``rerun_dir`` keeps .rrd recordings (and the run's files) there."""
    t0, c0 = time.perf_counter(), time.process_time()
    work = _scratch() / f"{task.family}_{task.seed}_{task.arm or 'x'}"
    work.mkdir(parents=True, exist_ok=True)
    case = make_case(task.family, task.seed, work)
    cfg = _config_path(task, work)
    if task.mode == "sil":
        from .sil import run_sil

        res = run_sil(case.path, cfg, max_sim_s=task.max_sim_s, rerun_dir=Path(rerun_dir) if rerun_dir else None)
        row = row_from(task, case, res.report, res.events, res.exit_code, time.perf_counter() - t0, res.digest)
    elif task.mode == "hil":
        from ..hil import run_hil

        out = Path(rerun_dir) if rerun_dir else work / "hil"
        run = run_hil(case.path, "udp", out, timeout_s=task.max_sim_s + 30.0, rerun=rerun_dir is not None,
                      planner_args=["--config", str(cfg)] if cfg else None)
        rep, ev = run.report(), run.events()
        row = row_from(task, case, rep, ev, run.planner_rc, time.perf_counter() - t0, digest(rep, ev))
    else:
        raise ValueError(f"unknown mode {task.mode!r}; expected one of {MODES}")
    shutil.rmtree(work, ignore_errors=True)
    row["cpu_s"] = round(time.process_time() - c0, 3)   # this process only (HIL: the driver's share)
    return row


def _worker_init() -> None:
    # workers stay quiet: the driver draws the progress bar
    import logging

    logging.disable(logging.CRITICAL)


def _run_indexed(arg):
    i, task = arg
    return i, run_task(task)


def run_local(tasks: list[Task], jobs: int, on_row=None) -> list[dict]:
    """Run ``tasks`` on ``jobs`` worker processes; rows in task order."""
    rows: list[dict | None] = [None] * len(tasks)
    if jobs <= 1:
        _worker_init()
        for i, t in enumerate(tasks):
            rows[i] = run_task(t)
            if on_row:
                on_row(rows[i])
        return rows
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    pool = ctx.Pool(jobs, initializer=_worker_init, maxtasksperchild=200)
    try:
        for i, row in pool.imap_unordered(_run_indexed, list(enumerate(tasks)), chunksize=1):
            rows[i] = row
            if on_row:
                on_row(row)
        pool.close()          # workers exit normally (their scratch directories go)
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()
    return rows


def run_ray(tasks: list[Task], address: str | None = None, on_row=None, jobs: int | None = None) -> list[dict]:
    """Run ``tasks`` as Ray tasks (one CPU each); rows in task order."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("the ray backend needs ray (pip install ray, or the 'campaign' extra)") from exc
    repo = str(Path(__file__).resolve().parents[2])
    if not ray.is_initialized():
        kw = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if address:
            kw["address"] = address
        else:
            kw["num_cpus"] = jobs or os.cpu_count()
            # Ray renices its workers to 15 (RayConfig worker_niceness): on a shared machine
            # they would get a fraction of what the local backend's workers get
            os.environ.setdefault("RAY_worker_niceness", "0")
            # local cluster: the workers import the project from this checkout
            kw["runtime_env"] = {"env_vars": {"PYTHONPATH": repo + os.pathsep + os.environ.get("PYTHONPATH", "")}}
        ray.init(**kw)
    remote = ray.remote(num_cpus=1, max_retries=0)(_ray_entry)
    pending = {remote.remote(t): i for i, t in enumerate(tasks)}
    rows: list[dict | None] = [None] * len(tasks)
    refs = list(pending)
    while refs:
        done, refs = ray.wait(refs, num_returns=1)
        for ref in done:
            row = ray.get(ref)
            rows[pending[ref]] = row
            if on_row:
                on_row(row)
    return rows


def _ray_entry(task_dict: Task) -> dict:
    _worker_init()
    return run_task(task_dict)


def run_tasks(tasks: list[Task], backend: str = "local", jobs: int = 2, ray_address: str | None = None,
              on_row=None) -> list[dict]:
    if backend == "local":
        return run_local(tasks, jobs, on_row)
    if backend == "ray":
        return run_ray(tasks, ray_address, on_row, jobs)
    raise ValueError(f"unknown backend {backend!r}; expected one of {BACKENDS}")


class Progress:
    """A one-line progress bar on stderr (only when it is a terminal, unless forced)."""

    def __init__(self, total: int, label: str = "", stream=None, force: bool = False):
        self.total, self.label = total, label
        self.stream = stream or sys.stderr
        self.on = force or getattr(self.stream, "isatty", lambda: False)()
        self.n = self.fails = 0
        self.t0 = time.monotonic()

    def __call__(self, row: dict) -> None:
        self.n += 1
        self.fails += failed(row)
        if not self.on:
            return
        el = time.monotonic() - self.t0
        rate = self.n / el * 3600 if el > 0 else 0.0
        eta = (self.total - self.n) / (self.n / el) if self.n and el > 0 else 0.0
        w = 30
        k = int(w * self.n / max(1, self.total))
        self.stream.write(f"\r{self.label} [{'#' * k}{'.' * (w - k)}] {self.n}/{self.total} "
                          f"fail {self.fails}  {rate:.0f} runs/h  eta {eta:.0f} s ")
        if self.n == self.total:
            self.stream.write("\n")
        self.stream.flush()


def task_dict(t: Task) -> dict:
    return asdict(t)
