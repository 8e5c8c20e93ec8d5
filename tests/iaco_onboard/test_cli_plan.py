import json
import subprocess
import sys

import pytest

from iaco_onboard import cli_plan
from iaco_onboard.grid import validate_path
from iaco_onboard.maps import load_literature


def run(argv, capsys):
    code = cli_plan.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def map1(maps_dir):
    return maps_dir / "literature" / "winsleo_traditional_map1.txt"


def test_json_fields_header_start_goal(map1, capsys):
    code, out, err = run([map1, "--json", "--seed", "0"], capsys)
    assert code == 0 and err == ""
    d = json.loads(out)
    for key in ("status", "length", "path_rc", "path_cells", "first_best_iteration", "iterations", "time_s", "history"):
        assert key in d
    assert d["status"] == "ok" and d["length"] == pytest.approx(28.6274, abs=1e-4)
    assert d["path_rc"][0] == [0, 0] and d["path_rc"][-1] == [19, 19]
    assert d["path_cells"][0] == 1 and d["path_cells"][-1] == 400
    assert len(d["history"]) == d["iterations"] == 100
    assert {"best_so_far", "iteration_best", "iteration_mean", "ants_discarded", "rho"} <= set(d["history"][0])
    grid = load_literature(map1).grid
    assert validate_path(grid, [tuple(p) for p in d["path_rc"]], "cornercut") is None


def test_astar_and_rule(map1, capsys):
    code, out, _ = run([map1, "--planner", "astar", "--rule", "strict", "--json"], capsys)
    d = json.loads(out)
    assert code == 0 and d["length"] == pytest.approx(29.799, abs=1e-3) and d["history"] == []


def test_text_output(map1, capsys):
    code, out, _ = run([map1, "--planner", "aco", "--start", "0,0", "--goal", "19,19"], capsys)
    assert code == 0
    assert out.startswith("status: ok") and "path (cell numbers, Eq 1): 1 " in out and "first best iteration" in out


def test_smooth(map1, capsys):
    code, out, _ = run([map1, "--planner", "astar", "--smooth", "--json"], capsys)
    d = json.loads(out)
    assert code == 0 and len(d["waypoints_rc"]) < len(d["path_rc"]) and d["waypoints_length"] <= d["length"]


@pytest.mark.parametrize("argv_tail,needle", [
    (["--start", "1,2"], "obstacle"),           # (1,2) is an obstacle in map1
    (["--goal", "30,30"], "outside"),
    (["--start", "a,b"], "R,C"),
    (["--planner", "dijkstra"], "invalid choice"),
])
def test_bad_input_exit_2(map1, capsys, argv_tail, needle):
    code, out, err = run([map1, *argv_tail], capsys)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and needle in err


def test_bad_map_and_config(tmp_path, map1, capsys):
    bad = tmp_path / "bad.txt"
    bad.write_text("0 0\n0 7\n")
    code, _, err = run([bad, "--start", "0,0", "--goal", "1,0"], capsys)
    assert code == 2 and "bad.txt:2" in err and len(err.strip().splitlines()) == 1
    cfg = tmp_path / "p.toml"
    cfg.write_text("[iaco]\nants = 10\nbogus = 1\n")
    code, _, err = run([map1, "--config", cfg], capsys)
    assert code == 2 and "bogus" in err
    cfg.write_text("[iaco]\nants = 10\niterations = 7\n")
    code, out, _ = run([map1, "--config", cfg, "--json"], capsys)
    assert code == 0 and json.loads(out)["iterations"] == 7


def test_shipped_config_is_valid(map1, capsys):
    from pathlib import Path
    cfg = Path(cli_plan.__file__).resolve().parents[1] / "configs" / "planner.toml"
    code, out, _ = run([map1, "--config", cfg, "--json", "--seed", "0"], capsys)
    assert code == 0 and json.loads(out)["iterations"] == 100


def test_no_path_exit_3(tmp_path, capsys):
    m = tmp_path / "wall.txt"
    m.write_text("0 1 0\n0 1 0\n0 1 0\n")
    code, out, err = run([m, "--start", "0,0", "--goal", "0,2", "--json"], capsys)
    assert code == 3 and json.loads(out)["status"] == "no_path" and json.loads(out)["path_rc"] == []


def test_plot_and_subprocess(map1, tmp_path):
    png = tmp_path / "out.png"
    proc = subprocess.run([sys.executable, "-m", "iaco_onboard.cli_plan", str(map1), "--json", "--plot", str(png),
                           "--seed", "3"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["seed"] == 3
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
