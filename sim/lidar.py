"""2-D lidar: ``rayTestBatch`` in a horizontal plane above the rover body.

Mounting: on the rover's centre axis at ``lidar.height_m`` (default 0.45 m) above the
ground, higher than the rover body (``rover.height_m`` 0.3 m), so rays start outside the
rover and never see it; hits on the rover id are discarded as a second guard.  Ranges are
measured from the rover centre (m).  Ray j points at body angle ``j * 360/rays`` deg CCW
from forward.  Noise: N(0, noise_std_m) added to each hit from the seeded Generator given
by the caller, then a hit outside [range_min_m, range_max_m) counts as no return.
Perturbations (the ``sensor`` campaign family; 0 by default, and then no random numbers are
drawn for them, so an unperturbed scan is what it always was): each ray independently
returns nothing with probability ``dropout_fraction`` and, if it then has no return,
returns a spurious hit at a uniform range in [range_min_m, range_max_m) with probability
``false_return_rate`` (dust, rain, a reflection).

Published as an :class:`ObstacleScan` with 72 sectors of 5 deg: sector i is centred on
body angle i*5 deg (``angle_start_rad = 0``, ``increment_rad = 5 deg``) and holds the
minimum of the rays whose angle rounds to it (rays i*5-2 .. i*5+2 deg for 360 rays);
``inf`` when none of them saw anything within range.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from firmware_iface.messages import ObstacleScan

from .scenario import SECTORS, LidarSpec
from .world import World


class Lidar:
    def __init__(self, spec: LidarSpec, world: "World", rng: np.random.Generator):
        self.spec = spec
        self.world = world
        self.cid = world.cid
        self.self_id = world.rover_id
        self.rng = rng
        n = spec.rays
        self.angles = np.arange(n) * (2 * math.pi / n)
        per = n // SECTORS
        # sort rays by sector so a reduceat gives the sector minima
        sector = np.round(self.angles / (2 * math.pi / SECTORS)).astype(int) % SECTORS
        self.order = np.argsort(sector, kind="stable")
        self.starts = np.arange(SECTORS) * per
        self.last_ranges = np.full(n, np.inf)
        self.last_hit_ids = np.full(n, -1)

    def cast(self, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
        """Ranges (m) of every ray (inf = no return) from the rover centre."""
        spec = self.spec
        a = self.angles + yaw_rad
        h = spec.height_m
        r = spec.range_max_m
        dx, dy = np.cos(a), np.sin(a)
        frm = np.column_stack([np.full_like(a, x_m), np.full_like(a, y_m), np.full_like(a, h)])
        to = np.column_stack([x_m + r * dx, y_m + r * dy, np.full_like(a, h)])
        self.world.sync()                       # placements into pybullet before the rays
        res = p.rayTestBatch(frm.tolist(), to.tolist(), physicsClientId=self.cid)
        ids = np.array([q[0] for q in res], dtype=np.int64)
        frac = np.array([q[2] for q in res], dtype=float)
        ranges = np.where((ids >= 0) & (ids != self.self_id), frac * r, np.inf)
        hit = np.isfinite(ranges)
        if spec.noise_std_m > 0 and hit.any():
            ranges[hit] += self.rng.normal(0.0, spec.noise_std_m, int(hit.sum()))
        ranges[(ranges < spec.range_min_m) | (ranges >= spec.range_max_m)] = np.inf
        if spec.dropout_fraction > 0:
            ranges[self.rng.random(len(ranges)) < spec.dropout_fraction] = np.inf
        if spec.false_return_rate > 0:
            ghost = (self.rng.random(len(ranges)) < spec.false_return_rate) & ~np.isfinite(ranges)
            if ghost.any():
                ranges[ghost] = self.rng.uniform(spec.range_min_m, spec.range_max_m, int(ghost.sum()))
        self.last_ranges = ranges
        self.last_hit_ids = ids
        return ranges

    def sector_minima(self, ranges: np.ndarray) -> np.ndarray:
        return np.minimum.reduceat(ranges[self.order], self.starts)

    def scan(self, stamp_us: int, x_m: float, y_m: float, yaw_rad: float) -> ObstacleScan:
        sectors = self.sector_minima(self.cast(x_m, y_m, yaw_rad))
        return ObstacleScan(stamp_us=stamp_us, angle_start_rad=0.0, increment_rad=2 * math.pi / SECTORS,
                            ranges_m=tuple(sectors.tolist()), min_range_m=self.spec.range_min_m,
                            max_range_m=self.spec.range_max_m)
