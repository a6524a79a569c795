"""``companion campaign``: a seeded encounter campaign on Dask (local cluster by default).

The encounters are flown with the configuration of ``companion --config FILE`` (the built-in
defaults without it); the whole configuration is part of the campaign's identity, so a resumed
campaign refuses checkpoints flown with other settings."""

from __future__ import annotations

import argparse
import sys

from companion.config import config_to_dict, load_config
from companion.sim.campaign import CampaignError, CampaignSpec, run_campaign


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--encounters", type=int, required=True, metavar="N", help="number of encounters")
    parser.add_argument("--seed", type=int, default=1, metavar="S", help="encounter-set seed (default 1)")
    parser.add_argument("--variant", default="straight", metavar="V",
                        help="encounter variant: straight | manoeuvring | degraded | well_clear (sampled around the crewed "
                        "well-clear volume, safety.crewed_volume; default straight)")
    parser.add_argument("--with-seed", action="store_true", help="also fly the paper's seed strategy")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="Dask scheduler address (tcp://HOST:8786); default: a local cluster on every core")
    parser.add_argument("--workers", type=int, metavar="N", help="local cluster size (default: all cores)")
    parser.add_argument("--chunk-size", type=int, default=250, metavar="N", help="encounters per task (default 250)")
    parser.add_argument("--executor", choices=("dask", "loop"), default="dask",
                        help="dask (default) or loop: the same chunks in this process, for comparison")
    parser.add_argument("--unequipped", choices=("closed-form", "simulated"), default="closed-form",
                        help="how the unequipped runs are made: closed-form (default; exact for the encounter "
                        "sets' straight leg, simulated otherwise) or simulated (the 50 Hz loop, for comparison)")
    parser.add_argument("--out", metavar="DIR", default="out/campaign",
                        help="checkpoints, metrics.json and worst-encounter scenarios (default out/campaign)")
    parser.add_argument("--worst", type=int, default=10, metavar="K", help="worst encounters to save (default 10)")


def _fmt(e: dict) -> str:
    if e.get("value") is None:
        return "n/a"
    return f"{e['value']:.4g} [{e['lo']:.4g}, {e['hi']:.4g}] ({e['method']})"


def run(args: argparse.Namespace) -> int:
    strategies = ("none", "optimal", "seed") if args.with_seed else ("none", "optimal")
    config_file = getattr(args, "config", None)
    # a bad file is one line from the dispatcher (ConfigError), as for every command
    config = config_to_dict(load_config(config_file)) if config_file else None
    try:
        spec = CampaignSpec(encounters=args.encounters, seed=args.seed, variant=args.variant,
                            strategies=strategies, chunk_size=args.chunk_size, unequipped=args.unequipped,
                            config=config)
        res = run_campaign(spec, args.out, executor=args.executor, scheduler=args.scheduler,
                           workers=args.workers, worst_k=args.worst)
    except (CampaignError, ValueError) as exc:
        print(f"companion campaign: error: {exc}", file=sys.stderr)
        return 1
    n = spec.encounters
    print(f"campaign seed {spec.seed} ({spec.variant}): {n} encounters in {res.wall_s:.1f} s "
          f"({n / max(res.wall_s, 1e-9):.1f}/s; {res.computed_chunks} chunks computed, {res.resumed_chunks} resumed)")
    print(f"  config: {config_file if config_file else 'built-in defaults'}")
    for s, m in res.metrics.items():
        print(f"  {s}: NMAC {m['nmac_rate']['k']} (unequipped {m['nmac_unequipped']['k']}), "
              f"loss of separation {m['los_rate']['k']} (unequipped {m['los_unequipped']['k']})")
        print(f"    risk ratio {_fmt(m['risk_ratio'])}; LoS ratio {_fmt(m['los_ratio'])}")
        print(f"    nuisance {_fmt(m['nuisance_rate'])}; NMAC rate {_fmt(m['nmac_rate'])}")
    if res.worst:
        w = res.worst[0]
        print(f"  worst: encounter {w['index']} at {w['min_distance_m']:.1f} m; scenarios in {args.out}/worst/")
    print(f"  metrics: {args.out}/metrics.json")
    return 0
