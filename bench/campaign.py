"""Campaign throughput: the same chunks in a plain loop (unequipped runs simulated, then in
closed form), on Dask with 1 worker and with 2.

    python -m bench.campaign [--encounters N] [--chunk-size N] [--seed S]

Prints paired encounters (none + optimal) per second for each, the closed form's gain on the
plain loop, the 2-worker scaling ratio and the engine's overhead against the plain loop
(target <= 10 %), and checks that all of them gave identical metrics (the closed-form
unequipped runs agree with the simulated ones: see ``python -m bench.unequipped``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time

from companion.sim.campaign import CampaignSpec, run_campaign


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encounters", type=int, default=200)
    ap.add_argument("--chunk-size", type=int, default=20)
    ap.add_argument("--seed", type=int, default=11)
    args = ap.parse_args()
    spec = CampaignSpec(encounters=args.encounters, seed=args.seed, chunk_size=args.chunk_size)
    simulated = CampaignSpec(encounters=args.encounters, seed=args.seed, chunk_size=args.chunk_size,
                             unequipped="simulated")
    rows = []
    metrics = []
    for label, sp, kw in (("loop, none simulated", simulated, {"executor": "loop"}),
                          ("loop (1 process)", spec, {"executor": "loop"}),
                          ("dask, 1 worker", spec, {"executor": "dask", "workers": 1}),
                          ("dask, 2 workers", spec, {"executor": "dask", "workers": 2})):
        out = tempfile.mkdtemp(prefix="bench-campaign-")
        t0 = time.monotonic()
        res = run_campaign(sp, out, progress=False, **kw)
        wall = time.monotonic() - t0
        shutil.rmtree(out, ignore_errors=True)
        rows.append((label, wall, args.encounters / wall))
        metrics.append(res.metrics)
    print(f"campaign throughput, {args.encounters} paired encounters (none + optimal), chunks of {args.chunk_size}, "
          f"{os.cpu_count()} cpus, load {os.getloadavg()[0]:.2f}")
    print(f"  {'executor':22} {'wall s':>8} {'enc/s':>8}")
    for label, wall, rate in rows:
        print(f"  {label:22} {wall:8.1f} {rate:8.2f}")
    sim_rate, loop_rate, one_rate, two_rate = (r[2] for r in rows)
    print(f"  closed-form unequipped runs vs simulated (plain loop): {loop_rate / sim_rate:.2f}x")
    print(f"  scaling 2 workers / 1 worker: {two_rate / one_rate:.2f}x")
    print(f"  overhead of Dask (1 worker) vs the plain loop: {100 * (loop_rate / one_rate - 1):+.1f}% (target <= 10%)")
    print(f"  identical metrics across executors: {metrics[1] == metrics[2] == metrics[3]}; "
          f"closed-form vs simulated unequipped runs: {metrics[0] == metrics[1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
