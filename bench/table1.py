"""The paper's Table 1, extended: ``python -m bench.table1 [--arenas N] [--rows paper,extended] [--out DIR]``.

For every (stationary, moving) row it flies ``N`` seeded arenas of ``config/arena.yaml`` (see
``companion/sim/eval/arena.py``) with each strategy and reports the success rate (true separation
never below RS and the mission completed within 2x the nominal time) with a 95 % interval,
LoS and incomplete counts, mean and p95 extra path and lateral deviation, the density at which
each strategy first drops below 95 % success, and a plot of success against obstacle count.
Writes ``table1.json``, ``table1.md`` and ``table1.png`` into DIR; progress and ETA on stderr.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

from bench.evalpool import default_workers, pmap
from companion.config import CompanionConfig, ConfigError, load_config
from companion.sim.eval.arena import DEFAULT_ARENA, EXTENDED_ROWS, PAPER_ROWS, load_arena
from companion.sim.eval.metrics import breakdown_density, oracle_row, table1_row
from companion.sim.eval.runner import STRATEGIES, run_arena

GOAL_FACTOR = 5.0  # optimal must hold >= 95 % success at least this many times as far as seed


def parse_rows(spec: str) -> list[tuple[int, int]]:
    rows: list[tuple[int, int]] = []
    for part in spec.split(","):
        part = part.strip()
        if part == "paper":
            rows += PAPER_ROWS
        elif part == "extended":
            rows += EXTENDED_ROWS
        elif part:
            s, _, m = part.partition("/")
            rows.append((int(s), int(m or 0)))
    return list(dict.fromkeys(rows))


def run(rows: list[tuple[int, int]], arenas: int, *, arena_path: Path = DEFAULT_ARENA,
        strategies: tuple[str, ...] = STRATEGIES, seed: int = 1, workers: int | None = None,
        quiet: bool = False, arenas_per_row: dict[tuple[int, int], int] | None = None,
        cfg: CompanionConfig | None = None, noise_m: float | None = None) -> dict[str, Any]:
    """``cfg``: the companion config the arenas refine (RS, altitude limits; None: the defaults);
    ``noise_m``: replaces the arena's report noise (position per horizontal axis and altitude,
    1-sigma metres)."""
    arena = load_arena(arena_path)
    if noise_m is not None:
        if not (noise_m >= 0 and math.isfinite(noise_m)):
            raise ValueError(f"--noise-m: must be a finite number >= 0, got {noise_m}")
        arena = dataclasses.replace(arena, surveillance=dataclasses.replace(
            arena.surveillance, position_noise_m=noise_m, altitude_noise_m=noise_m))
    workers = workers or default_workers()
    counts = {r: (arenas_per_row or {}).get(r, arenas) for r in rows}
    # Big rows first: the pool's tail is then made of short jobs.
    items = [((arena, r[0], r[1], i), {"seed": seed, "strategies": strategies, "cfg": cfg})
             for r in sorted(rows, key=lambda r: -(r[0] + 2 * r[1])) for i in range(counts[r])]
    records, wall, busy = pmap(run_arena, items, workers=workers, label="table1", quiet=quiet, chunksize=1)
    by_row: dict[tuple[int, int], list[dict[str, Any]]] = {r: [] for r in rows}
    for rec in records:
        by_row[tuple(rec["row"])].append(rec)  # type: ignore[index]
    table = {r: {s: table1_row(by_row[r], s) for s in strategies} for r in rows}
    oracle = {r: {s: oracle_row(by_row[r], s) for s in strategies if s != "none"} for r in rows}
    density = {s: breakdown_density(table, s) for s in strategies}
    goal = None
    if "seed" in strategies and "optimal" in strategies:
        seed_hold = density["seed"]["stationary"]["holds_to_total"]
        opt_hold = density["optimal"]["stationary"]["holds_to_total"]
        opt_never_dropped = density["optimal"]["stationary"]["first_below"] is None
        # When seed is below 95 % from the first row on, its reach is "less than the smallest
        # row": that row's count is the (generous to seed) reference, never zero.
        st_rows = sorted(r[0] for r in rows if r[1] == 0)
        reference = seed_hold if seed_hold > 0 else (st_rows[0] if st_rows else 0)
        goal = {"seed_holds_to": seed_hold, "optimal_holds_to": opt_hold, "reference": reference,
                "optimal_never_dropped": opt_never_dropped,
                "factor": (opt_hold / reference) if reference > 0 else None,
                "met": reference > 0 and opt_hold >= GOAL_FACTOR * reference}
    return {"arena": str(arena_path), "noise_m": [arena.surveillance.position_noise_m, arena.surveillance.altitude_noise_m],
            "arenas_per_row": {f"{r[0]}/{r[1]}": counts[r] for r in rows}, "seed": seed,
            "workers": workers, "strategies": list(strategies), "wall_s": wall, "cpu_s": busy,
            "rows": [{"stationary": r[0], "moving": r[1], **{s: table[r][s] for s in strategies},
                      "oracle": oracle[r]} for r in rows],
            "density": density, "goal": goal}


def markdown(res: dict[str, Any], command: str = "") -> str:
    strategies = res["strategies"]
    noise = res.get("noise_m") or [0.0, 0.0]
    lines = ["### Table 1, extended (config/arena.yaml"
             + (f"; report noise {noise[0]:g} m horizontal, {noise[1]:g} m vertical, 1-sigma" if any(noise) else "")
             + ")", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += ["Success = true separation never below RS (150 m) and mission completed within 2x the nominal time. "
              "Success with 95 % interval (Wilson; rule of three at 0 % or 100 %); path extra = flown / nominal - 1; "
              "dev = largest lateral deviation from the route; transfers = mission transfers per arena "
              "(avoidance uploads plus restores; target <= 4 in an obstacle field).", ""]
    hdr = "| stationary | moving | arenas | " + " | ".join(f"{s} success" for s in strategies) + " | " + \
          " | ".join(f"{s} LoS / incompl." for s in strategies if s != "none") + " | " + \
          " | ".join(f"{s} path extra mean / p95, dev mean / p95" for s in strategies if s != "none") + " | " + \
          " | ".join(f"{s} transfers median / max" for s in strategies if s != "none") + " |"
    lines += [hdr, "|" + "---|" * (hdr.count("|") - 1)]
    for row in res["rows"]:
        cells = [str(row["stationary"]), str(row["moving"]), str(row[strategies[0]]["arenas"])]
        for s in strategies:
            e = row[s]["success"]
            cells.append(f"{100 * e['value']:.0f}% [{100 * e['lo']:.0f}, {100 * e['hi']:.0f}]")
        for s in strategies:
            if s != "none":
                cells.append(f"{row[s]['los']} / {row[s]['incomplete']}")
        for s in strategies:
            if s != "none":
                r = row[s]
                cells.append(f"{100 * r['path_extra_mean']:.1f}% / {100 * (r['path_extra_p95'] or 0):.1f}%, "
                             f"{r['max_dev_mean_m']:.0f} / {r['max_dev_p95_m'] or 0:.0f} m")
        for s in strategies:
            if s != "none":
                r = row[s]
                cells.append(f"{r['transfers_median']:.0f} / {r['transfers_max']}" if r.get("transfers_median") is not None
                             else "n/a")
        lines.append("| " + " | ".join(cells) + " |")
    orows = [r for r in res["rows"] if r.get("oracle") and any(v is not None for v in r["oracle"].values())]
    if orows:
        ostrats = [s for s in strategies if s != "none"]
        lines += ["", "Against the path oracle (`companion/sim/eval/oracle.py`: perfect knowledge of the static "
                  "field, a lattice search for a path >= RS from every obstacle inside the altitude band; for the "
                  "mixed rows `companion/sim/eval/timed_oracle.py`, which also knows the moving traffic's "
                  "straight-line future and keeps RS from it, with 45-degree turns per cell, loiters of one orbit "
                  "or more and the time limit, by weighted A* (weight 1.2: its path lengths are upper bounds)). "
                  "Feasible = the oracle found a clear path (a proof); exhausted = arenas whose timed search hit "
                  "its budget (counted infeasible); loitering = feasible arenas whose oracle path waits in an orbit; "
                  "success among feasible with its interval; path ratio = flown "
                  "length / the oracle's path length over the arenas solved (median / p95).", "",
                  "| stationary | moving | arenas | feasible | exhausted | oracle path median | loitering | "
                  + " | ".join(f"{s} success among feasible" for s in ostrats)
                  + " | " + " | ".join(f"{s} path ratio" for s in ostrats) + " |",
                  "|" + "---|" * (7 + 2 * len(ostrats))]
        for row in orows:
            o = row["oracle"]
            first = next(v for v in o.values() if v is not None)
            cells = [str(row["stationary"]), str(row["moving"]), str(first["arenas"]), str(first["feasible"]),
                     str(first.get("exhausted", 0)),
                     "n/a" if first.get("oracle_path_median_m") is None else f"{first['oracle_path_median_m']:,.0f} m",
                     str(first.get("loitering", 0)) if row["moving"] else "-"]
            for s in ostrats:
                e = o[s]["success_among_feasible"]
                cells.append("n/a" if e["value"] is None else
                             f"{100 * e['value']:.0f}% [{100 * e['lo']:.0f}, {100 * e['hi']:.0f}]")
            for s in ostrats:
                m, p95 = o[s]["path_ratio_median"], o[s]["path_ratio_p95"]
                cells.append("n/a" if m is None else f"{m:.3f} / {p95:.3f}")
            lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Density at which success first drops below 95 % (by total obstacle count):", ""]
    for s, d in res["density"].items():
        for fam in ("stationary", "mixed"):
            x = d[fam]
            if not x.get("rows", 1):
                continue  # no row of this family was run
            where = f"first below at {x['first_below'][0]}/{x['first_below'][1]}" if x["first_below"] else "never (in the rows run)"
            lines.append(f"- {s}, {fam} rows: holds >= 95 % up to {x['holds_to_total']} obstacles; {where}")
    g = res.get("goal")
    if g:
        lines += ["", f"Goal (optimal holds >= 95 % at least {GOAL_FACTOR:.0f}x as far as seed, stationary rows): "
                  f"seed to {g['seed_holds_to']}"
                  f"{' (below 95 % from the first row: reference ' + str(g['reference']) + ')' if g['seed_holds_to'] == 0 else ''}"
                  f", optimal to {g['optimal_holds_to']}"
                  f"{' (never dropped in the rows run)' if g['optimal_never_dropped'] else ''}: "
                  f"{'met' if g['met'] else 'MISSED'}."]
    lines += ["", f"Wall time {res['wall_s']:.0f} s on {res['workers']} workers ({res['cpu_s']:.0f} CPU-s)."]
    return "\n".join(lines) + "\n"


def plot(res: dict[str, Any], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    colours = {"none": "tab:gray", "seed": "tab:orange", "optimal": "tab:blue"}
    for ax, fam, keep in ((axes[0], "stationary only", lambda r: r["moving"] == 0),
                          (axes[1], "mixed (stationary + moving)", lambda r: r["moving"] > 0)):
        rows = sorted((r for r in res["rows"] if keep(r)), key=lambda r: r["stationary"] + r["moving"])
        if not rows:
            ax.set_visible(False)
            continue
        x = [r["stationary"] + r["moving"] for r in rows]
        for s in res["strategies"]:
            y = [100 * r[s]["success"]["value"] for r in rows]
            lo = [100 * (r[s]["success"]["value"] - r[s]["success"]["lo"]) for r in rows]
            hi = [100 * (r[s]["success"]["hi"] - r[s]["success"]["value"]) for r in rows]
            ax.errorbar(x, y, yerr=[lo, hi], marker="o", ms=4, capsize=3, label=s, color=colours.get(s))
        ax.axhline(95, color="red", lw=0.8, ls="--", label="95 %")
        ax.set_xlabel("obstacles (stationary + moving)")
        ax.set_title(fam)
        ax.grid(alpha=0.3)
    shown = [ax for ax in axes if ax.get_visible()] or [axes[0]]  # the family run when only one was
    shown[0].set_ylabel("success (%)")
    shown[0].set_ylim(-5, 105)
    shown[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def write(res: dict[str, Any], out_dir: Path, command: str = "") -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    plot(res, out_dir / "table1.png")
    for name, text in (("table1.json", json.dumps(res, indent=2) + "\n"), ("table1.md", markdown(res, command))):
        tmp = out_dir / (name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, out_dir / name)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.table1", description=__doc__.splitlines()[0])
    ap.add_argument("--arenas", type=int, default=50, help="seeded arenas per row and strategy (default 50)")
    ap.add_argument("--rows", default="paper,extended", help="paper, extended and/or S/M pairs, comma-separated")
    ap.add_argument("--arena", default=str(DEFAULT_ARENA), help="arena file (default config/arena.yaml)")
    ap.add_argument("--strategies", default=",".join(STRATEGIES))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=default_workers())
    ap.add_argument("--out", default="out/bench")
    ap.add_argument("--config", default=None, help="companion config YAML the arenas refine (default: the built-in defaults)")
    ap.add_argument("--noise-m", type=float, default=None,
                    help="report position and altitude noise, 1-sigma metres (default: the arena file's, 0 in config/arena.yaml)")
    args = ap.parse_args(argv)
    try:
        rows = parse_rows(args.rows)
        cfg = load_config(args.config) if args.config else None
        res = run(rows, args.arenas, arena_path=Path(args.arena), strategies=tuple(args.strategies.split(",")),
                  seed=args.seed, workers=args.workers, cfg=cfg, noise_m=args.noise_m)
    except (ConfigError, ValueError) as exc:
        print(f"bench.table1: error: {exc}", file=sys.stderr)
        return 1
    write(res, Path(args.out), "python -m bench.table1 " + " ".join(argv if argv is not None else sys.argv[1:]))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
