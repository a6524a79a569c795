"""The measured uncertainty of a filtered ADS-B track (``tracking.adsb_noise_prior_reports``,
``TrackSet.sigma_report_m``): the report noise estimated from the filter's own innovations, with
``position_sigma_m`` as a prior worth that many reports, times what the filter leaves of it, plus
the lag a biased reported velocity leaves, and never below ``tracking.adsb_sigma_floor_m``. The planner's manoeuvre trigger judges a moving ADS-B
track by it; plans keep ``sigma_m`` (``position_sigma_m`` plus the coasting growth).

What matters: the figure falls for exact reports (so a track that is where it says it is starts
no manoeuvre on an uncertainty it does not have), and it covers the error the track actually
has when the reports are noisier than configured or the reported velocity is biased (so the
trigger never judges on less uncertainty than there is)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.config import ConfigError, TrackingConfig, config_from_dict
from companion.core.model import TrafficReport
from companion.core.tracking import Tracker

CFG = TrackingConfig()
SIGMA0 = CFG.position_sigma_m


def adsb(t: float, n: float, e: float, alt: float, vn: float, ve: float, vu: float = 0.0) -> TrafficReport:
    return TrafficReport(t_s=t, source="adsb", track_id=0xC0FFEE, north_m=n, east_m=e, alt_m=alt,
                         v_north_mps=vn, v_east_mps=ve, v_up_mps=vu)


def _fly(cfg: TrackingConfig, n_reports: int, *, noise_m: float = 0.0, alt_noise_m: float = 0.0,
         velocity_bias_mps: float = 0.0, seed: int = 11) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A straight 40 m/s intruder reported once a second. Returns, per report, the track's
    ``sigma_report_m`` and ``sigma_m`` at the report, and its horizontal position error (m)."""
    rng = np.random.default_rng(seed)
    tr = Tracker(cfg)
    meas, plan, err = [], [], []
    for k in range(n_reports):
        t = float(k)
        truth = np.array([3000.0 - 40.0 * t, 200.0, 120.0])
        z = truth + np.array([noise_m * rng.standard_normal(), noise_m * rng.standard_normal(),
                              alt_noise_m * rng.standard_normal()])
        assert tr.update(adsb(t, z[0], z[1], z[2], -40.0 + velocity_bias_mps, 0.0), now=t)
        ts = tr.predict(t)
        meas.append(float(ts.sigma_report_m[0]))
        plan.append(float(ts.sigma_m[0]))
        err.append(np.abs(ts.pos_ned[0, :2] - truth[:2]))
    return np.array(meas), np.array(plan), np.array(err)


def _exact_reference(k: int, cfg: TrackingConfig) -> float:
    """The measured sigma after ``k`` exact reports, from the definition: no innovation, so the
    noise estimate is the prior's weight alone, ``sigma0 sqrt(n0 / (n0 + k - 1))``, times the
    square root of the filter's error variance ``rho`` (gain 1/j for the j-th report while that is
    above ``adsb_position_gain``)."""
    rho = 1.0
    for j in range(2, k + 1):
        g = max(cfg.adsb_position_gain, 1.0 / j)
        rho = (1.0 - g) ** 2 * rho + g * g
    n0 = cfg.adsb_noise_prior_reports
    assert n0 is not None
    return cfg.position_sigma_m * math.sqrt(n0 / (n0 + k - 1)) * math.sqrt(rho)


def test_the_default_measures() -> None:
    assert CFG.adsb_noise_prior_reports == 10.0
    assert CFG.adsb_sigma_floor_m == 4.0


NO_FLOOR = TrackingConfig(adsb_sigma_floor_m=0.0)


def test_exact_reports_bring_the_trigger_uncertainty_down_by_the_reference_values() -> None:
    meas, plan, err = _fly(NO_FLOOR, 60)
    assert meas[0] == pytest.approx(SIGMA0)  # the first report: nothing measured yet
    for k in (2, 5, 6, 10, 20, 60):
        assert meas[k - 1] == pytest.approx(_exact_reference(k, NO_FLOOR), rel=1e-9), k
    # 7.07 m at the second report (the mean of two), 3.8 m at the fifth, under 1.5 m by the 60th
    assert meas[1] == pytest.approx(SIGMA0 * math.sqrt(10 / 11) * math.sqrt(0.5), rel=1e-9)
    assert meas[59] < 1.5
    assert err.max() < 1e-6
    # plans keep the configured uncertainty
    np.testing.assert_allclose(plan, SIGMA0)


def test_the_floor_holds_what_the_innovations_cannot_see() -> None:
    """With the default floor (4 m) exact reports come down to the floor and stay there: an error
    the reports share (the intruder's own GNSS error) leaves no trace in the innovations."""
    meas, _, _ = _fly(CFG, 60)
    bare, _, _ = _fly(NO_FLOOR, 60)
    np.testing.assert_allclose(meas, np.maximum(bare, CFG.adsb_sigma_floor_m))
    assert meas[4] == pytest.approx(CFG.adsb_sigma_floor_m)  # 3.8 m measured at the fifth report
    assert meas[1] > CFG.adsb_sigma_floor_m  # 7.07 m at the second: above it, measured


@pytest.mark.parametrize("noise_m", [5.0, 10.0, 20.0])
def test_noisy_reports_are_covered_however_noisy(noise_m: float) -> None:
    """White noise of 5, 10 (the configured sigma) and 20 m per horizontal axis: twice the
    measured sigma covers the error per axis (what a 1-sigma per axis means) of at least 95 % of
    the reports after the first ten (98.8-99.7 % at 20 m over five seeds), also at twice the
    configured noise, where what the filter would leave of the configured 10 m would not."""
    meas, _, err = _fly(CFG, 600, noise_m=noise_m, alt_noise_m=noise_m / 2.0)
    cover = float(np.mean(err[10:] <= 2.0 * meas[10:, None]))
    assert cover >= 0.95, cover
    if noise_m > SIGMA0:
        steady_share = math.sqrt(CFG.adsb_position_gain / (2.0 - CFG.adsb_position_gain))
        assert float(np.median(meas[50:])) > 2.0 * steady_share * SIGMA0  # it measured more than assumed
        assert float(np.mean(err[10:] <= 2.0 * SIGMA0 * steady_share)) < 0.9


def test_a_biased_reported_velocity_is_covered_by_the_lag_term() -> None:
    """Exact positions, a velocity 2 m/s off: the filter lags (up to (1 - g) / g b dt, 8 m) and its
    innovations show it; the measured sigma covers that lag."""
    meas, _, err = _fly(CFG, 120, velocity_bias_mps=2.0)
    assert err[20:].max() > 5.0  # the lag is there
    assert bool((err[5:] <= 2.0 * meas[5:, None]).all())


@pytest.mark.parametrize("cfg", [TrackingConfig(adsb_noise_prior_reports=None), TrackingConfig(adsb_position_gain=1.0)],
                         ids=["null", "no filter"])
def test_off_the_trigger_takes_the_configured_sigma(cfg: TrackingConfig) -> None:
    meas, plan, _ = _fly(cfg, 30)
    np.testing.assert_allclose(meas, cfg.position_sigma_m)
    np.testing.assert_allclose(plan, cfg.position_sigma_m)


def test_a_heavier_prior_falls_more_slowly() -> None:
    light, _, _ = _fly(TrackingConfig(adsb_noise_prior_reports=2.0, adsb_sigma_floor_m=0.0), 30)
    heavy, _, _ = _fly(TrackingConfig(adsb_noise_prior_reports=100.0, adsb_sigma_floor_m=0.0), 30)
    assert light[29] < heavy[29] < SIGMA0


def test_a_report_without_velocity_restarts_the_filter_and_its_measure() -> None:
    """A position the filter did not make (a report without velocity: the track's alpha-beta
    update) restarts the filter from it, and the measured uncertainty is the report noise itself
    (no averaging to credit) until the filter averages again."""
    tr = Tracker(CFG)
    for k in range(20):
        t = float(k)
        tr.update(adsb(t, 3000.0 - 40.0 * t, 200.0, 120.0, -40.0, 0.0), now=t)
    assert tr.predict(19.0).sigma_report_m[0] == pytest.approx(CFG.adsb_sigma_floor_m)
    bare = TrafficReport(t_s=20.0, source="adsb", track_id=0xC0FFEE, north_m=2200.0, east_m=200.0, alt_m=120.0,
                         velocity_valid=False)
    assert tr.update(bare, now=20.0)
    # the noise measured so far: no innovation in 19, so the prior's weight, 10 m sqrt(10 / 29)
    raw = float(tr.predict(20.0).sigma_report_m[0])
    assert raw == pytest.approx(SIGMA0 * math.sqrt(10.0 / 29.0), rel=1e-9)
    assert tr.update(adsb(21.0, 2160.0, 200.0, 120.0, -40.0, 0.0), now=21.0)
    # the mean of two (one more exact innovation in the noise estimate)
    assert float(tr.predict(21.0).sigma_report_m[0]) == pytest.approx(SIGMA0 * math.sqrt(10.0 / 30.0 * 0.5), rel=1e-9)


def test_radar_tracks_keep_the_configured_sigma() -> None:
    tr = Tracker(CFG)
    for k in range(20):
        t = float(k)
        tr.update(TrafficReport(t_s=t, source="radar", track_id=4, north_m=1000.0 - 20.0 * t, east_m=0.0,
                                alt_m=100.0, velocity_valid=False), now=t)
    assert tr.predict(19.0).sigma_report_m[0] == pytest.approx(SIGMA0)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("inf"), float("nan")])
def test_a_bad_prior_is_refused_by_name(bad: float) -> None:
    with pytest.raises(ConfigError, match="adsb_noise_prior_reports"):
        config_from_dict({"tracking": {"adsb_noise_prior_reports": bad}})


@pytest.mark.parametrize("bad", [-1.0, float("inf"), float("nan")])
def test_a_bad_floor_is_refused_by_name(bad: float) -> None:
    with pytest.raises(ConfigError, match="adsb_sigma_floor_m"):
        config_from_dict({"tracking": {"adsb_sigma_floor_m": bad}})
