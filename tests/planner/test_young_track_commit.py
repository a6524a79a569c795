"""A young radar track's velocity error, and the commit margin that allows for it.

Reference values: the least-squares slope of ``u`` positions has per-axis noise
``sigma sqrt(12 / (u (u^2 - 1))) / T``; the settled alpha-beta filter (alpha 0.5, Benedict-Bordner
beta 1/6) ``sigma sqrt(2 beta^2 / (alpha (4 - 2 alpha - beta))) / T`` = 0.1980 sigma / T.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import north_route, own, tracks

from companion.config import CompanionConfig
from companion.core.detection import SafetyVolume
from companion.core.model import TrafficReport
from companion.core.tracking import MATURE_UPDATES, Tracker
from companion.planner.clearance import check
from companion.planner.common import TrackArrays, path_vertices, segments_for, young_velocity_factor
from companion.planner.trajectory import VehicleLimits

CFG = CompanionConfig()
LIM = VehicleLimits.from_config(CFG.vehicle)
VOL = SafetyVolume.from_config(CFG.safety)


@pytest.mark.parametrize(("updates", "factor"), [(1, 7.142), (2, 7.142), (3, 3.571), (4, 2.259), (5, 1.597),
                                                 (6, 1.207), (7, 1.0), (40, 1.0)])
def test_young_velocity_factor_reference_values(updates: int, factor: float) -> None:
    assert young_velocity_factor(np.array([updates]), 0.5)[0] == pytest.approx(factor, abs=2e-3)


def test_the_factor_matches_the_trackers_own_velocity_scatter() -> None:
    # Monte Carlo of the real tracker: a radar target crossing at 15 m/s seen with 3 m noise at
    # 1 Hz; the scatter of its velocity after the 4th report against after the 20th (settled)
    # agrees with the factor within 15 % (800 runs).
    rng = np.random.default_rng(5)
    v4, v20 = [], []
    cfg = CompanionConfig().tracking
    for _ in range(800):
        tr = Tracker(cfg)
        for k in range(20):
            z = rng.normal(0.0, 3.0, 3) + np.array([1000.0, 15.0 * k, 100.0])
            tr.update(TrafficReport(t_s=float(k), source="radar", track_id=7, north_m=float(z[0]), east_m=float(z[1]),
                                    alt_m=float(z[2]), velocity_valid=False), now=float(k))
            if k in (3, 19):
                ts = tr.predict(float(k))
                assert not ts.stationary[0]
                (v4 if k == 3 else v20).append(ts.vel_ned[0, 0])
    ratio = np.std(v4) / np.std(v20)
    assert ratio == pytest.approx(young_velocity_factor(np.array([4]), cfg.radar_alpha)[0], rel=0.15)


def test_adsb_and_stationary_tracks_get_no_extra_growth() -> None:
    trk = tracks([[1000, 0, 100], [1500, 300, 100], [800, -200, 100]], [[0, 0, 0], [-20, 0, 0], [0, 10, 0]])
    trk = type(trk)(**{**trk.__dict__, "is_radar": np.array([True, False, True]), "updates": np.array([3, 3, 3])})
    ta = TrackArrays(trk, 2.0)
    # the stationary radar obstacle and the ADS-B mover keep 1; the young radar mover gets 3.57
    assert ta.velocity_error_factor.tolist() == pytest.approx([1.0, 1.0, 3.571], abs=2e-3)
    # before its third report a radar track gets 1 as well (it may be a still obstacle whose
    # two-point velocity is noise; the tracker tests it for stationarity at the third)
    two = type(trk)(**{**trk.__dict__, "updates": np.array([2, 2, 2])})
    assert TrackArrays(two, 2.0).velocity_error_factor.tolist() == [1.0, 1.0, 1.0]
    mature = type(trk)(**{**trk.__dict__, "updates": np.full(3, MATURE_UPDATES)})
    assert TrackArrays(mature, 2.0).velocity_error_factor.tolist() == [1.0, 1.0, 1.0]


def test_per_track_growth_in_the_clearance_check() -> None:
    trk = tracks([[1200, 250, 100], [2000, -260, 100]], [[0, -3, 0], [0, 3, 0]])
    segs = segments_for(own(), [path_vertices((), north_route(), 0, 20.0)], LIM, 120.0)
    infl = np.full(2, 30.0)
    scalar = check(segs, trk.pos_ned, trk.vel_ned, VOL, infl, extra_m=20.0, extra_growth_mps=1.0)
    same = check(segs, trk.pos_ned, trk.vel_ned, VOL, infl, extra_m=20.0, extra_growth_mps=np.array([1.0, 1.0]))
    assert np.array_equal(scalar.track_entry_extra_s, same.track_entry_extra_s)
    # a larger growth for the first track only: it is entered (earlier) with the extra, the
    # second exactly as before, and the plain figures do not change
    more = check(segs, trk.pos_ned, trk.vel_ned, VOL, infl, extra_m=20.0, extra_growth_mps=np.array([4.0, 1.0]))
    assert more.track_entry_extra_s[0, 0] < scalar.track_entry_extra_s[0, 0]
    assert more.track_entry_extra_s[0, 1] == scalar.track_entry_extra_s[0, 1]
    assert np.array_equal(more.track_entry_s, scalar.track_entry_s) and np.array_equal(more.min_sep_m, scalar.min_sep_m)
    with pytest.raises(ValueError, match="extra_growth_mps"):
        check(segs, trk.pos_ned, trk.vel_ned, VOL, infl, extra_m=20.0, extra_growth_mps=np.array([1.0]))
    with pytest.raises(ValueError, match="extra_growth_mps"):
        check(segs, trk.pos_ned, trk.vel_ned, VOL, infl, extra_m=20.0, extra_growth_mps=np.array([1.0, -1.0]))
