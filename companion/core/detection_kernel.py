"""Compiled (numba) kernels for :mod:`companion.core.detection`: one fused loop per call.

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

Compile cost: the first call in a fresh environment compiles the three kernels: measured 7 s
wall (new process, import of numba included) on the 2-core development VM under load, and
``python -m bench.detect`` (full run) measures it again. ``cache=True`` stores the machine code
under ``__pycache__`` (or numba's user cache directory when that is not writable; it is keyed
by this file, so editing it recompiles), after which a new process imports numba and loads the
kernels in about 0.7 s. :func:`companion.core.detection.warm_up` does either at service
start, so that no live call pays it. Each kernel is compiled for one argument signature (the
callers normalise layouts, dtypes and scalars), so no later call triggers another compilation.

Speed: the loops are scalar (LLVM does not vectorise them: too many output rows for its
runtime alias checks); at 10,000 tracks the cost is bound by the divisions and square roots
(a cylinder needs three and four per track, a sphere one and four): measured about 2.5x
(sphere) and 3.3x (cylinder) the one-dot-product floor.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "KIND_CYLINDER", "KIND_SPHERE", "KIND_SPHEROID", "ROWS", "cache_misses", "conflicts_kernel", "cpa_kernel",
    "entry_exit_kernel",
]

# Volume codes (runtime arguments, so that one compiled kernel serves every volume).
KIND_SPHERE = 0  # sphere, equal margins: one quadratic in the plain 3-D Gram terms
KIND_SPHEROID = 1  # sphere with unequal margins: down axis scaled by a/b, then one quadratic
KIND_CYLINDER = 2  # horizontal disc (quadratic) intersected with the vertical slab (linear)

# Rows of the detection result block, as in detection.py. Every kernel also takes a (2, n)
# ``scratch`` block (the caller may reuse it between calls) for r2 and tq, the operands of the
# finiteness test.
_RANGE, _D, _HCPA, _TCPA, _VCPA, _ENTRY, _EXIT, _MISS = 0, 1, 2, 3, 4, 5, 6, 7
ROWS = 10  # rows of the result block conflicts_kernel and cpa_kernel write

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
    ``ninv``, ``tq``: the 3-D ones after :func:`_inverse_rate`. (``kind`` is the same for
    every element of a call: a perfectly predicted branch. Specialising the loop per kind was
    measured: no faster, and three times the compile time.)"""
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
def _cpa_row(
    i: int, own_p: NDArray[np.float64], own_v: NDArray[np.float64], pos: NDArray[np.float64],
    vel: NDArray[np.float64], out: NDArray[np.float64], scratch: NDArray[np.float64], flags: NDArray[np.bool_],
) -> tuple[float, float, float, float, float, float, float, float]:
    """Track ``i``'s CPA (detection._gram and detection._cpa per element) into column ``i`` of
    ``out`` (rows _RANGE ... _MISS + 2), ``scratch`` (r2, tq) and ``flags[0]`` (diverging).
    Returns ``(rz, vz, rh2, vh2, rvh, r2, ninv, tq)`` for :func:`_interval`."""
    r0 = pos[i, 0] - own_p[0]
    r1 = pos[i, 1] - own_p[1]
    rz = pos[i, 2] - own_p[2]
    v0 = vel[i, 0] - own_v[0]
    v1 = vel[i, 1] - own_v[1]
    vz = vel[i, 2] - own_v[2]
    rh2, vh2, rvh, r2, rv, ninv, tq = _gram_row(r0, r1, rz, v0, v1, vz)
    scratch[0, i] = r2
    scratch[1, i] = tq
    t = _np_max(tq, 0.0)
    m0 = v0 * t + r0
    m1 = v1 * t + r1
    m2 = vz * t + rz
    hm = (0.0 + m0 * m0) + m1 * m1
    out[_RANGE, i] = math.sqrt(r2)
    out[_D, i] = math.sqrt(m2 * m2 + hm)
    out[_HCPA, i] = math.sqrt(hm)
    out[_TCPA, i] = t
    out[_VCPA, i] = abs(m2)
    out[_MISS, i] = m0
    out[_MISS + 1, i] = m1
    out[_MISS + 2, i] = m2
    flags[0, i] = rv > 0.0
    return rz, vz, rh2, vh2, rvh, r2, ninv, tq


@_inline
def _conflict_row(
    i: int, kind: int, own_p: NDArray[np.float64], own_v: NDArray[np.float64], pos: NDArray[np.float64],
    vel: NDArray[np.float64], h_ext: float, v_ext: float, t_max: float, inflate: NDArray[np.float64],
    inflate_all: float, per_track: bool, out: NDArray[np.float64], scratch: NDArray[np.float64],
    flags: NDArray[np.bool_],
) -> None:
    """Track ``i`` of :func:`conflicts_kernel`."""
    rz, vz, rh2, vh2, rvh, r2, ninv, tq = _cpa_row(i, own_p, own_v, pos, vel, out, scratch, flags)
    u = inflate[i] if per_track else inflate_all
    te, tx, inside, threat = _interval(kind, rz, vz, rh2, vh2, rvh, r2, ninv, tq, h_ext + u, v_ext + u, t_max)
    out[_ENTRY, i] = te
    out[_EXIT, i] = tx
    flags[1, i] = inside
    flags[2, i] = threat


@_jit
def cpa_kernel(
    own_p: NDArray[np.float64], own_v: NDArray[np.float64], pos: NDArray[np.float64],
    vel: NDArray[np.float64], out: NDArray[np.float64], scratch: NDArray[np.float64], flags: NDArray[np.bool_],
) -> bool:
    """detection.closest_approach's arithmetic (eqs 3-6), fused. Arguments as for
    :func:`conflicts_kernel`; ``flags``: (1, n) bool, diverging. Rows _ENTRY and _EXIT of
    ``out`` are left unwritten. Returns False if the finiteness test fails."""
    n = pos.shape[0]
    for i in range(n):
        _cpa_row(i, own_p, own_v, pos, vel, out, scratch, flags)
    return math.isfinite(_pairwise_sum(scratch[0], 0, n) + _pairwise_sum(scratch[1], 0, n))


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
    every track. Writes ``out`` ((ROWS, n) float64, the rows named above), ``scratch`` ((2, n)
    float64) and ``flags`` ((3, n) bool: diverging, inside, threat). Returns False if the numpy path's finiteness test fails
    (the caller raises); the outputs are then garbage.
    """
    n = pos.shape[0]
    for i in range(n):
        _conflict_row(i, kind, own_p, own_v, pos, vel, h_ext, v_ext, t_max, inflate, inflate_all, per_track, out,
                      scratch, flags)
    return math.isfinite(_pairwise_sum(scratch[0], 0, n) + _pairwise_sum(scratch[1], 0, n))


@_inline
def _entry_exit_row(
    i: int, kind: int, rel_pos: NDArray[np.float64], rel_vel: NDArray[np.float64], by_row: bool, h_ext: float,
    v_ext: float, t_max: NDArray[np.float64], t_max_all: float, per_t: bool, inflate: NDArray[np.float64],
    inflate_all: float, per_u: bool, out: NDArray[np.float64], scratch: NDArray[np.float64],
) -> None:
    """Element ``i`` of :func:`entry_exit_kernel`."""
    if by_row:
        r0, r1, rz = rel_pos[i, 0], rel_pos[i, 1], rel_pos[i, 2]
        v0, v1, vz = rel_vel[i, 0], rel_vel[i, 1], rel_vel[i, 2]
    else:
        r0, r1, rz = rel_pos[0, i], rel_pos[1, i], rel_pos[2, i]
        v0, v1, vz = rel_vel[0, i], rel_vel[1, i], rel_vel[2, i]
    rh2, vh2, rvh, r2, rv, ninv, tq = _gram_row(r0, r1, rz, v0, v1, vz)
    scratch[0, i] = r2
    scratch[1, i] = tq
    u = inflate[i] if per_u else inflate_all
    tm = t_max[i] if per_t else t_max_all
    te, tx, _, _ = _interval(kind, rz, vz, rh2, vh2, rvh, r2, ninv, tq, h_ext + u, v_ext + u, tm)
    out[0, i] = te
    out[1, i] = tx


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
    entry, exit) and ``scratch`` ((2, m)). Returns False if the numpy path's finiteness test
    (run per ``chunk`` elements, as it does) fails for any chunk; the outputs are then garbage.
    """
    m = out.shape[1]
    for i in range(m):
        _entry_exit_row(i, kind, rel_pos, rel_vel, by_row, h_ext, v_ext, t_max, t_max_all, per_t, inflate, inflate_all,
                        per_u, out, scratch)
    for lo in range(0, m, chunk):
        k = min(chunk, m - lo)
        if not math.isfinite(_pairwise_sum(scratch[0], lo, k) + _pairwise_sum(scratch[1], lo, k)):
            return False
    return True


def cache_misses() -> int:
    """How many kernel signatures this process compiled rather than loaded from numba's cache
    (0 once the cache is warm); for reports such as ``python -m bench.detect``."""
    return sum(sum(fn.stats.cache_misses.values()) for fn in (conflicts_kernel, cpa_kernel, entry_exit_kernel))
