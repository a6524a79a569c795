"""The fused clearance check and the vectorised candidate conversion against simple references.

``clearance.check`` (pooled blocks, one axis at a time, survivors only) and
``optimal._KnotBatch`` (all candidates' knots in one pass, waypoint objects only for the chosen
one) exist for speed (issue #17); what they compute is defined by the plain whole-array and
per-knot code kept here as the references. The comparisons are exact (bit for bit, ``inf``
included): the fast paths are written operand for operand as the references, so any
difference is a bug, not rounding. Seeded, deterministic.
"""

from __future__ import annotations

import numpy as np
import pytest

from companion.config import VehicleConfig
from companion.core.detection import SafetyVolume, entry_exit_times
from companion.core.model import OwnState, Waypoint
from companion.planner import RouteContext
from companion.planner import clearance
from companion.planner.common import path_vertices, segments_for
from companion.planner.optimal import _KnotBatch
from companion.planner.route import RouteFrame
from companion.planner.trajectory import Segments, VehicleLimits, build_segments

NEAR_FACTOR = clearance.NEAR_FACTOR


def reference_check(
    segs: Segments,
    pos_ned: np.ndarray,
    vel_ned: np.ndarray,
    volume: SafetyVolume,
    inflate_m: np.ndarray,
    *,
    extra_m: float = 0.0,
    extra_growth_mps: float = 0.0,
    margin_horizon_s: float | None = None,
) -> clearance.Clearance:
    """The clearance check as plain whole-array numpy over (K, S, N): the box pre-test on every
    triple, then the exact solve and the clipped closest approach on the selected ones."""
    K, S = segs.t0_s.shape
    N = pos_ned.shape[0]
    cap = NEAR_FACTOR * volume.bounding_radius_m
    if N == 0:
        inf = np.full(K, np.inf)
        return clearance.Clearance(first_entry_s=inf, min_sep_m=np.full(K, cap), min_margin_m=np.full(K, cap),
                                   track_entry_s=np.full((K, 0), np.inf), track_entry_extra_s=np.full((K, 0), np.inf))
    ext_h = NEAR_FACTOR * (volume.horizontal_extent_m + inflate_m)
    ext_v = NEAR_FACTOR * (volume.vertical_extent_m + inflate_m)
    t0 = segs.t0_s[..., None]
    dur = segs.dur_s[..., None]
    mask = np.broadcast_to((segs.dur_s > 0.0)[..., None], (K, S, N)).copy()
    for ax, ext in ((0, ext_h), (1, ext_h), (2, ext_v)):
        r0 = pos_ned[:, ax] + vel_ned[:, ax] * t0 - segs.pos0_ned[..., ax, None]
        r1 = r0 + (vel_ned[:, ax] - segs.vel_ned[..., ax, None]) * dur
        mask &= (np.minimum(r0, r1) < ext) & (np.maximum(r0, r1) > -ext)
    kk, ss, nn = np.nonzero(mask)
    track_entry = np.full((K, N), np.inf)
    track_entry_extra = np.full((K, N), np.inf)
    min_sep = np.full(K, cap)
    min_margin = np.full(K, cap - volume.horizontal_extent_m)
    if kk.size:
        t0p = segs.t0_s[kk, ss]
        durp = segs.dur_s[kk, ss]
        r = pos_ned[nn] + vel_ned[nn] * t0p[:, None] - segs.pos0_ned[kk, ss]
        w = vel_ned[nn] - segs.vel_ned[kk, ss]
        infl = inflate_m[nn]
        te, _ = entry_exit_times(r, w, volume, durp, infl)
        np.minimum.at(track_entry, (kk, nn), t0p + te)
        ww = (w * w).sum(-1)
        rw = (r * w).sum(-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            ts_free = np.where(ww > 1e-12, -rw / np.where(ww > 1e-12, ww, 1.0), 0.0)
        if extra_m > 0.0 or extra_growth_mps > 0.0:
            cap_x = min(volume.horizontal_extent_m, volume.vertical_extent_m)
            sel = np.ones(kk.shape, bool)
            if margin_horizon_s is not None:
                ok_k = track_entry.min(axis=1) > margin_horizon_s
                track_entry_extra = np.where(ok_k[:, None], np.inf, track_entry)
                sel = ok_k[kk]
            t_ca = t0p[sel] + np.clip(ts_free[sel], 0.0, durp[sel])
            te_x, _ = entry_exit_times(r[sel], w[sel], volume, durp[sel],
                                       infl[sel] + np.minimum(extra_m + extra_growth_mps * t_ca, cap_x))
            np.minimum.at(track_entry_extra, (kk[sel], nn[sel]), t0p[sel] + te_x)
        else:
            track_entry_extra = track_entry
        if margin_horizon_s is None:
            dmax = durp
            near = np.ones(kk.shape, bool)
        else:
            dmax = np.clip(margin_horizon_s - t0p, 0.0, durp)
            near = t0p <= margin_horizon_s
        ts = np.clip(ts_free, 0.0, dmax)
        d = np.linalg.norm(r + w * ts[:, None], axis=-1)
        d = np.where(near, d, cap)
        np.minimum.at(min_sep, kk, d)
        np.minimum.at(min_margin, kk, np.where(near, d - (volume.horizontal_extent_m + infl), cap - volume.horizontal_extent_m))
    return clearance.Clearance(first_entry_s=track_entry.min(axis=1), min_sep_m=min_sep, min_margin_m=min_margin,
                               track_entry_s=track_entry, track_entry_extra_s=track_entry_extra)


VOLUMES = (
    SafetyVolume(kind="sphere", radius_m=150.0),
    SafetyVolume(kind="cylinder", radius_m=150.0, half_height_m=50.0),
    SafetyVolume(kind="sphere", radius_m=120.0, horizontal_margin_m=10.0, vertical_margin_m=30.0),
    SafetyVolume(kind="cylinder", radius_m=100.0, half_height_m=30.0, horizontal_margin_m=20.0, vertical_margin_m=5.0),
)
OPTIONS = (
    {},
    {"extra_m": 20.0, "extra_growth_mps": 1.0, "margin_horizon_s": 60.0},
    {"extra_m": 20.0},
    {"margin_horizon_s": 30.0},
    {"extra_growth_mps": 2.0},
)


def _random_problem(rng: np.random.Generator) -> tuple[Segments, np.ndarray, np.ndarray, np.ndarray]:
    """Candidate polylines of random shape and a mix of obstacles and movers near them."""
    limits = VehicleLimits.from_config(VehicleConfig())
    K = int(rng.choice([1, 2, 17, 90]))
    M = int(rng.integers(1, 6))
    heading = rng.uniform(0, 2 * np.pi)
    step = rng.uniform(-300, 700, (K, M, 3)) * [1, 0.6, 0.02]
    c, s = np.cos(heading), np.sin(heading)
    step[..., :2] = step[..., :2] @ np.array([[c, s], [-s, c]])
    verts = np.cumsum(step, axis=1) - [0, 0, 100]
    spd = rng.uniform(14, 30, (K, M))
    start_vel = np.array([20.0 * c, 20.0 * s, 0.0])
    segs = build_segments(np.array([0.0, 0.0, -100.0]), start_vel, verts, spd, limits, 120.0)
    N = int(rng.choice([0, 1, 25, 400]))
    lo, hi = verts.reshape(-1, 3).min(axis=0) - 300, verts.reshape(-1, 3).max(axis=0) + 300
    pos = rng.uniform(lo, hi, (N, 3))
    pos[:, 2] = -rng.uniform(40, 170, N)
    vel = rng.normal(0, 15, (N, 3)) * [1, 1, 0.1] * (rng.random((N, 1)) < 0.6)
    inflate = rng.choice([0.0, 20.0, 50.0], N) + rng.uniform(0, 10, N)
    return segs, pos, vel, inflate


def _assert_same(a: clearance.Clearance, b: clearance.Clearance) -> None:
    for name in ("first_entry_s", "min_sep_m", "min_margin_m", "track_entry_s", "track_entry_extra_s"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        assert np.array_equal(x, y), f"{name}: max difference {np.max(np.abs(x - y))}"


@pytest.mark.parametrize("seed", range(12))
def test_check_is_bit_identical_to_the_reference(seed: int) -> None:
    rng = np.random.default_rng(1700 + seed)
    segs, pos, vel, inflate = _random_problem(rng)
    for volume in VOLUMES:
        for opts in OPTIONS:
            _assert_same(clearance.check(segs, pos, vel, volume, inflate, **opts),
                         reference_check(segs, pos, vel, volume, inflate, **opts))


def test_check_blocks_and_edge_cases() -> None:
    """Many tracks (several first-axis blocks), every pair in the box, no live segment, a
    track exactly on a box face."""
    rng = np.random.default_rng(5)
    segs, _, _, _ = _random_problem(np.random.default_rng(3))
    K, S = segs.t0_s.shape
    # many tracks: the first-axis pass runs in several blocks
    pos = rng.uniform(-200, 2500, (3000, 3)) * [1, 0.3, 0.05] - [0, 0, 100]
    vel = rng.normal(0, 5, (3000, 3))
    infl = np.full(3000, 10.0)
    for volume in VOLUMES[:2]:
        _assert_same(clearance.check(segs, pos, vel, volume, infl, **OPTIONS[1]),
                     reference_check(segs, pos, vel, volume, infl, **OPTIONS[1]))
    # a track sitting on the ownship's start: inside now, for every candidate
    p0 = np.array([[0.0, 0.0, -100.0]])
    _assert_same(clearance.check(segs, p0, np.zeros((1, 3)), VOLUMES[0], np.zeros(1)),
                 reference_check(segs, p0, np.zeros((1, 3)), VOLUMES[0], np.zeros(1)))
    # no live segment at all
    dead = Segments(t0_s=segs.t0_s, dur_s=np.zeros((K, S)), pos0_ned=segs.pos0_ned, vel_ned=segs.vel_ned, length_m=segs.length_m)
    _assert_same(clearance.check(dead, pos[:5], vel[:5], VOLUMES[0], infl[:5]),
                 reference_check(dead, pos[:5], vel[:5], VOLUMES[0], infl[:5]))
    # exactly on the first axis' box face (the strict comparison decides)
    face = np.array([[segs.pos0_ned[0, 0, 0] + NEAR_FACTOR * 150.0, 0.0, -100.0]])
    _assert_same(clearance.check(segs, face, np.zeros((1, 3)), VOLUMES[0], np.zeros(1)),
                 reference_check(segs, face, np.zeros((1, 3)), VOLUMES[0], np.zeros(1)))


def _route(rng: np.random.Generator) -> RouteContext:
    pts = [np.array([0.0, 0.0, 100.0])]
    hdg = 0.0
    for _ in range(int(rng.integers(1, 4))):
        hdg += rng.uniform(-1.2, 1.2)
        L = rng.uniform(500, 2500)
        pts.append(pts[-1] + [L * np.cos(hdg), L * np.sin(hdg), rng.choice([0.0, 30.0, -20.0])])
    return RouteContext(leg_start=Waypoint(north_m=pts[0][0], east_m=pts[0][1], alt_m=pts[0][2]),
                        waypoints=tuple(Waypoint(north_m=p[0], east_m=p[1], alt_m=p[2], speed_mps=rng.choice([None, 18.0]))
                                        for p in pts[1:]))


def _reference_waypoints(frame: RouteFrame, knots) -> tuple[Waypoint, ...]:  # noqa: ANN001
    """The scalar per-knot conversion."""
    out = []
    for s, y, h, spd in knots:
        alt = float(frame.alt_at(s)) + h
        p = frame.to_ned(s, y, alt)
        out.append(Waypoint(north_m=float(p[0]), east_m=float(p[1]), alt_m=alt, speed_mps=spd))
    return tuple(out)


@pytest.mark.parametrize("seed", range(6))
def test_knot_batch_matches_the_per_knot_conversion(seed: int) -> None:
    rng = np.random.default_rng(90 + seed)
    route = _route(rng)
    frame = RouteFrame(route)
    knots = []
    for _ in range(40):
        n = int(rng.integers(1, 5))
        s = np.sort(rng.uniform(-100, frame.length_m + 500, n))
        knots.append(tuple((float(si), float(rng.uniform(-600, 600)), float(rng.uniform(-100, 100)),
                            rng.choice([None, 15.0, 26.0])) for si in s))
    batch = _KnotBatch(frame, knots)
    paths = []
    for k, kn in enumerate(knots):
        ref = _reference_waypoints(frame, kn)
        assert batch.waypoints(k) == ref
        rej = frame.first_route_index_after(kn[-1][0])
        assert int(batch.rejoin[k]) == rej
        paths.append(path_vertices(ref, route, rej, 20.0))
    verts, spd = batch.paths(route, 20.0)
    limits = VehicleLimits.from_config(VehicleConfig())
    m = max(p[0].shape[0] for p in paths)
    ref_verts = np.empty((len(paths), m, 3))
    ref_spd = np.empty((len(paths), m))
    for k, (v, s) in enumerate(paths):
        ref_verts[k, : v.shape[0]] = v
        ref_verts[k, v.shape[0]:] = v[-1]
        ref_spd[k, : s.shape[0]] = s
        ref_spd[k, s.shape[0]:] = s[-1]
    assert np.array_equal(verts, ref_verts) and np.array_equal(spd, ref_spd)
    # and so the segments are the same as segments_for's
    own = OwnState(t_s=0.0, north_m=0.0, east_m=0.0, alt_m=100.0, v_north_mps=20.0, v_east_mps=0.0)
    a = segments_for(own, paths, limits, 120.0)
    b = build_segments(own.pos_ned, own.vel_ned, verts, spd, limits, 120.0)
    for name in ("t0_s", "dur_s", "pos0_ned", "vel_ned", "length_m"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize("seed", range(4))
def test_route_frame_batch_methods_match_the_scalar_ones(seed: int) -> None:
    rng = np.random.default_rng(300 + seed)
    frame = RouteFrame(_route(rng))
    pts = rng.uniform(-1000, 5000, (200, 3))
    s, y = frame.project_many(pts)
    for i in range(pts.shape[0]):
        assert (float(s[i]), float(y[i])) == frame.project(pts[i])
    along = np.concatenate([rng.uniform(-100, frame.length_m + 100, 100), frame.s, frame.s - 1e-6, frame.s + 2e-6])
    got = frame.first_route_indices_after(along)
    assert got.tolist() == [frame.first_route_index_after(float(a)) for a in along]
