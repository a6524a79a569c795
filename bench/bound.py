"""The clear-by-bound cycles' gain: ``optimal`` flown with the bound and with the check forced.

    python -m bench.bound [--encounters 40] [--variants straight,manoeuvring] [--seed 1]

Each encounter is flown twice in this process with the fast-time simulator (truth rows not
kept): once with :class:`~companion.planner.optimal.OptimalPlanner` as it flies, once with a
subclass whose ``_surely_clear`` and ``_segments_surely_clear`` never prove anything (so the clearance check runs in every
cycle, as before the bound). The order alternates from encounter to encounter, so the machine's
drift falls on both alike. Prints per variant the runs a second each way, the ratio, how many
cycles each bound settled (the reachable-sphere bound before the trajectories are built, the
segment bound after), and whether every summary was the same (exit 1 if not).
"""

from __future__ import annotations

import argparse
import time

from companion.config import CompanionConfig
from companion.planner.optimal import OptimalPlanner
from companion.sim.eval.encounters import encounter_scenario, sample_encounter
from companion.sim.fastsim import effective_config, run_scenario


class CheckAlways(OptimalPlanner):
    """The planner without the bounds: the clearance check runs in every cycle."""

    def _surely_clear(self, own, path, ta, inflate_m, horizon_s) -> bool:  # noqa: ANN001, ARG002
        return False

    def _segments_surely_clear(self, segs, k, ta, inflate_m, horizon_s) -> bool:  # noqa: ANN001, ARG002
        return False


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encounters", type=int, default=40)
    ap.add_argument("--variants", default="straight,manoeuvring")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    if args.encounters < 1:
        ap.error(f"--encounters must be >= 1, got {args.encounters}")
    cfg = CompanionConfig()
    same = True
    for variant in args.variants.split(","):
        secs = {"bound": 0.0, "check": 0.0}
        settled = on_segments = 0
        for i in range(args.encounters):
            sc = encounter_scenario(sample_encounter(i, args.seed, variant))
            ec = effective_config(cfg, sc)
            summaries = {}
            order = (("bound", OptimalPlanner), ("check", CheckAlways))
            for name, cls in order if i % 2 else order[::-1]:
                planner = cls(ec)
                t0 = time.perf_counter()
                res = run_scenario(sc, cfg, planner=planner, record_truth=False)
                secs[name] += time.perf_counter() - t0
                summaries[name] = {**res.summary, "strategy": None}
                if name == "bound":
                    settled += planner.counters["bound_clear"]
                    on_segments += planner.counters["segment_clear"]
            same &= summaries["bound"] == summaries["check"]
        n = args.encounters
        print(f"{variant:12s} {n} encounters: with the bound {n / secs['bound']:.2f} runs/s, check forced "
              f"{n / secs['check']:.2f} runs/s, {secs['check'] / secs['bound']:.3f}x; bound settled {settled} cycles, the segment bound "
              f"{on_segments} more; "
              f"summaries {'identical' if same else 'DIFFER'}", flush=True)
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
