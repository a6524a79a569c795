"""The ADS-B position filter (``tracking.adsb_position_gain``): a track's position is its reports
brought forward with the reported velocity and averaged, so report noise is cut to
sqrt(g / (2 - g)) of itself; manoeuvres (reported in the velocity) are followed without lag, and
a reported velocity that disagrees with the positions cannot drag the track further than the
bias gate allows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.config import ConfigError, TrackingConfig, config_from_dict
from companion.core.model import TrafficReport
from companion.core.tracking import ADSB_BIAS_GATE_SIGMA, Tracker

CFG = TrackingConfig()


def test_the_default_filters() -> None:
    assert CFG.adsb_position_gain == 0.2


def adsb(t: float, n: float, e: float, alt: float, vn: float, ve: float, vu: float = 0.0,
         icao: int = 0xA1B2C3) -> TrafficReport:
    return TrafficReport(t_s=t, source="adsb", track_id=icao, north_m=n, east_m=e, alt_m=alt,
                         v_north_mps=vn, v_east_mps=ve, v_up_mps=vu)


def _fly_straight(cfg: TrackingConfig, noise_m: float, n_reports: int, seed: int = 3) -> np.ndarray:
    """Position errors (n_reports, 3) of the track at each report of a straight intruder whose
    positions carry white noise of ``noise_m`` per axis (velocity reported exactly)."""
    rng = np.random.default_rng(seed)
    tr = Tracker(cfg)
    errs = []
    for k in range(n_reports):
        t = float(k)
        truth = np.array([2000.0 - 30.0 * t, 500.0 + 10.0 * t, -(150.0 + 1.0 * t)])
        z = truth + noise_m * rng.standard_normal(3)
        assert tr.update(adsb(t, z[0], z[1], -z[2], -30.0, 10.0, 1.0), now=t)
        errs.append(tr.predict(t).pos_ned[0] - truth)
    return np.array(errs)


def test_report_noise_is_cut_to_the_steady_filters_share() -> None:
    g = CFG.adsb_position_gain
    expected = math.sqrt(g / (2.0 - g))  # 0.333 at 0.2
    filtered = _fly_straight(CFG, 10.0, 600)[20:]
    raw = _fly_straight(TrackingConfig(adsb_position_gain=1.0), 10.0, 600)[20:]
    rms_f = float(np.sqrt(np.mean(filtered**2)))
    rms_r = float(np.sqrt(np.mean(raw**2)))
    assert rms_r == pytest.approx(10.0, rel=0.1)  # gain 1: each report as it stands
    assert rms_f == pytest.approx(10.0 * expected, rel=0.15)
    assert rms_f < 0.4 * rms_r


def test_gain_one_keeps_each_reports_position_exactly() -> None:
    tr = Tracker(TrackingConfig(adsb_position_gain=1.0))
    tr.update(adsb(0.0, 1000.0, 0.0, 100.0, -40.0, 0.0), now=0.0)
    tr.update(adsb(1.0, 965.0, 3.0, 104.0, -40.0, 0.0), now=1.0)  # 5 m off the prediction
    np.testing.assert_allclose(tr.predict(1.0).pos_ned[0], [965.0, 3.0, -104.0])


def test_the_first_reports_are_averaged_brought_to_now() -> None:
    """Expanding memory: the k-th report gets weight 1/k, so the first reports of a constant-velocity
    track give the mean of their positions each carried forward to the latest report time."""
    zs = [(1000.0, 0.0, 100.0), (962.0, 4.0, 98.0), (917.0, -2.0, 103.0)]
    tr = Tracker(CFG)
    for k, (n, e, alt) in enumerate(zs):
        tr.update(adsb(float(k), n, e, alt, -40.0, 0.0), now=float(k))
    carried = [(n - 40.0 * (2 - k), e, -alt) for k, (n, e, alt) in enumerate(zs)]
    np.testing.assert_allclose(tr.predict(2.0).pos_ned[0], np.mean(carried, axis=0), atol=1e-9)


def test_a_turning_intruder_is_followed_without_lag() -> None:
    """A 4 deg/s turn at 40 m/s, reported exactly: the mean of the two velocities carries the
    track along the arc, so the filtered track stays on the truth (no lag behind the turn)."""
    rate, speed, r = math.radians(4.0), 40.0, 40.0 / math.radians(4.0)
    tr = Tracker(CFG)
    worst = 0.0
    for k in range(60):
        t = float(k)
        chi = rate * t  # course from north, clockwise
        n, e = r * math.sin(chi), r * (1.0 - math.cos(chi))
        assert tr.update(adsb(t, n, e, 120.0, speed * math.cos(chi), speed * math.sin(chi)), now=t)
        worst = max(worst, float(np.linalg.norm(tr.predict(t).pos_ned[0, :2] - [n, e])))
    assert worst < 0.1  # metres, over 240 degrees of turn


def _worst_lag_m(bias_mps: float, reports: int = 120) -> tuple[float, float]:
    """(worst, last) along-track error (m) of a 35 m/s aircraft whose reported velocity is off by
    ``bias_mps`` (its positions exact)."""
    tr = Tracker(CFG)
    worst = err = 0.0
    for k in range(reports):
        t = float(k)
        truth_n = 2000.0 - 35.0 * t
        assert tr.update(adsb(t, truth_n, 0.0, 100.0, -35.0 + bias_mps, 0.0), now=t)
        err = abs(float(tr.predict(t).pos_ned[0, 0]) - truth_n)
        worst = max(worst, err)
    assert tr.counters["rejected_jump"] == 0
    return worst, err


def test_a_small_velocity_error_lags_as_the_filter_predicts() -> None:
    g = CFG.adsb_position_gain
    _, last = _worst_lag_m(1.0)
    assert last == pytest.approx((1.0 - g) / g * 1.0, abs=1e-6)  # 4 m at 0.2


@pytest.mark.parametrize("bias_mps", [3.0, 5.0, 7.0, 10.0, 20.0, 40.0])
def test_a_wrong_reported_velocity_cannot_drag_the_track_beyond_two_sigma(bias_mps: float) -> None:
    """Unchecked, the steady lag would be (1 - g) / g * b (40 m at 10 m/s); the filter restarts at
    the report once its mean innovation passes the bias gate."""
    worst, _ = _worst_lag_m(bias_mps)
    assert ADSB_BIAS_GATE_SIGMA * CFG.position_sigma_m < 2.0 * CFG.position_sigma_m
    assert worst <= 2.0 * CFG.position_sigma_m + 1e-6


@pytest.mark.parametrize("value", [0.0, -0.2, 1.5, float("nan")])
def test_a_bad_gain_is_named(value: float) -> None:
    with pytest.raises(ConfigError, match="tracking.adsb_position_gain"):
        config_from_dict({"tracking": {"adsb_position_gain": value}})


def _fly_degraded(index: int, cfg):  # noqa: ANN001, ANN202
    from companion.sim.eval.encounters import encounter_scenario, sample_encounter
    from companion.sim.fastsim import run_scenario

    return run_scenario(encounter_scenario(sample_encounter(index, 1, "degraded")), cfg, strategy="optimal",
                        record_truth=False)


@pytest.mark.slow
def test_closed_loop_a_noisy_pass_well_clear_is_no_longer_a_manoeuvre() -> None:
    """Degraded encounter 62 (15 m report noise, 1-2 s latency, 20 % dropouts) passes 245 m
    away unequipped. On raw report positions `optimal` manoeuvred for it; on the filtered track
    the predicted pass stays outside the alert volume."""
    from companion.config import CompanionConfig

    raw = _fly_degraded(62, CompanionConfig(tracking=TrackingConfig(adsb_position_gain=1.0)))
    filtered = _fly_degraded(62, CompanionConfig())
    assert raw.summary["avoidances"] >= 1
    assert filtered.summary["avoidances"] == 0 and filtered.summary["mission_uploads"] == 0
    assert filtered.summary["min_distance_m"] > 240.0


@pytest.mark.slow
def test_closed_loop_a_noisy_collision_course_is_still_avoided() -> None:
    """Degraded encounter 109 loses separation unequipped; on the filtered track it is avoided
    with one avoidance and one restore, clear of RS plus the path-following margin."""
    from companion.config import CompanionConfig

    from companion.sim.eval.encounters import encounter_scenario, sample_encounter
    from companion.sim.fastsim import run_scenario

    cfg = CompanionConfig()
    sc = encounter_scenario(sample_encounter(109, 1, "degraded"))
    assert run_scenario(sc, cfg, strategy="none", record_truth=False).summary["min_distance_m"] < cfg.safety.radius_m
    res = _fly_degraded(109, cfg)
    assert res.summary["avoidances"] == 1 and res.summary["mission_uploads"] == 2
    assert res.summary["min_distance_m"] >= cfg.safety.radius_m + cfg.planner.margin_m


def test_a_shadow_track_is_filtered_like_a_primary() -> None:
    """Reports of one address in two places: the far ones feed a shadow track (the general fold
    path), a primary of their own elsewhere (the inlined fast path). Both filter them alike."""
    from companion.core.tracking import TWIN_BIT

    rng = np.random.default_rng(5)
    both, alone = Tracker(CFG), Tracker(CFG)
    for k in range(40):
        t = float(k)
        za = rng.normal(0.0, 8.0, 3)
        zb = rng.normal(0.0, 8.0, 3)
        a = adsb(t, 1000.0 - 40.0 * t + za[0], za[1], 100.0 + za[2], -40.0, 0.0)
        b = adsb(t + 0.5, 6000.0 - 40.0 * (t + 0.5) + zb[0], 3000.0 + zb[1], 100.0 + zb[2], -40.0, 0.0)
        assert both.update(a, now=t)
        both.update(b, now=t + 0.5)  # rejected as a jump by the primary: folded into its shadow
        assert alone.update(b, now=t + 0.5)
    ts, ref = both.predict(39.5), alone.predict(39.5)
    shadow = ts.index_of(0xA1B2C3 | TWIN_BIT, is_radar=False)
    assert shadow is not None
    np.testing.assert_allclose(ts.pos_ned[shadow], ref.pos_ned[0], atol=1e-9)
    # and both measure its uncertainty alike (tracking.adsb_noise_prior_reports)
    assert ts.sigma_report_m[shadow] == pytest.approx(float(ref.sigma_report_m[0]), abs=1e-9)
    assert ts.sigma_report_m[shadow] < CFG.position_sigma_m
    assert both.counters["reinitialised"] == 0
