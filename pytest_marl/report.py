"""The end-of-session tables, laid out like the seed paper's Table 3 (mean ± standard error per case).

The first table has one row per case: for a learner, its best trial's hyperparameters re-trained on fresh seeds
(the deployable result); for a reference policy, the policy itself. The second table, for learners only, is the
distribution over all HPO trials: the mean over trials of each trial's mean, with the standard error over trials,
which is what the paper's Table 3 reports.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .tables import text_table

CASE_COLUMNS = ("case", "mean episode length ± SE", "mean reward ± SE", "success", "baseline", "verdict")
TRIAL_COLUMNS = ("case", "trials", "pruned", "length over trials ± SE", "reward over trials ± SE", "best trial")


def _pm(row: Mapping[str, Any], key: str) -> str:
    value, se = row.get(key), row.get(f"{key}_se")
    if value is None:
        return "-"
    return f"{value:.2f} ± {se:.2f}" if se is not None and se == se else f"{value:.2f}"


def format_results_table(rows: Mapping[str, Mapping[str, Any]], outcomes: Mapping[str, str]) -> list[str]:
    """One line per case, sorted by case id; cases without a result (skipped, crashed) show only their verdict."""
    body = []
    for nodeid in sorted(set(rows) | set(outcomes), key=lambda n: rows.get(n, {}).get("case", n)):
        row = rows.get(nodeid)
        verdict = outcomes.get(nodeid, "?")
        if row is None:
            body.append((nodeid.split("case[", 1)[-1].rstrip("]"), "-", "-", "-", "-", verdict))
            continue
        success = f"{row['success_rate']:.1%}"
        baseline = row.get("baseline", {}).get("status", "-")
        body.append(
            (row["case"], _pm(row, "mean_episode_length"), _pm(row, "mean_episode_reward"), success, baseline, verdict)
        )
    return text_table(CASE_COLUMNS, body)


def format_trials_table(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The distribution over HPO trials of every learning case (empty when there is none)."""
    body = [
        (
            row["case"],
            row["trials"],
            row["trials_pruned"],
            _pm(row, "trials_mean_episode_length"),
            _pm(row, "trials_mean_episode_reward"),
            f"#{row['best_trial']}",
        )
        for row in sorted(rows.values(), key=lambda r: r["case"])
        if "trials_mean_episode_length" in row
    ]
    return text_table(TRIAL_COLUMNS, body) if body else []
