"""Evaluation harness: the paper's Table 1 arena, pairwise encounter sets, paired runs and
safety metrics with 95 % intervals.

Pure and reusable (no files, no clock, no processes): :mod:`.encounters` and :mod:`.arena`
build scenarios from ``(seed, index)`` alone, :mod:`.runner` flies one item with the fast-time
simulator and reduces the run to a small JSON-able outcome, :mod:`.metrics` and :mod:`.stats`
turn lists of outcomes into figures. Parallel drivers (``bench/``; later Dask workers) only map
``run_*`` over indices: seeding is by item index, never by worker, so any split of the indices
over any number of workers gives the same figures.
"""
