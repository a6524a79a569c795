"""Bus fan-out and drop accounting, vehicle discovery / link loss, QGC WPL 110 files, URLs."""

from __future__ import annotations

import asyncio
import math

import pytest

from companion.mavlink import codec
from companion.runtime.bus import Bus
from companion.mavlink.codec import GlobalPositionInt, Heartbeat, MissionAck
from companion.runtime.link import LinkError, parse_url
from companion.mavlink.mission_file import (
    MissionFileError,
    format_mission,
    parse_mission_text,
    read_mission_file,
    write_mission_file,
)
from companion.mavlink.mission_protocol import Flavour
from companion.core.model import MissionItem
from companion.mavlink.vehicle_state import HeartbeatSchedule, LinkEvent, LinkState, VehicleMonitor, our_heartbeat


def pos(i: int) -> GlobalPositionInt:
    return GlobalPositionInt(lat_deg=47.0, lon_deg=8.0, alt_amsl_m=float(i), relative_alt_m=0.0)


def test_bus_fans_out_and_slow_subscriber_drops_oldest_without_affecting_others():
    bus = Bus()
    slow = bus.subscribe(maxsize=10)
    fast = bus.subscribe(maxsize=1000)
    protocol = bus.subscribe([MissionAck], maxsize=4)
    for i in range(100):
        bus.publish(pos(i))
    bus.publish(MissionAck(target_system=1, target_component=196, type=0))
    assert slow.drops == 91 and len(slow) == 10
    assert [m.alt_amsl_m for m in slow.drain()[:9]] == [float(i) for i in range(91, 100)]
    assert fast.drops == 0 and len(fast) == 101
    assert protocol.drops == 0 and isinstance(protocol.get_nowait(), MissionAck)  # telemetry never crowds it out
    assert bus.latest(GlobalPositionInt).alt_amsl_m == 99.0 and bus.latest(Heartbeat) is None


def test_bus_get_waits_and_cancellation_loses_nothing():
    async def go():
        bus = Bus()
        sub = bus.subscribe()
        with pytest.raises(asyncio.TimeoutError):
            await asyncio.wait_for(sub.get(), 0.01)
        bus.publish(pos(1))
        assert (await sub.get()).alt_amsl_m == 1.0
        sub.close()
        assert bus.subscriber_count == 0
        bus.publish(pos(2))
        assert len(sub) == 0

    asyncio.run(go())


def hb(sys_id=1, comp=1, autopilot=codec.MAV_AUTOPILOT_ARDUPILOTMEGA, type_=1):
    return Heartbeat(src_system=sys_id, src_component=comp, type=type_, autopilot=autopilot)


def test_discovery_takes_first_autopilot_component_1_and_flavour():
    m = VehicleMonitor(heartbeat_timeout_s=5.0)
    assert m.on_message(hb(comp=196, autopilot=codec.MAV_AUTOPILOT_INVALID, type_=18), 0.0) == []  # a companion
    assert m.on_message(hb(sys_id=255, comp=190, type_=codec.MAV_TYPE_GCS), 0.0) == []  # a GCS
    assert m.on_message(hb(comp=1, autopilot=codec.MAV_AUTOPILOT_INVALID), 0.0) == []
    assert m.on_message(hb(sys_id=3, autopilot=codec.MAV_AUTOPILOT_PX4), 1.0) == [LinkEvent.DISCOVERED]
    assert m.vehicle.system_id == 3 and m.vehicle.flavour is Flavour.PX4
    assert m.on_message(hb(sys_id=4), 1.5) == []  # a second vehicle does not take over


def test_target_system_filter_and_other_flavour():
    m = VehicleMonitor(heartbeat_timeout_s=5.0, target_system=7)
    assert m.on_message(hb(sys_id=1), 0.0) == []
    assert m.on_message(hb(sys_id=7, autopilot=codec.MAV_AUTOPILOT_GENERIC), 0.0) == [LinkEvent.DISCOVERED]
    assert m.vehicle.flavour is Flavour.OTHER


def test_link_loss_and_recovery():
    m = VehicleMonitor(heartbeat_timeout_s=5.0)
    m.on_message(hb(), 0.0)
    m.on_message(hb(), 1.0)
    assert m.deadline == 6.0 and m.poll(5.9) == []
    assert m.poll(6.0) == [LinkEvent.LOST] and m.state is LinkState.LOST and m.deadline is None
    assert m.poll(60.0) == []  # reported once
    assert m.on_message(hb(sys_id=9), 61.0) == []  # not our vehicle
    assert m.on_message(hb(), 62.0) == [LinkEvent.RECOVERED] and m.connected and m.losses == 1


def test_heartbeat_schedule_is_1hz_without_bursts():
    s = HeartbeatSchedule()
    ticks = [t / 10 for t in range(0, 55)]
    assert sum(s.due(t) for t in ticks) == 6  # 0, 1, 2, 3, 4, 5
    assert not s.due(5.45) and s.due(20.0) and not s.due(20.5)  # a stall gives one beat, not 15
    h = our_heartbeat()
    assert h.type == codec.MAV_TYPE_ONBOARD_CONTROLLER and h.autopilot == codec.MAV_AUTOPILOT_INVALID


# ------------------------------------------------------------------------------ QGC WPL 110

MAVPROXY = (
    "QGC WPL 110\n"
    "# saved by hand in MAVProxy's layout\n"
    "0\t1\t0\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-35.36326218\t149.16523743\t584.090027\t1\n"
    "1\t0\t3\t22\t15.000000\t0.000000\t0.000000\t0.000000\t-35.36198807\t149.16375732\t20.000000\t1\n"
    "2\t0\t3\t16\t0.000000\t0.000000\t0.000000\tnan\t-35.35864258\t149.16511536\t40.500000\t1\n"
    "\n"
    "3\t0\t3\t20\t0.000000\t0.000000\t0.000000\t0.000000\t0.00000000\t0.00000000\t0.000000\t1\n"
)


def test_read_mavproxy_wp_save_file(tmp_path):
    p = tmp_path / "wp.txt"
    p.write_text(MAVPROXY)
    items = read_mission_file(p)
    assert [it.command for it in items] == [16, 22, 16, 20]
    assert items[0].current == 1 and items[0].frame == 0 and items[1].param1 == 15.0
    assert items[2].lat_deg == -35.35864258 and math.isnan(items[2].param4) and items[2].alt_m == 40.5


def test_write_read_round_trip_is_exact_to_file_precision(tmp_path):
    items = parse_mission_text(MAVPROXY)
    p = tmp_path / "sub" / "out.txt"
    p.parent.mkdir()
    write_mission_file(p, items)
    back = read_mission_file(p)
    assert all(a.same_content(b) and a.current == b.current for a, b in zip(items, back)) and len(back) == 4
    text = p.read_text().splitlines()
    assert text[0] == "QGC WPL 110" and text[1].split("\t")[8] == "-35.36326218"
    assert format_mission(back) == p.read_text()
    assert [f.name for f in p.parent.iterdir()] == ["out.txt"]  # no temporary left behind


@pytest.mark.parametrize(
    "text, line, fragment",
    [
        ("", None, "empty file"),
        ("QGC WPL 100\n", 1, "expected first line"),
        ("QGC WPL 110\n0\t1\t0\t16\n", 2, "expected 12 fields"),
        ("QGC WPL 110\n0 1 0 16 0 0 0 0 47 8 100 1\n2 0 3 16 0 0 0 0 47 8 100 1\n", 3, "INDEX 2 out of order"),
        ("QGC WPL 110\n0 1 0 16 0 0 0 0 abc 8 100 1\n", 2, "LAT 'abc' is not a number"),
        ("QGC WPL 110\n0 1 0 16.5 0 0 0 0 47 8 100 1\n", 2, "COMMAND"),
        ("QGC WPL 110\n0 1 0 16 0 0 0 0 47 8 inf 1\n", 2, "ALT must be finite"),
    ],
)
def test_malformed_files_name_file_and_line(tmp_path, text, line, fragment):
    p = tmp_path / "m.txt"
    p.write_text(text)
    with pytest.raises(MissionFileError) as ei:
        read_mission_file(p)
    assert ei.value.line == line and fragment in str(ei.value)
    assert str(ei.value).startswith(f"{p}:{line}:" if line else f"{p}:")


def test_missing_file_error():
    with pytest.raises(MissionFileError, match="cannot read"):
        read_mission_file("/nonexistent/mission.txt")


# ------------------------------------------------------------------------------ URLs


@pytest.mark.parametrize(
    "url, kind, host, port",
    [
        ("udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550),
        ("udpin:127.0.0.1:0", "udpin", "127.0.0.1", 0),
        ("udpout:127.0.0.1:14555", "udpout", "127.0.0.1", 14555),
        ("tcp:localhost:5760", "tcp", "localhost", 5760),
        ("udpout:[::1]:14550", "udpout", "::1", 14550),
    ],
)
def test_parse_url_valid(url, kind, host, port):
    u = parse_url(url)
    assert (u.kind, u.host, u.port) == (kind, host, port)
    assert parse_url(str(u)) == u


def test_parse_serial_urls():
    assert parse_url("/dev/ttyACM0").baud == 57600
    u = parse_url("/dev/ttyUSB0,921600")
    assert u.kind == "serial" and u.device == "/dev/ttyUSB0" and u.baud == 921600


@pytest.mark.parametrize("url", ["udpx:1", "", "udpin:14550", "tcp::5760", "udpout:host:99999", "tcp:h:0",
                                 "/dev/ttyS0,fast", "udpin:h:port"])
def test_parse_url_errors_are_one_line_and_name_the_url(url):
    with pytest.raises(LinkError) as ei:
        parse_url(url)
    msg = str(ei.value)
    assert msg.startswith(f"bad URL {url!r}: ") and "expected udpin:HOST:PORT, udpout:HOST:PORT" in msg
    assert "\n" not in msg
