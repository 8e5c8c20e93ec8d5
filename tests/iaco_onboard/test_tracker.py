"""ObstacleTracker on synthetic scans: ray-cast circles in a small known map, no sim."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iaco_onboard.config import ConfigError, from_dict
from iaco_onboard.grid import OccupancyGrid
from iaco_onboard.scan_obstacles import StaticMapTest, scan_to_points
from iaco_onboard.tracker import ObstacleTracker, TrackerParams

MAX_RANGE = 12.0


def walled_grid(n: int = 20, blocks=((5, 5),)) -> OccupancyGrid:
    occ = np.zeros((n, n), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for r, c in blocks:
        occ[r, c] = True
    return OccupancyGrid(occ)


def raycast(grid: OccupancyGrid, pose, circles, n_sectors=72, sub_rays=5, rng=None, noise_m=0.0):
    """Sector scan (min range per sector, MAVLink OBSTACLE_DISTANCE style) from pose
    (x, y, yaw) against the grid's occupied cells and circles [(cx, cy, radius)].
    Returns (body angles, ranges) with inf where nothing is within MAX_RANGE."""
    x, y, yaw = pose
    inc = 2 * math.pi / n_sectors
    angles = np.arange(n_sectors) * inc
    sub = angles[:, None] + (np.arange(sub_rays) + 0.5) / sub_rays * inc - 0.5 * inc
    world = (yaw + sub).reshape(-1)
    d = np.stack([np.cos(world), np.sin(world)], axis=1)
    ts = np.arange(0.0, MAX_RANGE, 0.01)
    px = x + d[:, 0:1] * ts[None, :]
    py = y + d[:, 1:2] * ts[None, :]
    col = np.floor(px / grid.resolution_m).astype(int)
    row = grid.rows - 1 - np.floor(py / grid.resolution_m).astype(int)
    inb = (row >= 0) & (row < grid.rows) & (col >= 0) & (col < grid.cols)
    hit = np.ones_like(inb)
    hit[inb] = grid.occupied[row[inb], col[inb]]
    first = np.where(hit.any(axis=1), ts[np.argmax(hit, axis=1)], np.inf)
    for cx, cy, rad in circles:  # analytic ray-circle
        oc = np.array([x - cx, y - cy])
        b = d @ oc
        c = oc @ oc - rad * rad
        disc = b * b - c
        t = np.where(disc >= 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
        t = np.where(t > 0, t, np.inf)
        first = np.minimum(first, t)
    ranges = first.reshape(n_sectors, sub_rays).min(axis=1)
    if rng is not None and noise_m > 0:
        ranges = ranges + rng.normal(0.0, noise_m, ranges.shape)
    ranges = np.where(ranges < MAX_RANGE, ranges, np.inf)
    return angles, ranges


def run(tracker, grid, pose_fn, circles_fn, t_end, dt=0.1, **kw):
    tracks = []
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        pose = pose_fn(t)
        a, r = raycast(grid, pose, circles_fn(t), **kw)
        tracks = tracker.update(t, pose[0], pose[1], pose[2], a, r)
    return tracks


def test_static_test_explains_wall_returns_not_free_space():
    g = walled_grid()
    st = StaticMapTest(g, 0.5)
    pts = np.array([[1.0, 10.0],    # on the face of the left wall (cells col 0 end at x = 1)
                    [1.4, 10.0],    # 0.4 m off the wall: within tolerance
                    [10.0, 10.0],   # open space
                    [-3.0, 4.0]])   # outside the map
    assert st.explains(pts).tolist() == [True, True, False, True]


def test_static_only_scans_make_no_track():
    g = walled_grid(blocks=((5, 5), (12, 14), (13, 14)))
    tr = ObstacleTracker(g)
    rng = np.random.default_rng(1)
    # the rover drives across the map while scanning walls and blocks
    tracks = run(tr, g, lambda t: (3.5 + 0.8 * t, 9.5 + 0.3 * t, 0.2 * t), lambda t: [], 10.0,
                 rng=rng, noise_m=0.02)
    assert tracks == []
    assert tr.last_scan is not None and tr.last_scan.static.all()


def test_one_crossing_obstacle_gives_one_track_with_its_velocity():
    g = walled_grid()
    tr = ObstacleTracker(g)
    rng = np.random.default_rng(2)
    circle = lambda t: [(10.0, 4.0 + 1.0 * t, 0.5)]  # noqa: E731  crossing upwards at 1 m/s
    tracks = run(tr, g, lambda t: (3.5, 10.5, 0.0), circle, 8.0, rng=rng, noise_m=0.02)
    confirmed = [t for t in tracks if t.confirmed]
    assert len(confirmed) == 1
    t = confirmed[0]
    assert abs(t.vx_m_s - 0.0) < 0.2 and abs(t.vy_m_s - 1.0) < 0.2, (t.vx_m_s, t.vy_m_s)
    assert math.hypot(t.x_m - 10.0, t.y_m - 12.0) < 0.35
    assert 0.6 <= t.diameter_m <= 1.6
    assert t.route is None  # it never reversed


def test_two_obstacles_give_two_tracks():
    g = walled_grid()
    tr = ObstacleTracker(g)
    circles = lambda t: [(12.0, 5.0 + t, 0.5), (8.0, 15.0 - 0.5 * t, 0.5)]  # noqa: E731
    tracks = run(tr, g, lambda t: (3.5, 10.5, 0.0), circles, 4.0)
    confirmed = sorted((t for t in tracks if t.confirmed), key=lambda t: t.x_m)
    assert len(confirmed) == 2
    slow, fast = confirmed
    assert abs(slow.vy_m_s + 0.5) < 0.2 and abs(fast.vy_m_s - 1.0) < 0.2
    assert math.hypot(fast.x_m - 12.0, fast.y_m - 9.0) < 0.4
    assert math.hypot(slow.x_m - 8.0, slow.y_m - 13.0) < 0.4
    assert slow.id != fast.id


def triangle(t: float, a: float, b: float, speed: float) -> float:
    """Reciprocating coordinate between a and b starting at a."""
    length = b - a
    m = (speed * t) % (2 * length)
    return a + (m if m <= length else 2 * length - m)


def test_reversing_obstacle_learns_its_route():
    g = walled_grid()
    tr = ObstacleTracker(g, TrackerParams(single_turn_end="seen"))
    rng = np.random.default_rng(3)
    circles = lambda t: [(triangle(t, 7.0, 12.0, 1.0), 14.0, 0.5)]  # noqa: E731  x in 7..12 at y=14
    tracks = run(tr, g, lambda t: (9.5, 6.5, 1.57), lambda t: circles(t), 6.5, rng=rng, noise_m=0.02)
    assert len(tracks) == 1  # one reversal (x = 12 at t = 5) so far
    assert len(tracks[0].turning_points) == 1
    assert abs(tracks[0].turning_points[0][0] - 12.0) < 0.4
    # one reversal is enough for a route: B = the turn, A = the farthest centre seen the other way
    (ax, ay), (bx, by) = tracks[0].route
    assert abs(bx - 12.0) < 0.4 and abs(ax - 7.0) < 0.5 and abs(ay - 14.0) < 0.4 and abs(by - 14.0) < 0.4
    for k in range(66, 121):  # continue to t = 12 s: second reversal at t = 10 (x = 7)
        t = k * 0.1
        a, r = raycast(g, (9.5, 6.5, 1.57), circles(t), rng=rng, noise_m=0.02)
        tracks = tr.update(t, 9.5, 6.5, 1.57, a, r)
    assert len(tracks) == 1
    route = tracks[0].route
    assert route is not None
    (ax, ay), (bx, by) = route
    assert abs(ax - 12.0) < 0.4 and abs(bx - 7.0) < 0.4  # A = older turn (12), B = newer (7)
    assert abs(ay - 14.0) < 0.4 and abs(by - 14.0) < 0.4
    assert tracks[0].cruise_speed_m_s == pytest.approx(1.0, abs=0.25)


def test_single_reversal_far_end_from_the_static_map():
    """With ``single_turn_end = "map"`` the unseen far end is where the map's free space
    along the motion line ends (walls at x = 4 and x = 16 here, on the obstacle's row)."""
    occ = np.zeros((20, 20), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[5, 4] = occ[5, 16] = True             # row 5 = y in [14, 15): the obstacle's row
    g = OccupancyGrid(occ)
    tr = ObstacleTracker(g, TrackerParams(single_turn_end="map"))
    circles = lambda t: [(triangle(t, 7.0, 12.0, 1.0), 14.5, 0.5)]  # noqa: E731
    tracks = run(tr, g, lambda t: (9.5, 8.5, 1.57), circles, 6.5)
    (ax, _), (bx, _) = tracks[0].route
    assert abs(bx - 12.0) < 0.4
    assert 4.6 <= ax <= 5.8  # free space ends at the wall cell x in [4, 5): centre >= ~5.5


def test_track_expires_when_unseen():
    g = walled_grid()
    p = TrackerParams(expiry_s=1.0, coast_s=1.0)
    tr = ObstacleTracker(g, p)
    circle = lambda t: [(10.0, 6.0 + t, 0.5)] if t < 2.0 else []  # noqa: E731  vanishes at t = 2
    tracks = run(tr, g, lambda t: (3.5, 10.5, 0.0), circle, 2.5)
    assert len(tracks) == 1  # unseen for 0.6 s: still alive
    tracks = run(tr, g, lambda t: (3.5, 10.5, 0.0), lambda t: [], 0.0)  # stamp 0 < last: just re-scan
    a, r = raycast(g, (3.5, 10.5, 0.0), [])
    assert len(tr.update(3.05, 3.5, 10.5, 0.0, a, r)) == 0  # unseen for 1.15 s: gone


def test_tentative_track_expires_but_confirmed_one_coasts():
    g = walled_grid()
    tr = ObstacleTracker(g, TrackerParams(expiry_s=1.0, coast_s=4.0, confirm_hits=3))
    a, r = raycast(g, (3.5, 10.5, 0.0), [(10.0, 10.0, 0.5)])
    tr.update(0.0, 3.5, 10.5, 0.0, a, r)  # one hit: tentative
    a0, r0 = raycast(g, (3.5, 10.5, 0.0), [])
    assert len(tr.update(1.2, 3.5, 10.5, 0.0, a0, r0)) == 0
    tracks = run(tr, g, lambda t: (3.5, 10.5, 0.0), lambda t: [(10.0, 6.0 + t, 0.5)], 2.0)
    assert len(tracks) == 1 and tracks[0].confirmed
    tid = tracks[0].id
    t1 = tr.update(4.5, 3.5, 10.5, 0.0, a0, r0)  # unseen 2.5 s: coasting at its prediction
    assert len(t1) == 1 and t1[0].coasting and t1[0].id == tid
    assert t1[0].y_m > 9.0  # moved on with its velocity, not frozen at y = 8
    assert len(tr.update(6.5, 3.5, 10.5, 0.0, a0, r0)) == 0  # beyond coast_s: gone


def test_hidden_reciprocating_obstacle_keeps_its_id():
    """An obstacle passing behind a wall block (out of sight for ~2 s) and turning there
    is re-associated with its coasting track: one id, route learned from one reversal."""
    occ = np.zeros((20, 20), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[9, 12:16] = True          # a wall between the rover (south) and the far end of the route
    g = OccupancyGrid(occ)
    tr = ObstacleTracker(g)
    circles = lambda t: [(triangle(t, 5.0, 14.5, 1.0), 10.5, 0.5)]  # noqa: E731  y = 10.5, x in 5..14.5
    tracks = run(tr, g, lambda t: (9.5, 6.5, 1.57), circles, 14.0)
    assert len({t.id for t in tracks}) == 1 and tracks[0].id == 1
    assert tracks[0].route is not None


def test_linear_coasting_stops_at_walls():
    occ = np.zeros((20, 20), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    g = OccupancyGrid(occ)
    tr = ObstacleTracker(g, TrackerParams(coast_s=5.0))
    tracks = run(tr, g, lambda t: (9.5, 6.5, 0.0), lambda t: [(14.0 + t, 10.0, 0.5)], 1.5)
    assert tracks and tracks[0].vx_m_s > 0.5
    a0, r0 = raycast(g, (9.5, 6.5, 0.0), [])
    t1 = tr.update(5.5, 9.5, 6.5, 0.0, a0, r0)  # 4 s unseen at 1 m/s would be x = 19.5: inside the east wall
    assert len(t1) == 1 and t1[0].x_m <= 19.0 + 1e-6


def test_a_route_less_track_knows_how_far_the_static_map_lets_it_run_on():
    """Heading +x at 1 m/s into the east wall (x >= 19): its centre can go on until its
    leading point, half a cell ahead, meets the wall: 19 - 0.5 - x.  Coasting unseen, what
    is left shrinks by what it has coasted; a track with a learned route has no such bound."""
    occ = np.zeros((20, 20), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    g = OccupancyGrid(occ)
    tr = ObstacleTracker(g, TrackerParams(coast_s=5.0))
    tracks = run(tr, g, lambda t: (9.5, 6.5, 0.0), lambda t: [(12.0 + t, 10.0, 0.5)], 1.5)
    (t,) = tracks
    assert t.route is None and t.free_travel_m == pytest.approx(18.5 - t.x_m, abs=0.3)
    a0, r0 = raycast(g, (9.5, 6.5, 0.0), [])
    (c,) = tr.update(3.5, 9.5, 6.5, 0.0, a0, r0)      # 2 s unseen: 2 m on
    assert c.coasting and c.x_m == pytest.approx(t.x_m + 2.0, abs=0.3)
    assert c.free_travel_m == pytest.approx(18.5 - c.x_m, abs=0.3)
    shuttle = ObstacleTracker(g)
    tracks = run(shuttle, g, lambda t: (9.5, 6.5, 0.0), lambda t: [(10.0 + 2.0 - abs(2.0 - (t % 4.0)), 10.0, 0.5)], 9.0)
    assert [t.route is not None for t in tracks] == [True] and math.isinf(tracks[0].free_travel_m)


def test_confirmation_needs_hits():
    g = walled_grid()
    tr = ObstacleTracker(g, TrackerParams(confirm_hits=3))
    a, r = raycast(g, (3.5, 10.5, 0.0), [(10.0, 10.0, 0.5)])
    assert [t.confirmed for t in tr.update(0.0, 3.5, 10.5, 0.0, a, r)] == [False]
    tr.update(0.1, 3.5, 10.5, 0.0, a, r)
    assert [t.confirmed for t in tr.update(0.2, 3.5, 10.5, 0.0, a, r)] == [True]


def test_scan_points_skip_invalid_returns():
    pts, rng, world, idx = scan_to_points(1.0, 2.0, math.pi / 2, [0.0, 0.5, 1.0], [2.0, math.nan, math.inf])
    assert idx.tolist() == [0]
    assert pts[0] == pytest.approx([1.0, 4.0])


def test_params_are_strict():
    with pytest.raises(ConfigError):
        from_dict(TrackerParams, {"gate": 1.0})
    with pytest.raises(ConfigError):
        from_dict(TrackerParams, {"expiry_s": -1.0})
    assert from_dict(TrackerParams, {"expiry_s": 2.0}).expiry_s == 2.0


def test_single_reversal_map_end_is_capped_near_what_was_seen():
    """``"map"`` pushes the unseen far end on along the motion line, but at most
    ``single_turn_extend_m``: not to a far wall (a false stretch along the rover's path)."""
    g = walled_grid()                      # row 5 open from x = 1 to x = 19
    p = TrackerParams(single_turn_end="map", single_turn_extend_m=2.0)
    tr = ObstacleTracker(g, p)
    circles = lambda t: [(triangle(t, 9.0, 13.0, 1.0), 14.5, 0.5)]  # noqa: E731
    tracks = run(tr, g, lambda t: (11.0, 8.5, 1.57), circles, 5.5)
    (ax, _), (bx, _) = tracks[0].route
    assert abs(bx - 13.0) < 0.4
    assert 6.6 <= ax <= 9.3                # seen 9, at most 2 m beyond it: not the wall at x = 1
    # the executive's early-turn hypothesis needs what was really seen, not the guess
    (sx, sy), (sbx, _) = tracks[0].route_seen
    assert abs(sx - 9.0) < 0.4 and abs(sy - 14.5) < 0.3 and sx - ax > 0.5
    assert sbx == pytest.approx(bx, abs=1e-6)           # B, a reversal seen, is not a guess
    seen = ObstacleTracker(g, TrackerParams(single_turn_end="seen"))
    tracks = run(seen, g, lambda t: (11.0, 8.5, 1.57), circles, 5.5)
    assert tracks[0].route is not None and tracks[0].route_seen is None     # A is what was seen


def test_the_free_space_ray_passes_the_corner_where_two_blocks_meet_but_not_a_wall():
    """Blocks x 10..11, y 11..12 and x 11..12, y 10..11 meet at the corner (11, 11).  A
    route on the diagonal through it, 5 cm off, clips a block's corner by a few cm: the
    obstacle's centre passes there, and the single-turn end is pushed on to the map's
    border (y = 19), not stopped at the corner (campaign seed 1009).  Head-on into a wall
    it stops where it did: half a cell before the wall."""
    g = walled_grid(blocks=((8, 10), (9, 11)))           # rows 8, 9 = y in [11, 12), [10, 11)
    assert g.occupied[g.xy_to_cell(10.5, 11.5)] and g.occupied[g.xy_to_cell(11.5, 10.5)]
    tr = ObstacleTracker(g)
    diag = np.array([1.0, 1.0]) / math.sqrt(2.0)
    to_border = (19.0 - 8.05) * math.sqrt(2.0)            # where y = 19 stops it
    assert tr.routes.ray_free(np.array([8.0, 8.05]), diag) == pytest.approx(to_border - 0.5, abs=0.15)
    assert tr.routes.ray_free(np.array([8.0, 8.05]), -diag) == pytest.approx((8.0 - 1.0) * math.sqrt(2.0) - 0.5, abs=0.15)
    assert tr.routes.ray_free(np.array([6.3, 11.5]), np.array([1.0, 0.0])) == pytest.approx(10.0 - 6.3 - 0.5, abs=0.11)
    assert tr.routes.ray_free(np.array([8.0, 8.35]), diag) < 4.0   # 35 cm off: into the block, stopped


def test_a_dropped_tracks_route_stays_a_hazard_until_it_is_seen_on_it_again():
    """Route y = 12.5: seen from 13 (its turn) west to 3.4, where a wall block (y 10..11,
    x 2..7) hides it from the rover at (9.5, 8.5); the obstacle runs on to x = 2 and back.
    Its track turns at the last centre seen, comes back into view ahead of the obstacle, is
    seen absent and dropped.  With ``lost_route_s`` its route stays (the guessed west end
    pushed on to the wall) until a track is seen on it again; without, nothing stays."""
    occ = np.zeros((20, 20), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[9, 2:7] = True
    g = OccupancyGrid(occ)

    def x_of(t):
        return 10 + t if t < 3 else (13 - (t - 3) if t < 14 else 2 + (t - 14))

    pose = (9.5, 8.5, 1.57)
    for lost_s, expect in ((20.0, True), (0.0, False)):
        tr = ObstacleTracker(g, TrackerParams(lost_route_s=lost_s))
        dropped_at = forgotten_at = None
        for k in range(1, 200):
            t = k * 0.1
            a, r = raycast(g, pose, [(x_of(t), 12.5, 0.5)])
            tracks = tr.update(t, *pose, a, r)
            if tr.last_dropped and dropped_at is None:
                dropped_at, lost = t, tr.lost_routes
            if dropped_at is not None and forgotten_at is None and not tr.lost_routes:
                forgotten_at = t
        assert dropped_at is not None and 14.0 < dropped_at < 17.0, dropped_at    # seen absent, obstacle hidden
        assert bool(lost) == expect
        if expect:
            [lr] = lost
            (ax, ay), (bx, by) = sorted([lr.a, lr.b])
            assert 1.0 <= ax <= 2.0 and abs(bx - 13.0) < 0.3 and abs(ay - 12.5) < 0.4   # west end pushed to the wall
            assert lr.speed_m_s == pytest.approx(1.0, abs=0.25) and lr.id == 1
            assert forgotten_at is not None and forgotten_at <= 19.0                  # seen on it again (x ~ 5)
            assert any(q.id == 2 and q.confirmed for q in tracks)


def test_a_lost_route_seen_empty_end_to_end_is_forgotten():
    """An obstacle reciprocating on 8..11 at y = 12.5 in plain view of the rover at (9.5, 9.5)
    vanishes: its track is dropped "seen absent", and its lost route, in plain view and
    empty end to end, is forgotten at once."""
    g = walled_grid(blocks=())
    tr = ObstacleTracker(g, TrackerParams(lost_route_s=20.0))
    pose = (9.5, 9.5, 1.57)
    dropped = []
    for k in range(1, 120):
        t = k * 0.1
        circles = [(triangle(t, 8.0, 11.0, 1.0), 12.5, 0.5)] if t < 7.0 else []
        a, r = raycast(g, pose, circles)
        tr.update(t, *pose, a, r)
        dropped += tr.last_dropped
    assert [i for i, _ in dropped] == [1] and "route stays a hazard" in dropped[0][1]
    assert tr.lost_routes == []
    with pytest.raises(ConfigError, match="lost_route_s"):
        from_dict(TrackerParams, {"lost_route_s": -1.0})


def test_two_obstacles_passing_each_other_keep_their_tracks():
    """Two obstacles crossing one spot at once merge into one cluster for a while: both
    tracks coast through it on their predictions, keep their ids, and no third track
    starts from the merged blob."""
    g = walled_grid(blocks=())
    tr = ObstacleTracker(g)
    circles = lambda t: [(5.0 + t, 12.0, 0.5), (10.0, 7.0 + t, 0.5)]  # noqa: E731  both at (10, 12) at t = 5
    tracks = run(tr, g, lambda t: (4.5, 4.5, 0.0), circles, 9.0)
    confirmed = sorted((t for t in tracks if t.confirmed), key=lambda t: t.id)
    assert [t.id for t in confirmed] == [1, 2]
    east, north = (confirmed if abs(confirmed[0].vx_m_s) > abs(confirmed[0].vy_m_s) else confirmed[::-1])
    assert math.hypot(east.x_m - 14.0, east.y_m - 12.0) < 0.5 and east.vx_m_s > 0.7
    assert math.hypot(north.x_m - 10.0, north.y_m - 16.0) < 0.5 and north.vy_m_s > 0.7


def test_a_new_track_on_a_lost_tracks_route_inherits_it():
    """A reciprocating obstacle whose route was learned (two turns), lost for longer than
    ``coast_s`` and seen again as a new track, predicts along the remembered route at once."""
    occ = np.zeros((20, 20), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    g = OccupancyGrid(occ)
    tr = ObstacleTracker(g, TrackerParams(coast_s=2.0, route_coast_s=2.0))
    circles = lambda t: [(triangle(t, 6.0, 12.0, 1.0), 14.5, 0.5)]  # noqa: E731  turns at 12 (t=6), 6 (t=12)
    tracks = run(tr, g, lambda t: (9.0, 8.5, 1.57), circles, 13.0)
    assert len(tracks) == 1 and len(tracks[0].turning_points) >= 2
    first_id = tracks[0].id
    for k in range(131, 181):                 # hidden for 5 s: the track is dropped
        a, r = raycast(g, (9.0, 8.5, 1.57), [])
        tracks = tr.update(k * 0.1, 9.0, 8.5, 1.57, a, r)
    assert tracks == []
    for k in range(181, 191):                 # back (moving east at x ~ 8..9): a new track
        t = k * 0.1
        a, r = raycast(g, (9.0, 8.5, 1.57), circles(t))
        tracks = tr.update(t, 9.0, 8.5, 1.57, a, r)
    assert len(tracks) == 1 and tracks[0].id != first_id
    (ax, _), (bx, _) = tracks[0].route
    assert sorted([ax, bx]) == pytest.approx([6.0, 12.0], abs=0.5)


def test_an_obstacle_hidden_on_its_route_coasts_along_it_past_coast_s():
    """An obstacle reciprocating along y = 13.5 that spends ~9 s behind a wall (x > 10) each
    period keeps its track — id, route and phase — through the hiding, longer than
    ``coast_s``: the route coasting of ``route_coast_s``.  With route coasting off it is
    dropped and comes back as a new id (the re-identification that lost learned routes)."""
    occ = np.zeros((20, 20), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[10, 10:19] = True          # a wall between the rover (south) and x > 10 of the route
    g = OccupancyGrid(occ)
    circles = lambda t: [(triangle(t, 3.0, 17.0, 1.0), 13.5, 0.5)]  # noqa: E731  period 28 s
    # in view for x < ~11: t in [0, 8] (no route yet), [20, 36] (turns at x = 3, t = 28), [48, 60]
    ids = {}
    for route_coast_s in (2.0, 30.0):
        tr = ObstacleTracker(g, TrackerParams(coast_s=2.0, route_coast_s=route_coast_s))
        at = {}
        for k in range(0, 601):
            t = k * 0.1
            a, r = raycast(g, (5.5, 7.5, 1.57), circles(t))
            at[k] = {x.id for x in tr.update(t, 5.5, 7.5, 1.57, a, r) if x.confirmed}
        ids[route_coast_s] = (at[320], at[450], at[550])   # before, during and after the second hiding
    before, during, after = ids[30.0]
    assert len(before) == 1 and during == before and after == before, ids
    before, during, after = ids[2.0]
    assert len(before) == 1 and after and after != before, ids   # lost in hiding, a new id after it


def test_a_coasting_track_whose_prediction_is_in_plain_view_and_empty_is_dropped():
    """Negative evidence: an obstacle with a learned route that vanishes in open ground (the
    rover's beams at the predicted disc reach past it) is dropped after ``absent_scans``
    scans, long before ``route_coast_s``."""
    g = walled_grid(blocks=())
    tr = ObstacleTracker(g, TrackerParams(route_coast_s=30.0, absent_scans=3))
    circles = lambda t: [(triangle(t, 6.0, 12.0, 1.0), 11.5, 0.5)] if t < 13.05 else []  # noqa: E731
    tracks = run(tr, g, lambda t: (9.0, 8.5, 1.57), circles, 13.0)
    assert len(tracks) == 1 and tracks[0].route is not None
    alive = []
    for k in range(131, 141):
        a, r = raycast(g, (9.0, 8.5, 1.57), [])
        alive.append(len(tr.update(k * 0.1, 9.0, 8.5, 1.57, a, r)))
    assert alive[:2] == [1, 1] and alive[2:] == [0] * 8, alive


def test_an_obstacle_driving_down_a_one_metre_corridor_is_tracked():
    """Every point of a 1 m corridor lies within 0.5 m of its walls: the static test must
    not explain the obstacle in it away as wall (the old 0.5 m tolerance did: the obstacle
    was first seen as it left the corridor, next to the rover)."""
    occ = np.zeros((20, 20), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[9, 4:17] = occ[11, 4:17] = True          # corridor: row 10, y in [9, 10), x in [4, 17)
    g = OccupancyGrid(occ)
    rover = (2.5, 9.5, 0.0)                      # at the corridor's mouth, looking down it
    circles = lambda t: [(15.0 - t, 9.5, 0.4)]   # noqa: E731  0.8 m obstacle coming at 1 m/s
    tracks = run(ObstacleTracker(g), g, lambda t: rover, circles, 6.0)   # from ~6.5 m away
    assert len(tracks) == 1 and tracks[0].confirmed, tracks
    assert tracks[0].vx_m_s == pytest.approx(-1.0, abs=0.2) and abs(tracks[0].vy_m_s) < 0.2
    assert tracks[0].x_m == pytest.approx(9.0, abs=0.3)
    old = TrackerParams(static_tolerance_m=0.5, static_tolerance_per_m=0.03)
    assert run(ObstacleTracker(g, old), g, lambda t: rover, circles, 9.0) == []   # not even 3 m away


def test_a_reversal_made_out_of_sight_is_not_taken_for_the_route_end():
    """The obstacle reciprocates on x = 7..12 (y = 14.5); a wall (row 7, x = 5..10) hides the
    left part of its route from the rover, so it vanishes near x = 9.8 and comes back from
    there.  That apparent reversal next to a gap in the sightings is not a route end: the end
    is pushed on through free space (at most ``single_turn_extend_m``) and ``route_seen``
    keeps what was really seen.  With ``unseen_turn_gap_s = 0`` the false end stays."""
    g = walled_grid(blocks=[(7, c) for c in range(5, 10)])
    circles = lambda t: [(triangle(t, 7.0, 12.0, 1.0), 14.5, 0.5)]  # noqa: E731
    ends = {}
    for gap in (0.0, 0.4):
        tracks = run(ObstacleTracker(g, TrackerParams(unseen_turn_gap_s=gap)), g, lambda t: (11.0, 8.5, 1.57),
                     circles, 16.0)
        assert len(tracks) == 1 and len(tracks[0].turning_points) >= 2
        xs = sorted(p[0] for p in tracks[0].route)
        ends[gap] = (xs, tracks[0].route_seen)
    (lo_off, hi_off), seen_off = ends[0.0]
    (lo_on, hi_on), seen_on = ends[0.4]
    assert 9.3 <= lo_off <= 10.3 and seen_off is None       # the vanishing point taken for the end
    assert 7.0 <= lo_on <= 8.3 and abs(hi_on - 12.0) < 0.4   # pushed towards the real end (7)
    assert 9.3 <= min(p[0] for p in seen_on) <= 10.3         # ...and what was seen is kept


def test_an_obstacle_driving_behind_a_wall_is_tracked_by_its_visible_edge():
    """The obstacle drives left at 1 m/s along y = 14.5; a wall (row 7, x = 5..10, y = 12..13)
    hides the left part of its way from the rover.  While it slides behind the wall the
    visible arc shrinks toward the wall's edge, and its centre stood nearly still there (seed
    1109: the track sat at the occlusion edge at 0.1 m/s, was then "seen absent" in plain
    view and dropped while the obstacle drove on out of sight).  Placed from the visible edge,
    the centre keeps up with the obstacle, and the hidden track coasts on at its speed.  With
    ``occluded_diameter_m = 0`` (the old way) it lags, slows down and is dropped."""
    g = walled_grid(blocks=[(7, c) for c in range(5, 10)])
    rover = (11.5, 8.5, 1.57)
    circles = lambda t: [(15.0 - t, 14.5, 0.45)]   # noqa: E731  behind the wall from x ~ 10.5 on

    def follow(params):
        tr = ObstacleTracker(g, params)
        out = {}
        for k in range(0, 91):
            t = k * 0.1
            a, r = raycast(g, rover, circles(t))
            out[round(t, 1)] = tr.update(t, rover[0], rover[1], rover[2], a, r)
        return out

    new, old = follow(TrackerParams()), follow(TrackerParams(occluded_diameter_m=0.0))
    for t in (5.1, 5.4, 5.7):               # partly hidden: centre 9.9, 9.6, 9.3
        (trk,) = new[t]
        assert trk.x_m == pytest.approx(15.0 - t, abs=0.3) and abs(trk.y_m - 14.5) < 0.35, (t, trk)
    assert old[5.7][0].x_m - 9.3 > 0.4                   # the old centre stuck at the wall's edge
    (late,) = new[8.0]                      # out of sight: coasting on at its speed, same id
    assert late.coasting and late.id == new[5.1][0].id, late
    assert late.x_m == pytest.approx(7.0, abs=1.0) and late.speed_m_s > 0.6, late
    (late_old,) = old[8.0]
    assert late_old.x_m - 7.0 > 1.5 and late_old.speed_m_s < 0.5, late_old


def test_only_a_nearer_wall_with_room_behind_it_cuts_a_cluster():
    """The rover at (10.5, 5.5) looks north at a 0.9 m obstacle at (10.5, 9.5).  A wall behind
    the obstacle (row 8, y = 11..12) cuts nothing: the body's edges are its own.  A block
    front-left of it (x = 9..10, y = 8..9) is what the next beam to the left hits, nearer, with
    free space behind it: the body may go on there unseen, so that side is cut and the centre
    is placed from the right edge."""
    def observe(blocks, centre=(10.5, 9.5)):
        g = walled_grid(blocks=blocks)
        tr = ObstacleTracker(g)
        a, r = raycast(g, (10.5, 5.5, 1.57), [(centre[0], centre[1], 0.45)])
        tr.update(0.0, 10.5, 5.5, 1.57, a, r)
        return tr.last_observations

    wall_behind = [(8, c) for c in range(5, 16)]
    (o,) = observe(wall_behind)
    assert o.occluded == 0 and o.x_m == pytest.approx(10.5, abs=0.15)
    (o,) = observe([(11, 9)])                       # block at x 9..10, y 8..9: in front, room behind
    assert o.occluded == 1, o
    assert o.x_m == pytest.approx(10.5, abs=0.2) and o.y_m == pytest.approx(9.5, abs=0.35), o
    off = ObstacleTracker(walled_grid(blocks=[(11, 9)]), TrackerParams(occluded_diameter_m=0.0))
    a, r = raycast(off.grid, (10.5, 5.5, 1.57), [(10.5, 9.5, 0.45)])
    off.update(0.0, 10.5, 5.5, 1.57, a, r)
    (o_off,) = off.last_observations
    assert o_off.occluded == 0 and o_off.x_m > o.x_m + 0.1       # the visible arc's centre: biased right


def _round_the_block(t_end_laps: float):
    """An obstacle going round a 6 x 3 m block at 0.6 m/s, in plain view of a rover below
    it, for ``t_end_laps`` laps: (tracker, tracks, its position at t, the rover's pose at t,
    perimeter m, the last stamp s)."""
    g = walled_grid(20, blocks=())
    tr = ObstacleTracker(g)
    rng = np.random.default_rng(5)
    corners = [(6.0, 12.0), (12.0, 12.0), (12.0, 15.0), (6.0, 15.0)]
    perim = 18.0

    def at(t):
        s = (0.6 * t) % perim
        for a, b in zip(corners, corners[1:] + corners[:1]):
            ln = math.dist(a, b)
            if s <= ln:
                return a[0] + (b[0] - a[0]) * s / ln, a[1] + (b[1] - a[1]) * s / ln
            s -= ln
        return corners[0]

    pose = lambda t: (9.0, 5.0, 1.57)  # noqa: E731  below the loop, in plain view of all of it
    n = int(round(t_end_laps * perim / 0.6 / 0.1))
    tracks = []
    for k in range(n + 1):
        t = k * 0.1
        a, r = raycast(g, pose(t), [(*at(t), 0.35)], rng=rng, noise_m=0.02)
        tracks = tr.update(t, *pose(t), a, r)
    return tr, tracks, at, pose, corners, perim, n * 0.1


def test_an_obstacle_going_round_a_block_has_no_straight_route_but_a_cycle():
    """Its centres do not lie on a line (Hypothesis 4 does not hold): no reciprocating route
    on the principal axis; once it is back where it was, heading the same way, its cycle."""
    _, tracks, _, _, _, _, _ = _round_the_block(0.9)
    assert len(tracks) == 1 and tracks[0].route is None and tracks[0].cycle == ()
    _, tracks, _, _, corners, perim, _ = _round_the_block(1.3)
    (track,) = tracks
    assert track.route is None
    assert track.cycle_period_s == pytest.approx(perim / 0.6, abs=1.0)
    for corner in corners:
        assert min(math.dist(v, corner) for v in track.cycle) < 0.6


def test_an_obstacle_hidden_after_its_cycle_is_seen_is_predicted_round_it_and_keeps_its_track():
    """The loop above, then the obstacle unseen for 8 s (more than ``coast_s``; 7 m and more
    from the rover, beyond ``absent_view_m``: no evidence either way).  The track coasts
    round the cycle it was seen to go round — round the corners, within 0.7 m of the
    obstacle — for ``route_coast_s``, not straight off a side and out after ``coast_s``; when
    the obstacle shows again it is the same track."""
    tr, (seen,), at, pose, _, _, t_last = _round_the_block(1.3)
    assert seen.cycle
    g = tr.grid
    errs = []
    for k in range(1, 81):
        t = t_last + 0.1 * k
        a, r = raycast(g, pose(t), [])
        tracks = tr.update(t, *pose(t), a, r)
        assert [x.id for x in tracks] == [seen.id], t
        (c,) = tracks
        assert c.coasting
        errs.append(math.dist((c.x_m, c.y_m), at(t)))
    assert max(errs) < 0.7, max(errs)
    t = t_last + 8.1
    a, r = raycast(g, pose(t), [(*at(t), 0.35)])
    tracks = tr.update(t, *pose(t), a, r)
    assert [x.id for x in tracks] == [seen.id] and not tracks[0].coasting


def test_each_cluster_is_fitted_on_its_own_a_narrow_one_before_it_changes_nothing():
    """A cluster of two sectors is fitted at its chord's size; the cluster after it, of many
    sectors, is fitted over the whole range of radii all the same (the observation of one
    obstacle does not depend on what else the scan holds)."""
    g = walled_grid(blocks=())
    tr = ObstacleTracker(g)
    pose = (3.5, 10.5, 0.0)
    big = (6.5, 12.5, 0.8)                          # near and wide (many sectors), bearing 0.59 rad
    small = (8.0, 11.0, 0.25)                       # narrow (two sectors), bearing 0.11 rad: clustered first
    a, r = raycast(g, pose, [big])
    tr.update(0.0, *pose, a, r)
    (alone,) = tr.last_observations
    a, r = raycast(g, pose, [small, big])
    tr.reset()
    tr.update(0.0, *pose, a, r)
    obs = sorted(tr.last_observations, key=lambda o: o.y_m)
    assert len(obs) == 2 and obs[0].n_points == 2 < obs[1].n_points
    assert (obs[1].x_m, obs[1].y_m, obs[1].diameter_m) == (alone.x_m, alone.y_m, alone.diameter_m)
