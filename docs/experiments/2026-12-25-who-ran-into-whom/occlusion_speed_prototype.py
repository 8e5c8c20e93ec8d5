"""Prototype, not adopted: a speed limit near blind corners (a monkeypatch of the Runtime).

Each scan, the *occlusion edges*: a valid return explained by the static map whose
neighbouring sector reaches more than OCC_JUMP m further (something may hide behind that
corner).  D = the distance from the rover to the nearest edge not behind it.  An obstacle
hidden there at OCC_VO m/s, heading straight for the rover, closes the gap D - Dr/2 while the
rover reacts (OCC_TR s) and brakes (OCC_DEC m/s^2); the follower's speed is capped at the
largest v with  OCC_VO (OCC_TR + v / OCC_DEC) + v OCC_TR + v^2 / (2 OCC_DEC) <= D - Dr/2,
never below OCC_FLOOR.  OCC_PATHW > 0 keeps only edges within that distance of the path
ahead (first OCC_PATHL m).

Used through a sitecustomize on PYTHONPATH that imports it when OCC_ON is set, e.g.
``OCC_ON=1 OCC_FLOOR=0.6 iaco-campaign run ...`` (the campaign's workers inherit it).
"""
import math, os
import numpy as np
import iaco_onboard.runtime as rt
from iaco_onboard.scan_obstacles import scan_to_points

FLOOR = float(os.environ.get("OCC_FLOOR", "0.3"))
VO = float(os.environ.get("OCC_VO", "1.0"))
TR = float(os.environ.get("OCC_TR", "0.35"))
JUMP = float(os.environ.get("OCC_JUMP", "1.0"))
DEC = float(os.environ.get("OCC_DEC", "1.5"))
PATHW = float(os.environ.get("OCC_PATHW", "0"))
PATHL = float(os.environ.get("OCC_PATHL", "4"))

def cap_from_scan(x, y, yaw, angles, ranges, static_test, rr, vmax, path=None):
    a = np.asarray(angles, float); r = np.asarray(ranges, float)
    order = np.argsort(np.mod(a, 2 * math.pi)); a = a[order]; r = r[order]
    rf = np.where(np.isfinite(r), r, 1e9)
    pts, rng, world, idx = scan_to_points(x, y, yaw, a, r, 0.0)
    if len(pts) == 0: return vmax, None
    st = np.zeros(len(r), bool); st[idx] = static_test.explains(pts, rng)
    px = np.full((len(r), 2), np.nan); px[idx] = pts
    nxt = np.roll(np.arange(len(r)), -1)
    near = []
    for i, j in ((np.arange(len(r)), nxt), (nxt, np.arange(len(r)))):
        e = (rf[j] - rf[i] > JUMP) & st[i] & np.isfinite(r[i])
        near.append(px[i[e]])
    near = np.concatenate(near)
    if len(near) == 0: return vmax, None
    h = np.array([math.cos(yaw), math.sin(yaw)])
    rel = near - np.array([x, y])
    ok = rel @ h > -rr
    if PATHW > 0 and path is not None and len(path) >= 2:
        # keep edges whose foot on the path ahead (first PATHL m) is ahead of the rover and within PATHW
        P = np.asarray(path, float)
        seg = np.diff(P, axis=0); L = np.hypot(seg[:, 0], seg[:, 1]); cum = np.concatenate([[0], np.cumsum(L)])
        keep = cum[:-1] < PATHL
        P0, sg, Ls, c0 = P[:-1][keep], seg[keep], np.maximum(L[keep], 1e-9), cum[:-1][keep]
        rel2 = near[:, None, :] - P0[None]
        u = np.clip((rel2 * sg[None]).sum(-1) / Ls[None] ** 2, 0, 1)
        foot = P0[None] + u[..., None] * sg[None]
        dd = np.hypot(*(near[:, None, :] - foot).transpose(2, 0, 1))
        j = np.argmin(dd, axis=1)
        lat = dd[np.arange(len(near)), j]
        arc = c0[j] + u[np.arange(len(near)), j] * Ls[j]
        ok &= (lat <= PATHW) & (arc > 0.0)
    if not ok.any(): return vmax, None
    d = np.hypot(rel[ok, 0], rel[ok, 1]); k = int(np.argmin(d)); dmin = float(d[k])
    A, B, C = 1 / (2 * DEC), VO / DEC + TR, VO * TR - (dmin - rr)
    disc = B * B - 4 * A * C
    v = (-B + math.sqrt(disc)) / (2 * A) if disc >= 0 else 0.0
    return max(FLOOR, min(vmax, v)), tuple(near[ok][k])

orig_use = rt.Runtime._use_scan
def _use_scan(self, msg, at):
    orig_use(self, msg, at)
    x, y, yaw = at
    self._occ_cap, self._occ_pt = cap_from_scan(x, y, yaw, msg.sector_angles_rad(), msg.ranges_m,
                                                self.tracker.static_test, 0.5 * self.cfg.vehicle.rover_diameter_m,
                                                self.cfg.vehicle.max_speed_m_s,
                                                self.mission.ahead() if self.mission.active_path is not None else None)
rt.Runtime._use_scan = _use_scan
orig_drive = rt.Runtime._drive
def _drive(self, now, pose, speed, yaw_rate, state, source):
    cap = getattr(self, "_occ_cap", None)
    if cap is not None and source == "follower" and speed > cap:
        yaw_rate *= cap / speed; speed = cap
    return orig_drive(self, now, pose, speed, yaw_rate, state, source)
rt.Runtime._drive = _drive
