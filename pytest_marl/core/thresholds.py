"""Performance thresholds: small gate objects that explain their own failure in one sentence with the numbers.

A threshold is written ``"<metric> <op> <value>"`` or, in a table, ``metric = "<op> <value>"``; ``"off"`` removes an
inherited one. A scenario declares defaults for every case on it (``ScenarioSpec.thresholds``); a project overrides
them per case in ``pyproject.toml``::

    [tool.pytest_marl.thresholds]
    "sar-v0-*" = { success_rate = ">= 0.1" }         # every case on sar-v0
    "sar-v0-sweep" = { mean_episode_length = "<= 50" }

Keys are case ids or ``fnmatch`` patterns over them; a key with ``@`` is matched against ``<case id>@<budget>``
instead (``"sar-v0-ppo-*@smoke"``), so a threshold can hold at one budget only. Matching entries apply in file order,
later ones winning per metric.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math
import operator
from collections.abc import Mapping
from typing import Any

from .metrics import TEAM_PREFIX, TRIALS_PREFIX, is_team_return, thresholdable

METRICS = thresholdable()
"""Gate-able metrics and the key of each one's standard error in a case summary. The ``trials_`` ones (learners
only) are means over all HPO trials; the others are the best hyperparameters re-trained, or the reference policy."""

SCENARIO_SOURCE = "scenario "
"""How the source of a threshold inherited from a scenario's defaults begins."""

_OPS = {">=": operator.ge, "<=": operator.le, ">": operator.gt, "<": operator.lt}


@dataclasses.dataclass(frozen=True)
class Threshold:
    metric: str
    op: str
    value: float
    source: str = ""
    """Where it was declared (scenario default or config key), for error messages."""

    def fails(self, summary: Mapping[str, float]) -> str | None:
        """None when the summary meets the threshold, else one line with value, SE, threshold and the miss."""
        if self.metric not in summary:  # a team's return, on a scenario without that team
            return f"{self.metric} is not reported by this case: its scenario has no such team"
        measured = summary[self.metric]
        se = summary.get(METRICS.get(self.metric, f"{self.metric}_se"), float("nan"))
        if math.isfinite(measured) and _OPS[self.op](measured, self.value):
            return None
        miss = abs(measured - self.value) if math.isfinite(measured) else float("nan")
        return (
            f"{self.metric} {measured:.4g} ± {se:.2g} missed threshold {self.op} {self.value:g} "
            f"by {miss:.4g} (from {self.source})"
        )

    def __str__(self) -> str:
        return f"{self.metric} {self.op} {self.value:g}"

    @property
    def case_specific(self) -> bool:
        """Set for this case (by its budget or the project's config), not inherited from its scenario's defaults,
        which every case on the scenario shares and a policy acting at random passes."""
        return not self.source.startswith(SCENARIO_SOURCE)


def case_matches(pattern: str, case_id: str, budget: str) -> bool:
    """Whether a config key matches a case: an ``fnmatch`` pattern over the case id, or, with ``@``, over
    ``<case id>@<budget>`` (the form of every per-case table: thresholds, robustness, the gate's exemptions)."""
    return fnmatch.fnmatchcase(f"{case_id}@{budget}" if "@" in pattern else case_id, pattern)


def parse_threshold(metric: str, text: Any, source: str) -> Threshold | None:
    """``parse_threshold("success_rate", ">= 0.5", ...)``; ``"off"`` gives None. Errors are one sentence."""
    if metric not in METRICS and not is_team_return(metric):
        raise ValueError(
            f"unknown metric {metric!r} in {source}: thresholds can gate {', '.join(METRICS)}, and each team's "
            f"{TEAM_PREFIX}<team> (and {TRIALS_PREFIX}{TEAM_PREFIX}<team>)"
        )
    if not isinstance(text, str):
        raise ValueError(f"threshold for {metric} in {source} must be a string like '>= 0.5' or 'off' (got {text!r})")
    stripped = text.strip()
    if stripped == "off":
        return None
    for op in sorted(_OPS, key=len, reverse=True):
        if stripped.startswith(op):
            try:
                value = float(stripped[len(op) :])
            except ValueError:
                break
            if math.isfinite(value):
                return Threshold(metric, op, value, source)
            break
    raise ValueError(
        f"threshold {text!r} for {metric} in {source} is not valid: write an operator (>=, <=, >, <) and a finite "
        "number, for example '>= 0.5', or 'off'"
    )


def resolve_thresholds(
    case_id: str,
    *,
    scenario_defaults: Mapping[str, str],
    scenario_id: str,
    overrides: Mapping[str, Any],
    budget: str = "",
    budget_thresholds: Mapping[str, Any] | None = None,
) -> list[Threshold]:
    """Scenario defaults, then every matching entry of the budget's own thresholds (``Budget.thresholds``), then of
    ``[tool.pytest_marl.thresholds]``, each in order, later ones winning per metric."""
    chosen: dict[str, Threshold | None] = {
        metric: parse_threshold(metric, text, f"{SCENARIO_SOURCE}{scenario_id} defaults")
        for metric, text in scenario_defaults.items()
    }
    layers = [(f"budget {budget} thresholds", budget_thresholds or {}), ("[tool.pytest_marl.thresholds]", overrides)]
    for where, pattern, table in ((where, k, v) for where, layer in layers for k, v in layer.items()):
        if not case_matches(pattern, case_id, budget):
            continue
        source = f"{where} {pattern!r}"
        if not isinstance(table, Mapping):
            raise ValueError(f"{source} must be a table of metric = '<op> <value>' (got {table!r})")
        for metric, text in table.items():
            chosen[metric] = parse_threshold(metric, text, source)
    return [t for t in chosen.values() if t is not None]


LEARNING_ALPHA = 0.01
"""How often a learning threshold may fail a working learner by chance: it is the one-sided (1 - alpha) prediction
bound for the mean of the K seeds a later run gates, from the N training runs it was measured on (Student's t with
N - 1 degrees of freedom, so a threshold from 5 runs is wider than one from 12: its spread is less known)."""


def prediction_margin(sd: float, measured: int, seeds: int, alpha: float = LEARNING_ALPHA) -> float:
    """How far above the mean of ``measured`` runs (standard deviation ``sd``) the mean of ``seeds`` new runs of the
    same learner stays with probability 1 - alpha: t(1 - alpha, measured - 1) * sd * sqrt(1/measured + 1/seeds)."""
    from scipy import stats

    return float(stats.t.ppf(1 - alpha, measured - 1)) * sd * math.sqrt(1 / measured + 1 / seeds)


def learning_threshold(
    seed_means: list[float], reference_means: list[float], *, seeds: int, alpha: float = LEARNING_ALPHA
) -> tuple[float | None, str]:
    """A ``mean_episode_length`` threshold for a learner gated over ``seeds`` training runs, from training runs of it
    (``seed_means``: one mean episode length per run) and the reference policy's means on the same episodes
    (``reference_means``: one per run). It is the learner's one-sided (1 - ``alpha``) prediction bound for a
    ``seeds``-run mean (``prediction_margin``: a working learner misses it with probability ``alpha``), and it must
    lie below the reference's 99% bound the other way (a policy acting as the reference does reaches it 1% of the
    time at most). Returns (threshold
    rounded up to 0.1, why), or (None, why) when the two bounds overlap: the learner does not separate from the
    reference at this budget."""
    import statistics

    if len(seed_means) < 2 or len(reference_means) < 2:
        return None, f"too few training runs to set a threshold ({len(seed_means)} and {len(reference_means)})"
    mean, sd = statistics.fmean(seed_means), statistics.stdev(seed_means)
    reference, reference_sd = statistics.fmean(reference_means), statistics.stdev(reference_means)
    learner_edge = mean + prediction_margin(sd, len(seed_means), seeds, alpha)
    reference_edge = reference - prediction_margin(reference_sd, len(reference_means), seeds)
    why = (
        f"measured {mean:.2f} (seed sd {sd:.2f}) over {len(seed_means)} training runs against {reference:.2f} for "
        f"the reference; one-sided bounds of a {seeds}-seed mean: {learner_edge:.2f} for the learner "
        f"({1 - alpha:.1%}), {reference_edge:.2f} for the reference (99%)"
    )
    # rounded up to 0.1, or to 0.01 where 0.1 would reach the reference's bound
    value = next((v for v in (math.ceil(learner_edge * d) / d for d in (10, 100)) if v < reference_edge), None)
    if value is None:
        return None, why + ": the learner does not separate from the reference at this budget"
    return value, why
