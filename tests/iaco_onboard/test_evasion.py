"""The last-line evasion layer: rollouts of short manoeuvres against tracked obstacles."""

import math

import numpy as np
import pytest

from iaco_onboard.config import ConfigError
from iaco_onboard.collision import ExecutiveParams
from iaco_onboard.collision.rover import SLEW_ACCEL_M_S2, SLEW_YAW_ACCEL_RAD_S2, command_rollout
from iaco_onboard.evasion import Evasion, EvasionParams
from iaco_onboard.grid import OccupancyGrid, points_clearance_m
from iaco_onboard.onboard_config import OnboardConfig
from iaco_onboard.safety import SafetyMonitor
from iaco_onboard.tracker import Track

DR = 0.8          # rover diameter (m); obstacles are assumed 1 m: clearance 0.9 m


def grid_from(ascii_rows: str) -> OccupancyGrid:
    rows = [r.split() for r in ascii_rows.strip().splitlines()]
    return OccupancyGrid(np.array([[c == "#" for c in r] for r in rows]))


OPEN = grid_from("\n".join([" ".join(["."] * 12)] * 12))


def evasion(**kw) -> Evasion:
    cfg = OnboardConfig().with_rover(DR)
    return Evasion(cfg.evasion if not kw else EvasionParams(**(cfg.evasion.__dict__ | kw)), cfg.vehicle,
                   cfg.executive, SafetyMonitor(cfg.safety, cfg.vehicle))


def track(x, y, vx, vy, tid=1, seen_s=10.0, confirmed=True, route=None) -> Track:
    return Track(tid, x, y, vx, vy, 0.9, math.hypot(vx, vy), seen_s, 30, route, confirmed,
                 first_seen_s=seen_s - 5.0, cruise_speed_m_s=math.hypot(vx, vy))


def check(ev, tracks, pose=(6.0, 6.0, 0.0), cmd=(0.0, 0.0), speed=0.0, grid=OPEN, now=10.0, points=None):
    pts = None if points is None else np.asarray(points, dtype=float)
    mask = None if points is None else np.zeros(len(pts), bool)
    return ev.check(pose, speed, 0.0, cmd[0], cmd[1], now, tracks, 10.0, grid, pts, mask)


def worst_margin(ev, res, tr, pose=(6.0, 6.0, 0.0), speed=0.0, horizon_s=None):
    """The rover's worst centre distance minus 0.9 m to a track going straight on, holding
    ``res``'s command (what the layer would send) over the rollout."""
    ts = ev.ts if horizon_s is None else ev.ts[ev.ts <= horizon_s + 1e-9]
    path = command_rollout(*pose, speed, 0.0, np.array([res.speed_m_s]), np.array([res.yaw_rate_rad_s]),
                           np.array([ev.params.horizon_s]), ts, SLEW_ACCEL_M_S2, SLEW_YAW_ACCEL_RAD_S2)[0]
    obs = np.column_stack([tr.x_m + tr.vx_m_s * ts, tr.y_m + tr.vy_m_s * ts])
    return float(np.min(np.hypot(*(path - obs).T)) - 0.9)


def test_a_standing_rover_about_to_be_run_into_from_the_side_drives_out_of_the_way():
    ev = evasion()
    tr = track(6.0, 8.0, 0.0, -0.8)                      # 2 m to the left, coming at 0.8 m/s
    res = check(ev, [tr])
    assert res.active and res.started and res.track_id == 1
    assert res.contact_in_s < 2.0 and res.nominal_score_m < 0
    assert (res.speed_m_s, res.yaw_rate_rad_s) != (0.0, 0.0)
    assert worst_margin(ev, res, tr) > 0.0              # the chosen manoeuvre stays clear
    assert "track 1" in res.reason and "evade" in res.reason


def test_traffic_passing_clear_or_far_away_is_left_to_the_executive():
    ev = evasion()
    for tr in (track(9.0, 7.6, -0.8, 0.0),               # passes 1.6 m to the side
               track(6.0, 11.5, 0.0, -0.8),              # 5.5 m off: contact only after the horizon
               track(6.0, 8.0, 0.0, +0.8)):              # moving away
        res = check(ev, [tr])
        assert not res.active and (res.speed_m_s, res.yaw_rate_rad_s) == (0.0, 0.0), tr


def test_while_the_rover_can_still_brake_clear_stopping_is_left_to_the_executive():
    """Driving at 1 m/s on a line that a crossing obstacle reaches with it: holding the
    command meets it, but braking now stays clear, which is the executive's WAIT before the
    band (paper_side: evading there backed the rover off the paper's wait); standing at the
    crossing itself, with no stopping distance left, is a case for evasion."""
    ev = evasion()
    tr = track(8.0, 8.0, 0.0, -0.8)
    res = check(ev, [tr], cmd=(1.0, 0.0), speed=1.0)
    assert not res.active and res.reason.startswith("braking now stays clear")
    assert math.isfinite(res.contact_in_s)               # the command alone would have met it
    assert check(evasion(), [tr], pose=(8.0, 6.0, 0.0), cmd=(0.0, 0.0), speed=0.0).active


def test_unconfirmed_and_long_unseen_tracks_are_not_evaded():
    ev = evasion()
    assert not check(ev, [track(6.0, 8.0, 0.0, -0.8, confirmed=False)]).active
    assert not check(ev, [track(6.0, 8.0, 0.0, -0.8, seen_s=9.0)]).active   # 1 s > max_track_age_s
    assert check(ev, [track(6.0, 8.0, 0.0, -0.8, seen_s=9.8)]).active


def test_a_trigger_margin_starts_the_evasion_before_the_clearance_is_reached():
    """Standing, an obstacle passing 0.95 m off (0.05 m outside the 0.9 m clearance): no
    evasion by default; with trigger_margin_m = 0.1 (prediction errors of a few cm put the
    real body inside) it steps away."""
    tr = track(7.2, 6.95, -0.8, 0.0)
    assert not check(evasion(), [tr]).active
    res = check(evasion(trigger_margin_m=0.1, release_margin_m=0.2), [tr])
    assert res.active and res.score_m > res.nominal_score_m


def test_off_means_off():
    res = check(evasion(enabled=False), [track(6.0, 8.0, 0.0, -0.8)])
    assert not res.active and res.reason == "evasion off"


def test_in_a_corridor_the_way_out_keeps_off_the_walls():
    """A one-row corridor (cells 1 m, rover 0.8 m): turning off it is not possible, an
    obstacle comes head-on at 0.4 m/s; backing away at 0.5 m/s is the escape."""
    g = grid_from("""
        # # # # # # # # # # # #
        . . . . . . . . . . . .
        # # # # # # # # # # # #
    """)
    ev = evasion()
    pose = (6.5, 1.5, 0.0)
    tr = track(8.0, 1.5, -0.4, 0.0)
    res = ev.check(pose, 0.0, 0.0, 0.0, 0.0, 10.0, [tr], 10.0, g)
    assert res.active and res.speed_m_s < 0
    ts = ev.ts
    path = command_rollout(*pose, 0.0, 0.0, np.array([res.speed_m_s]), np.array([res.yaw_rate_rad_s]),
                           np.array([ev.params.horizon_s]), ts, SLEW_ACCEL_M_S2, SLEW_YAW_ACCEL_RAD_S2)
    assert points_clearance_m(g, path, 1.0).min() >= 0.5 * DR - 1e-6
    assert worst_margin(ev, res, tr, pose=pose, horizon_s=ev.params.horizon_s) > 0.0


def test_an_unexplained_return_behind_blocks_backing_into_it():
    """Head-on at 0.4 m/s; behind the rover, 0.7 m away, something the map does not have
    and no track explains: the way out must not be straight back into it."""
    ev = evasion()
    tr = track(7.5, 6.0, -0.4, 0.0)
    free = check(ev, [tr])
    assert free.active and free.speed_m_s < 0 and free.yaw_rate_rad_s == 0.0   # straight back
    blocked = check(evasion(), [tr], points=[(5.3, 6.0), (7.4, 6.0)])   # the second is the track's own
    assert blocked.active and (blocked.speed_m_s, blocked.yaw_rate_rad_s) != (free.speed_m_s, free.yaw_rate_rad_s)
    ts = ev.ts
    path = command_rollout(6.0, 6.0, 0.0, 0.0, 0.0, np.array([blocked.speed_m_s]), np.array([blocked.yaw_rate_rad_s]),
                           np.array([ev.params.horizon_s]), ts, SLEW_ACCEL_M_S2, SLEW_YAW_ACCEL_RAD_S2)[0]
    assert np.min(np.hypot(*(path - np.array([5.3, 6.0])).T)) >= 0.5 * DR


def test_running_along_an_obstacles_line_is_no_escape():
    """The sweep hypothesis: it may turn back at any moment, so following it along its own
    line scores below leaving the line, although straight-on prediction says following
    stays clear."""
    ev = evasion()
    tr = track(7.5, 6.0, 0.8, 0.0)                       # 1.5 m ahead on the rover's line, moving away
    obs, clr, ids, sweeps = ev._obstacles([tr], 10.0, 10.0)
    hold = np.array([2.0])
    follow = command_rollout(6.0, 6.0, 0.0, 0.0, 0.0, np.array([0.8]), np.array([0.0]), hold, ev.ts, 1.5, 4.0)
    aside = command_rollout(6.0, 6.0, math.pi / 2, 0.0, 0.0, np.array([0.8]), np.array([0.0]), hold, ev.ts, 1.5, 4.0)
    assert ev._margins(follow, obs, clr).min() > 0.5     # straight on, it only pulls away
    robust_follow = ev._robust_margins(follow, obs, clr, sweeps).min()
    robust_aside = ev._robust_margins(aside, obs, clr, sweeps).min()
    assert robust_follow < 0.0 < robust_aside


def test_an_evasion_holds_until_the_command_keeps_the_release_margin():
    ev = evasion()
    first = check(ev, [track(6.0, 8.0, 0.0, -0.8)])
    assert first.active and first.started
    again = check(ev, [track(6.0, 8.0, 0.0, -0.8)])
    assert again.active and not again.started
    # the obstacle stopped just where the standing rover keeps 0.05 m (< release 0.1 m)
    near = check(ev, [track(6.0, 6.0 + 0.9 + 0.05, 0.0, 0.0)])
    assert near.active
    gone = check(ev, [track(6.0, 8.0, 0.0, +0.8)])
    assert not gone.active and gone.ended
    # from passive, the same 0.05 m margin is no reason to start
    assert not check(ev, [track(6.0, 6.0 + 0.9 + 0.05, 0.0, 0.0)]).active


def test_params_are_validated_and_unknown_keys_rejected(tmp_path):
    with pytest.raises(ValueError, match="horizon_s"):
        EvasionParams(horizon_s=0.5).validate()            # shorter than the long hold
    with pytest.raises(ValueError, match="trigger_margin_m"):
        EvasionParams(trigger_margin_m=0.2, release_margin_m=0.1).validate()   # no hysteresis left
    bad = tmp_path / "onboard.toml"
    bad.write_text("[evasion]\nhorizon_seconds = 2.0\n")
    with pytest.raises(ConfigError, match="horizon_seconds"):
        OnboardConfig.load(bad)


def test_the_vehicle_model_reaches_the_layer_by_reference():
    cfg = OnboardConfig().with_rover(0.6)
    ev = Evasion(cfg.evasion, cfg.vehicle, ExecutiveParams(), SafetyMonitor(cfg.safety, cfg.vehicle))
    assert ev.vehicle is cfg.vehicle and ev.safety.vehicle is cfg.vehicle
    assert ev.candidates[:, 0].min() == pytest.approx(-cfg.vehicle.max_reverse_speed_m_s)
    assert ev.candidates[:, 0].max() == pytest.approx(cfg.vehicle.max_speed_m_s)
    assert ev.candidates[:, 1].max() == pytest.approx(cfg.vehicle.max_yaw_rate_rad_s)


def test_rollout_on_floats_gives_the_numpy_numbers(monkeypatch):
    """The plain-float path for a few commands is an optimisation: bit-identical results."""
    import iaco_onboard.collision.rover as rover

    rng = np.random.default_rng(7)
    ts = np.arange(0.0, 3.05, 0.1)
    for _ in range(200):
        x, y, yaw, v, w = rng.uniform(-3.0, 3.0, 5).tolist()
        n = int(rng.integers(1, rover.SCALAR_ROLLOUT_MAX + 1))
        cmd_v, cmd_w = rng.uniform(-1.0, 1.0, n), rng.uniform(-1.5, 1.5, n)
        hold = rng.choice([0.0, 0.5, 1.0, math.inf], n)
        floats = command_rollout(x, y, yaw, v, w, cmd_v, cmd_w, hold, ts, SLEW_ACCEL_M_S2, SLEW_YAW_ACCEL_RAD_S2)
        monkeypatch.setattr(rover, "SCALAR_ROLLOUT_MAX", 0)
        arrays = command_rollout(x, y, yaw, v, w, cmd_v, cmd_w, hold, ts, SLEW_ACCEL_M_S2, SLEW_YAW_ACCEL_RAD_S2)
        monkeypatch.undo()
        assert floats.shape == arrays.shape == (n, len(ts), 2)
        assert np.array_equal(floats, arrays)


def test_an_obstacle_on_its_learned_route_is_predicted_to_turn_at_the_route_end():
    """The layer predicts a track by the executive's hypotheses: on a learned reciprocating
    route the obstacle folds back at the route's end (Hypothesis 4), 1.5 m short of the
    standing rover, so nothing is evaded; the same track without a route runs straight on
    into the rover and is."""
    ev = evasion()
    on_route = track(6.0, 8.3, 0.0, -0.8, route=((6.0, 11.0), (6.0, 7.5)))
    res = check(ev, [on_route])
    assert not res.active and (res.speed_m_s, res.yaw_rate_rad_s) == (0.0, 0.0), res.reason
    straight = track(6.0, 8.3, 0.0, -0.8)
    res = check(evasion(), [straight])
    assert res.active and res.track_id == 1 and res.contact_in_s < 2.0


def test_past_a_guessed_route_end_the_obstacle_may_run_on():
    """The same track, but its route's near end is the tracker's guess (``route_seen``): it
    may run on past it, so its straight line still counts and the rover evades."""
    guessed = track(6.0, 8.3, 0.0, -0.8, route=((6.0, 11.0), (6.0, 7.5)))
    guessed = Track(**{**guessed.__dict__, "route_seen": ((6.0, 11.0), (6.0, 8.3))})
    res = check(evasion(), [guessed])
    assert res.active and res.track_id == 1 and res.contact_in_s < 2.0
