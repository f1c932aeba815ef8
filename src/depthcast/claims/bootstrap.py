"""Bootstrap confidence intervals for the claims ledger (percentile method)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Interval:
    effect: float  # the statistic on the observed data
    low: float
    high: float
    n: int  # sample size (pairs, images or seeds) behind it

    def excludes_zero(self) -> int:
        """+1 when the interval lies above 0, -1 below, 0 when it straddles 0."""
        return 1 if self.low > 0 else -1 if self.high < 0 else 0


def bootstrap_mean(values, n_boot: int = 10_000, confidence: float = 0.95, seed: int = 0) -> Interval:
    """Percentile bootstrap interval of the mean of ``values`` (resampled with replacement)."""
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        raise ValueError("bootstrap of an empty sample")
    if not np.all(np.isfinite(x)):
        raise ValueError("bootstrap sample contains NaN or inf")
    rng = np.random.default_rng(seed)
    means = np.empty(n_boot)
    # chunks keep memory bounded for large samples (e.g. per-pixel data)
    chunk = max(1, 2_000_000 // x.size)
    for start in range(0, n_boot, chunk):
        stop = min(n_boot, start + chunk)
        means[start:stop] = x[rng.integers(0, x.size, size=(stop - start, x.size))].mean(axis=1)
    alpha = (1 - confidence) / 2
    low, high = np.quantile(means, [alpha, 1 - alpha])
    return Interval(float(x.mean()), float(low), float(high), int(x.size))


def paired_bootstrap(baseline, method, lower_is_better: bool, **kw) -> Interval:
    """Improvement of ``method`` over ``baseline`` on the same items (images, pairs).

    The effect is the mean paired difference, signed so that > 0 means ``method`` is better.
    """
    a = np.asarray(baseline, dtype=np.float64)
    b = np.asarray(method, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired samples differ in shape: {a.shape} vs {b.shape}")
    return bootstrap_mean(a - b if lower_is_better else b - a, **kw)


def unpaired_bootstrap(baseline, method, lower_is_better: bool, n_boot: int = 10_000,
                       confidence: float = 0.95, seed: int = 0) -> Interval:
    """Improvement of the mean of ``method`` over that of ``baseline`` (e.g. across seeds),
    resampling each group independently."""
    a = np.asarray(baseline, dtype=np.float64).ravel()
    b = np.asarray(method, dtype=np.float64).ravel()
    if a.size == 0 or b.size == 0:
        raise ValueError("bootstrap of an empty sample")
    rng = np.random.default_rng(seed)
    ma = a[rng.integers(0, a.size, size=(n_boot, a.size))].mean(axis=1)
    mb = b[rng.integers(0, b.size, size=(n_boot, b.size))].mean(axis=1)
    diffs = ma - mb if lower_is_better else mb - ma
    alpha = (1 - confidence) / 2
    low, high = np.quantile(diffs, [alpha, 1 - alpha])
    effect = a.mean() - b.mean() if lower_is_better else b.mean() - a.mean()
    return Interval(float(effect), float(low), float(high), int(min(a.size, b.size)))


def bootstrap_items(statistic: Callable[[np.ndarray], float], n_items: int, n_boot: int = 10_000,
                    confidence: float = 0.95, seed: int = 0) -> Interval:
    """Percentile bootstrap interval of ``statistic(indices)``, a statistic of ``n_items`` items
    computed from the item indices it is given: all of them for the effect, resamples with
    replacement for the interval (for statistics that are not a mean, e.g. a ranking's)."""
    if n_items == 0:
        raise ValueError("bootstrap of an empty sample")
    rng = np.random.default_rng(seed)
    values = np.array([statistic(rng.integers(0, n_items, size=n_items)) for _ in range(n_boot)])
    alpha = (1 - confidence) / 2
    low, high = np.quantile(values, [alpha, 1 - alpha])
    return Interval(float(statistic(np.arange(n_items))), float(low), float(high), int(n_items))


def bootstrap_seeds_and_items(differences, n_boot: int = 10_000, confidence: float = 0.95, seed: int = 0) -> Interval:
    """Percentile bootstrap interval of the mean of a ``(seeds, items)`` table of paired differences
    (two arms trained under the same seeds, scored on the same items), resampling both levels:
    seeds with replacement, then items with replacement (the same items for every drawn seed, as
    the arms are paired on them). Training noise (between seeds) and test-set noise (between
    items) both widen the interval; with one seed it is :func:`bootstrap_mean` of the items."""
    d = np.asarray(differences, dtype=np.float64)
    if d.ndim != 2 or d.size == 0:
        raise ValueError(f"a (seeds, items) table of differences is needed, got shape {d.shape}")
    if not np.all(np.isfinite(d)):
        raise ValueError("bootstrap sample contains NaN or inf")
    rng = np.random.default_rng(seed)
    n_seeds, n_items = d.shape
    means = np.empty(n_boot)
    for k in range(n_boot):
        seeds = rng.integers(0, n_seeds, size=n_seeds)
        items = rng.integers(0, n_items, size=n_items)
        means[k] = d[np.ix_(seeds, items)].mean()
    alpha = (1 - confidence) / 2
    low, high = np.quantile(means, [alpha, 1 - alpha])
    return Interval(float(d.mean()), float(low), float(high), int(d.size))
