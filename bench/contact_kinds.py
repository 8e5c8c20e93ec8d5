"""Sort the moving contacts of campaign runs by what the rover was doing when they began.

For each (family, seed) the run is repeated in SIL (same seed, same run) and every contact
episode that began with the rover moving (faster than the campaign's
``MOVING_CONTACT_SPEED_M_S``) is put in one of these kinds:
- ``evading``: an evasion manoeuvre was under way;
- ``backing out``: a RETREAT of the last 5 s, the rover reversing;
- ``leaving a band``: a "continue" inside a route's band among the last two decisions;
- ``following the path``: anything else.
Each episode is also marked when, in the 1.5 s before it, the executive had found the obstacle
already inside its clearance ("... inside the ... clearance: stop"), and carries the rover's
closing speed (``rover_closing_m_s``: its velocity toward the contact point; above
``MOVING_CONTACT_SPEED_M_S`` the rover drove into what it touched, the campaign's
``contacts_closing``).

    .venv/bin/python bench/contact_kinds.py --family loop --seeds 20267 20271
    .venv/bin/python bench/contact_kinds.py --family loop --from-results DIR/results.jsonl

``--from-results`` takes the seeds of a campaign's rows that had a moving contact.  Prints
one line per episode and a tally (``--json``: the tally as JSON, last line).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from sim.campaign.families import make_case  # noqa: E402
from sim.campaign.sil import MOVING_CONTACT_SPEED_M_S, run_sil  # noqa: E402


def kinds(family: str, seed: int, work: Path) -> list[tuple[float, float, float, str, bool]]:
    """(start s, rover speed m/s, closing speed m/s, kind, obstacle already inside the
    clearance) per moving contact."""
    case = make_case(family, seed, work)
    res = run_sil(case.path, None)
    out = []
    for c in res.report.get("collisions", []):
        v = float(c.get("rover_speed_m_s", 0.0))
        if abs(v) <= MOVING_CONTACT_SPEED_M_S:
            continue
        t = float(c["t_start_s"])
        before = [e for e in res.events if e.get("t_s", 0.0) <= t]
        evasions = [e for e in before if e.get("kind") == "evasion"]
        decisions = [e for e in before if e.get("kind") == "decision" and e["t_s"] >= t - 5.0]
        if evasions and not evasions[-1]["reason"].startswith("evasion ended"):
            kind = "evading"
        elif v < 0 and any("back out" in e["reason"] for e in decisions):
            kind = "backing out"
        elif any("continue" in e["reason"] and "band" in e["reason"] for e in decisions[-2:]):
            kind = "leaving a band"
        else:
            kind = "following the path"
        inside = any("clearance: stop" in e["reason"] for e in decisions if e["t_s"] >= t - 1.5)
        out.append((t, v, float(c.get("rover_closing_m_s", float("nan"))), kind, inside))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", required=True)
    ap.add_argument("--seeds", type=int, nargs="*", default=[])
    ap.add_argument("--from-results", type=Path, help="a campaign's results.jsonl: its moving-contact seeds")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    seeds = list(args.seeds)
    if args.from_results is not None:
        rows = [json.loads(line) for line in args.from_results.read_text().splitlines() if line.strip()]
        seeds += [r["seed"] for r in rows if r["family"] == args.family and r["contacts_moving"] > 0]
    if not seeds:
        print("no seeds (give --seeds or --from-results)", file=sys.stderr)
        return 2
    tally: collections.Counter = collections.Counter()
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            for t, v, closing, kind, inside in kinds(args.family, seed, Path(tmp)):
                tally[kind] += 1
                tally[f"{kind}, obstacle already inside the clearance"] += inside
                tally[f"{kind}, rover closing"] += closing > MOVING_CONTACT_SPEED_M_S
                print(f"{args.family} {seed}: {t:7.2f} s  {v:+.2f} m/s  closing {closing:+.2f} m/s  {kind}"
                      f"{'  (obstacle already inside the clearance)' if inside else ''}")
    n = sum(v for k, v in tally.items() if ',' not in k)
    closing = sum(v for k, v in tally.items() if k.endswith(", rover closing"))
    print(f"{n} moving contacts in {len(seeds)} runs, {closing} with the rover closing on what it touched:")
    for k in sorted(tally):
        print(f"  {k}: {tally[k]}")
    if args.json:
        print(json.dumps(dict(tally)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
