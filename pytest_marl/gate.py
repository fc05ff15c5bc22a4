"""The regression gate: is a case's result significantly worse than its baseline? (a building block of issue 4)

The test is a one-sided Welch t-test (``scipy.stats.ttest_ind(equal_var=False)``) on the samples a case produces,
per-episode rewards or lengths, or per-trial means. A case regresses on a metric when the current mean is worse than
the baseline's in the metric's direction, with p < ``alpha``, **and** by at least ``min_effect`` in the metric's own
units, so a large sample cannot fail CI over a difference nobody cares about. Better than the baseline is reported,
never a failure. Each comparison explains itself in one line with both means, their standard errors, the
difference and the p-value.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

from scipy import stats

from .evaluation import mean_and_se

HIGHER_IS_BETTER = {"mean_episode_reward": True, "success_rate": True, "mean_episode_length": False}
"""Direction of each gated metric (a shorter episode means the target was found sooner)."""

DEFAULT_ALPHA = 0.01
DEFAULT_MIN_EFFECT = {"mean_episode_reward": 1.0, "mean_episode_length": 1.0, "success_rate": 0.05}


@dataclasses.dataclass(frozen=True)
class Comparison:
    metric: str
    verdict: str
    """"regressed", "improved" or "unchanged"."""
    baseline_mean: float
    baseline_se: float
    current_mean: float
    current_se: float
    p_value: float
    """One-sided p-value of "current is worse than baseline"."""
    message: str

    @property
    def fails(self) -> bool:
        return self.verdict == "regressed"


def compare(
    metric: str,
    baseline: Sequence[float],
    current: Sequence[float],
    *,
    alpha: float = DEFAULT_ALPHA,
    min_effect: float | None = None,
) -> Comparison:
    """Compare two samples of one metric; see the module docstring for the rule."""
    if metric not in HIGHER_IS_BETTER:
        raise ValueError(f"unknown metric {metric!r}: the gate compares {', '.join(HIGHER_IS_BETTER)}")
    if len(baseline) < 2 or len(current) < 2:
        raise ValueError(
            f"{metric}: the gate needs at least 2 samples on each side "
            f"(baseline {len(baseline)}, current {len(current)})"
        )
    higher = HIGHER_IS_BETTER[metric]
    effect = DEFAULT_MIN_EFFECT[metric] if min_effect is None else min_effect
    base_mean, base_se = mean_and_se(baseline)
    cur_mean, cur_se = mean_and_se(current)
    worse_by = (base_mean - cur_mean) if higher else (cur_mean - base_mean)
    if base_se == 0 and cur_se == 0:
        p_value = 0.0 if worse_by > 0 else 1.0
    else:
        alternative = "less" if higher else "greater"  # "current is worse"
        p_value = float(stats.ttest_ind(current, baseline, equal_var=False, alternative=alternative).pvalue)
        p_value = 1.0 if math.isnan(p_value) else p_value
    if worse_by >= effect and p_value < alpha:
        verdict = "regressed"
    elif -worse_by >= effect and (1 - p_value) < alpha:
        verdict = "improved"
    else:
        verdict = "unchanged"
    words = {"regressed": "regressed", "improved": "improved", "unchanged": "is unchanged"}[verdict]
    message = (
        f"{metric} {words}: {cur_mean:.4g} ± {cur_se:.2g} now vs {base_mean:.4g} ± {base_se:.2g} in the baseline, "
        f"{'worse' if worse_by > 0 else 'better'} by {abs(worse_by):.4g} (one-sided Welch p = {p_value:.2g}; "
        f"fails at p < {alpha:g} and a difference >= {effect:g})"
    )
    return Comparison(metric, verdict, base_mean, base_se, cur_mean, cur_se, p_value, message)
