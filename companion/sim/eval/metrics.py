"""Encounter-set and Table 1 figures from lists of outcomes (see :mod:`.runner`).

Encounter metrics, per equipped strategy against the paired unequipped (``none``) runs:

- ``risk_ratio`` = P(NMAC | equipped) / P(NMAC | unequipped), NMAC = 152.4 m / 30.5 m cylinder.
- ``los_ratio``: the same with loss of the configured safety volume.
- ``nmac_rate`` / ``los_rate``: the equipped rates themselves.
- ``nuisance_rate``: among encounters that stayed clear of the safety volume unequipped, the
  share in which the equipped vehicle manoeuvred at least once.
- ``flicker_per_encounter``, ``reversals_per_encounter``: means over all encounters, with the
  share of encounters that have any (a proportion with its interval).
- ``path_extra``: extra path length against the paired unequipped run, ``(L_eq - L_none) /
  L_none``, median and p95 over all encounters and over those with a manoeuvre;
  ``max_dev_m``: largest horizontal deviation from the route, median and p95.
- ``incomplete_rate``: runs that did not reach the last waypoint within 2x the nominal time.
- ``transfers_per_manoeuvred``: mission transfers (avoidance uploads plus restores) per
  encounter with a manoeuvre, mean and max; ``over_two_transfers``: the share of those needing
  more than one avoidance and one restore (the single-threat target).

Intervals are 95 % (:mod:`.stats`: Wilson, rule of three for zero events, paired bootstrap for
ratios).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from companion.sim.eval.stats import Estimate, paired_ratio, proportion, quantile


def _arr(records: Sequence[dict[str, Any]], strategy: str, key: str, dtype: Any = float) -> np.ndarray:
    return np.array([r["runs"][strategy][key] for r in records], dtype=dtype)


def encounter_metrics(records: Sequence[dict[str, Any]], strategy: str, baseline: str = "none") -> dict[str, Any]:
    """Figures for ``strategy`` over ``records`` (``run_encounter`` results that include the
    baseline's runs)."""
    n = len(records)
    if n == 0:
        raise ValueError("no encounters to evaluate")
    nmac_eq, nmac_un = _arr(records, strategy, "nmac", bool), _arr(records, baseline, "nmac", bool)
    los_eq, los_un = _arr(records, strategy, "los", bool), _arr(records, baseline, "los", bool)
    man = _arr(records, strategy, "manoeuvres", int)
    clear_un = ~los_un
    nuisance = (man > 0) & clear_un
    flick = _arr(records, strategy, "flicker", int)
    rev = _arr(records, strategy, "reversals", int)
    len_eq, len_un = _arr(records, strategy, "path_length_m"), _arr(records, baseline, "path_length_m")
    extra = (len_eq - len_un) / np.maximum(len_un, 1e-9)
    dev = _arr(records, strategy, "max_dev_m")
    complete = _arr(records, strategy, "completed", bool)
    transfers = (_arr(records, strategy, "uploads", int) + _arr(records, strategy, "restores", int))[man > 0]

    def est(e: Estimate) -> dict[str, Any]:
        return e.as_dict()

    return {
        "strategy": strategy,
        "encounters": n,
        "nmac_unequipped": est(proportion(int(nmac_un.sum()), n)),
        "los_unequipped": est(proportion(int(los_un.sum()), n)),
        "nmac_rate": est(proportion(int(nmac_eq.sum()), n)),
        "los_rate": est(proportion(int(los_eq.sum()), n)),
        "risk_ratio": est(paired_ratio(nmac_eq, nmac_un)),
        "los_ratio": est(paired_ratio(los_eq, los_un)),
        "nuisance_rate": est(proportion(int(nuisance.sum()), int(clear_un.sum()))),
        "manoeuvre_rate": est(proportion(int((man > 0).sum()), n)),
        "flicker_per_encounter": float(flick.mean()),
        "flicker_share": est(proportion(int((flick > 0).sum()), n)),
        "reversals_per_encounter": float(rev.mean()),
        "reversal_share": est(proportion(int((rev > 0).sum()), n)),
        "path_extra_median": quantile(extra, 0.5),
        "path_extra_p95": quantile(extra, 0.95),
        "path_extra_median_manoeuvred": quantile(extra[man > 0], 0.5),
        "path_extra_p95_manoeuvred": quantile(extra[man > 0], 0.95),
        "max_dev_median_m": quantile(dev, 0.5),
        "max_dev_p95_m": quantile(dev, 0.95),
        "incomplete_rate": est(proportion(int((~complete).sum()), n)),
        "transfers_per_manoeuvred": float(transfers.mean()) if transfers.size else None,
        "transfers_max": int(transfers.max()) if transfers.size else 0,
        "over_two_transfers": est(proportion(int((transfers > 2).sum()), int(transfers.size))),
    }


#: Issue targets (straight intruders, ideal surveillance).
TARGETS = {"risk_ratio": 0.01, "los_ratio": 0.05, "nuisance_rate": 0.05, "path_extra_median": 0.03}
#: The nuisance target of the other encounter sets (manoeuvring intruders, degraded
#: surveillance); the safety and path targets are the same for every set.
NUISANCE_TARGET_OTHER_SETS = 0.10


def targets_for(variant: str = "straight") -> dict[str, float]:
    """The targets an encounter set is judged by: :data:`TARGETS`, with the nuisance target of
    :data:`NUISANCE_TARGET_OTHER_SETS` for every set but ``straight``."""
    if variant == "straight":
        return dict(TARGETS)
    return {**TARGETS, "nuisance_rate": NUISANCE_TARGET_OTHER_SETS}


def target_verdicts(m: dict[str, Any], variant: str = "straight") -> dict[str, dict[str, Any]]:
    """Each target of the set ``variant`` (:func:`targets_for`): the point value, the bound that
    decides it (upper 95 % bound for rates), and ``met`` (point value within target),
    ``demonstrated`` (upper bound within target)."""
    out: dict[str, dict[str, Any]] = {}
    for key, target in targets_for(variant).items():
        v = m[key]
        if isinstance(v, dict):
            value, hi = v["value"], v["hi"]
        else:
            value, hi = v, v
        out[key] = {
            "target": target, "value": value, "upper_95": hi,
            "met": value is not None and value <= target,
            "demonstrated": hi is not None and hi <= target,
        }
    return out


def table1_row(records: Sequence[dict[str, Any]], strategy: str) -> dict[str, Any]:
    """Success rate with its interval and path figures for one row and strategy."""
    n = len(records)
    succ = _arr(records, strategy, "success", bool)
    length = _arr(records, strategy, "path_length_m")
    nominal = _arr(records, strategy, "nominal_path_length_m")
    extra = (length - nominal) / np.maximum(nominal, 1e-9)
    dev = _arr(records, strategy, "max_dev_m")
    los = _arr(records, strategy, "los", bool)
    complete = _arr(records, strategy, "completed", bool)
    transfers = _arr(records, strategy, "uploads", int) + _arr(records, strategy, "restores", int)
    return {
        "strategy": strategy,
        "arenas": n,
        "success": proportion(int(succ.sum()), n).as_dict(),
        "los": int(los.sum()),
        "incomplete": int((~complete).sum()),
        "path_extra_mean": float(extra.mean()) if n else None,
        "path_extra_p95": quantile(extra, 0.95),
        "max_dev_mean_m": float(dev.mean()) if n else None,
        "max_dev_p95_m": quantile(dev, 0.95),
        "transfers_median": float(np.median(transfers)) if n else None,
        "transfers_max": int(transfers.max()) if n else 0,
    }


def oracle_row(records: Sequence[dict[str, Any]], strategy: str) -> dict[str, Any] | None:
    """Against the path oracle (records' ``oracle``, :func:`companion.sim.eval.oracle.arena_oracle`;
    None for a row without it): ``feasible`` arenas (a clear path exists), ``exhausted`` (arenas
    whose timed search hit its budget, counted as infeasible), ``oracle_path_median_m`` (the
    oracle's path length over the feasible arenas), ``loitering`` (feasible arenas whose timed
    oracle path loiters), ``success_among_feasible`` with
    its interval, and over the feasible arenas ``strategy`` solved, flown path length / the
    oracle's (``path_ratio_median``, ``path_ratio_p95``; 1.0 = as short as the oracle's path)."""
    if not records or any(r.get("oracle") is None for r in records):
        return None
    feasible = [r for r in records if r["oracle"]["feasible"]]
    solved = [r for r in feasible if r["runs"][strategy]["success"]]
    ratios = np.array([r["runs"][strategy]["path_length_m"] / r["oracle"]["path_length_m"] for r in solved
                       if r["oracle"]["path_length_m"]], dtype=float)
    return {
        "arenas": len(records),
        "feasible": len(feasible),
        "exhausted": sum(bool(r["oracle"].get("exhausted", False)) for r in records),
        "oracle_path_median_m": float(np.median([r["oracle"]["path_length_m"] for r in feasible])) if feasible else None,
        "loitering": sum(bool(r["oracle"].get("loiter_s")) for r in feasible),
        "success_among_feasible": proportion(len(solved), len(feasible)).as_dict(),
        "path_ratio_median": float(np.median(ratios)) if ratios.size else None,
        "path_ratio_p95": quantile(ratios, 0.95),
    }


def breakdown_density(rows: dict[tuple[int, int], dict[str, dict[str, Any]]], strategy: str,
                      threshold: float = 0.95) -> dict[str, Any]:
    """Where ``strategy`` first drops below ``threshold`` success, separately for the
    stationary-only rows and the mixed rows, scanning by total obstacle count. ``holds_to`` is
    the largest count before the first drop (0 if the first row already fails; the largest row if
    it never drops)."""
    out: dict[str, Any] = {}
    for family, keep in (("stationary", lambda r: r[1] == 0), ("mixed", lambda r: r[1] > 0)):
        keys = sorted((k for k in rows if keep(k) and strategy in rows[k]), key=lambda k: k[0] + k[1])
        holds, first_drop = 0, None
        for k in keys:
            if rows[k][strategy]["success"]["value"] < threshold:
                first_drop = k
                break
            holds = k[0] + k[1]
        out[family] = {"holds_to_total": holds, "first_below": list(first_drop) if first_drop else None,
                       "rows": len(keys)}
    return out


__all__ = ["NUISANCE_TARGET_OTHER_SETS", "TARGETS", "breakdown_density", "encounter_metrics", "oracle_row", "table1_row", "target_verdicts", "targets_for"]
