"""The end of a suite session in the terminal: the results table, crashed cases with the command that recovers their
logs, the learning gate, the ranking, the HPO trials (the paper's Table 3 view), the baselines, the robustness
variations and where the logs are. Fed by the session from the rows its cases' reports carried."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..core import shell
from ..evidence.ranking import summary_lines as ranking_lines
from ..evidence.report import format_learning_table, format_results_table, format_trials_table


def write_summary(
    terminalreporter: Any,
    *,
    rows: Mapping[str, dict[str, Any]],
    outcomes: Mapping[str, str],
    crashed: Mapping[str, str],
    baselines_dir: Path,
    log_dir: Path | None,
) -> None:
    """Every section that has something to show; nothing when no case ran. ``rows``: node id -> the case's row;
    ``outcomes``: node id -> passed / failed / skipped / crashed; ``crashed``: node id -> its ``.mcap.part`` log."""
    if not rows and not outcomes:
        return
    terminalreporter.write_sep("=", "pytest-marl results")
    for line in format_results_table(rows, outcomes):
        terminalreporter.write_line(line)
    for nodeid, part in sorted(crashed.items()):
        case = nodeid.split("case[", 1)[1].rstrip("]")
        terminalreporter.write_line(
            f"{case}: crashed (its worker process died); the log it had written so far is {part}: "
            f"recover it with `{shell.PYTHON} -m pytest_marl salvage {part}`"
        )
    learning = format_learning_table(rows)
    if learning:
        terminalreporter.write_sep(
            "-", "learning gate: each learner over its re-training seeds beside the reference on the same episodes"
        )
        for line in learning:
            terminalreporter.write_line(line)
        terminalreporter.write_line(
            "p: one-sided Welch test over training runs that the learner is better than the reference (an episode "
            "length: shorter); a learner fails when it misses its threshold (one a policy acting at random "
            "cannot pass), when its seeds regressed against its baseline, or, with no threshold of its own "
            "('beat <reference>'), when p is not below the gate's alpha"
        )
    ranking = ranking_lines(rows)
    if ranking:
        terminalreporter.write_sep("-", "ranking: which learner is best, over training runs")
        for line in ranking:
            terminalreporter.write_line(line)
    trials = format_trials_table(rows)
    if trials:
        terminalreporter.write_sep("-", "HPO trials: distribution over all trials (the paper's Table 3 view)")
        for line in trials:
            terminalreporter.write_line(line)
    checks = {row["case"]: row["baseline"] for row in rows.values() if "baseline" in row}
    if checks:
        terminalreporter.write_sep("-", f"baselines ({baselines_dir})")
        for name, check in sorted(checks.items()):
            terminalreporter.write_line(f"{name}: {check['note']}")
        saved = sum(check["status"] == "saved" for check in checks.values())
        if saved:
            terminalreporter.write_line(
                f"wrote {saved} baseline(s): review them with `git diff {baselines_dir}` and commit them"
            )
    robust = {row["case"]: row["robustness"] for row in rows.values() if row.get("robustness")}
    if robust:
        from ..run.robustness import summary_line

        terminalreporter.write_sep("-", "robustness: the evaluated policy on generated scenario variations")
        for name, robustness in sorted(robust.items()):
            terminalreporter.write_line(f"{name}: {summary_line(robustness)}")
    if log_dir is not None:
        terminalreporter.write_line(f"case logs (MCAP): {log_dir}")
        terminalreporter.write_line(f"paper report: {shell.PYTHON} -m pytest_marl report {log_dir}")
