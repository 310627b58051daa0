"""95 % confidence intervals for the evaluation's metrics, and when two rows differ for real.

- SR: the Wilson score interval (Wilson 1927) of a binomial proportion, which stays inside [0, 100] and
  is not degenerate at 0 or 100 % successes, unlike the normal approximation.
  With `--seeds K` (groups given) the interval is Wilson's at the observed rate with n = the number of
  maps: the K episodes of one map are positively correlated, so the effective sample lies between the
  maps and the episodes, and counting maps is the conservative end (a bootstrap would collapse to a
  point at 0 or 100 %).
- ASC (and AFT): a percentile bootstrap of the mean. With `--seeds K` every map is played K times, so
  the resampled unit is the map (its K episodes together, a cluster bootstrap): episodes on the same map
  are not independent, and resampling them one by one would make the interval too narrow.

Two rows differ for real (`differs`) where their intervals do not overlap. That is conservative (two
95 % intervals can overlap a little while the difference is still significant at 5 %), so a gap that is
not called out may still be real; one that is called out is. Two rows played on the same episodes can be
compared pair by pair instead (`paired_difference`, benchmarks/paired_difference.py), which is tighter.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

Z95 = 1.959963984540054   # the standard normal's 97.5 % quantile


def wilson_interval(successes: float, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of successes / n, in percent (successes may be fractional: a rate x n)."""
    if n <= 0:
        raise ValueError(f"wilson_interval needs n >= 1 trials, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: successes = {successes} outside [0, {n}]")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else 100 * max(0.0, centre - half)     # exact ends, not round-off next to them
    hi = 100.0 if successes == n else 100 * min(1.0, centre + half)
    return lo, hi


def bootstrap_mean_interval(values: Sequence[float], groups: Sequence[int] | None = None, resamples: int = 2000,
                            level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of `values`; with `groups` (one label per value, e.g.
    the map index) whole groups are resampled. Deterministic for a given seed."""
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("bootstrap_mean_interval needs at least one value")
    rng = np.random.default_rng(seed)
    if groups is None:
        idx = rng.integers(0, x.size, (resamples, x.size))
        means = x[idx].mean(1)
    else:
        g = np.asarray(groups)
        if g.shape != x.shape:
            raise ValueError(f"bootstrap_mean_interval: {g.size} group labels for {x.size} values")
        labels, inverse = np.unique(g, return_inverse=True)
        sums = np.bincount(inverse, weights=x, minlength=labels.size)             # per group
        counts = np.bincount(inverse, minlength=labels.size).astype(np.float64)
        pick = rng.integers(0, labels.size, (resamples, labels.size))
        means = sums[pick].sum(1) / counts[pick].sum(1)
    alpha = (1 - level) / 2
    lo, hi = np.quantile(means, [alpha, 1 - alpha])
    return float(lo), float(hi)


def metric_intervals(steps: Sequence[int], found: Sequence[int], success: Sequence[bool],
                     groups: Sequence[int] | None = None, seed: int = 0) -> dict:
    """{"SR_ci": (lo, hi), "ASC_ci": ..., "AFT_ci": ...}: 95 % intervals of the means."""
    success = np.asarray(success, dtype=bool)
    if groups is None:
        sr_ci = wilson_interval(int(success.sum()), int(success.size))
    else:
        maps = int(np.unique(np.asarray(groups)).size)
        sr_ci = wilson_interval(float(success.mean()) * maps, maps)
    return {"SR_ci": sr_ci,
            "ASC_ci": bootstrap_mean_interval(steps, groups, seed=seed),
            "AFT_ci": bootstrap_mean_interval(found, groups, seed=seed + 1)}


def differs(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """True where two intervals do not overlap."""
    return a[1] < b[0] or b[1] < a[0]


def paired_difference(a: Sequence[float], b: Sequence[float], groups: Sequence[int], resamples: int = 10000,
                      seed: int = 0) -> tuple[float, float, float]:
    """(mean, lo, hi) of a - b over paired episodes (the same episode index, so the same map and draws:
    docs/rules.md §World), the 95 % interval a cluster bootstrap over `groups` (the map of each pair). Pairing removes
    the maps' difficulty, which both rows share, from the difference's spread."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.shape != y.shape:
        raise ValueError(f"paired_difference: {x.size} values against {y.size}; the rows must hold the same episodes")
    d = x - y
    lo, hi = bootstrap_mean_interval(d, groups, resamples=resamples, seed=seed)
    return float(d.mean()), lo, hi
