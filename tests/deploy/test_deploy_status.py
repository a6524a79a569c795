"""``companion status``: the pure board (what a person watching a flight is shown) and the CLI's
argument handling. The live run against the sim is in test_deploy_ground_station.py."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from companion.mavlink import codec
from companion.cli import build_parser
from companion.mavlink.codec import (
    AdsbVehicle,
    Collision,
    GlobalPositionInt,
    Heartbeat,
    HomePosition,
    MissionCurrent,
    ObstacleDistance3d,
    Statustext,
)
from companion.core.geo import GeoOrigin, local_to_geodetic
from companion.cli.status import StatusBoard, render

ROOT = Path(__file__).resolve().parents[2]
HOME = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0)
AP = dict(src_system=1, src_component=1)
COMPANION = dict(src_system=1, src_component=196)
VALID = 0x01 | 0x02 | 0x04 | 0x08


def _hb() -> Heartbeat:
    return Heartbeat(type=1, autopilot=codec.MAV_AUTOPILOT_ARDUPILOTMEGA, **AP)


def _own(north_m: float, alt_m: float = 100.0, vn: float = 20.0, src: dict[str, int] = AP) -> GlobalPositionInt:
    lat, lon, amsl = local_to_geodetic(HOME, north_m, 0.0, alt_m)
    return GlobalPositionInt(lat_deg=lat, lon_deg=lon, alt_amsl_m=amsl, relative_alt_m=alt_m, vn_mps=vn, heading_deg=0.0,
                             **src)


def _adsb(icao: int, north_m: float, east_m: float = 0.0, alt_m: float = 100.0, heading_deg: float = 180.0,
          speed_mps: float = 40.0, flags: int = VALID, callsign: str = "INTR1") -> AdsbVehicle:
    lat, lon, amsl = local_to_geodetic(HOME, north_m, east_m, alt_m)
    return AdsbVehicle(icao_address=icao, lat_deg=lat, lon_deg=lon, alt_m=amsl, heading_deg=heading_deg,
                       hor_velocity_mps=speed_mps, callsign=callsign, flags=flags, **AP)


def _home() -> HomePosition:
    return HomePosition(lat_deg=HOME.lat_deg, lon_deg=HOME.lon_deg, alt_amsl_m=HOME.alt_amsl_m, **AP)


def _board_in_flight() -> StatusBoard:
    b = StatusBoard(url="udpout:127.0.0.1:14555")
    b.observe(_hb(), 0.0)
    b.observe(_home(), 0.0)
    b.observe(_own(0.0), 0.0)
    return b


def test_head_on_intruder_row_range_bearing_and_own_cpa_estimate() -> None:
    b = _board_in_flight()
    b.observe(_adsb(0xA1B2C3, 2000.0), 0.0)
    (row,) = b.rows(0.0)
    assert row.label == "A1B2C3" and row.callsign == "INTR1" and row.kind == "adsb"
    assert row.range_m == pytest.approx(2000.0, abs=1.0)
    assert row.bearing_deg == pytest.approx(0.0, abs=0.1) or row.bearing_deg == pytest.approx(360.0, abs=0.1)
    assert row.rel_alt_m == pytest.approx(0.0, abs=0.1)
    assert row.speed_mps == pytest.approx(40.0) and row.course_deg == pytest.approx(180.0)
    # Closing at 60 m/s from 2000 m: CPA in 33.3 s at (almost) zero miss distance (eqs 3-6).
    assert row.est_t_cpa_s == pytest.approx(2000.0 / 60.0, rel=1e-3)
    assert row.est_d_cpa_m == pytest.approx(0.0, abs=1.0)
    assert row.threat is None and not row.stale
    # Two seconds later without new reports: both dead-reckoned, 120 m closer.
    (later,) = b.rows(2.0)
    assert later.range_m == pytest.approx(1880.0, abs=1.0) and later.age_s == pytest.approx(2.0)


def test_collision_reports_mark_threats_first_and_expire() -> None:
    b = _board_in_flight()
    b.observe(_adsb(0xA1B2C3, 3000.0), 0.0)
    b.observe(_adsb(0x00BEEF, 800.0, east_m=800.0, heading_deg=90.0, callsign="FAR"), 0.0)  # closer, diverging
    b.observe(Collision(src=0, threat_id=0xA1B2C3, action=3, threat_level=2, time_to_minimum_delta_s=48.0,
                        altitude_minimum_delta_m=2.0, horizontal_minimum_delta_m=260.0, **COMPANION), 0.5)
    rows = b.rows(1.0)
    assert [r.label for r in rows] == ["A1B2C3", "00BEEF"]  # the threat outranks the nearer track
    th = rows[0].threat
    assert th is not None and th.level == 2 and th.reporter == (1, 196) and th.t_cpa_s == 48.0
    text = render(b.snapshot(1.0))
    assert "HIGH" in text and "horizontal" in text and "threats: 1" in text and "companion" in text
    # The autopilot's own avoidance (AVD_*, report only) says LOW about the same track: the
    # companion's fresher, more severe report stays on screen.
    b.observe(Collision(src=0, threat_id=0xA1B2C3, action=1, threat_level=1, time_to_minimum_delta_s=50.0,
                        altitude_minimum_delta_m=0.0, horizontal_minimum_delta_m=10.0, **AP), 0.8)
    th = b.rows(1.0)[0].threat
    assert th is not None and th.level == 2 and th.reporter == (1, 196)
    # No COLLISION for longer than the expiry: the track stays, the threat marking goes.
    rows = b.rows(4.0)
    assert all(r.threat is None for r in rows)


def test_staleness_and_drop_follow_the_tracking_config() -> None:
    b = _board_in_flight()
    b.observe(_adsb(0xA1B2C3, 3000.0), 0.0)
    (row,) = b.rows(3.5)
    assert row.stale  # tracking.stale_after_s = 3 s by default
    assert "*" in render(b.snapshot(3.5))
    assert b.rows(10.5) == [] and b.dropped_tracks == 1  # drop_after_s = 10 s


def test_positions_wait_for_home_and_ignore_zero_fixes_and_other_systems() -> None:
    b = StatusBoard()
    b.observe(_hb(), 0.0)
    b.observe(GlobalPositionInt(lat_deg=0.0, lon_deg=0.0, alt_amsl_m=0.0, relative_alt_m=0.0, **AP), 0.0)
    b.observe(_adsb(0xA1B2C3, 2000.0), 0.0)
    assert b.own is None
    (row,) = b.rows(0.0)
    assert row.range_m is None  # no home, no ownship: shown, not placed
    assert "waiting for the home position" in render(b.snapshot(0.0))
    b.observe(_home(), 0.1)
    b.observe(_own(0.0), 0.1)
    b.observe(_own(5000.0, src=dict(src_system=7, src_component=1)), 0.2)  # not our vehicle
    (row,) = b.rows(0.2)
    assert b.own is not None and b.own.north_m == pytest.approx(0.0, abs=0.5)
    assert row.range_m == pytest.approx(2000.0 - 0.2 * 40.0 - 0.1 * 20.0, abs=1.0)  # re-placed once home came


def test_radar_obstacles_are_placed_about_home_with_a_two_fix_velocity() -> None:
    b = _board_in_flight()
    b.observe(ObstacleDistance3d(obstacle_id=7, x_m=1000.0, y_m=100.0, z_m=-100.0, **AP), 0.0)
    b.observe(ObstacleDistance3d(obstacle_id=7, x_m=990.0, y_m=100.0, z_m=-100.0, **AP), 1.0)
    b.observe(ObstacleDistance3d(obstacle_id=8, frame=8, x_m=1.0, y_m=1.0, z_m=1.0, **AP), 1.0)  # unknown frame
    (row,) = b.rows(1.0)
    assert row.label == "R7" and row.speed_mps == pytest.approx(10.0) and row.course_deg == pytest.approx(180.0)
    assert row.range_m == pytest.approx(((990.0 - 20.0) ** 2 + 100.0**2) ** 0.5, abs=1.0)


def test_header_shows_vehicle_companion_mission_and_recent_texts() -> None:
    b = StatusBoard(url="udpout:127.0.0.1:14555")
    assert "waiting for an autopilot heartbeat" in render(b.snapshot(0.0))
    assert "companion: not seen" in render(b.snapshot(0.0))
    b.observe(_hb(), 0.0)
    b.observe(Heartbeat(type=codec.MAV_TYPE_ONBOARD_CONTROLLER, autopilot=codec.MAV_AUTOPILOT_INVALID, **COMPANION), 0.0)
    b.observe(_home(), 0.0)
    b.observe(_own(100.0), 0.0)
    b.observe(MissionCurrent(seq=2, total=3, **AP), 0.0)
    for k in range(7):
        b.observe(Statustext(severity=4, text=f"AVOID: right for A1B2C3 #{k}", **COMPANION), 0.0)
    text = render(b.snapshot(1.0))
    assert "ArduPilot" in text and "link OK" in text and "companion: online" in text
    assert "mission item 2/3" in text and "alt 100 m" in text and "(no traffic)" in text
    assert "companion WARN: AVOID: right for A1B2C3 #6" in text and "#1" not in text  # last 5 only
    # The vehicle goes silent: the header says so.
    assert "link LOST" in render(b.snapshot(6.0))


def test_sub_command_connect_does_not_clobber_the_global_flag() -> None:
    p = build_parser()
    assert p.parse_args(["--connect", "tcp:127.0.0.1:5760", "status"]).connect == "tcp:127.0.0.1:5760"
    assert p.parse_args(["status", "--connect", "udpout:127.0.0.1:14555"]).connect == "udpout:127.0.0.1:14555"


@pytest.mark.parametrize(("argv", "rc", "needle"), [
    (["status", "--interval", "0"], 2, "--interval must be > 0"),
    (["status", "--system-id", "0"], 2, "--system-id must be 1..255"),
    (["status", "--connect", "udpx:1"], 1, "bad URL 'udpx:1'"),
    (["--config", "/nonexistent.yaml", "status"], 1, "/nonexistent.yaml"),
])
def test_cli_errors_are_one_line(argv: list[str], rc: int, needle: str) -> None:
    p = subprocess.run([sys.executable, "-m", "companion", *argv], capture_output=True, text=True, cwd=ROOT, timeout=30)
    assert p.returncode == rc, p.stderr
    assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_no_vehicle_yet_prints_a_waiting_screen_and_exits_after_count() -> None:
    p = subprocess.run([sys.executable, "-m", "companion", "status", "--connect", "udpin:127.0.0.1:0",
                        "--interval", "0.2", "--count", "2", "--passive"],
                       capture_output=True, text=True, cwd=ROOT, timeout=30)
    assert p.returncode == 0, p.stderr
    assert p.stdout.count("vehicle: waiting for an autopilot heartbeat") == 2
    assert "\x1b[" not in p.stdout  # not a terminal: no screen clearing
