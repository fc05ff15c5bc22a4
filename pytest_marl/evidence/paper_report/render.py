"""The report as text: ``table3.md`` (each table beside the paper's columns, the training-runs view with the IQM and
the probability of improvement, the ranking) and the terminal's plain-text table, written atomically."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ...core.files import write_bytes_atomically
from ...core.stats import bootstrap_ci, interquartile_mean
from ...core.tables import column_widths, text_line
from .rows import COLUMNS, TERMINAL_MARK, Table, _table_improvement

if TYPE_CHECKING:
    from . import Report


def _pm(value: tuple[float, float]) -> str:
    mean, se = value
    if not math.isfinite(mean):
        return "–"
    return f"{mean:.2f} ± {se:.2f}" if math.isfinite(se) else f"{mean:.2f}"


def table_cells(
    table: Table, bold: Callable[[str], str], plain: Callable[[str], str] = str
) -> list[tuple[str, str, str, str]]:
    """The table's rows as text, with ``bold`` applied to the marked cells and ``plain`` to the other values."""
    cells = []
    for index, row in enumerate(table.rows):
        length, reward = _pm(row.length), _pm(row.reward)
        cells.append(
            (
                row.name,
                bold(length) if index in table.best_length else plain(length),
                bold(reward) if index in table.best_reward else plain(reward),
                row.count,
            )
        )
    return cells


def _rule(table: Table) -> str:
    n = table.top
    if n <= 0:
        return "nothing (top 0 asked for)"
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    which, nth = (f"top {n}", f"the {n}{suffix}") if n != 1 else ("best", "it")
    length = {"lower": "lowest length, ", "higher": "highest length, "}.get(table.length_direction or "", "")
    reward = "highest reward" if table.reward_higher else "lowest reward"
    return (
        f"the {which} in each column ({length}{reward}) among the learners, and any value identical "
        f"to {nth} at 2 decimals"
    )


def render_text(report: Report) -> str:
    """The tables as aligned plain text for the terminal; marked cells end with ``*``."""
    out: list[str] = []
    for table in report.tables:
        body = table_cells(table, lambda text: text + TERMINAL_MARK, lambda text: text + " ")
        widths = column_widths(COLUMNS, body)

        def line(cells: Sequence[str], widths: list[int] = widths) -> str:
            return text_line(cells, widths)

        out += [f"Table 3: {table.title}", line(COLUMNS), line(["-" * w for w in widths])]
        learners = len(table.learners)
        out += [line(cells) for cells in body[:learners]]
        if table.references:
            out.append("reference policies (over evaluation episodes):")
            out += [line(cells) for cells in body[learners:]]
        out += [f"{TERMINAL_MARK} {_rule(table)}", ""]
    if report.ranking:
        out += ["Which learner is best, over the re-trained runs:", *report.ranking]
    return "\n".join(out).rstrip("\n")


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def render_markdown(report: Report) -> str:
    out = [
        "# Table 3 and Figures 7-8: algorithm × HPO method",
        "",
        f"- Run: `{report.run_dir}`",
        f"- Logs: {len(report.logs)} case logs",
        "- Learners (e.g. *BASHA PPO*): the mean over all the HPO trials of each trial's mean episode length and "
        "mean reward, ± standard error over trials (sample std / √n), i.e. the distribution over all models trained "
        "during HPO, as in the paper's Table 3. n counts the trials (pruned ones included).",
        "- Reference policies (*(reference)*, after the learners): the mean over their evaluation episodes ± "
        "standard error over episodes; n counts the episodes.",
        "",
    ]
    for index, table in enumerate(report.tables):
        out += [
            f"## {_md_escape(table.title)}",
            "",
            f"Scenario: `{table.scenario}`"
            + (f" with `{json.dumps(table.scenario_params, sort_keys=True)}`" if table.scenario_params else "")
            + f"; budget: `{table.budget}`. {_directions_sentence(table)} "
            f"**Bold**: {_rule(table)}.",
            "",
            "| " + " | ".join(COLUMNS) + " |",
            "|" + "|".join([":---", "---:", "---:", "---:"]) + "|",
        ]
        out += ["| " + " | ".join(_md_escape(c) for c in cells) + " |" for cells in table_cells(table, "**{}**".format)]
        out.append("")
        for metric, label in (
            ("length", "Figure 7: mean episode length per trial"),
            ("reward", "Figure 8: mean reward per trial"),
        ):
            figure = report.figures.get((index, metric))
            if figure is not None:
                out += [f"![{label}]({figure.name})", ""]
        out += _training_runs_markdown(table, report.figures.get((index, "improvement")))
    if report.ranking:
        out += [
            "## Which learner is best: the re-trained runs",
            "",
            "Each learner case's best hyperparameters re-trained on the budget's fresh seeds, one value per training "
            "run, the reference policy pooled over the cases it was played beside: the share of bootstrap resamples "
            "in which each is the best, and the probability that a run of one beats a run of another "
            "(`pytest_marl.evidence.ranking`, as the pytest session's summary shows it).",
            "",
            "```text",
            *report.ranking,
            "```",
            "",
        ]
    out += [f"_{note}_\n" for note in report.notes]
    return "\n".join(out).rstrip("\n") + "\n"


def _directions_sentence(table: Table) -> str:
    """What the scenario declares better, as the table's reader needs it (sar-v0: the paper's reading)."""
    length = {
        "lower": "Lower length is better",
        "higher": "Higher length is better",
    }.get(table.length_direction or "", "The scenario does not gate its episode length (shown, not marked)")
    return f"{length}, {'higher' if table.reward_higher else 'lower'} reward is better."


def _iqm_cell(values: Sequence[float]) -> str:
    if not values:
        return "–"
    low, high = bootstrap_ci(values)
    return f"{interquartile_mean(values):.2f} [{low:.2f}, {high:.2f}]"


def _training_runs_markdown(table: Table, figure: Path | None) -> list[str]:
    learners = table.learners_with_trials
    if not learners:
        return []
    out = [
        "### Training runs: interquartile mean and probability of improvement",
        "",
        "Each HPO trial is one training run. IQM: the mean of the middle 50% of the runs' values (rliable's robust "
        "statistic), with a 95% percentile-bootstrap confidence interval over runs (scipy, 2,000 resamples, seed 0).",
        "",
        "| Algorithm | IQM Episode Length [95% CI] | IQM Reward [95% CI] | n |",
        "|:---|---:|---:|---:|",
    ]
    out += [
        f"| {_md_escape(row.name)} | {_iqm_cell(row.lengths)} | {_iqm_cell(row.rewards)} | {row.count} |"
        for row in learners
    ]
    names = [_md_escape(row.name) for row in learners]
    matrix, what, how = _table_improvement(table)
    out += [
        "",
        f"Probability of improvement on {what}: the chance that a run of the row's algorithm {how} a run of the "
        "column's (ties count half; 0.50: neither is better).",
        "",
        "| P(row beats column) | " + " | ".join(names) + " |",
        "|:---|" + "---:|" * len(names),
    ]
    out += [
        f"| {name} | " + " | ".join("–" if i == j else f"{p:.2f}" for j, p in enumerate(line)) + " |"
        for i, (name, line) in enumerate(zip(names, matrix, strict=True))
    ]
    if figure is not None:
        out += ["", f"![Probability of improvement on {what}]({figure.name})"]
    return [*out, ""]


def write_text_atomically(path: Path, text: str) -> Path:
    return write_bytes_atomically(path, text.encode("utf-8"))
