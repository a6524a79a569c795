"""What went wrong against ArduPilot 4.7 and PX4 1.16 SITL, replayed against the scripted
autopilot (which behaves like them: legacy requests, frames reported without _INT, MISSION_COUNT
truncating at once, partial writes), and the safety properties of the write plan: the vehicle
never runs out of mission, never flies a stale or half-written item, the flown item is written
at most once and last, and nothing unverified is made current."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from companion.mavlink.codec import MissionCount, MissionItemInt, MissionItemLegacy, MissionWritePartialList
from companion.mavlink.mission_protocol import (
    Flavour,
    MissionErrorReason,
    UploadAndVerify,
    WritePlan,
    alt_tolerance_m,
    compare_missions,
    float32_ulp,
    frames_equivalent,
    item_difference,
    plan_writes,
)
from companion.core.model import MissionItem
from tests.fakes.autopilot import HOME, TIMING, FakeAutopilot, Pump, ardupilot_mission, peer, waypoints

R = MissionErrorReason
AP = Flavour.ARDUPILOT


def wp(seq: int, lat: float, lon: float, alt: float = 100.0, frame: int = 6) -> MissionItem:
    return MissionItem(seq=seq, lat_deg=lat, lon_deg=lon, alt_m=alt, frame=frame)


def speed(seq: int, mps: float, frame: int = 6) -> MissionItem:
    return MissionItem(seq=seq, command=178, frame=frame, param1=0.0, param2=mps, param3=-1.0)


def splice(old: list[MissionItem], at: int, new_items: list[MissionItem]) -> list[MissionItem]:
    """An avoidance as the splice makes it: the operator's items before ``at``, the inserted
    items, then the operator's items from ``at`` on, renumbered."""
    out = old[:at] + new_items + old[at:]
    return [replace(it, seq=i) for i, it in enumerate(out)]


# ------------------------------------------------------------------ comparison by meaning


def test_the_reported_failure_item_2_frame_6_vs_3_is_the_same_item_but_a_real_1e7_change_is_named():
    sent = wp(2, -35.3502592, 149.1678704, frame=6)
    assert item_difference(sent, replace(sent, frame=3)) is None  # ArduPilot's report of frame 6
    moved = replace(sent, frame=3, lon_deg=149.1678720)  # what a float32 MISSION_ITEM did to it
    assert item_difference(sent, moved) == "lon_deg sent 149.1678704, vehicle has 149.1678720"
    d = compare_missions([HOME, wp(1, -35.36, 149.16), wp(2, -35.3502592, 149.1678704)],
                         [HOME, wp(1, -35.36, 149.16, frame=3), wp(2, -35.3502601, 149.1678704, frame=3)], flavour=AP)
    assert d == "item 2: lat_deg sent -35.3502592, vehicle has -35.3502601"


@pytest.mark.parametrize(("a", "b", "same"), [(6, 3, True), (5, 0, True), (11, 10, True), (3, 6, True),
                                              (6, 0, False), (6, 10, False), (0, 10, False), (6, 2, False)])
def test_frames_are_equivalent_by_altitude_reference(a, b, same):
    assert frames_equivalent(a, b) is same
    assert (item_difference(wp(1, 47.0, 8.0, frame=a), wp(1, 47.0, 8.0, frame=b)) is None) is same


def test_positionless_commands_ignore_frame_and_coordinates_but_not_params():
    # DO_CHANGE_SPEED uploaded in frame 6 (or 2 on PX4) comes back from ArduPilot as frame 0.
    assert item_difference(speed(3, 15.0, frame=6), speed(3, 15.0, frame=0)) is None
    assert item_difference(speed(3, 15.0, frame=2), replace(speed(3, 15.0, frame=0), lat_deg=1.0)) is None
    assert item_difference(speed(3, 15.0), speed(3, 12.0)) == "param2 sent 15, vehicle has 12"


#: (sent, reported back) by ArduPlane 4.7 SITL for MISSION_ITEM_INT waypoints in frame 6,
#: measured by uploading and downloading them: AP_Mission truncates float32(z) * 100.0f to whole
#: cm, so a float32 just below a cm comes back a cm lower, plus a float32 ulp from cm * 0.01f.
ARDUPLANE_ALT_READBACK_M = (
    (80.2, 80.18999481201172),    # 1.0005 cm: failed the lane's overtaking upload with a 1 cm tolerance
    (80.195, 80.18999481201172),
    (34.94, 34.93000030517578),
    (71.27, 71.26000213623047),
    (150.9, 150.88999938964844),
    (152.65, 152.63999938964844),
    (120.3, 120.29999542236328),
    (183.24, 183.239990234375),
    (80.21, 80.20999908447266),
    (93.69951348527886, 93.68999481201172),
    (192.70976784823856, 192.6999969482422),
)


@pytest.mark.parametrize(("sent_m", "reported_m"), ARDUPLANE_ALT_READBACK_M)
def test_an_altitude_as_ardupilot_truncates_it_to_the_cm_is_the_same_item_but_more_is_not(sent_m, reported_m):
    a = wp(1, -35.36, 149.165, sent_m)
    assert item_difference(a, replace(a, frame=3, alt_m=reported_m)) is None
    assert item_difference(a, replace(a, frame=3, alt_m=sent_m - 0.011)) is not None
    assert item_difference(a, replace(a, frame=3, alt_m=sent_m + 0.011)) is not None


def test_the_altitude_tolerance_is_a_cm_plus_three_float32_ulps():
    assert float32_ulp(80.2) == 2.0 ** -17 and float32_ulp(0.3) == 2.0 ** -23 and float32_ulp(-600.0) == 2.0 ** -14
    assert alt_tolerance_m(80.2) == 0.01 + 3 * 2.0 ** -17
    assert alt_tolerance_m(5000.0) < 0.0115  # float32 is 0.5 mm apart at 5 km: still "to the cm"


def test_coordinates_compare_as_degE7_integers_altitude_to_the_cm_nan_equals_nan():
    a = replace(wp(1, 47.1234567, 8.7654321, 100.0), param4=math.nan)
    assert item_difference(a, replace(a, lat_deg=47.12345674, alt_m=100.004)) is None  # same degE7, same cm
    assert item_difference(a, replace(a, lat_deg=47.1234568)) is not None  # one degE7 unit off
    assert item_difference(a, replace(a, alt_m=100.02)) == "alt_m sent 100.000, vehicle has 100.020"
    assert item_difference(a, replace(a, param4=0.0)) == "param4 sent nan, vehicle has 0"
    assert item_difference(replace(a, param4=0.0), a) == "param4 sent 0, vehicle has nan"


def test_ardupilot_item_0_is_home_and_is_not_compared_but_px4_item_0_is():
    sent = [HOME, wp(1, 47.0, 8.0)]
    got = [replace(HOME, lat_deg=10.0, frame=0), wp(1, 47.0, 8.0, frame=3)]
    assert compare_missions(sent, got, flavour=AP) is None
    assert compare_missions(sent, got, flavour=Flavour.PX4) is not None


# ------------------------------------------------------------------ the SITL failures, replayed


def test_ardupilot_upload_answers_legacy_requests_with_item_int_and_verifies():
    old = ardupilot_mission(4)
    v = FakeAutopilot(mission=list(old))  # requests with legacy MISSION_REQUEST, reports frame 3
    assert v.legacy_requests
    new = splice(old, 2, [wp(0, 47.3990, 8.5470), wp(0, 47.3995, 8.5475)])
    t = UploadAndVerify(new, peer(), TIMING, current_seq=2, last_known_good=old, restore_current_seq=2)
    pump = Pump(v)
    pump.run(t)
    assert t.error is None, t.error
    assert v.legacy_items_received == 0
    assert not any(isinstance(m, MissionItemLegacy) for m in pump.sent_up)
    assert [it.frame for it in v.mission[2:]] == [3] * 5  # item 1 unchanged, never rewritten
    assert compare_missions(new, v.mission, flavour=AP) is None and v.current_seq == 2


def test_a_failed_verify_never_made_the_avoidance_current():
    old = ardupilot_mission(4)
    # The vehicle corrupts what it stores for the avoidance item (e.g. a firmware conversion bug).
    v = FakeAutopilot(mission=list(old), corrupt_store=lambda it: replace(it, alt_m=it.alt_m + 3.0)
                      if it.lat_deg == 47.3990 else it)
    v.current_seq = 2
    new = splice(old, 2, [wp(0, 47.3990, 8.5470)])
    t = UploadAndVerify(new, peer(), TIMING, current_seq=2, last_known_good=old, restore_current_seq=2)
    Pump(v).run(t)
    assert t.error.reason is R.VERIFY_MISMATCH and t.error.restored is True
    assert "item 2: alt_m sent 100.000, vehicle has 103.000" in t.error.detail
    assert "set current" not in t.phases_log  # the forward run never reached the set-current
    assert compare_missions(old, v.mission, flavour=AP) is None and v.current_seq == 2


# ------------------------------------------------------------------ the write plan


def test_plan_writes_only_changed_items_after_the_flown_one_first_and_it_last():
    old = ardupilot_mission(5)  # home + 5
    new = splice(old, 3, [wp(0, 47.5, 8.5), wp(0, 47.6, 8.6)])  # 8 items, flown item 3 changes
    plan = plan_writes(old, new, flavour=AP, flying_seq=3)
    # items 4.. change (shifted), 6 and 7 are new: [4, 6] in place + one append, then 7 appended,
    # then the flown item 3, alone and last; 1 and 2 are untouched.
    assert plan == WritePlan(full=False, spans=((4, 6), (7, 7), (3, 3)), truncate=False)
    assert plan_writes(old, old, flavour=AP, flying_seq=3) == WritePlan(full=False)  # nothing to write
    shrink = plan_writes(new, old, flavour=AP, flying_seq=5)
    assert shrink.truncate and shrink.spans == ((3, 5),)  # 3,4 before the flown 5, then 5 last: one run
    assert plan_writes(None, new, flavour=AP, flying_seq=3).full  # unknown vehicle mission
    assert plan_writes(old, new, flavour=Flavour.PX4, flying_seq=3).full  # atomic uploads


def _check_never_ran_out(v: FakeAutopilot) -> None:
    for t, mission, cur in v.history:
        assert cur < len(mission), f"t={t}: current {cur} but only {len(mission)} items stored"


def _writes_to(v: FakeAutopilot, seq: int, start: tuple[MissionItem, ...]) -> list[int]:
    """History indices at which item ``seq`` changed."""
    out, prev = [], start[seq] if seq < len(start) else None
    for k, (_, mission, _) in enumerate(v.history):
        now = mission[seq] if seq < len(mission) else None
        if now != prev:
            out.append(k)
        prev = now
    return out


def test_avoidance_and_restore_on_ardupilot_never_truncate_under_the_flown_item():
    operator = ardupilot_mission(5)
    v = FakeAutopilot(mission=list(operator))
    v.current_seq = 3
    start = tuple(v.mission)
    avoid = splice(operator, 3, [speed(0, 12.0), wp(0, 47.5, 8.5), wp(0, 47.6, 8.6)])
    t = UploadAndVerify(avoid, peer(), TIMING, current_seq=3, last_known_good=operator, restore_current_seq=3)
    pump = Pump(v)
    pump.run(t)
    assert t.error is None, t.error
    assert v.counts_received == 0  # no MISSION_COUNT: nothing was ever truncated
    assert not any(isinstance(m, MissionCount) for m in pump.sent_up)
    _check_never_ran_out(v)
    # The flown item 3 was written once, and last: by then every later item held the new route.
    changes = _writes_to(v, 3, start)
    assert len(changes) == 1
    k = changes[0]
    assert compare_missions(avoid, v.history[k][1], flavour=AP) is None
    assert all(cur == 3 for _, _, cur in v.history[:k + 1])  # not made current before the verify
    assert t.phases_log == ["upload", "verify", "set current"]

    # The vehicle flies on into the avoidance (item 5), then the operator's mission comes back:
    # a shorter mission, whose end (6 items) is *below* the flown index 5 + 1 after splicing.
    v.current_seq = 7
    before = tuple(v.mission)
    v.history.clear()
    r = UploadAndVerify(operator, peer(), TIMING, current_seq=4, last_known_good=avoid, restore_current_seq=7)
    Pump(v).run(r)
    assert r.error is None, r.error
    _check_never_ran_out(v)
    assert compare_missions(operator, v.mission, flavour=AP) is None and v.current_seq == 4
    # current moved to the (verified) item 4 before the truncating MISSION_COUNT
    assert r.phases_log == ["upload", "verify", "set current", "truncate", "verify"]
    trunc = next(k for k, (_, m, _) in enumerate(v.history) if len(m) < len(before))
    assert v.history[trunc][2] == 4
    assert compare_missions(operator, v.history[trunc][1], flavour=AP) is None  # the prefix was right already


def test_partial_writes_split_at_the_vehicles_count_and_the_fake_refuses_beyond():
    v = FakeAutopilot(mission=ardupilot_mission(2))
    out = v.handle(MissionWritePartialList(src_system=1, src_component=196, target_system=1, target_component=1,
                                           start_index=3, end_index=4), 0.0)
    assert out[0].type == 1  # MAV_MISSION_ERROR: end beyond the count (ArduPilot 4.7 SITL does the same)
    old = ardupilot_mission(2)
    new = old + [replace(w, seq=3 + i) for i, w in enumerate(waypoints(4, lat0=47.7))]
    t = UploadAndVerify(new, peer(), TIMING, last_known_good=old)
    Pump(v).run(t)
    assert t.error is None and compare_missions(new, v.mission, flavour=AP) is None
    assert t.result.plan.spans == ((3, 3), (4, 4), (5, 5), (6, 6)) and v.partial_writes == 4


def test_a_vehicle_holding_something_else_is_restored_from_what_it_really_holds():
    operator = ardupilot_mission(4)
    other = ardupilot_mission(4, lat0=47.45)  # someone else changed the mission meanwhile
    v = FakeAutopilot(mission=list(other))
    avoid = splice(operator, 2, [wp(0, 47.5, 8.5)])
    t = UploadAndVerify(avoid, peer(), TIMING, current_seq=2, last_known_good=operator, restore_current_seq=2)
    Pump(v).run(t)
    # Only the differing items were written, so the verify sees the stranger's items: refused,
    # and the operator's mission put back, planned from the downloaded state.
    assert t.error.reason is R.VERIFY_MISMATCH and t.error.restored is True
    assert compare_missions(operator, v.mission, flavour=AP) is None


@pytest.mark.parametrize("loss", [0.1, 0.25])
def test_lossy_avoid_then_restore_keeps_the_invariants(loss):
    operator = ardupilot_mission(6)
    avoid = splice(operator, 3, [speed(0, 12.0), wp(0, 47.5, 8.5), wp(0, 47.6, 8.6)])
    ok = 0
    for seed in range(150):
        v = FakeAutopilot(mission=list(operator))
        v.current_seq = 3
        t = UploadAndVerify(avoid, peer(), TIMING, current_seq=3, last_known_good=operator, restore_current_seq=3)
        Pump(v, loss_up=loss, loss_down=loss, seed=seed).run(t)
        _check_never_ran_out(v)
        if t.error is None:
            assert compare_missions(avoid, v.mission, flavour=AP) is None, seed
            v.current_seq = 6
            r = UploadAndVerify(operator, peer(), TIMING, current_seq=4, last_known_good=avoid, restore_current_seq=6)
            Pump(v, loss_up=loss, loss_down=loss, seed=1000 + seed).run(r)
            _check_never_ran_out(v)
            if r.error is None:
                ok += 1
                assert compare_missions(operator, v.mission, flavour=AP) is None, seed
            elif r.error.restored:
                assert compare_missions(avoid, v.mission, flavour=AP) is None, seed
        elif t.error.restored:
            assert compare_missions(operator, v.mission, flavour=AP) is None, seed
        else:
            assert t.error.restored is False  # loudly reported, never silent
    assert ok >= 120, ok


# ------------------------------------------------------------------ PX4


def test_px4_positionless_items_go_in_mav_frame_mission_and_the_intended_item_is_flagged():
    old = waypoints(3, start_seq=0)
    v = FakeAutopilot(flavour="px4", mission=list(old))
    v.current_seq = 1
    new = [replace(it, seq=i) for i, it in enumerate(old[:1] + [speed(0, 12.0, frame=6), wp(0, 47.5, 8.5)] + old[1:])]
    t = UploadAndVerify(new, peer(Flavour.PX4), TIMING, current_seq=1, last_known_good=old, restore_current_seq=1)
    pump = Pump(v)
    pump.run(t)
    assert t.error is None, t.error
    sent = [m.item for m in pump.sent_up if isinstance(m, MissionItemInt)]
    assert {it.frame for it in sent if it.command == 178} == {2}
    assert [it.current for it in v.mission] == [0, 1, 0, 0, 0] and v.current_seq == 1


def test_px4_refuses_a_positionless_item_in_a_global_frame_and_keeps_its_mission():
    old = waypoints(2, start_seq=0)
    v = FakeAutopilot(flavour="px4", mission=list(old))
    from companion.mavlink.mission_protocol import UploadTransfer

    t = UploadTransfer([old[0], speed(1, 12.0, frame=6)], peer(Flavour.PX4), TIMING)  # not prepared
    Pump(v).run(t)
    assert t.error.reason is R.UNSUPPORTED and v.mission == old


def test_a_vehicle_without_partial_write_gets_one_verified_full_upload():
    old = ardupilot_mission(3)
    v = FakeAutopilot(mission=list(old), supports_partial_write=False)
    new = splice(old, 2, [wp(0, 47.5, 8.5)])
    t = UploadAndVerify(new, peer(), TIMING, current_seq=2, last_known_good=old, restore_current_seq=2)
    Pump(v).run(t)
    assert t.error is None, t.error
    assert any("falling back to a full upload" in n for n in t.result.notes)
    assert t.result.plan.full and v.counts_received == 1
    assert compare_missions(new, v.mission, flavour=AP) is None and v.current_seq == 2
