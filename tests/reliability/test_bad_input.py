"""Bad input that is not a link fault: hostile ADS-B and radar reports, through the pure
conversion and the tracker and through the running service; fuzzed config and scenario YAML."""

from __future__ import annotations

import asyncio
import copy
import math
import random
from pathlib import Path
from typing import Any

import pytest
import yaml

from companion.mavlink.codec import AdsbVehicle, ObstacleDistance3d
from companion.config import ConfigError, CompanionConfig, TrackingConfig, config_to_dict, load_config
from companion.core.geo import GeoOrigin
from companion.core.tracking import TWIN_BIT, Tracker
from companion.mavlink.traffic_reports import Refused, adsb_to_report, radar_to_report
from tests.fakes.vehicle import FakeVehicle, adsb_at
from tests.fakes.service import service_config, start_service

HOME = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0)
OWN_ICAO = 0xC0FFEE


def good(**kw: Any) -> AdsbVehicle:
    base = dict(icao_address=0xA1B2C3, lat_deg=47.41, lon_deg=8.5456, altitude_type=1, alt_m=588.0,
                heading_deg=180.0, hor_velocity_mps=40.0, ver_velocity_mps=0.0, callsign="OK1", flags=0x0F)
    base.update(kw)
    return AdsbVehicle(**base)


# (message, where it must be stopped: a Refused reason or a tracker counter)
BAD_ADSB = [
    (good(lat_deg=math.nan), "adsb_non_finite"),
    (good(alt_m=math.inf), "adsb_non_finite"),
    (good(hor_velocity_mps=-math.inf), "adsb_non_finite"),
    (good(lat_deg=91.0), "adsb_out_of_range"),
    (good(lon_deg=-180.5), "adsb_out_of_range"),
    (good(lat_deg=214.7483647), "adsb_out_of_range"),  # INT32_MAX degE7 on the wire
    (good(alt_m=1e6), "rejected_range"),
    (good(alt_m=-1e6), "rejected_range"),
    (good(lat_deg=-47.4), "rejected_range"),  # the other side of the planet
    (good(hor_velocity_mps=655.35), "rejected_speed"),  # UINT16_MAX cm/s
    (good(ver_velocity_mps=-327.0, hor_velocity_mps=300.0), "rejected_speed"),
    (good(icao_address=0), "adsb_icao_zero"),
    (good(icao_address=0xFFFFFFFF), "adsb_icao_range"),
    (good(icao_address=OWN_ICAO), "own_echo"),
    (good(flags=0x0C), "adsb_invalid_flags"),  # no valid position
]


def stop_reason(msg: AdsbVehicle | ObstacleDistance3d, tracker: Tracker, now: float) -> str | None:
    rep = adsb_to_report(msg, HOME, now) if isinstance(msg, AdsbVehicle) else radar_to_report(msg, now)
    if isinstance(rep, Refused):
        return rep.reason
    before = dict(tracker.counters)
    if tracker.update(rep, now):
        return None
    return next(k for k, v in tracker.counters.items() if v != before[k])


@pytest.mark.parametrize("msg, where", BAD_ADSB, ids=[w for _, w in BAD_ADSB])
def test_hostile_adsb_is_stopped_with_a_named_reason(msg: AdsbVehicle, where: str) -> None:
    tr = Tracker(TrackingConfig(own_icao=OWN_ICAO))
    assert stop_reason(msg, tr, 1.0) == where
    assert len(tr) == 0


def test_empty_callsign_and_radar_frames() -> None:
    tr = Tracker(TrackingConfig())
    assert stop_reason(good(callsign=""), tr, 1.0) is None and len(tr) == 1
    for frame in (0, 8, 12, 255):
        assert stop_reason(ObstacleDistance3d(frame=frame, obstacle_id=3, x_m=1.0, y_m=1.0, z_m=-10.0), tr, 1.0) \
            == "radar_unknown_frame"
    for bad in (math.nan, math.inf):
        assert stop_reason(ObstacleDistance3d(frame=1, obstacle_id=3, x_m=bad, y_m=1.0, z_m=-10.0), tr, 1.0) \
            == "radar_non_finite"
    assert stop_reason(ObstacleDistance3d(frame=1, obstacle_id=3, x_m=5e6, y_m=0.0, z_m=-10.0), tr, 1.0) \
        == "rejected_range"


def test_duplicate_icao_from_two_places_keeps_both() -> None:
    tr = Tracker(TrackingConfig())
    for k in range(6):
        t = float(k)
        far = k % 2 == 0
        assert stop_reason(good(lat_deg=47.45 if far else 47.40, heading_deg=180.0), tr, t) in (None, "rejected_jump")
    ts = tr.predict(5.0)
    assert len(ts) == 2 and ts.index_of(0xA1B2C3 | TWIN_BIT) is not None


def test_service_counts_and_survives_hostile_traffic_on_the_wire(tmp_path: Path) -> None:
    """What can be encoded on the wire goes through the real link and service: every message
    is refused with a counter; nothing becomes a track; the service keeps deciding."""
    wire = [(m, w) for m, w in BAD_ADSB if all(math.isfinite(x) for x in (m.lat_deg, m.alt_m, m.hor_velocity_mps))
            and abs(m.lat_deg) <= 214.75 and m.hor_velocity_mps >= 0 and abs(m.lon_deg) <= 180.5]

    async def go() -> None:
        v = FakeVehicle(speedup=2.0)
        await v.start()
        cfg = service_config(tmp_path, tracking={"own_icao": OWN_ICAO})
        run = await start_service(cfg, v, tmp_path)
        svc = run.service
        try:
            for _ in range(3):
                for m, _w in wire:
                    v.send(m)
                for frame in (0, 9):
                    v.send(ObstacleDistance3d(frame=frame, obstacle_id=4, x_m=100.0, y_m=0.0, z_m=-100.0))
                v.send(ObstacleDistance3d(frame=1, obstacle_id=5, x_m=math.nan, y_m=0.0, z_m=-100.0))
                await asyncio.sleep(0.3)
            cycles = svc.counters.cycles
            await run.wait_for(lambda: svc.counters.cycles > cycles + 1, 5.0, "more cycles")
            assert len(svc.core.tracker) == 0
            stopped = {**svc.counters.extra, **svc.core.tracker.counters}
            for _m, w in wire:
                assert stopped.get(w, 0) >= 1, (w, stopped)
            assert svc.counters.unknown_radar_frames >= 6 and stopped["radar_non_finite"] >= 3
            assert svc.counters.internal_errors == 0
        finally:
            assert await run.stop() == 0
            v.close()

    asyncio.run(go())


# ------------------------------------------------------------------------------- config fuzz

NASTY = [None, "", "x", -1, 0, -1e308, 1e308, 10**400, True, [], [1, "a"], {}, {"k": 1}, "1e5", math.nan]


def mutate(doc: Any, rng: random.Random) -> Any:
    doc = copy.deepcopy(doc)
    sections = list(doc)
    r = rng.random()
    if r < 0.1:
        return rng.choice([[], "config", 42, None, [doc]])  # not a mapping at all
    sec = rng.choice(sections)
    if r < 0.2:
        doc[sec] = rng.choice(NASTY)  # a whole section of the wrong type, or missing (null)
        return doc
    if r < 0.3:
        doc[rng.choice(["surprise", sec + "x", 7])] = {"a": 1}  # unknown section
        return doc
    if not isinstance(doc[sec], dict) or not doc[sec]:
        return doc
    key = rng.choice(list(doc[sec]))
    if r < 0.4:
        doc[sec][key + "_typo"] = doc[sec].pop(key)
    else:
        doc[sec][key] = rng.choice(NASTY)
    return doc


def test_fuzzed_config_files_give_one_line_errors_naming_the_key(tmp_path: Path) -> None:
    rng = random.Random(5)
    base = config_to_dict(CompanionConfig())
    path = tmp_path / "fuzzed.yaml"
    errors = accepted = 0
    for i in range(400):
        doc = mutate(base, rng)
        text = yaml.safe_dump(doc) if rng.random() < 0.95 else "mavlink: {connect: [\n\t\x00"
        path.write_text(text.replace(".nan", ".nan"))
        try:
            load_config(path)
            accepted += 1
        except ConfigError as exc:
            errors += 1
            msg = str(exc)
            assert "\n" not in msg and msg.startswith(str(path)), msg
            assert exc.key or "YAML" in msg or "mapping" in msg, msg
        # Anything else (TypeError, OverflowError, RecursionError...) fails the test here.
    print(f"\nconfig fuzz: {errors} one-line errors naming the key, {accepted} accepted, of 400 files")
    assert errors > 250


def test_fuzzed_scenario_files_give_one_line_errors_naming_the_key(tmp_path: Path) -> None:
    from sim_vehicle.scenario import load_scenario

    src = Path(__file__).resolve().parents[2] / "config" / "scenarios" / "head_on.yaml"
    base = yaml.safe_load(src.read_text())
    rng = random.Random(6)
    path = tmp_path / "scenario.yaml"
    errors = 0
    for _ in range(300):
        doc = mutate(base, rng)
        path.write_text(yaml.safe_dump(doc))
        try:
            load_scenario(path)
        except ConfigError as exc:
            errors += 1
            assert "\n" not in str(exc) and path.name in str(exc) and exc.key, str(exc)
    print(f"\nscenario fuzz: {errors} one-line errors of 300 files")
    assert errors > 150


def test_scalar_conversion_matches_geo() -> None:
    from companion.core.geo import geodetic_to_local
    from companion.mavlink.traffic_reports import local_from_geodetic

    rng = random.Random(3)
    for _ in range(200):
        lat, lon, alt = HOME.lat_deg + rng.uniform(-1, 1), rng.uniform(-180, 180), rng.uniform(-500, 20000)
        assert local_from_geodetic(HOME, lat, lon, alt) == pytest.approx(geodetic_to_local(HOME, lat, lon, alt),
                                                                          rel=1e-12, abs=1e-6)
