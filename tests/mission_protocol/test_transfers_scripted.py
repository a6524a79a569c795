"""Mission-protocol state machines driven message by message with scripted times (no sockets)."""

from __future__ import annotations

import math

import pytest

from companion.mavlink import codec
from companion.mavlink.codec import (
    CommandAck,
    CommandLong,
    MissionAck,
    MissionClearAll,
    MissionCount,
    MissionCurrent,
    MissionItemInt,
    MissionItemLegacy,
    MissionRequestInt,
    MissionRequestLegacy,
    MissionRequestList,
    MissionSetCurrent,
)
from companion.mavlink.mission_protocol import (
    ClearTransfer,
    DownloadTransfer,
    Flavour,
    MissionError,
    MissionErrorReason,
    SetCurrentTransfer,
    State,
    Timing,
    UploadTransfer,
    validate_mission,
)
from companion.core.model import MissionItem
from tests.fakes.autopilot import OUR_COMP, OUR_SYS, TIMING, VEHICLE_SYS, ardupilot_mission, from_vehicle, peer, waypoints

R = MissionErrorReason


def req(seq: int) -> MissionRequestInt:
    return from_vehicle(MissionRequestInt, seq=seq)


def ack(code: int = codec.MAV_MISSION_ACCEPTED) -> MissionAck:
    return from_vehicle(MissionAck, type=code)


def item_msg(it: MissionItem, legacy: bool = False):
    return from_vehicle(MissionItemLegacy if legacy else MissionItemInt, item=it)


def only(out):
    assert len(out) == 1, out
    return out[0]


def upload3():
    items = ardupilot_mission(2)
    up = UploadTransfer(items, peer(), TIMING)
    return items, up


# ------------------------------------------------------------------------------ upload


def test_happy_upload_answers_each_request_with_its_item_and_finishes_on_accept():
    items, up = upload3()
    first = only(up.start(0.0))
    assert isinstance(first, MissionCount) and first.count == 3 and first.mission_type == 0
    assert (first.target_system, first.target_component) == (VEHICLE_SYS, 1)
    for seq in range(3):
        out = only(up.receive(req(seq), 0.1 * (seq + 1)))
        assert isinstance(out, MissionItemInt) and out.item == items[seq]
        assert not up.done
    assert up.receive(ack(), 0.5) == []
    assert up.done and up.error is None
    assert up.result.count == 3 and up.result.duplicates == 0 and up.result.legacy_seqs == frozenset()


def test_lost_request_is_recovered_by_resending_the_last_item():
    items, up = upload3()
    up.start(0.0)
    up.receive(req(0), 0.1)
    # the vehicle's request for item 1 is lost: after the step timeout we resend item 0
    assert up.poll(1.0) == []  # not yet due
    resent = only(up.poll(0.1 + 1.5))
    assert isinstance(resent, MissionItemInt) and resent.item.seq == 0
    # ArduPilot answers the duplicate with INVALID_SEQUENCE but keeps its transfer going
    assert up.receive(ack(codec.MAV_MISSION_INVALID_SEQUENCE), 1.7) == []
    assert not up.done
    assert only(up.receive(req(1), 2.6)).item == items[1]
    assert only(up.receive(req(2), 2.7)).item == items[2]
    up.receive(ack(), 2.8)
    assert up.result.count == 3


def test_lost_item_is_resent_on_the_vehicles_re_request():
    items, up = upload3()
    up.start(0.0)
    up.receive(req(0), 0.1)
    only(up.receive(req(1), 0.2))  # this item is lost on the way
    again = only(up.receive(req(1), 1.2))  # vehicle re-requests after its 1 s timeout
    assert again.item == items[1]
    only(up.receive(req(2), 1.3))
    up.receive(ack(), 1.4)
    assert up.result.duplicates == 1


def test_an_error_answering_a_resent_last_item_leaves_the_outcome_to_a_download():
    # ArduPilot finished the upload, its ACCEPTED was lost, and our resend of the last item got
    # the MAV_MISSION_ERROR it answers to any item outside an upload (tests/differential).
    items, up = upload3()
    up.start(0.0)
    for seq in range(3):
        up.receive(req(seq), 0.1 * (seq + 1))
    resent = only(up.poll(0.3 + 1.5))
    assert resent.item == items[2]
    assert up.receive(ack(codec.MAV_MISSION_ERROR), 1.9) == []
    assert up.error.reason is R.VEHICLE_ERROR and up.error.ack_code == codec.MAV_MISSION_ERROR
    assert up.final_ack_unknown and "final MISSION_ACK may have been lost" in up.error.detail


def test_an_error_answering_the_first_send_of_the_last_item_is_a_refusal():
    items, up = upload3()
    up.start(0.0)
    for seq in range(3):
        up.receive(req(seq), 0.1 * (seq + 1))
    up.receive(ack(codec.MAV_MISSION_ERROR), 0.4)
    assert up.error.reason is R.VEHICLE_ERROR and not up.final_ack_unknown
    assert "rejected the upload after 3 of 3 items" in up.error.detail


def test_no_final_ack_at_all_leaves_the_outcome_to_a_download():
    items, up = upload3()
    up.start(0.0)
    for seq in range(3):
        up.receive(req(seq), 0.1 * (seq + 1))
    t = 0.3
    while not up.done:
        t += 1.5
        up.poll(t)
    assert up.error.reason is R.TIMEOUT and up.final_ack_unknown


def test_duplicate_request_is_answered_twice_and_the_upload_still_completes():
    items, up = upload3()
    up.start(0.0)
    up.receive(req(0), 0.1)
    a = only(up.receive(req(1), 0.2))
    b = only(up.receive(req(1), 0.21))
    assert a.item == b.item == items[1]
    up.receive(ack(codec.MAV_MISSION_INVALID_SEQUENCE), 0.3)  # vehicle saw item 1 twice
    only(up.receive(req(2), 0.3))
    up.receive(ack(), 0.4)
    assert up.done and up.error is None


@pytest.mark.parametrize("bad_seq", [2, 3, 40])
def test_out_of_sequence_request_fails_with_invalid_sequence_and_cancels_on_vehicle(bad_seq):
    _, up = upload3()
    up.start(0.0)
    up.receive(req(0), 0.1)
    out = only(up.receive(req(bad_seq), 0.2))  # skips item 1, or beyond the 3 items
    assert isinstance(out, MissionAck) and out.type == codec.MAV_MISSION_OPERATION_CANCELLED
    assert up.done and up.error.reason is R.INVALID_SEQUENCE
    with pytest.raises(MissionError, match="invalid sequence"):
        up.result


@pytest.mark.parametrize(
    "code, reason",
    [
        (codec.MAV_MISSION_NO_SPACE, R.NO_SPACE),
        (codec.MAV_MISSION_UNSUPPORTED_FRAME, R.UNSUPPORTED_FRAME),
        (codec.MAV_MISSION_INVALID_PARAM5, R.INVALID) if hasattr(codec, "MAV_MISSION_INVALID_PARAM5") else (10, R.INVALID),
        (codec.MAV_MISSION_DENIED, R.DENIED),
        (codec.MAV_MISSION_ERROR, R.VEHICLE_ERROR),
        (99, R.VEHICLE_ERROR),
    ],
)
def test_nack_for_one_item_fails_with_the_vehicles_reason_and_code(code, reason):
    _, up = upload3()
    up.start(0.0)
    up.receive(req(0), 0.1)
    up.receive(req(1), 0.2)
    assert up.receive(ack(code), 0.3) == []
    assert up.done
    err = up.error
    assert err.reason is reason and err.ack_code == code
    assert "after 2 of 3 items" in err.detail


def test_vehicle_cancelling_fails_with_cancelled():
    _, up = upload3()
    up.start(0.0)
    up.receive(req(0), 0.1)
    up.receive(ack(codec.MAV_MISSION_OPERATION_CANCELLED), 8.2)
    assert up.error.reason is R.CANCELLED and up.error.ack_code == codec.MAV_MISSION_OPERATION_CANCELLED


def test_accept_before_all_items_were_requested_is_a_protocol_error():
    _, up = upload3()
    up.start(0.0)
    up.receive(req(0), 0.1)
    up.receive(ack(), 0.2)
    assert up.error.reason is R.PROTOCOL_ERROR


@pytest.mark.parametrize("n_retries", [0, 1, 5])
def test_silent_vehicle_gets_exactly_n_retries_then_timeout(n_retries):
    timing = Timing(step_timeout_s=1.5, max_retries=n_retries)
    up = UploadTransfer(ardupilot_mission(2), peer(), timing)
    sent = [(0.0, up.start(0.0))]
    t = 0.0
    while not up.done:
        t = up.deadline
        out = up.poll(t)
        if out:
            sent.append((t, out))
    counts = [m for _, out in sent for m in out]
    assert len(counts) == 1 + n_retries and all(isinstance(m, MissionCount) for m in counts)
    assert [ts for ts, _ in sent] == pytest.approx([1.5 * k for k in range(n_retries + 1)])
    assert t == pytest.approx(1.5 * (n_retries + 1))
    assert up.error.reason is R.TIMEOUT and up.error.ack_code is None
    assert f"after {1 + n_retries} attempts" in up.error.detail


def test_timeout_mid_upload_resends_the_last_item_n_times_then_fails():
    _, up = upload3()
    up.start(0.0)
    up.receive(req(0), 0.0)
    resends = []
    while not up.done:
        resends += up.poll(up.deadline)
    assert len(resends) == 5 and all(isinstance(m, MissionItemInt) and m.item.seq == 0 for m in resends)
    assert up.error.reason is R.TIMEOUT and "waiting for request 1" in up.error.detail


def test_endless_re_requests_without_progress_are_bounded():
    _, up = upload3()
    up.start(0.0)
    t = 0.0
    n = 0
    while not up.done and t < 100:
        up.receive(req(0), t)
        t += 1.0
        n += 1
    assert up.done and up.error.reason is R.TIMEOUT
    assert t <= 1.5 * 6 + 1.0 + 1e-9  # (1 + max_retries) step timeouts without progress


def test_zero_item_mission_is_count_zero_then_accept():
    up = UploadTransfer([], peer(Flavour.PX4), TIMING)
    first = only(up.start(0.0))
    assert isinstance(first, MissionCount) and first.count == 0
    up.receive(ack(), 0.1)
    assert up.result.count == 0


def test_zero_item_mission_is_refused_for_ardupilot_before_sending_anything():
    up = UploadTransfer([], peer(Flavour.ARDUPILOT), TIMING)
    assert up.start(0.0) == []
    assert up.error.reason is R.INVALID_MISSION and "home" in up.error.detail


def test_legacy_mission_request_is_answered_with_mission_item_int():
    # ArduPilot (every request) and PX4 (the first) ask with the legacy MISSION_REQUEST but
    # want MISSION_ITEM_INT back: a float32 MISSION_ITEM moves waypoints by up to ~0.7 m.
    items, up = upload3()
    up.start(0.0)
    for seq in range(3):
        out = only(up.receive(from_vehicle(MissionRequestLegacy, seq=seq), 0.1 * seq))
        assert isinstance(out, MissionItemInt) and not isinstance(out, MissionItemLegacy) and out.item == items[seq]
    up.receive(ack(), 0.5)
    assert up.result.legacy_seqs == frozenset() and up.result.legacy_requests == 3


def test_messages_from_other_systems_components_or_for_others_are_ignored():
    _, up = upload3()
    up.start(0.0)
    assert up.receive(MissionRequestInt(src_system=2, src_component=1, target_system=OUR_SYS,
                                        target_component=OUR_COMP, seq=0), 0.1) == []
    assert up.receive(MissionRequestInt(src_system=1, src_component=190, target_system=OUR_SYS,
                                        target_component=OUR_COMP, seq=0), 0.1) == []
    # a request meant for a ground station (255/190) doing its own transfer
    assert up.receive(MissionRequestInt(src_system=1, src_component=1, target_system=255,
                                        target_component=190, seq=0), 0.1) == []
    assert up.receive(from_vehicle(MissionRequestInt, seq=0, mission_type=1), 0.1) == []  # fence
    assert up.receive(from_vehicle(MissionAck, type=codec.MAV_MISSION_DENIED, mission_type=2), 0.1) == []
    assert up.state is State.COUNT_SENT
    assert len(up.receive(req(0), 0.2)) == 1


def test_cancel_tells_the_vehicle_and_fails_cancelled():
    _, up = upload3()
    up.start(0.0)
    out = only(up.cancel(0.5))
    assert isinstance(out, MissionAck) and out.type == codec.MAV_MISSION_OPERATION_CANCELLED
    assert up.error.reason is R.CANCELLED
    assert up.poll(100.0) == [] and up.receive(req(0), 100.0) == []


# ------------------------------------------------------------------------------ download


def test_happy_download_requests_each_item_and_acks():
    items = ardupilot_mission(3)
    dl = DownloadTransfer(peer(), TIMING)
    assert isinstance(only(dl.start(0.0)), MissionRequestList)
    r = only(dl.receive(from_vehicle(MissionCount, count=4), 0.1))
    assert isinstance(r, MissionRequestInt) and r.seq == 0
    for seq in range(4):
        out = only(dl.receive(item_msg(items[seq]), 0.2 + seq))
        if seq < 3:
            assert isinstance(out, MissionRequestInt) and out.seq == seq + 1
        else:
            assert isinstance(out, MissionAck) and out.type == codec.MAV_MISSION_ACCEPTED
    assert dl.result.items == tuple(items) and dl.result.legacy_seqs == frozenset()


def test_download_of_empty_mission_acks_immediately():
    dl = DownloadTransfer(peer(Flavour.PX4), TIMING)
    dl.start(0.0)
    out = only(dl.receive(from_vehicle(MissionCount, count=0), 0.1))
    assert isinstance(out, MissionAck) and out.type == codec.MAV_MISSION_ACCEPTED
    assert dl.result.items == ()


def test_download_lost_request_is_resent_and_duplicates_ignored():
    items = ardupilot_mission(2)
    dl = DownloadTransfer(peer(), TIMING)
    dl.start(0.0)
    dl.receive(from_vehicle(MissionCount, count=3), 0.1)
    dl.receive(item_msg(items[0]), 0.2)  # we now request item 1 ... lost
    again = only(dl.poll(0.2 + 1.5))
    assert isinstance(again, MissionRequestInt) and again.seq == 1
    assert dl.receive(item_msg(items[0]), 1.8) == []  # a late duplicate
    assert dl.receive(item_msg(items[2]), 1.8) == []  # not the one asked for
    assert only(dl.receive(item_msg(items[1]), 1.9)).seq == 2
    dl.receive(item_msg(items[2]), 2.0)
    assert dl.result.items == tuple(items)


def test_download_accepts_legacy_items_and_a_duplicate_count():
    items = ardupilot_mission(1)
    dl = DownloadTransfer(peer(), TIMING)
    dl.start(0.0)
    dl.poll(1.5)  # resend of REQUEST_LIST: two COUNTs will come back
    dl.receive(from_vehicle(MissionCount, count=2), 1.6)
    assert dl.receive(from_vehicle(MissionCount, count=2), 1.61) == []
    dl.receive(item_msg(items[0], legacy=True), 1.7)
    dl.receive(item_msg(items[1], legacy=True), 1.8)
    assert dl.result.legacy_seqs == {0, 1}


def test_download_with_legacy_requests_uses_mission_request():
    dl = DownloadTransfer(peer(), TIMING, legacy_requests=True)
    dl.start(0.0)
    assert isinstance(only(dl.receive(from_vehicle(MissionCount, count=1), 0.1)), MissionRequestLegacy)


def test_download_count_change_mid_transfer_is_protocol_error():
    dl = DownloadTransfer(peer(), TIMING)
    dl.start(0.0)
    dl.receive(from_vehicle(MissionCount, count=3), 0.1)
    dl.receive(from_vehicle(MissionCount, count=5), 0.2)
    assert dl.error.reason is R.PROTOCOL_ERROR


def test_download_denied_while_vehicle_is_busy():
    dl = DownloadTransfer(peer(), TIMING)
    dl.start(0.0)
    dl.receive(ack(codec.MAV_MISSION_DENIED), 0.1)
    assert dl.error.reason is R.DENIED and dl.error.ack_code == codec.MAV_MISSION_DENIED


def test_download_silent_vehicle_exactly_n_retries():
    dl = DownloadTransfer(peer(), Timing(step_timeout_s=0.5, max_retries=3))
    sent = list(dl.start(0.0))
    while not dl.done:
        sent += dl.poll(dl.deadline)
    assert len(sent) == 4 and all(isinstance(m, MissionRequestList) for m in sent)
    assert dl.error.reason is R.TIMEOUT


# ------------------------------------------------------------------------------ clear


def test_clear_accepted_and_refused_and_timeout():
    cl = ClearTransfer(peer(), TIMING)
    assert isinstance(only(cl.start(0.0)), MissionClearAll)
    cl.receive(ack(), 0.1)
    assert cl.done and cl.result is None

    cl = ClearTransfer(peer(), TIMING)
    cl.start(0.0)
    cl.receive(ack(codec.MAV_MISSION_ERROR), 0.1)
    assert cl.error.reason is R.VEHICLE_ERROR and cl.error.ack_code == codec.MAV_MISSION_ERROR

    cl = ClearTransfer(peer(), Timing(step_timeout_s=1.0, max_retries=2))
    sent = list(cl.start(0.0))
    while not cl.done:
        sent += cl.poll(cl.deadline)
    assert len(sent) == 3 and cl.error.reason is R.TIMEOUT


# ------------------------------------------------------------------------------ set current


def cmd_ack(result: int, command: int = codec.MAV_CMD_DO_SET_MISSION_CURRENT) -> CommandAck:
    return from_vehicle(CommandAck, command=command, result=result)


def current(seq: int) -> MissionCurrent:
    return from_vehicle(MissionCurrent, seq=seq, total=5)


def test_set_current_confirmed_by_ack_then_mission_current():
    sc = SetCurrentTransfer(3, peer(), TIMING)
    cmd = only(sc.start(0.0))
    assert isinstance(cmd, CommandLong) and cmd.command == codec.MAV_CMD_DO_SET_MISSION_CURRENT
    assert cmd.param1 == 3.0 and cmd.param2 == 0.0
    req_current = only(sc.receive(cmd_ack(codec.MAV_RESULT_ACCEPTED), 0.1))
    assert isinstance(req_current, CommandLong) and req_current.command == 512 and req_current.param1 == 42
    sc.receive(current(1), 0.2)  # a stale streamed value does not confirm
    assert not sc.done
    sc.receive(current(3), 0.3)
    assert sc.result == 3


def test_set_current_confirmed_by_mission_current_even_if_ack_lost():
    sc = SetCurrentTransfer(2, peer(), TIMING)
    sc.start(0.0)
    sc.receive(current(2), 0.2)
    assert sc.result == 2


def test_set_current_accepted_but_never_confirmed_fails_not_confirmed():
    sc = SetCurrentTransfer(4, peer(), Timing(step_timeout_s=1.0, max_retries=2))
    sc.start(0.0)
    sc.receive(cmd_ack(codec.MAV_RESULT_ACCEPTED), 0.1)
    while not sc.done:
        for m in sc.poll(sc.deadline):
            assert isinstance(m, CommandLong) and m.command == 512
        if not sc.done:
            sc.receive(current(1), sc.deadline - 0.5)
    assert sc.error.reason is R.NOT_CONFIRMED and "vehicle reports item 1" in sc.error.detail


def test_set_current_unsupported_command_falls_back_to_mission_set_current():
    sc = SetCurrentTransfer(2, peer(), TIMING)
    sc.start(0.0)
    fb = only(sc.receive(cmd_ack(codec.MAV_RESULT_UNSUPPORTED), 0.1))
    assert isinstance(fb, MissionSetCurrent) and fb.seq == 2
    sc.receive(current(2), 0.2)
    assert sc.result == 2


def test_set_current_unanswered_command_falls_back_after_two_attempts():
    sc = SetCurrentTransfer(2, peer(), TIMING)
    sent = list(sc.start(0.0))
    sent += sc.poll(1.5)
    sent += sc.poll(3.0)
    assert [type(m) for m in sent] == [CommandLong, CommandLong, MissionSetCurrent]
    assert [m.confirmation for m in sent[:2]] == [0, 1]
    sc.receive(current(2), 3.1)
    assert sc.result == 2


def test_set_current_denied():
    sc = SetCurrentTransfer(9, peer(), TIMING)
    sc.start(0.0)
    sc.receive(cmd_ack(codec.MAV_RESULT_DENIED), 0.1)
    assert sc.error.reason is R.DENIED and sc.error.ack_code == codec.MAV_RESULT_DENIED


def test_set_current_ignores_acks_of_other_commands():
    sc = SetCurrentTransfer(1, peer(), TIMING)
    sc.start(0.0)
    assert sc.receive(cmd_ack(codec.MAV_RESULT_DENIED, command=511), 0.1) == []
    assert not sc.done


def test_set_current_silent_vehicle_times_out_after_n_retries():
    sc = SetCurrentTransfer(1, peer(), TIMING)
    sent = list(sc.start(0.0))
    while not sc.done:
        sent += sc.poll(sc.deadline)
    assert len(sent) == 1 + TIMING.max_retries
    assert sc.error.reason is R.TIMEOUT


# ------------------------------------------------------------------------------ validation


@pytest.mark.parametrize(
    "mutate, fragment",
    [
        (lambda its: its[:1] + its[2:], "contiguous"),
        (lambda its: [its[0], its[1].with_seq(1), MissionItem(seq=2, mission_type=1, lat_deg=1, lon_deg=1)], "mission_type"),
        (lambda its: its[:1] + [MissionItem(seq=1, frame=1, lat_deg=1, lon_deg=1)], "unsupported frame"),
        (lambda its: its[:1] + [MissionItem(seq=1, command=12345, lat_deg=1, lon_deg=1)], "unknown command"),
        (lambda its: its[:1] + [MissionItem(seq=1, lat_deg=91.0, lon_deg=8.0)], "out of range"),
        (lambda its: its[:1] + [MissionItem(seq=1, lat_deg=47.0, lon_deg=-181.0)], "out of range"),
        (lambda its: its[:1] + [MissionItem(seq=1, lat_deg=0.0, lon_deg=0.0)], "lat 0, lon 0"),
        (lambda its: its[:1] + [MissionItem(seq=1, lat_deg=47.0, lon_deg=8.0, alt_m=math.nan)], "finite"),
        (lambda its: its[:1] + [MissionItem(seq=1, lat_deg=47.0, lon_deg=8.0, alt_m=1e6)], "altitude"),
        (lambda its: its[:1] + [MissionItem(seq=1, lat_deg=47.0, lon_deg=8.0, param1=math.inf)], "param1"),
        (lambda its: its[:1] + [MissionItem(seq=1, lat_deg=47.0, lon_deg=8.0, current=3)], "current"),
    ],
)
def test_validation_rejects_bad_missions_before_the_first_byte(mutate, fragment):
    items = mutate(ardupilot_mission(2))
    up = UploadTransfer(items, peer(), TIMING)
    assert up.start(0.0) == [] and up.sent_count == 0
    assert up.error.reason is R.INVALID_MISSION and fragment in up.error.detail


def test_validation_accepts_nan_params_do_commands_and_ardupilot_home_at_zero():
    items = [
        MissionItem(seq=0, frame=0, lat_deg=0.0, lon_deg=0.0, alt_m=0.0),  # home before EKF origin
        MissionItem(seq=1, command=22, lat_deg=0.0, lon_deg=0.0, alt_m=50.0),  # takeoff "here"
        MissionItem(seq=2, lat_deg=47.4, lon_deg=8.5, alt_m=100.0, param4=math.nan),
        MissionItem(seq=3, command=178, frame=2, param2=15.0),  # DO_CHANGE_SPEED
    ]
    validate_mission(items, flavour=Flavour.ARDUPILOT)
    with pytest.raises(MissionError):
        validate_mission([it.with_seq(i) for i, it in enumerate(items[2:] + waypoints(1, lat0=-47))] +
                         [MissionItem(seq=3, lat_deg=0.0, lon_deg=0.0)], flavour=Flavour.PX4)


def test_error_message_is_one_line_with_reason_detail_and_code():
    e = MissionError(R.NO_SPACE, ack_code=4, detail="vehicle rejected the upload", restored=True)
    s = str(e)
    assert "\n" not in s and s.startswith("no space: vehicle rejected the upload")
    assert "vehicle code 4" in s and "previous mission restored" in s


def test_set_current_on_a_do_item_is_confirmed_by_the_next_nav_item():
    # ArduPilot executes a DO item made current at once and reports the next nav command.
    from companion.mavlink.mission_protocol import next_nav_seq
    from companion.core.model import MAV_CMD_DO_CHANGE_SPEED, MissionItem

    items = [MissionItem(seq=0), MissionItem(seq=1), MissionItem(seq=2, command=MAV_CMD_DO_CHANGE_SPEED),
             MissionItem(seq=3), MissionItem(seq=4)]
    assert next_nav_seq(items, 2) == 3 and next_nav_seq(items, 1) == 1 and next_nav_seq(None, 2) == 2
    sc = SetCurrentTransfer(2, peer(), TIMING, accept_through=next_nav_seq(items, 2))
    sc.start(0.0)
    sc.receive(cmd_ack(codec.MAV_RESULT_ACCEPTED), 0.1)
    sc.receive(current(4), 0.2)  # beyond the nav item: not what we asked for
    assert not sc.done
    sc.receive(current(3), 0.3)
    assert sc.result == 3


def test_a_stale_request_of_an_earlier_transfer_before_the_first_request_is_ignored():
    # A re-request from the previous (partial) write crossing our MISSION_COUNT in flight must
    # not kill the new upload: the vehicle asks for item 0 once it has the count.
    items, up = upload3()
    up.start(0.0)
    assert up.receive(from_vehicle(MissionRequestLegacy, seq=2), 0.05) == []
    assert not up.done and "ignored request for item 2" in up.log[-1]
    for seq in range(3):
        out = only(up.receive(from_vehicle(MissionRequestLegacy, seq=seq), 0.1 + 0.1 * seq))
        assert out.item == items[seq]
    up.receive(ack(), 0.5)
    assert up.result.count == 3
