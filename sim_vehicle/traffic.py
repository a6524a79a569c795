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
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from companion.model import TrafficReport
from sim_vehicle.scenario import Scenario, TrafficSpec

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

    @property
    def count(self) -> int:
        return len(self.specs)

    def present(self, t_s: float) -> NDArray[np.bool_]:
        """``(n,)`` mask of targets that exist at ``t_s``."""
        return (self._appear <= t_s) & (t_s < self._disappear)

    def positions_all(self, t_s: float) -> NDArray[np.float64]:
        """``(n, 3)`` NED positions of every target at ``t_s`` (absent ones extrapolated)."""
        return self._p0 + self._v * (t_s - self._appear)[:, None]

    def truth(self, t_s: float) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """True state of the targets present at ``t_s``: ids ``(m,)``, positions ``(m, 3)`` and
        velocities ``(m, 3)`` (NED, metres and metres per second)."""
        mask = self.present(t_s)
        return self.ids[mask], self.positions_all(t_s)[mask], self._v[mask]

    def reports(self, t_prev_s: float, t_s: float, own_pos_ned: NDArray[np.float64] | None = None) -> list[TrafficReport]:
        """Reports due in ``(t_prev_s, t_s]``, in time order. ``own_pos_ned`` (3,) is the vehicle
        position, needed for the radar range gate (None: no radar reports)."""
        out: list[TrafficReport] = []
        surv = self.scenario.surveillance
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
                if not (self._appear[i] <= t_rep < self._disappear[i]):
                    continue
                pos = self._p0[i] + self._v[i] * (t_rep - self._appear[i])
                if spec.sensor == "radar":
                    if own_pos_ned is None or float(np.linalg.norm(pos - own_pos_ned)) > surv.radar_range_m:
                        continue
                rng = np.random.default_rng([surv.seed, i, _SENSOR_CODE[spec.sensor], k])
                u, zn, ze, zd = rng.random(), rng.standard_normal(), rng.standard_normal(), rng.standard_normal()
                if u < surv.dropout_prob:
                    continue
                north = float(pos[0] + surv.position_noise_m * zn)
                east = float(pos[1] + surv.position_noise_m * ze)
                alt = float(-pos[2] + surv.altitude_noise_m * zd)
                v = self._v[i]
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
