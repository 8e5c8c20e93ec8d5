"""Car-steered rovers: the follower never turns in place, paths get curvature-bounded
fillets, and a rover facing away from its path backs round (follower, grid.fillet_corners),
closed-loop against the sim's bicycle model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iaco_onboard.follower import FollowerParams, PathFollower
from iaco_onboard.grid import OccupancyGrid, fillet_corners, segment_clearance_m
from iaco_onboard.health import MotionHealth
from iaco_onboard.vehicle import VehicleParams
from sim.rover import RoverKinematics

R_MIN = 0.8
CAR = VehicleParams(steering="ackermann", min_turn_radius_m=R_MIN)


def bicycle(x, y, yaw) -> RoverKinematics:
    return RoverKinematics(x, y, yaw, max_speed_m_s=1.0, max_reverse_speed_m_s=0.5, max_accel_m_s2=2.0,
                           max_yaw_rate_rad_s=1.5, max_yaw_accel_rad_s2=6.0, steering="ackermann",
                           min_turn_radius_m=R_MIN, wheelbase_m=0.5, max_steer_rate_rad_s=2.0)


def drive(follower: PathFollower, rover: RoverKinematics, path: np.ndarray, seconds: float = 60.0):
    """Closed loop at 50 Hz: (reached, commands, poses)."""
    progress, cmds, poses = 0.0, [], []
    for _ in range(int(seconds * 50)):
        s = rover.state
        cmd = follower.command(s.x_m, s.y_m, s.yaw_rad, path, progress)
        progress = cmd.progress_m
        cmds.append(cmd)
        poses.append((s.x_m, s.y_m, s.yaw_rad))
        if cmd.reached:
            return True, cmds, poses
        for _ in range(2):
            rover.step(0.01, cmd.speed_m_s, cmd.yaw_rate_rad_s)
    return False, cmds, poses


def assert_no_turn_in_place(cmds, kmax: float):
    for c in cmds:
        if c.yaw_rate_rad_s != 0.0:
            assert c.speed_m_s != 0.0, c
            assert abs(c.yaw_rate_rad_s) <= abs(c.speed_m_s) * kmax + 1e-9, c


def test_the_ackermann_follower_never_asks_for_a_turn_in_place():
    f = PathFollower(FollowerParams(), CAR)
    rng = np.random.default_rng(7)
    path = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0]])
    cmds = [f.command(*rng.uniform(-1, 4, 2), rng.uniform(-math.pi, math.pi), path, rng.uniform(0, 5),
                      reverse=bool(k % 2)) for k in range(2000)]
    assert_no_turn_in_place(cmds, 1 / R_MIN)
    assert any(c.mode == "manoeuvre" and c.speed_m_s < 0 for c in cmds)   # it does back round
    skid = PathFollower(FollowerParams())
    assert any(c.speed_m_s == 0 and c.yaw_rate_rad_s != 0 for c in
               (skid.command(0.0, 0.0, math.pi, path, 0.0),))              # the skid rover does turn in place


def test_a_car_facing_away_from_its_path_backs_round_and_reaches_the_goal():
    f = PathFollower(FollowerParams(), CAR)
    rover = bicycle(0.0, 0.0, math.pi)                       # facing away from a path that goes east
    path = np.array([[0.0, 0.0], [6.0, 0.0]])
    reached, cmds, poses = drive(f, rover, path)
    assert reached, poses[-1]
    assert_no_turn_in_place(cmds, 1 / R_MIN)
    assert any(c.speed_m_s < 0 for c in cmds)                # a reverse leg
    assert math.hypot(poses[-1][0] - 6.0, poses[-1][1]) <= FollowerParams().goal_tolerance_m + 0.05


def test_a_skid_planner_on_a_car_goes_nowhere_which_the_stall_detector_names():
    """The issue's bug: a turn in place (speed 0, yaw rate) does nothing on a car."""
    f = PathFollower(FollowerParams())                       # the planner thinks it can turn in place
    rover = bicycle(0.0, 0.0, math.pi)
    health = MotionHealth()
    path = np.array([[0.0, 0.0], [6.0, 0.0]])
    progress, why, t = 0.0, "", 0.0
    while not why and t < 10.0:
        s = rover.state
        cmd = f.command(s.x_m, s.y_m, s.yaw_rad, path, progress)
        progress = cmd.progress_m
        why = health.update(t, cmd.speed_m_s, cmd.yaw_rate_rad_s, s.x_m, s.y_m, s.yaw_rad)
        for _ in range(2):
            rover.step(0.01, cmd.speed_m_s, cmd.yaw_rate_rad_s)
        t += 0.02
    assert why.startswith("commanded a turn at 1.5 rad/s for 3.0 s, vehicle moved 0.00 m"), why
    assert "steering type" in why


def test_the_stall_detector_is_quiet_for_a_rover_that_moves_and_for_zero_commands():
    h, idle, waiting = MotionHealth(), MotionHealth(), MotionHealth()
    for k in range(400):
        t = 0.02 * k
        assert h.update(t, 0.5, 0.0, 0.5 * t, 0.0, 0.0) == ""
        assert idle.update(t, 0.0, 0.0, 0.0, 0.0, 0.0) == ""
        # waits (zero) for 2 s at a time, then drives off: never 3 s commanded without motion
        cmd = 0.5 if (k // 100) % 2 else 0.0
        assert waiting.update(t, cmd, 0.0, 0.0 if cmd == 0 else 0.5 * (t - 2.0 * (k // 100)), 0.0, 0.0) == ""
    stuck = MotionHealth()
    out = [stuck.update(0.02 * k, 0.5, 0.0, 0.0, 0.0, 0.0) for k in range(200)]
    assert out[149] == "" and out[150].startswith("commanded 0.5 m/s for 3.0 s, vehicle moved 0.00 m")


def _turn_radii(xy: np.ndarray) -> list[float]:
    """Radius of the circle through each three consecutive points (inf on a straight)."""
    out = []
    for a, b, c in zip(xy[:-2], xy[1:-1], xy[2:]):
        ab, bc, ca = math.dist(a, b), math.dist(b, c), math.dist(c, a)
        cross = abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
        out.append(math.inf if cross < 1e-12 else ab * bc * ca / (2 * cross))
    return out


def test_fillets_bound_the_curvature_keep_the_clearance_and_leave_what_does_not_fit():
    grid = OccupancyGrid(np.zeros((12, 12), dtype=bool), 1.0)
    occ = grid.occupied.copy()
    occ[5:7, 5:7] = True                                     # a block inside the corner
    grid = OccupancyGrid(occ, 1.0)
    path = np.array([[1.5, 9.5], [9.5, 9.5], [9.5, 1.5]])     # a right angle round the top-right

    def clear(a, b):
        return segment_clearance_m(grid, a, b) >= 0.5

    out = fillet_corners(path, R_MIN, clear)
    assert tuple(out[0]) == tuple(path[0]) and tuple(out[-1]) == tuple(path[-1])
    assert len(out) > 5
    radii = [r for r in _turn_radii(out) if math.isfinite(r)]
    assert radii and min(radii) >= R_MIN - 1e-6
    assert all(clear(a, b) for a, b in zip(out[:-1], out[1:]))
    # a hairpin (a turn of pi) cannot be filleted: kept as it is, for the reverse manoeuvre
    hairpin = np.array([[1.5, 1.5], [5.5, 1.5], [1.5, 1.5 + 1e-12]])
    assert len(fillet_corners(hairpin, R_MIN, lambda a, b: True)) == 3
    # no room: a corner between two short legs stays a corner
    short = np.array([[1.0, 1.0], [1.3, 1.0], [1.3, 1.3]])
    assert np.array_equal(fillet_corners(short, R_MIN, lambda a, b: True), short)
    # a wall in the corner's way: no fillet there
    assert np.array_equal(fillet_corners(path, R_MIN, lambda a, b: False), path)


def test_a_filleted_path_filleted_again_is_the_same_path():
    """The runtime fillets the path ahead again on every detour: its arcs' points must not
    multiply (they had doubled each time; a run with a dozen detours never finished its
    next fillet)."""
    path = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0], [10.0, 5.0], [12.0, 7.0]])
    once = fillet_corners(path, R_MIN, lambda a, b: True)
    assert len(once) > len(path)
    again = once
    for _ in range(10):
        again = fillet_corners(again, R_MIN, lambda a, b: True)
    assert np.array_equal(again, once)


def test_a_filleted_right_angle_is_driven_without_a_reverse_leg_and_within_reach_of_the_path():
    f = PathFollower(FollowerParams(), CAR)
    path = fillet_corners(np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]]), R_MIN, lambda a, b: True)
    reached, cmds, poses = drive(f, bicycle(0.0, 0.0, 0.0), path)
    assert reached
    assert not any(c.speed_m_s < 0 for c in cmds)
    # the body stays near the path: the fillet keeps within its own radius of the corner
    pts = np.asarray(poses)[:, :2]
    dense = np.vstack([np.linspace(a, b, 20) for a, b in zip(path[:-1], path[1:])])
    off = max(float(np.min(np.hypot(*(dense - p).T))) for p in pts)
    assert off <= 0.15, off


@pytest.mark.parametrize("steering", ["skid", "ackermann"])
def test_the_follower_rejects_a_bad_steering_model(steering):
    with pytest.raises(ValueError):
        PathFollower(FollowerParams(), VehicleParams(steering=steering + "x", min_turn_radius_m=0.5))
    with pytest.raises(ValueError, match="min_turn_radius_m"):
        PathFollower(FollowerParams(), VehicleParams(steering=steering, min_turn_radius_m=0.0))
