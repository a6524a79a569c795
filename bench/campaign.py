"""Campaign throughput: the same chunks in a plain loop, on Dask with 1 worker and with 2.

    python -m bench.campaign [--encounters N] [--chunk-size N] [--out DIR]

Prints encounters per second for each, the 2-worker scaling ratio and the engine's overhead
against the plain loop (target <= 10 %), and checks that all three gave identical metrics.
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
    rows = []
    metrics = []
    for label, kw in (("loop (1 process)", {"executor": "loop"}),
                      ("dask, 1 worker", {"executor": "dask", "workers": 1}),
                      ("dask, 2 workers", {"executor": "dask", "workers": 2})):
        out = tempfile.mkdtemp(prefix="bench-campaign-")
        t0 = time.monotonic()
        res = run_campaign(spec, out, progress=False, **kw)
        wall = time.monotonic() - t0
        shutil.rmtree(out, ignore_errors=True)
        rows.append((label, wall, args.encounters / wall))
        metrics.append(res.metrics)
    print(f"campaign throughput, {args.encounters} paired encounters (none + optimal), chunks of {args.chunk_size}, "
          f"{os.cpu_count()} cpus, load {os.getloadavg()[0]:.2f}")
    print(f"  {'executor':18} {'wall s':>8} {'enc/s':>8}")
    for label, wall, rate in rows:
        print(f"  {label:18} {wall:8.1f} {rate:8.2f}")
    loop_rate, one_rate, two_rate = (r[2] for r in rows)
    print(f"  scaling 2 workers / 1 worker: {two_rate / one_rate:.2f}x")
    print(f"  overhead of Dask (1 worker) vs the plain loop: {100 * (loop_rate / one_rate - 1):+.1f}% (target <= 10%)")
    print(f"  identical metrics across executors: {metrics[0] == metrics[1] == metrics[2]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
