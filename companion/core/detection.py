"""Conflict detection: one ownship against N tracks, pure numpy, no per-track Python loop.

Geometry (paper section IV-A, equations numbered as in the paper):

* ``R = intruder - ownship`` (relative position, NED metres) and ``V = v_intruder - v_own``
  (relative velocity, NED m/s). The relative motion is assumed straight (the paper's
  "intruder will not manoeuvre"): ``R(t) = R + V t``.
* Current range, eq 3: ``CD = |R|``.
* Time of closest approach, eq 4: ``t_Q = -R.V / |V|^2``. The paper prints it without the minus
  sign; with ``R`` = intruder minus ownship and ``V`` its rate the minus is needed for ``t_Q`` to
  be positive on a closing course. ``t_Q < 0`` means the pair is already diverging: the closest
  approach is *now* (``t_cpa_s = 0``, ``diverging = True``). ``V = 0`` also puts the CPA at now.
* Miss vector at ``t_Q``, eq 6: ``R_t = R + V t_Q``; miss distance, eq 5: ``d = |R_t|``.

A conflict is a future entry of ``R(t)`` into the safety volume around the ownship within the
look-ahead, which is *not* the same as ``d < RS`` sampled at ``t_Q``: the CPA may lie beyond the
look-ahead while the entry is inside it, and for a cylinder the CPA point may lie outside the
cylinder while the path clips it. So detection solves for the entry and exit times exactly
(:func:`entry_exit_times`), and the CPA figures are reported alongside for the planner and logs.

Safety volumes (:class:`SafetyVolume`), with ``h`` = horizontal margin, ``v`` = vertical margin and
``u`` = per-track uncertainty (``inflate_m``):

* sphere of radius ``RS``: margins turn it into a spheroid (ellipsoid of revolution) with
  horizontal semi-axis ``RS + h + u`` and vertical semi-axis ``RS + v + u``. With equal margins
  it is the sphere of radius ``RS + h + u``. Entry/exit solve ``|S R(t)| = RS + h + u`` where
  ``S`` scales the down axis by ``(RS + h + u) / (RS + v + u)`` (one quadratic).
* cylinder of horizontal radius ``RS`` and half-height ``H`` (extends ``H`` above and below):
  radius ``RS + h + u`` and half-height ``H + v + u``. Entry/exit intersect the time interval in
  the horizontal disc (a quadratic in t) with the interval in the vertical slab (linear in t);
  zero horizontal or zero vertical relative speed is handled exactly (the interval is then all
  time or empty).

The volume is open: a point exactly on the surface is outside, and a tangent path does not
enter (so for a sphere without margins a straight path enters iff ``d < RS``).

Threat levels (:func:`threat_levels`) follow the time to entry with hysteresis: a level is raised
as soon as ``t_entry <= threshold`` and held until ``t_entry > threshold + hysteresis_s``.

Backends: the numpy code below is always there; the same arithmetic also exists as compiled
numba loops (:mod:`companion.core.detection_kernel`, installed with the ``fast`` extra), which
give the same bits and remove the fixed per-call cost of ~40 numpy calls. ``COMPANION_KERNEL``
(``auto``, the default: numba when importable; ``numpy``; ``numba``) picks the default once per
process (:func:`default_backend`); the public functions take ``backend=`` to choose per call;
:func:`warm_up` compiles or loads the kernels ahead of the first real call. Validation (shapes,
finiteness, the error messages) is the same Python code for both.

Performance (``python -m bench.detect``): every numpy path is whole-array numpy, with no per-track
Python loop. Relative positions and velocities are laid out component-major ``(3, n)``, so each
pass runs over contiguous rows; the Gram terms come from ``einsum`` over those rows; misses
travel through the interval arithmetic as NaN, so the common path needs no masks; the rare
cases (zero relative velocity, non-finite input) are detected by one reduction and patched
vectorised; work arrays come from a per-thread pool; and each result is one allocation.
Below a few hundred tracks the cost is per call, not per track, so the per-call checks use
Python scalars (``math.isfinite`` on three floats or a reduction's result, not a numpy call
each) and the result records are filled without their dataclass ``__init__``.
:func:`entry_exit_rows` is the planner's entry point: inputs already component-major, no
broadcasting or argument checks, the same kernels (so the same bits) as
:func:`entry_exit_times`. (``einsum``'s rounding depends on its operands' layout, e.g. a
C-contiguous ``(3, 1)`` array is reduced differently from a row of a larger block; every path
therefore runs the Gram terms on rows of a (3, m) work block.)
"""

from __future__ import annotations

import functools
import math
import os
import threading
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.core.model import ThreatLevel

if TYPE_CHECKING:  # pragma: no cover - typing only
    from companion.config import SafetyConfig

__all__ = [
    "AlertState",
    "Conflicts",
    "Cpa",
    "SafetyVolume",
    "closest_approach",
    "compiled_box_pairs",
    "detect_conflicts",
    "default_backend",
    "entry_exit_rows",
    "entry_exit_times",
    "resolve_backend",
    "threat_levels",
    "warm_up",
]

_INF = np.inf

# --------------------------------------------------------------------------------------------
# Backend: numpy (always) or the optional compiled kernel (companion/core/detection_kernel.py)

BACKEND_ENV = "COMPANION_KERNEL"
BACKENDS = ("auto", "numpy", "numba")


@functools.cache
def _kernel_module() -> ModuleType | None:
    """``companion.core.detection_kernel`` if numba is importable, else None (imported once)."""
    try:
        from companion.core import detection_kernel
    except ImportError:
        return None
    return detection_kernel


def _unavailable(what: str) -> ImportError:
    return ImportError(f"{what}: numba is not importable; install it (pip install 'daa-companion[fast]') "
                       f"or choose {BACKEND_ENV}=numpy")


def resolve_backend(value: str | None, source: str = BACKEND_ENV) -> str:
    """The backend (``"numpy"`` or ``"numba"``) that the setting ``value`` selects.

    ``None``, ``""`` and ``"auto"``: numba when importable, else numpy. ``"numba"`` raises
    ``ImportError`` when numba is not importable; any other value ``ValueError``. ``source``
    names the setting in those messages (the environment variable, or ``backend=``)."""
    v = "auto" if value is None or value.strip() == "" else value.strip().lower()
    if v not in BACKENDS:
        allowed = ", ".join(repr(b) for b in BACKENDS)
        raise ValueError(f"{source}: must be one of {allowed}, got {value!r}")
    if v == "numpy":
        return "numpy"
    if _kernel_module() is None:
        if v == "numba":
            raise _unavailable(f"{source}=numba")
        return "numpy"
    return "numba"


@functools.cache
def default_backend() -> str:
    """The backend used when a function's ``backend`` is None: ``COMPANION_KERNEL`` (``auto``
    when unset), read on first use and fixed for the life of the process."""
    return resolve_backend(os.environ.get(BACKEND_ENV))


def _kernel(backend: str | None) -> ModuleType | None:
    """The kernel module if ``backend`` (None: :func:`default_backend`) selects numba, else None."""
    if backend is None:
        b = default_backend()
    elif backend == "numpy":
        return None
    else:
        b = resolve_backend(backend, "backend")
    return _kernel_module() if b == "numba" else None


def warm_up(backend: str | None = None) -> str:
    """Make the first real call fast: resolve the backend (raising on a bad ``COMPANION_KERNEL``)
    and, for numba, compile or load from cache every kernel by running each public function
    once on a few tracks, for every volume kind. Returns the backend name. Seconds on a fresh
    install (compilation), a fraction of a second once cached."""
    k = _kernel(backend)
    name = "numpy" if k is None else "numba"
    own = np.zeros(3)
    pos = np.array([[500.0, 0.0, 0.0], [0.0, 10.0, 5.0]])
    vel = np.array([[-20.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    volumes = (
        SafetyVolume(kind="sphere", radius_m=50.0),
        SafetyVolume(kind="sphere", radius_m=50.0, horizontal_margin_m=5.0, vertical_margin_m=2.0),
        SafetyVolume(kind="cylinder", radius_m=50.0, half_height_m=20.0),
    )
    closest_approach(own, own, pos, vel, backend=name)
    for vol in volumes:
        detect_conflicts(own, own, pos, vel, vol, 30.0, backend=name)
        detect_conflicts(own, own, pos, vel, vol, 30.0, np.ones(2), backend=name)
        entry_exit_rows(pos.T.copy(), vel.T.copy(), vol, 30.0, 1.0, backend=name)
        entry_exit_rows(pos.T.copy(), vel.T.copy(), vol, np.full(2, 30.0), np.ones(2), backend=name)
    if k is not None:
        seg, n = np.empty(4, np.intp), np.empty(4, np.intp)
        compiled_box_pairs(np.zeros(2), np.ones(2), np.zeros((3, 2)), np.zeros((3, 2)), pos.T.copy(), vel.T.copy(),
                           (np.ones(2), np.ones(2), np.ones(2)), 0, 1, seg, n, backend=name)
    return name


def compiled_box_pairs(
    t0_s: NDArray[np.float64], dur_s: NDArray[np.float64], p0_ned: NDArray[np.float64], v_ned: NDArray[np.float64],
    pos_ned: NDArray[np.float64], vel_ned: NDArray[np.float64], ext_m: tuple[NDArray[np.float64], ...], a0: int, a1: int,
    out_seg: NDArray[np.intp], out_n: NDArray[np.intp], *, backend: str | None = None,
) -> int | None:
    """The planner's segment/track box test on the compiled backend, or None when the backend
    (``backend``, None: :func:`default_backend`) is numpy (the caller then runs its own numpy
    form, which selects exactly the same pairs). Segments: ``t0_s``, ``dur_s`` (U,); start
    ``p0_ned`` and velocity ``v_ned`` (3, U). Tracks: ``pos_ned``, ``vel_ned`` (3, N) at now;
    ``ext_m`` three (N,) half-widths (m); ``a0``, ``a1`` the horizontal axes in test order.
    Writes the passing pairs in C order of (segment, track) into ``out_seg``/``out_n`` (int,
    capacity ``U * N``) and returns their count. Inputs are not validated (a hot path of the
    planner's own, whose arrays it builds)."""
    k = _kernel(backend)
    if k is None:
        return None
    e0, e1, e2 = (_c_array(np.asarray(e, dtype=np.float64)) for e in ext_m)
    return int(k.box_pairs_kernel(_c_array(t0_s), _c_array(dur_s), _c_array(p0_ned), _c_array(v_ned), _c_array(pos_ned),
                                  _c_array(vel_ned), e0, e1, e2, int(a0), int(a1), out_seg, out_n))


def _c_array(a: NDArray) -> NDArray:
    """``a`` itself if C-contiguous, aligned and writeable, else a copy that is: the kernels are
    compiled for that one layout, and any other would trigger a compilation mid-flight."""
    return a if a.flags.carray else np.array(a, order="C")


# --------------------------------------------------------------------------------------------
# Safety volume


@dataclass(frozen=True, kw_only=True)
class SafetyVolume:
    """The protected volume around the ownship, centred on it.

    ``kind``: ``"sphere"`` (radius ``radius_m``) or ``"cylinder"`` (horizontal radius
    ``radius_m``, extending ``half_height_m`` above and below). ``horizontal_margin_m`` and
    ``vertical_margin_m`` are sensor-error gaps added to the horizontal and vertical extents;
    for a sphere with unequal margins the volume becomes a spheroid (see the module docstring).
    All metres.
    """

    kind: Literal["sphere", "cylinder"]
    radius_m: float
    half_height_m: float = 0.0
    horizontal_margin_m: float = 0.0
    vertical_margin_m: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("sphere", "cylinder"):
            raise ValueError(f"SafetyVolume.kind: must be 'sphere' or 'cylinder', got {self.kind!r}")
        if not (np.isfinite(self.radius_m) and self.radius_m > 0):
            raise ValueError(f"SafetyVolume.radius_m: must be a finite number > 0, got {self.radius_m}")
        if self.kind == "cylinder" and not (np.isfinite(self.half_height_m) and self.half_height_m > 0):
            raise ValueError(
                f"SafetyVolume.half_height_m: must be a finite number > 0 for a cylinder, got {self.half_height_m}"
            )
        for name in ("half_height_m", "horizontal_margin_m", "vertical_margin_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"SafetyVolume.{name}: must be a finite number >= 0, got {v}")

    @classmethod
    def from_config(cls, safety: "SafetyConfig") -> "SafetyVolume":
        """The volume described by the ``safety`` section of the companion configuration."""
        return cls(
            kind=safety.volume,
            radius_m=float(safety.radius_m),
            half_height_m=float(safety.height_m),
            horizontal_margin_m=float(safety.horizontal_margin_m),
            vertical_margin_m=float(safety.vertical_margin_m),
        )

    @classmethod
    def crewed_from_config(cls, safety: "SafetyConfig") -> "SafetyVolume | None":
        """The well-clear volume against crewed traffic (``safety.crewed_volume``, a cylinder,
        with the ``safety`` section's margins), or None when it is disabled."""
        cv = safety.crewed_volume
        if not cv.enabled:
            return None
        return cls(
            kind="cylinder",
            radius_m=float(cv.radius_m),
            half_height_m=float(cv.height_m),
            horizontal_margin_m=float(safety.horizontal_margin_m),
            vertical_margin_m=float(safety.vertical_margin_m),
        )

    @property
    def horizontal_extent_m(self) -> float:
        """How far the volume reaches horizontally from its centre, margin included (metres)."""
        return self.radius_m + self.horizontal_margin_m

    @property
    def vertical_extent_m(self) -> float:
        """How far the volume reaches above (and below) its centre, margin included (metres)."""
        base = self.radius_m if self.kind == "sphere" else self.half_height_m
        return base + self.vertical_margin_m

    @property
    def bounding_radius_m(self) -> float:
        """Radius of the smallest sphere containing the volume (for cheap pre-filters), metres."""
        if self.kind == "sphere":
            return max(self.horizontal_extent_m, self.vertical_extent_m)
        return float(np.hypot(self.horizontal_extent_m, self.vertical_extent_m))

    def contains(self, rel_pos_ned: ArrayLike, inflate_m: ArrayLike = 0.0) -> NDArray[np.bool_]:
        """Whether relative position(s) ``(..., 3)`` lie strictly inside the (inflated) volume.

        Returns a bool array of the leading shape.
        """
        p = _as_vec3(rel_pos_ned, "rel_pos_ned")
        u = np.asarray(inflate_m, dtype=np.float64)
        a = self.horizontal_extent_m + u
        b = self.vertical_extent_m + u
        rh2 = p[..., 0] * p[..., 0] + p[..., 1] * p[..., 1]
        if self.kind == "sphere":
            z = p[..., 2] * (a / b)
            return rh2 + z * z < a * a
        return (rh2 < a * a) & (np.abs(p[..., 2]) < b)


# --------------------------------------------------------------------------------------------
# Helpers


def _as_vec3(a: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"{name}: must have a last axis of length 3, got shape {arr.shape}")
    return arr


def _as_tracks(a: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == 0:
        arr = arr.reshape(0, 3)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: must have shape (n, 3), got {arr.shape}")
    return arr


def _as_own(a: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f"{name}: must have shape (3,), got {arr.shape}")
    x, y, z = arr.tolist()  # three Python floats: cheaper to test than a numpy reduction
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name}: must be finite, got {arr.tolist()}")
    return arr


def _record(cls: type, **fields: object) -> object:
    """An instance of the frozen dataclass ``cls`` with ``fields`` (all of them), without its
    generated ``__init__``: that one sets each field through ``object.__setattr__`` and cost
    more than the arithmetic at small n. Only for the result records below, whose fields
    need no validation."""
    obj = object.__new__(cls)
    obj.__dict__.update(fields)
    return obj


def _raise_non_finite(arrays: dict[str, NDArray[np.float64]]) -> None:
    """Raise naming the first non-finite input entry (called only once a checksum failed)."""
    for name, arr in arrays.items():
        bad = ~np.isfinite(arr)
        if bad.any():
            idx = np.argwhere(bad)[0]
            where = ", ".join(str(int(i)) for i in idx)
            raise ValueError(f"{name}: non-finite value at index [{where}]")
    raise ValueError("inputs too large: squared distances overflow float64")


# "No relative motion" is decided per element by the arithmetic itself: where -1/|V|^2 (or
# rz * -1/v_z) overflows, the element is treated as not moving; everywhere else the exact
# formulas are used (they stay NaN-free down to that point). No speed threshold, so a track's
# result never depends on the other tracks in the call.

# Work arrays for problems up to this many elements come from a per-thread pool that is reused
# from call to call. Allocating and freeing a few MB of temporaries per call otherwise makes the
# C allocator hand pages back to the OS and fault them in again every time, which cost more than
# the arithmetic (measured: 700 us vs 300 us for 10,000 tracks). Results never alias the pool.
_POOL_MAX = 1 << 15  # elements: at most ~6 MB of work arrays per thread
_CHUNK = _POOL_MAX  # entry_exit_times processes larger problems in chunks of this size
_POOL_FLOATS = 24
_POOL_BOOLS = 4
_local = threading.local()


class _Work:
    """Hands out float64 / bool work arrays of length ``m`` for one call (not re-entrant: one
    ``_Work`` per public call, and nothing returned may alias it)."""

    __slots__ = ("m", "_f", "_b", "_fi", "_bi")

    def __init__(self, m: int) -> None:
        self.m = m
        self._fi = 0
        self._bi = 0
        self._f: NDArray[np.float64] | None = None
        self._b: NDArray[np.bool_] | None = None
        if m <= _POOL_MAX:
            pool = getattr(_local, "pool", None)
            if pool is None or pool[0].shape[1] < m:
                cap = max(m, 1024, 0 if pool is None else min(2 * pool[0].shape[1], _POOL_MAX))
                pool = (np.empty((_POOL_FLOATS, cap)), np.empty((_POOL_BOOLS, cap), dtype=bool))
                _local.pool = pool
            self._f = pool[0][:, :m]
            self._b = pool[1][:, :m]

    def f(self, rows: int = 0) -> NDArray[np.float64]:
        """A float64 work array of shape ``(m,)``, or ``(rows, m)`` when ``rows`` > 0."""
        i = self._fi
        if rows:
            self._fi = i + rows
            if self._f is None or i + rows > _POOL_FLOATS:
                return np.empty((rows, self.m))
            return self._f[i : i + rows]
        self._fi = i + 1
        if self._f is None or i >= _POOL_FLOATS:
            return np.empty(self.m)
        return self._f[i]

    def b(self) -> NDArray[np.bool_]:
        """A bool work array of shape ``(m,)``."""
        i = self._bi
        self._bi = i + 1
        if self._b is None or i >= _POOL_BOOLS:
            return np.empty(self.m, dtype=bool)
        return self._b[i]


class _Gram:
    """Squared norms and dot products of ``(3, m)`` relative arrays (``h`` = horizontal part,
    None unless asked for) and eq 4's ingredients ``ninv = -1/|V|^2``, ``tq = -R.V/|V|^2``."""

    __slots__ = ("r2", "v2", "rv", "ninv", "tq", "rh2", "vh2", "rvh")

    def __init__(self, r2, v2, rv, ninv, tq, rh2, vh2, rvh) -> None:  # type: ignore[no-untyped-def]
        self.r2, self.v2, self.rv, self.ninv, self.tq = r2, v2, rv, ninv, tq
        self.rh2, self.vh2, self.rvh = rh2, vh2, rvh


def _inverse_rate(
    w: _Work, v2: NDArray[np.float64], rv: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(ninv, tq)``: ``-1/|V|^2`` and ``-R.V/|V|^2`` (eq 4, not yet clipped at 0).

    Where there is no relative motion ``ninv = -inf`` and ``tq = 0``; with those the interval
    arithmetic yields "inside all the time" (``c < 0``) or NaN (outside) without a special case.
    Non-finite inputs leave a non-finite ``tq`` (callers check it once).
    """
    ninv = np.divide(-1.0, v2, out=w.f())
    tq = np.multiply(rv, ninv, out=w.f())
    # One reduction is the cheap common-case test: tq is all finite unless some |V|^2 is 0
    # (then -1/|V|^2 = -inf and tq = NaN) or an input is not finite.
    if not math.isfinite(np.add.reduce(tq)):
        still = np.isinf(ninv)
        tq[still] = 0.0
        ninv[still] = -_INF
    return ninv, tq


def _gram(w: _Work, r: NDArray[np.float64], v: NDArray[np.float64], horizontal: bool) -> _Gram:
    if horizontal:
        rh, vh = r[:2], v[:2]
        rh2 = np.einsum("ij,ij->j", rh, rh, out=w.f())
        vh2 = np.einsum("ij,ij->j", vh, vh, out=w.f())
        rvh = np.einsum("ij,ij->j", rh, vh, out=w.f())
        rz, vz = r[2], v[2]
        r2 = np.multiply(rz, rz, out=w.f())
        r2 += rh2
        v2 = np.multiply(vz, vz, out=w.f())
        v2 += vh2
        rv = np.multiply(rz, vz, out=w.f())
        rv += rvh
    else:
        r2 = np.einsum("ij,ij->j", r, r, out=w.f())
        v2 = np.einsum("ij,ij->j", v, v, out=w.f())
        rv = np.einsum("ij,ij->j", r, v, out=w.f())
        rh2 = vh2 = rvh = None
    ninv, tq = _inverse_rate(w, v2, rv)
    return _Gram(r2, v2, rv, ninv, tq, rh2, vh2, rvh)


def _needs_horizontal(volume: SafetyVolume) -> bool:
    """Whether the interval code needs the horizontal Gram terms (cylinder or spheroid)."""
    return volume.kind == "cylinder" or volume.horizontal_margin_m != volume.vertical_margin_m


def _intervals(
    w: _Work,
    r: NDArray[np.float64],
    v: NDArray[np.float64],
    g: _Gram,
    volume: SafetyVolume,
    t_max: NDArray[np.float64] | float,
    inflate: NDArray[np.float64] | float,
    t_entry: NDArray[np.float64],
    t_exit: NDArray[np.float64],
    inside: NDArray[np.bool_],
    threat: NDArray[np.bool_],
) -> None:
    """Entry/exit of ``r + v t`` (``(3, m)``) in the volume within ``[0, t_max]``, written into
    ``t_entry``, ``t_exit``, ``inside`` (now) and ``threat`` (all ``(m,)``).

    Misses are carried as NaN through the interval arithmetic (NaN fails every comparison, which
    is what "no interval" needs, at no extra cost) and become the ``+inf/-inf`` sentinels at the
    end. Must run under ``np.errstate(invalid="ignore", divide="ignore", over="ignore")``.
    """
    a = volume.horizontal_extent_m + inflate
    b = volume.vertical_extent_m + inflate
    rz, vz = r[2], v[2]
    if volume.kind == "sphere":
        if volume.horizontal_margin_m == volume.vertical_margin_m:
            r2, ninv, tq = g.r2, g.ninv, g.tq
        else:
            # Spheroid: scale the down axis by a/b, which makes it a sphere of radius a.
            assert g.rh2 is not None and g.vh2 is not None and g.rvh is not None
            k = a / b
            zr = np.multiply(rz, k, out=w.f())
            zv = np.multiply(vz, k, out=w.f())
            r2 = np.multiply(zr, zr, out=w.f())
            r2 += g.rh2
            v2 = np.multiply(zv, zv, out=w.f())
            v2 += g.vh2
            rv = np.multiply(zr, zv, out=zr)
            rv += g.rvh
            ninv, tq = _inverse_rate(w, v2, rv)
        c = np.subtract(r2, a * a, out=w.f())
        np.less(c, 0.0, out=inside)
    else:
        assert g.rh2 is not None and g.vh2 is not None and g.rvh is not None
        c = np.subtract(g.rh2, a * a, out=w.f())
        ninv, tq = _inverse_rate(w, g.vh2, g.rvh)
    # Roots tq -+ sqrt(tq^2 - c/|V|^2) of |R + V t|^2 = a^2 (NaN where the path misses).
    half = np.multiply(tq, tq, out=w.f())
    cn = np.multiply(c, ninv, out=ninv)
    half += cn
    np.sqrt(half, out=half)
    np.subtract(tq, half, out=t_entry)
    np.add(tq, half, out=t_exit)
    if volume.kind == "cylinder":
        # Vertical slab |rz + vz t| < b: centre time -rz/vz, half-width b/|vz|.
        ninv_z = np.divide(-1.0, vz, out=w.f())
        tc = np.multiply(rz, ninv_z, out=w.f())
        hw = np.abs(ninv_z, out=ninv_z)
        hw *= b
        # tc is all finite unless some v_z is 0 (tc = rz * -inf): one reduction tests that.
        if not math.isfinite(np.add.reduce(tc)):
            still = ~np.isfinite(tc)
            b_still = b[still] if np.ndim(b) else b
            tc[still] = 0.0
            hw[still] = np.where(np.abs(rz[still]) < b_still, _INF, np.nan)
        z1 = np.subtract(tc, hw, out=w.f())
        np.maximum(t_entry, z1, out=t_entry)  # np.maximum/minimum propagate NaN (a miss)
        hw += tc
        np.minimum(t_exit, hw, out=t_exit)
        # Inside now iff now lies in both open intervals (NaN, a miss, fails both tests).
        np.less(t_entry, 0.0, out=inside)
        inside &= np.greater(t_exit, 0.0, out=w.b())
    np.maximum(t_entry, 0.0, out=t_entry)
    np.minimum(t_exit, t_max, out=t_exit)
    # Strict: a tangent, or a touch exactly at the end of the window, is not an entry; being
    # inside now always is (t_max may be 0).
    np.less(t_entry, t_exit, out=threat)
    threat |= inside
    no = np.logical_not(threat, out=w.b())
    np.putmask(t_entry, no, _INF)
    np.putmask(t_exit, no, -_INF)


def entry_exit_times(
    rel_pos_ned: ArrayLike,
    rel_vel_ned: ArrayLike,
    volume: SafetyVolume,
    t_max_s: ArrayLike,
    inflate_m: ArrayLike = 0.0,
    *,
    backend: str | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Entry and exit times of the straight relative motion ``R + V t`` in the safety volume.

    ``rel_pos_ned``, ``rel_vel_ned``: intruder minus ownship, NED metres and m/s, shape
    ``(..., 3)`` with any broadcastable leading shapes (e.g. ``(K, S, N, 3)`` against
    ``(1, 1, N, 3)``). ``t_max_s`` (seconds, >= 0, may be +inf) and ``inflate_m`` (per-track
    uncertainty added to both the horizontal and the vertical extent, metres, >= 0) broadcast to
    the leading shape.

    Returns ``(t_entry_s, t_exit_s)``, float64 arrays of the broadcast leading shape: the time
    inside the volume clipped to ``[0, t_max_s]``; ``t_entry_s = 0`` when already inside;
    ``t_entry_s = +inf`` and ``t_exit_s = -inf`` when the motion is not inside the volume at any
    time in ``[0, t_max_s]`` (never NaN). Non-finite positions/velocities raise ``ValueError``.
    ``backend``: ``"numpy"``, ``"numba"`` or None (:func:`default_backend`); same results.
    """
    kernel = _kernel(backend)
    p = _as_vec3(rel_pos_ned, "rel_pos_ned")
    v = _as_vec3(rel_vel_ned, "rel_vel_ned")
    t_max = np.asarray(t_max_s, dtype=np.float64)
    inflate = np.asarray(inflate_m, dtype=np.float64)
    if not (t_max >= 0).all():  # also rejects NaN; +inf is allowed (an unbounded window)
        raise ValueError("t_max_s: must be >= 0 (and not NaN)")
    if not (np.isfinite(inflate).all() and (inflate >= 0).all()):
        raise ValueError("inflate_m: must be finite and >= 0")
    shape = np.broadcast_shapes(p.shape[:-1], v.shape[:-1], t_max.shape, inflate.shape)
    m = int(np.prod(shape))
    named = {"rel_pos_ned": p, "rel_vel_ned": v}
    if kernel is not None:
        # (m, 3) rows straight from the caller's arrays when they need no broadcasting
        t_e, t_x = _entry_exit_compiled(
            kernel, _flat(p, shape + (3,), (m, 3)), _flat(v, shape + (3,), (m, 3)), True, volume,
            float(t_max) if t_max.ndim == 0 else _flat(t_max, shape, (m,)),
            float(inflate) if inflate.ndim == 0 else _flat(inflate, shape, (m,)), named,
        )
        return t_e.reshape(shape), t_x.reshape(shape)
    pm = np.broadcast_to(p, shape + (3,)).reshape(m, 3)
    vm = np.broadcast_to(v, shape + (3,)).reshape(m, 3)
    tm = None if t_max.ndim == 0 else np.broadcast_to(t_max, shape).reshape(m)
    um = None if inflate.ndim == 0 else np.broadcast_to(inflate, shape).reshape(m)
    t_e, t_x = _entry_exit_chunks(pm.T, vm.T, volume, float(t_max) if tm is None else tm,
                                  float(inflate) if um is None else um, named, None)
    return t_e.reshape(shape), t_x.reshape(shape)


def entry_exit_rows(
    rel_pos: NDArray[np.float64],
    rel_vel: NDArray[np.float64],
    volume: SafetyVolume,
    t_max_s: NDArray[np.float64] | float,
    inflate_m: NDArray[np.float64] | float,
    *,
    backend: str | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`entry_exit_times` for inputs already laid out component-major, for hot callers.

    ``rel_pos``, ``rel_vel``: float64 ``(3, m)`` (rows north, east, down; metres and m/s,
    intruder minus ownship), any strides. ``t_max_s`` (seconds) and ``inflate_m``
    (metres): float64 ``(m,)`` arrays or floats that the caller guarantees valid (``t_max_s >=
    0``, not NaN; ``inflate_m`` finite and ``>= 0``): these are not re-checked here, which is the
    point (the planner's clearance check builds them so). Non-finite positions or velocities
    still raise ``ValueError``. Returns ``(t_entry_s, t_exit_s)``, ``(m,)`` each, bit-identical
    to what :func:`entry_exit_times` returns for the same values (same kernels, same order).
    ``backend`` as for :func:`entry_exit_times`.
    """
    return _entry_exit_chunks(rel_pos, rel_vel, volume, t_max_s, inflate_m, {"rel_pos": rel_pos, "rel_vel": rel_vel},
                              _kernel(backend))


def _entry_exit_chunks(
    rel_pos: NDArray[np.float64],
    rel_vel: NDArray[np.float64],
    volume: SafetyVolume,
    t_max_s: NDArray[np.float64] | float,
    inflate_m: NDArray[np.float64] | float,
    named: dict[str, NDArray[np.float64]],
    kernel: ModuleType | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The kernel of :func:`entry_exit_times` and :func:`entry_exit_rows`: ``(3, m)`` inputs
    (any strides), ``t_max_s``/``inflate_m`` floats or ``(m,)``, already checked; ``named``:
    the caller's arguments, to name in the error if a position or velocity is not finite;
    ``kernel``: the compiled kernel module, or None for numpy."""
    if kernel is not None:
        return _entry_exit_compiled(kernel, rel_pos, rel_vel, False, volume, t_max_s, inflate_m, named)
    m = rel_pos.shape[1]
    horizontal = _needs_horizontal(volume)
    vector_t = np.ndim(t_max_s) != 0
    vector_u = np.ndim(inflate_m) != 0
    out = np.empty((2, m))
    # Large problems (the planner's K x S x N) run in pooled chunks: elementwise maths, so the
    # result is identical, and the work arrays are reused instead of faulted in afresh.
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for lo in range(0, m, _CHUNK):
            hi = min(m, lo + _CHUNK)
            w = _Work(hi - lo)
            # Component-major (3, k) copies into pooled rows: every later operation runs on
            # contiguous rows, and einsum picks its kernel, and so its rounding, by the
            # operands' layout (a C-contiguous (3, 1) operand is reduced differently from a row
            # of a larger block), so both callers get the same bits for the same values.
            r = w.f(3)
            vv = w.f(3)
            np.copyto(r, rel_pos[:, lo:hi])
            np.copyto(vv, rel_vel[:, lo:hi])
            g = _gram(w, r, vv, horizontal)
            if not math.isfinite(np.add.reduce(g.r2) + np.add.reduce(g.tq)):
                _raise_non_finite(named)
            _intervals(
                w, r, vv, g, volume,
                t_max_s[lo:hi] if vector_t else float(t_max_s),  # type: ignore[index]
                inflate_m[lo:hi] if vector_u else float(inflate_m),  # type: ignore[index]
                out[0, lo:hi], out[1, lo:hi], w.b(), w.b(),
            )
    return out[0], out[1]


def _entry_exit_compiled(
    kernel: ModuleType,
    rel_pos: NDArray[np.float64],
    rel_vel: NDArray[np.float64],
    by_row: bool,
    volume: SafetyVolume,
    t_max_s: NDArray[np.float64] | float,
    inflate_m: NDArray[np.float64] | float,
    named: dict[str, NDArray[np.float64]],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_entry_exit_chunks` on the compiled kernel (same bits). ``rel_pos``/``rel_vel``:
    ``(m, 3)`` if ``by_row``, else ``(3, m)``; the other arguments as there."""
    m = rel_pos.shape[0 if by_row else 1]
    per_t = np.ndim(t_max_s) != 0
    per_u = np.ndim(inflate_m) != 0
    out = np.empty((2, m))
    ok = kernel.entry_exit_kernel(
        _c_array(rel_pos), _c_array(rel_vel), by_row, _kind_code(kernel, volume),
        float(volume.horizontal_extent_m), float(volume.vertical_extent_m),
        _c_array(t_max_s) if per_t else _NO_ARRAY, 0.0 if per_t else float(t_max_s), per_t,  # type: ignore[arg-type]
        _c_array(inflate_m) if per_u else _NO_ARRAY, 0.0 if per_u else float(inflate_m), per_u,  # type: ignore[arg-type]
        _CHUNK, out, _kernel_scratch(kernel, m),
    )
    if not ok:
        _raise_non_finite(named)
    return out[0], out[1]


def _flat(a: NDArray[np.float64], full: tuple[int, ...], flat: tuple[int, ...]) -> NDArray[np.float64]:
    """``a`` broadcast to shape ``full`` and reshaped to ``flat``: a view of ``a`` when no
    broadcasting is needed (so no copy, and not read-only as broadcast views are), else a copy."""
    if a.shape == full:
        return a.reshape(flat)
    return np.broadcast_to(a, full).reshape(flat)


# The kernels' scratch block (the relative rows and the finiteness test's operands; see
# detection_kernel.SCRATCH_ROWS) comes from a per-thread buffer reused from call to call, for
# the reason given at _POOL_MAX; problems above this many elements get a fresh one. Never part
# of a result.
_KERNEL_SCRATCH_MAX = 1 << 18


def _kernel_scratch(kernel: ModuleType, m: int) -> NDArray[np.float64]:
    """A C-contiguous ``(kernel.SCRATCH_ROWS, m)`` float64 work block for one kernel call
    (contents undefined)."""
    rows = int(kernel.SCRATCH_ROWS)
    if m > _KERNEL_SCRATCH_MAX:
        return np.empty((rows, m))
    buf = getattr(_local, "kernel_scratch", None)
    if buf is None or buf.shape[0] < rows * m:
        grown = 0 if buf is None else min(2 * buf.shape[0], rows * _KERNEL_SCRATCH_MAX)
        buf = np.empty(max(rows * m, rows * 1024, grown))
        _local.kernel_scratch = buf
    return buf[: rows * m].reshape(rows, m)


# Stand-in for a per-element argument given as one number (the kernel then reads the number and
# never this). Writeable like the real arguments: a read-only array is another numba type, so
# it would compile a second specialisation.
_NO_ARRAY = np.zeros(1)


def _kind_code(kernel: ModuleType, volume: SafetyVolume) -> int:
    """The kernel's code for ``volume``: sphere, spheroid (unequal margins) or cylinder."""
    if volume.kind == "cylinder":
        return int(kernel.KIND_CYLINDER)
    return int(kernel.KIND_SPHERE if volume.horizontal_margin_m == volume.vertical_margin_m else kernel.KIND_SPHEROID)


# --------------------------------------------------------------------------------------------
# Closest point of approach


@dataclass(frozen=True, kw_only=True)
class Cpa:
    """Closest point of approach of each track, all arrays of shape ``(n,)`` unless stated.

    ``range_m``: current range |R| (eq 3). ``t_cpa_s``: time to the CPA from now, >= 0 (eq 4;
    0 when diverging or at zero relative velocity). ``miss_ned``: ``(n, 3)`` relative position
    (intruder minus ownship) at the CPA, NED metres (eq 6; a read-only-by-convention view that
    may not be C-contiguous). ``d_cpa_m``: its length (eq 5). ``horizontal_cpa_m`` /
    ``vertical_cpa_m``: its horizontal length and the absolute value of its vertical component.
    ``diverging``: bool, the range is already increasing (``R.V > 0``).
    """

    range_m: NDArray[np.float64]
    t_cpa_s: NDArray[np.float64]
    d_cpa_m: NDArray[np.float64]
    miss_ned: NDArray[np.float64]
    horizontal_cpa_m: NDArray[np.float64]
    vertical_cpa_m: NDArray[np.float64]
    diverging: NDArray[np.bool_]

    def __len__(self) -> int:
        return int(self.range_m.shape[0])


def _validate(
    own_pos_ned: ArrayLike, own_vel_ned: ArrayLike, pos_ned: ArrayLike, vel_ned: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Check shapes and the ownship's finiteness (both backends); return float64 ``(own_p,
    own_v, pos, vel)``: ``(3,)``, ``(3,)``, ``(n, 3)``, ``(n, 3)``."""
    own_p = _as_own(own_pos_ned, "own_pos_ned")
    own_v = _as_own(own_vel_ned, "own_vel_ned")
    pos = _as_tracks(pos_ned, "pos_ned")
    vel = _as_tracks(vel_ned, "vel_ned")
    if pos.shape != vel.shape:
        raise ValueError(f"pos_ned and vel_ned must have the same shape, got {pos.shape} and {vel.shape}")
    return own_p, own_v, pos, vel


def _relative(
    own_p: NDArray[np.float64], own_v: NDArray[np.float64], pos: NDArray[np.float64], vel: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], _Work]:
    """The numpy path's ``(R, V, work)``: ``R``, ``V`` as ``(3, n)`` work arrays."""
    w = _Work(pos.shape[0])
    r = w.f(3)
    v = w.f(3)
    np.subtract(pos.T, own_p[:, None], out=r)
    np.subtract(vel.T, own_v[:, None], out=v)
    return r, v, w


# Rows of the one float block holding a result's arrays (one allocation per call, see _Work).
# _RANGE, _D and _HCPA are adjacent so that one sqrt call serves all three.
_RANGE, _D, _HCPA, _TCPA, _VCPA, _ENTRY, _EXIT, _MISS = 0, 1, 2, 3, 4, 5, 6, 7


def _cpa(
    w: _Work, r: NDArray[np.float64], v: NDArray[np.float64], pos: NDArray[np.float64],
    vel: NDArray[np.float64], horizontal: bool, out: NDArray[np.float64], diverging: NDArray[np.bool_],
) -> tuple[Cpa, _Gram]:
    """Eqs 3-6 on ``(3, n)`` relative arrays into rows of ``out``; returns the Gram terms too."""
    g = _gram(w, r, v, horizontal)
    # After _inverse_rate, tq is finite unless an input is (zero motion was patched), and r2
    # catches positions too large to square: one cheap test for the common case.
    if not math.isfinite(np.add.reduce(g.r2) + np.add.reduce(g.tq)):
        _raise_non_finite({"pos_ned": pos, "vel_ned": vel})
    t = np.maximum(g.tq, 0.0, out=out[_TCPA])
    miss = np.multiply(v, t, out=out[_MISS : _MISS + 3])
    miss += r
    mh = miss[:2]
    mz = miss[2]
    hm = np.einsum("ij,ij->j", mh, mh, out=out[_HCPA])
    d = np.multiply(mz, mz, out=out[_D])
    d += hm
    np.copyto(out[_RANGE], g.r2)
    np.sqrt(out[_RANGE : _HCPA + 1], out=out[_RANGE : _HCPA + 1])
    np.greater(g.rv, 0.0, out=diverging)
    cpa: Cpa = _record(  # type: ignore[assignment]
        Cpa,
        range_m=out[_RANGE],
        t_cpa_s=t,
        d_cpa_m=d,
        miss_ned=miss.T,
        horizontal_cpa_m=hm,
        vertical_cpa_m=np.abs(mz, out=out[_VCPA]),
        diverging=diverging,
    )
    return cpa, g


def _cpa_record(out: NDArray[np.float64], diverging: NDArray[np.bool_]) -> Cpa:
    """The :class:`Cpa` whose arrays are the rows of the result block ``out`` (no copies)."""
    return _record(  # type: ignore[return-value]
        Cpa,
        range_m=out[_RANGE],
        t_cpa_s=out[_TCPA],
        d_cpa_m=out[_D],
        miss_ned=out[_MISS : _MISS + 3].T,
        horizontal_cpa_m=out[_HCPA],
        vertical_cpa_m=out[_VCPA],
        diverging=diverging,
    )


def closest_approach(
    own_pos_ned: ArrayLike, own_vel_ned: ArrayLike, pos_ned: ArrayLike, vel_ned: ArrayLike,
    *, backend: str | None = None,
) -> Cpa:
    """CPA of each of ``n`` tracks relative to the ownship (eqs 3-6).

    ``own_pos_ned``, ``own_vel_ned``: shape ``(3,)``, NED metres and m/s. ``pos_ned``,
    ``vel_ned``: shape ``(n, 3)`` (``n`` may be 0). Returns a :class:`Cpa` of ``(n,)`` arrays.
    Non-finite inputs raise ``ValueError`` naming the array and index. ``backend``:
    ``"numpy"``, ``"numba"`` or None (:func:`default_backend`); same results.
    """
    kernel = _kernel(backend)
    own_p, own_v, pos, vel = _validate(own_pos_ned, own_vel_ned, pos_ned, vel_ned)
    n = pos.shape[0]
    if kernel is not None:
        out = np.empty((kernel.ROWS, n))
        flags = np.empty((1, n), dtype=bool)
        if not kernel.cpa_kernel(_c_array(own_p), _c_array(own_v), _c_array(pos), _c_array(vel), out,
                                 _kernel_scratch(kernel, n), flags):
            _raise_non_finite({"pos_ned": pos, "vel_ned": vel})
        return _cpa_record(out, flags[0])
    r, v, w = _relative(own_p, own_v, pos, vel)
    out = np.empty((_MISS + 3, n))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        cpa, _ = _cpa(w, r, v, pos, vel, False, out, np.empty(n, dtype=bool))
    return cpa


# --------------------------------------------------------------------------------------------
# Conflicts


@dataclass(frozen=True, kw_only=True)
class Conflicts:
    """Detection result for ``n`` tracks (arrays of shape ``(n,)``).

    ``t_entry_s`` / ``t_exit_s``: entry into and exit from the (inflated) volume within
    ``[0, lookahead_s]``, seconds from now (``+inf`` / ``-inf`` when no entry in the window).
    ``threat``: enters within the look-ahead (``t_entry_s`` finite). ``inside``: inside the
    (inflated) volume now.
    """

    cpa: Cpa
    t_entry_s: NDArray[np.float64]
    t_exit_s: NDArray[np.float64]
    threat: NDArray[np.bool_]
    inside: NDArray[np.bool_]

    def __len__(self) -> int:
        return int(self.t_entry_s.shape[0])


def detect_conflicts(
    own_pos_ned: ArrayLike,
    own_vel_ned: ArrayLike,
    pos_ned: ArrayLike,
    vel_ned: ArrayLike,
    volume: SafetyVolume,
    lookahead_s: float,
    inflate_m: ArrayLike = 0.0,
    *,
    backend: str | None = None,
) -> Conflicts:
    """CPA and volume entry/exit of ``n`` tracks against the ownship over ``[0, lookahead_s]``.

    ``own_*``: shape ``(3,)``; ``pos_ned``/``vel_ned``: ``(n, 3)`` NED metres and m/s;
    ``inflate_m``: scalar or ``(n,)`` per-track uncertainty (metres) added to the horizontal and
    vertical extents of ``volume``. ``n = 0`` returns empty arrays. Bad shapes or non-finite
    values raise ``ValueError`` naming the argument. ``backend``: ``"numpy"``, ``"numba"`` or
    None (:func:`default_backend`); same results.
    """
    kernel = _kernel(backend)
    lookahead = float(lookahead_s)
    if not (math.isfinite(lookahead) and lookahead >= 0):
        raise ValueError(f"lookahead_s: must be a finite number >= 0, got {lookahead_s}")
    own_p, own_v, pos, vel = _validate(own_pos_ned, own_vel_ned, pos_ned, vel_ned)
    n = pos.shape[0]
    inflate: NDArray[np.float64] | float
    if np.ndim(inflate_m) == 0:
        inflate = float(inflate_m)  # type: ignore[arg-type]
        if not (math.isfinite(inflate) and inflate >= 0):
            raise ValueError(f"inflate_m: must be a finite number >= 0, got {inflate_m}")
    else:
        inflate = np.asarray(inflate_m, dtype=np.float64)
        if inflate.shape != (n,):
            raise ValueError(f"inflate_m: must be a scalar or shape ({n},), got {inflate.shape}")
        if not (np.isfinite(inflate).all() and (inflate >= 0).all()):
            raise ValueError("inflate_m: must be finite and >= 0")
    if kernel is not None:
        return _detect_compiled(kernel, own_p, own_v, pos, vel, volume, lookahead, inflate)
    r, v, w = _relative(own_p, own_v, pos, vel)
    out = np.empty((_MISS + 3, n))
    flags = np.empty((3, n), dtype=bool)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        cpa, g = _cpa(w, r, v, pos, vel, _needs_horizontal(volume), out, flags[0])
        _intervals(w, r, v, g, volume, lookahead, inflate, out[_ENTRY], out[_EXIT], flags[1], flags[2])
    return _record(  # type: ignore[return-value]
        Conflicts, cpa=cpa, t_entry_s=out[_ENTRY], t_exit_s=out[_EXIT], threat=flags[2], inside=flags[1]
    )


def _detect_compiled(
    kernel: ModuleType, own_p: NDArray[np.float64], own_v: NDArray[np.float64], pos: NDArray[np.float64],
    vel: NDArray[np.float64], volume: SafetyVolume, lookahead: float, inflate: NDArray[np.float64] | float,
) -> Conflicts:
    """:func:`detect_conflicts` on the compiled kernel, inputs already validated (same bits)."""
    n = pos.shape[0]
    out = np.empty((kernel.ROWS, n))
    flags = np.empty((3, n), dtype=bool)  # diverging, inside, threat
    per_track = not isinstance(inflate, float)
    ok = kernel.conflicts_kernel(
        _c_array(own_p), _c_array(own_v), _c_array(pos), _c_array(vel), _kind_code(kernel, volume),
        float(volume.horizontal_extent_m), float(volume.vertical_extent_m), lookahead,
        _c_array(inflate) if per_track else _NO_ARRAY, 0.0 if per_track else inflate, per_track,  # type: ignore[arg-type]
        out, _kernel_scratch(kernel, n), flags,
    )
    if not ok:
        _raise_non_finite({"pos_ned": pos, "vel_ned": vel})
    return _record(  # type: ignore[return-value]
        Conflicts, cpa=_cpa_record(out, flags[0]), t_entry_s=out[_ENTRY], t_exit_s=out[_EXIT],
        threat=flags[2], inside=flags[1],
    )


# --------------------------------------------------------------------------------------------
# Threat levels


def threat_levels(
    t_entry_s: ArrayLike,
    threat: ArrayLike,
    previous_levels: ArrayLike | None,
    *,
    advisory_s: float,
    corrective_s: float,
    warning_s: float,
    hysteresis_s: float,
) -> NDArray[np.int8]:
    """Alert level (:class:`companion.core.model.ThreatLevel` values) of each track, ``(n,)`` int8.

    A level ``L`` with threshold ``T_L`` (``warning_s <= corrective_s <= advisory_s``, seconds)
    holds when ``threat & (t_entry <= T_L)``, or when the previous level was ``>= L`` and
    ``threat & (t_entry <= T_L + hysteresis_s)``. The result is the highest level that holds.
    ``previous_levels`` (``(n,)`` ints, aligned with ``t_entry_s``) may be None (all NONE).
    """
    t = np.asarray(t_entry_s, dtype=np.float64)
    thr = np.asarray(threat, dtype=bool)
    if t.ndim != 1 or thr.shape != t.shape:
        raise ValueError(f"t_entry_s and threat must be 1-D of equal length, got {t.shape} and {thr.shape}")
    if not (0 <= warning_s <= corrective_s <= advisory_s):
        raise ValueError(
            "thresholds must satisfy 0 <= warning_s <= corrective_s <= advisory_s, got "
            f"{warning_s}, {corrective_s}, {advisory_s}"
        )
    if not (np.isfinite(hysteresis_s) and hysteresis_s >= 0):
        raise ValueError(f"hysteresis_s: must be a finite number >= 0, got {hysteresis_s}")
    if previous_levels is None:
        prev = np.zeros(t.shape, dtype=np.int8)
    else:
        prev = np.asarray(previous_levels)
        if prev.shape != t.shape:
            raise ValueError(f"previous_levels: must have shape {t.shape}, got {prev.shape}")
    # A non-threat has t_entry = +inf by contract; force it so that a caller's own sentinel
    # (e.g. a large finite number) cannot hold a level.
    t_eff = np.where(thr, t, _INF)
    if np.isnan(t_eff).any():
        raise ValueError("t_entry_s: NaN for a track flagged as a threat")
    levels = np.zeros(t.shape, dtype=np.int8)
    for level, thresh in (
        (ThreatLevel.ADVISORY, advisory_s),
        (ThreatLevel.CORRECTIVE, corrective_s),
        (ThreatLevel.WARNING, warning_s),
    ):
        on = (t_eff <= thresh) | ((prev >= int(level)) & (t_eff <= thresh + hysteresis_s))
        levels[on] = int(level)
    return levels


class AlertState:
    """Per-track alert levels with hysteresis, keyed by track id (pure; no clock).

    ``update`` looks up each id's previous level (vectorised, via sorted id arrays), computes the
    new levels and remembers them; ids absent from an update are forgotten (a track that comes
    back starts from NONE).
    """

    def __init__(self) -> None:
        self._ids: NDArray = np.zeros(0, dtype=np.int64)
        self._levels: NDArray[np.int8] = np.zeros(0, dtype=np.int8)

    def previous(self, ids: ArrayLike) -> NDArray[np.int8]:
        """Remembered level of each id, ``(n,)`` int8 (NONE for unknown ids)."""
        q = np.asarray(ids)
        out = np.zeros(q.shape, dtype=np.int8)
        if self._ids.size == 0 or q.size == 0:
            return out
        pos = np.searchsorted(self._ids, q)
        pos_c = np.minimum(pos, self._ids.size - 1)
        found = self._ids[pos_c] == q
        out[found] = self._levels[pos_c[found]]
        return out

    def update(self, ids: ArrayLike, conflicts: Conflicts, cfg_safety: "SafetyConfig") -> NDArray[np.int8]:
        """New levels ``(n,)`` int8 for tracks ``ids`` (``(n,)``, unique, aligned with
        ``conflicts``) using the thresholds and hysteresis of ``cfg_safety``."""
        q = np.asarray(ids)
        if q.ndim != 1 or q.shape[0] != len(conflicts):
            raise ValueError(f"ids: must have shape ({len(conflicts)},), got {q.shape}")
        order = np.argsort(q, kind="stable")
        sorted_ids = q[order]
        if sorted_ids.size > 1 and (sorted_ids[1:] == sorted_ids[:-1]).any():
            dup = sorted_ids[1:][sorted_ids[1:] == sorted_ids[:-1]][0]
            raise ValueError(f"ids: must be unique, {dup!r} appears more than once")
        levels = threat_levels(
            conflicts.t_entry_s,
            conflicts.threat,
            self.previous(q),
            advisory_s=cfg_safety.advisory_s,
            corrective_s=cfg_safety.corrective_s,
            warning_s=cfg_safety.warning_s,
            hysteresis_s=cfg_safety.hysteresis_s,
        )
        self._ids = sorted_ids
        self._levels = levels[order]
        return levels

    def reset(self) -> None:
        """Forget every track."""
        self._ids = np.zeros(0, dtype=np.int64)
        self._levels = np.zeros(0, dtype=np.int8)
