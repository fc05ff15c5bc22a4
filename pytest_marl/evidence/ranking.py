"""Which learner is best, and how sure the suite is: a ranking of a run's learner cases over their training runs.

The unit is the training run (a re-training seed's mean over its evaluation episodes), as everywhere the suite
compares learners. For each scenario and budget of a run, the cases are ranked by the mean of their runs on the
metric the scenario gates first (``metrics.lead``: ``sar-v0``'s episode length, shorter is better), the reference
policy (``random``) among them with its runs pooled over the cases it was played beside. Beside each: the share of
bootstrap resamples in which it is the best (``stats.probability_best``), and the probability that a run of it beats
a run of the next one down with its 95% bootstrap interval (``stats.improvement_interval``); under the table, the
probability of improvement of every pair (rliable's, Agarwal et al. 2021).

It knows the rows the items hand the session (``runs``: one value per training run) and nothing of how they were
made; ``report.py`` lays out the other end-of-session tables.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from typing import Any

from ..core.stats import improvement_interval, mean_and_se, probability_best, probability_of_improvement
from ..core.tables import text_table

RUNS_KEY = "runs"
"""Key of a row's training runs: ``{"metric": name, "higher_is_better": bool, "values": [...], "reference": [...]}``
(``reference``: the reference policy's value on the same episodes as each run, where the budget has one)."""

COLUMNS = ("rank", "case", "runs", "mean ± SE", "P(best)", "P(beats next) [95% CI]")


@dataclasses.dataclass(frozen=True)
class Entry:
    """One ranked thing: a learner case, or the reference policy over every case it was played beside."""

    name: str
    values: tuple[float, ...]

    @property
    def mean(self) -> float:
        return mean_and_se(self.values)[0]


@dataclasses.dataclass(frozen=True)
class Ranking:
    """The learner cases of one scenario and budget, best first, on one metric."""

    scenario: str
    budget: str
    metric: str
    higher_is_better: bool
    entries: tuple[Entry, ...]

    @functools.cached_property
    def p_best(self) -> list[float]:
        """Each entry's share of bootstrap resamples in which it is the best (computed once: it is 2,000 resamples)."""
        return probability_best([e.values for e in self.entries], self.higher_is_better)

    def improvement(self, i: int, j: int) -> float:
        """The probability that a run of entry ``i`` beats a run of entry ``j`` (ties count half)."""
        return probability_of_improvement(self.entries[i].values, self.entries[j].values, self.higher_is_better)

    def interval(self, i: int, j: int) -> tuple[float, float]:
        return improvement_interval(self.entries[i].values, self.entries[j].values, self.higher_is_better)


def rankings(rows: Mapping[str, Mapping[str, Any]], reference_label: str = "(reference)") -> list[Ranking]:
    """One ranking per (scenario, budget, metric) of the rows that carry training runs, cases sorted best first."""
    grouped: dict[tuple[str, str, str, bool], dict[str, list[float]]] = {}
    for row in rows.values():
        runs = row.get(RUNS_KEY)
        if not runs or not runs.get("values"):
            continue
        key = (row["scenario"], row["budget"], runs["metric"], bool(runs["higher_is_better"]))
        group = grouped.setdefault(key, {})
        group[row["case"]] = list(runs["values"])
        if runs.get("reference"):
            name = f"{row.get('reference', 'reference')} {reference_label}"
            group.setdefault(name, []).extend(runs["reference"])
    out = []
    for (scenario, budget, metric, higher), group in sorted(grouped.items()):
        entries = [Entry(name, tuple(values)) for name, values in group.items()]
        entries.sort(key=lambda e: (-e.mean if higher else e.mean, e.name))
        out.append(Ranking(scenario, budget, metric, higher, tuple(entries)))
    return out


def _interval_cell(ranking: Ranking, i: int, j: int) -> str:
    low, high = ranking.interval(i, j)
    return f"{ranking.improvement(i, j):.2f} [{low:.2f}, {high:.2f}]"


def format_ranking(ranking: Ranking) -> list[str]:
    """The ranking table, then every pair's probability of improvement (row's run beats column's run), by rank."""
    entries = ranking.entries
    p_best = ranking.p_best
    body = []
    for i, entry in enumerate(entries):
        mean, se = mean_and_se(entry.values)
        spread = f"{mean:.2f} ± {se:.2f}" if se == se else f"{mean:.2f}"
        beats_next = _interval_cell(ranking, i, i + 1) if i + 1 < len(entries) else "-"
        body.append((i + 1, entry.name, len(entry.values), spread, f"{p_best[i]:.2f}", beats_next))
    lines = text_table(COLUMNS, body)
    if len(entries) > 2:
        lines.append("P(a run of the row's case beats a run of the column's), by rank:")
        header = ("", *(f"#{j + 1}" for j in range(len(entries))))
        matrix = [
            (f"#{i + 1}", *("-" if i == j else f"{ranking.improvement(i, j):.2f}" for j in range(len(entries))))
            for i in range(len(entries))
        ]
        lines += text_table(header, matrix)
    return lines


def summary_lines(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Every ranking of a session, each under a line naming its scenario, budget and metric, with a sentence saying
    which case is best and how sure; empty when no case carries more than one training run."""
    lines: list[str] = []
    for ranking in rankings(rows):
        if max(len(e.values) for e in ranking.entries) < 2:
            continue
        way = "higher" if ranking.higher_is_better else "lower"
        lines.append(
            f"{ranking.scenario} at {ranking.budget}: {ranking.metric} ({way} is better), one value per training run"
        )
        lines += format_ranking(ranking)
        lines.append(_verdict(ranking))
    return lines


def _verdict(ranking: Ranking) -> str:
    best = ranking.entries[0]
    if len(ranking.entries) == 1:
        return f"only {best.name} ran"
    p_best = ranking.p_best[0]
    return (
        f"best: {best.name} (best in {p_best:.0%} of bootstrap resamples of the runs); a run of it beats a run of "
        f"the second, {ranking.entries[1].name}, with probability {_interval_cell(ranking, 0, 1)}"
    )


def runs_of(final: Mapping[str, Sequence[float]], summary: Mapping[str, Any], lead: Any) -> dict[str, Any] | None:
    """The ``runs`` entry of a case's row: its re-trained runs on the ``lead`` metric (a ``metrics.Metric`` with the
    scenario's direction) and the reference's on the same episodes, or None for a case that re-trained nothing."""
    values = list(final.get(lead.sample_key, []))
    if not values:
        return None
    return {
        "metric": lead.name,
        "higher_is_better": lead.higher_is_better,
        "values": values,
        "reference": list(summary.get(f"reference_seeds_{lead.name}", [])),
    }
