"""Campaign throughput: the same chunks in a plain loop (unequipped runs simulated, then in
closed form), on Dask with 1 worker and with 2.

    python -m bench.campaign [--encounters N] [--chunk-size N] [--seed S] [--rounds R] [--no-simulated]

Prints paired encounters (none + optimal) per second for each, the closed form's gain on the
plain loop, the 2-worker scaling ratio and the engine's overhead against the plain loop
(target <= 10 %), with the Dask start-up measured on its own (a cluster of one worker started,
sent one task that imports the campaign code, and closed) so that the overhead can be told
apart into start-up and per-encounter cost, and checks that all of them gave identical metrics
(the closed-form unequipped runs agree with the simulated ones: see ``python -m
bench.unequipped``). ``--no-simulated`` leaves out the row with simulated unequipped runs (the
slowest; for long runs). The encounters are split into ``--rounds`` rounds (seeds ``S``,
``S + 1``, ...), each of which runs every executor, in an order rotated from round to round:
on a shared machine the speed drifts by 10-30 % over minutes (the same chunk of 20 encounters
took 8.3-11.6 s in one process from run to run), so executors run one after the other as
whole blocks compare the machine's drift as much as the executors.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time

from companion.sim.campaign import CampaignSpec, run_campaign, start_local_cluster


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encounters", type=int, default=200)
    ap.add_argument("--chunk-size", type=int, default=20)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--rounds", type=int, default=2,
                    help="split the encounters into this many rounds (seeds S, S+1, ...), each running every "
                         "executor, in an order rotated from round to round (default 2)")
    ap.add_argument("--no-simulated", action="store_true", help="leave out the row with simulated unequipped runs")
    args = ap.parse_args()
    if args.rounds < 1 or args.encounters < args.rounds:
        ap.error("--rounds must be >= 1 and at most --encounters")
    labels = ([] if args.no_simulated else ["loop, none simulated"]) + ["loop (1 process)", "dask, 1 worker", "dask, 2 workers"]
    kws = {"loop, none simulated": {"executor": "loop"}, "loop (1 process)": {"executor": "loop"},
           "dask, 1 worker": {"executor": "dask", "workers": 1}, "dask, 2 workers": {"executor": "dask", "workers": 2}}
    startup_s = dask_startup_s()
    wall = dict.fromkeys(labels, 0.0)
    per_round: list[float] = []  # Dask (1 worker) over the plain loop, per round
    identical = simulated_same = True
    for r in range(args.rounds):
        n = args.encounters // args.rounds + (1 if r < args.encounters % args.rounds else 0)
        order = labels[r % len(labels):] + labels[:r % len(labels)]  # rotated: drift of the machine spreads evenly
        got: dict[str, tuple[float, object]] = {}
        for label in order:
            spec = CampaignSpec(encounters=n, seed=args.seed + r, chunk_size=args.chunk_size,
                                unequipped="simulated" if label == "loop, none simulated" else "closed-form")
            out = tempfile.mkdtemp(prefix="bench-campaign-")
            t0 = time.monotonic()
            res = run_campaign(spec, out, progress=False, **kws[label])
            got[label] = (time.monotonic() - t0, res.metrics)
            shutil.rmtree(out, ignore_errors=True)
            wall[label] += got[label][0]
        identical &= got["loop (1 process)"][1] == got["dask, 1 worker"][1] == got["dask, 2 workers"][1]
        if not args.no_simulated:
            simulated_same &= got["loop, none simulated"][1] == got["loop (1 process)"][1]
        per_round.append(got["dask, 1 worker"][0] / got["loop (1 process)"][0] - 1.0)
    print(f"campaign throughput, {args.encounters} paired encounters (none + optimal) in {args.rounds} rounds, chunks of "
          f"{args.chunk_size}, {os.cpu_count()} cpus, load {os.getloadavg()[0]:.2f}")
    print(f"  {'executor':22} {'wall s':>8} {'enc/s':>8}")
    for label in labels:
        print(f"  {label:22} {wall[label]:8.1f} {args.encounters / wall[label]:8.2f}")
    loop_wall, one_wall, two_wall = wall["loop (1 process)"], wall["dask, 1 worker"], wall["dask, 2 workers"]
    if not args.no_simulated:
        print(f"  closed-form unequipped runs vs simulated (plain loop): {wall['loop, none simulated'] / loop_wall:.2f}x")
    print(f"  scaling 2 workers / 1 worker: {one_wall / two_wall:.2f}x")
    print(f"  overhead of Dask (1 worker) vs the plain loop: {100 * (one_wall / loop_wall - 1):+.1f}% (target <= 10%); "
          f"per round {', '.join(f'{100 * x:+.1f}%' for x in per_round)}; Dask start-up alone {startup_s:.1f} s a run")
    print(f"  identical metrics across executors: {identical}"
          + ("" if args.no_simulated else f"; closed-form vs simulated unequipped runs: {simulated_same}"))
    return 0


def _import_campaign() -> bool:
    import companion.sim.campaign  # noqa: F401 - what a worker loads before its first chunk

    return True


def dask_startup_s() -> float:
    """Seconds to start a one-worker local cluster as ``run_campaign`` does, run one task that
    imports the campaign code on the worker, and close it: the fixed cost of the Dask executor."""
    from distributed import Client

    t0 = time.monotonic()
    cluster = start_local_cluster(1)
    client = Client(cluster)
    try:
        client.submit(_import_campaign, pure=False).result()
    finally:
        client.close()
        cluster.close()
    return time.monotonic() - t0


if __name__ == "__main__":
    raise SystemExit(main())
