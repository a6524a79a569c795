"""Upload-and-verify (and the plain transfers) against a scripted ArduPilot/PX4-like autopilot,
in virtual time, including seeded message loss. The safety invariant checked throughout: when
the transfer reports success the vehicle holds exactly the new mission; when it reports a
failure with ``restored=True`` the vehicle holds exactly the previous one."""

from __future__ import annotations

from dataclasses import replace

import pytest

from companion.mavlink import codec
from companion.mavlink.codec import MissionItemInt
from companion.mavlink.mission_protocol import (
    ClearTransfer,
    DownloadTransfer,
    Flavour,
    MissionErrorReason,
    Phase,
    SetCurrentTransfer,
    Timing,
    UploadAndVerify,
    UploadTransfer,
    compare_missions,
)
from tests.fakes.autopilot import HOME, TIMING, FakeAutopilot, Pump, ardupilot_mission, peer, waypoints

R = MissionErrorReason


def same(a, b, flavour=Flavour.ARDUPILOT, loose=False):
    return compare_missions(a, b, flavour=flavour, loose_seqs=frozenset(range(len(a))) if loose else frozenset()) is None


def test_upload_then_download_round_trip_with_fake_autopilot():
    v = FakeAutopilot(mission=ardupilot_mission(2))
    new = ardupilot_mission(5, lat0=47.5)
    Pump(v).run(UploadTransfer(new, peer(), TIMING))
    assert same(new, v.mission)
    dl = DownloadTransfer(peer(), TIMING)
    Pump(v).run(dl)
    # ArduPilot reports frame 6 back as 3: the same mission by meaning, not field by field
    assert [it.frame for it in dl.result.items[1:]] == [3] * 5 and same(new, dl.result.items)


def test_upload_and_verify_happy_path_sets_current_and_verifies():
    old = ardupilot_mission(2)
    v = FakeAutopilot(mission=list(old))
    new = ardupilot_mission(4, lat0=47.6)
    t = UploadAndVerify(new, peer(), TIMING, current_seq=2, last_known_good=old)
    Pump(v).run(t)
    res = t.result
    assert res.current_seq == 2 and v.current_seq == 2
    assert same(new, v.mission)
    # verified before it is made current: an unverified mission never steers the vehicle
    assert t.phases_log == ["upload", "verify", "set current"]


def test_verify_detects_mismatch_and_restores_last_known_good():
    old = ardupilot_mission(3)
    # the vehicle silently stores item 2 with a wrong altitude (e.g. a firmware conversion bug)
    v = FakeAutopilot(mission=list(old),
                      corrupt_store=lambda it: replace(it, alt_m=it.alt_m + 5.0) if it.seq == 2 and it.lat_deg > 47.59 else it)
    new = ardupilot_mission(3, lat0=47.6)
    t = UploadAndVerify(new, peer(), TIMING, last_known_good=old)
    Pump(v).run(t)
    err = t.error
    assert err.reason is R.VERIFY_MISMATCH and "item 2: alt_m sent 101.000, vehicle has 106.000" in err.detail
    assert err.restored is True
    assert same(old, v.mission)
    assert t.phases_log == ["upload", "verify", "restore upload", "restore verify"]


def test_nack_mid_upload_restores_previous_mission_on_non_atomic_vehicle():
    old = ardupilot_mission(4)
    v = FakeAutopilot(mission=list(old), max_items=700)
    new = ardupilot_mission(6, lat0=47.6)

    def nack_item_3(msg):
        return isinstance(msg, MissionItemInt) and msg.item.seq == 3 and msg.item.lat_deg > 47.6

    pump = Pump(v, drop_up=nack_item_3)
    # make the vehicle reject item 3 of the new mission with INVALID_PARAM-like error
    orig_handle = v.handle

    def handle(msg, now):
        if isinstance(msg, MissionItemInt) and msg.item.seq == 3 and msg.item.lat_deg > 47.6:
            v.receiving = False
            return [v._ack(codec.MAV_MISSION_INVALID_PARAM1)]
        return orig_handle(msg, now)

    v.handle = handle
    pump.drop_up = None
    t = UploadAndVerify(new, peer(), TIMING, last_known_good=old, restore_current_seq=2)
    pump.run(t)
    err = t.error
    assert err.reason is R.INVALID and err.ack_code == codec.MAV_MISSION_INVALID_PARAM1 and err.restored is True
    assert same(old, v.mission) and v.current_seq == 2
    assert "upload" in err.detail


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_lost_final_ack_is_decided_by_the_verification_download(flavour):
    # Our resend of the last item gets MAV_MISSION_ERROR from ArduPilot (its upload has
    # finished) and ACCEPTED again from PX4: neither may count as a refused upload.
    if flavour == "ardupilot":
        old, new, p = ardupilot_mission(2), ardupilot_mission(3, lat0=47.6), peer()
    else:
        old, new, p = waypoints(2, start_seq=0), waypoints(3, start_seq=0, lat0=47.6), peer(Flavour.PX4)
    v = FakeAutopilot(flavour=flavour, mission=list(old))
    drop_acks = {"n": 0}

    def lose_accept(msg):
        if isinstance(msg, codec.MissionAck) and msg.type == codec.MAV_MISSION_ACCEPTED and drop_acks["n"] == 0:
            drop_acks["n"] += 1
            return True
        return False

    t = UploadAndVerify(new, p, TIMING, last_known_good=old)
    Pump(v, drop_down=lose_accept).run(t)
    assert t.error is None and same(new, v.mission, Flavour.ARDUPILOT if flavour == "ardupilot" else Flavour.PX4)
    assert v.uploads_completed == 1  # decided without a second upload or a restore
    if flavour == "ardupilot":
        assert any("final MISSION_ACK" in n for n in t.result.notes)


def test_px4_flavour_flags_current_on_intended_item_and_has_no_home():
    v = FakeAutopilot(flavour="px4", mission=waypoints(2, start_seq=0))
    new = waypoints(4, start_seq=0, lat0=47.6)
    t = UploadAndVerify(new, peer(Flavour.PX4), TIMING, current_seq=2, last_known_good=waypoints(2, start_seq=0))
    Pump(v).run(t)
    assert t.error is None
    assert [it.current for it in v.mission] == [0, 0, 1, 0]
    assert v.current_seq == 2
    assert same(new, v.mission, Flavour.PX4)


def test_ardupilot_home_is_vehicle_owned_and_not_compared():
    v = FakeAutopilot(mission=ardupilot_mission(2))
    v.home = replace(HOME, lat_deg=HOME.lat_deg + 0.01)  # home moved since our last download
    new = ardupilot_mission(2, lat0=47.6)
    t = UploadAndVerify(new, peer(), TIMING)
    Pump(v).run(t)
    assert t.error is None


def test_legacy_peer_upload_verifies_with_float32_tolerance():
    old = ardupilot_mission(2)
    v = FakeAutopilot(mission=list(old), legacy_requests=True)
    new = ardupilot_mission(3, lat0=47.6123457)
    t = UploadAndVerify(new, peer(), TIMING, last_known_good=old)
    Pump(v).run(t)
    assert t.error is None
    assert same(new, v.mission, loose=True)


def test_busy_vehicle_denies_and_mission_is_untouched_without_last_known_good():
    old = ardupilot_mission(2)
    v = FakeAutopilot(mission=list(old))
    v.receiving = True  # another ground station is uploading
    v.peer_ids = (255, 190)
    v.deadline = None
    t = UploadAndVerify(ardupilot_mission(3, lat0=47.6), peer(), TIMING)
    Pump(v).run(t)
    assert t.error.reason is R.DENIED and t.error.restored is None
    assert v.mission == old


def test_clear_and_set_current_against_fake():
    v = FakeAutopilot(mission=ardupilot_mission(3))
    Pump(v).run(ClearTransfer(peer(), TIMING))
    assert len(v.mission) == 1  # ArduPilot keeps home
    v = FakeAutopilot(mission=ardupilot_mission(3), supports_set_current_cmd=False)
    sc = SetCurrentTransfer(3, peer(), TIMING)
    Pump(v).run(sc)
    assert sc.result == 3 and v.current_seq == 3


def test_validation_failure_sends_nothing_and_does_not_restore():
    v = FakeAutopilot(mission=ardupilot_mission(2))
    bad = ardupilot_mission(2) + [replace(waypoints(1)[0], seq=3, lat_deg=95.0)]
    t = UploadAndVerify(bad, peer(), TIMING, last_known_good=ardupilot_mission(2))
    pump = Pump(v)
    assert t.start(0.0) == [] and t.error.reason is R.INVALID_MISSION and t.error.restored is None
    assert pump.sent_up == []


def test_cancel_mid_upload_cancels_on_vehicle():
    v = FakeAutopilot(mission=ardupilot_mission(2))
    t = UploadAndVerify(ardupilot_mission(4, lat0=47.6), peer(), TIMING, last_known_good=ardupilot_mission(2))
    out = t.start(0.0)
    assert out
    cancel = t.cancel(0.5)
    assert cancel and cancel[0].type == codec.MAV_MISSION_OPERATION_CANCELLED
    assert t.error.reason is R.CANCELLED and t.phase is Phase.UPLOAD


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
@pytest.mark.parametrize("loss", [0.1, 0.2, 0.3])
def test_lossy_links_never_leave_an_unreported_half_mission(flavour, loss):
    """200 seeded runs per case; loss applies independently to each direction."""
    fl = Flavour.ARDUPILOT if flavour == "ardupilot" else Flavour.PX4
    if fl is Flavour.ARDUPILOT:
        old, new = ardupilot_mission(6), ardupilot_mission(10, lat0=47.6)
    else:
        old, new = waypoints(6, start_seq=0), waypoints(10, start_seq=0, lat0=47.6)
    outcomes = {"ok": 0, "restored": 0, "not_restored": 0}
    for seed in range(200):
        v = FakeAutopilot(flavour=flavour, mission=list(old))
        t = UploadAndVerify(new, peer(fl), TIMING, current_seq=3, last_known_good=old)
        Pump(v, loss_up=loss, loss_down=loss, seed=seed).run(t)
        if t.error is None:
            outcomes["ok"] += 1
            assert same(new, v.mission, fl), f"seed {seed}: success reported but vehicle differs"
        elif t.error.restored:
            outcomes["restored"] += 1
            assert same(old, v.mission, fl), f"seed {seed}: restore reported but vehicle differs"
        else:
            outcomes["not_restored"] += 1
            assert t.error.restored is False  # loudly reported, never silent
    # with this much retrying nearly every run must complete
    assert outcomes["ok"] >= 180, outcomes
    print(flavour, loss, outcomes)


def test_each_transfer_kind_times_out_cleanly_when_the_vehicle_vanishes():
    for make in (
        lambda: UploadTransfer(ardupilot_mission(2), peer(), Timing(step_timeout_s=0.2, max_retries=2)),
        lambda: DownloadTransfer(peer(), Timing(step_timeout_s=0.2, max_retries=2)),
        lambda: ClearTransfer(peer(), Timing(step_timeout_s=0.2, max_retries=2)),
        lambda: SetCurrentTransfer(1, peer(), Timing(step_timeout_s=0.2, max_retries=2)),
    ):
        t = make()
        v = FakeAutopilot(mission=ardupilot_mission(2))
        took = Pump(v, loss_up=1.0).run(t)
        assert t.error.reason is R.TIMEOUT
        assert took == pytest.approx(0.2 * 3)
