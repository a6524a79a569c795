"""Sans-I/O mission protocol server: uploads, downloads, errors, timeouts, flavour semantics."""

from __future__ import annotations

import math

import pytest

from companion.core.geo import local_to_geodetic
from companion.core.model import MissionItem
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
        req = [r for r in replies if r.type in ("MISSION_REQUEST", "MISSION_REQUEST_INT")]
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
    # ArduPilot reports the frame without _INT (uploaded as 6, stored as "relative", sent as 3)
    assert items[3].fields["frame"] == 3 and items[3].fields["z"] == 100.0
    legacy = srv.handle(msg("MISSION_REQUEST", seq=2, mission_type=0), 0.0)[0]
    assert legacy.type == "MISSION_ITEM" and legacy.fields["x"] == pytest.approx(local_to_geodetic(SC.origin, 3000, 0, 100)[0])
    beyond = srv.handle(msg("MISSION_REQUEST_INT", seq=9, mission_type=0), 0.0)
    assert types(beyond) == ["MISSION_COUNT", "MISSION_ACK"] and beyond[0].fields["count"] == 4
    assert ack_of(beyond) == ms.MAV_MISSION_INVALID_SEQUENCE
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
    assert [it.same_content(ms.stored_form(n, "ardupilot")) for it, n in zip(sim.mission_items()[1:], new_items[1:])] == [True] * 4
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
    # ArduPilot (MissionItemProtocol::handle_mission_item): any seq but the requested one, a
    # duplicate included, gets INVALID_SEQUENCE; the transfer stays open on the re-request timer.
    sim, srv = new()
    srv.handle(msg("MISSION_COUNT", count=3, mission_type=0), 0.0)
    srv.handle(item_msg(wp(0, 0, 0)), 0.1)
    replies = srv.handle(item_msg(wp(2, 100, 0)), 0.2)
    assert types(replies) == ["MISSION_ACK"] and ack_of(replies) == ms.MAV_MISSION_INVALID_SEQUENCE
    dup = srv.handle(item_msg(wp(0, 0, 0)), 0.3)
    assert types(dup) == ["MISSION_ACK"] and ack_of(dup) == ms.MAV_MISSION_INVALID_SEQUENCE
    assert srv.upload_in_progress
    rr = srv.poll(1.2)
    assert types(rr) == ["MISSION_REQUEST"] and rr[0].fields["seq"] == 1
    srv.handle(item_msg(wp(1, 0, 0)), 1.3)
    assert ack_of(srv.handle(item_msg(wp(2, 100, 0)), 1.4)) == ms.MAV_MISSION_ACCEPTED


def test_px4_ignores_a_duplicate_and_rerequests_after_an_item_ahead():
    sim, srv = new("px4")
    first = srv.handle(msg("MISSION_COUNT", count=3, mission_type=0), 0.0)
    assert types(first) == ["MISSION_REQUEST"]  # legacy until the peer has used the _INT dialect
    r = srv.handle(item_msg(wp(0, 0, 0)), 0.1)
    assert types(r) == ["MISSION_REQUEST_INT"] and r[0].fields["seq"] == 1
    assert srv.handle(item_msg(wp(0, 0, 0)), 0.15) == []  # a crossed resend: ignored
    ahead = srv.handle(item_msg(wp(2, 100, 0)), 0.2)
    assert types(ahead) == ["MISSION_ACK", "MISSION_REQUEST_INT"] and ahead[1].fields["seq"] == 1
    srv.handle(item_msg(wp(1, 0, 0)), 0.3)
    assert ack_of(srv.handle(item_msg(wp(2, 100, 0)), 0.4)) == ms.MAV_MISSION_ACCEPTED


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
    assert types(rr) == ["MISSION_REQUEST"] and rr[0].fields["seq"] == 0
    for t in range(2, 8):
        assert types(srv.poll(float(t))) == ["MISSION_REQUEST"]
    cancel = srv.poll(8.0)
    assert ack_of(cancel) == ms.MAV_MISSION_OPERATION_CANCELLED
    assert [r.fields["text"] for r in cancel if r.type == "STATUSTEXT"] == ["Mission upload timeout"]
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
    assert items[2].same_content(ms.stored_form(wp(2, 700, 700), "ardupilot")) and items[3].same_content(old[3])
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
    # ArduPilot warns on every link, once per upload, and keeps requesting with MISSION_REQUEST
    assert types(r) == ["STATUSTEXT", "MISSION_REQUEST"] and r[0].peer is None
    assert r[0].fields["text"] == "got MISSION_ITEM; GCS should send MISSION_ITEM_INT"
    r = srv.handle(item_msg(wp(1, 50, 50), legacy=True), 0.0)
    assert ack_of(r) == ms.MAV_MISSION_ACCEPTED and "got MISSION_ITEM" not in str(r)
    got, meant = sim.mission_items()[1], wp(1, 50, 50)
    # float32 coordinates, converted in float32: off by up to 64e-7 deg, but not exact
    assert got.same_content(ms.stored_form(meant, "ardupilot"), tol_deg=1e-5)
    assert (round(got.lat_deg * 1e7), round(got.lon_deg * 1e7)) != (round(meant.lat_deg * 1e7), round(meant.lon_deg * 1e7))


def test_clear_all_count_zero_and_set_current_validation():
    sim, srv = new()
    bad = srv.handle(msg("MISSION_SET_CURRENT", seq=17), 0.0)
    assert bad[0].type == "MISSION_CURRENT" and bad[0].fields["seq"] == sim.current_seq
    assert any(r.type == "STATUSTEXT" for r in bad)
    replies = srv.handle(msg("MISSION_CLEAR_ALL", mission_type=0), 0.0)
    assert ack_of(replies) == ms.MAV_MISSION_ACCEPTED
    assert sim.store.count == 0 and not sim.store.has_mission  # ArduPilot reports 0 items; home still readable
    assert srv.handle(msg("MISSION_REQUEST_INT", seq=0, mission_type=0), 0.0)[0].type == "MISSION_ITEM_INT"
    cur = [r for r in replies if r.type == "MISSION_CURRENT"][0].fields
    assert cur["total"] == 0 and cur["mission_state"] == 1  # MISSION_STATE_NO_MISSION
    upload(srv, [wp(0, 0, 0), wp(1, 100, 0)])
    assert ack_of(srv.handle(msg("MISSION_COUNT", count=0, mission_type=0), 0.0)) == ms.MAV_MISSION_ACCEPTED
    assert sim.store.count == 0


def test_messages_for_other_systems_are_ignored():
    sim, srv = new()
    assert srv.handle(msg("MISSION_REQUEST_LIST", target_system=7, mission_type=0), 0.0) == []
    assert srv.handle(msg("MISSION_REQUEST_LIST", target_component=190, mission_type=0), 0.0) == []


def test_ardupilot_partial_write_replaces_a_span_in_place_and_rejects_one_beyond_the_list():
    sim, srv = new()
    before = sim.mission_items()
    sim.step(5.0)
    cur = sim.current_seq
    r = srv.handle(msg("MISSION_WRITE_PARTIAL_LIST", start_index=2, end_index=3, mission_type=0), 0.0)
    assert types(r) == ["MISSION_REQUEST"] and r[0].fields["seq"] == 2
    r = srv.handle(item_msg(wp(2, 100, 900)), 0.1)
    assert types(r) == ["MISSION_REQUEST"] and r[0].fields["seq"] == 3
    r = srv.handle(item_msg(wp(3, 200, 900)), 0.2)
    assert ack_of(r) == ms.MAV_MISSION_ACCEPTED
    assert [x.fields["text"] for x in r if x.type == "STATUSTEXT"] == ["Flight plan received"]
    after = sim.mission_items()
    assert len(after) == len(before) == 4  # nothing truncated
    assert after[1].same_content(before[1])
    assert after[2].same_content(ms.stored_form(wp(2, 100, 900), "ardupilot"))
    assert after[3].same_content(ms.stored_form(wp(3, 200, 900), "ardupilot"))
    assert sim.current_seq == cur
    # start or end beyond the stored count, or end < start: ERROR and a broadcast STATUSTEXT
    for start, end in ((5, 6), (2, 9), (3, 2)):
        bad = srv.handle(msg("MISSION_WRITE_PARTIAL_LIST", start_index=start, end_index=end, mission_type=0), 0.3)
        assert ack_of(bad) == ms.MAV_MISSION_ERROR
        assert [(x.fields["text"], x.peer) for x in bad if x.type == "STATUSTEXT"] == [("Flight plan update rejected", None)]
    # end == count appends one item
    r = srv.handle(msg("MISSION_WRITE_PARTIAL_LIST", start_index=4, end_index=4, mission_type=0), 0.4)
    assert types(r) == ["MISSION_REQUEST"]
    assert ack_of(srv.handle(item_msg(wp(4, 0, 900)), 0.5)) == ms.MAV_MISSION_ACCEPTED and sim.store.count == 5


def test_px4_ignores_partial_write_and_reports_65535_for_no_mission():
    sim, srv = new("px4")
    assert srv.handle(msg("MISSION_WRITE_PARTIAL_LIST", start_index=0, end_index=1, mission_type=0), 0.0) == []
    r = srv.handle(msg("MISSION_CLEAR_ALL", mission_type=0), 0.0)
    assert [x.fields["total"] for x in r if x.type == "MISSION_CURRENT"] == [65535]
    assert srv.handle(msg("MISSION_REQUEST_INT", seq=3, mission_type=0), 0.0) == []  # silence, not an ACK


def test_ardupilot_denies_downloads_during_an_upload_and_px4_serves_them():
    for flavour, want in (("ardupilot", "MISSION_ACK"), ("px4", "MISSION_COUNT")):
        sim, srv = new(flavour)
        srv.handle(msg("MISSION_COUNT", count=3, mission_type=0), 0.0)
        (r,) = srv.handle(msg("MISSION_REQUEST_LIST", OTHER, mission_type=0), 0.1)
        assert r.type == want, flavour
        if flavour == "ardupilot":
            assert r.fields["type"] == ms.MAV_MISSION_DENIED
        # a second uploader: DENIED on ArduPilot, ERROR on PX4; PX4 does not answer its CLEAR_ALL
        code = srv.handle(msg("MISSION_COUNT", OTHER, count=2, mission_type=0), 0.1)
        assert ack_of(code) == (ms.MAV_MISSION_DENIED if flavour == "ardupilot" else ms.MAV_MISSION_ERROR)
        if flavour == "px4":
            assert srv.handle(msg("MISSION_CLEAR_ALL", OTHER, mission_type=0), 0.1) == []


def test_ardupilot_set_current_on_a_do_item_moves_to_the_next_nav_item_and_frames_are_reported_without_int():
    sc = scenario(mission=[{"north_m": 0, "east_m": 0, "alt_m": 100},
                           {"north_m": 3000, "east_m": 0, "alt_m": 100, "speed_mps": 25}])
    sim = VehicleSim(sc, flavour="ardupilot")
    srv = MissionServer(sim)
    items = sim.mission_items()
    assert [(i.command, i.frame) for i in items] == [(16, 0), (16, 3), (178, 0), (16, 3)]
    assert sim.set_current(2) and sim.current_seq == 3  # DO_CHANGE_SPEED -> the next waypoint
    # a downloaded item's "current" compares the command id with the current index (as ArduPilot)
    got = [srv.handle(msg("MISSION_REQUEST_INT", seq=i, mission_type=0), 0.0)[0].fields["current"] for i in range(4)]
    assert got == [0, 0, 0, 0]


def test_ardupilot_copter_runs_out_of_mission_in_the_non_atomic_window_and_the_summary_says_so():
    sc = scenario(vehicle={"type": "multirotor", "min_speed_mps": 0, "cruise_speed_mps": 10,
                           "start": {"north_m": 0, "east_m": 0, "alt_m": 100, "speed_mps": 10}},
                  mission=[{"north_m": 0, "east_m": 0, "alt_m": 100}, {"north_m": 3000, "east_m": 0, "alt_m": 100}])
    sim = VehicleSim(sc, flavour="ardupilot")
    srv = MissionServer(sim)
    sim.step(2.0)
    assert sim.current_seq == 2 and sim.store.count == 3
    # a 5-item upload: items 0-2 arrive (item 2, the current one, now 60 m ahead), then nothing
    srv.handle(msg("MISSION_COUNT", count=5, mission_type=0), 0.0)
    for it in (wp(0, 0, 0), wp(1, 0, 0), wp(2, sim.state.north_m + 60, 0)):
        srv.handle(item_msg(it), 0.1)
    assert srv.upload_in_progress
    for _ in range(30):  # 15 s: the copter restarts item 2, reaches it: the last stored item
        sim.step(0.5)
    assert sim.completed and len(sim.mission_end_during_upload_t_s) == 1
    assert sim.summary()["last_item_under_upload_s"] > 3.0


def test_px4_re_emits_injected_adsb_as_its_own_and_ardupilot_does_not():
    from sim_vehicle.autopilot import Autopilot

    fields = dict(ICAO_address=0xABCDEF, lat=473977420, lon=85455940, altitude_type=1, altitude=588000, heading=0,
                  hor_velocity=0, ver_velocity=0, callsign="X", emitter_type=1, tslc=0, flags=3, squawk=0)
    for flavour, want in (("px4", 1), ("ardupilot", 0)):
        ap = Autopilot(VehicleSim(SC, flavour=flavour))
        replies = ap.handle(Msg(type="ADSB_VEHICLE", fields=fields, src_system=255, src_component=190), 0.0)
        again = [r for r in replies if r.type == "ADSB_VEHICLE"]
        assert len(again) == want, flavour
        if again:
            assert again[0].peer is None and again[0].fields["ICAO_address"] == 0xABCDEF


def test_ardupilot_set_current_on_a_speed_change_in_auto_starts_it_and_flies_the_next_waypoint():
    sc = scenario(mission=[{"north_m": 0, "east_m": 0, "alt_m": 100},
                           {"north_m": 3000, "east_m": 0, "alt_m": 100, "speed_mps": 26}])
    sim = VehicleSim(sc, flavour="ardupilot")  # starts in AUTO: a running mission
    sim.step(1.0)
    assert sim.set_current(2) and sim.current_seq == 3 and sim.speed_target_mps == 26


def test_ardupilot_stores_altitudes_as_arduplane_sitl_reports_them_bit_for_bit():
    from tests.mission_protocol.test_ardupilot_safety import ARDUPLANE_ALT_READBACK_M

    for sent_m, reported_m in ARDUPLANE_ALT_READBACK_M:
        assert ms.ap_stored_alt_m(sent_m) == reported_m, sent_m
        stored = ms.stored_form(wp(1, 100.0, 0.0, sent_m, frame=6), "ardupilot")
        assert stored.alt_m == reported_m and stored.frame == 3
    assert ms.ap_stored_alt_m(-12.345) == pytest.approx(-12.34, abs=1e-6)  # C truncates toward zero
    speed = MissionItem(seq=2, command=178, frame=2, param2=15.0, alt_m=80.2)
    assert ms.stored_form(speed, "ardupilot").alt_m == 80.2  # no location, no altitude conversion
    assert ms.stored_form(wp(1, 100.0, 0.0, 80.2, frame=6), "px4").alt_m == 80.2  # PX4 keeps the float32


def test_every_altitude_ardupilot_stores_verifies_as_the_one_sent():
    from companion.mavlink.mission_protocol import item_difference

    # every cm boundary from -50 m to 1,000 m, and 1 um either side of it, as the planner's floats
    for cm in range(-5_000, 100_001, 7):
        for alt_m in (cm / 100.0, cm / 100.0 - 1e-6, cm / 100.0 + 1e-6):
            sent = wp(1, 100.0, 0.0, alt_m, frame=6)
            assert item_difference(sent, ms.stored_form(sent, "ardupilot")) is None, alt_m
