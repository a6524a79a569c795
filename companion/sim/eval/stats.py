"""Interval estimates for rates and paired rate ratios (95 % unless stated).

- :func:`proportion`: Wilson score interval; with zero events the upper bound is the
  rule-of-three bound ``3 / n`` (95 % one-sided), with all events ``1 - 3 / n`` for the lower.
- :func:`paired_ratio`: ratio of two event rates measured on the same items (risk ratio,
  loss-of-separation ratio). The paired outcomes reduce to a 2x2 table; the interval is the
  percentile interval of a multinomial bootstrap of that table (seeded, so repeatable). With no
  event in the numerator the upper bound is the rule-of-three bound ``(3 / n) / p_den``
  = ``3 / k_den``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Z95 = 1.959963984540054


@dataclass(frozen=True, kw_only=True)
class Estimate:
    """A point estimate with a 95 % interval. ``method``: ``wilson``, ``rule-of-three``,
    ``bootstrap``, or ``undefined`` (no data: value and bounds are None)."""

    value: float | None
    lo: float | None
    hi: float | None
    k: int = 0  # events (numerator count)
    n: int = 0  # trials (for a ratio: denominator events)
    method: str = "wilson"

    def as_dict(self) -> dict[str, object]:
        return {"value": self.value, "lo": self.lo, "hi": self.hi, "k": self.k, "n": self.n, "method": self.method}


def proportion(k: int, n: int) -> Estimate:
    """``k`` events in ``n`` trials: the rate with its 95 % interval (see the module doc)."""
    if n <= 0:
        return Estimate(value=None, lo=None, hi=None, k=k, n=n, method="undefined")
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    p = k / n
    if k == 0:
        return Estimate(value=0.0, lo=0.0, hi=min(1.0, 3.0 / n), k=k, n=n, method="rule-of-three")
    if k == n:
        return Estimate(value=1.0, lo=max(0.0, 1.0 - 3.0 / n), hi=1.0, k=k, n=n, method="rule-of-three")
    z2 = Z95 * Z95
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return Estimate(value=p, lo=max(0.0, centre - half), hi=min(1.0, centre + half), k=k, n=n, method="wilson")


def paired_ratio(num: np.ndarray, den: np.ndarray, *, resamples: int = 4000, seed: int = 12345) -> Estimate:
    """Ratio ``P(num) / P(den)`` of two boolean outcomes ``(n,)`` on the same items."""
    num = np.asarray(num, dtype=bool)
    den = np.asarray(den, dtype=bool)
    if num.shape != den.shape:
        raise ValueError(f"paired outcomes need the same shape, got {num.shape} and {den.shape}")
    n = num.size
    k_num, k_den = int(num.sum()), int(den.sum())
    if n == 0 or k_den == 0:
        return Estimate(value=None, lo=None, hi=None, k=k_num, n=k_den, method="undefined")
    value = k_num / k_den
    if k_num == 0:
        return Estimate(value=0.0, lo=0.0, hi=3.0 / k_den, k=0, n=k_den, method="rule-of-three")
    cells = np.array([np.sum(num & den), np.sum(num & ~den), np.sum(~num & den), np.sum(~num & ~den)], dtype=float)
    rng = np.random.default_rng(seed)
    draws = rng.multinomial(n, cells / n, size=resamples)
    b_num = draws[:, 0] + draws[:, 1]
    b_den = draws[:, 0] + draws[:, 2]
    ok = b_den > 0
    ratios = b_num[ok] / b_den[ok]
    lo, hi = np.quantile(ratios, [0.025, 0.975])
    return Estimate(value=value, lo=float(lo), hi=float(hi), k=k_num, n=k_den, method="bootstrap")


def quantile(values: np.ndarray | list[float], q: float) -> float | None:
    """The ``q`` quantile (linear interpolation) of finite values; None if there are none."""
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.quantile(a, q)) if a.size else None


__all__ = ["Estimate", "paired_ratio", "proportion", "quantile"]
