"""Every fault the UDP reliability tests drive, here in scripted time with no sockets: link
loss, blind telemetry, reboot, an external mission change, a NACKing or silent vehicle, a
concurrent uploader, ArduPilot's truncation window, a failed speed change, PX4's "no mission"
MISSION_CURRENT, PX4's feasibility STATUSTEXT and PX4's duplicate ADS-B."""

from __future__ import annotations

import pytest

from companion.core.events import ErrorEvent, MissionEndMidTransferEvent, SpeedCommandEvent
from companion.mavlink import messages as m
from companion.mavlink.supervisor import BlindState, LinkState, MissionState, TransferState
from tests.fakes.autopilot import VEHICLE_COMP, VEHICLE_SYS
from tests.supervisor.harness import NORTH_ROUTE, PLANE_AUTO, PLANE_RTL, Bench, cfg, head_on, route
from tests.supervisor.planners import ScriptedPlanner

OPERATOR = route(NORTH_ROUTE)


def mission_msgs(b: Bench, since: float) -> list[m.Message]:
    kinds = (m.MissionCount, m.MissionWritePartialList, m.MissionItemInt, m.MissionRequestList, m.MissionRequestInt)
    return [msg for t, msg in b.up if t >= since and isinstance(msg, kinds)]


def test_link_loss_blind_no_decisions_no_transfers_then_recovery() -> None:
    b = Bench(planner=ScriptedPlanner(avoid_at_s=12.0))
    b.run_until(lambda: b.sup.ready, 10.0, "ready")
    b.blackout = True
    t_lost = b.run_until(lambda: b.sup.link_state is LinkState.LOST, 5.0, "link lost")
    assert b.sup.blind_state is BlindState.NO_HEARTBEAT and b.kinds()[-1] == "link_lost"
    cycles = b.sup.counters.cycles
    b.run_for(10.0)  # the planner would avoid at 12 s: not while blind
    assert b.sup.counters.cycles == cycles and not mission_msgs(b, t_lost) and not b.of("upload")
    assert b.sup.counters.blind_cycles > 0
    b.blackout = False
    b.run_until(lambda: b.of("link_recovered"), 5.0, "link recovered")
    assert any("link to companion recovered" in t for t in b.announced)
    b.run_until(lambda: b.of("upload"), 10.0, "the avoidance once the link is back")
    assert b.kinds().index("link_recovered") < b.kinds().index("upload")


def test_dead_position_stream_is_blind_though_heartbeats_continue() -> None:
    b = Bench(planner=ScriptedPlanner(avoid_at_s=1e9))
    b.run_until(lambda: b.sup.counters.cycles > 3, 10.0, "cycles")
    b.position_silent = True
    b.run_until(lambda: b.of("telemetry_lost"), 5.0, "telemetry lost")
    assert b.sup.blind_state is BlindState.STALE_TELEMETRY and b.sup.link_state is LinkState.UP
    cycles = b.sup.counters.cycles
    b.run_for(3.0)
    assert b.sup.counters.cycles == cycles
    b.position_silent = False
    b.run_until(lambda: b.of("telemetry_recovered"), 5.0, "telemetry back")
    b.run_until(lambda: b.sup.counters.cycles > cycles + 3, 5.0, "cycles again")


def test_reboot_resets_tracks_re_requests_streams_and_restores_the_avoidance() -> None:
    b = Bench(traffic=head_on(), planner=ScriptedPlanner(avoid_at_s=3.0))
    b.run_until(lambda: b.of("upload"), 20.0, "an avoidance")
    assert b.sup.core is not None and len(b.sup.core.tracker) == 1
    t_reboot = b.t
    b.reboot()
    b.run_until(lambda: b.of("vehicle_reboot"), 3.0, "the reboot noticed")
    assert len(b.sup.core.tracker) == 0  # stamped on the old time base: dropped
    assert b.sup.clock.reboots == 1 and b.sup.counters.reboots == 1
    assert {c.command for c in b.sent(m.CommandLong, t_reboot)} >= {511, 512}  # rates and home asked again
    b.run_until(lambda: b.of("restore"), 15.0, "the avoidance restored after the reboot")
    assert b.holds(OPERATOR)
    b.run_until(lambda: b.sup.counters.cycles > 0 and len(b.sup.core.tracker) == 1, 5.0,
                "the intruder tracked again on the new time base")


def test_mission_changed_outside_is_adopted_as_the_operator_plan() -> None:
    b = Bench(planner=ScriptedPlanner(avoid_at_s=1e9))
    b.run_until(lambda: b.sup.ready, 10.0, "ready")
    new = route([(0.0, 0.0, 120.0), (1000.0, 500.0, 120.0)])
    b.ap.mission = list(new)  # a ground station uploaded (total 2 instead of 4)
    b.run_until(lambda: b.of("mission_changed_outside"), 5.0, "the change noticed")
    b.run_until(lambda: len(b.of("operator_mission")) == 2, 5.0, "the new plan read")
    assert b.of("operator_mission")[1].why == "changed_outside"
    assert b.sup.core is not None and b.sup.core.operator_items == new
    n_downloads = b.sup.counters.downloads
    b.run_for(10.0)
    assert b.sup.counters.downloads == n_downloads  # read once, not again and again


def test_nacking_vehicle_keeps_the_operator_mission_backs_off_then_uploads() -> None:
    b = Bench(planner=ScriptedPlanner(avoid_at_s=3.0, refire=True))
    b.run_until(lambda: b.sup.ready, 10.0, "ready")
    b.mission_mode = "nack"
    b.run_until(lambda: b.sup.counters.uploads_failed >= 3, 40.0, "three NACKed uploads")
    err = b.of("error")[0]
    assert isinstance(err, ErrorEvent) and err.what == "avoid upload failed" and "vehicle error" in err.reason
    assert b.holds(OPERATOR)
    assert any("upload failed" in t for t in b.announced)
    # Retries back off: the gaps between attempts grow.
    starts = [t for t, msg in b.up if isinstance(msg, (m.MissionCount, m.MissionWritePartialList))]
    gaps = [b2 - a for a, b2 in zip(starts, starts[1:]) if b2 - a > 0.2]
    assert len(gaps) >= 2 and gaps[1] > gaps[0], gaps
    b.mission_mode = "normal"
    b.run_until(lambda: b.sup.counters.uploads_ok >= 1, 30.0, "an upload once accepted")
    assert b.sup.core is not None and b.sup.core.active is not None and b.holds(b.sup.core.active.items)


@pytest.mark.parametrize("items_before_silence", [0, 2])
def test_silent_vehicle_never_leaves_a_partial_mission(items_before_silence: int) -> None:
    b = Bench(planner=ScriptedPlanner(avoid_at_s=3.0, refire=True))
    b.run_until(lambda: b.sup.ready, 10.0, "ready")
    written = {"n": 0}

    def go_silent(msg: m.Message, _t: float) -> None:
        if isinstance(msg, (m.MissionItemInt, m.MissionItemLegacy)):
            written["n"] += 1
            if written["n"] > items_before_silence:
                b.mission_mode = "silent"
        elif isinstance(msg, (m.MissionCount, m.MissionWritePartialList)) and items_before_silence == 0:
            b.mission_mode = "silent"

    b.hooks_up.append(go_silent)
    b.run_until(lambda: b.sup.counters.uploads_failed >= 1, 60.0, "a failed upload")
    assert b.sup.counters.uploads_ok == 0
    b.hooks_up.clear()
    b.mission_mode = "normal"
    b.run_until(lambda: b.sup.settled and (b.sup.counters.uploads_ok >= 1), 60.0, "a repairing upload")
    core = b.sup.core
    assert core is not None
    assert b.holds(OPERATOR) or (core.active is not None and b.holds(core.active.items))


def test_concurrent_uploader_is_denied_then_we_get_through() -> None:
    b = Bench(planner=ScriptedPlanner(avoid_at_s=4.0, refire=True))
    b.run_until(lambda: b.sup.ready, 10.0, "ready")
    # A ground station starts an upload at 3.5 s and goes quiet (the vehicle cancels after 8 s).
    b.run_for(3.5 - b.t)
    gcs = m.MissionCount(src_system=255, src_component=190, target_system=VEHICLE_SYS,
                         target_component=VEHICLE_COMP, count=3)
    b.ap.handle(gcs, b.t)
    b.run_until(lambda: b.sup.counters.uploads_failed >= 1, 20.0, "a DENIED upload")
    assert "denied" in b.of("error")[0].reason
    b.run_until(lambda: b.of("upload"), 30.0, "our upload once the other gave up")
    assert b.sup.core is not None and b.holds(b.sup.core.active.items)


@pytest.mark.parametrize("cause", ["mission_state", "mode"])
def test_mission_end_mid_transfer_resumes_the_next_unflown_item_and_auto(cause: str) -> None:
    b = Bench(planner=ScriptedPlanner(avoid_at_s=3.0), custom_mode=PLANE_AUTO)
    b.run_until(lambda: b.sup.ready, 10.0, "ready")
    fired = {"done": False}

    def end_mission(msg: m.Message, _t: float) -> None:
        # The first write of the avoidance: the vehicle reports it ran out of mission.
        if not fired["done"] and isinstance(msg, (m.MissionCount, m.MissionWritePartialList, m.MissionItemInt)):
            fired["done"] = True
            if cause == "mission_state":
                b.mission_state = 5  # MISSION_STATE_COMPLETE (Plane loiters, still in AUTO)
                b.send_down(b._from_vehicle(m.MissionCurrent, seq=b.ap.current_seq, total=3, mission_state=5))
            else:
                b.custom_mode = PLANE_RTL  # it left AUTO
                b.send_down(b._from_vehicle(m.Heartbeat, type=1, autopilot=3, base_mode=217,
                                            custom_mode=PLANE_RTL, system_status=4))

    b.hooks_up.append(end_mission)
    b.run_until(lambda: b.of("mission_end_mid_transfer"), 30.0, "the aftermath handled")
    b.run_for(1.0)  # let the last commands reach the vehicle
    ev = b.of("mission_end_mid_transfer")[0]
    assert isinstance(ev, MissionEndMidTransferEvent)
    core = b.sup.core
    assert core is not None and core.active is not None and b.holds(core.active.items)
    assert ev.resume_seq == core.active.current_seq and b.ap.current_seq == ev.resume_seq
    t_up = b.of("upload")[0].t_s
    set_current = [c for c in b.commands(224) if int(c.param1) == ev.resume_seq]
    assert len(set_current) >= 2  # the transfer's own, then the resume after it
    modes = b.commands(176)
    if cause == "mode":
        assert ev.resumed_auto and modes and int(modes[-1].param2) == PLANE_AUTO and b.custom_mode == PLANE_AUTO
    else:
        assert not ev.resumed_auto and not modes  # still in AUTO: no mode change
    assert t_up is not None


def test_mission_end_mid_transfer_does_not_set_auto_if_it_was_not_flying_auto() -> None:
    b = Bench(planner=ScriptedPlanner(avoid_at_s=3.0), custom_mode=15)  # GUIDED
    b.run_until(lambda: b.sup.ready, 10.0, "ready")

    def end_mission(msg: m.Message, _t: float) -> None:
        if isinstance(msg, (m.MissionWritePartialList, m.MissionCount)) and b.mission_state != 5:
            b.mission_state = 5
            b.send_down(b._from_vehicle(m.MissionCurrent, seq=b.ap.current_seq, total=3, mission_state=5))

    b.hooks_up.append(end_mission)
    b.run_until(lambda: b.of("mission_end_mid_transfer"), 30.0, "the aftermath handled")
    assert not b.commands(176) and b.custom_mode == 15


def test_failed_speed_avoidance_commands_the_operator_speed_back() -> None:
    # The vehicle stores item 2 wrongly: verification fails after the DO_CHANGE_SPEED item may
    # already have run; the protocol restores the operator's mission and the speed must go back.
    corrupt = {"on": False}

    def store(item):  # noqa: ANN001, ANN202
        from dataclasses import replace
        return replace(item, alt_m=item.alt_m + 7.0) if corrupt["on"] and item.command == 16 else item

    b = Bench(planner=ScriptedPlanner(avoid_at_s=3.0, speed_mps=15.0), corrupt_store=store)
    b.run_until(lambda: b.sup.ready, 10.0, "ready")
    corrupt["on"] = True
    b.hooks_up.append(lambda msg, _t: corrupt.update(on=False) if isinstance(msg, m.MissionRequestList) else None)
    b.run_until(lambda: b.sup.counters.uploads_failed >= 1 and b.sup.settled, 30.0, "the failed speed avoidance")
    speed = b.of("speed_command")
    assert speed and isinstance(speed[0], SpeedCommandEvent) and speed[0].why == "failed_avoidance"
    cmds = b.commands(178)
    assert cmds and cmds[-1].param2 == pytest.approx(speed[0].speed_mps)
    assert speed[0].speed_mps == pytest.approx(b.cfg.vehicle.cruise_speed_mps)  # the operator's speed
    assert b.holds(OPERATOR)


def test_unchanged_plan_is_not_uploaded_again() -> None:
    class Repeating(ScriptedPlanner):
        """Asks for the very same avoidance every cycle (a planner that cannot make up its mind)."""

        def decide(self, *, now, own, tracks, route):  # noqa: ANN001, ANN202
            d = super().decide(now=now, own=own, tracks=tracks, route=route)
            if self.fired and self.first is None and d.plan is not None:
                self.first = d.plan
            if d.action == "keep" and self.first is not None:
                from companion.planner import Decision
                return Decision(action="avoid", plan=self.first, threats=(), level=d.level)
            return d

    p = Repeating(avoid_at_s=3.0)
    p.first = None
    b = Bench(planner=p)
    b.run_until(lambda: b.of("upload"), 20.0, "the avoidance")
    writes = len([1 for _, msg in b.up if isinstance(msg, m.MissionItemInt)])
    b.run_for(10.0)
    assert len(b.of("upload")) == 1
    assert len([1 for _, msg in b.up if isinstance(msg, m.MissionItemInt)]) == writes
    assert b.sup.counters.unchanged_plans_skipped >= 10


def test_verify_uploads_false_uploads_and_sets_current_without_downloading() -> None:
    b = Bench(cfg(mission={"verify_uploads": False}), planner=ScriptedPlanner(avoid_at_s=3.0))
    b.run_until(lambda: b.sup.ready, 10.0, "ready")
    t0 = b.t
    b.run_until(lambda: b.of("upload"), 20.0, "the avoidance")
    assert not b.sent(m.MissionRequestList, t0)  # no verification download
    up = b.of("upload")[0]
    assert up.verified is False and b.ap.current_seq == up.current_seq
    assert b.sup.core is not None and b.holds(b.sup.core.active.items)


def test_px4_no_mission_is_not_a_change_and_is_not_re_downloaded() -> None:
    # PX4 reports MISSION_CURRENT.total 65535 for "no mission"; the decoder delivers 0.
    b = Bench(flavour="px4", mission=[], planner=ScriptedPlanner(avoid_at_s=1e9))
    b.run_until(lambda: b.sup.ready, 10.0, "ready")
    assert b.of("operator_mission")[0].items == 0
    b.run_for(20.0)
    assert b.sup.counters.downloads == 1 and not b.of("mission_changed_outside")
    assert len(b.sent(m.MissionRequestList)) == 1


def test_px4_feasibility_rejection_after_an_accepted_upload_is_a_failure_and_restores() -> None:
    b = Bench(flavour="px4", mission=route(NORTH_ROUTE, flavour="px4"), planner=ScriptedPlanner(avoid_at_s=3.0))
    b.run_until(lambda: b.sup.ready, 10.0, "ready")

    def reject(msg: m.Message, _t: float) -> None:
        if isinstance(msg, m.MissionItemInt) and msg.item.seq == len(b.sup.core.operator_items):  # type: ignore[union-attr]
            b.send_down(b._from_vehicle(m.Statustext, severity=3,
                                        text="Mission rejected: Landing waypoint/pattern required"), delay_s=0.05)

    b.hooks_up.append(reject)
    b.run_until(lambda: b.of("restore"), 30.0, "the operator's mission back")
    errs = [e for e in b.of("error") if "rejected" in e.reason]
    assert errs and errs[0].what == "avoid upload failed"
    assert b.sup.counters.feasibility_rejections == 1
    assert b.holds(route(NORTH_ROUTE, flavour="px4")) and b.sup.core.active is None  # type: ignore[union-attr]


def test_px4_duplicate_adsb_is_one_track_and_the_forwarded_copy_needs_trust() -> None:
    forwarded = head_on(src_system=42, src_component=200)  # the injecting sender's copy
    own = head_on()  # PX4's re-emission from 1/1

    def both(t: float) -> list[m.Message]:
        return forwarded(t) + own(t)

    b = Bench(cfg(mavlink={"trusted_traffic_sources": [42]}), flavour="px4",
              mission=route(NORTH_ROUTE, flavour="px4"), traffic=both, planner=ScriptedPlanner(avoid_at_s=1e9))
    b.run_until(lambda: b.sup.ready, 10.0, "ready")
    b.run_for(10.0)
    core = b.sup.core
    assert core is not None and len(core.tracker) == 1
    assert core.tracker.counters["duplicate_reports"] >= 8 and core.tracker.counters["suspect"] == 0
    assert b.sup.counters.duplicate_reports >= 8 and b.sup.counters.rejected_reports == 0
    # Without trust the forwarded copy is refused (counted), PX4's re-emission is taken.
    b2 = Bench(flavour="px4", mission=route(NORTH_ROUTE, flavour="px4"), traffic=both,
               planner=ScriptedPlanner(avoid_at_s=1e9))
    b2.run_until(lambda: b2.sup.ready, 10.0, "ready")
    b2.run_for(5.0)
    assert b2.sup.core is not None and len(b2.sup.core.tracker) == 1
    assert b2.sup.counters.untrusted_messages >= 4


def test_transfers_run_one_at_a_time_and_the_newest_plan_supersedes() -> None:
    b = Bench(planner=ScriptedPlanner(avoid_at_s=3.0, restore_at_s=3.2), latency_s=0.2)
    b.run_until(lambda: b.sup.ready, 10.0, "ready")
    b.run_until(lambda: b.sup.settled and b.t > 10.0, 30.0, "settled")
    # The avoidance was being uploaded when the restore came: one transfer at a time, the
    # vehicle ends on the operator's mission.
    assert b.holds(OPERATOR) and b.sup.core is not None and b.sup.core.active is None
    assert b.sup.transfer_state is TransferState.IDLE and b.sup.mission_state is MissionState.KNOWN


def test_restore_after_an_unrestored_failure_keeps_current_inside_the_operator_mission() -> None:
    short = route([(0.0, 0.0, 100.0), (3000.0, 0.0, 100.0)])  # home + 2 items
    b = Bench(mission=short, planner=ScriptedPlanner(avoid_at_s=3.0))
    b.run_until(lambda: b.sup.ready, 10.0, "ready")

    def silence(msg: m.Message, _t: float) -> None:
        if isinstance(msg, (m.MissionItemInt, m.MissionItemLegacy)):
            b.mission_mode = "silent"
            b.ap.current_seq = 4  # it was flying an avoidance item beyond the operator's mission

    b.hooks_up.append(silence)
    b.run_until(lambda: b.sup.counters.uploads_failed >= 1, 30.0, "a failed, unrestored upload")
    b.hooks_up.clear()
    b.mission_mode = "normal"
    b.run_until(lambda: b.of("restore"), 30.0, "the operator's mission back")
    assert b.holds(short)
    assert not [e for e in b.of("error") if "invalid mission" in e.reason]
    assert b.of("restore")[0].current_seq == 2
