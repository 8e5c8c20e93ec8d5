"""Path follower driving a kinematic unicycle (10 Hz) along grid-like paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iaco_onboard.follower import FollowerParams, PathFollower, stop_command
from iaco_onboard.vehicle import VehicleParams

P = FollowerParams()
V = VehicleParams()                     # the limits the follower keeps


def drive(path, pose, params=P, dt=0.1, t_max=120.0):
    f = PathFollower(params)
    x, y, yaw = pose
    progress, traj, cmds = 0.0, [(x, y)], []
    for _ in range(int(t_max / dt)):
        cmd = f.command(x, y, yaw, path, progress)
        cmds.append(cmd)
        progress = cmd.progress_m
        if cmd.reached:
            break
        x += cmd.speed_m_s * math.cos(yaw) * dt
        y += cmd.speed_m_s * math.sin(yaw) * dt
        yaw += cmd.yaw_rate_rad_s * dt
        traj.append((x, y))
    return np.array(traj), cmds, f, (x, y, yaw), progress


def check_run(path, pose, waypoint_tol=0.12):
    traj, cmds, f, end, progress = drive(path, pose)
    assert cmds[-1].reached, "goal not reached"
    assert math.dist(end[:2], path[-1]) <= P.goal_tolerance_m + 1e-9
    for wp in path[1:-1]:  # the goal itself is checked against goal_tolerance_m above
        assert np.min(np.hypot(*(traj - np.asarray(wp)).T)) <= waypoint_tol, f"missed waypoint {wp}"
    for cmd in cmds:
        assert math.isfinite(cmd.speed_m_s) and math.isfinite(cmd.yaw_rate_rad_s)
        assert 0.0 <= cmd.speed_m_s <= V.max_speed_m_s + 1e-12
        assert abs(cmd.yaw_rate_rad_s) <= V.max_yaw_rate_rad_s + 1e-12
    # it stays stopped at the goal
    again = f.command(*end, path, progress)
    assert again.reached and again.speed_m_s == 0.0 and again.yaw_rate_rad_s == 0.0
    return traj, cmds


def test_l_shaped_path():
    path = [(0.5, 0.5), (6.5, 0.5), (6.5, 5.5)]
    traj, cmds = check_run(path, (0.5, 0.5, 0.0))
    assert max(c.speed_m_s for c in cmds) == pytest.approx(V.max_speed_m_s)  # it does cruise
    assert any(c.mode == "turn" for c in cmds)                                # turns in place at the corner


def test_zig_zag_path_from_a_bad_heading():
    path = [(0.5, 0.5), (2.5, 2.5), (4.5, 0.5), (6.5, 2.5), (8.5, 0.5), (8.5, 3.5)]
    traj, cmds = check_run(path, (0.5, 0.5, math.pi))  # starts facing away
    assert cmds[0].mode == "turn" and cmds[0].speed_m_s == 0.0


def test_gentle_bend_is_not_stopped_at():
    path = [(0.0, 0.0), (4.0, 0.0), (8.0, 1.5)]  # a ~20 degree bend
    traj, cmds = check_run(path, (0.0, 0.0, 0.0), waypoint_tol=0.3)
    assert not any(c.mode == "turn" for c in cmds[5:])


def test_slows_down_before_the_goal():
    traj, cmds, *_ = drive([(0.0, 0.0), (5.0, 0.0)], (0.0, 0.0, 0.0))
    speeds = [c.speed_m_s for c in cmds if not c.reached]
    assert speeds[-1] < 0.5 * V.max_speed_m_s
    # braking profile: v <= sqrt(2 a d) + min speed near the end
    assert speeds[-1] <= math.sqrt(2 * V.max_accel_m_s2 * 0.3) + P.min_speed_m_s


def test_bad_input_gives_a_zero_command_never_nan():
    f = PathFollower()
    for args in [(math.nan, 0.0, 0.0, [(1.0, 0.0)], 0.0), (0.0, 0.0, 0.0, [(math.inf, 0.0)], 0.0),
                 (0.0, 0.0, 0.0, [], 0.0), (0.0, 0.0, 0.0, [(0.0, 0.0), (0.0, 0.0)], 0.0)]:
        cmd = f.command(*args)
        assert math.isfinite(cmd.speed_m_s) and math.isfinite(cmd.yaw_rate_rad_s)
        assert cmd.speed_m_s == 0.0
    s = stop_command(2.0)
    assert (s.speed_m_s, s.yaw_rate_rad_s, s.progress_m, s.mode) == (0.0, 0.0, 2.0, "stop")


def test_params_validate():
    with pytest.raises(ValueError):
        FollowerParams(min_speed_m_s=-0.1).validate()
    with pytest.raises(ValueError, match="min_speed_m_s"):
        PathFollower(FollowerParams(min_speed_m_s=2.0), VehicleParams(max_speed_m_s=1.0))


def test_reverse_drives_the_trail_backwards_within_the_reverse_limit():
    from iaco_onboard.follower import FollowerParams, PathFollower
    f = PathFollower(FollowerParams(), VehicleParams(max_reverse_speed_m_s=0.4))
    # facing +x at (2, 0); the trail goes back to (0, 0): reverse, no turn
    x, y, yaw, prog = 2.0, 0.0, 0.0, 0.0
    path = [(2.0, 0.0), (0.0, 0.0)]
    for _ in range(200):
        cmd = f.command(x, y, yaw, path, prog, reverse=True)
        prog = cmd.progress_m
        if cmd.reached:
            break
        assert -0.4 - 1e-9 <= cmd.speed_m_s <= 0.0 and cmd.mode != "turn"
        x += cmd.speed_m_s * math.cos(yaw) * 0.1
        y += cmd.speed_m_s * math.sin(yaw) * 0.1
        yaw += cmd.yaw_rate_rad_s * 0.1
    assert cmd.reached and math.hypot(x, y) <= 0.2 and abs(yaw) < 0.05


def test_the_follower_keeps_the_vehicle_model_by_reference_and_its_limits():
    slow = VehicleParams(max_speed_m_s=0.5, max_yaw_rate_rad_s=0.8)
    f = PathFollower(P, slow)
    assert f.vehicle is slow
    cmds = [f.command(0.0, 0.0, 0.0, [(0.0, 0.0), (10.0, 0.0)], 0.0), f.command(0.0, 0.0, 3.0, [(0.0, 0.0), (10.0, 0.0)])]
    assert cmds[0].speed_m_s == pytest.approx(0.5)
    assert abs(cmds[1].yaw_rate_rad_s) == pytest.approx(0.8)


def _corner_wall_clearance():
    """Distance (m) of points to a wall cell (x 19..20, y 11..12) with its corner at (20, 11)."""
    from iaco_onboard.grid import OccupancyGrid, points_clearance_m
    occ = np.zeros((14, 24), dtype=bool)
    occ[14 - 1 - 11, 19] = True                          # row of y 11..12, column of x 19..20
    static = OccupancyGrid(occ, 1.0)
    return lambda pts: points_clearance_m(static, pts, 1.5)


def _drive_from(f, pose, path, t_s=3.0, dt=0.02):
    x, y, yaw = pose
    progress, traj = 0.0, [(x, y)]
    for _ in range(int(t_s / dt)):
        cmd = f.command(x, y, yaw, path, progress)
        progress = cmd.progress_m
        x += cmd.speed_m_s * math.cos(yaw + 0.5 * cmd.yaw_rate_rad_s * dt) * dt
        y += cmd.speed_m_s * math.sin(yaw + 0.5 * cmd.yaw_rate_rad_s * dt) * dt
        yaw += cmd.yaw_rate_rad_s * dt
        traj.append((x, y))
    return np.asarray(traj)


def test_a_pursuit_arc_bulging_into_a_wall_corner_turns_in_place_first():
    """Leaving a turn in place with the heading 0.55 rad off the line, toward a wall
    corner the path passes 0.05 m beyond the radius of a 0.8 m rover: the pursuit arc
    bulges toward the corner and the rover's centre comes 0.396 m from it, a contact (the
    campaign's wall grazes after a detour, a back-out or an evasion).  With the static map
    given, it turns in place until the arc keeps Dr/2 + ARC_SLACK_M; the arc bulging away
    from the wall, or no map given, drives on as before."""
    clearance = _corner_wall_clearance()
    vehicle = VehicleParams(rover_diameter_m=0.8)
    path = [(19.9, 10.55), (23.0, 10.55)]
    checked = PathFollower(P, vehicle, clearance)
    plain = PathFollower(P, vehicle)
    toward, away = (19.9, 10.55, 0.55), (19.9, 10.55, -0.55)
    first = checked.command(*toward, path)
    assert first.mode == "turn-clear" and first.speed_m_s == 0.0 and first.yaw_rate_rad_s < 0
    assert checked.command(*away, path).mode == "track"
    assert plain.command(*toward, path).mode == "track"
    near = lambda traj: float(clearance(traj).min())  # noqa: E731
    assert near(_drive_from(plain, toward, path)) < 0.4      # the arc cuts into the corner
    assert near(_drive_from(checked, toward, path)) >= 0.4 + 0.02 - 1e-3   # Dr/2 + ARC_SLACK_M
    # reversing (the rover facing away from its path): the same arc, the same rule
    back = checked.command(19.9, 10.55, 0.55 + math.pi, path, reverse=True)
    assert back.mode == "turn-clear-reverse" and back.speed_m_s == 0.0
