"""The regression gate: is a case's result significantly worse than its stored baseline?

The test is a one-sided Welch t-test on the samples a case produces: per-episode rewards or lengths for a reference
policy (its episodes are independent draws), and for a learner one sample per **training run**, each HPO trial's
evaluation means, because the unit of replication of a learning algorithm is the training run, not the evaluation
episode (episodes of one trained policy say nothing about how another seed would have trained). The trials of one
study are all evaluated on the same seeded episodes (so that HPO ranks them on equal terms), so their means share
that episode set's luck, which their spread cannot show: each side's mean also carries the variance of its episode
set, bounded above by the mean of its trials' squared standard errors (``<key>_se`` samples; ``stats.worse_p_value``).
Without that term two studies with different seeds disagree far more often than a Welch test over their trials
expects (10% false alarms at alpha 0.01 for ``sar-v0-ppo-random`` at smoke, the tracker's issue 12). When the
current run has the baseline's case seed (CI re-running a change), both sides were evaluated on the same episodes,
so that luck is common to both and cancels in the difference: the term is then left out, and the gate keeps its
power to see a regression the episode set's noise would hide.

A case regresses on a metric when the current mean is worse than the baseline's in the metric's direction, with
p < ``alpha``, **and** by at least ``min_effect`` in the metric's own units, so a large sample cannot fail CI over a
difference nobody cares about. Better than the baseline is reported, never a failure. Each comparison explains
itself in one line with both means, their standard errors, the difference, the p-value and how many samples
(episodes, or training runs) each side had.

A learner has a second family of training runs: its best trial's hyperparameters re-trained on fresh seeds (the
budget's ``retrain_seeds``), one sample per seed, each seed's mean over final episodes of its own (so their spread
holds the episodes' noise and no shared term is added). Where both sides have two or more such seeds, the gate
compares them too, at ``alpha`` split over the two families: this is the family that sees a learner whose best
configuration got worse even when most of a study's trials (drawn from wide regions) learn nothing and so have
nothing to lose (``benchmarks/gate_false_alarms.py sabotage``).

``check_case`` is what a case runs: find its baseline (``pytest_marl.evidence.baselines``), refuse to compare across a
scenario version, parameters, budget or sample unit (reported instead), and compare every gated metric.
A case fails when any of its m gated metrics regresses, so their levels sum to ``alpha`` (Bonferroni, weighted:
the scenario's lead metric at ``LEAD_ALPHA_SHARE`` of it, the others sharing the rest): the case's false-alarm rate
stays at most ``alpha``. A learner that repeats under a seed has its re-trained seeds' minimum effect capped at a
share of its baseline's lead over the reference (``MIN_EFFECT_LEAD``), so that a small grid's small leads can fail.
The level and the minimum effects can be set in ``[tool.pytest_marl.gate]`` (``alpha``, ``min_effect``,
``min_effect_lead``).

A budget may make the re-trained seeds' test sequential (``Budget.more_seeds_for``): ``first_look`` decides on the
first seeds at ``SEQUENTIAL_SHARES[0]`` of alpha (fail), or passes them when every p is above
``SEQUENTIAL_FUTILITY``; otherwise the runner trains more, and ``judge_baseline`` compares all of them at the rest
of alpha (``sequential_alpha``). The two looks' levels sum to alpha, so the false alarms stay at most alpha.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core.metrics import BY_NAME, GATED, NAMES, TEAM_PREFIX, Metric, declared, lead_of, lookup
from ..core.stats import mean_and_se, prediction_p_value, worse_p_value
from ..core.thresholds import case_matches
from . import baselines

if TYPE_CHECKING:
    from ..core.case import Case

DEFAULT_ALPHA = 0.01
DEFAULT_MIN_EFFECT = {metric.name: metric.min_effect for metric in GATED}
LEAD_ALPHA_SHARE = 0.8
"""The share of a comparison's ``alpha`` at which its lead metric (``metrics.lead_of``: ``sar-v0``'s episode length)
is tested when other metrics are compared beside it; they share the rest equally. A weighted Bonferroni split, so a
case still false-alarms at most ``alpha``, with most of the power where a regression shows first (on ``sar-v0`` the
reward and the success rate move with the length). Against an equal split (alpha / 3 each), testing the length
alone at the whole alpha caught half the lead lost in 7 to 32 points more ``ci`` cases for ``a2c``, ``a3c``, ``pg``
and ``sac`` (15-seed baselines, no floor; ``benchmarks/gate_false_alarms.py ci --power``); 0.8 keeps most of that
and still gates the reward and the success rate."""
MIN_EFFECT_LEAD = 0.2
"""``[tool.pytest_marl.gate] min_effect_lead``: for a learner that repeats under a seed, the minimum effect of its
re-trained seeds on a metric is the smaller of the metric's ``min_effect`` and this share of the baseline's lead over
the reference on it (both on the same episodes). ``min_effect`` is in the metric's own units, sized for the full
grid (1 step); on ``ci``'s 5x5 grid 1 step was more than half of ``a3c``'s and ``sac``'s whole lead (1.6 to 1.9), so
no number of seeds could have caught half their lead lost. An asynchronous learner keeps ``min_effect``: its runs
move with the machine's load by up to 0.8 steps at ``ci``, which is no regression."""
NO_CHANGE = "no significant change"
"""The verdict of a comparison that did not reach its bar: the data do not show a change at that level, which is
weaker than showing there was none (a small sample says this of a real but small regression too)."""
SMALL_CHANGE = "below the minimum effect"
"""The verdict of a comparison whose difference reached its bar but is smaller than the metric's ``min_effect``."""


@dataclasses.dataclass(frozen=True)
class Comparison:
    metric: str
    verdict: str
    """"regressed", "improved", ``NO_CHANGE`` (the difference did not reach its bar: not evidence of no change) or
    ``SMALL_CHANGE`` (it did, but is smaller than the metric's minimum effect)."""
    baseline_mean: float
    baseline_se: float
    current_mean: float
    current_se: float
    p_value: float
    """One-sided p-value of "current is worse than baseline"."""
    message: str
    baseline_n: int = 0
    """Samples on each side: episodes, or training runs (a learner's HPO trials or re-training seeds)."""
    current_n: int = 0
    family: str = ""
    """Which of a learner's samples: "trials" (its HPO trials) or "final" (its re-trained best, one per seed)."""
    alpha: float = DEFAULT_ALPHA
    """The bar this comparison was tested at: the case's level split over its families and metrics (Bonferroni)."""
    min_effect: float = 0.0
    """The smallest difference, in the metric's units, that counts as a regression."""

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
    baseline_common: float = 0.0,
    current_common: float = 0.0,
    unit: str = "sample",
    higher_is_better: bool | None = None,
    test: str = "welch",
    effect_note: str = "",
) -> Comparison:
    """Compare two samples of one metric; see the module docstring for the rule. ``*_common``: the variance a
    side's samples share (a study's evaluation episodes), added to the variance of its mean. ``higher_is_better``:
    the direction the scenario declares (``pytest_marl.core.metrics.declared``); None: the metric's usual one.
    ``test``: "welch", or "prediction" (``stats.prediction_p_value``: the baseline's spread, for a baseline of many
    training runs of the same configuration; no shared variance). ``effect_note``: where ``min_effect`` came from,
    for the message (" (0.2 of the baseline's lead over the reference, 1.8)")."""
    known = lookup(metric)  # one sentence for an unknown name
    if len(baseline) < 2 or len(current) < 2:
        raise ValueError(
            f"{metric}: the gate needs at least 2 samples on each side "
            f"(baseline {len(baseline)}, current {len(current)})"
        )
    higher = known.higher_is_better if higher_is_better is None else higher_is_better
    effect = known.min_effect if min_effect is None else min_effect
    base_mean, base_se = mean_and_se(baseline)
    cur_mean, cur_se = mean_and_se(current)
    base_se, cur_se = math.sqrt(base_se**2 + baseline_common), math.sqrt(cur_se**2 + current_common)
    worse_by = (base_mean - cur_mean) if higher else (cur_mean - base_mean)
    if test == "prediction":
        p_value = prediction_p_value(baseline, current, higher)
        name = f"one-sided prediction t-test on the baseline's spread ({len(baseline) - 1} df)"
    elif base_se == 0 and cur_se == 0:
        p_value, name = (0.0 if worse_by > 0 else 1.0), "one-sided Welch"
    else:
        p_value = worse_p_value(
            baseline, current, higher_is_better=higher, baseline_common=baseline_common, current_common=current_common
        )
        name = "one-sided Welch"
    if worse_by >= effect and p_value < alpha:
        verdict = "regressed"
    elif -worse_by >= effect and (1 - p_value) < alpha:
        verdict = "improved"
    elif p_value < alpha or (1 - p_value) < alpha:
        verdict = SMALL_CHANGE
    else:
        verdict = NO_CHANGE
    direction = "worse" if worse_by > 0 else "better"
    # The p-value of the direction the data moved in: "worse" for a regression, "better" for an improvement.
    shown_p = p_value if worse_by > 0 else 1 - p_value
    episodes = " (each side's SE includes its shared evaluation episodes)" if baseline_common or current_common else ""
    message = (
        f"{metric} {verdict}: {cur_mean:.4g} ± {cur_se:.2g} now vs {base_mean:.4g} ± {base_se:.2g} in the baseline, "
        f"over {len(current)} vs {len(baseline)} {unit}s{episodes}, "
        f"{direction} by {abs(worse_by):.4g} ({name} p = {shown_p:.2g} for '{direction}'; "
        f"a regression needs p < {alpha:.2g} and a difference >= {effect:.3g}{effect_note})"
    )
    return Comparison(
        metric,
        verdict,
        base_mean,
        base_se,
        cur_mean,
        cur_se,
        p_value,
        message,
        baseline_n=len(baseline),
        current_n=len(current),
        alpha=alpha,
        min_effect=effect,
    )


@dataclasses.dataclass
class BaselineCheck:
    """What the gate found for one case."""

    status: str
    """"regressed", "improved", ``NO_CHANGE``, ``SMALL_CHANGE`` (the worst of its comparisons' verdicts), "missing",
    "mismatch", "broken" (unreadable file) or "saved"."""
    path: Path
    comparisons: list[Comparison] = dataclasses.field(default_factory=list)
    note: str = ""
    """One line for the end-of-run summary."""
    failures: list[str] = dataclasses.field(default_factory=list)
    """Why the case fails because of its baseline (regressions; with ``strict``, also missing or mismatched)."""

    def row(self) -> dict[str, Any]:
        """The plain-JSON form that travels on the test report and into the case log."""
        return {
            "status": self.status,
            "path": str(self.path),
            "note": self.note,
            "failures": self.failures,
            "comparisons": [dataclasses.asdict(c) for c in self.comparisons],
        }


@dataclasses.dataclass(frozen=True)
class GateSettings:
    """``[tool.pytest_marl.gate]``: the level, the minimum effects, and which learners are held to the reference."""

    alpha: float = DEFAULT_ALPHA
    min_effect: Mapping[str, float] = dataclasses.field(default_factory=lambda: dict(DEFAULT_MIN_EFFECT))
    min_effect_lead: float = MIN_EFFECT_LEAD
    """The re-trained seeds' minimum effect as a share of the baseline's lead over the reference (``MIN_EFFECT_LEAD``),
    for learners that repeat under a seed."""
    beat_reference: bool = True
    """At a budget with a reference policy, a learner case with no threshold of its own (its budget's or the
    project's; a scenario's defaults do not count) fails unless it beats the reference over its training runs at
    p < ``alpha`` (``reference_failure``)."""
    reference_exempt: tuple[str, ...] = ()
    """Case-id patterns (``fnmatch``; ``<pattern>@<budget>`` for one budget) that ``beat_reference`` spares."""

    def holds_to_reference(self, case_id: str, budget: str) -> bool:
        return self.beat_reference and not any(
            case_matches(pattern, case_id, budget) for pattern in self.reference_exempt
        )


GATE_KEYS = ("alpha", "min_effect", "min_effect_lead", "beat_reference", "reference_exempt")


def gate_settings(settings: Mapping[str, Any]) -> GateSettings:
    """The ``[tool.pytest_marl.gate]`` table, checked; bad values are one sentence."""
    unknown = sorted(set(settings) - set(GATE_KEYS))
    if unknown:
        raise ValueError(f"[tool.pytest_marl.gate] has unknown keys {unknown}; it takes {', '.join(GATE_KEYS)}")
    alpha = settings.get("alpha", DEFAULT_ALPHA)
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not 0 < alpha < 1:
        raise ValueError(f"[tool.pytest_marl.gate] alpha must be a number between 0 and 1 (got {alpha!r})")
    effects = dict(DEFAULT_MIN_EFFECT)
    for metric, value in dict(settings.get("min_effect", {})).items():
        if metric not in BY_NAME and not metric.startswith(TEAM_PREFIX):
            raise ValueError(
                f"[tool.pytest_marl.gate] min_effect names unknown metric {metric!r}; "
                f"gated metrics: {', '.join(BY_NAME)} and {TEAM_PREFIX}<team> of a scenario's teams"
            )
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
            raise ValueError(f"[tool.pytest_marl.gate] min_effect.{metric} must be a number >= 0 (got {value!r})")
        effects[metric] = float(value)
    share = settings.get("min_effect_lead", MIN_EFFECT_LEAD)
    if isinstance(share, bool) or not isinstance(share, (int, float)) or not share >= 0:
        raise ValueError(
            f"[tool.pytest_marl.gate] min_effect_lead must be a number >= 0, a share of the learner's lead over the "
            f"reference such as 0.2 (got {share!r})"
        )
    beat = settings.get("beat_reference", True)
    if not isinstance(beat, bool):
        raise ValueError(f"[tool.pytest_marl.gate] beat_reference must be true or false (got {beat!r})")
    exempt = settings.get("reference_exempt", [])
    if not isinstance(exempt, list) or not all(isinstance(p, str) and p for p in exempt):
        raise ValueError(
            "[tool.pytest_marl.gate] reference_exempt must be a list of case-id patterns such as "
            f'["sar-v0-a2c-*@long"] (got {exempt!r})'
        )
    return GateSettings(float(alpha), effects, float(share), beat, tuple(exempt))


def reference_failure(summary: Mapping[str, Any], alpha: float) -> str | None:
    """None when a learner case's re-trained seeds beat the budget's reference policy on the same episodes at
    p < ``alpha`` (the one-sided Welch test over training runs that ``runner`` recorded as ``reference_p_<lead>``),
    else one sentence with both means, p and the bar. Also None when the case was not run beside a reference (fewer
    than 2 re-training seeds)."""
    lead = summary.get("reference_metric")
    if lead is None or f"reference_p_{lead}" not in summary:
        return None
    p_value = summary[f"reference_p_{lead}"]
    if math.isfinite(p_value) and p_value < alpha:
        return None
    seeds = len(summary.get(f"reference_seeds_{lead}", ()))
    return (
        f"{lead} {summary[lead]:.4g} over {seeds} training runs is not significantly better than "
        f"{summary.get('reference', 'the reference')}'s {summary[f'reference_{lead}']:.4g} on the same episodes "
        f"(one-sided Welch p = {p_value:.2g}; the bar: p < {alpha:g}); a learner with no threshold of its own must "
        "beat the reference: give it one in [tool.pytest_marl.thresholds], or exempt it with "
        "[tool.pytest_marl.gate] reference_exempt"
    )


def common_episode_variance(samples: Mapping[str, Sequence[float]], key: str) -> float:
    """The variance a study's trials share through their common evaluation episodes, bounded above by the mean of
    the trials' squared standard errors (``<key>_se``; Cov(i, j) <= (Var i + Var j) / 2); 0 without them (reference
    policies, whose episodes are independent, and baselines recorded before the gate counted it)."""
    errors = [e for e in samples.get(f"{key}_se", ()) if math.isfinite(e)]
    return math.fsum(e * e for e in errors) / len(errors) if errors else 0.0


def compare_samples(
    baseline: Mapping[str, Sequence[float]],
    current: Mapping[str, Sequence[float]],
    *,
    alpha: float = DEFAULT_ALPHA,
    min_effect: Mapping[str, float] | None = None,
    unit: str = "sample",
    same_episodes: bool = False,
    metrics: Sequence[Metric] = GATED,
    test: str = "welch",
    leads: Mapping[str, float] | None = None,
    lead_fraction: float = MIN_EFFECT_LEAD,
) -> list[Comparison]:
    """Every gated metric (``metrics``: the scenario's declaration, ``pytest_marl.core.metrics.declared``) that has at
    least 2 samples on each side, the m compared tested at levels that sum to ``alpha`` (``alpha_split``), so that a
    case, which fails when any metric regresses, false-alarms at most ``alpha``. ``same_episodes``: both sides were
    evaluated on the same seeded episodes, so the variance their trials share cancels and is not counted.
    ``leads``: metric name -> the baseline's lead over the reference on it (``leads_over_reference``); where it is
    positive, the metric's minimum effect is at most ``lead_fraction`` of it (``MIN_EFFECT_LEAD``)."""
    effects = {**DEFAULT_MIN_EFFECT, **(min_effect or {})}
    compared = [
        metric
        for metric in metrics
        if len(baseline.get(metric.sample_key, ())) >= 2 and len(current.get(metric.sample_key, ())) >= 2
    ]
    levels = alpha_split(compared, alpha)
    comparisons = []
    for declared_metric in compared:
        metric, key = declared_metric.name, declared_metric.sample_key
        effect, note = effects.get(metric, declared_metric.min_effect), ""
        lead = (leads or {}).get(metric, math.nan)
        if math.isfinite(lead) and lead > 0 and lead_fraction * lead < effect:
            effect = lead_fraction * lead
            note = f" ({lead_fraction:g} of the baseline's lead over the reference, {lead:.3g})"
        common = (
            (0.0, 0.0)
            if same_episodes
            else (common_episode_variance(baseline, key), common_episode_variance(current, key))
        )
        if not same_episodes and (f"{key}_se" not in baseline or f"{key}_se" not in current):
            # one side recorded before the gate counted it: the same budget evaluates on as many episodes, so its
            # common variance is taken to be the other side's
            common = (max(common),) * 2
        comparisons.append(
            compare(
                metric,
                baseline[key],
                current[key],
                alpha=levels[metric],
                min_effect=effect,
                baseline_common=common[0],
                current_common=common[1],
                unit=unit,
                higher_is_better=declared_metric.higher_is_better,
                test=test,
                effect_note=note,
            )
        )
    return comparisons


def alpha_split(compared: Sequence[Metric], alpha: float) -> dict[str, float]:
    """Metric name -> the level it is tested at: ``alpha`` for one metric; for several, ``LEAD_ALPHA_SHARE`` of it
    for the lead (``metrics.lead_of``) and the rest shared equally by the others (a weighted Bonferroni split)."""
    if len(compared) <= 1:
        return {m.name: alpha for m in compared}
    first = lead_of(compared).name
    rest = alpha * (1 - LEAD_ALPHA_SHARE) / (len(compared) - 1)
    return {m.name: alpha * LEAD_ALPHA_SHARE if m.name == first else rest for m in compared}


def leads_over_reference(
    final: Mapping[str, Sequence[float]], reference: Mapping[str, Sequence[float]], metrics: Sequence[Metric]
) -> dict[str, float]:
    """Metric name -> how far a learner's re-trained seeds (``final``, by sample key) are better than the reference
    policy's seeds on the same episodes (``reference``, by sample key), in the metric's direction; metrics with
    fewer than 2 seeds on a side are left out."""
    out = {}
    for m in metrics:
        mine, theirs = list(final.get(m.sample_key, ())), list(reference.get(m.sample_key, ()))
        if len(mine) >= 2 and len(theirs) >= 2:
            ahead = mean_and_se(mine)[0] - mean_and_se(theirs)[0]
            out[m.name] = ahead if m.higher_is_better else -ahead
    return out


def _unit(unit: str) -> str:
    return "training run" if unit == "trial" else unit


PREDICTION_MIN_SEEDS = 10
"""A learner's re-trained seeds are compared by the prediction test (``stats.prediction_p_value``) when its
baseline holds at least this many (``Budget.baseline_seeds``): with no change the current seeds are new draws of the
same training-run distribution, whose spread the baseline measures on 9+ degrees of freedom; below it, Welch."""

FINAL_UNIT = "re-training seed"
"""How the gate's messages count a learner's re-trained best: one sample per seed."""


def _comparable(
    baseline: Mapping[str, Sequence[float]], current: Mapping[str, Sequence[float]], metrics: Sequence[Metric]
) -> bool:
    return any(len(baseline.get(m.sample_key, ())) >= 2 and len(current.get(m.sample_key, ())) >= 2 for m in metrics)


def compare_case(
    baseline: Mapping[str, Sequence[float]],
    current: Mapping[str, Sequence[float]],
    *,
    baseline_final: Mapping[str, Sequence[float]] | None = None,
    current_final: Mapping[str, Sequence[float]] | None = None,
    alpha: float = DEFAULT_ALPHA,
    min_effect: Mapping[str, float] | None = None,
    unit: str = "episode",
    same_episodes: bool = False,
    metrics: Sequence[Metric] = GATED,
    final_leads: Mapping[str, float] | None = None,
    lead_fraction: float = MIN_EFFECT_LEAD,
) -> list[Comparison]:
    """Every comparison of one case: its samples (episodes, or a learner's HPO trials) and, where both sides have
    2+ re-training seeds of a learner's best, those seeds, with ``alpha`` split over the families compared
    (Bonferroni), so that the case false-alarms at most ``alpha``; ``metrics``: the scenario's declaration.
    ``final_leads``: the baseline's seeds' lead over the reference (``leads_over_reference``), which caps the re-trained
    seeds' minimum effects at ``lead_fraction`` of it (``MIN_EFFECT_LEAD``); None: the metrics' ``min_effect``."""
    families = []
    if _comparable(baseline, current, metrics):
        families.append(("trials" if unit == "trial" else "", baseline, current, _unit(unit), same_episodes))
    if unit == "trial" and _comparable(baseline_final or {}, current_final or {}, metrics):
        # each seed's episodes are its own, so the spread over seeds holds their noise: nothing shared to add
        families.append(("final", baseline_final or {}, current_final or {}, FINAL_UNIT, True))
    comparisons = []
    for family, base, cur, unit_name, same in families:
        wide = family == "final" and min(len(v) for v in base.values() if v) >= PREDICTION_MIN_SEEDS
        for c in compare_samples(
            base,
            cur,
            alpha=alpha / len(families),
            min_effect=min_effect,
            unit=unit_name,
            same_episodes=same,
            metrics=metrics,
            test="prediction" if wide else "welch",
            leads=final_leads if family == "final" else None,
            lead_fraction=lead_fraction,
        ):
            message = f"re-trained best: {c.message}" if family == "final" else c.message
            comparisons.append(dataclasses.replace(c, family=family, message=message))
    return comparisons


def check_case(
    *,
    root: str | Path,
    case_id: str,
    scenario_id: str,
    scenario_params: dict[str, Any],
    budget: str,
    unit: str,
    samples: Mapping[str, Sequence[float]],
    strict: bool = False,
    alpha: float = DEFAULT_ALPHA,
    min_effect: Mapping[str, float] | None = None,
    variations: Sequence[Mapping[str, Any]] = (),
    seed: int | None = None,
    final: Mapping[str, Sequence[float]] | None = None,
    metrics: Sequence[Metric] = GATED,
    lead_fraction: float | None = None,
) -> BaselineCheck:
    """Compare a case's samples (``rewards``, ``lengths``, ``successes``) with its stored baseline, and each of its
    robustness ``variations`` (``overrides`` plus samples) with the baseline's variation of the same overrides, at
    ``alpha`` split over the variations compared (Bonferroni again). ``seed``: the case seed, which the baseline's
    provenance also records; the same seed means the same evaluation episodes on both sides. ``final``: a learner's
    re-trained best, one sample per re-training seed (``compare_case``). ``lead_fraction``: cap the re-trained seeds'
    minimum effects at that share of the baseline's lead over its reference (a learner that repeats under a seed,
    ``MIN_EFFECT_LEAD``); None: the metrics' ``min_effect``."""
    path = baselines.baseline_path(root, case_id, budget)
    stored = _stored_baseline(
        path, case_id, scenario_id, budget, unit=unit, scenario_params=scenario_params, strict=strict
    )
    if isinstance(stored, BaselineCheck):
        return stored
    comparisons = compare_case(
        stored.samples,
        samples,
        baseline_final=stored.final,
        current_final=final,
        alpha=alpha,
        min_effect=min_effect,
        unit=unit,
        same_episodes=seed is not None and stored.provenance.get("seed") == seed,
        metrics=metrics,
        final_leads=None if lead_fraction is None else baseline_leads(stored, metrics),
        lead_fraction=MIN_EFFECT_LEAD if lead_fraction is None else lead_fraction,
    )
    if not comparisons:
        note = f"not compared: fewer than 2 {unit}s on one side ({path})"
        return BaselineCheck("mismatch", path, note=note, failures=[note] if strict else [])
    verdicts = {c.verdict for c in comparisons}
    status = next((v for v in ("regressed", "improved", NO_CHANGE) if v in verdicts), SMALL_CHANGE)
    note = _comparisons_note(status, comparisons, path=path, unit=unit)
    failures = [c.message for c in comparisons if c.fails]
    if variations and stored.variations:
        regressed, note_tail = _compare_variations(
            variations, stored.variations, alpha=alpha, min_effect=min_effect, metrics=metrics
        )
        failures += regressed
        note += note_tail
        if regressed:
            status = "regressed"
    return BaselineCheck(status, path, comparisons, note, failures)


def baseline_leads(stored: baselines.Baseline, metrics: Sequence[Metric]) -> dict[str, float]:
    """A stored baseline's re-trained seeds' lead over the reference it was recorded beside (its summary's
    ``reference_seeds_<metric>``), per metric; empty where it has none."""
    reference = {m.sample_key: stored.summary.get(f"reference_seeds_{m.name}", ()) for m in metrics}
    return leads_over_reference(stored.final or {}, reference, metrics)


def _stored_baseline(
    path: Path,
    case_id: str,
    scenario_id: str,
    budget: str,
    *,
    unit: str,
    scenario_params: dict[str, Any],
    strict: bool,
) -> Any:
    """The stored baseline of the case, or the ``BaselineCheck`` that says why there is none to compare with
    (missing, broken, or of another case, scenario, budget or unit): a failure only under ``strict``, but a broken
    file always fails."""
    if not path.exists():
        note = f"no baseline at {path}; record one with --marl-save-baselines"
        return BaselineCheck(
            "missing", path, note=note, failures=[note + " (--marl-strict-baselines)"] if strict else []
        )
    try:
        baseline = baselines.load(path)
    except (OSError, ValueError) as exc:
        return BaselineCheck("broken", path, note=str(exc), failures=[str(exc)])
    why = baselines.mismatch(baseline, case_id, scenario_id, budget, unit=unit, scenario_params=scenario_params)
    if why:
        note = f"not compared: {why}; re-record it with --marl-save-baselines"
        return BaselineCheck(
            "mismatch", path, note=note, failures=[note + " (--marl-strict-baselines)"] if strict else []
        )
    return baseline


def _comparisons_note(status: str, comparisons: Sequence[Comparison], *, path: Path, unit: str) -> str:
    """The verdict's line: with no significant change, every metric's two means and the comparison closest to its
    bar (its p and the bar); otherwise the messages of the comparisons that gave the verdict."""
    if status not in (NO_CHANGE, SMALL_CHANGE):
        return f"{status} vs {path.name} ({unit}s): " + "; ".join(c.message for c in comparisons if c.verdict == status)
    values = ", ".join(
        f"{'re-trained best ' if c.family == 'final' else ''}{c.metric} {c.current_mean:.4g} ± {c.current_se:.2g} "
        f"(baseline {c.baseline_mean:.4g} ± {c.baseline_se:.2g})"
        for c in comparisons
    )
    per_family = {
        c.family: f"{c.current_n} vs {c.baseline_n} {FINAL_UNIT if c.family == 'final' else _unit(unit)}s"
        for c in comparisons
    }
    closest = min(comparisons, key=lambda c: c.p_value / c.alpha)
    return (
        f"{status} vs {path.name} ({', '.join(per_family.values())}): {values}; closest to its bar: "
        f"{'re-trained best ' if closest.family == 'final' else ''}{closest.metric} p = {closest.p_value:.2g} "
        f"for 'worse' against p < {closest.alpha:.2g}"
    )


def _compare_variations(
    variations: Sequence[Mapping[str, Any]],
    stored: Sequence[Mapping[str, Any]],
    *,
    alpha: float,
    min_effect: Mapping[str, float] | None,
    metrics: Sequence[Metric],
) -> tuple[list[str], str]:
    """Each robustness variation beside the baseline's of the same overrides, at ``alpha`` split over those matched
    (Bonferroni): the regressions, and the note's tail (how many compared, regressed, missing)."""
    by_key = {baselines.variation_key(v["overrides"]): v for v in stored}
    matched = [
        (v, by_key[baselines.variation_key(v["overrides"])])
        for v in variations
        if baselines.variation_key(v["overrides"]) in by_key
    ]
    regressed = []
    for current, base in matched:
        for c in compare_samples(
            base, current, alpha=alpha / len(matched), min_effect=min_effect, unit="episode", metrics=metrics
        ):
            if c.fails:
                regressed.append(f"variation {baselines.variation_key(current['overrides'])}: {c.message}")
    note = f"; {len(matched)} robustness variations compared, {len(regressed)} regressed metric(s)"
    missing = len(variations) - len(matched)
    if missing:
        note += f", {missing} not in the baseline (drawn with another seed or families: re-record it)"
    return regressed, note


# --------------------------------------------------------------------------- a case's verdict

SEQUENTIAL_SHARES = (0.2, 0.8)
"""The sequential test's levels, as shares of the case's alpha: its first look (the first re-trained seeds) fails
the case below the first, its second (every seed) below the second; they sum to 1 (Bonferroni over the looks)."""
SEQUENTIAL_FUTILITY = 0.25
"""The first look passes the case without more seeds when the smallest p of its comparisons, each scaled to the
case's level (``p x alpha / its own alpha``), is above this: far from a regression, more seeds would not find one."""
MORE = "more"
"""``first_look``'s answer when the first seeds are undecided: train the budget's ``more_seeds_for``."""


def sequential_decision(comparisons: Sequence[Comparison], first_alpha: float) -> str:
    """``"fail"`` when a comparison made at ``first_alpha`` fails, ``"pass"`` when none is near (the smallest p, each
    scaled to ``first_alpha``, above ``SEQUENTIAL_FUTILITY``) or there is nothing to compare, else ``MORE``."""
    if any(c.fails for c in comparisons):
        return "fail"
    if not comparisons or min(c.p_value * first_alpha / c.alpha for c in comparisons) > SEQUENTIAL_FUTILITY:
        return "pass"
    return MORE


def sequential_alpha(case: Case, seeds: int, alpha: float) -> float:
    """The level the re-trained seeds of ``case`` are compared at: ``alpha`` where its budget's test is not
    sequential for it; with ``seeds`` no more than its first ones, the first look's share; else the second's."""
    budget, name = case.budget, case.algorithm.name
    if not budget.more_seeds(name):
        return alpha
    return alpha * SEQUENTIAL_SHARES[0 if seeds <= budget.seeds(name) else 1]


def first_look(case: Case, final: Mapping[str, Sequence[float]], *, root: Path, settings: GateSettings) -> str:
    """Whether a case's first re-trained seeds (``final``, one sample per seed) decide it against its stored baseline:
    ``"fail"`` (a threshold missed, or a regression at the first look's level), ``"pass"`` (nothing near a regression,
    or no baseline to compare with) or ``MORE`` (undecided: the runner trains the budget's ``more_seeds_for``). Every
    process sharing a case reaches the same answer from the same seeds."""
    compared = declared(case.scenario)
    summary = {m.name: sum(final[m.sample_key]) / len(final[m.sample_key]) for m in compared if final.get(m.sample_key)}
    if any(t.metric in summary and t.fails(summary) for t in case.thresholds):
        return "fail"
    first_alpha = sequential_alpha(case, len(final.get(GATED[0].sample_key, ())), settings.alpha)
    check = check_case(
        root=root,
        case_id=case.id,
        scenario_id=case.scenario.id,
        scenario_params=dict(case.scenario.params),
        budget=case.budget.name,
        unit="trial",
        samples={},
        final=final,
        metrics=compared,
        alpha=first_alpha,
        min_effect=dict(settings.min_effect),
        seed=case.seed,
        lead_fraction=settings.min_effect_lead if case.repeatable else None,
    )
    return sequential_decision(check.comparisons, first_alpha)


def judge_baseline(case: Case, outcome: Any, *, root: Path, settings: GateSettings, strict: bool) -> BaselineCheck:
    """Compare a finished case with its stored baseline (``check_case`` on the case's samples, its re-trained runs
    and its robustness variations). A learner that is not repeatable under a seed (asynchronous actors) re-runs as if
    re-seeded: at a budget that does not gate learners (smoke) its regression is reported, and cannot fail it."""
    unit, samples = baselines.case_samples(case, outcome)
    seeds = len((outcome.final or {}).get(GATED[0].sample_key, ()))
    alpha = sequential_alpha(case, seeds, settings.alpha)
    check = check_case(
        variations=[
            {"overrides": item["overrides"], **item["samples"]}
            for item in (outcome.robustness or {}).get("variations", [])
            if "samples" in item
        ],
        root=root,
        case_id=case.id,
        scenario_id=case.scenario.id,
        scenario_params=dict(case.scenario.params),
        budget=case.budget.name,
        unit=unit,
        samples=samples,
        final=outcome.final,
        metrics=declared(case.scenario),
        strict=strict,
        alpha=alpha,
        min_effect=dict(settings.min_effect),
        seed=case.seed,
        lead_fraction=settings.min_effect_lead if case.repeatable else None,
    )
    if alpha != settings.alpha:
        look = "first" if seeds <= case.budget.seeds(case.algorithm.name) else "second"
        check = dataclasses.replace(
            check,
            note=f"{check.note} (sequential: the {look} look, {seeds} seeds at {alpha:.2g} of {settings.alpha:g})",
        )
    if check.status == "regressed" and not case.repeatable and not case.budget.gate_learners:
        check = dataclasses.replace(
            check,
            failures=[],
            note=f"{check.note} (reported only: {case.algorithm.name} is not repeatable under a seed here, and "
            f"the {case.budget.name} budget does not gate learners)",
        )
    return check


def held_to_reference(case: Case, settings: GateSettings) -> bool:
    """Whether the case is held to beating its budget's reference policy: a learner at a budget with a reference,
    with no threshold of its own (one its budget or the project set: a scenario's defaults are passed by a policy
    acting at random), unless ``[tool.pytest_marl.gate]`` turns the rule off for it (``GateSettings``)."""
    return (
        case.reference is not None
        and not any(threshold.case_specific for threshold in case.thresholds)
        and settings.holds_to_reference(case.id, case.budget.name)
    )


CHECKS = ("threshold", "baseline", "reference", "robustness")
"""The checks a case passes or fails, in the order its failure lists them."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class Verdict:
    """Which of a case's checks failed, and why: each reason a sentence with the numbers."""

    reasons: dict[str, list[str]]
    """Check name (``CHECKS``) -> its failures; an empty list: passed."""
    reference_gate: bool
    """Whether the case was held to beating the reference (``held_to_reference``)."""

    @property
    def failures(self) -> list[str]:
        """Every failure, each prefixed by its check ("baseline <path> is not valid JSON" already names it)."""
        return [
            reason if reason.startswith(name) else f"{name}: {reason}"
            for name, reasons in self.reasons.items()
            for reason in reasons
        ]

    @property
    def failed_checks(self) -> list[str]:
        return [name for name, reasons in self.reasons.items() if reasons]


def verdict(case: Case, outcome: Any, *, baseline: BaselineCheck, settings: GateSettings) -> Verdict:
    """The case's verdict: its thresholds (and every gated metric finite), its baseline comparison, the reference
    (where it is held to it) and its robustness variations."""
    result = outcome.summary
    misses = [miss for threshold in case.thresholds if (miss := threshold.fails(result))]
    misses += [
        f"{metric} is {result[metric]} (not a finite number)" for metric in NAMES if not math.isfinite(result[metric])
    ]
    held = held_to_reference(case, settings)
    behind = reference_failure(result, settings.alpha) if held else None
    reasons = {
        "threshold": misses,
        "baseline": list(baseline.failures),
        "reference": [behind] if behind else [],
        "robustness": list((outcome.robustness or {}).get("failures", [])),
    }
    return Verdict(reasons=reasons, reference_gate=held)
