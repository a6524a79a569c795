"""Sans-I/O mission protocol server: uploads, downloads, errors, timeouts, flavour semantics."""

from __future__ import annotations

import math

import pytest

from companion.geo import local_to_geodetic
from companion.model import MissionItem
from sim_vehicle import mission_store as ms
from sim_vehicle.messages import Msg
from sim_vehicle.mission_server import MissionServer, item_message
from sim_vehicle.vehicle_sim import VehicleSim
from sv_helpers import scenario

GCS = (255, 190)
OTHER = (1, 196)
SC = scenario(mission=[{"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": 3000, "east_m": 0, "alt_m": 100},
                       {"north_m": 3000, "east_m": 3000, "alt_m": 100}])


def msg(type_, peer=GCS, **fields):
    fields.setdefault("target_system", 1)
    fields.setdefault("target_component", 1)
    return Msg(type=type_, fields=fields, src_system=peer[0], src_component=peer[1])


def wp(seq, north, east, alt=100.0, **kw):
    lat, lon, _ = local_to_geodetic(SC.origin, north, east, alt)
    return MissionItem(seq=seq, lat_deg=lat, lon_deg=lon, alt_m=alt, **kw)


def item_msg(item, peer=GCS, legacy=False):
    m = item_message(item, (1, 1), legacy=legacy, current=bool(item.current))
    return Msg(type=m.type, fields=dict(m.fields), src_system=peer[0], src_component=peer[1])


def types(replies):
    return [r.type for r in replies]


def ack_of(replies):
    acks = [r for r in replies if r.type == "MISSION_ACK"]
    assert len(acks) == 1, replies
    return acks[0].fields["type"]


def upload(server, items, peer=GCS, now=0.0):
    replies = server.handle(msg("MISSION_COUNT", peer, count=len(items), mission_type=0), now)
    for it in items:
        req = [r for r in replies if r.type == "MISSION_REQUEST_INT"]
        assert req and req[-1].fields["seq"] == it.seq, replies
        replies = server.handle(item_msg(it, peer), now)
    return replies


def new(flavour="ardupilot"):
    sim = VehicleSim(SC, flavour=flavour)
    return sim, MissionServer(sim)


def test_download_returns_home_then_the_scenario_mission():
    sim, srv = new()
    (count,) = srv.handle(msg("MISSION_REQUEST_LIST", mission_type=0), 0.0)
    assert count.type == "MISSION_COUNT" and count.fields["count"] == 4 and count.peer == GCS
    items = [srv.handle(msg("MISSION_REQUEST_INT", seq=i, mission_type=0), 0.0)[0] for i in range(4)]
    assert [i.type for i in items] == ["MISSION_ITEM_INT"] * 4
    home = items[0].fields
    assert (home["x"], home["y"], home["z"], home["frame"]) == (473977420, 85455940, 488.0, 0)
    lat, lon, _ = local_to_geodetic(SC.origin, 3000, 3000, 100)
    assert (items[3].fields["x"], items[3].fields["y"]) == (round(lat * 1e7), round(lon * 1e7))
    assert items[3].fields["frame"] == 6 and items[3].fields["z"] == 100.0
    legacy = srv.handle(msg("MISSION_REQUEST", seq=2, mission_type=0), 0.0)[0]
    assert legacy.type == "MISSION_ITEM" and legacy.fields["x"] == pytest.approx(local_to_geodetic(SC.origin, 3000, 0, 100)[0])
    assert ack_of(srv.handle(msg("MISSION_REQUEST_INT", seq=9, mission_type=0), 0.0)) == ms.MAV_MISSION_INVALID_SEQUENCE
    fence = srv.handle(msg("MISSION_REQUEST_LIST", mission_type=1), 0.0)[0]
    assert fence.fields["count"] == 0 and fence.fields["mission_type"] == 1


def test_ardupilot_upload_is_accepted_and_never_moves_the_current_index():
    sim, srv = new()
    sim.step(10.0)
    assert sim.current_seq == 2
    new_items = [wp(0, 0, 0), wp(1, 0, 0), wp(2, 500, -800), wp(3, 3000, -800), wp(4, 3000, 3000)]
    replies = upload(srv, new_items)
    assert ack_of(replies) == ms.MAV_MISSION_ACCEPTED
    assert any(r.type == "STATUSTEXT" and r.fields["text"] == "Flight plan received" and r.peer == GCS for r in replies)
    assert sim.current_seq == 2 and sim.store.uploads == 1
    assert [it.same_content(n) for it, n in zip(sim.mission_items()[1:], new_items[1:])] == [True] * 4
    assert sim.mission_items()[0].alt_m == 488.0  # home is not moved by an uploaded item 0


def test_uploaded_mission_is_flown_after_set_current():
    sim, srv = new()
    sim.step(10.0)
    upload(srv, [wp(0, 0, 0), wp(1, 0, 0), wp(2, 400, -900), wp(3, 3000, -900)])
    replies = srv.handle(msg("MISSION_SET_CURRENT", seq=2), 0.0)
    assert types(replies) == ["MISSION_CURRENT"] and replies[0].fields["seq"] == 2
    sim.step(15.0)
    sim.pop_events()
    # The vehicle has turned toward the new waypoint 2 (to the west-north-west).
    assert math.degrees(sim.state.heading_rad) % 360 == pytest.approx(
        math.degrees(math.atan2(-900 - sim.state.east_m, 400 - sim.state.north_m)) % 360, abs=15)
    reached = []
    for _ in range(200):
        sim.step(1.0)
        reached += [e.seq for e in sim.pop_events() if e.kind == "reached"]
        if sim.completed:
            break
    assert reached == [2, 3] and sim.completed and sim.current_seq == 3


def test_ardupilot_fixed_wing_finishes_the_loaded_item_copter_and_px4_reload():
    for flavour, vtype, expect_reload in (("ardupilot", "fixed_wing", False), ("ardupilot", "multirotor", True),
                                          ("px4", "fixed_wing", True)):
        sc = scenario(vehicle={"type": vtype, "min_speed_mps": 0 if vtype == "multirotor" else 14,
                               "start": {"north_m": 0, "east_m": 0, "alt_m": 100}}, mission=SC and [
            {"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": 3000, "east_m": 0, "alt_m": 100}])
        sim = VehicleSim(sc, flavour=flavour)
        srv = MissionServer(sim)
        sim.step(5.0)
        first = sim.store.first_seq
        cur = sim.current_seq
        items = ([wp(0, 0, 0)] if flavour == "ardupilot" else []) + [wp(first, 0, 0), wp(first + 1, 100, 2000)]
        assert ack_of(upload(srv, items)) == ms.MAV_MISSION_ACCEPTED
        assert sim.current_seq == cur  # same index
        sim.step(10.0)
        turned = abs(math.remainder(sim.state.heading_rad, 2 * math.pi)) > math.radians(20)
        assert turned == expect_reload, (flavour, vtype)


def test_out_of_sequence_item_is_rejected_and_the_transfer_continues():
    sim, srv = new()
    srv.handle(msg("MISSION_COUNT", count=3, mission_type=0), 0.0)
    srv.handle(item_msg(wp(0, 0, 0)), 0.1)
    replies = srv.handle(item_msg(wp(2, 100, 0)), 0.2)
    assert ack_of(replies) == ms.MAV_MISSION_INVALID_SEQUENCE
    assert [r.fields["seq"] for r in replies if r.type == "MISSION_REQUEST_INT"] == [1]
    dup = srv.handle(item_msg(wp(0, 0, 0)), 0.3)  # a crossed resend: ignored, re-requested
    assert types(dup) == ["MISSION_REQUEST_INT"] and dup[0].fields["seq"] == 1
    srv.handle(item_msg(wp(1, 0, 0)), 0.4)
    assert ack_of(srv.handle(item_msg(wp(2, 100, 0)), 0.5)) == ms.MAV_MISSION_ACCEPTED


@pytest.mark.parametrize("bad,code", [
    (dict(command=21), ms.MAV_MISSION_UNSUPPORTED),  # NAV_LAND: cannot be simulated
    (dict(command=183), ms.MAV_MISSION_UNSUPPORTED),  # DO_SET_SERVO
    (dict(frame=1), ms.MAV_MISSION_UNSUPPORTED_FRAME),  # LOCAL_NED
    (dict(frame=10), ms.MAV_MISSION_UNSUPPORTED_FRAME),  # terrain
])
def test_unsupported_items_get_the_right_ack_and_end_the_upload(bad, code):
    sim, srv = new()
    srv.handle(msg("MISSION_COUNT", count=3, mission_type=0), 0.0)
    srv.handle(item_msg(wp(0, 0, 0)), 0.0)
    replies = srv.handle(item_msg(wp(1, 100, 0, **bad)), 0.0)
    assert ack_of(replies) == code
    assert not srv.upload_in_progress


def test_invalid_coordinates_and_oversize_and_fence_uploads_are_refused():
    sim, srv = new()
    srv.handle(msg("MISSION_COUNT", count=2, mission_type=0), 0.0)
    srv.handle(item_msg(wp(0, 0, 0)), 0.0)
    bad = MissionItem(seq=1, lat_deg=95.0, lon_deg=8.0, alt_m=100)
    assert ack_of(srv.handle(item_msg(bad), 0.0)) == ms.MAV_MISSION_INVALID_PARAM5_X
    assert ack_of(srv.handle(msg("MISSION_COUNT", count=10_000, mission_type=0), 0.0)) == ms.MAV_MISSION_NO_SPACE
    assert ack_of(srv.handle(msg("MISSION_COUNT", count=3, mission_type=1), 0.0)) == ms.MAV_MISSION_UNSUPPORTED


def test_second_concurrent_uploader_is_denied_and_the_first_completes():
    sim, srv = new()
    srv.handle(msg("MISSION_COUNT", count=2, mission_type=0), 0.0)
    assert ack_of(srv.handle(msg("MISSION_COUNT", OTHER, count=2, mission_type=0), 0.1)) == ms.MAV_MISSION_DENIED
    assert ack_of(srv.handle(msg("MISSION_CLEAR_ALL", OTHER, mission_type=0), 0.1)) == ms.MAV_MISSION_DENIED
    assert ack_of(srv.handle(item_msg(wp(0, 0, 0), OTHER), 0.1)) == ms.MAV_MISSION_DENIED
    srv.handle(item_msg(wp(0, 0, 0)), 0.2)
    assert ack_of(srv.handle(item_msg(wp(1, 10, 10)), 0.3)) == ms.MAV_MISSION_ACCEPTED
    assert sim.store.count == 2


def test_missing_item_is_re_requested_then_the_upload_is_cancelled():
    sim, srv = new()
    srv.handle(msg("MISSION_COUNT", count=3, mission_type=0), 0.0)
    assert srv.next_deadline() == pytest.approx(1.0)
    assert srv.poll(0.5) == []
    rr = srv.poll(1.0)
    assert types(rr) == ["MISSION_REQUEST_INT"] and rr[0].fields["seq"] == 0
    for t in range(2, 8):
        assert types(srv.poll(float(t))) == ["MISSION_REQUEST_INT"]
    cancel = srv.poll(8.0)
    assert ack_of(cancel) == ms.MAV_MISSION_OPERATION_CANCELLED
    assert not srv.upload_in_progress and srv.next_deadline() is None


def test_ardupilot_peer_that_stops_mid_upload_leaves_new_then_old_items():
    sim, srv = new()
    old = sim.mission_items()
    srv.handle(msg("MISSION_COUNT", count=4, mission_type=0), 0.0)
    srv.handle(item_msg(wp(0, 0, 0)), 0.0)
    srv.handle(item_msg(wp(1, 0, 0)), 0.0)
    srv.handle(item_msg(wp(2, 700, 700)), 0.0)
    srv.poll(9.0)  # the peer went away: cancelled
    items = sim.mission_items()
    assert len(items) == 4
    assert items[2].same_content(wp(2, 700, 700)) and items[3].same_content(old[3])
    # coherent: contiguous seqs, home first, and the vehicle can still fly it to the end
    assert [i.seq for i in items] == [0, 1, 2, 3] and items[0].alt_m == 488.0
    assert sim.store.uploads == 0


def test_px4_upload_is_atomic_and_honours_the_current_flag():
    sim, srv = new("px4")
    assert sim.store.count == 3 and sim.store.first_seq == 0
    old = sim.mission_items()
    srv.handle(msg("MISSION_COUNT", count=3, mission_type=0), 0.0)
    srv.handle(item_msg(wp(0, 0, 0)), 0.0)
    srv.handle(item_msg(wp(1, 900, 0)), 0.0)
    srv.handle(msg("MISSION_ACK", type=ms.MAV_MISSION_OPERATION_CANCELLED, mission_type=0), 0.0)  # peer gives up
    assert all(a.same_content(b) for a, b in zip(sim.mission_items(), old)) and sim.store.count == 3
    replies = upload(srv, [wp(0, 0, 0), wp(1, 900, 0), wp(2, 900, 900, current=1), wp(3, 0, 900)])
    assert ack_of(replies) == ms.MAV_MISSION_ACCEPTED
    assert sim.current_seq == 2 and sim.store.count == 4


def test_legacy_mission_item_peer_is_served_with_legacy_requests():
    sim, srv = new()
    srv.handle(msg("MISSION_COUNT", count=2, mission_type=0), 0.0)
    r = srv.handle(item_msg(wp(0, 0, 0), legacy=True), 0.0)
    assert types(r) == ["MISSION_REQUEST"]
    assert ack_of(srv.handle(item_msg(wp(1, 50, 50), legacy=True), 0.0)) == ms.MAV_MISSION_ACCEPTED
    assert sim.mission_items()[1].same_content(wp(1, 50, 50), tol_deg=1e-6)


def test_clear_all_count_zero_and_set_current_validation():
    sim, srv = new()
    bad = srv.handle(msg("MISSION_SET_CURRENT", seq=17), 0.0)
    assert bad[0].type == "MISSION_CURRENT" and bad[0].fields["seq"] == sim.current_seq
    assert any(r.type == "STATUSTEXT" for r in bad)
    replies = srv.handle(msg("MISSION_CLEAR_ALL", mission_type=0), 0.0)
    assert ack_of(replies) == ms.MAV_MISSION_ACCEPTED
    assert sim.store.count == 1 and not sim.store.has_mission  # home only
    cur = [r for r in replies if r.type == "MISSION_CURRENT"][0].fields
    assert cur["total"] == 0 and cur["mission_state"] == 1  # MISSION_STATE_NO_MISSION
    upload(srv, [wp(0, 0, 0), wp(1, 100, 0)])
    assert ack_of(srv.handle(msg("MISSION_COUNT", count=0, mission_type=0), 0.0)) == ms.MAV_MISSION_ACCEPTED
    assert sim.store.count == 1


def test_messages_for_other_systems_are_ignored():
    sim, srv = new()
    assert srv.handle(msg("MISSION_REQUEST_LIST", target_system=7, mission_type=0), 0.0) == []
    assert srv.handle(msg("MISSION_REQUEST_LIST", target_component=190, mission_type=0), 0.0) == []
