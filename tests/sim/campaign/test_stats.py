"""Statistics against known values and hand-computed binomial tails."""

from __future__ import annotations

import math
from fractions import Fraction

import pytest

from sim.campaign.stats import binom_cdf, binom_sf, clopper_pearson, mcnemar_exact, quantile


def test_binomial_tails_against_exact_sums():
    for n, p in ((10, 0.3), (25, 0.5), (200, 0.02)):
        for k in range(0, n + 1, max(1, n // 7)):
            exact = sum(Fraction(math.comb(n, i)) * Fraction(p) ** i * (1 - Fraction(p)) ** (n - i) for i in range(k + 1))
            assert binom_cdf(k, n, p) == pytest.approx(float(exact), rel=1e-9, abs=1e-15)
            upper = 1 - exact + Fraction(math.comb(n, k)) * Fraction(p) ** k * (1 - Fraction(p)) ** (n - k)
            assert binom_sf(k, n, p) == pytest.approx(float(upper), rel=1e-9, abs=1e-15)


def test_clopper_pearson_known_values():
    # 5 of 10: the textbook exact interval (0.1871, 0.8129)
    lo, hi = clopper_pearson(5, 10)
    assert lo == pytest.approx(0.187086, abs=1e-6) and hi == pytest.approx(0.812914, abs=1e-6)
    # k = 0 and k = n have closed forms: 1 - (a/2)^(1/n) and (a/2)^(1/n)
    assert clopper_pearson(0, 10) == (0.0, pytest.approx(1 - 0.025 ** 0.1, abs=1e-9))
    assert clopper_pearson(10, 10) == (pytest.approx(0.025 ** 0.1, abs=1e-9), 1.0)
    assert clopper_pearson(0, 2000)[1] == pytest.approx(1 - 0.025 ** (1 / 2000), abs=1e-9)


def test_clopper_pearson_bounds_are_the_tail_roots():
    k, n = 7, 200
    lo, hi = clopper_pearson(k, n)
    assert binom_sf(k, n, lo) == pytest.approx(0.025, abs=1e-9)
    assert binom_cdf(k, n, hi) == pytest.approx(0.025, abs=1e-9)
    assert lo < k / n < hi


def test_clopper_pearson_rejects_bad_counts():
    with pytest.raises(ValueError):
        clopper_pearson(5, 4)


def test_mcnemar_exact_known_values():
    # the example: 1 against 2 discordant -> nothing (p = 1)
    assert mcnemar_exact(1, 2).p_value == 1.0
    # 0 vs 6: 2 * (1/2)^6
    assert mcnemar_exact(0, 6).p_value == pytest.approx(2 / 64)
    # 2 vs 10: 2 * (C(12,0)+C(12,1)+C(12,2)) / 2^12 = 2 * 79 / 4096
    t = mcnemar_exact(10, 2)
    assert t.p_value == pytest.approx(2 * 79 / 4096) and t.discordant == 12
    assert mcnemar_exact(0, 0).p_value == 1.0
    assert mcnemar_exact(5, 5).p_value == 1.0
    # symmetric in the arms
    assert mcnemar_exact(3, 14).p_value == mcnemar_exact(14, 3).p_value < 0.05


def test_quantile_matches_linear_interpolation():
    assert quantile([3, 1, 2, 4], 0.5) == 2.5
    assert quantile([1, 2, 3, 4, 5, 6, 7, 8, 9, 10], 0.9) == pytest.approx(9.1)
    assert quantile([], 0.5) is None


def test_paired_time_counts_the_faster_arm_on_seeds_both_reached_and_signs_tests_them():
    from sim.campaign.report import paired_time

    def row(seed, t, reached=True, feasible=True):
        return {"family": "paper", "seed": seed, "feasible": feasible, "reached": reached, "time_to_goal_s": t}
    a = [row(1, 30.0), row(2, 40.0), row(3, 20.0), row(4, 25.0), row(5, 10.0, reached=False), row(6, 50.0)]
    b = [row(1, 28.0), row(2, 36.0), row(3, 20.0), row(4, 26.0), row(5, 9.0), row(7, 1.0)]
    pt = paired_time(a, b)
    assert (pt.n, pt.b_faster, pt.a_faster, pt.ties) == (4, 2, 1, 1)   # seed 5: A did not reach; 6, 7 unpaired
    assert pt.median_diff_s == pytest.approx(-1.0)                     # diffs -2, -4, 0, +1
    assert pt.median_ratio == pytest.approx(0.5 * (28 / 30 + 1.0))
    assert pt.test.p_value == pytest.approx(mcnemar_exact(1, 2).p_value) and pt.test.p_value == 1.0
    # twelve seeds all faster in B: p = 2 / 2**12
    many = paired_time([row(s, 30.0) for s in range(12)], [row(s, 29.0) for s in range(12)])
    assert many.b_faster == 12 and many.test.p_value == pytest.approx(2 / 2 ** 12)


def test_closing_contacts_are_counted_per_family_and_paired_only_when_both_arms_have_them():
    from sim.campaign.report import family_stats, paired, stats_table

    def row(seed, moving=0, closing=0, has_closing=True):
        r = {"family": "crossing", "seed": seed, "feasible": True, "reached": True, "contacts": moving,
             "contacts_moving": moving, "contacts_standing": 0, "time_ratio": 1.2, "wall_s": 1.0}
        if has_closing:
            r["contacts_closing"] = closing
        return r
    new = [row(1, 1, 0), row(2, 1, 1), row(3)]
    (st,) = family_stats(new)
    assert (st.contacts_moving, st.contacts_closing) == (2, 1)
    assert "| 2 (1) / 0 |" in stats_table([st])
    # the measure is runs, not episodes: a run with two moving episodes counts once
    (twice,) = family_stats([row(1, 2, 0), row(2), row(3), row(4)])
    assert (twice.runs_with_moving_contact, twice.contacts_moving) == (1, 2)
    assert "| 1/4 = 25.0 % [0.6, 80.6] % | 2 (0) / 0 |" in stats_table([twice])
    old = [row(1, 1, has_closing=False), row(2), row(3)]
    assert family_stats(old)[0].contacts_closing is None and "| 1 (n/a) / 0 |" in stats_table(family_stats(old))
    names = [p.name for p in paired(new, new)]
    assert "closing contact (the rover drove into it)" in names
    assert "closing contact (the rover drove into it)" not in [p.name for p in paired(old, new)]
    res = {p.name: p for p in paired([row(1), row(2), row(3)], new)}["closing contact (the rover drove into it)"]
    assert (res.a, res.b) == (0, 1)
