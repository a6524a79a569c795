"""``VehicleLink.aclose`` and every mission CLI return promptly whatever the vehicle does.

The bug: ``companion mission download`` against a freshly booted ArduPilot (empty mission)
printed "downloaded 0 items" and never exited. ``aclose`` cancelled the monitor task, which was
in ``asyncio.wait_for(sub.get(), t)``; on Python 3.11 a heartbeat arriving in the same loop
iteration makes ``wait_for`` return it instead of raising, the cancellation is lost, the loop
goes on, and ``await task`` waits forever."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import pytest

from companion.config import MavlinkConfig
from companion.mavlink.messages import Heartbeat
from companion.runtime.bus import Bus
from companion.runtime.vehicle_link import VehicleLink
from tests.fakes.vehicle import FakeVehicle

HB = Heartbeat(type=1, autopilot=3, src_system=1, src_component=1)
ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("order", ["publish_then_close", "close_then_publish", "publish_soon_then_close",
                                   "close_then_publish_soon"])
def test_aclose_returns_when_a_heartbeat_arrives_in_the_same_iteration(order):
    async def go() -> bool:
        link = VehicleLink(MavlinkConfig(connect="udpin:127.0.0.1:0"))
        await link.open()
        link.bus.publish(HB)  # discovered: the monitor now waits with a timeout
        await asyncio.sleep(0.01)
        assert link.vehicle is not None
        loop = asyncio.get_running_loop()
        if order == "publish_then_close":
            link.bus.publish(HB)
            t = loop.create_task(link.aclose())
        elif order == "close_then_publish":
            t = loop.create_task(link.aclose())
            link.bus.publish(HB)
        elif order == "publish_soon_then_close":
            loop.call_soon(link.bus.publish, HB)
            t = loop.create_task(link.aclose())
        else:
            t = loop.create_task(link.aclose())
            loop.call_soon(link.bus.publish, HB)
        done, _ = await asyncio.wait({t}, timeout=5.0)  # a liveness bound, not a speed test
        return bool(done)

    assert asyncio.run(go()), "aclose hung"


def test_get_within_propagates_cancellation_and_keeps_the_message():
    async def go() -> None:
        bus = Bus()
        sub = bus.subscribe([Heartbeat])
        task = asyncio.get_running_loop().create_task(sub.get_within(10.0))
        await asyncio.sleep(0)
        bus.publish(HB)  # arrives in the same iteration as the cancel
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        assert await sub.get_within(0.0) == HB  # nothing lost
        assert await sub.get_within(0.0) is None  # timeout: None, not an exception
        sub.close()
        with pytest.raises(EOFError):
            await sub.get_within(1.0)

    asyncio.run(go())


def test_mission_download_of_an_empty_mission_exits_in_seconds(tmp_path):
    async def go() -> tuple[int | None, str, str]:
        v = FakeVehicle()
        v.ap.mission = []  # a freshly booted ArduPilot answers MISSION_COUNT 0
        port = await v.start()
        try:
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "companion", "mission", "download", "--connect", f"udpout:127.0.0.1:{port}",
                "--out", str(tmp_path / "m.txt"), "--wait-s", "10",
                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, cwd=ROOT)
            try:
                out, err = await asyncio.wait_for(proc.communicate(), 30.0)
            except TimeoutError:
                proc.kill()
                await proc.wait()
                return None, "", "did not exit within 30 s"
            return proc.returncode, out.decode(), err.decode()
        finally:
            v.close()

    rc, out, err = asyncio.run(go())
    assert rc == 0, err
    assert "downloaded 0 items" in out
    assert (tmp_path / "m.txt").read_text().startswith("QGC WPL 110")
