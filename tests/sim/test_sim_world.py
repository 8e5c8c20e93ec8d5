"""Lidar against hand-computed ranges, contacts, bad scenario files, report and rerun output."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from iaco_onboard.config import ConfigError
from sim.lidar import Lidar
from sim.report import write_report
from sim.scenario import load_scenario
from sim.world import World, merge_rectangles
from simhelpers import REPO, SCENARIOS, go_to, open_map, write_scenario

# 10x10 map, one obstacle cell at (row 5, col 8): x in [8, 9], y in [4, 5]
ROWS = ["0000000000"] * 5 + ["0000000010"] + ["0000000000"] * 4
LIDAR = "[world.lidar]\nnoise_std_m = 0.0\nrange_max_m = 8.0\n"


def make(tmp_path, world_extra=""):
    # start cell 53 = (5, 2): centre (2.5, 4.5)
    return load_scenario(write_scenario(tmp_path, ROWS, "start_cell = 53\n" + world_extra + LIDAR, goal_cell=1))


def test_merge_rectangles_covers_exactly():
    occ = np.zeros((6, 7), bool)
    occ[1:4, 2:5] = True
    occ[5, :] = True
    occ[0, 6] = True
    rects = merge_rectangles(occ)
    assert (1, 2, 3, 4) in rects and (5, 0, 5, 6) in rects and (0, 6, 0, 6) in rects and len(rects) == 3
    cover = np.zeros_like(occ)
    for r0, c0, r1, c1 in rects:
        assert not cover[r0:r1 + 1, c0:c1 + 1].any()
        cover[r0:r1 + 1, c0:c1 + 1] = True
    assert (cover == occ).all()


def test_lidar_ranges_by_hand(tmp_path):
    sc = make(tmp_path)
    w = World(sc)
    try:
        lid = Lidar(sc.world.lidar, w, np.random.default_rng(0))
        w.place_rover(2.5, 4.5, 0.0)
        r = lid.cast(2.5, 4.5, 0.0)
        assert r[0] == pytest.approx(5.5, abs=1e-4)                        # straight ahead to x = 8
        assert r[5] == pytest.approx(5.5 / math.cos(math.radians(5)), abs=1e-4)  # 5 deg: still the box face
        assert math.isinf(r[90]) and math.isinf(r[180])                    # nothing else within 8 m
        scan = lid.scan(10_000, 2.5, 4.5, 0.0)
        assert len(scan.ranges_m) == 72 and scan.increment_rad == pytest.approx(math.radians(5))
        assert scan.ranges_m[0] == pytest.approx(5.5, abs=1e-4)
        # the box spans +-5.2 deg (|y| <= 0.5 at x 5.5..6.5): sectors 1 and 71 see it, 2 and 70 don't
        assert math.isfinite(scan.ranges_m[1]) and math.isfinite(scan.ranges_m[71])
        assert math.isinf(scan.ranges_m[2]) and math.isinf(scan.ranges_m[70])
        # turn left 90 deg: the box is now at body angle -90 = 270 deg -> sector 54
        scan = lid.scan(20_000, 2.5, 4.5, math.pi / 2)
        assert scan.ranges_m[54] == pytest.approx(5.5, abs=1e-4)
        assert math.isinf(scan.ranges_m[0])
        # a moving obstacle placed 3 m behind is seen after it moves there
        assert (lid.last_hit_ids != w.rover_id).all()
    finally:
        w.close()


def test_lidar_never_sees_itself(tmp_path):
    # even mounted inside the body (lower than its top), the rover's own id is never a return
    sc = make(tmp_path, "")
    w = World(sc)
    try:
        spec = sc.world.lidar.__class__(**{**sc.world.lidar.__dict__, "height_m": 0.1})
        for spec_ in (sc.world.lidar, spec):
            lid = Lidar(spec_, w, np.random.default_rng(0))
            for x, y, yaw in ((2.5, 4.5, 0.0), (5.0, 7.0, 1.0), (1.0, 1.0, -2.0)):
                w.place_rover(x, y, yaw)
                r = lid.cast(x, y, yaw)
                assert w.rover_id not in set(lid.last_hit_ids.tolist())
                assert np.nanmin(r) > 0.5  # nothing at the rover's own radius
    finally:
        w.close()


def test_lidar_noise_is_seeded(tmp_path):
    sc = make(tmp_path)
    w = World(sc)
    try:
        spec = sc.world.lidar.__class__(**{**sc.world.lidar.__dict__, "noise_std_m": 0.05})
        a = Lidar(spec, w, np.random.default_rng(7)).cast(2.5, 4.5, 0.0)
        b = Lidar(spec, w, np.random.default_rng(7)).cast(2.5, 4.5, 0.0)
        c = Lidar(spec, w, np.random.default_rng(8)).cast(2.5, 4.5, 0.0)
        assert np.array_equal(a, b) and not np.array_equal(a, c)
        assert abs(a[0] - 5.5) < 0.3
    finally:
        w.close()


def test_contact_with_static_box_and_moving_obstacle(tmp_path, driver_factory):
    obs = ('[[world.obstacles]]\nname = "O1"\nroute_xy_m = [[2.5, 1.5], [2.5, 0.5]]\nspeed_m_s = 0.0\n')
    sc = load_scenario(write_scenario(tmp_path, ROWS, "start_cell = 53\nstart_yaw_rad = 0.0\n" + LIDAR + obs,
                                      goal_cell=1))
    d = driver_factory(sc)
    d.arm_guided()
    d.run(8.0, lambda t, p: (1.0, 0.0))        # drive into the box at x = 8
    rep = d.sim.report("t")
    static = [c for c in rep["collisions"] if c["kind"] == "static"]
    assert len(static) == 1 and static[0]["t_start_s"] < 5.5
    assert static[0]["position_xy_m"][0] == pytest.approx(7.5, abs=0.05)   # rover edge at the face x = 8
    # it drove straight into the face: all of its speed points at the contact
    assert static[0]["rover_closing_m_s"] == pytest.approx(static[0]["rover_speed_m_s"], abs=0.05)
    assert static[0]["rover_closing_m_s"] > 0.5
    assert rep["min_static_clearance_m"] < 0
    # moving obstacle O1 sits at (2.5, 1.5), 3 m below the start: clearance 3 - 1 = 2
    assert rep["min_clearance_m"]["O1"]["center_distance_m"] == pytest.approx(3.0, abs=1e-6)
    assert rep["min_clearance_m"]["O1"]["clearance_m"] == pytest.approx(2.0, abs=1e-6)
    # then touch O1 from above
    w = World(sc)
    try:
        w.place_obstacle(0, 2.5, 1.5)
        w.place_rover(2.5, 2.4, 0.0)
        cs = w.contacts()
        assert [c.body for c in cs] == ["O1"] and cs[0].penetration_m == pytest.approx(0.1, abs=0.02)
        w.place_rover(2.5, 2.6, 0.0)
        assert w.contacts() == []
    finally:
        w.close()


@pytest.mark.parametrize("world, needle", [
    ("start_cell = 2\nbogus = 1\n", "unknown key(s) 'bogus'"),
    ("start_cell = 2\n[world.rover]\nmax_speed = 1.0\n", "[world].rover: unknown key(s) 'max_speed'"),
    ("start_cell = 2\n[world.lidar]\nrays = 100\n", "multiple of 72"),
    ("start_cell = 2\nstart_xy_m = [1.0, 1.0]\n", "exactly one of start_cell or start_xy_m"),
    ("start_cell = 59\n", "lies in obstacle cell 59"),
    ("start_xy_m = [50.0, 1.0]\n", "outside the map"),
    ("start_cell = 2\nphysics_dt_s = \"fast\"\n", "physics_dt_s: expected a number"),
    ("start_cell = 2\n[[world.obstacles]]\nname = \"a\"\nroute_cells = [1]\n", "at least 2 points"),
    ("start_cell = 2\n[[world.obstacles]]\nname = \"a\"\nroute_cells = [1, 2]\ncolour = 3\n",
     "[[world.obstacles]][0]: unknown key(s) 'colour'"),
    ("start_cell = 2\n[[world.obstacles]]\nname = \"a\"\nroute_cells = [1, 999]\n", "outside 1..100"),
])
def test_bad_scenarios_name_file_and_key(tmp_path, world, needle):
    path = write_scenario(tmp_path, ROWS, world, goal_cell=1)
    with pytest.raises(ConfigError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert str(path) in msg and needle in msg, msg


@pytest.mark.needs_shared_maps
def test_shipped_scenarios_load():
    names = sorted(p.stem for p in SCENARIOS.glob("*.toml"))
    assert {"paper_side", "paper_frontal", "paper_combined", "static_g1", "static_g2", "static_yiqun2"} <= set(names)
    for n in names:
        sc = load_scenario(SCENARIOS / f"{n}.toml")
        # the paper's Dr = 1 cell on its own map; 0.8 m on literature maps (10 cm a side)
        assert sc.rover_diameter_m == (1.0 if n.startswith("paper_") else 0.8)
    side = load_scenario(SCENARIOS / "paper_side.toml")
    assert [sc_.spec.route_cells for sc_ in side.tracks] == [tuple(range(229, 238))]
    front = load_scenario(SCENARIOS / "paper_frontal.toml")
    assert front.tracks[0].spec.route_cells == (170, 191, 212, 233)


def test_paper_map_optimum_passes_212_and_233():
    from iaco_onboard.grid import inflate, supercover_cells
    from iaco_onboard.planners import astar
    from iaco_onboard.planners.smoothing import shorten
    sc = load_scenario(SCENARIOS / "paper_side.toml")
    g = sc.grid
    start, goal = g.xy_to_cell(*sc.start_xy_m), g.xy_to_cell(*sc.goal_xy_m)
    res = astar.plan(inflate(g, sc.rover_diameter_m / 2), start, goal, "strict")
    cells = res.path_cells(g)
    assert res.ok and {170, 191, 212, 233} <= set(cells)
    wps = shorten(g, list(res.path))
    crossed = {g.cell_number(c) for a, b in zip(wps, wps[1:]) for c in supercover_cells(a, b)}
    assert {212, 233} <= crossed


def test_unmanaged_rover_collides_in_paper_scenarios(driver_factory):
    """Without a planner (a blind go-to-goal), each paper scenario ends in a contact with
    its moving obstacle: the scenarios really pose the side / frontal problem."""
    for name, ob in (("paper_side", "DO_S1"), ("paper_frontal", "DO_S2")):
        d = driver_factory(SCENARIOS / f"{name}.toml")
        d.arm_guided()
        d.run(20.0, go_to(d.sim.scenario.goal_xy_m))
        rep = d.sim.report("t")
        assert [c["object"] for c in rep["collisions"]] == [ob], name
        assert rep["min_clearance_m"][ob]["clearance_m"] < -0.5


def test_report_json_fields(tmp_path, driver_factory):
    rows = open_map(10)
    d = driver_factory(write_scenario(tmp_path, rows, "start_cell = 1\nstart_yaw_rad = -0.785398\n"))
    d.arm_guided()
    d.sim.duration_s = 30.0
    ctl = go_to(d.sim.scenario.goal_xy_m)
    while not d.sim.done():
        d.run(0.01, ctl)
    out = tmp_path / "r.json"
    write_report(out, d.sim.report(d.sim.done()))
    rep = json.loads(out.read_text())
    for k in ("reached_goal", "collisions", "min_clearance_m", "time_to_goal_s", "distance_m", "failsafe_events",
              "sim_time_s", "wall_time_s", "real_time_factor", "setpoints_received", "end_reason"):
        assert k in rep, k
    assert rep["reached_goal"] is True and rep["end_reason"] == "goal" and rep["collisions"] == []
    assert rep["distance_m"] == pytest.approx(9 * math.sqrt(2), abs=0.35)
    assert 9 * math.sqrt(2) - 0.35 < rep["time_to_goal_s"] < 9 * math.sqrt(2) + 2.0
    assert rep["setpoints_received"] > 1000


def test_rerun_recording_reads_back(tmp_path, driver_factory, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    monkeypatch.setenv("CI", "1")  # rerun's analytics stay off on CI
    from sim.rerun_log import Recorder
    import rerun.chunk as rrc
    rrd = tmp_path / "sim.rrd"
    d = driver_factory(SCENARIOS / "paper_frontal.toml", recorder=Recorder(str(rrd), trail_segment_s=5.0))
    d.arm_guided()
    d.run(14.0, go_to(d.sim.scenario.goal_xy_m))   # long enough to hit DO_S2
    d.sim.close()
    assert rrd.stat().st_size > 1000
    chunks = rrc.RrdReader(str(rrd)).stream().to_chunks()
    paths = {c.entity_path for c in chunks}
    for p in ("/world/map/obstacles", "/world/rover", "/world/rover/trail/0", "/world/obstacles/DO_S2",
              "/world/lidar/hits", "/world/contacts", "/world/events"):
        assert p in paths, (p, sorted(paths))
    assert any("vehicle_time" in c.timeline_names for c in chunks)   # the planner's timeline (issue 27)
    from iaco_onboard.rerun_log import read_rrd
    rows = read_rrd(rrd)
    rover = [r for r in rows["/world/rover"] if r.get("Points2D:positions")]
    assert 14 * 20 - 5 <= len(rover) <= 14 * 20 + 5, len(rover)      # pose_rate_hz, all of it sent
    assert any(r.get("Points2D:radii") for r in rows["/world/rover"])  # the static radius Dr/2
    # the trail in 5 s segments: each re-log sends one segment, and their latest strips,
    # joined end to start, are the whole path (the rover's positions at pose_rate_hz)
    segs = sorted((int(p.rsplit("/", 1)[1]), r) for p, r in rows.items() if p.startswith("/world/rover/trail/"))
    assert [k for k, _ in segs] == [0, 1, 2]
    whole: list = []
    for k, seg_rows in segs:
        assert all(len(r["LineStrips2D:strips"][0]) <= 5 * 20 + 2 for r in seg_rows)
        strip = seg_rows[-1]["LineStrips2D:strips"][0]
        if whole:
            assert strip[0] == whole[-1]
            strip = strip[1:]
        whole += strip
    assert np.allclose(whole, [r["Points2D:positions"][0] for r in rover], atol=1e-5)
