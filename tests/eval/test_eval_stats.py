"""Intervals: Wilson, the rule of three for zero events, and the paired ratio."""

from __future__ import annotations

import numpy as np
import pytest

from companion.sim.eval.stats import paired_ratio, proportion, quantile


def test_wilson_interval_matches_the_textbook_values():
    e = proportion(10, 100)
    assert e.value == pytest.approx(0.1)
    # Wilson 95 % for 10/100: [0.0552, 0.1744] (e.g. Newcombe 1998)
    assert e.lo == pytest.approx(0.0552, abs=5e-4) and e.hi == pytest.approx(0.1744, abs=5e-4)
    assert e.method == "wilson"


def test_zero_and_all_events_use_the_rule_of_three():
    z = proportion(0, 300)
    assert (z.value, z.lo, z.hi, z.method) == (0.0, 0.0, pytest.approx(0.01), "rule-of-three")
    a = proportion(50, 50)
    assert a.value == 1.0 and a.lo == pytest.approx(0.94) and a.hi == 1.0
    assert proportion(0, 0).value is None
    with pytest.raises(ValueError, match="0 <= k <= n"):
        proportion(5, 3)


def test_paired_ratio_with_no_equipped_event_is_bounded_by_three_over_the_baseline_events():
    den = np.zeros(1000, bool)
    den[:150] = True
    e = paired_ratio(np.zeros(1000, bool), den)
    assert e.value == 0.0 and e.hi == pytest.approx(3 / 150) and e.method == "rule-of-three"


def test_paired_ratio_interval_covers_the_point_and_is_repeatable():
    rng = np.random.default_rng(0)
    den = rng.random(5000) < 0.2
    num = den & (rng.random(5000) < 0.1)  # equipped events only where the baseline had one
    e = paired_ratio(num, den)
    assert e.lo < e.value < e.hi
    assert e.value == pytest.approx(num.sum() / den.sum())
    assert 0.06 < e.lo and e.hi < 0.14
    assert paired_ratio(num, den).as_dict() == e.as_dict()


def test_paired_ratio_is_undefined_without_baseline_events_and_rejects_unpaired_input():
    assert paired_ratio(np.ones(10, bool), np.zeros(10, bool)).value is None
    with pytest.raises(ValueError, match="same shape"):
        paired_ratio(np.ones(3, bool), np.ones(4, bool))


def test_quantile_ignores_non_finite_values():
    assert quantile([1.0, 2.0, 3.0, float("inf")], 0.5) == 2.0
    assert quantile([], 0.5) is None
