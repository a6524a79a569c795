"""Conflict detection: hand-computed encounters, volumes, margins, inflation, threat levels and
property tests against brute-force sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from companion.config import SafetyConfig
from companion.core.detection import (
    AlertState,
    SafetyVolume,
    closest_approach,
    detect_conflicts,
    entry_exit_rows,
    entry_exit_times,
    threat_levels,
)
from companion.core.model import ThreatLevel

SPHERE = SafetyVolume(kind="sphere", radius_m=150.0)
CYLINDER = SafetyVolume(kind="cylinder", radius_m=150.0, half_height_m=50.0)
OWN_POS = np.array([0.0, 0.0, -100.0])  # 100 m up
OWN_VEL = np.array([20.0, 0.0, 0.0])  # 20 m/s north


def detect_rel(rel_pos, rel_vel, volume=SPHERE, lookahead_s=60.0, inflate_m=0.0):
    """detect_conflicts for tracks given relative to a moving ownship."""
    rel_pos = np.atleast_2d(np.asarray(rel_pos, dtype=float))
    rel_vel = np.atleast_2d(np.asarray(rel_vel, dtype=float))
    return detect_conflicts(OWN_POS, OWN_VEL, OWN_POS + rel_pos, OWN_VEL + rel_vel, volume, lookahead_s, inflate_m)


# --------------------------------------------------------------------------------------------
# Hand-computed encounters


def test_head_on_sphere():
    # closing at 40 m/s from 2000 m: CPA at 50 s, collision course; enters 150 m sphere at 46.25 s.
    c = detect_conflicts(OWN_POS, OWN_VEL, [[2000.0, 0.0, -100.0]], [[-20.0, 0.0, 0.0]], SPHERE, 60.0)
    assert c.cpa.range_m[0] == pytest.approx(2000.0, abs=1e-9)
    assert c.cpa.t_cpa_s[0] == pytest.approx(50.0, abs=1e-9)
    assert c.cpa.d_cpa_m[0] == pytest.approx(0.0, abs=1e-9)
    assert not c.cpa.diverging[0]
    assert c.t_entry_s[0] == pytest.approx(46.25, abs=1e-9)
    assert c.t_exit_s[0] == pytest.approx(53.75, abs=1e-9)
    assert c.threat[0] and not c.inside[0]


def test_head_on_outside_lookahead_and_clipped_exit():
    rel = ([2000.0, 0.0, 0.0], [-40.0, 0.0, 0.0])
    c40 = detect_rel(*rel, lookahead_s=40.0)
    assert not c40.threat[0]
    assert c40.t_entry_s[0] == math.inf and c40.t_exit_s[0] == -math.inf
    c50 = detect_rel(*rel, lookahead_s=50.0)
    assert c50.threat[0]
    assert c50.t_entry_s[0] == pytest.approx(46.25, abs=1e-9)
    assert c50.t_exit_s[0] == pytest.approx(50.0, abs=1e-9)


def test_crossing_with_offset():
    # Intruder from the west flying east; relative R=(1100,-1000,0), V=(-20,20,0).
    c = detect_rel([1100.0, -1000.0, 0.0], [-20.0, 20.0, 0.0])
    assert c.cpa.t_cpa_s[0] == pytest.approx(52.5, abs=1e-9)
    np.testing.assert_allclose(c.cpa.miss_ned[0], [50.0, 50.0, 0.0], atol=1e-9)
    assert c.cpa.d_cpa_m[0] == pytest.approx(math.sqrt(5000.0), abs=1e-9)
    assert c.cpa.horizontal_cpa_m[0] == pytest.approx(math.sqrt(5000.0), abs=1e-9)
    assert c.cpa.vertical_cpa_m[0] == pytest.approx(0.0, abs=1e-9)
    half = math.sqrt(150.0**2 - 5000.0) / math.sqrt(800.0)
    assert c.t_entry_s[0] == pytest.approx(52.5 - half, abs=1e-9)
    assert c.t_exit_s[0] == pytest.approx(52.5 + half, abs=1e-9)


def test_crossing_in_absolute_frame_collides():
    # Ownship north at 20 m/s from the origin; intruder 1000 m north, 1000 m west, flying east at
    # 20 m/s: both are at (1000, 0) at t = 50 s.
    c = detect_conflicts([0, 0, 0], [20, 0, 0], [[1000.0, -1000.0, 0.0]], [[0.0, 20.0, 0.0]], SPHERE, 60.0)
    assert c.cpa.t_cpa_s[0] == pytest.approx(50.0)
    assert c.cpa.d_cpa_m[0] == pytest.approx(0.0, abs=1e-9)
    assert c.t_entry_s[0] == pytest.approx(50.0 - 150.0 / math.sqrt(800.0), abs=1e-9)


def test_overtaking_exit_clipped():
    # Slower aircraft 500 m ahead at 10 m/s: closing at 10 m/s.
    c = detect_rel([500.0, 0.0, 0.0], [-10.0, 0.0, 0.0])
    assert c.cpa.t_cpa_s[0] == pytest.approx(50.0)
    assert c.t_entry_s[0] == pytest.approx(35.0)
    assert c.t_exit_s[0] == pytest.approx(60.0)  # would exit at 65 s: clipped to the look-ahead


def test_parallel_same_velocity():
    c = detect_rel([[100.0, 0.0, 0.0], [0.0, 300.0, 0.0]], [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    # Zero relative velocity: CPA is now, not diverging.
    np.testing.assert_array_equal(c.cpa.t_cpa_s, [0.0, 0.0])
    np.testing.assert_allclose(c.cpa.d_cpa_m, [100.0, 300.0])
    np.testing.assert_array_equal(c.cpa.diverging, [False, False])
    # Inside for the whole window; outside forever.
    np.testing.assert_array_equal(c.inside, [True, False])
    np.testing.assert_array_equal(c.threat, [True, False])
    assert c.t_entry_s[0] == 0.0 and c.t_exit_s[0] == 60.0
    assert c.t_entry_s[1] == math.inf and c.t_exit_s[1] == -math.inf


def test_diverging():
    # Behind us and falling back; and another one off to the side moving away.
    c = detect_rel([[-500.0, 0.0, 0.0], [100.0, 400.0, 0.0]], [[-10.0, 0.0, 0.0], [0.0, 5.0, 0.0]])
    np.testing.assert_array_equal(c.cpa.diverging, [True, True])
    np.testing.assert_array_equal(c.cpa.t_cpa_s, [0.0, 0.0])
    np.testing.assert_allclose(c.cpa.d_cpa_m, c.cpa.range_m)
    np.testing.assert_allclose(c.cpa.miss_ned, [[-500.0, 0.0, 0.0], [100.0, 400.0, 0.0]])
    assert not c.threat.any()


def test_diverging_but_inside_now():
    c = detect_rel([-50.0, 0.0, 0.0], [-10.0, 0.0, 0.0])
    assert c.cpa.diverging[0] and c.inside[0] and c.threat[0]
    assert c.t_entry_s[0] == 0.0
    assert c.t_exit_s[0] == pytest.approx(10.0)


def test_stationary_obstacle():
    c = detect_conflicts(OWN_POS, OWN_VEL, [[1000.0, 100.0, -100.0]], [[0.0, 0.0, 0.0]], SPHERE, 60.0)
    assert c.cpa.t_cpa_s[0] == pytest.approx(50.0)
    assert c.cpa.d_cpa_m[0] == pytest.approx(100.0)
    half_chord = math.sqrt(150.0**2 - 100.0**2)
    assert c.t_entry_s[0] == pytest.approx((1000.0 - half_chord) / 20.0, abs=1e-9)
    assert c.t_exit_s[0] == pytest.approx((1000.0 + half_chord) / 20.0, abs=1e-9)


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["climbing", "descending"])
def test_intruder_crossing_our_altitude_cylinder(sign):
    # 200 m below (sign=+1; NED down positive) climbing at 3 m/s, or 200 m above descending.
    # Horizontal: in the disc for t in (42.5, 57.5). Vertical: |200 - 3t| < 50 for t in (50, 83.3).
    c = detect_rel([1000.0, 0.0, sign * 200.0], [-20.0, 0.0, -sign * 3.0], volume=CYLINDER)
    assert c.threat[0]
    assert c.t_entry_s[0] == pytest.approx(50.0, abs=1e-9)  # vertically limited entry
    assert c.t_exit_s[0] == pytest.approx(57.5, abs=1e-9)  # horizontally limited exit
    # Climbing 1 m/s it reaches the slab only at t = 150 s, long after the horizontal passage.
    c2 = detect_rel([1000.0, 0.0, sign * 200.0], [-20.0, 0.0, -sign * 1.0], volume=CYLINDER)
    assert not c2.threat[0]


def test_vertical_approach_sphere():
    # Directly above, descending onto us at 10 m/s from 1000 m: enters at 85 s.
    rel = ([0.0, 0.0, -1000.0], [0.0, 0.0, 10.0])
    assert not detect_rel(*rel, lookahead_s=60.0).threat[0]
    c = detect_rel(*rel, lookahead_s=100.0)
    assert c.t_entry_s[0] == pytest.approx(85.0)
    assert c.t_exit_s[0] == pytest.approx(100.0)
    assert c.cpa.vertical_cpa_m[0] == pytest.approx(0.0, abs=1e-9)


def test_zero_relative_velocity_outside_and_inside_cylinder():
    c = detect_rel([[0.0, 0.0, 60.0], [0.0, 100.0, 40.0], [200.0, 0.0, 0.0]], np.zeros((3, 3)), volume=CYLINDER)
    np.testing.assert_array_equal(c.inside, [False, True, False])
    np.testing.assert_array_equal(c.threat, [False, True, False])
    np.testing.assert_array_equal(c.cpa.t_cpa_s, [0.0, 0.0, 0.0])


def test_sphere_entry_in_window_with_cpa_beyond_lookahead():
    # Slow closure (5 m/s) from 350 m ahead with a 100 m miss: CPA at 70 s, beyond the 60 s
    # look-ahead, but the path enters the sphere at 70 - sqrt(150^2-100^2)/5 = 47.6 s. A detector
    # that only tests "t_Q <= lookahead and d < RS" would miss it.
    c = detect_rel([350.0, 100.0, 0.0], [-5.0, 0.0, 0.0])
    assert c.cpa.t_cpa_s[0] == pytest.approx(70.0)
    assert c.cpa.t_cpa_s[0] > 60.0
    assert c.cpa.d_cpa_m[0] == pytest.approx(100.0)
    assert c.threat[0]
    assert c.t_entry_s[0] == pytest.approx(70.0 - math.sqrt(150.0**2 - 100.0**2) / 5.0, abs=1e-9)
    assert c.t_exit_s[0] == 60.0


def test_sphere_enters_iff_d_below_radius():
    # Straight passes at a miss of 149, 150 (tangent: open volume, no entry) and 151 m.
    c = detect_rel([[1000.0, 149.0, 0.0], [1000.0, 150.0, 0.0], [1000.0, 151.0, 0.0]], [[-40.0, 0.0, 0.0]] * 3)
    np.testing.assert_array_equal(c.threat, [True, False, False])


def test_cylinder_clipped_although_cpa_point_is_outside():
    # The path cuts the cylinder's rim: at t = 50 s it is at (140, 0, 45), inside; but its 3-D
    # closest approach (t_Q = 45.25 s) is at (92.5, 0, 92.5), above the 50 m half-height.
    v = np.array([10.0, 0.0, -10.0])
    r0 = np.array([140.0, 0.0, 45.0]) - 50.0 * v
    c = detect_rel(r0, v, volume=CYLINDER)
    assert c.cpa.t_cpa_s[0] == pytest.approx(45.25)
    np.testing.assert_allclose(c.cpa.miss_ned[0], [92.5, 0.0, 92.5], atol=1e-9)
    assert not CYLINDER.contains(c.cpa.miss_ned[0])
    assert c.threat[0]
    # Horizontal disc for t in (21, 51), vertical slab for t in (49.5, 59.5).
    assert c.t_entry_s[0] == pytest.approx(49.5, abs=1e-9)
    assert c.t_exit_s[0] == pytest.approx(51.0, abs=1e-9)


def test_cylinder_overflight_is_clear_but_sphere_is_not():
    # 60 m overhead: inside the 150 m sphere, above the 50 m half-height cylinder.
    rel = ([1000.0, 0.0, -60.0], [-20.0, 0.0, 0.0])
    assert detect_rel(*rel, volume=SPHERE).threat[0]
    assert not detect_rel(*rel, volume=CYLINDER).threat[0]
    assert detect_rel(*rel, volume=CYLINDER).cpa.d_cpa_m[0] == pytest.approx(60.0)


def test_cylinder_zero_horizontal_speed():
    # Directly below, only vertical motion: enters when |z| < 50, i.e. z from 300 to 50 at 5 m/s.
    c = detect_rel([[0.0, 0.0, 300.0], [200.0, 0.0, 300.0]], [[0.0, 0.0, -5.0]] * 2, volume=CYLINDER)
    assert c.t_entry_s[0] == pytest.approx(50.0)
    assert c.t_exit_s[0] == pytest.approx(60.0)
    assert not c.threat[1]  # horizontally outside, never moves in


# --------------------------------------------------------------------------------------------
# Margins and inflation


def test_sphere_equal_margins_enlarge_radius():
    vol = SafetyVolume(kind="sphere", radius_m=150.0, horizontal_margin_m=20.0, vertical_margin_m=20.0)
    c = detect_rel([2000.0, 0.0, 0.0], [-40.0, 0.0, 0.0], volume=vol)
    assert c.t_entry_s[0] == pytest.approx((2000.0 - 170.0) / 40.0)
    assert vol.horizontal_extent_m == 170.0 and vol.vertical_extent_m == 170.0


def test_sphere_unequal_margins_make_a_spheroid():
    vol = SafetyVolume(kind="sphere", radius_m=150.0, vertical_margin_m=50.0)
    # Vertical approach sees the 200 m vertical semi-axis, horizontal approach the 150 m one.
    cv = detect_rel([0.0, 0.0, -1000.0], [0.0, 0.0, 10.0], volume=vol, lookahead_s=100.0)
    assert cv.t_entry_s[0] == pytest.approx(80.0)
    ch = detect_rel([2000.0, 0.0, 0.0], [-40.0, 0.0, 0.0], volume=vol)
    assert ch.t_entry_s[0] == pytest.approx(46.25)
    # A point at 45 degrees: on the spheroid x^2/150^2 + z^2/200^2 = 1 -> inside at 110 m each.
    assert vol.contains([110.0, 0.0, 110.0]) and not vol.contains([130.0, 0.0, 130.0])
    assert vol.bounding_radius_m == 200.0


def test_cylinder_margins():
    vol = SafetyVolume(
        kind="cylinder", radius_m=150.0, half_height_m=50.0, horizontal_margin_m=10.0, vertical_margin_m=10.0
    )
    c = detect_rel([[2000.0, 0.0, 55.0], [2000.0, 0.0, 65.0]], [[-40.0, 0.0, 0.0]] * 2, volume=vol)
    np.testing.assert_array_equal(c.threat, [True, False])
    assert c.t_entry_s[0] == pytest.approx((2000.0 - 160.0) / 40.0)


def test_inflation_per_track_and_scalar():
    rel_p = [[2000.0, 0.0, 0.0], [2000.0, 0.0, 0.0], [1000.0, 180.0, 0.0]]
    rel_v = [[-40.0, 0.0, 0.0]] * 3
    c = detect_rel(rel_p, rel_v, inflate_m=np.array([0.0, 50.0, 50.0]))
    np.testing.assert_allclose(c.t_entry_s[:2], [46.25, 45.0])
    assert c.threat[2]  # 180 m miss is inside 150 + 50
    c0 = detect_rel(rel_p, rel_v, inflate_m=0.0)
    assert not c0.threat[2]
    # Cylinder inflation applies to the half-height too.
    cz = detect_rel([[2000.0, 0.0, 80.0]], [[-40.0, 0.0, 0.0]], volume=CYLINDER, inflate_m=40.0)
    assert cz.threat[0]


# --------------------------------------------------------------------------------------------
# Shapes, empty input, errors, config


def test_entry_exit_times_broadcasts_planner_shape():
    k, s, n = 4, 3, 5
    rng = np.random.default_rng(7)
    rel_p = rng.uniform(-2000, 2000, (k, s, n, 3))
    rel_v = rng.uniform(-40, 40, (1, 1, n, 3))
    t_max = rng.uniform(5, 60, (k, s, 1))
    inflate = rng.uniform(0, 30, (n,))
    for vol in (SPHERE, CYLINDER):
        t_in, t_out = entry_exit_times(rel_p, rel_v, vol, t_max, inflate)
        assert t_in.shape == (k, s, n) and t_out.shape == (k, s, n)
        assert not np.isnan(t_in).any() and not np.isnan(t_out).any()
        # Same answer element by element.
        for idx in [(0, 0, 0), (3, 2, 4), (1, 2, 3)]:
            a, b = entry_exit_times(rel_p[idx], rel_v[0, 0, idx[2]], vol, t_max[idx[0], idx[1], 0], inflate[idx[2]])
            assert a == t_in[idx] and b == t_out[idx]
        finite = np.isfinite(t_in)
        assert (t_in[finite] >= 0).all() and (t_out[finite] <= np.broadcast_to(t_max, (k, s, n))[finite]).all()
        assert (t_in[finite] <= t_out[finite]).all()


def test_entry_exit_times_scalar_shape_and_broadcast_t_max_only():
    t_in, t_out = entry_exit_times([1000.0, 0.0, 0.0], [-20.0, 0.0, 0.0], SPHERE, [30.0, 50.0, 60.0])
    assert t_in.shape == (3,)
    np.testing.assert_allclose(t_in, [math.inf, 42.5, 42.5])
    np.testing.assert_allclose(t_out, [-math.inf, 50.0, 57.5])


def test_empty_track_set():
    for vol in (SPHERE, CYLINDER):
        c = detect_conflicts(OWN_POS, OWN_VEL, np.zeros((0, 3)), np.zeros((0, 3)), vol, 60.0)
        assert len(c) == 0 and len(c.cpa) == 0
        assert c.t_entry_s.shape == (0,) and c.threat.shape == (0,) and c.cpa.miss_ned.shape == (0, 3)
        assert threat_levels(c.t_entry_s, c.threat, None, advisory_s=60, corrective_s=35, warning_s=20, hysteresis_s=3).shape == (0,)
        assert AlertState().update(np.zeros(0, dtype=int), c, SafetyConfig()).shape == (0,)
    c = detect_conflicts(OWN_POS, OWN_VEL, [], [], SPHERE, 60.0)
    assert len(c) == 0


def test_errors_name_the_argument():
    with pytest.raises(ValueError, match="pos_ned: must have shape"):
        detect_conflicts(OWN_POS, OWN_VEL, np.zeros((2, 2)), np.zeros((2, 2)), SPHERE, 60.0)
    with pytest.raises(ValueError, match="own_vel_ned"):
        detect_conflicts(OWN_POS, [1.0, 2.0], np.zeros((2, 3)), np.zeros((2, 3)), SPHERE, 60.0)
    pos = np.zeros((3, 3))
    pos[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"pos_ned: non-finite value at index \[2, 1\]"):
        detect_conflicts(OWN_POS, OWN_VEL, pos, np.zeros((3, 3)), SPHERE, 60.0)
    with pytest.raises(ValueError, match="vel_ned: non-finite"):
        closest_approach(OWN_POS, OWN_VEL, np.zeros((1, 3)), [[np.inf, 0.0, 0.0]])
    with pytest.raises(ValueError, match="inflate_m"):
        detect_conflicts(OWN_POS, OWN_VEL, np.zeros((2, 3)), np.zeros((2, 3)), SPHERE, 60.0, inflate_m=[-1.0, 0.0])
    with pytest.raises(ValueError, match="inflate_m"):
        detect_conflicts(OWN_POS, OWN_VEL, np.zeros((2, 3)), np.zeros((2, 3)), SPHERE, 60.0, inflate_m=[1.0])
    with pytest.raises(ValueError, match="rel_vel_ned: non-finite"):
        entry_exit_times([[1.0, 0.0, 0.0]], [[np.nan, 0.0, 0.0]], SPHERE, 10.0)
    with pytest.raises(ValueError, match="t_max_s"):
        entry_exit_times([1.0, 0.0, 0.0], [1.0, 0.0, 0.0], SPHERE, -1.0)
    with pytest.raises(ValueError, match="radius_m"):
        SafetyVolume(kind="sphere", radius_m=0.0)
    with pytest.raises(ValueError, match="half_height_m"):
        SafetyVolume(kind="cylinder", radius_m=10.0)
    with pytest.raises(ValueError, match="kind"):
        SafetyVolume(kind="cube", radius_m=10.0)  # type: ignore[arg-type]


def test_from_config():
    cfg = SafetyConfig(volume="cylinder", radius_m=200.0, height_m=40.0, horizontal_margin_m=5.0, vertical_margin_m=7.0)
    vol = SafetyVolume.from_config(cfg)
    assert vol == SafetyVolume(
        kind="cylinder", radius_m=200.0, half_height_m=40.0, horizontal_margin_m=5.0, vertical_margin_m=7.0
    )
    assert vol.horizontal_extent_m == 205.0 and vol.vertical_extent_m == 47.0
    assert SafetyVolume.from_config(SafetyConfig()).kind == "sphere"


# --------------------------------------------------------------------------------------------
# Threat levels and hysteresis

LEVEL_KW = dict(advisory_s=60.0, corrective_s=35.0, warning_s=20.0, hysteresis_s=3.0)


def test_threat_levels_thresholds():
    t = np.array([10.0, 20.0, 20.01, 35.0, 50.0, 60.0, math.inf, 5.0])
    thr = np.isfinite(t)
    thr[-1] = False  # a finite entry time flagged as no threat never alerts
    lv = threat_levels(t, thr, None, **LEVEL_KW)
    assert lv.dtype == np.int8
    expected = [ThreatLevel.WARNING, ThreatLevel.WARNING, ThreatLevel.CORRECTIVE, ThreatLevel.CORRECTIVE,
                ThreatLevel.ADVISORY, ThreatLevel.ADVISORY, ThreatLevel.NONE, ThreatLevel.NONE]
    np.testing.assert_array_equal(lv, [int(e) for e in expected])


def test_threat_levels_hysteresis_holds_then_drops():
    prev = np.full(5, int(ThreatLevel.WARNING), dtype=np.int8)
    t = np.array([22.0, 23.0, 23.5, 40.0, math.inf])
    lv = threat_levels(t, np.isfinite(t), prev, **LEVEL_KW)
    np.testing.assert_array_equal(lv, [3, 3, 2, 1, 0])
    # Without a previous level the same times give the plain thresholds.
    np.testing.assert_array_equal(threat_levels(t, np.isfinite(t), None, **LEVEL_KW), [2, 2, 2, 1, 0])


@settings(max_examples=60, deadline=None)
@given(
    threshold=st.sampled_from([20.0, 35.0]),
    noise=st.lists(st.floats(-1.4, 1.4), min_size=20, max_size=60),
)
def test_hysteresis_does_not_flicker(threshold, noise):
    # t_entry jitters by up to +-1.4 s around a threshold (hysteresis 3 s): after the level is
    # first raised, it never changes.
    t_series = threshold + np.asarray(noise)
    prev = None
    history = []
    for t in t_series:
        lv = threat_levels(np.array([t]), np.array([True]), prev, **LEVEL_KW)
        history.append(int(lv[0]))
        prev = lv
    raise_level = int(ThreatLevel.WARNING if threshold == 20.0 else ThreatLevel.CORRECTIVE)
    if raise_level in history:
        first = history.index(raise_level)
        assert all(h == raise_level for h in history[first:])
    assert all(h >= raise_level - 1 for h in history)


def test_alert_state_keyed_by_id():
    cfg = SafetyConfig()
    state = AlertState()

    def conflicts(t_entries):
        # Head-on tracks whose entry times are the given values (closing at 40 m/s).
        t = np.asarray(t_entries, dtype=float)
        rel_p = np.zeros((len(t), 3))
        rel_p[:, 0] = 150.0 + 40.0 * t
        return detect_rel(rel_p, np.tile([-40.0, 0.0, 0.0], (len(t), 1)))

    lv = state.update([7, 3], conflicts([19.0, 50.0]), cfg)
    np.testing.assert_array_equal(lv, [3, 1])
    # Order changes, track 7 at 22 s keeps WARNING (hysteresis), new track 9 at 22 s is CORRECTIVE.
    lv = state.update([3, 9, 7], conflicts([50.0, 22.0, 22.0]), cfg)
    np.testing.assert_array_equal(lv, [1, 2, 3])
    np.testing.assert_array_equal(state.previous([7, 9, 3, 1]), [3, 2, 1, 0])
    # Track 7 disappears, then returns: it starts from NONE.
    state.update([3, 9], conflicts([50.0, 22.0]), cfg)
    lv = state.update([7], conflicts([22.0]), cfg)
    np.testing.assert_array_equal(lv, [2])
    with pytest.raises(ValueError, match="unique"):
        state.update([1, 1], conflicts([5.0, 5.0]), cfg)
    with pytest.raises(ValueError, match="ids"):
        state.update([1], conflicts([5.0, 5.0]), cfg)


# --------------------------------------------------------------------------------------------
# Property tests

coord = st.floats(-3000.0, 3000.0, allow_nan=False, allow_infinity=False)
speed = st.floats(-60.0, 60.0, allow_nan=False, allow_infinity=False)
vec_pos = st.tuples(coord, coord, st.floats(-500.0, 500.0))
vec_vel = st.tuples(speed, speed, st.floats(-10.0, 10.0))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(own_p=vec_pos, own_v=vec_vel, p=vec_pos, v=vec_vel)
def test_cpa_properties(own_p, own_v, p, v):
    cpa = closest_approach(own_p, own_v, [p], [v])
    rel_p = np.subtract(p, own_p)
    rel_v = np.subtract(v, own_v)
    d, rng_, t_q = cpa.d_cpa_m[0], cpa.range_m[0], cpa.t_cpa_s[0]
    assert d <= rng_ + 1e-9
    assert t_q >= 0.0
    # Brute force: the minimum distance over a fine grid of t >= 0 covering t_Q.
    t_end = 2.0 * t_q + 10.0
    ts = np.linspace(0.0, t_end, 4001)
    dist = np.linalg.norm(rel_p[None, :] + ts[:, None] * rel_v[None, :], axis=1)
    dt = ts[1] - ts[0]
    speed_rel = float(np.linalg.norm(rel_v))
    assert d <= dist.min() + 1e-6
    assert dist.min() - d <= speed_rel * dt / 2.0 + 1e-6  # distance is |V|-Lipschitz in t
    np.testing.assert_allclose(np.linalg.norm(cpa.miss_ned[0]), d, atol=1e-9)
    assert cpa.horizontal_cpa_m[0] ** 2 + cpa.vertical_cpa_m[0] ** 2 == pytest.approx(d * d, rel=1e-9, abs=1e-9)
    assert cpa.diverging[0] == (float(rel_p @ rel_v) > 0.0)
    # Symmetry under swapping ownship and intruder.
    swapped = closest_approach(p, v, [own_p], [own_v])
    assert swapped.d_cpa_m[0] == pytest.approx(d, abs=1e-9)
    assert swapped.t_cpa_s[0] == pytest.approx(t_q, rel=1e-12, abs=1e-12)
    assert swapped.range_m[0] == pytest.approx(rng_, abs=1e-9)
    assert swapped.diverging[0] == cpa.diverging[0]
    np.testing.assert_allclose(swapped.miss_ned[0], -cpa.miss_ned[0], atol=1e-9)


volumes = st.one_of(
    st.builds(
        lambda r, hm, vm: SafetyVolume(kind="sphere", radius_m=r, horizontal_margin_m=hm, vertical_margin_m=vm),
        st.floats(20.0, 400.0), st.sampled_from([0.0, 15.0]), st.sampled_from([0.0, 40.0]),
    ),
    st.builds(
        lambda r, h, hm, vm: SafetyVolume(
            kind="cylinder", radius_m=r, half_height_m=h, horizontal_margin_m=hm, vertical_margin_m=vm
        ),
        st.floats(20.0, 400.0), st.floats(10.0, 150.0), st.sampled_from([0.0, 15.0]), st.sampled_from([0.0, 20.0]),
    ),
)
small = st.floats(-1000.0, 1000.0)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    vol=volumes,
    p=st.tuples(small, small, st.floats(-300.0, 300.0)),
    v=st.tuples(st.floats(-50.0, 50.0), st.floats(-50.0, 50.0), st.one_of(st.just(0.0), st.floats(-15.0, 15.0))),
    t_max=st.floats(1.0, 90.0),
    inflate=st.sampled_from([0.0, 25.0]),
)
# found by a random run: on the surface, moving inward at 6e-17 m/s (see the distance guard band)
@example(vol=SafetyVolume(kind="sphere", radius_m=20.0, horizontal_margin_m=0.0, vertical_margin_m=0.0),
         p=(0.0, 20.0, 0.0), v=(0.0, -5.949361941628159e-17, 0.0), t_max=1.0, inflate=0.0)
def test_entry_exit_agree_with_sampled_membership(vol, p, v, t_max, inflate):
    t_in, t_out = entry_exit_times(p, v, vol, t_max, inflate)
    t_in, t_out = float(t_in), float(t_out)
    ts = np.linspace(0.0, t_max, 3001)
    pts = np.asarray(p)[None, :] + ts[:, None] * np.asarray(v)[None, :]
    # Guard bands: in time around the computed boundaries, and in distance about the surface
    # (1 um): a point on the surface moving inward at 1e-17 m/s is inside in exact arithmetic
    # but its float samples never leave the surface, where the strict test calls them outside.
    tol_m = 1e-6
    member = vol.contains(pts, inflate + tol_m)
    member_deflated = vol.contains(pts, inflate - tol_m)
    eps = 1e-6 * max(1.0, t_max)
    if math.isinf(t_in):
        assert t_out == -math.inf
        assert not member_deflated.any()
        return
    assert 0.0 <= t_in <= t_out <= t_max
    strictly_in = (ts > t_in + eps) & (ts < t_out - eps)
    clearly_out = (ts < t_in - eps) | (ts > t_out + eps)
    assert member[strictly_in].all()
    assert not member_deflated[clearly_out].any()
    # The same via detect_conflicts (ownship at rest at the origin) for the inside-now flag.
    c = detect_conflicts([0, 0, 0], [0, 0, 0], [p], [v], vol, t_max, inflate)
    assert c.t_entry_s[0] == pytest.approx(t_in, abs=1e-9) and c.threat[0]
    assert c.inside[0] == bool(vol.contains(p, inflate))


@settings(max_examples=40, deadline=None)
@given(n=st.integers(0, 40), seed=st.integers(0, 2**31 - 1), kind=st.sampled_from(["sphere", "cylinder"]))
def test_vectorised_equals_one_by_one(n, seed, kind):
    rng = np.random.default_rng(seed)
    vol = SPHERE if kind == "sphere" else CYLINDER
    pos = rng.uniform(-3000, 3000, (n, 3))
    vel = rng.uniform(-50, 50, (n, 3))
    inflate = rng.uniform(0, 50, n)
    c = detect_conflicts(OWN_POS, OWN_VEL, pos, vel, vol, 60.0, inflate)
    for i in range(n):
        ci = detect_conflicts(OWN_POS, OWN_VEL, pos[i : i + 1], vel[i : i + 1], vol, 60.0, inflate[i])
        assert ci.t_entry_s[0] == c.t_entry_s[i] and ci.t_exit_s[0] == c.t_exit_s[i]
        assert ci.cpa.d_cpa_m[0] == c.cpa.d_cpa_m[i] and ci.inside[0] == c.inside[i]


@pytest.mark.parametrize("vol", [SPHERE, CYLINDER], ids=["sphere", "cylinder"])
def test_degenerate_velocities_never_give_nan(vol):
    # Zero, subnormal and tiny relative velocities, per axis and in total, inside and outside
    # (given directly as relative motion: ownship at rest).
    speeds = [0.0, 5e-324, 1e-310, 1e-160, 1e-100, 1e-30]
    rel_v = []
    for s_ in speeds:
        rel_v += [[s_, 0.0, 0.0], [0.0, 0.0, s_], [s_, s_, s_], [-s_, 0.0, -s_]]
    rel_v = np.array(rel_v)
    for rel_p in ([40.0, 0.0, 10.0], [400.0, 0.0, 0.0], [0.0, 0.0, 30.0], [0.0, 0.0, -500.0]):
        p = np.tile(rel_p, (len(rel_v), 1))
        c = detect_conflicts([0, 0, 0], [0, 0, 0], p, rel_v, vol, 60.0)
        for arr in (c.t_entry_s, c.t_exit_s, c.cpa.t_cpa_s, c.cpa.d_cpa_m, c.cpa.horizontal_cpa_m):
            assert not np.isnan(arr).any()
        inside = bool(vol.contains(rel_p))
        # Nothing moves measurably within 60 s: inside for the whole window, or never.
        np.testing.assert_array_equal(c.threat, inside)
        np.testing.assert_array_equal(c.inside, inside)
        if inside:
            np.testing.assert_array_equal(c.t_entry_s, 0.0)
            np.testing.assert_array_equal(c.t_exit_s, 60.0)
        assert (c.cpa.d_cpa_m <= np.linalg.norm(rel_p) * (1 + 1e-12)).all()
        # Exactly zero relative velocity: the CPA is now.
        assert c.cpa.t_cpa_s[0] == 0.0 and c.cpa.d_cpa_m[0] == pytest.approx(np.linalg.norm(rel_p))
        # Each element's answer does not depend on the others in the call.
        for i in range(len(rel_v)):
            ci = detect_conflicts([0, 0, 0], [0, 0, 0], p[i : i + 1], rel_v[i : i + 1], vol, 60.0)
            assert ci.cpa.t_cpa_s[0] == c.cpa.t_cpa_s[i] and ci.cpa.d_cpa_m[0] == c.cpa.d_cpa_m[i]
            assert ci.t_entry_s[0] == c.t_entry_s[i] and ci.t_exit_s[0] == c.t_exit_s[i]
        t_in, t_out = entry_exit_times(p, rel_v, vol, 60.0)
        np.testing.assert_array_equal(t_in, c.t_entry_s)
        np.testing.assert_array_equal(t_out, c.t_exit_s)


def test_results_do_not_alias_the_work_pool():
    # Work arrays are reused between calls; results must not be overwritten by a later call.
    rng = np.random.default_rng(3)
    pos = rng.uniform(-3000, 3000, (500, 3))
    vel = rng.uniform(-50, 50, (500, 3))
    for vol in (SPHERE, CYLINDER):
        first = detect_conflicts(OWN_POS, OWN_VEL, pos, vel, vol, 60.0)
        snap = {k: np.array(getattr(first, k), copy=True) for k in ("t_entry_s", "t_exit_s", "threat", "inside")}
        cpa_snap = {k: np.array(getattr(first.cpa, k), copy=True) for k in ("range_m", "t_cpa_s", "d_cpa_m", "miss_ned")}
        t_in, t_out = entry_exit_times(pos - OWN_POS, vel - OWN_VEL, vol, 60.0)
        t_in_snap = t_in.copy()
        for _ in range(3):
            detect_conflicts(OWN_POS, -OWN_VEL, pos[::-1], -vel, vol, 30.0, 25.0)
            entry_exit_times(pos[::-1], vel, vol, 10.0)
            closest_approach(OWN_POS, OWN_VEL, pos[:7], vel[:7])
        for k, v in snap.items():
            np.testing.assert_array_equal(getattr(first, k), v)
        for k, v in cpa_snap.items():
            np.testing.assert_array_equal(getattr(first.cpa, k), v)
        np.testing.assert_array_equal(t_in, t_in_snap)
        np.testing.assert_array_equal(t_in, first.t_entry_s)


def test_threads_get_their_own_work_pool():
    import threading

    rng = np.random.default_rng(4)
    cases = [(rng.uniform(-3000, 3000, (n, 3)), rng.uniform(-50, 50, (n, 3))) for n in (50, 2000, 300, 70_000)]
    expected = [detect_conflicts(OWN_POS, OWN_VEL, p, v, CYLINDER, 60.0).t_entry_s.copy() for p, v in cases]
    errors: list[str] = []

    def worker(k: int) -> None:
        for i in range(40):
            j = (i + k) % len(cases)
            got = detect_conflicts(OWN_POS, OWN_VEL, *cases[j], CYLINDER, 60.0).t_entry_s
            if not np.array_equal(got, expected[j]):
                errors.append(f"thread {k} case {j}")
                return

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors


def test_entry_exit_times_chunked_equals_unchunked():
    # Larger than one processing chunk (32768): the answer must not depend on where chunks split.
    from companion.core import detection

    rng = np.random.default_rng(5)
    n = 2 * detection._CHUNK + 123
    rel_p = rng.uniform(-2000, 2000, (n, 3))
    rel_v = rng.uniform(-40, 40, (n, 3))
    rel_v[::7, 2] = 0.0  # some exactly level pairs
    rel_v[::11] = 0.0  # and some with no relative motion
    t_max = rng.uniform(0, 60, n)
    infl = rng.uniform(0, 30, n)
    for vol in (SPHERE, CYLINDER, SafetyVolume(kind="sphere", radius_m=150.0, vertical_margin_m=30.0)):
        t_in, t_out = entry_exit_times(rel_p, rel_v, vol, t_max, infl)
        for lo, hi in ((0, 1000), (detection._CHUNK - 500, detection._CHUNK + 500), (n - 700, n)):
            a, b = entry_exit_times(rel_p[lo:hi], rel_v[lo:hi], vol, t_max[lo:hi], infl[lo:hi])
            np.testing.assert_array_equal(a, t_in[lo:hi])
            np.testing.assert_array_equal(b, t_out[lo:hi])


def test_entry_exit_times_empty_and_planner_broadcast_of_velocity():
    t_in, t_out = entry_exit_times(np.zeros((0, 3)), np.zeros((0, 3)), CYLINDER, 10.0)
    assert t_in.shape == (0,) and t_out.shape == (0,)
    t_in, t_out = entry_exit_times(np.zeros((4, 0, 3)), np.zeros((1, 0, 3)), SPHERE, np.ones((4, 1)))
    assert t_in.shape == (4, 0)


@pytest.mark.parametrize("volume", [SPHERE, CYLINDER, SafetyVolume(kind="sphere", radius_m=120.0, horizontal_margin_m=15.0, vertical_margin_m=4.0)])
def test_entry_exit_rows_is_bit_identical_to_entry_exit_times(volume):
    # the planner's component-major entry point must give exactly entry_exit_times's figures,
    # whatever the operands' layout (einsum's rounding depends on it: see entry_exit_rows)
    rng = np.random.default_rng(17)
    for m in (1, 2, 7, 1000, 40_000):
        r = rng.uniform(-3000.0, 3000.0, (m, 3))
        v = rng.uniform(-60.0, 60.0, (m, 3))
        v[: m // 3] = 0.0  # no relative motion
        v[m // 3 : m // 2, 2] = 0.0  # level relative motion
        t_max = rng.uniform(0.0, 80.0, m)
        u = rng.uniform(0.0, 30.0, m)
        want = entry_exit_times(r, v, volume, t_max, u)
        for rows_r, rows_v in (
            (np.ascontiguousarray(r.T), np.ascontiguousarray(v.T)),  # C-contiguous (3, m)
            (r.T, v.T),  # transposed views
            (np.asfortranarray(r.T)[:, ::1], np.asfortranarray(v.T)),
        ):
            got = entry_exit_rows(rows_r, rows_v, volume, t_max, u)
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        got = entry_exit_rows(np.ascontiguousarray(r.T), np.ascontiguousarray(v.T), volume, 30.0, 5.0)
        want = entry_exit_times(r, v, volume, 30.0, 5.0)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    with pytest.raises(ValueError, match="rel_vel: non-finite"):
        entry_exit_rows(np.zeros((3, 2)), np.array([[0.0, np.nan], [0.0, 0.0], [0.0, 0.0]]), SPHERE, 10.0, 0.0)
