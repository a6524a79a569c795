"""Fast-time closed loop: the sim vehicle and the companion's core in one process, no sockets.

:func:`run_scenario` flies one scenario with ``sim_vehicle.vehicle_sim.VehicleSim`` (dynamics,
guidance, traffic, ground truth, mission store) and the companion's pure core, exchanging the
same dataclasses the MAVLink path carries:

1. The sim advances in chunks of one planner cycle (``1 / planner.cycle_hz`` seconds of sim
   time, integrated by the sim at its own fixed step).
2. At each cycle the traffic reports that fell due since the last cycle (at the scenario's
   report rates, with their own time stamps) go into the :class:`~companion.core.tracking.Tracker`
   with the ownship state (own-echo rejection); the tracks are predicted to ``now``.
3. The planner decides (``none`` / ``avoid`` / ``keep`` / ``restore``) from the ownship, the
   tracks and the operator's remaining route (:func:`companion.core.splice.route_context`, always
   in the operator's numbering, whatever mission the vehicle is flying; while an avoidance is
   active, the route as it was at the splice, so that the plan's ``rejoin_index`` keeps its
   meaning).
4. ``avoid``: :func:`companion.core.splice.splice_avoidance` builds the mission, ``restore``:
   :func:`companion.core.splice.restore_mission`. Either is applied as an autopilot would see it
   after a mission transfer: after ``transfer_delay_s`` (default 0.3 s, about a 10-item upload
   over a fast link) the sim gets ``set_mission(items)`` and then ``set_current(seq)``
   (ArduPilot semantics: an upload never moves the current index, so it is set explicitly).
   A newer decision made while a transfer is still pending replaces it (the service would abort
   a transfer that has become stale). The delay is a fixed model, not a simulated protocol.
5. The run ends when the vehicle has completed its mission (reached the last item) or at the
   scenario's ``duration_s``.

Strategy ``none`` flies the mission with no avoidance (the paired baseline).

The scenario's vehicle limits replace the config's ``vehicle`` section (type, speeds, bank,
climb/descent, acceptance radius; the altitude floor/ceiling stay the config's) so the planner
plans with the airframe the sim flies.

Events (docs/interfaces.md, JSON-able dicts): ``threat`` (a track's threat level rose),
``manoeuvre`` (a new or changed plan: track ids, t_cpa_s, d_cpa_m, manoeuvre, new waypoints,
distance and time to the first one, rate of turn, manoeuvre time), ``upload`` (the spliced
mission took effect), ``restore`` (the operator's mission took effect again), ``clear`` (threat
level back to none).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.core.avoidance import AvoidanceCore, CycleResult, MissionChange
from companion.config import CompanionConfig
from companion.planner import Decision, Planner

DEFAULT_TRANSFER_DELAY_S = 0.3


def load_scenario(path: str) -> Any:
    """A scenario file (``sim_vehicle.scenario`` format); the CLI's way in, since only this layer
    may import ``sim_vehicle``."""
    from sim_vehicle.scenario import load_scenario as _load

    return _load(path)


@dataclass(frozen=True, kw_only=True)
class FastSimResult:
    """One closed-loop run.

    ``summary``: the sim-vehicle summary (docs/interfaces.md) plus ``strategy``,
    ``max_path_deviation_m`` (largest horizontal distance of the flown path from the nominal
    route polyline), ``avoidances`` (manoeuvre events), ``tracker`` (counters) and
    ``safety_radius_m``. ``truth_rows``: the truth log (10 Hz; empty when not recorded).
    ``events``: the event dicts in time order. ``decisions``: ``(t_s, Decision)`` for every
    cycle whose action was not ``none``.
    """

    summary: dict[str, Any]
    truth_rows: list[dict[str, Any]]
    events: list[dict[str, Any]]
    decisions: list[tuple[float, Decision]] = field(default_factory=list)


#: Called after every decision cycle of a run with ``(now_s, core, result, cycle_wall_s)``: the
#: sim time, the run's :class:`AvoidanceCore` (read-only by convention), the cycle's result and
#: the wall-clock seconds ``core.cycle`` took. For harnesses that measure the loop (the soak)
#: rather than fly a loop of their own.
CycleObserver = Callable[[float, AvoidanceCore, CycleResult, float], None]


def effective_config(cfg: CompanionConfig, scenario: Any) -> CompanionConfig:
    """``cfg`` with its vehicle limits replaced by the scenario's (altitude limits kept)."""
    v = scenario.vehicle
    veh = dataclasses.replace(
        cfg.vehicle,
        type=v.type,
        cruise_speed_mps=v.cruise_speed_mps,
        min_speed_mps=v.min_speed_mps,
        max_speed_mps=v.max_speed_mps,
        max_bank_deg=v.max_bank_deg,
        max_climb_mps=v.max_climb_mps,
        max_descent_mps=v.max_descent_mps,
        acceptance_radius_m=getattr(v, "acceptance_radius_m", cfg.vehicle.acceptance_radius_m),
    )
    return dataclasses.replace(cfg, vehicle=veh)


def _route_polyline(scenario: Any) -> np.ndarray:
    s = scenario.vehicle.start
    pts = [(s.north_m, s.east_m)] + [(p.north_m, p.east_m) for p in scenario.mission]
    return np.array(pts, dtype=float)


def _max_distance_to_polyline(points: list[tuple[float, float]], poly: np.ndarray) -> float:
    """The largest horizontal distance (m) of the ``points`` (north, east) from the polyline
    ``poly`` ``(M, 2)`` (0 without any): each point's distance to the nearest point of every
    leg, all points at once."""
    if not points:
        return 0.0
    p = np.asarray(points, dtype=float)  # (P, 2)
    if len(poly) == 1:
        return max(math.hypot(n - poly[0, 0], e - poly[0, 1]) for n, e in points)
    a = poly[:-1]
    ab = poly[1:] - a
    denom = np.maximum(ab[:, 0] * ab[:, 0] + ab[:, 1] * ab[:, 1], 1e-12)  # (M,)
    ap0 = p[:, 0:1] - a[None, :, 0]  # (P, M)
    ap1 = p[:, 1:2] - a[None, :, 1]
    u = np.clip((ap0 * ab[None, :, 0] + ap1 * ab[None, :, 1]) / denom[None, :], 0.0, 1.0)
    c0 = a[None, :, 0] + ab[None, :, 0] * u
    c1 = a[None, :, 1] + ab[None, :, 1] * u
    return float(np.max(np.min(np.hypot(p[:, 0:1] - c0, p[:, 1:2] - c1), axis=1)))


class _Loop:
    """State of one closed-loop run: the sim, the shared decision core, and the pending change."""

    def __init__(self, scenario: Any, cfg: CompanionConfig, strategy: str | None, *, flavour: str,
                 transfer_delay_s: float, record_truth: bool, planner: Planner | None,
                 truth_vertical_gates_m: tuple[float, ...] = (), observer: CycleObserver | None = None,
                 fast_forward: bool = True) -> None:
        from sim_vehicle.vehicle_sim import VehicleSim

        self.scenario = scenario
        self.cfg = effective_config(cfg, scenario)
        self.flavour = flavour
        self.delay = transfer_delay_s
        self.sim = VehicleSim(scenario, flavour=flavour, keep_truth_rows=record_truth,
                              truth_vertical_gates_m=truth_vertical_gates_m, fast_forward=fast_forward)
        self.core = AvoidanceCore(self.cfg, home=scenario.origin, flavour=flavour,
                                  strategy=strategy, planner=planner)
        self.strategy = self.core.strategy
        if planner is not None and strategy is None:
            self.strategy = type(planner).__name__
        self.core.set_operator_mission(self.sim.mission_items())
        self.pending: tuple[float, MissionChange] | None = None  # (apply at t_s, change)
        self.events: list[dict[str, Any]] = []
        self.decisions: list[tuple[float, Decision]] = []
        self.poly = _route_polyline(scenario)
        self.max_dev = 0.0
        self.cycle_points: list[tuple[float, float]] = []  # the vehicle after each cycle's step (north, east)
        self.observer = observer

    # ------------------------------------------------------------------ mission state
    def apply_pending(self, now: float) -> None:
        """Apply the pending change as an autopilot would see it after a mission transfer."""
        if self.pending is None or self.pending[0] > now + 1e-9:
            return
        t_apply, change = self.pending
        self.pending = None
        self.sim.set_mission(list(change.items))
        self.sim.set_current(change.current_seq)
        if change.speed_mps is not None:
            # The operator's mission has no speed item at the resume point: command the
            # speed in force there (a MAV_CMD_DO_CHANGE_SPEED on the wire).
            self.sim.set_speed(change.speed_mps)
        self.events.append(self.core.applied(change, t_apply))

    # ------------------------------------------------------------------ one cycle
    def cycle(self, now: float) -> None:
        own = self.sim.own_state()
        for rep in self.sim.reports_due():
            self.core.on_report(rep, now, own)
        # Completed while flying our avoidance: the operator's mission goes back (as the service does).
        complete = bool(self.sim.completed) and self.core.active is not None
        t0 = time.perf_counter()
        result = self.core.cycle(now, own, int(self.sim.current_seq), mission_complete=complete)
        if self.observer is not None:
            self.observer(now, self.core, result, time.perf_counter() - t0)
        self.events.extend(result.events)
        if result.decision is not None and result.decision.action != "none":
            self.decisions.append((now, result.decision))
        if result.change is not None:
            # A newer decision replaces a transfer still pending (the service aborts a stale one).
            self.pending = (now + self.delay, result.change)
        elif self.pending is not None and self.core.wanted is None:
            self.pending = None  # the core dropped an avoidance that never took effect

    # ------------------------------------------------------------------ run
    def run(self) -> FastSimResult:
        cycle_s = 1.0 / self.cfg.planner.cycle_hz
        duration = float(self.scenario.duration_s)
        t = 0.0
        k = 0
        self.cycle(t)
        while t < duration - 1e-9 and not (self.sim.completed and self.core.active is None and self.pending is None):
            t_next = min((k + 1) * cycle_s, duration)
            if self.pending is not None and self.pending[0] < t_next - 1e-9:
                self.sim.step(self.pending[0] - t)
                t = self.pending[0]
                self.apply_pending(t)
            self.sim.step(t_next - t)
            t = t_next
            k += 1
            own = self.sim.own_state()
            self.cycle_points.append((own.north_m, own.east_m))
            self.apply_pending(t)
            if not self.sim.completed or self.core.active is not None:
                self.cycle(t)
        self.max_dev = _max_distance_to_polyline(self.cycle_points, self.poly)
        summary = dict(self.sim.summary())
        summary["strategy"] = self.strategy
        summary["safety_radius_m"] = self.cfg.safety.radius_m
        summary["max_path_deviation_m"] = round(self.max_dev, 3)
        summary["avoidances"] = self.core.avoidances
        summary["tracker"] = dict(self.core.tracker.counters)
        return FastSimResult(summary=summary, truth_rows=list(self.sim.truth.rows),
                             events=self.events, decisions=self.decisions)


def run_scenario(
    scenario: Any,
    cfg: CompanionConfig | None = None,
    strategy: str | None = None,
    *,
    flavour: str = "ardupilot",
    transfer_delay_s: float = DEFAULT_TRANSFER_DELAY_S,
    record_truth: bool = True,
    planner: Planner | None = None,
    truth_vertical_gates_m: tuple[float, ...] = (),
    observer: CycleObserver | None = None,
    fast_forward: bool = True,
) -> FastSimResult:
    """Fly ``scenario`` (a ``sim_vehicle.scenario.Scenario``) in fast time with the companion's
    core in the loop. ``strategy``: ``seed`` | ``optimal`` | ``none`` (None: the config's).
    ``transfer_delay_s``: sim time between a decision and the mission taking effect.
    ``record_truth`` False skips the truth rows (faster; the summary is unchanged).
    ``planner``: use this planner object instead of ``make_planner(cfg, strategy)`` (tests,
    experiments); it is driven exactly like the built-in ones.
    ``truth_vertical_gates_m``: adds ``gated_closest_approach`` to the summary (see
    ``sim_vehicle.truth``: the smallest horizontal distance while within each vertical gate,
    which tells whether a cylinder such as the NMAC volume was penetrated).
    ``observer``: a :data:`CycleObserver` called after every decision cycle (it must not change
    the core; the run is the same with or without it).
    ``fast_forward`` False integrates every 50 Hz step one at a time, steady flight included
    (``VehicleSim``'s reference path; the run is the same either way, only slower).
    Deterministic: the same inputs give the same result."""
    if transfer_delay_s < 0 or not math.isfinite(transfer_delay_s):
        raise ValueError(f"transfer_delay_s must be a finite number >= 0, got {transfer_delay_s}")
    loop = _Loop(scenario, cfg or CompanionConfig(), strategy, flavour=flavour,
                 transfer_delay_s=transfer_delay_s, record_truth=record_truth, planner=planner,
                 truth_vertical_gates_m=tuple(truth_vertical_gates_m), observer=observer,
                 fast_forward=fast_forward)
    return loop.run()


__all__ = ["DEFAULT_TRANSFER_DELAY_S", "CycleObserver", "FastSimResult", "effective_config", "run_scenario"]
