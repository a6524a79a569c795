"""Mission splicing and restore: ArduPilot (home at 0) and PX4 flavours, speed changes."""

from __future__ import annotations

import math

import pytest

from companion.core.geo import GeoOrigin, local_to_geodetic
from companion.core.splice import (
    SpliceError,
    item_to_waypoint,
    mission_waypoints,
    operator_seq_after,
    restore_mission,
    route_context,
    speed_item,
    splice_avoidance,
    waypoint_to_item,
)
from companion.core.model import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_INT,
    Manoeuvre,
    MissionItem,
    OwnState,
    Waypoint,
)
from companion.planner import AvoidancePlan

HOME = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0)
OWN = OwnState(t_s=0.0, north_m=500.0, east_m=0.0, alt_m=100.0, v_north_mps=20.0, v_east_mps=0.0)


def wp_item(seq: int, n: float, e: float, alt: float = 100.0) -> MissionItem:
    return waypoint_to_item(Waypoint(north_m=n, east_m=e, alt_m=alt), seq, HOME)


def ardupilot_mission() -> list[MissionItem]:
    lat, lon, alt = local_to_geodetic(HOME, 0.0, 0.0, 0.0)
    home = MissionItem(seq=0, lat_deg=lat, lon_deg=lon, alt_m=alt, frame=0)  # home is AMSL
    return [home, wp_item(1, 0, 0), wp_item(2, 2000, 0), wp_item(3, 4000, 0), wp_item(4, 4000, 2000)]


def px4_mission() -> list[MissionItem]:
    return [wp_item(0, 0, 0), wp_item(1, 2000, 0), wp_item(2, 4000, 0), wp_item(3, 4000, 2000)]


def plan(wps: list[Waypoint], rejoin_index: int = 0, kind: Manoeuvre = Manoeuvre.RIGHT) -> AvoidancePlan:
    return AvoidancePlan(
        manoeuvre=kind, waypoints=tuple(wps), rejoin_index=rejoin_index, threat_ids=(0xA1,),
        t_cpa_s=30.0, d_cpa_m=0.0, distance_to_first_m=400.0, time_to_first_s=20.0,
        rate_of_turn_rad_s=0.2, manoeuvre_time_s=8.0, predicted_min_separation_m=180.0, feasible=True,
    )


SIDE = [Waypoint(north_m=1000.0, east_m=200.0, alt_m=100.0), Waypoint(north_m=1400.0, east_m=200.0, alt_m=100.0)]


def local(item: MissionItem) -> tuple[float, float, float]:
    wp = item_to_waypoint(item, HOME)
    assert wp is not None
    return wp.north_m, wp.east_m, wp.alt_m


def test_waypoint_item_round_trip_and_amsl_frame() -> None:
    wp = Waypoint(north_m=1234.5, east_m=-678.9, alt_m=120.0)
    n, e, a = local(waypoint_to_item(wp, 3, HOME))
    assert (n, e, a) == pytest.approx((1234.5, -678.9, 120.0), abs=1e-6)
    lat, lon, amsl = local_to_geodetic(HOME, 100.0, 50.0, 80.0)
    item = MissionItem(seq=1, frame=MAV_FRAME_GLOBAL_INT, lat_deg=lat, lon_deg=lon, alt_m=amsl)
    assert local(item) == pytest.approx((100.0, 50.0, 80.0), abs=1e-6)


def test_mission_waypoints_skip_home_do_items_and_zero_positions() -> None:
    items = ardupilot_mission()
    items.insert(2, speed_item(25.0, 2))
    items.insert(1, MissionItem(seq=1, command=MAV_CMD_NAV_TAKEOFF, alt_m=100.0))  # 0/0: "here"
    items = [it.with_seq(k) for k, it in enumerate(items)]
    wps = mission_waypoints(items, HOME)
    assert [s for s, _ in wps] == [2, 4, 5, 6]
    assert [w.speed_mps for _, w in wps] == [None, 25.0, None, None]
    assert wps[1][1].north_m == pytest.approx(2000.0)
    px = mission_waypoints(px4_mission(), HOME, flavour="px4")
    assert [s for s, _ in px] == [0, 1, 2, 3]


def test_bad_missions_raise_named_errors() -> None:
    items = ardupilot_mission()
    with pytest.raises(SpliceError, match="seq is 5, expected 2"):
        mission_waypoints([items[0], items[1], items[2].with_seq(5)], HOME)
    with pytest.raises(SpliceError, match="current_seq 9"):
        route_context(items, 9, OWN, HOME)
    with pytest.raises(SpliceError, match="no items"):
        route_context(items[:1], 0, OWN, HOME)
    with pytest.raises(SpliceError, match="flavour"):
        mission_waypoints(items, HOME, flavour="inav")  # type: ignore[arg-type]
    with pytest.raises(SpliceError, match="rejoin_index 7"):
        splice_avoidance(items, 2, plan(SIDE, rejoin_index=7), HOME)
    with pytest.raises(SpliceError, match="no waypoints"):
        splice_avoidance(items, 2, plan([]), HOME)


def test_route_context_remaining_waypoints_and_leg_start() -> None:
    items = ardupilot_mission()
    rc = route_context(items, 2, OWN, HOME)
    assert [round(w.north_m) for w in rc.waypoints] == [2000, 4000, 4000]
    assert rc.leg_start.north_m == pytest.approx(0.0) and rc.leg_start.east_m == pytest.approx(0.0)
    first = route_context(items, 1, OWN, HOME)  # first leg: from where we are, not from home
    assert first.leg_start.north_m == pytest.approx(500.0)
    assert route_context(items, 0, OWN, HOME) == first  # ArduPilot 0 = mission not started: item 1


@pytest.mark.parametrize("current", [1, 2, 3, 4])
def test_ardupilot_splice_at_each_current_seq(current: int) -> None:
    items = ardupilot_mission()
    sp = splice_avoidance(items, current, plan(SIDE), HOME)
    assert sp.items[0] == items[0]  # home kept at 0
    assert [it.seq for it in sp.items] == list(range(len(sp.items)))
    assert sp.items[: current] == items[: current]  # flown items kept in place
    assert sp.current_seq == current and sp.avoidance_seqs == (current, current + 1)
    assert local(sp.items[current]) == pytest.approx((1000.0, 200.0, 100.0), abs=1e-6)
    assert local(sp.items[current + 1]) == pytest.approx((1400.0, 200.0, 100.0), abs=1e-6)
    # Then the operator's remaining route, unchanged.
    tail = sp.items[current + 2:]
    assert [local(t) for t in tail] == [local(t) for t in items[current:]]
    assert sp.rejoin_seq == current + 2
    assert sp.operator_seq_map[current + 2] == current
    assert len(sp.items) == len(items) + 2
    assert all(it.current == 0 for it in sp.items)


def test_px4_splice_has_no_home_and_flags_current() -> None:
    items = px4_mission()
    sp = splice_avoidance(items, 1, plan(SIDE), HOME, flavour="px4")
    assert local(sp.items[0]) == pytest.approx((0.0, 0.0, 100.0), abs=1e-6)  # no home: first real item kept
    assert sp.current_seq == 1 and sp.items[1].current == 1
    assert sum(it.current for it in sp.items) == 1
    assert [round(local(t)[0]) for t in sp.items] == [0, 1000, 1400, 2000, 4000, 4000]
    restored, cur = restore_mission(items, sp, reached_seq=2)
    assert cur == 1 and restored[1].current == 1 and sum(it.current for it in restored) == 1


def test_rejoin_index_skips_replaced_route_waypoints_but_keeps_do_items() -> None:
    items = ardupilot_mission()
    items.insert(3, speed_item(22.0, 3))  # between wp 2000 and wp 4000
    items = [it.with_seq(k) for k, it in enumerate(items)]
    sp = splice_avoidance(items, 2, plan(SIDE, rejoin_index=1), HOME, cruise_speed_mps=20.0)
    kept = [sp.operator_seq_map[s] for s in range(len(sp.items)) if s in sp.operator_seq_map]
    assert kept == [0, 1, 3, 4, 5]  # operator wp at seq 2 (2000 N) skipped, speed item 3 kept
    assert sp.rejoin_seq is not None and local(sp.items[sp.rejoin_seq])[0] == pytest.approx(4000.0)


def test_speed_manoeuvre_emits_do_change_speed_and_restores_speed() -> None:
    items = ardupilot_mission()
    slow = [Waypoint(north_m=1500.0, east_m=0.0, alt_m=100.0, speed_mps=15.0)]
    sp = splice_avoidance(items, 2, plan(slow, kind=Manoeuvre.SLOWER), HOME, cruise_speed_mps=20.0)
    cmds = [it.command for it in sp.items]
    assert cmds[2:5] == [MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, MAV_CMD_DO_CHANGE_SPEED]
    assert sp.items[2].param2 == 15.0 and sp.items[2].param1 == 0.0 and sp.items[2].param3 == -1.0
    assert sp.items[4].param2 == 20.0
    assert sp.current_seq == 2  # the speed change is made current: it runs before the waypoint
    assert sp.avoidance_seqs == (3,) and sp.restore_speed_mps == 20.0
    with pytest.raises(SpliceError, match="cruise_speed_mps"):
        splice_avoidance(items, 2, plan(slow, kind=Manoeuvre.SLOWER), HOME)


def test_speed_restore_uses_the_operators_own_speed_item() -> None:
    items = ardupilot_mission()
    items.insert(1, speed_item(24.0, 1))
    items = [it.with_seq(k) for k, it in enumerate(items)]
    fast = [Waypoint(north_m=1500.0, east_m=0.0, alt_m=100.0, speed_mps=28.0)]
    sp = splice_avoidance(items, 3, plan(fast, kind=Manoeuvre.FASTER), HOME, cruise_speed_mps=20.0)
    speeds = [it.param2 for it in sp.items if it.command == MAV_CMD_DO_CHANGE_SPEED]
    assert speeds == [24.0, 28.0, 24.0]  # operator's, ours, back to the operator's
    # A waypoint already at the speed in force needs no speed item.
    same = [Waypoint(north_m=1500.0, east_m=0.0, alt_m=100.0, speed_mps=24.0)]
    sp2 = splice_avoidance(items, 3, plan(same), HOME)
    assert [it.command for it in sp2.items].count(MAV_CMD_DO_CHANGE_SPEED) == 1


def test_splice_is_idempotent_and_deterministic() -> None:
    items = ardupilot_mission()
    a = splice_avoidance(items, 2, plan(SIDE), HOME)
    b = splice_avoidance(items, 2, plan(SIDE), HOME)
    assert a == b
    # Splicing always starts from the operator's mission: a second plan replaces the first.
    other = [Waypoint(north_m=1000.0, east_m=-300.0, alt_m=100.0)]
    c = splice_avoidance(items, 2, plan(other, kind=Manoeuvre.LEFT), HOME)
    assert len(c.items) == len(items) + 1
    assert local(c.items[2]) == pytest.approx((1000.0, -300.0, 100.0), abs=1e-6)


@pytest.mark.parametrize(
    ("reached", "expected"),
    [
        (None, 2),  # nothing reached since the splice: resume the route at the rejoin waypoint
        (2, 2),  # first avoidance waypoint reached
        (3, 2),  # both reached: the rejoin waypoint (operator 2) is next
        (4, 3),  # the rejoin waypoint itself reached: operator 3 next
        (6, 4),  # everything flown: the last item
    ],
)
def test_restore_makes_next_unflown_operator_item_current(reached: int | None, expected: int) -> None:
    items = ardupilot_mission()
    sp = splice_avoidance(items, 2, plan(SIDE), HOME)
    restored, cur = restore_mission(items, sp, reached_seq=reached)
    assert restored == items  # exactly the operator's mission
    assert cur == expected


def test_restore_is_idempotent_and_splice_restore_round_trips() -> None:
    items = ardupilot_mission()
    sp = splice_avoidance(items, 3, plan(SIDE), HOME)
    once = restore_mission(items, sp, reached_seq=4)
    twice = restore_mission(items, sp, reached_seq=4)
    assert once == twice and once == (items, 3)
    # Re-splicing at the restored current seq gives the same mission again.
    assert splice_avoidance(once[0], once[1], plan(SIDE), HOME) == sp


def test_operator_seq_after() -> None:
    items = ardupilot_mission()
    sp = splice_avoidance(items, 2, plan(SIDE), HOME)
    assert operator_seq_after(sp, 0) == 2  # never before the splice point
    assert operator_seq_after(sp, 3) == 2
    assert operator_seq_after(sp, 5) == 3
    assert operator_seq_after(sp, 7) is None


def test_rtl_ends_the_route() -> None:
    items = ardupilot_mission()[:3] + [MissionItem(seq=3, command=MAV_CMD_NAV_RETURN_TO_LAUNCH)]
    rc = route_context(items, 2, OWN, HOME)
    assert len(rc.waypoints) == 1
    sp = splice_avoidance(items, 2, plan(SIDE, rejoin_index=1), HOME)
    assert sp.items[-1].command == MAV_CMD_NAV_RETURN_TO_LAUNCH and sp.rejoin_seq is None
    assert math.isclose(local(sp.items[2])[1], 200.0, abs_tol=1e-6)


# ----------------------------------------------------------------------------- properties
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@st.composite
def splice_case(draw: st.DrawFn) -> tuple[list[MissionItem], int, AvoidancePlan, str]:
    flavour = draw(st.sampled_from(["ardupilot", "px4"]))
    n_wp = draw(st.integers(1, 6))
    items: list[MissionItem] = ardupilot_mission()[:1] if flavour == "ardupilot" else []
    for k in range(n_wp):
        if draw(st.booleans()) and k:
            items.append(speed_item(draw(st.floats(14, 30)), len(items)))
        items.append(wp_item(len(items), 1000.0 * k, draw(st.floats(-500, 500))))
    first = 1 if flavour == "ardupilot" else 0
    current = draw(st.integers(first, len(items) - 1))
    route_len = sum(1 for s, _ in mission_waypoints(items, HOME, flavour=flavour) if s >= current)
    wps = [Waypoint(north_m=draw(st.floats(-3000, 3000)), east_m=draw(st.floats(-3000, 3000)),
                    alt_m=draw(st.floats(30, 400)), speed_mps=draw(st.none() | st.floats(14, 30)))
           for _ in range(draw(st.integers(1, 4)))]
    return items, current, plan(wps, rejoin_index=draw(st.integers(0, route_len))), flavour


@settings(max_examples=80, deadline=None)
@given(splice_case())
def test_splice_restore_invariants(case: tuple[list[MissionItem], int, AvoidancePlan, str]) -> None:
    items, current, p, flavour = case
    sp = splice_avoidance(items, current, p, HOME, flavour, cruise_speed_mps=20.0)  # type: ignore[arg-type]
    assert [it.seq for it in sp.items] == list(range(len(sp.items)))
    assert sp.items[:current] == [it for it in items[:current]]  # flown part (and home) untouched
    assert sp.current_seq == current
    # The avoidance waypoints appear in order, where the plan says.
    got = [c for s in sp.avoidance_seqs for c in local(sp.items[s])]
    want = [c for w in p.waypoints for c in (w.north_m, w.east_m, w.alt_m)]
    assert got == pytest.approx(want, abs=1e-4)
    # Every kept operator item is unchanged apart from its seq, and their order is preserved.
    kept = sorted(sp.operator_seq_map)
    assert [sp.operator_seq_map[s] for s in kept] == sorted(sp.operator_seq_map.values())
    for s in kept:
        assert sp.items[s].same_content(items[sp.operator_seq_map[s]].with_seq(s))
    # Idempotent, and restore gives exactly the operator mission with a valid current item.
    assert splice_avoidance(items, current, p, HOME, flavour, cruise_speed_mps=20.0) == sp  # type: ignore[arg-type]
    for reached in (None, *range(len(sp.items))):
        restored, cur = restore_mission(items, sp, reached)
        assert [replace_current(r) for r in restored] == [replace_current(i) for i in items]
        assert sum(r.current for r in restored) == (1 if flavour == "px4" else 0)
        assert current <= cur < len(items)
    # Speed: if the avoidance changed speed, the speed in force at the rejoin waypoint is the operator's.
    if sp.rejoin_seq is not None and sp.restore_speed_mps is not None:
        speeds = [it.param2 for it in sp.items[: sp.rejoin_seq] if it.command == MAV_CMD_DO_CHANGE_SPEED]
        assert speeds[-1] == pytest.approx(sp.restore_speed_mps)


def replace_current(item: MissionItem) -> MissionItem:
    import dataclasses

    return dataclasses.replace(item, seq=0, current=0)
