"""ADS-B and radar messages become local-frame reports, or are refused with a named reason."""

from __future__ import annotations

import math

import pytest

from companion.mavlink.codec import AdsbVehicle, ObstacleDistance3d
from companion.core.geo import GeoOrigin, local_to_geodetic
from companion.mavlink.traffic_reports import Refused, adsb_to_report, radar_to_report

HOME = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0)
ALL_VALID = 0x01 | 0x02 | 0x04 | 0x08


def adsb(**kw: object) -> AdsbVehicle:
    lat, lon, _ = local_to_geodetic(HOME, 1000.0, -500.0, 0.0)
    base = dict(icao_address=0xA1B2C3, lat_deg=lat, lon_deg=lon, alt_m=588.0, heading_deg=90.0,
                hor_velocity_mps=40.0, ver_velocity_mps=2.0, callsign="INTR1", emitter_type=1, flags=ALL_VALID)
    base.update(kw)
    return AdsbVehicle(**base)  # type: ignore[arg-type]


def test_adsb_report_in_the_local_frame() -> None:
    r = adsb_to_report(adsb(), HOME, 12.5)
    assert not isinstance(r, Refused)
    assert r.t_s == 12.5 and r.source == "adsb" and r.track_id == 0xA1B2C3
    assert abs(r.north_m - 1000.0) < 0.01 and abs(r.east_m + 500.0) < 0.01
    assert abs(r.alt_m - 100.0) < 1e-9  # AMSL 588 m over a 488 m home
    assert abs(r.v_north_mps) < 1e-9 and abs(r.v_east_mps - 40.0) < 1e-9 and r.v_up_mps == 2.0
    assert r.velocity_valid and not r.stationary


def test_point_obstacle_is_stationary_with_known_zero_velocity() -> None:
    r = adsb_to_report(adsb(emitter_type=19, hor_velocity_mps=0.0, flags=0x03), HOME, 0.0)
    assert not isinstance(r, Refused) and r.stationary and r.velocity_valid


def test_velocity_without_flags_is_not_trusted() -> None:
    r = adsb_to_report(adsb(flags=0x03), HOME, 0.0)
    assert not isinstance(r, Refused) and not r.velocity_valid and r.v_east_mps == 0.0


@pytest.mark.parametrize(
    ("kw", "reason"),
    [
        ({"icao_address": 0}, "adsb_icao_zero"),
        ({"flags": 0x02}, "adsb_invalid_flags"),
        ({"flags": 0x01}, "adsb_invalid_flags"),
        ({"lat_deg": math.nan}, "adsb_non_finite"),
        ({"alt_m": math.inf}, "adsb_non_finite"),
        ({"hor_velocity_mps": math.nan}, "adsb_non_finite"),
        ({"lat_deg": 91.0}, "adsb_out_of_range"),
        ({"lon_deg": -181.0}, "adsb_out_of_range"),
    ],
)
def test_bad_adsb_is_refused_with_a_reason(kw: dict, reason: str) -> None:
    assert adsb_to_report(adsb(**kw), HOME, 0.0) == Refused(reason=reason)


def test_empty_callsign_is_fine() -> None:
    r = adsb_to_report(adsb(callsign=""), HOME, 0.0)
    assert not isinstance(r, Refused) and r.callsign == ""


def test_radar_local_ned_and_unknown_frames() -> None:
    r = radar_to_report(ObstacleDistance3d(obstacle_id=7, frame=1, x_m=300.0, y_m=-20.0, z_m=-100.0), 3.0)
    assert not isinstance(r, Refused)
    assert (r.north_m, r.east_m, r.alt_m, r.velocity_valid, r.source) == (300.0, -20.0, 100.0, False, "radar")
    assert radar_to_report(ObstacleDistance3d(obstacle_id=7, frame=12, x_m=1.0, y_m=0.0, z_m=0.0), 0.0) == \
        Refused(reason="radar_unknown_frame")
    assert radar_to_report(ObstacleDistance3d(obstacle_id=7, frame=1, x_m=math.nan, y_m=0.0, z_m=0.0), 0.0) == \
        Refused(reason="radar_non_finite")


def test_adsb_report_is_stamped_when_the_position_was_heard() -> None:
    # tslc: seconds since the receiver last heard this aircraft. A relayed entry 3 s old is a
    # position from 3 s ago; a re-send of the same entry a second later is the same instant.
    r = adsb_to_report(adsb(tslc_s=3), HOME, 100.0)
    assert not isinstance(r, Refused) and r.t_s == 97.0
    again = adsb_to_report(adsb(tslc_s=4), HOME, 101.0)
    assert not isinstance(again, Refused) and again.t_s == r.t_s
    fresh = adsb_to_report(adsb(tslc_s=0), HOME, 100.0)
    assert not isinstance(fresh, Refused) and fresh.t_s == 100.0


def test_a_stale_relay_does_not_overwrite_a_fresher_position_in_the_tracker() -> None:
    from companion.config import TrackingConfig
    from companion.core.tracking import Tracker

    tr = Tracker(TrackingConfig())
    fresh = adsb_to_report(adsb(tslc_s=0), HOME, 50.0)
    stale = adsb_to_report(adsb(tslc_s=5), HOME, 50.5)  # heard at 45.5 s
    assert not isinstance(fresh, Refused) and not isinstance(stale, Refused)
    assert tr.update(fresh, 50.0)
    assert not tr.update(stale, 50.5)
    assert tr.counters["rejected_old"] == 1
