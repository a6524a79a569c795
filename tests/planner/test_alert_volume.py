"""The manoeuvre trigger (``planner.alert_margin_m``): ``optimal`` manoeuvres only when the route
as flown enters the volume inflated by the tracks' uncertainty plus the alert margin. A pass
between that and the planning margin (``planner.margin_m``) is reported as a threat, with no
manoeuvre; once triggered, the plan still clears RS + margin_m."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import north_route, own, tracks

from companion.config import CompanionConfig, ConfigError, config_from_dict
from companion.core.detection import SafetyVolume
from companion.planner import make_planner
from companion.planner.clearance import check
from companion.planner.common import path_vertices, segments_for
from companion.planner.trajectory import VehicleLimits

CFG = CompanionConfig()
RS = CFG.safety.radius_m
MARGIN = CFG.planner.margin_m
LIM = VehicleLimits.from_config(CFG.vehicle)


def with_alert_margin(m: float) -> CompanionConfig:
    return dataclasses.replace(CFG, planner=dataclasses.replace(CFG.planner, alert_margin_m=m))


def decide(cfg: CompanionConfig, trk):  # noqa: ANN001, ANN201
    return make_planner(cfg).decide(now=0.0, own=own(), tracks=trk, route=north_route())


def plan_min_sep(plan, trk) -> float:  # noqa: ANN001
    segs = segments_for(own(), [path_vertices(plan.waypoints, north_route(), plan.rejoin_index, 20.0)], LIM,
                        CFG.safety.lookahead_s)
    clr = check(segs, trk.pos_ned, trk.vel_ned, SafetyVolume.from_config(CFG.safety), np.zeros(len(trk)))
    return float(clr.min_sep_m[0])


def test_the_default_trigger_has_no_path_following_allowance() -> None:
    assert CFG.planner.alert_margin_m == 0.0 < MARGIN


def test_a_pass_outside_the_alert_volume_is_an_advisory_without_a_manoeuvre() -> None:
    # an obstacle 165 m to the side of the route: outside RS (150), inside RS + margin (180)
    trk = tracks([[1000, 165, 100]])
    d = decide(CFG, trk)
    assert d.action == "none" and d.plan is None
    assert [t.track_id for t in d.threats] == [1]  # still reported: a traffic advisory
    # the old trigger (allowance = the planning margin) manoeuvres for it
    d_old = decide(with_alert_margin(MARGIN), trk)
    assert d_old.action == "avoid" and d_old.plan is not None


def test_uncertainty_still_triggers_a_manoeuvre() -> None:
    # the same pass with a 10 m track sigma: RS + 2 sigma = 170 m > 165 m
    d = decide(CFG, tracks([[1000, 165, 100]], sigma_m=10.0))
    assert d.action == "avoid"


@pytest.mark.parametrize("alert_margin_m", [0.0, 10.0, MARGIN])
def test_once_triggered_the_plan_clears_rs_plus_the_planning_margin(alert_margin_m: float) -> None:
    trk = tracks([[1000, 120, 100]])  # inside RS on the route
    d = decide(with_alert_margin(alert_margin_m), trk)
    assert d.action == "avoid" and d.plan.feasible
    assert plan_min_sep(d.plan, trk) >= RS + MARGIN - 1e-6


def test_alert_margin_between_the_two_is_honoured() -> None:
    trk = tracks([[1000, 165, 100]])
    assert decide(with_alert_margin(10.0), trk).action == "none"  # 165 > 160
    assert decide(with_alert_margin(20.0), trk).action == "avoid"  # 165 < 170


def test_a_bad_alert_margin_is_named() -> None:
    with pytest.raises(ConfigError, match="planner.alert_margin_m"):
        config_from_dict({"planner": {"alert_margin_m": -1.0}})


def with_updates(trk, n: int):  # noqa: ANN001, ANN201
    return dataclasses.replace(trk, updates=np.full(len(trk), n, np.int64))


def test_a_young_radar_track_alerts_on_the_planning_margin() -> None:
    # A radar track's velocity rests on two noisy positions until its third report (the pop-up
    # case): the sigma term does not cover that error, so its trigger is the plan's margin. The
    # same pass once the track has three reports, or from ADS-B (velocity reported), is an advisory.
    def slow(radar: bool):  # noqa: ANN202
        return tracks([[1000, 165, 100]], [[-1.0, 0.0, 0.0]], radar=radar)

    assert decide(CFG, with_updates(slow(True), 2)).action == "avoid"
    assert decide(CFG, with_updates(slow(True), 3)).action == "none"
    assert decide(CFG, with_updates(slow(False), 2)).action == "none"
    # a hand-built track set does not count reports: taken as settled
    assert decide(CFG, slow(True)).action == "none"
