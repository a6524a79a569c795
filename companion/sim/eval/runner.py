"""Fly one encounter or one arena with the fast-time simulator and reduce the run to an outcome.

An outcome is a small JSON-able dict (so that it crosses process boundaries cheaply):

``strategy``, ``completed``, ``sim_time_s``, ``min_distance_m`` (true 3-D), ``min_h_m`` /
``min_v_m`` (components at that minimum), ``nmac`` (the NMAC cylinder, 152.4 m horizontal and
30.5 m vertical, was penetrated at some step), ``los`` (the configured safety volume was
penetrated: sphere of RS, or cylinder RS x ``height_m``), ``manoeuvres`` (manoeuvre events),
``alerts`` (threat events), ``flicker`` (alerts raised again after a ``clear``),
``reversals`` (consecutive manoeuvres of opposite sense: left<->right or up<->down),
``path_length_m``, ``nominal_path_length_m``, ``max_dev_m`` (largest horizontal distance from the
route).

Truth is sampled at the sim's 50 Hz integration rate (``sim_vehicle.truth``).

``unequipped``: how the ``none`` runs are made. ``"closed-form"`` (the default) computes them
without the 50 Hz loop where that is exact (:mod:`companion.sim.eval.unequipped`: the encounter
sets' single straight leg) and simulates the rest; ``"simulated"`` always flies the loop.
"""

from __future__ import annotations

from typing import Any, Iterable, Literal, get_args

import numpy as np

from companion.config import CompanionConfig
from companion.sim.fastsim import run_scenario

NMAC_H_M = 152.4  # 500 ft
NMAC_V_M = 30.5  # 100 ft
STRATEGIES: tuple[str, ...] = ("none", "seed", "optimal")
Unequipped = Literal["closed-form", "simulated"]
UNEQUIPPED_ENGINES: tuple[str, ...] = get_args(Unequipped)
_SENSE = {"left": ("lat", -1), "right": ("lat", 1), "up": ("vert", 1), "down": ("vert", -1)}


def _gated(summary: dict[str, Any], gate_m: float) -> float:
    """Smallest horizontal distance to any target while within ``gate_m`` vertically (inf if never)."""
    for g in summary.get("gated_closest_approach", ()):
        if abs(g["vertical_gate_m"] - gate_m) < 1e-9:
            vals = [v for v in g["horizontal_m"].values() if v is not None]
            return min(vals) if vals else float("inf")
    raise KeyError(f"no gated closest approach for {gate_m} m in the summary")


def event_counts(events: Iterable[dict[str, Any]]) -> dict[str, int]:
    """Manoeuvres, alerts, alert flicker (re-alerts after a clear), sense reversals, and the
    mission transfers the vehicle received: ``uploads`` (avoidance missions applied) and
    ``restores`` (the operator's mission put back)."""
    manoeuvres = alerts = flicker = reversals = uploads = restores = 0
    cleared = False
    last: dict[str, int] = {}
    for ev in events:
        kind = ev.get("type")
        if kind == "threat":
            alerts += 1
            if cleared:
                flicker += 1
                cleared = False
        elif kind == "clear":
            cleared = True
        elif kind == "upload":
            uploads += 1
        elif kind == "restore":
            restores += 1
        elif kind == "manoeuvre":
            manoeuvres += 1
            axis_sign = _SENSE.get(str(ev.get("manoeuvre")))
            if axis_sign is not None:
                axis, sign = axis_sign
                if last.get(axis, sign) != sign:
                    reversals += 1
                last[axis] = sign
    return {"manoeuvres": manoeuvres, "alerts": alerts, "flicker": flicker, "reversals": reversals,
            "uploads": uploads, "restores": restores}


def outcome(result: Any, cfg: CompanionConfig) -> dict[str, Any]:
    """Reduce a :class:`companion.sim.fastsim.FastSimResult` to an outcome (see the module doc)."""
    s = result.summary
    rs = cfg.safety.radius_m
    md = s["min_distance_m"]
    ca = s["closest_approach"]
    best = min(ca.values(), key=lambda c: c["distance_m"]) if ca else None
    if cfg.safety.volume == "sphere":
        los = md is not None and md < rs
    else:
        los = _gated(s, cfg.safety.height_m) < rs
    out = {
        "strategy": s["strategy"],
        "completed": bool(s["completed"]),
        "sim_time_s": s["sim_time_s"],
        "min_distance_m": md if md is not None else float("inf"),
        "min_h_m": best["horizontal_m"] if best else float("inf"),
        "min_v_m": best["vertical_m"] if best else float("inf"),
        "nmac": _gated(s, NMAC_V_M) < NMAC_H_M,
        "los": bool(los),
        "path_length_m": s["path_length_m"],
        "nominal_path_length_m": s["nominal_path_length_m"],
        "max_dev_m": s["max_path_deviation_m"],
    }
    out.update(event_counts(result.events))
    return out


def fly(scenario: Any, cfg: CompanionConfig, strategy: str, *, unequipped: Unequipped = "closed-form") -> dict[str, Any]:
    """One fast-time run of ``scenario`` with ``strategy``, reduced to an outcome (``unequipped``:
    see the module doc)."""
    if unequipped not in UNEQUIPPED_ENGINES:
        raise ValueError(f"unequipped must be one of {', '.join(UNEQUIPPED_ENGINES)}, got {unequipped!r}")
    gates = (NMAC_V_M,) if cfg.safety.volume == "sphere" else (NMAC_V_M, cfg.safety.height_m)
    if strategy == "none" and unequipped == "closed-form":
        from companion.sim.eval.unequipped import closed_form_reason, fly_unequipped

        if closed_form_reason(scenario, cfg) is None:
            return outcome(fly_unequipped(scenario, cfg, truth_vertical_gates_m=gates), cfg)
    res = run_scenario(scenario, cfg, strategy, record_truth=False, truth_vertical_gates_m=gates)
    return outcome(res, cfg)


def run_encounter(index: int, *, seed: int = 1, variant: str = "straight",
                  strategies: tuple[str, ...] = STRATEGIES, cfg: CompanionConfig | None = None,
                  unequipped: Unequipped = "closed-form") -> dict[str, Any]:
    """Encounter ``index`` flown with each strategy: ``{"encounter": {...}, "runs": {strategy: outcome}}``
    (``unequipped``: see the module doc)."""
    from companion.sim.eval.encounters import encounter_scenario, sample_encounter

    cfg = cfg or CompanionConfig()
    enc = sample_encounter(index, seed, variant)
    sc = encounter_scenario(enc)
    return {"encounter": enc.as_dict(), "runs": {s: fly(sc, cfg, s, unequipped=unequipped) for s in strategies}}


def run_arena(arena: Any, n_static: int, n_moving: int, index: int, *, seed: int = 1,
              strategies: tuple[str, ...] = STRATEGIES, cfg: CompanionConfig | None = None) -> dict[str, Any]:
    """Arena ``index`` of a Table 1 row flown with each strategy; each outcome gets ``success``
    (true separation never below RS and the mission completed within the time limit). Rows
    without moving traffic also get ``oracle`` (:func:`companion.sim.eval.oracle.arena_oracle`:
    whether a clear path exists at all, and its length); mixed rows get None (the oracle knows
    static fields only)."""
    from companion.sim.eval.arena import arena_scenario, companion_config
    from companion.sim.eval.oracle import arena_oracle

    acfg = companion_config(arena, cfg)
    sc = arena_scenario(arena, n_static, n_moving, index, seed)
    runs = {}
    for s in strategies:
        o = fly(sc, acfg, s)
        o["success"] = (not o["los"]) and o["completed"]
        runs[s] = o
    oracle = None
    if n_moving == 0:
        obstacles = np.array([[t.position.north_m, t.position.east_m, t.position.alt_m] for t in sc.traffic],
                             dtype=float).reshape(-1, 3)
        oracle = arena_oracle(arena, obstacles)
    return {"row": [n_static, n_moving], "index": index, "runs": runs, "oracle": oracle}


__all__ = ["NMAC_H_M", "NMAC_V_M", "STRATEGIES", "UNEQUIPPED_ENGINES", "event_counts", "fly", "outcome", "run_arena", "run_encounter"]
