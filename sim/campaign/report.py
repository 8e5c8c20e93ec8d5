"""The campaign report: per-family statistics, ``report.md`` and PNG plots.

Per family: n runs, feasible, goal rate among feasible, contact rate (runs with any
contact / n) and moving-contact rate (runs with a contact that began with the rover moving
faster than 0.05 m/s / n: issue 25's measure), each with its Clopper-Pearson 95 % interval;
contact episodes split into *moving* and *standing*; time to goal over the obstacle-free
optimum among the reached feasible runs (median, p90).
"""

from __future__ import annotations

import collections
import statistics
from dataclasses import dataclass
from pathlib import Path

from .stats import McNemar, clopper_pearson, mcnemar_exact, quantile


@dataclass
class FamilyStats:
    family: str
    n: int
    feasible: int
    reached: int                    # among feasible
    runs_with_contact: int
    runs_with_moving_contact: int   # runs with at least one moving episode
    contacts_moving: int            # episodes
    contacts_standing: int
    contacts_closing: int | None    # episodes the rover drove into (a part of the moving ones); None: rows predate it
    ratio_median: float | None
    ratio_p90: float | None
    wall_median_s: float | None

    @property
    def contact_rate(self) -> float:
        return self.runs_with_contact / self.n if self.n else float("nan")

    @property
    def contact_ci(self) -> tuple[float, float]:
        return clopper_pearson(self.runs_with_contact, self.n)


def family_stats(rows: list[dict]) -> list[FamilyStats]:
    by: dict[str, list[dict]] = collections.OrderedDict()
    for r in rows:
        by.setdefault(r["family"], []).append(r)
    out = []
    for fam, rs in by.items():
        feas = [r for r in rs if r["feasible"]]
        ratios = [r["time_ratio"] for r in feas if r.get("time_ratio")]
        walls = [r["wall_s"] for r in rs if r.get("wall_s") is not None]
        closing = sum(r["contacts_closing"] for r in rs) if all("contacts_closing" in r for r in rs) else None
        out.append(FamilyStats(fam, len(rs), len(feas), sum(1 for r in feas if r["reached"]),
                               sum(1 for r in rs if r["contacts"]), sum(1 for r in rs if r["contacts_moving"]),
                               sum(r["contacts_moving"] for r in rs),
                               sum(r["contacts_standing"] for r in rs), closing, quantile(ratios, 0.5),
                               quantile(ratios, 0.9), statistics.median(walls) if walls else None))
    return out


def _pct(x: float) -> str:
    return "n/a" if x != x else f"{100 * x:.1f} %"


def _ci(ci: tuple[float, float]) -> str:
    return f"[{100 * ci[0]:.1f}, {100 * ci[1]:.1f}] %"


def _share(k: int, n: int) -> str:
    """``k/n = p % [lo, hi] %`` with the Clopper-Pearson 95 % interval."""
    return f"{k}/{n} = {_pct(k / n if n else float('nan'))} {_ci(clopper_pearson(k, n))}"


def _num(x, fmt: str = "{:.2f}") -> str:
    return "n/a" if x is None else fmt.format(x)


def stats_table(stats: list[FamilyStats]) -> str:
    lines = ["| family | n | feasible | goal rate among feasible (95 % CI) | runs with contact (95 % CI) | "
             "runs with a moving contact (95 % CI) | contact episodes moving (rover closing) / standing | "
             "time ratio median / p90 | wall per run (median) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for s in stats:
        lines.append(f"| {s.family} | {s.n} | {s.feasible} | {_share(s.reached, s.feasible)} | "
                     f"{_share(s.runs_with_contact, s.n)} | {_share(s.runs_with_moving_contact, s.n)} | "
                     f"{s.contacts_moving} ({_num(s.contacts_closing, '{}')}) / {s.contacts_standing} | "
                     f"{_num(s.ratio_median)} / {_num(s.ratio_p90)} | "
                     f"{_num(s.wall_median_s, '{:.2f} s')} |")
    return "\n".join(lines)


def decisions_by_kind(rows: list[dict]) -> collections.Counter:
    c: collections.Counter = collections.Counter()
    for r in rows:
        c.update(r.get("decisions") or {})
    return c


def write_plots(rows: list[dict], stats: list[FamilyStats], out: Path) -> list[Path]:
    """contact_rate.png, time_ratio.png, decisions.png (matplotlib, Agg); [] without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    paths = []
    fig, ax = plt.subplots(figsize=(max(5, 0.8 * len(stats) + 2), 3.5))
    xs = range(len(stats))
    rates = [100 * s.contact_rate for s in stats]
    lo = [100 * (s.contact_rate - s.contact_ci[0]) for s in stats]
    hi = [100 * (s.contact_ci[1] - s.contact_rate) for s in stats]
    ax.bar(xs, rates, yerr=[lo, hi], capsize=4, color="tab:red", alpha=0.7)
    ax.set_xticks(list(xs), [s.family for s in stats], rotation=30, ha="right")
    ax.set_ylabel("runs with a contact (%)")
    ax.set_title("contact rate per family (Clopper-Pearson 95 %)")
    fig.tight_layout()
    paths.append(out / "contact_rate.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.5))
    drawn = 0
    for s in stats:
        vals = [r["time_ratio"] for r in rows if r["family"] == s.family and r.get("time_ratio")]
        if vals:
            ax.hist(vals, bins=30, range=(1.0, max(4.0, min(10.0, max(vals)))), histtype="step", label=s.family)
            drawn += 1
    ax.set_xlabel("time to goal / obstacle-free optimum")
    ax.set_ylabel("runs")
    if drawn:
        ax.legend(fontsize=7)
    fig.tight_layout()
    paths.append(out / "time_ratio.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    dec = decisions_by_kind(rows)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    keys = sorted(dec, key=lambda k: -dec[k])[:20]
    ax.barh(range(len(keys)), [dec[k] for k in keys], color="tab:blue")
    ax.set_yticks(range(len(keys)), keys, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("decisions (all runs)")
    ax.set_title("executive decisions by case and action")
    fig.tight_layout()
    paths.append(out / "decisions.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths


def run_report(rows: list[dict], header: str, wall_s: float, jobs_note: str, recordings: list[str],
               out: Path) -> str:
    """report.md of ``iaco-campaign run`` (also returned, for the terminal)."""
    stats = family_stats(rows)
    plots = write_plots(rows, stats, out)
    rate = len(rows) / wall_s * 3600 if wall_s > 0 else 0.0
    lines = [f"# {header}", "", f"{len(rows)} runs in {wall_s:.0f} s wall = {rate:.0f} runs/hour ({jobs_note}).", ""]
    cpu = [r["cpu_s"] for r in rows if r.get("cpu_s")]
    if cpu and rows[0].get("mode") == "sil":
        lines += [f"CPU per run {statistics.mean(cpu):.2f} s (mean; the worker process's own): on two free cores that "
                  f"is {2 * 3600 / statistics.mean(cpu):.0f} runs/hour; the wall figure above is what this machine gave "
                  "with whatever else ran on it.", ""]
    lines += [
             stats_table(stats), "",
             "Goal rate: runs whose rover reached the goal among the feasible ones.  Contact rate: runs with at "
             "least one contact episode (moving obstacle or static) among all runs.  Runs with a moving contact: runs "
             "with at least one episode that began with the rover moving.  Contact episodes moving / standing: "
             "episodes that began with the rover faster / not faster than 0.05 m/s; rover closing: the moving ones "
             "where the rover's velocity toward the contact point exceeded 0.05 m/s (it drove into what it touched, "
             "rather than backing off or crossing in front of an obstacle that caught it).  Time ratio: time to goal over "
             "the obstacle-free optimum (Dr-inflated A* length / V_R), reached feasible runs.", ""]
    dec = decisions_by_kind(rows)
    if dec:
        lines += ["Decisions by (case, action): " + ", ".join(f"{k}: {v}" for k, v in sorted(dec.items())), ""]
    bad = [r for r in rows if (r["feasible"] and not r["reached"]) or r["contacts"]]
    if bad:
        lines += [f"## Failing runs ({len(bad)})", "", "| family | seed | reached | contacts (moving) | min clearance m | "
                  "exit | end | digest |", "|---|---|---|---|---|---|---|---|"]
        for r in bad[:200]:
            lines.append(f"| {r['family']} | {r['seed']} | {r['reached']} | {r['contacts']} ({r['contacts_moving']}) | "
                         f"{_num(r['min_clearance_m'])} | {r['exit_code']} | {r['end_reason']} | {r['digest']} |")
        lines.append("")
    if recordings:
        lines += ["## Recordings of failing runs", "",
                  "Each directory holds the scenario TOML (replay with `iaco-hil --scenario FILE` or `iaco-sim`), "
                  "planner.rrd and sim.rrd (open with `rerun`), and whether the recorded re-run gave the same digest.",
                  ""] + [f"- {p}" for p in recordings] + [""]
    if plots:
        lines += ["## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots] + [""]
    text = "\n".join(lines)
    (out / "report.md").write_text(text)
    return text


@dataclass
class PairedOutcome:
    name: str
    a: int          # runs of arm A with the event
    b: int
    n: int
    test: McNemar


def pair_rows(rows_a: list[dict], rows_b: list[dict]) -> list[tuple[dict, dict]]:
    """The (arm A row, arm B row) of each (family, seed) both arms ran, in that order."""
    key = lambda r: (r["family"], r["seed"])  # noqa: E731
    A, B = {key(r): r for r in rows_a}, {key(r): r for r in rows_b}
    return [(A[k], B[k]) for k in sorted(set(A) & set(B))]


def paired(rows_a: list[dict], rows_b: list[dict]) -> list[PairedOutcome]:
    """Per outcome (failure, contact, not reached among feasible): counts per arm and the
    exact McNemar test on the discordant seeds."""
    pairs = pair_rows(rows_a, rows_b)
    events = {"failure (feasible and not reached, or any contact)": lambda r: (r["feasible"] and not r["reached"]) or r["contacts"] > 0,
              "any contact": lambda r: r["contacts"] > 0,
              "moving contact": lambda r: r["contacts_moving"] > 0,
              "closing contact (the rover drove into it)": lambda r: r["contacts_closing"] > 0,
              "not reached (feasible seeds)": lambda r: r["feasible"] and not r["reached"]}
    if not all("contacts_closing" in r for pair in pairs for r in pair):    # rows that predate the field
        del events["closing contact (the rover drove into it)"]
    out = []
    for name, ev in events.items():
        ea = [bool(ev(a)) for a, _ in pairs]
        eb = [bool(ev(b)) for _, b in pairs]
        only_a = sum(1 for x, y in zip(ea, eb) if x and not y)
        only_b = sum(1 for x, y in zip(ea, eb) if y and not x)
        out.append(PairedOutcome(name, sum(ea), sum(eb), len(pairs), mcnemar_exact(only_a, only_b)))
    return out


@dataclass
class PairedTime:
    n: int                      # seeds both arms reached (feasible)
    b_faster: int
    a_faster: int
    ties: int                   # equal to within TIME_TIE_S
    median_diff_s: float | None  # median of B - A (s)
    median_ratio: float | None  # median of B / A
    test: McNemar               # exact two-sided sign test: b = A faster, c = B faster


#: Times to goal (s) closer than this are a tie in the paired time test (the sim steps 0.01 s).
TIME_TIE_S = 1e-6


def paired_time(rows_a: list[dict], rows_b: list[dict]) -> PairedTime:
    """Time to goal on the seeds both arms reached: how often each arm was faster and the
    exact sign test on those seeds (ties left out), with the median paired difference."""
    both = [(a["time_to_goal_s"], b["time_to_goal_s"]) for a, b in pair_rows(rows_a, rows_b)
            if a["feasible"] and a["reached"] and b["reached"]
            and a.get("time_to_goal_s") is not None and b.get("time_to_goal_s") is not None]
    diffs = [b - a for a, b in both]
    b_faster = sum(1 for d in diffs if d < -TIME_TIE_S)
    a_faster = sum(1 for d in diffs if d > TIME_TIE_S)
    return PairedTime(len(both), b_faster, a_faster, len(diffs) - b_faster - a_faster, quantile(diffs, 0.5),
                      quantile([b / a for a, b in both if a > 0], 0.5), mcnemar_exact(a_faster, b_faster))


def ab_report(rows_a: list[dict], rows_b: list[dict], header: str, config_a: str, config_b: str,
              wall_s: float, out: Path, wall_is_sum: bool = False) -> str:
    """``wall_s``: the campaign's elapsed wall time, or (``wall_is_sum``, a report written
    again from stored rows) the sum of the runs' own wall times, which parallel workers
    overlap."""
    res = paired(rows_a, rows_b)
    n = res[0].n if res else 0
    wall = (f"the runs' own wall times sum to {wall_s:.0f} s (elapsed time not stored)" if wall_is_sum
            else f"in {wall_s:.0f} s wall")
    lines = [f"# {header}", "", f"arm A: `{config_a}`  ", f"arm B: `{config_b}`  ",
             f"{n} paired seeds, {len(rows_a) + len(rows_b)} runs; {wall}.", "",
             "| outcome | A | B | difference B - A | discordant seeds (only A / only B) | exact McNemar p |",
             "|---|---|---|---|---|---|"]
    for r in res:
        d = (r.b - r.a) / r.n if r.n else float("nan")
        lines.append(f"| {r.name} | {r.a}/{r.n} | {r.b}/{r.n} | {100 * d:+.2f} points | {r.test.discordant} "
                     f"({r.test.b} / {r.test.c}) | {r.test.p_value:.4g} |")
    pt = paired_time(rows_a, rows_b)
    if pt.n:
        lines += ["", f"Time to goal on the {pt.n} seeds both arms reached: B faster on {pt.b_faster}, A faster on "
                  f"{pt.a_faster}, ties {pt.ties}; median B - A {pt.median_diff_s:+.2f} s, median B / A "
                  f"{pt.median_ratio:.3f}; exact sign test p = {pt.test.p_value:.4g}."]
    lines += ["", "Project rule: a behavioural parameter or rule is adopted only when an A/B on >= 2,000 paired "
              "seeds shows it at p < 0.05, written up under docs/experiments/.", ""]
    if n < 2000:
        lines += [f"Note: {n} paired seeds is fewer than the 2,000 the rule asks for; this A/B cannot adopt anything.", ""]
    lines += ["## Arm A", "", stats_table(family_stats(rows_a)), "", "## Arm B", "", stats_table(family_stats(rows_b)), ""]
    text = "\n".join(lines)
    (out / "report.md").write_text(text)
    return text
