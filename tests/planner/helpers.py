"""Builders for planner tests: TrackSets, own states and routes in the local frame."""

from __future__ import annotations

import numpy as np

from companion.config import CompanionConfig
from companion.core.detection import SafetyVolume
from companion.core.model import OwnState, Waypoint
from companion.planner import RouteContext
from companion.planner.clearance import check
from companion.planner.common import path_vertices, segments_for
from companion.planner.trajectory import VehicleLimits
from companion.core.tracking import TrackSet


def tracks(pos_alt, vel_neu=None, *, t_s=0.0, ids=None, sigma_m=0.0, radar=False) -> TrackSet:
    """TrackSet from rows of (north_m, east_m, alt_m) and (v_north, v_east, v_up) (None: static)."""
    p = np.array(pos_alt, float).reshape(-1, 3)
    n = p.shape[0]
    pos = p.copy()
    pos[:, 2] = -p[:, 2]
    if vel_neu is None:
        vel = np.zeros((n, 3))
        stationary = np.ones(n, bool)
    else:
        v = np.array(vel_neu, float).reshape(-1, 3)
        vel = v.copy()
        vel[:, 2] = -v[:, 2]
        stationary = np.linalg.norm(vel, axis=1) < 0.5
    return TrackSet(
        t_s=t_s,
        ids=np.arange(1, n + 1, dtype=np.int64) if ids is None else np.asarray(ids, np.int64),
        is_radar=np.full(n, radar, bool),
        pos_ned=pos,
        vel_ned=vel,
        sigma_m=np.full(n, float(sigma_m)),
        stale=np.zeros(n, bool),
        stationary=stationary,
        suspect=np.zeros(n, bool),
        age_s=np.zeros(n),
    )


def own(north=0.0, east=0.0, alt=100.0, vn=20.0, ve=0.0, vu=0.0, t_s=0.0) -> OwnState:
    return OwnState(t_s=t_s, north_m=north, east_m=east, alt_m=alt, v_north_mps=vn, v_east_mps=ve, v_up_mps=vu)


def north_route(length_m=4000.0, alt=100.0, start=(0.0, 0.0)) -> RouteContext:
    return RouteContext(
        leg_start=Waypoint(north_m=start[0], east_m=start[1], alt_m=alt),
        waypoints=(Waypoint(north_m=start[0] + length_m, east_m=start[1], alt_m=alt),),
    )


def plan_min_sep(plan, trk: TrackSet, cfg: CompanionConfig | None = None) -> float:  # noqa: ANN001
    """Smallest centre-to-centre distance (m) over the look-ahead between ``plan`` flown from
    :func:`own` onto :func:`north_route` at 20 m/s and the tracks ``trk`` (no inflation)."""
    cfg = cfg or CompanionConfig()
    segs = segments_for(own(), [path_vertices(plan.waypoints, north_route(), plan.rejoin_index, 20.0)],
                        VehicleLimits.from_config(cfg.vehicle), cfg.safety.lookahead_s)
    clr = check(segs, trk.pos_ned, trk.vel_ned, SafetyVolume.from_config(cfg.safety), np.zeros(len(trk)))
    return float(clr.min_sep_m[0])
