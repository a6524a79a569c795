"""Pieces shared by the seed and optimal strategies: track arrays, threat reports, plan paths."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from companion.core.detection import AlertState, Conflicts, SafetyVolume, closest_approach
from companion.core.model import OwnState, ThreatLevel, Waypoint
from companion.core.tracking import STATIONARY_MIN_UPDATES
from companion.planner import AvoidancePlan, RouteContext, ThreatInfo
from companion.planner.clearance import Clearance, check
from companion.planner.route import waypoints_ned
from companion.planner.trajectory import Segments, VehicleLimits, build_segments

MAX_TAIL_WAYPOINTS = 6  # route waypoints after the rejoin included in a checked trajectory


def own_course(own: OwnState, route: RouteContext, limits: VehicleLimits) -> tuple[NDArray[np.float64], float]:
    """Unit horizontal course (3,) and ground speed (m/s) to plan with: the ownship's velocity,
    or (nearly stopped) the direction to the next waypoint at cruise speed."""
    v = own.vel_ned
    gs = math.hypot(v[0], v[1])
    if gs >= 1.0:
        return np.array([v[0] / gs, v[1] / gs, 0.0]), gs
    target = route.waypoints[0] if route.waypoints else route.leg_start
    d = target.pos_ned - own.pos_ned
    h = math.hypot(d[0], d[1])
    if h < 1e-6:
        return np.array([1.0, 0.0, 0.0]), limits.cruise_speed_mps
    return np.array([d[0] / h, d[1] / h, 0.0]), limits.cruise_speed_mps


def path_vertices(
    plan_wps: list[Waypoint] | tuple[Waypoint, ...],
    route: RouteContext,
    rejoin_index: int,
    speed_mps: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Vertices (M, 3) NED and per-leg speeds (M,) of "fly ``plan_wps`` then the route from
    ``rejoin_index``". A waypoint's ``speed_mps`` holds for its leg and the following ones until
    another is set (DO_CHANGE_SPEED semantics)."""
    wps = list(plan_wps) + list(route.waypoints[rejoin_index : rejoin_index + MAX_TAIL_WAYPOINTS])
    if not wps:
        wps = [route.leg_start]
    speeds = []
    cur = speed_mps
    for w in wps:
        if w.speed_mps is not None:
            cur = w.speed_mps
        speeds.append(cur)
    return waypoints_ned(wps), np.array(speeds, float)


def segments_for(
    own: OwnState,
    paths: list[tuple[NDArray[np.float64], NDArray[np.float64]]],
    limits: VehicleLimits,
    horizon_s: float,
) -> Segments:
    """Build segments for several (vertices, speeds) paths, padding to a common vertex count."""
    m = max(p[0].shape[0] for p in paths)
    K = len(paths)
    verts = np.empty((K, m, 3))
    spd = np.empty((K, m))
    for k, (v, s) in enumerate(paths):
        n = v.shape[0]
        verts[k, :n] = v
        verts[k, n:] = v[-1]
        spd[k, :n] = s
        spd[k, n:] = s[-1]
    return build_segments(own.pos_ned, own.vel_ned, verts, spd, limits, horizon_s)


def young_velocity_factor(updates: NDArray[np.int64], radar_alpha: float) -> NDArray[np.float64]:
    """How many times a settled track's velocity error a position-only track's velocity error is,
    after ``updates`` (n,) reports (>= 1; ``radar_alpha``: ``tracking.radar_alpha``).

    The tracker's expanding-memory start makes a young track's velocity the least-squares slope
    of its ``u`` positions, whose noise per axis is ``sigma sqrt(12 / (u (u^2 - 1))) / T``
    (position noise ``sigma``, report interval ``T``); once settled, the alpha-beta filter's is
    ``sigma sqrt(2 beta^2 / (alpha (4 - 2 alpha - beta))) / T`` (``beta = alpha^2 / (2 - alpha)``:
    0.198 sigma / T at alpha 0.5). The ratio needs neither ``sigma`` nor ``T``: 7.1 at the second
    report, 3.6 at the third, 2.3 at the fourth, 1.6 at the fifth, 1.2 at the sixth, 1 from the
    seventh. A track with one report (no velocity yet) gets the second report's."""
    a = float(radar_alpha)
    b = a * a / (2.0 - a)
    steady = math.sqrt(2.0 * b * b / (a * (4.0 - 2.0 * a - b)))
    u = np.maximum(np.asarray(updates, dtype=np.float64), 2.0)
    return np.maximum(np.sqrt(12.0 / (u * (u * u - 1.0))) / steady, 1.0)


class TrackArrays:
    """The planner's view of a ``TrackSet``: arrays plus the inflation per track."""

    def __init__(self, tracks, sigma_factor: float, keep: NDArray[np.bool_] | None = None, *,  # noqa: ANN001
                 radar_alpha: float = 0.5, crewed: NDArray[np.bool_] | None = None) -> None:
        sel = slice(None) if keep is None else keep
        self.ids = np.asarray(tracks.ids)[sel]
        self.is_radar = np.asarray(tracks.is_radar)[sel]
        self.pos = np.asarray(tracks.pos_ned, float).reshape(-1, 3)[sel]
        self.vel = np.asarray(tracks.vel_ned, float).reshape(-1, 3)[sel]
        self.sigma = np.asarray(tracks.sigma_m, float)[sel]
        self.sigma_report = np.asarray(tracks.sigma_report_m, float)[sel]
        self.age = np.asarray(tracks.age_s, float)[sel]  # s since each track's last report
        self.stale = np.asarray(tracks.stale)[sel]
        self.stationary = np.asarray(tracks.stationary)[sel]
        # ADSB_EMITTER_TYPE per track (tracking.NO_EMITTER_TYPE for radar and unknown)
        self.emitter_type = np.asarray(tracks.emitter_type)[sel]
        # reports folded into each track (tracking.MATURE_UPDATES where the source does not count)
        self.updates = np.asarray(tracks.updates)[sel]
        # a position-only (radar) track's velocity rests on two noisy positions until its third
        # report: the alert volume's uncertainty term does not cover that (see OptimalPlanner)
        self.young = self.is_radar & ~self.stationary & (self.updates < STATIONARY_MIN_UPDATES)
        self.inflate = sigma_factor * self.sigma
        # how much larger than a settled track's the velocity error of each track is (>= 1):
        # see young_velocity_factor; only radar movers estimate their velocity from positions
        self.velocity_error_factor = np.ones(self.ids.shape[0])
        # Only from the third report: the tracker tests a position-only track for stationarity
        # there, and before it most young radar tracks of a field are still obstacles whose
        # two-point velocity is noise; planning against those with a 7x allowance turned the
        # first plans of a field into wider ones that were re-planned all the same (the
        # alert uses margin_m for them instead, see OptimalPlanner)
        est = self.is_radar & ~self.stationary & ~self.young
        if est.any():
            self.velocity_error_factor[est] = young_velocity_factor(self.updates[est], radar_alpha)
        # ADS-B and radar id spaces are separate: one key per (id, sensor)
        self.keys = self.ids.astype(np.int64) * 2 + self.is_radar.astype(np.int64)
        # the safety volume each track is checked against (clearance.check_classes): 0 the main
        # one, 1 also the crewed well-clear volume, for the tracks ``crewed`` marks ((n,) over
        # ``tracks``, selected by ``keep`` like the rest; None: every track class 0)
        self.volume_class = np.zeros(self.ids.shape[0], np.int8)
        if crewed is not None:
            self.volume_class[np.asarray(crewed, bool)[sel]] = 1

    def __len__(self) -> int:
        return int(self.ids.shape[0])


def prefilter(
    own: OwnState, tracks, reach_m: float, horizon_s: float, own_speed_mps: float  # noqa: ANN001
) -> NDArray[np.bool_]:
    """Cheap bounding test: can the track come within ``reach_m`` of anywhere the ownship can be
    within the horizon? Own reachable set: a sphere of radius ``own_speed * horizon`` about the
    current position; the track's path over the horizon is a segment. Returns (n,) bool."""
    pos = np.asarray(tracks.pos_ned, float).reshape(-1, 3)
    vel = np.asarray(tracks.vel_ned, float).reshape(-1, 3)
    if pos.shape[0] == 0:
        return np.zeros(0, bool)
    r = pos - own.pos_ned
    rv = (r * vel).sum(-1)
    vv = (vel * vel).sum(-1)
    t = np.clip(np.where(vv > 1e-12, -rv / np.where(vv > 1e-12, vv, 1.0), 0.0), 0.0, horizon_s)
    d = np.linalg.norm(r + vel * t[:, None], axis=-1)
    return d <= own_speed_mps * horizon_s + reach_m


def threat_report(
    own: OwnState,
    ta: TrackArrays,
    entry_s: NDArray[np.float64],
    alerts: AlertState,
    safety_cfg,  # noqa: ANN001
) -> tuple[tuple[ThreatInfo, ...], ThreatLevel]:
    """ThreatInfo for tracks with a finite entry time ``entry_s`` (N,) along the trajectory the
    vehicle would fly; levels through ``alerts`` (with hysteresis). CPA figures are the paper's
    straight-line ones (eqs 4-6) on the current velocity."""
    if len(ta) == 0:
        alerts.reset()
        return (), ThreatLevel.NONE
    cpa = closest_approach(own.pos_ned, own.vel_ned, ta.pos, ta.vel)
    threat = np.isfinite(entry_s)
    conflicts = Conflicts(cpa=cpa, t_entry_s=entry_s, t_exit_s=np.where(threat, entry_s, -np.inf), threat=threat, inside=entry_s <= 0.0)
    # ADS-B and radar id spaces are separate: key the alert memory on (id, sensor)
    levels = alerts.update(ta.keys, conflicts, safety_cfg)
    out = []
    idx = np.flatnonzero(threat)
    # one conversion to Python scalars per column (indexing numpy scalars one by one cost more
    # than building the records); tolist() gives the same ints, bools and floats
    cols = zip(
        ta.ids[idx].tolist(), ta.is_radar[idx].tolist(), levels[idx].tolist(), cpa.t_cpa_s[idx].tolist(),
        cpa.d_cpa_m[idx].tolist(), cpa.horizontal_cpa_m[idx].tolist(), cpa.vertical_cpa_m[idx].tolist(),
        entry_s[idx].tolist(),
    )
    for tid, radar, lev, t_cpa, d_cpa, h_cpa, v_cpa, t_ent in cols:
        out.append(
            ThreatInfo(
                track_id=int(tid),
                is_radar=bool(radar),
                level=ThreatLevel(lev),
                t_cpa_s=t_cpa,
                d_cpa_m=d_cpa,
                horizontal_cpa_m=h_cpa,
                vertical_cpa_m=v_cpa,
                t_entry_s=t_ent,
            )
        )
    out.sort(key=lambda t: t.t_entry_s)
    level = ThreatLevel(int(levels.max())) if levels.size else ThreatLevel.NONE
    return tuple(out), level


def check_paths(
    own: OwnState,
    paths: list[tuple[NDArray[np.float64], NDArray[np.float64]]],
    ta: TrackArrays,
    volume: SafetyVolume,
    limits: VehicleLimits,
    horizon_s: float,
    margin_m: float,
    *,
    extra_m: float = 0.0,
    extra_growth_mps: float | NDArray[np.float64] = 0.0,
    margin_horizon_s: float | None = None,
) -> tuple[Segments, Clearance]:
    """Segments of ``paths`` over ``horizon_s`` checked against ``ta`` with the volume inflated by
    each track's uncertainty plus ``margin_m`` (``extra_m``/``extra_growth_mps``/``margin_horizon_s``: see
    :func:`companion.planner.clearance.check`)."""
    segs = segments_for(own, paths, limits, horizon_s)
    return segs, check(segs, ta.pos, ta.vel, volume, ta.inflate + margin_m, extra_m=extra_m,
                       extra_growth_mps=extra_growth_mps, margin_horizon_s=margin_horizon_s)


def first_leg_figures(own: OwnState, wps: tuple[Waypoint, ...], speed_mps: float) -> tuple[float, float]:
    """Distance (m, horizontal) and time (s) from the ownship to the first avoidance waypoint."""
    if not wps:
        return 0.0, 0.0
    d = math.hypot(wps[0].north_m - own.north_m, wps[0].east_m - own.east_m)
    s = wps[0].speed_mps or speed_mps
    return d, d / max(s, 1e-6)


def same_plan(a: AvoidancePlan | None, b: AvoidancePlan | None, tol_m: float = 1.0) -> bool:
    if a is None or b is None:
        return a is b
    if a.rejoin_index != b.rejoin_index or len(a.waypoints) != len(b.waypoints):
        return False
    for wa, wb in zip(a.waypoints, b.waypoints):
        if max(abs(wa.north_m - wb.north_m), abs(wa.east_m - wb.east_m), abs(wa.alt_m - wb.alt_m)) > tol_m:
            return False
        if (wa.speed_mps is None) != (wb.speed_mps is None) or (wa.speed_mps and abs(wa.speed_mps - (wb.speed_mps or 0)) > 0.1):
            return False
    return True


def remaining_waypoints(
    own: OwnState, wps: tuple[Waypoint, ...], start_index: int, acceptance_m: float, origin_ne: tuple[float, float]
) -> int:
    """Advance ``start_index`` past plan waypoints the vehicle has reached (within the acceptance
    radius) or passed (beyond the end of the leg to it, the guidance's "passed" rule).
    ``origin_ne``: where the plan started (the start of the leg to ``wps[0]``)."""
    i = start_index
    while i < len(wps):
        w = wps[i]
        if math.hypot(w.north_m - own.north_m, w.east_m - own.east_m) <= acceptance_m:
            i += 1
            continue
        a = origin_ne if i == 0 else (wps[i - 1].north_m, wps[i - 1].east_m)
        leg = np.array([w.north_m - a[0], w.east_m - a[1]])
        ll = float(np.hypot(*leg))
        if ll > 1e-6 and float(np.array([own.north_m - a[0], own.east_m - a[1]]) @ leg) / ll > ll:
            i += 1
            continue
        break
    return i


__all__ = [
    "TrackArrays",
    "check_paths",
    "first_leg_figures",
    "own_course",
    "path_vertices",
    "prefilter",
    "remaining_waypoints",
    "same_plan",
    "segments_for",
    "threat_report",
]
