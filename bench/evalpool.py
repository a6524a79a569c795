"""Map a function over work items on several processes, with progress and ETA on stderr.

Results come back in item order whatever the number of workers (items carry their own seeds),
so a run on 1 core and on 2 gives the same figures.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import time
from typing import Any, Callable, Sequence


class Progress:
    """``label: 120/1000 (12%) 3.4/s, ETA 4m19s`` on stderr, at most every ``every_s`` seconds."""

    def __init__(self, label: str, total: int, *, every_s: float = 2.0, stream: Any = None) -> None:
        self.label, self.total, self.every_s = label, total, every_s
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()
        self.last = 0.0
        self.done = 0

    def step(self, k: int = 1) -> None:
        self.done += k
        now = time.perf_counter()
        if now - self.last >= self.every_s or self.done >= self.total:
            self.last = now
            el = now - self.t0
            rate = self.done / el if el > 0 else 0.0
            eta = (self.total - self.done) / rate if rate > 0 else float("inf")
            eta_s = f"{int(eta // 60)}m{int(eta % 60):02d}s" if eta != float("inf") else "?"
            end = "\n" if self.done >= self.total else "\r"
            self.stream.write(f"{self.label}: {self.done}/{self.total} ({100 * self.done / max(self.total, 1):.0f}%) "
                              f"{rate:.2f}/s, elapsed {el:.0f}s, ETA {eta_s}   {end}")
            self.stream.flush()

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self.t0


def _call(args: tuple[Callable[..., Any], tuple[Any, ...], dict[str, Any]]) -> tuple[Any, float]:
    fn, a, kw = args
    t0 = time.perf_counter()
    out = fn(*a, **kw)
    return out, time.perf_counter() - t0


def default_workers() -> int:
    return max(1, min(os.cpu_count() or 1, 2))


def pmap(fn: Callable[..., Any], items: Sequence[tuple[tuple[Any, ...], dict[str, Any]]], *, workers: int,
         label: str, quiet: bool = False, chunksize: int | None = None) -> tuple[list[Any], float, float]:
    """``[fn(*a, **kw) for a, kw in items]`` on ``workers`` processes (1: in this process).
    Returns ``(results, wall_s, cpu_s)`` where ``cpu_s`` sums the per-item compute times
    (so ``len(items) / cpu_s`` is the throughput per core). ``chunksize``: items handed to a
    worker at a time (None: up to 8 for many short items; give 1 for long, uneven items)."""
    prog = None if quiet else Progress(label, len(items))
    jobs = [(fn, a, kw) for a, kw in items]
    results: list[Any] = []
    busy = 0.0
    t0 = time.perf_counter()
    if workers <= 1 or len(items) <= 1:
        for job in jobs:
            out, dt = _call(job)
            results.append(out)
            busy += dt
            if prog:
                prog.step()
    else:
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
        with ctx.Pool(workers) as pool:
            chunk = chunksize or max(1, min(8, len(jobs) // (workers * 8) or 1))
            for out, dt in pool.imap(_call, jobs, chunksize=chunk):
                results.append(out)
                busy += dt
                if prog:
                    prog.step()
    return results, time.perf_counter() - t0, busy
