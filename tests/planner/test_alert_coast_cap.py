"""A missed report alone does not start a manoeuvre (``planner.alert_coast_cap_s``, 1 s): for a
moving ADS-B track judged by the main volume, the alert volume counts the uncertainty grown since
the track's last report (``TrackSet.sigma_report_m`` + ``tracking.coast_sigma_growth_mps`` x age)
for at most the cap. A stale track (``tracking.stale_after_s``), a radar track, an obstacle and
crewed traffic under the crewed volume keep all of it; candidates, keeping and re-planning keep
all of it for every track."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import north_route, own, plan_min_sep, tracks

from companion.config import CompanionConfig, ConfigError, config_from_dict
from companion.planner import make_planner

CFG = CompanionConfig()
RS = CFG.safety.radius_m
MARGIN = CFG.planner.margin_m
SF = CFG.planner.sigma_factor
GROWTH = CFG.tracking.coast_sigma_growth_mps
SIGMA_REPORT = CFG.tracking.position_sigma_m  # 10 m: RS + 2 sigma = 170 m


CAP = CFG.planner.alert_coast_cap_s


def with_cap(cap_s: float | None, base: CompanionConfig = CFG) -> CompanionConfig:
    return dataclasses.replace(base, planner=dataclasses.replace(base.planner, alert_coast_cap_s=cap_s))


def coasting(age_s: float, *, miss_m: float = 185.0, radar: bool = False, stale: bool = False, vel=(-40.0, 0.0, 0.0)):  # noqa: ANN001, ANN201
    """One track passing ``miss_m`` to the right of our route, entering the alert volume within
    35 s: head-on at 60 m/s closing (or still, ``vel=None``); ``age_s`` since its last report."""
    trk = tracks([[1500.0, miss_m, 100.0]], None if vel is None else [list(vel)], radar=radar)
    return dataclasses.replace(
        trk, sigma_m=np.array([SIGMA_REPORT + GROWTH * age_s]), sigma_report_m=np.array([SIGMA_REPORT]),
        age_s=np.array([age_s]), stale=np.array([stale]))


def decide(cfg: CompanionConfig, trk):  # noqa: ANN001, ANN201
    return make_planner(cfg).decide(now=0.0, own=own(), tracks=trk, route=north_route())


def test_the_default_cap_is_the_adsb_report_interval() -> None:
    assert CAP == 1.0


def test_a_missed_report_alone_does_not_start_a_manoeuvre() -> None:
    # 185 m to the side: outside RS + 2 x 15 m (the last report's 10 m plus one report interval of
    # growth), inside RS + 2 x 20 m (two seconds of coasting at 5 m/s)
    trk = coasting(2.0)
    d = decide(CFG, trk)
    assert d.action == "none" and d.plan is None
    assert [t.track_id for t in d.threats] == [1]  # still reported: a traffic advisory
    # counting all the growth manoeuvres for it
    assert decide(with_cap(None), trk).action == "avoid"
    # and within the report interval the cap changes nothing
    for age in (0.0, 0.5, 1.0):
        a, b = decide(CFG, coasting(age)), decide(with_cap(None), coasting(age))
        assert a.action == b.action == "none"
    assert decide(CFG, coasting(0.5, miss_m=172.0)).action == decide(with_cap(None), coasting(0.5, miss_m=172.0)).action == "avoid"


def test_a_cap_of_zero_is_the_last_reports_uncertainty() -> None:
    trk = coasting(0.5, miss_m=172.0)  # outside RS + 2 x 10, inside RS + 2 x 12.5
    assert decide(with_cap(0.0), trk).action == "none"
    assert decide(with_cap(0.0), coasting(0.5, miss_m=168.0)).action == "avoid"


def test_a_conflict_inside_the_capped_volume_still_starts_one_at_once() -> None:
    trk = coasting(2.0, miss_m=175.0)  # inside RS + 2 x 15 m
    d = decide(CFG, trk)
    assert d.action == "avoid" and d.plan.feasible
    # the plan is built with the uncertainty the track has now: RS + margin + 2 x 20 m
    assert plan_min_sep(d.plan, trk) >= RS + MARGIN + SF * float(trk.sigma_m[0]) - 1e-6


def test_a_stale_track_triggers_on_its_grown_uncertainty() -> None:
    trk = coasting(CFG.tracking.stale_after_s + 0.5, stale=True)
    assert decide(CFG, trk).action == "avoid"


@pytest.mark.parametrize("kind", ["radar", "obstacle", "crewed"])
def test_tracks_that_do_not_wait_keep_their_grown_uncertainty(kind: str) -> None:
    cfg = CFG
    if kind == "radar":
        trk = coasting(2.0, radar=True)
    elif kind == "obstacle":
        trk = dataclasses.replace(coasting(2.0, vel=None), pos_ned=np.array([[1000.0, 175.0, -100.0]]))
    else:
        cfg = config_from_dict({"safety": {"crewed_volume": {"enabled": True}}})
        # a light aircraft 175 m to the side of the main volume... and far inside its own
        # 609.6 m cylinder: it triggers either way; what matters is the same decision with
        # and without the cap
        trk = dataclasses.replace(coasting(2.0), emitter_type=np.array([1], np.int16))
    a, b = decide(cfg, trk), decide(with_cap(None, cfg), trk)
    assert a.action == b.action == "avoid"
    assert a.plan == b.plan


def test_an_active_plan_is_kept_and_re_planned_on_the_grown_uncertainty() -> None:
    # a plan made at a fresh report, then two seconds without one: the cap changes the trigger
    # only, so the planner's later decisions are the same either way
    first = coasting(0.0, miss_m=160.0)
    later = coasting(2.0, miss_m=160.0)
    out = []
    for cap in (CAP, None):
        p = make_planner(with_cap(cap))
        d0 = p.decide(now=0.0, own=own(), tracks=first, route=north_route())
        d1 = p.decide(now=2.0, own=own(north=40.0, t_s=2.0), tracks=dataclasses.replace(later, t_s=2.0), route=north_route())
        out.append((d0.action, d0.plan, d1.action, d1.plan))
    assert out[0] == out[1] and out[0][0] == "avoid"


@pytest.mark.parametrize("value", [-1.0, float("inf"), float("nan"), "one"])
def test_a_bad_cap_is_named(value) -> None:  # noqa: ANN001
    with pytest.raises(ConfigError, match="planner.alert_coast_cap_s"):
        config_from_dict({"planner": {"alert_coast_cap_s": value}})


def test_a_null_cap_counts_all_the_growth() -> None:
    assert config_from_dict({"planner": {"alert_coast_cap_s": None}}).planner.alert_coast_cap_s is None


def _fly_degraded(index: int, cfg: CompanionConfig, strategy: str = "optimal") -> dict:
    from companion.sim.eval.encounters import encounter_scenario, sample_encounter
    from companion.sim.eval.runner import fly

    return fly(encounter_scenario(sample_encounter(index, 1, "degraded")), cfg, strategy)


@pytest.mark.slow
def test_closed_loop_degraded_surveillance_a_dropout_costs_no_manoeuvre_and_a_conflict_is_still_avoided() -> None:
    # degraded encounter 45 (15 m noise, 1-2 s latency, 20 % dropouts; seed 1): unequipped the
    # intruder passes 156 m away. Counting all the growth over dropped reports and the
    # configured 10 m report sigma, optimal manoeuvred for it; with the cap it flies on (the
    # measured sigma, tracking.adsb_noise_prior_reports, alone would spare it too)
    un = _fly_degraded(45, CFG, "none")
    assert not un["los"] and un["min_distance_m"] > RS
    configured = dataclasses.replace(CFG, tracking=dataclasses.replace(CFG.tracking, adsb_noise_prior_reports=None))
    assert _fly_degraded(45, with_cap(None, configured))["manoeuvres"] >= 1
    assert _fly_degraded(45, with_cap(1.0, configured))["manoeuvres"] == 0
    capped = _fly_degraded(45, CFG)
    assert capped["manoeuvres"] == 0 and capped["uploads"] == 0 and capped["completed"]
    # degraded encounter 118: a conflict (59 m unequipped) is still avoided with the plan's margin
    assert _fly_degraded(118, CFG, "none")["min_distance_m"] < RS
    s = _fly_degraded(118, CFG)
    assert s["manoeuvres"] >= 1 and s["completed"] and s["min_distance_m"] >= RS + MARGIN
