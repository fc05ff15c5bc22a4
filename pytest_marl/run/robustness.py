"""Robustness of a case: its trained policy evaluated on K generated variations of its scenario.

A case declares what may vary in ``pyproject.toml``; the families are the scenario's (``ScenarioStrategies``,
``sar-v0``: ``grid_size``, ``start_cells``, ``targets``, ``episode_length``, ``sensors``)::

    [tool.pytest_marl.robustness]
    "sar-v0-*" = { vary = ["grid_size", "start_cells"], variations = 8, episodes = 50,
                   thresholds = { mean_episode_reward = ">= 1.0" } }

Keys match case ids as threshold keys do (``fnmatch``, ``@budget``); the last matching entry wins. Variations are
drawn by Hypothesis from the families in turn, seeded by the case's seed, so a run draws the same ones every time
(in CI too, where the seed is fixed) and they can be baselined. A drawn variation the scenario rejects is filtered
with the scenario's own reason; one that breaks the algorithm (an exception while it plays) fails that variation,
with the error, not the session. Every variation must meet the thresholds; the case reports the median and the worst
variation, and a failing one is printed with the command that reproduces it (``--marl-variation JSON``).
"""

from __future__ import annotations

import dataclasses
import json
import random
import statistics
from collections.abc import Mapping, Sequence
from typing import Any

from ..core import shell, topics
from ..core.metrics import BY_NAME, Metric, declared
from ..core.options import MAX_EVAL_EPISODES
from ..core.thresholds import Threshold, case_matches, parse_threshold

ROBUSTNESS_KEYS = {"vary", "variations", "episodes", "thresholds"}


@dataclasses.dataclass(frozen=True)
class RobustnessPlan:
    families: tuple[str, ...]
    count: int
    episodes: int
    thresholds: tuple[Threshold, ...]
    source: str
    explicit: tuple[tuple[tuple[str, Any], ...], ...] = ()
    """``--marl-variation`` overrides (as sorted items, to stay hashable): evaluated instead of drawn ones."""

    def explicit_overrides(self) -> list[dict[str, Any]]:
        return [dict(items) for items in self.explicit]


def resolve_plan(
    case_id: str,
    *,
    budget: str,
    settings: Mapping[str, Any],
    count: int | None = None,
    explicit: Sequence[Mapping[str, Any]] = (),
) -> RobustnessPlan | None:
    """The plan of ``[tool.pytest_marl.robustness]`` for this case (None: no robustness check); bad config is one
    sentence. ``count`` (``--marl-variations``) overrides K; ``explicit`` replaces the drawn variations."""
    chosen: tuple[str, Mapping[str, Any]] | None = None
    for pattern, table in settings.items():
        if case_matches(pattern, case_id, budget):
            chosen = (pattern, table)
    if chosen is None or count == 0:
        return None
    pattern, table = chosen
    source = f"[tool.pytest_marl.robustness] {pattern!r}"
    if not isinstance(table, Mapping):
        raise ValueError(f"{source} must be a table with vary = [families] (got {table!r})")
    unknown = sorted(set(table) - ROBUSTNESS_KEYS)
    if unknown:
        raise ValueError(f"{source} has unknown keys {unknown}; it takes {', '.join(sorted(ROBUSTNESS_KEYS))}")
    families = table.get("vary")
    if not isinstance(families, list) or not families or not all(isinstance(f, str) for f in families):
        raise ValueError(f"{source}: vary must be a non-empty list of variation families, e.g. ['grid_size']")
    variations = count if count is not None else table.get("variations", 8)
    episodes = table.get("episodes", 50)
    for name, value in (("variations", variations), ("episodes", episodes)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{source}: {name} must be an integer >= 1 (got {value!r})")
    if episodes > MAX_EVAL_EPISODES:
        raise ValueError(f"{source}: episodes must be at most {MAX_EVAL_EPISODES:,} per variation (got {episodes:,})")
    limits = table.get("thresholds", {})
    if not isinstance(limits, Mapping):
        raise ValueError(f"{source}: thresholds must be a table of metric = '<op> <value>'")
    thresholds = []
    for metric, text in limits.items():
        if metric not in BY_NAME:
            raise ValueError(f"{source}: a variation can be held to {', '.join(BY_NAME)}, not {metric!r}")
        threshold = parse_threshold(metric, text, source)
        if threshold is not None:
            thresholds.append(threshold)
    return RobustnessPlan(
        tuple(families),
        variations,
        episodes,
        tuple(thresholds),
        source,
        tuple(tuple(sorted(o.items())) for o in explicit),
    )


def draw_variations(spec: Any, plan: RobustnessPlan, seed: int) -> tuple[list[dict], list[dict]]:
    """``plan.count`` distinct valid variations ``{"family", "overrides"}``, and the filtered ones with a reason.

    The families are drawn in turn; Hypothesis is seeded with ``seed`` (and not derandomized), so the same seed
    draws the same variations on every run and every machine."""
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hypothesis_seed
    from hypothesis import strategies as st

    from ..strategies import valid_variation, variations

    if plan.explicit:
        drawn = [{"family": "explicit", "overrides": o} for o in plan.explicit_overrides()]
        return _keep_valid(spec, drawn, len(drawn), valid_variation)
    per_family = {family: variations(spec, family) for family in plan.families}  # unknown family: one sentence
    candidates: list[dict] = []
    seen: set[str] = set()
    budget = plan.count * 10  # draws per family before giving up on finding more distinct variations

    def collector(family: str, found: list[dict]) -> Any:
        @hypothesis_seed(seed)
        @settings(
            max_examples=budget,
            database=None,
            derandomize=False,
            deadline=None,
            phases=[Phase.generate],
            suppress_health_check=list(HealthCheck),
        )
        @given(st.data())
        def collect(data: Any) -> None:
            overrides = data.draw(per_family[family])
            key = json.dumps([family, overrides], sort_keys=True, default=str)
            if key not in seen:
                seen.add(key)
                found.append({"family": family, "overrides": overrides})

        return collect

    shuffle = random.Random(seed).shuffle
    for family in plan.families:
        found: list[dict] = []
        collector(family, found)()
        # Hypothesis starts every run from its simplest example (a family's boundary: the smallest grid, the corner
        # start), whatever the seed; shuffling what it drew, by the seed, makes other seeds draw other variations.
        shuffle(found)
        candidates.append(found)
    # Interleave the families, so K variations cover every family even when K is small.
    drawn = [item for group in _zip_longest(candidates) for item in group]
    return _keep_valid(spec, drawn, plan.count, valid_variation)


def _zip_longest(groups: list[list[dict]]) -> list[list[dict]]:
    longest = max((len(g) for g in groups), default=0)
    return [[g[i] for g in groups if i < len(g)] for i in range(longest)]


def _keep_valid(spec: Any, drawn: list[dict], count: int, valid_variation: Any) -> tuple[list[dict], list[dict]]:
    kept, filtered = [], []
    base = _resolved_params(spec, {})
    for item in drawn:
        if len(kept) == count:
            break
        reason = valid_variation(spec, {**spec.params, **item["overrides"]})
        if reason is None and base is not None and _resolved_params(spec, item["overrides"]) == base:
            reason = "the same scenario as the base (every override equals its current value)"
        (filtered if reason else kept).append({**item, **({"reason": reason} if reason else {})})
    return kept, filtered


def _resolved_params(spec: Any, overrides: Mapping[str, Any]) -> Any:
    """The env's own resolved parameters (``env.params``) where it exposes them, to spot a no-op variation."""
    from ..api import Scenario

    env = Scenario(spec, {**spec.params, **overrides}).make_parallel_env()
    try:
        return getattr(env, "params", None)
    finally:
        env.close()


def evaluate_variations(
    spec: Any, policy: Any, *, plan: RobustnessPlan, seed: int, case_id: str, record: Any = None
) -> dict[str, Any]:
    """Evaluate ``policy`` on the plan's variations; the result travels on the case's report row."""
    from ..api import Scenario
    from ..core.case import stable_seed
    from ..evaluation import evaluate
    from ..evidence.baselines import episode_samples, variation_key

    kept, filtered = draw_variations(spec, plan, stable_seed(seed, "variations"))
    items = []
    for index, variation in enumerate(kept):
        overrides = variation["overrides"]
        item = {"index": index, "family": variation["family"], "overrides": overrides, "misses": []}
        try:
            scenario = Scenario(spec, {**spec.params, **overrides})
            # Seeded by the variation itself, not its place in the list: --marl-variation replays it exactly.
            episodes_seed = stable_seed(seed, "variation", variation_key(overrides))
            result = evaluate(policy, scenario, plan.episodes, episodes_seed)
        except Exception as exc:  # the variation broke the algorithm: a failure of this variation only
            item["error"] = f"{type(exc).__name__}: {exc}"
        else:
            item.update(result.summary())
            item["misses"] = [miss for t in plan.thresholds if (miss := t.fails(item))]
            samples = episode_samples(result.rewards, result.lengths, result.successes)
        items.append(item)
        if record is not None:
            record(topics.VARIATION, {**item, **(samples if "error" not in item else {})})
        if "error" not in item:
            item["samples"] = samples  # for the baseline gate; stripped from the report row by the suite
    for item in filtered:
        if record is not None:
            record(topics.FILTERED, item)
    return {
        "families": list(plan.families),
        "episodes": plan.episodes,
        "variations": items,
        "filtered": filtered,
        "failures": [_failure_line(case_id, item) for item in items if item.get("error") or item["misses"]],
        **_median_and_worst(items, declared(spec)),
    }


def without_samples(robustness: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """The robustness result for the report row: per-episode samples stay in the log and the baseline."""
    if robustness is None:
        return None
    items = [{k: v for k, v in item.items() if k != "samples"} for item in robustness["variations"]]
    return {**robustness, "variations": items}


def _median_and_worst(items: list[dict], metrics: Sequence[Metric]) -> dict[str, Any]:
    """Per metric the scenario gates (``metrics``, with its directions), the median over the variations and the
    worst one."""
    scored = [item for item in items if "error" not in item]
    out: dict[str, Any] = {}
    for declared_metric in metrics:
        metric = declared_metric.name
        values = [item[metric] for item in scored]
        if not values:
            continue
        worst = (min if declared_metric.higher_is_better else max)(scored, key=lambda item: item[metric])
        out[f"median_{metric}"] = statistics.median(values)
        out[f"worst_{metric}"] = worst[metric]
        out[f"worst_{metric}_variation"] = {"family": worst["family"], "overrides": worst["overrides"]}
    return out


def reproduce_command(case_id: str, overrides: Mapping[str, Any]) -> str:
    return (
        f"{shell.PYTHON} -m pytest --marl-suite -k {case_id} --marl-variation '{json.dumps(overrides, sort_keys=True)}'"
    )


def _failure_line(case_id: str, item: dict) -> str:
    what = f"variation {item['index']} ({item['family']} {json.dumps(item['overrides'], sort_keys=True)})"
    why = f"broke the algorithm: {item['error']}" if item.get("error") else "; ".join(item["misses"])
    return f"{what}: {why}; reproduce: {reproduce_command(case_id, item['overrides'])}"


def summary_line(robustness: Mapping[str, Any]) -> str:
    """One line for the end-of-run summary: counts, and the median and worst reward with the worst variation."""
    items = robustness["variations"]
    broken = sum(1 for item in items if item.get("error"))
    head = f"{len(items)} variations of {', '.join(robustness['families'])} ({robustness['episodes']} episodes each"
    head += f", {len(robustness['filtered'])} filtered, {broken} broke the policy)"
    if "median_mean_episode_reward" not in robustness:
        return head
    worst = robustness["worst_mean_episode_reward_variation"]
    line = (
        f"{head}: reward median {robustness['median_mean_episode_reward']:.2f}, worst "
        f"{robustness['worst_mean_episode_reward']:.2f} ({worst['family']} "
        f"{json.dumps(worst['overrides'], sort_keys=True)})"
    )
    if "median_mean_episode_length" in robustness:  # where the scenario gates its length
        line += (
            f"; length median {robustness['median_mean_episode_length']:.1f}, "
            f"worst {robustness['worst_mean_episode_length']:.1f}"
        )
    return line
