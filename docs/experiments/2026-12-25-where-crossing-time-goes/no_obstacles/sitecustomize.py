"""Put this directory on PYTHONPATH (before the checkout) with IACO_NO_OBSTACLES=1 set, and
every campaign case is written without its moving obstacles: the same map, start and goal.
Every process reads it, campaign workers included.

    IACO_NO_OBSTACLES=1 PYTHONPATH=docs/experiments/2026-12-25-where-crossing-time-goes/no_obstacles:. \
        .venv/bin/iaco-campaign run --family crossing --n 300 --first-seed 25700 --out /tmp/noobs
"""
import os

if os.environ.get("IACO_NO_OBSTACLES"):
    import sim.campaign.families as fam

    _write = fam._write

    def _write_without_obstacles(out_dir, stem, occ, seed, start, goal, yaw, obstacles, *a, **k):
        return _write(out_dir, stem, occ, seed, start, goal, yaw, [], *a, **k)

    fam._write = _write_without_obstacles
