"""The shared decision core: what it asks the harness to put on the vehicle, and how it takes
the harness's answers (applied, failed), with no sockets and scripted times."""

from __future__ import annotations

import dataclasses

from companion.core.avoidance import AvoidanceCore
from companion.config import CompanionConfig
from companion.core.geo import GeoOrigin, local_to_geodetic
from companion.core.model import MAV_CMD_NAV_TAKEOFF, MissionItem, OwnState, TrafficReport

HOME = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0)


def operator_mission() -> list[MissionItem]:
    items = [MissionItem(seq=0, lat_deg=HOME.lat_deg, lon_deg=HOME.lon_deg, alt_m=488.0, frame=0)]
    for k, (n, e) in enumerate([(0.0, 0.0), (4000.0, 0.0)], start=1):
        lat, lon, _ = local_to_geodetic(HOME, n, e, 100.0)
        items.append(MissionItem(seq=k, lat_deg=lat, lon_deg=lon, alt_m=100.0))
    return items


def own_at(t: float) -> OwnState:
    return OwnState(t_s=t, north_m=20.0 * t, east_m=0.0, alt_m=100.0, v_north_mps=20.0, v_east_mps=0.0)


def intruder(t: float) -> TrafficReport:
    return TrafficReport(t_s=t, source="adsb", track_id=0xA1B2C3, north_m=3000.0 - 40.0 * t, east_m=10.0,
                         alt_m=100.0, v_north_mps=-40.0)


def core() -> AvoidanceCore:
    c = AvoidanceCore(CompanionConfig(), home=HOME, flavour="ardupilot")
    c.set_operator_mission(operator_mission())
    return c


def first_change(c: AvoidanceCore, t0: float = 0.0, events: list | None = None):  # noqa: ANN201
    for k in range(60):
        t = t0 + 0.5 * k
        c.on_report(intruder(t), t, own_at(t))
        r = c.cycle(t, own_at(t), vehicle_current_seq=2)
        if events is not None:
            events.extend(r.events)
        if r.change is not None:
            return t, r
    raise AssertionError("no avoidance requested")


def test_head_on_threat_asks_for_a_spliced_avoidance_mission() -> None:
    c = core()
    events: list = []
    t, r = first_change(c, events=events)
    assert r.change.kind == "avoid"
    items = r.change.items
    assert items[0].seq == 0 and items[0].frame == 0  # ArduPilot home kept at seq 0
    assert [i.seq for i in items] == list(range(len(items)))
    assert len(items) > len(operator_mission())
    assert r.change.current_seq == 2  # the first inserted item
    assert "manoeuvre" in [e["type"] for e in r.events]
    # the threat was reported first, as an advisory, and the manoeuvre came once the volume was
    # within planner.manoeuvre_within_s (25 s; the intruder closes at 60 m/s from 3 km)
    kinds = [e["type"] for e in events]
    assert kinds.index("threat") < kinds.index("manoeuvre")
    t_threat = next(e["t_s"] for e in events if e["type"] == "threat")
    assert t_threat < t - 5.0
    assert (3000.0 - 60.0 * t - 150.0) / 60.0 <= CompanionConfig().planner.manoeuvre_within_s + 0.5
    assert c.active is None  # nothing is active until the harness says it was applied


def test_applied_then_restore_hands_back_the_operator_mission() -> None:
    c = core()
    t, r = first_change(c)
    ev = c.applied(r.change, t + 0.3)
    assert ev["type"] == "upload" and c.active is r.change.spliced
    restore = c.restore_now(vehicle_current_seq=r.change.current_seq + 1)
    assert restore is not None and restore.kind == "restore"
    assert [(i.lat_deg, i.lon_deg) for i in restore.items] == [(i.lat_deg, i.lon_deg) for i in operator_mission()]
    ev = c.applied(restore, t + 1.0)
    assert ev["type"] == "restore" and c.active is None


def test_failed_upload_with_operator_mission_back_replans_from_scratch() -> None:
    c = core()
    t, r = first_change(c)
    ev = c.failed(r.change, t + 2.0, "timeout", operator_mission_on_vehicle=True)
    assert ev["type"] == "error" and c.active is None and c.wanted is None
    # The planner forgot its plan, so the next cycle asks for the avoidance again instead of
    # believing it is already being flown.
    t2 = t + 2.5
    c.on_report(intruder(t2), t2, own_at(t2))
    again = c.cycle(t2, own_at(t2), vehicle_current_seq=2)
    assert again.change is not None and again.change.kind == "avoid"


def test_new_operator_mission_ends_the_avoidance_bookkeeping() -> None:
    c = core()
    t, r = first_change(c)
    c.applied(r.change, t + 0.3)
    c.set_operator_mission(operator_mission()[:2] + [operator_mission()[2].with_seq(2)])
    assert c.active is None and c.restore_now(2) is None


def test_no_mission_no_decision() -> None:
    c = AvoidanceCore(CompanionConfig(), home=HOME)
    r = c.cycle(0.0, own_at(0.0), vehicle_current_seq=1)
    assert r.decision is None and r.change is None


def test_mission_completed_on_our_avoidance_hands_the_operator_mission_back() -> None:
    c = core()
    t, r = first_change(c)
    c.applied(r.change, t + 0.3)
    done = c.cycle(t + 60.0, own_at(t + 60.0), vehicle_current_seq=len(r.change.items) - 1, mission_complete=True)
    assert done.change is not None and done.change.kind == "restore"
    assert len(done.change.items) == len(operator_mission())
    assert done.change.current_seq == len(operator_mission()) - 1  # the operator's last item
    again = c.cycle(t + 60.5, own_at(t + 60.5), vehicle_current_seq=len(r.change.items) - 1, mission_complete=True)
    assert again.change is None  # one restore in flight is enough


def test_a_threat_at_the_volume_edge_is_one_alert_not_many() -> None:
    """A track that drops in and out of the threats every cycle (its uncertainty grows between
    reports) raises one threat event; 'clear' comes only after clear_dwell_s without a threat."""
    from companion.core.model import ThreatLevel
    from companion.planner import Decision, ThreatInfo

    cfg = CompanionConfig()
    core = AvoidanceCore(cfg, home=HOME)
    th = ThreatInfo(track_id=7, is_radar=False, level=ThreatLevel.ADVISORY, t_cpa_s=50.0, d_cpa_m=200.0,
                    horizontal_cpa_m=200.0, vertical_cpa_m=0.0, t_entry_s=45.0)
    on = Decision(action="none", plan=None, threats=(th,), level=ThreatLevel.ADVISORY)
    off = Decision(action="none", plan=None, threats=(), level=ThreatLevel.NONE)
    kinds = []
    t = 0.0
    for k in range(20):  # in, out, in, out ... every 0.5 s for 10 s
        kinds += [e.TYPE for e in core._threat_events(t, on if k % 2 == 0 else off)]
        t += 0.5
    assert kinds == ["threat"]
    for _ in range(int(cfg.safety.clear_dwell_s / 0.5) + 1):  # then gone for good
        kinds += [e.TYPE for e in core._threat_events(t, off)]
        t += 0.5
    assert kinds == ["threat", "clear"]
    assert [e.TYPE for e in core._threat_events(t, on)] == ["threat"]  # a new alert after the clear


def _near_threat_core() -> tuple[AvoidanceCore, float]:
    # a head-on intruder close enough that the very first cycle, at the start point, avoids it
    c = core()
    for k in range(3):
        t = 0.5 * k
        c.on_report(TrafficReport(t_s=t, source="adsb", track_id=0xA1B2C3, north_m=1200.0 - 40.0 * t, east_m=10.0,
                                  alt_m=100.0, v_north_mps=-40.0), t, own_at(0.0))
    return c, 1.0


def test_a_decision_at_the_start_point_splices_after_it_not_before_it() -> None:
    # The vehicle sits on item 1 (the start point) and has not sequenced yet: current is 1. The
    # avoidance must rejoin the route ahead (item 2), and its operator current must be 2, or
    # every later re-plan would route the detour back to the start point behind the vehicle.
    c, t = _near_threat_core()
    r = c.cycle(t, OwnState(t_s=t, north_m=0.0, east_m=0.0, alt_m=100.0, v_north_mps=20.0, v_east_mps=0.0),
                vehicle_current_seq=1)
    assert r.change is not None and r.change.kind == "avoid"
    assert r.change.spliced.operator_current_seq == 2
    assert all(w.north_m > 0.0 for w in r.decision.plan.waypoints), "no waypoint back at or behind the start"


def test_away_from_the_start_point_current_1_is_still_the_next_waypoint() -> None:
    # 500 m short of item 1 (e.g. AUTO engaged away from it): item 1 is still to be flown
    c, t = _near_threat_core()
    own = OwnState(t_s=t, north_m=-500.0, east_m=0.0, alt_m=100.0, v_north_mps=20.0, v_east_mps=0.0)
    r = c.cycle(t, own, vehicle_current_seq=1)
    assert r.change is not None and r.change.spliced.operator_current_seq == 1


def test_a_takeoff_start_item_or_a_vehicle_below_its_start_point_keeps_item_1() -> None:
    # on the ground under the start point (100 m below it): not reached, must not be skipped
    c, t = _near_threat_core()
    own = OwnState(t_s=t, north_m=0.0, east_m=0.0, alt_m=0.0, v_north_mps=0.0, v_east_mps=0.0)
    assert c._past_start_point(1, own) == 1
    # a takeoff item at the vehicle's position: never skipped
    items = operator_mission()
    items[1] = dataclasses.replace(items[1], command=MAV_CMD_NAV_TAKEOFF)
    c.set_operator_mission(items)
    at = OwnState(t_s=t, north_m=0.0, east_m=0.0, alt_m=100.0, v_north_mps=20.0, v_east_mps=0.0)
    assert c._past_start_point(1, at) == 1


def test_a_new_operator_mission_is_planned_on_not_the_one_converted_before() -> None:
    # the route's waypoints are converted from lat/lon once per operator mission: a new mission
    # (a ground station's) must be what the next decision plans on
    c = core()
    t, r = first_change(c)
    assert r.change.kind == "avoid"
    moved = operator_mission()
    lat, lon, _ = local_to_geodetic(HOME, 0.0, 4000.0, 100.0)  # the route now runs east
    moved[2] = dataclasses.replace(moved[2], lat_deg=lat, lon_deg=lon)
    c.set_operator_mission(moved)
    t += 0.5
    c.on_report(intruder(t), t, own_at(t))
    r = c.cycle(t, own_at(t), vehicle_current_seq=2)
    # the head-on intruder on the old northbound route is no threat to the eastbound one
    assert r.change is None and r.decision is not None and r.decision.action == "none", r.decision
    assert c._operator_wps is not None and c._operator_wps[-1][1].east_m > 3999.0
