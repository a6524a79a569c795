"""``make bench`` / ``make bench-quick``: every table and plot into ``out/bench/``.

    python -m bench.run [--quick] [--out DIR] [--workers N] [--encounters N] [--arenas N]
                        [--skip table1,encounters,perf] [--check]

Full mode: 100,000 encounters of straight intruders with ideal surveillance plus 10,000 each of
the manoeuvring and degraded variants, every Table 1 row (paper + extended) with 50 arenas, and
the performance figures; this takes hours on 2 cores. Quick mode (``--quick``): 1,000 straight
encounters and 250 of each variant, the paper's Table 1 rows with 10 arenas and the extended
rows with 4, and the quick performance figures (about half an hour on 2 cores).

Writes ``table1.{md,json,png}``, ``encounters.{md,json,png}``, ``perf.{md,json}`` and a combined
``README.md`` in DIR. ``--check`` exits 1 when a figure falls past its floor (:data:`FLOORS`), so
that a change that breaks avoidance cannot land unnoticed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from bench import encounters as enc_bench
from bench import perf as perf_bench
from bench import table1 as t1_bench
from bench.evalpool import default_workers
from companion.sim.eval.arena import EXTENDED_ROWS, PAPER_ROWS

#: Regression floors checked with ``--check`` (loose enough not to trip on noise of a
#: seeded quick run, tight enough to catch a broken planner).
FLOORS = {
    "optimal_risk_ratio_max": 0.1,      # straight, ideal surveillance
    "optimal_los_ratio_max": 0.2,
    "optimal_success_min": {"20/0": 0.9, "10/2": 0.9},
}


def check(table1: dict[str, Any] | None, encs: dict[str, Any] | None) -> list[str]:
    """The floors that the figures break (empty: all fine)."""
    bad: list[str] = []
    if encs is not None and "straight" in encs["variants"]:
        m = encs["variants"]["straight"]["metrics"].get("optimal")
        if m is not None:
            rr, lr = m["risk_ratio"]["value"], m["los_ratio"]["value"]
            if rr is None or rr >= FLOORS["optimal_risk_ratio_max"]:
                bad.append(f"optimal risk ratio {rr} not below {FLOORS['optimal_risk_ratio_max']}")
            if lr is None or lr >= FLOORS["optimal_los_ratio_max"]:
                bad.append(f"optimal LoS ratio {lr} not below {FLOORS['optimal_los_ratio_max']}")
    if table1 is not None:
        for row in table1["rows"]:
            key = f"{row['stationary']}/{row['moving']}"
            floor = FLOORS["optimal_success_min"].get(key)
            if floor is not None and "optimal" in row:
                v = row["optimal"]["success"]["value"]
                if v < floor:
                    bad.append(f"optimal Table 1 success on {key} is {v:.2f} < {floor}")
    return bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.run", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the quick mode (CI-sized figures)")
    ap.add_argument("--out", default="out/bench")
    ap.add_argument("--workers", type=int, default=default_workers())
    ap.add_argument("--encounters", type=int, help="straight encounters (default 1,000 quick / 100,000 full)")
    ap.add_argument("--variant-encounters", type=int, help="encounters per other variant (250 quick / 10,000 full)")
    ap.add_argument("--arenas", type=int, help="arenas per Table 1 row (default 10 quick / 50 full)")
    ap.add_argument("--skip", default="", help="comma-separated parts to skip: table1, encounters, perf")
    ap.add_argument("--check", action="store_true", help="exit 1 if a figure falls past its floor")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    skip = {s for s in args.skip.split(",") if s}
    command = "python -m bench.run " + " ".join(argv if argv is not None else sys.argv[1:])
    n_straight = args.encounters or (1_000 if args.quick else 100_000)
    n_variant = args.variant_encounters if args.variant_encounters is not None else (250 if args.quick else 10_000)
    arenas = args.arenas or (10 if args.quick else 50)
    per_row = {r: (4 if args.quick and args.arenas is None else arenas) for r in EXTENDED_ROWS}
    sections: list[str] = []
    t1 = encs = None
    t0 = time.perf_counter()
    if "table1" not in skip:
        t1 = t1_bench.run(list(PAPER_ROWS) + list(EXTENDED_ROWS), arenas, workers=args.workers, arenas_per_row=per_row)
        t1_bench.write(t1, out, command)
        sections.append(t1_bench.markdown(t1))
    if "encounters" not in skip:
        encs = enc_bench.run(n_straight, variants=("straight",), workers=args.workers, keep_records=True)
        if n_variant > 0:
            more = enc_bench.run(n_variant, variants=("manoeuvring", "degraded"), workers=args.workers, keep_records=True)
            encs["variants"].update(more["variants"])
            encs["n_per_variant"] = {"straight": n_straight, "manoeuvring": n_variant, "degraded": n_variant}
        enc_bench.write(encs, out, command)
        sections.append(enc_bench.markdown(encs))
    if "perf" not in skip:
        p = perf_bench.run(quick=args.quick)
        tmp = out / "perf.json.tmp"
        tmp.write_text(json.dumps(p, indent=2, default=str) + "\n", encoding="utf-8")
        os.replace(tmp, out / "perf.json")
        md = perf_bench.markdown(p)
        (out / "perf.md").write_text(md, encoding="utf-8")
        sections.append(md)
    failures = check(t1, encs)
    head = [f"# Benchmark figures ({'quick' if args.quick else 'full'} mode)", "", f"Command: `{command}`",
            f"Total wall time: {time.perf_counter() - t0:.0f} s on {args.workers} workers.", ""]
    if failures:
        head += ["**Regression floors broken:**", ""] + [f"- {f}" for f in failures] + [""]
    text = "\n".join(head) + "\n" + "\n".join(sections)
    tmp = out / "README.md.tmp"
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, out / "README.md")
    print(text)
    if failures and args.check:
        for f in failures:
            print(f"bench.run: FLOOR BROKEN: {f}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
