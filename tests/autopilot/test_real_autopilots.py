"""The companion against real autopilots: ArduPilot Plane and Copter SITL, PX4 SIH quad and
plane. One SITL per flight, a straight mission in AUTO, ADS-B intruders injected through the
autopilot on a collision course (zero miss distance without avoidance), the real ``companion``
process with its preset and safety.radius_m 100. Judged on the autopilot's own positions.

Skips (one line) where the SITL binaries are absent: ARDUPILOT_SITL_DIR / PX4_SITL_DIR."""

from __future__ import annotations

import pytest

from tests.autopilot.encounter import GEOMETRIES

VEHICLES = ("arducopter", "arduplane", "px4quad", "px4plane")

pytestmark = pytest.mark.timeout(2400)  # waits for its flight in the pool; every flight is bounded itself


@pytest.mark.autopilot_flight(companion=True)
@pytest.mark.parametrize("geometry", GEOMETRIES)
@pytest.mark.parametrize("vehicle", VEHICLES)
def test_companion_keeps_separation_and_restores(flight, vehicle: str, geometry: str) -> None:
    r = flight
    info = r.summary()
    assert r.companion_exit is None, f"the companion died: {info}"
    # Separation on the autopilot's own positions, from every intruder.
    for s in r.separations:
        assert not s.lost, f"inside {r.radius_m:.0f} m x {r.height_m:.0f} m of {s.icao:06X}: {info}"
    # The avoidance reached the vehicle, first time, and the autopilot did not complain.
    assert r.uploads(), f"no avoidance upload: {info}"
    assert not r.failed_uploads(), f"failed uploads {r.failed_uploads()}: {info}"
    first_change = next(e for e in r.events if e.get("type") in ("upload", "error") and
                        (e["type"] == "upload" or "upload" in str(e.get("what", ""))))
    assert first_change["type"] == "upload", info
    assert not r.protocol_complaints(), f"autopilot STATUSTEXT {r.protocol_complaints()}: {info}"
    # The operator's mission is back on the vehicle and was flown to the end.
    ok, why = r.mission_restored()
    assert ok, f"operator mission not restored ({why}): {info}"
    assert r.restores(), info
    assert r.completed, f"mission not completed: {info}"


@pytest.mark.autopilot_flight(companion=False)
@pytest.mark.parametrize("geometry", ["head_on"])
@pytest.mark.parametrize("vehicle", VEHICLES)
def test_without_companion_the_encounter_is_a_real_conflict(flight, vehicle: str, geometry: str) -> None:
    """So that a pass above means something: the same placement, no companion, loses separation."""
    r = flight
    assert r.separations and all(s.lost for s in r.separations), r.summary()
    assert min(s.min_horizontal_m for s in r.separations) < r.radius_m / 2, r.summary()


@pytest.mark.autopilot_flight(companion=True)
@pytest.mark.parametrize("geometry", ["head_on"])
@pytest.mark.parametrize("vehicle", VEHICLES)
def test_preset_cruise_is_the_autopilots(flight, vehicle: str, geometry: str) -> None:
    """The preset's cruise speed is what the autopilot flies (its WPNAV_SPEED, AIRSPEED_CRUISE,
    MPC_XY_CRUISE or FW_AIRSPD_TRIM, read back from the SITL during the head-on flight)."""
    from tests.autopilot.flight import VEHICLES as PROFILES, preset_config

    cfg = preset_config(PROFILES[vehicle])
    assert cfg["vehicle"]["cruise_speed_mps"] == pytest.approx(flight.cruise_mps), (PROFILES[vehicle].preset, flight.cruise_mps)
