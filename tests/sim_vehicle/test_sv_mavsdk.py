"""A real third-party client: MAVSDK (C++ core, v4 native binding) downloads and uploads the
mission with MissionRaw and receives the scenario's ADS-B traffic through Transponder."""

from __future__ import annotations

import json
import time

import pytest

from companion.core.geo import geodetic_to_local, local_to_geodetic
from sim_vehicle.mission_store import scenario_mission_items, stored_form
from sim_vehicle.scenario import load_scenario
from sv_helpers import SCENARIOS, SimProcess

mavsdk = pytest.importorskip("mavsdk")
if not hasattr(mavsdk, "Mavsdk"):  # MAVSDK < 4 is a gRPC client with a different API
    pytest.skip("needs the MAVSDK 4 native binding", allow_module_level=True)
pytestmark = pytest.mark.timeout(60)


def test_mavsdk_mission_raw_and_transponder(tmp_path):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
    from mavsdk.plugins.transponder import Transponder

    sc = load_scenario(SCENARIOS / "demo.yaml")
    summary = tmp_path / "s.json"
    sim = SimProcess(SCENARIOS / "demo.yaml", "--summary", str(summary), speedup=5)
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        m.add_any_connection(f"udpout://127.0.0.1:{sim.port}")
        system = m.first_autopilot(10.0)
        assert system is not None, "MAVSDK did not discover the sim as an autopilot"
        mr = MissionRaw(system)
        got = mr.download_mission()
        want = scenario_mission_items(sc, "ardupilot")
        assert [(g.seq, g.command, g.frame, g.x, g.y, g.z) for g in got] == [
            (w.seq, w.command, w.frame, round(w.lat_deg * 1e7), round(w.lon_deg * 1e7), w.alt_m)
        for w in (stored_form(x, "ardupilot") for x in want)]

        seen: dict[int, object] = {}
        tr = Transponder(system)
        tr.subscribe_transponder(lambda v, _ud=None: seen.setdefault(v.icao_address, v))
        adsb_ids = {t.id for t in sc.traffic if t.sensor == "adsb"}
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not adsb_ids <= set(seen):
            time.sleep(0.1)
        assert adsb_ids <= set(seen)
        head = seen[0xD00001]
        assert head.callsign == "HEAD1" and head.horizontal_velocity_m_s == pytest.approx(25.0)
        n, e, alt = geodetic_to_local(sc.origin, head.latitude_deg, head.longitude_deg, head.absolute_altitude_m)
        assert abs(e - 30) < 15 and abs(alt - 100) < 10 and 1500 < n < 3300

        def item(seq, north, east, frame=6, current=0):
            lat, lon, _ = local_to_geodetic(sc.origin, north, east, 100)
            return MissionItem(seq=seq, frame=frame, command=16, current=current, autocontinue=1, param1=0, param2=0,
                               param3=0, param4=0, x=round(lat * 1e7), y=round(lon * 1e7), z=100.0, mission_type=0)

        new = [item(0, 0, 0, frame=0, current=1), item(1, 0, 0), item(2, 800, 600), item(3, 2000, 600)]
        mr.upload_mission(new)
        back = mr.download_mission()
        assert [(b.seq, b.x, b.y) for b in back[1:]] == [(n_.seq, n_.x, n_.y) for n_ in new[1:]]
        mr.set_current_mission_item(2)
    finally:
        m.destroy()
        rc, out, err = sim.stop()
    assert rc == 0, err
    s = json.loads(summary.read_text())
    assert s["mission_uploads"] == 1 and len(s["final_mission"]) == 4
