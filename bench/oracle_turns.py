"""Does the static path oracle's neglect of the turn radius change its answers? ``python -m
bench.oracle_turns [--rows 10,20,...] [--arenas N] [--workers W] [--out DIR]``.

For each stationary Table 1 arena (``config/arena.yaml`` or ``--arena``) it runs the static
oracle (:func:`companion.sim.eval.oracle.arena_oracle`: no turn limit) and the timed oracle
without movers (:func:`companion.sim.eval.timed_oracle.timed_oracle`: every move turns at most
45 degrees from the last, loiters of one orbit or more, plain A*), and reports per row how many
arenas each finds feasible and the turn-limited path's length over the static one's. Writes
``oracle_turns.json`` and ``oracle_turns.md`` to ``--out`` (default ``out/oracle_turns``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from bench.evalpool import pmap
from companion.sim.eval.arena import DEFAULT_ARENA, ArenaSpec, arena_scenario, load_arena
from companion.sim.eval.oracle import arena_oracle

DEFAULT_ROWS = (10, 20, 30, 40, 60, 70, 100, 150, 200, 300)


def compare_arena(arena: ArenaSpec, n_static: int, index: int, seed: int = 1) -> dict[str, Any]:
    """Both oracles on stationary arena ``index`` of row ``n_static``."""
    sc = arena_scenario(arena, n_static, 0, index, seed)
    obs = np.array([[t.position.north_m, t.position.east_m, t.position.alt_m] for t in sc.traffic],
                   dtype=float).reshape(-1, 3)
    static = arena_oracle(arena, obs)
    turned = arena_oracle(arena, obs, turn_limited=True, weight=1.0)
    return {"row": n_static, "index": index, "static_feasible": bool(static["feasible"]),
            "static_path_m": static["path_length_m"], "turned_feasible": bool(turned["feasible"]),
            "turned_exhausted": bool(turned["exhausted"]), "turned_path_m": turned["path_length_m"],
            "turned_expanded": turned["expanded"]}


def summarise(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per row: arenas, feasible by each oracle, exhausted, and turned / static length
    (median, min, max) over the arenas both solved."""
    out = []
    for row in sorted({r["row"] for r in records}):
        rs = [r for r in records if r["row"] == row]
        ratios = [r["turned_path_m"] / r["static_path_m"] for r in rs
                  if r["static_feasible"] and r["turned_feasible"] and r["static_path_m"]]
        out.append({"stationary": row, "arenas": len(rs), "static_feasible": sum(r["static_feasible"] for r in rs),
                    "turned_feasible": sum(r["turned_feasible"] for r in rs),
                    "turned_exhausted": sum(r["turned_exhausted"] for r in rs),
                    "ratio_median": float(np.median(ratios)) if ratios else None,
                    "ratio_min": min(ratios) if ratios else None, "ratio_max": max(ratios) if ratios else None})
    return out


def markdown(rows: list[dict[str, Any]], command: str, wall_s: float) -> str:
    lines = ["### The static oracle with and without the turn limit", "",
             f"`{command}`; turn-limited = the timed oracle without movers (45 degrees per cell, plain A*). "
             "Length ratio = turn-limited / static path length over the arenas both solved.", "",
             "| stationary | arenas | feasible, static | feasible, turn-limited | exhausted | length ratio median "
             "[min, max] |", "|---|---|---|---|---|---|"]
    for r in rows:
        ratio = "n/a" if r["ratio_median"] is None else \
            f"{r['ratio_median']:.4f} [{r['ratio_min']:.4f}, {r['ratio_max']:.4f}]"
        lines.append(f"| {r['stationary']} | {r['arenas']} | {r['static_feasible']} | {r['turned_feasible']} | "
                     f"{r['turned_exhausted']} | {ratio} |")
    lines += ["", f"Wall time {wall_s:.0f} s."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.oracle_turns", description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", default=",".join(map(str, DEFAULT_ROWS)), help="stationary counts, comma-separated")
    ap.add_argument("--arenas", type=int, default=10, help="arenas per row (default 10)")
    ap.add_argument("--arena", default=str(DEFAULT_ARENA), help="arena file (default config/arena.yaml)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="out/oracle_turns")
    args = ap.parse_args(argv)
    try:
        rows = [int(x) for x in args.rows.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--rows: comma-separated stationary counts, got {args.rows!r}")
    if any(r < 0 for r in rows) or args.arenas < 1:
        ap.error("--rows must be >= 0 and --arenas >= 1")
    arena = load_arena(args.arena)
    items = [((arena, row, i), {"seed": args.seed}) for row in rows for i in range(args.arenas)]
    records, wall, _ = pmap(compare_arena, items, workers=args.workers, label="oracle_turns", chunksize=1)
    summary = summarise(records)
    command = "python -m bench.oracle_turns " + " ".join(sys.argv[1:] if argv is None else argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = markdown(summary, command.strip(), wall)
    for name, body in (("oracle_turns.json", json.dumps({"rows": summary, "records": records}, indent=2) + "\n"),
                       ("oracle_turns.md", text)):
        tmp = out / (name + ".tmp")
        tmp.write_text(body, encoding="utf-8")
        tmp.replace(out / name)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
