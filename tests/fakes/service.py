"""Run the real CompanionService in-process against a FakeVehicle (both on loopback UDP)."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from companion.config import config_from_dict
from companion.mavlink.mission_protocol import DownloadTransfer, MissionError, Timing
from companion.core.model import MissionItem
from companion.runtime.service import CompanionService
from companion.runtime.vehicle_link import VehicleLink, run_transfer
from tests.fakes.vehicle import FakeVehicle

FAST_MISSION = {"step_timeout_s": 0.3, "max_retries": 3}


def service_config(tmp: Path, **sections: dict[str, Any]) -> Any:
    data: dict[str, Any] = {"mission": {"state_file": str(tmp / "state.json"), **FAST_MISSION},
                            "mavlink": {"heartbeat_timeout_s": 1.5}, "logging": {"level": "INFO"}}
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return config_from_dict(data)


class ServiceRun:
    """A started service task; ``events()`` reads its event file."""

    def __init__(self, service: CompanionService, task: asyncio.Task[int], stop: asyncio.Event, events: Path) -> None:
        self.service, self.task, self.stop_event, self.events_path = service, task, stop, events

    def events(self) -> list[dict[str, Any]]:
        if not self.events_path.exists():
            return []
        return [json.loads(line) for line in self.events_path.read_text().splitlines() if line.strip()]

    def kinds(self) -> list[str]:
        return [e["type"] for e in self.events()]

    async def wait_for(self, pred: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not pred():
            if self.task.done():
                raise AssertionError(f"service exited ({self.task.result()}) while waiting for {what}")
            if time.monotonic() > deadline:
                raise AssertionError(f"no {what} within {timeout_s} s; events: {self.kinds()}; "
                                     f"counters: {self.service.counters}")
            await asyncio.sleep(0.05)

    async def wait_event(self, kind: str, timeout_s: float) -> dict[str, Any]:
        await self.wait_for(lambda: kind in self.kinds(), timeout_s, f"{kind!r} event")
        return next(e for e in self.events() if e["type"] == kind)

    async def stop(self, timeout_s: float = 30.0) -> int:
        self.stop_event.set()
        return await asyncio.wait_for(self.task, timeout_s)


async def start_service(cfg: Any, vehicle: FakeVehicle, tmp: Path, *, port: int | None = None) -> ServiceRun:
    events = tmp / "events.jsonl"
    svc = CompanionService(cfg, url=f"udpout:127.0.0.1:{port or vehicle.port}", events_path=str(events))
    stop = asyncio.Event()
    task = asyncio.get_running_loop().create_task(svc.run(stop))
    run = ServiceRun(svc, task, stop, events)
    await run.wait_for(lambda: svc.ready.is_set(), 20.0, "service ready")
    return run


async def download_clean(port: int, *, target_system: int = 1) -> list[MissionItem]:
    """What the vehicle really holds, read over a fresh, clean link.

    ``target_system`` is the vehicle's system id, named rather than discovered: tests that
    spray intact packets from other systems (a fuzzer's system 77 heartbeats reach every peer
    of the fake vehicle, this client included) must not have the download adopt one of them."""
    from companion.config import MavlinkConfig

    # A ground station's download can meet the companion's own transfer (ArduPilot denies a
    # download while an upload is open) or a loaded machine: like a ground station, try again
    # for longer than an open upload can last (ArduPilot cancels one after 8 s without progress:
    # a companion stopped mid-restore leaves one behind). What the vehicle holds is still
    # asserted by the caller. Component 190 (a GCS), so a sim held for the companion (component
    # 196) stays held.
    last: MissionError | None = None
    loop = asyncio.get_running_loop()
    deadline = loop.time() + 15.0
    for attempt in range(30):
        if attempt >= 5 and loop.time() > deadline:
            break
        async with VehicleLink(MavlinkConfig(system_id=250, component_id=190, heartbeat_timeout_s=3.0,
                                             target_system=target_system),
                               url=f"udpout:127.0.0.1:{port}") as link:
            await link.wait_for_vehicle(5.0)
            try:
                res = await run_transfer(link, DownloadTransfer(link.peer(), Timing(step_timeout_s=0.5, max_retries=5)))
            except MissionError as exc:
                last = exc
                await asyncio.sleep(1.0)
                continue
            return list(res.items)
    assert last is not None
    raise last
