"""Mission splicing: put avoidance waypoints in front of the operator's remaining route, and
hand the operator's mission back afterwards. Pure: items in, items out.

Conventions (see ``docs/tracking_fastsim.md``):

- ``flavour="ardupilot"``: item 0 is home and is always kept; real items start at 1. Uploading
  never moves the current index, so the caller must set ``current_seq`` explicitly.
  ``flavour="px4"``: no home item, seq 0 is the first real item; the new current item also
  carries ``current=1`` (PX4 honours the flag on upload).
- Local frame: north/east metres about ``home`` (a :class:`GeoOrigin`), ``alt_m`` up relative to
  home. Items in a ``*_RELATIVE_ALT*`` frame carry home-relative altitude; in a global frame
  AMSL. New avoidance items use ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT``.
- Navigation items with a position (waypoint, loiters, land, takeoff, spline waypoint) are route
  waypoints; items at lat/lon 0/0 are not (a "here" position, never a place). RTL ends the
  route as far as the planner is concerned.
- A ``DO_CHANGE_SPEED`` (param2 > 0) sets ``speed_mps`` on the next route waypoint.

Splice (``splice_avoidance``): items ``[0, current_seq)`` are kept (ArduPilot home, flown items);
then, for each avoidance waypoint, a ``DO_CHANGE_SPEED`` when its ``speed_mps`` differs from the
speed in force, and the waypoint; if the speed was changed, a ``DO_CHANGE_SPEED`` back to the
operator's speed at the rejoin point (the last operator speed item before it, else
``cruise_speed_mps``); then the operator's items from ``current_seq`` on, minus the first
``plan.rejoin_index`` route waypoints (the ones the avoidance replaces). Non-navigation operator
items in the skipped span are kept, so their effects (speed, camera, ...) still happen.
The new current item is the first inserted item. Splicing depends only on the operator mission,
the operator's current seq and the plan, so it is idempotent: re-splicing the same plan gives
the same items.

Restore (``restore_mission``): the operator's items unchanged (renumbered 0..n-1 with the
current flags cleared), and as current the first operator item of the spliced mission not yet
reached: after ``reached_seq`` and not before the splice point. Route waypoints the plan skipped
stay skipped (the planner dropped them deliberately).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from companion.core.geo import GeoOrigin, geodetic_to_local, local_to_geodetic
from companion.core.model import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    Flavour,
    MissionItem,
    OwnState,
    Waypoint,
)

if TYPE_CHECKING:
    from companion.planner import AvoidancePlan, RouteContext


MAV_CMD_NAV_LOITER_TURNS = 18
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_LOITER_TO_ALT = 31
MAV_CMD_NAV_SPLINE_WAYPOINT = 82
#: Navigation commands whose lat/lon/alt is a place the vehicle flies to.
POSITION_NAV_COMMANDS = frozenset(
    {
        MAV_CMD_NAV_WAYPOINT,
        MAV_CMD_NAV_LOITER_UNLIM,
        MAV_CMD_NAV_LOITER_TURNS,
        MAV_CMD_NAV_LOITER_TIME,
        MAV_CMD_NAV_LAND,
        MAV_CMD_NAV_TAKEOFF,
        MAV_CMD_NAV_LOITER_TO_ALT,
        MAV_CMD_NAV_SPLINE_WAYPOINT,
    }
)
_RELATIVE_FRAMES = frozenset({MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
_GLOBAL_FRAMES = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT})
#: DO_CHANGE_SPEED param1: 0 = airspeed. ArduPlane applies it as the cruise airspeed (type 1
#: would set the *minimum* ground speed), Copter and PX4 as the horizontal speed; with no wind
#: (the bundled sim) airspeed equals ground speed.
SPEED_TYPE_AIRSPEED = 0.0


class SpliceError(ValueError):
    """The mission or the splice request is unusable; the message says which item or field."""


@dataclass(frozen=True, kw_only=True)
class SplicedMission:
    """An operator mission with an avoidance spliced in.

    ``items``: the full mission to upload (seq 0..n-1). ``current_seq``: the item to make current
    (the first inserted one). ``operator_seq_map``: spliced seq -> operator seq for every
    operator item kept. ``avoidance_seqs``: spliced seqs of the avoidance waypoints.
    ``rejoin_seq``: spliced seq of the operator route waypoint flown after the avoidance (None if
    the avoidance ends the route). ``operator_current_seq``: the operator's current seq at the
    splice. ``restore_speed_mps``: the speed to command when handing back before the avoidance
    finished, if the avoidance changed speed (None otherwise).
    """

    items: list[MissionItem]
    current_seq: int
    operator_seq_map: dict[int, int]
    avoidance_seqs: tuple[int, ...] = ()
    rejoin_seq: int | None = None
    operator_current_seq: int = 0
    restore_speed_mps: float | None = None
    flavour: Flavour = Flavour.ARDUPILOT
    waypoints: tuple[Waypoint, ...] = field(default=())  # the avoidance waypoints, local frame


def _first_real_seq(flavour: str) -> int:
    if flavour == "ardupilot":
        return 1
    if flavour == "px4":
        return 0
    raise SpliceError(f"flavour must be 'ardupilot' or 'px4', got {flavour!r}")


def item_to_waypoint(item: MissionItem, home: GeoOrigin) -> Waypoint | None:
    """The local waypoint of a positional navigation item, or None (not a place)."""
    if item.command not in POSITION_NAV_COMMANDS:
        return None
    if item.lat_deg == 0.0 and item.lon_deg == 0.0:
        return None
    if not (math.isfinite(item.lat_deg) and math.isfinite(item.lon_deg) and math.isfinite(item.alt_m)):
        raise SpliceError(f"mission item {item.seq}: non-finite position")
    if abs(item.lat_deg) > 90.0 or abs(item.lon_deg) > 180.0:
        raise SpliceError(f"mission item {item.seq}: lat/lon out of range ({item.lat_deg}, {item.lon_deg})")
    if item.frame in _RELATIVE_FRAMES:
        north, east, _ = geodetic_to_local(home, item.lat_deg, item.lon_deg, home.alt_amsl_m)
        alt = item.alt_m
    elif item.frame in _GLOBAL_FRAMES:
        north, east, alt = geodetic_to_local(home, item.lat_deg, item.lon_deg, item.alt_m)
    else:
        raise SpliceError(f"mission item {item.seq}: unsupported frame {item.frame}")
    return Waypoint(north_m=north, east_m=east, alt_m=alt)


def waypoint_to_item(wp: Waypoint, seq: int, home: GeoOrigin) -> MissionItem:
    """A ``NAV_WAYPOINT`` item (home-relative altitude) for a local waypoint."""
    lat, lon, _ = local_to_geodetic(home, wp.north_m, wp.east_m, wp.alt_m)
    return MissionItem(
        seq=seq,
        command=MAV_CMD_NAV_WAYPOINT,
        frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        lat_deg=lat,
        lon_deg=lon,
        alt_m=wp.alt_m,
    )


def speed_item(speed_mps: float, seq: int) -> MissionItem:
    """``DO_CHANGE_SPEED`` to ``speed_mps`` (airspeed type, throttle unchanged, absolute)."""
    return MissionItem(
        seq=seq,
        command=MAV_CMD_DO_CHANGE_SPEED,
        frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        param1=SPEED_TYPE_AIRSPEED,
        param2=float(speed_mps),
        param3=-1.0,
        param4=0.0,
    )


def _speed_of(item: MissionItem) -> float | None:
    if item.command == MAV_CMD_DO_CHANGE_SPEED and item.param2 > 0 and math.isfinite(item.param2):
        return float(item.param2)
    return None


def mission_waypoints(
    items: Sequence[MissionItem], home: GeoOrigin, *, flavour: Flavour = Flavour.ARDUPILOT
) -> list[tuple[int, Waypoint]]:
    """``(seq, waypoint)`` for every positional navigation item, in order (ArduPilot home excluded).

    A preceding ``DO_CHANGE_SPEED`` sets ``speed_mps`` on the next waypoint.
    """
    first = _first_real_seq(flavour)
    out: list[tuple[int, Waypoint]] = []
    pending: float | None = None
    for k, item in enumerate(items):
        if item.seq != k:
            raise SpliceError(f"mission item {k}: seq is {item.seq}, expected {k}")
        if k < first:
            continue
        s = _speed_of(item)
        if s is not None:
            pending = s
            continue
        wp = item_to_waypoint(item, home)
        if wp is not None:
            if pending is not None:
                wp = replace(wp, speed_mps=pending)
                pending = None
            out.append((k, wp))
    return out


def _check_current(items: Sequence[MissionItem], current_seq: int, flavour: str) -> int:
    first = _first_real_seq(flavour)
    if not items or len(items) <= first:
        raise SpliceError("the operator mission has no items to fly")
    if current_seq < 0 or current_seq >= len(items):
        raise SpliceError(f"current_seq {current_seq} is outside the mission (0..{len(items) - 1})")
    # ArduPilot reports 0 before the mission starts; it then flies item 1.
    return max(current_seq, first)


def route_context(
    operator_items: Sequence[MissionItem],
    current_seq: int,
    own: OwnState,
    home: GeoOrigin,
    *,
    flavour: Flavour = Flavour.ARDUPILOT,
    waypoints: Sequence[tuple[int, Waypoint]] | None = None,
) -> "RouteContext":
    """The operator's remaining route: waypoints at or after ``current_seq`` (operator numbering).

    ``leg_start`` is the route waypoint before them; on the first leg (none before, or only
    ArduPilot home) it is the ownship position, as ArduPilot starts a mission from where it is.
    ``waypoints``: ``mission_waypoints(operator_items, home, flavour=flavour)``, if the caller
    keeps it (a decision cycle would otherwise convert the whole mission from lat/lon again).
    """
    from companion.planner import RouteContext

    cur = _check_current(operator_items, current_seq, flavour)
    wps = mission_waypoints(operator_items, home, flavour=flavour) if waypoints is None else waypoints
    before = [wp for seq, wp in wps if seq < cur]
    remaining = tuple(wp for seq, wp in wps if seq >= cur)
    leg_start = before[-1] if before else Waypoint(north_m=own.north_m, east_m=own.east_m, alt_m=own.alt_m)
    return RouteContext(leg_start=leg_start, waypoints=remaining)


def _operator_speed_at(items: Sequence[MissionItem], seq: int) -> float | None:
    speed = None
    for item in items[:seq]:
        s = _speed_of(item)
        if s is not None:
            speed = s
    return speed


def splice_avoidance(
    operator_items: Sequence[MissionItem],
    current_seq: int,
    plan: "AvoidancePlan",
    home: GeoOrigin,
    flavour: Flavour = Flavour.ARDUPILOT,
    *,
    cruise_speed_mps: float | None = None,
) -> SplicedMission:
    """Insert ``plan.waypoints`` in front of the operator's remaining route (see module doc).

    ``current_seq`` is in operator numbering. ``cruise_speed_mps`` is the speed to return to
    after a speed manoeuvre when the operator mission sets none before the rejoin point.
    Raises :class:`SpliceError` for an empty plan, a bad ``current_seq`` or ``rejoin_index``.
    """
    cur = _check_current(operator_items, current_seq, flavour)
    if not plan.waypoints:
        raise SpliceError("avoidance plan has no waypoints")
    route_seqs = [seq for seq, _ in mission_waypoints(operator_items, home, flavour=flavour) if seq >= cur]
    if not 0 <= plan.rejoin_index <= len(route_seqs):
        raise SpliceError(
            f"plan.rejoin_index {plan.rejoin_index} outside the remaining route (0..{len(route_seqs)})"
        )
    skipped = set(route_seqs[: plan.rejoin_index])
    rejoin_op_seq = route_seqs[plan.rejoin_index] if plan.rejoin_index < len(route_seqs) else None

    out: list[MissionItem] = []
    seq_map: dict[int, int] = {}
    for k in range(cur):
        out.append(replace(operator_items[k], seq=k, current=0))
        seq_map[k] = k
    operator_speed = _operator_speed_at(operator_items, cur)
    speed_in_force = operator_speed
    changed = False
    avoid_seqs: list[int] = []
    for wp in plan.waypoints:
        if not all(math.isfinite(v) for v in (wp.north_m, wp.east_m, wp.alt_m)):
            raise SpliceError(f"avoidance waypoint {wp} is not finite")
        if wp.speed_mps is not None:
            if not (math.isfinite(wp.speed_mps) and wp.speed_mps > 0):
                raise SpliceError(f"avoidance waypoint speed_mps must be > 0, got {wp.speed_mps}")
            if speed_in_force is None or abs(wp.speed_mps - speed_in_force) > 1e-6:
                out.append(speed_item(wp.speed_mps, len(out)))
                speed_in_force = wp.speed_mps
                changed = True
        avoid_seqs.append(len(out))
        out.append(waypoint_to_item(wp, len(out), home))

    restore_speed: float | None = None
    if changed:
        back = operator_speed if rejoin_op_seq is None else _operator_speed_at(operator_items, rejoin_op_seq)
        if back is None:
            back = cruise_speed_mps
        if back is None:
            raise SpliceError("the plan changes speed but the mission sets none: pass cruise_speed_mps")
        restore_speed = back
        if abs(back - (speed_in_force or 0.0)) > 1e-6:
            out.append(speed_item(back, len(out)))

    rejoin_seq: int | None = None
    for k in range(cur, len(operator_items)):
        if k in skipped:
            continue
        if k == rejoin_op_seq:
            rejoin_seq = len(out)
        seq_map[len(out)] = k
        out.append(replace(operator_items[k], seq=len(out), current=0))

    new_current = cur  # the first inserted item (a speed change, if any, or the first waypoint)
    if flavour == "px4":
        out[new_current] = replace(out[new_current], current=1)
    return SplicedMission(
        items=out,
        current_seq=new_current,
        operator_seq_map=seq_map,
        avoidance_seqs=tuple(avoid_seqs),
        rejoin_seq=rejoin_seq,
        operator_current_seq=cur,
        restore_speed_mps=restore_speed,
        flavour=flavour,
        waypoints=tuple(plan.waypoints),
    )


def operator_seq_after(spliced: SplicedMission, spliced_seq: int) -> int | None:
    """The first operator seq kept in ``spliced`` at or after ``spliced_seq``, not before the
    splice point (None: nothing of the operator's is left)."""
    lo = max(spliced_seq, spliced.current_seq)
    keys = [s for s in spliced.operator_seq_map if s >= lo]
    return spliced.operator_seq_map[min(keys)] if keys else None


def restore_mission(
    operator_items: Sequence[MissionItem], spliced: SplicedMission, reached_seq: int | None
) -> tuple[list[MissionItem], int]:
    """The operator's mission back, with the next unflown original item current.

    ``reached_seq`` is the last spliced seq reached (``MISSION_ITEM_REACHED``), or None when
    nothing has been reached since the splice. When everything is flown the last item is current.
    """
    items = [replace(it, seq=k, current=0) for k, it in enumerate(operator_items)]
    if not items:
        raise SpliceError("the operator mission is empty")
    start = spliced.current_seq if reached_seq is None else reached_seq + 1
    nxt = operator_seq_after(spliced, start)
    current = len(items) - 1 if nxt is None else nxt
    if spliced.flavour == "px4":
        items[current] = replace(items[current], current=1)
    return items, current


__all__ = [
    "SpliceError",
    "POSITION_NAV_COMMANDS",
    "SplicedMission",
    "item_to_waypoint",
    "mission_waypoints",
    "operator_seq_after",
    "restore_mission",
    "route_context",
    "speed_item",
    "splice_avoidance",
    "waypoint_to_item",
]
