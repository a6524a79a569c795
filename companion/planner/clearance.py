"""Check K candidate trajectories against N predicted tracks, in time, vectorised.

Each candidate is a set of straight constant-velocity segments (:class:`Segments`); each track
moves in a straight line from its predicted position (the paper's non-manoeuvring intruder).
For segment ``s`` of candidate ``k`` and track ``n`` the relative motion is

    R(tau) = (p_n + v_n (t0_ks + tau)) - (p0_ks + v_ks tau),  tau in [0, dur_ks]

and :func:`companion.detection.entry_exit_times` on ``(K, S, N)`` gives whether it enters the
safety volume inflated by the track's uncertainty (``inflate_m``, per track).

Cost control: a bounding-box pre-test on each ``(k, s, n)`` (the relative motion's box over the
segment against the volume's box at twice its size) selects the few pairs that can matter; only
those go through the exact entry/exit solve and the clipped closest-approach distance. Pairs
outside the box are at least one volume extent clear, and that figure caps the reported
separation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.detection import SafetyVolume, entry_exit_times
from companion.planner.trajectory import Segments

NEAR_FACTOR = 2.0  # boxes this many volume extents wide are examined exactly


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
    if not (0.0 <= extra_m <= min(volume.horizontal_extent_m, volume.vertical_extent_m)):
        raise ValueError(f"clearance.check: extra_m must be in [0, smallest volume extent], got {extra_m}")
    if N == 0:
        inf = np.full(K, np.inf)
        return Clearance(first_entry_s=inf, min_sep_m=np.full(K, cap), min_margin_m=np.full(K, cap),
                         track_entry_s=np.full((K, 0), np.inf), track_entry_extra_s=np.full((K, 0), np.inf))
    ext_h = NEAR_FACTOR * (volume.horizontal_extent_m + inflate_m)  # (N,)
    ext_v = NEAR_FACTOR * (volume.vertical_extent_m + inflate_m)
    t0 = segs.t0_s[..., None]  # (K, S, 1)
    dur = segs.dur_s[..., None]
    live = segs.dur_s > 0.0
    mask = np.broadcast_to(live[..., None], (K, S, N)).copy()
    # per-axis box test without materialising (K, S, N, 3)
    for ax, ext in ((0, ext_h), (1, ext_h), (2, ext_v)):
        r0 = pos_ned[:, ax] + vel_ned[:, ax] * t0 - segs.pos0_ned[..., ax, None]
        r1 = r0 + (vel_ned[:, ax] - segs.vel_ned[..., ax, None]) * dur
        lo = np.minimum(r0, r1)
        hi = np.maximum(r0, r1)
        mask &= (lo < ext) & (hi > -ext)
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
            # the stricter test is only asked of candidates that pass the plain one within
            # margin_horizon_s (the rest stay "entered" at their plain entry time)
            sel = slice(None)
            if margin_horizon_s is not None:
                ok_k = track_entry.min(axis=1) > margin_horizon_s
                track_entry_extra = np.where(ok_k[:, None], np.inf, track_entry)
                sel = ok_k[kk]
            t_ca = t0p[sel] + np.clip(ts_free[sel], 0.0, durp[sel])
            te_x, _ = entry_exit_times(r[sel], w[sel], volume, durp[sel], infl[sel] + np.minimum(extra_m + extra_growth_mps * t_ca, cap_x))
            np.minimum.at(track_entry_extra, (kk[sel], nn[sel]), t0p[sel] + te_x)
        else:
            track_entry_extra = track_entry
        # separation statistics, optionally only up to margin_horizon_s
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
    return Clearance(
        first_entry_s=track_entry.min(axis=1),
        min_sep_m=min_sep,
        min_margin_m=min_margin,
        track_entry_s=track_entry,
        track_entry_extra_s=track_entry_extra,
    )


__all__ = ["Clearance", "NEAR_FACTOR", "check"]
