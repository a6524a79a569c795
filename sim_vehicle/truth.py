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
_BLOCK_STEPS = 64  # integration steps reduced together (see TruthRecorder._reduce)
_BLOCK_ELEMENTS = 1 << 16  # at most this many (step, target) pairs per block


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
        # Steps not yet reduced into the minima: reducing a block of steps in one go takes the
        # same elementwise operations as one step at a time, in a few numpy calls instead of a
        # dozen per step (the sim's largest single cost). Absent targets stay at +inf.
        self._block = max(1, min(_BLOCK_STEPS, _BLOCK_ELEMENTS // max(n, 1)))
        self._buf_own = np.empty((self._block, 3))
        self._buf_pos = np.full((self._block, n, 3), np.inf)
        self._buf_present = np.zeros((self._block, n), dtype=bool)
        self._buf_t = np.empty(self._block)
        self._buffered = 0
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
            idx = self._index_of(ids) if index is None else index
            b = self._buffered
            self._buf_own[b] = (state.north_m, state.east_m, -state.alt_m)
            self._buf_t[b] = t
            if len(idx) == len(self._ids):
                self._buf_pos[b, idx] = pos_ned
                self._buf_present[b] = True
            else:
                self._buf_present[b] = False
                self._buf_present[b, idx] = True
                self._buf_pos[b, idx] = pos_ned
            self._buffered = b + 1
            if self._buffered == self._block:
                self._reduce()
        if self.keep_rows and t >= self._next_log_t - 1e-9:
            self._append_row(t, state.north_m, state.east_m, state.alt_m, state.speed_mps, state.heading_rad,
                             mission_seq, ids, pos_ned)

    def record_steps(
        self,
        t_s: NDArray[np.float64],
        north_m: NDArray[np.float64],
        east_m: NDArray[np.float64],
        alt_m: float,
        speed_mps: float,
        heading_rad: float,
        mission_seq: int,
        ids: NDArray[np.int64],
        pos_ned: NDArray[np.float64],
        present: NDArray[np.bool_],
        index: NDArray[np.intp] | None = None,
    ) -> None:
        """:meth:`record` for ``(k,)`` consecutive steps at once, flown at one altitude, speed and
        heading: the vehicle at ``north_m``/``east_m`` ``(k,)`` at the times ``t_s`` ``(k,)``, every
        target's true position ``pos_ned`` ``(k, n, 3)`` (all targets, in spec order: ``ids``
        ``(n,)``) and which exist at each step, ``present`` ``(k, n)``. The same minima, path
        length and rows as ``k`` calls of :meth:`record` (the steps go into the same buffer, in
        order)."""
        k = len(t_s)
        if k == 0:
            return
        idx = self._index_of(ids) if index is None else index
        # the path, a step at a time (math.dist's rounding, in the same order)
        last = self._last_pos
        path = self._path_m
        for j in range(k):
            here = (float(north_m[j]), float(east_m[j]), alt_m)
            if last is not None:
                path += math.dist(last, here)
            last = here
        self._path_m = path
        self._last_pos = last
        self.t_s = float(t_s[-1])
        if len(idx):
            rows = np.flatnonzero(present.any(axis=1))  # steps with a target: record skips the others
            j = 0
            while j < len(rows):
                b = self._buffered
                m = min(self._block - b, len(rows) - j)
                r = rows[j:j + m]
                self._buf_own[b:b + m, 0] = north_m[r]
                self._buf_own[b:b + m, 1] = east_m[r]
                self._buf_own[b:b + m, 2] = -alt_m
                self._buf_t[b:b + m] = t_s[r]
                here_present = np.zeros((m, len(self._ids)), dtype=bool)
                here_present[:, idx] = present[r]
                self._buf_present[b:b + m] = here_present
                buf = self._buf_pos[b:b + m]
                buf[:, idx] = np.where(present[r][:, :, None], pos_ned[r], buf[:, idx])
                self._buffered = b + m
                j += m
                if self._buffered == self._block:
                    self._reduce()
        if self.keep_rows:
            for j in range(k):
                t = float(t_s[j])
                if t >= self._next_log_t - 1e-9:
                    here = present[j]
                    self._append_row(t, float(north_m[j]), float(east_m[j]), alt_m, speed_mps, heading_rad,
                                     mission_seq, ids[here], pos_ned[j][here])

    def _append_row(self, t: float, north_m: float, east_m: float, alt_m: float, speed_mps: float,
                    heading_rad: float, mission_seq: int, ids: NDArray[np.int64], pos_ned: NDArray[np.float64]) -> None:
        """One truth log row (the caller has checked that one is due at ``t``)."""
        self._next_log_t += LOG_PERIOD_S
        if self._next_log_t <= t:  # a caller skipped ahead: resynchronise
            self._next_log_t = t + LOG_PERIOD_S
        self.rows.append(
            {
                "t_s": round(t, 3),
                "own": {
                    "north_m": round(north_m, 3),
                    "east_m": round(east_m, 3),
                    "alt_m": round(alt_m, 3),
                    "speed_mps": round(speed_mps, 3),
                    "heading_deg": round(math.degrees(heading_rad) % 360.0, 3),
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

    def _reduce(self) -> None:
        """Fold the buffered steps into the per-target minima, exactly as one step at a time
        would: the first minimum wins (strict ``<``), absent targets never count."""
        m = self._buffered
        if m == 0:
            return
        self._buffered = 0
        present = self._buf_present[:m]
        d = self._buf_pos[:m] - self._buf_own[:m, None, :]
        horiz = np.hypot(d[..., 0], d[..., 1])
        vert = np.abs(d[..., 2])
        dist = np.where(present, np.hypot(horiz, vert), np.inf)
        first = np.argmin(dist, axis=0)  # (n,) the first step at each target's block minimum
        cols = np.arange(dist.shape[1])
        best = dist[first, cols]
        better = best < self._best_d
        if better.any():
            k = cols[better]
            f = first[better]
            self._best_d[k] = best[better]
            self._best_h[k] = horiz[f, k]
            self._best_v[k] = vert[f, k]
            self._best_t[k] = self._buf_t[:m][f]
        if self.vertical_gates_m:
            inside = (vert[None, :, :] <= self._gates_col[:, :, None]) & present[None, :, :]
            gated = np.where(inside, horiz[None, :, :], np.inf).min(axis=1)
            np.minimum(self._best_gated, gated, out=self._best_gated)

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
        self._reduce()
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
        self._reduce()
        finite = self._best_d[np.isfinite(self._best_d)]
        return round(float(finite.min()), 3) if len(finite) else None

    @property
    def path_length_m(self) -> float:
        return self._path_m

    def summary(
        self, *, completed: bool, mission_uploads: int, final_mission: list[dict[str, Any]]
    ) -> dict[str, Any]:
        """The ``--summary`` object (docs/interfaces.md)."""
        self._reduce()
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
