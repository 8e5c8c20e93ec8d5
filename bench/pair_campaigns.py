"""Pair two ``iaco-campaign run`` results files by (family, seed) and print, per family, the
paired comparison an ``iaco-campaign ab`` would give on those seeds: goal rate, runs with
contact and with a moving contact, the exact McNemar test on the discordant seeds, and time to
goal (which arm was faster, the median ratio B / A, the exact sign test).

Use it to measure a change against an earlier campaign's rows without running arm A again
(the earlier rows must come from code whose runs are identical to today's arm A: same digests).

    .venv/bin/python bench/pair_campaigns.py A/results.jsonl B/results.jsonl

Either file may be gzipped (``.jsonl.gz``, as the experiment folders keep their rows).
"""

from __future__ import annotations

import argparse
import gzip
import json
import statistics
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from sim.campaign.report import pair_rows, paired, paired_time  # noqa: E402


def _rows(path: Path) -> list[dict]:
    text = gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz" else path.read_text()
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def _median_ratio(rows: list[dict]) -> str:
    ratios = [r["time_ratio"] for r in rows if r["feasible"] and r["reached"] and r.get("time_ratio")]
    return f"{statistics.median(ratios):.2f}" if ratios else "-"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path, help="arm A: results.jsonl")
    ap.add_argument("b", type=Path, help="arm B: results.jsonl")
    args = ap.parse_args()
    pairs = pair_rows(_rows(args.a), _rows(args.b))
    if not pairs:
        print("no (family, seed) in both files", file=sys.stderr)
        return 2
    print("| family | paired seeds | goal rate A → B (missed only by A / only by B, p) | contact runs A → B (only A / only B, p) | "
          "moving-contact runs A → B (only A / only B, p) | time: B faster / A faster, median B / A (sign p) | "
          "median time ratio A → B |")
    print("|---|---|---|---|---|---|---|")
    for fam in sorted({ra["family"] for ra, _ in pairs}):
        a = [ra for ra, _ in pairs if ra["family"] == fam]
        b = [rb for ra, rb in pairs if ra["family"] == fam]
        res = {p.name: p for p in paired(a, b)}
        pt = paired_time(a, b)
        feas = [(ra, rb) for ra, rb in zip(a, b) if ra["feasible"]]
        nr = res["not reached (feasible seeds)"]          # only A / only B: seeds the arm failed on
        goal = (f"{sum(ra['reached'] for ra, _ in feas)}/{len(feas)} → "
                f"{sum(rb['reached'] for _, rb in feas)}/{len(feas)} ({nr.test.b} / {nr.test.c}, {nr.test.p_value:.3g})")
        ct, mv = res["any contact"], res["moving contact"]
        time = (f"{pt.b_faster} / {pt.a_faster}, {pt.median_ratio:.3f} ({pt.test.p_value:.2g})" if pt.n else "-")
        print(f"| {fam} | {len(a)} | {goal} | {ct.a} → {ct.b} ({ct.test.b} / {ct.test.c}, {ct.test.p_value:.3g}) | "
              f"{mv.a} → {mv.b} ({mv.test.b} / {mv.test.c}, {mv.test.p_value:.3g}) | {time} | "
              f"{_median_ratio(a)} → {_median_ratio(b)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
