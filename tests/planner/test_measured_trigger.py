"""The manoeuvre trigger on the uncertainty a track has (``tracking.adsb_noise_prior_reports``):
for a moving ADS-B track judged by the main volume, *whether* to manoeuvre is decided on the
uncertainty at its last report as the tracker measured it (``TrackSet.sigma_report_m``), and
*when* on the configured ``tracking.position_sigma_m`` as before. A pass outside RS plus the
measured band is a traffic advisory; a conflict is acted on exactly when it was (a smaller volume
is entered later, and the manoeuvre time was set on the configured one). Plans keep ``sigma_m``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import north_route, own, plan_min_sep, tracks

from companion.config import CompanionConfig, config_from_dict
from companion.planner import make_planner

CFG = CompanionConfig()
RS = CFG.safety.radius_m
MARGIN = CFG.planner.margin_m
SF = CFG.planner.sigma_factor
SIGMA = CFG.tracking.position_sigma_m  # 10 m: the alert volume RS + 2 x 10 = 170 m


def head_on(north_m: float, miss_m: float, sigma_report_m: float):  # noqa: ANN201
    """One ADS-B track ``north_m`` ahead and ``miss_m`` to the right of the route, 40 m/s
    towards us (60 m/s closing), just reported (age 0), measured at ``sigma_report_m``."""
    trk = tracks([[north_m, miss_m, 100.0]], [[-40.0, 0.0, 0.0]])
    return dataclasses.replace(trk, sigma_m=np.array([SIGMA]), sigma_report_m=np.array([sigma_report_m]),
                               age_s=np.array([0.0]))


def decide(trk, cfg: CompanionConfig = CFG):  # noqa: ANN001, ANN201
    return make_planner(cfg).decide(now=0.0, own=own(), tracks=trk, route=north_route())


def test_a_pass_outside_the_measured_band_is_an_advisory() -> None:
    # 162 m to the side: inside RS + 2 x 10 (the configured sigma), outside RS + 2 x 4 (the
    # tracker's floor, tracking.adsb_sigma_floor_m)
    d = decide(head_on(1200.0, 162.0, 4.0))
    assert d.action == "none" and d.plan is None
    assert [t.track_id for t in d.threats] == [1]  # still reported: a traffic advisory
    assert decide(head_on(1200.0, 162.0, SIGMA)).action == "avoid"
    # inside the measured band it is a manoeuvre again
    assert decide(head_on(1200.0, 154.0, 4.0)).action == "avoid"


def test_a_conflict_is_acted_on_when_the_configured_volume_says() -> None:
    # 100 m to the side, a conflict either way. The configured volume (170 m) is entered when
    # the along-track gap is sqrt(170^2 - 100^2) = 137.5 m, the measured one (RS + 2 x 4 = 158 m)
    # at 122.3 m: from 1,630 m ahead that is 24.9 s against 25.1 s, around the 25 s manoeuvre time
    assert CFG.planner.manoeuvre_within_s == 25.0
    for north in (1600.0, 1630.0):
        a, b = decide(head_on(north, 100.0, 4.0)), decide(head_on(north, 100.0, SIGMA))
        assert a.action == b.action == "avoid"
        assert a.plan == b.plan  # plans are built on sigma_m, not on the measured band
        assert plan_min_sep(a.plan, head_on(north, 100.0, 4.0)) >= RS + MARGIN + SF * SIGMA - 1e-6
    # and not before: 26 s out is an advisory whatever the measured band
    for sig in (4.0, SIGMA):
        assert decide(head_on(1700.0, 100.0, sig)).action == "none"


def test_a_measured_uncertainty_above_the_configured_one_counts() -> None:
    # noisier reports than configured: the measured 14 m widens whether (RS + 2 x 14 = 178 m) but
    # never beyond the plans' own sigma_m, so with sigma_m 10 m a 175 m pass stays an advisory
    trk = head_on(1200.0, 175.0, 14.0)
    assert decide(trk).action == "none"
    wide = dataclasses.replace(trk, sigma_m=np.array([14.0]))
    assert decide(wide).action == "avoid"


def test_radar_tracks_decide_on_their_sigma() -> None:
    trk = dataclasses.replace(head_on(1200.0, 162.0, 4.0), is_radar=np.array([True]))
    assert decide(trk).action == "avoid"


def _fly(index: int, cfg: CompanionConfig, strategy: str = "optimal"):  # noqa: ANN202
    from companion.sim.eval.encounters import encounter_scenario, sample_encounter
    from companion.sim.fastsim import run_scenario

    return run_scenario(encounter_scenario(sample_encounter(index, 1, "straight")), cfg, strategy, record_truth=False)


CONFIGURED = config_from_dict({"tracking": {"adsb_noise_prior_reports": None}})


@pytest.mark.slow
def test_closed_loop_a_clear_pass_is_flown_on_and_a_conflict_is_avoided_as_before() -> None:
    """Straight encounters (seed 1, exact ADS-B reports, a light aircraft). 56: unequipped the
    intruder passes 166.6 m away, inside RS + 2 x 10 m, far outside what the filter measured;
    the configured sigma manoeuvred for it, the measured one flies on. 5 and 19: conflicts
    (108 and 98 m unequipped), avoided at the same cycle and with the same plans either way."""
    un = _fly(56, CFG, "none").summary
    assert RS < un["min_distance_m"] < RS + SF * SIGMA
    assert _fly(56, CONFIGURED).summary["mission_uploads"] >= 1
    s = _fly(56, CFG).summary
    assert s["mission_uploads"] == 0 and s["completed"] and s["min_distance_m"] == pytest.approx(un["min_distance_m"])
    for index in (5, 19):
        assert _fly(index, CFG, "none").summary["min_distance_m"] < RS
        a, b = _fly(index, CFG), _fly(index, CONFIGURED)
        assert [(t, d.action, d.plan) for t, d in a.decisions] == [(t, d.action, d.plan) for t, d in b.decisions]
        assert a.summary["min_distance_m"] >= RS + MARGIN
