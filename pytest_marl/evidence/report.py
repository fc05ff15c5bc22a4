"""The end-of-session tables, laid out like the seed paper's Table 3 (mean ± standard error per case).

The first table has one row per case: for a learner, its best trial's hyperparameters re-trained on fresh seeds
(the deployable result); for a reference policy, the policy itself. The second table, for learners only, is the
distribution over all HPO trials: the mean over trials of each trial's mean, with the standard error over trials,
which is what the paper's Table 3 reports. The third, for learners at a budget with a reference policy (``ci``:
random on the same episodes as every re-training seed), is the learning gate: the learner's mean over its training
runs beside the reference's, the one-sided Welch p-value over training runs that it is better, its thresholds and
the case's wall time.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..core.metrics import TEAM_PREFIX
from ..core.tables import text_table

CASE_COLUMNS = ("case", "mean episode length ± SE", "mean reward ± SE", "success", "baseline", "verdict")
TRIAL_COLUMNS = ("case", "trials", "pruned", "length over trials ± SE", "reward over trials ± SE", "best trial")


def _pm(row: Mapping[str, Any], key: str) -> str:
    value, se = row.get(key), row.get(f"{key}_se")
    if value is None:
        return "-"
    return f"{value:.2f} ± {se:.2f}" if se is not None and se == se else f"{value:.2f}"


TEAMS_COLUMN = "each team's return ± SE"
"""Shown after the reward when a case's scenario declares teams (``ScenarioSpec.teams``)."""


def team_returns(row: Mapping[str, Any]) -> str:
    """``prey -5.76 ± 0.30, predators 3.10 ± 0.20``: every ``return_<team>`` of a result row; ``-`` without teams."""
    teams = [key for key in row if key.startswith(TEAM_PREFIX) and not key.endswith("_se")]
    return ", ".join(f"{key.removeprefix(TEAM_PREFIX)} {_pm(row, key)}" for key in teams) or "-"


def format_results_table(rows: Mapping[str, Mapping[str, Any]], outcomes: Mapping[str, str]) -> list[str]:
    """One line per case, sorted by case id; cases without a result (skipped, crashed) show only their verdict. The
    reward is the episode reward of the agents the learner plays; where a scenario declares teams, each team's
    return follows it."""
    with_teams = any(team_returns(row) != "-" for row in rows.values())
    columns = (*CASE_COLUMNS[:3], TEAMS_COLUMN, *CASE_COLUMNS[3:]) if with_teams else CASE_COLUMNS
    body = []
    for nodeid in sorted(set(rows) | set(outcomes), key=lambda n: rows.get(n, {}).get("case", n)):
        row = rows.get(nodeid)
        verdict = outcomes.get(nodeid, "?")
        if row is None:
            body.append((nodeid.split("case[", 1)[-1].rstrip("]"), *["-"] * (len(columns) - 2), verdict))
            continue
        if verdict == "failed" and row.get("failed_checks"):
            verdict = f"failed: {', '.join(row['failed_checks'])}"  # which check failed it
        success = f"{row['success_rate']:.1%}"
        baseline = row.get("baseline", {}).get("status", "-")
        teams = (team_returns(row),) if with_teams else ()
        body.append(
            (
                row["case"],
                _pm(row, "mean_episode_length"),
                _pm(row, "mean_episode_reward"),
                *teams,
                success,
                baseline,
                verdict,
            )
        )
    return text_table(columns, body)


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


GATE_COLUMNS = ("case", "seeds", "length", "reference", "p (better)", "gated on", "wall s")


def format_learning_table(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The learning gate of every learner case run beside a reference policy (empty when there is none)."""
    body = []
    leads = set()
    for row in sorted(rows.values(), key=lambda r: r["case"]):
        if "reference_mean_episode_length" not in row:
            continue
        lead = row.get("reference_metric", "mean_episode_length")  # metrics.lead: what the scenario gates first
        leads.add(lead)
        seeds = len(row.get(f"reference_seeds_{lead}", []))
        thresholds = [t.removeprefix(lead + " ") for t in row.get("thresholds", []) if t.startswith(lead + " ")]
        if row.get("reference_gate"):
            thresholds.append(f"beat {row.get('reference', 'the reference')}")
        body.append(
            (
                row["case"],
                seeds,
                f"{row[lead]:.2f}" + ("" if lead == "mean_episode_length" else f" ({lead})"),
                f"{row['reference_' + lead]:.2f} {row.get('reference', '')}",
                f"{row['reference_p_' + lead]:.2g}",
                ", ".join(thresholds) or "-",
                f"{row.get('seconds', float('nan')):.0f}",
            )
        )
    columns = GATE_COLUMNS if leads <= {"mean_episode_length"} else ("case", "seeds", "gated metric", *GATE_COLUMNS[3:])
    return text_table(columns, body) if body else []
