"""The unequipped (``none``) run of an encounter without the 50 Hz loop, where that is exact.

An unequipped vehicle makes no decisions, so its run is the sim's vehicle flying the mission
against the traffic's true motion, and the outcome only needs the truth minima. For the
encounter sets (:mod:`companion.sim.eval.encounters`: a fixed wing starting on its first
waypoint at cruise speed, heading due north along a single straight leg at constant altitude)
the sim's vehicle flies that leg exactly straight: the guidance sees no cross-track error, the
dynamics no speed, bank or climb change, so each 50 Hz step adds the same ``v dt`` to north.
This module computes that run directly:

- the vehicle's positions at every 50 Hz step are the running sum of those increments (the same
  additions in the same order as the sim's integration, so the same numbers), up to the step at
  which the sim sequences the last waypoint (acceptance radius or passed the end, the sim's rule,
  with the waypoint where the sim's mission store puts it after its lat/lon round trip);
- the few steps after that until the fast-time loop notices completion (at its next decision
  cycle) are integrated with the sim's own guidance and dynamics (the loiter the sim starts);
- the traffic's positions at all those times come from the sim's traffic model at once
  (:meth:`sim_vehicle.traffic.TrafficModel.positions_over`, the sim's motion, manoeuvres
  included);
- the truth reductions (3-D closest approach, the vertically gated horizontal minima that tell a
  cylinder such as the NMAC volume was penetrated, path length, deviation from the route) are
  those of ``sim_vehicle.truth`` over the same samples, rounded as its summary rounds them.

The result is a :class:`~companion.sim.fastsim.FastSimResult` with the summary fields the
evaluation reads, reduced by the same :func:`companion.sim.eval.runner.outcome`. Agreement with
the simulated run is checked by ``tests/eval/test_unequipped_closed_form.py`` and measured at scale
by ``python -m bench.unequipped``. Any other scenario (more legs, a climb, a multirotor, a start
off the first waypoint, a speed change, pop-up traffic, a mission that would not complete within
the duration) gets a reason from :func:`closed_form_reason` and is simulated instead.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from companion.config import CompanionConfig
from companion.core.model import MAV_CMD_NAV_WAYPOINT
from companion.sim.fastsim import FastSimResult, _max_distance_to_polyline, _route_polyline, effective_config


def closed_form_reason(scenario: Any, cfg: CompanionConfig, flavour: str = "ardupilot") -> str | None:
    """Why ``scenario``'s unequipped run cannot be computed in closed form (None: it can)."""
    from sim_vehicle.vehicle_sim import DT_S

    v = scenario.vehicle
    s = v.start
    if v.type != "fixed_wing":
        return f"vehicle type {v.type!r} (only a fixed wing flies its leg at constant speed)"
    if flavour != "ardupilot":
        return f"flavour {flavour!r} (only ArduPilot's mission numbering is modelled here)"
    if s.speed_mps is not None and s.speed_mps != v.cruise_speed_mps:
        return "the start speed differs from the cruise speed"
    if len(scenario.mission) != 2:
        return f"{len(scenario.mission)} mission points (one straight leg, two points, is modelled)"
    m0, m1 = scenario.mission
    if any(p.speed_mps is not None for p in scenario.mission):
        return "a mission point sets a speed"
    if (m0.north_m, m0.east_m, m0.alt_m) != (s.north_m, s.east_m, s.alt_m) or m1.alt_m != m0.alt_m:
        return "the vehicle does not start on the first waypoint, or the leg is not level"
    if s.heading_deg % 360.0 != 0.0 or m1.east_m != m0.east_m or m1.north_m <= m0.north_m:
        return "the leg is not due north with the vehicle heading along it"
    if any(t.appear_s > 0.0 or t.disappear_s is not None for t in scenario.traffic):
        return "traffic appears or disappears during the run"
    steps = 1.0 / cfg.planner.cycle_hz / DT_S
    if abs(steps - round(steps)) > 1e-9:
        return f"the decision cycle ({1.0 / cfg.planner.cycle_hz} s) is not a whole number of sim steps"
    return None


def fly_unequipped(scenario: Any, cfg: CompanionConfig | None = None, *,
                   truth_vertical_gates_m: tuple[float, ...] = ()) -> FastSimResult:
    """The unequipped run of ``scenario`` (see the module doc); ValueError naming the reason when
    :func:`closed_form_reason` has one. ``truth_vertical_gates_m`` as for
    :func:`companion.sim.fastsim.run_scenario`."""
    from sim_vehicle import dynamics, guidance
    from sim_vehicle.mission_store import MissionStore, scenario_mission_items
    from sim_vehicle.traffic import TrafficModel
    from sim_vehicle.truth import nominal_path_length_m
    from sim_vehicle.vehicle_sim import DT_S

    cfg = effective_config(cfg or CompanionConfig(), scenario)
    reason = closed_form_reason(scenario, cfg)
    if reason is not None:
        raise ValueError(f"scenario {scenario.name!r}: no closed-form unequipped run: {reason}")
    params = dynamics.VehicleParams.from_spec(scenario.vehicle)
    start = scenario.vehicle.start
    speed = params.cruise_speed_mps
    # Where the sim navigates to: its mission store's items, after the lat/lon round trip.
    store = MissionStore(scenario.origin, "ardupilot", scenario_mission_items(scenario, "ardupilot"))
    first = next(i for i in range(store.count) if store.item(i).command == MAV_CMD_NAV_WAYPOINT and i >= store.first_seq)
    n0, e0, _ = store.local_position(store.item(first))
    n1, e1, alt1 = store.local_position(store.item(store.count - 1))
    if (n0, e0) != (start.north_m, start.east_m) or e1 != e0:
        raise ValueError(f"scenario {scenario.name!r}: no closed-form unequipped run: the stored waypoints "
                         f"({n0}, {e0}) -> ({n1}, {e1}) are not a due-north leg from the start")
    item = store.item(store.count - 1)
    accept = item.param2 if item.param2 > 0 else params.acceptance_radius_m
    length = n1 - n0
    duration = float(scenario.duration_s)
    spc = round(1.0 / cfg.planner.cycle_hz / DT_S)  # sim steps per decision cycle

    # Straight flight: step k adds (v * cos 0) * dt to north, as dynamics.step does; the sim
    # reaches its first waypoint (where it starts) on step 1 and then flies the leg n0 -> n1.
    k_max = int(math.ceil(duration / DT_S)) + 1
    north = np.cumsum(np.concatenate(([start.north_m], np.full(k_max, speed * math.cos(0.0) * DT_S))))
    t = np.cumsum(np.concatenate(([0.0], np.full(k_max, DT_S))))
    along = north - n0
    to_go = np.hypot(n1 - north, e1 - start.east_m)
    reached = (to_go <= accept) | (along >= length)
    reached[:2] = False  # step 1 sequences the start waypoint; the leg's check starts at step 2
    hits = np.flatnonzero(reached)
    if not len(hits) or t[hits[0]] > duration - 1e-9 or math.ceil(hits[0] / spc) * spc * DT_S > duration + 1e-9:
        raise ValueError(f"scenario {scenario.name!r}: no closed-form unequipped run: the mission does not "
                         "complete within the duration")
    k_done = int(hits[0])
    k_end = int(math.ceil(k_done / spc)) * spc  # the loop stops at the first cycle after completion
    own = np.empty((k_end + 1, 3))
    own[: k_done + 1, 0] = north[: k_done + 1]
    own[: k_done + 1, 1] = start.east_m
    own[: k_done + 1, 2] = start.alt_m
    times = t[: k_end + 1].copy()
    # After completion the sim loiters about the last waypoint: integrate its own guidance.
    state = dynamics.VehicleState(t_s=float(t[k_done]), north_m=float(north[k_done]), east_m=start.east_m,
                                  alt_m=start.alt_m, heading_rad=0.0, speed_mps=speed)
    for k in range(k_done + 1, k_end + 1):
        cmd = guidance.hold_position(state, north_m=n1, east_m=e1, alt_m=alt1, speed_mps=speed,
                                     radius_m=params.loiter_radius_m, params=params)
        state = dynamics.step(state, cmd, params, DT_S)
        own[k] = (state.north_m, state.east_m, state.alt_m)
        times[k] = state.t_s

    traffic = TrafficModel(scenario)
    pos = traffic.positions_over(times)  # (K, n, 3) NED
    d = pos - np.stack([own[:, 0], own[:, 1], -own[:, 2]], axis=1)[:, None, :]
    horiz = np.hypot(d[..., 0], d[..., 1])
    vert = np.abs(d[..., 2])
    dist = np.hypot(horiz, vert)
    closest: dict[str, dict[str, float]] = {}
    best = math.inf
    for j, tid in enumerate(traffic.ids):
        k = int(np.argmin(dist[:, j]))  # the first minimum, as the recorder keeps it
        closest[str(int(tid))] = {"distance_m": round(float(dist[k, j]), 3), "horizontal_m": round(float(horiz[k, j]), 3),
                                  "vertical_m": round(float(vert[k, j]), 3), "t_s": round(float(times[k]), 3)}
        best = min(best, float(dist[k, j]))
    steps = np.hypot(np.hypot(np.diff(own[:, 0]), np.diff(own[:, 1])), np.diff(own[:, 2]))
    poly = _route_polyline(scenario)
    # The loop measures the deviation at each decision cycle; before completion the vehicle is
    # on the leg (distance 0), so only the cycles after it can add anything.
    dev = _max_distance_to_polyline([(own[k, 0], own[k, 1]) for k in range(spc, k_end + 1, spc) if k > k_done], poly)
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "sim_time_s": round(float(times[-1]), 3),
        "completed": True,
        "min_distance_m": round(best, 3) if math.isfinite(best) else None,
        "closest_approach": closest,
        "mission_uploads": 0,
        "path_length_m": round(float(np.cumsum(steps)[-1]) if len(steps) else 0.0, 3),
        "nominal_path_length_m": round(nominal_path_length_m(scenario), 3),
        "strategy": "none",
        "safety_radius_m": cfg.safety.radius_m,
        "max_path_deviation_m": round(dev, 3),
        "avoidances": 0,
        "engine": "closed-form",
    }
    if truth_vertical_gates_m:
        summary["gated_closest_approach"] = [
            {"vertical_gate_m": float(g),
             "horizontal_m": {str(int(tid)): _finite_round(float(np.min(np.where(vert[:, j] <= g, horiz[:, j], np.inf))))
                              for j, tid in enumerate(traffic.ids)}}
            for g in truth_vertical_gates_m
        ]
    return FastSimResult(summary=summary, truth_rows=[], events=[])


def _finite_round(x: float) -> float | None:
    return round(x, 3) if math.isfinite(x) else None


__all__ = ["closed_form_reason", "fly_unequipped"]
