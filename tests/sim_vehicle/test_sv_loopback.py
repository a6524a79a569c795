"""Loopback integration: the real ``sim-vehicle`` process against a pymavlink client."""

from __future__ import annotations

import json
import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from companion.core.geo import geodetic_to_local, local_to_geodetic
from sim_vehicle.mission_store import scenario_mission_items, stored_form
from sim_vehicle.scenario import load_scenario
from sv_helpers import SCENARIOS, SimProcess, client, recv

pytestmark = pytest.mark.timeout(60)
HEAD_ON = load_scenario(SCENARIOS / "head_on.yaml")
ORIGIN = HEAD_ON.origin


@pytest.fixture()
def head_on():
    sim = SimProcess(SCENARIOS / "head_on.yaml", speedup=10)
    yield sim
    sim.stop()


def _collect(m, seconds):
    out = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        msg = m.recv_match(blocking=True, timeout=0.1)
        if msg is not None:
            out.append(msg)
    return out


def test_telemetry_rates_positions_traffic_and_commands(head_on):
    m = client(head_on.port)
    msgs = _collect(m, 2.5)
    by = {}
    for x in msgs:
        by.setdefault(x.get_type(), []).append(x)
    hb = by["HEARTBEAT"][-1]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.type == mav.MAV_TYPE_FIXED_WING and hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED and hb.base_mode & mav.MAV_MODE_FLAG_AUTO_ENABLED
    assert hb.custom_mode == 10  # ArduPlane AUTO
    assert by["HOME_POSITION"][0].latitude == 473977420
    gpi = by["GLOBAL_POSITION_INT"]
    span_s = (gpi[-1].time_boot_ms - gpi[0].time_boot_ms) / 1000.0
    assert span_s > 15  # speedup 10
    assert (len(gpi) - 1) / span_s == pytest.approx(10.0, rel=0.1)
    assert len(by["HEARTBEAT"]) / span_s == pytest.approx(1.0, rel=0.25)
    # Straight north at 20 m/s from the origin, 100 m up.
    for p in gpi[::10]:
        n, e, alt = geodetic_to_local(ORIGIN, p.lat / 1e7, p.lon / 1e7, p.alt / 1000)
        assert n == pytest.approx(20.0 * p.time_boot_ms / 1000, abs=1.0) and abs(e) < 0.5
        assert alt == pytest.approx(100.0, abs=0.01) and p.relative_alt == 100000 and p.vx == 2000
    # ADS-B: the head-on intruder at 40 m/s south, within the scenario's 3 m noise.
    adsb = by["ADSB_VEHICLE"]
    assert len(adsb) / span_s == pytest.approx(0.95, abs=0.2)  # 1 Hz with 5 % dropout
    last_t = {}
    t = 0.0
    for x in msgs:
        if x.get_type() == "GLOBAL_POSITION_INT":
            t = x.time_boot_ms / 1000
        elif x.get_type() == "ADSB_VEHICLE":
            last_t[id(x)] = t
    for a in adsb:
        assert a.ICAO_address == 0xA1B2C3 and a.callsign == "INTR1" and a.emitter_type == mav.ADSB_EMITTER_TYPE_LIGHT
        want = (mav.ADSB_FLAGS_VALID_COORDS | mav.ADSB_FLAGS_VALID_ALTITUDE | mav.ADSB_FLAGS_VALID_HEADING
                | mav.ADSB_FLAGS_VALID_VELOCITY | mav.ADSB_FLAGS_VALID_CALLSIGN)
        assert a.flags & want == want and a.heading == 18000 and a.hor_velocity == 4000 and a.tslc <= 1
        n, e, alt = geodetic_to_local(ORIGIN, a.lat / 1e7, a.lon / 1e7, a.altitude / 1000)
        assert n == pytest.approx(4000 - 40 * last_t[id(a)], abs=4 * 3 + 40 * 0.12)
        assert e == pytest.approx(30, abs=12) and alt == pytest.approx(100, abs=8)
    # Commands: message interval, an unsupported command, and a mode change.
    m.mav.command_long_send(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 33, 500000, 0, 0, 0, 0, 0)
    ack = recv(m, "COMMAND_ACK", cond=lambda a: a.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL)
    assert ack.result == mav.MAV_RESULT_ACCEPTED and (ack.target_system, ack.target_component) == (m.mav.srcSystem, 190)
    m.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_SERVO, 0, 1, 1500, 0, 0, 0, 0, 0)
    assert recv(m, "COMMAND_ACK", cond=lambda a: a.command == mav.MAV_CMD_DO_SET_SERVO).result == mav.MAV_RESULT_UNSUPPORTED
    _collect(m, 0.3)
    gpi2 = [x for x in _collect(m, 1.5) if x.get_type() == "GLOBAL_POSITION_INT"]
    span2 = (gpi2[-1].time_boot_ms - gpi2[0].time_boot_ms) / 1000.0
    assert (len(gpi2) - 1) / span2 == pytest.approx(2.0, rel=0.2)
    m.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 12, 0, 0, 0, 0, 0)
    assert recv(m, "COMMAND_ACK", cond=lambda a: a.command == mav.MAV_CMD_DO_SET_MODE).result == mav.MAV_RESULT_ACCEPTED
    hb = recv(m, "HEARTBEAT", cond=lambda h: h.get_srcComponent() == 1 and h.custom_mode == 12)
    assert not hb.base_mode & mav.MAV_MODE_FLAG_AUTO_ENABLED
    m.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
    assert recv(m, "COMMAND_ACK", cond=lambda a: a.command == 400).result == mav.MAV_RESULT_FAILED


def _flush(m):
    """Drop the datagrams queued on a pymavlink UDP client without parsing them."""
    sock = m.port
    sock.setblocking(False)
    try:
        while True:
            sock.recv(65535)
    except (BlockingIOError, OSError):
        pass
    finally:
        sock.setblocking(True)


def _download(m):
    m.mav.mission_request_list_send(1, 1, 0)
    count = recv(m, "MISSION_COUNT").count
    items = []
    for i in range(count):
        m.mav.mission_request_int_send(1, 1, i, 0)
        items.append(recv(m, "MISSION_ITEM_INT", cond=lambda x, i=i: x.seq == i))
    m.mav.mission_ack_send(1, 1, 0, 0)
    return items


def _wp(seq, north, east, alt=100.0, frame=6, command=16):
    lat, lon, _ = local_to_geodetic(ORIGIN, north, east, alt)
    return dict(seq=seq, frame=frame, command=command, current=0, autocontinue=1, param1=0, param2=0, param3=0,
                param4=0, x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=alt, mission_type=0)


def test_mission_download_equals_scenario_and_an_uploaded_mission_is_flown(head_on):
    m = client(head_on.port)
    got = _download(m)
    want = scenario_mission_items(HEAD_ON, "ardupilot")
    assert [(g.seq, g.command, g.frame, g.x, g.y, g.z) for g in got] == [
        (w.seq, w.command, w.frame, round(w.lat_deg * 1e7), round(w.lon_deg * 1e7), w.alt_m)
        for w in (stored_form(x, "ardupilot") for x in want)]
    new = [_wp(0, 0, 0, 0, frame=0), _wp(1, 0, 0), _wp(2, 600, 1500), _wp(3, 600, 3000)]
    m.mav.mission_count_send(1, 1, len(new), 0)
    for it in new:
        req = recv(m, "MISSION_REQUEST")
        assert req.seq == it["seq"]
        m.mav.mission_item_int_send(1, 1, **it)
    assert recv(m, "MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    m.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 2, 0, 0, 0, 0, 0, 0)
    assert recv(m, "COMMAND_ACK", cond=lambda a: a.command == 224).result == mav.MAV_RESULT_ACCEPTED
    recv(m, "MISSION_CURRENT", cond=lambda c: c.seq == 2 and c.total == 3)
    # It turns toward the new waypoint (east-north-east) and then reaches it.
    gpi = recv(m, "GLOBAL_POSITION_INT", timeout=5, cond=lambda p: 30 < p.hdg / 100 < 90)
    reached = recv(m, "MISSION_ITEM_REACHED", timeout=20)
    assert reached.seq == 2
    recv(m, "MISSION_CURRENT", cond=lambda c: c.seq == 3)
    assert [(g.x, g.y) for g in _download(m)[1:]] == [(w["x"], w["y"]) for w in new[1:]]


@pytest.fixture()
def head_on_slow():
    """head_on at 2x: the stalled-upload test waits out ArduPilot's 8 s upload timeout (wall
    time), which at 10x would fly the whole scenario and end the process."""
    sim = SimProcess(SCENARIOS / "head_on.yaml", speedup=2)
    yield sim
    sim.stop()


def test_rejected_uploads_get_the_right_acks_and_a_stalled_peer_leaves_a_coherent_mission(head_on_slow):
    head_on = head_on_slow
    a = client(head_on.port)
    b = client(head_on.port)
    # The vehicle starts on item 1, the start point, and sequences to item 2 on its first step.
    # The first upload below truncates the stored mission to 2 items at once (ArduPilot is not
    # atomic): made before that first step, it leaves item 1 the last, the vehicle completes the
    # mission at t = 0 and the sim exits after its linger, so no cancel ACK can ever come. A
    # client in a warm test process gets here within the sim's first 10 ms; three CI runs did.
    recv(a, "MISSION_CURRENT", cond=lambda c: c.seq == 2)
    before = _download(a)
    # Unsupported command (NAV_LAND) at item 1.
    a.mav.mission_count_send(1, 1, 2, 0)
    recv(a, "MISSION_REQUEST", cond=lambda r: r.seq == 0)
    a.mav.mission_item_int_send(1, 1, **_wp(0, 0, 0, 0, frame=0))
    recv(a, "MISSION_REQUEST", cond=lambda r: r.seq == 1)
    a.mav.mission_item_int_send(1, 1, **_wp(1, 100, 0, command=mav.MAV_CMD_NAV_LAND))
    assert recv(a, "MISSION_ACK").type == mav.MAV_MISSION_UNSUPPORTED
    # A starts a 4-item upload and stops after item 2; B is denied meanwhile.
    a.mav.mission_count_send(1, 1, 4, 0)
    for seq in range(3):
        recv(a, "MISSION_REQUEST", cond=lambda r, s=seq: r.seq == s)
        a.mav.mission_item_int_send(1, 1, **_wp(seq, 900, 900))
    recv(a, "MISSION_REQUEST", cond=lambda r: r.seq == 3)
    b.mav.mission_count_send(1, 1, 2, 0)
    assert recv(b, "MISSION_ACK").type == mav.MAV_MISSION_DENIED
    # Out-of-sequence item from A.
    a.mav.mission_item_int_send(1, 1, **_wp(5, 900, 900))
    assert recv(a, "MISSION_ACK").type == mav.MAV_MISSION_INVALID_SEQUENCE
    # While A's upload is open ArduPilot refuses downloads too.
    b.mav.mission_request_list_send(1, 1, 0)
    assert recv(b, "MISSION_ACK").type == mav.MAV_MISSION_DENIED
    # A goes silent: cancelled after 8 s. The stored mission (ArduPilot, non-atomic) is new
    # items 1-2 then the old item 3... which here does not exist, so it is exactly home + the
    # two written items.
    try:
        ack = recv(a, "MISSION_ACK", timeout=30)
    except AssertionError as exc:
        raise AssertionError(f"{exc}; the sim {head_on.stop_and_describe()}") from None
    assert ack.type == mav.MAV_MISSION_OPERATION_CANCELLED
    _flush(b)  # seconds of unread telemetry would take a loaded machine longer to parse than recv waits
    items = _download(b)
    assert [i.seq for i in items] == list(range(len(items))) and items[0].z == 488.0
    assert [(i.x, i.y) for i in items[1:3]] == [(_wp(1, 900, 900)["x"], _wp(1, 900, 900)["y"])] * 2
    assert len(items) == max(3, min(4, len(before)))
    # ...and the vehicle keeps flying.
    p1 = recv(b, "GLOBAL_POSITION_INT")
    time.sleep(0.3)
    p2 = recv(b, "GLOBAL_POSITION_INT", cond=lambda p: p.time_boot_ms > p1.time_boot_ms + 2000)
    assert p2.lat != p1.lat


def test_run_to_completion_at_speedup_20_writes_summary_and_truth(tmp_path):
    sc = tmp_path / "short.yaml"
    sc.write_text((SCENARIOS / "head_on.yaml").read_text().replace("north_m: 4000, east_m: 0", "north_m: 1200, east_m: 0")
                  .replace("north_m: 4000, east_m: 30", "north_m: 1600, east_m: 30"))
    truth, summary = tmp_path / "t.jsonl", tmp_path / "s.json"
    sim = SimProcess(sc, "--truth", str(truth), "--summary", str(summary), "--linger-s", "2", speedup=20)
    m = client(sim.port)
    rc, out, err = sim.wait(timeout=30)
    assert rc == 0, err
    assert "falling behind" not in err
    lag = float(out.strip().rsplit("max_lag_s=", 1)[1].split(",")[0])
    assert lag < 0.25
    s = json.loads(summary.read_text())
    assert s["completed"] is True and s["scenario"] == "head_on"
    assert s["sim_time_s"] == pytest.approx(1200 / 20 + 2, abs=1.5)
    ca = s["closest_approach"][str(0xA1B2C3)]
    assert ca["distance_m"] == pytest.approx(30.0, abs=0.05) and ca["t_s"] == pytest.approx(1600 / 60, abs=0.05)
    assert s["nominal_path_length_m"] == pytest.approx(1200.0)
    assert [i["seq"] for i in s["final_mission"]] == [0, 1, 2]
    rows = [json.loads(x) for x in truth.read_text().splitlines()]
    assert len(rows) >= 10 * s["sim_time_s"]
    assert rows[-1]["mission_seq"] == 2 and rows[0]["traffic"][0]["id"] == 0xA1B2C3
    assert not list(tmp_path.glob(".*.tmp"))
    m.close()


def test_sigterm_writes_outputs_and_exits_cleanly(tmp_path):
    summary = tmp_path / "s.json"
    sim = SimProcess(SCENARIOS / "head_on.yaml", "--summary", str(summary), speedup=5)
    time.sleep(1.0)
    rc, out, err = sim.stop()
    assert rc == 0, err
    s = json.loads(summary.read_text())
    assert 2.0 < s["sim_time_s"] < 20.0 and s["completed"] is False


def test_radar_obstacles_are_reported_within_range_only():
    sim = SimProcess(SCENARIOS / "obstacle_field.yaml", speedup=10)
    try:
        m = client(sim.port)
        obs = [x for x in _collect(m, 1.5) if x.get_type() == "OBSTACLE_DISTANCE_3D"]
    finally:
        sim.stop()
    sc = load_scenario(SCENARIOS / "obstacle_field.yaml")
    truth = {t.id: t.position for t in sc.traffic}
    seen = {o.obstacle_id for o in obs}
    # The vehicle is within the first ~400 m: obstacles up to ~3000 m north are in radar range.
    assert seen and all(truth[i].north_m <= 3500 for i in seen) and {1, 2, 3, 4} <= seen
    for o in obs:
        p = truth[o.obstacle_id]
        assert o.frame == mav.MAV_FRAME_LOCAL_NED and o.sensor_type == mav.MAV_DISTANCE_SENSOR_RADAR
        assert math.dist((o.x, o.y), (p.north_m, p.east_m)) < 15 and o.z == pytest.approx(-p.alt_m, abs=12)
        assert o.max_distance == 3000


def test_cli_errors_are_one_line(tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    r = subprocess.run([sys.executable, "-m", "sim_vehicle", "--scenario", str(bad)], capture_output=True, text=True)
    assert r.returncode == 1 and r.stderr.strip().startswith("sim-vehicle: error: bad.yaml: ") and r.stderr.count("\n") == 1
    r = subprocess.run([sys.executable, "-m", "sim_vehicle", "--scenario", str(bad), "--mavlink", "tcp:x:1"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "expected udpin:HOST:PORT" in r.stderr


def test_hold_until_heartbeat_keeps_the_clock_at_zero_until_that_component_says_hello():
    """--hold-until-heartbeat 196: a ground station (component 190) finds the vehicle and can
    download its mission, but nothing flies until the companion's component says HEARTBEAT."""
    sim = SimProcess(SCENARIOS / "head_on.yaml", "--hold-until-heartbeat", "196", speedup=20)
    try:
        gcs = client(sim.port)
        recv(gcs, "HEARTBEAT", timeout=5, cond=lambda h: h.get_srcComponent() == 1)
        assert len(_download(gcs)) == len(scenario_mission_items(HEAD_ON, "ardupilot"))
        held = _collect(gcs, 1.5)  # 30 s of sim time at 20x, had it been flying
        assert not [m for m in held if m.get_type() in ("GLOBAL_POSITION_INT", "ADSB_VEHICLE")]
        comp = client(sim.port, source_system=1, source_component=196)
        first = recv(gcs, "GLOBAL_POSITION_INT", timeout=5)
        assert first.time_boot_ms < 2000  # the flight starts at t = 0 when the companion is up
        recv(comp, "GLOBAL_POSITION_INT", timeout=5)
    finally:
        sim.stop()


def test_the_sim_logs_each_peer_address_and_when_it_moves():
    """Replies follow the address a (system, component) was heard at last, so two programs under
    the same ids take each other's replies: the sim's stderr says when that address moves."""
    sim = SimProcess(SCENARIOS / "head_on.yaml", speedup=10)
    try:
        one = client(sim.port, source_system=210)
        recv(one, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1)
        two = client(sim.port, source_system=210)  # same ids, another socket
        recv(two, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1)  # the sim has heard it
        one.mav.heartbeat_send(6, 8, 0, 0, 0)
        recv(two, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 210)  # forwarded: the sim has read it
    finally:
        _, _, err = sim.stop()
    p1, p2 = one.port.getsockname()[1], two.port.getsockname()[1]
    lines = [ln for ln in err.splitlines() if "component 190" in ln]
    assert lines == [f"sim-vehicle: system 210 component 190 heard at 127.0.0.1:{p1}",
                     f"sim-vehicle: system 210 component 190 now at 127.0.0.1:{p2} (was 127.0.0.1:{p1})",
                     f"sim-vehicle: system 210 component 190 now at 127.0.0.1:{p1} (was 127.0.0.1:{p2})"]
