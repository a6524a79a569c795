"""``clearance.check`` on the inputs its two shortcuts are for, against the plain reference.

The check tests each *distinct* segment once (candidates share segments bit for bit: the same
entry turn and leg before different hold ends) and screens out tracks whose whole path stays
beyond the box of every segment (far traffic the prefilter lets through). Neither may change a
bit of the result, so these problems are built to exercise both: candidates duplicated or
sharing a prefix with a different tail, far and near tracks, stationary and moving, and the
degenerate cases (every segment the same, every track far, tracks on the screen's edge).
Seeded, deterministic; compared exactly with ``reference_check``.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_clearance_equivalence import OPTIONS, VOLUMES, _assert_same, reference_check

from companion.config import VehicleConfig
from companion.planner import clearance
from companion.planner.trajectory import Segments, VehicleLimits, build_segments

LIMITS = VehicleLimits.from_config(VehicleConfig())


def _shared_problem(rng: np.random.Generator) -> tuple[Segments, np.ndarray, np.ndarray, np.ndarray]:
    """Candidates drawn (with repeats) from a few polylines, some with a changed last vertex,
    and tracks spread from on top of them to far outside their box."""
    K = int(rng.choice([2, 9, 40, 98]))
    M = int(rng.integers(1, 6))
    protos = rng.uniform(-1500, 2500, (max(K // 3, 1), M, 3))
    protos[..., 2] = rng.uniform(-250, -40, protos.shape[:2])
    verts = protos[rng.integers(0, protos.shape[0], K)].copy()
    tail = rng.random(K) < 0.5  # same prefix, another tail: shares the first segments only
    verts[tail, -1] += rng.normal(0, 200, (int(tail.sum()), 3)) * [1, 1, 0.1]
    spd = np.full((K, M), float(rng.choice([8.0, 20.0, 30.0])))
    segs = build_segments(np.array([0.0, 0.0, -100.0]), np.array([20.0, 0.0, 0.0]), verts, spd, LIMITS, 120.0)
    N = int(rng.choice([1, 30, 150, 600]))
    near = rng.random(N) < 0.5
    pos = np.where(near[:, None], verts[rng.integers(0, K, N), rng.integers(0, M, N)] + rng.normal(0, 300, (N, 3)),
                   rng.uniform(-9000, 9000, (N, 3)))
    pos[:, 2] = np.where(near, pos[:, 2], rng.uniform(-600, 0, N))
    vel = rng.normal(0, 20, (N, 3)) * [1, 1, 0.1] * (rng.random((N, 1)) < 0.6)
    inflate = rng.uniform(0, 60, N)
    return segs, pos, vel, inflate


@pytest.mark.parametrize("seed", range(10))
def test_shared_segments_and_far_tracks_are_bit_identical(seed: int) -> None:
    rng = np.random.default_rng(4200 + seed)
    segs, pos, vel, inflate = _shared_problem(rng)
    for volume in VOLUMES:
        for opts in OPTIONS:
            _assert_same(clearance.check(segs, pos, vel, volume, inflate, **opts),
                         reference_check(segs, pos, vel, volume, inflate, **opts))


def test_degenerate_sharing_and_screening() -> None:
    """Every candidate the same path; every track far away; tracks just inside and just
    outside the screened box, on each axis."""
    rng = np.random.default_rng(11)
    verts = np.tile(np.array([[[800.0, 0.0, -100.0], [1600.0, 300.0, -100.0]]]), (12, 1, 1))
    spd = np.full((12, 2), 20.0)
    segs = build_segments(np.array([0.0, 0.0, -100.0]), np.array([20.0, 0.0, 0.0]), verts, spd, LIMITS, 120.0)
    volume = VOLUMES[0]
    far = np.column_stack([rng.uniform(20000, 30000, 50), rng.uniform(-3000, 3000, 50), np.full(50, -100.0)])
    cases = [far]
    ext = clearance.NEAR_FACTOR * (volume.horizontal_extent_m + 10.0)
    live = segs.dur_s > 0
    p0 = segs.pos0_ned[live]
    p1 = p0 + segs.vel_ned[live] * segs.dur_s[live][:, None]
    lo, hi = np.minimum(p0, p1).min(axis=0), np.maximum(p0, p1).max(axis=0)
    for ax in range(2):
        for edge, sign in ((hi[ax], 1.0), (lo[ax], -1.0)):
            p = np.tile((lo + hi) / 2, (6, 1))
            p[:, ax] = edge + sign * (ext + np.array([-1e-6, 0.0, 1e-6, -1e-3, 1e-3, 5.0]))
            cases.append(p)
    for pos in cases:
        vel = np.zeros_like(pos)
        inflate = np.full(pos.shape[0], 10.0)
        for opts in OPTIONS:
            _assert_same(clearance.check(segs, pos, vel, volume, inflate, **opts),
                         reference_check(segs, pos, vel, volume, inflate, **opts))
