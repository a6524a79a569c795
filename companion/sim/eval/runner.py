"""Fly one encounter or one arena with the fast-time simulator and reduce the run to an outcome.

An outcome is a small JSON-able dict (so that it crosses process boundaries cheaply):

``strategy``, ``completed``, ``sim_time_s``, ``min_distance_m`` (true 3-D), ``min_h_m`` /
``min_v_m`` (components at that minimum), ``nmac`` (the NMAC cylinder, 152.4 m horizontal and
30.5 m vertical, was penetrated at some step), ``los`` (the configured safety volume was
penetrated: sphere of RS, or cylinder RS x ``height_m``; with ``safety.crewed_volume`` enabled,
a crewed intruder also by the well-clear cylinder, ``radius_m`` x ``height_m`` without the
margins, as the main volume is: the union the planner keeps it out of), ``manoeuvres`` (manoeuvre events),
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
    return min(_gated_per_track(summary, gate_m).values(), default=float("inf"))


def _gated_per_track(summary: dict[str, Any], gate_m: float) -> dict[str, float]:
    """Per target id: smallest horizontal distance while within ``gate_m`` vertically (inf if never)."""
    for g in summary.get("gated_closest_approach", ()):
        if abs(g["vertical_gate_m"] - gate_m) < 1e-9:
            return {k: (float("inf") if v is None else float(v)) for k, v in g["horizontal_m"].items()}
    raise KeyError(f"no gated closest approach for {gate_m} m in the summary")


def crewed_track_ids(scenario: Any, cfg: CompanionConfig) -> frozenset[str]:
    """The ids (as the summary keys them) of ``scenario``'s crewed intruders when
    ``safety.crewed_volume`` is enabled, else none: ADS-B traffic whose emitter type
    ``planner.rules_of_air`` classifies as crewed (:func:`companion.planner.rules_of_air.is_crewed`)."""
    if not cfg.safety.crewed_volume.enabled:
        return frozenset()
    from companion.planner.rules_of_air import is_crewed

    adsb = [t for t in scenario.traffic if t.sensor == "adsb"]
    if not adsb:
        return frozenset()
    crewed = is_crewed(np.array([t.adsb_emitter_type for t in adsb]), np.zeros(len(adsb), bool), cfg.planner.rules_of_air)
    return frozenset(str(int(t.id)) for t, c in zip(adsb, crewed.tolist()) if c)


def _lost_separation(s: dict[str, Any], cfg: CompanionConfig, crewed_ids: frozenset[str]) -> bool:
    """Whether any target came inside the volume it is judged by (see the module doc)."""
    rs = cfg.safety.radius_m
    if not crewed_ids:
        if cfg.safety.volume == "sphere":
            md = s["min_distance_m"]
            return md is not None and md < rs
        return _gated(s, cfg.safety.height_m) < rs
    cv = cfg.safety.crewed_volume
    well_clear = _gated_per_track(s, cv.height_m)
    if cfg.safety.volume == "sphere":
        main = {k: c["distance_m"] for k, c in s["closest_approach"].items()}
    else:
        main = _gated_per_track(s, cfg.safety.height_m)
    # a crewed intruder is kept out of the main volume and the well-clear cylinder (their union)
    return any(d < rs or (k in crewed_ids and well_clear.get(k, float("inf")) < cv.radius_m) for k, d in main.items())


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


def outcome(result: Any, cfg: CompanionConfig, crewed_ids: frozenset[str] = frozenset()) -> dict[str, Any]:
    """Reduce a :class:`companion.sim.fastsim.FastSimResult` to an outcome (see the module doc;
    ``crewed_ids``: :func:`crewed_track_ids`, judged by the crewed well-clear volume)."""
    s = result.summary
    md = s["min_distance_m"]
    ca = s["closest_approach"]
    best = min(ca.values(), key=lambda c: c["distance_m"]) if ca else None
    los = _lost_separation(s, cfg, crewed_ids)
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
    crewed = crewed_track_ids(scenario, cfg)
    if crewed:
        gates = (*gates, cfg.safety.crewed_volume.height_m)
    if strategy == "none" and unequipped == "closed-form":
        from companion.sim.eval.unequipped import closed_form_reason, fly_unequipped

        if closed_form_reason(scenario, cfg) is None:
            return outcome(fly_unequipped(scenario, cfg, truth_vertical_gates_m=gates), cfg, crewed)
    res = run_scenario(scenario, cfg, strategy, record_truth=False, truth_vertical_gates_m=gates)
    return outcome(res, cfg, crewed)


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
    (true separation never below RS and the mission completed within the time limit), and the
    arena gets ``oracle`` (:func:`companion.sim.eval.oracle.arena_oracle`: whether a clear path
    exists at all, and its length; for the mixed rows one that also keeps RS from the moving
    traffic, whose straight-line future the oracle knows)."""
    from companion.sim.eval.arena import arena_scenario, companion_config
    from companion.sim.eval.oracle import arena_oracle

    acfg = companion_config(arena, cfg)
    sc = arena_scenario(arena, n_static, n_moving, index, seed)
    runs = {}
    for s in strategies:
        o = fly(sc, acfg, s)
        o["success"] = (not o["los"]) and o["completed"]
        runs[s] = o

    def rows(values: list[tuple[float, float, float]]) -> np.ndarray:
        return np.array(values, dtype=float).reshape(-1, 3)

    still = [t for t in sc.traffic if t.stationary]
    moving = [t for t in sc.traffic if not t.stationary]
    obstacles = rows([(t.position.north_m, t.position.east_m, t.position.alt_m) for t in still])
    if moving:
        oracle = arena_oracle(arena, obstacles,
                              movers_pos=rows([(t.position.north_m, t.position.east_m, t.position.alt_m) for t in moving]),
                              movers_vel=rows([(t.velocity.north_mps, t.velocity.east_mps, t.velocity.up_mps)
                                               for t in moving]))
    else:
        oracle = arena_oracle(arena, obstacles)
    return {"row": [n_static, n_moving], "index": index, "runs": runs, "oracle": oracle}


__all__ = ["NMAC_H_M", "NMAC_V_M", "STRATEGIES", "UNEQUIPPED_ENGINES", "crewed_track_ids", "event_counts", "fly", "outcome",
           "run_arena", "run_encounter"]
