"""Closed-form unequipped runs against the simulated ones, at scale: agreement and speed.

    python -m bench.unequipped [--encounters 1000] [--variants straight,manoeuvring,degraded]
                               [--seed 1] [--workers 2]

For every encounter of each variant, the unequipped (``none``) run is made both ways
(:func:`companion.sim.eval.runner.fly` with ``unequipped="simulated"`` and ``"closed-form"``)
and compared: the NMAC and loss-of-separation flags and completion must be identical, and the
largest differences in minimum separation, its horizontal and vertical parts, path length and
run time are printed. Also prints the time per run each way (per core) and the ratio. Exits 1
if any flag differs.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from bench.evalpool import default_workers, pmap
from companion.config import CompanionConfig
from companion.sim.eval.encounters import STANDARD_VARIANTS, VARIANTS, encounter_scenario, sample_encounter
from companion.sim.eval.runner import fly

FLAGS = ("nmac", "los", "completed")
FIGURES = ("min_distance_m", "min_h_m", "min_v_m", "path_length_m", "sim_time_s", "max_dev_m")


def compare_one(index: int, seed: int, variant: str) -> dict[str, Any]:
    """Encounter ``index``'s unequipped run both ways: per-way seconds and the two outcomes."""
    cfg = CompanionConfig()
    sc = encounter_scenario(sample_encounter(index, seed, variant))
    t0 = time.perf_counter()
    sim = fly(sc, cfg, "none", unequipped="simulated")
    t1 = time.perf_counter()
    closed = fly(sc, cfg, "none", unequipped="closed-form")
    t2 = time.perf_counter()
    return {"index": index, "sim": sim, "closed": closed, "sim_s": t1 - t0, "closed_s": t2 - t1}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encounters", type=int, default=1000, help="encounters per variant (default 1000)")
    ap.add_argument("--variants", default=",".join(STANDARD_VARIANTS), help="comma-separated (default: straight, manoeuvring, degraded)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=default_workers())
    args = ap.parse_args(argv)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    bad = [v for v in variants if v not in VARIANTS]
    if bad:
        ap.error(f"--variants: unknown variant {bad[0]!r} (expected some of {', '.join(VARIANTS)})")
    if args.encounters < 1:
        ap.error(f"--encounters must be >= 1, got {args.encounters}")
    failed = False
    print(f"unequipped runs, closed form vs simulated: {args.encounters} encounters per variant, seed {args.seed}")
    for v in variants:
        items = [((i, args.seed, v), {}) for i in range(args.encounters)]
        recs, wall, _ = pmap(compare_one, items, workers=args.workers, label=f"unequipped[{v}]")
        mismatched = {f: sum(r["sim"][f] != r["closed"][f] for r in recs) for f in FLAGS}
        worst = {f: max(abs(r["sim"][f] - r["closed"][f]) for r in recs) for f in FIGURES}
        counts = {f: sum(bool(r["sim"][f]) for r in recs) for f in ("nmac", "los")}
        sim_s = sum(r["sim_s"] for r in recs) / len(recs)
        closed_s = sum(r["closed_s"] for r in recs) / len(recs)
        print(f"  {v}: {len(recs)} encounters in {wall:.0f} s; unequipped NMAC {counts['nmac']}, LoS {counts['los']}")
        print(f"    flags differing: " + ", ".join(f"{f} {n}" for f, n in mismatched.items()))
        print(f"    largest difference: " + ", ".join(f"{f} {d:.3g}" for f, d in worst.items()))
        print(f"    per run: simulated {1e3 * sim_s:.1f} ms, closed form {1e3 * closed_s:.2f} ms "
              f"({sim_s / max(closed_s, 1e-12):.0f}x)")
        failed |= any(mismatched.values())
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
