"""Tracker behaviour: dead reckoning, velocity estimation, timeouts, own echo, plausibility."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config import TrackingConfig
from companion.core.model import OwnState, TrafficReport
from companion.core.tracking import JUMP_REINIT_COUNT, TrackSet, Tracker

CFG = TrackingConfig()


def adsb(t: float, icao: int = 0xABC123, n: float = 1000.0, e: float = 0.0, alt: float = 100.0,
         vn: float = -40.0, ve: float = 0.0, vu: float = 0.0, **kw) -> TrafficReport:
    return TrafficReport(t_s=t, source="adsb", track_id=icao, north_m=n, east_m=e, alt_m=alt,
                         v_north_mps=vn, v_east_mps=ve, v_up_mps=vu, **kw)


def radar(t: float, oid: int = 7, n: float = 0.0, e: float = 0.0, alt: float = 100.0, **kw) -> TrafficReport:
    return TrafficReport(t_s=t, source="radar", track_id=oid, north_m=n, east_m=e, alt_m=alt,
                         velocity_valid=False, **kw)


OWN = OwnState(t_s=0.0, north_m=0.0, east_m=0.0, alt_m=100.0, v_north_mps=20.0, v_east_mps=0.0)


def test_empty_trackset() -> None:
    ts = Tracker(CFG).predict(5.0)
    assert len(ts) == 0 and ts.pos_ned.shape == (0, 3) and ts.t_s == 5.0
    assert len(TrackSet.empty(1.0)) == 0


def test_adsb_track_is_dead_reckoned_with_reported_velocity() -> None:
    tr = Tracker(CFG)
    assert tr.update(adsb(0.0, n=1000.0, vn=-40.0, vu=2.0), now=0.0)
    ts = tr.predict(2.5)
    assert len(ts) == 1 and ts.ids[0] == 0xABC123 and not ts.is_radar[0]
    np.testing.assert_allclose(ts.pos_ned[0], [1000.0 - 100.0, 0.0, -(100.0 + 5.0)])
    np.testing.assert_allclose(ts.vel_ned[0], [-40.0, 0.0, -2.0])
    assert ts.age_s[0] == pytest.approx(2.5)


def test_position_is_dead_reckoned_from_report_time_not_receipt_time() -> None:
    tr = Tracker(CFG)
    tr.update(adsb(9.5, n=1000.0, vn=-40.0), now=10.0)  # received 0.5 s late
    ts = tr.predict(10.0)
    assert ts.pos_ned[0, 0] == pytest.approx(1000.0 - 20.0)


def test_radar_velocity_estimated_by_alpha_beta_under_noise() -> None:
    rng = np.random.default_rng(3)
    tr = Tracker(CFG)
    v_true = np.array([12.0, -25.0, 1.5])
    p0 = np.array([2000.0, 3000.0, -150.0])
    for k in range(30):
        p = p0 + v_true * k + rng.normal(0.0, 5.0, 3)
        assert tr.update(radar(float(k), n=p[0], e=p[1], alt=-p[2]), now=float(k))
    ts = tr.predict(29.0)
    assert np.linalg.norm(ts.vel_ned[0] - v_true) < 3.0
    assert np.linalg.norm(ts.pos_ned[0] - (p0 + v_true * 29)) < 15.0


def test_radar_constant_velocity_tracked_exactly_without_noise() -> None:
    tr = Tracker(CFG)
    for k in range(5):
        tr.update(radar(float(k), n=100.0 + 30.0 * k, e=-5.0 * k), now=float(k))
    ts = tr.predict(10.0)
    np.testing.assert_allclose(ts.vel_ned[0], [30.0, -5.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(ts.pos_ned[0], [400.0, -50.0, -100.0], atol=1e-9)


def test_uncertainty_grows_while_coasting_then_stale_then_dropped() -> None:
    tr = Tracker(CFG)
    tr.update(adsb(0.0), now=0.0)
    sig = [tr.predict(t).sigma_m[0] for t in (0.0, 1.0, 2.0)]
    assert sig[0] == pytest.approx(CFG.position_sigma_m)
    assert sig[0] < sig[1] < sig[2]
    assert sig[2] == pytest.approx(CFG.position_sigma_m + 2.0 * CFG.coast_sigma_growth_mps)
    assert not tr.predict(CFG.stale_after_s - 0.1).stale[0]
    assert tr.predict(CFG.stale_after_s + 0.1).stale[0]
    assert len(tr.predict(CFG.drop_after_s - 0.1)) == 1
    assert len(tr.predict(CFG.drop_after_s + 0.1)) == 0
    assert tr.counters["dropped"] == 1
    # A fresh report after the drop starts a new track.
    assert tr.update(adsb(20.0), now=20.0)
    assert tr.counters["created"] == 2


def test_the_uncertainty_at_the_last_report_is_exposed_without_the_coasting_growth() -> None:
    # TrackSet.sigma_report_m: what the last accepted report carried (the planner's manoeuvre
    # trigger caps the growth from it, see planner.alert_coast_cap_s)
    tr = Tracker(CFG)
    tr.update(adsb(0.0), now=0.0)
    for t in (0.0, 1.0, 2.5):
        ts = tr.predict(t)
        assert ts.sigma_report_m[0] == pytest.approx(CFG.position_sigma_m)
        assert ts.sigma_m[0] == pytest.approx(CFG.position_sigma_m + t * CFG.coast_sigma_growth_mps)
    # a TrackSet built by hand has no coasting: the report's sigma is the sigma
    ts = tr.predict(1.0)
    hand = dataclasses.replace(ts, sigma_report_m=None)
    np.testing.assert_array_equal(hand.sigma_report_m, ts.sigma_m)


def test_report_refreshes_and_resets_uncertainty() -> None:
    tr = Tracker(CFG)
    tr.update(adsb(0.0, n=1000.0), now=0.0)
    tr.update(adsb(2.0, n=920.0), now=2.0)
    ts = tr.predict(2.0)
    assert ts.sigma_m[0] == pytest.approx(CFG.position_sigma_m) and not ts.stale[0]


def test_declared_stationary_obstacle_does_not_move_or_grow() -> None:
    tr = Tracker(CFG)
    tr.update(adsb(0.0, n=500.0, vn=3.0, stationary=True), now=0.0)
    ts = tr.predict(2.0)
    assert ts.stationary[0]
    np.testing.assert_allclose(ts.vel_ned[0], 0.0)
    np.testing.assert_allclose(ts.pos_ned[0], [500.0, 0.0, -100.0])
    assert ts.sigma_m[0] == pytest.approx(CFG.position_sigma_m)


def test_observed_stationary_radar_obstacle() -> None:
    tr = Tracker(CFG)
    for k in range(4):
        tr.update(radar(float(k), n=800.0, e=50.0), now=float(k))
    assert tr.predict(4.0).stationary[0]
    tr2 = Tracker(CFG)
    for k in range(4):
        tr2.update(radar(float(k), n=800.0 + 10 * k, e=50.0), now=float(k))
    assert not tr2.predict(4.0).stationary[0]


def test_adsb_and_radar_key_spaces_are_separate() -> None:
    tr = Tracker(CFG)
    tr.update(adsb(0.0, icao=7, n=1000.0), now=0.0)
    tr.update(radar(0.0, oid=7, n=-500.0), now=0.0)
    ts = tr.predict(0.0)
    assert len(ts) == 2
    assert ts.index_of(7, is_radar=True) is not None and ts.index_of(7, is_radar=False) is not None
    assert ts.pos_ned[ts.index_of(7, is_radar=True), 0] == pytest.approx(-500.0)


def test_own_icao_is_ignored() -> None:
    cfg = dataclasses.replace(CFG, own_icao=0xABC123)
    tr = Tracker(cfg)
    assert not tr.update(adsb(0.0), now=0.0)
    assert tr.counters["own_echo"] == 1 and len(tr.predict(0.0)) == 0
    assert tr.update(adsb(0.0, icao=0x111111), now=0.0)  # other aircraft still tracked


def test_co_located_co_moving_adsb_is_own_echo_but_head_on_is_not() -> None:
    tr = Tracker(CFG)
    # Our own transponder, reported 0.5 s later and 10 m off.
    echo = adsb(0.5, icao=0x222222, n=10.0 + 10.0, e=3.0, alt=102.0, vn=20.5, ve=0.3)
    assert not tr.update(echo, now=0.6, own=OWN)
    assert tr.counters["own_echo"] == 1
    # Same place but flying at us: a real threat, never an echo.
    close = adsb(0.0, icao=0x333333, n=20.0, vn=-20.0)
    assert tr.update(close, now=0.0, own=OWN)
    # Radar never reports us: a co-moving radar track is kept.
    assert tr.update(TrafficReport(t_s=0.0, source="radar", track_id=9, north_m=5.0, east_m=0.0,
                                   alt_m=100.0, v_north_mps=20.0), now=0.0, own=OWN)


@pytest.mark.parametrize(
    ("report", "counter"),
    [
        (adsb(0.0, n=float("nan")), "rejected_nan"),
        (adsb(0.0, alt=float("inf")), "rejected_nan"),
        (adsb(0.0, vn=float("nan")), "rejected_nan"),
        (adsb(float("nan")), "rejected_nan"),
        (adsb(0.0, n=2.0e6), "rejected_range"),  # 2000 km from home
        (adsb(0.0, alt=-2.0e5), "rejected_range"),
        (adsb(0.0, vn=400.0), "rejected_speed"),
        (adsb(0.0, vn=300.0, ve=300.0), "rejected_speed"),
        (adsb(5.0), "rejected_time"),  # 5 s in the future
    ],
)
def test_implausible_reports_rejected_and_counted(report: TrafficReport, counter: str) -> None:
    tr = Tracker(CFG)
    assert not tr.update(report, now=0.0)
    assert tr.counters[counter] == 1
    assert tr.counters["accepted"] == 0
    assert len(tr.predict(0.0)) == 0


def test_position_only_nan_velocity_fields_are_ignored() -> None:
    tr = Tracker(CFG)
    r = TrafficReport(t_s=0.0, source="radar", track_id=1, north_m=1.0, east_m=2.0, alt_m=3.0,
                      v_north_mps=float("nan"), velocity_valid=False)
    assert tr.update(r, now=0.0)


def test_old_and_duplicate_reports_rejected() -> None:
    tr = Tracker(CFG)
    assert tr.update(adsb(2.0, n=1000.0), now=2.0)
    assert not tr.update(adsb(2.0, n=1000.0), now=2.1)
    assert not tr.update(adsb(1.0, n=1040.0), now=2.2)
    assert tr.counters["duplicate_reports"] == 1 and tr.counters["rejected_old"] == 1


def test_one_adsb_report_heard_twice_is_one_track_and_no_velocity_suspicion() -> None:
    # PX4 on the onboard link: the injected original, then PX4's re-emission a few ms later
    # (stamped on arrival) at the same position. One track, no fake velocity, not suspect.
    tr = Tracker(CFG)
    for k in range(6):
        t = 1.0 * k
        assert tr.update(adsb(t, n=3000.0 - 40.0 * t, vn=-40.0), now=t)
        assert not tr.update(adsb(t + 0.004, n=3000.0 - 40.0 * t, vn=-40.0), now=t + 0.004)
    assert len(tr) == 1
    assert tr.counters["duplicate_reports"] == 6 and tr.counters["suspect"] == 0
    assert tr.counters["rejected_jump"] == 0 and tr.counters["rejected_old"] == 0
    ts = tr.predict(5.5)
    assert abs(ts.pos_ned[0, 0] - (3000.0 - 40.0 * 5.5)) < 1.0


def test_a_report_moved_by_more_than_the_duplicate_distance_is_news() -> None:
    tr = Tracker(CFG)
    assert tr.update(adsb(0.0, n=1000.0, vn=-40.0), now=0.0)
    assert tr.update(adsb(0.4, n=1000.0 - 40.0 * 0.4, vn=-40.0), now=0.4)  # 16 m on: real motion
    assert tr.counters["duplicate_reports"] == 0


def test_jump_inconsistent_with_velocity_rejected_then_reinitialised_as_suspect() -> None:
    tr = Tracker(CFG)
    assert tr.update(adsb(0.0, n=1000.0, vn=-40.0), now=0.0)
    assert tr.update(adsb(1.0, n=960.0, vn=-40.0), now=1.0)
    # Teleports 3 km east.
    for k in range(JUMP_REINIT_COUNT - 1):
        assert not tr.update(adsb(2.0 + k, n=920.0 - 40 * k, e=3000.0, vn=-40.0), now=2.0 + k)
    assert tr.counters["rejected_jump"] == JUMP_REINIT_COUNT - 1
    ts = tr.predict(2.0 + JUMP_REINIT_COUNT - 2)
    assert ts.pos_ned[0, 1] == pytest.approx(0.0)  # still the dead-reckoned old track
    assert not ts.suspect[0]
    t = 2.0 + JUMP_REINIT_COUNT - 1
    assert tr.update(adsb(t, n=800.0, e=3000.0, vn=-40.0), now=t)
    ts = tr.predict(t)
    assert ts.suspect[0] and ts.pos_ned[0, 1] == pytest.approx(3000.0)
    assert tr.counters["reinitialised"] == 1 and tr.counters["suspect"] == 1


def test_a_good_report_between_jumps_resets_the_jump_count() -> None:
    tr = Tracker(CFG)
    tr.update(adsb(0.0, n=1000.0), now=0.0)
    for k in range(1, 7):
        t = float(k)
        truth = 1000.0 - 40.0 * t
        good = k % 2 == 0
        assert tr.update(adsb(t, n=truth if good else truth + 5000.0), now=t) is good
    assert tr.counters["reinitialised"] == 0 and not tr.predict(6.0).suspect[0]


def test_manoeuvring_traffic_within_gate_is_accepted() -> None:
    tr = Tracker(CFG)
    tr.update(adsb(0.0, n=0.0, e=5000.0, vn=50.0, ve=0.0), now=0.0)
    # A 2 g turn: after 1 s it is ~10 m off the straight-line prediction.
    assert tr.update(adsb(1.0, n=49.0, e=5010.0, vn=45.0, ve=20.0), now=1.0)
    assert tr.counters["rejected_jump"] == 0


def test_radar_second_fix_implying_excess_speed_rejected() -> None:
    tr = Tracker(CFG)
    tr.update(radar(0.0, n=0.0), now=0.0)
    assert not tr.update(radar(1.0, n=1000.0), now=1.0)  # 1000 m/s
    assert tr.counters["rejected_speed"] == 1


def test_adsb_velocity_disagreeing_with_position_change_is_suspect_but_kept() -> None:
    tr = Tracker(CFG)
    tr.update(adsb(0.0, n=1000.0, vn=-40.0), now=0.0)
    # Claims -40 m/s north but its fixes say +40 (inside the jump gate of 100 m + 3 sigma).
    assert tr.update(adsb(1.0, n=1040.0 + 0.0, vn=-40.0), now=1.0)
    ts = tr.predict(1.0)
    assert ts.suspect[0] and tr.counters["suspect"] == 1


def test_max_tracks_evicts_oldest() -> None:
    cfg = dataclasses.replace(CFG, max_tracks=3)
    tr = Tracker(cfg)
    for k in range(3):
        tr.update(adsb(float(k), icao=100 + k), now=float(k))
    tr.update(adsb(0.5, icao=100), now=3.0)  # old duplicate: rejected, does not refresh
    tr.update(adsb(3.0, icao=200), now=3.0)
    ts = tr.predict(3.0)
    assert len(ts) == 3 and sorted(ts.ids.tolist()) == [101, 102, 200]
    assert tr.counters["evicted"] == 1


def test_many_tracks_grow_storage_and_predict_matches_per_track_formula() -> None:
    rng = np.random.default_rng(0)
    tr = Tracker(CFG)
    n = 1500
    pos = rng.uniform(-5000, 5000, (n, 3))
    vel = rng.uniform(-50, 50, (n, 3))
    t0 = rng.uniform(0, 2, n)
    for i in range(n):
        tr.update(adsb(float(t0[i]), icao=i + 1, n=pos[i, 0], e=pos[i, 1], alt=-pos[i, 2],
                       vn=vel[i, 0], ve=vel[i, 1], vu=-vel[i, 2]), now=2.0)
    ts = tr.predict(3.0)
    assert len(ts) == n
    order = ts.ids - 1
    np.testing.assert_allclose(ts.pos_ned, pos[order] + vel[order] * (3.0 - t0[order])[:, None])


report_st = st.builds(
    lambda t, src, i, n, e, a, vn, valid: TrafficReport(
        t_s=t, source=src, track_id=i, north_m=n, east_m=e, alt_m=a, v_north_mps=vn, velocity_valid=valid
    ),
    st.floats(0, 30),
    st.sampled_from(["adsb", "radar"]),
    st.integers(1, 12),
    st.floats(-3e6, 3e6) | st.just(float("nan")),
    st.floats(-2e3, 2e3),
    st.floats(-2e5, 2e5),
    st.floats(-500, 500) | st.sampled_from([float("nan"), float("inf")]),
    st.booleans(),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(report_st, max_size=60), st.integers(1, 6))
def test_table_stays_consistent_under_arbitrary_reports(reports: list[TrafficReport], max_tracks: int) -> None:
    cfg = dataclasses.replace(CFG, max_tracks=max_tracks)
    tr = Tracker(cfg)
    now = 0.0
    for r in sorted(reports, key=lambda r: r.t_s):
        now = max(now, r.t_s)
        tr.update(r, now=now)
        ts = tr.predict(now)
        assert len(ts) <= max_tracks
        assert np.all(np.isfinite(ts.pos_ned)) and np.all(np.isfinite(ts.sigma_m))
        keys = set(zip(ts.is_radar.tolist(), ts.ids.tolist()))
        assert len(keys) == len(ts)  # no duplicated track
        assert np.all(ts.age_s <= cfg.drop_after_s)
    c = tr.counters
    rejected = sum(v for k, v in c.items() if k.startswith("rejected_")) + c["own_echo"]
    # Every report is accounted for exactly once: taken, refused with a reason, or recognised as
    # the same report heard twice (PX4's forwarded copy and its re-emission).
    assert c["accepted"] + rejected + c["duplicate_reports"] == len(reports)


def test_a_same_time_report_of_a_shadowed_position_is_counted_once() -> None:
    """Found by the property test above: a report at the time of its track's last fix, far from
    it, goes to the shadow track; a second such report was counted ``rejected_old`` by both the
    track and its shadow (one report, two rejections)."""
    tr = Tracker(dataclasses.replace(CFG, max_tracks=2))

    def rep(alt_m: float) -> TrafficReport:
        return TrafficReport(t_s=0.0, source="adsb", track_id=1, north_m=0.0, east_m=0.0, alt_m=alt_m, v_north_mps=0.0,
                             v_east_mps=0.0, v_up_mps=0.0, velocity_valid=False)

    reports = [rep(0.0), rep(161.0), rep(161.0)]
    for r in reports:
        tr.update(r, now=0.0)
    c = tr.counters
    assert c["accepted"] == 1 and c["rejected_old"] == 2 and c["shadow_tracks"] == 1
    rejected = sum(v for k, v in c.items() if k.startswith("rejected_")) + c["own_echo"]
    assert c["accepted"] + rejected + c["duplicate_reports"] == len(reports)


def test_the_track_set_counts_each_tracks_reports() -> None:
    trk = Tracker(TrackingConfig())
    for k in range(3):
        trk.update(radar(float(k), n=1000.0 + 20.0 * k), now=float(k))
        assert trk.predict(float(k)).updates.tolist() == [k + 1]


def test_a_young_radar_track_is_the_least_squares_line_of_its_positions() -> None:
    # the expanding-memory start: until the gains fall to the steady alpha-beta ones (beta from
    # the 6th report on at alpha 0.5), velocity and position are exactly the straight-line fit so far, not a
    # two-point difference that the steady beta (1/6) takes many reports to forget
    rng = np.random.default_rng(1)
    z = np.array([1000.0, 0.0, -100.0]) + np.arange(5)[:, None] * np.array([5.0, -12.0, 0.0]) + rng.normal(0, 3, (5, 3))
    tr = Tracker(dataclasses.replace(CFG, stationary_window_s=0))
    for k in range(5):
        tr.update(radar(float(k), n=z[k, 0], e=z[k, 1], alt=-z[k, 2]), now=float(k))
        if k:
            slope, icpt = np.polyfit(np.arange(k + 1), z[: k + 1], 1)
            ts = tr.predict(float(k))
            np.testing.assert_allclose(ts.vel_ned[0], slope, atol=1e-9)
            np.testing.assert_allclose(ts.pos_ned[0], slope * k + icpt, atol=1e-9)
