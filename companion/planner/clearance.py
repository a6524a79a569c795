"""Check K candidate trajectories against N predicted tracks, in time, vectorised.

Each candidate is a set of straight constant-velocity segments (:class:`Segments`); each track
moves in a straight line from its predicted position (the paper's non-manoeuvring intruder).
For segment ``s`` of candidate ``k`` and track ``n`` the relative motion is

    R(tau) = (p_n + v_n (t0_ks + tau)) - (p0_ks + v_ks tau),  tau in [0, dur_ks]

and :func:`companion.core.detection.entry_exit_rows` (the component-major form of
:func:`~companion.core.detection.entry_exit_times`) on the ``(k, s, n)`` triples gives whether it
enters the safety volume inflated by the track's uncertainty (``inflate_m``, per track).

Cost control: a bounding-box pre-test on each ``(k, s, n)`` (the relative motion's box over the
segment against the volume's box at twice its size) selects the few pairs that can matter; only
those go through the exact entry/exit solve and the clipped closest-approach distance. Pairs
outside the box are at least one volume extent clear, and that figure caps the reported
separation.

Performance (``python -m bench.plan``; the box test was most of a planning cycle): the box test
runs on live segments only (zero-duration padding cannot meet anything), one axis at a time.
The first axis (the horizontal one along which the segments spread most, so that it rejects
most) is tested for every (segment, track) pair in cache-sized blocks through a few reused
buffers; the other two axes only for the survivors of the first. Every quantity is computed
with the same floating-point operations in the same order as the plain whole-array expressions
it replaces, so the selected pairs and every figure are bit-identical to them
(``tests/planner/test_clearance_equivalence.py`` keeps that reference and compares).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.core.detection import SafetyVolume, entry_exit_rows
from companion.planner.trajectory import Segments

NEAR_FACTOR = 2.0  # boxes this many volume extents wide are examined exactly

# Elements per block of the first-axis box pass: three float64 buffers of this size (256 KB
# each) stay in the L2 cache, where fresh (K, S, N) temporaries per operation did not.
_BLOCK = 1 << 15


@dataclass(frozen=True, kw_only=True)
class Clearance:
    """Per candidate (``(K,)`` arrays): ``first_entry_s`` first time any track enters the
    inflated volume (``inf``: clear); ``min_sep_m`` smallest centre-to-centre distance to any
    track along the trajectory (capped at the near-box size); ``min_margin_m`` smallest
    ``distance - (horizontal extent + inflation)`` (negative: inside; the best-effort score);
    ``track_entry_s`` ``(K, N)`` first entry time per track; ``track_entry_extra_s`` ``(K, N)``
the same for the volume inflated by a further ``extra_m`` (all ``inf`` when ``extra_m`` is 0):
the stricter clearance a new plan is asked to have (see ``optimal.py``, commit margin)."""

    first_entry_s: NDArray[np.float64]
    min_sep_m: NDArray[np.float64]
    min_margin_m: NDArray[np.float64]
    track_entry_s: NDArray[np.float64]
    track_entry_extra_s: NDArray[np.float64] | None = None

    @property
    def clear(self) -> NDArray[np.bool_]:
        return ~np.isfinite(self.first_entry_s)


@dataclass(frozen=True, kw_only=True)
class _Pairs:
    """The ``(k, s, n)`` triples whose boxes overlap, in C order of ``(k, s, n)``, ``P`` of them:
    ``k``, ``n`` (P,) int; ``t0_s``, ``dur_s`` (P,) of the segment; ``r``, ``w`` (3, P): relative
    position at the segment start (m) and relative velocity (m/s), track minus ownship, NED."""

    k: NDArray[np.intp]
    n: NDArray[np.intp]
    t0_s: NDArray[np.float64]
    dur_s: NDArray[np.float64]
    r: NDArray[np.float64]
    w: NDArray[np.float64]


_NO_PAIRS = _Pairs(k=np.zeros(0, np.intp), n=np.zeros(0, np.intp), t0_s=np.zeros(0), dur_s=np.zeros(0),
                   r=np.zeros((3, 0)), w=np.zeros((3, 0)))


class _Scratch:
    """Per-thread work arrays reused from call to call (grow-only, by slot number).

    Fresh temporaries of a few hundred KB each are handed back to the OS and faulted in again
    on every call, which cost as much as the arithmetic on them (measured); results returned
    to callers are never views of these. Arrays above ``_SCRATCH_MAX`` elements are not kept."""

    _local = threading.local()

    @classmethod
    def get(cls, slot: int, n: int, dtype: type = np.float64) -> NDArray:
        bufs: dict | None = getattr(cls._local, "bufs", None)
        if bufs is None:
            bufs = cls._local.bufs = {}
        if n > _SCRATCH_MAX:
            return np.empty(n, dtype)
        key = (slot, dtype)
        a = bufs.get(key)
        if a is None or a.shape[0] < n:
            a = bufs[key] = np.empty(min(max(n, 1024, 2 * (0 if a is None else a.shape[0])), _SCRATCH_MAX), dtype)
        return a[:n]


_SCRATCH_MAX = 1 << 18  # elements (2 MB of float64) per slot at most


def _near_pairs(
    segs: Segments, pos_ned: NDArray[np.float64], vel_ned: NDArray[np.float64], ext: tuple[NDArray[np.float64], ...]
) -> _Pairs:
    """The ``(k, s, n)`` triples of live segments (``dur_s > 0``) whose relative-motion box
    over the segment overlaps the box ``(-ext[a], ext[a])`` on every axis ``a`` (``ext``: three
    (N,) arrays, metres). ``pos_ned``/``vel_ned``: (N, 3) tracks at now.

    Per axis the box test is ``min(r0, r1) < ext and max(r0, r1) > -ext`` with ``r0 = p_n +
    v_n t0 - p0`` and ``r1 = r0 + (v_n - v_seg) dur``, evaluated operand for operand as the
    whole-array expression (IEEE addition and multiplication commute exactly, so the order of
    the operands does not change a bit)."""
    K, S = segs.t0_s.shape
    N = pos_ned.shape[0]
    dur_f = segs.dur_s.reshape(-1)
    live = np.flatnonzero(dur_f > 0.0)  # flat (k, s) indices, ascending
    L = live.size
    if L == 0 or N == 0:
        return _NO_PAIRS
    t0l = segs.t0_s.reshape(-1)[live]
    durl = dur_f[live]
    p0l = np.ascontiguousarray(segs.pos0_ned.reshape(-1, 3)[live].T)  # (3, L)
    vl = np.ascontiguousarray(segs.vel_ned.reshape(-1, 3)[live].T)
    pc = np.ascontiguousarray(pos_ned.T)  # (3, N): contiguous rows
    vc = np.ascontiguousarray(vel_ned.T)
    a0 = 0 if np.ptp(p0l[0]) >= np.ptp(p0l[1]) else 1
    rest = (1 - a0, 2)

    # first axis, every (live segment, track) pair, in blocks of whole segment rows
    rows = max(1, _BLOCK // N)
    size = min(rows, L) * N
    blk = _Scratch.get(0, 3 * size).reshape(3, size)
    blk_ok = _Scratch.get(1, 2 * size, np.bool_).reshape(2, size)
    hit_flat = _Scratch.get(2, L * N, np.intp)  # flat (l, n) index of each survivor
    hit_r = _Scratch.get(3, L * N)  # its first-axis relative position
    px, vx, ex = pc[a0], vc[a0], ext[a0]
    nex = -ex
    P1 = 0
    for lo in range(0, L, rows):
        hi = min(L, lo + rows)
        q = hi - lo
        r0 = blk[0, : q * N].reshape(q, N)
        r1 = blk[1, : q * N].reshape(q, N)
        tmp = blk[2, : q * N].reshape(q, N)
        ok = blk_ok[0, : q * N].reshape(q, N)
        ok2 = blk_ok[1, : q * N].reshape(q, N)
        np.multiply(vx, t0l[lo:hi, None], out=r0)
        r0 += px
        r0 -= p0l[a0, lo:hi, None]
        np.subtract(vx, vl[a0, lo:hi, None], out=r1)
        r1 *= durl[lo:hi, None]
        r1 += r0
        np.minimum(r0, r1, out=tmp)
        np.less(tmp, ex, out=ok)
        np.maximum(r0, r1, out=tmp)
        np.greater(tmp, nex, out=ok2)
        ok &= ok2
        idx = np.flatnonzero(ok)
        c = idx.size
        if c:
            np.take(r0.reshape(-1), idx, out=hit_r[P1 : P1 + c])
            np.add(idx, lo * N, out=hit_flat[P1 : P1 + c])
            P1 += c
    if P1 == 0:
        return _NO_PAIRS
    li = _Scratch.get(4, P1, np.intp)
    ni = _Scratch.get(5, P1, np.intp)
    np.divmod(hit_flat[:P1], N, out=(li, ni))

    # the other two axes, on the survivors only, through reused buffers
    t0p = np.take(t0l, li, out=_Scratch.get(6, P1))
    durp = np.take(durl, li, out=_Scratch.get(7, P1))
    pn, vn, g, r1, e = (_Scratch.get(slot, P1) for slot in (8, 9, 10, 11, 12))
    keep = _Scratch.get(13, P1, np.bool_)
    ok = _Scratch.get(14, P1, np.bool_)
    comps = {a0: hit_r[:P1]}
    for j, ax in enumerate(rest):
        ra = _Scratch.get(15 + j, P1)
        np.take(pc[ax], ni, out=pn)
        np.take(vc[ax], ni, out=vn)
        np.multiply(vn, t0p, out=ra)
        ra += pn
        ra -= np.take(p0l[ax], li, out=g)
        np.subtract(vn, np.take(vl[ax], li, out=g), out=r1)
        r1 *= durp
        r1 += ra
        np.take(ext[ax], ni, out=e)
        np.minimum(ra, r1, out=g)
        np.less(g, e, out=keep if j == 0 else ok)
        if j:
            keep &= ok
        np.maximum(ra, r1, out=g)
        np.negative(e, out=e)
        np.greater(g, e, out=ok)
        keep &= ok
        comps[ax] = ra
    # compact to the survivors of all three axes (fresh arrays: these are the result)
    sel = np.flatnonzero(keep)
    P = sel.size
    r = np.empty((3, P))
    w = np.empty((3, P))
    li_f = li[sel]
    ni_f = ni[sel]
    for ax in range(3):
        np.take(comps[ax], sel, out=r[ax])
        np.subtract(vc[ax][ni_f], vl[ax][li_f], out=w[ax])
    kk = live[li_f] // S
    return _Pairs(k=kk, n=ni_f, t0_s=t0p[sel], dur_s=durp[sel], r=r, w=w)


def check(
    segs: Segments,
    pos_ned: NDArray[np.float64],
    vel_ned: NDArray[np.float64],
    volume: SafetyVolume,
    inflate_m: NDArray[np.float64],
    *,
    extra_m: float = 0.0,
    extra_growth_mps: float = 0.0,
    margin_horizon_s: float | None = None,
) -> Clearance:
    """Clearance of each of ``K`` trajectories against ``N`` tracks (``pos_ned``, ``vel_ned``:
    (N, 3) NED at now; ``inflate_m``: (N,) metres added to the volume for each track).

    ``extra_m`` (>= 0, at most the volume's smallest extent): also report entry times for the
    volume inflated by ``inflate_m + extra_m + extra_growth_mps * t`` (``track_entry_extra_s``),
    ``t`` the time of the pair's closest approach on the segment (prediction error grows with
    time), the extra capped at the smallest extent; with ``margin_horizon_s`` only for the
    candidates clear (plain) up to it, the others keep their plain entry times. ``margin_horizon_s``:
    ``min_sep_m``/``min_margin_m`` only look at the trajectory up to this time (None: all of it);
    entry times always cover the whole span of ``segs``."""
    K, S = segs.t0_s.shape
    N = pos_ned.shape[0]
    cap = NEAR_FACTOR * volume.bounding_radius_m
    h_ext = volume.horizontal_extent_m
    if not (0.0 <= extra_m <= min(h_ext, volume.vertical_extent_m)):
        raise ValueError(f"clearance.check: extra_m must be in [0, smallest volume extent], got {extra_m}")
    if N == 0:
        inf = np.full(K, np.inf)
        return Clearance(first_entry_s=inf, min_sep_m=np.full(K, cap), min_margin_m=np.full(K, cap),
                         track_entry_s=np.full((K, 0), np.inf), track_entry_extra_s=np.full((K, 0), np.inf))
    ext_h = NEAR_FACTOR * (h_ext + inflate_m)  # (N,)
    ext_v = NEAR_FACTOR * (volume.vertical_extent_m + inflate_m)
    pr = _near_pairs(segs, pos_ned, vel_ned, (ext_h, ext_h, ext_v))
    kk, nn, t0p, durp, r, w = pr.k, pr.n, pr.t0_s, pr.dur_s, pr.r, pr.w
    track_entry = np.full(K * N, np.inf)  # flat (k, n)
    track_entry_extra = None
    min_sep = np.full(K, cap)
    min_margin = np.full(K, cap - h_ext)
    if kk.size:
        flat = kk * N + nn
        infl = inflate_m[nn]
        if not (np.isfinite(infl).all() and (infl >= 0).all()):
            raise ValueError("inflate_m: must be finite and >= 0")
        te, _ = entry_exit_rows(r, w, volume, durp, infl)
        te += t0p
        np.minimum.at(track_entry, flat, te)
        # sums left to right, as (w * w).sum(-1) over an (P, 3) array does
        ww = w[0] * w[0]
        ww += w[1] * w[1]
        ww += w[2] * w[2]
        rw = r[0] * w[0]
        rw += r[1] * w[1]
        rw += r[2] * w[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            moving = ww > 1e-12
            ts_free = np.where(moving, -rw / np.where(moving, ww, 1.0), 0.0)
        if extra_m > 0.0 or extra_growth_mps > 0.0:
            cap_x = min(h_ext, volume.vertical_extent_m)
            # the stricter test is only asked of candidates that pass the plain one within
            # margin_horizon_s (the rest stay "entered" at their plain entry time)
            if margin_horizon_s is not None:
                ok_k = track_entry.reshape(K, N).min(axis=1) > margin_horizon_s
                track_entry_extra = np.where(np.repeat(ok_k, N), np.inf, track_entry)
                sel_b = ok_k[kk]
                if not sel_b.all():
                    sel = np.flatnonzero(sel_b)  # indices: a gather is much cheaper than a boolean compress
                    t0s, durs, tss, infs, fls = t0p[sel], durp[sel], ts_free[sel], infl[sel], flat[sel]
                    rs, ws = np.take(r, sel, axis=1), np.take(w, sel, axis=1)  # (3, P') with contiguous rows
                else:
                    t0s, durs, tss, infs, fls, rs, ws = t0p, durp, ts_free, infl, flat, r, w
            else:
                track_entry_extra = np.full(K * N, np.inf)
                t0s, durs, tss, infs, fls, rs, ws = t0p, durp, ts_free, infl, flat, r, w
            if fls.size:
                t_ca = t0s + np.clip(tss, 0.0, durs)
                te_x, _ = entry_exit_rows(rs, ws, volume, durs, infs + np.minimum(extra_m + extra_growth_mps * t_ca, cap_x))
                te_x += t0s
                np.minimum.at(track_entry_extra, fls, te_x)
        # separation statistics, optionally only up to margin_horizon_s
        if margin_horizon_s is None:
            ts = np.clip(ts_free, 0.0, durp)
        else:
            ts = np.clip(ts_free, 0.0, np.clip(margin_horizon_s - t0p, 0.0, durp))
        # |r + w ts|, summed left to right as np.linalg.norm over an (P, 3) array does
        d = np.empty_like(ts)
        m = w[0] * ts
        m += r[0]
        np.multiply(m, m, out=d)
        for ax in (1, 2):
            np.multiply(w[ax], ts, out=m)
            m += r[ax]
            m *= m
            d += m
        np.sqrt(d, out=d)
        margin = d - (h_ext + infl)
        if margin_horizon_s is not None:
            near = t0p <= margin_horizon_s
            np.copyto(d, cap, where=~near)
            np.copyto(margin, cap - h_ext, where=~near)
        # kk is sorted: one minimum per run of equal k
        starts = np.flatnonzero(np.concatenate(([True], kk[1:] != kk[:-1])))
        ks = kk[starts]
        min_sep[ks] = np.minimum(min_sep[ks], np.minimum.reduceat(d, starts))
        min_margin[ks] = np.minimum(min_margin[ks], np.minimum.reduceat(margin, starts))
    track_entry_2d = track_entry.reshape(K, N)
    if track_entry_extra is None:
        track_entry_extra_2d = track_entry_2d
    else:
        track_entry_extra_2d = track_entry_extra.reshape(K, N)
    return Clearance(
        first_entry_s=track_entry_2d.min(axis=1),
        min_sep_m=min_sep,
        min_margin_m=min_margin,
        track_entry_s=track_entry_2d,
        track_entry_extra_s=track_entry_extra_2d,
    )


__all__ = ["Clearance", "NEAR_FACTOR", "check"]
