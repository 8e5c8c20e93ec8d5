"""The geodetic plane (iaco_onboard.geo) and the runtime's link-derived parts: timeouts from
granted rates, the GPS-origin check, coarse scans, scan forwarding (issue 22)."""

from __future__ import annotations

import math
import uuid

import numpy as np
import pytest

from firmware_iface import GeoOrigin, ObstacleScan, Pose, TelemetryRate, open_link
from iaco_onboard.geo import LocalTangentPlane, parse_origin
from iaco_onboard.grid import OccupancyGrid
from iaco_onboard.maps import MapFormatError, map_geo_origin
from iaco_onboard.runtime import ORIGIN_AGREE_M, ExitCode, OnboardConfig, Runtime, fine_from_coarse

CMAC = (-35.363261, 149.165230)


def test_plane_round_trip_and_known_distances():
    p = LocalTangentPlane(*CMAC)
    assert p.to_map(*CMAC) == pytest.approx((0.0, 0.0), abs=1e-9)
    for x, y in [(10.0, 0.0), (0.0, 25.0), (-120.0, 340.5), (500.0, -500.0)]:
        lat, lon = p.to_geo(x, y)
        assert p.to_map(lat, lon) == pytest.approx((x, y), abs=1e-4)   # the plane vs the ellipsoid: um
    # small steps against the radii of curvature: meridian M = a(1-e2)/(1-e2 sin^2)^1.5, prime vertical N
    a, f = 6378137.0, 1 / 298.257223563
    e2, phi = f * (2 - f), math.radians(CMAC[0])
    m_r = a * (1 - e2) / (1 - e2 * math.sin(phi) ** 2) ** 1.5
    n_r = a / math.sqrt(1 - e2 * math.sin(phi) ** 2)
    e, n = p.to_map(CMAC[0] + 1e-4, CMAC[1])
    assert abs(e) < 1e-6 and n == pytest.approx(m_r * math.radians(1e-4), abs=1e-4)      # 11.09 m
    e, n = p.to_map(CMAC[0], CMAC[1] + 1e-4)
    assert e == pytest.approx(n_r * math.cos(phi) * math.radians(1e-4), abs=1e-4) and abs(n) < 1e-3   # 9.09 m


def test_origin_parsing_and_map_yaml_key(tmp_path):
    assert parse_origin("-35.363261,149.165230") == CMAC
    assert parse_origin("47.0, 8.0, 0") == (47.0, 8.0)
    for bad in ("47", "a,b", "95,8", "47,8,10"):
        with pytest.raises(ValueError, match="--map-origin"):
            parse_origin(bad)
    (tmp_path / "m.pgm").write_text("P2\n2 2\n255\n255 255\n255 0\n")
    y = tmp_path / "m.yaml"
    y.write_text("image: m.pgm\nresolution: 1.0\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n"
                 "origin_lat_lon_deg: [-35.363261, 149.16523]\n")
    assert map_geo_origin(y) == CMAC
    from iaco_onboard.maps import load_map
    assert load_map(y).shape == (2, 2)            # the key is a known key of the loader
    y.write_text(y.read_text().replace("[-35.363261, 149.16523]", "[-135, 1]"))
    with pytest.raises(MapFormatError, match="origin_lat_lon_deg"):
        map_geo_origin(y)
    assert map_geo_origin(tmp_path / "x.txt") is None


def test_coarse_sector_is_taken_at_every_bearing_of_it_its_edges_included():
    inf = math.inf
    s = ObstacleScan(1, 0.0, math.pi / 4, (1.0, inf, inf, inf, 2.0, inf, inf, math.nan), 0.1, 8.0, coarse=True)
    f = fine_from_coarse(s)
    assert not f.coarse and len(f.ranges_m) == 72
    deg = {round(math.degrees(a), 6) % 360: r for a, r in zip(f.sector_angles_rad(), f.ranges_m)}
    assert deg[337.5] == 1.0 and deg[22.5] == 1.0 and deg[2.5] == 1.0     # both edges of sector 0
    assert deg[27.5] == inf and deg[157.5] == 2.0 and deg[202.5] == 2.0
    assert deg[292.5] == inf                                              # 270-sector edge with the NaN one
    assert math.isnan(deg[317.5])


@pytest.fixture
def rt(tmp_path):
    link = open_link(f"can:virtual:geo-{uuid.uuid4().hex[:8]}", "companion")
    grid = OccupancyGrid(np.zeros((10, 10), dtype=bool), 1.0)
    r = Runtime(link, OnboardConfig().with_rover(0.8), grid, (5.5, 5.5), events_path=tmp_path / "e.jsonl",
                map_origin=CMAC, forward_scans=True, clock=lambda: 0.0)
    yield r
    link.close()


def test_timeouts_follow_the_granted_rates_never_below_the_configured(rt):
    floor = rt.cfg.link.pose_timeout_s
    rt.handle(TelemetryRate("LOCAL_POSITION_NED", 50.0, 25.0, "ACCEPTED"))
    rt.handle(TelemetryRate("ATTITUDE", 50.0, 25.0, "ACCEPTED"))
    assert rt.pose_timeout_s == floor                       # 3 periods at 25 Hz = 0.12 s < 0.5 s
    rt.handle(TelemetryRate("ATTITUDE", 50.0, 2.0, "ACCEPTED"))
    assert rt.pose_timeout_s == pytest.approx(1.5)          # the slower of the two streams
    rt.handle(TelemetryRate("ATTITUDE", 50.0, 0.0, "DENIED"))
    assert rt.pose_timeout_s == pytest.approx(3.0)          # nothing granted: the 1 Hz default
    assert rt.telemetry["ATTITUDE"] == {"asked_hz": 50.0, "granted_hz": 0.0, "result": "DENIED"}


def test_vehicle_origin_gates_motion_and_a_disagreeing_one_is_bad_input(rt):
    assert not rt.origin_ok
    rt.handle(GeoOrigin(0, *CMAC, "origin"))
    assert rt.origin_ok and rt._bad_input is None
    lat, lon = LocalTangentPlane(*CMAC).to_geo(3.0, 4.0)
    rt.handle(GeoOrigin(0, lat, lon, "home", 3.0 + 0.5 * ORIGIN_AGREE_M, 4.0))   # home within the bound
    assert rt._bad_input is None
    rt.handle(GeoOrigin(0, lat, lon, "home", 0.0, 0.0))                           # 5 m off
    assert rt._bad_input is not None and rt._bad_input.code is ExitCode.BAD_INPUT
    assert "disagrees with the vehicle's home position" in rt._bad_input.summary and "5.0 m" in rt._bad_input.summary


def test_only_full_scans_used_are_forwarded(rt):
    sent = []
    rt.link.send = lambda m: sent.append(m) or True
    full = ObstacleScan(1000, -math.pi, math.radians(5), (3.0,) * 72, 0.1, 8.0)
    rt._forward_scan(full)
    rt._forward_scan(ObstacleScan(2000, 0.0, math.pi / 4, (3.0,) * 8, 0.1, 8.0, coarse=True))
    assert sent == [full] and rt.scans_forwarded == 1
    rt.handle(Pose(1000, 1.0, 1.0, 0.0))


def test_scans_are_placed_between_poses_three_granted_periods_apart_and_no_answer_changes_nothing(rt):
    from iaco_onboard.link_rates import SCAN_POSE_MAX_GAP_US, SCAN_POSE_MAX_INTERP_US
    assert rt.scan_pose_max_gap_us == SCAN_POSE_MAX_GAP_US
    rt.handle(TelemetryRate("LOCAL_POSITION_NED", 50.0, 25.0, "ACCEPTED"))
    assert rt.scan_pose_max_gap_us == 120_000            # one lost pose at 25 Hz keeps its scans
    rt.handle(TelemetryRate("ATTITUDE", 50.0, 0.0, "no answer"))
    assert rt.pose_timeout_s == rt.cfg.link.pose_timeout_s and rt.scan_pose_max_gap_us == 120_000
    rt.handle(TelemetryRate("ATTITUDE", 50.0, 1.0, "ACCEPTED"))
    assert rt.scan_pose_max_gap_us == SCAN_POSE_MAX_INTERP_US and rt.pose_timeout_s == pytest.approx(3.0)
