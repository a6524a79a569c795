"""The mission client over real UDP sockets on loopback against the bundled sim, directly and
through a relay that drops 10-30 % of the datagrams in each direction (seeded)."""

from __future__ import annotations

import asyncio
from dataclasses import replace

import pytest

from companion.cli import main as companion_main
from companion.config import MavlinkConfig
from companion.mavlink.mission_file import read_mission_file
from companion.mavlink.mission_protocol import (
    DownloadTransfer,
    Flavour,
    MissionError,
    Timing,
    UploadAndVerify,
    compare_missions,
)
from companion.core.model import MissionItem
from companion.runtime.vehicle_link import VehicleLink, run_transfer
from tests.fakes.link import LossyRelay, SimProcess

# Short steps keep the tests quick; ten resends keep the budget per item (4.4 s) several times
# ArduPilot's 1 s re-request, as the defaults (1.5 s x 6) are. With five, 30 % loss each way
# exhausted an item's budget often enough that a failed upload *and* both restore attempts ran
# out of retries in 12 of 1,000 seeded runs against tests/fakes/autopilot; with ten, in none of
# 4,000 (71 of them restored the previous mission, the rest completed).
FAST = Timing(step_timeout_s=0.4, max_retries=10)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    s = SimProcess(tmp_path_factory.mktemp("sim"), speedup=5.0)
    yield s
    s.stop()


def cfg() -> MavlinkConfig:
    return MavlinkConfig(heartbeat_timeout_s=3.0)


async def download(url: str):
    async with VehicleLink(cfg(), url=url) as link:
        await link.wait_for_vehicle(5.0)
        return (await run_transfer(link, DownloadTransfer(link.peer(), FAST))).items, link.peer()


def new_mission(home: MissionItem, k: int, n: int = 5) -> list[MissionItem]:
    return [home] + [
        MissionItem(seq=i, lat_deg=47.40 + 0.01 * i + 0.001 * k, lon_deg=8.55 + 0.002 * k, alt_m=100.0 + 10 * i)
        for i in range(1, n + 1)
    ]


def test_discovery_flavour_and_round_trip_direct(sim):
    async def go():
        items, peer = await download(sim.url)
        assert peer.flavour is Flavour.ARDUPILOT and peer.target_component == 1
        assert len(items) == 4 and items[0].frame == 0  # home at seq 0 + 3 waypoints
        new = new_mission(items[0], 0)
        async with VehicleLink(cfg(), url=sim.url) as link:
            await link.wait_for_vehicle(5.0)
            res = await run_transfer(link, UploadAndVerify(new, link.peer(), FAST, current_seq=1,
                                                           last_known_good=items))
            assert res.current_seq == 1
        got, _ = await download(sim.url)
        assert compare_missions(new, got, flavour=Flavour.ARDUPILOT) is None

    asyncio.run(go())


@pytest.mark.parametrize("loss, seed", [(0.1, 1), (0.2, 2), (0.3, 3), (0.3, 4)])
def test_upload_over_lossy_relay_completes_or_restores(sim, loss, seed):
    async def go():
        before, _ = await download(sim.url)
        relay = LossyRelay(sim.port, loss_up=loss, loss_down=loss, seed=seed)
        port = await relay.start()
        new = new_mission(before[0], seed)
        outcome = None
        try:
            async with VehicleLink(cfg(), url=f"udpout:127.0.0.1:{port}") as link:
                await link.wait_for_vehicle(10.0)
                t = UploadAndVerify(new, link.peer(), FAST, current_seq=2, last_known_good=before)
                try:
                    await run_transfer(link, t)
                    outcome = "ok"
                except MissionError as exc:
                    outcome = "restored" if exc.restored else f"failed: {exc}"
        finally:
            relay.close()
        assert relay.dropped["up"] > 0 and relay.dropped["down"] > 0
        after, _ = await download(sim.url)  # clean link: what does the vehicle really hold?
        if outcome == "ok":
            assert compare_missions(new, after, flavour=Flavour.ARDUPILOT) is None
        else:
            assert outcome == "restored", outcome
            assert compare_missions(before, after, flavour=Flavour.ARDUPILOT) is None
        return outcome

    print(asyncio.run(go()))


MAVPROXY_WP = (
    # Written by hand from the QGC WPL 110 spec in MAVProxy's `wp save` layout: tab separated,
    # params %f, lat/lon %.8f, alt %f; home (frame 0, current 1) first.
    "QGC WPL 110\n"
    "0\t1\t0\t16\t0.000000\t0.000000\t0.000000\t0.000000\t47.39774200\t8.54559400\t488.000000\t1\n"
    "1\t0\t3\t16\t0.000000\t0.000000\t0.000000\t0.000000\t47.40500000\t8.54559400\t100.000000\t1\n"
    "2\t0\t3\t178\t0.000000\t18.000000\t-1.000000\t0.000000\t0.00000000\t0.00000000\t0.000000\t1\n"
    "3\t0\t3\t16\t0.000000\t0.000000\t0.000000\t0.000000\t47.41000000\t8.55000000\t120.000000\t1\n"
    "4\t0\t3\t16\t2.000000\t0.000000\t0.000000\t0.000000\t47.41500000\t8.56000000\t120.500000\t1\n"
)


def test_cli_upload_mavproxy_file_then_download_round_trips(sim, tmp_path, capsys):
    wp = tmp_path / "mavproxy.txt"
    wp.write_text(MAVPROXY_WP)
    assert companion_main(["mission", "upload", str(wp), "--connect", sim.url, "--current", "1"]) == 0
    out = tmp_path / "down.txt"
    assert companion_main(["mission", "download", "--connect", sim.url, "--out", str(out)]) == 0
    sent, got = read_mission_file(wp), read_mission_file(out)
    assert compare_missions(sent, got, flavour=Flavour.ARDUPILOT) is None
    assert "uploaded and verified 5 items" in capsys.readouterr().out


def test_cli_clear_then_download_leaves_only_home(sim, tmp_path):
    assert companion_main(["mission", "clear", "--connect", sim.url]) == 0
    out = tmp_path / "after_clear.txt"
    assert companion_main(["mission", "download", "--connect", sim.url, "--out", str(out)]) == 0
    assert len(read_mission_file(out)) <= 1


def test_cli_errors_are_one_line_with_exit_code_1(tmp_path, capsys):
    bad = tmp_path / "bad.txt"
    bad.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.0\t8.0\n")
    assert companion_main(["mission", "upload", str(bad), "--connect", "udpout:127.0.0.1:9"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{bad}:2: expected 12 fields" in err
    # nobody listening: no heartbeat within the timeout
    assert companion_main(["mission", "download", "--connect", "udpin:127.0.0.1:0", "--out",
                           str(tmp_path / "x.txt"), "--wait-s", "0.3"]) == 1
    err = capsys.readouterr().err
    assert "no heartbeat from an autopilot" in err and "within 0.3 s" in err
    assert not (tmp_path / "x.txt").exists()
    assert companion_main(["mission", "clear", "--connect", "udpx:1"]) == 1
    assert "bad URL 'udpx:1': expected udpin:HOST:PORT" in capsys.readouterr().err
