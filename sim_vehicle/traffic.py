"""Scenario traffic: true trajectories and the (imperfect) surveillance reports about them.

Intruders and obstacles fly straight lines at constant velocity (the paper: intruders do not
manoeuvre). A target exists from ``appear_s`` (a pop-up threat) until ``disappear_s``; its
scenario ``position`` is where it is at ``appear_s``.

Reports. Each ADS-B target reports at ``adsb_rate_hz`` on its own fixed schedule
(``t = phase + k / rate``, the phase spread over targets so that reports do not all bunch on one
step); each radar target is reported at ``radar_rate_hz`` while within ``radar_range_m``
(3-D slant range) of the vehicle. Noise (Gaussian, ``position_noise_m`` per horizontal axis,
``altitude_noise_m`` vertically) and dropout (``dropout_prob`` per report) are drawn from a
generator seeded by ``(seed, target index, sensor, k)``, so a given report is the same whatever
the caller's step size or call pattern: runs repeat exactly.

Radar reports carry position only (``velocity_valid=False``); ADS-B reports carry the true
velocity (ADS-B broadcasts its own GNSS velocity; no velocity noise is modelled).

Optional extensions (scenario fields, absent = the behaviour above):

- ``traffic[].manoeuvres``: piecewise motion. Between manoeuvres a target flies straight at
  constant velocity; during one it turns at a constant rate (constant horizontal speed, exact
  circular arc) and/or holds a given vertical rate. Positions and velocities are exact at any
  time (no integration).
- ``surveillance.latency_s``: a report that falls due at ``t`` (the schedule above) describes
  the target as it was at ``t - latency_s`` and is stamped ``t``: the receiving side stamps a
  report on arrival (ADSB_VEHICLE carries no time of applicability), so the position is stale
  by the latency without anyone knowing it. ``appear_s``/``disappear_s`` apply to the
  measurement time.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from companion.core.model import TrafficReport
from sim_vehicle.scenario import Scenario, TrafficSpec

# One constant-rate piece of a manoeuvring target's motion:
# (t_start_s, pos_ned (3,), horizontal velocity (vn, ve), turn rate rad/s (clockwise), down rate m/s)
_Piece = tuple[float, NDArray[np.float64], tuple[float, float], float, float]

_SENSOR_CODE = {"adsb": 0, "radar": 1}
_EPS_S = 1e-6


class TrafficModel:
    """Pure, seeded traffic for one scenario. Arrays are ``(n,)``/``(n, 3)`` NED in metres."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.specs: tuple[TrafficSpec, ...] = scenario.traffic
        n = len(self.specs)
        self.ids = np.array([t.id for t in self.specs], dtype=np.int64)
        self._p0 = np.array(
            [[t.position.north_m, t.position.east_m, -t.position.alt_m] for t in self.specs], dtype=float
        ).reshape(n, 3)
        self._v = np.array(
            [
                [t.velocity.north_mps, t.velocity.east_mps, -t.velocity.up_mps] for t in self.specs
            ],
            dtype=float,
        ).reshape(n, 3)
        self._appear = np.array([t.appear_s for t in self.specs], dtype=float)
        self._disappear = np.array(
            [t.disappear_s if t.disappear_s is not None else math.inf for t in self.specs], dtype=float
        )
        surv = scenario.surveillance
        self._period = np.array(
            [1.0 / (surv.adsb_rate_hz if t.sensor == "adsb" else surv.radar_rate_hz) for t in self.specs], dtype=float
        )
        # Golden-ratio spread of report phases over one period.
        self._phase = np.array([((i * 0.6180339887) % 1.0) for i in range(n)], dtype=float) * self._period
        # Fast paths (same results): a presence mask that never changes after t = 0, and no
        # random draws when they cannot change a report (no noise, no dropout).
        self._always_present = bool(np.all(self._appear <= 0.0) and np.all(np.isinf(self._disappear)))
        self.all_present = np.ones(n, dtype=bool)  # returned by present() while every target exists
        self._draws_matter = surv.position_noise_m > 0 or surv.altitude_noise_m > 0 or surv.dropout_prob > 0
        self._pieces: dict[int, list[_Piece]] = {
            i: self._build_pieces(i, spec) for i, spec in enumerate(self.specs) if spec.manoeuvres
        }

    def _build_pieces(self, i: int, spec: TrafficSpec) -> list[_Piece]:
        """Constant-rate pieces of target ``i``'s motion from ``appear_s`` on."""
        t = float(self._appear[i])
        pos = self._p0[i].copy()
        vn, ve, vd = (float(x) for x in self._v[i])
        pieces: list[_Piece] = []
        for m in spec.manoeuvres:
            if m.t_s > t:
                pieces.append((t, pos, (vn, ve), 0.0, vd))
                pos, (vn, ve) = _advance(pos, (vn, ve), 0.0, vd, m.t_s - t)
                t = m.t_s
            rate = math.radians(m.turn_rate_dps)
            vd_m = -m.climb_mps if m.climb_mps is not None else vd
            pieces.append((t, pos, (vn, ve), rate, vd_m))
            pos, (vn, ve) = _advance(pos, (vn, ve), rate, vd_m, m.duration_s)
            t = m.t_s + m.duration_s
        pieces.append((t, pos, (vn, ve), 0.0, vd))
        return pieces

    def _state_piecewise(self, i: int, t_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        pieces = self._pieces[i]
        k = len(pieces) - 1
        while k > 0 and pieces[k][0] > t_s:
            k -= 1
        t0, pos, vh, rate, vd = pieces[k]
        p, (vn, ve) = _advance(pos, vh, rate, vd, t_s - t0)
        return p, np.array([vn, ve, vd])

    def state(self, i: int, t_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """True position ``(3,)`` and velocity ``(3,)`` NED of target index ``i`` at ``t_s``."""
        if i in self._pieces:
            return self._state_piecewise(i, t_s)
        return self._p0[i] + self._v[i] * (t_s - self._appear[i]), self._v[i]

    def velocities_all(self, t_s: float) -> NDArray[np.float64]:
        """``(n, 3)`` NED velocities of every target at ``t_s``."""
        if not self._pieces:
            return self._v
        v = self._v.copy()
        for i in self._pieces:
            v[i] = self._state_piecewise(i, t_s)[1]
        return v

    @property
    def count(self) -> int:
        return len(self.specs)

    def present(self, t_s: float) -> NDArray[np.bool_]:
        """``(n,)`` mask of targets that exist at ``t_s``."""
        if self._always_present and t_s >= 0.0:
            return self.all_present
        return (self._appear <= t_s) & (t_s < self._disappear)

    @property
    def piecewise(self) -> bool:
        """Whether any target manoeuvres (its motion is piecewise, not one straight line)."""
        return bool(self._pieces)

    def present_over(self, times_s: NDArray[np.float64]) -> NDArray[np.bool_]:
        """``(K, n)``: :meth:`present` at each of the ``(K,)`` times."""
        t = np.asarray(times_s, dtype=np.float64)
        if self._always_present and bool(np.all(t >= 0.0)):
            return np.ones((len(t), len(self.specs)), dtype=bool)
        return (self._appear[None, :] <= t[:, None]) & (t[:, None] < self._disappear[None, :])

    def positions_all(self, t_s: float) -> NDArray[np.float64]:
        """``(n, 3)`` NED positions of every target at ``t_s`` (absent ones extrapolated)."""
        pos = self._p0 + self._v * (t_s - self._appear)[:, None]
        for i in self._pieces:
            pos[i] = self._state_piecewise(i, t_s)[0]
        return pos

    def positions_over(self, times_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(K, n, 3)`` NED positions of every target at each of the ``(K,)`` times: the motion of
        :meth:`positions_all`, evaluated for many times at once (absent targets extrapolated).
        The same formulas on arrays, so the figures agree with it to rounding."""
        t = np.asarray(times_s, dtype=np.float64)
        pos = self._p0[None, :, :] + self._v[None, :, :] * (t[:, None] - self._appear[None, :])[:, :, None]
        for i, pieces in self._pieces.items():
            starts = np.array([p[0] for p in pieces])
            # the piece in force: the last one started at or before t (the first before any)
            which = np.maximum(np.searchsorted(starts, t, side="right") - 1, 0)
            for j, (t0, p0, (vn, ve), rate, vd) in enumerate(pieces):
                sel = which == j
                if not sel.any():
                    continue
                dt = t[sel] - t0
                if rate == 0.0:
                    dn, de = vn * dt, ve * dt
                else:
                    dn, de = _turn_offset(vn, ve, rate, np.cos(rate * dt), np.sin(rate * dt))
                pos[sel, i, 0] = p0[0] + dn
                pos[sel, i, 1] = p0[1] + de
                pos[sel, i, 2] = p0[2] + vd * dt
        return pos

    def truth(self, t_s: float) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """True state of the targets present at ``t_s``: ids ``(m,)``, positions ``(m, 3)`` and
        velocities ``(m, 3)`` (NED, metres and metres per second)."""
        mask = self.present(t_s)
        return self.ids[mask], self.positions_all(t_s)[mask], self.velocities_all(t_s)[mask]

    def reports(self, t_prev_s: float, t_s: float, own_pos_ned: NDArray[np.float64] | None = None) -> list[TrafficReport]:
        """Reports due in ``(t_prev_s, t_s]``, in time order. ``own_pos_ned`` (3,) is the vehicle
        position, needed for the radar range gate (None: no radar reports)."""
        out: list[TrafficReport] = []
        surv = self.scenario.surveillance
        latency = surv.latency_s
        if t_s <= t_prev_s:
            return out
        for i, spec in enumerate(self.specs):
            period = self._period[i]
            phase = self._phase[i]
            # Due means t_prev < t_rep <= t, both compared with the same tolerance, so that
            # accumulated float error in the caller's clock never reports one twice or skips it.
            k_first = math.floor((t_prev_s + _EPS_S - phase) / period) + 1
            k_last = math.floor((t_s + _EPS_S - phase) / period)
            for k in range(max(k_first, 0), k_last + 1):
                t_rep = phase + k * period
                t_meas = t_rep - latency
                if not (self._appear[i] <= t_meas < self._disappear[i]):
                    continue
                pos, v = self.state(i, t_meas)
                if spec.sensor == "radar":
                    if own_pos_ned is None or float(np.linalg.norm(pos - own_pos_ned)) > surv.radar_range_m:
                        continue
                if self._draws_matter:
                    rng = np.random.default_rng([surv.seed, i, _SENSOR_CODE[spec.sensor], k])
                    u, zn, ze, zd = rng.random(), rng.standard_normal(), rng.standard_normal(), rng.standard_normal()
                    if u < surv.dropout_prob:
                        continue
                    north = float(pos[0] + surv.position_noise_m * zn)
                    east = float(pos[1] + surv.position_noise_m * ze)
                    alt = float(-pos[2] + surv.altitude_noise_m * zd)
                else:
                    north, east, alt = float(pos[0]), float(pos[1]), float(-pos[2])
                is_adsb = spec.sensor == "adsb"
                out.append(
                    TrafficReport(
                        t_s=float(t_rep),
                        source=spec.sensor,
                        track_id=spec.id,
                        north_m=north,
                        east_m=east,
                        alt_m=alt,
                        v_north_mps=float(v[0]) if is_adsb else 0.0,
                        v_east_mps=float(v[1]) if is_adsb else 0.0,
                        v_up_mps=float(-v[2]) if is_adsb else 0.0,
                        velocity_valid=is_adsb,
                        callsign=spec.callsign,
                        emitter_type=spec.adsb_emitter_type if is_adsb else None,
                        # only ADS-B can declare a static obstacle (through its emitter type)
                        stationary=is_adsb and spec.adsb_emitter_type == 19,
                    )
                )
        out.sort(key=lambda r: r.t_s)
        return out


def _advance(
    pos: NDArray[np.float64], v_h: tuple[float, float], rate_rad_s: float, v_down_mps: float, dt_s: float
) -> tuple[NDArray[np.float64], tuple[float, float]]:
    """Position ``(3,)`` NED and horizontal velocity after ``dt_s`` of a constant-rate turn
    (``rate_rad_s`` clockwise, constant speed; 0 = straight) with a constant down rate."""
    vn, ve = v_h
    if rate_rad_s == 0.0:
        return pos + np.array([vn * dt_s, ve * dt_s, v_down_mps * dt_s]), (vn, ve)
    c, s = math.cos(rate_rad_s * dt_s), math.sin(rate_rad_s * dt_s)
    dn, de = _turn_offset(vn, ve, rate_rad_s, c, s)
    return pos + np.array([dn, de, v_down_mps * dt_s]), (vn * c - ve * s, ve * c + vn * s)


def _turn_offset(vn: Any, ve: Any, rate_rad_s: float, c: Any, s: Any) -> tuple[Any, Any]:
    """North and east displacement of a constant-rate turn from horizontal velocity
    ``(vn, ve)``, given ``c, s`` = cos, sin of the angle turned (floats or arrays alike)."""
    # v(t) = R(rate t) v0 with heading measured clockwise from north; integrate exactly.
    return (vn * s - ve * (1.0 - c)) / rate_rad_s, (ve * s + vn * (1.0 - c)) / rate_rad_s
