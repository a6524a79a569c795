"""Encounter-set safety metrics: ``python -m bench.encounters [--n N] [--variants ...] [--out DIR]``.

Flies ``N`` seeded pairwise encounters per variant (``straight``, ``manoeuvring``,
``degraded``; see ``companion/sim/eval/encounters.py``) with every strategy (``none`` is the paired
unequipped baseline) on ``--workers`` processes, and writes ``encounters.json``,
``encounters.md`` and ``encounters.png`` (equipped versus unequipped miss distance) into DIR.
Progress and ETA go to stderr. Exit status 0; thresholds are checked by ``bench.run --check``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from bench.evalpool import default_workers, pmap
from companion.config import CompanionConfig
from companion.sim.eval.encounters import STANDARD_VARIANTS, VARIANTS
from companion.sim.eval.metrics import encounter_metrics, target_verdicts
from companion.sim.eval.runner import STRATEGIES, run_encounter


def run(n: int, *, variants: tuple[str, ...] = STANDARD_VARIANTS, strategies: tuple[str, ...] = STRATEGIES, seed: int = 1,
        workers: int | None = None, quiet: bool = False, cfg: CompanionConfig | None = None,
        keep_records: bool = False) -> dict[str, Any]:
    """Fly the encounter sets and compute the metrics (a JSON-able dict)."""
    if "none" not in strategies:
        strategies = ("none",) + tuple(strategies)
    workers = workers or default_workers()
    cfg = cfg or CompanionConfig()
    out: dict[str, Any] = {"n": n, "seed": seed, "workers": workers, "strategies": list(strategies), "variants": {},
                           "nmac": {"horizontal_m": 152.4, "vertical_m": 30.5},
                           "safety_volume": {"kind": cfg.safety.volume, "radius_m": cfg.safety.radius_m,
                                             "height_m": cfg.safety.height_m}}
    for v in variants:
        items = [((i,), {"seed": seed, "variant": v, "strategies": tuple(strategies), "cfg": cfg}) for i in range(n)]
        records, wall, busy = pmap(run_encounter, items, workers=workers, label=f"encounters[{v}]", quiet=quiet)
        sim_s = sum(r["runs"][s]["sim_time_s"] for r in records for s in strategies)
        per = {s: encounter_metrics(records, s) for s in strategies if s != "none"}
        entry: dict[str, Any] = {
            "metrics": per,
            "targets": {s: target_verdicts(m, v) for s, m in per.items()},
            "wall_s": wall, "cpu_s": busy,
            "encounters_per_s_per_core": n / busy if busy > 0 else None,
            "encounters_per_s_wall": n / wall if wall > 0 else None,
            "runs_per_encounter": len(strategies),
            "sim_s_per_wall_s_per_core": sim_s / busy if busy > 0 else None,
        }
        if keep_records:
            entry["records"] = records
        out["variants"][v] = entry
    return out


def _e(d: dict[str, Any], pct: bool = False) -> str:
    if d["value"] is None:
        return "n/a"
    f = (lambda x: f"{100 * x:.2f}%") if pct else (lambda x: f"{x:.3g}")
    tag = " (rule of 3)" if d["method"] == "rule-of-three" and d["value"] == 0 else ""
    return f"{f(d['value'])} [{f(d['lo'])}, {f(d['hi'])}]{tag}"


def _p(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.2f}%"


def _transfers(m: dict[str, Any]) -> str:
    """Mission transfers (uploads + restores) per manoeuvred encounter; the single-threat target
    is one avoidance and one restore, so '> 2' is the share that needed more."""
    if m.get("transfers_per_manoeuvred") is None:
        return "n/a"
    return f"{m['transfers_per_manoeuvred']:.2f}, {m['transfers_max']}; {_e(m['over_two_transfers'], True)}"


def markdown(res: dict[str, Any], command: str = "") -> str:
    per = res.get("n_per_variant")
    counts = ", ".join(f"{n} {v}" for v, n in per.items()) if per else f"{res['n']} encounters per variant"
    lines = [f"### Encounter sets ({counts}, seed {res['seed']})", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    sv = res["safety_volume"]
    lines += [f"NMAC: 152.4 m horizontal and 30.5 m vertical. Safety volume: {sv['kind']} RS {sv['radius_m']} m. "
              "Intervals 95 % (Wilson; rule of three for zero events; paired bootstrap for ratios).", ""]
    hdr = ("| variant | strategy | unequipped NMAC | risk ratio | LoS ratio | nuisance rate | flicker/enc | "
           "reversals/enc | path extra median / p95 | max dev median / p95 | incomplete | "
           "transfers / manoeuvred enc. (mean, max; > 2) |")
    lines += [hdr, "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for v, entry in res["variants"].items():
        for s, m in entry["metrics"].items():
            lines.append(
                f"| {v} | {s} | {m['nmac_unequipped']['k']}/{m['encounters']} | {_e(m['risk_ratio'])} | "
                f"{_e(m['los_ratio'])} | {_e(m['nuisance_rate'], True)} | {m['flicker_per_encounter']:.3f} | "
                f"{m['reversals_per_encounter']:.3f} | {_p(m['path_extra_median'])} / {_p(m['path_extra_p95'])} | "
                f"{m['max_dev_median_m']:.0f} / {m['max_dev_p95_m']:.0f} m | {_e(m['incomplete_rate'], True)} | "
                f"{_transfers(m)} |")
    lines.append("")
    judged = [(v, s, t) for v, entry in res["variants"].items() for s, t in entry.get("targets", {}).items()]
    if judged:
        lines += ["Targets: point value / upper 95 % bound (nuisance: <= 5 % for straight intruders with ideal "
                  "surveillance, <= 10 % for the other sets; the other targets are the same for every set).", "",
                  "| variant | strategy | risk ratio <= 0.01 | LoS ratio <= 0.05 | nuisance rate | median path extra <= 3% |",
                  "|---|---|---|---|---|---|"]
        for v, s, t in judged:
            cells = [f"{v}", f"{s}"]
            for key in ("risk_ratio", "los_ratio", "nuisance_rate", "path_extra_median"):
                x = t[key]
                verdict = "met" if x["met"] else "MISSED"
                if x["met"] and not x["demonstrated"]:
                    verdict += " (bound not yet below target)"
                val = "n/a" if x["value"] is None else f"{x['value']:.3g}"
                hi = "n/a" if x["upper_95"] is None else f"{x['upper_95']:.3g}"
                bound = f" (<= {100 * x['target']:.0f}%)" if key == "nuisance_rate" else ""
                cells.append(f"{val} / {hi}{bound}: {verdict}")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["Throughput (fast-time simulator, all strategies of an encounter counted as one encounter):", ""]
    for v, entry in res["variants"].items():
        lines.append(f"- {v}: {entry['encounters_per_s_per_core']:.2f} encounters/s per core "
                     f"({entry['runs_per_encounter']} runs each; {entry['sim_s_per_wall_s_per_core']:.0f} sim-s per "
                     f"wall-s per core), {entry['encounters_per_s_wall']:.2f}/s on {res['workers']} workers")
    return "\n".join(lines) + "\n"


def plot(res: dict[str, Any], path: Path) -> bool:
    """Equipped versus unequipped minimum separation, per variant (needs kept records)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    vs = [v for v, e in res["variants"].items() if "records" in e]
    if not vs:
        return False
    fig, axes = plt.subplots(1, len(vs), figsize=(5 * len(vs), 4.5), squeeze=False)
    rs = res["safety_volume"]["radius_m"]
    for ax, v in zip(axes[0], vs):
        recs = res["variants"][v]["records"]
        x = [r["runs"]["none"]["min_distance_m"] for r in recs]
        for s, c in (("seed", "tab:orange"), ("optimal", "tab:blue")):
            if s in recs[0]["runs"]:
                ax.scatter(x, [r["runs"][s]["min_distance_m"] for r in recs], s=5, alpha=0.5, c=c, label=s)
        ax.axhline(rs, color="red", lw=0.8, ls="--", label=f"RS {rs:.0f} m")
        ax.axvline(rs, color="red", lw=0.8, ls=":")
        ax.set_xlim(0, 700)
        ax.set_ylim(0, 800)
        ax.set_xlabel("unequipped min separation (m)")
        ax.set_ylabel("equipped min separation (m)")
        ax.set_title(f"{v} ({len(recs)} encounters)")
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def write(res: dict[str, Any], out_dir: Path, command: str = "") -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    plot(res, out_dir / "encounters.png")
    slim = {**res, "variants": {v: {k: x for k, x in e.items() if k != "records"} for v, e in res["variants"].items()}}
    _atomic(out_dir / "encounters.json", json.dumps(slim, indent=2) + "\n")
    _atomic(out_dir / "encounters.md", markdown(res, command))


def _atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.encounters", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="encounters per variant (default 1000)")
    ap.add_argument("--variants", default=",".join(STANDARD_VARIANTS))
    ap.add_argument("--strategies", default=",".join(STRATEGIES))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=default_workers())
    ap.add_argument("--out", default="out/bench")
    args = ap.parse_args(argv)
    variants = tuple(v for v in args.variants.split(",") if v)
    bad = [v for v in variants if v not in VARIANTS]
    if bad or args.n < 1:
        print(f"bench.encounters: error: unknown variant {bad[0]!r}" if bad else "bench.encounters: error: --n must be >= 1",
              file=sys.stderr)
        return 1
    res = run(args.n, variants=variants, strategies=tuple(args.strategies.split(",")), seed=args.seed,
              workers=args.workers, keep_records=True)
    write(res, Path(args.out), "python -m bench.encounters " + " ".join(argv if argv is not None else sys.argv[1:]))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
