"""The cycle finder: an obstacle back where it was, heading the same way, goes round again."""

import math

import numpy as np

from iaco_onboard.cycle import find_cycle, simplify


def _loop_centres(corners, speed_m_s, duration_s, noise_m=0.05, rate_hz=10.0, seed=0):
    """(t, x, y) sightings of an obstacle going round the closed polygon ``corners``."""
    pts = list(corners) + [corners[0]]
    legs = [(a, b, math.dist(a, b)) for a, b in zip(pts[:-1], pts[1:])]
    total = sum(l for *_, l in legs)

    def at(t):
        s = (speed_m_s * t) % total
        for a, b, ln in legs:
            if s <= ln:
                return a[0] + (b[0] - a[0]) * s / ln, a[1] + (b[1] - a[1]) * s / ln
            s -= ln
        return pts[-1]

    rng = np.random.default_rng(seed)
    ts = np.arange(0.0, duration_s, 1.0 / rate_hz)
    c = np.array([(t, *at(t)) for t in ts])
    c[:, 1:] += rng.normal(0.0, noise_m, (len(ts), 2))
    return c, total / speed_m_s


def test_simplify_keeps_the_corners_and_drops_the_noise():
    rng = np.random.default_rng(1)
    leg1 = np.column_stack([np.linspace(0, 3, 31), np.zeros(31)])
    leg2 = np.column_stack([np.full(21, 3.0), np.linspace(0, 2, 21)])
    pts = np.vstack([leg1, leg2[1:]]) + rng.normal(0, 0.03, (51, 2))
    v = simplify(pts, 0.3)
    assert len(v) == 3
    assert math.dist(v[1], (3.0, 0.0)) < 0.2


def test_a_loop_is_found_once_it_has_gone_round():
    c, period = _loop_centres([(0, 0), (4, 0), (4, 2), (0, 2)], 0.5, 30.0)
    assert find_cycle(c[c[:, 0] < 0.8 * period]) is None        # not yet round
    found = find_cycle(c)
    assert found is not None
    verts, period_s = found
    assert abs(period_s - period) < 0.5
    assert verts[0] == verts[-1]
    for corner in [(4, 0), (4, 2), (0, 2)]:
        assert min(math.dist(v, corner) for v in verts) < 0.35


def test_a_straight_mover_and_a_turn_back_are_no_cycle():
    t = np.arange(0, 20, 0.1)
    straight = np.column_stack([t, 0.5 * t, np.zeros_like(t)])
    assert find_cycle(straight) is None
    # out and back once: back where it was, but heading the other way
    x = np.where(t < 10, 0.5 * t, 10 - 0.5 * t)
    assert find_cycle(np.column_stack([t, x, np.zeros_like(t)])) is None

