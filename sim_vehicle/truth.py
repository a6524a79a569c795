"""Ground truth: the separation actually achieved, from true positions at every integration step.

:class:`TruthRecorder` is fed every integration step (never the noisy reports) and produces the
``--truth`` JSON-lines rows and the ``--summary`` object of docs/interfaces.md.

Definitions used in the summary:

- ``closest_approach[id]``: the minimum 3-D distance between the vehicle and target ``id`` over
  the steps at which the target existed, with the horizontal and vertical components and the
  time at that minimum. Sampled at the integration rate (50 Hz): at a closing speed of 60 m/s
  the sampled minimum overestimates the continuous one by at most ``(60 * 0.02)^2 / (8 d)``,
  well under a millimetre at the distances that matter.
- ``min_distance_m``: the minimum of those (null without traffic).
- ``path_length_m``: the 3-D length of the flown path.
- ``nominal_path_length_m``: the 3-D length of the scenario's planned route, from the start
  position through the scenario mission's waypoints in order.

Optional (``vertical_gates_m``, default none; the summary is unchanged without it):
``gated_closest_approach`` is a list with one entry per gate ``g``: ``{"vertical_gate_m": g,
"horizontal_m": {id: h}}`` where ``h`` is the smallest horizontal distance to the target over the
steps at which the vertical distance was at most ``g`` (null if never). A cylinder of radius
``r`` and half-height ``g`` (e.g. an NMAC, 152.4 m / 30.5 m) was penetrated exactly when
``h < r``; the 3-D closest approach cannot tell that.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim_vehicle.dynamics import VehicleState
from sim_vehicle.scenario import Scenario

LOG_PERIOD_S = 0.1  # truth log rate: 10 Hz of sim time


def nominal_path_length_m(scenario: Scenario) -> float:
    s = scenario.vehicle.start
    pts = [(s.north_m, s.east_m, s.alt_m)] + [(p.north_m, p.east_m, p.alt_m) for p in scenario.mission]
    return float(sum(math.dist(a, b) for a, b in zip(pts, pts[1:])))


class TruthRecorder:
    """Accumulates truth rows (at :data:`LOG_PERIOD_S`) and per-target closest approaches."""

    def __init__(self, scenario: Scenario, *, keep_rows: bool = True, vertical_gates_m: tuple[float, ...] = ()) -> None:
        self.scenario = scenario
        self.keep_rows = keep_rows
        self.vertical_gates_m = tuple(float(g) for g in vertical_gates_m)
        self.rows: list[dict[str, Any]] = []
        self._next_log_t = 0.0
        # Per-target minima, indexed by position in the sorted id list (vectorised update).
        self._ids = np.unique(np.array([tr.id for tr in scenario.traffic], dtype=np.int64))
        n = len(self._ids)
        self._best_d = np.full(n, np.inf)
        self._best_h = np.full(n, np.nan)
        self._best_v = np.full(n, np.nan)
        self._best_t = np.full(n, np.nan)
        self._best_gated = np.full((len(self.vertical_gates_m), n), np.inf)
        self._gates_col = np.array(self.vertical_gates_m, dtype=float)[:, None]
        self._path_m = 0.0
        self._last_pos: tuple[float, float, float] | None = None
        self.t_s = 0.0

    def record(
        self,
        state: VehicleState,
        mission_seq: int,
        ids: NDArray[np.int64],
        pos_ned: NDArray[np.float64],
        index: NDArray[np.intp] | None = None,
    ) -> None:
        """Feed one integration step: the vehicle state, the current mission seq and the true
        positions ``(m, 3)`` NED of the ``(m,)`` targets present at ``state.t_s``. ``index``:
        the targets' positions in :meth:`index_of` order, if the caller has them (saves the
        lookup on every step; must equal ``index_of(ids)``)."""
        t = state.t_s
        self.t_s = t
        here = (state.north_m, state.east_m, state.alt_m)
        if self._last_pos is not None:
            self._path_m += math.dist(self._last_pos, here)
        self._last_pos = here
        if len(ids):
            own = np.array([state.north_m, state.east_m, -state.alt_m])
            d = pos_ned - own
            horiz = np.hypot(d[:, 0], d[:, 1])
            vert = np.abs(d[:, 2])
            dist = np.hypot(horiz, vert)
            idx = self._index_of(ids) if index is None else index
            better = dist < self._best_d[idx]
            if better.any():
                k = idx[better]
                self._best_d[k] = dist[better]
                self._best_h[k] = horiz[better]
                self._best_v[k] = vert[better]
                self._best_t[k] = t
            if self.vertical_gates_m:
                gated = np.where(vert[None, :] <= self._gates_col, horiz[None, :], np.inf)
                self._best_gated[:, idx] = np.minimum(self._best_gated[:, idx], gated)
        if self.keep_rows and t >= self._next_log_t - 1e-9:
            self._next_log_t += LOG_PERIOD_S
            if self._next_log_t <= t:  # a caller skipped ahead: resynchronise
                self._next_log_t = t + LOG_PERIOD_S
            self.rows.append(
                {
                    "t_s": round(t, 3),
                    "own": {
                        "north_m": round(state.north_m, 3),
                        "east_m": round(state.east_m, 3),
                        "alt_m": round(state.alt_m, 3),
                        "speed_mps": round(state.speed_mps, 3),
                        "heading_deg": round(math.degrees(state.heading_rad) % 360.0, 3),
                    },
                    "traffic": [
                        {
                            "id": int(ids[j]),
                            "north_m": round(float(pos_ned[j, 0]), 3),
                            "east_m": round(float(pos_ned[j, 1]), 3),
                            "alt_m": round(float(-pos_ned[j, 2]), 3),
                        }
                        for j in range(len(ids))
                    ],
                    "mission_seq": int(mission_seq),
                }
            )

    def index_of(self, ids: NDArray[np.int64]) -> NDArray[np.intp]:
        """Positions of ``ids`` in the recorder's per-target arrays (ValueError if unknown)."""
        return self._index_of(np.asarray(ids, dtype=np.int64))

    def _index_of(self, ids: NDArray[np.int64]) -> NDArray[np.intp]:
        idx = np.searchsorted(self._ids, ids)
        if np.any(idx >= len(self._ids)) or np.any(self._ids[np.minimum(idx, len(self._ids) - 1)] != ids):
            raise ValueError(f"unknown traffic id(s) in {ids.tolist()}")
        return idx

    @property
    def closest_approach(self) -> dict[str, dict[str, float]]:
        """Per-target closest approach, keyed by the id as a decimal string (seen targets only)."""
        out: dict[str, dict[str, float]] = {}
        for j, tid in enumerate(self._ids):
            if math.isfinite(self._best_d[j]):
                out[str(int(tid))] = {
                    "distance_m": round(float(self._best_d[j]), 3),
                    "horizontal_m": round(float(self._best_h[j]), 3),
                    "vertical_m": round(float(self._best_v[j]), 3),
                    "t_s": round(float(self._best_t[j]), 3),
                }
        return out

    @property
    def min_distance_m(self) -> float | None:
        finite = self._best_d[np.isfinite(self._best_d)]
        return round(float(finite.min()), 3) if len(finite) else None

    @property
    def path_length_m(self) -> float:
        return self._path_m

    def summary(
        self, *, completed: bool, mission_uploads: int, final_mission: list[dict[str, Any]]
    ) -> dict[str, Any]:
        """The ``--summary`` object (docs/interfaces.md)."""
        out = {
            "scenario": self.scenario.name,
            "sim_time_s": round(self.t_s, 3),
            "completed": bool(completed),
            "min_distance_m": self.min_distance_m,
            "closest_approach": self.closest_approach,
            "mission_uploads": int(mission_uploads),
            "final_mission": final_mission,
            "path_length_m": round(self._path_m, 3),
            "nominal_path_length_m": round(nominal_path_length_m(self.scenario), 3),
        }
        if self.vertical_gates_m:
            out["gated_closest_approach"] = [
                {
                    "vertical_gate_m": g,
                    "horizontal_m": {
                        str(int(tid)): (round(float(self._best_gated[k, j]), 3) if math.isfinite(self._best_gated[k, j]) else None)
                        for j, tid in enumerate(self._ids)
                    },
                }
                for k, g in enumerate(self.vertical_gates_m)
            ]
        return out
