"""Where a campaign's nuisance manoeuvres come from: what the truth said when the planner acted.

    python -m bench.nuisance DIR [--workers N]

``DIR`` is the output of a finished ``companion campaign --out DIR``. A *nuisance* encounter is
one where ``optimal`` manoeuvred although the unequipped run stayed clear of the safety volume
(the campaign's ``nuisance_rate``). Each is flown again with the campaign's configuration, with
truth recorded. At its first ``manoeuvre`` event, the intruder's true position and velocity
(from the 10 Hz truth rows) are extrapolated in a straight line against the ownship's true state
(its velocity over the second before),
over the look-ahead (``safety.lookahead_s``). The smallest margin to the safety volume
(``safety.radius_m``; a cylinder's height too) puts the encounter into one of three classes:

- **a conflict on the information**: that straight-line pass is inside the volume. Only the
  intruder's later manoeuvre kept it clear, and no logic that predicts from the present state
  could have told. This class is empty for straight intruders.
- **in the uncertainty band**: outside the volume, by less than ``planner.sigma_factor`` times
  ``tracking.position_sigma_m`` (the alert volume's inflation);
- **clear**: farther still. The surveillance (noise, latency) or the planner's own margins made
  the manoeuvre.

Prints the classes as shares of the clear unequipped encounters (the nuisance rate's
denominator) and writes ``DIR/nuisance.json`` (per encounter: the time of the first manoeuvre and
the straight-line margin). Simplification: encounters with one intruder (the encounter sets);
the first traffic entry of the truth rows is taken.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

from bench.evalpool import default_workers
from companion.config import CompanionConfig
from companion.sim.campaign import CampaignError, CampaignSpec, existing_chunks, reduce_chunks

CLASSES = ("conflict on the information", "in the uncertainty band", "clear")


def straight_line_margin_m(own_pos: np.ndarray, own_vel: np.ndarray, pos: np.ndarray, vel: np.ndarray,
                           cfg: CompanionConfig, samples: int = 601) -> float:
    """Smallest margin (m) to the safety volume over ``[0, safety.lookahead_s]`` of two straight
    lines: ownship and intruder positions ``(3,)`` and velocities ``(3,)`` (north, east, up;
    metres, m/s). Sphere: distance minus ``radius_m``; cylinder: the larger of the horizontal
    distance minus ``radius_m`` and the vertical one minus ``height_m`` (negative: inside)."""
    t = np.linspace(0.0, cfg.safety.lookahead_s, samples)
    rel = (pos - own_pos)[None, :] + t[:, None] * (vel - own_vel)[None, :]
    horiz = np.hypot(rel[:, 0], rel[:, 1])
    if cfg.safety.volume == "sphere":
        margin = np.hypot(horiz, rel[:, 2]) - cfg.safety.radius_m
    else:
        margin = np.maximum(horiz - cfg.safety.radius_m, np.abs(rel[:, 2]) - cfg.safety.height_m)
    return float(margin.min())


def classify_margin(margin_m: float, cfg: CompanionConfig) -> str:
    """The class (:data:`CLASSES`) of a straight-line margin (m)."""
    if margin_m < 0.0:
        return CLASSES[0]
    if margin_m < cfg.planner.sigma_factor * cfg.tracking.position_sigma_m:
        return CLASSES[1]
    return CLASSES[2]


def _state(rows: list[dict[str, Any]], k: int, who: str) -> tuple[np.ndarray, np.ndarray]:
    """True position and velocity at truth row ``k`` (10 Hz). The intruder's velocity is a central
    difference over +-0.5 s (it does not react to us); the ownship's a backward one over the last
    second, because from the decision on it starts to fly the avoidance."""
    def at(j: int) -> np.ndarray:
        r = rows[j]["own"] if who == "own" else rows[j]["traffic"][0]
        return np.array([r["north_m"], r["east_m"], r["alt_m"]], float)
    lo, hi = (max(k - 10, 0), k) if who == "own" else (max(k - 5, 0), min(k + 5, len(rows) - 1))
    if hi == lo:  # the first row: no history yet
        hi = min(lo + 1, len(rows) - 1)
    return at(k), (at(hi) - at(lo)) / max(rows[hi]["t_s"] - rows[lo]["t_s"], 1e-9)


def _one(job: tuple[int, int, str, dict[str, Any] | None]) -> dict[str, Any]:
    from companion.config import config_from_dict
    from companion.sim.eval.encounters import encounter_scenario, sample_encounter
    from companion.sim.fastsim import run_scenario

    index, seed, variant, config = job
    cfg = CompanionConfig() if config is None else config_from_dict(config, source="campaign config")
    res = run_scenario(encounter_scenario(sample_encounter(index, seed, variant)), cfg, "optimal", record_truth=True)
    first = next((e for e in res.events if e["type"] == "manoeuvre"), None)
    rows = [r for r in res.truth_rows if r["traffic"]]
    if first is None or not rows:
        return {"index": index, "t_s": None, "margin_m": None, "class": None}
    t = float(first["t_s"])
    k = min(range(len(rows)), key=lambda j: abs(rows[j]["t_s"] - t))
    own_p, own_v = _state(rows, k, "own")
    p, v = _state(rows, k, "traffic")
    m = straight_line_margin_m(own_p, own_v, p, v, cfg)
    return {"index": index, "t_s": t, "margin_m": round(m, 2), "class": classify_margin(m, cfg)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.nuisance", description=__doc__.splitlines()[0])
    ap.add_argument("dir", help="a finished campaign's --out directory")
    ap.add_argument("--workers", type=int, default=default_workers())
    args = ap.parse_args(argv)
    out = Path(args.dir)
    try:
        spec_d = json.loads((out / "metrics.json").read_text(encoding="utf-8"))["spec"]
    except (OSError, ValueError, KeyError) as exc:
        print(f"bench.nuisance: {out / 'metrics.json'}: not a finished campaign ({exc})", file=sys.stderr)
        return 2
    spec_d = {k: v for k, v in spec_d.items() if k != "format_version"}
    spec_d["strategies"] = tuple(spec_d["strategies"])
    try:
        spec = CampaignSpec(**spec_d)
        cols = reduce_chunks(spec, existing_chunks(out, spec))
    except (CampaignError, TypeError) as exc:
        print(f"bench.nuisance: {out}: {exc}", file=sys.stderr)
        return 2
    if "optimal" not in cols:
        print(f"bench.nuisance: {out}: the campaign did not fly optimal", file=sys.stderr)
        return 2
    cfg = spec.companion_config()
    clear_un = ~cols["none"]["los"].astype(bool)
    nuisance = np.flatnonzero((cols["optimal"]["manoeuvres"] > 0) & clear_un)
    jobs = [(int(i), spec.seed, spec.variant, spec.config) for i in nuisance]
    t0 = time.monotonic()
    got: list[dict[str, Any]] = []
    with Pool(max(1, args.workers)) as pool:
        for r in pool.imap_unordered(_one, jobs):
            got.append(r)
            if len(got) % 25 == 0 or len(got) == len(jobs):
                print(f"bench.nuisance: {len(got)}/{len(jobs)} re-flown, {time.monotonic() - t0:.0f} s", file=sys.stderr)
    got.sort(key=lambda r: r["index"])
    n_clear = int(clear_un.sum())
    counts = {c: sum(1 for r in got if r["class"] == c) for c in CLASSES}
    band = cfg.planner.sigma_factor * cfg.tracking.position_sigma_m
    print(f"{spec.variant}, {spec.encounters} encounters (seed {spec.seed}): {n_clear} clear unequipped, "
          f"{len(nuisance)} nuisance ({len(nuisance) / max(n_clear, 1):.1%})")
    print("| at the first manoeuvre, the truth in a straight line | encounters | share of clear unequipped |")
    print("|---|---|---|")
    labels = {CLASSES[0]: "inside the volume (a conflict on the information)",
              CLASSES[1]: f"outside by less than {band:g} m (the uncertainty band)",
              CLASSES[2]: f"outside by {band:g} m or more"}
    for c in CLASSES:
        print(f"| {labels[c]} | {counts[c]} | {counts[c] / max(n_clear, 1):.1%} |")
    rest = len(nuisance) - sum(counts.values())
    if rest:
        print(f"({rest} re-flown without a manoeuvre event: not classified)")
    tmp = out / "nuisance.json.tmp"
    tmp.write_text(json.dumps({"clear_unequipped": n_clear, "counts": counts, "encounters": got}, indent=1) + "\n",
                   encoding="utf-8")
    os.replace(tmp, out / "nuisance.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
