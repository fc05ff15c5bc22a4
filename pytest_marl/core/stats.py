"""Summary statistics shared by the evaluator, the gate and the report: mean and standard error, the regression
gate's one-sided test, and rliable's views of a set of training runs (interquartile mean, bootstrap confidence
interval, probability of improvement) on scipy. Importing it is free: scipy and numpy are imported when used."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any


def mean_and_se(values: Sequence[float]) -> tuple[float, float]:
    """Mean and standard error of the mean (sample standard deviation / sqrt(n)), as the paper's Table 3 reports
    them; NaN where undefined (no values, or a single one for the standard error)."""
    n = len(values)
    if n == 0:
        return math.nan, math.nan
    mean = math.fsum(values) / n
    if n == 1:
        return mean, math.nan
    variance = math.fsum((v - mean) ** 2 for v in values) / (n - 1)
    return mean, math.sqrt(variance / n)


def interquartile_mean(values: Sequence[float]) -> float:
    """The mean of the middle 50% of the values (rliable's IQM, Agarwal et al. 2021): as robust as a median to a run
    that diverged or got lucky, less noisy than one with few runs. scipy's ``trim_mean(values, 0.25)``."""
    from scipy import stats

    return float(stats.trim_mean(list(values), 0.25)) if len(values) else math.nan


def bootstrap_ci(
    values: Sequence[float], statistic: str = "iqm", confidence: float = 0.95, resamples: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """A percentile bootstrap confidence interval of the IQM (or ``"mean"``) of ``values``, over the units given (one
    value per training run): scipy's ``bootstrap``, seeded, so the same values give the same interval. With one
    value, or all equal, the interval is that value."""
    import numpy as np
    from scipy import stats

    data = np.asarray(list(values), dtype=float)
    if len(data) < 2 or np.ptp(data) == 0:
        value = float(data[0]) if len(data) else math.nan
        return value, value
    if statistic == "iqm":

        def function(sample: Any, axis: int = -1) -> Any:
            return stats.trim_mean(sample, 0.25, axis=axis)
    elif statistic == "mean":
        function = np.mean
    else:
        raise ValueError(f"bootstrap_ci: statistic must be 'iqm' or 'mean' (got {statistic!r})")
    result = stats.bootstrap(
        (data,),
        function,
        confidence_level=confidence,
        n_resamples=resamples,
        method="percentile",
        random_state=np.random.default_rng(seed),
    )
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def probability_of_improvement(x: Sequence[float], y: Sequence[float], higher_is_better: bool = True) -> float:
    """P(X better than Y) + P(tie) / 2 for one run of X and one of Y drawn at random (rliable's probability of
    improvement; the Mann-Whitney U statistic over n x m): 0.5 means neither is better."""
    if not x or not y:
        return math.nan
    wins = 0.0
    for a in x:
        for b in y:
            wins += 1.0 if (a > b if higher_is_better else a < b) else 0.5 if a == b else 0.0
    return wins / (len(x) * len(y))


def worse_p_value(
    baseline: Sequence[float],
    current: Sequence[float],
    *,
    higher_is_better: bool,
    baseline_common: float = 0.0,
    current_common: float = 0.0,
) -> float:
    """One-sided p-value of "``current`` is worse than ``baseline``" from a Welch t-test on the two samples, where a
    side's mean may carry a variance its samples share (``*_shared``: the samples are not independent of each
    other, and their spread cannot show it). With no shared variance this is scipy's Welch test exactly; with it,
    the shared variances are added to the variances of the means, and the degrees of freedom are Welch-Satterthwaite's
    for the parts estimated from the samples (the shared parts are taken as known)."""
    import warnings

    from scipy import stats

    alternative = "less" if higher_is_better else "greater"  # "current is worse"
    if not baseline_common and not current_common:
        with warnings.catch_warnings():
            # One side constant (every value the same): scipy warns about precision, and the test still holds.
            warnings.simplefilter("ignore", RuntimeWarning)
            p = float(stats.ttest_ind(current, baseline, equal_var=False, alternative=alternative).pvalue)
        return 1.0 if math.isnan(p) else p
    (mb, seb), (mc, sec) = mean_and_se(baseline), mean_and_se(current)
    sampled = [(seb**2, len(baseline) - 1), (sec**2, len(current) - 1)]
    total = seb**2 + sec**2 + baseline_common + current_common
    if total == 0:
        return 0.0 if (mc < mb if higher_is_better else mc > mb) else 1.0
    t = (mc - mb) / math.sqrt(total)
    estimated = sum(v**2 / df for v, df in sampled if df > 0 and v > 0)
    df = total**2 / estimated if estimated else math.inf
    df = max(df, 1.0) if math.isfinite(df) else 1e9
    return float(stats.t.cdf(t, df) if higher_is_better else stats.t.sf(t, df))


def prediction_p_value(baseline: Sequence[float], current: Sequence[float], higher_is_better: bool) -> float:
    """One-sided p-value of "``current`` is worse than ``baseline``" when, with no change, both come from one
    distribution whose spread the baseline's m samples estimate: t = (mean_c - mean_b) / (s_b sqrt(1/n + 1/m)) has
    Student's t with m - 1 degrees of freedom (the prediction interval of a mean of n new draws). With a baseline of
    many training runs this has far more power than Welch's test, whose degrees of freedom come from the n current
    runs too (4 to 8 with 5 and 5); a change that widens the spread without moving the mean is not what it tests."""
    from scipy import stats

    (mb, se_b), (mc, _) = mean_and_se(baseline), mean_and_se(current)
    m, n = len(baseline), len(current)
    sd = se_b * math.sqrt(m)  # the baseline's sample standard deviation
    worse_by = (mb - mc) if higher_is_better else (mc - mb)
    if sd == 0:
        return 0.0 if worse_by > 0 else 1.0
    return float(stats.t.sf(worse_by / (sd * math.sqrt(1 / n + 1 / m)), m - 1))


def improvement_interval(
    x: Sequence[float],
    y: Sequence[float],
    higher_is_better: bool = True,
    confidence: float = 0.95,
    resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float]:
    """A percentile bootstrap interval of ``probability_of_improvement(x, y)``: the runs of ``x`` and those of ``y``
    resampled apart (rliable's stratified bootstrap: each side keeps its number of runs), seeded, so the same runs
    give the same interval. With one run on a side the interval is that of the other side's resampling alone."""
    import numpy as np

    a, b = np.asarray(list(x), dtype=float), np.asarray(list(y), dtype=float)
    if not len(a) or not len(b):
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    xs = a[rng.integers(0, len(a), size=(resamples, len(a)))]
    ys = b[rng.integers(0, len(b), size=(resamples, len(b)))]
    diff = xs[:, :, None] - ys[:, None, :] if higher_is_better else ys[:, None, :] - xs[:, :, None]
    scores = ((diff > 0) + 0.5 * (diff == 0)).mean(axis=(1, 2))
    tail = (1.0 - confidence) / 2.0
    return float(np.quantile(scores, tail)), float(np.quantile(scores, 1.0 - tail))


def probability_best(
    groups: Sequence[Sequence[float]], higher_is_better: bool = True, resamples: int = 2000, seed: int = 0
) -> list[float]:
    """For each group of training runs, the share of bootstrap resamples (each group's runs resampled apart) in
    which its mean is the best of all: how sure one can be that it is the best, given the runs' spread. Ties split
    evenly; a group with no runs gets NaN and never counts as best."""
    import numpy as np

    rng = np.random.default_rng(seed)
    means = np.full((resamples, len(groups)), np.nan)
    for index, runs in enumerate(groups):
        data = np.asarray(list(runs), dtype=float)
        if len(data):
            means[:, index] = data[rng.integers(0, len(data), size=(resamples, len(data)))].mean(axis=1)
    if not len(groups) or np.isnan(means).all():
        return [math.nan] * len(groups)
    signed = means if higher_is_better else -means
    signed = np.where(np.isnan(signed), -np.inf, signed)
    best = signed == signed.max(axis=1, keepdims=True)
    shares = (best / best.sum(axis=1, keepdims=True)).mean(axis=0)
    return [math.nan if np.isnan(means[:, i]).all() else float(s) for i, s in enumerate(shares)]
