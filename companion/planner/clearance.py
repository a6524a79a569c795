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
buffers; the other horizontal axis only for the survivors of the first, the vertical one (which
rejects little) only for the survivors of both. Three further savings, none of which changes a
bit:

- *distinct segments*: candidates share segments bit for bit (the same entry turn and leg
  before different hold ends; about a third of the live segments in ``bench.plan``), and a
  pair's figures depend only on the segment's and the track's numbers, so the box test, the
  closest approach and the separation figures run once per distinct segment and track; the
  minima are taken per segment, then per candidate (a minimum is exact in any grouping). The
  entry/exit solves still get every selected triple, in the original order and layout;
- *track screen*: a track whose whole path over the checked span stays more than the box
  half-width (plus a slack far above rounding) beyond every segment's span on some axis cannot
  pass the box test, so it is not tested pair by pair (the far traffic the prefilter keeps);
- *no fresh large temporaries*: the per-pair work arrays are views of per-thread scratch
  buffers. Fresh arrays of a few hundred KB were handed back to the OS and faulted in again
  each cycle (about 350 page faults per cycle at 100 conflicting of 1,000 tracks; none now).

With the compiled detection backend (numba, ``COMPANION_KERNEL``), the box test over every
(distinct segment, track) pair is one compiled loop instead
(:func:`companion.core.detection.compiled_box_pairs`: the same arithmetic per pair, so the same
pairs in the same order), about a fifth of a planning cycle less at 100 conflicting of 1,000
tracks; the numpy form below stays for the numpy backend.

Every quantity is computed with the same floating-point operations in the same order as the
plain whole-array expressions it replaces, so the selected pairs and every figure are
bit-identical to them (``tests/planner/test_clearance_equivalence.py`` keeps that reference and
compares; ``test_clearance_shared.py`` aims at the sharing and the screen).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.core.detection import SafetyVolume, compiled_box_pairs, entry_exit_rows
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
    """The ``(k, s, n)`` triples whose boxes overlap, ``P`` of them in C order of ``(k, s, n)``,
    stored once per *distinct* segment.

    Candidates share segments bit for bit (the same entry turn and leg before different hold
    ends, for one), and a segment's figures against a track depend only on the segment's and the
    track's numbers. So the box test and the per-pair arithmetic run on the ``Q`` pairs
    ``(u, n)`` of the ``U`` distinct live segments (in C order of ``(u, n)``), and ``expand``
    maps every triple to its pair.

    Pairs (Q,): ``n`` track index; ``seg`` distinct segment (ascending); ``t0_s``, ``dur_s`` of the
    segment (s); ``r``, ``w`` (3, Q): relative position at the segment start (m) and relative
    velocity (m/s), track minus ownship, NED. Triples (P,): ``expand`` index into the pairs, ``k``
    candidate. Live segments (L,): ``live_seg`` the distinct segment of each, ``live_k`` its
    candidate (ascending); ``n_seg`` = ``U``."""

    n: NDArray[np.intp]
    seg: NDArray[np.intp]
    t0_s: NDArray[np.float64]
    dur_s: NDArray[np.float64]
    r: NDArray[np.float64]
    w: NDArray[np.float64]
    expand: NDArray[np.intp]
    k: NDArray[np.intp]
    live_seg: NDArray[np.intp]
    live_k: NDArray[np.intp]
    n_seg: int


_EMPTY_I = np.zeros(0, np.intp)
_NO_PAIRS = _Pairs(n=_EMPTY_I, seg=_EMPTY_I, t0_s=np.zeros(0), dur_s=np.zeros(0), r=np.zeros((3, 0)), w=np.zeros((3, 0)),
                   expand=_EMPTY_I, k=_EMPTY_I, live_seg=_EMPTY_I, live_k=_EMPTY_I, n_seg=0)

# odd 64-bit multipliers for the segment hash (any distinct odd constants do: a collision is
# detected and only costs the deduplication)
_HASH_MUL = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9, 0xD6E8FEB86659FD93,
                      0xFF51AFD7ED558CCD, 0xC4CEB9FE1A85EC53, 0x27D4EB2F165667C5, 0x94D049BB133111EB], np.uint64)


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




def _distinct(rows: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.intp]] | None:
    """Distinct columns of ``rows`` (8, L) float64 (a live segment's t0, duration, start and
    velocity), compared bit for bit: ``first`` (U,) ascending index of each one's first
    occurrence and ``inv`` (L,) the distinct column of each column. None when all are distinct
    (or on a hash collision, which is then simply not deduplicated)."""
    L = rows.shape[1]
    bits = rows.view(np.uint64)
    h = bits[0] * _HASH_MUL[0]
    for i in range(1, 8):
        h ^= bits[i] * _HASH_MUL[i]  # wraps modulo 2**64, as intended
    _, first, inv = np.unique(h, return_index=True, return_inverse=True)
    U = first.size
    if U == L:
        return None
    # number the distinct segments in order of first occurrence (the pairs then stay in the
    # triples' order, which keeps memory access sequential)
    order = np.argsort(first, kind="stable")
    rank = np.empty(U, np.intp)
    rank[order] = np.arange(U)
    first = first[order]
    inv = rank[inv.reshape(-1)]
    if not np.array_equal(bits[:, first[inv]], bits):
        return None  # a hash collision: equal hashes, different segments
    return first, inv


def _arange(n: int) -> NDArray[np.intp]:
    """``np.arange(n)`` as a read-only view of a cached one (grown as needed)."""
    a = _ARANGE[0]
    if a.shape[0] < n:
        a = np.arange(max(n, 2 * a.shape[0]), dtype=np.intp)
        a.flags.writeable = False
        _ARANGE[0] = a
    return a[:n]


_ARANGE = [np.zeros(0, np.intp)]


def _reachable_tracks(
    t0: NDArray[np.float64], dur: NDArray[np.float64], p0: NDArray[np.float64], v: NDArray[np.float64],
    pc: NDArray[np.float64], vc: NDArray[np.float64], ext: tuple[NDArray[np.float64], ...],
) -> NDArray[np.intp] | None:
    """Indices (ascending) of the tracks that can pass the box test against at least one of the
    segments (``t0``, ``dur`` (U,) s; ``p0``, ``v`` (3, U) start and velocity, NED), or None when
    that is every track (``pc``, ``vc``: (3, N) tracks; ``ext``: the three (N,) half-widths, m).

    On each axis, a track whose whole path over ``[0, T]`` (``T`` the end of the last segment)
    stays more than ``ext`` (plus a slack) beyond the span of every segment fails the box test
    against all of them: the test's ``r0`` and ``r1`` are the track's position at a time within
    ``[0, T]`` minus a point of a segment, so both exceed ``ext`` on the same side. The slack,
    a millionth of a metre plus 1e-9 of the magnitudes, is far above the rounding error of the
    test's few operations (about 1e-15 of the magnitudes), so the screen never drops a track the
    test would keep: the selection is unchanged, only the tracks that cannot matter (the far
    traffic the prefilter lets through) are not tested pair by pair."""
    T = float(np.max(t0 + dur))
    end = p0 + v * dur  # (3, U) segment ends
    lo = np.minimum(p0, end).min(axis=1)  # (3,) span of all segments
    hi = np.maximum(p0, end).max(axis=1)
    pT = pc + vc * T
    tlo = np.minimum(pc, pT)  # (3, N) each track's span over [0, T]
    thi = np.maximum(pc, pT)
    e = np.stack(ext)  # (3, N)
    scale = np.abs(pc).max() + np.abs(vc).max() * T + np.abs(lo).max() + np.abs(hi).max() + e.max()
    slack = 1e-6 + 1e-9 * scale
    if not np.isfinite(slack):
        return None  # non-finite inputs: leave them all to the test
    ok = ((thi > lo[:, None] - e - slack) & (tlo < hi[:, None] + e + slack)).all(axis=0)
    if ok.all():
        return None
    return np.flatnonzero(ok)


def _near_pairs(
    segs: Segments, pos_ned: NDArray[np.float64], vel_ned: NDArray[np.float64], ext: tuple[NDArray[np.float64], ...]
) -> _Pairs:
    """The ``(k, s, n)`` triples of live segments (``dur_s > 0``) whose relative-motion box
    over the segment overlaps the box ``(-ext[a], ext[a])`` on every axis ``a`` (``ext``: three
    (N,) arrays, metres). ``pos_ned``/``vel_ned``: (N, 3) tracks at now.

    Per axis the box test is ``min(r0, r1) < ext and max(r0, r1) > -ext`` with ``r0 = p_n +
    v_n t0 - p0`` and ``r1 = r0 + (v_n - v_seg) dur``, evaluated operand for operand as the
    whole-array expression (IEEE addition and multiplication commute exactly, so the order of
    the operands does not change a bit). The three tests are ANDed, so the order in which the
    axes are tested (and on which survivors) does not change the selection. Identical segments
    are tested once (:class:`_Pairs`): the same operations on the same bits give the same bits.

    The arrays of the result are views of this thread's scratch buffers: valid until the next
    call (only :func:`check` uses them, at once)."""
    K, S = segs.t0_s.shape
    N = pos_ned.shape[0]
    dur_f = segs.dur_s.reshape(-1)
    live = np.flatnonzero(dur_f > 0.0)  # flat (k, s) indices, ascending
    L = live.size
    if L == 0 or N == 0:
        return _NO_PAIRS
    buf = _Scratch.get
    rows = np.empty((8, L))  # per live segment: t0, dur, start (3), velocity (3)
    np.take(segs.t0_s.reshape(-1), live, out=rows[0])
    np.take(dur_f, live, out=rows[1])
    rows[2:5] = segs.pos0_ned.reshape(-1, 3)[live].T
    rows[5:8] = segs.vel_ned.reshape(-1, 3)[live].T
    got = _distinct(rows)
    if got is None:
        live_seg = _arange(L)
        U = L
    else:
        first, live_seg = got
        rows = rows[:, first]  # C-contiguous rows again
        U = first.size
    t0l, durl = rows[0], rows[1]
    p0l, vl = rows[2:5], rows[5:8]  # (3, U)
    pc = np.ascontiguousarray(pos_ned.T)  # (3, N): contiguous rows
    vc = np.ascontiguousarray(vel_ned.T)
    tracks = _reachable_tracks(t0l, durl, p0l, vl, pc, vc, ext)
    if tracks is not None:  # only these can pass the box test against any segment
        if tracks.size == 0:
            return _NO_PAIRS
        pc, vc = pc[:, tracks], vc[:, tracks]  # fancy indexing: contiguous rows again
        ext = tuple(e[tracks] for e in ext)
        N = tracks.size
    a0 = 0 if np.ptp(p0l[0]) >= np.ptp(p0l[1]) else 1
    a1 = 1 - a0
    seg_out = buf(2, U * N, np.intp)
    n_out = buf(3, U * N, np.intp)
    Q = compiled_box_pairs(t0l, durl, p0l, vl, pc, vc, ext, a0, a1, seg_out, n_out)
    if Q is not None:
        # The compiled box test (the numba backend): one pass over every pair, the same
        # arithmetic, so the same pairs in the same order; their figures below are the same
        # gathers and operations as the numpy form's.
        if Q == 0:
            return _NO_PAIRS
        seg_q, n_q = seg_out[:Q], n_out[:Q]
        r = buf(32, 3 * Q).reshape(3, Q)
        w = buf(33, 3 * Q).reshape(3, Q)
        t0p2 = np.take(t0l, seg_q, out=buf(35, Q))
        durp2 = np.take(durl, seg_q, out=buf(36, Q))
        g = buf(34, Q)
        for ax in range(3):
            vn = np.take(vc[ax], n_q, out=w[ax])
            np.multiply(vn, t0p2, out=r[ax])
            r[ax] += np.take(pc[ax], n_q, out=g)
            r[ax] -= np.take(p0l[ax], seg_q, out=g)
            w[ax] -= np.take(vl[ax], seg_q, out=g)
        return _expand(seg_q, n_q if tracks is None else np.take(tracks, n_q, out=buf(37, Q, np.intp)), r, w, t0p2,
                       durp2, live, live_seg, U, S)

    # first axis, every (distinct segment, track) pair, in blocks of whole segment rows
    rows_blk = max(1, _BLOCK // N)
    size = min(rows_blk, U) * N
    blk = buf(0, 3 * size).reshape(3, size)
    blk_ok = buf(1, 2 * size, np.bool_).reshape(2, size)
    hit_flat = buf(2, U * N, np.intp)  # flat (u, n) index of each survivor
    hit_r = buf(3, U * N)  # its first-axis relative position
    px, vx, ex = pc[a0], vc[a0], ext[a0]
    nex = -ex
    P1 = 0
    for lo in range(0, U, rows_blk):
        hi = min(U, lo + rows_blk)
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
    li = buf(4, P1, np.intp)
    ni = buf(5, P1, np.intp)
    np.divmod(hit_flat[:P1], N, out=(li, ni))

    def axis(ax: int, li: NDArray[np.intp], ni: NDArray[np.intp], t0p: NDArray[np.float64], durp: NDArray[np.float64],
             base: int) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Relative position at the segment start on axis ``ax`` and the box test, for the
        pairs ``(li, ni)`` (in the scratch slots from ``base`` on)."""
        m = li.size
        pn, vn, g, r1, e, ra = (buf(base + i, m) for i in range(6))
        keep = buf(base + 6, m, np.bool_)
        ok = buf(base + 7, m, np.bool_)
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
        np.less(g, e, out=keep)
        np.maximum(ra, r1, out=g)
        np.negative(e, out=e)
        np.greater(g, e, out=ok)
        keep &= ok
        return ra, keep

    # the other horizontal axis on the survivors of the first, then compact: the vertical axis
    # (which rejects little: the candidates stay within a few volume heights) only sees pairs
    # that are still in
    t0p = np.take(t0l, li, out=buf(6, P1))
    durp = np.take(durl, li, out=buf(7, P1))
    ra1, keep = axis(a1, li, ni, t0p, durp, 8)
    s2 = np.flatnonzero(keep)
    P2 = s2.size
    if P2 == 0:
        return _NO_PAIRS
    li2 = np.take(li, s2, out=buf(24, P2, np.intp))
    ni2 = np.take(ni, s2, out=buf(25, P2, np.intp))
    t0p2 = np.take(t0p, s2, out=buf(26, P2))
    durp2 = np.take(durp, s2, out=buf(27, P2))
    r_a0 = np.take(hit_r, s2, out=buf(28, P2))
    r_a1 = np.take(ra1, s2, out=buf(29, P2))
    ra2, keep = axis(2, li2, ni2, t0p2, durp2, 16)
    # compact to the survivors of all three axes
    sel = np.flatnonzero(keep)
    Q = sel.size
    if Q == 0:
        return _NO_PAIRS
    seg_q = np.take(li2, sel, out=buf(30, Q, np.intp))
    n_q = np.take(ni2, sel, out=buf(31, Q, np.intp))
    n_all = n_q if tracks is None else np.take(tracks, n_q, out=buf(37, Q, np.intp))  # back to the caller's numbering
    r = buf(32, 3 * Q).reshape(3, Q)
    w = buf(33, 3 * Q).reshape(3, Q)
    np.take(r_a0, sel, out=r[a0])
    np.take(r_a1, sel, out=r[a1])
    np.take(ra2, sel, out=r[2])
    g = buf(34, Q)
    for ax in range(3):
        np.take(vc[ax], n_q, out=w[ax])
        w[ax] -= np.take(vl[ax], seg_q, out=g)
    return _expand(seg_q, n_all, r, w, np.take(t0p2, sel, out=buf(35, Q)), np.take(durp2, sel, out=buf(36, Q)),
                   live, live_seg, U, S)


def _expand(
    seg_q: NDArray[np.intp], n_q: NDArray[np.intp], r: NDArray[np.float64], w: NDArray[np.float64],
    t0_q: NDArray[np.float64], dur_q: NDArray[np.float64], live: NDArray[np.intp], live_seg: NDArray[np.intp],
    U: int, S: int,
) -> _Pairs:
    """:class:`_Pairs` from the ``Q`` selected pairs (distinct segment ``seg_q``, track
    ``n_q`` in the caller's numbering; ``r``, ``w`` (3, Q); ``t0_q``, ``dur_q``), with every
    triple: each live segment's pairs, live segments in order (so C order of (k, s, n))."""
    cnt = np.bincount(seg_q, minlength=U)
    off = np.cumsum(cnt) - cnt  # first pair of each distinct segment
    lens = cnt[live_seg]
    P = int(lens.sum())
    expand = np.repeat(off[live_seg] - (np.cumsum(lens) - lens), lens)
    expand += _arange(P)
    live_k = live // S
    return _Pairs(n=n_q, seg=seg_q, t0_s=t0_q, dur_s=dur_q, r=r, w=w, expand=expand, k=np.repeat(live_k, lens),
                  live_seg=live_seg, live_k=live_k, n_seg=U)


def check(
    segs: Segments,
    pos_ned: NDArray[np.float64],
    vel_ned: NDArray[np.float64],
    volume: SafetyVolume,
    inflate_m: NDArray[np.float64],
    *,
    extra_m: float = 0.0,
    extra_growth_mps: float | NDArray[np.float64] = 0.0,
    margin_horizon_s: float | None = None,
) -> Clearance:
    """Clearance of each of ``K`` trajectories against ``N`` tracks (``pos_ned``, ``vel_ned``:
    (N, 3) NED at now; ``inflate_m``: (N,) metres added to the volume for each track).

    ``extra_m`` (>= 0, at most the volume's smallest extent): also report entry times for the
    volume inflated by ``inflate_m + extra_m + extra_growth_mps * t`` (``track_entry_extra_s``),
    ``t`` the time of the pair's closest approach on the segment (prediction error grows with
    time; a float, or (N,) one per track), the extra capped at the smallest extent; with
    ``margin_horizon_s`` only for the
    candidates clear (plain) up to it, the others keep their plain entry times. ``margin_horizon_s``:
    ``min_sep_m``/``min_margin_m`` only look at the trajectory up to this time (None: all of it);
    entry times always cover the whole span of ``segs``.

    The entry/exit solves get every selected triple, in C order, exactly as the whole-array
    form would; the other per-pair figures are computed once per distinct segment and track
    (:class:`_Pairs`) and reduced per segment, then per candidate: a minimum is exact, so the
    grouping does not change it."""
    K, S = segs.t0_s.shape
    N = pos_ned.shape[0]
    cap = NEAR_FACTOR * volume.bounding_radius_m
    h_ext = volume.horizontal_extent_m
    if not (0.0 <= extra_m <= min(h_ext, volume.vertical_extent_m)):
        raise ValueError(f"clearance.check: extra_m must be in [0, smallest volume extent], got {extra_m}")
    growth_n = None  # (N,) per-track growth, or None for one float
    if np.ndim(extra_growth_mps):
        growth_n = np.asarray(extra_growth_mps, dtype=np.float64)
        if growth_n.shape != (N,) or not (np.isfinite(growth_n).all() and (growth_n >= 0).all()):
            raise ValueError(f"clearance.check: extra_growth_mps must be a float or ({N},) finite values >= 0")
        any_growth = bool(growth_n.size and growth_n.max() > 0.0)
    else:
        any_growth = extra_growth_mps > 0.0
    if N == 0:
        inf = np.full(K, np.inf)
        return Clearance(first_entry_s=inf, min_sep_m=np.full(K, cap), min_margin_m=np.full(K, cap),
                         track_entry_s=np.full((K, 0), np.inf), track_entry_extra_s=np.full((K, 0), np.inf))
    ext_h = NEAR_FACTOR * (h_ext + inflate_m)  # (N,)
    ext_v = NEAR_FACTOR * (volume.vertical_extent_m + inflate_m)
    pr = _near_pairs(segs, pos_ned, vel_ned, (ext_h, ext_h, ext_v))
    track_entry = np.full(K * N, np.inf)  # flat (k, n)
    track_entry_extra = None
    min_sep = np.full(K, cap)
    min_margin = np.full(K, cap - h_ext)
    Q = pr.n.size
    if Q:
        buf = _Scratch.get
        ex = pr.expand
        P = ex.size
        infl_q = np.take(inflate_m, pr.n, out=buf(40, Q))
        if not (np.isfinite(infl_q).all() and (infl_q >= 0).all()):
            raise ValueError("inflate_m: must be finite and >= 0")
        # every triple, for the entry/exit solves: the same values in the same order and
        # layout as before the deduplication
        kk = pr.k
        flat = np.take(pr.n, ex, out=buf(41, P, np.intp))
        flat += kk * N
        t0p = np.take(pr.t0_s, ex, out=buf(42, P))
        durp = np.take(pr.dur_s, ex, out=buf(43, P))
        infl = np.take(infl_q, ex, out=buf(44, P))
        r = np.take(pr.r, ex, axis=1, out=buf(45, 3 * P).reshape(3, P))
        w = np.take(pr.w, ex, axis=1, out=buf(46, 3 * P).reshape(3, P))
        te, _ = entry_exit_rows(r, w, volume, durp, infl)
        te += t0p
        np.minimum.at(track_entry, flat, te)
        # per distinct pair from here on. Sums left to right, as (w * w).sum(-1) over an (P, 3)
        # array does
        rq, wq = pr.r, pr.w
        ww, rw, tmp = buf(47, Q), buf(48, Q), buf(49, Q)
        np.multiply(wq[0], wq[0], out=ww)
        ww += np.multiply(wq[1], wq[1], out=tmp)
        ww += np.multiply(wq[2], wq[2], out=tmp)
        np.multiply(rq[0], wq[0], out=rw)
        rw += np.multiply(rq[1], wq[1], out=tmp)
        rw += np.multiply(rq[2], wq[2], out=tmp)
        # ts_free = where(moving, -rw / where(moving, ww, 1), 0), written into a buffer
        moving = ww > 1e-12
        ts_free = buf(50, Q)
        np.copyto(tmp, 1.0)
        np.copyto(tmp, ww, where=moving)
        with np.errstate(divide="ignore", invalid="ignore"):
            np.divide(np.negative(rw, out=rw), tmp, out=tmp)
        np.copyto(ts_free, 0.0)
        np.copyto(ts_free, tmp, where=moving)
        if extra_m > 0.0 or any_growth:
            cap_x = min(h_ext, volume.vertical_extent_m)
            # the stricter test is only asked of candidates that pass the plain one within
            # margin_horizon_s (the rest stay "entered" at their plain entry time)
            if margin_horizon_s is not None:
                ok_k = track_entry.reshape(K, N).min(axis=1) > margin_horizon_s
                track_entry_extra = np.where(np.repeat(ok_k, N), np.inf, track_entry)
                sel_b = ok_k[kk]
                if not sel_b.all():
                    sel = np.flatnonzero(sel_b)  # indices: a gather is much cheaper than a boolean compress
                    t0s, durs, tss, infs, fls = t0p[sel], durp[sel], ts_free[ex[sel]], infl[sel], flat[sel]
                    rs, ws = np.take(r, sel, axis=1), np.take(w, sel, axis=1)  # (3, P') with contiguous rows
                    exs = ex[sel]
                else:
                    t0s, durs, tss, infs, fls, rs, ws, exs = t0p, durp, ts_free[ex], infl, flat, r, w, ex
            else:
                track_entry_extra = np.full(K * N, np.inf)
                t0s, durs, tss, infs, fls, rs, ws, exs = t0p, durp, ts_free[ex], infl, flat, r, w, ex
            if fls.size:
                t_ca = t0s + np.clip(tss, 0.0, durs)
                growth = extra_growth_mps if growth_n is None else growth_n[pr.n[exs]]
                te_x, _ = entry_exit_rows(rs, ws, volume, durs, infs + np.minimum(extra_m + growth * t_ca, cap_x))
                te_x += t0s
                np.minimum.at(track_entry_extra, fls, te_x)
        # separation statistics, optionally only up to margin_horizon_s
        t0q, durq = pr.t0_s, pr.dur_s
        ts = buf(51, Q)
        if margin_horizon_s is None:
            np.clip(ts_free, 0.0, durq, out=ts)
        else:
            lim = np.subtract(margin_horizon_s, t0q, out=tmp)
            np.clip(ts_free, 0.0, np.clip(lim, 0.0, durq, out=lim), out=ts)
        # |r + w ts|, summed left to right as np.linalg.norm over an (P, 3) array does
        d = buf(52, Q)
        m = np.multiply(wq[0], ts, out=tmp)
        m += rq[0]
        np.multiply(m, m, out=d)
        for ax in (1, 2):
            np.multiply(wq[ax], ts, out=m)
            m += rq[ax]
            m *= m
            d += m
        np.sqrt(d, out=d)
        margin = np.add(h_ext, infl_q, out=buf(53, Q))
        np.subtract(d, margin, out=margin)  # d - (h_ext + inflation)
        if margin_horizon_s is not None:
            near = t0q <= margin_horizon_s
            np.copyto(d, cap, where=~near)
            np.copyto(margin, cap - h_ext, where=~near)
        # minimum per distinct segment (pr.seg is sorted: one per run), then per candidate over
        # its live segments (pr.live_k is sorted); a segment without pairs contributes the cap,
        # which the candidate's figure starts from anyway
        U = pr.n_seg
        seg = pr.seg
        starts = np.flatnonzero(np.concatenate(([True], seg[1:] != seg[:-1])))
        us = seg[starts]
        seg_sep = np.full(U, cap)
        seg_margin = np.full(U, cap - h_ext)
        seg_sep[us] = np.minimum.reduceat(d, starts)
        seg_margin[us] = np.minimum.reduceat(margin, starts)
        lk = pr.live_k
        kst = np.flatnonzero(np.concatenate(([True], lk[1:] != lk[:-1])))
        ks = lk[kst]
        min_sep[ks] = np.minimum(min_sep[ks], np.minimum.reduceat(seg_sep[pr.live_seg], kst))
        min_margin[ks] = np.minimum(min_margin[ks], np.minimum.reduceat(seg_margin[pr.live_seg], kst))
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


def check_classes(
    segs: Segments,
    pos_ned: NDArray[np.float64],
    vel_ned: NDArray[np.float64],
    volumes: tuple[SafetyVolume, ...],
    volume_class: NDArray[np.integer] | None,
    inflate_m: NDArray[np.float64],
    *,
    extra_m: float = 0.0,
    extra_growth_mps: float | NDArray[np.float64] = 0.0,
    margin_horizon_s: float | None = None,
) -> Clearance:
    """:func:`check` with each track against the volume of its class: every track against the
    main volume ``volumes[0]``, and a track of class ``c > 0`` also against ``volumes[c]``: it
    is kept out of the union of the two (``volume_class`` (N,) ints in ``[0, len(volumes))``;
    None: all class 0). A class's volume adds to the main one and never takes from it, e.g. the
    well-clear cylinder of crewed traffic (wider, but lower than a 150 m sphere; see
    ``optimal.py``, per-class volumes). ``extra_m`` must suit every volume of a class present.

    The main volume is one :func:`check` of all tracks, each further class one of its own
    tracks; a track's entry time is the earliest of its checks and the per-candidate minima are
    the minima over all checks (each margin is measured against the volume it was checked
    against, so they compare). With every track in class 0 this is exactly :func:`check`
    against ``volumes[0]``. A candidate whose plain entry within ``margin_horizon_s`` comes from
    one check gets its stricter entries from the others as well (:func:`check` alone would give
    its plain entries): its row minimum, what the planner asks of them, is within
    ``margin_horizon_s`` either way."""
    if not volumes:
        raise ValueError("clearance.check_classes: at least one volume is needed")
    N = pos_ned.shape[0]
    kw = {"extra_m": extra_m, "margin_horizon_s": margin_horizon_s}
    if volume_class is None or N == 0 or not np.any(volume_class):
        return check(segs, pos_ned, vel_ned, volumes[0], inflate_m, extra_growth_mps=extra_growth_mps, **kw)
    vc = np.asarray(volume_class)
    if vc.shape != (N,) or int(vc.min()) < 0 or int(vc.max()) >= len(volumes):
        raise ValueError(f"clearance.check_classes: volume_class must be ({N},) ints in [0, {len(volumes)})")
    main = check(segs, pos_ned, vel_ned, volumes[0], inflate_m, extra_growth_mps=extra_growth_mps, **kw)
    entry = main.track_entry_s.copy()
    entry_extra = main.track_entry_extra_s.copy()
    min_sep = main.min_sep_m.copy()
    min_margin = main.min_margin_m.copy()
    per_track = bool(np.ndim(extra_growth_mps))
    for c in range(1, len(volumes)):
        idx = np.flatnonzero(vc == c)
        if idx.size == 0:
            continue
        growth = np.asarray(extra_growth_mps, dtype=np.float64)[idx] if per_track else extra_growth_mps
        part = check(segs, pos_ned[idx], vel_ned[idx], volumes[c], inflate_m[idx], extra_growth_mps=growth, **kw)
        entry[:, idx] = np.minimum(entry[:, idx], part.track_entry_s)
        entry_extra[:, idx] = np.minimum(entry_extra[:, idx], part.track_entry_extra_s)
        np.minimum(min_sep, part.min_sep_m, out=min_sep)
        np.minimum(min_margin, part.min_margin_m, out=min_margin)
    return Clearance(first_entry_s=entry.min(axis=1), min_sep_m=min_sep, min_margin_m=min_margin,
                     track_entry_s=entry, track_entry_extra_s=entry_extra)


__all__ = ["Clearance", "NEAR_FACTOR", "check", "check_classes"]
