"""Mission geometry and memory (iaco_onboard.mission): the path ahead, the trail, the resume path."""

import math

import numpy as np
import pytest

from iaco_onboard.mission import TRAIL_M, TRAIL_STEP_M, Trail, remaining_path, resume_path


def test_remaining_path_starts_at_the_progress_point():
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 3.0]])
    ahead = remaining_path(path, 2.5)
    assert ahead.tolist() == [[2.0, 0.5], [2.0, 3.0]]
    assert remaining_path(path, -1.0).tolist() == path.tolist()             # clamped at the start
    assert remaining_path(path, 99.0).tolist() == [[2.0, 3.0], [2.0, 3.0]]  # ...and at the end


def test_the_trail_keeps_a_point_every_step_and_only_its_last_metres():
    trail = Trail()
    assert trail.newest_first() is None
    for k in range(200):                                   # 10 m east in 5 cm steps
        trail.extend(0.05 * k, 0.0, 0.05 * k, None)
    pts = trail.points
    gaps = np.hypot(*np.diff(np.asarray(pts), axis=0).T)
    assert np.all(gaps >= TRAIL_STEP_M - 1e-9) and np.all(gaps <= TRAIL_STEP_M + 0.05 + 1e-9)
    assert len(pts) == int(TRAIL_M / TRAIL_STEP_M) + 1 and 9.95 - pts[-1][0] < TRAIL_STEP_M + 1e-9
    assert trail.newest_first()[0] == pts[-1]


def test_backing_along_the_trail_removes_that_stretch_and_replays_its_points_forward():
    trail = Trail()
    trail.points = [(0.1 * i, 0.0) for i in range(11)]     # driven east to x = 1.0
    back = np.array([(1.0 - 0.1 * i, 0.0) for i in range(4)])   # back 0.3 m to x = 0.7
    ahead = np.array([[1.0, 0.0], [3.0, 0.0]])
    resume = resume_path(back, ahead)
    assert resume.tolist() == [[0.7, 0.0], [0.8, 0.0], [0.9, 0.0], [1.0, 0.0], [3.0, 0.0]]
    trail.back_along(back, (1.0, 0.0), resume)
    assert trail.points[-1] == pytest.approx((0.7, 0.0)) and max(q[0] for q in trail.points) <= 0.7 + 1e-9
    # forward along the resume path 3 cm off to the side: the stretch's own points come back
    for k in range(1, 21):
        x = 0.7 + 0.05 * k
        trail.extend(x, 0.03, x - 0.7, resume)
    replayed = [q for q in trail.points if 0.7 < q[0] <= 1.0 + 1e-9]
    assert replayed and all(q[1] == 0.0 for q in replayed)
    past = [q for q in trail.points if q[0] > 1.05]
    assert past and all(q[1] == 0.03 for q in past)


def test_a_new_path_ends_the_replay_and_restart_forgets_the_trail():
    trail = Trail()
    trail.points = [(0.1 * i, 0.0) for i in range(11)]
    back = np.array([(1.0, 0.0), (0.8, 0.0)])
    resume = resume_path(back, np.array([[1.0, 0.0]]))
    assert resume.tolist() == [[0.8, 0.0], [1.0, 0.0]]      # nothing ahead: the stretch alone
    trail.back_along(back, (1.0, 0.0), resume)
    trail.extend(0.85, 0.5, 0.05, np.array([[0.8, 0.0], [0.8, 5.0]]))   # another path: positions again
    assert trail.points[-1] == (0.85, 0.5)
    trail.restart((2.0, 2.0))
    assert trail.points == [(2.0, 2.0)] and not math.isnan(trail.points[0][0])
    trail.restart()
    assert trail.newest_first() is None


def test_the_progress_watch_answers_once_per_period_without_progress():
    from iaco_onboard.mission import STUCK_PROGRESS_M, ProgressWatch
    watch = ProgressWatch()
    assert watch.stalled_s(10.0, 0.0, 5.0) is None                 # starts the timer
    assert watch.stalled_s(10.0 - 0.5 * STUCK_PROGRESS_M, 4.9, 5.0) is None
    assert watch.stalled_s(10.0, 5.0, 5.0) == 5.0                    # 5 s without enough progress
    assert watch.stalled_s(10.0, 9.0, 5.0) is None                   # the timer restarted at 5 s
    assert watch.stalled_s(10.0 - 2 * STUCK_PROGRESS_M, 9.5, 5.0) is None   # progress: restarts too
    assert watch.stalled_s(9.0, 14.4, 5.0) is None and watch.stalled_s(9.0, 14.5, 5.0) == 5.0
    watch.reset()
    assert watch.stalled_s(9.0, 100.0, 5.0) is None


def test_plan_round_routes_keeps_off_the_first_band_that_leaves_a_way():
    from iaco_onboard.grid import OccupancyGrid, point_segment_distance
    from iaco_onboard.plans import STUCK_ROUTE_MARGIN_M, plan_round_routes, route_bands
    grid = OccupancyGrid(np.zeros((7, 9), dtype=bool), 1.0)
    route = ((2.0, 3.5), (6.0, 3.5))                               # across the middle row
    wide, narrow = route_bands(grid, [(*route, 0.6)], (lambda do: 5.0,                # covers everything: no way
                                                       lambda do: 0.5 * (0.8 + do)))
    assert wide.all() and not narrow.all()
    result, why = plan_round_routes(grid, None, "strict", (1, 4), (5, 4), (wide, narrow))
    assert result.ok, why
    centres = grid.cells_center_xy(np.asarray(result.path))
    assert point_segment_distance(centres, *route).min() >= 0.7 + STUCK_ROUTE_MARGIN_M - 1e-9
    result, why = plan_round_routes(grid, None, "strict", (1, 4), (5, 4), (wide,))
    assert why == "the goal is on one"


def test_a_skid_rovers_corners_become_arcs_it_drives_at_speed_except_next_to_a_wall():
    from iaco_onboard.follower import FollowerParams
    from iaco_onboard.grid import MoveRule, OccupancyGrid, segment_clearance_m
    from iaco_onboard.mission import PathShaper
    from iaco_onboard.onboard_config import PlanningParams
    from iaco_onboard.vehicle import VehicleParams
    occ = np.zeros((10, 10), dtype=bool)
    occ[5:10, 6:10] = True                                # a block: x 6..10, y 0..5
    static = OccupancyGrid(occ, 1.0)
    vehicle = VehicleParams(rover_diameter_m=0.8)         # body clearance 0.5 m
    shaper = PathShaper(static, static, MoveRule.parse("strict"), PlanningParams(), vehicle)
    assert shaper.cruise_turn_radius_m == pytest.approx(vehicle.max_speed_m_s / vehicle.max_yaw_rate_rad_s)
    corner_angle = FollowerParams().corner_angle_rad

    def sharp(pts):
        seg = np.diff(pts, axis=0)
        turns = [math.acos(np.clip(np.dot(a, b) / (np.hypot(*a) * np.hypot(*b)), -1, 1)) for a, b in zip(seg, seg[1:])]
        return [i + 1 for i, t in enumerate(turns) if t > corner_angle]

    # in the open: a right angle becomes an arc of no sharper vertex, keeping the clearance
    open_l = np.array([[1.5, 1.5], [1.5, 5.5], [5.5, 5.5]])
    arc = shaper.drivable(open_l)
    assert len(arc) > 3 and sharp(arc) == [] and tuple(arc[0]) == (1.5, 1.5) and tuple(arc[-1]) == (5.5, 5.5)
    assert min(segment_clearance_m(static, p, q) for p, q in zip(arc[:-1], arc[1:])) >= shaper.body_clearance_m
    # round the block's corner at 0.5 m, the block inside the turn: an arc would cut into
    # the clearance, so the corner stays (the follower stops there and turns in place)
    tight = np.array([[5.5, 1.5], [5.5, 5.5], [9.5, 5.5]])
    assert min(segment_clearance_m(static, p, q) for p, q in zip(tight[:-1], tight[1:])) >= 0.5 - 1e-9
    kept = shaper.drivable(tight)
    assert kept.tolist() == tight.tolist()


def test_the_mission_path_through_a_back_out_a_detour_an_evasion_and_a_void():
    """MissionPath on an open 10 x 10 map: a back-out gives up the trail it backs along and
    is followed by the stretch again and the path on; a detour is spliced in from the rover
    to the waypoint it rejoins; after an evasion off the path the way back is followed (on
    the path, nothing changes); a void forgets it all."""
    from iaco_onboard.grid import MoveRule, OccupancyGrid, polyline_length
    from iaco_onboard.mission import MissionPath, PathShaper
    from iaco_onboard.onboard_config import PlanningParams
    from iaco_onboard.vehicle import VehicleParams
    static = OccupancyGrid(np.zeros((10, 10), dtype=bool), 1.0)
    mp = MissionPath(PathShaper(static, static, MoveRule.parse("strict"), PlanningParams(),
                                VehicleParams(rover_diameter_m=0.8)))
    path = np.array([[1.5, 1.5], [8.5, 1.5]])
    mp.start(path)
    assert mp.global_path is path and mp.active_path is path and mp.left_m() == pytest.approx(7.0)
    mp.trail.points = [(0.5 + 0.1 * i, 1.5) for i in range(11)]            # driven east to x = 1.5
    mp.begin_retreat(tuple((1.5 - 0.1 * i, 1.5) for i in range(6)), (1.5, 1.5))
    assert mp.retreating and mp.trail.points[-1] == pytest.approx((1.0, 1.5)) and len(mp.trail.points) == 6
    assert mp.end_retreat(True) and not mp.retreating
    assert mp.active_path[0] == pytest.approx((1.0, 1.5)) and mp.active_path[-1] == pytest.approx((8.5, 1.5))
    assert mp.left_m() == pytest.approx(7.5) and not mp.end_retreat(True)   # nothing under way: nothing resumed
    mp.progress_m = 2.5                                                      # at (3.5, 1.5)
    ahead = mp.ahead()[1:]
    spliced = mp.detour_path([(4.5, 2.5), (5.5, 2.5)], 0, ahead, (3.5, 1.5))
    assert spliced[0] == pytest.approx((3.5, 1.5)) and spliced[-1] == pytest.approx((8.5, 1.5))
    assert np.hypot(*(spliced - [5.0, 2.5]).T).min() < 0.6                   # it goes by the sub-goal's row
    assert mp.detour_path([(4.5, 2.5)], None, ahead, (3.5, 1.5))[-1] == pytest.approx((4.5, 2.5))
    mp.follow(spliced)
    assert mp.progress_m == 0.0 and mp.left_m() == pytest.approx(polyline_length(spliced))
    mp.progress_m = 1.0
    assert mp.rejoin(tuple(mp.ahead()[0]), 0.2) is None and mp.active_path is spliced and mp.progress_m == 1.0
    back = mp.rejoin((4.0, 4.0), 0.2)
    assert back is mp.active_path and back[0] == pytest.approx((4.0, 4.0)) and back[-1] == pytest.approx((8.5, 1.5))
    assert mp.trail.points == [(4.0, 4.0)] and mp.progress_m == 0.0
    mp.begin_retreat(((4.0, 4.0), (4.0, 3.5)), (4.0, 4.0))
    mp.void()
    assert (mp.active_path, mp.global_path, mp.retreat_path, mp.resume_path) == (None, None, None, None)
    assert mp.trail.points == []


def test_a_path_ahead_longer_than_any_loop_free_path_is_refused():
    """The bound: a step of at most a diagonal per free cell of the planning grid, plus two
    cells.  A path within it may be followed; one longer runs in loops and is refused, the
    reason naming both lengths."""
    from iaco_onboard.grid import MoveRule, OccupancyGrid
    from iaco_onboard.mission import MissionPath, PathShaper
    from iaco_onboard.onboard_config import PlanningParams
    from iaco_onboard.vehicle import VehicleParams
    occ = np.zeros((4, 5), dtype=bool)
    occ[0, :] = True                                       # 15 free cells
    grid = OccupancyGrid(occ, 1.0)
    mp = MissionPath(PathShaper(grid, grid, MoveRule.parse("strict"), PlanningParams(), VehicleParams()))
    bound = 15 * math.sqrt(2.0) + 2.0
    assert mp.shaper.loop_free_length_m == pytest.approx(bound)
    assert mp.loop_refusal(np.array([[0.5, 1.5], [0.5 + bound - 0.01, 1.5]])) is None
    why = mp.loop_refusal(np.array([[0.5, 1.5], [0.5 + bound + 1.0, 1.5]]))
    assert why == f"refused: the path ahead would be {bound + 1.0:.0f} m, longer than any loop-free path " \
                  f"on this map ({bound:.0f} m)"


def test_a_rejoin_after_an_evasion_leaves_the_livelock_clock_running_and_a_new_plan_restarts_it():
    """An evasion's way back onto the path is the same way to the goal: the progress watch
    keeps counting across it (patrol 21890: an evasion every 15 s restarted it, and the
    rover waited in a corridor for 150 s with no replan).  A detour or a replan starts it again."""
    from iaco_onboard.grid import MoveRule, OccupancyGrid
    from iaco_onboard.mission import MissionPath, PathShaper
    from iaco_onboard.onboard_config import PlanningParams
    from iaco_onboard.vehicle import VehicleParams
    static = OccupancyGrid(np.zeros((10, 10), dtype=bool), 1.0)
    mp = MissionPath(PathShaper(static, static, MoveRule.parse("strict"), PlanningParams(),
                                VehicleParams(rover_diameter_m=0.8)))
    mp.start(np.array([[1.5, 1.5], [8.5, 1.5]]))
    assert mp.stuck.stalled_s(mp.left_m(), 0.0, 30.0) is None
    mp.progress_m = 1.0
    assert mp.rejoin((2.5, 3.0), 0.2) is not None and mp.progress_m == 0.0    # 1.5 m off: back onto it
    assert mp.left_m() > 6.5                                                  # no shorter than before
    assert mp.stuck.stalled_s(mp.left_m(), 29.0, 30.0) is None
    assert mp.stuck.stalled_s(mp.left_m(), 30.0, 30.0) == pytest.approx(30.0)
    mp.follow(np.array([[2.5, 3.0], [8.5, 3.0], [8.5, 1.5]]))                  # a new plan
    assert mp.stuck.stalled_s(mp.left_m(), 59.0, 30.0) is None
    assert mp.stuck.stalled_s(mp.left_m(), 88.0, 30.0) is None
    assert mp.stuck.stalled_s(mp.left_m(), 89.0, 30.0) == pytest.approx(30.0)
