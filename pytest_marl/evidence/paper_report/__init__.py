"""The paper's Table 3 and Figures 7-8, rebuilt from a finished run's case logs (``python -m pytest_marl report``).

Reads every ``RUN_DIR/logs/*.mcap`` through ``pytest_marl.logs.read_log`` and writes, per scenario and budget, the
table of mean episode length and mean reward ± standard error (learners: over their HPO trials, as the paper's
Table 3 reports the distribution over all models trained during HPO; reference policies: over their evaluation
episodes) as ``table3.md``, and box plots of the per-trial values like Figures 7 (length) and 8 (reward) as PNGs.
Beside the paper's view, each learner's trials are treated as what they are, training runs, the way rliable
(Agarwal et al. 2021) reports RL results: the interquartile mean with a 95% bootstrap confidence interval, and the
probability that a run of one algorithm beats a run of another (a matrix in ``table3.md`` and a heat map PNG).
Nothing here needs pytest or torch; matplotlib (a dependency) is imported only to draw the figures. An HPO method's
row name comes from its label in the log's metadata (``BASHA PPO``), so a third-party method needs no entry here.

The package: ``rows`` (reading the logs into tables), ``render`` (table3.md and the terminal's text),
``figures`` (the PNGs), and ``build_report`` here, which runs the three.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...logs import PART_SUFFIX
from .figures import _figure_name, build_figure, build_improvement_figure, save_figure_atomically
from .render import render_markdown, render_text, write_text_atomically
from .rows import (
    COLUMNS,
    FIGURE_FILES,
    IMPROVEMENT_FIGURE,
    LENGTH_COLUMN,
    REWARD_COLUMN,
    ReportError,
    Row,
    Table,
    improvement_matrix,
    load_rows,
    make_table,
    resolve,
    row_name,
    top_indices,
)

__all__ = [
    "COLUMNS",
    "LENGTH_COLUMN",
    "REWARD_COLUMN",
    "Report",
    "ReportError",
    "Row",
    "Table",
    "build_figure",
    "build_report",
    "improvement_matrix",
    "load_rows",
    "make_table",
    "render_markdown",
    "render_text",
    "resolve",
    "row_name",
    "top_indices",
]


@dataclass
class Report:
    """What ``build_report`` read and wrote."""

    run_dir: Path
    out_dir: Path
    logs: list[Path]
    tables: list[Table]
    files: list[Path] = field(default_factory=list)
    figures: dict[tuple[int, str], Path] = field(default_factory=dict)
    """(table index, "length" | "reward") -> PNG written."""
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    ranking: list[str] = field(default_factory=list)
    """``pytest_marl.evidence.ranking``'s lines over the cases' re-trained runs (empty where no case re-trained two or
    more)."""

    def text(self) -> str:
        return render_text(self)

    def markdown(self) -> str:
        return render_markdown(self)


def _ranking(summaries: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The ranking of the logs' learner cases over their re-trained runs, from each log's last case summary."""
    from ..ranking import summary_lines

    return summary_lines({k: v for k, v in summaries.items() if {"case", "scenario", "budget"} <= set(v)})


def build_report(
    run_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    top: int | None = None,
    warn: Callable[[str], None] | None = None,
) -> Report:
    """Read a run's case logs and write ``table3.md`` and the Figure 7/8 PNGs into ``out_dir``
    (default ``RUN_DIR/report``). ``run_dir`` may also be the logs folder or one ``.mcap`` log. ``top`` is how many
    cells per column are bold (default: 5 with 10 or more rows, else 1). Warnings go to ``warn`` and into
    ``Report.warnings``. Raises ``ReportError`` (one-sentence message) for a missing path, no logs, or a bad log."""
    warnings: list[str] = []

    def note(message: str) -> None:
        warnings.append(message)
        if warn is not None:
            warn(message)

    root, files = resolve(run_dir)
    summaries: dict[str, dict] = {}
    groups = load_rows(files, note, summaries)
    if not groups:
        found = "only interrupted (.mcap.part) logs" if files else "no .mcap case logs"
        raise ReportError(f"{Path(run_dir)} holds {found}, so there is nothing to report.")
    tables = [make_table(key, rows, top) for key, rows in sorted(groups.items())]
    target = Path(out_dir) if out_dir is not None else root / "report"
    report = Report(root, target, [f for f in files if not f.name.endswith(PART_SUFFIX)], tables, warnings=warnings)
    report.ranking = _ranking(summaries)
    for index, table in enumerate(tables):
        if not table.learners:
            continue
        for metric in FIGURE_FILES:
            path = target / _figure_name(metric, table, index, len(tables))
            save_figure_atomically(build_figure(table, metric), path)
            report.figures[(index, metric)] = path
            report.files.append(path)
        if len(table.learners_with_trials) >= 2:
            name = _figure_name("length", table, index, len(tables)).replace(FIGURE_FILES["length"], IMPROVEMENT_FIGURE)
            path = target / name
            save_figure_atomically(build_improvement_figure(table), path)
            report.figures[(index, "improvement")] = path
            report.files.append(path)
    report.files.insert(0, write_text_atomically(target / "table3.md", render_markdown(report)))
    return report
