"""Compiled (numba) kernels for :mod:`companion.core.detection`: vectorised loops over the tracks.

This module imports numba at the top and is therefore only imported by
:mod:`companion.core.detection` when numba is installed and selected (environment variable
``COMPANION_KERNEL``, or the ``backend=`` keyword of the public functions there). Nothing here
validates: the callers in ``detection.py`` check shapes, finiteness of the scalar arguments and
array layouts (C-contiguous, writeable, float64) before calling, with the same code and the
same messages as the numpy path.

Bit-identical to the numpy path. The numpy path computes each quantity as a sequence of
elementwise IEEE operations (plus ``einsum`` sums over the three components, which accumulate
into a zeroed output component 0, then 1, then 2). The loops below perform, per element, the
same operations on the same operands in the same order, so every result is the same double:

* no ``fastmath`` (it would allow fused multiply-add contraction and reassociation);
* ``error_model="numpy"``: float division by zero gives ``inf``/``nan`` as in numpy instead of
  raising ``ZeroDivisionError``, and ``sqrt`` of a negative number gives NaN;
* ``np.maximum``/``np.minimum`` are reproduced by :func:`_np_max`/:func:`_np_min` (NaN
  propagates; between equal operands, e.g. ``-0.0`` and ``0.0``, the second one is returned,
  which is what numpy does on x86: the tests compare raw bits, so signed zeros count);
* the numpy path's "is anything non-finite" test is ``np.add.reduce(r2) + np.add.reduce(tq)``,
  which can also trip on finite values whose sum overflows; :func:`_pairwise_sum` is numpy's
  pairwise summation for float64, so that test trips on exactly the same inputs.

Compile cost: the first call in a fresh environment compiles the three kernels: measured 14 s
wall (new process, import of numba included, empty cache) on the 2-core development VM at load
1.8, and ``python -m bench.detect`` (full run) measures it again. ``cache=True`` stores the machine code
under ``__pycache__`` (or numba's user cache directory when that is not writable; it is keyed
by this file, so editing it recompiles), after which a new process imports numba and loads the
kernels in about 0.7 s. :func:`companion.core.detection.warm_up` does either at service
start, so that no live call pays it. Each kernel is compiled for one argument signature (the
callers normalise layouts, dtypes and scalars), so no later call triggers another compilation.

Speed: each kernel first copies the relative positions and velocities into component-major
rows of its scratch block, then runs loops whose operands are all unit-stride rows and whose
branches are all selects, so that LLVM vectorises them (AVX2 on the development VM: four
tracks per instruction, divisions and square roots included; the same IEEE operations, so the
same bits). The CPA and the entry/exit run as two passes over the rows, because one fused loop
touches more arrays than LLVM's runtime alias checks allow for and stayed scalar. Measured at
10,000 tracks: 1.5x the one-dot-product floor for sphere and cylinder (the scalar loops of
before: 2.9x and 3.2x). Each loop is specialised on the volume kind only (a scalar inflation or
look-ahead is spread over a scratch row instead of a second specialisation), which keeps the
first compilation (below) within a few seconds per kernel.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "KIND_CYLINDER", "KIND_SPHERE", "KIND_SPHEROID", "ROWS", "SCRATCH_ROWS", "box_pairs_kernel", "cache_misses",
    "conflicts_kernel", "cpa_kernel", "entry_exit_kernel",
]

# Volume codes (runtime arguments, so that one compiled kernel serves every volume).
KIND_SPHERE = 0  # sphere, equal margins: one quadratic in the plain 3-D Gram terms
KIND_SPHEROID = 1  # sphere with unequal margins: down axis scaled by a/b, then one quadratic
KIND_CYLINDER = 2  # horizontal disc (quadratic) intersected with the vertical slab (linear)

# Rows of the detection result block, as in detection.py.
_RANGE, _D, _HCPA, _TCPA, _VCPA, _ENTRY, _EXIT, _MISS = 0, 1, 2, 3, 4, 5, 6, 7
ROWS = 10  # rows of the result block conflicts_kernel and cpa_kernel write
# Rows of the ``scratch`` block every kernel takes (contents undefined on entry; the caller may
# reuse it between calls): the relative position and velocity, component-major, then r2 and
# tq, the operands of the finiteness test, then a scalar inflation and look-ahead spread over a
# row (see _filled).
_R0, _R1, _RZ, _V0, _V1, _VZ, _R2, _TQ, _U, _TM = range(10)
SCRATCH_ROWS = 10

_jit = numba.njit(cache=True, error_model="numpy")  # no fastmath: see the module docstring
# per-element helpers, inlined into the kernels' loops at numba-IR level
_inline = numba.njit(cache=True, error_model="numpy", inline="always")
_PW_BLOCK = 128  # numpy's PW_BLOCKSIZE for its pairwise summation
_PW_STACK = 256  # > 2 * 64 + 1: the task stack never holds more for 64-bit lengths


@_jit
def _pairwise_leaf(a: NDArray[np.float64], lo: int, n: int) -> float:
    """numpy's pairwise summation of ``a[lo:lo + n]`` for ``n <= 128`` (no split): below 8
    elements a plain loop, else eight interleaved partial sums combined as a tree, then the
    remainder added one by one."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    end = n - n % 8
    while i < end:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@_jit
def _pairwise_sum(a: NDArray[np.float64], lo: int, n: int) -> float:
    """``np.add.reduce(a[lo:lo + n])`` for float64, bit for bit. numpy sums blocks of up to 128
    with :func:`_pairwise_leaf` and larger ranges as the sum of their two halves (split at a
    multiple of 8), recursively; this walks the same tree with an explicit stack (numba's cache
    does not cope with self-recursive functions) and adds each left half to its right half."""
    if n <= _PW_BLOCK:
        return _pairwise_leaf(a, lo, n)
    # task stack: (lo, n, combine?) ; value stack: partial sums awaiting their sibling
    t_lo = np.empty(_PW_STACK, np.int64)
    t_n = np.empty(_PW_STACK, np.int64)
    t_combine = np.empty(_PW_STACK, np.bool_)
    vals = np.empty(_PW_STACK)
    nt = 1
    nv = 0
    t_lo[0], t_n[0], t_combine[0] = lo, n, False
    while nt:
        nt -= 1
        if t_combine[nt]:
            vals[nv - 2] = vals[nv - 2] + vals[nv - 1]
            nv -= 1
            continue
        l, k = t_lo[nt], t_n[nt]
        if k <= _PW_BLOCK:
            vals[nv] = _pairwise_leaf(a, l, k)
            nv += 1
            continue
        k2 = k // 2
        k2 -= k2 % 8
        # pushed in reverse: the left half runs first, then the right, then their sum
        t_lo[nt], t_n[nt], t_combine[nt] = 0, 0, True
        t_lo[nt + 1], t_n[nt + 1], t_combine[nt + 1] = l + k2, k - k2, False
        t_lo[nt + 2], t_n[nt + 2], t_combine[nt + 2] = l, k2, False
        nt += 3
    return vals[0]


@_inline
def _np_max(x: float, y: float) -> float:
    """``np.maximum(x, y)``: NaN if either is NaN, else the larger, else (equal) ``y``.
    (One select, so that the loops below stay branch-free and vectorise.)"""
    return x if (x > y or x != x) else y


@_inline
def _np_min(x: float, y: float) -> float:
    """``np.minimum(x, y)``: NaN if either is NaN, else the smaller, else (equal) ``y``."""
    return x if (x < y or x != x) else y


@_inline
def _inverse_rate(v2: float, rv: float) -> tuple[float, float]:
    """``(ninv, tq) = (-1/v2, rv * -1/v2)``, or ``(-inf, 0)`` where ``-1/v2`` overflows (no
    relative motion): detection._inverse_rate per element. (Its whole-array patch runs only when
    some ``tq`` is not finite, which every overflowing element makes so: the same rule.)"""
    ninv = -1.0 / v2
    still = math.isinf(ninv)
    return (-math.inf if still else ninv), (0.0 if still else rv * ninv)


@_inline
def _gram_row(
    r0: float, r1: float, rz: float, v0: float, v1: float, vz: float
) -> tuple[float, float, float, float, float, float, float]:
    """detection._gram and _inverse_rate for one element: ``(rh2, vh2, rvh, r2, rv, ninv, tq)``.
    As einsum over the components sums them: a zeroed accumulator, then components 0, 1 (and
    the down component added last)."""
    rh2 = (0.0 + r0 * r0) + r1 * r1
    vh2 = (0.0 + v0 * v0) + v1 * v1
    rvh = (0.0 + r0 * v0) + r1 * v1
    r2 = rz * rz + rh2
    v2 = vz * vz + vh2
    rv = rz * vz + rvh
    ninv, tq = _inverse_rate(v2, rv)
    return rh2, vh2, rvh, r2, rv, ninv, tq


@_inline
def _interval(
    kind: int, rz: float, vz: float, rh2: float, vh2: float, rvh: float, r2: float, ninv: float,
    tq: float, a: float, b: float, t_max: float,
) -> tuple[float, float, bool, bool]:
    """detection._intervals for one element: ``(t_entry, t_exit, inside, threat)`` of
    ``R + V t`` in the volume (extents ``a`` horizontal, ``b`` vertical, metres) within
    ``[0, t_max]`` (seconds). ``rh2``/``vh2``/``rvh``: horizontal Gram terms; ``r2``,
    ``ninv``, ``tq``: the 3-D ones after :func:`_inverse_rate`. (Every caller passes ``kind``
    as a constant, so the branches on it fold away and the loop stays vectorisable.)"""
    if kind == KIND_SPHERE:
        c = r2 - a * a
        inside = c < 0.0
    elif kind == KIND_SPHEROID:
        k = a / b
        zr = rz * k
        zv = vz * k
        r2s = zr * zr + rh2
        v2s = zv * zv + vh2
        rvs = zr * zv + rvh
        ninv, tq = _inverse_rate(v2s, rvs)
        c = r2s - a * a
        inside = c < 0.0
    else:
        c = rh2 - a * a
        ninv, tq = _inverse_rate(vh2, rvh)
        inside = False
    half = math.sqrt(tq * tq + c * ninv)  # NaN where the path misses
    t_entry = tq - half
    t_exit = tq + half
    if kind == KIND_CYLINDER:
        # vertical slab |rz + vz t| < b: centre -rz/vz, half-width b/|vz|
        ninv_z = -1.0 / vz
        tc = rz * ninv_z
        hw = abs(ninv_z) * b
        flat = not math.isfinite(tc)  # v_z (nearly) 0: in the slab all the time, or never
        hw = (math.inf if abs(rz) < b else math.nan) if flat else hw
        tc = 0.0 if flat else tc
        t_entry = _np_max(t_entry, tc - hw)
        t_exit = _np_min(t_exit, hw + tc)
        inside = t_entry < 0.0 and t_exit > 0.0
    t_entry = _np_max(t_entry, 0.0)
    t_exit = _np_min(t_exit, t_max)
    threat = t_entry < t_exit or inside
    return (t_entry if threat else math.inf), (t_exit if threat else -math.inf), inside, threat


@_inline
def _filled(row: NDArray[np.float64], value: float) -> NDArray[np.float64]:
    """``row`` (a row of the scratch block, one element per track) set to ``value``, returned."""
    row[:] = value
    return row


@_inline
def _relative(
    n: int, own_p: NDArray[np.float64], own_v: NDArray[np.float64], pos: NDArray[np.float64],
    vel: NDArray[np.float64], scratch: NDArray[np.float64],
) -> None:
    """Rows _R0 ... _VZ of ``scratch``: track minus ownship, component-major. A separate pass
    because the vectorised loops need unit-stride operands: reading the ``(n, 3)`` rows
    directly makes LLVM gather three strided streams per array, which cost more than this copy
    (measured 160 us against 70 us for the whole CPA at 10,000 tracks)."""
    p0, p1, p2 = own_p[0], own_p[1], own_p[2]
    w0, w1, w2 = own_v[0], own_v[1], own_v[2]
    r0, r1, rz = scratch[_R0], scratch[_R1], scratch[_RZ]
    v0, v1, vz = scratch[_V0], scratch[_V1], scratch[_VZ]
    for i in range(n):
        r0[i] = pos[i, 0] - p0
        r1[i] = pos[i, 1] - p1
        rz[i] = pos[i, 2] - p2
        v0[i] = vel[i, 0] - w0
        v1[i] = vel[i, 1] - w1
        vz[i] = vel[i, 2] - w2


@_inline
def _cpa_loop(n: int, out: NDArray[np.float64], scratch: NDArray[np.float64], flags: NDArray[np.bool_]) -> None:
    """CPA (detection._gram and detection._cpa per element) of every track into rows _RANGE
    ... _MISS + 2 of ``out`` and ``flags[0]`` (diverging), from the relative rows of
    ``scratch``; also writes its rows _R2, _TQ (the finiteness test's operands).

    Every operand is a unit-stride row and every branch of the body is a select, so LLVM
    vectorises the loop (AVX2: four tracks per instruction, divisions and square roots
    included)."""
    r0a, r1a, rza = scratch[_R0], scratch[_R1], scratch[_RZ]
    v0a, v1a, vza = scratch[_V0], scratch[_V1], scratch[_VZ]
    r2o, tqo = scratch[_R2], scratch[_TQ]
    o_range, o_d, o_h, o_t, o_v = out[_RANGE], out[_D], out[_HCPA], out[_TCPA], out[_VCPA]
    o_m0, o_m1, o_m2 = out[_MISS], out[_MISS + 1], out[_MISS + 2]
    f_div = flags[0]
    for i in range(n):
        r0, r1, rz = r0a[i], r1a[i], rza[i]
        v0, v1, vz = v0a[i], v1a[i], vza[i]
        _, _, _, r2, rv, _, tq = _gram_row(r0, r1, rz, v0, v1, vz)
        r2o[i] = r2
        tqo[i] = tq
        t = _np_max(tq, 0.0)
        m0 = v0 * t + r0
        m1 = v1 * t + r1
        m2 = vz * t + rz
        hm = (0.0 + m0 * m0) + m1 * m1
        o_range[i] = math.sqrt(r2)
        o_d[i] = math.sqrt(m2 * m2 + hm)
        o_h[i] = math.sqrt(hm)
        o_t[i] = t
        o_v[i] = abs(m2)
        o_m0[i] = m0
        o_m1[i] = m1
        o_m2[i] = m2
        f_div[i] = rv > 0.0


@_inline
def _conflict_loop(
    n: int, kind: int, h_ext: float, v_ext: float, t_max: float, inflate: NDArray[np.float64],
    out: NDArray[np.float64], scratch: NDArray[np.float64], flags: NDArray[np.bool_],
) -> None:
    """Entry/exit of every track (rows _ENTRY, _EXIT of ``out``; ``flags[1]`` inside,
    ``flags[2]`` threat) from the relative rows of ``scratch``; ``inflate``: (n,) metres.

    A second pass after :func:`_cpa_loop` rather than the same loop: together they touch 24
    rows, more than LLVM's runtime alias checks allow for, and the fused loop stayed scalar
    (measured: twice the time of the two passes). The Gram terms are recomputed here, the same
    operations on the same operands, so the same bits. ``kind`` is a constant at every call.
    A scalar inflation comes as a filled row (:func:`_filled`): one more stream is cheaper than
    a second specialisation of every loop (compile time)."""
    r0a, r1a, rza = scratch[_R0], scratch[_R1], scratch[_RZ]
    v0a, v1a, vza = scratch[_V0], scratch[_V1], scratch[_VZ]
    o_en, o_ex, f_in, f_thr = out[_ENTRY], out[_EXIT], flags[1], flags[2]
    for i in range(n):
        rz, vz = rza[i], vza[i]
        rh2, vh2, rvh, r2, _, ninv, tq = _gram_row(r0a[i], r1a[i], rz, v0a[i], v1a[i], vz)
        u = inflate[i]
        te, tx, inside, threat = _interval(kind, rz, vz, rh2, vh2, rvh, r2, ninv, tq, h_ext + u, v_ext + u, t_max)
        o_en[i] = te
        o_ex[i] = tx
        f_in[i] = inside
        f_thr[i] = threat


@_jit
def cpa_kernel(
    own_p: NDArray[np.float64], own_v: NDArray[np.float64], pos: NDArray[np.float64],
    vel: NDArray[np.float64], out: NDArray[np.float64], scratch: NDArray[np.float64], flags: NDArray[np.bool_],
) -> bool:
    """detection.closest_approach's arithmetic (eqs 3-6), fused. Arguments as for
    :func:`conflicts_kernel`; ``flags``: (1, n) bool, diverging. Rows _ENTRY and _EXIT of
    ``out`` are left unwritten. Returns False if the finiteness test fails."""
    n = pos.shape[0]
    _relative(n, own_p, own_v, pos, vel, scratch)
    _cpa_loop(n, out, scratch, flags)
    return math.isfinite(_pairwise_sum(scratch[_R2], 0, n) + _pairwise_sum(scratch[_TQ], 0, n))


@_jit
def conflicts_kernel(
    own_p: NDArray[np.float64], own_v: NDArray[np.float64], pos: NDArray[np.float64],
    vel: NDArray[np.float64], kind: int, h_ext: float, v_ext: float, t_max: float,
    inflate: NDArray[np.float64], inflate_all: float, per_track: bool, out: NDArray[np.float64],
    scratch: NDArray[np.float64], flags: NDArray[np.bool_],
) -> bool:
    """detection.detect_conflicts' arithmetic, fused: CPA (eqs 3-6) and entry/exit.

    ``own_p``/``own_v``: (3,); ``pos``/``vel``: (n, 3) NED metres and m/s; ``kind``: a
    ``KIND_*`` code; ``h_ext``/``v_ext``: the volume's extents (m); ``t_max``: look-ahead (s);
    ``inflate``: (n,) metres if ``per_track``, else ignored and ``inflate_all`` (m) used for
    every track. Writes ``out`` ((ROWS, n) float64, the rows named above), ``scratch``
    ((SCRATCH_ROWS, n) float64, contents undefined on entry) and ``flags`` ((3, n) bool:
    diverging, inside, threat). Returns False if the numpy path's finiteness test fails (the
    caller raises); the outputs are then garbage.
    """
    n = pos.shape[0]
    _relative(n, own_p, own_v, pos, vel, scratch)
    _cpa_loop(n, out, scratch, flags)
    u = inflate if per_track else _filled(scratch[_U], inflate_all)
    # One loop per volume kind, the kind a constant in each, so that each loop is branch-free.
    if kind == KIND_SPHERE:
        _conflict_loop(n, KIND_SPHERE, h_ext, v_ext, t_max, u, out, scratch, flags)
    elif kind == KIND_SPHEROID:
        _conflict_loop(n, KIND_SPHEROID, h_ext, v_ext, t_max, u, out, scratch, flags)
    else:
        _conflict_loop(n, KIND_CYLINDER, h_ext, v_ext, t_max, u, out, scratch, flags)
    return math.isfinite(_pairwise_sum(scratch[_R2], 0, n) + _pairwise_sum(scratch[_TQ], 0, n))


@_inline
def _entry_exit_loop(
    m: int, kind: int, h_ext: float, v_ext: float, t_max: NDArray[np.float64], inflate: NDArray[np.float64],
    out: NDArray[np.float64], scratch: NDArray[np.float64],
) -> None:
    """Entry/exit of every element from the relative rows of ``scratch`` into ``out`` (and
    rows _R2, _TQ of ``scratch``); ``t_max`` (s) and ``inflate`` (m): (m,) rows. Vectorised
    as :func:`_cpa_loop` is; ``kind`` is a constant at every call."""
    r0a, r1a, rza = scratch[_R0], scratch[_R1], scratch[_RZ]
    v0a, v1a, vza = scratch[_V0], scratch[_V1], scratch[_VZ]
    r2o, tqo = scratch[_R2], scratch[_TQ]
    o_en, o_ex = out[0], out[1]
    for i in range(m):
        rz, vz = rza[i], vza[i]
        rh2, vh2, rvh, r2, rv, ninv, tq = _gram_row(r0a[i], r1a[i], rz, v0a[i], v1a[i], vz)
        r2o[i] = r2
        tqo[i] = tq
        u = inflate[i]
        te, tx, _, _ = _interval(kind, rz, vz, rh2, vh2, rvh, r2, ninv, tq, h_ext + u, v_ext + u, t_max[i])
        o_en[i] = te
        o_ex[i] = tx


@_jit
def entry_exit_kernel(
    rel_pos: NDArray[np.float64], rel_vel: NDArray[np.float64], by_row: bool, kind: int, h_ext: float,
    v_ext: float, t_max: NDArray[np.float64], t_max_all: float, per_t: bool, inflate: NDArray[np.float64],
    inflate_all: float, per_u: bool, chunk: int, out: NDArray[np.float64], scratch: NDArray[np.float64],
) -> bool:
    """detection._entry_exit_chunks' arithmetic, fused.

    ``rel_pos``/``rel_vel``: metres and m/s, (m, 3) if ``by_row`` else (3, m) component-major;
    ``t_max`` (s) and ``inflate`` (m): (m,) if ``per_t``/``per_u``, else ignored and
    ``t_max_all`` / ``inflate_all`` used for every element. Writes ``out`` ((2, m) float64:
    entry, exit) and ``scratch`` ((SCRATCH_ROWS, m)). Returns False if the numpy path's
    finiteness test (run per ``chunk`` elements, as it does) fails for any chunk; the outputs
    are then garbage.
    """
    m = out.shape[1]
    r0, r1, rz = scratch[_R0], scratch[_R1], scratch[_RZ]
    v0, v1, vz = scratch[_V0], scratch[_V1], scratch[_VZ]
    if by_row:
        for i in range(m):
            r0[i], r1[i], rz[i] = rel_pos[i, 0], rel_pos[i, 1], rel_pos[i, 2]
            v0[i], v1[i], vz[i] = rel_vel[i, 0], rel_vel[i, 1], rel_vel[i, 2]
    else:
        for i in range(m):
            r0[i], r1[i], rz[i] = rel_pos[0, i], rel_pos[1, i], rel_pos[2, i]
            v0[i], v1[i], vz[i] = rel_vel[0, i], rel_vel[1, i], rel_vel[2, i]
    tm = t_max if per_t else _filled(scratch[_TM], t_max_all)
    u = inflate if per_u else _filled(scratch[_U], inflate_all)
    if kind == KIND_SPHERE:
        _entry_exit_loop(m, KIND_SPHERE, h_ext, v_ext, tm, u, out, scratch)
    elif kind == KIND_SPHEROID:
        _entry_exit_loop(m, KIND_SPHEROID, h_ext, v_ext, tm, u, out, scratch)
    else:
        _entry_exit_loop(m, KIND_CYLINDER, h_ext, v_ext, tm, u, out, scratch)
    for lo in range(0, m, chunk):
        k = min(chunk, m - lo)
        if not math.isfinite(_pairwise_sum(scratch[_R2], lo, k) + _pairwise_sum(scratch[_TQ], lo, k)):
            return False
    return True


@_jit
def box_pairs_kernel(
    t0: NDArray[np.float64], dur: NDArray[np.float64], p0: NDArray[np.float64], v: NDArray[np.float64],
    pc: NDArray[np.float64], vc: NDArray[np.float64], e0: NDArray[np.float64], e1: NDArray[np.float64],
    e2: NDArray[np.float64], a0: int, a1: int, out_seg: NDArray[np.int64], out_n: NDArray[np.int64],
) -> int:
    """The planner's box test (companion/planner/clearance.py, ``_near_pairs``) for every pair
    of ``U`` segments and ``N`` tracks: writes the pairs ``(u, n)`` that pass on all three axes,
    in C order of ``(u, n)``, into ``out_seg``/``out_n`` (capacity ``U * N``) and returns how
    many. Segments: ``t0``/``dur`` (U,) s, ``p0``/``v`` (3, U) start and velocity (NED m, m/s);
    tracks ``pc``/``vc`` (3, N) at now; ``e0``/``e1``/``e2`` (N,) the box half-widths per axis
    (m); ``a0``, ``a1``: the horizontal axes in the order to test them (the other axis, 2, is
    tested last; the three tests are ANDed, so the order only changes the speed).

    Per axis, as the numpy path: ``r0 = ((v_n t0) + p_n) - p0``, ``r1 = ((v_n - v_seg) dur) +
    r0``, in: ``min(r0, r1) < e`` and ``max(r0, r1) > -e`` (numpy's NaN-propagating min/max):
    the same operations on the same operands, so exactly the same pairs."""
    U = t0.shape[0]
    N = pc.shape[1]
    q = 0
    for u in range(U):
        t, d = t0[u], dur[u]
        for n in range(N):
            ok = True
            for j in range(3):
                ax = a0 if j == 0 else (a1 if j == 1 else 2)
                e = e0[n] if ax == 0 else (e1[n] if ax == 1 else e2[n])
                vn = vc[ax, n]
                r0 = (vn * t + pc[ax, n]) - p0[ax, u]
                r1 = (vn - v[ax, u]) * d + r0
                if not (_np_min(r0, r1) < e and _np_max(r0, r1) > -e):
                    ok = False
                    break
            if ok:
                out_seg[q] = u
                out_n[q] = n
                q += 1
    return q


def cache_misses() -> int:
    """How many kernel signatures this process compiled rather than loaded from numba's cache
    (0 once the cache is warm); for reports such as ``python -m bench.detect``."""
    return sum(sum(fn.stats.cache_misses.values())
               for fn in (conflicts_kernel, cpa_kernel, entry_exit_kernel, box_pairs_kernel))
