"""Benchmark of conflict detection: ``python -m bench.detect [--quick] [--json FILE]``.

For N = 1 ... 10,000 tracks it times :func:`companion.core.detection.detect_conflicts` (sphere and
cylinder volumes) and, as a floor, one bare numpy dot product over the same ``(N, 3)`` arrays
(``np.einsum('ij,ij->i', pos, vel)``). Floor and detection are timed in interleaved repeats so
that both see the same machine load (the machine may be shared); medians are reported.
Also times :func:`entry_exit_times` on a planner-shaped ``(K, S, N)`` problem for reference.

Targets: 10,000 tracks in under 2 ms and within 3x of the floor; 100 tracks within 10x of the
floor (where a fixed per-call cost dominates).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import sys
import time
from typing import Callable

import numpy as np

from companion.core.detection import SafetyVolume, detect_conflicts, entry_exit_times

SIZES = (1, 10, 100, 1_000, 10_000)
TARGET_N = 10_000
TARGET_MS = 2.0
TARGET_RATIO = 3.0
TARGET_SMALL_N = 100
TARGET_SMALL_RATIO = 10.0


def _scene(n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Ownship at 100 m flying north at 20 m/s; n tracks within 10 km, up to 60 m/s."""
    rng = np.random.default_rng(seed)
    own_p = np.array([0.0, 0.0, -100.0])
    own_v = np.array([20.0, 0.0, 0.0])
    pos = np.empty((n, 3))
    pos[:, :2] = rng.uniform(-10_000.0, 10_000.0, (n, 2))
    pos[:, 2] = rng.uniform(-600.0, 0.0, n)
    vel = np.empty((n, 3))
    vel[:, :2] = rng.uniform(-60.0, 60.0, (n, 2))
    vel[:, 2] = rng.uniform(-5.0, 5.0, n)
    return own_p, own_v, pos, vel


def _batch_size(fn: Callable[[], object], budget_s: float) -> int:
    """Calls per timed batch so that one batch takes about ``budget_s``."""
    fn()
    t0 = time.perf_counter()
    k = 0
    while time.perf_counter() - t0 < budget_s / 4 and k < 100_000:
        fn()
        k += 1
    per_call = (time.perf_counter() - t0) / max(k, 1)
    return max(1, int(budget_s / max(per_call, 1e-9)))


def _interleaved(fns: dict[str, Callable[[], object]], repeats: int, budget_s: float) -> dict[str, float]:
    """Median seconds per call of each function, timed in interleaved batches."""
    sizes = {name: _batch_size(fn, budget_s) for name, fn in fns.items()}
    samples: dict[str, list[float]] = {name: [] for name in fns}
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            for name, fn in fns.items():
                k = sizes[name]
                t0 = time.perf_counter()
                for _ in range(k):
                    fn()
                samples[name].append((time.perf_counter() - t0) / k)
    finally:
        if gc_was_enabled:
            gc.enable()
    return {name: float(np.median(v)) for name, v in samples.items()}


def run(quick: bool = False) -> dict:
    repeats = 7 if quick else 31
    budget_s = 0.004 if quick else 0.01
    sphere = SafetyVolume(kind="sphere", radius_m=150.0)
    cylinder = SafetyVolume(kind="cylinder", radius_m=150.0, half_height_m=50.0)
    rows = []
    for n in SIZES:
        own_p, own_v, pos, vel = _scene(n)
        med = _interleaved(
            {
                "floor": lambda: np.einsum("ij,ij->i", pos, vel),
                "sphere": lambda: detect_conflicts(own_p, own_v, pos, vel, sphere, 60.0),
                "cylinder": lambda: detect_conflicts(own_p, own_v, pos, vel, cylinder, 60.0),
            },
            repeats,
            budget_s,
        )
        rows.append(
            {
                "n_tracks": n,
                "sphere_us": med["sphere"] * 1e6,
                "cylinder_us": med["cylinder"] * 1e6,
                "floor_us": med["floor"] * 1e6,
                "sphere_ratio": med["sphere"] / med["floor"],
                "cylinder_ratio": med["cylinder"] / med["floor"],
            }
        )
    # A planner-shaped call: K candidates x S segments x N tracks.
    k, s, n = 30, 4, 1000
    rng = np.random.default_rng(2)
    rel_p = rng.uniform(-5000.0, 5000.0, (k, s, n, 3))
    rel_v = rng.uniform(-60.0, 60.0, (k, s, n, 3))
    t_max = rng.uniform(5.0, 40.0, (k, s, 1))
    plan = _interleaved(
        {
            "sphere": lambda: entry_exit_times(rel_p, rel_v, sphere, t_max, 20.0),
            "cylinder": lambda: entry_exit_times(rel_p, rel_v, cylinder, t_max, 20.0),
        },
        max(3, repeats // 4),
        budget_s,
    )
    target_row = next(r for r in rows if r["n_tracks"] == TARGET_N)
    worst_ratio = max(target_row["sphere_ratio"], target_row["cylinder_ratio"])
    worst_ms = max(target_row["sphere_us"], target_row["cylinder_us"]) / 1000.0
    small_row = next(r for r in rows if r["n_tracks"] == TARGET_SMALL_N)
    worst_small = max(small_row["sphere_ratio"], small_row["cylinder_ratio"])
    return {
        "benchmark": "detect",
        "quick": quick,
        "repeats": repeats,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "load_average": list(os.getloadavg()),
        "rows": rows,
        "entry_exit_times": {
            "shape": [k, s, n],
            "sphere_ms": plan["sphere"] * 1e3,
            "cylinder_ms": plan["cylinder"] * 1e3,
        },
        "target": {
            "n_tracks": TARGET_N,
            "max_ms": TARGET_MS,
            "max_ratio": TARGET_RATIO,
            "worst_ms": worst_ms,
            "worst_ratio": worst_ratio,
            "time_met": worst_ms < TARGET_MS,
            "ratio_met": worst_ratio <= TARGET_RATIO,
            "small_n_tracks": TARGET_SMALL_N,
            "small_max_ratio": TARGET_SMALL_RATIO,
            "small_worst_ratio": worst_small,
            "small_ratio_met": worst_small <= TARGET_SMALL_RATIO,
        },
    }


def format_table(res: dict) -> str:
    lines = [
        f"detect_conflicts, median of {res['repeats']} interleaved repeats "
        f"(numpy {res['numpy']}, {res['cpus']} cpus, load {res['load_average'][0]:.2f})",
        f"{'N':>7} {'sphere us':>11} {'cylinder us':>12} {'floor us':>10} {'sphere/floor':>13} {'cyl/floor':>10}",
    ]
    for r in res["rows"]:
        lines.append(
            f"{r['n_tracks']:>7} {r['sphere_us']:>11.1f} {r['cylinder_us']:>12.1f} {r['floor_us']:>10.1f} "
            f"{r['sphere_ratio']:>13.2f} {r['cylinder_ratio']:>10.2f}"
        )
    e = res["entry_exit_times"]
    lines.append(
        f"entry_exit_times {tuple(e['shape'])}: sphere {e['sphere_ms']:.2f} ms, cylinder {e['cylinder_ms']:.2f} ms"
    )
    t = res["target"]
    lines.append(
        f"target N={t['n_tracks']}: worst {t['worst_ms']:.3f} ms (< {t['max_ms']} ms: "
        f"{'met' if t['time_met'] else 'MISSED'}), worst ratio {t['worst_ratio']:.2f} "
        f"(<= {t['max_ratio']}: {'met' if t['ratio_met'] else 'MISSED'}); N={t['small_n_tracks']}: worst ratio "
        f"{t['small_worst_ratio']:.2f} (<= {t['small_max_ratio']}: {'met' if t['small_ratio_met'] else 'MISSED'})"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.detect", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer, shorter repeats (a few seconds)")
    parser.add_argument("--json", metavar="FILE", help="also write the figures to FILE as JSON")
    args = parser.parse_args(argv)
    res = run(quick=args.quick)
    print(format_table(res))
    if args.json:
        tmp = f"{args.json}.tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(res, fh, indent=2)
            fh.write("\n")
        os.replace(tmp, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
