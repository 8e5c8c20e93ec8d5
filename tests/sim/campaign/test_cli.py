"""``iaco-campaign``: a 20-run SIL campaign, the A/B, recordings of failing runs, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sim.campaign.cli import main

REPO = Path(__file__).resolve().parents[3]
FIELDS = ("family", "seed", "feasible", "reached", "contacts", "contacts_moving", "min_clearance_m", "evasions_overruled",
          "time_to_goal_s", "optimum_s", "wall_s", "digest")


def _rows(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_a_20_run_sil_campaign(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["run", "--family", "paper", "--n", "20", "--first-seed", "1000", "--jobs", "2",
                 "--record-failures", "0", "--out", str(out)]) == 0
    rows = _rows(out)
    assert [r["seed"] for r in rows] == list(range(1000, 1020))
    for r in rows:
        for k in FIELDS:
            assert k in r, k
        assert r["mode"] == "sil" and len(r["digest"]) == 16
    assert len({r["digest"] for r in rows}) == 20
    feas = [r for r in rows if r["feasible"]]
    assert sum(r["reached"] for r in feas) >= 0.8 * len(feas)     # today's planner reaches most goals
    text = (out / "report.md").read_text()
    assert "| paper | 20 |" in text and "95 % CI" in text
    for png in ("contact_rate.png", "time_ratio.png", "decisions.png"):
        assert (out / png).stat().st_size > 1000
    assert "runs/hour" in capsys.readouterr().out


def test_failing_runs_are_recorded_with_their_scenario(tmp_path):
    out = tmp_path / "f"
    # 3 s of sim time cannot reach the goal: a failing run
    assert main(["run", "--family", "paper", "--n", "1", "--first-seed", "1004", "--jobs", "1",
                 "--max-sim-s", "3", "--out", str(out), "--no-progress"]) == 0
    (row,) = _rows(out)
    assert row["feasible"] and not row["reached"]
    assert not (out / "results.partial.jsonl").exists()     # only while a campaign runs
    d = out / "failing" / "paper_1004"
    assert (d / "planner.rrd").stat().st_size > 0 and (d / "sim.rrd").stat().st_size > 0
    rec = json.loads((d / "run.json").read_text())
    assert rec["same_digest"] is True          # recording does not change the run
    scenario = Path(rec["scenario"])
    assert scenario.name == "campaign_1004.toml" and d in scenario.parents
    assert "Recordings of failing runs" in (out / "report.md").read_text()
    from sim.scenario import load_scenario

    load_scenario(scenario)                    # the sim / iaco-hil can run it alone


def test_ab_reports_mcnemar_on_paired_seeds(tmp_path, capsys):
    cfg = REPO / "configs" / "onboard.toml"
    out = tmp_path / "ab"
    assert main(["ab", "--config-a", str(cfg), "--config-b", str(cfg), "--family", "paper", "--n", "2",
                 "--jobs", "1", "--max-sim-s", "4", "--record-failures", "0", "--out", str(out), "--no-progress"]) == 0
    rows = _rows(out)
    a = {r["seed"]: r["digest"] for r in rows if r["arm"] == "A"}
    b = {r["seed"]: r["digest"] for r in rows if r["arm"] == "B"}
    assert a == b and len(a) == 2              # the same config on the same seeds: the same runs
    text = (out / "report.md").read_text()
    assert "exact McNemar p" in text and "discordant" in text and "2,000 paired seeds" in text
    assert "| 0 (0 / 0) | 1 |" in text
    if any(r["reached"] for r in rows):
        assert "B faster on 0, A faster on 0" in text and "sign test p = 1." in text
    assert "s wall." in text                   # the campaign's elapsed time ...
    assert main(["report", str(out)]) == 0
    assert "own wall times sum to" in (out / "report.md").read_text()   # ... not known again from the rows


@pytest.mark.parametrize("argv, what", [
    (["run", "--family", "nope", "--n", "1"], "unknown family"),
    (["run", "--family", "paper", "--n", "0"], "--n must be > 0"),
    (["run", "--family", "paper", "--n", "1", "--config", "/nonexistent.toml"], "file not found"),
    (["run", "--family", "paper", "--n", "1", "--ray-address", "auto"], "needs --backend ray"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, what):
    assert main(argv + ["--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert what in err and len(err.splitlines()) == 1


def test_scenario_command_writes_a_replayable_file(tmp_path, capsys):
    assert main(["scenario", "--family", "walker", "--seed", "5", "--out", str(tmp_path)]) == 0
    from sim.scenario import load_scenario

    sc = load_scenario(tmp_path / "walker" / "walker_5.toml")
    assert all(t.spec.motion == "walker" for t in sc.tracks)


def test_report_of_a_campaign_stopped_half_way(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["run", "--family", "paper,walker", "--n", "1", "--first-seed", "1004", "--jobs", "1",
                 "--max-sim-s", "2", "--record-failures", "0", "--out", str(out), "--no-progress"]) == 0
    done = (out / "results.jsonl").read_text()
    (out / "results.jsonl").unlink()
    (out / "report.md").unlink()
    # what a stopped campaign leaves: the rows it finished, the last one cut mid-write
    (out / "results.partial.jsonl").write_text(done + '{"family": "paper", "se')
    assert main(["report", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "stopped before it ended" in text and "| paper | 1 |" in text and "| walker | 1 |" in text
    assert main(["report", str(tmp_path / "nothing")]) == 2
    assert "no results.jsonl" in capsys.readouterr().err


def test_ab_interleaves_the_arms_seed_by_seed(tmp_path):
    cfg = REPO / "configs" / "onboard.toml"
    out = tmp_path / "ab"
    assert main(["ab", "--config-a", str(cfg), "--config-b", str(cfg), "--family", "paper", "--n", "2",
                 "--jobs", "1", "--max-sim-s", "1", "--record-failures", "0", "--out", str(out), "--no-progress"]) == 0
    assert [(r["seed"], r["arm"]) for r in _rows(out)] == [(1000, "A"), (1000, "B"), (1001, "A"), (1001, "B")]
