"""Benchmark of conflict detection: ``python -m bench.detect [--quick] [--json FILE]``.

For N = 1 ... 10,000 tracks it times :func:`companion.core.detection.detect_conflicts` (sphere and
cylinder volumes) on every available backend (``numpy``, and ``numba`` when installed) and, as a
floor, one bare numpy dot product over the same ``(N, 3)`` arrays (``np.einsum('ij,ij->i', pos,
vel)``). Floor and all backends are timed in interleaved repeats so that they see the same
machine load (the machine may be shared); medians are reported. Also times
:func:`entry_exit_times` on a planner-shaped ``(K, S, N)`` problem for reference, and the
first-call cost of the compiled backend (:func:`companion.core.detection.warm_up`: a
compilation, or a load from numba's cache; full runs also time a compilation into an empty
cache in a subprocess).

Targets, per backend: 10,000 tracks in under 2 ms and within 3x of the floor; 100 tracks within
10x of the floor (where a fixed per-call cost dominates). The top-level figures (``rows[i]``'s
``sphere_us`` ..., ``target``) are those of the default backend (``default_backend``), the one
the service uses; ``rows[i]["backends"]`` and ``target["by_backend"]`` hold every backend's.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from typing import Callable

import numpy as np

from companion.core import detection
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


def backends() -> list[str]:
    """The backends this environment can run: numpy, plus numba when it is importable."""
    return ["numpy"] + (["numba"] if detection.resolve_backend("auto") == "numba" else [])


_FIRST_CALL = """
import time
t0 = time.perf_counter()
from companion.core import detection
detection.warm_up("numba")
print(time.perf_counter() - t0)
"""


def first_call_cost(cold: bool) -> dict:
    """What the compiled backend's first call costs (seconds): ``warm_up_s`` in this process
    (with ``cache`` = ``"hit"`` when the kernels came from numba's cache, ``"miss"`` when they
    were compiled), and with ``cold`` also ``cold_s`` / ``cached_s``: import + warm-up in a new
    process with an empty cache (a full compilation), then again with that cache filled."""
    if "numba" not in backends():
        return {"warm_up_s": None, "cache": None, "cold_s": None, "cached_s": None}
    from companion.core import detection_kernel

    t0 = time.perf_counter()
    detection.warm_up("numba")
    warm = time.perf_counter() - t0
    res = {"warm_up_s": warm, "cache": "miss" if detection_kernel.cache_misses() else "hit",
           "cold_s": None, "cached_s": None}
    if cold:
        with tempfile.TemporaryDirectory(prefix="bench-detect-numba-") as cache_dir:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
            for key in ("cold_s", "cached_s"):
                out = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, capture_output=True, text=True,
                                     check=True)
                res[key] = float(out.stdout.strip().splitlines()[-1])
    return res


def _target(rows: list[dict], backend: str) -> dict:
    """The target figures of one backend (keys as in ``run()["target"]``)."""
    target_row = next(r for r in rows if r["n_tracks"] == TARGET_N)["backends"][backend]
    small_row = next(r for r in rows if r["n_tracks"] == TARGET_SMALL_N)["backends"][backend]
    worst_ratio = max(target_row["sphere_ratio"], target_row["cylinder_ratio"])
    worst_ms = max(target_row["sphere_us"], target_row["cylinder_us"]) / 1000.0
    worst_small = max(small_row["sphere_ratio"], small_row["cylinder_ratio"])
    return {
        "worst_ms": worst_ms,
        "worst_ratio": worst_ratio,
        "time_met": worst_ms < TARGET_MS,
        "ratio_met": worst_ratio <= TARGET_RATIO,
        "small_worst_ratio": worst_small,
        "small_ratio_met": worst_small <= TARGET_SMALL_RATIO,
    }


def run(quick: bool = False) -> dict:
    repeats = 7 if quick else 31
    budget_s = 0.004 if quick else 0.01
    names = backends()
    default = detection.default_backend()
    first_call = first_call_cost(cold=not quick)  # before any timing: compiles or loads the kernels
    sphere = SafetyVolume(kind="sphere", radius_m=150.0)
    cylinder = SafetyVolume(kind="cylinder", radius_m=150.0, half_height_m=50.0)
    rows = []
    for n in SIZES:
        own_p, own_v, pos, vel = _scene(n)
        fns: dict[str, Callable[[], object]] = {"floor": lambda: np.einsum("ij,ij->i", pos, vel)}
        for b in names:
            fns[f"{b}/sphere"] = lambda b=b: detect_conflicts(own_p, own_v, pos, vel, sphere, 60.0, backend=b)
            fns[f"{b}/cylinder"] = lambda b=b: detect_conflicts(own_p, own_v, pos, vel, cylinder, 60.0, backend=b)
        med = _interleaved(fns, repeats, budget_s)
        per = {
            b: {
                "sphere_us": med[f"{b}/sphere"] * 1e6,
                "cylinder_us": med[f"{b}/cylinder"] * 1e6,
                "sphere_ratio": med[f"{b}/sphere"] / med["floor"],
                "cylinder_ratio": med[f"{b}/cylinder"] / med["floor"],
            }
            for b in names
        }
        rows.append({"n_tracks": n, "floor_us": med["floor"] * 1e6, **per[default], "backends": per})
    # A planner-shaped call: K candidates x S segments x N tracks.
    k, s, n = 30, 4, 1000
    rng = np.random.default_rng(2)
    rel_p = rng.uniform(-5000.0, 5000.0, (k, s, n, 3))
    rel_v = rng.uniform(-60.0, 60.0, (k, s, n, 3))
    t_max = rng.uniform(5.0, 40.0, (k, s, 1))
    plan_fns: dict[str, Callable[[], object]] = {}
    for b in names:
        plan_fns[f"{b}/sphere"] = lambda b=b: entry_exit_times(rel_p, rel_v, sphere, t_max, 20.0, backend=b)
        plan_fns[f"{b}/cylinder"] = lambda b=b: entry_exit_times(rel_p, rel_v, cylinder, t_max, 20.0, backend=b)
    plan = _interleaved(plan_fns, max(3, repeats // 4), budget_s)
    plan_by = {b: {"sphere_ms": plan[f"{b}/sphere"] * 1e3, "cylinder_ms": plan[f"{b}/cylinder"] * 1e3} for b in names}
    by_backend = {b: _target(rows, b) for b in names}
    return {
        "benchmark": "detect",
        "quick": quick,
        "repeats": repeats,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "load_average": list(os.getloadavg()),
        "default_backend": default,
        "backends": names,
        "first_call": first_call,
        "rows": rows,
        "entry_exit_times": {"shape": [k, s, n], **plan_by[default], "by_backend": plan_by},
        "target": {
            "backend": default,
            "n_tracks": TARGET_N,
            "max_ms": TARGET_MS,
            "max_ratio": TARGET_RATIO,
            "small_n_tracks": TARGET_SMALL_N,
            "small_max_ratio": TARGET_SMALL_RATIO,
            **by_backend[default],
            "by_backend": by_backend,
        },
    }


def _met(ok: bool) -> str:
    return "met" if ok else "MISSED"


def format_table(res: dict) -> str:
    names = res.get("backends", ["numpy"])
    default = res.get("default_backend", "numpy")
    lines = [
        f"detect_conflicts, median of {res['repeats']} interleaved repeats "
        f"(numpy {res['numpy']}, {res['cpus']} cpus, load {res['load_average'][0]:.2f}); "
        f"backends: {', '.join(names)}; default (COMPANION_KERNEL): {default}",
    ]
    head = f"{'N':>7} {'floor us':>10}"
    for b in names:
        head += f" | {b + ' sph us':>13} {'cyl us':>9} {'sph/fl':>7} {'cyl/fl':>7}"
    lines.append(head)
    for r in res["rows"]:
        per = r.get("backends", {default: r})
        line = f"{r['n_tracks']:>7} {r['floor_us']:>10.1f}"
        for b in names:
            x = per[b]
            line += (f" | {x['sphere_us']:>13.1f} {x['cylinder_us']:>9.1f} {x['sphere_ratio']:>7.2f}"
                     f" {x['cylinder_ratio']:>7.2f}")
        lines.append(line)
    e = res["entry_exit_times"]
    by = e.get("by_backend", {default: e})
    lines.append(f"entry_exit_times {tuple(e['shape'])}: " + "; ".join(
        f"{b} sphere {by[b]['sphere_ms']:.2f} ms, cylinder {by[b]['cylinder_ms']:.2f} ms" for b in names))
    t = res["target"]
    for b in names:
        x = t.get("by_backend", {default: t})[b]
        lines.append(
            f"target [{b}{' (default)' if b == default else ''}] N={t['n_tracks']}: worst {x['worst_ms']:.3f} ms "
            f"(< {t['max_ms']} ms: {_met(x['time_met'])}), worst ratio {x['worst_ratio']:.2f} "
            f"(<= {t['max_ratio']}: {_met(x['ratio_met'])}); N={t['small_n_tracks']}: worst ratio "
            f"{x['small_worst_ratio']:.2f} (<= {t['small_max_ratio']}: {_met(x['small_ratio_met'])})"
        )
    f = res.get("first_call") or {}
    if f.get("warm_up_s") is not None:
        line = f"numba first call (warm_up in this process, cache {f['cache']}): {f['warm_up_s']:.2f} s"
        if f.get("cold_s") is not None:
            line += (f"; new process, import + warm_up: empty cache (compile) {f['cold_s']:.2f} s, "
                     f"cached {f['cached_s']:.2f} s")
        lines.append(line)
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
