"""The mission protocol client against real ArduPilot 4.7 and PX4 1.16 SITL: the wire
behaviours the write plan relies on (docs/mission_protocol.md), checked on the autopilots
themselves. Skipped with a one-line reason when the SITL binaries are absent
(``ARDUPILOT_SITL_DIR`` / ``PX4_SITL_DIR``)."""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from companion.config import MavlinkConfig
from companion.core.model import MissionItem
from companion.mavlink.messages import MissionAck, MissionCurrent, MissionWritePartialList, Statustext
from companion.mavlink.mission_protocol import (
    DownloadTransfer,
    Flavour,
    MissionError,
    Timing,
    UploadAndVerify,
    UploadTransfer,
    compare_missions,
)
from companion.runtime.vehicle_link import VehicleLink, run_transfer
from tests.autopilot import sitl

pytestmark = pytest.mark.timeout(240)
TIMING = Timing(step_timeout_s=1.5, max_retries=5)
HOME_AP = (-35.363261, 149.165230, 584.0)
HOME_PX4 = (47.397742, 8.545594, 488.0)


def wp(seq: int, lat: float, lon: float, alt: float, frame: int = 6, **kw) -> MissionItem:
    return MissionItem(seq=seq, lat_deg=lat, lon_deg=lon, alt_m=alt, frame=frame, **kw)


def renumber(items: list[MissionItem]) -> list[MissionItem]:
    return [replace(it, seq=i) for i, it in enumerate(items)]


async def _wait_ready(link: VehicleLink, deadline_s: float) -> None:
    """Until ArduPilot's mission store takes an upload: right after boot it answers
    MISSION_COUNT with NO_SPACE (and downloads 0 items) until its EKF has an origin."""
    peer = link.peer()
    last: Exception | None = None
    while time.monotonic() < deadline_s:
        try:
            await run_transfer(link, UploadTransfer([wp(0, *HOME_AP, frame=0)], peer, Timing(step_timeout_s=1.0, max_retries=1)))
            return
        except MissionError as exc:
            last = exc
            await asyncio.sleep(2.0)
    raise AssertionError(f"ArduPilot never accepted a mission: {last}")


@pytest.mark.skipif(sitl.ardupilot_dir() is None, reason="ArduPilot SITL not found: set ARDUPILOT_SITL_DIR")
def test_ardupilot_partial_writes_frames_and_truncation_on_the_real_autopilot(tmp_path: Path) -> None:
    reserved = sitl.reserve_udp_port()
    port = reserved.port
    proc, _ = sitl.start_ardupilot("plane", tmp_path, gcs_port=port, companion_port=None, home=HOME_AP, speedup=5)
    texts: list[str] = []

    async def go() -> None:
        reserved.release()  # the link binds it now
        async with VehicleLink(MavlinkConfig(connect=f"udpin:127.0.0.1:{port}"), url=f"udpin:127.0.0.1:{port}") as link:
            tsub = link.bus.subscribe([Statustext], maxsize=1000)
            await link.wait_for_vehicle(60.0)
            assert link.vehicle.flavour is Flavour.ARDUPILOT
            await _wait_ready(link, time.monotonic() + 90.0)
            peer = link.peer()
            home = wp(0, *HOME_AP, frame=0)
            # 80.2 and 34.94 m come back a cm lower (AP_Mission truncates float32 z * 100 to cm):
            # still the same items by meaning (mission_protocol.alt_tolerance_m).
            operator = renumber([home, wp(0, -35.3612, 149.1652, 80.2, command=22, param1=15.0),
                                 wp(0, -35.3502592, 149.1678704, 34.94),
                                 MissionItem(seq=0, command=178, frame=2, param1=0.0, param2=15.0, param3=-1.0),
                                 wp(0, -35.3472, 149.1708, 100), wp(0, -35.3452, 149.1758, 100)])
            t = UploadAndVerify(operator, peer, TIMING)  # nothing known about the vehicle: a full upload
            await run_transfer(link, t)
            assert t.result.plan.full
            got = (await run_transfer(link, DownloadTransfer(peer, TIMING))).items
            # ArduPilot reports 6 as 3 and the speed change in frame 0: the same mission by meaning.
            assert [it.frame for it in got[1:]] == [3, 3, 0, 3, 3]
            assert compare_missions(operator, got, flavour=Flavour.ARDUPILOT) is None
            assert round(got[1].alt_m, 4) == 80.19 and round(got[2].alt_m, 4) == 34.93

            # An avoidance spliced in at item 4 while "flying" 4: two inserted waypoints.
            avoid = renumber(operator[:4] + [wp(0, -35.3490001, 149.1690001, 152.65),
                                             wp(0, -35.3480001, 149.1700001, 71.27)] + operator[4:])
            t = UploadAndVerify(avoid, peer, TIMING, current_seq=4, last_known_good=got, restore_current_seq=4)
            await run_transfer(link, t)
            plan = t.result.plan
            assert not plan.full and plan.spans[-1] == (4, 4) and all(s > 4 for s, _ in plan.spans[:-1])
            got2 = (await run_transfer(link, DownloadTransfer(peer, TIMING))).items
            assert compare_missions(avoid, got2, flavour=Flavour.ARDUPILOT) is None
            cur = link.bus.latest(MissionCurrent)
            assert cur is not None

            # The operator's mission back, shorter, while "flying" 7 (beyond its end).
            r = UploadAndVerify(operator, peer, TIMING, current_seq=4, last_known_good=got2, vehicle_current_seq=7)
            await run_transfer(link, r)
            assert r.result.plan.truncate and "truncate" in r.phases_log
            assert r.phases_log.index("set current") < r.phases_log.index("truncate")
            got3 = (await run_transfer(link, DownloadTransfer(peer, TIMING))).items
            assert compare_missions(operator, got3, flavour=Flavour.ARDUPILOT) is None

            # A partial write ending beyond the count is refused with MAV_MISSION_ERROR.
            asub = link.bus.subscribe([MissionAck], maxsize=16)
            link.send(MissionWritePartialList(target_system=peer.target_system, target_component=peer.target_component,
                                              start_index=len(got3) + 1, end_index=len(got3) + 2))
            ack = await asub.get_within(5.0)
            assert ack is not None and ack.type == 1
            texts.extend(m.text for m in tsub.drain())

    try:
        asyncio.run(go())
    finally:
        proc.stop()
    assert not any("GCS should send MISSION_ITEM_INT" in s for s in texts), texts


@pytest.mark.skipif(sitl.px4_dir() is None, reason="PX4 SITL not found: set PX4_SITL_DIR")
def test_px4_frames_current_flag_nan_params_and_longer_frames_on_the_real_autopilot(tmp_path: Path) -> None:
    proc, n = sitl.start_px4("quad", tmp_path, home=HOME_PX4, speed_factor=1)
    url = f"udpin:127.0.0.1:{14540 + n}"

    async def go() -> None:
        async with VehicleLink(MavlinkConfig(connect=url), url=url) as link:
            await link.wait_for_vehicle(60.0)
            assert link.vehicle.flavour is Flavour.PX4
            peer = link.peer()
            first = await run_transfer(link, DownloadTransfer(peer, TIMING))  # MISSION_COUNT is 9 bytes here
            assert first.items == ()
            mission = renumber([wp(0, 47.398, 8.5456, 30, frame=3, command=22, param4=math.nan),
                                wp(0, 47.399, 8.5466, 80.2, frame=3, param4=math.nan),
                                MissionItem(seq=0, command=178, frame=6, param1=1.0, param2=8.0, param3=-1.0),
                                wp(0, 47.400, 8.5476, 40, param4=math.nan)])
            t = UploadAndVerify(mission, peer, TIMING, current_seq=1)
            await run_transfer(link, t)
            got = (await run_transfer(link, DownloadTransfer(peer, TIMING))).items
            assert compare_missions(mission, got, flavour=Flavour.PX4) is None
            assert got[2].frame == 2  # positionless: MAV_FRAME_MISSION, or PX4 refuses the upload
            assert math.isnan(got[1].param4) and got[1].current == 1
            assert got[1].alt_m == float(np.float32(80.2))  # PX4 keeps the float32 (ArduPilot: a cm lower)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                cur = link.bus.latest(MissionCurrent)
                if cur is not None and cur.total == 4:
                    break
                await asyncio.sleep(0.2)
            assert cur is not None and cur.total == 4 and cur.seq == 1  # a 10-byte MISSION_CURRENT decoded

    try:
        asyncio.run(go())
    finally:
        proc.stop()
