"""Bus.publish_many / Subscription.put_many / get_batch: the batched ingest path leaves every
subscriber exactly where one publish / one get per message would."""

from __future__ import annotations

import asyncio

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.mavlink.codec import AdsbVehicle, Heartbeat, ObstacleDistance3d
from companion.runtime.bus import Bus

KINDS = (AdsbVehicle, Heartbeat, ObstacleDistance3d)


def _msg(kind: int, k: int) -> object:
    if kind == 0:
        return AdsbVehicle(icao_address=k + 1, lat_deg=0.0, lon_deg=0.0)
    if kind == 1:
        return Heartbeat(type=1, autopilot=k % 5)
    return ObstacleDistance3d(obstacle_id=k, x_m=0.0, y_m=0.0, z_m=0.0)


def _bus(specs: list[tuple[int, int | None]]) -> tuple[Bus, list]:
    bus = Bus()
    subs = [bus.subscribe(None if kinds is None else [KINDS[kinds]], maxsize=size) for size, kinds in specs]
    return bus, subs


@settings(max_examples=100, deadline=None)
@given(st.lists(st.lists(st.integers(0, 2), max_size=30), max_size=8),
       st.lists(st.tuples(st.integers(1, 12), st.one_of(st.none(), st.integers(0, 2))), min_size=1, max_size=4))
def test_publish_many_is_publish_in_turn(batches: list[list[int]], specs: list[tuple[int, int | None]]) -> None:
    one, subs_one = _bus(specs)
    many, subs_many = _bus(specs)
    k = 0
    for b in batches:
        msgs = [_msg(kind, k + j) for j, kind in enumerate(b)]
        k += len(b)
        for m in msgs:
            one.publish(m)
        many.publish_many(msgs)
        assert [(list(s._q), s.drops) for s in subs_one] == [(list(s._q), s.drops) for s in subs_many]
    assert one.published == many.published
    assert all(one.latest(kind) == many.latest(kind) for kind in KINDS)


def test_get_batch_takes_what_is_queued_up_to_the_limit_in_order() -> None:
    async def main() -> None:
        bus = Bus()
        sub = bus.subscribe([AdsbVehicle], maxsize=100)
        bus.publish_many([_msg(0, k) for k in range(5)])
        first = await sub.get_batch(3)
        rest = await sub.get_batch(10)
        assert [m.icao_address for m in first + rest] == [1, 2, 3, 4, 5] and sub.delivered == 5
        waiter = asyncio.ensure_future(sub.get_batch(10))
        await asyncio.sleep(0)
        assert not waiter.done()
        bus.publish(_msg(0, 9))
        assert [m.icao_address for m in await waiter] == [10]
        sub.close()
        with pytest.raises(EOFError):
            await sub.get_batch(10)

    asyncio.run(main())


def test_get_batch_cancelled_while_waiting_loses_nothing() -> None:
    async def main() -> None:
        bus = Bus()
        sub = bus.subscribe(None, maxsize=10)
        waiter = asyncio.ensure_future(sub.get_batch(10))
        await asyncio.sleep(0)
        waiter.cancel()
        with pytest.raises(asyncio.CancelledError):
            await waiter
        bus.publish(_msg(1, 0))
        assert len(await sub.get_batch(10)) == 1

    asyncio.run(main())
