"""Statistics of the result tables, from scipy: Wilson intervals of rates, the interquartile mean and
percentile-bootstrap intervals over seeds.

(rliable, the field's reporting library, cannot be installed beside pandas 3: it requires arch < 8,
whose 7.x releases fail to import with pandas 3.1. Its IQM is scipy's 25 %-trimmed mean.)
"""

from __future__ import annotations

import numpy as np
from scipy import stats

BOOTSTRAP = 2000  # resamples of an interval over seeds


def wilson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval (low, high) of a rate k/n, as fractions."""
    if n == 0:
        return (0.0, 1.0)
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=level, method="wilson")
    return float(ci.low), float(ci.high)


def iqm(values) -> float:
    """Interquartile mean (rliable's IQM): the mean of the middle 50 % of the values."""
    return float(stats.trim_mean(np.asarray(values, dtype=float), 0.25))


def bootstrap_interval(values, statistic, seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """Percentile-bootstrap interval of ``statistic`` over ``values`` (NaN for fewer than two)."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2 or np.ptp(values) == 0:
        return (float("nan"), float("nan")) if len(values) < 2 else (float(values[0]), float(values[0]))
    res = stats.bootstrap((values,), statistic, n_resamples=BOOTSTRAP, confidence_level=level, method="percentile",
                          rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def over_seeds(values) -> dict[str, float]:
    """One method's success over its seeds: the mean and the IQM, each with its percentile-bootstrap interval."""
    v = np.asarray(values, dtype=float)
    (lo, hi), (ilo, ihi) = bootstrap_interval(v, np.mean), bootstrap_interval(v, iqm)
    return {"mean": float(v.mean()), "mean_lo": lo, "mean_hi": hi, "iqm": iqm(v), "iqm_lo": ilo, "iqm_hi": ihi}
